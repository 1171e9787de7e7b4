//! The secondary-task command tau_0 (Sec. IV, eqs. 32-34).
//!
//! tau_0 = [g_m * dManip/dq_v ; g_w * d omega/dq_r] - d_n (*) dq, where
//! - the base part is the manipulability gradient over the base's x, y, yaw (33), each
//!   base displacement mapped to the arm joints that keep the end-effector fixed by (32):
//!   analytic ([`base_manipulability_gradient_analytic`], through dJ/dq and the
//!   eigenvectors of J J^T), by central differences where that declines
//!   ([`base_manipulability_gradient`], also the tests' reference);
//! - the arm part is the analytic gradient of the joint-limit index omega (34);
//! - d_n (*) dq is an optional joint damping in the nullspace (not in the paper; common
//!   practice against nullspace drift). It is added to tau_0 before the gain K_n, so the
//!   effective damping is K_n d_n; default d_n = 0.02 s on the arm joints (2 Nm s/rad at
//!   K_n = 100) and 0 on the base (the admittance has its own D_v).
use crate::wbc::{Matrix3x7, Matrix6x7, Vector10, Vector7};
use nalgebra::{Vector3, Vector6, SVD};

/// omega(q_r) = -1/(2n) sum ((q_i - qbar_i) / (q_max,i - q_min,i))^2, n = 7 (34).
pub fn joint_limit_index(q: &Vector7, q_min: &Vector7, q_max: &Vector7) -> f64 {
    let mut acc = 0.0;
    for i in 0..7 {
        let mid = 0.5 * (q_min[i] + q_max[i]);
        let x = (q[i] - mid) / (q_max[i] - q_min[i]);
        acc += x * x;
    }
    -acc / 14.0
}

/// d omega / d q_i = -(q_i - qbar_i) / (n (q_max,i - q_min,i)^2), n = 7 (gradient of 34).
pub fn joint_limit_index_gradient(q: &Vector7, q_min: &Vector7, q_max: &Vector7) -> Vector7 {
    let mut g = Vector7::zeros();
    for i in 0..7 {
        let mid = 0.5 * (q_min[i] + q_max[i]);
        let r = q_max[i] - q_min[i];
        g[i] = -(q[i] - mid) / (7.0 * r * r);
    }
    g
}

/// Manip = sigma_min / sigma_max of the 3x7 translational arm Jacobian (Sec. IV, after 33).
///
/// The singular values are sigma_i = sqrt(lambda_i(J J^T)); the eigenvalues of the 3x3
/// symmetric J J^T come in closed form (Smith 1961, trigonometric solution of the
/// characteristic cubic), ~15x faster than nalgebra's 3x7 SVD ([`manipulability_svd`],
/// the reference the tests compare with, to 1e-10). Squaring costs accuracy only for
/// sigma_min below ~1e-7 sigma_max, where Manip is ~0 either way. 0 for a zero or
/// non-finite J.
pub fn manipulability(jt: &Matrix3x7) -> f64 {
    let a = jt * jt.transpose();
    let (lo, hi) = symmetric3_eigen_extremes(&a);
    if hi > 0.0 && hi.is_finite() && lo.is_finite() {
        crate::wbc::fm::sqrt(lo.max(0.0) / hi)
    } else {
        0.0
    }
}

/// sqrt(3), rounded.
const SQRT_3: f64 = 1.732_050_807_568_877_2;

/// (smallest, largest) eigenvalue of a symmetric 3x3 matrix, closed form.
fn symmetric3_eigen_extremes(a: &nalgebra::Matrix3<f64>) -> (f64, f64) {
    use nalgebra::ComplexField;
    let p1 = a[(0, 1)] * a[(0, 1)] + a[(0, 2)] * a[(0, 2)] + a[(1, 2)] * a[(1, 2)];
    let q = a.trace() / 3.0;
    let (d0, d1, d2) = (a[(0, 0)] - q, a[(1, 1)] - q, a[(2, 2)] - q);
    let p2 = d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * p1;
    if p2 <= 1e-300 {
        return (q, q); // a multiple of I
    }
    let p = crate::wbc::fm::sqrt(p2 / 6.0);
    let b = (a - nalgebra::Matrix3::identity() * q) / p;
    let r = (b.determinant() * 0.5).clamp(-1.0, 1.0);
    let phi = ComplexField::acos(r) / 3.0;
    // phi in [0, pi/3]: cos(phi + 2 pi/3) = -(cos phi + sqrt 3 sin phi) / 2, a sum of two
    // non-negative terms (no cancellation), from the one sine and cosine of phi
    // ([`crate::trig::sin_cos`]; two scalar cosines were 1.1 % of a tick, perf).
    let (s, c) = crate::trig::sin_cos(phi);
    let hi = q + 2.0 * p * c;
    let lo = q - p * (c + SQRT_3 * s);
    (lo, hi)
}

/// Manip by nalgebra's fixed-size SVD with a bounded number of iterations (reference).
pub fn manipulability_svd(jt: &Matrix3x7) -> f64 {
    match SVD::try_new(*jt, false, false, f64::EPSILON, 100) {
        Some(svd) => {
            let s = svd.singular_values;
            let hi = s.max();
            let lo = s.min();
            if hi > 0.0 && hi.is_finite() {
                lo / hi
            } else {
                0.0
            }
        }
        None => 0.0,
    }
}

/// Skew-symmetric S(r) with S(r) x = r x x.
fn skew(r: &Vector3<f64>) -> nalgebra::Matrix3<f64> {
    nalgebra::Matrix3::new(0.0, -r.z, r.y, r.z, 0.0, -r.x, -r.y, r.x, 0.0)
}

/// Base part of tau_0: dManip/d(x, y, yaw) by central differences (33) with
/// Delta q_r = -J_r^+ [[I, -S(r_mr)], [0, I]] Delta Q_M (32).
///
/// `j_r` is the arm Jacobian (6x7, world orientation) taken at a reference point P, and
/// `r_mr` the vector (world frame) from the base frame's origin to P. (32) is exact
/// (the end-effector stays put to first order) whenever r_mr points to the reference
/// point of `j_r`: the paper uses the arm's base frame origin with the spatial arm
/// Jacobian; the controller uses the TCP with the TCP Jacobian (r_mr = p_tcp - p_base),
/// which is the same constraint. `step` is the base displacement (m and rad),
/// `pinv_damping` the damping of J_r^+ (0 = Moore-Penrose), `jt_of` the translational
/// arm Jacobian as a function of q_r (in any frame: Manip is rotation invariant).
pub fn base_manipulability_gradient<F>(
    q_r: &Vector7,
    j_r: &Matrix6x7,
    r_mr: &Vector3<f64>,
    step: f64,
    pinv_damping: f64,
    mut jt_of: F,
) -> Vector3<f64>
where
    F: FnMut(&Vector7) -> Matrix3x7,
{
    // q_r + (-d) is q_r - d bit for bit: the same differences as taking q_r -+ d.
    base_manipulability_gradient_at_offsets(j_r, r_mr, step, pinv_damping, |d| jt_of(&(q_r + d)))
}

/// [`base_manipulability_gradient`] with `jt_at(d)` the translational arm Jacobian at
/// q_r + d for the offsets d = +-Delta q_r,k (the controller's: from q_r's sines and
/// cosines, [`crate::kinematics::ArmAngles`]).
pub fn base_manipulability_gradient_at_offsets<F>(
    j_r: &Matrix6x7,
    r_mr: &Vector3<f64>,
    step: f64,
    pinv_damping: f64,
    mut jt_at: F,
) -> Vector3<f64>
where
    F: FnMut(&Vector7) -> Matrix3x7,
{
    let mut g = Vector3::zeros();
    // The damped J_r^+ t = J_r^T (J_r J_r^T + mu^2 I)^-1 t: one LDL^T and a solve per
    // direction, not the explicit inverse (0.2 us less); none where Cholesky would fail.
    let a = j_r * j_r.transpose() + nalgebra::Matrix6::identity() * (pinv_damping * pinv_damping);
    let Some((l, dl)) = crate::wbc::ldlt(&a) else {
        return g;
    };
    if !(step.is_finite() && step > 0.0) {
        return g;
    }
    let s = skew(r_mr);
    for k in 0..3 {
        // Delta Q_M: base x, y (linear) or yaw (angular about world z).
        let mut dqm = Vector6::zeros();
        if k < 2 {
            dqm[k] = step;
        } else {
            dqm[5] = step;
        }
        let mut t = Vector6::zeros();
        let lin = dqm.fixed_rows::<3>(0) - s * dqm.fixed_rows::<3>(3);
        t.fixed_rows_mut::<3>(0).copy_from(&lin);
        t.fixed_rows_mut::<3>(3).copy_from(&dqm.fixed_rows::<3>(3));
        crate::wbc::ldlt_solve_mut(&l, &dl, &mut t);
        let dq_r = -(j_r.transpose() * t);
        let mp = manipulability(&jt_at(&dq_r));
        let mm = manipulability(&jt_at(&-dq_r));
        g[k] = (mp - mm) / (2.0 * step);
    }
    g
}

/// Unit eigenvector of the symmetric 3x3 `a` for its simple eigenvalue `lam`: the
/// largest cross product of two rows of A - lam I.
fn symmetric3_eigenvector(a: &nalgebra::Matrix3<f64>, lam: f64) -> Option<Vector3<f64>> {
    let b = a - nalgebra::Matrix3::identity() * lam;
    let (r0, r1, r2) = (
        b.row(0).transpose(),
        b.row(1).transpose(),
        b.row(2).transpose(),
    );
    let c = [r0.cross(&r1), r0.cross(&r2), r1.cross(&r2)];
    let mut best = c[0];
    for x in &c[1..] {
        if x.norm_squared() > best.norm_squared() {
            best = *x;
        }
    }
    let n2 = best.norm_squared();
    if n2 > 0.0 && n2.is_finite() {
        Some(best / crate::wbc::fm::sqrt(n2))
    } else {
        None
    }
}

/// Smallest relative eigenvalue gap of J J^T at which [`manipulability_gradient`] answers
/// (Manip is not differentiable where sigma_min or sigma_max is repeated, and the
/// eigenvector's error grows like eps / gap).
pub const MANIP_GRADIENT_MIN_GAP: f64 = 1e-6;

/// The gap (relative to lambda_max, between all three eigenvalues of J J^T, and
/// lambda_min / lambda_max itself) from which the controller uses the analytic gradient.
/// Below it Manip bends sharply (a kink where two singular values cross or sigma_min
/// reaches 0): its exact gradient swings within a few ticks, where (33)'s central
/// difference with its step (the paper's definition) smooths it, and the door mission's
/// torque-rate limiter then clips (`bridge/tests/demo_door.rs`, with the analytic value
/// down to the minimum gap). From here on the two differ by ~1e-7 (median), more only
/// where J_r is near-singular and (32) turns the base step into a long arm step
/// (`tests/wbc_manip_gradient.rs` prints both).
pub const ANALYTIC_GRADIENT_MIN_GAP: f64 = 1e-2;

/// dManip/dq_r, analytic (gradient of Manip = sigma_min/sigma_max, Sec. IV after eq. 33).
///
/// `j_arm` is the arm's 6x7 Jacobian at the TCP for revolute joints (any one frame): rows
/// 0-2 the columns J_i = w_i x (p - p_i), rows 3-5 the axes w_i. For a serial chain
/// dJ_i/dq_j = w_j x J_i (j < i) and w_i x J_j (j >= i); with A = J J^T and u its unit
/// eigenvector for a simple eigenvalue lambda, d lambda/dq_j = 2 u^T (dJ/dq_j) J^T u, and
/// dManip = Manip/2 (d lambda_min/lambda_min - d lambda_max/lambda_max). `None` where Manip
/// is not differentiable or not safely so: sigma_min^2 or a relative eigenvalue gap below
/// `min_gap` (at least [`MANIP_GRADIENT_MIN_GAP`]; then use differences,
/// [`base_manipulability_gradient`]).
pub fn manipulability_gradient(j_arm: &Matrix6x7, min_gap: f64) -> Option<Vector7> {
    manipulability_and_gradient(j_arm, min_gap).map(|(g, _)| g)
}

/// [`manipulability_gradient`] and Manip itself (bit for bit [`manipulability`] of the
/// translational rows: the same eigenvalues), for a tick that needs both.
pub fn manipulability_and_gradient(j_arm: &Matrix6x7, min_gap: f64) -> Option<(Vector7, f64)> {
    let min_gap = min_gap.max(MANIP_GRADIENT_MIN_GAP);
    let jt: Matrix3x7 = j_arm.fixed_rows::<3>(0).into_owned();
    let a = jt * jt.transpose();
    let (lo, hi) = symmetric3_eigen_extremes(&a);
    let mid = a.trace() - lo - hi;
    if !(hi > 0.0 && hi.is_finite() && lo > 1e-12 * hi && lo >= min_gap * hi) {
        return None;
    }
    if (mid - lo) < min_gap * hi || (hi - mid) < min_gap * hi {
        return None;
    }
    let manip = crate::wbc::fm::sqrt(lo / hi);
    // d lambda / dq_j / 2 for the unit eigenvector u of lambda.
    let dlam = |u: &Vector3<f64>| -> Vector7 {
        let c = jt.transpose() * u;
        let mut out = Vector7::zeros();
        // P_j = sum_{i>j} c_i J_i (suffix sums), R_j = sum_{i<=j} c_i w_i (prefix sums).
        let mut p = Vector3::zeros();
        let mut pj = [Vector3::zeros(); 7];
        for j in (0..7).rev() {
            pj[j] = p;
            p += jt.column(j) * c[j];
        }
        let mut r = Vector3::zeros();
        for j in 0..7 {
            let w: Vector3<f64> = j_arm.fixed_view::<3, 1>(3, j).into_owned();
            r += w * c[j];
            let jj: Vector3<f64> = jt.column(j).into_owned();
            out[j] = u.dot(&w.cross(&pj[j])) + u.dot(&r.cross(&jj));
        }
        out
    };
    let u_lo = symmetric3_eigenvector(&a, lo)?;
    let u_hi = symmetric3_eigenvector(&a, hi)?;
    // d lambda = 2 dlam(u); dManip = Manip/2 (d lo / lo - d hi / hi).
    let g = (dlam(&u_lo) / lo - dlam(&u_hi) / hi) * manip;
    if crate::all_finite(g.as_slice()) {
        Some((g, manip))
    } else {
        None
    }
}

/// Base part of tau_0, analytic (33) with (32): dManip/dQ_M,k = grad_q Manip . Delta q_r,k
/// for the unit base displacement k (x, y, yaw), Delta q_r,k = -J_r^+ T_k; computed as
/// -T_k^T (J_r J_r^T + mu^2 I)^-1 J_r grad (one 6x6 solve). The same as
/// [`base_manipulability_gradient`] up to that one's difference error; `j_arm` as in
/// [`manipulability_gradient`] (with `min_gap`), the rest as in
/// [`base_manipulability_gradient`]. `None` where [`manipulability_gradient`] declines;
/// zero if J_r J_r^T + mu^2 I is singular.
pub fn base_manipulability_gradient_analytic(
    j_arm: &Matrix6x7,
    j_r: &Matrix6x7,
    r_mr: &Vector3<f64>,
    pinv_damping: f64,
    min_gap: f64,
) -> Option<Vector3<f64>> {
    base_manipulability_gradient_analytic_and_manip(j_arm, j_r, r_mr, pinv_damping, min_gap)
        .map(|(g, _)| g)
}

/// [`base_manipulability_gradient_analytic`] and Manip (as [`manipulability_and_gradient`]).
pub fn base_manipulability_gradient_analytic_and_manip(
    j_arm: &Matrix6x7,
    j_r: &Matrix6x7,
    r_mr: &Vector3<f64>,
    pinv_damping: f64,
    min_gap: f64,
) -> Option<(Vector3<f64>, f64)> {
    let (grad, manip) = manipulability_and_gradient(j_arm, min_gap)?;
    let mut g = Vector3::zeros();
    // J_r J_r^T + mu^2 I: the entries summed over the columns in order from 0, as
    // nalgebra's product sums them, as a sum of the columns' outer products (whole columns
    // of fixed length, which vectorise; entry by entry over the lower triangle, the form
    // before, took ~150 instructions more a tick, callgrind, tick bench).
    let mu2 = pinv_damping * pinv_damping;
    let mut a = nalgebra::Matrix6::<f64>::zeros();
    for col in j_r.data.0.iter() {
        for (aj, &cj) in a.data.0.iter_mut().zip(col.iter()) {
            for (x, &ci) in aj.iter_mut().zip(col.iter()) {
                *x += ci * cj;
            }
        }
    }
    for i in 0..6 {
        a[(i, i)] += mu2;
    }
    // By its 3x3 blocks ([`crate::wbc::Block6`]): the L D L^T and its substitutions it
    // replaced were ~3 % of a tick (tick bench, the same tick without them).
    let Some(f) = crate::wbc::Block6::new(&a) else {
        return Some((g, manip));
    };
    let z = f.solve(&(j_r * grad));
    let s = skew(r_mr);
    for k in 0..3 {
        let mut dqm = Vector6::zeros();
        if k < 2 {
            dqm[k] = 1.0;
        } else {
            dqm[5] = 1.0;
        }
        let mut t = Vector6::zeros();
        let lin = dqm.fixed_rows::<3>(0) - s * dqm.fixed_rows::<3>(3);
        t.fixed_rows_mut::<3>(0).copy_from(&lin);
        t.fixed_rows_mut::<3>(3).copy_from(&dqm.fixed_rows::<3>(3));
        g[k] = -t.dot(&z);
    }
    Some((g, manip))
}

/// Gains of tau_0.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NullspaceConfig {
    /// Gain g_m of the base manipulability gradient.
    pub manipulability_gain: f64,
    /// Gain g_w of the joint-limit index gradient.
    pub joint_limit_gain: f64,
    /// Central-difference step of (33) (m, rad).
    pub step: f64,
    /// Damping of J_r^+ in (32).
    pub pinv_damping: f64,
    /// Nullspace joint damping d_n (per coordinate, in tau_0 before K_n).
    pub joint_damping: Vector10,
}

impl Default for NullspaceConfig {
    fn default() -> Self {
        let mut d = Vector10::repeat(0.02);
        d[0] = 0.0;
        d[1] = 0.0;
        d[2] = 0.0;
        Self {
            manipulability_gain: 1.0,
            joint_limit_gain: 1.0,
            step: 1e-4,
            pinv_damping: 1e-3,
            joint_damping: d,
        }
    }
}

/// tau_0 = [g_m grad_base ; g_w grad_omega] - d_n (*) dq.
pub fn tau0(
    cfg: &NullspaceConfig,
    grad_base: &Vector3<f64>,
    grad_omega: &Vector7,
    dq: &Vector10,
) -> Vector10 {
    let mut t = Vector10::zeros();
    for k in 0..3 {
        t[k] = cfg.manipulability_gain * grad_base[k];
    }
    for k in 0..7 {
        t[3 + k] = cfg.joint_limit_gain * grad_omega[k];
    }
    t - cfg.joint_damping.component_mul(dq)
}
