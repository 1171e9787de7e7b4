//! Who may move the robot, in the core (issue 12): a resume acts only when it acknowledges the
//! latched fault; a live target outside the workspace box around the base or further than the
//! step bound from the current target is refused with its reason and the target stays; and,
//! over random command sequences, no refused target ever reaches the controller.
#![allow(clippy::manual_is_multiple_of)] // is_multiple_of needs Rust 1.87; the MSRV is 1.80
mod core_common;

use moca_core::command::{BoundsError, LiveCommand, TargetBounds};
use moca_core::safety::{FaultKind, ResumeError, ACK_ALL};
use moca_core::tick::{CoreEvent, TickOutput};
use moca_tools::demo::arm_state;
use proptest::prelude::*;
use protocol::lcm::moca::WholebodyStatus as W;

use core_common::Rig;

/// The core without a mission, holding its start pose in Manipulation (live commands lead).
fn manual_rig() -> Rig {
    core_common::manual_rig(
        moca_config::Mode::Manipulation,
        &sim::scenario::Scenario::door().world(),
    )
}

impl Rig {
    fn tick1(&mut self) -> TickOutput {
        let now = self.wall_us;
        self.input.arm = Some(arm_state(&self.world, now as i64, now as i64));
        self.input.base.wheel_velocities =
            (now % 10_000 == 0).then(|| self.world.wheel_velocities());
        let out = self.core.tick(&self.input, now);
        self.input.commands.clear();
        self.input.resume = None;
        self.input.stop = None;
        self.apply(&out, true);
        self.wall_us += 1000;
        out
    }
}

fn target(p: [f64; 3]) -> LiveCommand {
    LiveCommand::Target {
        position: p,
        quaternion_wxyz: [0.0, 1.0, 0.0, 0.0],
        duration_s: 1.0,
    }
}

#[test]
fn a_resume_must_acknowledge_the_latched_fault() {
    let mut r = Rig::new();
    for _ in 0..200 {
        r.tick1();
    }
    r.input.stop = Some("test");
    r.tick1();
    // MOCA_RESUME acknowledging nothing, or another fault: refused, still stopped.
    for ack in [0, W::FAULT_DRIVE_EMCY] {
        r.input.resume = Some(ack);
        let out = r.tick1();
        let refused = out.events.iter().find_map(|e| match e {
            CoreEvent::ResumeRefused(e) => Some(*e),
            _ => None,
        });
        assert_eq!(
            refused,
            Some(ResumeError::NotAcknowledged {
                latched: W::FAULT_ESTOP,
                acknowledged: ack
            })
        );
        assert!(out.quick_stop);
        assert!(r.core.check_acknowledge(ack).is_err());
    }
    // Acknowledging the stop (FAULT_ESTOP, as MOCA_STATUS fault_flags shows it): resumed.
    assert!(r.core.check_acknowledge(W::FAULT_ESTOP).is_ok());
    r.input.resume = Some(W::FAULT_ESTOP | W::FAULT_DRIVE_EMCY);
    let out = r.tick1();
    assert!(out.events.contains(&CoreEvent::Resumed), "{:?}", out.events);
    assert!(!out.quick_stop);
    let _ = FaultKind::ArmStatusConflict; // a fault kind of its own (two status publishers)
    let _ = ACK_ALL;
}

#[test]
fn targets_outside_the_workspace_or_too_far_are_refused_and_the_target_stays() {
    let mut r = manual_rig();
    // Live commands lead once one arrives (the mission hands over); let the core start first.
    for _ in 0..100 {
        r.tick1();
    }
    let here = r.core.data().ee_pose.translation.vector;
    let tel_target = |o: &TickOutput| o.telemetry.ee_target_position;
    let cases = [
        ([here.x + 2.0, here.y, here.z], "2 m away"),
        ([here.x, here.y, -0.2], "below the floor"),
        ([here.x + 0.3, here.y + 0.3, here.z + 0.3], "a 0.52 m step"),
    ];
    for (p, what) in cases {
        let before = tel_target(&r.tick1());
        r.input.commands.push(target(p)).unwrap();
        let out = r.tick1();
        let why = out.events.iter().find_map(|e| match e {
            CoreEvent::CommandRefused(w) => Some(*w),
            _ => None,
        });
        let why = why.unwrap_or_else(|| panic!("{what}: not refused"));
        println!("{what}: {why}");
        match what {
            "a 0.52 m step" => assert!(matches!(why, BoundsError::StepTooLarge { .. })),
            "2 m away" => assert!(matches!(
                why,
                BoundsError::OutsideWorkspace { .. } | BoundsError::StepTooLarge { .. }
            )),
            _ => assert!(matches!(why, BoundsError::OutsideWorkspace { .. })),
        }
        assert_eq!(tel_target(&out), before, "{what}: the target moved");
    }
    // A target 5 cm up is taken.
    r.input
        .commands
        .push(target([here.x, here.y, here.z + 0.05]))
        .unwrap();
    let out = r.tick1();
    assert!(!out
        .events
        .iter()
        .any(|e| matches!(e, CoreEvent::CommandRefused(_))));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    /// Random target sequences: every target the controller gets is inside the box around the
    /// base and within the step bound of the target before it.
    #[test]
    fn no_refused_target_reaches_the_controller(
        steps in proptest::collection::vec((-1.5f64..1.5, -1.5f64..1.5, -1.0f64..1.0), 1..6)
    ) {
        let mut r = manual_rig();
        for _ in 0..50 {
            r.tick1();
        }
        let b = TargetBounds::default();
        r.tick1();
        let target_now = |r: &Rig| r.core.setpoint().map(|s| s.target_position).expect("a setpoint");
        let mut last = target_now(&r);
        for (dx, dy, dz) in steps {
            let p = [last[0] + dx, last[1] + dy, last[2] + dz];
            r.input.commands.push(target(p)).unwrap();
            let out = r.tick1();
            let refused = out.events.iter().any(|e| matches!(e, CoreEvent::CommandRefused(_)));
            // the goal the commander took (the target moves towards it over duration_s)
            for _ in 0..1100 {
                r.tick1();
            }
            r.tick1();
            let now = target_now(&r);
            let base = r.core.base_pose();
            if refused {
                prop_assert_eq!(now, last);
            } else {
                prop_assert!(b.check(&now, &base, &last).is_ok(), "{:?} from {:?}", now, last);
            }
            last = now;
        }
    }
}
