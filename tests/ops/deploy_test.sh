#!/usr/bin/env bash
# Checks a deployment file of ops/ against the programs it starts:
#   systemd  every unit passes `systemd-analyze verify` with the real binaries
#            in place of /usr/local/bin, and every flag it passes exists;
#   slurm    the array job's script runs (without Slurm) a real worker against
#            a real coordinator on loopback, and SIGTERM (what Slurm sends at
#            the time limit and on scancel) ends it cleanly: the worker hands
#            back and exits 0, the cache is removed;
#   k8s      the Deployment parses and every flag it passes exists.
# usage: deploy_test.sh CHECK SOURCE_DIR COORDINATOR WORKER RIG_AGENT MATSCAN
# Exit 0 pass, 1 fail, 77 skipped (a tool this check needs is missing).
set -euo pipefail
check=$1 src=$2 coordinator=$3 worker=$4 agent=$5 matscan=$6
source "$(dirname "$0")/lib.sh"
ops_init matscan_deploy

# Every --flag in the words after `prog` on the command lines of FILE must be
# one the program's --help lists.
check_flags() {
  local file=$1 prog=$2 help_of=$3 flags flag
  flags=$(grep -oE -- "--[a-z][a-z-]+" "$file" | sort -u)
  [ -n "$flags" ] || fail "$file: no flags of $prog found"
  for flag in $flags; do
    "$help_of" --help | grep -qE -- "(^|[ \[])${flag}( |\]|=|$)" || fail "$file: $prog has no flag $flag"
  done
}

case $check in
  systemd)
    command -v systemd-analyze >/dev/null || skip "no systemd-analyze (Debian's systemd)"
    for unit in "$src"/ops/systemd/*.service; do
      name=$(basename "$unit")
      sed -e "s|/usr/local/bin/matscan-coordinator|$coordinator|" -e "s|/usr/local/bin/matscan-worker|$worker|" \
          -e "s|/usr/local/bin/matscan-rig-agent|$agent|" "$unit" > "$tmp/$name"
      case $name in
        *@.service) instance=${name/@.service/@test1.service}; cp "$tmp/$name" "$tmp/$instance" ;;
        *) instance=$name ;;
      esac
      # verify exits 0 on unknown keys and bad values (it only warns): any output fails.
      out=$(cd "$tmp" && systemd-analyze verify --man=no "./$instance" 2>&1) || fail "$name: $out"
      [ -z "$out" ] || fail "$name: $out"
      case $name in
        matscan-coordinator*) prog=$coordinator ;;
        matscan-worker*) prog=$worker ;;
        matscan-rig-agent*) prog=$agent ;;
      esac
      grep -E "^ExecStart=|^    --" "$unit" | grep -v "^#" > "$tmp/$name.cmd"
      check_flags "$tmp/$name.cmd" "$(basename "$prog")" "$prog"
      echo "ok: $name"
    done
    ;;
  slurm)
    script=$src/ops/slurm/matscan-workers.sbatch
    bash -n "$script" || fail "$script: syntax"
    start_coordinator "$coordinator" "$tmp/data"
    # As Slurm would run it: its environment, the script as the batch shell.
    start "$tmp/job.log" env TMPDIR="$tmp" SLURM_JOB_ID=4242 SLURM_ARRAY_JOB_ID=4242 SLURM_ARRAY_TASK_ID=3 \
      SLURM_CPUS_PER_TASK=2 SLURMD_NODENAME=node7 MATSCAN_COORDINATOR="$endpoint" MATSCAN_WORKER="$worker" \
      MATSCAN_CACHE_MB=64 bash "$script"
    job=$started
    seen=""
    for _ in $(seq 100); do
      seen=$("$matscan" workers --data "$tmp/data" 2>/dev/null | grep "node7:4242_3" || true)
      [ -n "$seen" ] && break
      sleep 0.1
    done
    [ -n "$seen" ] || fail "the array task's worker never joined: $(cat "$tmp/job.log")"
    echo "$seen" | grep -qE "node7:4242_3 .* 2 .*CONNECTED" || fail "worker row: $seen"
    [ -d "$tmp/matscan-worker-4242" ] || fail "no cache directory"
    kill -TERM "$job"
    status=0
    wait "$job" || status=$?
    [ "$status" -eq 0 ] || fail "the job ended $status on SIGTERM: $(cat "$tmp/job.log")"
    [ ! -e "$tmp/matscan-worker-4242" ] || fail "the cache directory was left behind"
    for _ in $(seq 50); do
      "$matscan" workers --data "$tmp/data" | grep "node7:4242_3" | grep -q GONE && break
      sleep 0.1
    done
    "$matscan" workers --data "$tmp/data" | grep "node7:4242_3" | grep -q GONE ||
      fail "the coordinator did not see the worker go: $("$matscan" workers --data "$tmp/data")"
    echo "ok: the array task joined as node7:4242_3 with 2 slots and left cleanly on SIGTERM"
    ;;
  k8s)
    file=$src/ops/k8s/matscan-workers.yaml
    /usr/bin/python3 -c "import yaml" 2>/dev/null || skip "no python3-yaml"
    /usr/bin/python3 - "$file" > "$tmp/args" <<'PY' || fail "$file: does not parse as a Deployment"
import sys, yaml
docs = [d for d in yaml.safe_load_all(open(sys.argv[1])) if d]
deployment = [d for d in docs if d.get("kind") == "Deployment"]
assert len(deployment) == 1, "one Deployment expected"
spec = deployment[0]["spec"]["template"]["spec"]
container = spec["containers"][0]
assert container["command"] == ["matscan-worker"], container["command"]
env = {e["name"] for e in container["env"]}
assert {"MATSCAN_SERVER_KEY", "MATSCAN_KEY"} <= env, env
mounts = {m["name"] for m in container["volumeMounts"]}
secrets = {v["name"] for v in spec["volumes"] if "secret" in v}
assert secrets and secrets <= mounts, (secrets, mounts)
print(" ".join(container["args"]))
PY
    check_flags "$tmp/args" matscan-worker "$worker"
    echo "ok: $(basename "$file") parses; its worker flags exist"
    ;;
  *) fail "unknown check '$check'" ;;
esac
