//! Forward kinematics and Jacobians of MOCA, and the per-tick workspace
//! [`Data`] (Pinocchio-style: the [`Model`] is immutable, `Data` is
//! preallocated once and updated in place by [`update`]).
//!
//! Conventions: q = (x, y, yaw, q1..q7); the root link is at (x, y, 0) in the
//! world, yawed by `yaw` about the world z axis; twists are (vx vy vz wx wy wz)
//! with the linear part the velocity of the TCP point.
//!
//! Internally every arm quantity is computed in the arm's base frame (link0)
//! with plain 3x3 rotations and 3-vectors (fixed size, on the stack): the
//! chain is 7 bodies, so a hand-written recursion is smaller and faster than
//! going through a general rigid-body library (none in Rust is no_std and
//! allocation-free for this).

#[allow(unused_imports)] // sin_cos in no_std builds (libm through simba)
use nalgebra::ComplexField;
use nalgebra::{
    Isometry3, Matrix3, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3,
};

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
    /// TCP in the arm's base frame (link0).
    pub ee_pose_arm: Isometry3<f64>,
    /// Whole-body Jacobian J_wb at the TCP, world frame, rows (v, w), columns (x, y, yaw, q1..q7).
    pub jacobian: SMatrix<f64, 6, NQ>,
    /// The arm's Jacobian at the TCP, expressed in link0 (used for manipulability).
    pub jacobian_arm: SMatrix<f64, 6, NA>,
    /// TCP twist in the world, `jacobian * dq`.
    pub ee_twist: SVector<f64, 6>,
    /// Arm joint-space inertia M_r (CRBA, fixed arm base).
    pub mass_arm: SMatrix<f64, NA, NA>,
    /// C_r(q_r, dq_r) dq_r (RNEA without gravity, zero acceleration).
    pub coriolis_arm: SVector<f64, NA>,
    /// Gravity torques g_r (world gravity, flat base).
    pub gravity_arm: SVector<f64, NA>,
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

impl Data {
    /// A workspace for `model` (all zeros until the first [`update`]).
    pub fn new(_model: &Model) -> Data {
        let z3 = Vector3::zeros();
        Data {
            q: SVector::zeros(),
            dq: SVector::zeros(),
            base_pose: Isometry3::identity(),
            arm_base_pose: Isometry3::identity(),
            ee_pose: Isometry3::identity(),
            ee_pose_arm: Isometry3::identity(),
            jacobian: SMatrix::zeros(),
            jacobian_arm: SMatrix::zeros(),
            ee_twist: SVector::zeros(),
            mass_arm: SMatrix::zeros(),
            coriolis_arm: SVector::zeros(),
            gravity_arm: SVector::zeros(),
            link_rot: [Matrix3::identity(); NA],
            link_pos: [z3; NA],
            tcp_rot_arm: Matrix3::identity(),
            tcp_pos_arm: z3,
            s_w: [z3; NA],
            s_v: [z3; NA],
            body_m: [0.0; NA],
            body_h: [z3; NA],
            body_i: [Matrix3::zeros(); NA],
        }
    }
}

/// Rotation of joint i's frame in its parent's frame at angle `qi`: origin rotation times the joint rotation.
#[inline(always)]
fn joint_rot(model: &Model, i: usize, qi: f64) -> Matrix3<f64> {
    let (s, c) = qi.sin_cos();
    let a = &model.origin_rot[i];
    if model.axis_z[i] {
        // a * Rz(q), by columns.
        let c0 = a.column(0) * c + a.column(1) * s;
        let c1 = a.column(1) * c - a.column(0) * s;
        Matrix3::from_columns(&[c0, c1, a.column(2).into_owned()])
    } else {
        let k = model.joint_axes[i].cross_matrix();
        a * (Matrix3::identity() + k * s + k * k * (1.0 - c))
    }
}

/// The arm chain in link0: rotations and origins of links 1..7 for arm angles `q_r`.
#[inline(always)]
pub(crate) fn arm_chain(
    model: &Model,
    q_r: &[f64; NA],
    rot: &mut [Matrix3<f64>; NA],
    pos: &mut [Vector3<f64>; NA],
) {
    let mut r_prev = Matrix3::identity();
    let mut p_prev = Vector3::zeros();
    for i in 0..NA {
        let t = &model.joint_origins[i].translation.vector;
        let p = p_prev + r_prev * t;
        let r = r_prev * joint_rot(model, i, q_r[i]);
        rot[i] = r;
        pos[i] = p;
        r_prev = r;
        p_prev = p;
    }
}

#[inline(always)]
fn arm_angles(q: &SVector<f64, NQ>) -> [f64; NA] {
    [q[3], q[4], q[5], q[6], q[7], q[8], q[9]]
}

/// Root link pose in the world for base coordinates (x, y, yaw).
pub fn base_pose(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x, y, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
    )
}

fn iso_from(r: &Matrix3<f64>, p: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(*p),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r)),
    )
}

/// Forward kinematics at `q`: link frames in link0, the TCP in link0 and in the world,
/// the joints' motion subspaces and the bodies' inertias in link0 (needed by
/// [`compute_jacobian`] and the dynamics).
pub fn forward_kinematics(model: &Model, data: &mut Data, q: &SVector<f64, NQ>) {
    data.q = *q;
    let qr = arm_angles(q);
    arm_chain(model, &qr, &mut data.link_rot, &mut data.link_pos);
    for i in 0..NA {
        let r = &data.link_rot[i];
        let p = data.link_pos[i];
        let w = r * model.joint_axes[i].into_inner();
        data.s_w[i] = w;
        data.s_v[i] = p.cross(&w);
        let b = &model.inertias[i];
        let c = p + r * b.com;
        data.body_m[i] = b.mass;
        data.body_h[i] = c * b.mass;
        data.body_i[i] = r * b.inertia_com * r.transpose()
            + (Matrix3::identity() * c.norm_squared() - c * c.transpose()) * b.mass;
    }
    let r7 = data.link_rot[NA - 1];
    data.tcp_rot_arm = r7 * model.tcp_rot;
    data.tcp_pos_arm = data.link_pos[NA - 1] + r7 * model.tcp.translation.vector;
    data.ee_pose_arm = iso_from(&data.tcp_rot_arm, &data.tcp_pos_arm);
    data.base_pose = base_pose(q[0], q[1], q[2]);
    data.arm_base_pose = data.base_pose * model.mount;
    data.ee_pose = data.arm_base_pose * data.ee_pose_arm;
}

/// The Jacobians at the TCP (`jacobian_arm` in link0, `jacobian` = J_wb in the world)
/// from the last [`forward_kinematics`].
pub fn compute_jacobian(model: &Model, data: &mut Data) {
    let _ = model;
    let pt = data.tcp_pos_arm;
    let rw = data
        .arm_base_pose
        .rotation
        .to_rotation_matrix()
        .into_inner();
    for i in 0..NA {
        let w = data.s_w[i];
        let v = w.cross(&(pt - data.link_pos[i]));
        data.jacobian_arm.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
        data.jacobian_arm.fixed_view_mut::<3, 1>(3, i).copy_from(&w);
        data.jacobian
            .fixed_view_mut::<3, 1>(0, 3 + i)
            .copy_from(&(rw * v));
        data.jacobian
            .fixed_view_mut::<3, 1>(3, 3 + i)
            .copy_from(&(rw * w));
    }
    let p = data.ee_pose.translation.vector;
    let (x, y) = (data.q[0], data.q[1]);
    let mut base = SMatrix::<f64, 6, 3>::zeros();
    base[(0, 0)] = 1.0;
    base[(1, 1)] = 1.0;
    base[(0, 2)] = -(p.y - y);
    base[(1, 2)] = p.x - x;
    base[(5, 2)] = 1.0;
    data.jacobian.fixed_view_mut::<6, 3>(0, 0).copy_from(&base);
}

/// Everything for one tick at (q, dq): kinematics, Jacobians, TCP twist, M_r, C_r dq_r, g_r.
/// No allocation, no panic (non-finite input gives non-finite output).
pub fn update(model: &Model, data: &mut Data, q: &SVector<f64, NQ>, dq: &SVector<f64, NQ>) {
    forward_kinematics(model, data, q);
    compute_jacobian(model, data);
    data.dq = *dq;
    data.ee_twist = data.jacobian * dq;
    crate::dynamics::crba(model, data);
    crate::dynamics::rnea_coriolis(model, data, dq);
    crate::dynamics::rnea_gravity(model, data);
}

/// Translational rows of the arm's Jacobian at the TCP in link0 for arm angles `q_r`
/// (for the manipulability and its gradient, eqs. 32-33). Allocation-free.
pub fn arm_translational_jacobian(model: &Model, q_r: &SVector<f64, NA>) -> SMatrix<f64, 3, NA> {
    let mut rot = [Matrix3::identity(); NA];
    let mut pos = [Vector3::zeros(); NA];
    let qr: [f64; NA] = (*q_r).into();
    arm_chain(model, &qr, &mut rot, &mut pos);
    let pt = pos[NA - 1] + rot[NA - 1] * model.tcp.translation.vector;
    let mut j = SMatrix::<f64, 3, NA>::zeros();
    for i in 0..NA {
        let w = rot[i] * model.joint_axes[i].into_inner();
        j.set_column(i, &w.cross(&(pt - pos[i])));
    }
    j
}

/// TCP pose in link0 for arm angles `q_r` (allocation-free, no `Data` needed).
pub fn tcp_pose_arm(model: &Model, q_r: &SVector<f64, NA>) -> Isometry3<f64> {
    let mut rot = [Matrix3::identity(); NA];
    let mut pos = [Vector3::zeros(); NA];
    let qr: [f64; NA] = (*q_r).into();
    arm_chain(model, &qr, &mut rot, &mut pos);
    let r = rot[NA - 1] * model.tcp_rot;
    let p = pos[NA - 1] + rot[NA - 1] * model.tcp.translation.vector;
    iso_from(&r, &p)
}
