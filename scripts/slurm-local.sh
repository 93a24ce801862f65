#!/usr/bin/env bash
# A single-node Slurm cluster on this machine, for the tests and for trying the Slurm path of aero2-sweep
# (docs/sweeps.md): munged, slurmctld and slurmd (Debian's munge and slurm-wlm, scripts/install-deps.sh) on
# localhost with 2 CPUs, everything (key, configuration, state, logs) in one folder.
#
#   scripts/slurm-local.sh up [DIR]     create the key and slurm.conf, start the daemons, wait for the node
#                                       to be idle; prints `export SLURM_CONF=DIR/slurm.conf` on stdout
#   scripts/slurm-local.sh down [DIR]   stop the daemons it started (by their pid files) and remove DIR
#
# DIR defaults to /tmp/aero2-slurm. Ports: AERO2_SLURM_PORT (slurmctld, default 16817) and the next one
# (slurmd). A daemon that does not come up makes `up` fail with the reason and the end of its log, and stop
# what it had started; nothing is skipped silently. Must run as root (slurmd starts jobs as their user).
set -euo pipefail

cmd=${1:-}
dir=${2:-/tmp/aero2-slurm}
port=${AERO2_SLURM_PORT:-16817}

die() {
  echo "slurm-local: $*" >&2
  exit 1
}

show_log() {
  if [ -f "$1" ]; then
    echo "--- last lines of $1:" >&2
    tail -n 15 "$1" >&2
  fi
}

stop_pidfile() {
  local f=$1 pid
  [ -f "$f" ] || return 0
  pid=$(cat "$f" 2>/dev/null || true)
  if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then
    kill "$pid" 2>/dev/null || true
    for _ in $(seq 50); do
      kill -0 "$pid" 2>/dev/null || break
      sleep 0.1
    done
    kill -9 "$pid" 2>/dev/null || true
  fi
  rm -f "$f"
}

down() {
  stop_pidfile "$dir/slurmd.pid"
  stop_pidfile "$dir/slurmctld.pid"
  stop_pidfile "$dir/munge/munged.pid"
  rm -rf "$dir"
}

# Waits up to $2 seconds for the command $1 to succeed.
wait_for() {
  local what=$1 seconds=$2
  for _ in $(seq $((seconds * 5))); do
    if eval "$what"; then return 0; fi
    sleep 0.2
  done
  return 1
}

up() {
  [ "$(id -u)" -eq 0 ] || die "must run as root (slurmd runs the jobs as their submitting user)"
  for p in munged mungekey slurmctld slurmd sbatch squeue sinfo; do
    command -v "$p" >/dev/null || die "$p not found: install munge and slurm-wlm (scripts/install-deps.sh)"
  done
  if [ -f "$dir/slurmctld.pid" ] && kill -0 "$(cat "$dir/slurmctld.pid")" 2>/dev/null; then
    die "a cluster is already running from $dir (scripts/slurm-local.sh down $dir first)"
  fi
  rm -rf "$dir"
  mkdir -p "$dir/munge" "$dir/state" "$dir/spool"
  chmod 700 "$dir" "$dir/munge"

  # munge: a fresh key, the daemon on a socket inside DIR (--force: DIR lives under the world-writable /tmp).
  mungekey --create --keyfile="$dir/munge/munge.key" >/dev/null 2>&1 ||
    dd if=/dev/urandom of="$dir/munge/munge.key" bs=1024 count=1 status=none
  chmod 400 "$dir/munge/munge.key"
  munged --force --key-file="$dir/munge/munge.key" --socket="$dir/munge/munge.socket" \
    --pid-file="$dir/munge/munged.pid" --log-file="$dir/munge/munged.log" \
    --seed-file="$dir/munge/munged.seed" ||
    { show_log "$dir/munge/munged.log"; down; die "munged did not start"; }
  wait_for "[ -S '$dir/munge/munge.socket' ]" 10 ||
    { show_log "$dir/munge/munged.log"; down; die "munged started but its socket did not appear"; }
  if ! echo probe | munge --socket="$dir/munge/munge.socket" | unmunge --socket="$dir/munge/munge.socket" >/dev/null 2>&1; then
    show_log "$dir/munge/munged.log"
    down
    die "munge cannot encode and decode a credential"
  fi

  if ss -ltn 2>/dev/null | awk '{print $4}' | grep -Eq ":(${port}|$((port + 1)))\$"; then
    down
    die "port $port or $((port + 1)) is in use (set AERO2_SLURM_PORT)"
  fi

  cat >"$dir/slurm.conf" <<EOF
# Written by scripts/slurm-local.sh: one node, localhost, 2 CPUs; no accounting, no cgroups.
ClusterName=aero2local
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort=${port}
SlurmdPort=$((port + 1))
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=${dir}/munge/munge.socket
SlurmUser=root
SlurmdUser=root
StateSaveLocation=${dir}/state
SlurmdSpoolDir=${dir}/spool
SlurmctldPidFile=${dir}/slurmctld.pid
SlurmdPidFile=${dir}/slurmd.pid
SlurmctldLogFile=${dir}/slurmctld.log
SlurmdLogFile=${dir}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SwitchType=switch/none
MpiDefault=none
SchedulerType=sched/builtin
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MinJobAge=3600
NodeName=localhost NodeAddr=127.0.0.1 CPUs=2 State=UNKNOWN
PartitionName=local Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
  export SLURM_CONF="$dir/slurm.conf"

  slurmctld -f "$SLURM_CONF" -i ||
    { show_log "$dir/slurmctld.log"; down; die "slurmctld did not start"; }
  wait_for "scontrol ping 2>/dev/null | grep -q UP" 30 ||
    { show_log "$dir/slurmctld.log"; down; die "slurmctld does not answer (scontrol ping)"; }
  slurmd -f "$SLURM_CONF" -N localhost ||
    { show_log "$dir/slurmd.log"; down; die "slurmd did not start"; }
  if ! wait_for "[ \"\$(sinfo -h -n localhost -o %t 2>/dev/null)\" = idle ]" 60; then
    echo "slurm-local: node state: $(sinfo -h -n localhost -o '%t %E' 2>&1)" >&2
    show_log "$dir/slurmd.log"
    show_log "$dir/slurmctld.log"
    down
    die "the node did not become idle within 60 s"
  fi
  echo "export SLURM_CONF=$SLURM_CONF"
}

case "$cmd" in
  up) up ;;
  down) down ;;
  *)
    echo "usage: $0 up|down [DIR]" >&2
    exit 2
    ;;
esac
