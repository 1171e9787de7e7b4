//! The Cartesian impedance wrench F_c = -K e - D (xdot - xdot_d) (Sec. II-B, Table III).
//!
//! The pose error e = (position error, orientation error): e_p = p - p_d; the current
//! quaternion is flipped if its dot product with the desired one is negative (shortest
//! way), the error quaternion is q_e = q^-1 q_d, as in Franka's
//! `cartesian_impedance_example.cpp`. The orientation error is the rotation vector of
//! q_e (log map: angle times axis, theta = 2 atan2(|v|, w)), expressed in the world frame,
//! with the sign that makes -K e a restoring wrench. Franka's example uses the vector
//! part v = sin(theta/2) axis instead, whose small-angle stiffness is K_rot / 2: with it
//! Table III's K_rot = 30 Nm/rad would act as 15 Nm/rad and the damping designed for 30
//! would give a damping ratio near 1 instead of 0.7 (issue 13). With the log map the
//! stiffness is K_rot at every angle up to pi (measured from a step response in the sim:
//! `bridge/tests/step_response.rs`). Everything is in the world frame, at the TCP.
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
    e.fixed_rows_mut::<3>(3)
        .copy_from(&(-(pose.rotation * (v * log_scale(v.norm(), qe.w)))));
    e
}

/// theta / |v| for the unit quaternion (w, v), w >= 0: the factor that turns the vector
/// part into the rotation vector theta * axis (log map). 2 in the small-angle limit
/// (series 2 + |v|^2 / 3 below 1e-4, exact to round-off there).
fn log_scale(norm_v: f64, w: f64) -> f64 {
    if norm_v < 1e-4 {
        2.0 + norm_v * norm_v / 3.0
    } else {
        2.0 * nalgebra::RealField::atan2(norm_v, w) / norm_v
    }
}

/// F_c = -K e - D (xdot - xdot_d) (Sec. II-B; rotation-vector orientation error).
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, Unit};

    /// The orientation error is the world-frame rotation vector from the target to the
    /// pose, log(R R_d^T), at small and large angles (independent: nalgebra's scaled axis).
    #[test]
    fn orientation_error_is_the_rotation_vector() {
        let target = Isometry3::from_parts(
            Translation3::new(0.3, -0.1, 0.9),
            UnitQuaternion::from_euler_angles(0.4, -1.1, 2.0),
        );
        for (k, angle) in [1e-9, 1e-5, 1e-3, 0.1, 0.5, 1.5, 2.5, 3.1]
            .iter()
            .enumerate()
        {
            let axis = Unit::new_normalize(Vector3::new(0.3 + k as f64, -0.7, 0.2 * k as f64));
            let rot = UnitQuaternion::from_axis_angle(&axis, *angle) * target.rotation;
            let pose = Isometry3::from_parts(target.translation, rot);
            let e = pose_error(&pose, &target);
            let expected = (rot * target.rotation.inverse()).scaled_axis();
            let err = (e.fixed_rows::<3>(3) - expected).norm();
            assert!(
                err <= 1e-12 * angle.max(1e-3),
                "angle {angle}: error {err:e}"
            );
            assert!((e.fixed_rows::<3>(3).norm() - angle).abs() <= 1e-12);
        }
    }

    /// The restoring torque for a small rotation theta is K_rot theta (Table III), not
    /// K_rot theta / 2 (Franka's vector-part error).
    #[test]
    fn small_angle_torque_is_k_rot_times_angle() {
        let target = Isometry3::identity();
        let theta = 0.01;
        let pose = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
        );
        let w = wrench(
            &pose,
            &target,
            &Vector6::zeros(),
            &Vector6::zeros(),
            &default_stiffness(),
            &Matrix6::zeros(),
        );
        assert!((w[5] + K_ROT * theta).abs() < 1e-12, "torque {}", w[5]);
    }
}
