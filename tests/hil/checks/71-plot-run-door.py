#!/bin/sh
''''exec "${HIL_PYTHON:-python3}" "$0" "$@" # '''
# hil-timeout: 600
"""Record a real run and plot it: the door mission with moca-sim (--clock lockstep, drives on
vcan0, the fake Panda on LCM) and `moca run --exit-after-mission` (config/moca-sim.toml on a
port of its own), while `lcm-logger -c 'MOCA_.*'` records; then `moca plot LOG --out DIR`.
Passes when moca run exits 0 and the plot finds one run whose phases include locomotion,
reach_grasp and door_opening, the MOCA_STATUS sample count equals what liblcm's own log
reader (lcm.EventLog) finds in the log, and every PNG's series drew all of its samples. If moca
run fails (50-run-door reports that), the partial recording must still plot consistently and
the check exits 77 (skip), not 0.

Binaries: $MOCA_BIN / $MOCA_SIM, else $CARGO_TARGET_DIR/{release,debug}, else
target/{release,debug}. Exit 77 if one is missing or lcm-logger is not installed.
HIL_KEEP=1 keeps the files (the path is printed).
"""
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time

import lcm

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "lib"))
import hil  # noqa: E402

IFACE = hil.IFACE
PORT = 7771  # a port of its own
URL = hil.lcm_url(PORT)
TIMEOUT_S = float(os.environ.get("HIL_DOOR_TIMEOUT", "420"))
# user-mode-linux stalls for tens of ms, and the lockstep sim's drives beat by its clock: the
# watchdogs widened as in 50-run-door / 51-run-faults (a 50 ms consumer time ended runs at start-up
# with "heartbeat lost" there)
STATUS_TIMEOUT_MS = 1000
HB_CONSUMER_MS = 2000

moca, sim = hil.need_bins(("moca", "MOCA_BIN"), ("moca-sim", "MOCA_SIM"))
if shutil.which("lcm-logger") is None:
    print("SKIP: lcm-logger is missing (apt-get install liblcm-bin)")
    sys.exit(77)

tmp = tempfile.mkdtemp(prefix="hil-plot-run-")
cfg_path = hil.moca_sim_config(tmp, URL, IFACE, hb_consumer_ms=HB_CONSUMER_MS)

log = os.path.join(tmp, "run.lcmlog")
logger = hil.start_lcm_logger(URL, log)
simp = hil.Proc([sim, "--can", IFACE, "--lcm", URL, "--clock", "lockstep", "--lockstep-timeout-ms", "20",
                 "--truth-hz", "20"], os.path.join(tmp, "sim.log"))
time.sleep(0.5)
env = dict(os.environ, RUST_LOG="info", NO_COLOR="1")
run = subprocess.Popen([moca, "run", "--config", cfg_path, "--exit-after-mission",
                        "--status-timeout-ms", str(STATUS_TIMEOUT_MS)],
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True)
try:
    out, _ = run.communicate(timeout=TIMEOUT_S)
except subprocess.TimeoutExpired:
    run.send_signal(signal.SIGTERM)
    out, _ = run.communicate(timeout=20)
finally:
    time.sleep(0.3)
    simp.end()
    time.sleep(0.3)
    logger.send_signal(signal.SIGINT)
    logger.wait(timeout=10)
print(out[-3000:])
# A failed run is 50-run-door's to report; here the partial recording must still
# plot consistently, and the check is skipped (77) rather than passed.
run_failed = run.returncode != 0

# Independently of moca's reader: liblcm's reader counts the status events.
status_events = sum(1 for ev in lcm.EventLog(log, "r") if ev.channel == "MOCA_STATUS")
print(f"log: {os.path.getsize(log)} bytes, {status_events} MOCA_STATUS events (liblcm reader)")

plots = os.path.join(tmp, "plots")
p = subprocess.run([moca, "plot", log, "--out", plots], capture_output=True, text=True, timeout=280)
print(p.stdout, end="")
print(p.stderr, end="", file=sys.stderr)
assert p.returncode == 0, f"moca plot exited {p.returncode}"
stats = json.load(open(os.path.join(plots, "plot_stats.json")))
fails = []
if stats["samples"] + stats["malformed"] != status_events:
    fails.append(f"moca plot saw {stats['samples']} + {stats['malformed']} malformed, liblcm {status_events}")
if stats["malformed"] != 0:
    fails.append(f"malformed status messages from moca run: {stats['malformed_reasons']}")
runs = stats["runs"]
# A run of the bridge is one clock; a restart inside the log would split it.
main = max(runs, key=lambda r: r["samples"])
names = [ph["name"] for ph in main["phases"]]
if not run_failed:
    if len(runs) != 1:
        fails.append(f"{len(runs)} runs found in the recording of one run")
    for need in ["locomotion", "reach_grasp", "door_opening"]:
        if need not in names:
            fails.append(f"phase {need} not in the recorded run: {names}")
    if main["samples"] < 1000:
        fails.append(f"only {main['samples']} samples in the run")
for pl in stats["plots"]:
    assert open(pl["file"], "rb").read(8) == b"\x89PNG\r\n\x1a\n", pl["file"]
    for s in pl["series"]:
        if s["drawn"] != s["given"] or s["drawn"] == 0:
            fails.append(f"{pl['file']}: {s}")
for pl in stats["plots"]:
    print(f"{os.path.getsize(pl['file']):>8} {os.path.relpath(pl['file'], plots)}")
if os.environ.get("HIL_KEEP"):
    print("kept:", tmp)
if fails:
    for f in fails:
        print("FAIL:", f)
    sys.exit(1)
if run_failed:
    print(f"SKIP: moca run exited {run.returncode} before completing the mission (50-run-door reports it);"
          f" its partial recording ({stats['samples']} samples) plotted consistently")
    sys.exit(77)
print(f"PASS: door run recorded ({main['samples']} status samples, phases {names}) and plotted")
if not os.environ.get("HIL_KEEP"):
    shutil.rmtree(tmp, ignore_errors=True)
