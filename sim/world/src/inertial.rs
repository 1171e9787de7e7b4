//! The arm rides on the base: when the base accelerates or turns, the arm's
//! links feel the d'Alembert forces of the non-inertial frame they sit in. The
//! real Panda's own gravity compensation knows nothing of them, so on MOCA they
//! act on the arm as disturbances; this module computes them for the sim. (The
//! converse, the arm pushing the base, is left out as the paper assumes.)
//!
//! For each link i with mass m_i and centre of mass r_i (relative to the base
//! origin, on the yaw axis), relative velocity v_i = J_i dq, in the frame of the
//! base that translates with acceleration a and turns about the vertical z with
//! rate w and angular acceleration alpha:
//!
//! `F_i = -m_i (a + alpha z x r_i + w z x (w z x r_i) + 2 w z x v_i)`,
//! `tau = sum_i J_i^T F_i`, J_i the link's centre-of-mass Jacobian.
//!
//! Point-mass approximation: the links' rotational inertia about their own
//! centres of mass is left out of the yaw terms (it enters only through
//! alpha and w^2 and is small for the Panda's slender links); the translational
//! part is exact (a uniform acceleration acts like gravity, which only sees
//! mass and centre of mass) and is checked against the model's RNEA.

use controller::kinematics::Data;
use controller::model::Model;
use nalgebra::{Matrix3, Vector3};

use super::arm::{Vec7, N};

/// The base's motion at one instant, in the world frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseMotion {
    /// Acceleration of the base origin (x, y) in the world (m/s^2).
    pub accel: [f64; 2],
    /// Yaw rate (rad/s).
    pub yaw_rate: f64,
    /// Yaw acceleration (rad/s^2).
    pub yaw_accel: f64,
}

/// Joint torques of the inertial forces that the base's `motion` exerts on the
/// arm's links, at the configuration and velocities of `data` (arm part `dq`).
pub fn base_inertial_torque(model: &Model, data: &Data, motion: &BaseMotion, dq: &Vec7) -> Vec7 {
    let mut tau = Vec7::zeros();
    if motion.accel == [0.0; 2] && motion.yaw_rate == 0.0 && motion.yaw_accel == 0.0 {
        return tau; // a base at rest (or moving uniformly straight) exerts nothing
    }
    let r0: Matrix3<f64> = data
        .arm_base_pose
        .rotation
        .to_rotation_matrix()
        .into_inner();
    let r0t = r0.transpose();
    let z = r0t * Vector3::z();
    let a = r0t * Vector3::new(motion.accel[0], motion.accel[1], 0.0);
    let (w, alpha) = (motion.yaw_rate, motion.yaw_accel);
    let d0 = r0t * (data.arm_base_pose.translation.vector - data.base_pose.translation.vector);
    // O(N) instead of the columns of every J_i: with W_i = sum_{j<=i} axis_j dq_j and U_i =
    // sum_{j<=i} (p_j x axis_j) dq_j, v_i = J_i dq = W_i x c_i + U_i; and tau_j = sum_{i>=j}
    // (axis_j x (c_i - p_j)) . F_i = axis_j . (N_j - p_j x F_j) with the suffix sums N_j =
    // sum_{i>=j} c_i x F_i, F_j = sum_{i>=j} F_i (the same sums in another order).
    let wz = z * w;
    let za = z * alpha;
    let mut f = [Vector3::zeros(); N];
    let mut cs = [Vector3::zeros(); N];
    let (mut ww, mut uu) = (Vector3::zeros(), Vector3::zeros());
    for i in 0..N {
        // The joint's axis and p x axis in link0 are the model update's S_w and S_v
        // (`ArmData::joint_axes`, `joint_axis_moments`): the same products, bit for bit.
        let ax = data.arm.joint_axes()[i];
        let p = data.arm.link_pos[i];
        ww += ax * dq[i];
        uu += data.arm.joint_axis_moments()[i] * dq[i];
        let b = &model.inertias[i];
        if b.mass == 0.0 {
            continue;
        }
        let c = p + data.arm.link_rot[i] * b.com;
        let v = ww.cross(&c) + uu;
        let r = d0 + c;
        let acc = a + za.cross(&r) + wz.cross(&wz.cross(&r)) + wz.cross(&v) * 2.0;
        f[i] = acc * -b.mass;
        cs[i] = c;
    }
    let (mut nn, mut ff) = (Vector3::zeros(), Vector3::zeros());
    for j in (0..N).rev() {
        nn += cs[j].cross(&f[j]);
        ff += f[j];
        tau[j] = data.arm.joint_axes()[j].dot(&(nn - data.arm.link_pos[j].cross(&ff)));
    }
    tau
}
