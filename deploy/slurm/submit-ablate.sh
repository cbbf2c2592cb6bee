#!/usr/bin/env bash
# Submits a fitam ablation (Table II) to SLURM: a job array with one task per model, at most K
# running at once (ablate.sbatch), and the evaluation of every row once all succeeded
# (ablate-eval.sbatch).
#
#   deploy/slurm/submit-ablate.sh CONFIG K OUT
#
# CONFIG: an ablation config (`fitam ablate --print-config`). Models go to OUT/rows, Table II and
# the evaluation's reports to OUT, the jobs' logs to OUT/logs. Environment: FITAM, the fitam
# binary (default: `fitam` on PATH); FITAM_CPUS, CPUs per task (default 2); FITAM_SBATCH_ARGS,
# extra sbatch options for both jobs. Prints the array's and the evaluation's job ids. Running
# it again with the same arguments resubmits: trained models exit at once.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
usage() {
  sed -n '6,6p' "$0" | sed 's/^# *//' >&2
  exit 2
}
[ $# -eq 3 ] || usage
config=$1 running=$2 out=$3
[[ $running =~ ^[1-9][0-9]*$ ]] || { echo "submit-ablate.sh: K must be a positive integer, got '$running'" >&2; exit 2; }
[ -f "$config" ] || { echo "submit-ablate.sh: no config file $config" >&2; exit 2; }
fitam=$(command -v "${FITAM:-fitam}") \
  || { echo "submit-ablate.sh: no fitam binary '${FITAM:-fitam}' (set FITAM, e.g. FITAM=target/release/fitam)" >&2; exit 2; }
fitam=$(realpath "$fitam")
config=$(realpath "$config")
out=$(realpath -m "$out")
# A bad config fails here, naming the field, not in M queued tasks.
models=$("$fitam" --log-level warn ablate --config "$config" --count-models)
mkdir -p "$out/logs"
# shellcheck disable=SC2086 # FITAM_SBATCH_ARGS is a list of options
array=$(sbatch --parsable ${FITAM_SBATCH_ARGS:-} --array="0-$((models - 1))%$running" \
  --cpus-per-task="${FITAM_CPUS:-2}" --output="$out/logs/model-%a.out" \
  "$here/ablate.sbatch" "$fitam" "$config" "$out")
array=${array%%;*}
# shellcheck disable=SC2086
evaluation=$(sbatch --parsable ${FITAM_SBATCH_ARGS:-} --dependency="afterok:$array" \
  --kill-on-invalid-dep=yes --cpus-per-task="${FITAM_CPUS:-2}" --output="$out/logs/eval.out" \
  "$here/ablate-eval.sbatch" "$fitam" "$config" "$out")
evaluation=${evaluation%%;*}
echo "array $array ($models models, $running at once), evaluation $evaluation: Table II in $out"
