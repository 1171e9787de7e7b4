//! Mission files as the mission runs them: parse, validate (errors located in the file),
//! and the phases' targets, completion and failures tick by tick.

use std::path::Path;

use controller::modes::Mode;
use moca_core::mission::*;
use std::f64::consts::{FRAC_1_SQRT_2, PI};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

fn quat(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

fn rz(angle: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle)
}

const DOWN: [f64; 4] = [0.0, 1.0, 0.0, 0.0];

fn fb(p: [f64; 3], q: [f64; 4]) -> MissionFeedback {
    MissionFeedback {
        ee_position: p,
        ee_quaternion_wxyz: q,
        base_pose: [0.0; 3],
        door_angle_rad: None,
    }
}

fn mission(src: &str) -> Mission {
    moca_config::mission::from_toml_str(src, Path::new("m.toml")).unwrap_or_else(|e| panic!("{e}"))
}

const TWO: &str = r#"
name = "two"
[[phase]]
name = "go"
mode = "locomotion"
motion = { type = "waypoints", frame = "relative", waypoints = [ { position = [1.0, 0.0, 0.0], duration_s = 2.0 } ] }
[[phase]]
name = "reach"
mode = "manipulation"
transition_s = 1.0
gripper = "close"
motion = { type = "waypoints", frame = "world", waypoints = [ { position = [1.5, 0.2, 0.8], quaternion = [0.7071067811865476, 0.0, 0.7071067811865476, 0.0], duration_s = 2.0 } ] }
until = { type = "target_reached", tolerance_m = 0.01, tolerance_deg = 2.0, timeout_s = 1.0 }
"#;

#[test]
fn phases_run_in_order_with_transition_hold() {
    let mut m = mission(TWO);
    let start = [0.5, 0.0, 0.9];
    let out = m.tick(10.0, &fb(start, DOWN));
    assert!(out.phase_started);
    assert_eq!(out.mode, Mode::Locomotion);
    assert_eq!(out.target_position, start);
    // Half way: min-jerk is symmetric.
    let out = m.tick(11.0, &fb(start, DOWN));
    assert!((out.target_position[0] - 1.0).abs() < 1e-12);
    assert!(out.target_twist[0] > 0.0);
    // Motion over: next phase starts at the end of the first.
    let out = m.tick(12.0, &fb([1.5, 0.0, 0.9], DOWN));
    assert_eq!(out.phase_index, 1);
    assert_eq!(out.phase_name.as_str(), "reach");
    assert!(out.phase_started);
    assert_eq!(out.mode, Mode::Manipulation);
    assert_eq!(out.transition_s, 1.0);
    assert_eq!(out.gripper, Gripper::Closed);
    assert!((out.target_position[0] - 1.5).abs() < 1e-12);
    // During the transition the target holds.
    let out = m.tick(12.9, &fb([1.5, 0.0, 0.9], DOWN));
    assert!((out.target_position[0] - 1.5).abs() < 1e-12);
    assert!((out.target_position[2] - 0.9).abs() < 1e-12);
    assert_eq!(out.target_twist, [0.0; 6]);
    // After the motion, not done until the robot is there.
    let out = m.tick(15.5, &fb([1.5, 0.0, 0.9], DOWN));
    assert!(!out.done);
    assert!((out.target_position[1] - 0.2).abs() < 1e-12);
    let goal_q = [FRAC_1_SQRT_2, 0.0, FRAC_1_SQRT_2, 0.0];
    for (a, b) in out.target_quaternion_wxyz.iter().zip(goal_q) {
        assert!((a - b).abs() < 1e-9);
    }
    let out = m.tick(15.6, &fb([1.5, 0.205, 0.8], goal_q));
    assert!(out.done);
    assert!(out.failed.is_none());
}

#[test]
fn target_reached_times_out_into_a_failure() {
    let mut m = mission(TWO);
    m.tick(0.0, &fb([0.5, 0.0, 0.9], DOWN));
    m.tick(2.0, &fb([1.5, 0.0, 0.9], DOWN));
    let out = m.tick(6.5, &fb([1.5, 0.0, 0.9], DOWN));
    let f = out.failed.expect("timed out");
    assert!(matches!(
        f,
        MissionFailure::TargetNotReached { phase: 1, .. }
    ));
    assert!(f.to_string().contains("target not reached"), "{f}");
    assert!(!out.done);
}

#[test]
fn twist_is_the_derivative_of_the_target() {
    let mut m = mission(TWO);
    m.tick(0.0, &fb([0.5, 0.0, 0.9], DOWN));
    m.tick(2.0, &fb([1.5, 0.0, 0.9], DOWN));
    let f = fb([1.5, 0.0, 0.9], DOWN);
    let h = 1e-5;
    let t = 3.7;
    let mut a = m.clone();
    let mut b = m.clone();
    let pa = a.tick(t - h, &f);
    let pb = b.tick(t + h, &f);
    let out = m.tick(t, &f);
    for i in 0..3 {
        let fd = (pb.target_position[i] - pa.target_position[i]) / (2.0 * h);
        assert!(
            (fd - out.target_twist[i]).abs() < 1e-5,
            "axis {i}: {fd} vs {}",
            out.target_twist[i]
        );
    }
    let qa = quat(pa.target_quaternion_wxyz);
    let qb = quat(pb.target_quaternion_wxyz);
    let w = (qb * qa.inverse()).scaled_axis() / (2.0 * h);
    for i in 0..3 {
        assert!((w[i] - out.target_twist[3 + i]).abs() < 1e-5);
    }
}

#[test]
fn quintic_passes_through_via_points_smoothly() {
    let src = r#"
name = "q"
[[phase]]
name = "a"
mode = "clm"
motion = { type = "waypoints", frame = "relative", interpolation = "quintic", waypoints = [
  { position = [0.5, 0.0, 0.0], duration_s = 1.0 },
  { position = [1.0, 0.5, 0.0], duration_s = 1.0 },
  { position = [1.0, 1.0, 0.0], duration_s = 2.0 } ] }
"#;
    let mut m = mission(src);
    let z = [0.0; 3];
    m.tick(0.0, &fb(z, DOWN));
    let at1 = m.clone().tick(1.0, &fb(z, DOWN));
    assert!((at1.target_position[0] - 0.5).abs() < 1e-12);
    // Velocity at the via point is not zero (it passes through).
    assert!(at1.target_twist[0] > 0.1);
    // Velocity is continuous across the via point.
    let before = m.clone().tick(1.0 - 1e-6, &fb(z, DOWN)).target_twist;
    let after = m.clone().tick(1.0 + 1e-6, &fb(z, DOWN)).target_twist;
    for i in 0..3 {
        assert!((before[i] - after[i]).abs() < 1e-4);
    }
    let end = m.tick(4.0, &fb(z, DOWN));
    assert!(end.done);
    assert_eq!(end.target_position, [1.0, 1.0, 0.0]);
}

#[test]
fn robot_frame_uses_the_base_pose_at_phase_start() {
    let src = r#"
name = "r"
[[phase]]
name = "a"
mode = "manipulation"
motion = { type = "waypoints", frame = "robot", waypoints = [ { position = [1.0, 0.0, 0.5], quaternion = [1.0, 0.0, 0.0, 0.0], duration_s = 1.0 } ] }
"#;
    let mut m = mission(src);
    let mut f = fb([0.0; 3], [1.0, 0.0, 0.0, 0.0]);
    f.base_pose = [2.0, 1.0, PI / 2.0];
    m.tick(0.0, &f);
    let out = m.tick(1.0, &f);
    let want = [2.0, 2.0, 0.5];
    for (got, want) in out.target_position.iter().zip(want) {
        assert!((got - want).abs() < 1e-12);
    }
    let q = quat(out.target_quaternion_wxyz);
    assert!(q.angle_to(&rz(PI / 2.0)) < 1e-12);
}

#[test]
fn door_arc_keeps_the_grasp_on_the_circle() {
    let src = r#"
name = "d"
[door]
hinge = [2.0, -0.5]
handle = [1.95, 0.2, 0.9]
direction = 1
[[phase]]
name = "open"
mode = "mlm"
motion = { type = "door_arc", angle_deg = 40.0, duration_s = 5.0 }
until = { type = "door_angle", tolerance_deg = 1.0, timeout_s = 2.0 }
"#;
    let mut m = mission(src);
    let handle = [1.95, 0.2, 0.9];
    let q0 = [FRAC_1_SQRT_2, 0.0, FRAC_1_SQRT_2, 0.0];
    let out = m.tick(0.0, &fb(handle, q0));
    assert!(out.door_angle_rad.unwrap().abs() < 1e-12);
    let r0 = ((1.95f64 - 2.0).powi(2) + 0.7f64.powi(2)).sqrt();
    let mut last = 0.0;
    for i in 1..=50 {
        let t = 0.1 * i as f64;
        let mut probe = m.clone();
        let o = probe.tick(t, &fb(handle, q0));
        let p = o.target_position;
        let r = ((p[0] - 2.0).powi(2) + (p[1] + 0.5).powi(2)).sqrt();
        assert!((r - r0).abs() < 1e-12, "radius {r} vs {r0}");
        assert!((p[2] - 0.9).abs() < 1e-12);
        // velocity tangent to the circle
        let v = o.target_twist;
        assert!((v[0] * (p[0] - 2.0) + v[1] * (p[1] + 0.5)).abs() < 1e-9);
        let ang = ((p[1] + 0.5).atan2(p[0] - 2.0) - 0.7f64.atan2(-0.05)).to_degrees();
        assert!(ang >= last - 1e-9);
        last = ang;
    }
    assert!((last - 40.0).abs() < 1e-9);
    // Orientation turns with the door.
    let o = m.clone().tick(5.0, &fb(handle, q0));
    let q = quat(o.target_quaternion_wxyz);
    assert!((q.angle_to(&quat(q0)).to_degrees() - 40.0).abs() < 1e-6);
    // Not done while the (estimated) door angle is short of the target...
    let o = m.tick(5.0, &fb(handle, q0));
    assert!(!o.done);
    // ...done once the measured angle gets there.
    let mut f = fb(o.target_position, o.target_quaternion_wxyz);
    f.door_angle_rad = Some(39.5f64.to_radians());
    assert!(m.tick(5.1, &f).done);
}

#[test]
fn door_angle_is_estimated_from_the_hand() {
    let src = r#"
name = "d"
[door]
hinge = [0.0, 0.0]
handle = [1.0, 0.0, 0.9]
direction = -1
[[phase]]
name = "h"
mode = "mlm"
motion = { type = "hold" }
until = { type = "duration", seconds = 10.0 }
"#;
    let mut m = mission(src);
    let a = 0.3f64;
    let o = m.tick(0.0, &fb([a.cos(), -a.sin(), 0.9], DOWN));
    assert!((o.door_angle_rad.unwrap() - a).abs() < 1e-12);
}

#[test]
fn non_finite_feedback_does_not_start_or_move() {
    let mut m = mission(TWO);
    let o = m.tick(0.0, &fb([f64::NAN, 0.0, 0.0], DOWN));
    assert!(!o.phase_started);
    let o = m.tick(0.1, &fb([0.5, 0.0, 0.9], DOWN));
    assert!(o.phase_started);
    let before = m
        .clone()
        .tick(1.0, &fb([0.5, 0.0, 0.9], DOWN))
        .target_position;
    let held = m
        .tick(1.0, &fb([0.5, f64::INFINITY, 0.9], DOWN))
        .target_position;
    assert_ne!(before, held);
}

#[test]
fn invalid_missions_name_the_field() {
    let bad = r#"
name = "b"
[[phase]]
name = "a"
mode = "mlm"
motion = { type = "door_arc", angle_deg = 40.0, duration_s = -1.0 }
[[phase]]
name = "a"
mode = "clm"
motion = { type = "waypoints", frame = "world", waypoints = [ { position = [0, 0, 0], quaternion = [1, 1, 0, 0], duration_s = 1 } ] }
"#;
    let err = moca_config::mission::from_toml_str(bad, Path::new("m.toml")).unwrap_err();
    let paths: Vec<_> = err.field_errors().iter().map(|e| e.path.clone()).collect();
    for want in [
        "phase[0].motion",
        "phase[0].motion.duration_s",
        "phase[1].name",
        "phase[1].motion.waypoints[0].quaternion",
    ] {
        assert!(paths.iter().any(|p| p == want), "{want} not in {paths:?}");
    }
    assert!(err.to_string().contains("m.toml:"), "{err}");
    let err = moca_config::mission::from_toml_str(
        "name = \"x\"\n[[phase]]\nname = \"a\"\nmode = \"fly\"\nmotion = { type = \"hold\" }\n",
        Path::new("m.toml"),
    )
    .unwrap_err();
    assert_eq!(err.field_errors()[0].path, "phase[0].mode");
    assert_eq!(err.field_errors()[0].line_col.map(|l| l.0), Some(4));
}

#[test]
fn shipped_door_mission_runs_like_the_paper() {
    let mut m = moca_config::mission::door();
    let s = m.spec().clone();
    let modes: Vec<_> = s.phases.iter().map(|p| p.mode).collect();
    assert_eq!(modes.first(), Some(&Mode::Locomotion));
    assert_eq!(modes.last(), Some(&Mode::Mlm));
    assert!(modes.contains(&Mode::Manipulation));
    // Locomotion moves the target the paper's 1.312 m forward in x (P1 -> P2).
    let p0 = [0.6, 0.0, 0.9];
    let mut t = 0.0;
    let mut out = m.tick(t, &fb(p0, DOWN));
    while out.phase_index == 0 && t < 100.0 {
        t += 0.01;
        out = m.tick(t, &fb(out.target_position, out.target_quaternion_wxyz));
    }
    assert_eq!(out.phase_index, 1);
    assert!((out.target_position[0] - (0.6 + 1.312)).abs() < 1e-9);
    // A perfect robot that follows the target completes the mission.
    let mut door = 0.0f64;
    let mut closed_seen = false;
    while !out.done && out.failed.is_none() && t < 200.0 {
        t += 0.01;
        let mut f = fb(out.target_position, out.target_quaternion_wxyz);
        f.base_pose = [out.target_position[0] - 0.6, 0.0, 0.0];
        if let Some(a) = out.door_angle_rad {
            door = a;
        }
        closed_seen |= out.gripper == Gripper::Closed;
        out = m.tick(t, &f);
    }
    assert!(out.done, "{:?}", out.failed);
    assert!(closed_seen, "the handle is grasped");
    let target = s
        .phases
        .iter()
        .find_map(|p| match p.motion {
            Motion::DoorArc { angle_deg, .. } => Some(angle_deg),
            _ => None,
        })
        .unwrap();
    assert!(
        (door.to_degrees() - target).abs() < 2.1,
        "door {door} vs {target}"
    );
}

/// `door_opened` (issue 13): the phase ends when the door's motion ends, not when it first
/// comes near the command; complete if the door is then open at least `min_angle_deg`,
/// failed (naming the angle) if it stopped short.
#[test]
fn door_opened_ends_when_the_door_stops_and_needs_the_minimum_angle() {
    let src = |min: f64| {
        format!(
            r#"
name = "d"
[door]
hinge = [2.0, -0.5]
handle = [1.95, 0.2, 0.9]
direction = 1
[[phase]]
name = "open"
mode = "mlm"
motion = {{ type = "door_arc", angle_deg = 90.0, duration_s = 5.0 }}
until = {{ type = "door_opened", min_angle_deg = {min}, rate_tolerance_deg_s = 0.5, timeout_s = 2.0 }}
"#
        )
    };
    let handle = [1.95, 0.2, 0.9];
    let q0 = [FRAC_1_SQRT_2, 0.0, FRAC_1_SQRT_2, 0.0];
    // The door follows the command to 85 deg, then keeps turning for 0.5 s, then stops.
    let door_at = |t: f64| -> f64 {
        let a = if t <= 5.0 {
            85.0 * t / 5.0
        } else {
            85.0 + 4.0 * (t - 5.0).min(0.5)
        };
        a.to_radians()
    };
    let run = |min: f64| {
        let mut m = mission(&src(min));
        let mut out = m.tick(0.0, &fb(handle, q0));
        let mut t = 0.0;
        while !out.done && out.failed.is_none() && t < 20.0 {
            t += 0.01;
            let mut f = fb(out.target_position, out.target_quaternion_wxyz);
            f.door_angle_rad = Some(door_at(t));
            out = m.tick(t, &f);
        }
        (t, out)
    };
    let (t, out) = run(80.0);
    assert!(out.done, "{:?}", out.failed);
    // Not before the door stopped at 5.5 s (plus the 0.1 s rate window).
    assert!((5.5..5.8).contains(&t), "ended at {t} s");
    let (_, out) = run(88.0);
    match out.failed {
        Some(MissionFailure::DoorAngleNotReached {
            angle_deg,
            target_deg,
            ..
        }) => {
            assert!((angle_deg - 87.0).abs() < 0.01, "{angle_deg}");
            assert_eq!(target_deg, 88.0);
        }
        other => panic!("expected a failure, got {other:?}"),
    }
    // A minimum above the command is refused when the mission is read.
    let e = moca_config::mission::from_toml_str(&src(95.0), Path::new("m.toml")).unwrap_err();
    assert!(e.to_string().contains("min_angle_deg"), "{e}");
}

/// A resume re-times the segment it resumes by the part of it left (issue 15's reboot case,
/// issue 13's drift): stopped 90 % of the way, the rest takes a fifth of the segment's time,
/// not all of it again; resumed where the segment began, it takes its full time.
#[test]
fn a_resume_re_times_the_segment_by_what_is_left_of_it() {
    let src = r#"
name = "go"
[[phase]]
name = "go"
mode = "locomotion"
motion = { type = "waypoints", frame = "relative", waypoints = [ { position = [1.0, 0.0, 0.0], duration_s = 4.0 } ] }
[[phase]]
name = "hold"
mode = "manipulation"
motion = { type = "hold" }
until = { type = "duration", seconds = 10.0 }
"#;
    let p0 = [0.5, 0.0, 0.9];
    // Ends the first phase at the returned time (s), resumed at `at_s` from `x` (m along).
    let run = |stop_s: f64, resume_x: f64| -> f64 {
        let mut m = mission(src);
        let mut t = 0.0;
        let mut out = m.tick(t, &fb(p0, DOWN));
        while t < stop_s {
            t += 0.01;
            out = m.tick(t, &fb(out.target_position, out.target_quaternion_wxyz));
        }
        let at = [p0[0] + resume_x, p0[1], p0[2]];
        assert!(m.resume(t, &fb(at, DOWN)));
        let t_resume = t;
        while out.phase_index == 0 && t < 20.0 {
            t += 0.01;
            out = m.tick(t, &fb(out.target_position, out.target_quaternion_wxyz));
        }
        assert_eq!(out.phase_index, 1);
        t - t_resume
    };
    // 0.95 m of 1.0 done: the fraction left is below the 0.2 floor, so 0.8 s.
    let late = run(3.0, 0.95);
    assert!(
        (late - 0.2 * 4.0).abs() < 0.02,
        "resumed near the end: {late} s"
    );
    // Half done: half the time.
    let half = run(2.0, 0.5);
    assert!((half - 2.0).abs() < 0.02, "resumed half way: {half} s");
    // Back at the start: the whole segment.
    let full = run(0.5, 0.0);
    assert!((full - 4.0).abs() < 0.02, "resumed at the start: {full} s");
}
