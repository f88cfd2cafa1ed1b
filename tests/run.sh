#!/usr/bin/env bash
# Runs every test of the project: the Rust workspace (unit, integration, CLI tests) in release
# mode, a sharded campaign on a one-node Slurm (tests/slurm/run.sh), then the ground-station
# tests (tests/gcs: pymavlink, MAVSDK-Python and MAVProxy flying `rcaapf sim` over loopback
# UDP). This is the README's test command; .ci/run calls it and nothing else.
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

# A sharded campaign on a one-node Slurm (tests/slurm/run.sh): needs root and Debian's slurm-wlm
# and munge, installed here when missing; where they cannot be had, the test is reported not run.
if [ "$(id -u)" = 0 ] && ! command -v slurmctld > /dev/null 2>&1; then
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge; } \
        > /dev/null 2>&1 || true
fi
if [ "$(id -u)" = 0 ] && command -v slurmctld > /dev/null 2>&1; then
    bash tests/slurm/run.sh
else
    echo "tests/run.sh: the Slurm test needs root and slurm-wlm with munge; not run" >&2
fi

rc=0
PYTHONDONTWRITEBYTECODE=1 .venv/bin/python -m pytest tests/gcs || rc=$?
if [ "$rc" -eq 5 ]; then
    echo "tests/run.sh: pytest collected no tests in tests/gcs" >&2
    exit 1
fi
exit "$rc"
