#!/usr/bin/env bash
# A study spread over a Slurm job array: task I runs every N-th point from the I-th
# (`study --shard I/N`) into OUT/shard_I; the merge step joins the shards into OUT/merged,
# the same study.csv, row for row, as one unsharded run.
#
#   jobid=$(sbatch --parsable --array=0-3 contrib/slurm/study.sbatch SPEC OUT 4)
#   sbatch --dependency=afterok:$jobid contrib/slurm/study.sbatch SPEC OUT 4 merge
#
# A task that is stopped and run again resumes from the points it had written. Run locally
# with SLURM_ARRAY_TASK_ID set to try one shard. INTERREFLECT names the binary.
#SBATCH --job-name=interreflect-study
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
set -euo pipefail

spec=${1:?usage: study.sbatch SPEC OUT SHARDS [merge]}
out=${2:?output directory}
shards=${3:?number of shards (the size of the array)}
step=${4:-shard}
binary=${INTERREFLECT:-interreflect}

mkdir -p "$out"
if [ "$step" = merge ]; then
    dirs=()
    for ((i = 0; i < shards; i++)); do dirs+=("$out/shard_$i"); done
    exec "$binary" study merge "${dirs[@]}" --out "$out/merged"
fi
task=${SLURM_ARRAY_TASK_ID:?SLURM_ARRAY_TASK_ID is not set (run under sbatch --array, or set it)}
exec "$binary" study "$spec" --shard "$task/$shards" --out "$out/shard_$task"
