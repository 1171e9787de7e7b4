#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
# hil-timeout: 2100
# (eight missions, six of them whole: 330-380 s of runs in UML here for the first six; CI's
# machine timed out at the default 300 s with four; this leaves room for a machine half as fast)
"""The paper's comparisons (claims 2-5, ../shared/reference/paper-notes.md) measured over the
wires: moca-sim (--clock lockstep, drives on vcan0, the fake Panda on LCM, the door scenario
with its base noise on: wheel ripple and slip, seeded) and `moca run --exit-after-mission`,
as separate processes, once per mission variant, recorded into one LCM log by lcm-logger;
then `moca plot LOG` computes the figures from the recorded MOCA_STATUS (the bridge's own
estimates, as on the robot), the same way `moca demo door` does in-process.

Variants of config/missions/door.toml (phases locomotion, reach, grasp, open), same seed;
each compared phase starts as it does in the paper variant wherever the claim allows it (as
`moca demo door` builds its variants in-process):
  paper        locomotion, manipulation, manipulation, mlm   (the shipped mission)
  reach-clm    locomotion, clm                               (claim 3: the reach in CLM)
  reach-mlm    locomotion, mlm                               (claim 3: the reach in MLM)
  clm          clm, clm, clm, clm                            (claims 2 and 5)
  mlm-loco     mlm                                           (claim 2: locomotion in MLM)
  open-manip   locomotion, manipulation, manipulation, manipulation   (claim 4)
moca plot takes, per phase and mode, the first run that ran that phase in that mode (hence
the order). A reach in CLM after a whole mission in CLM starts from another state: there the
true hand's noise is 0.09 mm here (0.10 mm in-process), against 1.2 mm in-process after the
paper's locomotion, so claim 3 compares reaches that all follow the paper's locomotion.

Asserted:
  claim 2 (Fig. 4): in the locomotion phase, the summed range of the arm joints and the
          ranges of joints 2 and 4 are smaller in Locomotion mode than in CLM and in MLM;
  claim 3 (Fig. 5): the high-passed tracking noise of the true hand (the sim's ground
          truth, recorded at 100 Hz, against the target on the arm's clock) in the reach
          phase, from its start + transition_s to the grasp, is smaller in Manipulation mode
          than in CLM and in MLM (the bridge's own estimate is printed too);
  claim 4 (Fig. 6): during door opening, the means of sigma_min/sigma_max and of omega are
          larger in MLM than in Manipulation mode.
  claim 5 (Fig. 7), its manipulability half: two more missions in the paper's configuration
          for Fig. 7, as `moca demo door` runs it in-process (moca_tools::demo::fig7_experiment):
          the door sticks (the scenario's catch x2, its hinge damping and closing spring x10)
          and the hand's wrench is not fed to the base (base_admittance.external_wrench_gain =
          0), the opening in MLM (fig7-mlm: the paper's modes) and in CLM (fig7-clm), recorded
          into a log of their own and put through `moca plot`: sigma_min/sigma_max drops after
          the transition into the opening by more than 0.01 and at least twice as much in CLM
          as in MLM (moca_tools::demo::fig7_drop_holds).
  the paper's 1.312 m: the true base (MOCA_SIM_TRUTH) travels 1.312 +- 0.01 m in the paper
          run's locomotion phase (path length sampled every 100 ms, as `moca demo door`).
Printed: Fig. 7's handle force (max |F| at the grasp during the opening, ground truth).
Printed, not asserted: claim 5's omega half (it does not hold in-process either: README,
`moca demo door`, bridge/tests/demo_door.rs), and the normal door's Fig. 7 figures.
The paper variant must open the door (moca run exit 0); the others may end with the mission
failed or the arm in a reflex (Manipulation mode cannot follow the door's whole arc with a
fixed base): their recorded phases still count.

HIL_COMPARE_RUNS=paper,clm,... picks variants; HIL_KEEP=1 keeps the files (path printed).
"""
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "lib"))
import hil  # noqa: E402

PORT = 7753  # a port of its own
URL = hil.lcm_url(PORT)
RUN_TIMEOUT_S = float(os.environ.get("HIL_DOOR_TIMEOUT", "420"))
TRUTH_HZ = 100  # the sim's ground truth, recorded with the run (claim 3 is measured on it)
FIG5_WINDOW_S = 0.5  # as moca demo / moca plot
VARIANTS = {
    "paper": ["locomotion", "manipulation", "manipulation", "mlm"],
    "reach-clm": ["locomotion", "clm"],
    "reach-mlm": ["locomotion", "mlm"],
    "clm": ["clm", "clm", "clm", "clm"],
    "mlm-loco": ["mlm"],
    "open-manip": ["locomotion", "manipulation", "manipulation", "manipulation"],
    # Fig. 7's experiment (FIG7 below), logged apart.
    "fig7-mlm": ["locomotion", "manipulation", "manipulation", "mlm"],
    "fig7-clm": ["locomotion", "manipulation", "manipulation", "clm"],
}
FIG7 = ("fig7-mlm", "fig7-clm")
# moca_tools::demo's FIG7_CATCH, FIG7_DOOR_LOAD, FIG7_EXTERNAL_WRENCH_GAIN (bridge/tools/src/demo/metrics.rs)
FIG7_CATCH, FIG7_DOOR_LOAD, FIG7_EXTERNAL_WRENCH_GAIN = 2.0, 10.0, 0.0
wanted = os.environ.get("HIL_COMPARE_RUNS", ",".join(VARIANTS)).split(",")

moca, sim = hil.need_bins(("moca", "MOCA_BIN"), ("moca-sim", "MOCA_SIM"))
if shutil.which("lcm-logger") is None:
    print("SKIP: lcm-logger is missing (apt-get install liblcm-bin)")
    sys.exit(77)
tmp = tempfile.mkdtemp(prefix="hil-compare-")

mission_src = open(os.path.join(hil.REPO, "config", "missions", "door.toml")).read()
mode_lines = list(re.finditer(r'^mode = "(\w+)"$', mission_src, re.M))
if [m.group(1) for m in mode_lines] != VARIANTS["paper"]:
    print(f"FAIL: config/missions/door.toml's phase modes are {[m.group(1) for m in mode_lines]}, "
          f"this check expects {VARIANTS['paper']}: update it")
    sys.exit(1)
# Claim 3's window starts this long after the reach phase (the second [[phase]]) starts, as
# `moca demo door` starts it (the mode transition blends over it).
_tr = re.findall(r"^transition_s = ([0-9.]+)$", mission_src, re.M)
REACH_TRANSITION_S = float(_tr[1]) if len(_tr) > 1 else 0.0


def variant_mission(name):
    modes = VARIANTS[name]
    # Fewer modes than phases: the mission ends after them (the later [[phase]] blocks go).
    phase_starts = [m.start() for m in re.finditer(r"^\[\[phase\]\]$", mission_src, re.M)]
    end = phase_starts[len(modes)] if len(modes) < len(phase_starts) else len(mission_src)
    text, shift = mission_src[:end], 0
    for m, mode in zip(mode_lines, modes):
        new = f'mode = "{mode}"'
        a, b = m.start() + shift, m.end() + shift
        text = text[:a] + new + text[b:]
        shift += len(new) - (m.end() - m.start())
    path = os.path.join(tmp, f"door-{name}.toml")
    open(path, "w").write(text)
    return path


def heavy_scenario():
    """sim/scenarios/door.toml with Fig. 7's door: its catch x FIG7_CATCH, its hinge damping
    and closing spring x FIG7_DOOR_LOAD (moca_tools::demo::fig7_experiment)."""
    sc = open(os.path.join(hil.REPO, "sim", "scenarios", "door.toml")).read()
    door = re.search(r"^\[door\]$(.*?)(?=^\[)", sc, re.M | re.S)
    if door is None:
        raise RuntimeError("sim/scenarios/door.toml has no [door] section followed by another: update this check")
    body = door.group(1)
    for key, k in (("catch_torque", FIG7_CATCH), ("damping", FIG7_DOOR_LOAD), ("spring", FIG7_DOOR_LOAD)):
        m = re.search(rf"^{key} = ([0-9.eE+-]+)", body, re.M)
        if m is None:
            raise RuntimeError(f"sim/scenarios/door.toml's [door] has no '{key} = ': update this check")
        body = body[:m.start(1)] + repr(float(m.group(1)) * k) + body[m.end(1):]
    path = os.path.join(tmp, "door-fig7.toml")
    open(path, "w").write(sc[:door.start(1)] + body + sc[door.end(1):])
    return path


def run_variants(names, log_path, sim_args=(), extra=""):
    """Each variant once, one after the other, all recorded by one lcm-logger into log_path."""
    logger = hil.start_lcm_logger(URL, log_path)
    for name in names:
        mission = variant_mission(name)
        cfg = hil.moca_sim_config(tmp, URL, hb_consumer_ms=2000, name=f"moca-{name}.toml", extra=extra)
        text = open(cfg).read()
        text = text.replace(os.path.join(hil.REPO, "config", "missions", "door.toml"), mission)
        open(cfg, "w").write(text)
        t0 = time.time()
        s = hil.RunSession(name, tmp, cfg, URL, moca, sim, sim_args=list(sim_args),
                           moca_args=["--exit-after-mission"], truth_hz=TRUTH_HZ)
        rc = s.moca.wait(RUN_TIMEOUT_S)
        rc_end = s.end()
        rc = rc if rc is not None else rc_end
        out = s.moca.text()
        phases = [int(m.group(1)) for m in re.finditer(r"phase (\d+) started", out)]
        done = "mission complete" in out
        results[name] = (rc, phases, done, time.time() - t0)
        print(f"run {name}: modes {VARIANTS[name]}: moca exit {rc}, phases {phases}, "
              f"{'mission complete' if done else 'mission not complete'}, {time.time() - t0:.0f} s")
        if rc != 0:
            print("\n".join(out.splitlines()[-8:]))
        time.sleep(2.0)  # > RUN_GAP_US: moca plot starts a new run after a 1 s gap
    logger.send_signal(signal.SIGINT)
    logger.wait(timeout=10)


results = {}
log_path = os.path.join(tmp, "compare.lcmlog")
run_variants([n for n in wanted if n not in FIG7], log_path)
fig7_runs = [n for n in wanted if n in FIG7]
if fig7_runs:
    run_variants(fig7_runs, os.path.join(tmp, "fig7.lcmlog"), sim_args=["--scenario", heavy_scenario()],
                 extra=f"[base_admittance]\nexternal_wrench_gain = {FIG7_EXTERNAL_WRENCH_GAIN}\n")
wanted = [n for n in wanted if n not in FIG7]  # the main log's runs, in order (claim 3 pairs them)

plot_dir = os.path.join(tmp, "plot")
p = subprocess.run([moca, "plot", log_path, "--out", plot_dir], capture_output=True, text=True)
print(p.stdout[-3000:], p.stderr[-2000:])
fails = []
if p.returncode != 0:
    fails.append(f"moca plot exited {p.returncode}")
if results.get("paper", (1,))[0] != 0:
    fails.append(f"the paper variant did not complete: {results.get('paper')}")
cpath = os.path.join(plot_dir, "comparisons.json")
if not os.path.exists(cpath):
    fails.append("moca plot wrote no comparisons.json")
    for f in fails:
        print("FAIL:", f)
    sys.exit(1)
c = json.load(open(cpath))


def get(key, mode):
    v = c.get(key, {}).get(mode)
    if v is None:
        fails.append(f"comparisons.json has no {key}.{mode}")
    return v


r = {m: get("fig4_joint_range_rad", m) for m in ("locomotion", "clm", "mlm")}
n = {m: get("fig5_tracking_noise_m", m) for m in ("manipulation", "clm", "mlm")}
m6 = {m: get("fig6_mean_manipulability", m) for m in ("mlm", "manipulation")}
o6 = {m: get("fig6_mean_joint_limit_index", m) for m in ("mlm", "manipulation")}
c7 = None
if fig7_runs:
    plot7 = os.path.join(tmp, "plot-fig7")
    p7 = subprocess.run([moca, "plot", os.path.join(tmp, "fig7.lcmlog"), "--out", plot7], capture_output=True, text=True)
    print(p7.stdout[-1500:], p7.stderr[-1000:])
    if p7.returncode != 0 or not os.path.exists(os.path.join(plot7, "comparisons.json")):
        fails.append(f"moca plot of Fig. 7's log exited {p7.returncode} without comparisons.json")
    else:
        c7 = json.load(open(os.path.join(plot7, "comparisons.json")))
m7 = {m: c.get("fig7_min_manipulability", {}).get(m) for m in ("mlm", "clm")}
o7 = {m: c.get("fig7_min_joint_limit_index", {}).get(m) for m in ("mlm", "clm")}
dm7 = {m: c.get("fig7_drop_manipulability", {}).get(m) for m in ("mlm", "clm")}
do7 = {m: c.get("fig7_drop_joint_limit_index", {}).get(m) for m in ("mlm", "clm")}
if fails:
    for f in fails:
        print("FAIL:", f)
    sys.exit(1)


def log_runs(log_path):
    """The recorded runs of an LCM log (a run = the sim's clock restarting, MOCA_SIM_TRUTH's
    utime going back): per run the ground truth samples ("truth"), the MOCA_STATUS messages
    with an arm time ("status", decoded), the grasp commands' utimes ("grasp_utime")."""
    import lcm
    hil.lcm_types(tmp)
    from moca import wholebody_status
    from moca import gripper_command
    runs, last_ut = [], None
    for ev in lcm.EventLog(log_path, "r"):
        if ev.channel == "MOCA_GRIPPER_CMD" and runs:
            try:
                g = gripper_command.decode(ev.data)
            except Exception:  # noqa: BLE001
                continue
            if g.action == gripper_command.ACTION_GRASP:
                runs[-1]["grasp_utime"].append(g.utime)
        elif ev.channel == "MOCA_STATUS":
            try:
                st = wholebody_status.decode(ev.data)
            except Exception:  # noqa: BLE001 - another type on the channel: not ours
                continue
            if runs and st.robot_utime > 0:
                runs[-1]["status"].append(st)
        elif ev.channel == "MOCA_SIM_TRUTH":
            tr = hil.truth_decode(ev.data)
            if last_ut is None or tr["utime"] < last_ut:
                runs.append({"truth": [], "status": [], "grasp_utime": []})
            last_ut = tr["utime"]
            runs[-1]["truth"].append(tr)
    return runs


def truth_fig5(log_path):
    """Claim 3 on the sim's ground truth: per run (a run = the sim's clock restarting), the
    reach phase: MOCA_STATUS phase REACH_GRASP from REACH_TRANSITION_S after its first sample
    (and mode_from = mode_to) until the grasp command (MOCA_GRIPPER_CMD; the grasp phase that
    follows holds still) or the stage's end, on the arm's clock; error = true end-effector position (MOCA_SIM_TRUTH, at sim time T) - the bridge's
    target on the same clock: MOCA_STATUS robot_utime is the arm's (here the sim's) time of the
    status a sample answered, and the target computed for the status at T - 1 ms (whose command
    moved the arm to T) is interpolated linearly between the two samples around it, as `moca
    demo door` pairs them in-process. High-passed per axis by subtracting a centred 0.5 s moving
    average in sim time, RMS of the residual's length. Pairing by arrival order instead (the
    last MOCA_STATUS logged before the truth) adds the receive jitter x the target's speed:
    0.1-0.2 mm in user-mode-linux, the size of what is measured. The base's wheel slip moves
    the hand without the encoders seeing it: the bridge's own estimate (moca plot's figure)
    misses that part."""
    import bisect
    runs = log_runs(log_path)  # makes the lcm-gen types importable
    from moca import wholebody_status
    out = []
    for r in runs:
        # One sample per arm time (the ticks without a fresh status repeat the last one).
        by_t = {}
        for st in r["status"]:
            by_t.setdefault(st.robot_utime, st)
        ts = sorted(by_t)
        sts = [by_t[t] for t in ts]
        reach = [x for x in ts if by_t[x].phase == wholebody_status.PHASE_REACH_GRASP]
        if not reach:
            out.append(None)
            continue
        win_lo = reach[0] + REACH_TRANSITION_S * 1e6
        win_hi = reach[-1]
        # The grasp command, sent on the bridge's wall clock (MOCA_STATUS utime is the same
        # clock): the arm time of the first status published at or after it.
        for gu in r["grasp_utime"][:1]:
            after = [x for x in ts if by_t[x].utime >= gu]
            if after:
                win_hi = min(win_hi, after[0])
        t, e, mode = [], [], None
        for tr in r["truth"]:
            want = tr["utime"] - 1000
            if not win_lo <= want <= win_hi:
                continue
            k = bisect.bisect_right(ts, want)
            if k == 0 or k >= len(ts):
                continue
            a, b = sts[k - 1], sts[k]
            if any(x.phase != wholebody_status.PHASE_REACH_GRASP or x.mode_from != x.mode_to for x in (a, b)):
                continue
            if ts[k] - ts[k - 1] > 50_000:  # a gap in the log: do not interpolate across it
                continue
            f = (want - ts[k - 1]) / (ts[k] - ts[k - 1])
            t.append(tr["utime"] * 1e-6)
            e.append([tr["ee_position"][x] - ((1 - f) * a.ee_target_position[x] + f * b.ee_target_position[x])
                      for x in range(3)])
            mode = b.mode_to
        if len(t) < 50:
            out.append(None)
            continue
        res = []
        lo = hi = 0
        n = len(t)
        for i in range(n):
            while t[lo] < t[i] - FIG5_WINDOW_S / 2:
                lo += 1
            while hi < n and t[hi] <= t[i] + FIG5_WINDOW_S / 2:
                hi += 1
            k = hi - lo
            mean = [sum(e[j][a] for j in range(lo, hi)) / k for a in range(3)]
            res.append(sum((e[i][a] - mean[a]) ** 2 for a in range(3)))
        out.append((mode, (sum(res) / n) ** 0.5))
    return out


def truth_by_phase(log_path):
    """Per run of the log ([`log_runs`]), the sim's ground truth samples by the mission phase
    of the bridge at that arm time (the last MOCA_STATUS whose robot_utime is at or before the
    sample's sim time): [{phase: [truth, ...]}]."""
    import bisect
    out = []
    for r in log_runs(log_path):
        phase = {st.robot_utime: st.phase for st in r["status"]}
        ts = sorted(phase)
        by = {}
        for tr in r["truth"]:
            k = bisect.bisect_right(ts, tr["utime"])
            if k:
                by.setdefault(phase[ts[k - 1]], []).append(tr)
        out.append(by)
    return out


def path_length(samples):
    """The base's (x, y) path over samples (every 10th: 100 ms at TRUTH_HZ = 100, as `moca demo`
    measures base_travel_m: the wheel ripple's random walk is not travel), the last included."""
    pts = [x["base_pose"][:2] for x in samples[::TRUTH_HZ // 10]] + [samples[-1]["base_pose"][:2]]
    return sum(((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2) ** 0.5 for a, b in zip(pts, pts[1:]))


MODE_NAMES = {0: "clm", 1: "locomotion", 2: "manipulation", 3: "mlm"}
f5 = truth_fig5(log_path)
print("claim 3 on the ground truth, per run:", [(w, None if x is None else (MODE_NAMES[x[0]], round(x[1] * 1e3, 4)))
                                               for w, x in zip(wanted, f5)])
nt = {}
for x in f5:
    if x is not None and MODE_NAMES[x[0]] not in nt:
        nt[MODE_NAMES[x[0]]] = x[1]
for m in ("manipulation", "clm", "mlm"):
    if m not in nt:
        fails.append(f"claim 3: no reach phase in {m} mode with the ground truth recorded")
if fails:
    for f in fails:
        print("FAIL:", f)
    sys.exit(1)


def fmt(v, f="{:.4f}"):
    return "-" if v is None else f.format(v)


# The paper's 1.312 m (issue 13): the true base's travel in the paper run's locomotion phase.
travel = None
if "paper" in wanted:
    tp = truth_by_phase(log_path)
    k = wanted.index("paper")
    loco = tp[k].get(1, []) if k < len(tp) else []  # PHASE_LOCOMOTION
    travel = path_length(loco) if len(loco) > 10 else None
    print(f"locomotion (paper run): the true base travelled {fmt(travel, '{:.3f}')} m (the paper: 1.312 m)")
# Fig. 7's handle force: the largest |force| the grasp carried during the opening, by the truth.
f7_force = {}
if fig7_runs:
    for name, by in zip(fig7_runs, truth_by_phase(os.path.join(tmp, "fig7.lcmlog"))):
        fs = [sum(x * x for x in tr["contact_wrench"][:3]) ** 0.5 for tr in by.get(3, [])]  # PHASE_DOOR_OPENING
        f7_force[name] = max(fs) if fs else None

print("\nThe paper's comparisons over the wires (moca plot of the recorded MOCA_STATUS):")
print("| claim | figure | Locomotion / Manipulation | CLM | MLM | holds? |")
print("|---|---|---|---|---|---|")
tot = {m: sum(r[m]) for m in r}
# Joints 2, 4 and 6 are the ones the forward motion bends (asserted, with the sum); joints 1, 3,
# 5 and 7 move a few mrad in every mode, the wheels' ripple, and their order is the noise's draw
# (printed: in-process all seven hold for the shipped seed, bridge/tests/demo_door.rs).
less = [j + 1 for j in range(7) if r["locomotion"][j] < r["clm"][j] and r["locomotion"][j] < r["mlm"][j]]
ok2 = all(j in less for j in (2, 4, 6)) and tot["locomotion"] < tot["clm"] and tot["locomotion"] < tot["mlm"]
print("claim 2: less in Locomotion than in CLM and MLM for joints", less)
print(f"| 2 (Fig. 4) | joint ranges q1..q7 in locomotion (rad); sum | "
      f"{', '.join(f'{x:.3f}' for x in r['locomotion'])}; {tot['locomotion']:.3f} | "
      f"{', '.join(f'{x:.3f}' for x in r['clm'])}; {tot['clm']:.3f} | "
      f"{', '.join(f'{x:.3f}' for x in r['mlm'])}; {tot['mlm']:.3f} | {'yes' if ok2 else 'NO'} |")
ok3 = nt["manipulation"] < nt["clm"] and nt["manipulation"] < nt["mlm"]
print(f"| 3 (Fig. 5) | tracking noise in reach, true hand (mm, high-passed RMS) | {nt['manipulation'] * 1e3:.3f} | "
      f"{nt['clm'] * 1e3:.3f} | {nt['mlm'] * 1e3:.3f} | {'yes' if ok3 else 'NO'} |")
print(f"| 3, bridge's estimate | the same from MOCA_STATUS (moca plot; blind to wheel slip) | "
      f"{n['manipulation'] * 1e3:.3f} | {n['clm'] * 1e3:.3f} | {n['mlm'] * 1e3:.3f} | (not asserted) |")
ok4 = m6["mlm"] > m6["manipulation"] and o6["mlm"] > o6["manipulation"]
print(f"| 4 (Fig. 6) | mean sigma_min/sigma_max, mean omega, door opening | "
      f"{m6['manipulation']:.4f}, {o6['manipulation']:.4f} | - | {m6['mlm']:.4f}, {o6['mlm']:.4f} | "
      f"{'yes' if ok4 else 'NO'} |")
ok5 = None not in (m7["mlm"], m7["clm"], o7["mlm"], o7["clm"]) and m7["mlm"] > m7["clm"] and o7["mlm"] > o7["clm"]
print(f"| 5 (Fig. 7) | min sigma_min/sigma_max, min omega, door opening | - | "
      f"{fmt(m7['clm'])}, {fmt(o7['clm'])} | {fmt(m7['mlm'])}, {fmt(o7['mlm'])} | "
      f"{'yes' if ok5 else 'no'} (not asserted) |")
# Claim 5 as the paper reads it (moca_tools::demo::fig7_drop_holds: CLM's drop > 0.01 and at
# least twice MLM's, for both indices): the drop after the transition into the opening.
ok5d = None not in (dm7["mlm"], dm7["clm"], do7["mlm"], do7["clm"]) and all(
    clm > 0.01 and clm >= 2.0 * max(mlm, 0.0) for clm, mlm in ((dm7["clm"], dm7["mlm"]), (do7["clm"], do7["mlm"])))
print(f"| 5 (Fig. 7) | drop of sigma_min/sigma_max, of omega after the transition | - | "
      f"{fmt(dm7['clm'])}, {fmt(do7['clm'])} | {fmt(dm7['mlm'])}, {fmt(do7['mlm'])} | "
      f"{'yes' if ok5d else 'no'} (not asserted: does not reproduce in the sim) |")
ok7 = None
if c7 is not None:
    hm = {m: c7.get("fig7_drop_manipulability", {}).get(m) for m in ("mlm", "clm")}
    ho = {m: c7.get("fig7_drop_joint_limit_index", {}).get(m) for m in ("mlm", "clm")}
    ok7 = None not in (hm["clm"], hm["mlm"]) and hm["clm"] > 0.01 and hm["clm"] >= 2.0 * max(hm["mlm"], 0.0)
    ok7o = None not in (ho["clm"], ho["mlm"]) and ho["clm"] > 0.01 and ho["clm"] >= 2.0 * max(ho["mlm"], 0.0)
    print(f"| 5 (Fig. 7), the paper's configuration (door stuck, wrench not fed to the base) | drop of "
          f"sigma_min/sigma_max, of omega after the transition | - | {fmt(hm['clm'])}, {fmt(ho['clm'])} | "
          f"{fmt(hm['mlm'])}, {fmt(ho['mlm'])} | manipulability {'yes' if ok7 else 'NO'}; "
          f"omega {'yes' if ok7o else 'no'} (not asserted) |")
    print(f"| 5, the handle force | max |F| at the grasp during the opening (N, ground truth) | - | "
          f"{fmt(f7_force.get('fig7-clm'), '{:.1f}')} | {fmt(f7_force.get('fig7-mlm'), '{:.1f}')} | (printed) |")
print()
chk = hil.Checker("checks/53-comparisons.py")
if fig7_runs:
    chk.check(ok7, "claim 5: in Fig. 7's configuration sigma_min/sigma_max drops markedly in CLM, not in MLM", case="claim5")
if "paper" in wanted:
    chk.check(travel is not None and abs(travel - 1.312) <= 0.01,
              f"locomotion: the true base travelled 1.312 +- 0.01 m ({fmt(travel, '{:.3f}')} m)", case="travel")
chk.check(ok2, "claim 2: the arm joints move least in Locomotion mode (joints 2, 4, 6 and the sum)", case="claim2")
chk.check(ok3, "claim 3: the true hand's tracking noise is least in Manipulation mode", case="claim3")
chk.check(ok4, "claim 4: MLM keeps both indices higher than Manipulation mode", case="claim4")
if os.environ.get("HIL_KEEP"):
    print("files kept in", tmp)
else:
    shutil.rmtree(tmp, ignore_errors=True)
chk.finish(f"the paper's comparisons over {hil.IFACE} + LCM ({', '.join(wanted + fig7_runs)}); claim 5's omega half printed")
