#!/usr/bin/env bash
# One shard of an rcaapf campaign per task of a Slurm job array.
#
#   sbatch --array=0-$((N-1)) deploy/slurm/campaign.sbatch [-- EXTRA_ARGS...]
#
# Task K of the array flies shard K of N into the shared directory RCAAPF_OUT
# (RCAAPF_OUT/CAMPAIGN-shard-K-of-N.csv and its .manifest.json and .rows.jsonl). The array must
# start at 0 and end at N-1. deploy/slurm/submit.sh submits it together with the merge job.
#
# Settings, from the environment (sbatch --export=ALL,NAME=VALUE,...):
#   RCAAPF_BIN          the rcaapf binary, on a path every node sees     (default: rcaapf on PATH)
#   RCAAPF_CAMPAIGN     faults | table1                                  (default: faults)
#   RCAAPF_RUNS         --runs                                           (default: the binary's)
#   RCAAPF_SEED         --seed                                           (default: the binary's)
#   RCAAPF_OUT          shared output directory                          (required)
#   RCAAPF_SHARD_COUNT  N; keeps a task's place when it is submitted again alone
#                       (sbatch --array=5 has a count of 1)              (default: the array's count)
# Arguments given to the script are passed on to `rcaapf campaign CAMPAIGN` (e.g. --kinds offset,drift
# or --no-recovery-too); every shard and the merge must see the same ones.
#
# rcaapf's worker threads follow the task's CPUs (RAYON_NUM_THREADS = SLURM_CPUS_PER_TASK).
# A task stopped part-way (preempted, out of time) resumes when submitted again: it flies only
# the jobs its files lack.
#SBATCH --job-name=rcaapf-campaign
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=2
#SBATCH --output=rcaapf-campaign-%A_%a.out
set -euo pipefail

bin="${RCAAPF_BIN:-rcaapf}"
campaign="${RCAAPF_CAMPAIGN:-faults}"
out="${RCAAPF_OUT:?set RCAAPF_OUT to the shared output directory}"

case "$campaign" in
    faults|table1) ;;
    *) echo "campaign.sbatch: RCAAPF_CAMPAIGN is '$campaign'; allowed: faults, table1" >&2; exit 2 ;;
esac
if [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
    echo "campaign.sbatch: SLURM_ARRAY_TASK_ID is unset; submit with sbatch --array=0-(N-1)" >&2
    exit 2
fi

args=(campaign "$campaign" --quiet --csv "$out/")
[ -n "${RCAAPF_RUNS:-}" ] && args+=(--runs "$RCAAPF_RUNS")
[ -n "${RCAAPF_SEED:-}" ] && args+=(--seed "$RCAAPF_SEED")
[ "${1:-}" = "--" ] && shift
args+=("$@")

if [ -n "${SLURM_CPUS_PER_TASK:-}" ] && [ -z "${RAYON_NUM_THREADS:-}" ]; then
    export RAYON_NUM_THREADS="$SLURM_CPUS_PER_TASK"
fi

mkdir -p "$out"
echo "rcaapf campaign $campaign: task ${SLURM_ARRAY_TASK_ID} of ${RCAAPF_SHARD_COUNT:-${SLURM_ARRAY_TASK_COUNT:-?}} on $(hostname)"
# The shard (K, N) comes from SLURM_ARRAY_TASK_ID and RCAAPF_SHARD_COUNT or SLURM_ARRAY_TASK_COUNT.
exec "$bin" "${args[@]}"
