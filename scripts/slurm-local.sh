#!/usr/bin/env bash
# Runs `datagen slurm` on a real single-node SLURM cluster on this machine and checks that the
# merged dataset is byte-identical to a local `datagen generate` of the same settings.
#
#   scripts/slurm-local.sh [--shards N] [--samples S] [-- extra datagen flags...]
#
# Installs Debian's slurm-wlm and munge when missing (root or sudo), writes a one-node
# slurm.conf for this host under $WORK (default /tmp/springback-slurm), starts munged,
# slurmctld and slurmd, submits the job array and its dependent merge, waits, compares, and
# stops the daemons it started. Extra flags after `--` go to both runs (e.g. `--backend solid
# --solid-mesh 6x1x2`).
set -euo pipefail
cd "$(dirname "$0")/.."
SHARDS=4
SAMPLES=60
EXTRA=()
while [ $# -gt 0 ]; do
    case "$1" in
        --shards) SHARDS="$2"; shift 2 ;;
        --samples) SAMPLES="$2"; shift 2 ;;
        --) shift; EXTRA=("$@"); break ;;
        *) echo "unknown argument $1" >&2; exit 2 ;;
    esac
done
WORK="${WORK:-/tmp/springback-slurm}"
SUDO=$([ "$(id -u)" = 0 ] || echo sudo)

need=""
command -v slurmctld >/dev/null 2>&1 || need="$need slurm-wlm"
command -v munged >/dev/null 2>&1 || need="$need munge"
if [[ " ${EXTRA[*]:-} " == *" solid "* ]] && ! command -v ccx >/dev/null 2>&1; then
    need="$need calculix-ccx"
fi
if [ -n "$need" ]; then
    $SUDO apt-get update -qq >/dev/null
    # shellcheck disable=SC2086
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends $need >/dev/null
fi

cargo build --release -q -p datagen
DATAGEN="$PWD/target/release/datagen"

rm -rf "$WORK"
mkdir -p "$WORK"/{state,spool,log,run}
HOST=$(hostname -s)
CPUS=$(nproc)
MEM=$(awk '/MemTotal/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)
USER_NAME=$(id -un)
CONF="$WORK/slurm.conf"
cat > "$CONF" <<CONF
ClusterName=springback
SlurmctldHost=$HOST
SlurmUser=$USER_NAME
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$WORK/state
SlurmdSpoolDir=$WORK/spool
SlurmctldPidFile=$WORK/run/slurmctld.pid
SlurmdPidFile=$WORK/run/slurmd.pid
SlurmctldLogFile=$WORK/log/slurmctld.log
SlurmdLogFile=$WORK/log/slurmd.log
SlurmctldPort=6817
SlurmdPort=6818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
MpiDefault=none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
NodeName=$HOST CPUs=$CPUS RealMemory=$MEM State=UNKNOWN
PartitionName=debug Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$CONF"

# munge: a key, then the daemon (it refuses world-readable keys and sockets dirs).
if [ ! -s /etc/munge/munge.key ]; then
    $SUDO mungekey --create >/dev/null 2>&1 || $SUDO /usr/sbin/create-munge-key >/dev/null
fi
$SUDO mkdir -p /run/munge /var/log/munge /var/lib/munge
$SUDO chown -R munge:munge /run/munge /var/log/munge /var/lib/munge /etc/munge 2>/dev/null || true
STARTED_MUNGE=0
if ! pgrep -x munged >/dev/null; then
    $SUDO -u munge /usr/sbin/munged 2>/dev/null || $SUDO /usr/sbin/munged --force
    STARTED_MUNGE=1
fi

cleanup() {
    [ -f "$WORK/run/slurmd.pid" ] && $SUDO kill "$(cat "$WORK/run/slurmd.pid")" 2>/dev/null || true
    [ -f "$WORK/run/slurmctld.pid" ] && $SUDO kill "$(cat "$WORK/run/slurmctld.pid")" 2>/dev/null || true
    [ "$STARTED_MUNGE" = 1 ] && $SUDO pkill -x munged 2>/dev/null || true
}
trap cleanup EXIT
$SUDO env SLURM_CONF="$CONF" /usr/sbin/slurmctld -c
$SUDO env SLURM_CONF="$CONF" /usr/sbin/slurmd -c
for _ in $(seq 1 60); do
    if sinfo -h -o %T 2>/dev/null | grep -Eq '^(idle|mixed|allocated)'; then break; fi
    sleep 1
done
sinfo

JOB="$WORK/job"
start=$(date +%s)
"$DATAGEN" slurm --shards "$SHARDS" --samples "$SAMPLES" --dir "$JOB" --mem-mb 1000 "${EXTRA[@]}"
bash "$JOB/submit.sh"
# Wait for the merge (the last job) to leave the queue.
while squeue -h -u "$USER_NAME" | grep -q .; do sleep 1; done
elapsed=$(( $(date +%s) - start ))
if [ ! -s "$JOB/dataset/triplets.csv" ]; then
    echo "the job array did not produce a dataset; logs:" >&2
    tail -n 20 "$JOB"/logs/* "$WORK"/log/* >&2 || true
    exit 1
fi

"$DATAGEN" generate -q --samples "$SAMPLES" --out "$WORK/local" "${EXTRA[@]}"
for f in triplets.csv meta.json; do
    if ! cmp -s "$JOB/dataset/$f" "$WORK/local/$f"; then
        echo "FAIL: $f of the SLURM run differs from the local run's" >&2
        exit 1
    fi
done
rows=$(($(wc -l < "$JOB/dataset/triplets.csv") - 1))
echo "OK: $SHARDS array tasks + merge on SLURM ($(sinfo -V)) in ${elapsed} s: $rows rows, byte-identical to the local run (sha256 $(sha256sum < "$JOB/dataset/triplets.csv" | cut -c1-16)...)"
