//! `Core::tick` and its clocks: the mission and the controller advance by the arm's own time
//! (robot_utime steps of accepted statuses), not by the loop's wall clock; the odometry
//! integrates the encoders' wheel-angle deltas once they arrive; after a stop, resume restarts
//! the torque rate limiter from zero (nothing was sent while stopped).
mod core_common;

use moca_core::tick::{CoreEvent, TickOutput};
use moca_tools::demo::{arm_state, demo_config};

use core_common::Rig;

impl Rig {
    /// A loop tick `wall_step_us` after the last; with `status`, an arm status one arm
    /// millisecond after the last one arrives and the world steps 1 ms.
    fn tick(&mut self, status: bool, wall_step_us: u64) -> TickOutput {
        self.wall_us += wall_step_us;
        if status {
            self.robot_us += 1000;
        }
        self.input.arm =
            status.then(|| arm_state(&self.world, self.wall_us as i64, self.robot_us as i64));
        self.input.base.wheel_velocities = status.then(|| self.world.wheel_velocities());
        let out = self.core.tick(&self.input, self.wall_us);
        self.apply(&out, status);
        out
    }
}

#[test]
fn the_mission_runs_on_the_arms_clock_not_the_wall_clock() {
    // A: a status every 1 ms. B: the same statuses, but the loop also wakes without one
    // (a stalled arm: 3 ms of wall time per arm millisecond). After the same number of
    // statuses both must command the same target: the mission saw the same time.
    let mut a = Rig::new();
    let mut b = Rig::new();
    let (mut ta, mut tb) = (a.tick(true, 1000), b.tick(true, 1000));
    for _ in 0..2500 {
        ta = a.tick(true, 1000);
        let idle = b.tick(false, 1000);
        assert!(!idle.arm_active, "nothing goes to the arm without a status");
        let idle2 = b.tick(false, 1000);
        tb = b.tick(true, 1000);
        // MOCA_STATUS robot_utime: the arm time of the status the tick answered, also on
        // the ticks without one (the last), never the loop's clock.
        let r = b.robot_us as i64;
        assert_eq!(idle.telemetry.robot_utime, r - 1000);
        assert_eq!(idle2.telemetry.robot_utime, r - 1000);
        assert_eq!(tb.telemetry.robot_utime, r);
        assert_eq!(ta.telemetry.robot_utime, a.robot_us as i64);
        for e in idle.events.iter().chain(&idle2.events).chain(&tb.events) {
            assert!(!matches!(e, CoreEvent::Fault(_)), "B: {e:?}");
        }
    }
    // No transition running: mode_from = mode_to and blend 0 (wholebody_status.lcm).
    let tel = &ta.telemetry;
    assert_eq!((tel.mode_from, tel.blend), (tel.mode_to, 0.0));
    let pa = ta.telemetry.ee_target_position;
    let pb = tb.telemetry.ee_target_position;
    assert!(pa[0] > 0.75, "the locomotion target moved: {pa:?}");
    for i in 0..3 {
        assert!(
            (pa[i] - pb[i]).abs() < 1e-9,
            "axis {i}: {} vs {} (B's mission ran on the wall clock)",
            pa[i],
            pb[i]
        );
    }
}

#[test]
fn odometry_follows_the_encoders_once_they_report() {
    let mut r = Rig::new();
    // Velocities say 1 rad/s on every wheel, the encoders say nothing turned: the pose
    // follows the encoders.
    r.input.base.wheel_angle_deltas = Some([0.0; 4]);
    for _ in 0..200 {
        r.input.base.wheel_velocities = Some([1.0; 4]);
        r.wall_us += 1000;
        r.robot_us += 1000;
        r.input.arm = Some(arm_state(&r.world, r.wall_us as i64, r.robot_us as i64));
        let out = r.core.tick(&r.input, r.wall_us);
        assert_eq!(out.telemetry.base_pose, [0.0; 3]);
    }
    // Now every wheel turns 0.1 rad once: all four forward, so the base moves forward by
    // 0.1 * wheel radius, neither sideways nor turning.
    r.input.base.wheel_angle_deltas = Some([0.1; 4]);
    r.wall_us += 1000;
    let out = r.core.tick(&r.input, r.wall_us);
    let p = out.telemetry.base_pose;
    let radius = demo_config().base.wheel_radius;
    assert!((p[0] - 0.1 * radius).abs() < 1e-12, "{p:?}");
    assert!(p[1].abs() < 1e-12 && p[2].abs() < 1e-12, "{p:?}");
}

#[test]
fn resume_ramps_the_torque_up_from_zero() {
    let mut r = Rig::new();
    // Run until the arm works hard (mid-motion), then lose the status.
    let mut peak = 0.0;
    for _ in 0..20_000 {
        let out = r.tick(true, 1000);
        peak = out.tau.iter().map(|t| t.abs()).fold(0.0, f64::max);
        if peak > 3.0 {
            break;
        }
    }
    assert!(peak > 3.0, "mid-motion torque {peak} Nm");
    // The arm status stops (the watchdog trips; nothing can be sent without a status: the
    // driver applies the last command until it expires, then damps), comes back (the stop
    // answers it), and the operator resumes.
    let mut faulted = false;
    for _ in 0..50 {
        let out = r.tick(false, 1000);
        faulted |= out.events.iter().any(|e| matches!(e, CoreEvent::Fault(_)));
    }
    assert!(faulted, "the status watchdog tripped");
    // The arm ran on meanwhile: its clock jumps 50 ms at the next status.
    r.robot_us += 50_000;
    let stop = r.tick(true, 1000);
    assert!(
        stop.arm_active,
        "the stop answers the status that came back"
    );
    r.input.resume = Some(moca_core::safety::ACK_ALL);
    let out = r.tick(true, 1000);
    r.input.resume = None;
    assert!(out.events.contains(&CoreEvent::Resumed));
    assert!(out.arm_active);
    for (i, (t, s)) in out.tau.iter().zip(stop.tau.iter()).enumerate() {
        assert!(
            (t - s).abs() <= 1.0 + 1e-9,
            "joint {i}: first torque after resume {t} Nm, stop torque {s} Nm (limit 1 Nm per tick)"
        );
    }
}
