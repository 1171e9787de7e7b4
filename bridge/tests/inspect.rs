//! `moca inspect` as a process: the JSON contract of issue 2, item 4.
use std::process::Command;

use nalgebra::{DMatrix, DVector};
use serde_json::Value;

const MOCA: &str = env!("CARGO_BIN_EXE_moca");
const Q: &str = "0.3 -0.2 0.4 0.1 -0.3 0.2 -2.0 0.1 1.9 0.785";
const TARGET: &str = "1.1 0.0 0.8 0 1 0 0";

fn run(args: &[&str]) -> Value {
    let out = Command::new(MOCA)
        .arg("inspect")
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "moca inspect {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON object")
}

fn vector(v: &Value, key: &str, n: usize) -> DVector<f64> {
    let a = v[key]
        .as_array()
        .unwrap_or_else(|| panic!("{key} is not an array"));
    assert_eq!(a.len(), n, "{key} length");
    DVector::from_iterator(n, a.iter().map(|x| x.as_f64().expect("number")))
}

fn matrix(v: &Value, key: &str, r: usize, c: usize) -> DMatrix<f64> {
    let rows = v[key]
        .as_array()
        .unwrap_or_else(|| panic!("{key} is not an array"));
    assert_eq!(rows.len(), r, "{key} rows");
    let mut m = DMatrix::zeros(r, c);
    for (i, row) in rows.iter().enumerate() {
        let row = row.as_array().unwrap();
        assert_eq!(row.len(), c, "{key} row {i} length");
        for (j, x) in row.iter().enumerate() {
            m[(i, j)] = x.as_f64().unwrap();
        }
    }
    m
}

fn close(a: &DVector<f64>, b: &DVector<f64>, rel: f64, what: &str) {
    let scale = a.norm().max(b.norm()).max(1.0);
    let err = (a - b).norm();
    assert!(
        err <= rel * scale,
        "{what}: |a-b| = {err:e} (scale {scale}): {a} vs {b}"
    );
}

#[test]
fn keys_and_shapes() {
    let v = run(&["--q", Q, "--target", TARGET]);
    let obj = v.as_object().unwrap();
    for k in [
        "urdf",
        "root_link",
        "tcp_link",
        "ee_position",
        "ee_quaternion_wxyz",
        "jacobian",
        "mass_matrix",
        "coriolis",
        "gravity",
        "lambda",
        "wrench",
        "tau0",
        "projector",
        "tau_task",
        "tau_null",
        "tau",
        "manipulability",
        "joint_limit_index",
    ] {
        assert!(obj.contains_key(k), "key {k} missing");
    }
    let urdf = std::path::Path::new(v["urdf"].as_str().unwrap());
    assert!(urdf.is_absolute() && urdf.exists(), "{}", urdf.display());
    assert!(!v["root_link"].as_str().unwrap().is_empty());
    assert!(!v["tcp_link"].as_str().unwrap().is_empty());
    vector(&v, "ee_position", 3);
    let q = vector(&v, "ee_quaternion_wxyz", 4);
    assert!((q.norm() - 1.0).abs() < 1e-9);
    matrix(&v, "jacobian", 6, 10);
    matrix(&v, "mass_matrix", 10, 10);
    matrix(&v, "lambda", 6, 6);
    matrix(&v, "projector", 10, 10);
    for k in ["coriolis", "gravity", "tau0", "tau_task", "tau_null", "tau"] {
        vector(&v, k, 10);
    }
    vector(&v, "wrench", 6);
    let m = v["manipulability"].as_f64().unwrap();
    assert!(m > 0.0 && m <= 1.0, "{m}");
    assert!(v["joint_limit_index"].as_f64().unwrap() <= 0.0);
    // The base carries no Coriolis or gravity term.
    let g = vector(&v, "gravity", 10);
    let c = vector(&v, "coriolis", 10);
    assert_eq!(&g.as_slice()[..3], &[0.0; 3]);
    assert_eq!(&c.as_slice()[..3], &[0.0; 3]);
    // The arm's gravity is not zero at this pose.
    assert!(g.rows(3, 7).norm() > 1.0);
}

fn table2_kn(mode: &str) -> f64 {
    if mode == "locomotion" {
        200.0
    } else {
        100.0
    }
}

#[test]
fn values_are_consistent_in_every_mode() {
    for mode in ["clm", "locomotion", "manipulation", "mlm"] {
        let v = run(&[
            "--q",
            Q,
            "--dq",
            "0.05 -0.02 0.1 0.2 -0.1 0.1 0.3 -0.2 0.1 0.05",
            "--target",
            TARGET,
            "--mode",
            mode,
        ]);
        let j = matrix(&v, "jacobian", 6, 10);
        let m = matrix(&v, "mass_matrix", 10, 10);
        let lambda = matrix(&v, "lambda", 6, 6);
        let m_inv = m.clone().try_inverse().unwrap();
        // Lambda = (J M^-1 J^T)^-1.
        let lambda_ref = (&j * &m_inv * j.transpose()).try_inverse().unwrap();
        let lv = DVector::from_iterator(36, lambda.iter().cloned());
        let lr = DVector::from_iterator(36, lambda_ref.iter().cloned());
        close(&lv, &lr, 1e-9, "lambda");
        // J_bar^T tau_task = F_c, J_bar^T tau_null = 0.
        let j_bar = &m_inv * j.transpose() * &lambda;
        let tau_task = vector(&v, "tau_task", 10);
        let tau_null = vector(&v, "tau_null", 10);
        let wrench = vector(&v, "wrench", 6);
        assert!(
            wrench.norm() > 1.0,
            "{mode}: a target away from the hand pulls"
        );
        close(&(j_bar.transpose() * &tau_task), &wrench, 1e-8, mode);
        let residual = (j_bar.transpose() * &tau_null).norm();
        assert!(
            residual <= 1e-8 * tau_null.norm().max(1.0),
            "{mode}: J_bar^T tau_null = {residual:e}"
        );
        // tau_null = P_W K_n tau0, tau = tau_task + tau_null.
        let p = matrix(&v, "projector", 10, 10);
        let tau0 = vector(&v, "tau0", 10);
        close(&(&p * (&tau0 * table2_kn(mode))), &tau_null, 1e-12, mode);
        close(
            &(&tau_task + &tau_null),
            &vector(&v, "tau", 10),
            1e-12,
            mode,
        );
        // M symmetric positive definite.
        assert!((&m - m.transpose()).norm() < 1e-12);
        assert!(m.clone().cholesky().is_some());
    }
}

#[test]
fn modes_differ_as_table_ii_says() {
    let clm = run(&["--q", Q, "--target", TARGET, "--mode", "clm"]);
    let man = run(&["--q", Q, "--target", TARGET, "--mode", "manipulation"]);
    // In Manipulation the base gets (almost) no task torque.
    let base = |v: &Value| vector(v, "tau_task", 10).rows(0, 3).norm();
    assert!(
        base(&man) < 0.05 * base(&clm),
        "{} vs {}",
        base(&man),
        base(&clm)
    );
    // Same model quantities regardless of mode.
    assert_eq!(clm["jacobian"], man["jacobian"]);
    assert_eq!(clm["wrench"], man["wrench"]);
}

#[test]
fn jacobian_matches_finite_differences_of_ee_position() {
    let q: Vec<f64> = Q.split_whitespace().map(|x| x.parse().unwrap()).collect();
    let j = matrix(&run(&["--q", Q]), "jacobian", 6, 10);
    let h = 1e-6;
    for k in 0..10 {
        let shift = |d: f64| {
            let mut qk = q.clone();
            qk[k] += d;
            let s = qk
                .iter()
                .map(|x| format!("{x:.17e}"))
                .collect::<Vec<_>>()
                .join(" ");
            vector(&run(&["--q", &s]), "ee_position", 3)
        };
        let fd = (shift(h) - shift(-h)) / (2.0 * h);
        let col = j.column(k).rows(0, 3).into_owned();
        close(&fd, &col, 1e-6, &format!("column {k}"));
    }
}

#[test]
fn given_tau0_is_used_and_no_target_means_no_wrench() {
    let t0 = "1 -2 0.5 0.1 0.2 -0.3 0.4 0 0 1";
    let v = run(&["--q", Q, "--tau0", t0, "--mode", "mlm"]);
    let want: Vec<f64> = t0.split_whitespace().map(|x| x.parse().unwrap()).collect();
    assert_eq!(vector(&v, "tau0", 10).as_slice(), &want[..]);
    assert_eq!(vector(&v, "wrench", 6).norm(), 0.0);
    assert_eq!(vector(&v, "tau_task", 10).norm(), 0.0);
    assert!(vector(&v, "tau_null", 10).norm() > 0.0);
}

#[test]
fn defaults_equal_the_shipped_sim_config() {
    let cfg = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/moca-sim.toml");
    let a = run(&["--q", Q, "--target", TARGET]);
    let b = run(&["--config", cfg, "--q", Q, "--target", TARGET]);
    assert_eq!(a["tau"], b["tau"]);
    assert_eq!(a["ee_position"], b["ee_position"]);
}

#[test]
fn bad_input_is_one_line_naming_the_argument() {
    let good_q = ["--q", Q];
    let cases: Vec<(Vec<&str>, &str, &str)> = vec![
        (vec!["--q", "0 0 0 1"], "--q", "expected 10 numbers, got 4"),
        (vec!["--q", "0 0 0 0 0 0 0 0 0 zero"], "--q", "not a number"),
        (
            vec!["--q", "0 0 0 0 0 0 0 0 0 NaN"],
            "--q",
            "not a finite number",
        ),
        (
            vec!["--q", Q, "--dq", "1 2 3"],
            "--dq",
            "expected 10 numbers",
        ),
        (vec!["--q", Q, "--mode", "flying"], "--mode", "flying"),
        (
            vec!["--q", Q, "--target", "1 2 3"],
            "--target",
            "expected 7 numbers",
        ),
        (
            vec!["--q", Q, "--target", "1 2 3 0 0 0 0"],
            "--target",
            "unit quaternion",
        ),
        (
            vec!["--q", Q, "--tau0", "1 2 inf 4 5 6 7 8 9 10"],
            "--tau0",
            "not a finite number",
        ),
        (vec!["--mode", "clm"], "--q", "required"),
        (
            vec![good_q[0], good_q[1], "--config", "/nonexistent/moca.toml"],
            "--config",
            "cannot read",
        ),
    ];
    for (args, arg, what) in cases {
        let out = Command::new(MOCA)
            .arg("inspect")
            .args(&args)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(out.stdout.is_empty(), "{args:?} printed to stdout");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(
            err.trim_end().lines().count(),
            1,
            "{args:?}: not one line: {err}"
        );
        assert!(err.contains(arg) && err.contains(what), "{args:?}: {err}");
    }
}
