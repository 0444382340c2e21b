#!/bin/bash
# Grade a class across a Slurm cluster: a job array whose task K grades shard K of N with
# `python -m graders grade-dir CLASS --shard K/N` (graders/instructor/shards.py), each on its
# own node, no queue but Slurm's. When every task is done, join the shards:
#
#   COURSE=/shared/course CLASS=/shared/class OUT=/shared/results \
#       sbatch graders/instructor/cluster/grade-shards.sbatch [--roster roster.csv ...]
#   /shared/course/.venv/bin/python -m graders merge /shared/results/shard-*-of-3.json \
#       --json /shared/results/class.json [--lms canvas]
#
# (or submit the merge with `sbatch --dependency=afterok:JOBID`). The array must be 1-N with
# N the shard count (edit both numbers of --array together); the shard index is the task id.
# Arguments after the script are passed to grade-dir (--roster FILE, --timeout S, ...).
# COURSE: the course checkout with its .venv (the graders grade with its exercises and key);
# CLASS: the class folder, one sub-folder per learner; OUT: a folder every node can write.
#SBATCH --job-name=z2r-grade-shard
#SBATCH --array=1-3
#SBATCH --cpus-per-task=2
#SBATCH --mem=8G
#SBATCH --time=02:00:00
#SBATCH --output=z2r-grade-%A_%a.out
set -euo pipefail

: "${COURSE:?set COURSE to the course checkout (with its .venv)}"
: "${CLASS:?set CLASS to the class folder}"
: "${OUT:?set OUT to a folder every node can write the shards results to}"
K="${SLURM_ARRAY_TASK_ID:?submit this script with sbatch: it runs as a job array task}"
N="${SLURM_ARRAY_TASK_COUNT:?submit this script with sbatch: it runs as a job array task}"
# the shards are 1..N: an array of another range would grade some folders twice or never
if [ "${SLURM_ARRAY_TASK_MIN:-1}" != 1 ] || [ "${SLURM_ARRAY_TASK_MAX:-$N}" != "$N" ]; then
    echo "error: submit the array as --array=1-N (got ${SLURM_ARRAY_TASK_MIN:-}-${SLURM_ARRAY_TASK_MAX:-})" >&2
    exit 2
fi
PYTHON="${PYTHON:-$COURSE/.venv/bin/python}"
mkdir -p "$OUT"
# run from the course checkout, never from the class folder (python -m would import from it);
# --resume: a requeued task goes on from its shard's journal (a first run starts one)
cd "$COURSE"
exec "$PYTHON" -m graders grade-dir "$CLASS" --shard "$K/$N" --resume \
    --json "$OUT/shard-$K-of-$N.json" --workers "${SLURM_CPUS_PER_TASK:-1}" "$@"
