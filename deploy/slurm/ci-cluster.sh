#!/usr/bin/env bash
# CI: a one-node SLURM cluster runs the tiny sharded evaluation ci-eval.json through submit.sh
# (3 shards, 2 at once, then the merge job); its reports must equal a local unsharded run's
# byte for byte. Then the tiny ablation ci-ablate.json through submit-ablate.sh (a task per
# model, then the evaluation); its Table II and trials must equal a local run's. Installs Debian's munge and SLURM where missing, then starts munged, slurmctld
# and slurmd by hand (no systemd, no slurmdbd) in a network namespace of their own whose only
# interface is the loopback: controller and node on 127.0.0.1, nothing leaves the machine and
# nothing reaches the daemons from outside. Their key, socket and state live in a fresh
# /tmp/fitam-slurm.* folder; jobs are cancelled and daemons stopped on exit. Fails after
# FITAM_CI_SLURM_TIMEOUT seconds (default 300), printing the daemons' and the jobs' logs.
#
#   deploy/slurm/ci-cluster.sh [FITAM]      (default: $CARGO_TARGET_DIR/debug/fitam, built first)
set -euo pipefail
cd "$(dirname "$0")/../.."
limit=${FITAM_CI_SLURM_TIMEOUT:-300}
deadline=$((SECONDS + limit))
left() { echo $((deadline - SECONDS > 1 ? deadline - SECONDS : 1)); }

if [ "${1:-}" != --in-netns ]; then
  if [ $# -ge 1 ]; then
    fitam=$(realpath "$1")
  else
    cargo build --quiet --bin fitam
    fitam=$(realpath "${CARGO_TARGET_DIR:-target}/debug/fitam")
  fi
  if ! command -v munged >/dev/null || ! command -v slurmctld >/dev/null \
    || ! command -v slurmd >/dev/null || ! command -v sbatch >/dev/null; then
    timeout "$(left)" apt-get update -qq
    DEBIAN_FRONTEND=noninteractive timeout "$(left)" apt-get install -y -qq \
      --no-install-recommends munge slurmctld slurmd slurm-client >/dev/null
  fi
  FITAM_CI_SLURM_TIMEOUT=$(left) exec unshare --net --fork --kill-child -- "$0" --in-netns "$fitam"
fi
fitam=$2
ip link set lo up
# getaddrinfo(AI_ADDRCONFIG), with which SLURM resolves its listening address, finds IPv4 only
# where an address outside 127/8 is configured: one on the loopback device itself.
ip addr add 10.254.254.1/32 dev lo

work=$(mktemp -d /tmp/fitam-slurm.XXXXXX)
pids=()
ok=0
job_ids=()
cleanup() {
  local rc=$?
  # Jobs first: slurmstepd outlives slurmd, and a job left running would go on without it.
  if [ ${#job_ids[@]} -gt 0 ]; then
    timeout 5 scancel "${job_ids[@]}" 2>/dev/null || true
    for _ in $(seq 20); do
      [ -z "$(timeout 2 squeue -h -j "$(IFS=,; echo "${job_ids[*]}")" 2>/dev/null)" ] && break
      sleep 0.5
    done
  fi
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  for pid in "${pids[@]}"; do wait "$pid" 2>/dev/null || true; done
  if [ "$ok" = 1 ]; then
    rm -rf "$work"
  else
    for f in "$work"/munged.out "$work"/slurmctld.out "$work"/slurmd.out "$work"/run/logs/*.out; do
      [ -f "$f" ] && { echo "----- $f"; tail -40 "$f"; }
    done
    echo "slurm CI failed (rc=$rc); its files are in $work"
  fi
}
trap cleanup EXIT

# Waits for `$2` (a command) while daemon `$1` (a pid) lives and time is left.
await() {
  local pid=$1 what=$3
  until eval "$2"; do
    kill -0 "$pid" 2>/dev/null || { echo "$what: its daemon exited"; exit 1; }
    [ "$SECONDS" -lt "$deadline" ] || { echo "$what: timed out"; exit 1; }
    sleep 0.5
  done
}

# munged: own key, socket and pid file; the socket's folders must be searchable by all.
chmod 711 "$work"
mkdir -m 755 "$work/munge" "$work/state" "$work/spool"
dd if=/dev/urandom of="$work/munge/munge.key" bs=1024 count=1 status=none
chmod 600 "$work/munge/munge.key"
sock=$work/munge/munge.sock
munged -F --key-file="$work/munge/munge.key" --socket="$sock" --pid-file="$work/munge/munged.pid" \
  --seed-file="$work/munge/munged.seed" >"$work/munged.out" 2>&1 &
pids+=($!)

# SLURM's own ports: this namespace's loopback is the cluster's alone.
ctld_port=6817 slurmd_port=6818
# The node as slurmd sees it (CPUs, sockets, cores, memory), so it is not drained for a mismatch.
node=$(slurmd -C | head -1 | sed 's/^NodeName=[^ ]* //')
host=$(hostname -s)
export SLURM_CONF=$work/slurm.conf
cat >"$SLURM_CONF" <<CONF
ClusterName=fitamci
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$sock
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
MailProg=/bin/true
ReturnToService=2
NodeName=ci NodeHostname=$host NodeAddr=127.0.0.1 $node State=UNKNOWN
PartitionName=ci Nodes=ci Default=YES MaxTime=INFINITE State=UP
CONF

# shellcheck disable=SC2016 # await evaluates its condition each time
await "${pids[0]}" '[ -S "$sock" ]' "munged creating $sock"
slurmctld -D -f "$SLURM_CONF" >"$work/slurmctld.out" 2>&1 &
pids+=($!)
await $! "timeout 5 scontrol ping 2>/dev/null | grep -q 'is UP'" "slurmctld coming up"
slurmd -D -N ci -f "$SLURM_CONF" >"$work/slurmd.out" 2>&1 &
pids+=($!)
# shellcheck disable=SC2016
await $! '[ "$(timeout 5 sinfo -h -n ci -o %T 2>/dev/null)" = idle ]' "the node becoming idle"
echo "one-node SLURM up on 127.0.0.1 in its own network namespace (slurmctld :$ctld_port, slurmd :$slurmd_port; $node)"

# Waits until job array $1 and its dependent job $2 have left the queue; $2 must have completed.
finished() {
  while [ -n "$(timeout 5 squeue -h -j "$1,$2" 2>/dev/null)" ]; do
    [ "$SECONDS" -lt "$deadline" ] || { echo "jobs $1, $2 did not finish before the deadline (FITAM_CI_SLURM_TIMEOUT)"; timeout 5 squeue || true; exit 1; }
    sleep 1
  done
  local state
  state=$(timeout 5 scontrol show job "$2" | grep -o 'JobState=[A-Z_]*' || true)
  [ "$state" = JobState=COMPLETED ] || { echo "$3 $2: ${state:-gone}"; exit 1; }
}

# 3 shards, 2 at once, 1 CPU each (the node's 2 CPUs), then the merge.
config=deploy/slurm/ci-eval.json
submitted=$(FITAM=$fitam FITAM_CPUS=1 timeout "$(left)" deploy/slurm/submit.sh "$config" 3 2 "$work/run")
echo "$submitted"
array=$(sed -E 's/^array ([0-9]+).*/\1/' <<<"$submitted")
merge=$(sed -E 's/.*merge ([0-9]+):.*/\1/' <<<"$submitted")
job_ids=("$array" "$merge")

# The local unsharded run, while the cluster works.
timeout "$(left)" "$fitam" --log-level warn eval --config "$config" --out "$work/local" >/dev/null

finished "$array" "$merge" "merge job"
for f in trials.jsonl trials.csv summary.json table.md scatter.png paths.png; do
  cmp "$work/local/$f" "$work/run/$f"
done
echo "SLURM array $array (3 shards) + merge $merge: reports identical to the unsharded run"
cat "$work/run/table.md"

# The ablation: an array task per model (3 tiny models, 2 at once), then the evaluation of every
# row; Table II and the trials must equal a local run's.
config=deploy/slurm/ci-ablate.json
submitted=$(FITAM=$fitam FITAM_CPUS=1 timeout "$(left)" deploy/slurm/submit-ablate.sh "$config" 2 "$work/ablate")
echo "$submitted"
array=$(sed -E 's/^array ([0-9]+).*/\1/' <<<"$submitted")
evaluation=$(sed -E 's/.*evaluation ([0-9]+):.*/\1/' <<<"$submitted")
job_ids=("$array" "$evaluation")
timeout "$(left)" "$fitam" --log-level warn ablate --config "$config" --out "$work/ablate-local" >/dev/null
finished "$array" "$evaluation" "ablation evaluation job"
grep -q "3 found" "$work/ablate/logs/eval.out" || { echo "the evaluation job trained models itself:"; tail -3 "$work/ablate/logs/eval.out"; exit 1; }
for f in table-ii.md eval/trials.jsonl; do
  cmp "$work/ablate-local/$f" "$work/ablate/$f"
done
echo "SLURM array $array (3 models) + evaluation $evaluation: Table II identical to the local run"
ok=1
