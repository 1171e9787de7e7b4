//! The base: wheel lag and acceleration limit, mecanum forward kinematics of
//! the pure patterns, pose integration, encoders, seeded noise and slip, and
//! the ripple's scaling with the wheel speed (none at standstill).

use controller::base::{base_twist, wheel_speeds, MecanumGeometry};
use nalgebra::{Vector3, Vector4};
use sim::world::base::{Base, BasePose, Mecanum, WheelParams};
use sim::world::rng::Rng;

const DT: f64 = 1e-3;

fn ideal() -> WheelParams {
    WheelParams {
        time_constant: 0.0,
        accel_limit: 1e9,
        ..WheelParams::default()
    }
}

fn run(base: &mut Base, cmd: [f64; 4], secs: f64) {
    for _ in 0..(secs / DT).round() as usize {
        base.step(&cmd, DT);
    }
}

#[test]
fn lag_has_the_configured_time_constant() {
    for tau in [0.05, 0.02, 0.2] {
        let p = WheelParams {
            time_constant: tau,
            accel_limit: 1e9,
            ..WheelParams::default()
        };
        let mut b = Base::new(p, Mecanum::default(), BasePose::default(), 0);
        let mut t63 = None;
        for k in 1..=2000 {
            b.step(&[10.0; 4], DT);
            let w = b.wheel_velocities()[0];
            // The discrete response is exactly the continuous one at the samples.
            let t = k as f64 * DT;
            assert!((w - 10.0 * (1.0 - (-t / tau).exp())).abs() < 1e-9);
            if t63.is_none() && w >= 10.0 * (1.0 - (-1.0f64).exp()) - 1e-12 {
                t63 = Some(t);
            }
        }
        let t63 = t63.unwrap();
        assert!(
            (t63 - tau).abs() <= DT,
            "63% at {t63} s, time constant {tau} s"
        );
    }
}

#[test]
fn acceleration_limit_caps_the_ramp() {
    let p = WheelParams {
        time_constant: 0.05,
        accel_limit: 20.0,
        ..WheelParams::default()
    };
    let mut b = Base::new(p, Mecanum::default(), BasePose::default(), 0);
    run(&mut b, [10.0, -10.0, 10.0, -10.0], 0.1);
    // The lag alone would ask for 200 rad/s^2 at first: the limit holds it at 20.
    let w = b.wheel_velocities();
    assert!(
        (w[0] - 2.0).abs() < 1e-9 && (w[1] + 2.0).abs() < 1e-9,
        "{w:?}"
    );
}

#[test]
fn pure_forward_sideways_and_rotation_patterns() {
    let m = Mecanum::default();
    let (r, l) = (m.radius, m.lx + m.ly);
    // Forward: all wheels +5 rad/s for 1 s -> x = r * 5.
    let mut b = Base::new(ideal(), m, BasePose::default(), 0);
    run(&mut b, [5.0; 4], 1.0);
    let p = b.pose();
    assert!(
        (p.x - r * 5.0).abs() < 1e-9 && p.y.abs() < 1e-12 && p.yaw.abs() < 1e-12,
        "{p:?}"
    );
    // Sideways to the left: (-, +, +, -).
    let mut b = Base::new(ideal(), m, BasePose::default(), 0);
    run(&mut b, [-5.0, 5.0, 5.0, -5.0], 1.0);
    let p = b.pose();
    assert!(
        p.x.abs() < 1e-12 && (p.y - r * 5.0).abs() < 1e-9 && p.yaw.abs() < 1e-12,
        "{p:?}"
    );
    // Counter-clockwise on the spot: (-, +, -, +).
    let mut b = Base::new(ideal(), m, BasePose::default(), 0);
    run(&mut b, [-5.0, 5.0, -5.0, 5.0], 1.0);
    let p = b.pose();
    assert!(p.x.abs() < 1e-12 && p.y.abs() < 1e-12, "{p:?}");
    assert!((p.yaw - r * 5.0 / l).abs() < 1e-9, "{p:?}");
}

#[test]
fn forward_is_along_the_heading() {
    let start = BasePose {
        x: 1.0,
        y: 2.0,
        yaw: std::f64::consts::FRAC_PI_2,
    };
    let mut b = Base::new(ideal(), Mecanum::default(), start, 0);
    run(&mut b, [5.0; 4], 1.0);
    let p = b.pose();
    assert!(
        (p.x - 1.0).abs() < 1e-9 && (p.y - 2.6).abs() < 1e-9,
        "{p:?}"
    );
    let v = b.velocity_world();
    assert!(v[0].abs() < 1e-12 && (v[1] - 0.6).abs() < 1e-12);
}

#[test]
fn constant_twist_drives_an_exact_circle() {
    let m = Mecanum::default();
    let (v, wz) = (0.5, 0.8);
    let w = m.inverse(&[v, 0.0, wz]);
    let mut b = Base::new(ideal(), m, BasePose::default(), 0);
    let t = 3.0;
    run(&mut b, w, t);
    let p = b.pose();
    let (xe, ye) = (v / wz * (wz * t).sin(), v / wz * (1.0 - (wz * t).cos()));
    assert!(
        (p.x - xe).abs() < 1e-6 && (p.y - ye).abs() < 1e-6,
        "{p:?} vs ({xe}, {ye})"
    );
    assert!((p.yaw - wz * t).abs() < 1e-9);
}

#[test]
fn kinematics_agree_with_the_controllers_independent_implementation() {
    let m = Mecanum::default();
    let g = MecanumGeometry::default();
    assert_eq!((m.radius, m.lx, m.ly), (g.wheel_radius, g.lx, g.ly));
    let mut rng = Rng::seed_from_u64(3);
    for _ in 0..100 {
        let w = [
            rng.normal() * 5.0,
            rng.normal() * 5.0,
            rng.normal() * 5.0,
            rng.normal() * 5.0,
        ];
        let ours = m.forward(&w);
        let theirs = base_twist(&g, &Vector4::new(w[0], w[1], w[2], w[3]));
        for k in 0..3 {
            assert!((ours[k] - theirs[k]).abs() < 1e-12);
        }
        let t = [rng.normal(), rng.normal(), rng.normal()];
        let ours = m.inverse(&t);
        let theirs = wheel_speeds(&g, &Vector3::new(t[0], t[1], t[2]));
        for k in 0..4 {
            assert!((ours[k] - theirs[k]).abs() < 1e-12);
        }
    }
}

#[test]
fn encoders_quantize_the_wheel_angle() {
    let p = WheelParams {
        counts_per_rev: 1000,
        ..ideal()
    };
    let mut b = Base::new(p, Mecanum::default(), BasePose::default(), 0);
    // One revolution in 1 s, backwards on the right side.
    let w = std::f64::consts::TAU;
    run(&mut b, [w, -w, w, w], 1.0);
    let c = b.encoder_counts();
    assert!(
        (c[0] - 1000).abs() <= 1 && (c[1] + 1000).abs() <= 1,
        "{c:?}"
    );
    let a = b.wheel_angles();
    for i in 0..4 {
        assert_eq!(c[i], (a[i] * 1000.0 / std::f64::consts::TAU).floor() as i64);
    }
}

#[test]
fn noise_and_slip_are_seeded_and_sized_as_configured() {
    let p = WheelParams {
        velocity_noise_std: 0.2,
        velocity_noise_tau: 0.0,
        slip_mean: 0.1,
        slip_std: 0.02,
        ..ideal()
    };
    let go = |seed| {
        let mut b = Base::new(p, Mecanum::default(), BasePose::default(), seed);
        let (mut s, mut s2, mut n) = (0.0, 0.0, 0.0);
        for _ in 0..5000 {
            b.step(&[5.0; 4], DT);
            let e = b.wheel_velocities()[2] - b.wheel_velocities_ideal()[2];
            s += e;
            s2 += e * e;
            n += 1.0;
        }
        (
            b.pose(),
            b.encoder_counts(),
            s / n,
            (s2 / n - (s / n) * (s / n)).sqrt(),
        )
    };
    let (p1, c1, mean, std) = go(9);
    let (p2, c2, _, _) = go(9);
    let (p3, _, _, _) = go(10);
    assert_eq!((p1, c1), (p2, c2), "same seed, same run");
    assert_ne!(p1, p3, "another seed, another run");
    assert!(
        mean.abs() < 0.02 && (std - 0.2).abs() < 0.01,
        "ripple mean {mean}, std {std}"
    );
    // Slip: the ground sees 10 % less than the wheels: 5 s x 0.6 m/s x 0.9.
    assert!((p1.x - 2.7).abs() < 0.02, "distance with slip {}", p1.x);
    // The encoders do not see the slip: they count the full 3 m of rim travel.
    let rim = c1[0] as f64 / p.counts_per_rev as f64 * std::f64::consts::TAU * 0.12;
    assert!((rim - 3.0).abs() < 0.02, "encoder distance {rim}");
}

#[test]
fn non_finite_wheel_commands_are_zero() {
    let mut b = Base::new(ideal(), Mecanum::default(), BasePose::default(), 0);
    run(&mut b, [f64::NAN, f64::INFINITY, 0.0, 0.0], 0.1);
    assert_eq!(b.pose(), BasePose::default());
}

#[test]
fn correlated_ripple_has_its_std_and_correlation_time() {
    let p = WheelParams {
        velocity_noise_std: 0.1,
        velocity_noise_tau: 0.05,
        // the wheels below turn at 1 rad/s: the full amplitude
        velocity_noise_ref_speed: 1.0,
        ..ideal()
    };
    let mut b = Base::new(p, Mecanum::default(), BasePose::default(), 5);
    let n = 400_000;
    let lag = 50; // one correlation time
    let mut e = Vec::with_capacity(n);
    for _ in 0..n {
        b.step(&[1.0; 4], DT);
        e.push(b.wheel_velocities()[1] - b.wheel_velocities_ideal()[1]);
    }
    let var = e.iter().map(|x| x * x).sum::<f64>() / n as f64;
    let cov = e.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>() / (n - lag) as f64;
    let std = var.sqrt();
    let corr = cov / var;
    assert!((std - 0.1).abs() < 0.01, "std {std}");
    // exp(-1) at one correlation time.
    assert!(
        (corr - (-1.0f64).exp()).abs() < 0.05,
        "correlation at tau {corr}"
    );
}

#[test]
fn a_correlated_ripple_moves_the_base_off_its_path_a_white_one_does_not() {
    // 10 s straight ahead at the reference speed (0.3 m/s): the ideal path ends at x = 3 m.
    let off = |tau: f64| {
        let p = WheelParams {
            velocity_noise_std: 0.05,
            velocity_noise_tau: tau,
            ..ideal()
        };
        let mut b = Base::new(p, Mecanum::default(), BasePose::default(), 8);
        let w = p.velocity_noise_ref_speed;
        let mut max = 0.0f64;
        for k in 1..=10_000 {
            b.step(&[w; 4], DT);
            let x_ideal = 0.12 * w * k as f64 * DT;
            max = max.max((b.pose().x - x_ideal).hypot(b.pose().y));
        }
        max
    };
    let (white, coloured) = (off(0.0), off(0.2));
    eprintln!("10 s at 0.3 m/s, ripple 0.05 rad/s: off the path white {white:.2e} m, tau 0.2 s {coloured:.2e} m");
    assert!(
        white < 1e-3 && coloured > 1e-3,
        "white {white} m, coloured {coloured} m"
    );
}

/// Encoder counts, measured speeds and the pose over `secs` of zero command.
fn standstill_trace(b: &mut Base, secs: f64) -> Vec<([i64; 4], [f64; 4], BasePose)> {
    (0..(secs / DT).round() as usize)
        .map(|_| {
            b.step(&[0.0; 4], DT);
            (b.encoder_counts(), b.wheel_velocities(), b.pose())
        })
        .collect()
}

#[test]
fn at_standstill_the_encoders_read_a_constant() {
    // The door scenario's ripple and slip, correlated (the kind that used to wander).
    let p = WheelParams {
        velocity_noise_std: 0.05,
        velocity_noise_tau: 0.2,
        slip_std: 0.01,
        ..WheelParams::default()
    };
    // From rest: nothing moves at all, exactly.
    let mut b = Base::new(p, Mecanum::default(), BasePose::default(), 1);
    let c0 = b.encoder_counts();
    for (c, w, pose) in standstill_trace(&mut b, 10.0) {
        assert_eq!(c, c0);
        assert_eq!(w, [0.0; 4]);
        assert_eq!(pose, BasePose::default());
    }
    // After driving and stopping (the lag decays exponentially): once the wheels have
    // settled, the counts stay put for 10 s and the angles move by less than 1e-9 rad.
    let mut b = Base::new(p, Mecanum::default(), BasePose::default(), 2);
    run(&mut b, [3.0, -2.0, 1.0, 4.0], 2.0);
    let moving = b.encoder_counts();
    run(&mut b, [0.0; 4], 2.0);
    let (c0, a0) = (b.encoder_counts(), b.wheel_angles());
    assert_ne!(c0, moving, "the wheels did turn");
    for (c, w, _) in standstill_trace(&mut b, 10.0) {
        assert_eq!(c, c0);
        assert!(w.iter().all(|w| w.abs() < 1e-12), "{w:?}");
    }
    for (a, a0) in b.wheel_angles().iter().zip(a0) {
        assert!((a - a0).abs() < 1e-9, "drift {} rad", a - a0);
    }
}

#[test]
fn the_ripple_variance_scales_with_the_wheel_speed_and_saturates() {
    // sigma(w) = 0.05 * min(|w| / 2.5, 1): the four wheels at 1/4, 1/2, 1 and 2 times the
    // reference speed (one backwards) ripple with 0.0125, 0.025, 0.05 and 0.05 rad/s.
    let p = WheelParams {
        velocity_noise_std: 0.05,
        velocity_noise_ref_speed: 2.5,
        velocity_noise_tau: 0.2,
        ..ideal()
    };
    let cmd = [0.625, -1.25, 2.5, 5.0];
    let want_std = [0.0125, 0.025, 0.05, 0.05];
    let mut b = Base::new(p, Mecanum::default(), BasePose::default(), 11);
    let n = 400_000; // 400 s: 1000 correlation times, a variance to about 4.5 % (1 sigma)
    let (mut s, mut s2) = ([0.0; 4], [0.0; 4]);
    for _ in 0..n {
        b.step(&cmd, DT);
        let w = b.wheel_velocities();
        for i in 0..4 {
            // the measured (encoder) speed about the commanded one
            let e = w[i] - cmd[i];
            s[i] += e;
            s2[i] += e * e;
        }
    }
    for i in 0..4 {
        let mean = s[i] / n as f64;
        let var = s2[i] / n as f64 - mean * mean;
        let want = want_std[i] * want_std[i];
        eprintln!(
            "wheel {i} at {} rad/s: ripple std {:.5} rad/s (want {}), mean {mean:.2e}",
            cmd[i],
            var.sqrt(),
            want_std[i]
        );
        // 15 %: over 3 sigma of the estimate; a constant amplitude would be 16x off on wheel 0.
        assert!(
            (var / want - 1.0).abs() < 0.15,
            "wheel {i}: variance {var:.3e}, want {want:.3e}"
        );
        assert!(mean.abs() < 0.3 * want_std[i], "wheel {i}: mean {mean}");
    }
}
