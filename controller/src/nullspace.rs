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

/// The inverse of a symmetric positive definite 3x3 by its adjugate (the cofactors over
/// the determinant); `None` unless its leading minors are positive and finite (Sylvester's
/// criterion: exactly when it is positive definite, barring round-off at the boundary).
#[inline]
fn spd3_inverse(p: &nalgebra::Matrix3<f64>) -> Option<nalgebra::Matrix3<f64>> {
    let (p00, p01, p02) = (p[(0, 0)], p[(1, 0)], p[(2, 0)]);
    let (p11, p12, p22) = (p[(1, 1)], p[(2, 1)], p[(2, 2)]);
    let c00 = p11 * p22 - p12 * p12;
    let c01 = p02 * p12 - p01 * p22;
    let c02 = p01 * p12 - p02 * p11;
    let c11 = p00 * p22 - p02 * p02;
    let c12 = p01 * p02 - p00 * p12;
    let c22 = p00 * p11 - p01 * p01;
    let det = p00 * c00 + p01 * c01 + p02 * c02;
    if !(p00 > 0.0 && c22 > 0.0 && det > 0.0 && det.is_finite()) {
        return None;
    }
    let r = 1.0 / det;
    let (i01, i02, i12) = (c01 * r, c02 * r, c12 * r);
    Some(nalgebra::Matrix3::new(
        c00 * r,
        i01,
        i02,
        i01,
        c11 * r,
        i12,
        i02,
        i12,
        c22 * r,
    ))
}

/// A^-1 y for a symmetric positive definite 6x6 A (its lower triangle is read) by its 3x3
/// blocks: with P the lower right block, Q the lower left one and R the upper left one,
/// t = P^-1 y_2, z_1 = S^-1 (y_1 - Q^T t) with the Schur complement S = R - Q^T P^-1 Q, and
/// z_2 = t - P^-1 Q z_1, each 3x3 inverse by its adjugate ([`spd3_inverse`]). `None` where
/// P or S is not positive definite (exactly when A is not) or the result is not finite.
///
/// For (32)'s J_r J_r^T + mu^2 I (P: the rotational rows' block, whose unit axes keep it
/// the better conditioned), in place of an L D L^T and its two substitutions: their chain
/// of six dependent divisions and twelve dependent steps was ~3 % of a tick (tick bench,
/// the same tick without it); here two divisions, side by side with the products. The
/// same solution to round-off times the condition number (the unit test, against
/// nalgebra's Cholesky).
fn spd6_block_solve(a: &nalgebra::Matrix6<f64>, y: &Vector6<f64>) -> Option<Vector6<f64>> {
    let r: nalgebra::Matrix3<f64> = a.fixed_view::<3, 3>(0, 0).into_owned();
    let q: nalgebra::Matrix3<f64> = a.fixed_view::<3, 3>(3, 0).into_owned();
    let p: nalgebra::Matrix3<f64> = a.fixed_view::<3, 3>(3, 3).into_owned();
    let p_inv = spd3_inverse(&p)?;
    let b = p_inv * q;
    let s = r - q.transpose() * b;
    // S is symmetric; its lower triangle, mirrored, as A's.
    let s = nalgebra::Matrix3::from_fn(|i, j| if i >= j { s[(i, j)] } else { s[(j, i)] });
    let s_inv = spd3_inverse(&s)?;
    let y1: Vector3<f64> = y.fixed_rows::<3>(0).into_owned();
    let y2: Vector3<f64> = y.fixed_rows::<3>(3).into_owned();
    let t = p_inv * y2;
    let z1 = s_inv * (y1 - q.transpose() * t);
    let z2 = t - b * z1;
    let z = Vector6::new(z1.x, z1.y, z1.z, z2.x, z2.y, z2.z);
    crate::all_finite(z.as_slice()).then_some(z)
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
    let Some(z) = spd6_block_solve(&a, &(j_r * grad)) else {
        return Some((g, manip));
    };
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Cholesky, Matrix6};

    /// The block solve is the Cholesky solve to eps times the condition number (1.4e-16 cond
    /// measured; asserted 1e-15 cond), on
    /// Gram matrices J J^T + mu^2 I of random 6x7 J (some with a near-lost direction, down
    /// to mu = 1e-3 alone holding them regular), and refuses what is not positive definite.
    #[test]
    fn block_solve_is_the_cholesky_solve() {
        let mut rnd = crate::uniform_pm1(0x3c6e_f372_fe94_f82b);
        let mut worst = 0.0f64;
        for case in 0..3000 {
            let mut j = Matrix6x7::from_fn(|_, _| rnd());
            // Scale one row direction away: the spectrum spreads to ~1e-6 (mu^2).
            let shrink = 10f64.powi(-((case % 5) as i32));
            let row = case % 6;
            for c in 0..7 {
                j[(row, c)] *= shrink;
            }
            let a = j * j.transpose() + Matrix6::identity() * 1e-6;
            let y = Vector6::from_fn(|_, _| rnd());
            let want = Cholesky::new(a).expect("SPD").solve(&y);
            let got = spd6_block_solve(&a, &y).expect("SPD");
            let ev = a.symmetric_eigenvalues();
            let cond = ev.max() / ev.min();
            let e = (got - want).amax() / want.amax();
            worst = worst.max(e / cond);
            assert!(e <= 1e-15 * cond, "case {case}: {e:e} at cond {cond:e}");
        }
        assert!(worst > 0.0, "the two solves differ somewhere");
        let y = Vector6::repeat(1.0);
        let mut indef = Matrix6::identity();
        indef[(1, 1)] = -1.0;
        assert!(spd6_block_solve(&indef, &y).is_none());
        indef[(1, 1)] = 1.0;
        indef[(4, 4)] = -1.0;
        assert!(spd6_block_solve(&indef, &y).is_none(), "S's minors");
        assert!(spd6_block_solve(&Matrix6::zeros(), &y).is_none());
        assert!(spd6_block_solve(&Matrix6::repeat(f64::NAN), &y).is_none());
        let mut inf = Matrix6::identity();
        inf[(0, 0)] = f64::INFINITY;
        assert!(spd6_block_solve(&inf, &y).is_none());
    }
}
