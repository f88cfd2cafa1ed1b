#!/usr/bin/env bash
# Writes docs/reliability.md: runs the tests listed in tools/reliability_tests.txt (each writes
# its figures into target/reliability/), then tools/reliability.py, which reads them and the
# committed fuzz summary (fuzz/summary.json, from tools/fuzz.sh).
#
#   tools/reliability.sh
set -euo pipefail
cd "$(dirname "$0")/.."
rm -rf target/reliability
grep -v '^#' tools/reliability_tests.txt | while read -r package name; do
    [ -n "$package" ] || continue
    nice -n 10 env CARGO_BUILD_JOBS=1 cargo test --release -q -p "$package" --test "$name" \
        >/dev/null
done
python3 tools/reliability.py >docs/reliability.md
echo "docs/reliability.md: $(ls target/reliability | wc -l) result files"
