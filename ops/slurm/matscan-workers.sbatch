#!/bin/bash
# matscan workers as a Slurm array job: each array task is one worker with as
# many slots as the CPUs Slurm gives it (README "Running on many machines";
# the guide: ops/slurm/README.md).
#
#   export MATSCAN_COORDINATOR=tcp://10.0.0.5:5600
#   export MATSCAN_SERVER_KEY=$HOME/matscan/coordinator.pub   # the coordinator's public key
#   export MATSCAN_KEY=$HOME/matscan/worker.key               # allowed on the coordinator
#   sbatch --array=1-16 ops/slurm/matscan-workers.sbatch
#   scancel JOBID      (each worker hands its running tasks back, then exits)
#
# Workers are stateless: Slurm may start, preempt or end them at any time;
# the coordinator re-issues what a lost worker held. --signal sends SIGTERM
# two minutes before the time limit, so a worker hands back rather than dies.
#SBATCH --job-name=matscan-workers
#SBATCH --array=1-4
#SBATCH --cpus-per-task=2
#SBATCH --mem-per-cpu=2G
#SBATCH --time=12:00:00
#SBATCH --signal=B:TERM@120
#SBATCH --output=matscan-worker-%A_%a.log
#SBATCH --requeue
set -euo pipefail
: "${MATSCAN_COORDINATOR:?set MATSCAN_COORDINATOR to the coordinator, e.g. tcp://10.0.0.5:5600}"
worker=${MATSCAN_WORKER:-matscan-worker}
slots=${SLURM_CPUS_PER_TASK:-1}
cache=${TMPDIR:-/tmp}/matscan-worker-${SLURM_JOB_ID:-$$}
mkdir -p "$cache"
trap 'rm -rf "$cache"' EXIT
# Not exec: the shell keeps its EXIT trap; it forwards SIGTERM to the worker
# and waits for it to hand its tasks back. The trap is set before the worker
# starts, so a signal in between is not lost.
pid=""
trap '[ -n "$pid" ] && kill -TERM "$pid" 2>/dev/null' TERM INT
"$worker" --coordinator "$MATSCAN_COORDINATOR" --slots "$slots" --cache-mb "${MATSCAN_CACHE_MB:-4096}" \
  --cache-dir "$cache" --id "${SLURMD_NODENAME:-$(hostname)}:${SLURM_ARRAY_JOB_ID:-0}_${SLURM_ARRAY_TASK_ID:-0}" &
pid=$!
status=0
wait "$pid" || status=$?
# A signal interrupted the wait (status > 128): wait for the worker itself
# (bash remembers its status if it has already been reaped).
if [ "$status" -gt 128 ]; then
  status=0
  wait "$pid" || status=$?
fi
exit "$status"
