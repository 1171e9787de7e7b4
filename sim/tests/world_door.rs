//! The door: free swing against the analytic damped oscillator, end stops,
//! handle geometry, grasp and release.

use controller::model::Model;
use sim::scenario::{ArmSection, Scenario, DOOR_Q0};
use sim::world::{ArmCommand, GraspError, ReleaseError, World};

const DT: f64 = 1e-3;

fn world(sc: &Scenario) -> World {
    World::new(Model::moca_default(), &sc.world()).unwrap()
}

/// A scenario whose door handle sits exactly at the TCP of the initial arm pose.
fn handle_at_tcp() -> Scenario {
    let mut sc = Scenario::with_arm(ArmSection::at(DOOR_Q0));
    let w = world(&sc);
    let p = w.ground_truth().ee_pose.translation.vector;
    let h = w.door().handle_position();
    sc.door.hinge[0] += p[0] - h[0];
    sc.door.hinge[1] += p[1] - h[1];
    sc.door.handle_height = p[2];
    sc
}

#[test]
fn free_swing_matches_the_damped_oscillator() {
    let mut sc = Scenario::with_arm(ArmSection::at(DOOR_Q0));
    sc.door = sc.door.plain();
    let d = &mut sc.door;
    d.inertia = 4.05;
    d.spring = 20.0;
    d.damping = 2.0;
    d.spring_rest_angle = 0.8;
    d.initial_angle = 1.3;
    let (i, k, b, rest, a0) = (
        d.inertia,
        d.spring,
        d.damping,
        d.spring_rest_angle,
        d.initial_angle - d.spring_rest_angle,
    );
    let w0 = (k / i).sqrt();
    let zeta = b / (2.0 * (k * i).sqrt());
    let wd = w0 * (1.0 - zeta * zeta).sqrt();
    let analytic = |t: f64| {
        rest + a0 * (-zeta * w0 * t).exp() * ((wd * t).cos() + zeta * w0 / wd * (wd * t).sin())
    };
    let mut w = world(&sc);
    let mut max_err = 0.0f64;
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for n in 1..=10_000 {
        w.step(&ArmCommand::default(), &[0.0; 4], DT).unwrap();
        let th = w.ground_truth().door_angle;
        max_err = max_err.max((th - analytic(n as f64 * DT)).abs());
        lo = lo.min(th);
        hi = hi.max(th);
    }
    eprintln!("door swing: range [{lo:.3}, {hi:.3}] rad, max error {max_err:.2e} rad");
    assert!(lo < 0.5 && hi > 1.29, "it must really swing: [{lo}, {hi}]");
    assert!(max_err < 2e-3, "max error vs analytic {max_err} rad");
}

#[test]
fn the_closing_spring_shuts_the_door_against_the_frame() {
    let mut sc = Scenario::with_arm(ArmSection::at(DOOR_Q0));
    sc.door.initial_angle = 0.5;
    sc.door.spring = 10.0;
    sc.door.damping = 0.5;
    let mut w = world(&sc);
    let mut min = f64::MAX;
    for _ in 0..5000 {
        w.step(&ArmCommand::default(), &[0.0; 4], DT).unwrap();
        min = min.min(w.ground_truth().door_angle);
    }
    assert_eq!(min, 0.0, "stops at the frame, never beyond");
    assert_eq!(w.ground_truth().door_angle, 0.0);
    assert_eq!(w.ground_truth().door_rate, 0.0);
}

#[test]
fn handle_geometry_of_the_shipped_door() {
    let mut sc = Scenario::door();
    let w = world(&sc);
    let h = w.door().handle_position();
    let expect = [1.96, 0.07, 0.95];
    for a in 0..3 {
        assert!((h[a] - expect[a]).abs() < 1e-12, "{h:?}");
    }
    // Opened by 90 degrees (counter-clockwise): the leaf points along -x, the
    // handle's standoff along -y.
    sc.door.initial_angle = std::f64::consts::FRAC_PI_2;
    let w = world(&sc);
    let h = w.door().handle_position();
    let expect = [2.02 - 0.83, -0.76 - 0.06, 0.95];
    for a in 0..3 {
        assert!((h[a] - expect[a]).abs() < 1e-12, "{h:?}");
    }
}

#[test]
fn grasp_fails_visibly_when_too_far_and_succeeds_near() {
    let sc = Scenario::door();
    let mut w = world(&sc);
    let p = w.ground_truth().ee_pose.translation.vector;
    let h = w.door().handle_position();
    let dist = ((p[0] - h[0]).powi(2) + (p[1] - h[1]).powi(2) + (p[2] - h[2]).powi(2)).sqrt();
    match w.grasp() {
        Err(GraspError::TooFar {
            distance,
            tolerance,
        }) => {
            assert!((distance - dist).abs() < 1e-12);
            assert_eq!(tolerance, 0.03);
        }
        other => panic!("expected TooFar, got {other:?}"),
    }
    let msg = w.grasp().unwrap_err().to_string();
    assert!(
        msg.contains("from the handle") && msg.contains("tolerance"),
        "{msg}"
    );
    assert!(!w.ground_truth().grasped);
    assert_eq!(w.release(), Err(ReleaseError::NotGrasped));

    // 2 cm off the handle: within the 3 cm tolerance.
    let mut sc = handle_at_tcp();
    sc.door.handle_height += 0.02;
    let mut w = world(&sc);
    let d = w.grasp().expect("within tolerance");
    assert!((d - 0.02).abs() < 1e-9);
    assert!(w.ground_truth().grasped);
    assert_eq!(w.grasp(), Err(GraspError::AlreadyGrasped));
    assert_eq!(w.release(), Ok(()));
    assert!(!w.ground_truth().grasped);

    // 4 cm: too far.
    let mut sc = handle_at_tcp();
    sc.door.handle_height += 0.04;
    let mut w = world(&sc);
    assert!(matches!(w.grasp(), Err(GraspError::TooFar { .. })));
}

#[test]
fn the_coupling_force_turns_the_door_and_loads_the_arm() {
    // Without the catch (its break-away is tested below): the pull's 20 N would just
    // balance it.
    let mut sc = handle_at_tcp();
    sc.door = sc.door.plain();
    let mut w = world(&sc);
    w.grasp().unwrap();
    let mut max_angle = 0.0f64;
    for k in 0..600 {
        let mut c = ArmCommand::default();
        // Pull the TCP towards the robot (-x) with J^T F, ramped within the rate limit.
        let f = -(k as f64 * 0.2).min(20.0);
        let j = w.data().jacobian;
        for i in 0..7 {
            c.tau[i] = j[(0, 3 + i)] * f;
        }
        // Grasp point at the step's start, where the step evaluates the force.
        let (pa, _) = w.door().attachment().unwrap();
        w.step(&c, &[0.0; 4], DT).unwrap();
        let gt = w.ground_truth();
        max_angle = max_angle.max(gt.door_angle);
        // The hinge torque is the moment of the force the arm exerts on the door plus the
        // vertical torque the hand exerts on the handle.
        let hinge = sc.door.hinge;
        let f_door = [-gt.contact_wrench[0], -gt.contact_wrench[1]];
        let tz =
            (pa[0] - hinge[0]) * f_door[1] - (pa[1] - hinge[1]) * f_door[0] - gt.contact_wrench[5];
        // contact_wrench is the force of the step's start, the one applied.
        assert!(
            (w.door().last_torque() - sc.door.opening_sign * tz).abs() < 1e-9 * (1.0 + tz.abs())
        );
    }
    assert!(max_angle > 0.02, "pulling opens the door: {max_angle}");
    let f = w.ground_truth().contact_wrench;
    assert!(
        f[0] > 1.0,
        "the door resists the pull: force on the arm {f:?}"
    );
    assert!(w
        .arm_status()
        .tau_ext_hat_filtered
        .iter()
        .any(|t| t.abs() > 0.1));
    w.release().unwrap();
    assert_eq!(w.ground_truth().contact_wrench, [0.0; 6]);
}

/// The closed door breaks away from its catch at the catch torque plus the closer's preload
/// plus the hinge friction, not below (issue 13: a real closet door's latch).
#[test]
fn the_closed_door_breaks_away_from_its_catch_only_above_its_holding_torque() {
    use sim::world::door::Door;
    let p = Scenario::door().door;
    let hold = p.catch_torque + p.closer_preload + p.friction;
    assert!(
        (10.0..=20.0).contains(&(p.catch_torque / 0.83)),
        "break-away at the handle {} N",
        p.catch_torque / 0.83
    );
    // 2 % below the holding torque for 2 s: the door stays shut.
    let mut d = Door::new(p);
    for _ in 0..2000 {
        d.step(0.98 * hold, DT);
    }
    assert_eq!(d.angle(), 0.0, "held by the catch");
    // A slow ramp: the door starts to move where the ramp crosses the holding torque.
    let mut d = Door::new(p);
    let mut tau = 0.0;
    let mut broke_at = None;
    for _ in 0..20_000 {
        tau += 1e-3; // 1 N m/s
        d.step(tau, DT);
        if d.angle() > 0.0 {
            broke_at = Some(tau);
            break;
        }
    }
    let broke_at = broke_at.expect("the ramp opens the door");
    assert!(
        (broke_at - hold).abs() < 0.01,
        "broke away at {broke_at:.3} N m, holding torque {hold:.3} N m"
    );
    // Past the catch's range only the closer and the friction resist.
    assert_eq!(p.closing_torque(p.catch_angle * 1.01), {
        p.closer_preload + p.spring * (p.catch_angle * 1.01 - p.spring_rest_angle)
    });
}

/// Coulomb friction: a spinning door without spring or damping decelerates at
/// friction / inertia and then stays where it stopped (stiction).
#[test]
fn hinge_friction_decelerates_at_a_constant_rate_then_sticks() {
    use sim::world::door::Door;
    let mut p = Scenario::door().door.plain();
    p.spring = 0.0;
    p.damping = 0.0;
    p.friction = 2.0;
    p.initial_angle = 0.5;
    let mut d = Door::new(p);
    // Spin it up with one impulse of 0.81 N m s (0.2 rad/s).
    d.step(0.2 * p.inertia / DT, DT);
    let w0 = d.rate();
    let expect_stop_s = w0 / (p.friction / p.inertia);
    let mut t = 0.0;
    while d.rate() > 0.0 && t < 10.0 {
        d.step(0.0, DT);
        t += DT;
    }
    assert!(
        (t - expect_stop_s).abs() < 2.0 * DT,
        "stopped after {t:.3} s, expected {expect_stop_s:.3} s"
    );
    let a = d.angle();
    // A torque below the friction does not move it.
    for _ in 0..1000 {
        d.step(0.9 * p.friction, DT);
    }
    assert_eq!(d.angle(), a, "sticks under a torque below the friction");
    assert_eq!(d.rate(), 0.0);
}

/// The hand holds the handle (issue 13: it is not a ball joint): twisting the hand about the
/// vertical turns the door, and the door twists back on the hand; with the rotational
/// coupling off (a ball joint) the same twist leaves the door shut.
#[test]
fn the_grasp_transmits_torque_as_well_as_force() {
    let twist = |rot_stiffness: f64, rot_damping: f64| {
        let mut sc = handle_at_tcp();
        sc.door = sc.door.plain();
        sc.grasp.rot_stiffness = rot_stiffness;
        sc.grasp.rot_damping = rot_damping;
        let mut w = world(&sc);
        w.grasp().unwrap();
        let mut t_max = 0.0f64;
        for k in 0..500 {
            // At DOOR_Q0 the hand points down: joint 7 turns it about the world vertical
            // (its axis points down, so a negative torque turns it counter-clockwise seen
            // from above: the door's opening sense).
            let mut c = ArmCommand::default();
            c.tau[6] = -(k as f64 * 0.01).min(2.0);
            w.step(&c, &[0.0; 4], DT).unwrap();
            t_max = t_max.max(w.ground_truth().contact_wrench[5].abs());
        }
        (w.ground_truth().door_angle, t_max)
    };
    let (held, t_held) = twist(20.0, 0.5);
    let (ball, t_ball) = twist(0.0, 0.0);
    eprintln!(
        "hand twist 2 N m: door {held:.4} rad (torque on the hand up to {t_held:.2} N m); \
         ball joint: door {ball:.2e} rad ({t_ball:.1e} N m)"
    );
    assert!(
        t_held > 0.5,
        "the handle twists back on the hand: {t_held} N m"
    );
    assert!(
        held.abs() > 10.0 * ball.abs().max(1e-6),
        "held {held} vs ball joint {ball}"
    );
    assert_eq!(t_ball, 0.0);
}
