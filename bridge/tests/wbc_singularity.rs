//! Singularity robustness of the WBC (issue 13, item A): the controller alone on the sim's
//! world ([`controller_rig`]), in each of the four modes, with a target that drives the arm
//! into a singular configuration and back out. The targets are the forward kinematics of a
//! joint path (base where it starts) from a regular q_a to the singular q_s over 2 s, then,
//! for 1.5 s, q_s's pose moved 3 cm (or 3 cm + rad, twist coordinates) along the direction
//! J_r loses (its left singular vector of the smallest singular value, turned away from the
//! base): out of reach, the arm is pulled into the singularity; then back to q_a over 2 s
//! and held 2 s. The world's joint stops are off (`joint_limits = false`) so that only the
//! controller decides how far the arm goes.
//!
//! The singular configurations, found numerically from the model's Jacobian (smallest
//! singular value of J_r at the TCP, world frame):
//! - elbow: q4 = -0.467 (shoulder, elbow and wrist in line; with the Panda's 0.0825 m
//!   offsets that is not q4 = 0, which is outside the range anyway), sigma_min 3.4e-7;
//! - wrist: q5 = -pi/2 and q6 = 3.391 (the sweep's minimum at q_a's other joints), sigma_min
//!   6.2e-5. The redundant arm does not follow the joint path into it: it comes to sigma_min
//!   0.010 in Manipulation, 0.04-0.08 in the other modes (the base takes part of the motion).
//!
//! Checked in every run: every tick `Status::Ok` and finite; the arm torque the WBC asks for
//! (before the controller's limiter) within Franka's tau_max per joint (87 / 12 Nm): what the
//! arm can give, so the limiter is not what keeps it bounded; 2 s after the target is back
//! at q_a the TCP is within 2 mm and 0.01 rad of it. In Manipulation at the elbow (the arm
//! reaches the singularity there): the configuration is flagged singular, and the base's
//! share of the task force stays below 1 N: Manipulation gives the base a thousandth of the
//! task (S_v^t = 1000, about 0.02 N of F_c's 20 N); before the matrices inverted were
//! measured themselves (only Lambda^-1 was, whose base part keeps it regular) the arm's
//! lost direction went to the base: 6.4 N, no singular flag.
//!
//! Measured (`cargo test --release -p bridge --test wbc_singularity -- --nocapture`),
//! Manipulation at the elbow, where the arm reaches the singularity:
//!
//! | figure | this code | before (only Lambda^-1 measured, unnormalised, 1e-6) |
//! |---|---|---|
//! | sigma_min of J_r reached | 0.0017 | 0.0000 |
//! | pivot ratio min (telemetry) | 2.7e-5 (task matrix of (15)) | 1.07e-3 (Lambda^-1) |
//! | singular ticks | 706 | 0: fails |
//! | base's share of the task force, max | 0.16 N | 6.41 N: fails |
//! | pre-limit arm torque / tau_max, max | 0.33 | 0.33 |
//! | final error | 0.05 mm, 0.0002 rad | 0.05 mm, 0.0002 rad |
//!
//! In the other modes and at the wrist the arm stays away from the singularity (sigma_min at
//! least 0.010) and the figures are the same before and after (torque <= 0.34 tau_max, final
//! error <= 1.9 mm, 0.006 rad). The base still moves 35 mm in Manipulation at the elbow
//! (33 mm before): the nullspace's manipulability gradient, whose base share is 3 % in
//! Manipulation (sqrt(S)/(1+S), paper-notes.md), not the task. (The old figures: this file
//! run with `controller/src/wbc.rs`, `bridge/config/src/control.rs` and
//! `config/moca-robot.toml` of 58e25e1.)
mod controller_rig;
use controller::controller::Status;
use controller::kinematics::{update as model_update, Data};
use controller::model::Model;
use controller::modes::Mode;
use controller::wbc::Vector10;
use controller_rig::*;
use nalgebra::{Isometry3, UnitQuaternion, Vector3, Vector6};
use sim::scenario::Scenario;

const RUN_S: f64 = 8.0;

fn whole_body(base: &Vector10, q7: &[f64; 7]) -> Vector10 {
    let mut q = *base;
    for i in 0..7 {
        q[3 + i] = q7[i];
    }
    q
}

/// Smallest singular value of J_r at `q` and its left singular vector (6, twist).
fn lost_direction(model: &Model, q: &Vector10) -> (f64, Vector6<f64>) {
    let mut d = Data::new(model);
    model_update(model, &mut d, q, &Vector10::zeros());
    let svd = d
        .jacobian
        .fixed_columns::<7>(3)
        .into_owned()
        .svd(true, false);
    let (i, s) = svd.singular_values.argmin();
    (s, svd.u.expect("u").column(i).into_owned())
}

fn sigma_min(model: &Model, d: &mut Data, q: &Vector10) -> f64 {
    model_update(model, d, q, &Vector10::zeros());
    d.arm.jacobian_arm.svd(false, false).singular_values.min()
}

/// `t` moved by the twist-coordinate offset `u` (translation, then rotation vector, world).
fn moved(t: &Isometry3<f64>, u: &Vector6<f64>) -> Isometry3<f64> {
    let mut o = *t;
    o.translation.vector += u.fixed_rows::<3>(0);
    o.rotation = UnitQuaternion::from_scaled_axis(u.fixed_rows::<3>(3).into_owned()) * o.rotation;
    o
}

#[derive(Debug, Default)]
struct Figures {
    sigma_min: f64,
    pivot_min: f64,
    singular_ticks: usize,
    tau_ratio_max: f64,
    base_task_force_max: f64,
    base_moved_mm: f64,
    final_error_mm: f64,
    final_error_rad: f64,
}

fn run(mode: Mode, qa: [f64; 7], qs: [f64; 7]) -> Figures {
    let mut p = Scenario::door().world();
    p.arm_q = qa;
    p.arm.joint_limits = false;
    let mut r = ControllerRig::new(mode, config(mode), &p);
    let (q0, _) = r.state();
    let smooth = |t: f64, a: f64, b: f64| {
        let x = ((t - a) / (b - a)).clamp(0.0, 1.0);
        x * x * (3.0 - 2.0 * x)
    };
    let path = |t: f64| {
        let u = smooth(t, 0.5, 2.5) - smooth(t, 4.0, 6.0);
        let mut q = [0.0; 7];
        for i in 0..7 {
            q[i] = qa[i] + (qs[i] - qa[i]) * u;
        }
        whole_body(&q0, &q)
    };
    let q_s = whole_body(&q0, &qs);
    let (s_s, mut lost) = lost_direction(&r.model, &q_s);
    let p_s = r.fk(&q_s).translation.vector;
    if lost
        .fixed_rows::<3>(0)
        .dot(&(p_s - Vector3::new(q0[0], q0[1], p_s.z)))
        < 0.0
    {
        lost = -lost;
    }
    let tau_max = r.model.tau_max;
    let mut f = Figures {
        sigma_min: f64::INFINITY,
        pivot_min: 1.0,
        ..Figures::default()
    };
    let mut d = Data::new(&r.model);
    let mut target = r.tcp();
    for k in 0..(RUN_S / DT) as usize {
        let t = k as f64 * DT;
        target = r.fk(&path(t));
        if (2.5..4.0).contains(&t) {
            target = moved(&target, &(lost * 0.03));
        }
        let out = *r.tick(&target, &Vector6::zeros());
        assert_eq!(out.status, Status::Ok, "{mode:?} at {t:.3} s");
        let tm = out.telemetry;
        assert!(
            tm.tau
                .iter()
                .chain(out.tau_arm.iter())
                .all(|x| x.is_finite()),
            "{mode:?} at {t:.3} s: {:?}",
            tm.tau
        );
        for i in 0..7 {
            f.tau_ratio_max = f.tau_ratio_max.max(tm.tau[3 + i].abs() / tau_max[i]);
        }
        f.base_task_force_max = f
            .base_task_force_max
            .max(tm.tau_task.fixed_rows::<2>(0).norm());
        f.pivot_min = f.pivot_min.min(tm.pivot_ratio);
        f.singular_ticks += tm.singular as usize;
        let g = r.world.ground_truth();
        f.base_moved_mm = f
            .base_moved_mm
            .max((g.base_pose.x - q0[0]).hypot(g.base_pose.y - q0[1]) * 1e3);
        let (q, _) = r.state();
        f.sigma_min = f.sigma_min.min(sigma_min(&r.model, &mut d, &q));
    }
    let tcp = r.tcp();
    f.final_error_mm = (tcp.translation.vector - target.translation.vector).norm() * 1e3;
    f.final_error_rad = (tcp.rotation * target.rotation.inverse()).angle();
    println!(
        "{mode:?}: q_s sigma_min {s_s:.1e}; arm came to sigma_min {:.4}; pivot ratio min {:.2e}, \
         {} singular ticks; |tau| / tau_max {:.2}; base's task force max {:.2} N; base moved \
         {:.1} mm; final error {:.2} mm {:.4} rad",
        f.sigma_min,
        f.pivot_min,
        f.singular_ticks,
        f.tau_ratio_max,
        f.base_task_force_max,
        f.base_moved_mm,
        f.final_error_mm,
        f.final_error_rad
    );
    assert!(
        r.world.arm().reflex_reason().is_none(),
        "{mode:?}: {:?}",
        r.world.arm().reflex_reason()
    );
    assert!(
        f.tau_ratio_max <= 1.0,
        "{mode:?}: torque {:.2} x tau_max",
        f.tau_ratio_max
    );
    assert!(
        f.final_error_mm < 2.0 && f.final_error_rad < 0.01,
        "{mode:?}: not recovered: {:.2} mm, {:.4} rad",
        f.final_error_mm,
        f.final_error_rad
    );
    f
}

#[test]
fn through_the_elbow_singularity_in_every_mode() {
    let qa = [0.0, 0.3, 0.0, -1.2, 0.0, 1.5, 0.785];
    let mut qs = qa;
    qs[3] = -0.467;
    for m in Mode::ALL {
        let f = run(m, qa, qs);
        if m == Mode::Manipulation {
            assert!(f.sigma_min < 0.01, "the arm did not reach the singularity");
            assert!(f.singular_ticks > 0, "not flagged singular");
            assert!(
                f.base_task_force_max < 1.0,
                "Manipulation: the base took {:.2} N of the task",
                f.base_task_force_max
            );
        }
    }
}

#[test]
fn through_the_wrist_singularity_in_every_mode() {
    let model = moca_tools::demo::demo_config().load_model().expect("model");
    let mut d = Data::new(&model);
    let qa = [
        0.0,
        0.5,
        0.0,
        -1.5,
        -core::f64::consts::FRAC_PI_2,
        2.9,
        0.785,
    ];
    // q6 of the smallest sigma_min on [2.5, 3.75] (a random search over all joints found
    // this family: joint 5 at -pi/2, joint 6 near 3.3-3.5 depending on joint 4).
    let (mut best, mut q6) = (f64::INFINITY, 0.0);
    for k in 0..=1250 {
        let mut q = qa;
        q[5] = 2.5 + k as f64 * 1e-3;
        let s = sigma_min(&model, &mut d, &whole_body(&Vector10::zeros(), &q));
        if s < best {
            (best, q6) = (s, q[5]);
        }
    }
    println!("wrist: q6 = {q6:.3}, sigma_min {best:.1e}");
    assert!(best < 1e-3, "no wrist singularity found: {best}");
    let mut qs = qa;
    qs[5] = q6;
    for m in Mode::ALL {
        let f = run(m, qa, qs);
        assert!(f.base_task_force_max.is_finite());
    }
}
