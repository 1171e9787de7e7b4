#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
"""Real peers (issue 6, HIL item 4): the candump trace of a real run, decoded with the product's
DBC (protocol/dbc/moca_base.dbc) by cantools, and the bridge's telemetry decoded by an
lcm-gen-generated peer.

moca-sim (--clock lockstep) + `moca run` on the door mission over vcan0 and LCM; after phase 0
(locomotion) has run RUN_S seconds, SIGTERM (controlled stop). Then, over the whole trace:

- every frame's id is in the DBC, and every frame decodes with it (strict: length and ranges);
  cantools' RPDO1 / TPDO1 values equal a plain struct decode of the same bytes;
- NMT: only CiA 301 commands (start 0x01, stop 0x02, pre-op 0x80, reset 0x81/0x82) to node 0 or
  the drives 1-4;
- RPDO1 (bridge -> drive): controlword only CiA 402 commands the bridge is meant to send
  (disable voltage 0x0000, quick stop 0x0002, shutdown 0x0006, switch on 0x0007, enable
  operation 0x000F, and the fault-reset edge 0x0080); per drive the enable sequence
  0x0006 -> 0x0007 -> 0x000F in that order; at the end quick stop then disable voltage; target
  velocity within the wheel speed the bridge's base limits allow (8.74 wheel rad/s = 136.8k
  counts/s, +10 %), and 0 whenever the controlword is not enable operation;
- TPDO1 (drive -> bridge): statusword a CiA 402 state; operation enabled reached by every drive;
- heartbeats: NMT state only boot-up 0x00, stopped 0x04, operational 0x05, pre-operational 0x7F;
  every drive operational after the NMT start;
- SDO: every request of the bridge (0x600 + n) is answered (0x580 + n) for the same index and
  sub-index, none aborted (command 0x80); no EMCY in this healthy run;
- MOCA_STATUS decoded with lcm-gen's Python class of protocol/lcm/moca/wholebody_status.lcm:
  every message decodes, utime never goes back, run_state RUNNING and phase LOCOMOTION while
  the base drives, q / dq finite; the largest |wheel_target| (wheel rad/s, in moca-sim's units
  and wheel directions) matches the largest |RPDO1 target| within 15 % + 200 counts/s.

Binaries: tests/hil/lib/hil.py find_bin. Exit 77 if one is missing.
"""
import math
import os
import signal
import struct
import sys
import tempfile
import time

import cantools

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "lib"))
import hil  # noqa: E402

URL = hil.lcm_url(7727)
RUN_S = 4.0
NODES = (1, 2, 3, 4)
DIRECTION = {1: 1, 2: -1, 3: 1, 4: -1}  # moca-sim's (and the bridge's) wheel_direction
COUNTS_PER_WHEEL_RAD = 24 * 4096 / (2 * math.pi)
W_MAX = (math.sqrt(2) * 0.5 + (0.2225 + 0.2045) * 0.8) / 0.12  # see 52-run-faults-more.py
COUNTS_MAX = 1.1 * W_MAX * COUNTS_PER_WHEEL_RAD
CONTROLWORDS = {0x0000: "disable voltage", 0x0002: "quick stop", 0x0006: "shutdown", 0x0007: "switch on",
                0x000F: "enable operation", 0x0080: "fault reset"}
HB_STATES = {0x00: "boot-up", 0x04: "stopped", 0x05: "operational", 0x7F: "pre-operational"}


def cia402_state(sw):
    for mask, val, name in [(0x4F, 0x00, "not ready"), (0x4F, 0x40, "switch on disabled"),
                            (0x6F, 0x21, "ready to switch on"), (0x6F, 0x23, "switched on"),
                            (0x6F, 0x27, "operation enabled"), (0x6F, 0x07, "quick stop active"),
                            (0x4F, 0x0F, "fault reaction active"), (0x4F, 0x08, "fault")]:
        if sw & mask == val:
            return name
    return None


moca, sim = hil.need_bins(("moca", "MOCA_BIN"), ("moca-sim", "MOCA_SIM"))
tmp = tempfile.mkdtemp(prefix="hil-dbc-trace-")
hil.lcm_types(tmp)
from moca import wholebody_status  # noqa: E402

db = cantools.database.load_file(os.path.join(hil.REPO, "protocol", "dbc", "moca_base.dbc"), strict=True)
cfg = hil.moca_sim_config(tmp, URL, hb_consumer_ms=2000)
rec = hil.LcmRecorder(URL, ["MOCA_STATUS"])
c = hil.Checker("checks/27-dbc-trace.py")
check = c.check

s = hil.RunSession("dbc", tmp, cfg, URL, moca, sim, status_timeout_ms=1000)
ok = check(s.moca.wait_for(r"phase 0 started", 120), "moca run: phase 0 started")
t_drive = time.time()
if ok:
    time.sleep(RUN_S)
t_term = time.time()
s.moca.signal(signal.SIGTERM)
rc = s.moca.wait(30)
check(rc == 0, f"moca run exit {rc} after SIGTERM (want 0)")
s.end()
rec.close()
frames = s.dump.frames()
print(f"trace: {len(frames)} frames, {s.dump.path}")
check(len(frames) > 200, f"{len(frames)} frames in the trace")

# ---- every frame through the DBC
decoded = []
unknown, failed = {}, []
for t, i, d in frames:
    try:
        msg = db.get_message_by_frame_id(i)
    except KeyError:
        unknown[hex(i)] = unknown.get(hex(i), 0) + 1
        continue
    try:
        sig = msg.decode(d, decode_choices=False, scaling=True)
    except Exception as e:  # cantools raises several types for bad lengths / values
        failed.append((hex(i), d.hex(), str(e)))
        continue
    decoded.append((t, i, msg.name, sig))
check(not unknown, f"every frame id is in moca_base.dbc (not: {unknown})")
check(not failed, f"every frame decodes with the DBC ({len(decoded)} did; failed: {failed[:3]})")
names = {}
for _, _, n, _ in decoded:
    names[n] = names.get(n, 0) + 1
print("frames by DBC message:", dict(sorted(names.items())))

# ---- NMT
nmt = [(sg["NMT_Command"], sg["NMT_Node"]) for t, i, n, sg in decoded if n == "NMT"]
check(nmt and all(cmd in (0x01, 0x02, 0x80, 0x81, 0x82) and node in (0, *NODES) for cmd, node in nmt),
      f"NMT commands legal: {sorted(set(nmt))}")

# ---- RPDO1
for node in NODES:
    rp = []
    for t, i, n, sg in decoded:
        if n == f"RPDO1_{node}":
            rp.append((t, int(sg["Controlword"]), int(sg["TargetVelocity"])))
    raw = [(t, cw, v) for t, cw, v in hil.rpdo1(frames, node)]
    check(rp == raw, f"node {node}: cantools' RPDO1 decode == struct decode ({len(rp)} frames)")
    cws = sorted({cw for _, cw, _ in rp})
    check(rp and all(cw in CONTROLWORDS for cw in cws),
          f"node {node}: controlwords {[hex(x) for x in cws]} are CiA 402 commands {[CONTROLWORDS.get(x, '?') for x in cws]}")
    seq = []
    for _, cw, _ in rp:
        if not seq or seq[-1] != cw:
            seq.append(cw)
    try:
        seq.index(0x0F, seq.index(0x07, seq.index(0x06)))
        order_ok = True
    except ValueError:
        order_ok = False
    check(order_ok, f"node {node}: enable sequence 0x06 -> 0x07 -> 0x0F (controlword changes {[hex(x) for x in seq[:12]]})")
    tail = seq[-2:]
    check(tail == [0x02, 0x00], f"node {node}: the run ends with quick stop then disable voltage (last changes {[hex(x) for x in seq[-4:]]})")
    vmax = max((abs(v) for _, _, v in rp), default=0)
    check(vmax > 0 and vmax <= COUNTS_MAX, f"node {node}: |target velocity| max {vmax} counts/s, within (0, {COUNTS_MAX:.0f}]")
    bad = [(round(t - t_drive, 3), hex(cw), v) for t, cw, v in rp if cw != 0x0F and v != 0]
    check(not bad, f"node {node}: target 0 whenever the controlword is not enable operation: {bad[:3]}")

# ---- TPDO1
for node in NODES:
    sws = [int(sg["Statusword"]) for t, i, n, sg in decoded if n == f"TPDO1_{node}"]
    states = {cia402_state(x) for x in sws}
    check(sws and None not in states, f"node {node}: TPDO1 statuswords are CiA 402 states: {sorted(map(str, states))}")
    check("operation enabled" in states, f"node {node}: reached operation enabled")
    raw = [struct.unpack("<H", d[:2])[0] for t, i, d in frames if i == 0x180 + node]
    check(raw == sws, f"node {node}: cantools' TPDO1 statusword == struct decode")

# ---- heartbeats
for node in NODES:
    hb = [int(sg["NMT_State"]) for t, i, n, sg in decoded if n == f"Heartbeat_{node}"]
    check(hb and set(hb) <= set(HB_STATES), f"node {node}: heartbeat states {sorted({HB_STATES.get(x, hex(x)) for x in hb})}")
    check(0x05 in hb, f"node {node}: operational after the NMT start")

# ---- SDO
for node in NODES:
    req = [(t, int(sg["SDO_Command"]), int(sg["SDO_Index"]), int(sg["SDO_SubIndex"])) for t, i, n, sg in decoded
           if n == f"SDO_RX_{node}"]
    rsp = [(t, int(sg["SDO_Command"]), int(sg["SDO_Index"]), int(sg["SDO_SubIndex"])) for t, i, n, sg in decoded
           if n == f"SDO_TX_{node}"]
    unanswered = [(hex(ix), sub) for t, cmd, ix, sub in req
                  if not any(tr >= t and ir == ix and sr == sub for tr, cr, ir, sr in rsp)]
    aborts = [(hex(ix), sub) for t, cmd, ix, sub in rsp if cmd == 0x80]
    check(req and not unanswered and not aborts,
          f"node {node}: {len(req)} SDO requests, all answered, none aborted (unanswered {unanswered[:3]}, aborts {aborts[:3]})")
emcy = [(n, sg) for t, i, n, sg in decoded if n.startswith("EMCY_")]
check(not emcy, f"no EMCY in a healthy run: {emcy[:3]}")

# ---- the lcm-gen peer: MOCA_STATUS
msgs, bad = [], 0
for t, d in rec["MOCA_STATUS"]:
    try:
        msgs.append((t, wholebody_status.decode(d)))
    except ValueError:
        bad += 1
check(msgs and bad == 0, f"MOCA_STATUS: {len(msgs)} messages decode with lcm-gen's class, {bad} do not")
ut = [m.utime for _, m in msgs]
back = [(k, b - a) for k, (a, b) in enumerate(zip(ut, ut[1:])) if b < a]
check(not back, f"MOCA_STATUS: utime never goes back ({len(back)} steps back of {len(ut)},"
      f" largest {min((d for _, d in back), default=0) / 1e3:.1f} ms, first at #{back[0][0] if back else None};"
      f" utime range {ut[0] if ut else None}..{ut[-1] if ut else None})", case="status-utime")
drive = [m for t, m in msgs if t_drive + 0.5 <= t <= t_term]
check(drive and all(m.run_state == wholebody_status.RUN_RUNNING and m.phase == wholebody_status.PHASE_LOCOMOTION
                    for m in drive), f"MOCA_STATUS: RUNNING in LOCOMOTION while driving ({len(drive)} samples)")
check(all(math.isfinite(x) for _, m in msgs for x in list(m.q) + list(m.dq)), "MOCA_STATUS: q, dq finite")
for node, k in zip(NODES, range(4)):
    w = max((abs(m.wheel_target[k]) for m in drive), default=0.0) * COUNTS_PER_WHEEL_RAD
    v = max((abs(cv) for t, cw, cv in hil.rpdo1(frames, node, t_drive + 0.5) if t <= t_term), default=0)
    check(abs(w - v) <= 0.15 * max(w, v) + 200,
          f"node {node}: peak |wheel_target| {w:.0f} counts/s (telemetry) vs peak |RPDO1 target| {v} counts/s")
    # direction: the sign of the RPDO1 target is the telemetry's times the wheel direction
    pairs = [(m.wheel_target[k], DIRECTION[node]) for m in drive if abs(m.wheel_target[k]) > 0.5]
    rp = [cv for t, cw, cv in hil.rpdo1(frames, node, t_drive + 0.5) if t <= t_term and abs(cv) > 0.5 * COUNTS_PER_WHEEL_RAD]
    if pairs and rp:
        sign_t = 1 if sum(a * dd for a, dd in pairs) > 0 else -1
        sign_r = 1 if sum(rp) > 0 else -1
        check(sign_t == sign_r, f"node {node}: RPDO1 target sign {sign_r} = wheel_target sign x direction {sign_t}")

print("logs in", tmp)
c.finish("candump trace decoded with moca_base.dbc; MOCA_STATUS decoded with lcm-gen's class")
