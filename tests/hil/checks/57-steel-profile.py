#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
# hil-timeout: 900
"""Issue 15: the door mission with the SUMMIT-XL STEEL profile over the wires.

`moca run` with config/summit-xl-steel.toml (the vendor's node order FL 1, BL 2, FR 3, BR 4,
4000 counts per motor turn x gear 12.52, wheel radius 0.127 m, the base cycle every 7th tick:
142.9 Hz), changed only where a test bench differs from the robot: the CAN interface (vcan0),
LCM on loopback (ttl=0, a port of its own), no SCHED_FIFO / mlockall / CPU pinning (they stall
the user-mode-linux guest), no GPIO e-stop and enable lines (no GPIO chip here), the log file
in the test's directory, and inside user-mode-linux the heartbeat watch widened as every HIL
check widens it. moca-sim plays the same base: its drives at the vendor's node-ids
(`--nodes 1,3,2,4`: FL FR RL RR), its wheels of radius 0.127 m with 50 080 counts per wheel
turn (4000 x 12.52) in a scenario derived from sim/scenarios/door.toml, lockstep clock.

Passes when the mission completes (moca exits 0, no fault logged), the door is open at least
77 deg by the sim's ground truth, the bridge's odometry ends within 2 cm of the true base pose,
and the candump trace shows the profile on the wire: SYNC on every 7th loop tick, RPDO1
to each of the vendor's four node-ids, and each drive's target velocity in the profile's
units (the largest |target| over the run, counts/s, within the speed the base limit allows).
"""
import math
import os
import re
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "lib"))
import hil  # noqa: E402

PORT = 7757
URL = hil.lcm_url(PORT)
TIMEOUT_S = float(os.environ.get("HIL_STEEL_TIMEOUT", "600"))
DOOR_MIN_DEG, ODOM_TOL_M = 77.0, 0.02
COUNTS_PER_WHEEL_REV = 4000 * 12.52  # the profile's encoder x gear: 50 080
RADIUS = 0.127

moca, sim = hil.need_bins(("moca", "MOCA_BIN"), ("moca-sim", "MOCA_SIM"))
tmp = tempfile.mkdtemp(prefix="hil-steel-")
hil.lcm_types(tmp)
from moca import wholebody_status  # noqa: E402

# The configuration: the profile as shipped, the bench's differences replaced (each must be
# found, or the profile changed under this check).
cfg = open(os.path.join(hil.REPO, "config", "summit-xl-steel.toml")).read()
hb = 2000 if hil.IN_UML else None
reps = [
    ('urdf = "../controller/urdf/moca.urdf"', f'urdf = "{os.path.join(hil.REPO, "controller", "urdf", "moca.urdf")}"'),
    ('file = "missions/door.toml"', f'file = "{os.path.join(hil.REPO, "config", "missions", "door.toml")}"'),
    ('interface = "can0"', f'interface = "{hil.IFACE}"'),
    ('url = "udpm://239.255.76.67:7667?ttl=1"', f'url = "{URL}"'),
    ('operator_url = "udpm://239.255.76.67:7668?ttl=0"', f'operator_url = "{URL}"'),
    ('file = "/var/log/moca/moca.log"', f'file = "{os.path.join(tmp, "moca-file.log")}"'),
    ("sched_fifo_priority = 80", "# sched_fifo_priority = 80"),
    ("cpu_affinity = [1]", "# cpu_affinity = [1]"),
    ("mlockall = true", "mlockall = false"),
    ("required = true", "required = false"),
    ('estop = { chip = "/dev/gpiochip0", line = 17, active = "low" }', ""),
    ('enable = { chip = "/dev/gpiochip0", line = 27, active = "high" }', ""),
]
if hb is not None:
    reps += [("heartbeat_consumer_ms = 50", f"heartbeat_consumer_ms = {hb}"),
             ("master_consumer_ms = 100", f"master_consumer_ms = {hb}")]
for old, new in reps:
    if old not in cfg:
        print(f"FAIL: config/summit-xl-steel.toml has no '{old}' any more: update this check")
        sys.exit(1)
    cfg = cfg.replace(old, new, 1)
cfg_path = os.path.join(tmp, "steel.toml")
open(cfg_path, "w").write(cfg)

# The sim's base: the profile's wheels.
sc = open(os.path.join(hil.REPO, "sim", "scenarios", "door.toml")).read()
for old, new in [("counts_per_rev = 98304", f"counts_per_rev = {int(COUNTS_PER_WHEEL_REV)}"),
                 ("radius = 0.12\n", f"radius = {RADIUS}\n")]:
    if old not in sc:
        print(f"FAIL: sim/scenarios/door.toml has no '{old.strip()}' any more: update this check")
        sys.exit(1)
    sc = sc.replace(old, new, 1)
sc_path = os.path.join(tmp, "steel-door.toml")
open(sc_path, "w").write(sc)

if os.environ.get("HIL_STEEL_FILES_ONLY"):  # write the two files, print their paths, stop
    print(cfg_path, sc_path)
    sys.exit(0)
chk = hil.Checker("checks/57-steel-profile.py")
rec = hil.LcmRecorder(URL, ["MOCA_SIM_TRUTH", "MOCA_STATUS"])
s = hil.RunSession("steel", tmp, cfg_path, URL, moca, sim,
                   sim_args=["--scenario", sc_path, "--nodes", "1", "3", "2", "4",
                             "--wheel-direction", "1", "-1", "1", "-1"],
                   moca_args=["--exit-after-mission"],
                   status_timeout_ms=1000 if hil.IN_UML else 10, truth_hz=20)
rc = s.moca.wait(TIMEOUT_S)
timed_out = rc is None
wall = time.time() - s.t0
rc = s.end()
frames = s.frames()
rec.close()
out, sim_out = s.moca.text(), s.sim.text()
print("\n".join(out.splitlines()[-12:]))
print("\n".join(sim_out.splitlines()[-6:]))

chk.check(not timed_out, f"moca run finished within {TIMEOUT_S:.0f} s ({wall:.1f} s)")
chk.check(rc == 0 and "mission complete" in out, f"moca run exited {rc}, 'mission complete' in the log")
faults = [line for line in out.splitlines() if "ERROR" in line and "fault" in line]
chk.check(not faults, f"no fault logged {faults[:2]}")
truths = [hil.truth_decode(d) for _, d in rec["MOCA_SIM_TRUTH"]]
statuses = []
for _, d in rec["MOCA_STATUS"]:
    try:
        statuses.append(wholebody_status.decode(d))
    except Exception:  # noqa: BLE001
        pass
chk.check(truths and statuses, f"ground truth ({len(truths)}) and MOCA_STATUS ({len(statuses)}) received")
if truths:
    deg = math.degrees(truths[-1]["door_angle"])
    chk.check(deg >= DOOR_MIN_DEG, f"door at {deg:.1f} deg by the ground truth (at least {DOOR_MIN_DEG})")
if truths and statuses:
    est, true = statuses[-1].base_pose, truths[-1]["base_pose"]
    err = math.hypot(est[0] - true[0], est[1] - true[1])
    chk.check(err <= ODOM_TOL_M, f"odometry {est[0]:.3f}, {est[1]:.3f} vs true {true[0]:.3f}, {true[1]:.3f}: "
              f"{err * 1000:.1f} mm apart (limit {ODOM_TOL_M * 1000:.0f} mm)")

# The profile on the wire: the base cycle on every 7th tick of the bridge's 1 kHz loop (142.9 Hz
# on a kernel that holds 1 kHz). Inside user-mode-linux neither clock is the robot's: the loop
# falls behind the wall's 1 ms and ticks also without a new PANDA_STATUS (its own deadline), so
# the SYNCs on the trace are counted against the loop's own tick count (moca's exit summary).
syncs = [t for t, i, _ in frames if i == 0x080]
m = re.search(r"summary ticks=(\d+)", out)
if m and len(syncs) > 100:
    ticks = int(m.group(1))
    ratio = ticks / len(syncs)
    wall_ms = statistics.median(b - a for a, b in zip(syncs, syncs[1:])) * 1e3
    chk.check(abs(ratio - 7.0) < 0.07,
              f"SYNC every {ratio:.3f} loop ticks ({len(syncs)} SYNCs, {ticks} ticks; the profile: 7; "
              f"median {wall_ms:.2f} ms apart on this machine's wall clock)")
else:
    chk.check(False, f"SYNC on the wire ({len(syncs)} frames) and moca's tick summary ({m is not None})")
# 0.5 m/s (the profile's base limit) on a 0.127 m wheel, rolled at 45 deg by the mecanum rollers
# and turning: the wheel speed stays below (|vx| + |vy| + (lx + ly)|wz|) / r.
w_max = (0.5 * math.sqrt(2) + (0.2225 + 0.2045) * 0.8) / RADIUS
cps_max = w_max * COUNTS_PER_WHEEL_REV / (2 * math.pi)
for node in (1, 2, 3, 4):
    tv = [abs(int.from_bytes(d[2:6], "little", signed=True)) for _, i, d in frames if i == 0x200 + node and len(d) >= 6]
    peak = max(tv) if tv else 0
    chk.check(tv and 1000 < peak <= cps_max,
              f"node {node}: {len(tv)} RPDO1s, peak target {peak} counts/s (the profile's units: "
              f"moving, at most {cps_max:.0f})")
m = re.search(r"phase 3 started", out)
chk.check(m is not None, "the opening phase started")
chk.finish(f"the door mission with the SUMMIT-XL STEEL profile over {hil.IFACE} + LCM")
