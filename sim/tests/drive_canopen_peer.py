"""A real CANopen master (the PyPI `canopen` package over python-can's socketcan) against one
virtual drive of moca-sim: boot-up, heartbeat, SDO set-up, the CiA 402 path to operation enabled,
velocity read back by SDO and by TPDO1 on SYNC, and an SDO abort. Invoked by
sim/tests/drive_canopen_peer.rs with: IFACE NODE_ID. Prints what it checked; exit 0 = pass.
"""
import struct
import sys
import threading
import time

import canopen

iface, node_id = sys.argv[1], int(sys.argv[2])
net = canopen.Network()
net.connect(interface="socketcan", channel=iface)
try:
    node = canopen.RemoteNode(node_id, canopen.ObjectDictionary())
    net.add_node(node)
    node.sdo.RESPONSE_TIMEOUT = 2.0

    node.nmt.send_command(0x82)  # reset communication: the drive sends its boot-up message
    node.nmt.wait_for_bootup(10)
    print("boot-up received")

    def write(index, sub, fmt, value):
        node.sdo.download(index, sub, struct.pack(fmt, value))

    def read(index, sub, fmt):
        return struct.unpack(fmt, node.sdo.upload(index, sub))[0]

    write(0x1017, 0, "<H", 100)
    state = node.nmt.wait_for_heartbeat(5)
    print("heartbeat state:", state)
    assert state == "PRE-OPERATIONAL", state

    write(0x6060, 0, "<b", 9)
    assert read(0x6061, 0, "<b") == 9
    sw = read(0x6041, 0, "<H")
    assert sw & 0x4F == 0x40, hex(sw)  # switch on disabled
    for cw, want in ((0x06, 0x21), (0x07, 0x23), (0x0F, 0x27)):
        write(0x6040, 0, "<H", cw)
        sw = read(0x6041, 0, "<H")
        assert sw & 0x6F == want, (hex(cw), hex(sw))
    print("operation enabled, statusword", hex(sw))

    write(0x60FF, 0, "<i", 10000)
    time.sleep(1.5)
    v = read(0x606C, 0, "<i")
    print("velocity actual by SDO:", v)
    assert v == 10000, v

    try:
        node.sdo.upload(0x2000, 0)
        raise AssertionError("no abort for a missing object")
    except canopen.SdoAbortedError as e:
        print("abort:", hex(e.code))
        assert e.code == 0x06020000

    got = []
    ev = threading.Event()

    def on_tpdo1(cob_id, data, ts):
        got.append(bytes(data))
        ev.set()

    net.subscribe(0x180 + node_id, on_tpdo1)
    node.nmt.state = "OPERATIONAL"
    time.sleep(0.2)
    net.sync.transmit()
    assert ev.wait(5), "no TPDO1 after SYNC"
    sw, v = struct.unpack("<Hi", got[0])
    print("TPDO1: statusword", hex(sw), "velocity", v)
    assert sw & 0x6F == 0x27 and v == 10000
    write(0x6040, 0, "<H", 0x02)  # quick stop
    time.sleep(0.5)
    assert read(0x606C, 0, "<i") == 0
    print("quick stop: stopped")
finally:
    net.disconnect()
print("canopen peer: 1 passed, 0 failed")
