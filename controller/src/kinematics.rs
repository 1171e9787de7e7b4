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

#[allow(unused_imports)] // sin_cos in no_std builds (libm through simba), as in `chain`
use nalgebra::ComplexField;
use nalgebra::{
    Isometry3, Matrix3, Rotation3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3,
};

use crate::chain::{arm_chain, arm_chain_sc};
use crate::dynamics::{crba, rnea_coriolis, rnea_gravity};
use crate::model::{Model, NA, NQ};

// The workspace and the base placement live below both this module and `dynamics`
// (so the dependency runs kinematics -> dynamics -> data/chain only); their public
// paths stay here.
pub use crate::chain::base_pose;
pub use crate::data::{ArmData, Data};

#[inline(always)]
fn arm_angles(q: &SVector<f64, NQ>) -> [f64; NA] {
    [q[3], q[4], q[5], q[6], q[7], q[8], q[9]]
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
    arm_chain(model, &qr, &mut data.arm.link_rot, &mut data.arm.link_pos);
    for i in 0..NA {
        let r = &data.arm.link_rot[i];
        let p = data.arm.link_pos[i];
        let w = r * model.joint_axes[i].into_inner();
        data.arm.s_w[i] = w;
        data.arm.s_v[i] = p.cross(&w);
        let b = &model.inertias[i];
        let c = p + r * b.com;
        data.arm.body_m[i] = b.mass;
        data.arm.body_h[i] = c * b.mass;
        data.arm.body_i[i] = r * b.inertia_com * r.transpose()
            + (Matrix3::identity() * c.norm_squared() - c * c.transpose()) * b.mass;
    }
    let r7 = data.arm.link_rot[NA - 1];
    data.arm.tcp_rot_arm = r7 * model.tcp_rot;
    data.arm.tcp_pos_arm = data.arm.link_pos[NA - 1] + r7 * model.tcp.translation.vector;
    data.arm.ee_pose_arm = iso_from(&data.arm.tcp_rot_arm, &data.arm.tcp_pos_arm);
    place_in_world(model, data, q);
}

/// The base-dependent part of [`forward_kinematics`]: the root, link0 and the TCP in the
/// world from `q`'s base pose and the arm frames already in `data`.
fn place_in_world(model: &Model, data: &mut Data, q: &SVector<f64, NQ>) {
    data.base_pose = base_pose(q[0], q[1], q[2]);
    data.arm_base_pose = data.base_pose * model.mount;
    data.ee_pose = data.arm_base_pose * data.arm.ee_pose_arm;
}

/// The Jacobians at the TCP (`jacobian_arm` in link0, `jacobian` = J_wb in the world)
/// from the last [`forward_kinematics`].
pub fn compute_jacobian(model: &Model, data: &mut Data) {
    let _ = model;
    arm_jacobian(data);
    world_jacobian(data);
}

/// `jacobian_arm`, the arm's Jacobian at the TCP in link0: it depends on the arm's angles
/// only (a part of [`ArmData`], taken whole by the reusing update).
fn arm_jacobian(data: &mut Data) {
    let pt = data.arm.tcp_pos_arm;
    for i in 0..NA {
        let w = data.arm.s_w[i];
        let v = w.cross(&(pt - data.arm.link_pos[i]));
        data.arm
            .jacobian_arm
            .fixed_view_mut::<3, 1>(0, i)
            .copy_from(&v);
        data.arm
            .jacobian_arm
            .fixed_view_mut::<3, 1>(3, i)
            .copy_from(&w);
    }
}

/// J_wb in the world from `jacobian_arm` and the base pose: its arm columns are
/// `jacobian_arm`'s turned by link0's rotation in the world (the same products as before
/// the split, bit for bit), its base columns x, y, yaw.
fn world_jacobian(data: &mut Data) {
    let rw = data
        .arm_base_pose
        .rotation
        .to_rotation_matrix()
        .into_inner();
    for i in 0..NA {
        let v: Vector3<f64> = data.arm.jacobian_arm.fixed_view::<3, 1>(0, i).into_owned();
        let w: Vector3<f64> = data.arm.jacobian_arm.fixed_view::<3, 1>(3, i).into_owned();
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
    update_without_gravity(model, data, q, dq);
    rnea_gravity(model, data);
}

/// [`update`] without the gravity torques g_r (`data.gravity_arm` is left as it was):
/// for the controller's tick, which never reads them (FCI compensates gravity; the
/// command is tau_r + C_r dq_r). Everything else bit for bit as [`update`].
pub fn update_without_gravity(
    model: &Model,
    data: &mut Data,
    q: &SVector<f64, NQ>,
    dq: &SVector<f64, NQ>,
) {
    forward_kinematics(model, data, q);
    compute_jacobian(model, data);
    data.dq = *dq;
    data.ee_twist = data.jacobian * dq;
    crba(model, data);
    rnea_coriolis(model, data, dq);
}

/// True when `data`'s last update was at the arm angles and rates of (`q`, `dq`), bit for
/// bit (the base's entries may differ).
pub fn same_arm_state(data: &Data, q: &SVector<f64, NQ>, dq: &SVector<f64, NQ>) -> bool {
    (3..NQ)
        .all(|i| data.q[i].to_bits() == q[i].to_bits() && data.dq[i].to_bits() == dq[i].to_bits())
}

/// [`update_without_gravity`] reusing the arm's part of another workspace `arm` that was
/// updated at the same arm angles and rates (bit for bit, [`same_arm_state`]; the base may
/// differ), e.g. a simulator's model of the same arm at the state it reports: the frames in
/// link0, J_r, M_r and C_r dq_r depend on (q_r, dq_r) only, so [`Data::arm`] ([`ArmData`])
/// is copied whole and only the
/// base-dependent part (world poses, J_wb, the TCP twist) is computed. The result is the
/// same, bit for bit, as [`update_without_gravity`]'s (`gravity_arm` is left as it was). With
/// `arm` None or at another arm state it is [`update_without_gravity`]. Returns whether
/// `arm` was used.
pub fn update_without_gravity_reusing(
    model: &Model,
    data: &mut Data,
    q: &SVector<f64, NQ>,
    dq: &SVector<f64, NQ>,
    arm: Option<&Data>,
) -> bool {
    let Some(src) = arm.filter(|a| same_arm_state(a, q, dq)) else {
        update_without_gravity(model, data, q, dq);
        return false;
    };
    data.q = *q;
    data.arm = src.arm;
    place_in_world(model, data, q);
    world_jacobian(data);
    data.dq = *dq;
    data.ee_twist = data.jacobian * dq;
    true
}

/// Translational rows of the arm's Jacobian at the TCP in link0 for arm angles `q_r`
/// (for the manipulability and its gradient, eqs. 32-33). Allocation-free.
pub fn arm_translational_jacobian(model: &Model, q_r: &SVector<f64, NA>) -> SMatrix<f64, 3, NA> {
    let mut rot = [Matrix3::identity(); NA];
    let mut pos = [Vector3::zeros(); NA];
    let qr: [f64; NA] = (*q_r).into();
    arm_chain(model, &qr, &mut rot, &mut pos);
    translational_jacobian_of_chain(model, &rot, &pos)
}

/// Below this |offset| (rad) [`ArmAngles::translational_jacobian_at_offset`] takes the
/// offset's sine and cosine from their series: the first term left out, |d|^7 / 5040 or
/// d^6 / 720, is below 2e-21, under a rounding of the result.
const SMALL_OFFSET: f64 = 1e-3;

/// The arm angles q_r with their sines and cosines, for many translational Jacobians at
/// small offsets from q_r ((33)'s central differences: six a tick where the analytic
/// gradient declines): sin and cos of q_r + d by the angle-addition formulas, the offset's
/// own from a short series, instead of 7 `sin_cos` for each Jacobian. The same Jacobian as
/// [`arm_translational_jacobian`] at q_r + d up to a few roundings (worst 5.6e-16 m over
/// offsets of 1e-8..1 rad in `tests/wbc_manip_gradient.rs`, which asserts < 2e-15).
#[derive(Debug, Clone, Copy)]
pub struct ArmAngles {
    sc: [(f64, f64); NA],
}

impl ArmAngles {
    /// sin and cos of each of `q_r`.
    pub fn new(q_r: &SVector<f64, NA>) -> Self {
        ArmAngles {
            sc: core::array::from_fn(|i| q_r[i].sin_cos()),
        }
    }

    /// [`arm_translational_jacobian`] at q_r + `d`.
    pub fn translational_jacobian_at_offset(
        &self,
        model: &Model,
        d: &SVector<f64, NA>,
    ) -> SMatrix<f64, 3, NA> {
        let sc: [(f64, f64); NA] = core::array::from_fn(|i| {
            let (s0, c0) = self.sc[i];
            let x = d[i];
            let (sd, cd) = if x.abs() < SMALL_OFFSET {
                let x2 = x * x;
                (
                    x * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0)),
                    1.0 - x2 / 2.0 * (1.0 - x2 / 12.0),
                )
            } else {
                x.sin_cos()
            };
            (s0 * cd + c0 * sd, c0 * cd - s0 * sd)
        });
        let mut rot = [Matrix3::identity(); NA];
        let mut pos = [Vector3::zeros(); NA];
        arm_chain_sc(model, &sc, &mut rot, &mut pos);
        translational_jacobian_of_chain(model, &rot, &pos)
    }
}

/// The translational Jacobian at the TCP from the chain's rotations and origins.
#[inline(always)]
fn translational_jacobian_of_chain(
    model: &Model,
    rot: &[Matrix3<f64>; NA],
    pos: &[Vector3<f64>; NA],
) -> SMatrix<f64, 3, NA> {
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
