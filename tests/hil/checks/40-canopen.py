#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
"""The Python canopen package over vcan: a master (RemoteNode) and a slave
(LocalNode) on separate sockets. SDO expedited upload and download, the
slave's heartbeat and the master's SYNC (both periodic through can-bcm)."""
import os
import sys
import threading
import time

import can
import canopen
from canopen.objectdictionary import ODVariable, ObjectDictionary, UNSIGNED8, UNSIGNED32

iface = os.environ.get("HIL_IFACE", "vcan0")
NODE = 0x21


def make_od():
    od = ObjectDictionary()
    dev = ODVariable("Device type", 0x1000, 0)
    dev.data_type = UNSIGNED32
    dev.default = 0x00020192  # CiA 402 drive profile
    od.add_object(dev)
    hb = ODVariable("Producer heartbeat time", 0x1017, 0)
    hb.data_type = canopen.objectdictionary.UNSIGNED16
    hb.default = 0
    od.add_object(hb)
    scratch = ODVariable("Scratch", 0x2000, 0)
    scratch.data_type = UNSIGNED8
    scratch.default = 0
    od.add_object(scratch)
    return od


failures = []

slave_net = canopen.Network()
slave_net.connect(interface="socketcan", channel=iface)
slave = canopen.LocalNode(NODE, make_od())
slave_net.add_node(slave)

master_net = canopen.Network()
master_net.connect(interface="socketcan", channel=iface)
drive = canopen.RemoteNode(NODE, make_od())
master_net.add_node(drive)

try:
    # SDO upload: the device type.
    got = drive.sdo[0x1000].raw
    if got != 0x00020192:
        failures.append(f"SDO upload 0x1000: got {got:#x}")
    # SDO download then upload.
    drive.sdo[0x2000].raw = 0x5A
    if slave.sdo[0x2000].raw != 0x5A:
        failures.append(f"SDO download 0x2000: slave holds {slave.sdo[0x2000].raw:#x}")

    # Heartbeat (periodic via can-bcm) from the slave, seen by the master.
    slave.nmt.state = "OPERATIONAL"
    slave.nmt.start_heartbeat(50)
    try:
        state = drive.nmt.wait_for_heartbeat(timeout=2.0)
        if state != "OPERATIONAL":
            failures.append(f"heartbeat state {state}, want OPERATIONAL")
    except canopen.nmt.NmtError as e:
        failures.append(f"no heartbeat: {e}")

    # SYNC (periodic via can-bcm) from the master, counted at the slave side.
    syncs = []
    lock = threading.Lock()

    def on_sync(msg):
        with lock:
            syncs.append(msg.timestamp)

    listener_bus = can.Bus(interface="socketcan", channel=iface,
                           can_filters=[{"can_id": 0x080, "can_mask": 0x7FF, "extended": False}])
    master_net.sync.start(0.02)
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        m = listener_bus.recv(timeout=0.5)
        if m is not None:
            on_sync(m)
    master_net.sync.stop()
    listener_bus.shutdown()
    n = len(syncs)
    gaps = sorted(b - a for a, b in zip(syncs, syncs[1:]))
    med = gaps[len(gaps) // 2] if gaps else float("nan")
    print(f"canopen: SDO ok={not failures}, heartbeat seen, {n} SYNC in 1 s (nominal 50), median gap {med * 1e3:.1f} ms")
    if n < 25 or not (0.018 <= med <= 0.022):
        failures.append(f"SYNC: {n} frames, median gap {med * 1e3:.1f} ms (want >= 25, 20 ms +- 10 %)")
finally:
    slave.nmt.stop_heartbeat()
    slave_net.disconnect()
    master_net.disconnect()

for f in failures:
    print("FAIL:", f)
sys.exit(1 if failures else 0)
