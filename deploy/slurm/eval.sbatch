#!/usr/bin/env bash
# One shard of a sharded fitam evaluation: array task I of an N-task array runs
# `fitam eval --shard I/N` into OUT/shards/shard-I-of-N.jsonl. submit.sh submits it as
#
#   sbatch --array=0-(N-1)%K eval.sbatch FITAM CONFIG N OUT [EVAL ARGS…]
#
# A finished shard exits at once and an unfinished one (a requeued or resubmitted task) keeps
# its trials, so resubmitting the array reruns only what did not finish. Edit the resources
# below for your cluster (or give sbatch options; they override these lines): a shard uses
# --cpus-per-task threads, and its memory grows with the world size (5 km worlds at the
# paper's scale, a rendering FITAM model) — add --mem or --partition as your site wants.
#SBATCH --job-name=fitam-eval
#SBATCH --cpus-per-task=2
#SBATCH --time=04:00:00
#SBATCH --requeue
set -euo pipefail
if [ $# -lt 4 ] || [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
  echo "usage: sbatch --array=0-(N-1) $0 FITAM CONFIG N OUT [EVAL ARGS…] (see submit.sh)" >&2
  exit 2
fi
fitam=$1 config=$2 shards=$3 out=$4
shift 4
echo "fitam eval shard $SLURM_ARRAY_TASK_ID/$shards on $(hostname), ${SLURM_CPUS_PER_TASK:-2} threads"
# The thread count changes no result (the shards' fingerprint leaves it out).
exec "$fitam" eval --config "$config" --shard "$SLURM_ARRAY_TASK_ID/$shards" \
  --threads "${SLURM_CPUS_PER_TASK:-2}" --out "$out/shards" "$@"
