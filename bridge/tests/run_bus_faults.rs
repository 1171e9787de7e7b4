//! Issue 15: the base's bus faults classified, on `moca run`'s loop against the fakes of
//! `run_common` (the sim's virtual drives on an in-memory bus, simulated time). Error frames at
//! warning or error-passive level are counted and reported, never a stop; bus-off is a fault; the
//! interface going down is a fault that names it at once (not the drives' heartbeats lost a
//! consumer time later), a resume is refused while it is down, and once it is up a resume runs
//! the robot again.
//!
//! (vcan cannot make a controller's error frames: HIL 56 sends error-flagged frames with cansend
//! and takes vcan0 down and up; this file checks the same logic without sockets.)

mod run_common;

use moca_core::can_errors::{class, crtl, ErrorFrame};
use moca_core::canopen_master::Request;
use moca_runtime::run::{Clock, RunOptions, Stage};
use protocol::lcm::moca::{Event, WholebodyStatus as W};
use run_common::*;

fn crtl_frame(detail: u8) -> ErrorFrame {
    ErrorFrame {
        class: class::CRTL | class::CNT,
        data: [0, detail, 0, 0, 0, 0, 100, 0],
    }
}

#[test]
fn an_error_frame_burst_at_warning_and_passive_level_is_counted_not_a_stop() {
    let (mut lp, mut ev, mut tel) = make_loop(false, RunOptions::default());
    until_running(&mut lp, &mut tel);
    steps(&mut lp, &mut tel, 50);
    // An EMI burst: the controller passes the warning level, then error passive, with protocol
    // errors in between; then it recovers to error active. One error frame per tick for 60 ms.
    let burst = [
        crtl_frame(crtl::TX_WARNING),
        ErrorFrame {
            class: class::PROT | class::BUSERROR,
            data: [0, 0, 0x08, 0x0A, 0, 0, 0, 0],
        },
        crtl_frame(crtl::TX_PASSIVE),
        ErrorFrame {
            class: class::ACK,
            data: [0; 8],
        },
    ];
    let mut states = Vec::new();
    for k in 0..60 {
        lp.base_mut().unwrap().0.inject_error = Some(burst[k % burst.len()]);
        for s in steps(&mut lp, &mut tel, 1) {
            states.push(s.can_bus_state);
        }
    }
    assert!(states.contains(&W::CAN_STATE_WARNING), "{states:?}");
    assert!(states.contains(&W::CAN_STATE_PASSIVE), "{states:?}");
    lp.base_mut().unwrap().0.inject_error = Some(crtl_frame(crtl::ACTIVE));
    let after = steps(&mut lp, &mut tel, 500);
    let last = after.last().unwrap();
    assert_eq!(last.can_error_frames, 61);
    assert_eq!(last.can_bus_warnings, 61);
    assert_eq!(last.can_bus_state, W::CAN_STATE_ACTIVE);
    // No stop: running, no fault bit, the drives still asked to follow.
    assert_eq!(last.run_state, W::RUN_RUNNING);
    assert_eq!(last.fault_flags, 0);
    assert_eq!(*lp.stage(), Stage::Running);
    assert_eq!(lp.master().unwrap().request(), Request::Enabled);
    assert!(lp.master().unwrap().all_operation_enabled());
    // Reported in the log, as a warning, not a fault.
    let e = events(&mut ev);
    assert!(e.iter().all(|(s, _)| *s != Event::SEVERITY_FAULT), "{e:?}");
    let w = e
        .iter()
        .find(|(_, r)| r.contains("error frames counted"))
        .unwrap_or_else(|| panic!("{e:?}"));
    assert!(w.1.contains("no stop"), "{w:?}");
}

#[test]
fn bus_off_and_an_overflow_are_faults() {
    for (frame, want) in [
        (
            ErrorFrame {
                class: class::BUSOFF,
                data: [0; 8],
            },
            "bus-off",
        ),
        (crtl_frame(crtl::RX_OVERFLOW), "lost frames"),
    ] {
        let (mut lp, mut ev, mut tel) = make_loop(false, RunOptions::default());
        until_running(&mut lp, &mut tel);
        steps(&mut lp, &mut tel, 20);
        lp.base_mut().unwrap().0.inject_error = Some(frame);
        let s = steps(&mut lp, &mut tel, 20);
        let last = s.last().unwrap();
        assert_eq!(
            last.fault_flags & W::FAULT_CAN_BUS,
            W::FAULT_CAN_BUS,
            "{want}"
        );
        assert_eq!(last.can_bus_warnings, 0, "{want}");
        assert_eq!(lp.master().unwrap().request(), Request::QuickStop, "{want}");
        let e = events(&mut ev);
        assert!(
            e.iter()
                .any(|(s, r)| *s == Event::SEVERITY_FAULT && r.contains(want)),
            "{want}: {e:?}"
        );
    }
}

#[test]
fn the_interface_down_is_a_fault_naming_it_at_once_and_a_resume_after_up_runs_again() {
    let cfg = sim_config();
    let iface = cfg.can.interface.clone();
    let (mut lp, mut ev, mut tel) = make_loop(false, RunOptions::default());
    until_running(&mut lp, &mut tel);
    steps(&mut lp, &mut tel, 100);
    events(&mut ev);
    let t_down = lp.clock().now_us();
    lp.base_mut().unwrap().0.link_down = Some(false);
    let mut t_fault = None;
    let mut reason = String::new();
    let mut states = Vec::new();
    for _ in 0..500 {
        for s in steps(&mut lp, &mut tel, 1) {
            states.push(s.can_bus_state);
        }
        for (sev, r) in events(&mut ev) {
            if sev == Event::SEVERITY_FAULT && t_fault.is_none() {
                t_fault = Some(lp.clock().now_us());
                reason = r;
            }
        }
    }
    let t = t_fault.expect("no fault with the interface down");
    let after_ms = (t - t_down) as f64 / 1e3;
    println!("interface down: fault after {after_ms:.1} ms: {reason}");
    assert!(after_ms <= 50.0, "{after_ms} ms");
    // The cause named, not a heartbeat.
    assert!(
        reason.contains(&format!("CAN interface {iface} is down")),
        "{reason}"
    );
    assert!(!reason.contains("heartbeat"), "{reason}");
    assert_eq!(*states.last().unwrap(), W::CAN_STATE_DOWN);
    // A resume while it is down is refused and says why.
    lp.arm_mut().pending.resume = Some(moca_core::safety::ACK_ALL);
    steps(&mut lp, &mut tel, 5);
    let e = events(&mut ev);
    assert!(
        e.iter().any(|(_, r)| r.contains(&format!(
            "resume refused: CAN interface {iface} is still down"
        ))),
        "{e:?}"
    );
    // Up again: logged; a resume re-enables the drives (they quick-stopped on their own when
    // the master's heartbeat stopped) and the robot runs.
    lp.base_mut().unwrap().0.link_down = None;
    steps(&mut lp, &mut tel, 50);
    let e = events(&mut ev);
    assert!(
        e.iter()
            .any(|(_, r)| r.contains(&format!("CAN interface {iface} is up again"))),
        "{e:?}"
    );
    lp.arm_mut().pending.resume = Some(moca_core::safety::ACK_ALL);
    let s = steps(&mut lp, &mut tel, 2000);
    let e = events(&mut ev);
    assert!(e.iter().any(|(_, r)| r == "resumed"), "{e:?}");
    let last = s.last().unwrap();
    assert_eq!(last.run_state, W::RUN_RUNNING);
    assert_eq!(last.can_bus_state, W::CAN_STATE_ACTIVE);
    assert!(lp.master().unwrap().all_operation_enabled());
}

/// Issue 15, item 2: a drive that reboots mid-run (a brown-out: `Drive::reboot`, every object
/// at its power-on default, its encoder from 0, then the boot-up message) is the fault named
/// (not "left operation enabled"), the master configures it again at once, the odometry takes
/// its new encoder count as a new reference (no jump), and MOCA_RESUME runs the base again.
#[test]
fn a_drive_reboot_mid_run_is_reported_reconfigured_and_re_enabled_on_resume() {
    let (mut lp, mut ev, mut tel) = make_loop(true, RunOptions::default());
    until_running(&mut lp, &mut tel);
    // Into the locomotion: the wheels turn, the encoders count.
    let before = steps(&mut lp, &mut tel, 1500);
    assert!(
        before
            .last()
            .unwrap()
            .wheel_actual
            .iter()
            .any(|w| w.abs() > 0.1),
        "the wheels turn"
    );
    events(&mut ev);
    lp.base_mut().unwrap().0.drive(3).reboot();
    let mut s = steps(&mut lp, &mut tel, 300);
    let e = events(&mut ev);
    let fault = e
        .iter()
        .find(|(sev, _)| *sev == Event::SEVERITY_FAULT)
        .unwrap_or_else(|| panic!("{e:?}"));
    assert!(fault.1.contains("drive 3 rebooted"), "{fault:?}");
    assert!(
        e.iter()
            .any(|(_, r)| r.contains("drive 3: boot-up message mid-run")),
        "{e:?}"
    );
    assert!(
        e.iter().any(|(_, r)| r == "drive 3: configured"),
        "configured again: {e:?}"
    );
    assert_eq!(
        s.last().unwrap().fault_flags & W::FAULT_DRIVE_STATE,
        W::FAULT_DRIVE_STATE
    );
    lp.arm_mut().pending.resume = Some(moca_core::safety::ACK_ALL);
    s.extend(steps(&mut lp, &mut tel, 1500));
    let e = events(&mut ev);
    assert!(e.iter().any(|(_, r)| r == "resumed"), "{e:?}");
    assert!(lp.master().unwrap().all_operation_enabled());
    assert_eq!(s.last().unwrap().run_state, W::RUN_RUNNING);
    // The odometry never jumped: from one sample to the next the base moved less than 2 mm
    // (the rebooted drive's count restarted from 0: taken as a delta, the whole count so far).
    let all: Vec<&W> = before.iter().chain(s.iter()).collect();
    let jump = all
        .windows(2)
        .map(|w| {
            (w[1].base_pose[0] - w[0].base_pose[0]).hypot(w[1].base_pose[1] - w[0].base_pose[1])
        })
        .fold(0.0, f64::max);
    println!("drive reboot: largest odometry step {:.3} mm", jump * 1e3);
    assert!(jump < 2e-3, "{jump} m");
}

/// The interface removed (a USB adapter unplugged: ENODEV / ENXIO) is a fault that says it is
/// gone and names it.
#[test]
fn the_interface_gone_is_a_fault_naming_it() {
    let iface = sim_config().can.interface;
    let (mut lp, mut ev, mut tel) = make_loop(false, RunOptions::default());
    until_running(&mut lp, &mut tel);
    steps(&mut lp, &mut tel, 20);
    events(&mut ev);
    lp.base_mut().unwrap().0.link_down = Some(true);
    let s = steps(&mut lp, &mut tel, 5);
    let e = events(&mut ev);
    assert!(
        e.iter().any(|(sev, r)| *sev == Event::SEVERITY_FAULT
            && r.contains(&format!("CAN interface {iface} is gone"))),
        "{e:?}"
    );
    assert_eq!(s.last().unwrap().can_bus_state, W::CAN_STATE_DOWN);
    assert_eq!(
        s.last().unwrap().fault_flags & W::FAULT_CAN_BUS,
        W::FAULT_CAN_BUS
    );
}

/// Issue 15 on the run loop: an EMCY warning is reported and counted, no stop; the e-stop's
/// motor power cut (under-voltage 0x3220, statusword bit 4 clear) is a fault whose error
/// history is logged; a resume while the power is off retries the drives' reset with a backoff
/// (each retry logged) and is refused after its timeout; with the power back the next retry
/// takes and a resume runs the robot again.
#[test]
fn an_emcy_warning_is_no_stop_and_an_under_voltage_fault_resumes_once_the_power_is_back() {
    let (mut lp, mut ev, mut tel) = make_loop(false, RunOptions::default());
    until_running(&mut lp, &mut tel);
    steps(&mut lp, &mut tel, 100);
    events(&mut ev);
    lp.base_mut().unwrap().0.drive(2).inject_warning(0x8120);
    let s = steps(&mut lp, &mut tel, 200);
    assert_eq!(s.last().unwrap().run_state, W::RUN_RUNNING);
    assert_eq!(s.last().unwrap().fault_flags, 0);
    let e = events(&mut ev);
    let w = e
        .iter()
        .find(|(_, r)| r.contains("EMCY warning 0x8120"))
        .unwrap_or_else(|| panic!("{e:?}"));
    println!("warning logged: {w:?}");
    assert!(w.1.contains("no stop"));
    assert_eq!(lp.master().unwrap().drives()[1].emcy_warnings, 1);
    // the e-stop cuts the motor power of every drive
    for n in 1..=4 {
        lp.base_mut().unwrap().0.drive(n).set_motor_power(false);
    }
    let s = steps(&mut lp, &mut tel, 300);
    let last = s.last().unwrap();
    assert_eq!(last.run_state, W::RUN_FAULT);
    for sw in last.drive_statusword {
        assert_eq!(
            sw & W::STATUSWORD_VOLTAGE_ENABLED,
            0,
            "bit 4 clear: {sw:#x}"
        );
        assert_ne!(sw & W::STATUSWORD_REMOTE, 0, "bit 9 set: {sw:#x}");
    }
    let e = events(&mut ev);
    let h = e
        .iter()
        .find(|(_, r)| r.contains("error history 0x1003"))
        .unwrap_or_else(|| panic!("{e:?}"));
    println!("history logged: {h:?}");
    assert!(h.1.contains("0x3220"), "{h:?}");
    assert!(e
        .iter()
        .any(|(_, r)| r.contains("no voltage (statusword bit 4 clear")));
    // resume with the power still off: retried, then refused
    lp.arm_mut().pending.resume = Some(moca_core::safety::ACK_ALL);
    steps(&mut lp, &mut tel, 3500);
    let e = events(&mut ev);
    let retries: Vec<&String> = e
        .iter()
        .filter(|(_, r)| r.contains("fault reset attempt"))
        .map(|(_, r)| r)
        .collect();
    println!(
        "{} retries while off, e.g. {:?}",
        retries.len(),
        retries.first()
    );
    assert_eq!(
        retries.len(),
        4 * 2,
        "attempts 2 and 3 on each drive (1 s, 3 s)"
    );
    assert!(retries.iter().all(|r| r.contains("no voltage")));
    assert!(
        e.iter()
            .any(|(_, r)| r.contains("resume refused: the drives did not enable")),
        "{e:?}"
    );
    assert!(!e.iter().any(|(_, r)| r == "resumed"));
    // the power back: the retries went on after the refusal, the 7 s one takes (the drives to
    // switch on disabled, their faults cleared), then a resume runs again
    for n in 1..=4 {
        lp.base_mut().unwrap().0.drive(n).set_motor_power(true);
    }
    let mut waited = 0;
    while lp.master().unwrap().first_fault().is_some() {
        steps(&mut lp, &mut tel, 10);
        waited += 10;
        assert!(waited < 5000, "still faulted after the power came back");
    }
    println!("drive faults cleared {waited} ms after the power came back");
    let e = events(&mut ev);
    assert!(
        e.iter().any(|(_, r)| r.contains("fault reset attempt 4")),
        "{e:?}"
    );
    lp.arm_mut().pending.resume = Some(moca_core::safety::ACK_ALL);
    let s = steps(&mut lp, &mut tel, 300);
    let e = events(&mut ev);
    assert!(e.iter().any(|(_, r)| r == "resumed"), "{e:?}");
    assert_eq!(s.last().unwrap().run_state, W::RUN_RUNNING);
    assert!(lp.master().unwrap().all_operation_enabled());
}

/// Issue 15: swapped cables with `identity_check = "strict"` refuse the start-up with the
/// mismatch named, and the refusal is a stop, not silence: every arm status until the exit is
/// answered (the start-up's damping, then the stop's damping and hold, as at any stop), the
/// drives are never started or enabled, and the exit (code 2) names node, object, expected and
/// found. (HIL 58 checks the same over vcan + LCM.)
#[test]
fn swapped_cables_refuse_the_start_up_by_a_controlled_stop_naming_the_mismatch() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/moca-sim.toml");
    let src = std::fs::read_to_string(&p).unwrap();
    // The fake drives' serial numbers are their node-ids; a configuration that expects front
    // left's drive (node 1) to be serial 2 and front right's to be serial 1: the cables swapped.
    let src = src.replacen(
        "gear_ratio = 24.0\n",
        "gear_ratio = 24.0\nidentity_check = \"strict\"\n",
        1,
    ) + "\n[base.identity.front_left]\nserial_number = 2\n\
         [base.identity.front_right]\nserial_number = 1\n";
    let cfg = moca_config::Config::from_toml_str(&src, &p, p.parent().unwrap()).unwrap();
    let (mut lp, mut ev, mut tel) = make_loop_with(&cfg, true, RunOptions::default());
    lp.begin();
    let mut exit = None;
    let mut stopping = false;
    let mut statuses = 0u64;
    for _ in 0..10_000 {
        statuses += 1; // the fake arm sends a status every tick
        if let Some(e) = lp.step() {
            exit = Some(e);
            break;
        }
        stopping |= matches!(lp.stage(), Stage::Stopping { .. });
        while tel.pop().is_some() {}
    }
    let exit = exit.expect("no exit in 10 s");
    println!("exit {}: {}", exit.code, exit.reason);
    assert_eq!(exit.code, 2);
    assert!(
        exit.reason
            .contains("drive 1: serial number 0x1018:04 is 0x1, the configuration expects 0x2"),
        "{}",
        exit.reason
    );
    assert!(stopping, "the refusal went through the controlled stop");
    let sent = lp.arm_mut().sent.clone();
    println!(
        "{statuses} statuses, {} commands; the last: {:?}",
        sent.len(),
        sent.last().map(|s| s.tau)
    );
    assert_eq!(sent.len() as u64, statuses, "every status answered");
    assert!(sent.len() > 10, "the hold sent for its ticks");
    assert!(sent
        .iter()
        .all(|s| s.tau.iter().all(|t| t.is_finite() && t.abs() < 1.0)));
    let e = events(&mut ev);
    for (node, found, expected) in [(1, 1, 2), (2, 2, 1)] {
        let want = format!(
            "drive {node}: serial number 0x1018:04 is 0x{found:X}, the configuration expects 0x{expected:X}"
        );
        assert!(
            e.iter()
                .any(|(sev, r)| *sev == Event::SEVERITY_FAULT && r.starts_with(&want)),
            "{want} in {e:?}"
        );
    }
    assert!(
        e.iter()
            .any(|(_, r)| r.starts_with("moca run: start-up refused")),
        "{e:?}"
    );
    let trace = &lp.base_mut().unwrap().0.trace;
    assert!(
        !trace
            .iter()
            .any(|t| t.frame.id == 0 && t.frame.data().first() == Some(&0x01)),
        "no NMT start"
    );
    assert!(
        !trace.iter().any(|t| (0x201..=0x204).contains(&t.frame.id)
            && t.frame.data().len() >= 2
            && u16::from_le_bytes([t.frame.data()[0], t.frame.data()[1]]) & 0x8F == 0x0F),
        "no drive commanded to operation enabled"
    );
}
