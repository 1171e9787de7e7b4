#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
"""moca-sim on vcan0, a standard CANopen master against it: the Python `canopen` package
(PyPI, python-can's socketcan, needs can-bcm) drives the front-left drive (node 1) to operation
enabled (NMT reset communication -> boot-up, heartbeat 0x1017, SDO 0x6060 = 3 profile velocity,
controlword 0x06 / 0x07 / 0x0F by SDO, NMT start), sets a target velocity by RPDO1, reads it back
by SDO (0x606C) and by TPDO1 after SYNC, sees the wheel move the simulated base (ground truth on
LCM), quick-stops it, and ends moca-sim with SIGTERM (clean exit, report printed).

moca-sim must be built on the host first (cargo build -p sim); the binary is taken from
$MOCA_SIM, else $CARGO_TARGET_DIR/{release,debug}, else target/{release,debug}
(tests/hil/lib/hil.py find_bin). Exit 77 (skip) if there is none.
"""
import os
import re
import struct
import sys
import tempfile
import threading
import time

import canopen

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "lib"))
import hil  # noqa: E402

IFACE = hil.IFACE
URL = hil.lcm_url(7681)  # a port of its own
NODE = 1
TARGET = 15646  # counts/s: 1 wheel rad/s with the default 4096 counts x 24:1

(sim_bin,) = hil.need_bins(("moca-sim", "MOCA_SIM"))
tmp = tempfile.mkdtemp(prefix="hil-25-")

# ground truth: base pose x, y, yaw (moca.sim_ground_truth)
rec = hil.LcmRecorder(URL, ["MOCA_SIM_TRUTH"])


def truth():
    """[(utime, x, y, yaw)] so far."""
    out = []
    for _, d in rec["MOCA_SIM_TRUTH"]:
        g = hil.truth_decode(d)
        out.append((g["utime"], *g["base_pose"]))
    return out


# The shipped door scenario puts a velocity ripple on the wheels, and the drives
# report the world's encoders (0x606C, TPDO1): this check compares exact values,
# so it runs the same scenario with the ripple off.
with open(os.path.join(hil.REPO, "sim", "scenarios", "door.toml")) as f:
    scenario_text, n = re.subn(r"(?m)^velocity_noise_std\s*=\s*[0-9.eE+-]+", "velocity_noise_std = 0.0", f.read())
assert n == 1, "velocity_noise_std not found in sim/scenarios/door.toml"
scenario_path = os.path.join(tmp, "scenario.toml")
with open(scenario_path, "w") as f:
    f.write(scenario_text)

sim = hil.Proc([sim_bin, "--can", IFACE, "--lcm", URL, "--clock", "realtime", "--duration", "120",
                "--scenario", scenario_path], os.path.join(tmp, "sim.log"))
net = canopen.Network()
ok = False
try:
    net.connect(interface="socketcan", channel=IFACE)
    node = canopen.RemoteNode(NODE, canopen.ObjectDictionary())
    net.add_node(node)
    node.sdo.RESPONSE_TIMEOUT = 2.0
    time.sleep(0.5)
    assert sim.alive(), "moca-sim exited early"

    node.nmt.send_command(0x82)  # reset communication: boot-up again
    node.nmt.wait_for_bootup(10)
    print("boot-up received from node", NODE)

    def write(index, sub, fmt, value):
        node.sdo.download(index, sub, struct.pack(fmt, value))

    def read(index, sub, fmt):
        return struct.unpack(fmt, node.sdo.upload(index, sub))[0]

    write(0x1017, 0, "<H", 100)
    state = node.nmt.wait_for_heartbeat(5)
    assert state == "PRE-OPERATIONAL", state
    print("heartbeat:", state)

    write(0x6060, 0, "<b", 3)  # profile velocity
    assert read(0x6061, 0, "<b") == 3
    sw = read(0x6041, 0, "<H")
    assert sw & 0x4F == 0x40, hex(sw)  # switch on disabled
    for cw, want in ((0x06, 0x21), (0x07, 0x23), (0x0F, 0x27)):
        write(0x6040, 0, "<H", cw)
        sw = read(0x6041, 0, "<H")
        assert sw & 0x6F == want, (hex(cw), hex(sw))
    print("operation enabled, statusword", hex(sw))

    node.nmt.state = "OPERATIONAL"
    time.sleep(0.2)
    base0 = truth()[-1] if truth() else None
    # RPDO1 (product mapping): controlword u16 + target velocity i32, acts on reception
    net.send_message(0x200 + NODE, struct.pack("<Hi", 0x0F, TARGET))
    # the wheel follows with the drive's lag (50 ms) by sim time; under UML on a loaded host the
    # sim can run slower than the wall clock, so poll (bounded)
    v, end = None, time.time() + 20
    while v != TARGET and time.time() < end:
        time.sleep(0.2)
        v = read(0x606C, 0, "<i")
    print("velocity actual by SDO:", v)
    assert v == TARGET, v
    assert read(0x60FF, 0, "<i") == TARGET

    got = []
    ev = threading.Event()

    def on_tpdo1(cob_id, data, ts):
        got.append(bytes(data))
        ev.set()

    net.subscribe(0x180 + NODE, on_tpdo1)
    net.sync.transmit()
    assert ev.wait(5), "no TPDO1 after SYNC"
    sw, v = struct.unpack("<Hi", got[0][:6])
    print("TPDO1: statusword", hex(sw), "velocity", v)
    assert sw & 0x6F == 0x27 and v == TARGET, (hex(sw), v)

    # the wheel moved the simulated base: FL alone at +1 rad/s gives vx = r/4 = 0.03 m/s
    # forward and a clockwise yaw rate (mecanum forward kinematics)
    # ground truth at 100 Hz: at least 100 messages (1 s of sim time; the release build reaches
    # this point sooner than that)
    end = time.time() + 20
    while len(truth()) <= 100 and time.time() < end:
        time.sleep(0.1)
    assert base0 is not None and len(truth()) > 100, "no ground truth on LCM"
    end = time.time() + 20
    while truth()[-1][1] - base0[1] < 0.012 and time.time() < end:
        time.sleep(0.2)
    base1 = truth()[-1]
    dx, dyaw = base1[1] - base0[1], base1[3] - base0[3]
    print("base moved: dx %.4f m, dyaw %.4f rad in %.2f s sim" % (dx, dyaw, (base1[0] - base0[0]) / 1e6))
    assert dx > 0.01 and dyaw < -0.02, (dx, dyaw)

    write(0x6040, 0, "<H", 0x02)  # quick stop
    v, end = None, time.time() + 20
    while v != 0 and time.time() < end:
        time.sleep(0.2)
        v = read(0x606C, 0, "<i")
    assert v == 0, v
    print("quick stop: stopped")
    ok = True
finally:
    net.disconnect()
    rc = sim.end()
    rec.close()
    log = sim.text()
    print(log.rstrip())
    print("moca-sim exit status:", rc)

assert ok
assert rc == 0, rc
assert "ticks" in log and "CAN rx" in log, "no run report from moca-sim"
print("sim canopen: 1 passed, 0 failed")
