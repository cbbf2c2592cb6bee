#!/usr/bin/env bash
# The evaluation of a fitam ablation: once every model task succeeded
# (--dependency=afterok:ARRAY), `fitam ablate` finds all the rows' models under OUT/rows/,
# evaluates every row on the same queries and writes Table II to OUT. submit-ablate.sh submits
# it as
#
#   sbatch --dependency=afterok:ARRAY ablate-eval.sbatch FITAM CONFIG OUT
#SBATCH --job-name=fitam-ablate-eval
#SBATCH --cpus-per-task=2
#SBATCH --time=08:00:00
set -euo pipefail
if [ $# -ne 3 ]; then
  echo "usage: sbatch $0 FITAM CONFIG OUT (see submit-ablate.sh)" >&2
  exit 2
fi
fitam=$1 config=$2 out=$3
exec "$fitam" ablate --config "$config" --out "$out"
