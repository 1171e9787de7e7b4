#!/bin/bash
# Raw CAN on the vcan interface with can-utils: three frames (standard id,
# extended id, remote frame) sent by cansend arrive at candump, in order and
# unchanged.
set -euo pipefail
iface="${HIL_IFACE:-vcan0}"
ip -details link show dev "$iface" | grep -w vcan >/dev/null || { echo "no vcan interface $iface"; exit 1; }
out="$(mktemp)"; trap 'rm -f "$out"' EXIT
# -L: log format ("(time) iface id#data"), easy to compare; -T: give up after 5 s.
candump -L -n 3 -T 5000 "$iface" >"$out" &
dump=$!
sleep 0.5 # candump must be listening before the first frame
cansend "$iface" 123#DEADBEEF
cansend "$iface" 1ABCDEF0#0011223344556677
cansend "$iface" 7FF#R
wait "$dump" || true
got="$(cut -d' ' -f2- "$out")"
want="$iface 123#DEADBEEF
$iface 1ABCDEF0#0011223344556677
$iface 7FF#R"
if [ "$got" != "$want" ]; then
	echo "candump saw:"; cat "$out"
	echo "expected (after the timestamp):"; echo "$want"
	exit 1
fi
echo "3 frames round-tripped on $iface"
