#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
# hil-timeout: 1200
"""The real drake-franka-driver's behaviour against the product (issue 11), over vcan0 + LCM.
moca-sim's fake driver behaves as RobotLocomotion/drake-franka-driver's franka_driver.cc does
(sim/src/panda_driver.rs says where each behaviour comes from). Cases (HIL_DRIVER_CASES, default
all):

- burst: the fake driver alone (moca-sim --can none, realtime), and this script as a careless
  client: 50 ms of a 2 Nm torque command on joint 1 answering each status, then silence. The
  driver applies the last command until it expires (--expire_sec 0.1 by its wall clock), then
  damps: the arm comes to rest (every |dq| < 0.05 rad/s from 1.5 s after the burst), no reflex,
  the status stream goes on (the driver did not exit), "Torque command expiration" in its log.
- restart: the door mission (moca run, lockstep; ended by SIGTERM once the mission is complete)
  with a collision at the
  hand at sim time RESTART_AT_S (the scenario's [push]: 250 N down for 50 ms, above the
  driver's --cartesian_force_limit 100): the arm reflexes, the fake driver logs, recovers and
  exits as the real one does; --restart-after-s 2 brings it back. The bridge: the status loss is
  a fault, the drives are quick-stopped, the stream's return is logged with what to do;
  MOCA_RESUME (acknowledge_faults) resumes, and the mission completes (exit 0, door open).
- clock: the door mission with the fake driver's PC clock 10 s ahead and 10 s behind
  (--clock-offset-ms +-10000): the bridge answers each status with its utime, so the driver's
  expiry accepts every command and the mission completes; the sim's success rate is printed.
- panic: `moca run --inject-panic-after-s 3` (a test bench's option): the panic hook's links
  send the fake driver a zero command stamped 1.1 s before the last status (it drops it as
  expired at once and damps: the arm at rest from 1 s after) and every drive a quick stop with
  target 0 (their last RPDO1).
- push: a constant 20 N at the TCP along +x from sim time 1 s (the scenario's [push]), the
  bridge holding the pose it started at (a one-phase mission, `hold`) for 5 s of sim time:
  in CLM the true base ends further along +x than in the same run without the push; in
  Manipulation the base stays within 5 mm of where it started.
"""
import math
import os
import re
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "lib"))
import hil  # noqa: E402

URL = hil.lcm_url(7754)
STATUS_TIMEOUT_MS = 1000 if hil.IN_UML else 10
RESTART_AT_S = 4.0
RESTART_AFTER_S = 2.0
DOOR_TIMEOUT_S = float(os.environ.get("HIL_DOOR_TIMEOUT", "420"))
# The mission commands 90 deg and asks for 80 (its door_opened end); the ground truth must
# agree, 3 deg allowed for the bridge's estimate from the hand (it has no door sensor).
DOOR_COMMANDED_DEG, DOOR_MIN_DEG = 90.0, 77.0

moca, sim = hil.need_bins(("moca", "MOCA_BIN"), ("moca-sim", "MOCA_SIM"))
tmp = tempfile.mkdtemp(prefix="hil-driver-")
hil.lcm_types(tmp)
from drake import lcmt_panda_command, lcmt_panda_status  # noqa: E402
from moca import resume_command  # noqa: E402

chk = hil.Checker("checks/54-driver.py")
check = chk.check
cases = os.environ.get("HIL_DRIVER_CASES", "burst,restart,clock,push,panic").split(",")
DOOR_SCENARIO = open(os.path.join(hil.REPO, "sim", "scenarios", "door.toml")).read()


def scenario(name, extra):
    path = os.path.join(tmp, name)
    with open(path, "w") as f:
        f.write(DOOR_SCENARIO + "\n" + extra + "\n")
    return path


def status_list(rec, after_utime=None):
    out = []
    for t, d in rec["PANDA_STATUS"]:
        try:
            m = lcmt_panda_status.decode(d)
        except ValueError:
            continue
        if after_utime is None or m.utime >= after_utime:
            out.append((t, m))
    return out


def case_burst():
    rec = hil.LcmRecorder(URL, ["PANDA_STATUS"])
    simp = hil.Proc([sim, "--can", "none", "--lcm", URL, "--clock", "realtime", "--truth-hz", "0"],
                    os.path.join(tmp, "burst.sim.log"))
    try:
        end = time.time() + 30
        while time.time() < end and len(rec["PANDA_STATUS"]) < 200:
            time.sleep(0.05)
        check(len(rec["PANDA_STATUS"]) >= 200, f"burst: the fake driver publishes statuses ({len(rec['PANDA_STATUS'])})")
        # 50 ms of answers by the arm's clock: each new status answered with its own utime (as
        # the bridge does) until the statuses' utime has advanced 50 ms. By the arm's clock, not
        # the wall's: in user-mode-linux the realtime sim can publish only 4 statuses in 50 ms
        # of wall time (CI: 563 ticks/s with stalls), too few for a burst. A wall cap of 5 s.
        t_end = time.time() + 5.0
        answered, last_u, first_u = 0, None, None
        while time.time() < t_end and (first_u is None or last_u < first_u + 50_000):
            st = rec["PANDA_STATUS"]
            if st:
                m = lcmt_panda_status.decode(st[-1][1])
                if m.utime != last_u:
                    last_u = m.utime
                    first_u = m.utime if first_u is None else first_u
                    c = lcmt_panda_command()
                    c.utime = m.utime
                    c.control_mode_expected = lcmt_panda_status.CONTROL_MODE_TORQUE
                    c.num_joint_position = c.num_joint_velocity = 0
                    c.joint_position, c.joint_velocity = [], []
                    c.num_joint_torque = 7
                    c.joint_torque = [2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
                    rec.publish("PANDA_COMMAND", c.encode())
                    answered += 1
            time.sleep(0.0005)
        check(answered >= 5, f"burst: {answered} commands of 2 Nm on joint 1 over {(last_u - first_u) / 1e3 if answered else 0:.0f} ms of arm time")
        burst_end_utime = last_u
        time.sleep(3.0)
        after = status_list(rec, burst_end_utime)
        late = [m for _, m in after if m.utime >= burst_end_utime + 1_500_000]
        peak = max((max(abs(v) for v in m.joint_velocity) for _, m in after), default=None)
        still = max((max(abs(v) for v in m.joint_velocity) for m in late), default=None)
        print(f"burst: max |dq| {peak} rad/s after the burst, {still} rad/s from 1.5 s on ({len(late)} statuses)")
        check(late, f"burst: the status stream goes on after the burst ({len(late)} statuses from 1.5 s on): the driver did not exit")
        check(still is not None and still < 0.05, f"burst: the arm at rest from 1.5 s after the burst (max |dq| {still})")
        modes = {m.robot_mode for _, m in after}
        check(lcmt_panda_status.kReflex not in modes, f"burst: no reflex (robot modes seen {sorted(modes)})")
    finally:
        rc = simp.end()
        rec.close()
    text = simp.text()
    print("\n".join(text.splitlines()[-6:]))
    check("Torque command expiration" in text, "burst: the driver logged the command's expiry, then damped")
    check("arm reflex" not in text, "burst: no arm reflex in the sim's log")
    m = re.search(r"reflexes (\d+)", text)
    check(m and m.group(1) == "0", f"burst: the sim's summary counts {m.group(1) if m else '?'} reflexes")
    check(rc == 0, f"burst: moca-sim exited {rc}")


def door_checks(tag, s, rc, timed_out, truths, wall):
    out, sim_out = s.moca.text(), s.sim.text()
    print("\n".join(out.splitlines()[-10:]))
    print("\n".join(sim_out.splitlines()[-6:]))
    check(not timed_out, f"{tag}: moca run finished within {DOOR_TIMEOUT_S:.0f} s ({wall:.1f} s)")
    check(rc == 0, f"{tag}: moca run exited {rc}")
    check("mission complete" in out, f"{tag}: 'mission complete' in the log")
    if truths:
        deg = math.degrees(truths[-1]["door_angle"])
        check(DOOR_MIN_DEG <= deg <= DOOR_COMMANDED_DEG + 2.0,
              f"{tag}: door at {deg:.1f} deg by the ground truth (commanded {DOOR_COMMANDED_DEG}, at least {DOOR_MIN_DEG})")
    else:
        check(False, f"{tag}: ground truth received")
    m = re.search(r"success_rate=([0-9.]+)", sim_out)
    if m:
        print(f"{tag}: fake driver's success rate {float(m.group(1)):.4f}")
    return out, sim_out


def case_restart():
    cfg = hil.moca_sim_config(tmp, URL, hb_consumer_ms=2000 if hil.IN_UML else None, name="moca-restart.toml")
    scen = scenario("restart.toml", f"[push]\nforce = [0.0, 0.0, -250.0]\nstart_s = {RESTART_AT_S}\nduration_s = 0.05")
    rec = hil.LcmRecorder(URL, ["MOCA_SIM_TRUTH", "PANDA_STATUS"])
    s = hil.RunSession("restart", tmp, cfg, URL, moca, sim,
                       sim_args=["--scenario", scen, "--restart-after-s", str(RESTART_AFTER_S)],
                       status_timeout_ms=STATUS_TIMEOUT_MS, truth_hz=20)
    t0 = time.time()
    rc, timed_out = None, True
    down = s.sim.wait_for(r"Running recovery|control loop exception|Control loop exception", 120)
    check(down, "restart: the collision at the hand: the fake driver's control loop ended (reflex, recovery, exit)")
    fault = s.moca.wait_for(r"no arm status for", 30)
    check(fault, "restart: the bridge: the status loss is a fault")
    back = s.moca.wait_for(r"PANDA_STATUS is back after", 60)
    check(back, "restart: the bridge: the stream's return logged with what to do")
    m = re.search(r"PANDA_STATUS is back after ([0-9.]+) s[^\n]*", s.moca.text())
    if m:
        print("restart: " + m.group(0))
    quick = re.search(r"drive \d: Some\(OperationEnabled\) -> Some\(QuickStopActive\)", s.moca.text())
    check(quick, "restart: the drives were quick-stopped")
    if back:
        time.sleep(1.0)
        n_from = len(s.moca.text())
        r = resume_command()
        r.utime = int(time.time() * 1e6)
        r.acknowledge_faults = 1
        rec.publish("MOCA_RESUME", r.encode())
        ok = False
        end = time.time() + 30
        while time.time() < end and not ok:
            ok = re.search(r"\bresumed\b", s.moca.text()[n_from:]) is not None
            time.sleep(0.1)
        check(ok, "restart: MOCA_RESUME resumed without restarting moca")
        # Without --exit-after-mission (which ends the run on a fault, for the tests that want
        # that): the mission completes, then SIGTERM (a clean exit, 0).
        timed_out = not s.moca.wait_for(r"mission complete", DOOR_TIMEOUT_S)
    wall = time.time() - t0
    time.sleep(1.0)
    rc = s.end()
    rec.close()
    truths = [hil.truth_decode(d) for _, d in rec["MOCA_SIM_TRUTH"]]
    out, sim_out = door_checks("restart", s, rc, timed_out, truths, wall)
    check(re.search(r"restarts 1\b", sim_out), "restart: the sim's summary counts one driver restart")


def case_clock(offset_ms):
    tag = f"clock {offset_ms:+d} ms"
    cfg = hil.moca_sim_config(tmp, URL, hb_consumer_ms=2000 if hil.IN_UML else None, name=f"moca-clock{offset_ms}.toml")
    rec = hil.LcmRecorder(URL, ["MOCA_SIM_TRUTH"])
    s = hil.RunSession(f"clock{offset_ms}", tmp, cfg, URL, moca, sim,
                       sim_args=["--clock-offset-ms", str(offset_ms)],
                       moca_args=["--exit-after-mission"], status_timeout_ms=STATUS_TIMEOUT_MS, truth_hz=20)
    t0 = time.time()
    rc = s.moca.wait(DOOR_TIMEOUT_S)
    timed_out = rc is None
    wall = time.time() - t0
    rc = s.end()
    rec.close()
    truths = [hil.truth_decode(d) for _, d in rec["MOCA_SIM_TRUTH"]]
    out, sim_out = door_checks(tag, s, rc, timed_out, truths, wall)
    m = re.search(r"expired=(\d+)", sim_out)
    # A command can expire only if it came late: in lockstep, after the sim stopped waiting for
    # it (a lockstep timeout, on host stalls of this VM: up to 0.2 s measured). A bridge that
    # stamped its commands with its own clock instead of the status's would have every one of
    # the ~40 000 expire. So: at most 5 plus the sim's lockstep timeouts.
    lt = re.search(r"lockstep timeouts (\d+)", sim_out)
    late = int(lt.group(1)) if lt else 0
    print(f"{tag}: commands the driver dropped as expired: {m.group(1) if m else '?'} (lockstep timeouts {late})")
    check(m and int(m.group(1)) <= 5 + late,
          f"{tag}: at most 5 + {late} (the lockstep timeouts) commands expired by the driver's clock ({m.group(1) if m else '?'})")


def case_panic():
    """moca panics mid-locomotion (--inject-panic-after-s, a test bench's option): the panic
    hook sends the fake driver an already-expired zero command (the driver damps at once instead
    of applying the last torque until it expires) and every drive a quick stop."""
    cfg = hil.moca_sim_config(tmp, URL, hb_consumer_ms=2000 if hil.IN_UML else None, name="moca-panic.toml")
    rec = hil.LcmRecorder(URL, ["PANDA_STATUS", "PANDA_COMMAND"])
    s = hil.RunSession("panic", tmp, cfg, URL, moca, sim, moca_args=["--inject-panic-after-s", "3"],
                       status_timeout_ms=STATUS_TIMEOUT_MS)
    rc = s.moca.wait(120)
    out = s.moca.text()
    check(rc not in (None, 0), f"panic: moca ended by the panic (exit {rc})")
    m = re.search(r"moca: panic: best-effort stop sent: arm expired zero-torque command \(utime (\d+)\)[^,]*, (\d) drives quick-stopped, (\d+) sends failed", out)
    check(m and m.group(2) == "4" and m.group(3) == "0", "panic: the hook sent the arm's expired command and 4 quick stops"
          + (f" ({m.group(0)})" if m else ""))
    # The arm, by the fake driver's statuses: 1 s of arm time after the panic every joint below
    # 0.05 rad/s (in lockstep, with nobody answering, the sim ticks every 20 ms: 1 s is ~20 s).
    cmds = [lcmt_panda_command.decode(d) for _, d in rec["PANDA_COMMAND"]]
    t_cmd = [t for t, _ in rec["PANDA_COMMAND"]]
    last_t = t_cmd[-1] if t_cmd else time.time()
    expired = [c for c in cmds if m and c.utime == int(m.group(1))]
    check(expired and all(x == 0.0 for x in expired[-1].joint_torque), "panic: the expired zero command reached PANDA_COMMAND")
    end = time.time() + 60
    st = []
    while time.time() < end:
        st = [lcmt_panda_status.decode(d) for t, d in rec["PANDA_STATUS"] if t > last_t]
        if st and (st[-1].robot_utime - st[0].robot_utime) * 1e-6 >= 1.5:
            break
        time.sleep(0.5)
    late = [x for x in st if st and (x.robot_utime - st[0].robot_utime) * 1e-6 >= 1.0]
    fast = max((max(abs(v) for v in x.joint_velocity) for x in late), default=None)
    print(f"panic: after the hook, max |dq| {max((max(abs(v) for v in x.joint_velocity) for x in st), default=None)} rad/s, "
          f"{fast} rad/s from 1 s of arm time on ({len(late)} statuses)")
    check(late and fast < 0.05, f"panic: the arm at rest (driver's damping) from 1 s after the panic (max |dq| {fast})")
    check(all(x.robot_mode != lcmt_panda_status.kReflex for x in st), "panic: no reflex")
    s.end()
    rec.close()
    sim_out = s.sim.text()
    e = re.search(r"expired=(\d+)", sim_out)
    check(e and int(e.group(1)) >= 1, f"panic: the fake driver dropped the hook's command as expired ({e.group(1) if e else '?'}) and damped")
    fr = s.frames()
    for node in range(1, 5):
        r = hil.rpdo1(fr, node)
        last = r[-1] if r else None
        check(last is not None and hil.is_quick_stop(last[1]) and last[2] == 0,
              f"panic: node {node}'s last RPDO1 is the quick stop with target 0 ({None if last is None else (hex(last[1]), last[2])})")


HOLD_MISSION = """name = "hold"
initial_gripper = "open"

[[phase]]
name = "hold"
stage = "reach_grasp"
mode = "{mode}"
transition_s = 0.0
motion = {{ type = "hold" }}
until = {{ type = "duration", seconds = 60.0 }}
"""


def push_run(mode, force):
    name = f"push-{mode}-{'on' if any(force) else 'off'}"
    mpath = os.path.join(tmp, f"{name}.mission.toml")
    with open(mpath, "w") as f:
        f.write(HOLD_MISSION.format(mode=mode))
    cfg = hil.moca_sim_config(tmp, URL, hb_consumer_ms=2000 if hil.IN_UML else None, name=f"{name}.toml")
    text = open(cfg).read().replace(os.path.join(hil.REPO, "config", "missions", "door.toml"), mpath)
    with open(cfg, "w") as f:
        f.write(text)
    scen = scenario(f"{name}.scenario.toml",
                    f"[push]\nforce = [{force[0]}, {force[1]}, {force[2]}]\nstart_s = 1.0\nduration_s = inf")
    rec = hil.LcmRecorder(URL, ["MOCA_SIM_TRUTH"])
    s = hil.RunSession(name, tmp, cfg, URL, moca, sim, sim_args=["--scenario", scen, "--duration", "5.0"],
                       status_timeout_ms=STATUS_TIMEOUT_MS, truth_hz=50)
    s.sim.wait(240)
    s.end()
    rec.close()
    truths = [hil.truth_decode(d) for _, d in rec["MOCA_SIM_TRUTH"]]
    faults = [line for line in s.moca.text().splitlines() if "ERROR" in line and "fault" in line and "no arm status" not in line]
    check(not faults, f"{name}: no fault while holding {faults[:2]}")
    check("arm reflex" not in s.sim.text(), f"{name}: no arm reflex")
    if not truths:
        check(False, f"{name}: ground truth received")
        return None
    b0, b1 = truths[0]["base_pose"], truths[-1]["base_pose"]
    print(f"{name}: base from ({b0[0]:.4f}, {b0[1]:.4f}) to ({b1[0]:.4f}, {b1[1]:.4f})")
    return (b1[0] - b0[0], b1[1] - b0[1])


def case_push():
    none = push_run("clm", (0.0, 0.0, 0.0))
    clm = push_run("clm", (20.0, 0.0, 0.0))
    manip = push_run("manipulation", (20.0, 0.0, 0.0))
    if none and clm:
        y = clm[0] - none[0]
        print(f"push: CLM base moved {clm[0] * 1e3:.1f} mm along +x with the push, {none[0] * 1e3:.1f} mm without: "
              f"yields {y * 1e3:.1f} mm")
        check(y > 0.5e-3, f"push: in CLM the base yields along the push ({y * 1e3:.1f} mm more than without it)")
    if manip:
        d = math.hypot(*manip)
        check(d < 5e-3, f"push: in Manipulation the base stays within 5 mm ({d * 1e3:.2f} mm)")


for c in cases:
    print(f"--- case {c}")
    if c == "burst":
        case_burst()
    elif c == "restart":
        case_restart()
    elif c == "clock":
        case_clock(10000)
        case_clock(-10000)
    elif c == "push":
        case_push()
    elif c == "panic":
        case_panic()
    else:
        check(False, f"unknown case {c}")
chk.finish(f"the real driver's behaviour against the product ({', '.join(cases)})")
