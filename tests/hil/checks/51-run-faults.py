#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
# hil-timeout: 600
"""Faults with the bridge and the sim as separate processes (moca-sim --clock lockstep on
vcan0 + LCM, `moca run` on the door mission), each checked on a candump trace and on the LCM
traffic:

- status-loss: the sim is paused (SIGSTOP) mid-motion (heartbeat consumer 6000 ms here, see
  cfg_status_loss) -> every drive gets an RPDO1 with the quick-stop controlword and target 0
  within the status timeout + 10 + LIMIT_MS of the sim's last status, no torque command later
  than LIMIT_MS after that status, the fault is logged; the sim continues (SIGCONT), MOCA_RESUME -> torque
  commands flow again and the drives are back in operation enabled (controlword 0x000F);
- malformed: garbage, truncated and wrong-fingerprint messages on PANDA_STATUS while running
  are counted and refused (the summary line), the robot keeps running (no fault);
- heartbeat: drive 2's heartbeat stops (moca-sim --inject heartbeat-stop:2@T) -> quick stop of
  every drive within the consumer time + LIMIT_MS, "heartbeat" in the fault; the arm's stop
  answers every status, the arm is still within 1 s and the hold keeps the TCP within 2 mm for
  10 s of sim time (MOCA_SIM_TRUTH);
- sigkill: SIGKILL to moca mid-motion (no stop, no last frame) -> every drive, told at
  configuration to watch moca's heartbeat (0x1016:01) and to quick-stop without it (0x6007),
  sends EMCY 0x8130 within the consumer time and stands, out of operation enabled;
- sigterm: SIGTERM to moca mid-motion -> quick stop with target 0 within 10 ms + LIMIT_MS,
  then disable voltage (controlword 0x0000) on every drive, the arm stopped under control (its
  last statuses before the exit still: every |dq| < 0.05 rad/s; the last commands are the
  hold, which the driver applies until they expire), none after the exit, exit 0.

In every case each torque command on PANDA_COMMAND (decoded with the lcm-gen class of
drake.lcmt_panda_command) is finite, within Franka's |tau| limits and within 1000 Nm/s of the
previous one over the arm time between the statuses they answered (1 Nm per 1 ms tick;
protocols.md; in UML the lockstep sim misses ticks, and the bridge limits the rate by the arm's
time step); the first command of a session and the first after a resume are compared with zero.

HIL_FILTER-like selection: HIL_RUN_FAULTS=status-loss,sigterm (default all). Binaries: tests/hil/lib/hil.py find_bin.
"""
import math
import os
import re
import signal
import struct
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "lib"))
import hil  # noqa: E402

PORT = 7752
URL = hil.lcm_url(PORT)
# The stated time: the status timeout (STATUS_TIMEOUT_MS here) + one 10 ms base cycle;
# user-mode-linux adds stalls of tens of ms (vcan-in-uml.md), so the check allows LIMIT_MS more.
# Slack for the machine: 150 ms natively; inside user-mode-linux on a loaded 2-core host single
# stalls of 190 ms were measured on the trace (status loss stopped at 1189 ms for a 1000 ms
# watchdog; moca's own summary showed ticks of up to 675 ms), so 300 ms there.
LIMIT_MS = float(os.environ.get("HIL_STOP_LIMIT_MS", "300" if hil.IN_UML else "150"))
STATUS_TIMEOUT_MS = 1000
HB_CONSUMER_MS = 2000
# The bridge times its watchdogs by the arm's clock (robot_utime, as libfranka
# does), and inside user-mode-linux moca-sim's clock falls behind the wall
# clock that stamps the CAN trace (80-600 sim ticks/s measured there; CI runs
# saw 2576 and 3472 ms on the trace for 2000 ms of arm time). So in UML this
# case checks behaviour (the stop comes, and not before the consumer time),
# with a wide upper bound; natively the plain LIMIT_MS applies.
CLOCK_SLACK = float(os.environ.get("HIL_CLOCK_SLACK", "1.5" if hil.IN_UML else "0"))
# SIGTERM: the signal is polled every tick, the quick stop goes out with the next base cycle (10 ms).
SIGTERM_LIMIT_MS = 10 + LIMIT_MS
HB_LIMIT_MS = HB_CONSUMER_MS * (1 + CLOCK_SLACK) + 10 + LIMIT_MS
CASES = os.environ.get("HIL_RUN_FAULTS", "status-loss,malformed,heartbeat,sigterm,sigkill").split(",")

moca, sim = hil.need_bins(("moca", "MOCA_BIN"), ("moca-sim", "MOCA_SIM"))
tmp = tempfile.mkdtemp(prefix="hil-run-faults-")
# Python LCM types from the product's .lcm files (lcm-gen, liblcm-bin).
hil.lcm_types(tmp)
from drake import lcmt_panda_command, lcmt_panda_status  # noqa: E402
from moca import resume_command  # noqa: E402

# Threads stall for tens of ms in UML: wider watchdogs (moca run --status-timeout-ms, the
# heartbeat consumer time), so that the checks test behaviour, not the guest's timing.
cfg_path = hil.moca_sim_config(tmp, URL, hb_consumer_ms=HB_CONSUMER_MS)
rec = hil.LcmRecorder(URL, ["PANDA_COMMAND", "PANDA_STATUS", "MOCA_SIM_TRUTH"])
TRUTH_HZ = 20
c = hil.Checker("checks/51-run-faults.py")
check = c.check


def cmd_times():
    """[(t, bytes)] of PANDA_COMMAND, t the command's own utime (the utime of the status it
    answers: the sim's wall clock, the candump trace's clock), not when this process got it (it lags in UML)."""
    return [(lcmt_panda_command.decode(d).utime * 1e-6, d) for _, d in rec["PANDA_COMMAND"]]


def torques(data):
    return tuple(lcmt_panda_command.decode(data).joint_torque)


def limits_ok(case, after=0.0, breaks=()):
    hil.check_torques(c, rec, case, after, breaks)


# status-loss pauses the whole sim, whose drives then send no heartbeat either (and, after
# SIGCONT, beat at ~1/20 of their rate until the bridge commands the arm again: the lockstep sim
# then steps on its 20 ms timeout): a wider consumer time keeps that artifact (the arm's status
# and the drives' heartbeats die together only because one process hosts both) out of this case.
cfg_status_loss = hil.moca_sim_config(tmp, URL, hb_consumer_ms=3 * HB_CONSUMER_MS, name="status-loss.toml")


def Session(name, sim_args=(), cfg=cfg_path):
    return hil.RunSession(name, tmp, cfg, URL, moca, sim, sim_args=sim_args,
                          status_timeout_ms=STATUS_TIMEOUT_MS, truth_hz=TRUTH_HZ)


rpdo1 = hil.rpdo1
first_quick_stop = hil.first_quick_stop


def started(s, extra_s):
    ok = s.moca.wait_for(r"phase 0 started", 120)
    check(ok, f"{s.name}: running, phase 0 started")
    time.sleep(extra_s)
    return ok


if "status-loss" in CASES:
    s = Session("status-loss", cfg=cfg_status_loss)
    if started(s, 3.0):
        t_pause = time.time()
        s.sim.signal(signal.SIGSTOP)
        # wait past the stated stop time before reading the trace (a 1.0 s wait
        # raced the 1000 ms watchdog: the stop came after the trace was read)
        time.sleep((STATUS_TIMEOUT_MS + 10 + LIMIT_MS) / 1e3 + 0.3)
        # The event is the sim's last status (its own utime): in UML the SIGSTOP takes effect up
        # to ~250 ms after it is sent, and the bridge rightly answers what came until then.
        sent_st = []
        for _, d in rec["PANDA_STATUS"]:
            try:
                sent_st.append(lcmt_panda_status.decode(d).utime * 1e-6)
            except ValueError:
                pass
        t_last = max([u for u in sent_st if u >= t_pause - 1.0], default=t_pause)
        print(f"status-loss: SIGSTOP sent; the sim's last status {1e3 * (t_last - t_pause):.1f} ms later")
        t_pause = max(t_pause, t_last)
        # no status to answer: nothing later than the answer to the last one (LIMIT_MS: stalls)
        n_cmd_late = sum(1 for t, _ in cmd_times() if t > t_pause + LIMIT_MS / 1e3)
        fr = s.frames()
        for node in range(1, 5):
            q = first_quick_stop(fr, node, t_pause)
            check(q is not None and (q[0] - t_pause) * 1e3 <= STATUS_TIMEOUT_MS + 10 + LIMIT_MS and q[1] == 0,
                  f"status-loss: node {node} quick stop + target 0 at {None if q is None else round((q[0] - t_pause) * 1e3, 1)} ms (limit {STATUS_TIMEOUT_MS + 10 + LIMIT_MS})")
        check(n_cmd_late == 0, f"status-loss: {n_cmd_late} torque commands after the pause (want 0)")
        check("no arm status" in s.moca.text(), "status-loss: the fault is logged")
        s.sim.signal(signal.SIGCONT)
        # resume once the cause is gone: statuses again, and a heartbeat from every drive
        t_cont = time.time()
        end_t = t_cont + 20
        while time.time() < end_t and not all(
                any(i == 0x700 + n and t > t_cont for t, i, d in s.frames()) for n in range(1, 5)):
            time.sleep(0.2)
        time.sleep(0.2)
        t_resume = time.time()
        msg = resume_command()
        msg.utime = int(time.time() * 1e6)
        msg.acknowledge_faults = 1
        rec.publish("MOCA_RESUME", msg.encode())
        ok = s.moca.wait_for(r"resumed", 20)
        check(ok, "status-loss: 'resumed' after MOCA_RESUME")
        time.sleep(1.0)
        n_after = sum(1 for t, _ in cmd_times() if t > t_resume)
        check(n_after > 50, f"status-loss: {n_after} torque commands after the resume")
        fr = s.frames()
        enabled = all(any(cw & 0x8F == 0x0F for t, cw, v in rpdo1(fr, n, t_resume)) for n in range(1, 5))
        check(enabled, "status-loss: every drive commanded to operation enabled again (0x000F)")
        limits_ok("status-loss", s.t0, [t_resume])
    print("exit", s.end())

if "malformed" in CASES:
    s = Session("malformed")
    if started(s, 1.0):
        fp = bytes.fromhex("0123456789abcdef")
        junk = [b"", b"\x00" * 3, fp + b"\x00" * 40, os.urandom(200)]
        for i in range(40):
            rec.publish("PANDA_STATUS", junk[i % len(junk)])
            time.sleep(0.01)
        time.sleep(1.0)
        check(s.moca.alive(), "malformed: moca still running")
        txt_before = s.moca.text()
        check("fault:" not in txt_before, "malformed: no fault")
        s.moca.signal(signal.SIGTERM)
        s.moca.wait(20)
        txt = s.moca.text()
        m = re.search(r"status_refused=(\d+) status_fingerprint=(\d+) status_malformed=(\d+)", txt)
        check(m is not None and int(m.group(1)) >= 40 and int(m.group(2)) >= 10 and int(m.group(3)) >= 10,
              f"malformed: refused / fingerprint / malformed counted: {m.groups() if m else None}")
        check("PANDA_STATUS refused" in txt, "malformed: refusals logged")
        limits_ok("malformed", s.t0)
    print("exit", s.end())

if "heartbeat" in CASES:
    s = Session("heartbeat", ["--inject", "heartbeat-stop:2@1.0"])
    if started(s, 0.0):
        ok = s.moca.wait_for(r"fault: .*heartbeat", 60)
        check(ok, "heartbeat: a heartbeat fault is logged")
        time.sleep(0.5)
        fr = s.frames()
        # when drive 2 sent its last heartbeat
        hb = [t for t, i, d in fr if i == 0x702]
        t_last = hb[-1] if hb else None
        if t_last is not None:
            for node in range(1, 5):
                q = first_quick_stop(fr, node, t_last)
                dt = None if q is None else (q[0] - t_last) * 1e3
                check(q is not None and HB_CONSUMER_MS * 0.9 <= dt <= HB_LIMIT_MS,
                      f"heartbeat: node {node} quick stop {None if dt is None else round(dt, 1)} ms after drive 2's last heartbeat (window {HB_CONSUMER_MS * 0.9:.0f}..{HB_LIMIT_MS:.0f})")
        else:
            check(False, "heartbeat: no heartbeat of drive 2 in the trace")
        # The arm: the stop answers every status; still within 1 s of arm time; then the hold
        # keeps the TCP within 2 mm for 10 s of sim time (ground truth).
        t_ev = t_last + HB_CONSUMER_MS / 1e3 if t_last is not None else time.time()
        end_t = time.time() + 30
        st = []
        while time.time() < end_t:
            st = []
            for _, d in rec["PANDA_STATUS"]:
                try:
                    m = lcmt_panda_status.decode(d)
                except ValueError:
                    continue
                if m.utime * 1e-6 >= t_ev:
                    st.append((m.robot_utime * 1e-6, max(abs(v) for v in m.joint_velocity), m.utime * 1e-6))
            if st and st[-1][0] - st[0][0] >= 1.5:
                break
            time.sleep(0.2)
        n_cmd = sum(1 for t, _ in cmd_times() if t >= t_ev)
        check(n_cmd > 20, f"heartbeat: {n_cmd} torque commands after the fault (the stop is commanded)")
        late = [(v, r) for r, v, u in st if st and r >= st[0][0] + 1.0]
        fast = max((v for v, _ in late), default=None)
        check(late and fast < 0.05, f"heartbeat: the arm still (every |dq| < 0.05 rad/s) from 1 s after the fault: max {fast}")
        if late:
            # from where it came to rest, by the arm's clock (robot_utime: the sim's time)
            h = hil.hold_drift(rec, late[0][1], 10.0, TRUTH_HZ, received_after=t_ev)
            if h is None:
                check(False, "heartbeat: no ground truth for the hold")
            else:
                print(f"stop-hold heartbeat: the TCP within {h[0] * 1e3:.3f} mm of where it came to rest for {h[1]:.1f} s")
                check(h[0] <= 2e-3 and h[1] >= 9.9,
                      f"heartbeat: the hold keeps the TCP within 2 mm for 10 s ({h[0] * 1e3:.3f} mm over {h[1]:.1f} s)")
        limits_ok("heartbeat", s.t0)
    print("exit", s.end())

if "sigterm" in CASES:
    s = Session("sigterm")
    if started(s, 3.0):
        t_term = time.time()
        s.moca.signal(signal.SIGTERM)
        rc = s.moca.wait(20)
        check(rc == 0, f"sigterm: moca exit {rc} (want 0)")
        t_exit = time.time()
        fr = s.frames()
        for node in range(1, 5):
            q = first_quick_stop(fr, node, t_term)
            dt = None if q is None else (q[0] - t_term) * 1e3
            check(q is not None and q[1] == 0 and dt <= SIGTERM_LIMIT_MS,
                  f"sigterm: node {node} quick stop + target 0 at {None if dt is None else round(dt, 1)} ms after SIGTERM (limit {SIGTERM_LIMIT_MS:.0f})")
            r = rpdo1(fr, node, t_term)
            qi = next((k for k, (t, cw, v) in enumerate(r) if cw & 0x6 == 0x2), None)
            di = next((k for k, (t, cw, v) in enumerate(r) if cw & 0x2 == 0), None)
            check(qi is not None and di is not None and qi < di,
                  f"sigterm: node {node}: quick stop then disable voltage")
        after = [torques(d) for t, d in cmd_times() if t > t_term]
        dq_last = []
        for t, d in rec["PANDA_STATUS"]:
            if t_term <= t <= t_exit:
                try:
                    dq_last.append(max(abs(v) for v in lcmt_panda_status.decode(d).joint_velocity))
                except ValueError:
                    pass
        dq_last = dq_last[-20:]
        check(len(after) > 5 and dq_last and max(dq_last) < 0.05,
              f"sigterm: the arm stopped under control before the exit ({len(after)} commands after SIGTERM;"
              f" max |dq| of the last statuses {max(dq_last, default=None)})")
        n_late = sum(1 for t, _ in cmd_times() if t > t_exit + 0.05)
        check(n_late == 0, f"sigterm: {n_late} torque commands after moca exited (want 0)")
        check("controlled stop" in s.moca.text(), "sigterm: controlled stop logged")
        limits_ok("sigterm", s.t0)
    print("exit", s.end())

if "sigkill" in CASES:
    # The master dies without a word (SIGKILL: no stop, no NMT, no last frame). The drives were
    # told at configuration to watch its heartbeat (0x1016:01, consumer time HB_CONSUMER_MS
    # here, widened for UML) and to quick-stop when it falls silent (0x6007 = 3): each sends
    # EMCY 0x8130 and its TPDO1 statusword leaves operation enabled, its velocity to zero.
    # The drives count the consumer time on the sim's clock, which after the kill runs at the
    # lockstep timeout's pace (20 ms a tick): 200 ms of it (safe before the kill, since in
    # lockstep sim time only advances with the bridge's answers) is 4 s of wall time here.
    KILL_CONSUMER_MS = 200
    cfg_kill = os.path.join(tmp, "moca-sigkill.toml")
    with open(cfg_kill, "w") as f:
        f.write(open(cfg_path).read().replace(f"master_consumer_ms = {HB_CONSUMER_MS}",
                                              f"master_consumer_ms = {KILL_CONSUMER_MS}"))
    s = Session("sigkill", cfg=cfg_kill)
    if started(s, 3.0):
        fr0 = s.frames()
        moving = any(struct.unpack("<i", d[2:6])[0] != 0 for t, i, d in fr0 if 0x181 <= i <= 0x184 and len(d) >= 6 and t > time.time() - 1.0)
        check(moving, "sigkill: the wheels turn before the kill")
        t_kill = time.time()
        s.moca.signal(signal.SIGKILL)
        # the consumer's 200 ms, ~130 ms of quick-stop ramp, 200 ms standing: ~0.6 s of sim time
        time.sleep(0.6 * (20 if hil.IN_UML else 1) + 2.0)
        fr = s.frames()
        hb_master = [t for t, i, d in fr if i == 0x77F and t <= t_kill + 1.0]
        t_last = max(hb_master) if hb_master else t_kill
        check(hb_master, f"sigkill: moca's heartbeat (0x77F) was on the bus before the kill ({len(hb_master)} frames)")
        for node in range(1, 5):
            emcy = [(t, d) for t, i, d in fr if i == 0x80 + node and t > t_kill and len(d) >= 2
                    and struct.unpack("<H", d[:2])[0] == 0x8130]
            dt = (emcy[0][0] - t_last) * 1e3 if emcy else None
            check(emcy, f"sigkill: node {node} EMCY 0x8130 (master heartbeat lost) "
                  f"{None if dt is None else round(dt, 1)} ms (wall) after moca's last heartbeat")
        # No master, no SYNC, no TPDOs: that the base stands is the sim's ground truth.
        tr = [hil.truth_decode(d) for t, d in rec["MOCA_SIM_TRUTH"] if t >= t_kill]
        tail = [g for g in tr if g["utime"] >= tr[-1]["utime"] - 200_000] if tr else []
        moved = max((math.dist(g["base_pose"][:2], tail[-1]["base_pose"][:2]) for g in tail), default=None)
        check(tail and moved < 1e-4, f"sigkill: the base stands at the end (moved {moved} m over the last 0.2 s of sim time, "
              f"{len(tr)} truth messages since the kill)")
        print(f"sigkill: moca exit {s.moca.wait(5)} (killed)")
    print("exit", s.end())

rec.close()
rec.save(os.path.join(tmp, "lcm.pickle"))
print("logs in", tmp)
c.finish(f"run faults {CASES}")
