//! Limits (property tests): no arm command exceeds tau_max or the torque-rate limit, no
//! base command the velocity or acceleration limits, over random states and targets;
//! the admittance, mecanum kinematics and odometry.
use controller::base::*;
use controller::limits::*;
use controller::wbc::{Matrix6x3, Matrix6x7, Vector7};
use nalgebra::{Vector3, Vector4};
use proptest::prelude::*;

fn v7(a: [f64; 7]) -> Vector7 {
    Vector7::from(a)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn arm_limits_hold(prev in prop::array::uniform7(-87.0f64..87.0),
                       des in prop::array::uniform7(-1e4f64..1e4),
                       dt in 1e-4f64..5e-3) {
        let lim = ArmLimits::default();
        let prev = v7(prev).zip_map(&lim.tau_max, |p, m| p.clamp(-m, m));
        let (out, hit_t, hit_r) = limit_arm_torque(&prev, &v7(des), &lim, dt);
        for i in 0..7 {
            prop_assert!(out[i].abs() <= lim.tau_max[i] + 1e-12);
            prop_assert!((out[i] - prev[i]).abs() <= lim.tau_rate_max * dt + 1e-9);
        }
        if !hit_t && !hit_r {
            prop_assert_eq!(out, v7(des));
        }
    }

    #[test]
    fn arm_limits_hold_over_sequences(seq in prop::collection::vec(prop::array::uniform7(-500.0f64..500.0), 1..200)) {
        let lim = ArmLimits::default();
        let dt = 1e-3;
        let mut prev = Vector7::zeros();
        for d in seq {
            let (out, _, _) = limit_arm_torque(&prev, &v7(d), &lim, dt);
            for i in 0..7 {
                prop_assert!(out[i].abs() <= lim.tau_max[i] + 1e-12);
                prop_assert!((out[i] - prev[i]).abs() <= 1.0 + 1e-9, "1 Nm per 1 ms tick");
            }
            prev = out;
        }
    }

    #[test]
    fn base_limits_hold_over_random_admittance_runs(
        forces in prop::collection::vec((-2000.0f64..2000.0, -2000.0f64..2000.0, -500.0f64..500.0), 1..300),
        yaw0 in -3.2f64..3.2, yaw_rate in -1.0f64..1.0, dt in 5e-4f64..2e-3)
    {
        let cfg = AdmittanceConfig::default();
        let lim = BaseLimits::default();
        let mut adm = BaseAdmittance::new();
        let mut prev: Vector3<f64> = Vector3::zeros();
        let mut yaw = yaw0;
        for (fx, fy, tz) in forces {
            let c = adm.step(&cfg, &lim, &Vector3::new(fx, fy, tz), &Vector3::zeros(), yaw, dt);
            let v = c.v_base;
            prop_assert!((v.x * v.x + v.y * v.y).sqrt() <= lim.v_max + 1e-12);
            prop_assert!(v.z.abs() <= lim.w_max + 1e-12);
            let dl = ((v.x - prev.x).powi(2) + (v.y - prev.y).powi(2)).sqrt();
            prop_assert!(dl <= lim.a_max * dt + 1e-12);
            prop_assert!((v.z - prev.z).abs() <= lim.alpha_max * dt + 1e-12);
            // World and base frame agree.
            let w = base_to_world(&v, yaw);
            prop_assert!((w - c.v_world).norm() < 1e-12);
            prev = v;
            yaw += yaw_rate * dt;
        }
    }
}

#[test]
fn admittance_reaches_force_over_damping() {
    // Small force: steady state qd = tau / D_v, below the limits.
    let cfg = AdmittanceConfig::default();
    let lim = BaseLimits::default();
    let mut adm = BaseAdmittance::new();
    let f = Vector3::new(64.0, -32.0, 5.12); // -> 0.5, -0.25 m/s, 0.2 rad/s
    let mut c = BaseCommand::default();
    for _ in 0..20000 {
        c = adm.step(&cfg, &lim, &f, &Vector3::zeros(), 0.0, 1e-3);
    }
    let want = Vector3::new(0.5, -0.25, 0.2);
    assert!((c.v_world - want).norm() < 1e-6, "{:?}", c.v_world);
    assert!(!c.velocity_limited && !c.acceleration_limited);
    // Rotated base: same world velocity, base-frame command rotated.
    let yaw = 0.7;
    let mut adm = BaseAdmittance::new();
    for _ in 0..20000 {
        c = adm.step(&cfg, &lim, &f, &Vector3::zeros(), yaw, 1e-3);
    }
    assert!((c.v_world - want).norm() < 1e-6);
    assert!((c.v_base - world_to_base(&want, yaw)).norm() < 1e-6);
}

#[test]
fn admittance_time_constant_matches_m_over_d() {
    // First-order response: after t = M/D (0.3125 s), 1 - 1/e of the final value.
    let cfg = AdmittanceConfig::default();
    let lim = BaseLimits {
        a_max: 1e9,
        alpha_max: 1e9,
        ..BaseLimits::default()
    };
    let mut adm = BaseAdmittance::new();
    let dt = 1e-5;
    let n = (40.0 / 128.0 / dt) as usize;
    let mut c = BaseCommand::default();
    for _ in 0..n {
        c = adm.step(
            &cfg,
            &lim,
            &Vector3::new(64.0, 0.0, 0.0),
            &Vector3::zeros(),
            0.0,
            dt,
        );
    }
    let want = 0.5 * (1.0 - (-1.0f64).exp());
    assert!(
        (c.v_world.x - want).abs() < 1e-4,
        "{} vs {want}",
        c.v_world.x
    );
}

#[test]
fn mecanum_inverse_and_forward_kinematics_round_trip() {
    let g = MecanumGeometry::default();
    for v in [
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(0.0, 1.0, 0.0),
        Vector3::new(0.0, 0.0, 1.0),
        Vector3::new(0.3, -0.7, 0.4),
    ] {
        let w = wheel_speeds(&g, &v);
        assert!((base_twist(&g, &w) - v).norm() < 1e-12);
    }
    // Forward: all wheels forward at 1/r rad/s -> 1 m/s.
    let w = wheel_speeds(&g, &Vector3::new(1.0, 0.0, 0.0));
    assert!((w - Vector4::repeat(1.0 / 0.12)).norm() < 1e-12);
    // Left strafe: FL and RR backwards, FR and RL forwards.
    let w = wheel_speeds(&g, &Vector3::new(0.0, 1.0, 0.0));
    assert!(w[0] < 0.0 && w[1] > 0.0 && w[2] > 0.0 && w[3] < 0.0);
    // Counter-clockwise turn: left wheels back, right wheels forward, |w| = (lx+ly)/r.
    let w = wheel_speeds(&g, &Vector3::new(0.0, 0.0, 1.0));
    let m = (0.2225 + 0.2045) / 0.12;
    assert!((w - Vector4::new(-m, m, -m, m)).norm() < 1e-12);
}

#[test]
fn odometry_integrates_straight_lines_and_circles() {
    let g = MecanumGeometry::default();
    let mut o = Odometry::new(Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2));
    for _ in 0..1000 {
        o.integrate_wheels(&g, &wheel_speeds(&g, &Vector3::new(1.0, 0.0, 0.0)), 1e-3);
    }
    assert!((o.pose - Vector3::new(0.0, 1.0, std::f64::consts::FRAC_PI_2)).norm() < 1e-9);
    // Circle of radius 0.5 (v = 0.5, w = 1): after 2 pi seconds, back at the start.
    let mut o = Odometry::default();
    let n = 6283;
    let dt = 2.0 * std::f64::consts::PI / n as f64;
    for _ in 0..n {
        o.integrate(&Vector3::new(0.5, 0.0, 1.0), dt);
    }
    assert!(
        (o.pose.x).abs() < 1e-9 && (o.pose.y).abs() < 1e-9,
        "{:?}",
        o.pose
    );
    // Quarter circle: at (0.5, 0.5).
    let mut o = Odometry::default();
    o.integrate(&Vector3::new(0.5, 0.0, 1.0), std::f64::consts::FRAC_PI_2);
    assert!((o.pose - Vector3::new(0.5, 0.5, std::f64::consts::FRAC_PI_2)).norm() < 1e-12);
}

#[test]
fn external_wrench_maps_through_jv_and_gain_zero_disables() {
    // J_r = [I6 | 0] -> F_ext = first six tau_ext entries; J_v = x, y columns.
    let mut jr = Matrix6x7::zeros();
    for i in 0..6 {
        jr[(i, i)] = 1.0;
    }
    let mut jv = Matrix6x3::zeros();
    jv[(0, 0)] = 1.0;
    jv[(1, 1)] = 1.0;
    jv[(5, 2)] = 1.0;
    let tau_ext = Vector7::from([10.0, -5.0, 3.0, 0.0, 0.0, 2.0, 0.0]);
    let t = external_base_torque(&jv, &jr, &tau_ext, 0.0, 1.0);
    assert!((t - Vector3::new(10.0, -5.0, 2.0)).norm() < 1e-12);
    let t = external_base_torque(&jv, &jr, &tau_ext, 0.0, 0.5);
    assert!((t - Vector3::new(5.0, -2.5, 1.0)).norm() < 1e-12);
    assert_eq!(
        external_base_torque(&jv, &jr, &tau_ext, 0.0, 0.0),
        Vector3::zeros()
    );
}

#[test]
fn non_finite_desired_ramps_to_zero() {
    let lim = ArmLimits::default();
    let prev = Vector7::repeat(5.0);
    let (out, _, hit_r) = limit_arm_torque(&prev, &Vector7::repeat(f64::NAN), &lim, 1e-3);
    assert!(hit_r);
    assert_eq!(out, Vector7::repeat(4.0));
}
