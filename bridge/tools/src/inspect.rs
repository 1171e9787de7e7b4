//! `moca inspect`: the model and the controller at one configuration, as JSON.
//!
//! The figures come from the controller's own evaluation at one state
//! (`Controller::evaluate`: the block forms (15), (19)-(23) that run the
//! robot); the process tests recheck them from the JSON against the general
//! forms (J_bar^T tau_task = F_c, J_bar^T tau_null = 0, P_W K_n tau0 = tau_null).

use nalgebra::{Isometry3, Quaternion, SMatrix, SVector, Translation3, UnitQuaternion};
use serde_json::{json, Value};

use controller::model::Model;
use moca_config::{Config, Mode};

/// Parsed `moca inspect` arguments.
#[derive(Debug, Clone, PartialEq)]
pub struct InspectArgs {
    /// q = (x, y, yaw, q1..q7).
    pub q: [f64; 10],
    /// dq (zeros when not given).
    pub dq: [f64; 10],
    /// The mode whose weights are used.
    pub mode: Mode,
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
    #[error("--config: the controller refuses the configuration: {0}")]
    Config(String),
    #[error("--q: the controller cannot evaluate this configuration: {0}")]
    Singular(String),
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

/// Compute the inspect JSON for `args` with `cfg` and the model built from it,
/// through [`controller::controller::Controller::evaluate`] (the forms that run the robot).
pub fn inspect(cfg: &Config, model: &Model, args: &InspectArgs) -> Result<Value, InspectError> {
    use controller::controller::{whole_body_mass, Controller, EvaluationRequest};
    use controller::kinematics::Data;

    let q = SVector::<f64, 10>::from(args.q);
    let dq = SVector::<f64, 10>::from(args.dq);
    let target = args.target.map(|t| {
        Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_quaternion(Quaternion::new(t[3], t[4], t[5], t[6])),
        )
    });
    let tau0 = args.tau0.map(SVector::<f64, 10>::from);
    let mut ctl = Controller::new(model, cfg.controller_config(args.mode))
        .map_err(|e| InspectError::Config(format!("{e:?}")))?;
    let mut data = Data::new(model);
    let req = EvaluationRequest {
        q,
        dq,
        mode: args.mode,
        target,
        tau0,
    };
    let ev = ctl
        .evaluate(model, &mut data, &req)
        .map_err(|e| InspectError::Singular(format!("{e:?}")))?;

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
        "mode": args.mode.name(),
        "ee_position": vec_json(&data.ee_pose.translation.vector),
        "ee_quaternion_wxyz": [rq.w, rq.i, rq.j, rq.k],
        "jacobian": rows(&data.jacobian),
        "mass_matrix": rows(&whole_body_mass(&cfg.m_v(), &data)),
        "coriolis": vec_json(&pad_arm(&data.arm.coriolis_arm)),
        "gravity": vec_json(&pad_arm(&data.gravity_arm)),
        "lambda": rows(&ev.lambda),
        "wrench": vec_json(&ev.wrench),
        "tau0": vec_json(&ev.tau0),
        "projector": rows(&ev.projector),
        "tau_task": vec_json(&ev.tau_task),
        "tau_null": vec_json(&ev.tau_null),
        "tau": vec_json(&ev.tau),
        "manipulability": ev.manipulability,
        "joint_limit_index": ev.joint_limit_index,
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
