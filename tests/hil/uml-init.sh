#!/bin/bash
# PID 1 inside user-mode-linux, started by tests/hil/hil-run (never run by hand).
#
# The root filesystem is the host's own (hostfs), so every path is the same
# as on the host. hil-run passes the run directory as the kernel parameter
# hil_run=DIR, which the kernel hands to PID 1 as an environment variable.
# DIR holds:
#   job.sh   the command, with its explicit environment and working directory
#   iface    the vcan interface name to create (vcan0 by default)
# and this script writes back, on the host's filesystem:
#   status   the command's exit status (or 125 when set-up failed)
#   stdout   the command's standard output (also streamed to host fd 3)
#   stderr   the command's standard error  (also streamed to host fd 4)
#   setup.log  this script's own messages
#   t_job_start / t_job_end  wall-clock seconds (date +%s.%N) around the command
#
# /tmp is NOT replaced by a tmpfs: it is the host's /tmp (hostfs), so files a
# test leaves there (traces, logs) can be read on the host afterwards, and the
# run directory itself lives under it. /run and /dev/shm get guest tmpfs
# mounts, so the guest never writes into the host's /run.

PATH=/usr/sbin:/usr/bin:/sbin:/bin
export PATH
RUN="${hil_run:?hil_run= kernel parameter missing}"
LOG="$RUN/setup.log"

finish() {
	# Flush hostfs writes to the host before the machine vanishes.
	sync
	poweroff -f
	# Not reached; if poweroff fails, make the kernel halt anyway.
	exit "$1"
}

fail() {
	echo "uml-init: $*" >>"$LOG"
	echo 125 >"$RUN/status"
	finish 125
}

step() {
	"$@" >>"$LOG" 2>&1 || fail "failed: $*"
}

: >"$LOG"
date +%s.%N >"$RUN/t_init"
step mount -t proc proc /proc
step mount -t sysfs sysfs /sys
# The kernel mounts devtmpfs on /dev by itself (CONFIG_DEVTMPFS_MOUNT); make
# sure of it, then add what a normal /dev has.
if ! mountpoint -q /dev; then step mount -t devtmpfs devtmpfs /dev; fi
mkdir -p /dev/shm /dev/pts
step mount -t tmpfs -o mode=1777 tmpfs /dev/shm
step mount -t devpts devpts /dev/pts
[ -e /dev/fd ] || ln -s /proc/self/fd /dev/fd
[ -e /dev/stdin ] || ln -s /proc/self/fd/0 /dev/stdin
[ -e /dev/stdout ] || ln -s /proc/self/fd/1 /dev/stdout
[ -e /dev/stderr ] || ln -s /proc/self/fd/2 /dev/stderr
step mount -t tmpfs -o mode=0755 tmpfs /run

# SocketCAN, in dependency order (no modules.dep for the UML kernel).
MOD="/usr/lib/uml/modules/$(uname -r)/kernel"
for m in drivers/net/can/dev/can-dev.ko net/can/can.ko net/can/can-raw.ko \
	net/can/can-bcm.ko drivers/net/can/vcan.ko; do
	step insmod "$MOD/$m"
done

IFACE="$(cat "$RUN/iface" 2>/dev/null || echo vcan0)"
# One ip process for all (each exec costs tens of ms inside UML). The last
# three are for LCM: UDP multicast over loopback.
step ip -batch - <<EOF_IP
link add dev $IFACE type vcan
link set up $IFACE
link set lo up
link set lo multicast on
route add 224.0.0.0/4 dev lo
EOF_IP

# Host fds 3 and 4 are the guest's tty1 and tty2 (hil-run's con1=/con2=);
# no output post-processing, so "\n" stays "\n".
OUT=/dev/null ERR=/dev/null
if [ -c /dev/tty1 ] && stty -F /dev/tty1 raw -echo 2>>"$LOG"; then OUT=/dev/tty1; fi
if [ -c /dev/tty2 ] && stty -F /dev/tty2 raw -echo 2>>"$LOG"; then ERR=/dev/tty2; fi

date +%s.%N >"$RUN/t_job_start"
# Clean environment: only what job.sh sets (kernel parameters leak into ours).
env -i /bin/bash "$RUN/job.sh" </dev/null \
	> >(tee "$RUN/stdout" >"$OUT") \
	2> >(tee "$RUN/stderr" >"$ERR")
rc=$?
date +%s.%N >"$RUN/t_job_end"
# Let the two tee processes drain before the status appears.
wait
echo "$rc" >"$RUN/status"
finish "$rc"
