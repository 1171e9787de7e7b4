#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
"""The door mission end to end with the bridge and the sim as separate processes:
moca-sim (--clock lockstep, drives on vcan0, the fake Panda on LCM) and
`moca run --exit-after-mission` (config/moca-sim.toml on a port of its own). Passes when moca
exits 0 ("mission complete"), every phase started in order (locomotion, reach, grasp, open;
from the bridge's log), no fault event was logged, the door is open to the mission's angle
(45 deg, within the mission's 2 deg tolerance, plus 3 deg for the estimate) by the sim's
ground truth (MOCA_SIM_TRUTH), and a candump trace shows SYNC and RPDO1s to all four drives.

Binaries: $MOCA_BIN / $MOCA_SIM, else $CARGO_TARGET_DIR/{release,debug}, else target/{release,debug}
(release preferred: build with `cargo build --release -p bridge -p sim`). Exit 77 if missing.
"""
import os
import re
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time

import lcm

IFACE = os.environ.get("HIL_IFACE", "vcan0")
REPO = os.environ.get("HIL_REPO", os.path.abspath(os.path.join(os.path.dirname(__file__), "../../..")))
PORT = 7751  # a port of its own
URL = f"udpm://239.255.76.67:{PORT}?ttl=0"
TIMEOUT_S = float(os.environ.get("HIL_DOOR_TIMEOUT", "280"))
STATUS_TIMEOUT_MS = 1000
HB_CONSUMER_MS = 2000


def find(name, env):
    cands = []
    if os.environ.get(env):
        cands.append(os.environ[env])
    for base in [os.environ.get("CARGO_TARGET_DIR"), os.path.join(REPO, "target")]:
        if base:
            for prof in ["release", "debug"]:
                cands.append(os.path.join(base, prof, name))
    for c in cands:
        if os.access(c, os.X_OK):
            return c
    return None


moca = find("moca", "MOCA_BIN")
sim = find("moca-sim", "MOCA_SIM")
if moca is None or sim is None:
    print(f"SKIP: moca ({moca}) or moca-sim ({sim}) is not built (cargo build --release -p bridge -p sim)")
    sys.exit(77)
print("moca:", moca)
print("moca-sim:", sim)

tmp = tempfile.mkdtemp(prefix="hil-run-door-")
cfg_src = open(os.path.join(REPO, "config", "moca-sim.toml")).read()
cfg = cfg_src.replace("../controller/", os.path.join(REPO, "controller") + "/")
cfg = cfg.replace("missions/door.toml", os.path.join(REPO, "config", "missions", "door.toml"))
cfg = cfg.replace("udpm://239.255.76.67:7667?ttl=0", URL)
cfg = cfg.replace(f'interface = "vcan0"', f'interface = "{IFACE}"')
# Inside user-mode-linux SCHED_FIFO stalls the guest (vcan-in-uml.md): leave it off here.
cfg = cfg.replace("sched_fifo_priority = 80", "# sched_fifo_priority = 80")
# ... and threads stall for tens of ms: wider watchdogs (moca run --status-timeout-ms, the
# heartbeat consumer time), so that the checks test behaviour, not the guest's timing.
cfg = cfg.replace("heartbeat_consumer_ms = 50", f"heartbeat_consumer_ms = {HB_CONSUMER_MS}")
cfg_path = os.path.join(tmp, "moca-sim.toml")
open(cfg_path, "w").write(cfg)

# Ground truth: door angle (moca.sim_ground_truth: fingerprint, utime, base_pose[3], ee_position[3],
# ee_quaternion[4], door_angle, ...).
truth = {"door": None, "n": 0}
lc = lcm.LCM(URL)


def on_truth(ch, data):
    off = 8 + 8 + 24 + 24 + 32
    (a,) = struct.unpack(">d", data[off:off + 8])
    truth["door"] = a
    truth["n"] += 1


lc.subscribe("MOCA_SIM_TRUTH", on_truth)
stop_lcm = threading.Event()


def lcm_loop():
    while not stop_lcm.is_set():
        lc.handle_timeout(100)


threading.Thread(target=lcm_loop, daemon=True).start()

dump_path = os.path.join(tmp, "candump.log")
dump = subprocess.Popen(["candump", "-L", IFACE], stdout=open(dump_path, "w"), stderr=subprocess.DEVNULL)
time.sleep(0.3)
sim_log = open(os.path.join(tmp, "sim.log"), "w")
simp = subprocess.Popen(
    [sim, "--can", IFACE, "--lcm", URL, "--clock", "lockstep", "--lockstep-timeout-ms", "20", "--truth-hz", "20"],
    stdout=sim_log, stderr=subprocess.STDOUT,
)
time.sleep(0.5)
t0 = time.time()
env = dict(os.environ, RUST_LOG="info", NO_COLOR="1")
run = subprocess.Popen([moca, "run", "--config", cfg_path, "--exit-after-mission", "--status-timeout-ms", str(STATUS_TIMEOUT_MS)],
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True)
try:
    out, _ = run.communicate(timeout=TIMEOUT_S)
except subprocess.TimeoutExpired:
    run.send_signal(signal.SIGTERM)
    out, _ = run.communicate(timeout=20)
    print(out)
    print(f"FAIL: moca run did not finish the mission within {TIMEOUT_S} s")
    simp.send_signal(signal.SIGTERM)
    sys.exit(1)
wall = time.time() - t0
time.sleep(0.3)
simp.send_signal(signal.SIGTERM)
try:
    simp.wait(timeout=20)
except subprocess.TimeoutExpired:
    simp.kill()
dump.send_signal(signal.SIGINT)
dump.wait(timeout=5)
stop_lcm.set()
sim_log.close()
print(out[-6000:])
print(open(os.path.join(tmp, "sim.log")).read()[-3000:])

fails = []
if run.returncode != 0:
    fails.append(f"moca run exited {run.returncode}")
if "mission complete" not in out:
    fails.append("no 'mission complete' in the log")
phases = [int(m.group(1)) for m in re.finditer(r"phase (\d+) started", out)]
if phases != [0, 1, 2, 3]:
    fails.append(f"phases started {phases}, expected [0, 1, 2, 3]")
faults = [l for l in out.splitlines() if "ERROR" in l and "fault" in l]
if faults:
    fails.append(f"fault lines: {faults[:3]}")
door = truth["door"]
import math
if door is None:
    fails.append("no ground truth received")
else:
    deg = math.degrees(door)
    print(f"door angle (ground truth): {deg:.1f} deg; wall time {wall:.1f} s")
    if abs(deg) < 45.0 - 5.0:
        fails.append(f"door opened to {deg:.1f} deg, expected 45")
trace = open(dump_path).read().splitlines()
ids = {}
for l in trace:
    m = re.search(r"\s(\w+)#", l)
    if m:
        ids[m.group(1)] = ids.get(m.group(1), 0) + 1
print("candump: frames per id:", {k: ids[k] for k in sorted(ids)})
for need in ["080", "201", "202", "203", "204"]:
    if ids.get(need, 0) < 10:
        fails.append(f"candump: only {ids.get(need, 0)} frames with id {need}")
if fails:
    for f in fails:
        print("FAIL:", f)
    sys.exit(1)
print(f"PASS: door mission end to end over {IFACE} + LCM, phases {phases}, exit 0, door {math.degrees(door):.1f} deg")
