//! The model against Pinocchio: reference values written by
//! `scripts/gen_pinocchio_fixture.py` into `tests/fixtures/pinocchio.json`
//! from the same URDF (regenerate with `/work/main/.venv/bin/python scripts/gen_pinocchio_fixture.py`).

use std::path::Path;

use controller::kinematics::{arm_translational_jacobian, update, Data};
use controller::model::{Model, ModelConfig};
use nalgebra::{DMatrix, SVector};
use serde_json::Value;

fn vecf(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn mat(v: &Value) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = v.as_array().unwrap().iter().map(vecf).collect();
    DMatrix::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn fixture() -> Value {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/pinocchio.json");
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn check(model: &Model) {
    let fx = fixture();
    let samples = fx["samples"].as_array().unwrap();
    assert!(samples.len() >= 50, "fixture has {} samples", samples.len());
    let mut data = Data::new(model);
    let tol = 1e-9;
    let mut worst = [0.0f64; 8];
    for (k, s) in samples.iter().enumerate() {
        let q = SVector::<f64, 10>::from_column_slice(&vecf(&s["q"]));
        let dq = SVector::<f64, 10>::from_column_slice(&vecf(&s["dq"]));
        update(model, &mut data, &q, &dq);
        let d = [
            max_abs_diff(
                data.arm.ee_pose_arm.translation.vector.as_slice(),
                &vecf(&s["tcp_pos_arm"]),
            ),
            (data.arm.ee_pose_arm.rotation.to_rotation_matrix().matrix() - mat(&s["tcp_rot_arm"]))
                .abs()
                .max(),
            (data.arm.jacobian_arm - mat(&s["jacobian_arm"]))
                .abs()
                .max(),
            (data.arm.mass_arm - mat(&s["mass"])).abs().max(),
            max_abs_diff(data.arm.coriolis_arm.as_slice(), &vecf(&s["coriolis"])),
            max_abs_diff(data.gravity_arm.as_slice(), &vecf(&s["gravity"])),
            max_abs_diff(
                data.ee_pose.translation.vector.as_slice(),
                &vecf(&s["ee_pos_world"]),
            )
            .max(
                (data.ee_pose.rotation.to_rotation_matrix().matrix() - mat(&s["ee_rot_world"]))
                    .abs()
                    .max(),
            ),
            (data.jacobian - mat(&s["jacobian_wb"])).abs().max(),
        ];
        let names = [
            "tcp_pos_arm",
            "tcp_rot_arm",
            "jacobian_arm",
            "mass",
            "coriolis",
            "gravity",
            "ee_pose_world",
            "jacobian_wb",
        ];
        for (i, (e, n)) in d.iter().zip(names).enumerate() {
            // Torques are O(10) Nm: compare everything relative to max(1, its size).
            let scale = 1.0f64.max(match n {
                "coriolis" | "gravity" => vecf(&s[n]).iter().fold(0.0, |a: f64, b| a.max(b.abs())),
                _ => 1.0,
            });
            assert!(
                e / scale <= tol,
                "sample {k}: {n} differs from Pinocchio by {e:e}"
            );
            worst[i] = worst[i].max(*e);
        }
        // The allocation-free translational Jacobian equals the first rows of jacobian_arm.
        let qr = SVector::<f64, 7>::from_column_slice(&q.as_slice()[3..]);
        let jt = arm_translational_jacobian(model, &qr);
        assert!((jt - data.arm.jacobian_arm.fixed_rows::<3>(0)).abs().max() < 1e-14);
    }
    eprintln!("worst differences to Pinocchio: {worst:?}");
}

#[test]
fn parsed_urdf_matches_pinocchio() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("urdf/moca.urdf");
    check(&Model::from_urdf_file(&path, &ModelConfig::default()).unwrap());
}

#[test]
fn builtin_default_matches_pinocchio() {
    check(&Model::moca_default());
}
