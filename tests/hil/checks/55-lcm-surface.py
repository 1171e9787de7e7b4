#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
# hil-timeout: 600
"""Who may move the robot over LCM (issue 12), with the bridge and the sim as separate processes
(moca-sim --clock lockstep on vcan0 + LCM, `moca run` on the door mission). One session, in
order, while the mission's locomotion runs:

- replay: operator commands recorded by lcm-logger (mode and target commands this script sent
  to nobody, on a port of its own) are replayed with lcm-logplayer onto the running bridge: no
  command acts (the mission keeps leading: MOCA_STATUS phase stays LOCOMOTION, the target is
  the mission's), MOCA_STATUS commands_gated counts them;
- bounds: a MOCA_TARGET_CMD 2 m away, one below the floor, one with a NaN: refused with their
  reasons in the log, the phase stays the mission's;
- forged status: one PANDA_STATUS stamped 10 s ahead: refused (status_refused counts it), the
  driver's stream keeps the loop running (no status-timeout fault, torque commands go on);
- resume: MOCA_STOP, then MOCA_RESUME acknowledging nothing: refused with the reason; then one
  acknowledging MOCA_STATUS' fault_flags: resumed.
"""
import math
import os
import re
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "lib"))
import hil  # noqa: E402

URL = hil.lcm_url(7755)
REC_URL = hil.lcm_url(7756)  # where the "recorded session" happens: nobody listens there
moca, sim = hil.need_bins(("moca", "MOCA_BIN"), ("moca-sim", "MOCA_SIM"))
tmp = tempfile.mkdtemp(prefix="hil-lcm-surface-")
hil.lcm_types(tmp)
from drake import lcmt_panda_command, lcmt_panda_status  # noqa: E402
from moca import ee_target_command, mode_command, resume_command, stop_command, wholebody_status  # noqa: E402

chk = hil.Checker("checks/55-lcm-surface.py")
check = chk.check


def now_us():
    return int(time.time() * 1e6)


def statuses(rec, after=0.0):
    out = []
    for t, d in rec["MOCA_STATUS"]:
        if t >= after:
            try:
                out.append((t, wholebody_status.decode(d)))
            except ValueError:
                pass
    return out


def target_msg(p, q=(0.0, 1.0, 0.0, 0.0)):
    m = ee_target_command()
    m.utime, m.position, m.quaternion, m.duration_s = now_us(), list(p), list(q), 1.0
    return m.encode()


# 1. The "recorded session": an operator's commands, logged by lcm-logger on REC_URL.
log = os.path.join(tmp, "operator.lcmlog")
logger = subprocess.Popen(["lcm-logger", f"--lcm-url={REC_URL}", "--channel=MOCA_.*", log],
                          stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
time.sleep(1.0)
rec0 = hil.LcmRecorder(REC_URL, [])
N_REPLAY = 20
for k in range(N_REPLAY):
    if k % 2 == 0:
        m = mode_command()
        m.utime, m.mode, m.transition_s = now_us(), wholebody_status.MODE_CLM, 1.0
        rec0.publish("MOCA_MODE_CMD", m.encode())
    else:
        rec0.publish("MOCA_TARGET_CMD", target_msg((1.0, 0.0, 0.9)))
    time.sleep(0.05)
time.sleep(1.0)
logger.terminate()
logger.wait(10)
rec0.close()
check(os.path.exists(log) and os.path.getsize(log) > 0, f"replay: recorded {N_REPLAY} operator commands with lcm-logger")

cfg = hil.moca_sim_config(tmp, URL, hb_consumer_ms=2000 if hil.IN_UML else None)
rec = hil.LcmRecorder(URL, ["MOCA_STATUS", "PANDA_COMMAND", "PANDA_STATUS"])
s = hil.RunSession("surface", tmp, cfg, URL, moca, sim, status_timeout_ms=1000 if hil.IN_UML else 10)
ok = s.moca.wait_for(r"phase 0 started", 120)
check(ok, "running, phase 0 started")
time.sleep(2.0)

# 2. Replay the log onto the live bridge.
t_replay = time.time()
g0 = max((m.commands_gated for _, m in statuses(rec)), default=0)
subprocess.run(["lcm-logplayer", f"--lcm-url={URL}", log], timeout=60, check=False,
               stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
time.sleep(2.0)
after = statuses(rec, t_replay)
g1 = max((m.commands_gated for _, m in after), default=0)
phases = {m.phase for _, m in after}
print(f"replay: commands_gated {g0} -> {g1}; phases during and after the replay {sorted(phases)}")
check(g1 - g0 >= N_REPLAY, f"replay: every replayed command refused by the gate ({g1 - g0} of {N_REPLAY})")
check(phases == {wholebody_status.PHASE_LOCOMOTION},
      f"replay: the mission keeps leading (phases {sorted(phases)}, want only LOCOMOTION)")
check(re.search(r"replayed or delayed", s.moca.text()), "replay: the refusal's reason logged")

# 3. Bounds: 2 m away, below the floor, NaN.
st = statuses(rec)
here = st[-1][1].ee_position if st else [0.7, 0.0, 0.9]
t_b = time.time()
n_from = len(s.moca.text())
for p in [(here[0] + 2.0, here[1], here[2]), (here[0], here[1], -0.2)]:
    rec.publish("MOCA_TARGET_CMD", target_msg(p))
    time.sleep(0.1)
rec.publish("MOCA_TARGET_CMD", target_msg((math.nan, here[1], here[2])))
time.sleep(1.5)
txt = s.moca.text()[n_from:]
n_bounds = len(re.findall(r"live command refused: target", txt))
check(n_bounds >= 2, f"bounds: the far and the low target refused with their reasons ({n_bounds}): "
      + "; ".join(re.findall(r"live command refused: [^\n]{0,100}", txt)[:2]))
# The NaN one is refused by the link (not decodable); its log line is throttled to one a
# second, so count it in MOCA_STATUS: refusals other than the gate's rose by all three.
sb = [m for _, m in statuses(rec)]
before = [m for _, m in statuses(rec) if _ < t_b]
nb = (before[-1].commands_refused - before[-1].commands_gated) if before else 0
na = (sb[-1].commands_refused - sb[-1].commands_gated) if sb else 0
check(na - nb >= 3, f"bounds: the far, the low and the NaN target counted as refused in MOCA_STATUS ({nb} -> {na})")
phases = {m.phase for _, m in statuses(rec, t_b)}
check(phases == {wholebody_status.PHASE_LOCOMOTION}, f"bounds: the target did not change hands (phases {sorted(phases)})")

# 4. A forged PANDA_STATUS 10 s ahead.
t_f = time.time()
r0 = max((m.status_refused for _, m in statuses(rec)), default=0)
forged = lcmt_panda_status()
forged.utime = now_us() + 10_000_000
forged.num_joints = 7
for f in ("joint_position", "joint_position_desired", "joint_velocity", "joint_velocity_desired",
          "joint_acceleration_desired", "joint_torque", "joint_torque_desired", "joint_torque_external"):
    setattr(forged, f, [0.0] * 7)
forged.robot_mode = lcmt_panda_status.kMove
forged.control_mode = lcmt_panda_status.CONTROL_MODE_TORQUE
rec.publish("PANDA_STATUS", forged.encode())
time.sleep(3.0)
later = statuses(rec, t_f + 1.5)
r1 = max((m.status_refused for _, m in later), default=0)
n_cmd = sum(1 for _, d in rec["PANDA_COMMAND"] if lcmt_panda_command.decode(d).utime * 1e-6 > t_f + 1.5)
check(r1 > r0, f"forged status: refused (status_refused {r0} -> {r1})")
check("no arm status for" not in s.moca.text(), "forged status: no status-timeout fault")
check(n_cmd > 100, f"forged status: the driver's stream keeps the loop running ({n_cmd} commands from 1.5 s after)")
check(all(m.run_state == wholebody_status.RUN_RUNNING for _, m in later), "forged status: still RUNNING")

# 5. Resume must acknowledge the latched fault.
m = stop_command()
m.utime, m.reason = now_us(), "hil 55"
rec.publish("MOCA_STOP", m.encode())
time.sleep(1.0)
n_from = len(s.moca.text())
r = resume_command()
r.utime, r.acknowledge_faults = now_us(), 0
rec.publish("MOCA_RESUME", r.encode())
refused = s.moca.wait_for(r"resume refused: MOCA_RESUME acknowledges faults 0x0", 10)
check(refused and not re.search(r"\bresumed\b", s.moca.text()[n_from:]),
      "resume: MOCA_RESUME acknowledging nothing refused with the reason")
st = statuses(rec)
flags = st[-1][1].fault_flags if st else 0
check(flags & wholebody_status.FAULT_ESTOP, f"resume: MOCA_STATUS shows the stop latched (fault_flags 0x{flags:x})")
time.sleep(0.2)
r = resume_command()
r.utime, r.acknowledge_faults = now_us(), flags
rec.publish("MOCA_RESUME", r.encode())
ok = False
end = time.time() + 30
while time.time() < end and not ok:
    ok = re.search(r"\bresumed\b", s.moca.text()[n_from:]) is not None
    time.sleep(0.1)
check(ok, f"resume: MOCA_RESUME acknowledging 0x{flags:x} resumed")

rc = s.end()
rec.close()
out = s.moca.text()
m = re.search(r"status_jump=(\d+).*commands_refused=(\d+) commands_rate_limited=(\d+) commands_stale=(\d+) commands_out_of_bounds=(\d+)", out)
print("summary:", m.group(0) if m else "(no summary line)")
check(m and int(m.group(1)) >= 1, "the summary counts the forged status as a jump")
chk.finish("the LCM control surface: replay, bounds, forged status, resume acknowledgement")
