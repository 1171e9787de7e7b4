//! A push on the hand (issue 11): a constant 20 N at the TCP in the sim's world (the
//! scenario's `[push]`), the core holding the pose where it started, no mission. The external
//! torque enters with the sign PANDA_STATUS gives it and the core turns
//! ([`moca_core::tick::ArmState::tau_ext_from_franka`]): in CLM the base yields in the
//! direction of the push; in Manipulation it stays within 5 mm (the arm's impedance takes the
//! push).
//!
//! Measured (`cargo test --release -p bridge --test core_push -- --nocapture`): over 4 s of
//! push, the base under the hand (the base-fixed point where the TCP was when the push began)
//! moved 22.5 mm along +x and 13.0 mm along -y more than without the push in CLM (the impedance
//! keeps the hand near its target, so the whole body yields by a few cm at most; sideways, the
//! base yields mostly by turning), Manipulation's 4.06 / 4.64 mm. With the sign not turned the
//! CLM base ran 430 mm towards the pusher (before the door scenario's arm started at the
//! nullspace's equilibrium). Without a push the base stays put (0.0 mm in 5 s): the scenario
//! starts the arm at that equilibrium (issue 13).
#![allow(clippy::manual_is_multiple_of)] // is_multiple_of needs Rust 1.87; the MSRV is 1.80
mod core_common;

use core_common::Rig;
use moca_config::Mode;
use moca_core::tick::TickOutput;
use moca_tools::demo::arm_state;
use sim::scenario::Scenario;
use sim::world::{PushParams, World};

const PUSH_AT_S: f64 = 1.0;
const RUN_S: f64 = 5.0;

/// Runs `mode` with `force` (N, world) on the TCP from PUSH_AT_S; returns the true
/// displacement (x, y, m) from the push's start to the end of the point of the base that was
/// under the hand when the push began (a sideways push at the hand yaws the base: its centre
/// can even move the other way while the base under the hand yields), and the largest arm
/// speed.
fn run(mode: Mode, force: [f64; 3]) -> ([f64; 2], f64) {
    let mut params = Scenario::door().world();
    params.push = PushParams {
        force,
        start_s: PUSH_AT_S,
        duration_s: f64::INFINITY,
        ..PushParams::default()
    };
    let mut r = core_common::manual_rig(mode, &params);
    let mut at_push = None;
    let mut dq_max = 0.0f64;
    let n = (RUN_S * 1000.0) as u64;
    for k in 0..n {
        let out = r.tick_1ms();
        assert!(
            out.events.is_empty() || !out.quick_stop,
            "{mode:?} at {k} ms: {:?}, reflex {:?}, q {:?}",
            out.events,
            r.world.arm().reflex_reason(),
            r.world.arm_status().q
        );
        let g = r.world.ground_truth();
        if at_push.is_none() && g.time >= PUSH_AT_S {
            let b = g.base_pose;
            let t = g.ee_pose.translation.vector;
            // The TCP's position in the base frame at the push's start.
            let (s, c) = b.yaw.sin_cos();
            let (dx, dy) = (t.x - b.x, t.y - b.y);
            at_push = Some(([t.x, t.y], [c * dx + s * dy, -s * dx + c * dy]));
        }
        dq_max = dq_max.max(max_speed(&r.world));
    }
    assert!(r.world.arm().reflex_reason().is_none(), "{mode:?}: reflex");
    let (p0, local) = at_push.expect("the push started");
    let p1 = base_point(&r.world, local);
    let q = r.world.arm_status().q;
    println!(
        "{mode:?} {force:?}: after {RUN_S} s base under the hand at ({:.3}, {:.3}), yaw {:.4} rad, q {:?}, speed {:.4} rad/s",
        p1[0],
        p1[1],
        r.world.ground_truth().base_pose.yaw,
        q.map(|x| (x * 100.0).round() / 100.0),
        max_speed(&r.world)
    );
    ([p1[0] - p0[0], p1[1] - p0[1]], dq_max)
}

/// World (x, y) of the base-fixed point at `local` (base frame, m).
fn base_point(w: &World, local: [f64; 2]) -> [f64; 2] {
    let b = w.ground_truth().base_pose;
    let (s, c) = b.yaw.sin_cos();
    [
        b.x + c * local[0] - s * local[1],
        b.y + s * local[0] + c * local[1],
    ]
}

fn max_speed(w: &World) -> f64 {
    w.arm_status().dq.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

impl Rig {
    /// One 1 ms tick with a status (both clocks advance), the world stepped under its output.
    fn tick_1ms(&mut self) -> TickOutput {
        let now = self.wall_us;
        self.input.arm = Some(arm_state(&self.world, now as i64, now as i64));
        self.input.base.wheel_velocities =
            (now % 10_000 == 0).then(|| self.world.wheel_velocities());
        let out = self.core.tick(&self.input, now);
        self.apply(&out, true);
        self.wall_us += 1000;
        self.robot_us = self.wall_us;
        out
    }
}

#[test]
fn in_clm_the_base_yields_to_a_push_and_in_manipulation_it_stays() {
    for (axis, force) in [(0usize, [20.0f64, 0.0, 0.0]), (1, [0.0, -20.0, 0.0])] {
        let sign = force[axis].signum();
        let (none, _) = run(Mode::Clm, [0.0; 3]);
        let (clm, _) = run(Mode::Clm, force);
        let (manip, dq) = run(Mode::Manipulation, force);
        // The push's own effect, against the same run without it.
        let yield_clm = (clm[axis] - none[axis]) * sign;
        let manip_norm = manip[0].hypot(manip[1]);
        println!(
            "push {force:?} N: CLM base moved {:.1} mm along the push ({:.1} mm without it); \
             Manipulation base moved {:.2} mm (max arm speed {dq:.3} rad/s)",
            yield_clm * 1e3,
            none[axis] * sign * 1e3,
            manip_norm * 1e3
        );
        assert!(
            yield_clm > 5e-4,
            "CLM: the base moved {:.1} mm along the push, expected it to yield",
            yield_clm * 1e3
        );
        assert!(
            manip_norm < 5e-3,
            "Manipulation: the base moved {:.2} mm under the push",
            manip_norm * 1e3
        );
    }
}

#[test]
fn holding_in_clm_the_drift_towards_a_joint_limit_is_stopped_before_the_arms_reflex() {
    // Holding a pose away from the nullspace's equilibrium in CLM: from the door scenario's
    // former start posture the base drifts under the hand until joint 2 reaches its limit (a
    // reflex at 8.3 s without the guard). The guard band (`stop.joint_limit_guard_rad`) stops
    // the robot under control first: the stop's damping and hold, no reflex, joint 2 off its
    // limit.
    let mut params = Scenario::door().world();
    params.arm_q = [0.0, -0.3, 0.0, -2.0, 0.0, 1.9, 0.785];
    let mut r = core_common::manual_rig(Mode::Clm, &params);
    let q_min = r.core.model().q_min;
    let mut fault_at = None;
    let mut q_closest = f64::INFINITY;
    for k in 0..15_000u64 {
        let out = r.tick_1ms();
        for e in &out.events {
            if let moca_core::tick::CoreEvent::Fault(f) = e {
                assert!(
                    matches!(
                        f.kind,
                        moca_core::safety::FaultKind::JointLimit { joint: 1, .. }
                    ),
                    "{f}"
                );
                println!("guard: {f} at {:.3} s", k as f64 / 1000.0);
                fault_at.get_or_insert(k);
            }
        }
        q_closest = q_closest.min(r.world.arm_status().q[1] - q_min[1]);
    }
    let at = fault_at.expect("the guard stopped the robot");
    let world = &r.world;
    assert!(
        world.arm().reflex_reason().is_none(),
        "reflex: {:?}",
        world.arm().reflex_reason()
    );
    let speed = max_speed(world);
    println!(
        "guard: stopped at {:.3} s; joint 2 came to within {:.4} rad of its limit; 15 s: speed {speed:.4} rad/s",
        at as f64 / 1000.0,
        q_closest
    );
    assert!(q_closest > 0.0, "joint 2 reached its limit");
    assert!(speed < 0.01, "held: {speed}");
}
