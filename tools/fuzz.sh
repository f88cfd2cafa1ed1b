#!/usr/bin/env bash
# Runs each fuzz target of fuzz/ (cargo-fuzz, nightly toolchain) for a bounded time, one after
# the other, one process each at the lowest priority, and prints per target: executions,
# coverage (libFuzzer's cov and ft), crashes and hangs. Writes the figures of the targets run
# into fuzz/summary.json (committed; docs/reliability.md is generated from it) and each
# target's log into fuzz/logs/TARGET.log.
#
#   tools/fuzz.sh SECONDS [TARGET...]     (default: every target)
#
# The working corpus grows in fuzz/corpus/TARGET (not committed), started from the committed
# seeds in fuzz/seeds/TARGET. A crash or a hang (an input running over 10 s) stops its target
# and is kept in fuzz/artifacts/TARGET/; reproduce it with
# `cargo +nightly fuzz run -s none TARGET FILE`. Builds with `-s none` (no sanitizer: the code
# under test is safe Rust) and cargo-fuzz's debug assertions (overflow checks on). Needs
# `cargo install cargo-fuzz`.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:?usage: tools/fuzz.sh SECONDS [TARGET...]}
shift
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    targets=(frame_codec vehicle_datagram companion_inbound scenario_parse qgc_plan_parse
        world_parse settings_parse)
fi
max_len() {
    case "$1" in
        vehicle_datagram | companion_inbound) echo 16384 ;;
        *) echo 8192 ;;
    esac
}
mkdir -p fuzz/logs
if ! nice -n 19 env CARGO_BUILD_JOBS=1 cargo +nightly fuzz build -s none >fuzz/logs/build.log 2>&1
then
    tail -n 20 fuzz/logs/build.log
    exit 1
fi
bin_dir=fuzz/target/x86_64-unknown-linux-gnu/release
rows=()
printf '%-20s %8s %12s %8s %8s %8s %6s\n' target seconds executions cov ft crashes hangs
for t in "${targets[@]}"; do
    mkdir -p "fuzz/corpus/$t" "fuzz/artifacts/$t"
    before_c=$(find "fuzz/artifacts/$t" -name 'crash-*' -o -name 'oom-*' | wc -l)
    before_h=$(find "fuzz/artifacts/$t" -name 'timeout-*' | wc -l)
    start=$(date +%s)
    # The binary built above, run as it is (not `cargo fuzz run`, which would rebuild it from
    # sources edited meanwhile); artifacts go where `cargo fuzz run` puts them.
    nice -n 19 "$bin_dir/$t" "fuzz/corpus/$t" "fuzz/seeds/$t" \
        -artifact_prefix="fuzz/artifacts/$t/" -max_total_time="$secs" -timeout=10 \
        -rss_limit_mb=2048 -max_len="$(max_len "$t")" -print_final_stats=1 >"fuzz/logs/$t.log" 2>&1 || true
    took=$(($(date +%s) - start))
    crashes=$(($(find "fuzz/artifacts/$t" -name 'crash-*' -o -name 'oom-*' | wc -l) - before_c))
    hangs=$(($(find "fuzz/artifacts/$t" -name 'timeout-*' | wc -l) - before_h))
    execs=$(grep -aoE 'stat::number_of_executed_units: *[0-9]+' "fuzz/logs/$t.log" |
        grep -oE '[0-9]+$' | tail -n 1 || true)
    stats=$(grep -aoE 'cov: [0-9]+ ft: [0-9]+' "fuzz/logs/$t.log" | tail -n 1 || true)
    cov=$(echo "$stats" | awk '{print $2}')
    ft=$(echo "$stats" | awk '{print $4}')
    printf '%-20s %8s %12s %8s %8s %8s %6s\n' "$t" "$took" "${execs:-0}" "${cov:-0}" \
        "${ft:-0}" "$crashes" "$hangs"
    rows+=("$t $took ${execs:-0} ${cov:-0} ${ft:-0} $crashes $hangs")
done
python3 - fuzz/summary.json "$(rustc +nightly --version)" "$(date -u +%Y-%m-%dT%H:%MZ)" \
    "${rows[@]}" <<'PY'
import json, os, sys
path, toolchain, when, rows = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
doc = json.load(open(path)) if os.path.exists(path) else {"targets": {}}
for r in rows:
    t, secs, execs, cov, ft, crashes, hangs = r.split()
    doc["targets"][t] = {
        "seconds": int(secs), "executions": int(execs), "cov": int(cov), "ft": int(ft),
        "crashes": int(crashes), "hangs": int(hangs), "toolchain": toolchain, "date": when,
    }
doc["targets"] = dict(sorted(doc["targets"].items()))
with open(path, "w") as f:
    json.dump(doc, f, indent=1)
    f.write("\n")
PY
