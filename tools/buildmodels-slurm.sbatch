#!/bin/bash
# The fitting half of `make models` as a Slurm array job: one task per shard, then one
# merge that depends on all of them (README, "Building the models in shards"). Every task
# reads the same collection and writes its shard beside the others on a shared file system;
# nothing else is shared, and a task that is re-run resumes from its own .partial file.
#
#   sbatch --array=0-63 tools/buildmodels-slurm.sbatch          # 64 fitting tasks
#   sbatch --dependency=afterok:JOBID --export=ALL,MERGE=1 \
#          tools/buildmodels-slurm.sbatch                        # then the merge, once
#
# Settings (environment): COLLECTION (the collection folder, default build/collection),
# SHARDS (default: the array's size), SEED (2018), OUT (models/clusters.db), WORK (where the
# shard files go, default build/shards). Every task and the merge must see the same values.
#SBATCH --job-name=scanparse-buildmodels
#SBATCH --cpus-per-task=8
#SBATCH --mem=4G
#SBATCH --time=04:00:00
#SBATCH --output=build/shards/slurm-%A_%a.out
set -euo pipefail
COLLECTION=${COLLECTION:-build/collection}
SEED=${SEED:-2018}
OUT=${OUT:-models/clusters.db}
WORK=${WORK:-build/shards}
SHARDS=${SHARDS:-${SLURM_ARRAY_TASK_COUNT:-1}}
BUILDMODELS=${BUILDMODELS:-build/tools/buildmodels}
mkdir -p "$WORK"
export OMP_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
if [ "${MERGE:-0}" = 1 ]; then
    shards=()
    for ((i = 0; i < SHARDS; i++)); do shards+=("$WORK/clusters.$i-of-$SHARDS.db"); done
    exec "$BUILDMODELS" --collection "$COLLECTION" --seed "$SEED" --out "$OUT" \
        --merge "${shards[@]}"
fi
I=${SLURM_ARRAY_TASK_ID:?run as an array job (sbatch --array=0-N), or with MERGE=1}
exec "$BUILDMODELS" --collection "$COLLECTION" --seed "$SEED" --shard "$I/$SHARDS" \
    --out "$WORK/clusters.$I-of-$SHARDS.db"
