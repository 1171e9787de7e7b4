#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
# hil-timeout: 1500
"""Issue 15: the drives a real base has, over the wires (moca-sim --clock lockstep on vcan0 +
LCM, `moca run` on the door mission; each case a session of its own):

- swap: the cables of the front-left and front-right drives swapped (the scenario's
  `drives.swap_identities`: the drive at node-id 1 answers with node 2's serial number and the
  other way round), moca configured with each drive's serial number and identity_check =
  "strict" -> start-up refused: both drives failed with the mismatch named (node, object,
  expected, found), no NMT start on the trace (0x000 01 00 / 01 NN), no drive in operation
  enabled, every RPDO1 target 0, exit 2; the arm answered on every status until the exit (the
  start-up's damping, then the stop's damping and hold: a refusal is a stop, not silence);
- pv-warning: drives without cyclic synchronous velocity (0x6502 = 0x4, profile velocity
  only; CiA 402) -> the master reads 0x6502, writes 0x6060 = 3 (profile velocity) with the
  configured 0x6083 / 0x6084 ramps to every drive (SDO downloads on the trace) and the mission
  completes on them; mid-run drive 2 sends an EMCY warning (0x8120, CAN in error passive:
  moca-sim --inject warning:2@T) -> logged as a warning ("no stop"), on the trace, no fault
  bit, no quick stop, exit 0 with the door open;
- under-voltage: the e-stop cuts every drive's motor power mid-run (moca-sim --inject
  power-off:all@T, back at power-on:all@T2) -> each drive sends EMCY 0x3220 (under-voltage)
  and faults, statusword bit 4 (voltage enabled) clear in MOCA_STATUS, moca reads the error
  history (0x1003) and logs it; MOCA_RESUME while the power is off retries the fault reset with
  a backoff ("fault reset attempt", "no voltage") and is refused; once the power is back the next
  retry clears the faults, MOCA_RESUME resumes, every drive operation enabled again and the
  mission completes (door open by the ground truth).

HIL_DRIVE_CASES=swap,pv-warning,under-voltage (default all). Binaries: tests/hil/lib/hil.py find_bin.
"""
import math
import os
import re
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "lib"))
import hil  # noqa: E402

PORT = 7758
URL = hil.lcm_url(PORT)
CASES = os.environ.get("HIL_DRIVE_CASES", "swap,pv-warning,under-voltage").split(",")
DOOR_TIMEOUT_S = 600
# Sim times (s): moca starts its mission after ~2-3 s of sim time; the locomotion runs to ~14 s.
WARNING_AT_S = 6.0
POWER_OFF_AT_S = 6.0
# The power comes back after the retries while it is off (1 s, then 3 s after the first reset)
# and the refusal of the resume sent at the fault have happened (sim time runs with the loop).
POWER_ON_AT_S = 16.0
# The longest silence allowed between two torque commands: the driver's expire_sec (100 ms)
# natively; user-mode-linux stalls single ticks by up to ~300 ms on this loaded host
# (tests/hil/README.md), and the lockstep sim repeats a status the stalled bridge did not answer
# in time (its --lockstep-timeout-ms), so there 1 % of the statuses may go unanswered.
GAP_LIMIT_MS = float(os.environ.get("HIL_STOP_LIMIT_MS", "300" if hil.IN_UML else "0")) + 100

moca, sim = hil.need_bins(("moca", "MOCA_BIN"), ("moca-sim", "MOCA_SIM"))
tmp = tempfile.mkdtemp(prefix="hil-real-drives-")
hil.lcm_types(tmp)
from moca import event, resume_command, wholebody_status  # noqa: E402

W = wholebody_status
c = hil.Checker("checks/58-real-drives.py")
check = c.check
hb = 2000 if hil.IN_UML else None
rec = hil.LcmRecorder(URL, ["MOCA_STATUS", "MOCA_EVENT", "MOCA_SIM_TRUTH", "PANDA_STATUS", "PANDA_COMMAND"])

sc_door = open(os.path.join(hil.REPO, "sim", "scenarios", "door.toml")).read()


def scenario(name, drives):
    """sim/scenarios/door.toml with a [drives] section appended (the shipped file has none)."""
    if re.search(r"^\[drives\]", sc_door, re.M):
        raise RuntimeError("sim/scenarios/door.toml has a [drives] section now: update this check")
    path = os.path.join(tmp, name)
    with open(path, "w") as f:
        f.write(sc_door + "\n[drives]\n" + drives)
    return path


def statuses(after):
    return rec.decoded("MOCA_STATUS", W, after)


def events(after, severity=None):
    return [e for e in rec.decoded("MOCA_EVENT", event, after) if severity is None or e.severity == severity]


def sdo_downloads(frames, node, index, sub=0):
    """Values of the SDO expedited downloads to node's (index, sub) on the trace."""
    out = []
    for t, i, d in frames:
        if i == 0x600 + node and len(d) == 8 and d[0] in (0x2F, 0x2B, 0x27, 0x23):
            if int.from_bytes(d[1:3], "little") == index and d[3] == sub:
                n = 4 - ((d[0] >> 2) & 3)
                out.append(int.from_bytes(d[4:4 + n], "little"))
    return out


def resume(s, after, expect="resumed", timeout_s=30):
    """MOCA_RESUME acknowledging the last MOCA_STATUS fault_flags -> (`expect` logged, flags)."""
    st = statuses(after)
    flags = st[-1].fault_flags if st else -1
    return hil.send_resume(rec, s.moca, resume_command, flags, expect, timeout_s), flags


def door_open(tag):
    truths = [hil.truth_decode(d) for _, d in rec["MOCA_SIM_TRUTH"] if d]
    deg = math.degrees(truths[-1]["door_angle"]) if truths else float("nan")
    # The mission commands 90 deg and asks for 80 (3 deg allowed for the bridge's estimate).
    check(77.0 <= deg <= 92.0, f"{tag}: the door open at least 77 deg by the ground truth ({deg:.1f})")


def arm_answered(tag, t_from, t_to):
    """Every PANDA_STATUS from moca's first command after t_from to its last before t_to
    answered by a PANDA_COMMAND (a stop is a command): counts over that span (lockstep: one
    each), and the longest gap between two commands."""
    cmds = [t for t, _ in rec["PANDA_COMMAND"] if t_from <= t <= t_to]
    if len(cmds) < 2:
        check(False, f"{tag}: the arm commanded ({len(cmds)} PANDA_COMMAND)")
        return
    n_st = sum(1 for t, _ in rec["PANDA_STATUS"] if cmds[0] <= t <= cmds[-1])
    gap = max(b - a for a, b in zip(cmds, cmds[1:]))
    check(n_st > 50 and len(cmds) >= 0.99 * n_st and gap * 1e3 <= GAP_LIMIT_MS,
          f"{tag}: the arm commanded throughout ({len(cmds)} PANDA_COMMAND for {n_st} PANDA_STATUS over "
          f"{cmds[-1] - cmds[0]:.1f} s, longest gap {gap * 1e3:.0f} ms, at most {GAP_LIMIT_MS:.0f})")


cfg_plain = hil.moca_sim_config(tmp, URL, hb_consumer_ms=hb)

# ---------------------------------------------------------------- swap
if "swap" in CASES:
    cfg = open(cfg_plain).read()
    old = 'gear_ratio = 24.0\n'
    if old not in cfg:
        raise RuntimeError("config/moca-sim.toml has no 'gear_ratio = 24.0' any more: update this check")
    # The sim's drives carry their node-id as serial number (sim/src/drive.rs DriveIdentity);
    # the configuration names each wheel's drive by it, as a person copies it from the labels.
    cfg = cfg.replace(old, old + 'identity_check = "strict"\n', 1)
    for k, w in enumerate(("front_left", "front_right", "rear_left", "rear_right")):
        cfg += f"\n[base.identity.{w}]\nserial_number = {k + 1}\n"
    cfg_path = os.path.join(tmp, "swap.toml")
    open(cfg_path, "w").write(cfg)
    sc = scenario("swap-door.toml", 'swap_identities = ["front_left", "front_right"]\n')
    s = hil.RunSession("swap", tmp, cfg_path, URL, moca, sim, sim_args=["--scenario", sc],
                       status_timeout_ms=1000, truth_hz=20)
    try:
        t0 = time.time()
        rc = s.moca.wait(120)
        t_exit = time.time()
        out = s.moca.text()
        mism = [line for line in out.splitlines() if "serial number" in line]
        print("swap: " + "\n      ".join(mism[:4]))
        check(rc == 2 and "phase 0 started" not in out, f"swap: start-up refused (exit {rc}, no mission phase started)")
        for node, exp, found in ((1, 1, 2), (2, 2, 1)):
            named = [e for e in events(t0) if e.severity == event.SEVERITY_FAULT
                     and e.reason.startswith(f"drive {node}: serial number 0x1018:04 is 0x{found:X}, "
                                             f"the configuration expects 0x{exp:X}")]
            check(named, f"swap: drive {node}'s fault names the object, expected 0x{exp:X} and found 0x{found:X}")
        check(re.search(r"moca run: start-up refused: drive 1: serial number", out) and
              re.search(r"moca run: controlled stop", out), "swap: the refusal logged, then a controlled stop")
        fr = s.frames()
        nmt_start = [d for t, i, d in fr if i == 0x000 and len(d) == 2 and d[0] == 0x01]
        check(not nmt_start, f"swap: no NMT start on the trace ({[d.hex() for d in nmt_start[:3]]})")
        enabled = [n for n in range(1, 5) if any(cw & 0x8F == 0x0F for t, cw, v in hil.rpdo1(fr, n))]
        moving = [n for n in range(1, 5) if any(v not in (0, None) for t, cw, v in hil.rpdo1(fr, n))]
        check(not enabled and not moving,
              f"swap: no drive commanded to operation enabled ({enabled}) or to a nonzero target ({moving})")
        # Never silent on the arm: the start-up's damping, then the stop's damping and hold, on
        # every status until the exit (the sim answers each command with the next status).
        arm_answered("swap", t0, t_exit)
    finally:
        print("exit", s.end())

# ---------------------------------------------------------------- pv-warning
if "pv-warning" in CASES:
    sc = scenario("pv-door.toml", "supported_drive_modes = 0x4  # profile velocity only (CiA 402 0x6502 bit 2)\n")
    s = hil.RunSession("pv", tmp, cfg_plain, URL, moca, sim,
                       sim_args=["--scenario", sc, "--inject", f"warning=0x8120:2@{WARNING_AT_S}"],
                       moca_args=["--exit-after-mission"], status_timeout_ms=1000, truth_hz=20)
    try:
        t0 = time.time()
        rc = s.moca.wait(DOOR_TIMEOUT_S)
        out = s.moca.text()
        chosen = re.findall(r"drive (\d): mode of operation 3 \(profile velocity\); supported drive modes 0x6502 = 0x00000004", out)
        check(sorted(chosen) == ["1", "2", "3", "4"], f"pv: profile velocity chosen for drives {sorted(chosen)} (0x6502 read)")
        fr = s.frames()
        for n in range(1, 5):
            modes = sdo_downloads(fr, n, 0x6060)
            acc, dec = sdo_downloads(fr, n, 0x6083), sdo_downloads(fr, n, 0x6084)
            check(modes and modes[-1] == 3 and acc and dec,
                  f"pv: node {n}: 0x6060 = {modes} (3: profile velocity), 0x6083 = {acc}, 0x6084 = {dec} written")
        w = [line for line in out.splitlines() if "EMCY warning 0x8120" in line]
        print("pv-warning: " + (w[0] if w else "no warning line"))
        check(w and "no stop" in w[0], "pv-warning: drive 2's EMCY warning logged, no stop")
        emcy = [(t, d) for t, i, d in fr if i == 0x082 and len(d) >= 3 and d[0:2] == b"\x20\x81"]
        check(emcy, f"pv-warning: the EMCY 0x8120 on the trace ({len(emcy)})")
        if emcy:
            stops = [n for n in range(1, 5) if hil.first_quick_stop(fr, n, emcy[0][0]) is not None
                     and hil.first_quick_stop(fr, n, emcy[0][0])[0] < emcy[0][0] + 2.0]
            check(not stops, f"pv-warning: no quick stop within 2 s after the warning (nodes {stops})")
        st = statuses(t0)
        pairs = sorted({(x.run_state, x.fault_flags) for x in st})
        faults = [e.reason for e in events(t0, event.SEVERITY_FAULT)]
        check(st and all(x.fault_flags == 0 for x in st if x.run_state == W.RUN_RUNNING) and not faults,
              f"pv-warning: no fault: no fault event {faults[:2]}, no fault bit while running "
              f"((run_state, fault_flags) seen: {pairs})")
        check(rc == 0 and "mission complete" in out, f"pv: the mission completes on profile velocity (exit {rc})")
        door_open("pv")
    finally:
        print("exit", s.end())

# ---------------------------------------------------------------- under-voltage
if "under-voltage" in CASES:
    s = hil.RunSession("uv", tmp, cfg_plain, URL, moca, sim,
                       sim_args=["--inject", f"power-off:all@{POWER_OFF_AT_S}",
                                 "--inject", f"power-on:all@{POWER_ON_AT_S}"],
                       status_timeout_ms=1000, truth_hz=20)
    try:
        t0 = time.time()
        check(s.moca.wait_for(r"phase 0 started", 120), "under-voltage: running, phase 0 started")
        ok = s.moca.wait_for(r"fault: drive \d", 120)
        check(ok, "under-voltage: a drive fault when the motor power goes")
        time.sleep(1.0)
        fr = s.frames()
        uv = sorted({i - 0x80 for t, i, d in fr if 0x81 <= i <= 0x84 and d[0:2] == b"\x20\x32"})
        check(uv == [1, 2, 3, 4], f"under-voltage: EMCY 0x3220 from nodes {uv} on the trace")
        st = statuses(time.time() - 0.5)
        sw = list(st[-1].drive_statusword) if st else []
        check(sw and all(x & W.STATUSWORD_VOLTAGE_ENABLED == 0 for x in sw),
              f"under-voltage: MOCA_STATUS statusword bit 4 (voltage enabled) clear on every drive ({[hex(x) for x in sw]})")
        out = s.moca.text()
        hist = [line for line in out.splitlines() if "error history 0x1003" in line]
        check(hist and "0x3220" in hist[0], f"under-voltage: the error history read and logged: {hist[:1]}")
        # MOCA_RESUME with the power off: retried (each attempt logged), then refused.
        n_from = len(out)
        refused, flags = resume(s, t0, expect="resume refused: the drives did not enable", timeout_s=90)
        tail = s.moca.text()[n_from:]
        retries = [line for line in tail.splitlines() if "fault reset attempt" in line]
        print(f"under-voltage: {len(retries)} retries while off, e.g. {retries[:1]}")
        check(refused, f"under-voltage: MOCA_RESUME (0x{flags & 0xffffffff:x}) with the power off refused")
        check(retries and all("no voltage" in r for r in retries),
              "under-voltage: the fault reset retried while the power is off, each saying no voltage")
        check("resumed" not in [ln.rsplit(" ", 1)[-1] for ln in tail.splitlines()], "under-voltage: not resumed while off")
        # The power comes back (sim time POWER_ON_AT_S): the next retry clears every drive.
        end = time.time() + 240
        cleared = False
        while time.time() < end and not cleared:
            st = statuses(time.time() - 0.5)
            cleared = bool(st) and all(x & 0x18 == 0x10 for x in st[-1].drive_statusword)  # bit 4 set, bit 3 clear
            time.sleep(0.5)
        st = statuses(time.time() - 0.5)
        check(cleared, f"under-voltage: with the power back every drive's fault cleared, voltage enabled "
              f"({[hex(x) for x in st[-1].drive_statusword] if st else None})")
        t_resume = time.time()
        resumed, flags = resume(s, t_resume - 1.0)
        check(resumed, f"under-voltage: MOCA_RESUME (0x{flags & 0xffffffff:x}) with the power back resumed")
        if resumed:
            time.sleep(1.5)
            fr = s.frames()
            enabled = all(any(cw & 0x8F == 0x0F for t, cw, v in hil.rpdo1(fr, n, t_resume)) for n in range(1, 5))
            check(enabled, "under-voltage: every drive commanded to operation enabled again (0x000F)")
            done = s.moca.wait_for(r"mission complete|fault: joint \d+ at", DOOR_TIMEOUT_S) and "mission complete" in s.moca.text()
            check(done, "under-voltage: the mission completes after the resume")
            door_open("under-voltage")
        arm_answered("under-voltage", t0 + 5.0, time.time())
    finally:
        print("exit", s.end())

rec.close()
print("logs in", tmp)
c.finish(f"real drives {CASES}")
