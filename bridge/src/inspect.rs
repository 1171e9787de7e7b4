//! `moca inspect`: the model and the controller at one configuration, as JSON.
//!
//! The figures come from the controller crate's reference (general) forms:
//! Lambda and J_bar (Sec. II-B), tau_task by eq. (9), P_W by eq. (12),
//! tau_null = P_W K_n tau0, so that they can be checked independently of the
//! block forms the 1 kHz loop may use.

use nalgebra::{Isometry3, Quaternion, SMatrix, SVector, Translation3, UnitQuaternion, Vector6};
use serde_json::{json, Value};

use crate::config::{Config, ModeName};
use controller::model::Model;

/// Parsed `moca inspect` arguments.
#[derive(Debug, Clone, PartialEq)]
pub struct InspectArgs {
    /// q = (x, y, yaw, q1..q7).
    pub q: [f64; 10],
    /// dq (zeros when not given).
    pub dq: [f64; 10],
    /// The mode whose weights are used.
    pub mode: ModeName,
    /// Target x y z qw qx qy qz (world), if any.
    pub target: Option<[f64; 7]>,
    /// tau0 to use instead of computing it.
    pub tau0: Option<[f64; 10]>,
}

/// Parse `N` whitespace-separated finite numbers; the error says what is wrong
/// (without the argument's name, which the caller adds).
pub fn parse_numbers<const N: usize>(s: &str) -> Result<[f64; N], String> {
    let words: Vec<&str> = s.split_whitespace().collect();
    if words.len() != N {
        return Err(format!("expected {N} numbers, got {}", words.len()));
    }
    let mut out = [0.0; N];
    for (i, (w, slot)) in words.iter().zip(out.iter_mut()).enumerate() {
        let v: f64 = w
            .parse()
            .map_err(|_| format!("number {} is '{w}', not a number", i + 1))?;
        if !v.is_finite() {
            return Err(format!("number {} is {w}, not a finite number", i + 1));
        }
        *slot = v;
    }
    Ok(out)
}

/// Parse a `--target "x y z qw qx qy qz"`: 7 numbers, a unit quaternion.
pub fn parse_target(s: &str) -> Result<[f64; 7], String> {
    let t = parse_numbers::<7>(s)?;
    let n = (t[3] * t[3] + t[4] * t[4] + t[5] * t[5] + t[6] * t[6]).sqrt();
    if (n - 1.0).abs() > 1e-3 {
        return Err(format!(
            "the quaternion qw qx qy qz has norm {n}, expected a unit quaternion"
        ));
    }
    Ok(t)
}

/// Why inspect could not compute.
#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    #[error("the URDF cannot be loaded: {0}")]
    Model(String),
    #[error("--q: the configuration is singular ({0}): J M^-1 J^T cannot be inverted")]
    Singular(&'static str),
    #[error("the damping design failed: {0:?}")]
    Damping(controller::damping::DampingError),
}

fn rows<const R: usize, const C: usize>(m: &SMatrix<f64, R, C>) -> Value {
    Value::Array(
        (0..R)
            .map(|i| Value::Array((0..C).map(|j| json!(m[(i, j)])).collect()))
            .collect(),
    )
}

fn vec_json<const N: usize>(v: &SVector<f64, N>) -> Value {
    Value::Array(v.iter().map(|x| json!(x)).collect())
}

fn pad_arm(v: &SVector<f64, 7>) -> SVector<f64, 10> {
    let mut o = SVector::<f64, 10>::zeros();
    o.fixed_rows_mut::<7>(3).copy_from(v);
    o
}

/// Compute the inspect JSON for `args` with `cfg` and the model built from it.
pub fn inspect(cfg: &Config, model: &Model, args: &InspectArgs) -> Result<Value, InspectError> {
    use controller::{damping, impedance, kinematics, nullspace, wbc};

    let q = SVector::<f64, 10>::from(args.q);
    let dq = SVector::<f64, 10>::from(args.dq);
    let mut data = kinematics::Data::new(model);
    kinematics::update(model, &mut data, &q, &dq);

    let m_v = cfg.m_v();
    let m_r = data.mass_arm;
    let j = data.jacobian;
    let params = cfg.mode_params(args.mode);

    let lambda = wbc::lambda(&j, &m_v, &m_r).ok_or(InspectError::Singular("Lambda"))?;

    let wrench = match args.target {
        None => Vector6::zeros(),
        Some(t) => {
            let target = Isometry3::from_parts(
                Translation3::new(t[0], t[1], t[2]),
                UnitQuaternion::from_quaternion(Quaternion::new(t[3], t[4], t[5], t[6])),
            );
            let k = cfg.stiffness();
            let xi = Vector6::repeat(cfg.impedance.damping_ratio);
            let d = damping::double_diagonalization(&lambda, &k, &xi)
                .map_err(InspectError::Damping)?
                .d;
            impedance::wrench(
                &data.ee_pose,
                &target,
                &data.ee_twist,
                &Vector6::zeros(),
                &k,
                &d,
            )
        }
    };

    let q_r = q.fixed_rows::<7>(3).into_owned();
    let tau0 = match args.tau0 {
        Some(t) => SVector::<f64, 10>::from(t),
        None => {
            let ns = cfg.nullspace_config();
            let j_r = j.fixed_columns::<7>(3).into_owned();
            let p_base = data.base_pose.translation.vector;
            let r_mr = data.ee_pose.translation.vector - p_base;
            let grad_base = nullspace::base_manipulability_gradient(
                &q_r,
                &j_r,
                &r_mr,
                ns.step,
                ns.pinv_damping,
                |qr| kinematics::arm_translational_jacobian(model, qr),
            );
            let grad_omega =
                nullspace::joint_limit_index_gradient(&q_r, &model.q_min, &model.q_max);
            nullspace::tau0(&ns, &grad_base, &grad_omega, &dq)
        }
    };

    let tau_task = wbc::tau_task_general(&j, &m_v, &m_r, &params.s_v_task, &params.s_r, &wrench)
        .ok_or(InspectError::Singular("tau_task"))?;
    let projector = wbc::weighted_projector_general(&j, &m_v, &m_r, &params.s_v_null, &params.s_r)
        .ok_or(InspectError::Singular("projector"))?;
    let tau_null = wbc::tau_null(&projector, &params.k_n, &tau0);
    let tau = tau_task + tau_null;

    let jt: SMatrix<f64, 3, 7> = data.jacobian_arm.fixed_rows::<3>(0).into_owned();
    let manipulability = nullspace::manipulability(&jt);
    let omega = nullspace::joint_limit_index(&q_r, &model.q_min, &model.q_max);

    let urdf = model
        .urdf_path
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|| cfg.model.urdf.display().to_string());
    let rq = data.ee_pose.rotation;
    Ok(json!({
        "urdf": urdf,
        "root_link": model.root_link.as_str(),
        "tcp_link": model.tcp_link.as_str(),
        "mode": args.mode.as_str(),
        "ee_position": vec_json(&data.ee_pose.translation.vector),
        "ee_quaternion_wxyz": [rq.w, rq.i, rq.j, rq.k],
        "jacobian": rows(&j),
        "mass_matrix": rows(&wbc::mass_matrix(&m_v, &m_r)),
        "coriolis": vec_json(&pad_arm(&data.coriolis_arm)),
        "gravity": vec_json(&pad_arm(&data.gravity_arm)),
        "lambda": rows(&lambda),
        "wrench": vec_json(&wrench),
        "tau0": vec_json(&tau0),
        "projector": rows(&projector),
        "tau_task": vec_json(&tau_task),
        "tau_null": vec_json(&tau_null),
        "tau": vec_json(&tau),
        "manipulability": manipulability,
        "joint_limit_index": omega,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_parse_and_errors_say_what_is_wrong() {
        assert_eq!(
            parse_numbers::<3>(" 1  2.5 -3e-1 ").unwrap(),
            [1.0, 2.5, -0.3]
        );
        assert_eq!(
            parse_numbers::<3>("1 2").unwrap_err(),
            "expected 3 numbers, got 2"
        );
        assert!(parse_numbers::<2>("1 x")
            .unwrap_err()
            .contains("number 2 is 'x'"));
        assert!(parse_numbers::<2>("1 NaN")
            .unwrap_err()
            .contains("not a finite number"));
        assert!(parse_numbers::<2>("inf 1")
            .unwrap_err()
            .contains("number 1"));
        assert!(parse_target("0 0 0 1 0 0 0").is_ok());
        assert!(parse_target("0 0 0 2 0 0 0")
            .unwrap_err()
            .contains("norm 2"));
    }
}
