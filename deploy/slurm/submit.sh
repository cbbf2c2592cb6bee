#!/usr/bin/env bash
# Submits a sharded fitam evaluation to SLURM: a job array of N shard tasks, at most K running
# at once (eval.sbatch), and a merge job that runs once every task succeeded (merge.sbatch).
#
#   deploy/slurm/submit.sh CONFIG N K OUT [EVAL ARGS…]
#
# CONFIG: an evaluation config (`fitam eval-config`); EVAL ARGS go to each shard's `fitam eval`
# (e.g. --model DIR). Shard files go to OUT/shards, the reports to OUT, the jobs' logs to
# OUT/logs. Environment: FITAM, the fitam binary (default: `fitam` on PATH); FITAM_CPUS, CPUs
# (threads) per shard (default 2); FITAM_SBATCH_ARGS, extra sbatch options for both jobs
# (e.g. "--partition=cpu --account=lab"). Prints the array's and the merge's job ids. Running it
# again with the same arguments resubmits: finished shards exit at once.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
usage() {
  sed -n '4,5p' "$0" | sed 's/^# *//' >&2
  exit 2
}
[ $# -ge 4 ] || usage
config=$1 shards=$2 running=$3 out=$4
shift 4
for v in "$shards" "$running"; do
  [[ $v =~ ^[1-9][0-9]*$ ]] || { echo "submit.sh: N and K must be positive integers, got '$v'" >&2; exit 2; }
done
[ -f "$config" ] || { echo "submit.sh: no config file $config" >&2; exit 2; }
fitam=$(command -v "${FITAM:-fitam}") \
  || { echo "submit.sh: no fitam binary '${FITAM:-fitam}' (set FITAM, e.g. FITAM=target/release/fitam)" >&2; exit 2; }
fitam=$(realpath "$fitam")
config=$(realpath "$config")
out=$(realpath -m "$out")
# A bad config fails here, naming the field, not in N queued tasks.
"$fitam" --log-level warn check-config --kind eval "$config" >/dev/null
mkdir -p "$out/shards" "$out/logs"
# shellcheck disable=SC2086 # FITAM_SBATCH_ARGS is a list of options
array=$(sbatch --parsable ${FITAM_SBATCH_ARGS:-} --array="0-$((shards - 1))%$running" \
  --cpus-per-task="${FITAM_CPUS:-2}" --output="$out/logs/shard-%a.out" \
  "$here/eval.sbatch" "$fitam" "$config" "$shards" "$out" "$@")
array=${array%%;*}
# shellcheck disable=SC2086
merge=$(sbatch --parsable ${FITAM_SBATCH_ARGS:-} --dependency="afterok:$array" \
  --kill-on-invalid-dep=yes --output="$out/logs/merge.out" \
  "$here/merge.sbatch" "$fitam" "$out")
merge=${merge%%;*}
echo "array $array ($shards shards, $running at once), merge $merge: reports in $out"
