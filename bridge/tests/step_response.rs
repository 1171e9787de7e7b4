//! The impedance's step response in the sim (issue 13, item B): the controller alone on the
//! sim's world ([`controller_rig`]) in Manipulation (base held by its weights), at the door
//! scenario's start pose. Realised stiffness and damping ratio against Table III's K_tra =
//! 600 N/m, K_rot = 30 Nm/rad, xi = 0.7 (the demo configuration's values), within 10 %.
//!
//! - Stiffness, statically: a known push at the TCP from the world (`[push]`, force or
//!   torque through the angular rows of the Jacobian), its steady TCP displacement
//!   (mean of the last 0.5 s of 3 s under load against the mean of the 0.5 s before it):
//!   K = F / dx. Along world z and about world x: the base's J_v has no vz, wx, wy rows, so
//!   there the static stiffness is K itself. (Along x or y it is not: in Manipulation the
//!   arm alone realises Lambda^-1 F_c, the whole-body acceleration, while the push acts on
//!   the arm's own Lambda_r, so at rest K e = Lambda Lambda_r^-1 F and the arm is stiffer
//!   than K along the directions the base could move; printed, not checked.)
//! - Damping ratio, from a step of the target along one decoupled mode: the closed loop is
//!   Lambda xdd + D xd + K x = 0, which the double diagonalization (Lambda = Q Q^T,
//!   K = Q K0 Q^T) decouples in z = Q^T e, mode i moving along column i of Q^-T. The step
//!   is the translational mode's column scaled to 1.5 cm (resp. the rotational mode's to
//!   2.5 deg), so one mode moves; its overshoot OS gives xi = -ln OS / sqrt(pi^2 + ln^2 OS),
//!   its first peak time t_p the natural frequency w_n = pi / (t_p sqrt(1 - xi^2)), against
//!   sqrt(k0_i) (printed).
//!
//! The sim's viscous joint friction (0.1 Nm s/rad on joints 1-4, 0.05 on 5-7), which the
//! controller does not know of, adds damping: on the rotational mode (Lambda's rotational
//! inertia is about 0.005 kg m^2, D about 0.55 Nm s/rad) about 0.06 of damping ratio. The
//! damping-ratio check runs without it (the controller's own damping); the runs with it are
//! printed.
//!
//! Measured (`cargo test --release -p bridge --test step_response -- --nocapture`):
//!
//! | figure | this code | orientation error of 957c9ca (vector part) |
//! |---|---|---|
//! | K_tra along z, 10 N | 600.0 N/m (16.667 mm) | 600.0 N/m |
//! | K_rot about x, 0.5 Nm | 29.98 Nm/rad (16.68 mrad) | 14.99 Nm/rad (33.36 mrad): fails |
//! | xi, translational mode, 15 mm step | 0.703 (overshoot 4.46 %) | 0.725 (3.67 %) |
//! | xi, rotational mode, 2.5 deg step | 0.720 (overshoot 3.85 %) | no overshoot (xi >= 1): fails |
//! | w_n / sqrt(k0), translational, rotational | 11.36 / 11.29, 78.0 / 76.0 rad/s | |
//! | with the joints' friction: xi translational, rotational | 0.714, 0.780 | |
//! | along x, 10 N (not checked) | 753 N/m (13.28 mm) | |
//!
//! (The old figures: this file run with `controller/src/impedance.rs` of 957c9ca.) The
//! vector part's small-angle stiffness is K_rot / 2, so the 0.5 Nm turn the hand twice as
//! far, and the damping designed for 30 Nm/rad gives xi = 0.7 sqrt(2) = 0.99 on 15.
mod controller_rig;
use controller::damping::double_diagonalization;
use controller::impedance::{pose_error, stiffness};
use controller::modes::Mode;
use controller_rig::*;
use nalgebra::{Isometry3, UnitQuaternion, Vector6};
use sim::scenario::Scenario;
use sim::world::PushParams;

const SETTLE_S: f64 = 1.0;
const LOAD_S: f64 = 3.0;

fn rig(push: PushParams, friction: bool) -> ControllerRig {
    let mut p = Scenario::door().world();
    p.push = push;
    if !friction {
        p.arm.friction = [0.0; 7];
    }
    ControllerRig::new(Mode::Manipulation, config(Mode::Manipulation), &p)
}

/// Mean TCP pose deviation (translation, rotation vector; world) from `hold` over [a, b) s.
struct Mean {
    sum: Vector6<f64>,
    n: usize,
}

fn deviation(pose: &Isometry3<f64>, hold: &Isometry3<f64>) -> Vector6<f64> {
    let mut d = Vector6::zeros();
    d.fixed_rows_mut::<3>(0)
        .copy_from(&(pose.translation.vector - hold.translation.vector));
    d.fixed_rows_mut::<3>(3)
        .copy_from(&(pose.rotation * hold.rotation.inverse()).scaled_axis());
    d
}

/// The static displacement under a push of `force` (N) and `torque` (Nm), world frame.
fn static_displacement(force: [f64; 3], torque: [f64; 3]) -> Vector6<f64> {
    let mut r = rig(
        PushParams {
            force,
            torque,
            start_s: SETTLE_S,
            duration_s: f64::INFINITY,
        },
        true,
    );
    let hold = r.tcp();
    let (mut before, mut after) = (
        Mean {
            sum: Vector6::zeros(),
            n: 0,
        },
        Mean {
            sum: Vector6::zeros(),
            n: 0,
        },
    );
    for k in 0..((SETTLE_S + LOAD_S) / DT) as usize {
        let t = k as f64 * DT;
        r.tick(&hold, &Vector6::zeros());
        let d = deviation(&r.tcp(), &hold);
        if (SETTLE_S - 0.5..SETTLE_S).contains(&t) {
            before.sum += d;
            before.n += 1;
        }
        if t >= SETTLE_S + LOAD_S - 0.5 {
            after.sum += d;
            after.n += 1;
        }
    }
    assert!(r.world.arm().reflex_reason().is_none());
    after.sum / after.n as f64 - before.sum / before.n as f64
}

struct Step {
    xi: f64,
    w_n: f64,
    w_design: f64,
    other_modes: f64,
}

/// A step of the target along the mode of (Lambda, K) whose Q^-T column is most
/// translational (`rotational` false) or most rotational, scaled to `size` (m or rad).
fn step(rotational: bool, size: f64, friction: bool) -> Step {
    let mut r = rig(PushParams::default(), friction);
    let hold = r.tcp();
    for _ in 0..(SETTLE_S / DT) as usize {
        r.tick(&hold, &Vector6::zeros());
    }
    let cfg = *r.controller.config();
    let k = stiffness(&cfg.k_tra, &cfg.k_rot);
    let design =
        double_diagonalization(&r.controller.workspace().lambda, &k, &cfg.xi).expect("design");
    let q_inv_t = design.q.transpose().try_inverse().expect("Q invertible");
    // The mode whose column is most translational (rotational), by the share of its norm.
    let share = |c: usize| {
        let col = q_inv_t.column(c);
        let part = if rotational {
            col.fixed_rows::<3>(3).norm()
        } else {
            col.fixed_rows::<3>(0).norm()
        };
        part / col.norm()
    };
    let i = (0..6)
        .max_by(|&a, &b| share(a).partial_cmp(&share(b)).unwrap())
        .unwrap();
    let col = q_inv_t.column(i).into_owned();
    let scale = if rotational {
        size / col.fixed_rows::<3>(3).norm()
    } else {
        size / col.fixed_rows::<3>(0).norm()
    };
    let delta = col * scale;
    let mut target = hold;
    target.translation.vector += delta.fixed_rows::<3>(0);
    target.rotation =
        UnitQuaternion::from_scaled_axis(delta.fixed_rows::<3>(3).into_owned()) * hold.rotation;
    // z = Q^T e starts at -scale e_i.
    let (mut peak, mut t_peak, mut other) = (f64::NEG_INFINITY, 0.0, 0.0f64);
    for k in 0..(2.0 / DT) as usize {
        r.tick(&target, &Vector6::zeros());
        let e = pose_error(&r.tcp(), &target);
        let z = design.q.transpose() * e / scale;
        if z[i] > peak {
            peak = z[i];
            t_peak = (k + 1) as f64 * DT;
        }
        for j in (0..6).filter(|&j| j != i) {
            other = other.max(z[j].abs());
        }
    }
    assert!(r.world.arm().reflex_reason().is_none());
    assert!(peak > 0.0, "no overshoot: peak {peak}");
    let ln = peak.ln();
    let xi = -ln / (core::f64::consts::PI.powi(2) + ln * ln).sqrt();
    let w_n = core::f64::consts::PI / (t_peak * (1.0 - xi * xi).sqrt());
    println!(
        "{} step{} along mode {i} (translation {:.1} mm, rotation {:.2} deg): overshoot {:.2} %, \
         peak at {:.0} ms: xi {xi:.3}, w_n {w_n:.1} rad/s (design sqrt(k0) {:.1}); other modes \
         reached {:.1} % of the step",
        if rotational {
            "rotational"
        } else {
            "translational"
        },
        if friction {
            " with the joints' friction"
        } else {
            ""
        },
        delta.fixed_rows::<3>(0).norm() * 1e3,
        delta.fixed_rows::<3>(3).norm().to_degrees(),
        peak * 100.0,
        t_peak * 1e3,
        design.k0[i].sqrt(),
        other * 100.0
    );
    Step {
        xi,
        w_n,
        w_design: design.k0[i].sqrt(),
        other_modes: other,
    }
}

fn within(what: &str, measured: f64, expected: f64) {
    let rel = (measured - expected).abs() / expected;
    println!(
        "{what}: measured {measured:.3}, Table III {expected:.3} ({:+.1} %)",
        100.0 * (measured / expected - 1.0)
    );
    assert!(rel <= 0.10, "{what}: {measured:.3} against {expected:.3}");
}

#[test]
fn the_static_stiffness_is_table_iii_s() {
    let cfg = config(Mode::Manipulation);
    let f = 10.0;
    let d = static_displacement([0.0, 0.0, f], [0.0; 3]);
    println!(
        "push {f} N along z: displacement {:?} mm",
        (d.fixed_rows::<3>(0) * 1e3).as_slice()
    );
    within("K_tra along z (N/m)", f / d[2], cfg.k_tra[2]);
    let tq = 0.5;
    let d = static_displacement([0.0; 3], [tq, 0.0, 0.0]);
    println!(
        "torque {tq} Nm about x: rotation {:?} mrad",
        (d.fixed_rows::<3>(3) * 1e3).as_slice()
    );
    within("K_rot about x (Nm/rad)", tq / d[3], cfg.k_rot[0]);
    // Along x (not checked, see the module documentation).
    let d = static_displacement([f, 0.0, 0.0], [0.0; 3]);
    println!(
        "push {f} N along x: displacement {:?} mm: {:.0} N/m (not checked)",
        (d.fixed_rows::<3>(0) * 1e3).as_slice(),
        f / d[0]
    );
}

#[test]
fn the_step_response_has_table_iii_s_damping_ratio() {
    let cfg = config(Mode::Manipulation);
    let t = step(false, 0.015, false);
    within("xi, translational mode", t.xi, cfg.xi[0]);
    let r = step(true, 2.5f64.to_radians(), false);
    within("xi, rotational mode", r.xi, cfg.xi[3]);
    // With the scenario's viscous joint friction (0.1 / 0.05 Nm s/rad), which the
    // controller does not know of: printed, not checked (see the module documentation).
    step(false, 0.015, true);
    step(true, 2.5f64.to_radians(), true);
    for (what, s) in [("translational", &t), ("rotational", &r)] {
        println!(
            "{what}: w_n {:.2} rad/s against sqrt(k0) {:.2} ({:+.1} %)",
            s.w_n,
            s.w_design,
            100.0 * (s.w_n / s.w_design - 1.0)
        );
        assert!(
            s.other_modes < 0.2,
            "{what}: the step moved other modes by {:.0} %",
            s.other_modes * 100.0
        );
    }
}
