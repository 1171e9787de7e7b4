//! tau_0 parts: the joint-limit index gradient vs finite differences; Manip vs an
//! independent eigenvalue computation; and the base manipulability gradient (32)-(33)
//! vs an independent finite difference that moves the base and re-solves the arm's
//! inverse kinematics so the TCP stays put. The arm here is a self-contained Panda
//! (robot.md's table), independent of the crate's model.
mod wbc_common;
use controller::nullspace::*;
use controller::wbc::{Matrix3x7, Matrix6x7, Vector7};
use nalgebra::{Matrix3, Rotation3, Vector3, Vector6};
use wbc_common::*;

const Q_MIN: [f64; 7] = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
const Q_MAX: [f64; 7] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];

/// Panda joints (xyz, rpy) from robot.md, then flange 0.107 and a TCP 0.12 beyond.
const JOINTS: [([f64; 3], [f64; 3]); 7] = [
    ([0.0, 0.0, 0.333], [0.0, 0.0, 0.0]),
    ([0.0, 0.0, 0.0], [-std::f64::consts::FRAC_PI_2, 0.0, 0.0]),
    ([0.0, -0.316, 0.0], [std::f64::consts::FRAC_PI_2, 0.0, 0.0]),
    ([0.0825, 0.0, 0.0], [std::f64::consts::FRAC_PI_2, 0.0, 0.0]),
    (
        [-0.0825, 0.384, 0.0],
        [-std::f64::consts::FRAC_PI_2, 0.0, 0.0],
    ),
    ([0.0, 0.0, 0.0], [std::f64::consts::FRAC_PI_2, 0.0, 0.0]),
    ([0.088, 0.0, 0.0], [std::f64::consts::FRAC_PI_2, 0.0, 0.0]),
];
const TCP_Z: f64 = 0.107 + 0.12;
/// Arm base (link0) on the mobile base.
const MOUNT: [f64; 3] = [0.2, 0.0, 0.45];

/// TCP (R, p) in link0.
fn fk_arm(q: &Vector7) -> (Matrix3<f64>, Vector3<f64>) {
    let mut r = Matrix3::identity();
    let mut p = Vector3::zeros();
    for i in 0..7 {
        let (xyz, rpy) = JOINTS[i];
        p += r * Vector3::from(xyz);
        r *= Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).into_inner();
        r *= Rotation3::from_axis_angle(&Vector3::z_axis(), q[i]).into_inner();
    }
    p += r * Vector3::new(0.0, 0.0, TCP_Z);
    (r, p)
}

/// TCP (R, p) in the world for base (x, y, yaw).
fn fk_world(base: &Vector3<f64>, q: &Vector7) -> (Matrix3<f64>, Vector3<f64>) {
    let rb = Rotation3::from_axis_angle(&Vector3::z_axis(), base.z).into_inner();
    let pb = Vector3::new(base.x, base.y, 0.0) + rb * Vector3::from(MOUNT);
    let (r, p) = fk_arm(q);
    (rb * r, pb + rb * p)
}

fn log_so3(r: &Matrix3<f64>) -> Vector3<f64> {
    // Through the quaternion: robust near the identity (acos-based logs give NaN there).
    nalgebra::UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r))
        .scaled_axis()
}

/// 6x7 arm Jacobian in the world at the TCP, by central differences of fk_world.
fn arm_jacobian_world(base: &Vector3<f64>, q: &Vector7) -> Matrix6x7 {
    let h = 1e-6;
    let mut j = Matrix6x7::zeros();
    for i in 0..7 {
        let mut qp = *q;
        let mut qm = *q;
        qp[i] += h;
        qm[i] -= h;
        let (rp, pp) = fk_world(base, &qp);
        let (rm, pm) = fk_world(base, &qm);
        let v = (pp - pm) / (2.0 * h);
        let w = log_so3(&(rp * rm.transpose())) / (2.0 * h);
        j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
        j.fixed_view_mut::<3, 1>(3, i).copy_from(&w);
    }
    j
}

/// 3x7 translational Jacobian in link0 by central differences.
fn jt_arm(q: &Vector7) -> Matrix3x7 {
    let h = 1e-6;
    let mut j = Matrix3x7::zeros();
    for i in 0..7 {
        let mut qp = *q;
        let mut qm = *q;
        qp[i] += h;
        qm[i] -= h;
        j.set_column(i, &((fk_arm(&qp).1 - fk_arm(&qm).1) / (2.0 * h)));
    }
    j
}

fn random_q(rng: &mut Rng) -> Vector7 {
    Vector7::from_fn(|i, _| {
        let m = 0.5 * (Q_MIN[i] + Q_MAX[i]);
        let r = 0.35 * (Q_MAX[i] - Q_MIN[i]);
        rng.range(m - r, m + r)
    })
}

#[test]
fn joint_limit_index_gradient_matches_finite_differences() {
    let mut rng = Rng::new(30);
    let (lo, hi) = (Vector7::from(Q_MIN), Vector7::from(Q_MAX));
    for _ in 0..1000 {
        let q = random_q(&mut rng);
        let g = joint_limit_index_gradient(&q, &lo, &hi);
        let w = joint_limit_index(&q, &lo, &hi);
        // Inside the limits every term is at most (1/2)^2: omega in [-1/8, 0].
        assert!((-0.125 - 1e-12..=0.0).contains(&w));
        for i in 0..7 {
            let h = 1e-6;
            let mut qp = q;
            let mut qm = q;
            qp[i] += h;
            qm[i] -= h;
            let fd =
                (joint_limit_index(&qp, &lo, &hi) - joint_limit_index(&qm, &lo, &hi)) / (2.0 * h);
            assert!((g[i] - fd).abs() < 1e-8, "joint {i}: {} vs {fd}", g[i]);
        }
    }
    // At the middle of the ranges omega is maximal (0) and the gradient vanishes.
    let mid = (lo + hi) * 0.5;
    assert_eq!(joint_limit_index(&mid, &lo, &hi), 0.0);
    assert_eq!(joint_limit_index_gradient(&mid, &lo, &hi), Vector7::zeros());
}

/// Eigenvalues of a symmetric 3x3 by the closed-form trigonometric method.
fn eig3(a: &Matrix3<f64>) -> [f64; 3] {
    let p1 = a[(0, 1)].powi(2) + a[(0, 2)].powi(2) + a[(1, 2)].powi(2);
    let q = a.trace() / 3.0;
    let p2 = (a[(0, 0)] - q).powi(2) + (a[(1, 1)] - q).powi(2) + (a[(2, 2)] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    let b = (a - Matrix3::identity() * q) / p;
    let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let e1 = q + 2.0 * p * phi.cos();
    let e3 = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    [e1, 3.0 * q - e1 - e3, e3]
}

#[test]
fn manipulability_matches_eigenvalues_of_j_jt() {
    let mut rng = Rng::new(31);
    for _ in 0..1000 {
        let j = jt_arm(&random_q(&mut rng));
        let e = eig3(&(j * j.transpose()));
        let (lo, hi) = (
            e.iter().cloned().fold(f64::INFINITY, f64::min),
            e.iter().cloned().fold(0.0, f64::max),
        );
        let want = (lo.max(0.0) / hi).sqrt();
        let got = manipulability(&j);
        assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        let svd = manipulability_svd(&j);
        assert!((got - svd).abs() < 1e-10, "closed form {got} vs SVD {svd}");
        assert!((0.0..=1.0).contains(&got));
    }
    assert_eq!(manipulability(&Matrix3x7::zeros()), 0.0);
    // Degenerate spectra: isotropic (ratio 1), rank 2 (ratio 0), near-repeated.
    let mut iso = Matrix3x7::zeros();
    for i in 0..3 {
        iso[(i, i)] = 0.7;
    }
    assert!((manipulability(&iso) - 1.0).abs() < 1e-12);
    let mut r2 = iso;
    r2[(2, 2)] = 0.0;
    assert!(manipulability(&r2) < 1e-7);
    let mut near = iso;
    near[(1, 1)] = 0.7 * (1.0 + 1e-9);
    assert!((manipulability(&near) - manipulability_svd(&near)).abs() < 1e-8);
    assert_eq!(manipulability(&Matrix3x7::repeat(f64::NAN)), 0.0);
}

/// Move the base by `d` along dof k (x, y, yaw) and re-solve the arm so that the TCP's
/// world pose is unchanged (Newton on the full pose error).
fn arm_after_base_move(base: &Vector3<f64>, q: &Vector7, k: usize, d: f64) -> Vector7 {
    let (r0, p0) = fk_world(base, q);
    let mut b = *base;
    b[k] += d;
    let mut qn = *q;
    for _ in 0..50 {
        let (r, p) = fk_world(&b, &qn);
        let mut e = Vector6::zeros();
        e.fixed_rows_mut::<3>(0).copy_from(&(p0 - p));
        e.fixed_rows_mut::<3>(3)
            .copy_from(&log_so3(&(r0 * r.transpose())));
        if e.norm() < 1e-14 {
            break;
        }
        let j = arm_jacobian_world(&b, &qn);
        let pinv = j.transpose() * (j * j.transpose()).try_inverse().unwrap();
        qn += pinv * e;
    }
    qn
}

#[test]
fn base_manipulability_gradient_matches_independent_finite_difference() {
    let mut rng = Rng::new(32);
    let mut worst = 0.0f64;
    let mut n = 0;
    while n < 40 {
        let q = random_q(&mut rng);
        let base = Vector3::new(
            rng.range(-1.0, 1.0),
            rng.range(-1.0, 1.0),
            rng.range(-3.0, 3.0),
        );
        let jr = arm_jacobian_world(&base, &q);
        let sv = (jr * jr.transpose()).symmetric_eigenvalues();
        if sv.min() < 1e-3 {
            continue; // stay away from arm singularities for the IK reference
        }
        n += 1;
        let (_, p_tcp) = fk_world(&base, &q);
        let r = Vector3::new(p_tcp.x - base.x, p_tcp.y - base.y, p_tcp.z);
        let g = base_manipulability_gradient(&q, &jr, &r, 1e-4, 0.0, jt_arm);
        for k in 0..3 {
            let d = 1e-4;
            let mp = manipulability(&jt_arm(&arm_after_base_move(&base, &q, k, d)));
            let mm = manipulability(&jt_arm(&arm_after_base_move(&base, &q, k, -d)));
            let fd = (mp - mm) / (2.0 * d);
            let e = (g[k] - fd).abs() / fd.abs().max(1e-2);
            worst = worst.max(e);
            assert!(
                e < 1e-3,
                "dof {k}: (32)-(33) {} vs IK finite difference {fd}",
                g[k]
            );
        }
    }
    eprintln!("worst relative error of the base manipulability gradient: {worst:.2e}");
}

/// Using the wrong lever arm (r = 0 while J_r is taken at the TCP) breaks the yaw
/// component: the check above can fail.
#[test]
fn wrong_lever_arm_is_detected() {
    let mut rng = Rng::new(33);
    let q = random_q(&mut rng);
    let base = Vector3::new(0.0, 0.0, 0.3);
    let jr = arm_jacobian_world(&base, &q);
    let (_, p_tcp) = fk_world(&base, &q);
    let r = Vector3::new(p_tcp.x - base.x, p_tcp.y - base.y, p_tcp.z);
    let good = base_manipulability_gradient(&q, &jr, &r, 1e-4, 0.0, jt_arm);
    let bad = base_manipulability_gradient(&q, &jr, &Vector3::zeros(), 1e-4, 0.0, jt_arm);
    assert!((good[2] - bad[2]).abs() > 1e-3 * good[2].abs().max(1e-3));
    assert!((good[0] - bad[0]).abs() < 1e-12, "x does not depend on r");
}

#[test]
fn tau0_assembles_gains_and_damping() {
    let cfg = NullspaceConfig {
        manipulability_gain: 2.0,
        joint_limit_gain: 3.0,
        joint_damping: controller::wbc::Vector10::repeat(0.5),
        ..NullspaceConfig::default()
    };
    let gb = Vector3::new(1.0, 2.0, 3.0);
    let gw = Vector7::repeat(1.0);
    let dq = controller::wbc::Vector10::repeat(2.0);
    let t = tau0(&cfg, &gb, &gw, &dq);
    assert_eq!(t[0], 2.0 - 1.0);
    assert_eq!(t[2], 6.0 - 1.0);
    assert_eq!(t[5], 3.0 - 1.0);
}
