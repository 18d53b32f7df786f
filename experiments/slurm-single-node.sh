#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, to run a `pact report --plan` grid through a real
# scheduler (Debian's slurm-wlm and munge; run as root). Not part of CI.
#
#   experiments/slurm-single-node.sh start    install where missing, configure, start the daemons
#   experiments/slurm-single-node.sh stop     stop the daemons
#
# Then, as any user:
#   pact report --quick --plan runs/quick-slurm
#   sbatch runs/quick-slurm/slurm.sh
#   squeue                                    (until the array has left the queue)
#   pact report --collect runs/quick-slurm
#
# The node is this machine with the CPUs and memory `slurmd -C` finds; every job step is
# tracked by process (no cgroups: containers seldom delegate them) and no accounting database
# is kept. The configuration goes to /etc/slurm/slurm.conf, replacing what is there.
set -euo pipefail

conf=/etc/slurm/slurm.conf

stop() {
    for daemon in slurmd slurmctld munged; do
        pkill -x "$daemon" 2>/dev/null || true
    done
}

start() {
    if [ "$(id -u)" != 0 ]; then
        echo "configuring and starting Slurm's daemons needs root" >&2
        exit 1
    fi
    if ! command -v slurmctld > /dev/null || ! command -v munged > /dev/null; then
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge
    fi
    stop
    # munge: the shared key that authenticates the daemons to each other.
    mkdir -p /etc/munge /var/lib/munge /var/log/munge /run/munge
    if [ ! -s /etc/munge/munge.key ]; then
        dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
    fi
    chown -R munge:munge /etc/munge /var/lib/munge /var/log/munge /run/munge
    chmod 0700 /etc/munge /var/lib/munge /var/log/munge
    chmod 0400 /etc/munge/munge.key
    chmod 0755 /run/munge
    su -s /bin/sh munge -c munged

    host=$(hostname -s)
    # This machine as slurmd sees it: NodeName=... CPUs=... RealMemory=...
    node=$(slurmd -C | head -n 1)
    mkdir -p /etc/slurm /var/spool/slurmctld /var/spool/slurmd /var/log/slurm
    cat > "$conf" << EOF
# One-node Slurm for pact's report grids (experiments/slurm-single-node.sh).
ClusterName=pact
SlurmctldHost=$host
AuthType=auth/munge
SlurmUser=root
StateSaveLocation=/var/spool/slurmctld
SlurmdSpoolDir=/var/spool/slurmd
SlurmctldPidFile=/run/slurmctld.pid
SlurmdPidFile=/run/slurmd.pid
SlurmctldLogFile=/var/log/slurm/slurmctld.log
SlurmdLogFile=/var/log/slurm/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MaxArraySize=100001
$node State=UNKNOWN
PartitionName=main Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
    slurmctld
    slurmd
    for _ in $(seq 30); do
        if sinfo -h -o %t 2> /dev/null | grep -Eq '^(idle|mix|alloc)'; then
            sinfo
            return
        fi
        sleep 1
    done
    echo "the node did not come up; see /var/log/slurm/" >&2
    sinfo >&2 || true
    exit 1
}

case "${1:-}" in
    start) start ;;
    stop) stop ;;
    *)
        echo "usage: $0 start|stop" >&2
        exit 2
        ;;
esac
