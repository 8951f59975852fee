#!/usr/bin/env bash
# The worker array job (ops/slurm/matscan-workers.sbatch) under a real Slurm:
# a single-node Slurm of Debian's slurm-wlm started here, in a temporary
# directory (its own munged with its own key and socket, its own slurm.conf,
# free ports; nothing of /etc/slurm or /etc/munge is read or written), a real
# matscan-coordinator with CURVE keys, the array submitted with sbatch, a batch
# of two objects captured on the simulated rig submitted with `matscan submit`
# and run to the end by the array's workers, then the array cancelled:
#   - every array task's worker joins as NODE:JOB_TASK with one slot;
#   - every object is DONE, every task DONE at its first attempt, and the
#     workers' own counts of the tasks they ran add up to them: every task ran
#     on a worker Slurm started;
#   - SIGTERM to one array task's batch shell only (what --signal=B:TERM@120
#     sends before the time limit) ends it COMPLETED, exit 0; scancel ends
#     the others CANCELLED; each worker hands back and says DISCONNECT (the
#     coordinator counts workers_disconnected, not workers_lost) and its
#     cache is removed.
# Slurm's daemons are stopped by their pids on every exit path, after any job
# left is cancelled.
# usage: slurm_test.sh SOURCE_DIR COORDINATOR WORKER RIG_SIM RIG_AGENT MATSCAN
# Exit 0 pass, 1 fail, 77 skipped (Slurm cannot start here: not root, a
# package missing, or a daemon refuses to run).
set -euo pipefail
src=$1 coordinator=$2 worker=$3 sim=$4 agent=$5 matscan=$6
source "$(dirname "$0")/lib.sh"
script=$src/ops/slurm/matscan-workers.sbatch
t0=$SECONDS

[ "$(id -u)" -eq 0 ] || skip "not root (slurmd runs a job as its user only as root; CI runs as root)"
for tool in mungekey munged slurmctld slurmd sbatch squeue sinfo scancel scontrol python3; do
  command -v "$tool" >/dev/null || skip "no $tool (ops/setup installs Debian's slurm-wlm and munge)"
done

ops_init matscan_slurm
# munged refuses a socket whose directories are not searchable by everyone.
chmod 711 "$tmp"
mkdir -m 755 "$tmp/munge"
mkdir -p "$tmp/slurm/state" "$tmp/slurm/spool" "$tmp/jobs" "$tmp/jobtmp" "$tmp/keys" "$tmp/data" "$tmp/caps"
export SLURM_CONF=$tmp/slurm/slurm.conf
munged_pid="" slurmctld_pid="" slurmd_pid="" job=""

# Every job of this Slurm cancelled, then the daemons stopped by their pids.
ops_before_cleanup() {
  local p parent _
  if [ -n "$slurmctld_pid" ] && kill -0 "$slurmctld_pid" 2>/dev/null; then
    scancel --quiet --user=root 2>/dev/null || true
    for _ in $(seq 150); do [ -z "$(squeue -h 2>/dev/null)" ] && break; sleep 0.2; done
  fi
  # A step slurmd could not end (slurmstepd runs in a session of its own):
  # its processes and their slurmstepd, as this node's steps list them.
  if [ -n "$slurmd_pid" ]; then
    for p in $(scontrol listpids 2>/dev/null | awk 'NR > 1 && $1 ~ /^[0-9]+$/ {print $1}'); do
      parent=$(ps -o ppid= -p "$p" 2>/dev/null | tr -d ' ')
      if [ -n "$parent" ] && [ "$(ps -o comm= -p "$parent" 2>/dev/null)" = slurmstepd ]; then
        kill -KILL "$parent" 2>/dev/null || true
      fi
      kill -KILL "$p" 2>/dev/null || true
    done
  fi
  for p in "$slurmd_pid" "$slurmctld_pid" "$munged_pid" "$coordinator_pid"; do
    [ -n "$p" ] || continue
    kill -TERM "$p" 2>/dev/null || continue
    for _ in $(seq 100); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$p" 2>/dev/null || true
    wait "$p" 2>/dev/null || true
  done
}

logs() {
  local f
  for f in "$tmp"/munged.log "$tmp"/slurm/*.out "$tmp"/slurm/*.log "$tmp"/jobs/*.log "$tmp"/coordinator.log; do
    [ -f "$f" ] && { echo "--- $f"; tail -20 "$f"; }
  done
  return 0
}
fail_logs() { logs >&2; fail "$@"; }
# A daemon that exits at its start: this machine does not let Slurm run.
refused() {
  local f
  for f in "${@:2}"; do [ -f "$f" ] && { echo "--- $f"; tail -20 "$f"; }; done
  skip "$1 exited at its start (its log above)"
}

# --- munge: a key of our own, a daemon on our own socket.
mungekey --create --keyfile="$tmp/munge/munge.key" 2>"$tmp/mungekey.log" ||
  skip "mungekey cannot create a key: $(cat "$tmp/mungekey.log")"
start "$tmp/munged.log" munged --foreground --socket="$tmp/munge/munge.socket" \
  --key-file="$tmp/munge/munge.key" --pid-file="$tmp/munge/munged.pid" --log-file="$tmp/munge/munged.file.log" \
  --seed-file="$tmp/munge/munged.seed"
munged_pid=$started
for _ in $(seq 100); do
  [ -S "$tmp/munge/munge.socket" ] && break
  kill -0 "$munged_pid" 2>/dev/null || refused munged "$tmp/munged.log"
  sleep 0.1
done
[ -S "$tmp/munge/munge.socket" ] || refused munged "$tmp/munged.log"

# --- slurm.conf: this node as slurmd sees it, free ports, state in $tmp.
node_line=$(slurmd -C 2>&1 | head -1) || true  # NodeName=vm CPUs=2 Boards=1 ... RealMemory=24104
node=$(sed -n 's/^NodeName=\([^ ]*\).*/\1/p' <<< "$node_line")
cpus=$(sed -n 's/.* CPUs=\([0-9]*\).*/\1/p' <<< "$node_line")
memory=$(sed -n 's/.* RealMemory=\([0-9]*\).*/\1/p' <<< "$node_line")
[ -n "$node" ] && [ -n "$cpus" ] && [ -n "$memory" ] || skip "slurmd -C gave no node line: $node_line"
read -r ctld_port slurmd_port < <(python3 -c '
import socket
a, b = socket.socket(), socket.socket()
a.bind(("127.0.0.1", 0)); b.bind(("127.0.0.1", 0))
print(a.getsockname()[1], b.getsockname()[1])')
: > "$tmp/slurm/plugstack.conf"
cat > "$SLURM_CONF" <<EOF
ClusterName=matscantest
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$slurmd_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$tmp/munge/munge.socket
StateSaveLocation=$tmp/slurm/state
SlurmdSpoolDir=$tmp/slurm/spool
SlurmctldPidFile=$tmp/slurm/slurmctld.pid
SlurmdPidFile=$tmp/slurm/slurmd.pid
SlurmctldLogFile=$tmp/slurm/slurmctld.log
SlurmdLogFile=$tmp/slurm/slurmd.log
PlugStackConfig=$tmp/slurm/plugstack.conf
MailProg=/bin/true
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SwitchType=switch/none
MpiDefault=none
ReturnToService=2
SchedulerType=sched/builtin
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
KillWait=30
$node_line NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=matscan Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
start "$tmp/slurm/slurmctld.out" slurmctld -D
slurmctld_pid=$started
start "$tmp/slurm/slurmd.out" slurmd -D
slurmd_pid=$started
state=""
for _ in $(seq 300); do
  kill -0 "$slurmctld_pid" 2>/dev/null || refused slurmctld "$tmp"/slurm/slurmctld.{out,log}
  kill -0 "$slurmd_pid" 2>/dev/null || refused slurmd "$tmp"/slurm/slurmd.{out,log}
  state=$(sinfo -h -n "$node" -o %t 2>/dev/null || true)
  [ "$state" = idle ] && break
  sleep 0.2
done
[ "$state" = idle ] || fail_logs "node $node is '$state', not idle, after 60 s: $(scontrol show node "$node" 2>&1 | grep -E 'State|Reason')"
t_slurm=$SECONDS
echo "slurm: node $node ($cpus CPUs) idle, $((t_slurm - t0)) s"

# --- the coordinator, CURVE only: one key for every array task, one for us.
quiet() { "$@" > "$tmp/quiet.log" 2>&1 || fail "$(basename "$1") $2 $3: $(cat "$tmp/quiet.log")"; }
quiet "$matscan" train import --default --db "$tmp/data/matscan.db"
quiet "$matscan" keys generate --data "$tmp/data"
for k in worker operator; do
  quiet "$matscan" keys generate --out "$tmp/keys/$k"
  quiet "$matscan" keys allow --data "$tmp/data" --pub "$tmp/keys/$k.pub" --name "slurm-test-$k"
done
# A worker is lost only after 30 s of silence (not 3): on a loaded machine no
# heartbeat is late enough to re-issue a task, so every task runs once and a
# worker GONE after scancel is one that said DISCONNECT.
start_coordinator "$coordinator" "$tmp/data" --curve --liveness 30
op=(--server-key "$tmp/data/keys/coordinator.pub" --key "$tmp/keys/operator.key")

# --- two objects captured on the simulated rig, in parallel with the array's start.
printf 'angles_deg: [0, 90, 180, 270]\nlights { light: 1 level: 1000 }\nlights { light: 4 level: 1000 }\n' \
  > "$tmp/plan.txtpb"
objects=(orange mug)
sims=()
for o in "${objects[@]}"; do
  start "$tmp/$o.sim.log" "$sim" --scene "$src/rig_agent/sim/scenes/$o.txtpb" --size 160x120 --time-scale 0.005 \
    --write-calibration "$tmp/$o.cal.txtpb"
  sims+=("$started")
done

# --- the array: one worker per CPU of the node, one slot each.
tasks=$((cpus < 2 ? cpus : 2))
mem=()
# The script asks 2G per CPU; a smaller node gets what it has.
[ "$memory" -ge 4096 ] || mem=(--mem-per-cpu=$((memory / 2))M)
job=$(env TMPDIR="$tmp/jobtmp" MATSCAN_COORDINATOR="$endpoint" MATSCAN_SERVER_KEY="$tmp/data/keys/coordinator.pub" \
  MATSCAN_KEY="$tmp/keys/worker.key" MATSCAN_WORKER="$worker" MATSCAN_CACHE_MB=64 \
  sbatch --parsable --chdir="$tmp/jobs" --array=1-$tasks --cpus-per-task=1 "${mem[@]}" "$script" 2>"$tmp/sbatch.err") ||
  fail_logs "sbatch refused the array: $job $(cat "$tmp/sbatch.err")"
job=${job%%;*}
# Warnings go to stderr (kept apart): stdout is the job id alone.
[[ "$job" =~ ^[0-9]+$ ]] || fail_logs "sbatch printed '$job', not a job id ($(cat "$tmp/sbatch.err"))"
echo "slurm: submitted array job $job (--array=1-$tasks --cpus-per-task=1)"

for o in "${objects[@]}"; do
  for _ in $(seq 300); do
    grep -q "^camera " "$tmp/$o.sim.log" && grep -q "^modbus " "$tmp/$o.sim.log" && break
    sleep 0.1
  done
  grep -q "^camera " "$tmp/$o.sim.log" || fail_logs "the simulated rig of $o did not start: $(tail -5 "$tmp/$o.sim.log")"
done
agents=()
for o in "${objects[@]}"; do
  start "$tmp/$o.agent.log" "$agent" --rig "$(sed -n 's/^modbus //p' "$tmp/$o.sim.log")" \
    --camera "$(sed -n 's/^camera //p' "$tmp/$o.sim.log")" --plan "$tmp/plan.txtpb" \
    --calibration "$tmp/$o.cal.txtpb" --object "$o" --out "$tmp/caps/$o" --spool "$tmp/spool-$o"
  agents+=("$started")
done
for i in "${!objects[@]}"; do
  for _ in $(seq 900); do kill -0 "${agents[$i]}" 2>/dev/null || break; sleep 0.1; done
  kill -0 "${agents[$i]}" 2>/dev/null && fail "the capture of ${objects[$i]} still runs after 90 s"
  wait "${agents[$i]}" || fail "the capture of ${objects[$i]} failed: $(tail -5 "$tmp/${objects[$i]}.agent.log")"
  kill -TERM "${sims[$i]}" 2>/dev/null || true
  wait "${sims[$i]}" 2>/dev/null || true
done
t_caps=$SECONDS
echo "captured ${objects[*]} (160x120, 4 views, 2 lights): $((t_caps - t_slurm)) s after the node was idle"

# Every array task's worker joined, by the id the script gives it.
expected=()
for i in $(seq "$tasks"); do expected+=("$node:${job}_$i"); done
connected=""
for _ in $(seq 600); do
  connected=$("$matscan" workers --data "$tmp/data" --csv 2>/dev/null | awk -F, '$4 == "CONNECTED" {print $1}' | sort |
    tr '\n' ' ' || true)
  [ "$connected" = "$(printf '%s\n' "${expected[@]}" | sort | tr '\n' ' ')" ] && break
  sleep 0.1
done
[ "$connected" = "$(printf '%s\n' "${expected[@]}" | sort | tr '\n' ' ')" ] ||
  fail_logs "workers connected: '$connected', expected '${expected[*]}'; squeue: $(squeue -h 2>&1)"
"$matscan" workers --data "$tmp/data" --csv | awk -F, 'NR > 1 && $3 != 1 {exit 1}' ||
  fail "a worker has other than 1 slot: $("$matscan" workers --data "$tmp/data")"
[ "$(ls "$tmp/jobtmp" | wc -l)" -eq "$tasks" ] || fail "the array tasks' caches: $(ls "$tmp/jobtmp")"
t_join=$SECONDS
echo "slurm: workers ${expected[*]} connected"

# --- the batch, run to its end by the array's workers.
"$matscan" submit --coordinator "$endpoint" "${op[@]}" --timeout-ms 30000 --batch slurm "${objects[@]/#/$tmp/caps/}" \
  > "$tmp/submit.log" 2>&1 ||
  fail "matscan submit: $(cat "$tmp/submit.log")"
"$matscan" status --coordinator "$endpoint" "${op[@]}" --wait --timeout-s 120 > "$tmp/status.txt" 2> "$tmp/wait.log" ||
  fail_logs "the batch did not finish: $(tail -5 "$tmp/wait.log")"
t_batch=$SECONDS
states=$("$matscan" objects --data "$tmp/data" --batch slurm --csv | awk -F, 'NR > 1 {print $2 "=" $4}' | sort | tr '\n' ' ')
[ "$states" = "mug=DONE orange=DONE " ] || fail_logs "objects: $states ($("$matscan" status --data "$tmp/data"))"
query() { "$matscan" query --data "$tmp/data" --csv "$1" | tail -1 | tr -d '\r'; }
done_tasks=$(query "SELECT count(*) AS n FROM tasks WHERE state = 'DONE'")
others=$(query "SELECT count(*) AS n FROM tasks WHERE state <> 'DONE' OR attempt <> 1")
[ "$done_tasks" -gt 0 ] && [ "$others" -eq 0 ] ||
  fail "tasks: $done_tasks DONE, $others not DONE or not at their first attempt"
echo "batch: ${objects[*]} DONE, $done_tasks tasks, $((t_batch - t_join)) s from submit to the last map"

# Waits until Slurm has ended job $1 (an array, or one of its tasks).
ended() {
  local _
  for _ in $(seq 600); do [ -z "$(squeue -h -j "$1" 2>/dev/null)" ] && return 0; sleep 0.1; done
  fail_logs "$1 still runs 60 s after $2: $(squeue -h -j "$1")"
}
# --- the time limit's --signal=B:TERM@120, without waiting for a limit: SIGTERM
# to the batch shell of array task 1 only (its worker is not signalled by
# Slurm); the script passes it on, the worker hands back and the task ends
# COMPLETED with exit 0.
completed=0
if [ "$tasks" -ge 2 ]; then
  scancel --batch --signal=TERM "${job}_1" 2> "$tmp/scancel.log" ||
    fail_logs "scancel --batch --signal=TERM ${job}_1: $(cat "$tmp/scancel.log")"
  ended "${job}_1" "SIGTERM to its batch shell"
  scontrol show job "${job}_1" | grep -q "JobState=COMPLETED .*" ||
    fail_logs "${job}_1 after SIGTERM to its batch shell: $(scontrol show job "${job}_1" | grep -E 'JobState|ExitCode')"
  scontrol show job "${job}_1" | grep -q "ExitCode=0:0" ||
    fail_logs "${job}_1 exit: $(scontrol show job "${job}_1" | grep -E 'ExitCode')"
  completed=1
fi
# --- scancel: the workers left hand back, say DISCONNECT and leave; their tasks end CANCELLED.
scancel "$job" 2> "$tmp/scancel.log" || fail_logs "scancel $job: $(cat "$tmp/scancel.log")"
ended "$job" scancel
t_cancel=$SECONDS
cancelled=$(scontrol show job "$job" | grep -c "JobState=CANCELLED" || true)
[ "$cancelled" -eq $((tasks - completed)) ] ||
  fail_logs "array tasks CANCELLED: $cancelled of $((tasks - completed)): $(scontrol show job "$job" | grep JobState)"
ran=0
for i in $(seq "$tasks"); do
  log=$tmp/jobs/matscan-worker-${job}_$i.log
  [ -f "$log" ] || fail_logs "no $log (the script's --output)"
  line=$(grep "^matscan-worker: stopped after" "$log") || fail_logs "$log: the worker did not stop cleanly"
  [[ "$line" =~ stopped\ after\ ([0-9]+)\ tasks\ \(0\ failed\) ]] || fail "$log: $line"
  ran=$((ran + BASH_REMATCH[1]))
done
[ "$ran" -eq "$done_tasks" ] || fail "the array's workers ran $ran tasks, the coordinator has $done_tasks DONE"
gone=""
for _ in $(seq 100); do
  gone=$("$matscan" workers --data "$tmp/data" --csv | awk -F, '$4 == "GONE"' | wc -l || true)
  [ "$gone" -eq "$tasks" ] && break
  sleep 0.1
done
[ "$gone" -eq "$tasks" ] || fail_logs "workers after scancel: $("$matscan" workers --data "$tmp/data")"
"$matscan" status --coordinator "$endpoint" "${op[@]}" --json > "$tmp/status.json" || fail "matscan status failed"
counter() { sed -n "s/.*{\"name\":\"$1\",\"value\":\"\([0-9]*\)\"}.*/\1/p" "$tmp/status.json"; }
disconnected=$(counter workers_disconnected) lost=$(counter workers_lost)
[ "${disconnected:-0}" -eq "$tasks" ] && [ "${lost:-0}" -eq 0 ] ||
  fail "counters: workers_disconnected ${disconnected:-0}, workers_lost ${lost:-0} (expected $tasks and 0)"
[ -z "$(ls "$tmp/jobtmp")" ] || fail "caches left behind: $(ls "$tmp/jobtmp")"
echo "scancel: $completed array task COMPLETED on SIGTERM to its batch shell, $cancelled CANCELLED by scancel;" \
  "$disconnected DISCONNECTs, 0 lost, $ran tasks run by them, caches removed, $((t_cancel - t_batch)) s"
echo "ok: $((SECONDS - t0)) s"
