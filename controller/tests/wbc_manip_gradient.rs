//! The analytic manipulability gradient (through dJ/dq of the serial chain and the
//! eigenvectors of J J^T) against central differences of Manip, on the crate's model:
//! - grad_q Manip vs central differences at h = 1e-5, within the differences' own error
//!   (estimated per entry from central(h) - central(2h), plus a round-off floor; see
//!   `check`): the differences' truncation error varies by orders of magnitude (near a
//!   repeated singular value or a singularity Manip bends sharply), a fixed tolerance
//!   would be either loose or flaky;
//! - the base part of tau_0 (32)-(33) vs `base_manipulability_gradient` (central
//!   differences) the same way, and the gap to the controller's former step 1e-4 printed;
//! - the tick's tau_0 carries the analytic gradient;
//! - degenerate inputs are declined (the caller then uses differences).
mod wbc_common;
use controller::controller::{Controller, ControllerConfig, ControllerInput};
use controller::kinematics::{arm_translational_jacobian, update as model_update, ArmAngles, Data};
use controller::model::Model;
use controller::modes::Mode;
use controller::nullspace::*;
use controller::wbc::{Matrix6x7, Vector10, Vector7};
use nalgebra::{Isometry3, Vector3};
use wbc_common::*;

fn random_q(rng: &mut Rng, model: &Model) -> Vector10 {
    let mut q = Vector10::zeros();
    q[0] = rng.range(-1.0, 1.0);
    q[1] = rng.range(-1.0, 1.0);
    q[2] = rng.range(-3.0, 3.0);
    for i in 0..7 {
        let m = 0.5 * (model.q_min[i] + model.q_max[i]);
        let r = 0.45 * (model.q_max[i] - model.q_min[i]);
        q[3 + i] = rng.range(m - r, m + r);
    }
    q
}

fn arm_part(q: &Vector10) -> Vector7 {
    q.fixed_rows::<7>(3).into_owned()
}

fn world_arm_jacobian(data: &Data) -> Matrix6x7 {
    data.jacobian.fixed_columns::<7>(3).into_owned()
}

fn manip_at(model: &Model, q: &Vector7) -> f64 {
    manipulability(&arm_translational_jacobian(model, q))
}

fn central(model: &Model, q: &Vector7, j: usize, h: f64) -> f64 {
    let (mut qp, mut qm) = (*q, *q);
    qp[j] += h;
    qm[j] -= h;
    (manip_at(model, &qp) - manip_at(model, &qm)) / (2.0 * h)
}

/// |analytic - central(h)| against central(h)'s own error estimate: its truncation is
/// ~c h^2, so central(h) - central(2h) ~ 3 c h^2 bounds it; plus a round-off floor
/// 2e-9 (|Manip| <= 1, its round-off ~eps relative to sigma_min^2 / sigma_max^2, divided
/// by 2h = 2e-5). Returns (worst |analytic - central|, worst ratio error / allowance).
fn check(analytic: f64, c_h: f64, c_2h: f64) -> (f64, f64) {
    let e = (analytic - c_h).abs();
    (e, e / ((c_h - c_2h).abs() + 2e-9))
}

#[test]
fn manipulability_gradient_matches_central_differences() {
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let mut rng = Rng::new(1611);
    let (mut worst_e, mut worst_ratio, mut declined) = (0.0f64, 0.0f64, 0);
    let n = 3000;
    for _ in 0..n {
        let q = random_q(&mut rng, &model);
        model_update(&model, &mut data, &q, &Vector10::zeros());
        let qr = arm_part(&q);
        let Some(g) = manipulability_gradient(&data.arm.jacobian_arm, 0.0) else {
            declined += 1;
            continue;
        };
        for j in 0..7 {
            let (e, r) = check(
                g[j],
                central(&model, &qr, j, 1e-5),
                central(&model, &qr, j, 2e-5),
            );
            worst_e = worst_e.max(e);
            worst_ratio = worst_ratio.max(r);
        }
    }
    eprintln!(
        "grad Manip vs central differences (h = 1e-5): worst |error| {worst_e:.1e}, worst \
         error / allowance {worst_ratio:.2}; declined {declined} of {n}"
    );
    assert!(worst_ratio < 1.0, "{worst_ratio}");
    assert!(declined * 100 < n, "declined {declined} of {n}");
}

#[test]
fn base_gradient_matches_the_difference_version() {
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let mut rng = Rng::new(1612);
    let (mut worst_e, mut worst_ratio, mut worst_4) = (0.0f64, 0.0f64, 0.0f64);
    let mut errs_4 = Vec::new();
    for i in 0..3000 {
        let q = random_q(&mut rng, &model);
        model_update(&model, &mut data, &q, &Vector10::zeros());
        let jr = world_arm_jacobian(&data);
        let r = data.ee_pose.translation.vector - data.base_pose.translation.vector;
        let mu = if i % 2 == 0 { 1e-3 } else { 0.0 };
        let Some(ga) =
            base_manipulability_gradient_analytic(&data.arm.jacobian_arm, &jr, &r, mu, 0.0)
        else {
            continue;
        };
        let wide =
            manipulability_gradient(&data.arm.jacobian_arm, ANALYTIC_GRADIENT_MIN_GAP).is_some();
        let fd = |step: f64| {
            base_manipulability_gradient(&arm_part(&q), &jr, &r, step, mu, |x| {
                arm_translational_jacobian(&model, x)
            })
        };
        let (g5, g10, g4) = (fd(1e-5), fd(2e-5), fd(1e-4));
        for k in 0..3 {
            let (e, r) = check(ga[k], g5[k], g10[k]);
            worst_e = worst_e.max(e);
            worst_ratio = worst_ratio.max(r);
        }
        let e4 = (ga - g4).amax();
        if wide && mu > 0.0 {
            worst_4 = worst_4.max(e4);
        }
        errs_4.push(e4);
    }
    errs_4.sort_by(f64::total_cmp);
    eprintln!(
        "base gradient (33) vs central differences (step 1e-5): worst |error| {worst_e:.1e}, \
         worst error / allowance {worst_ratio:.2}; vs (33) at the controller's step 1e-4: \
         median {:.1e}, worst where the controller uses the analytic value (gaps >= \
         {ANALYTIC_GRADIENT_MIN_GAP:e}) {worst_4:.1e}",
        errs_4[errs_4.len() / 2]
    );
    assert!(worst_ratio < 1.0, "{worst_ratio}");
}

/// The controller's translational Jacobians at small offsets (sines and cosines by angle
/// addition, `ArmAngles`) against `arm_translational_jacobian` at q + d: offsets from 1e-8
/// to 1 rad, on both sides of the series' 1e-3 threshold, within a few roundings.
#[test]
fn offset_jacobians_match_the_direct_ones() {
    let model = Model::moca_default();
    let mut rng = Rng::new(1614);
    let mut worst = 0.0f64;
    for n in 0..2000 {
        let q = arm_part(&random_q(&mut rng, &model));
        let angles = ArmAngles::new(&q);
        let scale = [1e-8, 1e-6, 1e-4, 9.9e-4, 1.01e-3, 1e-2, 0.3, 1.0][n % 8];
        let mut d = Vector7::zeros();
        for i in 0..7 {
            d[i] = rng.range(-scale, scale);
        }
        let direct = arm_translational_jacobian(&model, &(q + d));
        let via = angles.translational_jacobian_at_offset(&model, &d);
        worst = worst.max((direct - via).amax());
    }
    eprintln!("offset Jacobian vs direct: worst |difference| {worst:.1e} (entries up to ~1 m)");
    assert!(worst < 2e-15, "{worst}");
}

/// The tick's tau_0 base part is g_m times the analytic gradient at the tick's state where
/// the eigenvalue gaps allow it (bit for bit: the base joint damping is 0), else (33)'s
/// differences: those from the offset Jacobians, so within their roundings of the
/// reference `base_manipulability_gradient` (|Manip| <= 1 rounded ~1e-16, over 2 step).
#[test]
fn tick_uses_the_gradient() {
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let cfg = ControllerConfig::default();
    let mut c = Controller::new(&model, cfg).unwrap();
    let mut rng = Rng::new(1613);
    let (mut worst, mut worst_fd, mut n_fd) = (0.0f64, 0.0f64, 0);
    for _ in 0..400 {
        let q = random_q(&mut rng, &model);
        c.reset(Mode::Mlm);
        model_update(&model, &mut data, &q, &Vector10::zeros());
        let target = Isometry3::from_parts(data.ee_pose.translation, data.ee_pose.rotation);
        let out = c.update(
            &model,
            &mut data,
            &ControllerInput::new(q, target, Mode::Mlm),
            1e-3,
        );
        let jr = world_arm_jacobian(&data);
        let r = data.ee_pose.translation.vector - data.base_pose.translation.vector;
        let analytic = base_manipulability_gradient_analytic(
            &data.arm.jacobian_arm,
            &jr,
            &r,
            cfg.nullspace.pinv_damping,
            ANALYTIC_GRADIENT_MIN_GAP,
        );
        let got = Vector3::new(
            out.telemetry.tau0[0],
            out.telemetry.tau0[1],
            out.telemetry.tau0[2],
        );
        match analytic {
            Some(ga) => {
                worst = worst.max((got - ga * cfg.nullspace.manipulability_gain).amax());
            }
            None => {
                let fd = base_manipulability_gradient(
                    &arm_part(&q),
                    &jr,
                    &r,
                    cfg.nullspace.step,
                    cfg.nullspace.pinv_damping,
                    |x| arm_translational_jacobian(&model, x),
                ) * cfg.nullspace.manipulability_gain;
                worst_fd = worst_fd.max((got - fd).amax());
                n_fd += 1;
            }
        }
    }
    eprintln!(
        "tick tau_0 base part vs the analytic gradient: {worst:.1e}; vs (33)'s reference \
         differences on the {n_fd} states where the analytic one declines: {worst_fd:.1e}"
    );
    assert!(worst == 0.0, "{worst}");
    assert!(n_fd > 0, "no state took the differences");
    assert!(worst_fd < 1e-9, "{worst_fd}");
}

#[test]
fn degenerate_jacobians_are_declined() {
    // Manip = 1 (all singular values equal): not differentiable.
    let mut j = Matrix6x7::zeros();
    for i in 0..3 {
        j[(i, i)] = 0.5;
        j[(3 + i, i)] = 1.0;
    }
    assert!(manipulability_gradient(&j, 0.0).is_none());
    // sigma_min = sigma_mid.
    j[(0, 0)] = 0.9;
    assert!(manipulability_gradient(&j, 0.0).is_none());
    // Rank 2: Manip = 0.
    let mut r2 = j;
    r2[(2, 2)] = 0.0;
    assert!(manipulability_gradient(&r2, 0.0).is_none());
    assert!(manipulability_gradient(&Matrix6x7::zeros(), 0.0).is_none());
    assert!(manipulability_gradient(&Matrix6x7::repeat(f64::NAN), 0.0).is_none());
    assert!(manipulability_gradient(&Matrix6x7::repeat(f64::INFINITY), 0.0).is_none());
    let r = Vector3::new(0.5, 0.1, 0.8);
    assert!(base_manipulability_gradient_analytic(&j, &j, &r, 1e-3, 0.0).is_none());
    // Gaps of 1e-3: answered at the minimum gap, declined at the controller's.
    let mut g = Matrix6x7::zeros();
    for i in 0..3 {
        g[(i, i)] = (1.0 + 1e-3 * i as f64).sqrt();
        g[(3 + i, i)] = 1.0;
    }
    assert!(manipulability_gradient(&g, 0.0).is_some());
    assert!(manipulability_gradient(&g, ANALYTIC_GRADIENT_MIN_GAP).is_none());
}
