#!/usr/bin/env bash
# One model of a fitam ablation (Table II): array task I of an M-task array runs
# `fitam ablate --train-model I` into OUT/rows/. submit-ablate.sh submits it as
#
#   sbatch --array=0-(M-1)%K ablate.sbatch FITAM CONFIG OUT
#
# with M from `fitam ablate --config CONFIG --count-models`. A model already trained with the
# same row (its row.json matches) exits at once, so resubmitting the array trains only what did
# not finish. Training uses --cpus-per-task threads; edit the resources below for your cluster
# (or give sbatch options; they override these lines).
#SBATCH --job-name=fitam-ablate
#SBATCH --cpus-per-task=2
#SBATCH --time=04:00:00
#SBATCH --requeue
set -euo pipefail
if [ $# -ne 3 ] || [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
  echo "usage: sbatch --array=0-(M-1) $0 FITAM CONFIG OUT (see submit-ablate.sh)" >&2
  exit 2
fi
fitam=$1 config=$2 out=$3
echo "fitam ablate model $SLURM_ARRAY_TASK_ID on $(hostname), ${SLURM_CPUS_PER_TASK:-2} threads"
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-2}
exec "$fitam" ablate --config "$config" --train-model "$SLURM_ARRAY_TASK_ID" --out "$out"
