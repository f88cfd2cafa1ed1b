#!/usr/bin/env bash
# Submits an rcaapf campaign to Slurm: a job array of N shards (campaign.sbatch), then the merge
# (merge.sbatch) once every task of the array has succeeded (--dependency=afterok).
#
#   deploy/slurm/submit.sh --out DIR [--campaign faults|table1] [--shards N] [--runs R]
#                          [--seed S] [--bin PATH] [--cpus C] [--max-running M] [-- EXTRA_ARGS...]
#
#   --out DIR          shared output directory, seen by every node (created if missing)
#   --campaign KIND    faults or table1                                   (default: faults)
#   --shards N         tasks of the array, one shard each                 (default: 4)
#   --runs R, --seed S the campaign's --runs and --seed                   (default: the binary's)
#   --bin PATH         the rcaapf binary, on a path every node sees       (default: rcaapf on PATH)
#   --cpus C           CPUs per task, and rcaapf's worker threads         (default: 2)
#   --max-running M    at most M tasks at once (--array=0-(N-1)%M)        (default: no limit)
#   EXTRA_ARGS         passed on to `rcaapf campaign KIND` (e.g. --kinds offset,drift)
#
# Other sbatch options (partition, account, time limit) come from sbatch's own input variables,
# e.g. SBATCH_PARTITION, SBATCH_ACCOUNT, SBATCH_TIMELIMIT. Job logs go to DIR/logs/.
# Prints the two job ids as `array_job=ID` and `merge_job=ID`; the merged CSV is DIR/KIND.csv and
# its summary DIR/KIND.txt.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
campaign=faults shards=4 runs= seed= out= bin= cpus=2 max_running=
usage() { sed -n '2,20s/^# \{0,1\}//p' "${BASH_SOURCE[0]}"; exit "${1:-2}"; }
while [ $# -gt 0 ]; do
    case "$1" in
        --out) out="$2"; shift 2 ;;
        --campaign) campaign="$2"; shift 2 ;;
        --shards) shards="$2"; shift 2 ;;
        --runs) runs="$2"; shift 2 ;;
        --seed) seed="$2"; shift 2 ;;
        --bin) bin="$2"; shift 2 ;;
        --cpus) cpus="$2"; shift 2 ;;
        --max-running) max_running="$2"; shift 2 ;;
        -h|--help) usage 0 ;;
        --) shift; break ;;
        *) echo "submit.sh: unknown argument '$1'" >&2; usage ;;
    esac
done
[ -n "$out" ] || { echo "submit.sh: --out DIR is required" >&2; usage; }
case "$campaign" in faults|table1) ;; *) echo "submit.sh: --campaign is '$campaign'; allowed: faults, table1" >&2; exit 2 ;; esac
case "$shards" in ''|*[!0-9]*|0) echo "submit.sh: --shards is '$shards'; allowed: a whole number >= 1" >&2; exit 2 ;; esac
case "$cpus" in ''|*[!0-9]*|0) echo "submit.sh: --cpus is '$cpus'; allowed: a whole number >= 1" >&2; exit 2 ;; esac
for a in "$@"; do
    case "$a" in --csv*|--shard*) echo "submit.sh: '$a' is set by the job scripts; do not pass it" >&2; exit 2 ;; esac
done

if [ -z "$bin" ]; then bin="$(command -v rcaapf)" || { echo "submit.sh: no rcaapf on PATH; give --bin" >&2; exit 2; }; fi
bin="$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")"
[ -x "$bin" ] || { echo "submit.sh: $bin is not an executable" >&2; exit 2; }
mkdir -p "$out/logs"
out="$(cd "$out" && pwd)"

# --export values are comma-separated: the settings must not hold commas (EXTRA_ARGS may).
export_vars="ALL,RCAAPF_BIN=$bin,RCAAPF_CAMPAIGN=$campaign,RCAAPF_OUT=$out,RCAAPF_SHARD_COUNT=$shards"
[ -n "$runs" ] && export_vars+=",RCAAPF_RUNS=$runs"
[ -n "$seed" ] && export_vars+=",RCAAPF_SEED=$seed"

array="0-$((shards - 1))${max_running:+%$max_running}"
array_job="$(sbatch --parsable --array="$array" --cpus-per-task="$cpus" \
    --job-name="rcaapf-$campaign" --output="$out/logs/$campaign-%A_%a.out" \
    --export="$export_vars" "$here/campaign.sbatch" -- "$@")"
array_job="${array_job%%;*}"
merge_job="$(sbatch --parsable --dependency="afterok:$array_job" --kill-on-invalid-dep=yes \
    --job-name="rcaapf-$campaign-merge" --output="$out/logs/$campaign-merge-%j.out" \
    --export="$export_vars" "$here/merge.sbatch")"
merge_job="${merge_job%%;*}"

echo "array_job=$array_job"
echo "merge_job=$merge_job"
echo "rcaapf campaign $campaign: $shards shards (array $array) into $out; merge into $out/$campaign.csv after array job $array_job succeeds" >&2
