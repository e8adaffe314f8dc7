#!/usr/bin/env bash
# A real single-node Slurm cluster on this machine, for the farm tools (scripts/ptf_farm.py) and
# their tests: munged, slurmctld and slurmd run as plain processes (no systemd) with every file in
# one state directory: a freshly generated munge key, slurm.conf for this host (its CPUs and
# memory as `slurmd -C` reports them), pid files, logs, spool and controller state.
#
#   eval "$(scripts/slurm_local.sh start [DIR])"   start (or reuse) the cluster; sets SLURM_CONF
#   scripts/slurm_local.sh status [DIR]             is it up, and its node
#   scripts/slurm_local.sh stop [DIR]               cancel its jobs, end every process it started
#
# DIR: the state directory; default $PTF_SLURM_DIR, else ${TMPDIR:-/tmp}/ptf-slurm-$(id -un).
# `start` prints only `export NAME=value` lines on stdout (SLURM_CONF, PTF_SLURM_DIR) and its
# progress on stderr; when the cluster of DIR is already up it prints the same lines again and
# starts nothing. `stop` ends exactly the processes of DIR (their pid files, each checked against
# its command line; job step daemons left behind are found by the log file they hold open) and
# leaves DIR with its logs. Ports: the first free pair from 16817 (or PTF_SLURM_PORT), so this
# cluster coexists with a real Slurm on the standard ports and with other state directories.
#
# Accounting: Slurm 22.05 keeps job accounting only through slurmdbd (a MySQL/MariaDB service), so
# here AccountingStorageType=accounting_storage/none and `sacct` reports that accounting is
# disabled; finished jobs stay known to `scontrol show job` for MinJobAge (a day here), which is
# what `ptf_farm.py status` falls back to. Completed jobs are also logged by jobcomp/filetxt in
# DIR/jobcomp.txt.
set -euo pipefail

say() { printf '[slurm_local] %s\n' "$*" >&2; }
die() { say "error: $*"; exit 1; }

command=${1:-}
[ $# -le 2 ] || { echo "usage: slurm_local.sh start|status|stop [DIR]" >&2; exit 2; }
dir=${2:-${PTF_SLURM_DIR:-${TMPDIR:-/tmp}/ptf-slurm-$(id -un)}}
case "$dir" in /*) ;; *) dir=$(pwd)/$dir ;; esac
conf=$dir/slurm.conf
export SLURM_CONF=$conf

# The daemons of this cluster: name, pid file, and a string its command line must contain (a pid
# file can outlive its process and the pid be reused by another program).
daemons=(munged slurmctld slurmd)
pid_file() { echo "$dir/$1.pid"; }
cmdline_mark() {
  case "$1" in
    munged) echo "--socket=$dir/munge.socket" ;;
    *) echo "$conf" ;;
  esac
}

# The pid of a daemon of this cluster when it runs, else nothing.
live_pid() {
  local file pid
  file=$(pid_file "$1")
  [ -s "$file" ] || return 0
  pid=$(tr -dc '0-9' <"$file")
  [ -n "$pid" ] && [ -r "/proc/$pid/cmdline" ] || return 0
  if tr '\0' ' ' <"/proc/$pid/cmdline" | grep -qF -- "$(cmdline_mark "$1")"; then
    echo "$pid"
  fi
}

exports() {
  printf 'export SLURM_CONF=%q\n' "$conf"
  printf 'export PTF_SLURM_DIR=%q\n' "$dir"
}

# Processes holding this cluster's slurmd log open: slurmd and the slurmstepd it forked for job
# steps (they are re-parented to init, so their parent does not tell).
log_holders() {
  find /proc/[0-9]*/fd -maxdepth 1 -lname "$dir/slurmd.log" 2>/dev/null \
    | sed -n 's|^/proc/\([0-9]*\)/fd/.*|\1|p' | sort -u
}

end_pid() {  # TERM, up to 10 s, then KILL
  local pid=$1
  kill -TERM "$pid" 2>/dev/null || return 0
  for _ in $(seq 100); do
    kill -0 "$pid" 2>/dev/null || return 0
    sleep 0.1
  done
  say "pid $pid ignored SIGTERM for 10 s: SIGKILL"
  kill -KILL "$pid" 2>/dev/null || true
}

stop_cluster() {
  local name pid jobs
  if [ -n "$(live_pid slurmctld)" ]; then
    jobs=$(squeue -h -o %A 2>/dev/null | sort -u || true)
    if [ -n "$jobs" ]; then
      say "cancelling jobs: $(tr '\n' ' ' <<<"$jobs")"
      # shellcheck disable=SC2086
      scancel $jobs 2>/dev/null || true
      for _ in $(seq 120); do  # KillWait is 5 s here
        [ -z "$(squeue -h -o %A 2>/dev/null)" ] && break
        sleep 0.5
      done
    fi
  fi
  for name in slurmd slurmctld munged; do
    pid=$(live_pid "$name")
    if [ -n "$pid" ]; then
      say "stopping $name (pid $pid)"
      end_pid "$pid"
    fi
    rm -f "$(pid_file "$name")"
  done
  for pid in $(log_holders); do
    say "stopping a job step daemon left behind (pid $pid: $(tr '\0' ' ' <"/proc/$pid/cmdline" 2>/dev/null))"
    pkill -TERM -P "$pid" 2>/dev/null || true  # its job's processes, then the step daemon
    end_pid "$pid"
  done
}

free_port_pair() {  # the first p >= $1 with p and p+1 free on every address
  python3 - "$1" <<'EOF'
import socket, sys
start = int(sys.argv[1])
def free(port):
    s = socket.socket()
    try:
        s.bind(("", port))
        return True
    except OSError:
        return False
    finally:
        s.close()
for p in range(start, start + 400, 2):
    if free(p) and free(p + 1):
        print(p)
        break
else:
    sys.exit("no free port pair from %d" % start)
EOF
}

write_conf() {
  local host node name cpus memory port
  host=$(hostname -s)
  # slurmd -C: this machine's NodeName, CPUs, boards/sockets/cores/threads and RealMemory (MiB).
  node=$(slurmd -C | head -n 1)
  case "$node" in NodeName=*) ;; *) die "slurmd -C printed no node line: $node" ;; esac
  name=${node%% *}
  name=${name#NodeName=}
  cpus=$(sed -n 's/.* CPUs=\([0-9]*\).*/\1/p' <<<"$node")
  memory=$(sed -n 's/.* RealMemory=\([0-9]*\).*/\1/p' <<<"$node")
  port=$(free_port_pair "${PTF_SLURM_PORT:-16817}")
  cat >"$conf" <<EOF
# Written by scripts/slurm_local.sh: a single-node cluster on $host, every file under $dir.
ClusterName=ptflocal
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$port
SlurmdPort=$((port + 1))
SlurmUser=$(id -un)
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$dir/munge.socket
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
# No cgroups here (containers, no systemd): processes are tracked by parent, tasks not bound.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
# CPUs and memory are both consumable: a job without --mem gets DefMemPerCPU per CPU, so that
# tasks share the node instead of each claiming all of it.
SelectTypeParameters=CR_Core_Memory
DefMemPerCPU=$((memory / cpus))
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/linux
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$dir/jobcomp.txt
# Finished jobs stay in scontrol show job for a day (sacct needs slurmdbd); cancelled tasks get
# SIGKILL 5 s after SIGTERM.
MinJobAge=86400
KillWait=5
MpiDefault=none
ReturnToService=2
SlurmctldTimeout=30
SlurmdTimeout=30
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=local Nodes=$name Default=YES MaxTime=INFINITE State=UP
EOF
  say "slurm.conf: $host, ${cpus} CPUs, ${memory} MiB, ports $port-$((port + 1))"
}

wait_for() {  # wait_for SECONDS DESCRIPTION LOG COMMAND...
  local seconds=$1 what=$2 log=$3
  shift 3
  for _ in $(seq $((seconds * 10))); do
    if "$@" >/dev/null 2>&1; then return 0; fi
    sleep 0.1
  done
  say "$what did not come up in $seconds s; the end of $log:"
  tail -n 20 "$log" >&2 2>/dev/null || true
  die "$what failed to start"
}

node_idle() { sinfo -h -o %T | grep -qx 'idle'; }
munge_works() { munge -n -S "$dir/munge.socket" | unmunge -S "$dir/munge.socket"; }

stop_after_failed_start() {
  local status=$?
  if [ "$status" != 0 ]; then
    say "start failed: stopping what it started"
    stop_cluster
  fi
}

start_cluster() {
  local running=0 name
  for name in "${daemons[@]}"; do
    [ -n "$(live_pid "$name")" ] && running=$((running + 1))
  done
  if [ "$running" = "${#daemons[@]}" ]; then
    say "already running in $dir (reusing it)"
    exports
    return 0
  fi
  if [ "$running" != 0 ]; then
    say "partly running in $dir: stopping what is left before starting again"
    stop_cluster
  fi
  for name in munged slurmctld slurmd sinfo munge; do
    command -v "$name" >/dev/null || die "$name not found: install slurm-wlm and munge (scripts/install_deps.sh --blender)"
  done
  mkdir -p "$dir/state" "$dir/spool"
  chmod 755 "$dir"  # munged wants its socket's folder searchable by all; the key itself is 0600
  # A start that fails half-way ends what it started.
  trap stop_after_failed_start EXIT
  rm -f "$dir"/*.pid "$dir/munge.socket" "$dir/munge.socket.lock"

  say "generating a munge key in $dir/munge.key"
  rm -f "$dir/munge.key"
  if command -v mungekey >/dev/null; then
    mungekey --create --keyfile="$dir/munge.key"
  else  # munge before 0.5.14 has no mungekey
    dd if=/dev/urandom of="$dir/munge.key" bs=1 count=1024 status=none
  fi
  chmod 600 "$dir/munge.key"
  write_conf

  say "starting munged"
  munged --socket="$dir/munge.socket" --key-file="$dir/munge.key" --log-file="$dir/munged.log" \
    --pid-file="$dir/munged.pid" --seed-file="$dir/munged.seed"
  wait_for 10 munged "$dir/munged.log" munge_works
  say "starting slurmctld"
  slurmctld -c -f "$conf"  # -c: a fresh controller state, no jobs from an earlier start
  wait_for 30 slurmctld "$dir/slurmctld.log" scontrol ping
  say "starting slurmd"
  slurmd -f "$conf"
  wait_for 60 "slurmd (node idle)" "$dir/slurmd.log" node_idle
  say "up: $(sinfo -h -o '%P %D node(s) %c CPUs %m MiB %T') in $dir"
  trap - EXIT
  exports
}

case "$command" in
  start) start_cluster ;;
  stop)
    stop_cluster
    say "stopped (logs stay in $dir)"
    ;;
  status)
    up=1
    for name in "${daemons[@]}"; do
      pid=$(live_pid "$name")
      if [ -n "$pid" ]; then say "$name: running, pid $pid"; else say "$name: not running"; up=0; fi
    done
    [ "$up" = 1 ] && sinfo >&2
    [ "$up" = 1 ]
    ;;
  *)
    echo "usage: slurm_local.sh start|status|stop [DIR]" >&2
    exit 2
    ;;
esac
