#!/usr/bin/env bash
# Runs every test of the project: the Rust workspace (unit, integration, CLI tests) in release
# mode, then the ground-station tests (tests/gcs: pymavlink and MAVSDK-Python scripts flying
# `rcaapf sim` over loopback UDP). This is the README's test command; .ci/run calls it and
# nothing else.
set -euo pipefail
cd "$(dirname "$0")/.."
# The onboard companion alone (no simulator linked; tests/companion_standalone.rs checks the graph).
cargo build --release --locked --no-default-features
cargo test --release --workspace --locked

# Ground-station tests, in a venv (.venv, gitignored) made with the machine's python3 and the
# pinned clients of tests/gcs/requirements.txt.
cargo build --release --locked
if ! .venv/bin/python -c 'import sys' 2>/dev/null; then
    python3 -m venv --clear .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r tests/gcs/requirements.txt
rc=0
PYTHONDONTWRITEBYTECODE=1 .venv/bin/python -m pytest tests/gcs || rc=$?
if [ "$rc" -eq 5 ]; then
    echo "tests/run.sh: pytest collected no tests in tests/gcs" >&2
    exit 1
fi
exit "$rc"
