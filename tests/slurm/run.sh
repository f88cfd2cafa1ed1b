#!/usr/bin/env bash
# Flies a small fault campaign as a 4-task Slurm job array through deploy/slurm/submit.sh on a
# one-node Slurm brought up on this machine, and checks that the merged CSV (wall-clock columns
# cut) and summary (wall-clock figures cut) are those of the same campaign flown by one process;
# then removes shard 1's last finished mission, submits that task again alone and merges again,
# and checks that it flies only that mission and that the outputs are still the same.
#
#   tests/slurm/run.sh [BINARY]     (default: target/release/rcaapf; run as root)
#
# Installs Debian's slurm-wlm and munge when missing (apt-get), then starts munged, slurmctld and
# slurmd with their configuration, keys, sockets, state and logs under RCAAPF_SLURM_DIR
# (default: /tmp/rcaapf-slurm-test, wiped at the start) on ports 16817/16818, and stops them on
# exit. Daemons left by an earlier run in that directory are stopped first (by their pid files).
# Every wait is bounded; exits non-zero on any difference, failed job or timeout.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
bin="${1:-$repo/target/release/rcaapf}"
bin="$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")"
dir="${RCAAPF_SLURM_DIR:-/tmp/rcaapf-slurm-test}"
runs=4 seed=3 shards=4
start_s=$SECONDS

say() { echo "slurm test [$((SECONDS - start_s)) s]: $*"; }
fail() { echo "slurm test: FAIL: $*" >&2; exit 1; }
[ -x "$bin" ] || fail "$bin is not an executable (cargo build --release first)"
[ "$(id -u)" = 0 ] || fail "run as root (it installs packages and starts daemons)"

# Waits up to $1 seconds for the command after it to succeed.
wait_for() {
    local limit_s="$1" t0=$SECONDS; shift
    until "$@" > /dev/null 2>&1; do
        [ $((SECONDS - t0)) -lt "$limit_s" ] || return 1
        sleep 1
    done
}

stop_daemons() {
    local f pid
    for f in slurmd slurmctld munged; do
        [ -f "$dir/run/$f.pid" ] || continue
        pid="$(cat "$dir/run/$f.pid" 2>/dev/null || true)"
        case "$pid" in ''|*[!0-9]*) continue ;; esac
        # Only a process of that name: the pid file may be older than the process now holding it.
        if [ "$(ps -p "$pid" -o comm= 2>/dev/null)" = "$f" ]; then
            kill "$pid" 2>/dev/null || true
            for _ in $(seq 1 20); do kill -0 "$pid" 2>/dev/null || break; sleep 0.5; done
            kill -9 "$pid" 2>/dev/null || true
        fi
        rm -f "$dir/run/$f.pid"
    done
}
on_exit() {
    local rc=$?
    stop_daemons
    if [ $rc -ne 0 ]; then
        echo "slurm test: logs kept in $dir (slurmctld.log, slurmd.log, out/logs/)" >&2
        tail -n 20 "$dir/log/slurmctld.log" "$dir/log/slurmd.log" 2>/dev/null | sed 's/^/  /' >&2 || true
    fi
    exit $rc
}

# Packages.
if ! command -v slurmctld > /dev/null || ! command -v slurmd > /dev/null \
    || ! command -v sbatch > /dev/null || ! command -v munged > /dev/null; then
    say "installing slurm-wlm and munge"
    timeout 600 apt-get update > /dev/null
    DEBIAN_FRONTEND=noninteractive timeout 900 apt-get install -y slurm-wlm munge > /dev/null
fi

# A clean directory; daemons of an earlier run stopped.
stop_daemons
rm -rf "$dir"
mkdir -p "$dir"/{run,log,state,spool,munge}
chmod 0700 "$dir/munge"
trap on_exit EXIT
trap 'exit 130' INT TERM

# munge: its own key and socket.
dd if=/dev/urandom of="$dir/munge/munge.key" bs=1024 count=1 status=none
chmod 0400 "$dir/munge/munge.key"
socket="$dir/munge/munge.socket"
munged --force --key-file="$dir/munge/munge.key" --socket="$socket" \
    --pid-file="$dir/run/munged.pid" --log-file="$dir/log/munged.log" \
    --seed-file="$dir/munge/munge.seed"
wait_for 20 test -S "$socket" || fail "munged did not open $socket"
munge --socket="$socket" -n | unmunge --socket="$socket" > /dev/null || fail "munge round trip"

# Slurm: one node, this machine, 2 CPUs (or 1 on a 1-CPU machine), no cgroups, no accounting;
# addressed as 127.0.0.1 so that the host name need not resolve.
node="$(hostname -s)"
cpus=$(($(nproc) < 2 ? $(nproc) : 2))
export SLURM_CONF="$dir/slurm.conf"
cat > "$SLURM_CONF" <<CONF
ClusterName=rcaapftest
SlurmctldHost=$node(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort=16817
SlurmdPort=16818
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$socket
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/run/slurmctld.pid
SlurmdPidFile=$dir/run/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
MinJobAge=600
SchedulerType=sched/backfill
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus State=UNKNOWN
PartitionName=test Nodes=$node Default=YES MaxTime=30 State=UP
CONF
slurmctld -f "$SLURM_CONF"
wait_for 30 scontrol ping || fail "slurmctld did not answer scontrol ping"
slurmd -f "$SLURM_CONF"
node_idle() { sinfo -h -n "$node" -o %T | grep -qx idle; }
wait_for 60 node_idle || fail "node $node not idle: $(sinfo -h -o '%T %E' 2>&1)"
say "slurmctld and slurmd up, node $node idle"

# The campaign flown by one process.
mkdir -p "$dir/whole"
timeout 300 "$bin" campaign faults --quiet --runs "$runs" --seed "$seed" \
    --csv "$dir/whole/faults.csv" > "$dir/whole/faults.txt" || fail "unsharded campaign"
say "unsharded campaign flown"

# The same campaign as a job array, then the merge.
ids="$("$repo/deploy/slurm/submit.sh" --out "$dir/out" --shards "$shards" --runs "$runs" \
    --seed "$seed" --bin "$bin" --cpus 1)"
array_job="$(sed -n 's/^array_job=//p' <<< "$ids")"
merge_job="$(sed -n 's/^merge_job=//p' <<< "$ids")"
[ -n "$array_job" ] && [ -n "$merge_job" ] || fail "submit.sh printed no job ids: $ids"
say "submitted array job $array_job ($shards tasks), merge job $merge_job"

job_state() { scontrol show job "$1" 2>/dev/null | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p' | sort -u | tr '\n' ' '; }
job_done() { case "$(job_state "$1")" in *PENDING*|*RUNNING*|*CONFIGURING*|*COMPLETING*|'') return 1 ;; esac; }
wait_for 300 job_done "$merge_job" || fail "merge job $merge_job not done in 300 s: $(job_state "$merge_job")"
array_state="$(job_state "$array_job")"
merge_state="$(job_state "$merge_job")"
[ "$array_state" = "COMPLETED " ] || fail "array job $array_job: $array_state"
[ "$merge_state" = "COMPLETED " ] || fail "merge job $merge_job: $merge_state"
say "array job $array_job and merge job $merge_job completed"

for k in $(seq 0 $((shards - 1))); do
    [ -f "$dir/out/faults-shard-$k-of-$shards.manifest.json" ] || fail "shard $k of $shards missing"
done

# Wall-clock columns and figures are reported, never acted on: cut them before comparing.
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
# The missions-per-second line and the per-kind table's last column (runs/s/core).
strip_summary() { sed -E '/ missions in [0-9.]+ s on [0-9]+ threads/d; /^\|/s/\| [^|]* \|$/|/' "$1"; }

compare() { # what is compared, for the messages
    local status=0
    if diff <(strip_cols "$dir/whole/faults.csv" wall_ms,wall_s,compute_ms) \
            <(strip_cols "$dir/out/faults.csv" wall_ms,wall_s,compute_ms) > "$dir/csv.diff"; then
        say "$1: merged CSV = unsharded CSV ($(($(wc -l < "$dir/out/faults.csv") - 1)) rows, wall-clock columns cut)"
    else
        echo "slurm test: $1: merged CSV differs from the unsharded run:" >&2; head -n 20 "$dir/csv.diff" >&2; status=1
    fi
    if diff <(strip_summary "$dir/whole/faults.txt") <(strip_summary "$dir/out/faults.txt") > "$dir/summary.diff"; then
        say "$1: merged summary = unsharded summary ($(wc -l < "$dir/out/faults.txt") lines, wall-clock figures cut)"
    else
        echo "slurm test: $1: merged summary differs from the unsharded run:" >&2; head -n 20 "$dir/summary.diff" >&2; status=1
    fi
    return $status
}
compare "array" || exit 1

# A task stopped part-way: shard 1 loses its last finished mission and its merged outputs are
# removed; it is submitted again alone (its count kept by RCAAPF_SHARD_COUNT), then the merge.
rows="$dir/out/faults-shard-1-of-$shards.rows.jsonl"
kept=$(($(wc -l < "$rows") - 1))
head -n "$kept" "$rows" > "$rows.part" && mv "$rows.part" "$rows"
rm -f "$dir/out/faults.csv" "$dir/out/faults.txt"
settings="ALL,RCAAPF_BIN=$bin,RCAAPF_CAMPAIGN=faults,RCAAPF_OUT=$dir/out,RCAAPF_SHARD_COUNT=$shards,RCAAPF_RUNS=$runs,RCAAPF_SEED=$seed"
task_job="$(sbatch --parsable --array=1 --cpus-per-task=1 --output="$dir/out/logs/resume-%A_%a.out" \
    --export="$settings" "$repo/deploy/slurm/campaign.sbatch")"
task_job="${task_job%%;*}"
merge_job="$(sbatch --parsable --dependency="afterok:$task_job" --output="$dir/out/logs/resume-merge-%j.out" \
    --export="$settings" "$repo/deploy/slurm/merge.sbatch")"
merge_job="${merge_job%%;*}"
wait_for 120 job_done "$merge_job" || fail "merge job $merge_job not done in 120 s: $(job_state "$merge_job")"
[ "$(job_state "$task_job")" = "COMPLETED " ] || fail "task job $task_job: $(job_state "$task_job")"
[ "$(job_state "$merge_job")" = "COMPLETED " ] || fail "merge job $merge_job: $(job_state "$merge_job")"
grep -q "^1 missions in " "$dir/out/logs/resume-${task_job}_1.out" \
    || fail "shard 1 submitted again did not fly exactly its 1 missing mission: $(grep ' missions in ' "$dir/out/logs/resume-${task_job}_1.out")"
say "shard 1 submitted again alone (job $task_job) flew its 1 missing mission; merged again (job $merge_job)"
compare "resumed" || exit 1
say "PASS"
