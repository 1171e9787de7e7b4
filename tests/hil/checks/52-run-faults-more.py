#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
# hil-timeout: 720
"""More faults over the wires (issue 6, HIL item 3), with the bridge and the sim as separate
processes: moca-sim --clock lockstep on vcan0 + LCM, `moca run` on the door mission (as
51-run-faults.py; watchdogs widened for user-mode-linux: --status-timeout-ms 1000, heartbeat
consumer 2000 ms). Each case starts a fresh pair, waits for phase 0 (locomotion: the base is
driving) and checks on a candump trace, on the LCM traffic and on the bridge's log:

- emcy: an EMCY 0x4210 (temperature) from drive 3's COB-ID (python-can; the drive itself stays
  in operation enabled) -> every drive gets quick stop + target 0 within STOP_LIMIT_MS of the
  EMCY frame in the trace, the arm's controlled stop commanded on every status (the arm still
  within 1 s), the EMCY and the fault are logged;
  MOCA_RESUME while the EMCY is active is refused; after the drive's "error reset" EMCY
  (0x0000) MOCA_RESUME resumes: torque commands again, every drive commanded to 0x000F;
- drive-fault: moca-sim --inject fault=0x2310:3@T (EMCY 0x2310, the drive's statusword goes to
  fault) -> as above, from the sim's EMCY frame (drive 3 itself, in fault and braking by its own
  fault reaction, may get disable voltage instead of the quick stop); MOCA_RESUME sends the fault-reset edge
  (controlword bit 7) to drive 3, which reports operation enabled again (TPDO1 statusword);
- flood: FLOOD_S of frames on unknown identifiers (bursts of 300 by cangen -I 7FF -g 0 every
  0.25 s, plus python-can frames on random 11-bit ids of other node-ids, 29-bit ids and remote
  frames; the achieved rates are printed) -> the bridge
  keeps running without a fault or a quick stop, RPDO1s and torque commands keep coming (gaps
  below FLOOD_GAP_MS), telemetry RUNNING; the frames on unknown identifiers are counted (summary
  can_unknown_frames, against the trace's frames on function codes the product does not use);
- lcm-junk: empty, short, random, truncated and wrong-fingerprint messages on MOCA_MODE_CMD,
  MOCA_TARGET_CMD, MOCA_GRIPPER_CMD, MOCA_STOP and MOCA_RESUME -> the bridge keeps running, no
  stop, the mission keeps leading (the status phase never turns MANUAL), each message counted
  in commands_refused (summary line), and the refusals logged while running;
- nan-command: ee targets with NaN / inf in the position or quaternion, a mode command with a
  NaN transition -> refused (counted, logged), the mission keeps leading; then a valid ee target
  (the measured pose + 2 cm up) is taken: phase MANUAL, target reached in the telemetry;
- estop: MOCA_STOP (the stop path of the e-stop over LCM; the GPIO e-stop itself is tested with
  embedded-hal-mock in Rust) -> quick stop + target 0 within STOP_LIMIT_MS of the publish, the
  arm's controlled stop commanded (still within 1 s), "stop requested by MOCA_STOP" logged, run_state STOPPED with
  FAULT_ESTOP in the telemetry; MOCA_RESUME -> resumed, torque and 0x000F again.

emcy, drive-fault and estop also check the hold: from where the arm came to rest (1 s of arm time
after the event) the TCP stays within HOLD_MM = 2 mm for HOLD_S = 10 s of sim time by the sim's
ground truth (MOCA_SIM_TRUTH; the base is quick-stopped, so that is the arm's hold).

In every case each torque command on PANDA_COMMAND (lcm-gen's drake.lcmt_panda_command) is
finite, within Franka's |tau| limits and within 1000 Nm/s of the previous one over the arm time
between the statuses they answered (the first one from zero; the first after a resume from the stop's last), and every RPDO1 target velocity is within the wheel speed
that the bridge's base limits allow (|v| <= 0.5 m/s, |wz| <= 0.8 rad/s -> 8.74 wheel rad/s =
136.8k counts/s, +10 %). Stop times (quick stop in the trace after the event) are printed as
"stop-time CASE node N: X ms".

Bounds: STOP_LIMIT_MS = 10 ms (one base cycle) + HIL_STOP_LIMIT_MS (default 150: user-mode-linux
stalls). Cases: HIL_RUN_FAULTS=emcy,flood (default all). A case's part that fails today for a
recorded reason is listed in tests/hil/known-failures as `checks/52-run-faults-more.py:PART`
(reported XFAIL here, not a failure).
"""
import math
import os
import random
import re
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time

import can

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "lib"))
import hil  # noqa: E402

URL = hil.lcm_url(7753)
# Slack for the machine: 150 ms natively; inside user-mode-linux on a loaded 2-core host single
# stalls of 190 ms were measured on the trace (status loss stopped at 1189 ms for a 1000 ms
# watchdog; moca's own summary showed ticks of up to 675 ms), so 300 ms there.
LIMIT_MS = float(os.environ.get("HIL_STOP_LIMIT_MS", "300" if hil.IN_UML else "150"))
STOP_LIMIT_MS = 10 + LIMIT_MS
STATUS_TIMEOUT_MS = 1000
HB_CONSUMER_MS = 2000
FLOOD_S = 4.0
# The guest has one CPU: the flood's senders starve the lockstep sim, so arm statuses, and with
# them the bridge's ticks and its base cycle (every 10th tick), slow down (a 1385 ms RPDO1 gap was
# seen with bursts of 500). The bound on gaps in RPDO1s and torque commands during the flood is
# therefore 2 x the status timeout; that the bridge neither faults nor quick-stops is the strict part.
FLOOD_GAP_MS = 2 * 1000
# Wheel speed bound from the bridge's default [limits.base] and the mecanum geometry
# (protocols.md: r 0.12 m, lx 0.2225 m, ly 0.2045 m): |w_i| <= (|vx| + |vy| + (lx + ly) |wz|) / r
# with |vx| + |vy| <= sqrt(2) * 0.5; moca-sim's units: 4096 counts/rev x 24:1.
W_MAX = (math.sqrt(2) * 0.5 + (0.2225 + 0.2045) * 0.8) / 0.12
COUNTS_MAX = 1.1 * W_MAX * 24 * 4096 / (2 * math.pi)
ALL = ["emcy", "drive-fault", "flood", "lcm-junk", "nan-command", "estop"]
CASES = [x for x in os.environ.get("HIL_RUN_FAULTS", ",".join(ALL)).split(",") if x]

moca, sim = hil.need_bins(("moca", "MOCA_BIN"), ("moca-sim", "MOCA_SIM"))
if any(x not in ALL for x in CASES):
    print(f"unknown case in HIL_RUN_FAULTS={CASES}; cases: {ALL}")
    sys.exit(2)
tmp = tempfile.mkdtemp(prefix="hil-run-faults-more-")
hil.lcm_types(tmp)
from drake import lcmt_panda_command, lcmt_panda_status  # noqa: E402
from moca import ee_target_command, mode_command, resume_command, stop_command, wholebody_status  # noqa: E402

cfg_path = hil.moca_sim_config(tmp, URL, hb_consumer_ms=HB_CONSUMER_MS)
rec = hil.LcmRecorder(URL, ["PANDA_COMMAND", "PANDA_STATUS", "MOCA_STATUS", "MOCA_EVENT", "MOCA_SIM_TRUTH"])
TRUTH_HZ = 20
HOLD_S, HOLD_MM = 10.0, 2.0
c = hil.Checker("checks/52-run-faults-more.py")
check = c.check
stop_times = {}


def commands(after=0.0, before=float("inf")):
    """[(t, tau)] of PANDA_COMMAND with t the command's own utime (the utime of the status it
    answers: the sim's wall clock, the clock of the candump trace), not when this process got it (which lags by
    tens of ms in UML)."""
    out = []
    for _, d in rec["PANDA_COMMAND"]:
        m = lcmt_panda_command.decode(d)
        t = m.utime * 1e-6
        if after <= t < before:
            out.append((t, tuple(m.joint_torque)))
    return out


def statuses(after=0.0):
    out, bad = [], 0
    for t, d in rec["MOCA_STATUS"]:
        if t >= after:
            try:
                out.append((t, wholebody_status.decode(d)))
            except ValueError:
                bad += 1
    if bad:
        check(False, f"{bad} MOCA_STATUS messages do not decode with lcm-gen's class of"
              " protocol/lcm/moca/wholebody_status.lcm (binary older than the .lcm file?)")
    return out


def now_us():
    return int(time.time() * 1e6)


def resume():
    """MOCA_RESUME as an operator sends it: acknowledging the faults MOCA_STATUS shows latched
    (fault_flags of the newest status; the bridge refuses a resume that does not cover them)."""
    st = statuses()
    m = resume_command()
    m.utime = now_us()
    m.acknowledge_faults = st[-1][1].fault_flags if st else 0
    rec.publish("MOCA_RESUME", m.encode())


def session(name, sim_args=(), settle_s=0.0):
    """A fresh sim + bridge; once phase 0 started, `settle_s` more seconds. Sets s.n_log (the
    log's length then: the case's own lines follow) and s.t_a (time.time() then)."""
    s = hil.RunSession(name, tmp, cfg_path, URL, moca, sim, sim_args=sim_args, status_timeout_ms=STATUS_TIMEOUT_MS,
                       truth_hz=TRUTH_HZ)
    ok = s.moca.wait_for(r"phase 0 started", 120)
    check(ok, f"{name}: running, phase 0 started")
    if ok:
        time.sleep(settle_s)
    s.n_log = len(s.moca.text())
    s.t_a = time.time()
    return s, ok


def moving(case, s, t_ev):
    """The base was being driven just before the event (some nonzero RPDO1 target)."""
    fr = s.frames()
    n = sum(1 for node in range(1, 5) for t, cw, v in hil.rpdo1(fr, node, t_ev - 1.0) if t < t_ev and v)
    check(n > 0, f"{case}: mid-motion: {n} nonzero wheel targets in the second before the event")


def stopped_in_time(case, s, t_ev, limit_ms=STOP_LIMIT_MS, faulted=()):
    """Quick stop + target 0 on every drive within limit_ms of t_ev; no nonzero target after it.
    A drive in `faulted` (in CiA 402 fault: it brakes by its own fault reaction) may get disable
    voltage (0x0000) instead of the quick stop."""
    fr = s.frames()
    worst = 0.0
    for node in range(1, 5):
        q = hil.first_quick_stop(fr, node, t_ev)
        if node in faulted:
            q = next(((t, v) for t, cw, v in hil.rpdo1(fr, node, t_ev) if hil.is_quick_stop(cw) or cw & 0x2 == 0), None)
        dt = None if q is None else (q[0] - t_ev) * 1e3
        if dt is not None:
            print(f"stop-time {case} node {node}: {dt:.1f} ms")
            worst = max(worst, dt)
        check(q is not None and q[1] == 0 and dt <= limit_ms,
              f"{case}: node {node} quick stop + target 0 at {None if dt is None else round(dt, 1)} ms (limit {limit_ms:.0f})")
        if q is not None:
            late = [(round(t - t_ev, 3), hex(cw), v) for t, cw, v in hil.rpdo1(fr, node, q[0]) if v]
            check(not late, f"{case}: node {node}: no nonzero target after the quick stop (until resume): {late[:3]}")
    stop_times[case] = worst
    return worst


def arm_time_since(t_ev):
    """Arm time (s, robot_utime) of the statuses since wall time t_ev: (first, last) or None."""
    r = []
    for _, d in rec["PANDA_STATUS"]:
        try:
            m = lcmt_panda_status.decode(d)
        except ValueError:
            continue
        if m.utime * 1e-6 >= t_ev:
            r.append(m.robot_utime * 1e-6)
    return (min(r), max(r)) if r else None


def stop_commanded(case, t_ev, until=None, margin_s=STOP_LIMIT_MS / 1e3, hold=False):
    """The arm's controlled stop: torque commands keep answering the statuses from the event
    to the resume (never silence: drake-franka-driver would apply the last torque until it
    expires), and the arm's joint speed in PANDA_STATUS falls below 0.05 rad/s on every joint
    within 1 s of arm time after the event and stays there (damping, then the hold). `until`
    None: the stop still runs; wait for 1.5 s of arm time after the event (at most 30 s)."""
    if until is None:
        end_t = time.time() + 30
        while time.time() < end_t:
            a = arm_time_since(t_ev)
            if a is not None and a[1] - a[0] >= 1.5:
                break
            time.sleep(0.2)
        until = time.time()
    n = len(commands(t_ev + margin_s, until))
    check(n > 20, f"{case}: {n} torque commands from {margin_s * 1e3:.0f} ms after the event until the resume (the stop is commanded)")
    st = []
    for _, d in rec["PANDA_STATUS"]:
        try:
            m = lcmt_panda_status.decode(d)
        except ValueError:
            continue
        if t_ev <= m.utime * 1e-6 < until:
            st.append((m.robot_utime * 1e-6, max(abs(v) for v in m.joint_velocity)))
    if not st:
        check(False, f"{case}: no arm status between the event and the resume")
        return
    r0 = st[0][0]
    late = [v for r, v in st if r >= r0 + 1.0]
    fast = max(late, default=None)
    print(f"stop-speed {case}: max |dq| {max(v for _, v in st):.3f} rad/s after the event, "
          f"{fast if fast is None else round(fast, 4)} rad/s from 1 s of arm time on ({len(late)} statuses)")
    check(late and fast < 0.05, f"{case}: the arm still (every |dq| < 0.05 rad/s) from 1 s after the event: max {fast}")
    if hold and late:
        # From where it came to rest (1 s of arm time after the event), HOLD_S of sim time.
        # the arm's clock (robot_utime) is the sim's time, as the ground truth's utime
        h = hil.hold_drift(rec, r0 + 1.0, HOLD_S, TRUTH_HZ, received_after=t_ev)
        if h is None:
            check(False, f"{case}: no ground truth for the hold")
        else:
            print(f"stop-hold {case}: the TCP within {h[0] * 1e3:.3f} mm of where it came to rest for {h[1]:.1f} s")
            check(h[0] * 1e3 <= HOLD_MM and h[1] >= HOLD_S - 0.1,
                  f"{case}: the hold keeps the TCP within {HOLD_MM} mm for {HOLD_S:.0f} s "
                  f"({h[0] * 1e3:.3f} mm over {h[1]:.1f} s)")


def wait_new(s, pattern, n_from, timeout):
    """Wait for `pattern` in moca's log after its first n_from characters."""
    end_t = time.time() + timeout
    while time.time() < end_t:
        if re.search(pattern, s.moca.text()[n_from:]):
            return True
        time.sleep(0.1)
    return False


def resume_and_check(case, s, want_node_enabled=None):
    """MOCA_RESUME, then: 'resumed' logged, torque commands again, every drive commanded to
    operation enabled, telemetry RUNNING. Returns the time of the resume."""
    n_from = len(s.moca.text())
    t_resume = time.time()
    resume()
    ok = wait_new(s, r"\bresumed\b", n_from, 60)
    check(ok, f"{case}: 'resumed' logged after MOCA_RESUME")
    time.sleep(1.5)
    # The stop holds the arm, so it should not reflex while stopped; if it did (moca-sim: "arm
    # reflex"), the bridge faults again at once on robot_mode 4: told apart here.
    reflex = re.search(r"robot_mode .*= 4", s.moca.text()[n_from:]) is not None
    why = " (the arm is in reflex: " + "; ".join(re.findall(r"arm reflex at [^\n]*", s.sim.text())) + ")" if reflex else ""
    rcase = "resume-after-reflex" if reflex else None
    n = len(commands(t_resume))
    check(n > 50, f"{case}: {n} torque commands after the resume{why}", case=rcase)
    fr = s.frames()
    for node in range(1, 5):
        en = any(cw & 0x8F == 0x0F for t, cw, v in hil.rpdo1(fr, node, t_resume))
        check(en, f"{case}: node {node} commanded to operation enabled (0x000F) again")
    if want_node_enabled is not None:
        sw = [struct.unpack("<H", d[:2])[0] for t, i, d in fr if i == 0x180 + want_node_enabled and t >= t_resume]
        check(any(x & 0x6F == 0x27 for x in sw),
              f"{case}: drive {want_node_enabled} reports operation enabled (TPDO1 statusword) after the resume")
    st = statuses(t_resume + 1.0)
    check(st and all(m.run_state == wholebody_status.RUN_RUNNING for t, m in st[-20:]),
          f"{case}: run_state RUNNING in the telemetry after the resume{why}", case=rcase)
    return t_resume


def limits(case, s, breaks=()):
    hil.check_torques(c, rec, case, s.t0, breaks)
    fr = s.frames()
    big = [(node, v) for node in range(1, 5) for t, cw, v in hil.rpdo1(fr, node) if v is not None and abs(v) > COUNTS_MAX]
    check(not big, f"{case}: every RPDO1 target within {COUNTS_MAX:.0f} counts/s: {big[:3]}")


def summary(s):
    """moca's summary line fields (after it exited) -> dict of ints."""
    m = re.search(r"moca run: summary.*", s.moca.text())
    return {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", m.group(0))} if m else {}


def end(s):
    rc = s.end()
    print(f"{s.name}: moca exit {rc}; logs {s.moca.log_path}")
    return rc


def send_can(frames):
    bus = can.Bus(channel=hil.IFACE, interface="socketcan")
    try:
        for f in frames:
            bus.send(f)
    finally:
        bus.shutdown()


def emcy_frame(node, code, reg):
    return can.Message(arbitration_id=0x80 + node, is_extended_id=False,
                       data=struct.pack("<HB5s", code, reg, b"\0" * 5))


# ------------------------------------------------------------------ emcy
if "emcy" in CASES:
    s, ok = session("emcy", settle_s=3.0)
    if ok:
        t_send = time.time()
        send_can([emcy_frame(3, 0x4210, 0x09)])
        time.sleep(STOP_LIMIT_MS / 1e3 + 1.0)
        fr = s.frames()
        t_ev = next((t for t, i, d in fr if i == 0x083 and t >= t_send - 0.01), None)
        # (once in five runs candump in UML missed this frame although the bridge got it: then
        # the time before the send stands in, which can only lengthen the measured stop time)
        print(f"emcy: the EMCY frame is {'in the trace' if t_ev else 'NOT in the trace: timing from before the send'}")
        t_ev = t_ev or t_send
        if t_ev is not None:
            moving("emcy", s, t_ev)
            stopped_in_time("emcy", s, t_ev)
            check(s.moca.wait_for(r"drive 3: EMCY 0x4210", 5), "emcy: the EMCY is logged (drive 3: EMCY 0x4210)")
            check(s.moca.wait_for(r"fault: .*(?i:emcy|emergency)", 5), "emcy: the fault is logged")
            # The drive has not said "error reset" yet: a resume must be refused.
            n_log = len(s.moca.text())
            resume()
            # (a refusal can come at once, or after the bridge's 3 s resume timeout in arm time,
            # which runs at ~1/20 of the wall clock while the lockstep sim gets no commands)
            wait_new(s, r"resume refused|\bresumed\b", n_log, 90)
            later = s.moca.text()[n_log:]
            check("resume refused" in later and not re.search(r"\bresumed\b", later),
                  "emcy: MOCA_RESUME refused while the EMCY is active (no error-reset EMCY yet)",
                  case="emcy-resume-refused")
            if re.search(r"\bresumed\b", later):
                # it resumed: stop it again so that the rest of the case runs as planned
                m = stop_command()
                m.utime, m.reason = now_us(), "hil 52: again"
                rec.publish("MOCA_STOP", m.encode())
                wait_new(s, r"stop requested by MOCA_STOP", n_log, 20)
                time.sleep(0.5)
            if not re.search(r"\bresumed\b", later):
                # still stopped: the stop commanded, the arm still, then held 10 s
                stop_commanded("emcy", t_ev, hold=True)
            t_reset = time.time()
            send_can([emcy_frame(3, 0x0000, 0x00)])
            time.sleep(0.5)
            t_resume = resume_and_check("emcy", s)
            limits("emcy", s, [t_resume])
    end(s)

# ------------------------------------------------------------------ drive-fault
if "drive-fault" in CASES:
    # T in sim seconds: phase 0 (locomotion) runs from about 0.5-1 s to 3.4 s of sim time.
    s, ok = session("drive-fault", ["--inject", "fault=0x2310:3@2.0"])
    if ok:
        got = s.moca.wait_for(r"drive 3: EMCY 0x2310", 90)
        check(got, "drive-fault: the EMCY is logged (drive 3: EMCY 0x2310)")
        time.sleep(STOP_LIMIT_MS / 1e3 + 1.0)
        fr = s.frames()
        t_ev = next((t for t, i, d in fr if i == 0x083 and d[:2] == b"\x10\x23"), None)
        check(t_ev is not None, "drive-fault: the sim's EMCY 0x2310 is in the trace")
        sw3 = [struct.unpack("<H", d[:2])[0] for t, i, d in fr if i == 0x183 and t_ev and t >= t_ev]
        check(any(x & 0x4F == 0x08 for x in sw3), "drive-fault: drive 3 reports fault (TPDO1 statusword)")
        if t_ev is not None:
            moving("drive-fault", s, t_ev)
            stopped_in_time("drive-fault", s, t_ev, faulted=(3,))
            check(re.search(r"fault: .*(drive 3|EMCY|emergency)", s.moca.text()) is not None,
                  "drive-fault: the fault is logged")
            stop_commanded("drive-fault", t_ev, hold=True)
            t_resume = resume_and_check("drive-fault", s, want_node_enabled=3)
            fr = s.frames()
            edge = [cw for t, cw, v in hil.rpdo1(fr, 3, t_resume) if cw & 0x80]
            check(edge, "drive-fault: fault reset (controlword bit 7) sent to drive 3")
            limits("drive-fault", s, [t_resume])
    end(s)

# ------------------------------------------------------------------ flood
if "flood" in CASES:
    s, ok = session("flood", settle_s=2.0)
    if ok:
        n_log, t_a = s.n_log, s.t_a
        sent = {"n": 0}

        sent["bursts"] = 0

        def bursts():
            # cangen without a gap, 300 frames a burst, a burst every 0.25 s: as fast as the
            # guest's one CPU sends them (cangen -g 1 gets only ~300 frames/s in UML)
            end_t = time.time() + FLOOD_S
            while time.time() < end_t:
                subprocess.run(["cangen", hil.IFACE, "-I", "7FF", "-L", "8", "-D", "r", "-g", "0", "-n", "300"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=30)
                sent["bursts"] += 1
                time.sleep(0.25)

        def flood():
            # other node-ids' ids (not 1-4), 29-bit ids, remote frames: 20 per 10 ms
            rnd = random.Random(6)
            ids = [i for i in range(0x100, 0x7FF) if (i & 0x7F) not in (1, 2, 3, 4)]
            bus = can.Bus(channel=hil.IFACE, interface="socketcan")
            try:
                end_t = time.time() + FLOOD_S
                while time.time() < end_t:
                    for k in range(20):
                        r = rnd.random()
                        if r < 0.1:
                            m = can.Message(arbitration_id=rnd.randrange(1 << 29), is_extended_id=True,
                                            data=bytes(rnd.randrange(256) for _ in range(8)))
                        elif r < 0.15:
                            m = can.Message(arbitration_id=rnd.choice(ids), is_extended_id=False,
                                            is_remote_frame=True, dlc=0)
                        else:
                            m = can.Message(arbitration_id=rnd.choice(ids), is_extended_id=False,
                                            data=bytes(rnd.randrange(256) for _ in range(rnd.randrange(9))))
                        try:
                            bus.send(m, timeout=0.01)
                            sent["n"] += 1
                        except can.CanError:
                            pass
                    time.sleep(0.01)
            finally:
                bus.shutdown()

        gen = threading.Thread(target=bursts)
        gen.start()
        th = threading.Thread(target=flood)
        th.start()
        th.join()
        gen.join(timeout=FLOOD_S + 60)
        t_b = time.time()
        time.sleep(1.0)
        fr = s.frames()
        n_7ff = sum(1 for t, i, d in fr if i == 0x7FF and t_a <= t <= t_b)
        n_unknown = sum(1 for t, i, d in fr if t_a <= t <= t_b and (i > 0x7FF or (i & 0x7F) not in (0, 1, 2, 3, 4)))
        rate = n_unknown / max(t_b - t_a, 1e-3)
        t7 = [t for t, i, d in fr if i == 0x7FF and t_a <= t <= t_b]
        peak = max((sum(1 for u in t7[k:k + 2000] if u < t + 0.1) for k, t in enumerate(t7)), default=0) * 10
        print(f"flood: {n_unknown} unknown frames in the trace in {t_b - t_a:.1f} s ({rate:.0f}/s on average, cangen"
              f" 0x7FF {n_7ff} with a peak of {peak}/s over 100 ms; python-can {sent['n']})")
        check(n_unknown >= 1000, f"flood: {n_unknown} unknown frames on the bus (want >= 1000)")
        check(s.moca.alive(), "flood: moca still running")
        txt = s.moca.text()[n_log:]
        check("fault:" not in txt and "stopped:" not in txt, "flood: no fault, no stop logged")
        for node in range(1, 5):
            q = hil.first_quick_stop(fr, node, t_a)
            check(q is None, f"flood: node {node}: no quick stop")
            ts = [t for t, cw, v in hil.rpdo1(fr, node, t_a) if t <= t_b + 1.0]
            gap = max((b - a for a, b in zip([t_a] + ts, ts + [t_b + 1.0])), default=None)
            check(ts and gap < FLOOD_GAP_MS / 1e3,
                  f"flood: node {node}: {len(ts)} RPDO1s during the flood, longest gap {gap and round(gap * 1e3)} ms"
                  f" (< {FLOOD_GAP_MS} ms)")
        cm = [t for t, _ in commands(t_a, t_b + 1.0)]
        gap = max((b - a for a, b in zip([t_a] + cm, cm + [t_b + 1.0])), default=None)
        check(cm and gap < FLOOD_GAP_MS / 1e3,
              f"flood: {len(cm)} torque commands during the flood, longest gap {gap and round(gap * 1e3)} ms"
              f" (< {FLOOD_GAP_MS} ms)")
        st = statuses(t_b)
        check(st and st[-1][1].run_state == wholebody_status.RUN_RUNNING and st[-1][1].fault_flags == 0,
              "flood: telemetry RUNNING, no fault flags after the flood")
        limits("flood", s)
        s.moca.signal(signal.SIGTERM)
        s.moca.wait(20)
        sm = summary(s)
        print("flood: summary", sm)
        uk = next((sm[k] for k in ("can_unknown_frames", "unknown_frames") if k in sm), None)
        # The bridge classifies standard-id data frames; extended-id and remote frames it drops
        # unclassified (run/io.rs BusRx::Ignored), so they are not in its count. Nor are frames
        # on the function codes the product uses (EMCY, TPDO1/2, RPDO1, SDO, heartbeat) for
        # other node-ids: Message::classify parses them as those messages (a payload of the
        # wrong length as malformed, MOCA_STATUS can_rx_malformed), and the master ignores
        # another node's traffic. Counting those too made this check fail as if the socket
        # lost frames (the known failure it was listed as until 2026-12-24: the bridge
        # counted 4966 where the trace had 4856 frames on unused function codes).
        used_fn = {0x080, 0x180, 0x200, 0x280, 0x580, 0x600, 0x700}
        n_std = n_eff = n_rtr = n_other = 0
        for line in open(s.dump.path):
            m = re.match(r"\((\d+\.\d+)\)\s+\S+\s+([0-9A-Fa-f]+)#(R?)", line)
            if not m or not t_a <= float(m.group(1)) <= t_b + 1.0:
                continue
            cid = int(m.group(2), 16)
            if len(m.group(2)) == 8:
                n_eff += 1
            elif m.group(3):
                n_rtr += 1
            elif (cid & 0x7F) in (0, 1, 2, 3, 4):
                pass
            elif (cid & 0x780) in used_fn:
                n_other += 1
            else:
                n_std += 1
        print(f"flood: on the trace {n_std} standard-id data frames of unknown ids, {n_other} on the product's"
              f" function codes for other nodes, {n_eff} extended, {n_rtr} remote")
        # every unknown frame on the trace (standard and extended ids, remote frames) counted,
        # give or take the frames of the last tick before the exit
        # (candump in UML drops frames under the flood: the trace is a lower bound, what was
        # sent an upper one)
        n_sent = sent["n"] + 300 * sent["bursts"]
        check(uk is not None and 0.9 * n_std <= uk <= n_sent,
              f"flood: the bridge counts the unknown standard-id frames (summary can_unknown_frames={uk}; on the"
              f" trace {n_std}, sent {n_sent} in all)", case="flood-count")
        # Frames the kernel dropped from the bridge's socket (SO_RXQ_OVFL): with the default
        # receive buffer 175, 208 and 163 of them under this flood in UML; with the bridge's
        # 1 MiB (SocketCanBus::open) 0 and 0.
        dropped = sm.get("can_rx_dropped")
        check(dropped is not None and int(dropped) == 0,
              f"flood: no received frame dropped by the kernel (summary can_rx_dropped={dropped})")
        logged = re.findall(r"CAN: .*frames with ids[^\n]*", s.moca.text())
        check(logged, f"flood: the unknown frames are logged while running: {logged[:1]}", case="flood-count")
    end(s)


# ------------------------------------------------------------------ LCM junk / NaN
def mission_leads(case, after):
    st = statuses(after)
    manual = [m.phase for t, m in st if m.phase == wholebody_status.PHASE_MANUAL]
    check(st and not manual, f"{case}: the mission keeps leading ({len(st)} status samples, {len(manual)} MANUAL)")
    check(st and all(m.run_state == wholebody_status.RUN_RUNNING for t, m in st),
          f"{case}: run_state RUNNING throughout")


def refusals_logged_live(case, s, n_log):
    # A refused command must leave a trace while the bridge runs, not only in the exit summary.
    txt = s.moca.text()[n_log:]
    live = [l for l in txt.splitlines() if re.search(r"(?i)refus|reject|invalid", l) and "summary" not in l
            and "PANDA_STATUS" not in l]
    check(live, f"{case}: the refused commands are logged while running: {live[:2]}", case=f"{case}-logged")


if "lcm-junk" in CASES:
    s, ok = session("lcm-junk", settle_s=2.0)
    if ok:
        n_log, t_a = s.n_log, s.t_a
        rnd = random.Random(52)
        bad_fp = bytes.fromhex("0123456789abcdef")
        kinds = {"MOCA_MODE_CMD": mode_command, "MOCA_TARGET_CMD": ee_target_command,
                 "MOCA_STOP": stop_command, "MOCA_RESUME": resume_command}
        n_sent = 0
        for ch in ["MOCA_MODE_CMD", "MOCA_TARGET_CMD", "MOCA_GRIPPER_CMD", "MOCA_STOP", "MOCA_RESUME"]:
            if ch in kinds:
                good = kinds[ch]().encode()
            else:
                from moca import gripper_command
                good = gripper_command().encode()
            junk = [b"", b"\x01\x02\x03", bytes(rnd.randrange(256) for _ in range(200)),
                    good[:len(good) - 1],  # right fingerprint, truncated
                    bad_fp + good[8:],  # wrong fingerprint, right length
                    bad_fp + bytes(64), good[:8], good[:8] + b"\xff" * 3]
            for j in junk:
                rec.publish(ch, j)
                n_sent += 1
                time.sleep(0.02)
        time.sleep(2.0)
        check(s.moca.alive(), "lcm-junk: moca still running")
        txt = s.moca.text()[n_log:]
        check("fault:" not in txt and "stopped:" not in txt, "lcm-junk: no fault, no stop (junk on MOCA_STOP is not a stop)")
        fr = s.frames()
        check(all(hil.first_quick_stop(fr, n, t_a) is None for n in range(1, 5)), "lcm-junk: no quick stop in the trace")
        mission_leads("lcm-junk", t_a)
        refusals_logged_live("lcm-junk", s, n_log)
        limits("lcm-junk", s)
        s.moca.signal(signal.SIGTERM)
        s.moca.wait(20)
        sm = summary(s)
        n = sm.get("commands_refused")
        check(n is not None and 0.9 * n_sent <= n <= n_sent,
              f"lcm-junk: commands_refused={n} in the summary for {n_sent} junk messages")
    end(s)

if "nan-command" in CASES:
    s, ok = session("nan-command", settle_s=2.0)
    if ok:
        n_log, t_a = s.n_log, s.t_a
        st = statuses(t_a - 0.5)
        here = st[-1][1] if st else None
        down = list(here.ee_quaternion) if here else [0.0, 1.0, 0.0, 0.0]
        pos = list(here.ee_position) if here else [0.5, 0.0, 0.9]
        bad = []
        for p, q, d in [([math.nan, pos[1], pos[2]], down, 1.0), (pos, [math.nan, 0, 0, 1.0], 1.0),
                        ([pos[0], math.inf, pos[2]], down, 1.0), (pos, down, math.nan)]:
            m = ee_target_command()
            m.utime, m.position, m.quaternion, m.duration_s = now_us(), p, q, d
            bad.append(("MOCA_TARGET_CMD", m.encode()))
        m = mode_command()
        m.utime, m.mode, m.transition_s = now_us(), wholebody_status.MODE_MLM, math.nan
        bad.append(("MOCA_MODE_CMD", m.encode()))
        for ch, b in bad:
            rec.publish(ch, b)
            time.sleep(0.05)
        time.sleep(2.0)
        check(s.moca.alive(), "nan-command: moca still running")
        txt = s.moca.text()[n_log:]
        check("fault:" not in txt, "nan-command: no fault")
        mission_leads("nan-command", t_a)
        refusals_logged_live("nan-command", s, n_log)
        # Now a valid target: it must be taken (so the refusals above were about the NaN).
        st = statuses(time.time() - 0.5)
        here = st[-1][1]
        goal = [here.ee_position[0], here.ee_position[1], here.ee_position[2] + 0.02]
        t_b = time.time()
        for _ in range(3):  # the same goal three times: one UDP datagram can be lost in UML
            # each a command of its own (a fresh utime): the same bytes again are a replay,
            # which the bridge's gate refuses (issue 12)
            m = ee_target_command()
            m.utime, m.position, m.quaternion, m.duration_s = now_us(), goal, list(here.ee_quaternion), 0.5
            rec.publish("MOCA_TARGET_CMD", m.encode())
            time.sleep(0.2)
        end_t = time.time() + 20
        reached = False
        while time.time() < end_t and not reached:
            time.sleep(0.3)
            st2 = statuses(t_b)
            reached = bool(st2) and st2[-1][1].phase == wholebody_status.PHASE_MANUAL and max(
                abs(a - b) for a, b in zip(st2[-1][1].ee_target_position, goal)) < 1e-6
        check(reached, f"nan-command: the valid target afterwards is taken (phase MANUAL, target {goal})")
        limits("nan-command", s)
        s.moca.signal(signal.SIGTERM)
        s.moca.wait(20)
        sm = summary(s)
        n = sm.get("commands_refused")
        check(n == len(bad), f"nan-command: commands_refused={n} in the summary (want {len(bad)})")
    end(s)

# ------------------------------------------------------------------ estop
if "estop" in CASES:
    s, ok = session("estop", settle_s=3.0)
    if ok:
        m = stop_command()
        m.utime, m.reason = now_us(), "hil 52 e-stop"
        t_ev = time.time()
        rec.publish("MOCA_STOP", m.encode())
        time.sleep(STOP_LIMIT_MS / 1e3 + 1.0)
        moving("estop", s, t_ev)
        stopped_in_time("estop", s, t_ev)
        check(s.moca.wait_for(r"stop requested by MOCA_STOP", 5), "estop: 'stop requested by MOCA_STOP' logged")
        st = statuses(t_ev + 0.5)
        seen = sorted({(x.run_state, x.fault_flags) for t, x in st})
        check(st and all(x.run_state == wholebody_status.RUN_STOPPED for t, x in st),
              f"estop: telemetry run_state STOPPED (2) ({len(st)} samples; (run_state, fault_flags) seen {seen})")
        check(st and all(x.fault_flags & wholebody_status.FAULT_ESTOP for t, x in st),
              f"estop: telemetry fault_flags has FAULT_ESTOP (256, 'stop command / emergency stop' in"
              f" wholebody_status.lcm) (seen {seen})", case="estop-flag")
        stop_commanded("estop", t_ev, hold=True)
        t_resume = resume_and_check("estop", s)
        limits("estop", s, [t_resume])
    end(s)

rec.close()
rec.save(os.path.join(tmp, "lcm.pickle"))
if stop_times:
    print("stop times (worst node, ms):", {k: round(v, 1) for k, v in stop_times.items()})
print("logs in", tmp)
c.finish(f"run faults (more) {CASES}")
