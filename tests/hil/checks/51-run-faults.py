#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
"""Faults with the bridge and the sim as separate processes (moca-sim --clock lockstep on
vcan0 + LCM, `moca run` on the door mission), each checked on a candump trace and on the LCM
traffic:

- status-loss: the sim is paused (SIGSTOP) mid-motion -> every drive gets an RPDO1 with the
  quick-stop controlword and target 0 within LIMIT_MS of the pause, no torque command is sent
  after the fault, the fault is logged; the sim continues (SIGCONT), MOCA_RESUME -> torque
  commands flow again and the drives are back in operation enabled (controlword 0x000F);
- malformed: garbage, truncated and wrong-fingerprint messages on PANDA_STATUS while running
  are counted and refused (the summary line), the robot keeps running (no fault);
- heartbeat: drive 2's heartbeat stops (moca-sim --inject heartbeat-stop:2@T) -> quick stop of
  every drive within the consumer time + LIMIT_MS, "heartbeat" in the fault;
- sigterm: SIGTERM to moca mid-motion -> quick stop, then disable voltage (controlword 0x0000)
  on every drive, the arm's last commands are zeros, exit 0.

HIL_FILTER-like selection: HIL_RUN_FAULTS=status-loss,sigterm (default all). Binaries as in 50-run-door.py.
"""
import math
import os
import re
import signal
import struct
import subprocess
import sys
import tempfile
import threading
import time

import lcm

IFACE = os.environ.get("HIL_IFACE", "vcan0")
REPO = os.environ.get("HIL_REPO", os.path.abspath(os.path.join(os.path.dirname(__file__), "../../..")))
PORT = 7752
URL = f"udpm://239.255.76.67:{PORT}?ttl=0"
# The stated time: the status timeout (STATUS_TIMEOUT_MS here) + one 10 ms base cycle;
# user-mode-linux adds stalls of tens of ms (vcan-in-uml.md), so the check allows LIMIT_MS more.
LIMIT_MS = float(os.environ.get("HIL_STOP_LIMIT_MS", "150"))
STATUS_TIMEOUT_MS = 1000
HB_CONSUMER_MS = 2000
# The bridge times its watchdogs by the arm's clock (robot_utime, as libfranka
# does), and inside user-mode-linux moca-sim's clock falls behind the wall
# clock that stamps the CAN trace (80-600 sim ticks/s measured there; CI runs
# saw 2576 and 3472 ms on the trace for 2000 ms of arm time). So in UML this
# case checks behaviour (the stop comes, and not before the consumer time),
# with a wide upper bound; natively the plain LIMIT_MS applies.
CLOCK_SLACK = float(os.environ.get("HIL_CLOCK_SLACK", "1.5" if os.environ.get("HIL_RUNNER") == "uml" else "0"))
HB_LIMIT_MS = HB_CONSUMER_MS * (1 + CLOCK_SLACK) + 10 + LIMIT_MS
CASES = os.environ.get("HIL_RUN_FAULTS", "status-loss,malformed,heartbeat,sigterm").split(",")


def find(name, env):
    cands = [os.environ[env]] if os.environ.get(env) else []
    for base in [os.environ.get("CARGO_TARGET_DIR"), os.path.join(REPO, "target")]:
        if base:
            cands += [os.path.join(base, p, name) for p in ["release", "debug"]]
    return next((c for c in cands if os.access(c, os.X_OK)), None)


moca = find("moca", "MOCA_BIN")
sim = find("moca-sim", "MOCA_SIM")
if moca is None or sim is None:
    print(f"SKIP: moca ({moca}) or moca-sim ({sim}) is not built")
    sys.exit(77)

tmp = tempfile.mkdtemp(prefix="hil-run-faults-")
# Python LCM types from the product's .lcm files (lcm-gen, liblcm-bin).
subprocess.check_call(["lcm-gen", "--python", "--ppath", tmp]
                      + [os.path.join(REPO, "protocol/lcm/moca", f) for f in os.listdir(os.path.join(REPO, "protocol/lcm/moca"))])
sys.path.insert(0, tmp)
from moca import resume_command  # noqa: E402

cfg = open(os.path.join(REPO, "config", "moca-sim.toml")).read()
cfg = cfg.replace("../controller/", os.path.join(REPO, "controller") + "/")
cfg = cfg.replace("missions/door.toml", os.path.join(REPO, "config", "missions", "door.toml"))
cfg = cfg.replace("udpm://239.255.76.67:7667?ttl=0", URL)
cfg = cfg.replace('interface = "vcan0"', f'interface = "{IFACE}"')
cfg = cfg.replace("sched_fifo_priority = 80", "# sched_fifo_priority = 80")
# ... and threads stall for tens of ms: wider watchdogs (moca run --status-timeout-ms, the
# heartbeat consumer time), so that the checks test behaviour, not the guest's timing.
cfg = cfg.replace("heartbeat_consumer_ms = 50", f"heartbeat_consumer_ms = {HB_CONSUMER_MS}")
cfg_path = os.path.join(tmp, "moca.toml")
open(cfg_path, "w").write(cfg)

lc = lcm.LCM(URL)
cmd_times = []
lc.subscribe("PANDA_COMMAND", lambda ch, data: cmd_times.append((time.time(), data)))
stop_lcm = threading.Event()
threading.Thread(target=lambda: [lc.handle_timeout(50) for _ in iter(lambda: stop_lcm.is_set(), True)],
                 daemon=True).start()


def torques(data):
    # lcmt_panda_command: fp, utime, n_pos, pos[], n_vel, vel[], n_tau, tau[], mode
    o = 16
    (n,) = struct.unpack(">i", data[o:o + 4]); o += 4 + 8 * n
    (n,) = struct.unpack(">i", data[o:o + 4]); o += 4 + 8 * n
    (n,) = struct.unpack(">i", data[o:o + 4]); o += 4
    return struct.unpack(">%dd" % n, data[o:o + 8 * n])


class Session:
    def __init__(self, name, sim_args=()):
        self.name = name
        self.dump_path = os.path.join(tmp, f"{name}.candump")
        self.dump = subprocess.Popen(["candump", "-L", IFACE], stdout=open(self.dump_path, "w"),
                                     stderr=subprocess.DEVNULL)
        time.sleep(0.3)
        self.sim_log = os.path.join(tmp, f"{name}.sim.log")
        self.sim = subprocess.Popen([sim, "--can", IFACE, "--lcm", URL, "--clock", "lockstep",
                                     "--lockstep-timeout-ms", "20", "--truth-hz", "0", *sim_args],
                                    stdout=open(self.sim_log, "w"), stderr=subprocess.STDOUT)
        time.sleep(0.5)
        self.log_path = os.path.join(tmp, f"{name}.moca.log")
        self.log = open(self.log_path, "w")
        self.moca = subprocess.Popen([moca, "run", "--config", cfg_path, "--status-timeout-ms", str(STATUS_TIMEOUT_MS)], stdout=self.log,
                                     stderr=subprocess.STDOUT, env=dict(os.environ, RUST_LOG="info"))

    def text(self):
        self.log.flush()
        return open(self.log_path).read()

    def wait_for(self, pattern, timeout):
        t = time.time()
        while time.time() - t < timeout:
            if re.search(pattern, self.text()):
                return True
            if self.moca.poll() is not None:
                return False
            time.sleep(0.1)
        return False

    def end(self):
        for p in [self.moca, self.sim]:
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
                p.send_signal(signal.SIGTERM)
        for p in [self.moca, self.sim]:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        self.dump.send_signal(signal.SIGINT)
        self.dump.wait(timeout=5)
        self.log.close()
        return self.moca.returncode

    def frames(self):
        out = []
        for l in open(self.dump_path):
            m = re.match(r"\((\d+\.\d+)\)\s+\S+\s+([0-9A-Fa-f]+)#([0-9A-Fa-f]*)", l)
            if m:
                out.append((float(m.group(1)), int(m.group(2), 16), bytes.fromhex(m.group(3))))
        return out


def rpdo1(frames, node, after):
    return [(t, struct.unpack("<H", d[:2])[0], struct.unpack("<i", d[2:6])[0] if len(d) >= 6 else None)
            for t, i, d in frames if i == 0x200 + node and t >= after and len(d) >= 2]


def first_quick_stop(frames, node, after):
    for t, cw, v in rpdo1(frames, node, after):
        if cw & 0x6 == 0x2:
            return t, v
    return None


fails = []


def check(cond, what):
    print(("ok: " if cond else "FAIL: ") + what)
    if not cond:
        fails.append(what)


def started(s, extra_s):
    ok = s.wait_for(r"phase 0 started", 120)
    check(ok, f"{s.name}: running, phase 0 started")
    time.sleep(extra_s)
    return ok


if "status-loss" in CASES:
    s = Session("status-loss")
    if started(s, 3.0):
        t_pause = time.time()
        s.sim.send_signal(signal.SIGSTOP)
        # wait past the stated stop time before reading the trace (a 1.0 s wait
        # raced the 1000 ms watchdog: the stop came after the trace was read)
        time.sleep((STATUS_TIMEOUT_MS + 10 + LIMIT_MS) / 1e3 + 0.3)
        n_cmd_late = sum(1 for t, _ in cmd_times if t > t_pause + 0.05)  # the sim is paused: no status to answer
        fr = s.frames()
        for node in range(1, 5):
            q = first_quick_stop(fr, node, t_pause)
            check(q is not None and (q[0] - t_pause) * 1e3 <= STATUS_TIMEOUT_MS + 10 + LIMIT_MS and q[1] == 0,
                  f"status-loss: node {node} quick stop + target 0 at {None if q is None else round((q[0] - t_pause) * 1e3, 1)} ms (limit {STATUS_TIMEOUT_MS + 10 + LIMIT_MS})")
        check(n_cmd_late == 0, f"status-loss: {n_cmd_late} torque commands after the pause (want 0)")
        check("no arm status" in s.text(), "status-loss: the fault is logged")
        s.sim.send_signal(signal.SIGCONT)
        time.sleep(0.5)
        t_resume = time.time()
        msg = resume_command()
        msg.utime = int(time.time() * 1e6)
        msg.acknowledge_faults = 1
        lc.publish("MOCA_RESUME", msg.encode())
        ok = s.wait_for(r"resumed", 20)
        check(ok, "status-loss: 'resumed' after MOCA_RESUME")
        time.sleep(1.0)
        n_after = sum(1 for t, _ in cmd_times if t > t_resume)
        check(n_after > 50, f"status-loss: {n_after} torque commands after the resume")
        fr = s.frames()
        enabled = all(any(cw & 0x8F == 0x0F for t, cw, v in rpdo1(fr, n, t_resume)) for n in range(1, 5))
        check(enabled, "status-loss: every drive commanded to operation enabled again (0x000F)")
    print("exit", s.end())

if "malformed" in CASES:
    s = Session("malformed")
    if started(s, 1.0):
        fp = bytes.fromhex("0123456789abcdef")
        junk = [b"", b"\x00" * 3, fp + b"\x00" * 40, os.urandom(200)]
        for i in range(40):
            lc.publish("PANDA_STATUS", junk[i % len(junk)])
            time.sleep(0.01)
        time.sleep(1.0)
        check(s.moca.poll() is None, "malformed: moca still running")
        txt_before = s.text()
        check("fault:" not in txt_before, "malformed: no fault")
        s.moca.send_signal(signal.SIGTERM)
        s.moca.wait(timeout=20)
        txt = s.text()
        m = re.search(r"status_refused=(\d+) status_fingerprint=(\d+) status_malformed=(\d+)", txt)
        check(m is not None and int(m.group(1)) >= 40 and int(m.group(2)) >= 10 and int(m.group(3)) >= 10,
              f"malformed: refused / fingerprint / malformed counted: {m.groups() if m else None}")
        check("PANDA_STATUS refused" in txt, "malformed: refusals logged")
    print("exit", s.end())

if "heartbeat" in CASES:
    s = Session("heartbeat", ["--inject", "heartbeat-stop:2@1.0"])
    if started(s, 0.0):
        ok = s.wait_for(r"fault: .*heartbeat", 60)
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
    print("exit", s.end())

if "sigterm" in CASES:
    s = Session("sigterm")
    if started(s, 3.0):
        t_term = time.time()
        s.moca.send_signal(signal.SIGTERM)
        try:
            rc = s.moca.wait(timeout=20)
        except subprocess.TimeoutExpired:
            rc = None
        check(rc == 0, f"sigterm: moca exit {rc} (want 0)")
        fr = s.frames()
        for node in range(1, 5):
            r = rpdo1(fr, node, t_term)
            qi = next((k for k, (t, cw, v) in enumerate(r) if cw & 0x6 == 0x2), None)
            di = next((k for k, (t, cw, v) in enumerate(r) if cw & 0x2 == 0), None)
            check(qi is not None and di is not None and qi < di,
                  f"sigterm: node {node}: quick stop then disable voltage")
        last = [torques(d) for t, d in cmd_times if t > t_term][-5:]
        check(len(last) == 5 and all(all(x == 0.0 for x in tau) for tau in last),
              "sigterm: the last torque commands are zeros")
        check("controlled stop" in s.text(), "sigterm: controlled stop logged")
    print("exit", s.end())

stop_lcm.set()
print("logs in", tmp)
if fails:
    print(f"FAIL: {len(fails)} checks failed")
    sys.exit(1)
print("PASS: run faults", CASES)
