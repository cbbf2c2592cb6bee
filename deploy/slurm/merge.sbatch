#!/usr/bin/env bash
# The merge of a sharded fitam evaluation: once every array task succeeded
# (--dependency=afterok:ARRAY), `fitam eval merge` writes OUT's reports from OUT/shards, byte
# for byte those of an unsharded run. submit.sh submits it as
#
#   sbatch --dependency=afterok:ARRAY merge.sbatch FITAM OUT
#
# One CPU; it generates world 0 again for paths.png.
#SBATCH --job-name=fitam-eval-merge
#SBATCH --cpus-per-task=1
#SBATCH --time=01:00:00
set -euo pipefail
if [ $# -ne 2 ]; then
  echo "usage: sbatch $0 FITAM OUT (see submit.sh)" >&2
  exit 2
fi
fitam=$1 out=$2
exec "$fitam" eval merge "$out/shards" --out "$out"
