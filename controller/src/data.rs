//! The per-tick workspace [`Data`] (Pinocchio-style: the [`Model`] is immutable,
//! `Data` is preallocated once and updated in place). Kinematics fills the frames,
//! Jacobians and body inertias, dynamics the arm's M_r, C_r dq_r and g_r, both
//! through [`update`](crate::kinematics::update). Public as `controller::kinematics::Data`.
//!
//! Below both `kinematics` and `dynamics` so that they share it without importing
//! each other both ways.

use nalgebra::{Isometry3, Matrix3, SMatrix, SVector, Vector3};

use crate::model::{Model, NA, NQ};

/// Preallocated per-tick workspace, updated in place (no allocation).
#[derive(Clone, Debug)]
pub struct Data {
    /// Configuration of the last update (x, y, yaw, q1..q7).
    pub q: SVector<f64, NQ>,
    /// Velocity of the last update.
    pub dq: SVector<f64, NQ>,
    /// Root link in the world.
    pub base_pose: Isometry3<f64>,
    /// Arm base frame (link0) in the world: `base_pose * model.mount`.
    pub arm_base_pose: Isometry3<f64>,
    /// TCP in the world.
    pub ee_pose: Isometry3<f64>,
    /// Whole-body Jacobian J_wb at the TCP, world frame, rows (v, w), columns (x, y, yaw, q1..q7).
    pub jacobian: SMatrix<f64, 6, NQ>,
    /// TCP twist in the world, `jacobian * dq`.
    pub ee_twist: SVector<f64, 6>,
    /// Gravity torques g_r (world gravity, flat base). Outside [`ArmData`] although it
    /// depends on q_r only: the tick's update leaves it as it was
    /// ([`update_without_gravity`](crate::kinematics::update_without_gravity)), and so
    /// does the reusing update.
    pub gravity_arm: SVector<f64, NA>,
    /// Everything that depends on the arm's angles and rates (q_r, dq_r) only, in link0.
    pub arm: ArmData,
}

/// The part of [`Data`] that depends on the arm's state (q_r, dq_r) only, all in the
/// arm's base frame (link0): a workspace updated at the same arm state holds the same
/// values bit for bit whatever the base, and
/// [`update_without_gravity_reusing`](crate::kinematics::update_without_gravity_reusing)
/// copies it whole. A field added here is copied with it; a field that depends on the
/// base (a world pose, J_wb) belongs in [`Data`].
#[derive(Clone, Copy, Debug)]
pub struct ArmData {
    /// TCP in the arm's base frame (link0).
    pub ee_pose_arm: Isometry3<f64>,
    /// The arm's Jacobian at the TCP, expressed in link0 (used for manipulability).
    pub jacobian_arm: SMatrix<f64, 6, NA>,
    /// Arm joint-space inertia M_r (CRBA, fixed arm base).
    pub mass_arm: SMatrix<f64, NA, NA>,
    /// C_r(q_r, dq_r) dq_r (RNEA without gravity, zero acceleration).
    pub coriolis_arm: SVector<f64, NA>,
    /// Rotation of link i (i = 1..7 at index i-1) in link0.
    pub link_rot: [Matrix3<f64>; NA],
    /// Origin of link i in link0.
    pub link_pos: [Vector3<f64>; NA],
    /// TCP rotation in link0.
    pub tcp_rot_arm: Matrix3<f64>,
    /// TCP position in link0.
    pub tcp_pos_arm: Vector3<f64>,
    // Joint motion subspaces in link0 at its origin: angular (axis) and linear part (p x axis).
    pub(crate) s_w: [Vector3<f64>; NA],
    pub(crate) s_v: [Vector3<f64>; NA],
    // Body inertias in link0 about its origin: mass, first moment m*c, rotational inertia.
    pub(crate) body_m: [f64; NA],
    pub(crate) body_h: [Vector3<f64>; NA],
    pub(crate) body_i: [Matrix3<f64>; NA],
}

impl ArmData {
    /// The joints' axes in link0 (S_w, the angular part of the motion subspaces at link0's
    /// origin), from the last model update.
    pub fn joint_axes(&self) -> &[Vector3<f64>; NA] {
        &self.s_w
    }

    /// p_i x axis_i in link0 (S_v, the linear part of the motion subspaces at link0's
    /// origin; p_i the origin of link i), from the last model update.
    pub fn joint_axis_moments(&self) -> &[Vector3<f64>; NA] {
        &self.s_v
    }
}

impl Data {
    /// A workspace for `model` (all zeros until the first [`update`](crate::kinematics::update)).
    pub fn new(_model: &Model) -> Data {
        let z3 = Vector3::zeros();
        Data {
            q: SVector::zeros(),
            dq: SVector::zeros(),
            base_pose: Isometry3::identity(),
            arm_base_pose: Isometry3::identity(),
            ee_pose: Isometry3::identity(),
            jacobian: SMatrix::zeros(),
            ee_twist: SVector::zeros(),
            gravity_arm: SVector::zeros(),
            arm: ArmData {
                ee_pose_arm: Isometry3::identity(),
                jacobian_arm: SMatrix::zeros(),
                mass_arm: SMatrix::zeros(),
                coriolis_arm: SVector::zeros(),
                link_rot: [Matrix3::identity(); NA],
                link_pos: [z3; NA],
                tcp_rot_arm: Matrix3::identity(),
                tcp_pos_arm: z3,
                s_w: [z3; NA],
                s_v: [z3; NA],
                body_m: [0.0; NA],
                body_h: [z3; NA],
                body_i: [Matrix3::zeros(); NA],
            },
        }
    }
}
