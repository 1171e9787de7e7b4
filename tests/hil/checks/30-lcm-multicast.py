#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
"""LCM over UDP multicast (ttl=0, the lo route 224.0.0.0/4): a separate
publisher process sends 50 numbered messages; this process receives all of
them, in order. Prints the median publish-to-receive latency."""
import os
import select
import subprocess
import sys
import time

import lcm

URL = os.environ.get("HIL_LCM_URL", "udpm://239.255.76.67:7667?ttl=0")
CHANNEL = "HIL_SMOKE_%d" % os.getpid()
N = 50

if len(sys.argv) > 1 and sys.argv[1] == "publish":
    lc = lcm.LCM(URL)
    for i in range(N):
        lc.publish(sys.argv[2], b"%d %.9f" % (i, time.time()))
        time.sleep(0.005)
    sys.exit(0)

lc = lcm.LCM(URL)
got = []
lat = []


def on_msg(channel, data):
    i, t = data.split()
    got.append(int(i))
    lat.append(time.time() - float(t))


lc.subscribe(CHANNEL, on_msg)
pub = subprocess.Popen([sys.executable, __file__, "publish", CHANNEL])
deadline = time.monotonic() + 30
while len(got) < N and time.monotonic() < deadline:
    r, _, _ = select.select([lc.fileno()], [], [], 0.5)
    if r:
        lc.handle()
    elif pub.poll() is not None and not r:
        # publisher done; allow a last short wait for in-flight datagrams
        r, _, _ = select.select([lc.fileno()], [], [], 1.0)
        if not r:
            break
        lc.handle()
pub.wait(timeout=30)
lat.sort()
med = lat[len(lat) // 2] * 1e3 if lat else float("nan")
print(f"lcm: received {len(got)}/{N} on {URL}, median latency {med:.2f} ms")
if pub.returncode != 0:
    print(f"FAIL: publisher exited {pub.returncode}")
    sys.exit(1)
if got != list(range(N)):
    print(f"FAIL: expected 0..{N - 1} in order, got {got}")
    sys.exit(1)
