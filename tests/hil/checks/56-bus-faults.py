#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
# hil-timeout: 1500
"""The base's bus faults classified (issue 15), one session of the door mission (moca-sim
--clock lockstep on vcan0 + LCM, `moca run` without --exit-after-mission):

- burst: mid-locomotion, error frames at warning and error-passive level (cansend of
  error-flagged frames, CAN_ERR_FLAG | CAN_ERR_CRTL / PROT / ACK: vcan carries them to every
  socket with an error filter, as a real controller's would arrive) -> MOCA_STATUS counts them
  (can_error_frames, can_bus_warnings, can_bus_state WARNING / PASSIVE, then ACTIVE again), no
  fault bit, still RUNNING, and no quick stop on the trace: the wheels keep their targets;
- down: `ip link set vcan0 down` mid-run -> a fault that names the interface ("CAN interface
  vcan0 is down", MOCA_EVENT, its utime against the time of the command), not a heartbeat loss;
  MOCA_STATUS can_bus_state DOWN; `ip link set vcan0 up`, the drives' heartbeats back (a new
  candump: candump itself exits when its interface goes down), MOCA_RESUME acknowledging
  MOCA_STATUS fault_flags -> resumed, every drive commanded to operation enabled again, the
  mission completes (door open by the ground truth);
- reboot (a session of its own): drive 3 reboots mid-run (moca-sim --inject reboot:3@T, a
  brown-out: every object at its power-on default, then the boot-up heartbeat 0x703 = 0x00)
  -> the fault names the reboot, the master configures it again (SDO writes to 0x603 after the
  boot-up on the trace, then an NMT start to node 3), MOCA_RESUME -> every drive commanded to
  operation enabled, the mission completes.

Prints `down: fault X ms after the trace's last frame` (the interface went down after it). HIL_BUS_CASES=burst-down,reboot (default both).
Binaries: tests/hil/lib/hil.py find_bin.
"""
import math
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "lib"))
import hil  # noqa: E402

PORT = 7756
URL = hil.lcm_url(PORT)
IFACE = hil.IFACE
# The figure: the fault within 50 ms. In user-mode-linux single stalls of ~190 ms were
# seen on this loaded host (tests/hil/README.md), so the check allows HIL_STOP_LIMIT_MS there.
LIMIT_MS = float(os.environ.get("HIL_STOP_LIMIT_MS", "300" if hil.IN_UML else "0"))
DOWN_LIMIT_MS = 50 + LIMIT_MS
DOOR_TIMEOUT_S = 600
CASES = os.environ.get("HIL_BUS_CASES", "burst-down,reboot").split(",")
# Sim time of the reboot: after the start (moca runs after ~2-3 s of sim time), mid-mission.
REBOOT_AT_S = 6.0

moca, sim = hil.need_bins(("moca", "MOCA_BIN"), ("moca-sim", "MOCA_SIM"))
tmp = tempfile.mkdtemp(prefix="hil-bus-faults-")
hil.lcm_types(tmp)
from moca import event, resume_command, wholebody_status  # noqa: E402

cfg = hil.moca_sim_config(tmp, URL, hb_consumer_ms=2000)
rec = hil.LcmRecorder(URL, ["MOCA_STATUS", "MOCA_EVENT", "MOCA_SIM_TRUTH"])
c = hil.Checker("checks/56-bus-faults.py")
check = c.check
W = wholebody_status


def statuses(after):
    return rec.decoded("MOCA_STATUS", W, after)


def events(after):
    return [e for e in rec.decoded("MOCA_EVENT", event) if e.utime * 1e-6 >= after]


def cansend(frame):
    subprocess.run(["cansend", IFACE, frame], check=True)


def resume(tag, after):
    """MOCA_RESUME acknowledging the last MOCA_STATUS fault_flags; True once moca says resumed."""
    st = statuses(after)
    flags = st[-1].fault_flags if st else -1
    ok = hil.send_resume(rec, s.moca, resume_command, flags)
    check(ok, f"{tag}: MOCA_RESUME (acknowledging 0x{flags:x}) resumed")
    return ok


def door_done(tag, case=None):
    """The mission completes; `case`: the known-failures part these two checks belong to."""
    done = s.moca.wait_for(r"mission complete|fault: joint \d+ at", DOOR_TIMEOUT_S) and "mission complete" in s.moca.text()
    check(done, f"{tag}: the mission completes after the resume", case=case)
    truths = [hil.truth_decode(d) for _, d in rec["MOCA_SIM_TRUTH"] if d]
    if truths:
        deg = math.degrees(truths[-1]["door_angle"])
        print(f"{tag}: door at {deg:.1f} deg by the ground truth")
        # The mission commands 90 deg and asks for 80 (3 deg allowed for the bridge's estimate).
        check(77.0 <= deg <= 92.0, f"{tag}: the door open at least 77 deg ({deg:.1f})", case=case)


s = None
if "burst-down" in CASES:
    s = hil.RunSession("bus", tmp, cfg, URL, moca, sim, status_timeout_ms=1000, truth_hz=20)
    try:
        ok = s.moca.wait_for(r"phase 0 started", 120)
        check(ok, "running, phase 0 started")
        time.sleep(2.0)

        # ---- burst: error frames that must only count.
        # CAN_ERR_FLAG 0x20000000 | class; data[1] the controller detail, data[6..7] the counters.
        burst = [
            "20000204#0008000000006000",  # CRTL | CNT: TX warning, TX errors 96
            "20000088#0000080A00000000",  # PROT | BUSERROR: a bit stuffing error in the data field
            "20000204#0020000000008000",  # CRTL | CNT: TX passive, TX errors 128
            "20000020#0000000000000000",  # ACK: no acknowledge
        ]
        n_burst = 40
        t_burst = time.time()
        for k in range(n_burst):
            cansend(burst[k % len(burst)])
        cansend("20000004#0040000000000000")  # CRTL: back to error active
        n_sent = n_burst + 1
        t_burst_end = time.time()
        time.sleep(1.5)
        st = statuses(t_burst)
        states = {x.can_bus_state for x in st}
        last = st[-1] if st else None
        print(f"burst: {n_sent} error frames in {1e3 * (t_burst_end - t_burst):.0f} ms; states seen {sorted(states)}; "
              f"last status: error frames {last and last.can_error_frames}, warnings {last and last.can_bus_warnings}")
        check(last is not None and last.can_error_frames == n_sent and last.can_bus_warnings == n_sent,
              f"burst: MOCA_STATUS counts the {n_sent} error frames, all without a stop")
        check(W.CAN_STATE_WARNING in states or W.CAN_STATE_PASSIVE in states,
              "burst: MOCA_STATUS can_bus_state showed WARNING or PASSIVE during the burst")
        check(last is not None and last.can_bus_state == W.CAN_STATE_ACTIVE, "burst: error active again after it")
        check(st and all(x.fault_flags == 0 and x.run_state == W.RUN_RUNNING for x in st),
              "burst: no fault bit, RUNNING throughout")
        fr = s.frames()
        stops = [n for n in range(1, 5) if hil.first_quick_stop(fr, n, t_burst) is not None]
        check(not stops, f"burst: no quick stop on the trace (nodes stopped: {stops})")
        moving = any(v not in (0, None) for n in range(1, 5) for t, cw, v in hil.rpdo1(fr, n, t_burst_end))
        check(moving, "burst: the wheels keep nonzero targets after it")
        check("error frames counted" in s.moca.text(), "burst: logged as counted")

        # ---- down: the interface goes away under moca.
        t_down = time.time()
        subprocess.run(["ip", "link", "set", IFACE, "down"], check=True)
        t_down_done = time.time()
        time.sleep(1.0)
        ev = [e for e in events(t_down - 0.01) if e.severity == event.SEVERITY_FAULT]
        named = [e for e in ev if f"CAN interface {IFACE} is down" in e.reason]
        first = ev[0] if ev else None
        # When the interface went down, from the candump trace: after its last frame (traffic
        # flows every millisecond or so; candump itself exits once the interface is down).
        # `ip` starting up takes a while in UML, so the command's own times bracket it loosely.
        t_fault = named[0].utime * 1e-6 if named else None
        last = [t for t, i, d in s.frames() if t_fault is None or t <= t_fault]
        t_last = max(last) if last else t_down
        dt_ms = (t_fault - t_last) * 1e3 if named else None
        print(f"down: fault {None if dt_ms is None else round(dt_ms, 1)} ms after the trace's last frame "
              f"({None if t_fault is None else round((t_fault - t_down) * 1e3, 1)} ms after `ip link set down` started, "
              f"{None if t_fault is None else round((t_fault - t_down_done) * 1e3, 1)} ms after it returned; it took "
              f"{1e3 * (t_down_done - t_down):.0f} ms): {named[0].reason if named else first and first.reason}")
        check(named and first is named[0], "down: the first fault names the interface (not a heartbeat loss)")
        check(dt_ms is not None and dt_ms <= DOWN_LIMIT_MS,
              f"down: the fault within {DOWN_LIMIT_MS:.0f} ms of the trace's last frame ({dt_ms} ms)")
        st = statuses(t_down + 0.2)
        check(st and st[-1].can_bus_state == W.CAN_STATE_DOWN and st[-1].fault_flags & W.FAULT_CAN_BUS,
              "down: MOCA_STATUS can_bus_state DOWN, FAULT_CAN_BUS")

        subprocess.run(["ip", "link", "set", IFACE, "up"], check=True)
        t_up = time.time()
        dump2 = hil.Candump(os.path.join(tmp, "bus-after-up.candump"))
        end = time.time() + 30
        while time.time() < end and not all(any(i == 0x700 + n for t, i, d in dump2.frames()) for n in range(1, 5)):
            time.sleep(0.2)
        check(s.moca.wait_for(rf"CAN interface {IFACE} is up again", 10), "down: the return logged")
        time.sleep(0.3)
        flags = (statuses(t_up)[-1].fault_flags if statuses(t_up) else 0) | W.FAULT_CAN_BUS
        t_resume = time.time()
        resumed = hil.send_resume(rec, s.moca, resume_command, flags)
        check(resumed, f"down: MOCA_RESUME (acknowledging 0x{flags:x}) resumed")
        time.sleep(1.0)
        fr2 = dump2.frames()
        enabled = all(any(cw & 0x8F == 0x0F for t, cw, v in hil.rpdo1(fr2, n, t_resume)) for n in range(1, 5))
        check(enabled, "down: every drive commanded to operation enabled again (0x000F)")
        done = s.moca.wait_for(r"mission complete", DOOR_TIMEOUT_S)
        check(done, "down: the mission completes after the resume")
        truths = [hil.truth_decode(d) for _, d in rec["MOCA_SIM_TRUTH"]]
        if truths:
            deg = math.degrees(truths[-1]["door_angle"])
            print(f"down: door at {deg:.1f} deg by the ground truth")
            check(77.0 <= deg <= 92.0, f"down: the door open at least 77 deg ({deg:.1f})")
        dump2.stop()
    finally:
        subprocess.run(["ip", "link", "set", IFACE, "up"])
        print("exit", s.end())

if "reboot" in CASES:
    s = hil.RunSession("reboot", tmp, cfg, URL, moca, sim, status_timeout_ms=1000, truth_hz=20,
                       sim_args=["--inject", f"reboot:3@{REBOOT_AT_S}"])
    try:
        ok = s.moca.wait_for(r"phase 0 started", 120)
        check(ok, "reboot: running, phase 0 started")
        ok = s.moca.wait_for(r"fault: drive 3 rebooted", 120)
        check(ok, "reboot: the fault names drive 3's reboot")
        out = s.moca.text()
        check(out.find("phase 0 started") < out.find("drive 3 rebooted"), "reboot: it came mid-run (after the start)")
        check(s.moca.wait_for(r"drive 3: configured", 30), "reboot: drive 3 configured again")
        time.sleep(0.5)
        fr = s.frames()
        boot = [t for t, i, d in fr if i == 0x703 and d == b"\x00"]
        t_boot = boot[-1] if boot else None
        sdo = [t for t, i, d in fr if i == 0x603 and t_boot and t > t_boot]
        start = [t for t, i, d in fr if i == 0x000 and d == b"\x01\x03" and t_boot and t > t_boot]
        print(f"reboot: boot-up at {t_boot}, {len(sdo)} SDO requests to node 3 after it, NMT start to node 3 at {start[:1]}")
        # After node 3 was first commanded to operation enabled: the reboot's, not the start's.
        t_enabled = next((t for t, cw, v in hil.rpdo1(fr, 3) if cw & 0x8F == 0x0F), None)
        check(t_enabled and t_boot and t_boot > t_enabled,
              f"reboot: a boot-up from node 3 mid-run on the trace ({len(boot)} in all)")
        check(len(sdo) >= 10, f"reboot: the full SDO configuration again ({len(sdo)} requests to 0x603)")
        check(start, "reboot: NMT start to node 3 alone after it")
        t_resume = time.time()
        if resume("reboot", t_resume - 1.0):
            time.sleep(1.5)
            fr = s.frames()
            enabled = all(any(cw & 0x8F == 0x0F for t, cw, v in hil.rpdo1(fr, n, t_resume)) for n in range(1, 5))
            check(enabled, "reboot: every drive commanded to operation enabled again (0x000F)")
            door_done("reboot", case="reboot-mission")
    finally:
        print("exit", s.end())
rec.close()
print("logs in", tmp)
c.finish(f"bus faults {CASES}")
