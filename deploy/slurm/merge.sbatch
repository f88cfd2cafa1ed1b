#!/usr/bin/env bash
# Joins the shards of an rcaapf campaign into the whole campaign's CSV and summary.
#
#   sbatch --dependency=afterok:ARRAY_JOB_ID deploy/slurm/merge.sbatch
#
# Settings, from the environment (sbatch --export=ALL,NAME=VALUE,...):
#   RCAAPF_BIN        the rcaapf binary                          (default: rcaapf on PATH)
#   RCAAPF_CAMPAIGN   faults | table1                            (default: faults)
#   RCAAPF_OUT        the shards' shared output directory        (required)
#   RCAAPF_MERGED     the whole campaign's CSV                   (default: RCAAPF_OUT/CAMPAIGN.csv)
#   RCAAPF_SUMMARY    the summary the merge prints               (default: RCAAPF_MERGED with .txt)
# The merge refuses, and writes nothing, when a shard is missing, unfinished or of another
# campaign, binary version, seed or settings; its message names the shard's manifest.
#SBATCH --job-name=rcaapf-merge
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --output=rcaapf-merge-%j.out
set -euo pipefail

bin="${RCAAPF_BIN:-rcaapf}"
campaign="${RCAAPF_CAMPAIGN:-faults}"
out="${RCAAPF_OUT:?set RCAAPF_OUT to the shard output directory}"
merged="${RCAAPF_MERGED:-$out/$campaign.csv}"
summary="${RCAAPF_SUMMARY:-${merged%.csv}.txt}"

# Only this campaign's shards: a directory input would also take every other manifest in it.
shopt -s nullglob
manifests=("$out/$campaign"-shard-*-of-*.manifest.json)
if [ ${#manifests[@]} -eq 0 ]; then
    echo "merge.sbatch: no $campaign shard manifests in $out" >&2
    exit 1
fi
"$bin" campaign merge "${manifests[@]}" --csv "$merged" > "$summary.part"
mv "$summary.part" "$summary"
cat "$summary"
echo "merged ${#manifests[@]} shards: $merged, summary $summary"
