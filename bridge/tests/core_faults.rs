//! `Core::tick` on faults: the stop path (a command on every status: joint damping from the
//! last torque within the torque-rate limit until the arm is still, then the hold; wheel
//! targets zero, quick stop), the status watchdog, refused inputs, drive faults, and resume.
#![allow(clippy::manual_is_multiple_of)] // is_multiple_of needs Rust 1.87; the MSRV is 1.80
mod core_common;

use moca_core::safety::FaultKind;
use moca_core::tick::{ArmState, CoreEvent, TickOutput};
use moca_tools::demo::arm_state;
use protocol::lcm::moca::WholebodyStatus as W;

use core_common::{door_core_unstarted, Rig};
use sim::world::ArmCommand;

impl Rig {
    /// One 1 ms tick (both clocks advance); `status` false: no arm status arrives.
    fn tick(&mut self, status: bool) -> TickOutput {
        let now = self.wall_us;
        self.input.arm = status.then(|| arm_state(&self.world, now as i64, now as i64));
        self.input.base.wheel_velocities =
            (now % 10_000 == 0).then(|| self.world.wheel_velocities());
        let out = self.core.tick(&self.input, now);
        self.apply(&out, true);
        self.wall_us += 1000;
        self.robot_us = self.wall_us;
        out
    }
}

fn fault_of(out: &TickOutput) -> Option<FaultKind> {
    out.events.iter().find_map(|e| match e {
        CoreEvent::Fault(f) => Some(f.kind),
        _ => None,
    })
}

#[test]
fn a_stop_damps_the_arm_to_rest_then_holds_it_and_quick_stops_the_base() {
    let mut r = Rig::new();
    let mut last = r.tick(true);
    for _ in 0..3000 {
        last = r.tick(true);
    }
    assert!(last.arm_active);
    let moving = last.wheel_targets.iter().map(|w| w.abs()).sum::<f64>();
    assert!(
        moving > 0.1,
        "the base drives in the locomotion phase: {moving}"
    );
    r.input.stop = Some("test");
    let out = r.tick(true);
    r.input.stop = None;
    assert!(matches!(
        fault_of(&out),
        Some(FaultKind::StopRequested { by: "test" })
    ));
    // Never silent: the stop is a command on every status (drake-franka-driver would apply
    // the last torque until it expires otherwise).
    assert!(out.arm_active && out.quick_stop);
    assert_eq!(out.wheel_targets, [0.0; 4]);
    assert_eq!(out.telemetry.run_state, W::RUN_STOPPED);
    // FAULT_ESTOP is "stop command / emergency stop" (wholebody_status.lcm): a stop command sets it.
    assert_eq!(out.telemetry.fault_flags, W::FAULT_ESTOP);
    // From the last command into the stop at most 1000 Nm/s (1 Nm per tick); the true arm
    // speed below 0.05 rad/s on every joint within 1 s, then held.
    let mut prev = out.tau;
    let mut still_at = None;
    let mut held_at = 0;
    let mut out = out;
    for n in 1..=2000 {
        out = r.tick(true);
        assert!(out.arm_active && out.quick_stop, "tick {n}");
        assert!(fault_of(&out).is_none(), "the fault is announced once");
        for (i, (a, b)) in out.tau.iter().zip(prev.iter()).enumerate() {
            assert!((a - b).abs() <= 1.0 + 1e-9, "tick {n} joint {i}");
        }
        prev = out.tau;
        if still_at.is_none() && r.arm_speed() < 0.05 {
            still_at = Some(n);
        }
        if out.arm_held {
            held_at = n;
            break;
        }
    }
    let still_at = still_at.expect("the arm comes to rest");
    println!(
        "stop in-process: every |dq| < 0.05 rad/s after {still_at} ms, held after {held_at} ms"
    );
    assert!(still_at <= 1000, "still after {still_at} ms");
    assert!(out.arm_held, "the stop holds the arm once it is still");
    assert!(r.world.arm().reflex_reason().is_none());
    // The hold keeps the hand within 2 mm of where it came to rest, for 10 s.
    let p0 = r.world.ground_truth().ee_pose.translation.vector;
    let mut worst = 0.0f64;
    for _ in 0..10_000 {
        let o = r.tick(true);
        assert!(o.arm_active && o.arm_held);
        let p = r.world.ground_truth().ee_pose.translation.vector;
        worst = worst.max((p - p0).norm());
    }
    println!(
        "stop in-process: the hold kept the hand within {:.3} mm for 10 s",
        worst * 1e3
    );
    assert!(worst < 2e-3, "the hold drifted {:.2} mm", worst * 1e3);
    // Resume: commanding again from where the robot is, from the hold's torque (no jump).
    let held = r.tick(true).tau;
    r.input.resume = Some(moca_core::safety::ACK_ALL);
    let out = r.tick(true);
    r.input.resume = None;
    assert!(out.events.contains(&CoreEvent::Resumed));
    assert!(out.arm_active && !out.quick_stop && !out.arm_held);
    for (i, (a, b)) in out.tau.iter().zip(held.iter()).enumerate() {
        assert!((a - b).abs() <= 1.0 + 1e-9, "resume jumps on joint {i}");
    }
}

#[test]
fn a_missing_status_trips_the_watchdog_within_the_timeout_and_its_return_is_reported() {
    let mut r = Rig::new();
    for _ in 0..100 {
        assert!(r.tick(true).arm_active);
    }
    let mut n = 0;
    let kind = loop {
        let out = r.tick(false);
        n += 1;
        if let Some(k) = fault_of(&out) {
            // No status arrived: nothing to answer this tick (the stop answers the next one).
            assert!(!out.arm_active && out.quick_stop);
            break k;
        }
        assert!(n < 50, "no fault after {n} ms without status");
    };
    assert!(matches!(kind, FaultKind::StatusTimeout { .. }), "{kind:?}");
    // demo config: 10 ms timeout.
    assert!((10..=12).contains(&n), "tripped after {n} ticks");
    // The driver restarted: its statuses return after 2 s. Said once, with the silence; the
    // stop is answered on every status and stays latched until a resume, which then works.
    // Meanwhile the restarted driver damps the arm on its own (drake-franka-driver without a
    // command: gravity compensation and tau = -kd dq).
    for _ in 0..2000 {
        let now = r.wall_us;
        r.input.arm = None;
        let out = r.core.tick(&r.input, now);
        assert!(!out.arm_active, "nothing to answer without a status");
        let dq = r.world.arm_status().dq;
        let mut tau = [0.0; 7];
        for i in 0..7 {
            tau[i] = -controller::stop::DRIVER_KD[i] * dq[i];
        }
        r.world
            .step(&sim::world::ArmCommand { tau }, &[0.0; 4], 1e-3)
            .unwrap();
        r.wall_us += 1000;
    }
    let out = r.tick(true);
    let gap = out.events.iter().find_map(|e| match e {
        CoreEvent::ArmStatusReturned { gap_us } => Some(*gap_us),
        _ => None,
    });
    let gap = gap.expect("the returning stream is reported");
    assert!((2_000_000..2_200_000).contains(&gap), "gap {gap} us");
    assert!(
        out.arm_active && out.quick_stop,
        "the stop answers the status: active {} quick_stop {}",
        out.arm_active,
        out.quick_stop
    );
    let out = r.tick(true);
    assert!(!out
        .events
        .iter()
        .any(|e| matches!(e, CoreEvent::ArmStatusReturned { .. })));
    assert!(out.quick_stop, "still stopped without a resume");
    r.input.resume = Some(moca_core::safety::ACK_ALL);
    let out = r.tick(true);
    r.input.resume = None;
    assert!(out.events.contains(&CoreEvent::Resumed), "{:?}", out.events);
}

#[test]
fn bad_inputs_and_drive_faults_are_refused_with_a_reason() {
    let mut r = Rig::new();
    r.tick(true);
    // A NaN joint angle.
    let st = r.world.arm_status();
    let mut q = st.q;
    q[3] = f64::NAN;
    r.input.arm = Some(ArmState {
        q,
        accepts_torque: true,
        robot_mode: 2,
        ..arm_state(&r.world, 1000, 1000)
    });
    let out = r.core.tick(&r.input, 1000);
    assert!(matches!(
        fault_of(&out),
        Some(FaultKind::NonFiniteInput { .. })
    ));
    assert!(!out.arm_active);
    assert_eq!(
        out.telemetry.fault_flags & W::FAULT_ARM_NON_FINITE,
        W::FAULT_ARM_NON_FINITE
    );

    // A drive leaving operation enabled.
    let mut r = Rig::new();
    r.tick(true);
    r.input.drives[2].operation_enabled = false;
    r.input.drives[2].statusword = 0x0608;
    let out = r.tick(true);
    match fault_of(&out) {
        Some(FaultKind::DriveNotEnabled {
            node_id,
            statusword,
        }) => {
            assert_eq!((node_id, statusword), (3, 0x0608))
        }
        other => panic!("{other:?}"),
    }
    assert!(out.quick_stop && out.wheel_targets == [0.0; 4]);
    // DriveNotEnabled is latched: a resume succeeds once the drive is enabled again.
    r.input.drives[2].operation_enabled = true;
    r.input.resume = Some(moca_core::safety::ACK_ALL);
    let out = r.tick(true);
    assert!(out.events.contains(&CoreEvent::Resumed));
}

#[test]
fn a_reflex_is_a_fault() {
    let mut r = Rig::new();
    r.tick(true);
    r.input.arm = Some(ArmState {
        accepts_torque: false,
        robot_mode: 4,
        ..arm_state(&r.world, 1000, 1000)
    });
    let out = r.core.tick(&r.input, 1000);
    // Its own fault kind and status bit (FAULT_ARM_MODE), with what to do about it.
    let f = fault_of(&out);
    assert_eq!(f, Some(FaultKind::ArmMode { robot_mode: 4 }));
    let text = f.unwrap().to_string();
    assert!(
        text.contains("not in torque mode") && text.contains("reflex"),
        "{text}"
    );
    assert_eq!(out.telemetry.fault_flags, W::FAULT_ARM_MODE);
    assert!(!out.arm_active);
}

#[test]
fn a_stop_mid_locomotion_then_a_resume_completes_the_mission() {
    // The restart case of HIL 54 in-process: a stop at 4 s (MOCA_STOP here; there the status
    // loss of a driver restart), 2.5 s held, a resume; the mission must still complete.
    let mut r = Rig::new();
    for _ in 0..4000 {
        r.tick(true);
    }
    r.input.stop = Some("test");
    r.tick(true);
    r.input.stop = None;
    for _ in 0..2500 {
        r.tick(true);
    }
    r.input.resume = Some(moca_core::safety::ACK_ALL);
    let out = r.tick(true);
    r.input.resume = None;
    assert!(out.events.contains(&CoreEvent::Resumed), "{:?}", out.events);
    let mut done = false;
    let mut q2_min = f64::INFINITY;
    for n in 0..80_000 {
        let out = r.tick(true);
        match out.gripper {
            Some(moca_core::mission::Gripper::Closed) => {
                r.world.grasp().expect("the grasp");
            }
            Some(moca_core::mission::Gripper::Open) => {
                let _ = r.world.release();
            }
            None => {}
        }
        q2_min = q2_min.min(r.world.arm_status().q[1]);
        assert!(
            fault_of(&out).is_none(),
            "fault after the resume at {n} ms: {:?}",
            out.events
        );
        if out.events.contains(&CoreEvent::MissionDone) {
            done = true;
            break;
        }
    }
    let door = r.world.ground_truth().door_angle.to_degrees();
    println!("resume mid-locomotion: mission complete, door at {door:.1} deg, lowest joint 2 {q2_min:.3} rad");
    assert!(done, "the mission completes after the resume");
    assert!(door > 41.0, "the door opened to {door:.1} deg");
}

/// A refused start-up (`moca run`'s `refuse_start`: a drive failed its configuration, or an
/// active cause refused `Core::start`): the core, never started, latches the stop from idle,
/// and an arm that is moving gets joint damping and then the hold on every status, never
/// silence; the base a quick stop with zero targets.
#[test]
fn a_refused_start_damps_then_holds_the_arm_without_ever_running() {
    let (core, world, input) = door_core_unstarted();
    let mut r = Rig::from_parts(core, world, input);
    // The arm moving when the start is refused: 20 ms of 5 Nm on joints 1 and 4.
    let push = ArmCommand {
        tau: [5.0, 0.0, 0.0, 5.0, 0.0, 0.0, 0.0],
    };
    for _ in 0..20 {
        r.world.step(&push, &[0.0; 4], 1e-3).unwrap();
    }
    let v0 = r.arm_speed();
    r.core.refuse_start(0, "test (start-up refused)");
    let first = r.tick(true);
    assert!(matches!(
        fault_of(&first),
        Some(FaultKind::StopRequested {
            by: "test (start-up refused)"
        })
    ));
    let mut held_at = None;
    for k in 0..3000 {
        let out = r.tick(true);
        assert!(out.arm_active && out.quick_stop, "tick {k}");
        assert_eq!(out.wheel_targets, [0.0; 4]);
        assert_eq!(out.telemetry.run_state, W::RUN_STOPPED);
        if out.arm_held && held_at.is_none() {
            held_at = Some(k);
        }
    }
    println!(
        "refused start: {v0:.3} rad/s when refused, held after {held_at:?} ms, {:.2e} rad/s at 3 s",
        r.arm_speed()
    );
    assert!(v0 > 0.05, "the arm was moving: {v0}");
    assert!(held_at.is_some(), "the hold came");
    assert!(r.arm_speed() < 0.05);
}
