//! Arm dynamics on the fixed arm base (link0): the joint-space inertia M_r by
//! the composite-rigid-body algorithm, C_r(q_r, dq_r) dq_r and g_r by the
//! recursive Newton-Euler algorithm, and the potential energy (for checks).
//!
//! All spatial quantities are expressed in link0 at its origin (the
//! "world-frame" variant of Featherstone's algorithms, as Pinocchio uses):
//! composite inertias then add without frame changes, and every step is a few
//! 3x3 / 3-vector operations on the stack. Motion vectors are (w, v_O), force
//! vectors (n_O, f). Written by hand because no Rust crate offers these for
//! no_std without allocation; checked against finite differences and Pinocchio
//! in `controller/tests/model_*.rs`.
//!
//! Each step uses the kinematics of the last
//! [`forward_kinematics`](crate::kinematics::forward_kinematics) on the same `Data`.

use nalgebra::{Matrix3, SVector, Vector3};

use crate::chain::{arm_chain, base_pose};
use crate::data::Data;
use crate::model::{Model, NA, NQ};

/// Spatial inertia (m, h = m c, I_O) times motion (w, v): momentum (n, f) with
/// f = m v + w x h, n = I_O w + h x v.
#[inline(always)]
fn inertia_times(
    m: f64,
    h: &Vector3<f64>,
    i: &Matrix3<f64>,
    w: &Vector3<f64>,
    v: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    (i * w + h.cross(v), v * m + w.cross(h))
}

/// M_r (CRBA): fills `data.arm.mass_arm`, symmetric.
pub fn crba(model: &Model, data: &mut Data) {
    let _ = model;
    let mut cm = 0.0;
    let mut ch = Vector3::zeros();
    let mut ci = Matrix3::zeros();
    for j in (0..NA).rev() {
        cm += data.arm.body_m[j];
        ch += data.arm.body_h[j];
        ci += data.arm.body_i[j];
        let (n, f) = inertia_times(cm, &ch, &ci, &data.arm.s_w[j], &data.arm.s_v[j]);
        for i in 0..=j {
            let mij = data.arm.s_w[i].dot(&n) + data.arm.s_v[i].dot(&f);
            data.arm.mass_arm[(i, j)] = mij;
            data.arm.mass_arm[(j, i)] = mij;
        }
    }
}

/// RNEA with zero joint acceleration, arm velocity `dqr` and base (link0) spatial acceleration (0, a0).
#[inline(always)]
fn rnea(data: &Data, dqr: &[f64; NA], a0: &Vector3<f64>) -> SVector<f64, NA> {
    let mut w = Vector3::zeros();
    let mut v = Vector3::zeros();
    let mut aw = Vector3::zeros();
    let mut av = *a0;
    let mut fn_ = [Vector3::zeros(); NA];
    let mut ff = [Vector3::zeros(); NA];
    for i in 0..NA {
        let (sw, sv) = (&data.arm.s_w[i], &data.arm.s_v[i]);
        w += sw * dqr[i];
        v += sv * dqr[i];
        // a += (v x_m S) dq
        aw += w.cross(sw) * dqr[i];
        av += (w.cross(sv) + v.cross(sw)) * dqr[i];
        let (m, h, ii) = (data.arm.body_m[i], &data.arm.body_h[i], &data.arm.body_i[i]);
        let (ia_n, ia_f) = inertia_times(m, h, ii, &aw, &av);
        let (iv_n, iv_f) = inertia_times(m, h, ii, &w, &v);
        // f = I a + v x* (I v)
        fn_[i] = ia_n + w.cross(&iv_n) + v.cross(&iv_f);
        ff[i] = ia_f + w.cross(&iv_f);
    }
    let mut tau = SVector::<f64, NA>::zeros();
    let mut cn = Vector3::zeros();
    let mut cf = Vector3::zeros();
    for i in (0..NA).rev() {
        cn += fn_[i];
        cf += ff[i];
        tau[i] = data.arm.s_w[i].dot(&cn) + data.arm.s_v[i].dot(&cf);
    }
    tau
}

/// C_r(q_r, dq_r) dq_r (RNEA, no gravity, zero acceleration): fills `data.arm.coriolis_arm`.
/// Uses the arm part of `dq` = (dx, dy, dyaw, dq1..dq7); the base velocity is not part of M_r's dynamics.
pub fn rnea_coriolis(model: &Model, data: &mut Data, dq: &SVector<f64, NQ>) {
    let _ = model;
    let dqr = [dq[3], dq[4], dq[5], dq[6], dq[7], dq[8], dq[9]];
    data.arm.coriolis_arm = rnea(data, &dqr, &Vector3::zeros());
}

/// g_r (RNEA at rest with the base accelerating against gravity): fills `data.gravity_arm`.
///
/// At rest the RNEA's forward pass leaves every body with the spatial acceleration (0, a0),
/// so body i's force is (h_i x a0, m_i a0) and the backward pass sums them: tau_i =
/// S_w,i . ((sum_{j>=i} h_j) x a0) + S_v,i . (sum_{j>=i} m_j) a0. That is summed here over
/// the composite mass and first moment directly (one cross product a joint instead of the
/// RNEA's two passes with velocity terms that vanish); the same g_r to round-off.
pub fn rnea_gravity(model: &Model, data: &mut Data) {
    let r = data.arm_base_pose.rotation.to_rotation_matrix();
    let a0 = r.inverse() * (-model.gravity);
    let mut cm = 0.0;
    let mut ch = Vector3::zeros();
    for i in (0..NA).rev() {
        cm += data.arm.body_m[i];
        ch += data.arm.body_h[i];
        data.gravity_arm[i] = data.arm.s_w[i].dot(&ch.cross(&a0)) + data.arm.s_v[i].dot(&(a0 * cm));
    }
}

/// Potential energy of the arm's bodies in world gravity at q (J), for checking g_r = dV/dq_r.
pub fn potential_energy(model: &Model, q: &SVector<f64, NQ>) -> f64 {
    let mut rot = [Matrix3::identity(); NA];
    let mut pos = [Vector3::zeros(); NA];
    let qr = [q[3], q[4], q[5], q[6], q[7], q[8], q[9]];
    arm_chain(model, &qr, &mut rot, &mut pos);
    let world = base_pose(q[0], q[1], q[2]) * model.mount;
    let mut v = 0.0;
    for i in 0..NA {
        let b = &model.inertias[i];
        let c = world * nalgebra::Point3::from(pos[i] + rot[i] * b.com);
        v -= b.mass * model.gravity.dot(&c.coords);
    }
    v
}
