#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
"""moca-sim's fault injection on vcan0, seen by a plain python-can listener: the four drives
boot and send heartbeats (--heartbeat-ms 50); at sim time 1 s node 2 faults (EMCY 0x2310,
statusword fault), node 3's heartbeat stops, node 4 goes silent (no heartbeat, no SDO answer);
node 1 carries on. moca-sim ends cleanly on SIGTERM.

moca-sim must be built on the host first (cargo build -p sim): $MOCA_SIM, else
$CARGO_TARGET_DIR/{release,debug}, else target/{release,debug} (tests/hil/lib/hil.py find_bin);
exit 77 (skip) if there is none.
"""
import os
import struct
import sys
import tempfile
import time

import can

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "lib"))
import hil  # noqa: E402

IFACE = hil.IFACE
URL = hil.lcm_url(7682)

(sim_bin,) = hil.need_bins(("moca-sim", "MOCA_SIM"))
tmp = tempfile.mkdtemp(prefix="hil-26-")
bus = can.Bus(channel=IFACE, interface="socketcan")
sim = hil.Proc([sim_bin, "--can", IFACE, "--lcm", URL, "--heartbeat-ms", "50", "--duration", "120",
                "--inject", "fault=0x2310:2@1.0", "--inject", "heartbeat-stop:3@1.0", "--inject", "silence:4@1.0"],
               os.path.join(tmp, "sim.log"))


def sdo_read(node, index, sub, timeout=1.0):
    bus.send(can.Message(arbitration_id=0x600 + node, is_extended_id=False,
                         data=[0x40, index & 0xFF, index >> 8, sub, 0, 0, 0, 0]))
    end = time.time() + timeout
    while time.time() < end:
        m = bus.recv(0.05)
        if m is not None and m.arbitration_id == 0x580 + node and m.data[0] & 0xE0 == 0x40:
            return struct.unpack("<I", bytes(m.data[4:8]))[0]
    return None


ok = False
try:
    before = {n: 0 for n in (1, 2, 3, 4)}
    bootups = set()
    emcy = None
    end = time.time() + 60
    while emcy is None and time.time() < end:
        m = bus.recv(0.1)
        if m is None:
            continue
        i = m.arbitration_id
        if 0x701 <= i <= 0x704:
            if m.data[0] == 0x00:
                bootups.add(i - 0x700)
            else:
                before[i - 0x700] += 1
        elif i == 0x082:
            emcy = bytes(m.data)
    print("boot-ups:", sorted(bootups), "heartbeats before the faults:", before)
    assert bootups == {1, 2, 3, 4}, bootups
    assert all(c >= 3 for c in before.values()), before
    assert emcy is not None, "no EMCY from node 2"
    code, reg = struct.unpack("<HB", emcy[:3])
    print("EMCY node 2: code 0x%04x register 0x%02x" % (code, reg))
    assert code == 0x2310 and reg & 0x01, (hex(code), hex(reg))

    after = {n: 0 for n in (1, 2, 3, 4)}
    other = []
    end = time.time() + 2.0
    while time.time() < end:
        m = bus.recv(0.1)
        if m is None:
            continue
        if 0x701 <= m.arbitration_id <= 0x704:
            after[m.arbitration_id - 0x700] += 1
        elif (m.arbitration_id & 0x7F) in (3, 4):
            other.append(hex(m.arbitration_id))
    print("heartbeats after:", after)
    assert after[1] >= 3 and after[2] >= 3, after
    assert after[3] == 0, "node 3 heartbeat did not stop"
    assert after[4] == 0, "node 4 not silent"
    sw2 = sdo_read(2, 0x6041, 0)
    sw1 = sdo_read(1, 0x6041, 0)
    sw4 = sdo_read(4, 0x6041, 0, timeout=0.5)
    print("statusword node 1 %s, node 2 %s, node 4 %s" % (sw1 and hex(sw1), sw2 and hex(sw2), sw4))
    assert sw2 is not None and sw2 & 0x4F == 0x08, "node 2 not in fault"
    assert sw1 is not None and sw1 & 0x4F == 0x40, "node 1 not switch on disabled"
    assert sw4 is None, "silent node 4 answered an SDO"
    ok = True
finally:
    bus.shutdown()
    rc = sim.end()
    log = sim.text()
    print(log.rstrip())
    print("moca-sim exit status:", rc)

assert ok
assert rc == 0, rc
assert "faults applied 3" in log, "report does not count the injections"
print("sim faults: 1 passed, 0 failed")
