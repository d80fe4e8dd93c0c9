#!/usr/bin/env bash
# The cluster path of docs/cluster.md, run for real on a one-node Slurm cluster on this
# machine: installs Slurm and munge from the Debian packages (if missing), starts munged,
# slurmctld and slurmd on loopback with a private configuration, submits
# docs/slurm/perch-array.sh as a job array over `perch experiment paper --quick
# --print-commands`, waits for it (bounded), and checks with `perch report` that every
# run finished and the page counts them all. Stops what it started on exit.
#
#   bash scripts/slurm-check.sh                 # builds target/release/perch if missing
#   PERCH=target/debug/perch bash scripts/slurm-check.sh
#
# Needs root (or sudo) for the packages and the daemons, a Debian-like system with apt,
# and the MuJoCo library of scripts/setup.sh. Environment: PERCH (the binary), OUT (a
# folder for the grid, the configuration and the logs; default a new one under /tmp),
# SLURM_CHECK_TIMEOUT (seconds the array may take, default 1800). Exit status 0 only if
# every run of the grid finished under Slurm. Not part of scripts/test.sh: it installs
# packages and starts system daemons (docs/cluster.md has its measured wall time).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
started=$(date +%s)
say() { printf '==> %s\n' "$*" >&2; }
fail() { printf 'slurm-check: %s\n' "$*" >&2; exit 1; }

as_root=()
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || fail "needs root or sudo (packages, munged, slurmd)"
  as_root=(sudo)
fi

# 1. Packages: slurm-wlm (slurmctld, slurmd, the client commands) and munge. Their
#    maintainer scripts would start the services system-wide; a policy-rc.d that this
#    script writes (and removes) holds them back, as the daemons below run privately.
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null; then
  say "installing slurm-wlm and munge (apt-get)"
  policy=/usr/sbin/policy-rc.d
  own_policy=0
  if [ ! -e "$policy" ]; then
    printf '#!/bin/sh\nexit 101\n' | "${as_root[@]}" tee "$policy" >/dev/null
    "${as_root[@]}" chmod 755 "$policy"
    own_policy=1
  fi
  "${as_root[@]}" apt-get update -q
  "${as_root[@]}" env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends slurm-wlm munge
  [ "$own_policy" -eq 1 ] && "${as_root[@]}" rm -f "$policy"
fi
installed=$(date +%s)

# 2. The binary.
PERCH=${PERCH:-target/release/perch}
if [ ! -x "$PERCH" ]; then
  say "building $PERCH"
  cargo build --release --locked -p perch-trainer --bin perch
fi
PERCH=$(cd "$(dirname "$PERCH")" && pwd)/$(basename "$PERCH")
# The MuJoCo library for a binary outside target/ (sbatch passes the environment on).
export LD_LIBRARY_PATH=$root/target/mujoco/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}

# 3. A private configuration, state and logs.
OUT=${OUT:-$(mktemp -d /tmp/perch-slurm.XXXXXX)}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
conf=$OUT/slurm
mkdir -p "$conf/state" "$conf/spool"
node=$(hostname -s)
cpus=$(nproc)
memory=$(awk '/MemTotal/ { printf "%d", $2 / 1024 * 0.8 }' /proc/meminfo)
cat >"$conf/slurm.conf" <<EOF
ClusterName=perchcheck
SlurmctldHost=$node(127.0.0.1)
SlurmUser=root
AuthType=auth/munge
CredType=cred/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
StateSaveLocation=$conf/state
SlurmdSpoolDir=$conf/spool
SlurmctldPidFile=$conf/slurmctld.pid
SlurmdPidFile=$conf/slurmd.pid
SlurmctldLogFile=$conf/slurmctld.log
SlurmdLogFile=$conf/slurmd.log
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$memory State=UNKNOWN
PartitionName=check Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF=$conf/slurm.conf

# 4. The daemons, each stopped on exit by the pid it recorded (nothing else is touched).
pids=()
cleanup() {
  set +e
  [ -n "${job:-}" ] && scancel "$job" 2>/dev/null
  for pidfile in "$conf/slurmd.pid" "$conf/slurmctld.pid" "$conf/munged.pid"; do
    if [ -s "$pidfile" ]; then
      "${as_root[@]}" kill "$(cat "$pidfile")" 2>/dev/null
    fi
  done
}
trap cleanup EXIT

if ! "${as_root[@]}" test -s /etc/munge/munge.key; then
  say "creating the munge key"
  "${as_root[@]}" mkdir -p /etc/munge
  "${as_root[@]}" dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
  "${as_root[@]}" chown munge:munge /etc/munge/munge.key
  "${as_root[@]}" chmod 400 /etc/munge/munge.key
fi
if ! munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
  say "starting munged"
  "${as_root[@]}" mkdir -p /run/munge /var/log/munge /var/lib/munge
  "${as_root[@]}" chown munge:munge /run/munge /var/log/munge /var/lib/munge
  "${as_root[@]}" runuser -u munge -- /usr/sbin/munged || fail "munged did not start"
  for _ in $(seq 50); do "${as_root[@]}" test -s /run/munge/munged.pid && break; sleep 0.1; done
  # Ours to stop: the pid munged wrote as it started.
  "${as_root[@]}" cat /run/munge/munged.pid >"$conf/munged.pid"
fi
munge -n | unmunge >/dev/null || fail "munge does not round-trip a credential"

say "starting slurmctld and slurmd on $node (127.0.0.1)"
"${as_root[@]}" slurmctld -f "$SLURM_CONF"
"${as_root[@]}" slurmd -f "$SLURM_CONF" -N "$node"
for _ in $(seq 120); do
  state=$(sinfo -h -N -n "$node" -o %T 2>/dev/null || true)
  [ "$state" = idle ] && break
  sleep 0.5
done
[ "$state" = idle ] || fail "the node is '$state', not idle (logs: $conf/slurmctld.log, $conf/slurmd.log)"

# 5. The array over the quick grid's commands.
grid=$OUT/grid
mkdir -p "$grid/logs"
"$PERCH" experiment paper --quick --out "$grid" --print-commands >"$OUT/commands.txt"
runs=$(wc -l <"$OUT/commands.txt")
say "submitting $runs array tasks"
job=$(sbatch --parsable --array="1-$runs" --mem=256M --time=00:30:00 \
  --output="$grid/logs/slurm-%A_%a.out" docs/slurm/perch-array.sh "$OUT/commands.txt")
submitted=$(date +%s)
deadline=$((submitted + ${SLURM_CHECK_TIMEOUT:-1800}))
while [ -n "$(squeue -h -j "$job" -o %i 2>/dev/null)" ]; do
  [ "$(date +%s)" -lt "$deadline" ] || fail "the array is not done after ${SLURM_CHECK_TIMEOUT:-1800} s"
  sleep 2
done
done_at=$(date +%s)
job_done=$job
job=

# 6. Every run finished, and the report counts them all.
finished=$(find "$grid" -mindepth 2 -maxdepth 2 -name summary.json | wc -l)
[ "$finished" -eq "$runs" ] || fail "$finished of $runs runs finished (task logs: $grid/logs)"
"$PERCH" report "$grid" --out "$OUT/results.md" >/dev/null
grep -q "from $runs run folders under \`$grid\`: $runs finished, 0 unfinished, 0 skipped" "$OUT/results.md" \
  || fail "the report does not count $runs finished runs: $(sed -n 3p "$OUT/results.md")"
printf 'slurm-check: job %s, %s runs finished under Slurm on %s (%s CPUs); packages %d s, array %d s, whole check %d s; page %s\n' \
  "$job_done" "$runs" "$node" "$cpus" $((installed - started)) $((done_at - submitted)) $(($(date +%s) - started)) "$OUT/results.md"
