//! The `moca-sim` executable as a process: clear errors (missing CAN interface, bad scenario,
//! bad arguments), `--duration`, and a clean stop on SIGTERM / SIGINT with the run report.
//! Uses LCM on this host (udpm, ttl=0, own ports).

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn sim() -> Command {
    Command::new(env!("CARGO_BIN_EXE_moca-sim"))
}

fn url(port: u16) -> String {
    format!("udpm://239.255.76.67:{port}?ttl=0")
}

#[test]
fn a_missing_can_interface_is_named_with_how_to_create_it() {
    let out = sim()
        .args([
            "--can",
            "mocasimnope0",
            "--lcm",
            &url(7731),
            "--duration",
            "0.1",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("'mocasimnope0' does not exist"), "{err}");
    assert!(
        err.contains("ip link add dev mocasimnope0 type vcan; ip link set up mocasimnope0"),
        "{err}"
    );
    assert!(err.contains("tests/hil/hil-run"), "{err}");
}

#[test]
fn an_invalid_scenario_names_file_field_and_reason() {
    let dir = std::env::temp_dir().join(format!("moca-sim-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("bad.toml");
    std::fs::write(
        &f,
        "[arm]\nq = [0.0, -0.3, 0.0, -2.0, 0.0, 1.9, 0.785]\n[door]\nwidth = -1.0\n",
    )
    .unwrap();
    let out = sim()
        .args(["--no-base", "--lcm", &url(7732), "--scenario"])
        .arg(&f)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains(&*f.to_string_lossy()), "{err}");
    assert!(err.contains("door.width"), "{err}");
    std::fs::write(&f, "[arm]\nq = [0.0, -0.3]\n").unwrap();
    let out = sim()
        .args(["--no-base", "--lcm", &url(7732), "--scenario"])
        .arg(&f)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("arm.q"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_arguments_are_refused() {
    for args in [
        vec!["--no-base", "--inject", "fault:1@1"],
        vec!["--no-base", "--clock", "sometimes"],
        vec!["--no-base", "--expire-sec", "-1"],
        vec!["--no-base", "--nodes", "1,2,3,200"],
        vec!["--no-base", "--wheel-direction", "1,-1,2,-1"],
        vec!["--no-base", "--torque-kd-scale", "-1"],
        vec!["--no-base", "--torque-kd-scale", "nan"],
        vec!["--no-base", "--joint-torque-limit", "0"],
        vec!["--no-base", "--cartesian-force-limit", "-5"],
        vec!["--no-base", "--restart-after-s", "-1"],
        vec!["--no-base", "--clock-offset-ms", "1.5"],
    ] {
        let out = sim().args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
    }
    // a fault injection needs the base
    let out = sim()
        .args(["--no-base", "--lcm", &url(7733), "--inject", "fault:1@1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("need the base"), "{err}");
}

#[test]
fn duration_ends_the_run_with_a_report() {
    let out = sim()
        .args(["--no-base", "--lcm", &url(7734), "--duration", "0.2"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("moca-sim: 200 ticks, sim time 0.200 s"),
        "{err}"
    );
    assert!(err.contains("ground truth 21"), "{err}");
}

#[test]
fn the_driver_flags_are_taken_and_reported() {
    let out = sim()
        .args([
            "--no-base",
            "--lcm",
            &url(7874),
            "--duration",
            "0.05",
            "--expire-sec",
            "0.05",
            "--torque-kd-scale",
            "0.5",
            "--latch",
            "--joint-torque-limit",
            "80",
            "--cartesian-force-limit",
            "60",
            "--clock-offset-ms",
            "-250",
            "--restart-after-s",
            "2",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains(
            "panda driver (drake-franka-driver, torque mode): expire_sec 0.05, torque_kd_scale 0.5, latch true, joint_torque_limit 80 Nm, cartesian_force_limit 60; clock offset -250 ms; restarted 2 s after an exit"
        ),
        "{err}"
    );
    // nobody commands: the driver damps every tick
    assert!(err.contains("damping ticks 50"), "{err}");
}

fn stops_cleanly_on(sig: i32, port: u16) {
    let mut child = sim()
        .args([
            "--no-base",
            "--lcm",
            &url(port),
            "--clock",
            "lockstep",
            "--lockstep-timeout-ms",
            "5",
        ])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(500));
    assert!(child.try_wait().unwrap().is_none(), "exited early");
    // SAFETY: signalling our own child.
    unsafe { libc::kill(child.id() as i32, sig) };
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(10), "did not stop");
        std::thread::sleep(Duration::from_millis(10));
    };
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert!(status.success(), "{status:?} {err}");
    assert!(err.contains("ticks, sim time"), "{err}");
    // without a bridge, lockstep times out and says so
    assert!(err.contains("lockstep: no command"), "{err}");
}

#[test]
fn sigterm_ends_it_cleanly() {
    stops_cleanly_on(libc::SIGTERM, 7735);
}

#[test]
fn sigint_ends_it_cleanly() {
    stops_cleanly_on(libc::SIGINT, 7736);
}
