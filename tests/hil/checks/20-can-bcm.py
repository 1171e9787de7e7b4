#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
"""can-bcm: python-can's periodic sending (the kernel's broadcast manager,
as canopen uses for SYNC and heartbeat) produces frames at the set period,
and stops when told to.

Asserts on the median gap, not the mean: inside user-mode-linux the guest
stalls now and then (measured: gaps up to ~140 ms on a busy 2-core host,
median 10.1 ms for a 10 ms period), so only the median says whether the
kernel timer runs at the right period."""
import os
import sys
import time

import can

iface = os.environ.get("HIL_IFACE", "vcan0")
period = 0.01
duration = 1.0

rx = can.Bus(interface="socketcan", channel=iface, receive_own_messages=False)
tx = can.Bus(interface="socketcan", channel=iface)
msg = can.Message(arbitration_id=0x080, data=[], is_extended_id=False)  # a SYNC
task = tx.send_periodic(msg, period)
if not isinstance(task, can.interfaces.socketcan.CyclicSendTask):
    print(f"send_periodic did not use the broadcast manager: {type(task)}")
    sys.exit(1)

times = []
t_end = time.monotonic() + duration
while time.monotonic() < t_end:
    m = rx.recv(timeout=0.5)
    if m is None:
        break
    if m.arbitration_id != 0x080 or len(m.data) != 0:
        print(f"unexpected frame {m}")
        sys.exit(1)
    times.append(m.timestamp)
task.stop()
time.sleep(0.05)
while rx.recv(timeout=0) is not None:  # drain what was in flight
    pass
late = rx.recv(timeout=0.3)
rx.shutdown()
tx.shutdown()

n = len(times)
expected = duration / period
gaps = [b - a for a, b in zip(times, times[1:])]
gaps.sort()
med = gaps[len(gaps) // 2] if gaps else float("nan")
worst = gaps[-1] if gaps else float("nan")
print(
    f"bcm: {n} frames in {duration} s (nominal {expected:.0f}), "
    f"gap median {med * 1e3:.2f} ms, max {worst * 1e3:.2f} ms"
)
ok = True
if n < 0.5 * expected or n > 1.1 * expected:
    print("FAIL: frame count outside 50..110 % of nominal")
    ok = False
if not (0.9 * period <= med <= 1.1 * period):
    print("FAIL: median gap outside +-10 % of the set period")
    ok = False
if late is not None:
    print(f"FAIL: frame after task.stop(): {late}")
    ok = False
sys.exit(0 if ok else 1)
