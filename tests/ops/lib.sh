# Helpers of the ops tests (deploy_test.sh, slurm_test.sh); sourced by a
# script running `set -euo pipefail`.
#
#   ops_init NAME        a temporary directory $tmp; on every exit (also
#                        SIGTERM/SIGINT) the script's own `ops_before_cleanup`
#                        runs if it defines one, then every process started with
#                        `start` is killed (its process group) and $tmp removed
#   start LOG CMD...     runs CMD in its own process group (setsid), stdout and
#                        stderr to LOG; its pid in $started and in $pids
#   start_coordinator COORDINATOR DATA [FLAGS...]
#                        a real matscan-coordinator on loopback, ephemeral port;
#                        its endpoint in $endpoint, its pid in $coordinator_pid
#   fail MESSAGE         prints FAIL: MESSAGE and exits 1
#   skip REASON          prints skipped: REASON and exits 77 (ctest's SKIP_RETURN_CODE)

tmp=""
pids=()
started=""
endpoint=""
coordinator_pid=""

fail() { echo "FAIL: $*" >&2; exit 1; }
skip() { echo "skipped: $*"; exit 77; }

ops_cleanup() {
  local p
  if declare -F ops_before_cleanup >/dev/null; then ops_before_cleanup || true; fi
  # Each started in its own process group (setsid): the group goes, children too.
  for p in "${pids[@]}"; do kill -KILL -- "-$p" 2>/dev/null || kill -KILL "$p" 2>/dev/null || true; done
  [ -z "$tmp" ] || rm -rf "$tmp"
}

ops_init() {
  tmp=$(mktemp -d "/tmp/$1_XXXXXX")
  trap ops_cleanup EXIT
  trap 'echo "interrupted" >&2; exit 130' INT
  trap 'echo "terminated" >&2; exit 143' TERM
}

start() {
  local log=$1
  shift
  setsid "$@" > "$log" 2>&1 &
  started=$!
  pids+=("$started")
}

start_coordinator() {
  local coordinator=$1 data=$2
  shift 2
  start "$tmp/coordinator.log" "$coordinator" --data "$data" --bind tcp://127.0.0.1:0 "$@"
  coordinator_pid=$started
  local _
  for _ in $(seq 100); do
    grep -q "^coordinator tcp://" "$tmp/coordinator.log" && break
    kill -0 "$coordinator_pid" 2>/dev/null || break
    sleep 0.1
  done
  endpoint=$(sed -n 's/^coordinator //p' "$tmp/coordinator.log" | head -1)
  [ -n "$endpoint" ] || fail "the coordinator did not start: $(cat "$tmp/coordinator.log")"
}
