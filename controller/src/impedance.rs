//! The Cartesian impedance wrench F_c = -K e - D (xdot - xdot_d) (Sec. II-B, Table III).
//!
//! The pose error e = (position error, orientation error) follows Franka's
//! `cartesian_impedance_example.cpp`: e_p = p - p_d; the current quaternion is flipped
//! if its dot product with the desired one is negative (shortest way), the error
//! quaternion is q_e = q^-1 q_d, and the orientation error is -R (x_e, y_e, z_e), i.e.
//! the vector part of q_e expressed in the world frame, with the sign that makes -K e
//! a restoring wrench. Everything is in the world frame, at the TCP.
use nalgebra::{Isometry3, Matrix6, UnitQuaternion, Vector3, Vector6};

/// Default translational stiffness K_tra (Table III), N/m.
pub const K_TRA: f64 = 600.0;
/// Default rotational stiffness K_rot (Table III), Nm/rad.
pub const K_ROT: f64 = 30.0;

/// K = blockdiag(K_tra I3, K_rot I3).
pub fn stiffness(k_tra: &Vector3<f64>, k_rot: &Vector3<f64>) -> Matrix6<f64> {
    let mut d = Vector6::zeros();
    d.fixed_rows_mut::<3>(0).copy_from(k_tra);
    d.fixed_rows_mut::<3>(3).copy_from(k_rot);
    Matrix6::from_diagonal(&d)
}

/// Table III stiffness: blockdiag(600 I3, 30 I3).
pub fn default_stiffness() -> Matrix6<f64> {
    stiffness(&Vector3::repeat(K_TRA), &Vector3::repeat(K_ROT))
}

/// Pose error e (6) of `pose` w.r.t. `target`, as in Franka's Cartesian impedance example.
pub fn pose_error(pose: &Isometry3<f64>, target: &Isometry3<f64>) -> Vector6<f64> {
    let mut e = Vector6::zeros();
    e.fixed_rows_mut::<3>(0)
        .copy_from(&(pose.translation.vector - target.translation.vector));
    let qd = target.rotation;
    let mut q = pose.rotation;
    if qd.coords.dot(&q.coords) < 0.0 {
        q = UnitQuaternion::new_unchecked(-q.into_inner());
    }
    let qe = q.inverse() * qd;
    let v = Vector3::new(qe.i, qe.j, qe.k);
    e.fixed_rows_mut::<3>(3).copy_from(&(-(pose.rotation * v)));
    e
}

/// F_c = -K e - D (xdot - xdot_d) (Sec. II-B; Franka-style pose error).
pub fn wrench(
    pose: &Isometry3<f64>,
    target: &Isometry3<f64>,
    twist: &Vector6<f64>,
    target_twist: &Vector6<f64>,
    k: &Matrix6<f64>,
    d: &Matrix6<f64>,
) -> Vector6<f64> {
    let e = pose_error(pose, target);
    -(k * e) - d * (twist - target_twist)
}
