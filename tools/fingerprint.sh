#!/usr/bin/env bash
# Prints a SHA-256 per deterministic output of the release binary: the default fault campaign's
# CSV rows, `rcaapf fly`'s truth and estimate CSVs, and the Table 1 campaign. Two builds that
# print the same lines behave the same on these runs, bit for bit.
#   tools/fingerprint.sh [BINARY]   (default: target/release/rcaapf)
set -euo pipefail
bin="${1:-target/release/rcaapf}"
dir="$(mktemp -d)"
trap 'rm -rf "$dir"' EXIT
"$bin" fly --out "$dir/fly" > "$dir/fly.txt"
"$bin" campaign faults --quiet --csv "$dir/faults.csv" > /dev/null
"$bin" campaign table1 --quiet --csv "$dir/table1.csv" > "$dir/table1.txt"
# Columns that hold wall-clock timings are reported, never acted on: cut them before hashing.
strip_cols() { # file, comma-separated header names to drop
    python3 - "$1" "$2" <<'PY'
import csv, sys
path, drop = sys.argv[1], set(sys.argv[2].split(','))
rows = list(csv.reader(open(path, newline='')))
keep = [i for i, h in enumerate(rows[0]) if h not in drop]
for r in rows:
    print(','.join(r[i] for i in keep))
PY
}
for f in truth.csv estimate.csv; do
    echo "$(sha256sum < "$dir/fly/$f" | cut -c1-16)  fly/$f"
done
echo "$(strip_cols "$dir/faults.csv" wall_ms,wall_s,compute_ms | sha256sum | cut -c1-16)  campaign faults csv"
echo "$(strip_cols "$dir/table1.csv" compute_ms,wall_ms,plan_ms,time_ms | sha256sum | cut -c1-16)  campaign table1 csv"
