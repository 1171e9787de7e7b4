//! The integrated Controller on the crate's model: constraints through the telemetry,
//! limits (property test over random states and targets), refusal of bad input, mode
//! transitions, and a closed loop that reaches its target.
mod wbc_common;
use controller::controller::*;
use controller::kinematics::{update as model_update, Data};
use controller::limits::BaseLimits;
use controller::model::Model;
use controller::modes::Mode;
use controller::wbc::{j_bar, Vector10, Vector7};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use wbc_common::Rng as TestRng;

/// A comfortable Panda pose on a base at (0.3, -0.2, 0.4).
fn q_home() -> Vector10 {
    Vector10::from_column_slice(&[0.3, -0.2, 0.4, 0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
}

fn random_q(rng: &mut TestRng, model: &Model) -> Vector10 {
    let mut q = Vector10::zeros();
    q[0] = rng.range(-2.0, 2.0);
    q[1] = rng.range(-2.0, 2.0);
    q[2] = rng.range(-3.1, 3.1);
    for i in 0..7 {
        let (lo, hi) = (model.q_min[i], model.q_max[i]);
        let m = 0.5 * (lo + hi);
        let r = 0.4 * (hi - lo);
        q[3 + i] = rng.range(m - r, m + r);
    }
    q
}

fn offset_target(pose: &Isometry3<f64>, dp: Vector3<f64>, drot: Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(pose.translation.vector + dp),
        UnitQuaternion::from_scaled_axis(drot) * pose.rotation,
    )
}

#[test]
fn telemetry_satisfies_the_constraints_in_every_mode_and_transition() {
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let mut rng = TestRng::new(40);
    let mut worst = (0.0f64, 0.0f64);
    let mut n = 0;
    for i in 0..1000 {
        let mut c = Controller::new(&model, ControllerConfig::default()).unwrap();
        let q = random_q(&mut rng, &model);
        let dq = rng.vec10(-0.3, 0.3);
        model_update(&model, &mut data, &q, &dq);
        let target = offset_target(&data.ee_pose, rng.vec3(-0.1, 0.1), rng.vec3(-0.3, 0.3));
        let from = Mode::ALL[i % 4];
        let to = Mode::ALL[(i / 4) % 4];
        c.reset(from);
        let mut input = ControllerInput {
            dq,
            ..ControllerInput::new(q, target, to)
        };
        input.transition_time = 1.0;
        // Advance part of the way into the transition.
        let steps = (rng.uniform() * 900.0) as usize;
        let mut out = c.update(&model, &mut data, &input, 1e-3);
        for _ in 0..steps {
            out = c.update(&model, &mut data, &input, 1e-3);
        }
        assert_eq!(out.status, Status::Ok);
        let t = out.telemetry;
        if t.singular {
            continue;
        }
        n += 1;
        let jb = j_bar(
            &data.jacobian,
            &c.config().admittance.m_v,
            &data.arm.mass_arm,
        )
        .unwrap();
        let et = (jb.transpose() * t.tau_task - t.f_c).norm() / t.f_c.norm();
        let en = (jb.transpose() * t.tau_null).norm() / (jb.norm() * t.tau_null.norm().max(1e-300));
        worst = (worst.0.max(et), worst.1.max(en));
    }
    eprintln!(
        "controller telemetry: {n} configs, worst task {:.2e}, worst null {:.2e}",
        worst.0, worst.1
    );
    assert!(n >= 1000 * 9 / 10);
    assert!(worst.0 < 1e-9 && worst.1 < 1e-9, "{worst:?}");
}

#[test]
fn bad_input_is_refused_and_the_command_ramps_down() {
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let mut c = Controller::new(&model, ControllerConfig::default()).unwrap();
    let q = q_home();
    model_update(&model, &mut data, &q, &Vector10::zeros());
    let target = offset_target(&data.ee_pose, Vector3::new(0.2, 0.0, 0.0), Vector3::zeros());
    let good = ControllerInput::new(q, target, Mode::Clm);
    let mut out = ControllerOutput::default();
    for _ in 0..50 {
        out = c.update(&model, &mut data, &good, 1e-3);
    }
    assert_eq!(out.status, Status::Ok);
    let before = out.tau_arm;
    assert!(before.norm() > 1.0);
    let mut bad = good;
    bad.q[5] = f64::NAN;
    let out = c.update(&model, &mut data, &bad, 1e-3);
    assert_eq!(
        out.status,
        Status::Refused(InputError::NonFiniteQ { index: 5 })
    );
    for i in 0..7 {
        assert!((out.tau_arm[i] - before[i]).abs() <= 1.0 + 1e-12);
        assert!(out.tau_arm[i].abs() <= before[i].abs());
    }
    let mut bad = good;
    bad.dq[0] = f64::INFINITY;
    assert_eq!(
        c.update(&model, &mut data, &bad, 1e-3).status,
        Status::Refused(InputError::NonFiniteDq { index: 0 })
    );
    let mut bad = good;
    bad.tau_ext[6] = f64::NAN;
    assert_eq!(
        c.update(&model, &mut data, &bad, 1e-3).status,
        Status::Refused(InputError::NonFiniteTauExt { index: 6 })
    );
    let mut bad = good;
    bad.target.translation.vector.x = f64::NAN;
    assert_eq!(
        c.update(&model, &mut data, &bad, 1e-3).status,
        Status::Refused(InputError::BadTarget)
    );
    assert_eq!(
        c.update(&model, &mut data, &good, 0.0).status,
        Status::Refused(InputError::BadPeriod)
    );
    assert_eq!(
        c.update(&model, &mut data, &good, f64::NAN).status,
        Status::Refused(InputError::BadPeriod)
    );
    // Many refused ticks: the command reaches zero.
    let mut bad = good;
    bad.q[0] = f64::NAN;
    let mut out = ControllerOutput::default();
    for _ in 0..200 {
        out = c.update(&model, &mut data, &bad, 1e-3);
    }
    assert_eq!(out.tau_arm, Vector7::zeros());
}

#[test]
fn bad_config_is_rejected_with_the_field() {
    let model = Model::moca_default();
    let mut cfg = ControllerConfig::default();
    cfg.k_rot[1] = -1.0;
    assert_eq!(
        Controller::new(&model, cfg).err(),
        Some(ConfigError::Value {
            field: "k_rot",
            index: 1,
            reason: "must be positive"
        })
    );
    let mut cfg = ControllerConfig::default();
    cfg.modes.get_mut(Mode::Mlm).s_r[2] = f64::NAN;
    assert!(matches!(
        Controller::new(&model, cfg).err(),
        Some(ConfigError::Mode(Mode::Mlm, _))
    ));
}

#[test]
fn closed_loop_reaches_the_target_and_manipulation_keeps_the_base_still() {
    let model = Model::moca_default();
    for mode in [Mode::Clm, Mode::Manipulation, Mode::Mlm] {
        let mut data = Data::new(&model);
        let mut c = Controller::new(&model, ControllerConfig::default()).unwrap();
        c.reset(mode);
        let mut q = q_home();
        let mut dq = Vector10::zeros();
        model_update(&model, &mut data, &q, &dq);
        let target = offset_target(
            &data.ee_pose,
            Vector3::new(0.08, -0.05, 0.04),
            Vector3::new(0.0, 0.0, 0.2),
        );
        let dt = 1e-3;
        let mut base_travel = 0.0;
        let mut out = ControllerOutput::default();
        for _ in 0..4000 {
            let input = ControllerInput {
                dq,
                ..ControllerInput::new(q, target, mode)
            };
            out = c.update(&model, &mut data, &input, dt);
            assert_eq!(out.status, Status::Ok);
            // Plant: gravity-compensated arm, M_r ddq = tau_arm - C dq; base tracks its reference.
            let m = data.arm.mass_arm;
            let ddq = m
                .cholesky()
                .unwrap()
                .solve(&(out.tau_arm - data.arm.coriolis_arm));
            for i in 0..7 {
                dq[3 + i] += ddq[i] * dt;
            }
            for k in 0..3 {
                dq[k] = out.base_velocity_world[k];
            }
            q += dq * dt;
            base_travel += dq.fixed_rows::<2>(0).norm() * dt;
        }
        model_update(&model, &mut data, &q, &dq);
        let err = (data.ee_pose.translation.vector - target.translation.vector).norm();
        eprintln!(
            "{}: final position error {err:.2e} m, base travel {base_travel:.3e} m",
            mode.name()
        );
        // CLM and MLM keep optimising manipulability with the base (it drifts, and its
        // admittance damping D_v qd_v loads the task: a small steady error remains);
        // Manipulation holds the base still and converges tightly.
        let initial = Vector3::new(0.08, -0.05, 0.04).norm();
        if mode == Mode::Manipulation {
            assert!(err < 1e-3, "{}: error {err}", mode.name());
        } else {
            assert!(err < 0.15 * initial, "{}: error {err}", mode.name());
        }
        assert!(out.telemetry.manipulability > 0.0);
        if mode == Mode::Manipulation {
            assert!(
                base_travel < 5e-3,
                "base moved {base_travel} m in Manipulation"
            );
        }
    }
}

#[test]
fn transition_blends_smoothly_and_ends_in_the_new_mode() {
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let mut c = Controller::new(&model, ControllerConfig::default()).unwrap();
    c.reset(Mode::Locomotion);
    let q = q_home();
    model_update(&model, &mut data, &q, &Vector10::zeros());
    let target = offset_target(&data.ee_pose, Vector3::new(0.3, 0.0, 0.0), Vector3::zeros());
    let mut input = ControllerInput::new(q, target, Mode::Manipulation);
    input.transition_time = 0.5;
    let mut prev_s = -1.0;
    let mut prev_tau: Option<Vector10> = None;
    for k in 0..700 {
        let out = c.update(&model, &mut data, &input, 1e-3);
        let t = out.telemetry;
        if k < 500 {
            assert_eq!(
                (t.mode_from, t.mode_to),
                (Mode::Locomotion, Mode::Manipulation),
                "tick {k}"
            );
            assert!(t.blend >= prev_s);
            prev_s = t.blend;
        } else {
            assert_eq!(
                (t.mode_from, t.mode_to),
                (Mode::Manipulation, Mode::Manipulation)
            );
        }
        if let Some(p) = prev_tau {
            // Same state every tick: the only change is the blend, bounded per tick.
            assert!(
                (t.tau - p).norm() < 0.05 * p.norm().max(1.0),
                "jump at tick {k}"
            );
        }
        prev_tau = Some(t.tau);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, failure_persistence: None, ..ProptestConfig::default() })]
    #[test]
    fn commands_never_exceed_limits(seed in 0u64..1_000_000, mode_i in 0usize..4, to_i in 0usize..4,
                                    far in 0.0f64..2.0, ticks in 20usize..120) {
        let model = Model::moca_default();
        let mut data = Data::new(&model);
        let cfg = ControllerConfig {
            base_limits: BaseLimits { v_max: 0.5, w_max: 0.5, a_max: 0.8, alpha_max: 1.5 },
            ..ControllerConfig::default()
        };
        let mut c = Controller::new(&model, cfg).unwrap();
        c.reset(Mode::ALL[mode_i]);
        let mut rng = TestRng::new(seed);
        let mut prev_tau = Vector7::zeros();
        let mut prev_vb = Vector3::<f64>::zeros();
        for k in 0..ticks {
            let q = random_q(&mut rng, &model);
            let dq = rng.vec10(-1.0, 1.0);
            model_update(&model, &mut data, &q, &dq);
            let target = offset_target(&data.ee_pose, rng.vec3(-far, far), rng.vec3(-2.0, 2.0));
            let mut input = ControllerInput { dq, tau_ext: rng.vec7(-20.0, 20.0), ..ControllerInput::new(q, target, Mode::ALL[to_i]) };
            input.transition_time = 0.05;
            if k % 17 == 5 { input.q[0] = f64::NAN; } // refused ticks too
            let out = c.update(&model, &mut data, &input, 1e-3);
            for i in 0..7 {
                prop_assert!(out.tau_arm[i].abs() <= model.tau_max[i] + 1e-12);
                prop_assert!((out.tau_arm[i] - prev_tau[i]).abs() <= 1.0 + 1e-9);
            }
            let v = out.base_velocity_base;
            prop_assert!((v.x * v.x + v.y * v.y).sqrt() <= 0.5 + 1e-12);
            prop_assert!(v.z.abs() <= 0.5 + 1e-12);
            prop_assert!(((v.x - prev_vb.x).powi(2) + (v.y - prev_vb.y).powi(2)).sqrt() <= 0.8e-3 + 1e-12);
            prop_assert!((v.z - prev_vb.z).abs() <= 1.5e-3 + 1e-12);
            prop_assert!(out.wheel_speeds.iter().all(|w| w.is_finite()));
            prev_tau = out.tau_arm;
            prev_vb = v;
        }
    }
}

/// At q_r = 0 (arm stretched straight up, joints 1, 3, 5, 7 aligned) the whole-body
/// Jacobian loses rank (no wx): the controller reports `singular`, stays finite and
/// within limits.
#[test]
fn singular_configuration_is_reported_and_stays_finite() {
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let mut c = Controller::new(&model, ControllerConfig::default()).unwrap();
    c.reset(Mode::Clm);
    let q = Vector10::zeros();
    model_update(&model, &mut data, &q, &Vector10::zeros());
    let target = offset_target(
        &data.ee_pose,
        Vector3::new(0.05, 0.05, -0.05),
        Vector3::new(0.2, 0.0, 0.0),
    );
    let mut out = ControllerOutput::default();
    for _ in 0..100 {
        out = c.update(
            &model,
            &mut data,
            &ControllerInput::new(q, target, Mode::Clm),
            1e-3,
        );
        assert_eq!(out.status, Status::Ok);
        assert!(out.tau_arm.iter().all(|x| x.is_finite()));
        assert!(out.base_velocity_world.iter().all(|x| x.is_finite()));
    }
    assert!(
        out.telemetry.singular,
        "pivot ratio {}",
        out.telemetry.pivot_ratio
    );
    // A regular pose is not flagged.
    let q = q_home();
    model_update(&model, &mut data, &q, &Vector10::zeros());
    let hold = data.ee_pose;
    let out = c.update(
        &model,
        &mut data,
        &ControllerInput::new(q, hold, Mode::Clm),
        1e-3,
    );
    assert!(
        !out.telemetry.singular,
        "pivot ratio {}",
        out.telemetry.pivot_ratio
    );
}

/// `evaluate` (for `moca inspect`): CLM's tau_task is exactly J^T F_c (24), its projector
/// is the general (12), and a given tau_0 is used as given.
#[test]
fn evaluate_matches_the_reference_forms() {
    use controller::wbc::{tau_null, tau_task_clm_limit, weighted_projector_general};
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let mut c = Controller::new(&model, ControllerConfig::default()).unwrap();
    let q = q_home();
    model_update(&model, &mut data, &q, &Vector10::zeros());
    let target = offset_target(
        &data.ee_pose,
        Vector3::new(0.05, 0.0, 0.02),
        Vector3::new(0.0, 0.1, 0.0),
    );
    let tau0 = Vector10::from_fn(|i, _| 0.01 * i as f64);
    for mode in Mode::ALL {
        let req = EvaluationRequest {
            q,
            dq: Vector10::zeros(),
            mode,
            target: Some(target),
            tau0: Some(tau0),
        };
        let ev = c.evaluate(&model, &mut data, &req).unwrap();
        let p = c.config().modes.get(mode);
        let mv = c.config().admittance.m_v;
        let pg = weighted_projector_general(
            &data.jacobian,
            &mv,
            &data.arm.mass_arm,
            &p.s_v_null,
            &p.s_r,
        )
        .unwrap();
        assert!((ev.projector - pg).norm() < 1e-9 * pg.norm());
        assert_eq!(ev.tau0, tau0);
        let tn = tau_null(&pg, &p.k_n, &tau0);
        assert!((ev.tau_null - tn).norm() < 1e-9 * tn.norm().max(1e-12));
        assert!((ev.tau - ev.tau_task - ev.tau_null).norm() < 1e-12);
        if mode == Mode::Clm {
            let t = tau_task_clm_limit(&data.jacobian, &ev.wrench);
            assert!((ev.tau_task - t).norm() < 1e-9 * t.norm());
        }
        assert!(ev.wrench.norm() > 1.0);
    }
    let req = EvaluationRequest {
        q,
        dq: Vector10::zeros(),
        mode: Mode::Clm,
        target: None,
        tau0: None,
    };
    let ev = c.evaluate(&model, &mut data, &req).unwrap();
    assert_eq!(ev.wrench, nalgebra::Vector6::zeros());
    assert_eq!(ev.tau_task, Vector10::zeros());
}
