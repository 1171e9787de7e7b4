//! The weighted whole-body Cartesian impedance projection (Wu et al., RA-L 2021,
//! Sec. II-B and III): `lambda`, `j_bar`, `tau_task` (9)/(15), `weighted_projector`
//! (12)/(20, corrected per the erratum in paper-notes.md), `tau_null`, and the
//! analytic limit forms (24)-(31) where they exist.
//!
//! Conventions: q = (x, y, yaw, q1..q7); J = [J_v J_r] is 6x10 (world frame, at the
//! TCP, rows vx vy vz wx wy wz); M = blockdiag(M_v, M_r) with M_v diagonal (the
//! admittance inertia of Table III, given as a `Vector3`) and M_r the 7x7 SPD arm
//! inertia. Every weight S = blockdiag(S_v, S_r) is diagonal and positive, given as
//! vectors.
//!
//! # Which path runs the robot
//!
//! [`WbcWorkspace`] (the block forms (15) and (19)-(23), evaluated as matrix-vector
//! products on an LDL^T factor of the 7x7 M_r, [`ldlt`]) runs the robot. It needs one 7x7
//! LDL^T (no explicit M_r^-1: X = J_r M_r^-1 by six solves), one 6x6 block factorisation
//! ([`Block6`]: Lambda) and one per task and mode, and never forms a 10x10 matrix; the
//! general forms (9) and (12) need 10x10 products, a 10x10 inverse of M and three 6x6
//! inverses per call, and are kept as the references the tests check the block forms
//! against. Their medians per call are printed by `taskset -c 1 cargo bench -p controller
//! --bench tick -- percentiles` ("wbc prepare", "tau_task block", "tau_null block", against
//! the general forms), and tests/RESULTS.md keeps their history (issue 16's speed sections).
//! Both agree to < 1e-9 with the general forms for any positive diagonal weights
//! (`tests/wbc_forms.rs`).
//!
//! # Singularities and damping
//!
//! Three 6x6 matrices are inverted: Lambda^-1 = J M^-1 J^T (for Lambda, the damping
//! design and J_bar), the weighted Lambda_wv^-1 + Lambda_wr^-1 = J M^-1 S^-1 J^T of (15)
//! (per task call, `task_lu`) and J M^-1 I_S^-1 sqrt(S) J^T of (20) (per `tau_null`). Each
//! loses rank when the part of J its weights let through does: near an arm singularity in
//! Manipulation or MLM (S_v^t = 1000) the matrix of (15) is essentially the arm's
//! J_r M_r^-1 J_r^T, singular, while Lambda^-1 keeps the base's J_v M_v^-1 J_v^T and stays
//! regular. So each matrix A is measured itself, when it is inverted, by the Cholesky pivot
//! ratio r of its unit-normalised A_n = D^-1/2 A D^-1/2, D = diag(A): for Lambda^-1 the
//! pivots d_i / A_ii of its L D L^T (those of A_n, = L_ii^2 / A_ii of a Cholesky), from the
//! block factorisation that inverts it ([`Block6`]: the same pivots, from leading principal
//! minors), for the weighted matrices the same from the factorisation that then solves with
//! it when S_r is a multiple of I (Table II); otherwise they are not symmetric, and
//! [`normalized_pivot_ratio`] (the smallest LU pivot of A_n) measures them for an LU.
//!
//! Why this normalisation: the rows of A are in m/s and rad/s, and a pivot ratio of A itself
//! changes with the units (a metre is not a radian: the old unnormalised ratio of Lambda^-1
//! compared translational pivots with rotational ones). D^-1/2 A D^-1/2 is
//! invariant to any scaling of the rows (A -> S A S, S diagonal), needs no characteristic
//! length, and its pivots bound its eigenvalues: A_n has a unit diagonal, so its pivots are
//! <= 1 (the first is 1) and each is >= lambda_min(A_n), and their product is det(A_n) <=
//! lambda_min 6^5; hence lambda_min(A_n) <= r <= 6^5 lambda_min(A_n): r vanishes exactly when
//! the rank is lost, within a constant factor of the inverse condition number of A_n.
//!
//! When r < `SingularityConfig::threshold` (default 1e-4) the matrix is damped, relative to
//! its own diagonal: A + mu^2 diag(A) (Tikhonov on A_n), with mu^2 = `max_damping`
//! (1 - r / threshold)^2: zero with zero slope at the threshold (C1), largest at r = 0.
//! With `max_damping` = threshold / 2 (default 5e-5) the damped floor r + mu^2 grows
//! monotonically with r, so a matrix closer to singular is never better conditioned after
//! damping than one at the threshold. Regular matrices are inverted bit for bit as before
//! (no damping is added). The workspace reports the worst figures of the matrices inverted
//! since `prepare` (`pivot_ratio`, `damping`, `singular`) and each kind's own
//! (`lambda_pivot_ratio`, `task_pivot_ratio`, `null_pivot_ratio`). Of 20 000 random Panda
//! configurations (Table II's four modes) 82 (0.4 %) have a matrix below 1e-4; in
//! Manipulation at the elbow singularity the matrix of (15) falls to 2.7e-5 (5e-6 undamped)
//! while Lambda^-1 stays near 4e-3 (`bridge/tests/wbc_singularity.rs`). The damped result stays finite; the constraints
//! J_bar^T tau_task = F_c and J_bar^T tau_null = 0 then hold only approximately, which is
//! inherent: F_c cannot be realised in a lost direction.
use nalgebra::{Cholesky, Matrix3, Matrix6, SMatrix, SVector, Vector3, Vector6, LU};

/// 10-vector over the whole-body coordinates (x, y, yaw, q1..q7).
pub type Vector10 = SVector<f64, 10>;
/// 7-vector over the arm joints.
pub type Vector7 = SVector<f64, 7>;
/// 7x7 arm matrix.
pub type Matrix7 = SMatrix<f64, 7, 7>;
/// 10x10 whole-body matrix.
pub type Matrix10 = SMatrix<f64, 10, 10>;
/// Whole-body Jacobian, 6x10.
pub type Matrix6x10 = SMatrix<f64, 6, 10>;
/// Dynamically consistent pseudo-inverse, 10x6.
pub type Matrix10x6 = SMatrix<f64, 10, 6>;
/// Base part of the Jacobian, 6x3.
pub type Matrix6x3 = SMatrix<f64, 6, 3>;
/// Arm part of the Jacobian, 6x7.
pub type Matrix6x7 = SMatrix<f64, 6, 7>;
/// Translational arm Jacobian, 3x7.
pub type Matrix3x7 = SMatrix<f64, 3, 7>;

/// Float functions that `core` lacks (no_std): routed through nalgebra/simba (libm).
pub(crate) mod fm {
    use nalgebra::ComplexField;
    #[inline]
    pub fn sqrt(x: f64) -> f64 {
        ComplexField::sqrt(x)
    }
    #[inline]
    pub fn sin(x: f64) -> f64 {
        ComplexField::sin(x)
    }
    #[inline]
    pub fn cos(x: f64) -> f64 {
        ComplexField::cos(x)
    }
    #[inline]
    pub fn exp(x: f64) -> f64 {
        ComplexField::exp(x)
    }
}

/// Why a whole-body projection could not be computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WbcError {
    /// M_r is not symmetric positive definite (its Cholesky factorisation failed).
    ArmInertiaNotPositiveDefinite,
    /// A diagonal of M_v is not positive and finite.
    BaseInertiaNotPositive,
    /// A weight is not positive and finite.
    WeightNotPositive,
    /// A 6x6 matrix to invert is singular even after damping, or an input is not finite.
    Singular,
}

/// Split J into (J_v, J_r).
#[inline]
pub fn split_jacobian(j: &Matrix6x10) -> (Matrix6x3, Matrix6x7) {
    // Column-major: J_v and J_r are the first 18 and the last 42 entries (a slice copy,
    // not nalgebra's element-by-element iterator of a view).
    let s = j.as_slice();
    (
        Matrix6x3::from_column_slice(&s[..18]),
        Matrix6x7::from_column_slice(&s[18..]),
    )
}

/// The full 10x10 M = blockdiag(diag(m_v), M_r) (eq. 2).
pub fn mass_matrix(m_v: &Vector3<f64>, m_r: &Matrix7) -> Matrix10 {
    let mut m = Matrix10::zeros();
    for i in 0..3 {
        m[(i, i)] = m_v[i];
    }
    m.fixed_view_mut::<7, 7>(3, 3).copy_from(m_r);
    m
}

fn inverse_spd10(m: &Matrix10) -> Option<Matrix10> {
    Cholesky::new(*m).map(|c| c.inverse())
}

fn inverse6(m: &Matrix6<f64>) -> Option<Matrix6<f64>> {
    m.try_inverse()
}

/// Whether every value is finite and positive: 0 < x < inf (NaN fails both). A slice loop
/// (a chained iterator's `all` was measured at ~160 instructions a call, callgrind, the door
/// mission), without the early exit of `all` and its two branches a value: 40-80 fewer
/// instructions a tick (five checks in a transition; callgrind, tick bench).
fn all_positive(v: &[f64]) -> bool {
    v.iter()
        .fold(true, |ok, &x| ok & (x > 0.0) & (x < f64::INFINITY))
}

fn check_base(m_v: &Vector3<f64>) -> Result<(), WbcError> {
    if all_positive(m_v.as_slice()) {
        Ok(())
    } else {
        Err(WbcError::BaseInertiaNotPositive)
    }
}

/// Column `k` of a 6-row matrix, as a slice of its column-major storage.
#[inline(always)]
fn column6<const C: usize>(m: &SMatrix<f64, 6, C>, k: usize) -> &[f64] {
    &m.as_slice()[6 * k..6 * k + 6]
}

/// a += (c r^T) s entry by entry, (c_i r_j) s: the roundings of nalgebra's
/// `(c * r.transpose()) * s` (one product an entry, then the scaling), without its two
/// temporary matrices. `c` and `r` hold 6 entries (slices of other lengths are a
/// caller's bug: the loops stop at the shorter). Over the column-major array, so that a
/// column's six updates are one vector operation (the same operations, bit for bit).
#[inline(always)]
fn add_scaled_outer(a: &mut Matrix6<f64>, c: &[f64], r: &[f64], s: f64) {
    for (col, &rj) in a.data.0.iter_mut().zip(r.iter()) {
        for (x, &ci) in col.iter_mut().zip(c.iter()) {
            *x += (ci * rj) * s;
        }
    }
}

fn check_weights(s_v: &Vector3<f64>, s_r: &Vector7) -> Result<(), WbcError> {
    if all_positive(s_v.as_slice()) && all_positive(s_r.as_slice()) {
        Ok(())
    } else {
        Err(WbcError::WeightNotPositive)
    }
}

/// A pair of weights (S_v, S_r) of (15) or (20), checked, with what the block forms derive
/// from them: 1/S (the weighted matrix of (15)), sqrt(S)/(1+S) and 1/(1+S) (of (20)). A mode's
/// weights are constant, so the controller builds these once per mode
/// ([`Weights::new`]) instead of each tick (20 divisions, 10 square roots and two checks a
/// mode a tick); the values are those of the same operations, bit for bit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    /// S_v (x, y, yaw).
    pub s_v: Vector3<f64>,
    /// S_r (the arm's joints).
    pub s_r: Vector7,
    /// 1/S: the diagonal of (15)'s weighted matrix.
    task: WeightedDiag,
    /// sqrt(S)/(1+S): the diagonal of (20)'s.
    null: WeightedDiag,
    /// 1/(1+S) (I_S^-1 of (20)), multiplied by where the tick divided by 1+S: exact for
    /// S = 1 (1/2), within an ulp otherwise; a product is off the chain a division is on.
    inv_one_plus: Vector10,
}

/// The diagonal (D_v, D_r) of one weighted matrix J_v M_v^-1 D_v J_v^T + J_r M_r^-1 D_r
/// J_r^T of (15) or (20), with what [`WbcWorkspace::weighted_factor`] decides by, found once
/// with the mode's [`Weights`] instead of by comparing the ten entries a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
struct WeightedDiag {
    v: Vector3<f64>,
    r: Vector7,
    /// `Some(w)` when every entry is w = 1 or 1/2: the matrix is w Lambda^-1, bit for bit.
    reusable: Option<f64>,
    /// D_r is a multiple of I: the matrix is symmetric, and is built from J_r M_r^-1 J_r^T.
    uniform_arm: bool,
}

impl WeightedDiag {
    fn new(v: Vector3<f64>, r: Vector7) -> Self {
        let w = r[0];
        let all_w = |x: &[f64]| x.iter().all(|&y| y == w);
        let uniform_arm = all_w(r.as_slice());
        let reusable = ((w == 1.0 || w == 0.5) && uniform_arm && all_w(v.as_slice())).then_some(w);
        Self {
            v,
            r,
            reusable,
            uniform_arm,
        }
    }
}

impl Weights {
    /// `Err(WeightNotPositive)` unless every weight is positive and finite.
    pub fn new(s_v: &Vector3<f64>, s_r: &Vector7) -> Result<Self, WbcError> {
        check_weights(s_v, s_r)?;
        Ok(Self {
            s_v: *s_v,
            s_r: *s_r,
            task: WeightedDiag::new(s_v.map(|x| 1.0 / x), s_r.map(|x| 1.0 / x)),
            null: WeightedDiag::new(
                s_v.map(|x| fm::sqrt(x) / (1.0 + x)),
                s_r.map(|x| fm::sqrt(x) / (1.0 + x)),
            ),
            inv_one_plus: diag10(s_v, s_r).map(|x| 1.0 / (1.0 + x)),
        })
    }
}

fn diag10(s_v: &Vector3<f64>, s_r: &Vector7) -> Vector10 {
    let mut s = Vector10::zeros();
    s.fixed_rows_mut::<3>(0).copy_from(s_v);
    s.fixed_rows_mut::<7>(3).copy_from(s_r);
    s
}

/// Lambda = (J M^-1 J^T)^-1, the whole-body Cartesian inertia (Sec. II-B, below eq. 3).
/// Reference (general) form; `None` if M is not SPD or J M^-1 J^T is singular.
pub fn lambda(j: &Matrix6x10, m_v: &Vector3<f64>, m_r: &Matrix7) -> Option<Matrix6<f64>> {
    check_base(m_v).ok()?;
    let m_inv = inverse_spd10(&mass_matrix(m_v, m_r))?;
    let l_inv = j * m_inv * j.transpose();
    Cholesky::new(l_inv).map(|c| c.inverse())
}

/// J_bar = M^-1 J^T Lambda, the dynamically consistent pseudo-inverse (Sec. II-B, below eq. 3).
pub fn j_bar(j: &Matrix6x10, m_v: &Vector3<f64>, m_r: &Matrix7) -> Option<Matrix10x6> {
    check_base(m_v).ok()?;
    let m_inv = inverse_spd10(&mass_matrix(m_v, m_r))?;
    let lam = Cholesky::new(j * m_inv * j.transpose())?.inverse();
    Some(m_inv * j.transpose() * lam)
}

/// tau_task = M W_t^-1 M J_bar (J_bar^T M W_t^-1 M J_bar)^-1 F_c with W_t = S^t M, general form (9).
pub fn tau_task_general(
    j: &Matrix6x10,
    m_v: &Vector3<f64>,
    m_r: &Matrix7,
    s_v: &Vector3<f64>,
    s_r: &Vector7,
    f_c: &Vector6<f64>,
) -> Option<Vector10> {
    check_weights(s_v, s_r).ok()?;
    let m = mass_matrix(m_v, m_r);
    let jb = j_bar(j, m_v, m_r)?;
    let s = Matrix10::from_diagonal(&diag10(s_v, s_r));
    let w_t = s * m;
    let w_inv = w_t.try_inverse()?;
    let mwm = m * w_inv * m;
    let inner = inverse6(&(jb.transpose() * mwm * jb))?;
    Some(mwm * jb * inner * f_c)
}

/// tau_task^{v,r} = S^-1 J^T (Lambda_wv^-1 + Lambda_wr^-1)^-1 (Lambda_v^-1 + Lambda_r^-1) F_c, block form (15)-(17).
pub fn tau_task_block(
    j: &Matrix6x10,
    m_v: &Vector3<f64>,
    m_r: &Matrix7,
    s_v: &Vector3<f64>,
    s_r: &Vector7,
    f_c: &Vector6<f64>,
) -> Option<Vector10> {
    check_base(m_v).ok()?;
    check_weights(s_v, s_r).ok()?;
    let (jv, jr) = split_jacobian(j);
    let mr_inv = Cholesky::new(*m_r)?.inverse();
    let mv_inv = Matrix3::from_diagonal(&m_v.map(|x| 1.0 / x));
    let sv_inv = Matrix3::from_diagonal(&s_v.map(|x| 1.0 / x));
    let sr_inv = Matrix7::from_diagonal(&s_r.map(|x| 1.0 / x));
    let l_wv_inv = jv * mv_inv * sv_inv * jv.transpose(); // (16)
    let l_wr_inv = jr * mr_inv * sr_inv * jr.transpose(); // (17)
    let l_v_inv = jv * mv_inv * jv.transpose();
    let l_r_inv = jr * mr_inv * jr.transpose();
    let g = inverse6(&(l_wv_inv + l_wr_inv))?;
    let y = g * (l_v_inv + l_r_inv) * f_c;
    let mut tau = Vector10::zeros();
    tau.fixed_rows_mut::<3>(0)
        .copy_from(&(sv_inv * jv.transpose() * y));
    tau.fixed_rows_mut::<7>(3)
        .copy_from(&(sr_inv * jr.transpose() * y));
    Some(tau)
}

/// P_W = I_w^-1 - I_w^-1 W_n J_bar (J_bar^T I_w^-1 W_n J_bar)^-1 J_bar^T I_w^-1,
/// W_n = sqrt(S^n) M, I_w = I + W_n M^-1 W_n M^-1: general form (12).
pub fn weighted_projector_general(
    j: &Matrix6x10,
    m_v: &Vector3<f64>,
    m_r: &Matrix7,
    s_v: &Vector3<f64>,
    s_r: &Vector7,
) -> Option<Matrix10> {
    check_weights(s_v, s_r).ok()?;
    let m = mass_matrix(m_v, m_r);
    let m_inv = inverse_spd10(&m)?;
    let jb = j_bar(j, m_v, m_r)?;
    let sqrt_s = Matrix10::from_diagonal(&diag10(s_v, s_r).map(fm::sqrt));
    let w_n = sqrt_s * m;
    let i_w = Matrix10::identity() + w_n * m_inv * w_n * m_inv;
    let i_w_inv = i_w.try_inverse()?;
    let inner = inverse6(&(jb.transpose() * i_w_inv * w_n * jb))?;
    Some(i_w_inv - i_w_inv * w_n * jb * inner * jb.transpose() * i_w_inv)
}

/// P_W by blocks (19)-(23), with the erratum of eq. (20) corrected (see paper-notes.md).
pub fn weighted_projector_block(
    j: &Matrix6x10,
    m_v: &Vector3<f64>,
    m_r: &Matrix7,
    s_v: &Vector3<f64>,
    s_r: &Vector7,
) -> Option<Matrix10> {
    check_base(m_v).ok()?;
    check_weights(s_v, s_r).ok()?;
    let (jv, jr) = split_jacobian(j);
    let mr_inv = Cholesky::new(*m_r)?.inverse();
    let mv_inv = Matrix3::from_diagonal(&m_v.map(|x| 1.0 / x));
    let isv_inv = Matrix3::from_diagonal(&s_v.map(|x| 1.0 / (1.0 + x))); // (21)
    let isr_inv = Matrix7::from_diagonal(&s_r.map(|x| 1.0 / (1.0 + x)));
    let sqsv = Matrix3::from_diagonal(&s_v.map(fm::sqrt));
    let sqsr = Matrix7::from_diagonal(&s_r.map(fm::sqrt));
    let l_wv_inv = jv * mv_inv * isv_inv * sqsv * jv.transpose(); // (22)
    let l_wr_inv = jr * mr_inv * isr_inv * sqsr * jr.transpose(); // (23)
    let g = inverse6(&(l_wv_inv + l_wr_inv))?;
    let left_v = isv_inv * sqsv * jv.transpose(); // 3x6
    let left_r = isr_inv * sqsr * jr.transpose(); // 7x6
    let right_v = jv * mv_inv * isv_inv; // 6x3
    let right_r = jr * mr_inv * isr_inv; // 6x7
    let mut p = Matrix10::zeros();
    p.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(isv_inv - left_v * g * right_v));
    p.fixed_view_mut::<3, 7>(0, 3)
        .copy_from(&(-(left_v * g * right_r)));
    p.fixed_view_mut::<7, 3>(3, 0)
        .copy_from(&(-(left_r * g * right_v)));
    p.fixed_view_mut::<7, 7>(3, 3)
        .copy_from(&(isr_inv - left_r * g * right_r));
    Some(p)
}

/// tau_null = P_W K_n tau_0 (eq. 12 / 19), K_n diagonal.
pub fn tau_null(p_w: &Matrix10, k_n: &Vector10, tau0: &Vector10) -> Vector10 {
    p_w * k_n.component_mul(tau0)
}

/// CLM limit form (24): tau_task = J^T F_c (exact for S = I).
pub fn tau_task_clm_limit(j: &Matrix6x10, f_c: &Vector6<f64>) -> Vector10 {
    j.transpose() * f_c
}

/// CLM limit form (25): P_W = (I - J^T Lambda J M^-1) / 2 (exact for S^n = I).
/// The same matrix is the MLM secondary form (31).
pub fn weighted_projector_clm_limit(
    j: &Matrix6x10,
    m_v: &Vector3<f64>,
    m_r: &Matrix7,
) -> Option<Matrix10> {
    let m_inv = inverse_spd10(&mass_matrix(m_v, m_r))?;
    let lam = lambda(j, m_v, m_r)?;
    Some((Matrix10::identity() - j.transpose() * lam * j * m_inv) * 0.5)
}

/// Manipulation / MLM limit form (28) = (30): tau_task = [0; J_r^T (I + Lambda_r Lambda_v^-1) F_c]
/// (S_v^t -> infinity, S_r = I). The base receives exactly zero.
pub fn tau_task_manipulation_limit(
    j: &Matrix6x10,
    m_v: &Vector3<f64>,
    m_r: &Matrix7,
    f_c: &Vector6<f64>,
) -> Option<Vector10> {
    check_base(m_v).ok()?;
    let (jv, jr) = split_jacobian(j);
    let mr_inv = Cholesky::new(*m_r)?.inverse();
    let mv_inv = Matrix3::from_diagonal(&m_v.map(|x| 1.0 / x));
    let l_v_inv = jv * mv_inv * jv.transpose();
    let l_r = Cholesky::new(jr * mr_inv * jr.transpose())?.inverse();
    let mut tau = Vector10::zeros();
    tau.fixed_rows_mut::<7>(3)
        .copy_from(&(jr.transpose() * (Matrix6::identity() + l_r * l_v_inv) * f_c));
    Some(tau)
}

/// Manipulation limit form (29): P_W = blockdiag(0, (I_r - J_r^T Lambda_r J_r M_r^-1) / 2)
/// (S_v^n -> infinity, S_r = I). The base receives exactly zero.
pub fn weighted_projector_manipulation_limit(j: &Matrix6x10, m_r: &Matrix7) -> Option<Matrix10> {
    let (_, jr) = split_jacobian(j);
    let mr_inv = Cholesky::new(*m_r)?.inverse();
    let l_r = Cholesky::new(jr * mr_inv * jr.transpose())?.inverse();
    let mut p = Matrix10::zeros();
    p.fixed_view_mut::<7, 7>(3, 3)
        .copy_from(&((Matrix7::identity() - jr.transpose() * l_r * jr * mr_inv) * 0.5));
    Some(p)
}

// Locomotion limit forms (26)-(27) need Lambda_v = (J_v M_v^-1 J_v^T)^-1, which does not
// exist: J_v (6x3) has rank 3, so J_v M_v^-1 J_v^T is singular. As the paper itself does
// (Sec. III-D, end), Locomotion runs as CLM with a higher nullspace gain (Table II), and
// no function is provided for (26)-(27).

/// LDL^T = A of a symmetric NxN matrix (its lower triangle is read): the unit lower
/// factor L and the pivots D (= the squared diagonal of the Cholesky factor, without its
/// square roots). `None` unless every pivot is positive and finite, i.e. exactly when
/// the Cholesky factorisation fails.
pub fn ldlt<const N: usize>(
    a: &SMatrix<f64, N, N>,
) -> Option<(SMatrix<f64, N, N>, SVector<f64, N>)> {
    let mut l = SMatrix::<f64, N, N>::identity();
    let mut d = SVector::<f64, N>::zeros();
    ldlt_into(a, &mut l, &mut d).then_some((l, d))
}

/// [`ldlt`] into `l` and `d` in place (no copy of the factors out; the control path's
/// factorisations). `false` where [`ldlt`] is `None` (then `l` and `d` hold garbage).
///
/// Over the matrices' column-major arrays (`m.data.0[j][i]` = m(i, j)) rather than
/// nalgebra's checked `(i, j)` indexing: the loops' bounds are then the arrays' own and the
/// compiler drops the checks and unrolls (the 6x6 factorisation measured at ~660
/// instructions before, callgrind); the operations and their order are unchanged, so the
/// factors are bit for bit the same.
#[inline]
pub fn ldlt_into<const N: usize>(
    a: &SMatrix<f64, N, N>,
    l: &mut SMatrix<f64, N, N>,
    d: &mut SVector<f64, N>,
) -> bool {
    let a = &a.data.0;
    let lc = &mut l.data.0;
    let dd = &mut d.data.0[0];
    for (j, col) in lc.iter_mut().enumerate() {
        for (i, x) in col.iter_mut().enumerate() {
            *x = if i == j { 1.0 } else { 0.0 };
        }
    }
    dd.fill(0.0);
    let mut ld = [0.0f64; N];
    // A failed pivot does not exit: the columns after it are computed on (finite arithmetic
    // or NaN, no trap) and the result is false, as at the first failure. Without the exit
    // the loop has no branch on the division chain.
    let mut ok = true;
    for j in 0..N {
        let mut dj = a[j][j];
        for k in 0..j {
            ld[k] = lc[k][j] * dd[k];
            dj -= lc[k][j] * ld[k];
        }
        ok &= dj > 0.0 && dj.is_finite();
        dd[j] = dj;
        let inv = 1.0 / dj;
        for i in (j + 1)..N {
            let mut s = a[j][i];
            for k in 0..j {
                s -= lc[k][i] * ld[k];
            }
            lc[j][i] = s * inv;
        }
    }
    ok
}

/// A symmetric positive definite 3x3 by its adjugate: (the inverse, the L D L^T pivots
/// d_0 = M_00, d_1 = D_2 / M_00, d_2 = det M / D_2 from the leading principal minors, D_2 =
/// M_00 M_11 - M_01^2), `None` unless the minors are positive and finite (Sylvester's
/// criterion: exactly when M is positive definite, barring round-off at the boundary).
/// The lower triangle is read; the inverse is symmetric exactly.
#[inline]
fn spd3_inverse_and_pivots(m: &Matrix3<f64>) -> Option<(Matrix3<f64>, [f64; 3])> {
    let (m00, m01, m02) = (m[(0, 0)], m[(1, 0)], m[(2, 0)]);
    let (m11, m12, m22) = (m[(1, 1)], m[(2, 1)], m[(2, 2)]);
    let c00 = m11 * m22 - m12 * m12;
    let c01 = m02 * m12 - m01 * m22;
    let c02 = m01 * m12 - m02 * m11;
    let c11 = m00 * m22 - m02 * m02;
    let c12 = m01 * m02 - m00 * m12;
    let c22 = m00 * m11 - m01 * m01;
    let det = m00 * c00 + m01 * c01 + m02 * c02;
    if !(m00 > 0.0 && c22 > 0.0 && det > 0.0 && det.is_finite() && m00.is_finite()) {
        return None;
    }
    let r = 1.0 / det;
    let (i01, i02, i12) = (c01 * r, c02 * r, c12 * r);
    let inv = Matrix3::new(c00 * r, i01, i02, i01, c11 * r, i12, i02, i12, c22 * r);
    Some((inv, [m00, c22 / m00, det / c22]))
}

/// A symmetric positive definite 6x6 A factorised by its 3x3 blocks: with A_11 the upper
/// left block, A_21 the lower left and A_22 the lower right, A_11^-1 and the inverse of the
/// Schur complement S = A_22 - A_21 A_11^-1 A_21^T by their adjugates
/// (`spd3_inverse_and_pivots`), and B = A_11^-1 A_21^T. Its pivots are A's L D L^T pivots
/// (those of A_11, then those of S: the block form of the same elimination), from the
/// leading principal minors.
///
/// Why not the L D L^T itself: its chain of six dependent divisions, and the substitutions'
/// twelve dependent steps, were the tick's longest (each factorisation ~3 % of a tick: the
/// tick bench with one skipped); here a factorisation is two divisions beside 3x3 products,
/// a solve and the inverse are products. The same solutions and inverse to round-off times
/// the condition number (the unit tests: within 1e-15 cond of nalgebra's Cholesky), the
/// same pivots to round-off, the same verdict on positive definiteness.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Block6 {
    a11_inv: Matrix3<f64>,
    b: Matrix3<f64>,
    s_inv: Matrix3<f64>,
    /// The L D L^T pivots of A.
    pub d: Vector6<f64>,
}

impl Default for Block6 {
    fn default() -> Self {
        Self {
            a11_inv: Matrix3::identity(),
            b: Matrix3::zeros(),
            s_inv: Matrix3::identity(),
            d: Vector6::repeat(1.0),
        }
    }
}

impl Block6 {
    /// The factor of `a` (its lower triangle is read), `None` unless it is positive definite
    /// with finite pivots.
    #[inline]
    pub fn new(a: &Matrix6<f64>) -> Option<Self> {
        let a11: Matrix3<f64> = a.fixed_view::<3, 3>(0, 0).into_owned();
        let a21: Matrix3<f64> = a.fixed_view::<3, 3>(3, 0).into_owned();
        let a22: Matrix3<f64> = a.fixed_view::<3, 3>(3, 3).into_owned();
        let (a11_inv, p1) = spd3_inverse_and_pivots(&a11)?;
        let b = a11_inv * a21.transpose();
        // S's lower triangle (the adjugate reads no other).
        let s = a22 - a21 * b;
        let (s_inv, p2) = spd3_inverse_and_pivots(&s)?;
        Some(Self {
            a11_inv,
            b,
            s_inv,
            d: Vector6::new(p1[0], p1[1], p1[2], p2[0], p2[1], p2[2]),
        })
    }

    /// A^-1 y: t = A_11^-1 y_1, x_2 = S^-1 (y_2 - A_21 t), x_1 = t - B x_2 (A_21 t = B^T
    /// A_11 t = B^T y_1, so A_21 itself is not kept).
    #[inline]
    pub fn solve(&self, y: &Vector6<f64>) -> Vector6<f64> {
        let y1: Vector3<f64> = y.fixed_rows::<3>(0).into_owned();
        let y2: Vector3<f64> = y.fixed_rows::<3>(3).into_owned();
        let t = self.a11_inv * y1;
        let x2 = self.s_inv * (y2 - self.b.transpose() * y1);
        let x1 = t - self.b * x2;
        Vector6::new(x1.x, x1.y, x1.z, x2.x, x2.y, x2.z)
    }

    /// A^-1 = [[A_11^-1 + B S^-1 B^T, -B S^-1], [-S^-1 B^T, S^-1]], symmetric exactly (the
    /// upper left block's lower triangle mirrored).
    #[inline]
    pub fn inverse(&self) -> Matrix6<f64> {
        let bs = self.b * self.s_inv;
        let p11 = self.a11_inv + bs * self.b.transpose();
        let mut inv = Matrix6::zeros();
        for j in 0..3 {
            for i in 0..3 {
                let x11 = if i >= j { p11[(i, j)] } else { p11[(j, i)] };
                inv[(i, j)] = x11;
                inv[(3 + i, j)] = -bs[(j, i)];
                inv[(i, 3 + j)] = -bs[(i, j)];
                inv[(3 + i, 3 + j)] = self.s_inv[(i, j)];
            }
        }
        inv
    }
}

/// Solves L D L^T x = b in place (factors of [`ldlt`]); over the arrays as [`ldlt_into`].
#[inline]
pub fn ldlt_solve_mut<const N: usize>(
    l: &SMatrix<f64, N, N>,
    d: &SVector<f64, N>,
    b: &mut SVector<f64, N>,
) {
    let (lc, dd, b) = (&l.data.0, &d.data.0[0], &mut b.data.0[0]);
    for i in 0..N {
        let mut s = b[i];
        for k in 0..i {
            s -= lc[k][i] * b[k];
        }
        b[i] = s;
    }
    for i in 0..N {
        b[i] /= dd[i];
    }
    for i in (0..N).rev() {
        let mut s = b[i];
        for k in (i + 1)..N {
            s -= lc[i][k] * b[k];
        }
        b[i] = s;
    }
}

/// For M_r = L D L^T (7x7) and J_r (6x7): W = D^-1 Z with Z = L^-1 J_r^T (rows: entry i of
/// the six columns), and Z^T W = J_r M_r^-1 J_r^T with its lower triangle mirrored onto the
/// upper (exactly symmetric). Over the arrays as [`ldlt_into`].
#[inline]
fn arm_inverse_inertia_products(
    l: &Matrix7,
    d: &Vector7,
    jr: &Matrix6x7,
) -> ([[f64; 6]; 7], Matrix6<f64>) {
    let (lc, dd, jc) = (&l.data.0, &d.data.0[0], &jr.data.0);
    // Row i of J_r^T is column i of J_r.
    let mut z = *jc;
    for i in 0..7 {
        for k in 0..i {
            let lik = lc[k][i];
            let zk = z[k];
            for c in 0..6 {
                z[i][c] -= lik * zk[c];
            }
        }
    }
    let mut w = z;
    for i in 0..7 {
        let di = dd[i];
        for v in w[i].iter_mut() {
            *v /= di;
        }
    }
    // Column q of Z^T W: sum over i of z_i w_i[q] (z_i the row as a 6-vector).
    let mut a = [[0.0f64; 6]; 6];
    for (q, col) in a.iter_mut().enumerate() {
        for i in 0..7 {
            let wq = w[i][q];
            for p in 0..6 {
                col[p] += z[i][p] * wq;
            }
        }
    }
    let sym = Matrix6::from_fn(|p, q| if p >= q { a[q][p] } else { a[p][q] });
    (w, sym)
}

/// X = (L^-T W)^T: the back substitution of [`ldlt_solve_mut`] on the rows `w` (from
/// [`arm_inverse_inertia_products`]), all six right-hand sides at once, i.e. X = J_r M_r^-1
/// (6x7).
#[inline]
fn back_substituted(l: &Matrix7, mut w: [[f64; 6]; 7]) -> Matrix6x7 {
    let lc = &l.data.0;
    for i in (0..7).rev() {
        for k in (i + 1)..7 {
            let lki = lc[i][k];
            let wk = w[k];
            for c in 0..6 {
                w[i][c] -= lki * wk[c];
            }
        }
    }
    Matrix6x7::from_fn(|c, i| w[i][c])
}

/// The unit-normalised pivot ratio min(p_i) / max(p_i), p_i = d_i / A_ii, from the LDL^T
/// pivots of A (as [`scaled_pivots`] from a Cholesky factor). 0 if a diagonal is not
/// positive and finite.
fn ldlt_pivot_ratio(d: &Vector6<f64>, a: &Matrix6<f64>) -> f64 {
    pivot_ratio(a, |i| d[i])
}

/// min(p_i) / max(p_i) of p_i = `pivot(i)` / A_ii: the pivots of the unit-normalised
/// D^-1/2 A D^-1/2, D = diag(A), from either factorisation. 0 if a diagonal of A is not
/// positive and finite.
fn pivot_ratio(a: &Matrix6<f64>, pivot: impl Fn(usize) -> f64) -> f64 {
    // Every diagonal checked, then one exit: branch-free over the six (a bad one's p is
    // computed and thrown away), the same value as exiting at the first bad diagonal.
    let (mut lo, mut hi, mut ok) = (f64::INFINITY, 0.0f64, true);
    for i in 0..6 {
        let ai = a[(i, i)];
        ok &= ai > 0.0 && ai.is_finite();
        let p = pivot(i) / ai;
        lo = lo.min(p);
        hi = hi.max(p);
    }
    if ok && hi > 0.0 && lo.is_finite() {
        lo / hi
    } else {
        0.0
    }
}

/// Which factor of a weighted 6x6 matrix of (15) or (20) [`WbcWorkspace::weighted_factor`]
/// left in the workspace for the solves that follow it.
///
/// The factor stays in the workspace instead of being returned: returned by value (an
/// enum of the LU and the L D L^T, ~400 bytes) it was copied 8-10 times a transition tick
/// (memcpy, ~660 instructions of 26.9k; callgrind, tick bench).
#[derive(Debug, Clone, Copy, PartialEq)]
enum FactorKind {
    /// The matrix is w Lambda^-1 for the uniform weight w, regular by `prepare`'s pivot
    /// ratio: it solves by `prepare`'s explicit Lambda ([`WbcWorkspace::solve_factor`]).
    LambdaInv(f64),
    /// Symmetric and regular: by its 3x3 blocks ([`Factor`]'s `blk`, [`Block6`]).
    Block,
    /// General (S_r not a multiple of I) or damped: LU ([`Factor`]'s `lu`).
    Lu,
}

/// The factor of one weighted 6x6 matrix of (15) or (20), in place in the workspace.
#[derive(Debug, Clone)]
struct Factor {
    kind: FactorKind,
    /// The block factor when [`FactorKind::Block`].
    blk: Block6,
    /// The LU when [`FactorKind::Lu`].
    lu: LU<f64, nalgebra::Const<6>, nalgebra::Const<6>>,
}

impl Factor {
    fn new() -> Self {
        Self {
            kind: FactorKind::Block,
            blk: Block6::default(),
            lu: LU::new(Matrix6::identity()),
        }
    }
}

/// Which of the workspace's two factors: the matrix of (15) or that of (20). Two, so that a
/// mode's two are both factorised before either solves
/// ([`WbcWorkspace::tau_task_and_null_weighted`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    Task = 0,
    Null = 1,
}

/// Singularity handling of [`WbcWorkspace`] (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SingularityConfig {
    /// Unit-normalised pivot ratio ([`normalized_pivot_ratio`]) of a matrix to invert
    /// below which it is damped and the configuration counts as singular.
    pub threshold: f64,
    /// Relative Tikhonov damping mu^2 (of the matrix's own diagonal) reached when the
    /// pivot ratio is zero.
    pub max_damping: f64,
}

impl Default for SingularityConfig {
    fn default() -> Self {
        Self {
            threshold: 1e-4,
            max_damping: 5e-5,
        }
    }
}

/// Preallocated workspace for the path that runs the robot: the block forms (15) and (19)-(23).
///
/// Call [`WbcWorkspace::prepare`] once per tick with J, M_v, M_r, then
/// [`WbcWorkspace::tau_task`] and [`WbcWorkspace::tau_null`] for each mode (the shared
/// parts are computed once).
#[derive(Debug, Clone)]
pub struct WbcWorkspace {
    /// Base part J_v of the Jacobian.
    pub jv: Matrix6x3,
    /// Arm part J_r of the Jacobian.
    pub jr: Matrix6x7,
    /// J^T (10x6), kept for the products J^T y of (15) and (20) ([`WbcWorkspace::jt_mul`]).
    jt: Matrix10x6,
    /// M_v diagonal.
    pub m_v: Vector3<f64>,
    /// M_r = L D L^T: the unit lower factor L (see [`ldlt`]).
    mr_l: Matrix7,
    /// M_r = L D L^T: the pivots D.
    mr_d: Vector7,
    /// X = J_r M_r^-1 (6x7).
    pub x: Matrix6x7,
    /// J_r M_r^-1 J_r^T (symmetrised): the arm's share of Lambda^-1 and of the weighted
    /// matrices of (15) and (20) when S_r is a multiple of I.
    pub a_r: Matrix6<f64>,
    /// Lambda^-1 = J M^-1 J^T.
    pub lambda_inv: Matrix6<f64>,
    /// Lambda (damped when singular).
    pub lambda: Matrix6<f64>,
    /// The worst (smallest) unit-normalised pivot ratio ([`normalized_pivot_ratio`]) of
    /// the matrices inverted since [`WbcWorkspace::prepare`]: Lambda^-1 and every weighted
    /// matrix of (15) and (20) of the calls since (1 = perfectly conditioned, 0 = rank lost).
    pub pivot_ratio: f64,
    /// The largest relative damping mu^2 applied to one of those inversions (0 when regular).
    pub damping: f64,
    /// One of those matrices was below the threshold (and damped).
    pub singular: bool,
    /// The pivot ratio of Lambda^-1 = J M^-1 J^T (this tick's `prepare`).
    pub lambda_pivot_ratio: f64,
    /// The smallest pivot ratio of the weighted matrices of (15) (`task_lu`) since `prepare`.
    pub task_pivot_ratio: f64,
    /// The smallest pivot ratio of the weighted matrices of (20) (`tau_null`) since `prepare`.
    pub null_pivot_ratio: f64,
    /// Singularity handling.
    pub config: SingularityConfig,
    /// Whether this tick's `prepare` factorised Lambda^-1 (its pivot ratio is
    /// `lambda_pivot_ratio`) and, when regular, inverted that factor into `lambda`
    /// undamped: the weighted matrices of (15) and (20) for uniform weights 1 or 1/2 (Table
    /// II's CLM and Locomotion, and (20) in MLM) are Lambda^-1 times that weight, bit for bit,
    /// and solve by `lambda` ([`WbcWorkspace::weighted_factor`]).
    lambda_inv_factored: bool,
    /// The factors of the last weighted matrices of (15) and (20), by [`Slot`].
    fac: [Factor; 2],
}

impl Default for WbcWorkspace {
    fn default() -> Self {
        Self::new(SingularityConfig::default())
    }
}

/// Relative Tikhonov damping A + mu^2 diag(A) = D^1/2 (A_n + mu^2 I) D^1/2 with
/// A_n = D^-1/2 A D^-1/2: the damping of the unit-normalised matrix, so it is the same
/// whatever the units of the rows (m or rad). `mu2 = 0` returns A unchanged (bit for bit).
fn damp6(a: &Matrix6<f64>, mu2: f64) -> Matrix6<f64> {
    let mut b = *a;
    if mu2 > 0.0 {
        // A row that has lost all of its support (a zero diagonal) is damped by a
        // thousandth of the mean diagonal instead, so that the damped matrix is invertible.
        let floor = a.trace().abs() / 6.0 * 1e-3;
        for i in 0..6 {
            b[(i, i)] += mu2 * a[(i, i)].abs().max(floor);
        }
    }
    b
}

/// Pivot ratio min(p_i) / max(p_i) of the Cholesky pivots p_i = L_ii^2 / A_ii of `l`
/// (the lower factor of A), i.e. the Cholesky pivots of the unit-normalised
/// D^-1/2 A D^-1/2, D = diag(A). 0 if a diagonal is not positive.
fn scaled_pivots(l: &Matrix6<f64>, a: &Matrix6<f64>) -> f64 {
    pivot_ratio(a, |i| l[(i, i)] * l[(i, i)])
}

/// The singularity measure of a 6x6 matrix A that is inverted, on its unit-normalised
/// A_n = D^-1/2 A D^-1/2, D = diag(A): when A_n is symmetric (to 1e-9; Table II's weights,
/// S_r = I, give symmetric matrices) the Cholesky pivot ratio of A_n (0 if not positive
/// definite), which bounds its smallest eigenvalue (module documentation); otherwise (S_r
/// not a multiple of I) the smallest pivot min(1, |U_ii|) of an LU (partial pivoting) of
/// A_n, against its unit diagonal. 0 if a diagonal of A is not positive or not finite.
pub fn normalized_pivot_ratio(a: &Matrix6<f64>) -> f64 {
    let mut s = Vector6::zeros();
    for i in 0..6 {
        let d = a[(i, i)];
        if !(d > 0.0 && d.is_finite()) {
            return 0.0;
        }
        s[i] = 1.0 / fm::sqrt(d);
    }
    let an = Matrix6::from_fn(|i, j| a[(i, j)] * s[i] * s[j]);
    let asym = (an - an.transpose()).amax();
    if asym <= 1e-9 {
        let sym = (an + an.transpose()) * 0.5;
        return match Cholesky::new(sym) {
            Some(c) => scaled_pivots(&c.l_dirty().clone_owned(), &sym),
            None => 0.0,
        };
    }
    let u = LU::new(an).u();
    let mut lo = 1.0f64;
    for i in 0..6 {
        lo = lo.min(u[(i, i)].abs());
    }
    if lo.is_finite() {
        lo
    } else {
        0.0
    }
}

impl WbcWorkspace {
    /// Zeroed workspace.
    pub fn new(config: SingularityConfig) -> Self {
        Self {
            jv: Matrix6x3::zeros(),
            jr: Matrix6x7::zeros(),
            jt: Matrix10x6::zeros(),
            m_v: Vector3::new(1.0, 1.0, 1.0),
            mr_l: Matrix7::identity(),
            mr_d: Vector7::repeat(1.0),
            x: Matrix6x7::zeros(),
            a_r: Matrix6::zeros(),
            lambda_inv: Matrix6::identity(),
            lambda: Matrix6::identity(),
            pivot_ratio: 1.0,
            damping: 0.0,
            singular: false,
            lambda_pivot_ratio: 1.0,
            task_pivot_ratio: 1.0,
            null_pivot_ratio: 1.0,
            config,
            lambda_inv_factored: false,
            fac: [Factor::new(), Factor::new()],
        }
    }

    /// Shared part of (15) and (20) for this configuration: M_r^-1, Lambda^-1, Lambda,
    /// the singularity measure and damping.
    pub fn prepare(
        &mut self,
        j: &Matrix6x10,
        m_v: &Vector3<f64>,
        m_r: &Matrix7,
    ) -> Result<(), WbcError> {
        self.lambda_inv_factored = false;
        check_base(m_v)?;
        let (jv, jr) = split_jacobian(j);
        self.jv = jv;
        self.jr = jr;
        self.jt = j.transpose();
        self.m_v = *m_v;
        if !ldlt_into(m_r, &mut self.mr_l, &mut self.mr_d) {
            return Err(WbcError::ArmInertiaNotPositiveDefinite);
        }
        // With M_r = L D L^T and Z = L^-1 J_r^T: J_r M_r^-1 J_r^T = Z^T D^-1 Z, and
        // X^T = M_r^-1 J_r^T = L^-T D^-1 Z (no explicit M_r^-1). The product is taken from Z
        // and W = D^-1 Z, so the back substitution for X (which only (20)'s solves use) is
        // off the chain to Lambda, and its lower triangle mirrored makes it symmetric
        // exactly, where X J_r^T needed symmetrising against round-off.
        let (w, zw) = arm_inverse_inertia_products(&self.mr_l, &self.mr_d, &jr);
        self.a_r = zw;
        self.x = back_substituted(&self.mr_l, w);
        let mut l_inv = self.a_r;
        // The same operations as `weighted_factor`'s for d_v = d_r = 1 (so that its matrix
        // for those weights is this one, bit for bit).
        for k in 0..3 {
            let c = column6(&jv, k);
            add_scaled_outer(&mut l_inv, c, c, 1.0 / m_v[k]);
        }
        self.lambda_inv = l_inv;
        if !crate::all_finite(self.lambda_inv.as_slice()) {
            return Err(WbcError::Singular);
        }
        // Unit-normalised pivot ratio from the L D L^T pivots of Lambda^-1 (rank loss shows as
        // a vanishing pivot), from the block factorisation that inverts it; the pivots of
        // D^-1/2 A D^-1/2 are d_i / A_ii.
        let factor = Block6::new(&self.lambda_inv);
        let ok = factor.is_some();
        let ratio = match &factor {
            Some(f) => ldlt_pivot_ratio(&f.d, &self.lambda_inv),
            None => 0.0,
        };
        self.pivot_ratio = 1.0;
        self.damping = 0.0;
        self.singular = false;
        self.lambda_pivot_ratio = ratio;
        self.task_pivot_ratio = 1.0;
        self.null_pivot_ratio = 1.0;
        self.lambda_inv_factored = ok;
        let mu2 = self.note(ratio);
        self.lambda = match factor {
            Some(f) if mu2 == 0.0 => f.inverse(),
            _ => Block6::new(&damp6(&self.lambda_inv, mu2))
                .ok_or(WbcError::Singular)?
                .inverse(),
        };
        Ok(())
    }

    /// The damping mu^2 for a matrix of pivot ratio `ratio` (C1: zero with zero slope at the
    /// threshold), folded into the tick's worst figures.
    fn note(&mut self, ratio: f64) -> f64 {
        let th = self.config.threshold;
        let mu2 = if ratio < th {
            let u = 1.0 - ratio / th;
            self.config.max_damping * u * u
        } else {
            0.0
        };
        self.pivot_ratio = self.pivot_ratio.min(ratio);
        self.damping = self.damping.max(mu2);
        self.singular |= ratio < th;
        mu2
    }

    /// Measures `a`, notes it, returns it damped as its ratio asks.
    fn measured(&mut self, a: &Matrix6<f64>) -> (Matrix6<f64>, f64) {
        let ratio = normalized_pivot_ratio(a);
        let mu2 = self.note(ratio);
        (damp6(a, mu2), ratio)
    }

    /// J M^-1 D_v J_v^T + J_r M_r^-1 D_r J_r^T for diagonal weights (d_v, d_r).
    fn weighted(&self, d_v: &Vector3<f64>, d_r: &Vector7) -> Matrix6<f64> {
        let mut a = Matrix6::zeros();
        for k in 0..3 {
            let c = column6(&self.jv, k);
            add_scaled_outer(&mut a, c, c, d_v[k] / self.m_v[k]);
        }
        for k in 0..7 {
            add_scaled_outer(&mut a, column6(&self.x, k), column6(&self.jr, k), d_r[k]);
        }
        a
    }

    /// The weighted matrix J_v M_v^-1 D_v J_v^T + J_r M_r^-1 D_r J_r^T, measured, damped
    /// as its own pivot ratio asks, factorised into the workspace (for
    /// [`WbcWorkspace::solve_factor`]); returns the ratio. When D_r is a multiple of I
    /// (Table II: S_r = I) the matrix is symmetric positive semi-definite: it is built from
    /// the prepared J_r M_r^-1 J_r^T and one block factorisation ([`Block6`]) both measures
    /// it (its L D L^T pivots d_i / A_ii are the Cholesky pivots of A_n, as for Lambda^-1)
    /// and, when it is regular, solves with it. Otherwise, and for a damped matrix, an LU as
    /// before.
    ///
    /// Uniform weights w = 1 or 1/2 (d_v = d_r = w; Table II's (15) and (20) in CLM and
    /// Locomotion, (20) in MLM): the matrix is w Lambda^-1 bit for bit (the same operations
    /// as `prepare`'s, and a scaling by a power of two is exact, barring subnormal entries),
    /// so its factor is prepare's with the pivots scaled by w (the same pivot ratio, exactly:
    /// every minor scales by a power of w) and is reused when regular instead of built and
    /// factorised again; its solves are products with `prepare`'s Lambda, and (15) with it
    /// is J^T F
    /// ([`WbcWorkspace::tau_task_with_external_weighted`]).
    fn weighted_factor(&mut self, slot: Slot, diag: &WeightedDiag) -> f64 {
        if let Some(w) = self.reusable_weight(diag) {
            let ratio = self.lambda_pivot_ratio;
            // Regular (ratio >= threshold): note notes no damping (mu^2 = 0).
            let _ = self.note(ratio);
            self.fac[slot as usize].kind = FactorKind::LambdaInv(w);
            return ratio;
        }
        self.weighted_factor_built(slot, diag)
    }

    /// The uniform weight w when the weighted matrix is w Lambda^-1 and reuses its factor
    /// ([`WbcWorkspace::weighted_factor`]): w = 1 or 1/2 everywhere, and Lambda^-1
    /// factorised and regular.
    #[inline]
    fn reusable_weight(&self, diag: &WeightedDiag) -> Option<f64> {
        diag.reusable.filter(|_| {
            self.lambda_inv_factored && self.lambda_pivot_ratio >= self.config.threshold
        })
    }

    /// The weighted matrix for a uniform arm weight d_r = d_r[0] I: d_r[0] J_r M_r^-1 J_r^T
    /// (prepared) + J_v M_v^-1 D_v J_v^T.
    fn weighted_uniform_arm(&self, d_v: &Vector3<f64>, d_r0: f64) -> Matrix6<f64> {
        let mut a = self.a_r * d_r0;
        for k in 0..3 {
            let c = column6(&self.jv, k);
            add_scaled_outer(&mut a, c, c, d_v[k] / self.m_v[k]);
        }
        a
    }

    /// The rest of [`WbcWorkspace::weighted_factor_built`] for a uniform arm weight once
    /// `a` has been factorised ([`Block6::new`], `factor`): the ratio noted, and the factor
    /// kept, or replaced by the LU of the damped matrix.
    fn finish_uniform_arm(&mut self, slot: Slot, a: &Matrix6<f64>, factor: Option<Block6>) -> f64 {
        let ratio = match &factor {
            Some(b) => ldlt_pivot_ratio(&b.d, a),
            None => 0.0,
        };
        let mu2 = self.note(ratio);
        let f = &mut self.fac[slot as usize];
        if let (Some(b), true) = (factor, mu2 == 0.0) {
            f.blk = b;
            f.kind = FactorKind::Block;
        } else {
            f.lu = LU::new(damp6(a, mu2));
            f.kind = FactorKind::Lu;
        }
        ratio
    }

    /// [`WbcWorkspace::weighted_factor`] without the reuse: the matrix built and factorised.
    fn weighted_factor_built(&mut self, slot: Slot, diag: &WeightedDiag) -> f64 {
        if diag.uniform_arm {
            let a = self.weighted_uniform_arm(&diag.v, diag.r[0]);
            let factor = Block6::new(&a);
            return self.finish_uniform_arm(slot, &a, factor);
        }
        let a = self.weighted(&diag.v, &diag.r);
        let (a, ratio) = self.measured(&a);
        let f = &mut self.fac[slot as usize];
        f.lu = LU::new(a);
        f.kind = FactorKind::Lu;
        ratio
    }

    /// [`WbcWorkspace::weighted_factor`] for the matrices of (15) (`task`, into
    /// [`Slot::Task`]) and (20) (`null`, into [`Slot::Null`]) of one mode: when both are
    /// built with a uniform arm weight (Table II's Manipulation), both are built and
    /// factorised directly (the factors, ratios and kinds are those of two calls, bit for
    /// bit: the unit test; two `weighted_factor` calls instead measured ~130 instructions
    /// more a Manipulation tick, callgrind, and 1.5-2 % more time, tick bench); otherwise
    /// one after the other. Returns the two ratios.
    fn weighted_factors(&mut self, task: &WeightedDiag, null: &WeightedDiag) -> (f64, f64) {
        let paired = task.uniform_arm
            && null.uniform_arm
            && self.reusable_weight(task).is_none()
            && self.reusable_weight(null).is_none();
        if !paired {
            let rt = self.weighted_factor(Slot::Task, task);
            let rn = self.weighted_factor(Slot::Null, null);
            return (rt, rn);
        }
        let at = self.weighted_uniform_arm(&task.v, task.r[0]);
        let an = self.weighted_uniform_arm(&null.v, null.r[0]);
        let (ft, fnull) = (Block6::new(&at), Block6::new(&an));
        let rt = self.finish_uniform_arm(Slot::Task, &at, ft);
        let rn = self.finish_uniform_arm(Slot::Null, &an, fnull);
        (rt, rn)
    }

    /// Solves with the factor the last [`WbcWorkspace::weighted_factor`] left in `slot`.
    ///
    /// The reused factor of w Lambda^-1 ([`FactorKind::LambdaInv`]) solves by the explicit
    /// Lambda that `prepare` inverted from the same factorisation, undamped (the reuse requires a
    /// regular Lambda^-1): (w Lambda^-1)^-1 b = Lambda b / w, and w = 1 or 1/2 makes the
    /// division exact. A matrix-vector product is 36 independent products where the two
    /// substitutions are two chains of dependent subtractions with a division between them;
    /// the result is the same to round-off (the tests' tolerances; the two differ by a few
    /// ulps of cond(Lambda) |x|).
    fn solve_factor(&self, slot: Slot, b: &Vector6<f64>) -> Option<Vector6<f64>> {
        let f = &self.fac[slot as usize];
        match f.kind {
            // Times 1/w (1 or 2, exact) rather than divided by w: the same numbers, bit
            // for bit, with a product instead of a division after the matrix product.
            FactorKind::LambdaInv(w) => Some(self.lambda * b * (1.0 / w)),
            FactorKind::Block => Some(f.blk.solve(b)),
            FactorKind::Lu => f.lu.solve(b),
        }
    }

    /// Lambda_wv^-1 + Lambda_wr^-1 of (15) for the task weights, measured, damped as its
    /// own pivot ratio asks, factorised into the workspace.
    fn task_lu(&mut self, w: &Weights) {
        let ratio = self.weighted_factor(Slot::Task, &w.task);
        self.task_pivot_ratio = self.task_pivot_ratio.min(ratio);
    }

    /// J^T y, as the sum of the stored J^T's six columns times y_i in order (the products and
    /// the order of the ten dot products J_k . y it replaced, whose operands nalgebra's
    /// `transpose() *` first copied out): six 10-wide vector updates instead of ten scalar
    /// dot products.
    #[inline]
    fn jt_mul(&self, y: &Vector6<f64>) -> Vector10 {
        let (c, y) = (&self.jt.data.0, &y.data.0[0]);
        let mut t = [0.0f64; 10];
        for (col, &yi) in c.iter().zip(y.iter()) {
            for (x, &a) in t.iter_mut().zip(col.iter()) {
                *x += a * yi;
            }
        }
        Vector10::from(t)
    }

    /// S^-1 J^T y: the weighted torque of (15) from y = (...)^-1 Lambda^-1 F.
    fn weighted_torque(&self, s_v: &Vector3<f64>, s_r: &Vector7, y: &Vector6<f64>) -> Vector10 {
        let mut tau = self.jt_mul(y);
        for k in 0..3 {
            tau[k] /= s_v[k];
        }
        for k in 0..7 {
            tau[3 + k] /= s_r[k];
        }
        tau
    }

    /// tau_task by the block form (15): S^-1 J^T (Lambda_wv^-1 + Lambda_wr^-1)^-1 Lambda^-1 F_c.
    pub fn tau_task(
        &mut self,
        s_v: &Vector3<f64>,
        s_r: &Vector7,
        f_c: &Vector6<f64>,
    ) -> Result<Vector10, WbcError> {
        let w = Weights::new(s_v, s_r)?;
        self.task_lu(&w);
        let y = self
            .solve_factor(Slot::Task, &(self.lambda_inv * f_c))
            .ok_or(WbcError::Singular)?;
        let tau = self.weighted_torque(s_v, s_r, &y);
        if crate::all_finite(tau.as_slice()) {
            Ok(tau)
        } else {
            Err(WbcError::Singular)
        }
    }

    /// tau_task (15) of F_c, and the base's share of the external wrench F_ext distributed by
    /// the same weights: tau_ext^v = S_v^-1 J_v^T (Lambda_wv^-1 + Lambda_wr^-1)^-1 Lambda^-1
    /// F_ext (one factorisation for both).
    ///
    /// Why weighted: eq. (2)'s tau_v^ext is the external torque on the base. A push on the
    /// hand reaches it through the arm, and how much of it the base takes is the motion
    /// distribution the weights choose for every wrench at the TCP (Table I): all of it with
    /// all weights 1 (CLM: J_v^T F_ext, [`crate::base::external_base_torque`]), a thousandth
    /// in Manipulation (S_v^t = 1000: the base stays where it is and the arm's impedance takes
    /// the push). Feeding J_v^T F_ext to the admittance in every mode would drive the base at
    /// F / D_v (0.16 m/s for 20 N) in Manipulation.
    pub fn tau_task_with_external(
        &mut self,
        s_v: &Vector3<f64>,
        s_r: &Vector7,
        f_c: &Vector6<f64>,
        f_ext: &Vector6<f64>,
    ) -> Result<(Vector10, Vector3<f64>), WbcError> {
        self.tau_task_with_external_weighted(&Weights::new(s_v, s_r)?, f_c, f_ext)
    }

    /// [`WbcWorkspace::tau_task_with_external`] for weights built once ([`Weights`]).
    pub fn tau_task_with_external_weighted(
        &mut self,
        w: &Weights,
        f_c: &Vector6<f64>,
        f_ext: &Vector6<f64>,
    ) -> Result<(Vector10, Vector3<f64>), WbcError> {
        self.task_lu(w);
        self.task_solved(w, f_c, f_ext)
    }

    /// (15) and the external wrench's base share from the factor in [`Slot::Task`].
    fn task_solved(
        &self,
        w: &Weights,
        f_c: &Vector6<f64>,
        f_ext: &Vector6<f64>,
    ) -> Result<(Vector10, Vector3<f64>), WbcError> {
        let (tau, ext) = if let FactorKind::LambdaInv(_) = self.fac[Slot::Task as usize].kind {
            // Uniform weights S = s I with a regular Lambda^-1 (the only case that reuses
            // its factor): (15) is S^-1 J^T (Lambda^-1 / s)^-1 Lambda^-1 F = J^T F exactly,
            // and the base's share of F_ext is J_v^T F_ext (CLM, Locomotion: Table II's
            // weights 1), so neither solve is needed.
            (
                self.jt_mul(f_c),
                self.jt_mul(f_ext).fixed_rows::<3>(0).into_owned(),
            )
        } else {
            let y0 = self
                .solve_factor(Slot::Task, &(self.lambda_inv * f_c))
                .ok_or(WbcError::Singular)?;
            let y1 = self
                .solve_factor(Slot::Task, &(self.lambda_inv * f_ext))
                .ok_or(WbcError::Singular)?;
            (
                self.weighted_torque(&w.s_v, &w.s_r, &y0),
                self.jt_mul(&y1).fixed_rows::<3>(0).component_div(&w.s_v),
            )
        };
        if crate::all_finite(tau.as_slice()) && crate::all_finite(ext.as_slice()) {
            Ok((tau, ext))
        } else {
            Err(WbcError::Singular)
        }
    }

    /// tau_null = P_W K_n tau_0 by the corrected block form (20), without forming P_W:
    /// u = I_S^-1 K_n tau0; tau_null = u - I_S^-1 sqrt(S) J^T G J M^-1 u.
    pub fn tau_null(
        &mut self,
        s_v: &Vector3<f64>,
        s_r: &Vector7,
        k_n: &Vector10,
        tau0: &Vector10,
    ) -> Result<Vector10, WbcError> {
        self.tau_null_weighted(&Weights::new(s_v, s_r)?, k_n, tau0)
    }

    /// [`WbcWorkspace::tau_null`] for weights built once ([`Weights`]).
    pub fn tau_null_weighted(
        &mut self,
        wt: &Weights,
        k_n: &Vector10,
        tau0: &Vector10,
    ) -> Result<Vector10, WbcError> {
        let ratio = self.weighted_factor(Slot::Null, &wt.null);
        self.null_pivot_ratio = self.null_pivot_ratio.min(ratio);
        self.null_solved(wt, k_n, tau0)
    }

    /// One mode's (15) with the external wrench's base share
    /// ([`WbcWorkspace::tau_task_with_external_weighted`], `task` weights) and (20)
    /// ([`WbcWorkspace::tau_null_weighted`], `null` weights): the same results bit for bit
    /// as the two calls, with both weighted matrices factorised before either solves
    /// ([`WbcWorkspace::weighted_factors`]). The tick's call.
    #[allow(clippy::type_complexity)]
    pub fn tau_task_and_null_weighted(
        &mut self,
        task: &Weights,
        null: &Weights,
        f_c: &Vector6<f64>,
        f_ext: &Vector6<f64>,
        k_n: &Vector10,
        tau0: &Vector10,
    ) -> Result<(Vector10, Vector3<f64>, Vector10), WbcError> {
        let (rt, rn) = self.weighted_factors(&task.task, &null.null);
        self.task_pivot_ratio = self.task_pivot_ratio.min(rt);
        self.null_pivot_ratio = self.null_pivot_ratio.min(rn);
        let (tau_task, ext) = self.task_solved(task, f_c, f_ext)?;
        let tau_null = self.null_solved(null, k_n, tau0)?;
        Ok((tau_task, ext, tau_null))
    }

    /// (20) from the factor in [`Slot::Null`].
    fn null_solved(
        &self,
        wt: &Weights,
        k_n: &Vector10,
        tau0: &Vector10,
    ) -> Result<Vector10, WbcError> {
        let (cv, cr) = (&wt.null.v, &wt.null.r);
        let u = k_n.component_mul(tau0).component_mul(&wt.inv_one_plus);
        let uv: Vector3<f64> = u.fixed_rows::<3>(0).component_div(&self.m_v);
        let ur: Vector7 = u.fixed_rows::<7>(3).into_owned();
        // J_r M_r^-1 u_r = X u_r: `prepare`'s X, a product instead of a 7x7 solve's two
        // chains of dependent subtractions (the same to round-off).
        let w = self.jv * uv + self.x * ur;
        let z = self
            .solve_factor(Slot::Null, &w)
            .ok_or(WbcError::Singular)?;
        let t = self.jt_mul(&z);
        let mut tau = u;
        for k in 0..3 {
            tau[k] -= cv[k] * t[k];
        }
        for k in 0..7 {
            tau[3 + k] -= cr[k] * t[3 + k];
        }
        if crate::all_finite(tau.as_slice()) {
            Ok(tau)
        } else {
            Err(WbcError::Singular)
        }
    }

    /// The full P_W of the block form (20) for telemetry / inspection (not on the tick path).
    pub fn projector(&mut self, s_v: &Vector3<f64>, s_r: &Vector7) -> Result<Matrix10, WbcError> {
        let mut p = Matrix10::zeros();
        let ones = Vector10::repeat(1.0);
        for c in 0..10 {
            let mut e = Vector10::zeros();
            e[c] = 1.0;
            let col = self.tau_null(s_v, s_r, &ones, &e)?;
            p.set_column(c, &col);
        }
        Ok(p)
    }

    /// J_bar^T v = Lambda J M^-1 v (uses the damped Lambda when singular); for checks.
    pub fn j_bar_transpose_mul(&self, v: &Vector10) -> Vector6<f64> {
        let uv: Vector3<f64> = v.fixed_rows::<3>(0).component_div(&self.m_v);
        let mut ur: Vector7 = v.fixed_rows::<7>(3).into_owned();
        ldlt_solve_mut(&self.mr_l, &self.mr_d, &mut ur);
        self.lambda * (self.jv * uv + self.jr * ur)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::uniform_pm1;

    /// A weight or a base mass that is zero, negative, infinite or NaN, in any position, is
    /// refused with its error; positive finite ones (down to the smallest subnormal) pass.
    #[test]
    fn weights_and_base_masses_must_be_positive_and_finite() {
        let j = Matrix6x10::from_fn(|i, k| if i == k || i + 4 == k { 1.0 } else { 0.1 });
        let m_r = Matrix7::identity() * 2.0;
        let f = Vector6::repeat(1.0);
        for bad in [0.0, -0.0, -1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for k in 0..10 {
                let mut ws = WbcWorkspace::default();
                let mut m_v = Vector3::repeat(40.0);
                if k < 3 {
                    m_v[k] = bad;
                    let e = ws.prepare(&j, &m_v, &m_r);
                    assert_eq!(e, Err(WbcError::BaseInertiaNotPositive), "m_v[{k}] = {bad}");
                    m_v[k] = 40.0;
                }
                ws.prepare(&j, &m_v, &m_r).unwrap();
                let (mut s_v, mut s_r) = (Vector3::repeat(1.0), Vector7::repeat(1.0));
                if k < 3 {
                    s_v[k] = bad;
                } else {
                    s_r[k - 3] = bad;
                }
                let e = ws.tau_task(&s_v, &s_r, &f);
                assert_eq!(e, Err(WbcError::WeightNotPositive), "weight {k} = {bad}");
                let t0 = Vector10::repeat(1.0);
                let e = ws.tau_null(&s_v, &s_r, &t0, &t0);
                assert_eq!(e, Err(WbcError::WeightNotPositive), "weight {k} = {bad}");
            }
        }
        assert!(check_base(&Vector3::repeat(f64::MIN_POSITIVE)).is_ok());
        let tiny = Vector3::repeat(f64::from_bits(1));
        assert!(check_weights(&tiny, &Vector7::repeat(f64::MAX)).is_ok());
    }

    /// A workspace prepared for a random J, an SPD M_r and base masses near MOCA's.
    fn random_prepared(rnd: &mut impl FnMut() -> f64) -> WbcWorkspace {
        let j = Matrix6x10::from_fn(|_, _| rnd());
        let a = Matrix7::from_fn(|_, _| rnd());
        let m_r = a * a.transpose() + Matrix7::identity() * 0.1;
        let m_v = Vector3::new(40.0 + rnd(), 40.0 + rnd(), 8.0 + rnd());
        let mut ws = WbcWorkspace::default();
        ws.prepare(&j, &m_v, &m_r).unwrap();
        ws
    }

    /// The reused factor of Lambda^-1 for uniform weights 1 and 1/2 has the built factor's
    /// pivot ratio bit for bit, and solves (by the explicit Lambda) as the factor of the
    /// weighted matrix built and factorised does, to round-off.
    #[test]
    fn reused_lambda_inv_factor_solves_as_the_built_one() {
        let mut rnd = uniform_pm1(0x2545_f491_4f6c_dd1d);
        let mut worst = 0.0f64;
        for case in 0..200 {
            let mut ws = random_prepared(&mut rnd);
            let b = Vector6::from_fn(|_, _| rnd());
            for w in [1.0, 0.5] {
                let ra = ws.weighted_factor(
                    Slot::Task,
                    &WeightedDiag::new(Vector3::repeat(w), Vector7::repeat(w)),
                );
                assert_eq!(
                    ws.fac[0].kind,
                    FactorKind::LambdaInv(w),
                    "case {case}, w {w}"
                );
                let xa = ws.solve_factor(Slot::Task, &b).unwrap();
                let rb = ws.weighted_factor_built(
                    Slot::Task,
                    &WeightedDiag::new(Vector3::repeat(w), Vector7::repeat(w)),
                );
                assert_eq!(ws.fac[0].kind, FactorKind::Block, "case {case}, w {w}");
                let xb = ws.solve_factor(Slot::Task, &b).unwrap();
                assert_eq!(ra.to_bits(), rb.to_bits(), "case {case}, w {w}");
                // Worst measured 3.3e-15 (pivot ratios down to 4e-3 in these cases).
                let rel = (xa - xb).amax() / xb.amax();
                worst = worst.max(rel);
                assert!(rel < 1e-13, "case {case}, w {w}: {rel:e}");
            }
        }
        assert!(
            worst > 0.0,
            "the two solves never differed: not a test of the product"
        );
    }

    /// The block factorisation against nalgebra's Cholesky and [`ldlt_into`]: the same
    /// verdict on positive definiteness; solutions and the inverse within 1e-15 cond
    /// (relative to their largest entry), the inverse symmetric exactly; the pivots those of
    /// the L D L^T within 1e-15 cond. On random SPD matrices from well to badly conditioned
    /// (down to a 1e-9 shift), Gram matrices J J^T + mu^2 I of 6x7 J with a row shrunk by up
    /// to 1e-4 ((32)'s, mu = 1e-3), and indefinite ones.
    #[test]
    fn block_factor_is_the_cholesky_and_the_ldlt() {
        let mut rnd = uniform_pm1(0x9e37_79b9_7f4a_7c15);
        let (mut worst, mut refused) = ([0.0f64; 3], 0);
        for case in 0..3000 {
            let a = match case % 3 {
                0 => {
                    let g = Matrix6::from_fn(|_, _| rnd());
                    g * g.transpose() + Matrix6::identity() * 10f64.powi(-((case % 10) as i32))
                }
                1 => {
                    let mut j = Matrix6x7::from_fn(|_, _| rnd());
                    let shrink = 10f64.powi(-((case % 5) as i32));
                    for c in 0..7 {
                        j[(case % 6, c)] *= shrink;
                    }
                    j * j.transpose() + Matrix6::identity() * 1e-6
                }
                _ => {
                    let g = Matrix6::from_fn(|_, _| rnd());
                    g * g.transpose() - Matrix6::identity() * 0.3
                }
            };
            let (mut l, mut d) = (Matrix6::zeros(), Vector6::zeros());
            let ok = ldlt_into(&a, &mut l, &mut d);
            let blk = Block6::new(&a);
            assert_eq!(blk.is_some(), ok, "case {case}");
            let Some(blk) = blk else {
                refused += 1;
                continue;
            };
            let ev = a.symmetric_eigenvalues();
            let cond = ev.max() / ev.min();
            let chol = Cholesky::new(a).expect("SPD");
            let y = Vector6::from_fn(|_, _| rnd());
            let (want_x, want_inv) = (chol.solve(&y), chol.inverse());
            let inv = blk.inverse();
            assert_eq!(inv, inv.transpose(), "case {case}");
            let errs = [
                (blk.solve(&y) - want_x).amax() / want_x.amax(),
                (inv - want_inv).amax() / want_inv.amax(),
                (0..6)
                    .map(|i| (blk.d[i] - d[i]).abs() / d[i])
                    .fold(0.0, f64::max),
            ];
            for (w, e) in worst.iter_mut().zip(errs) {
                *w = w.max(e / cond);
                assert!(e <= 1e-15 * cond, "case {case}: {errs:?} at cond {cond:e}");
            }
        }
        assert!(refused > 900, "{refused}");
        assert!(worst.iter().all(|&w| w > 0.0), "the forms differ somewhere");
        let y = Vector6::repeat(1.0);
        assert!(Block6::new(&Matrix6::zeros()).is_none());
        assert!(Block6::new(&Matrix6::repeat(f64::NAN)).is_none());
        let mut inf = Matrix6::identity();
        inf[(0, 0)] = f64::INFINITY;
        assert!(Block6::new(&inf).is_none());
        let mut s_indef = Matrix6::identity();
        s_indef[(4, 4)] = -1.0;
        assert!(
            Block6::new(&s_indef).is_none(),
            "the Schur complement's minors"
        );
        assert_eq!(Block6::new(&Matrix6::identity()).unwrap().solve(&y), y);
    }

    /// One mode's combined call is the two separate calls bit for bit (torques, the base
    /// share, every pivot ratio, damping and the singular flag): Table II's four modes and
    /// random positive weights, regular and (a high threshold) damped.
    #[test]
    fn combined_task_and_null_is_the_two_calls_bit_for_bit() {
        let mut rnd = uniform_pm1(0xa54f_f53a_5f1d_36f1);
        let mut paired = 0;
        for case in 0..400 {
            let ws0 = random_prepared(&mut rnd);
            let (task, null, k_n) = if case % 2 == 0 {
                let p = crate::modes::ModeParams::table2(crate::modes::Mode::ALL[case / 2 % 4]);
                (
                    Weights::new(&p.s_v_task, &p.s_r).unwrap(),
                    Weights::new(&p.s_v_null, &p.s_r).unwrap(),
                    p.k_n,
                )
            } else {
                let mut pos = || 10f64.powf(3.0 * rnd());
                let s_r = if case % 3 == 0 {
                    Vector7::from_fn(|_, _| pos())
                } else {
                    Vector7::repeat(pos())
                };
                (
                    Weights::new(&Vector3::from_fn(|_, _| pos()), &s_r).unwrap(),
                    Weights::new(&Vector3::from_fn(|_, _| pos()), &s_r).unwrap(),
                    Vector10::from_fn(|_, _| pos()),
                )
            };
            let (f_c, f_ext, t0) = (
                Vector6::from_fn(|_, _| rnd()),
                Vector6::from_fn(|_, _| rnd()),
                Vector10::from_fn(|_, _| rnd()),
            );
            for threshold in [1e-4, 0.5] {
                let mut a = ws0.clone();
                a.config.threshold = threshold;
                let mut b = a.clone();
                let got = a.tau_task_and_null_weighted(&task, &null, &f_c, &f_ext, &k_n, &t0);
                let want = b
                    .tau_task_with_external_weighted(&task, &f_c, &f_ext)
                    .and_then(|(t, x)| Ok((t, x, b.tau_null_weighted(&null, &k_n, &t0)?)));
                paired += usize::from(
                    a.fac[0].kind != FactorKind::Lu
                        && a.fac[1].kind != FactorKind::Lu
                        && !matches!(a.fac[0].kind, FactorKind::LambdaInv(_))
                        && !matches!(a.fac[1].kind, FactorKind::LambdaInv(_)),
                );
                let bits = |r: &Result<(Vector10, Vector3<f64>, Vector10), WbcError>| {
                    r.as_ref()
                        .map(|(t, x, n)| {
                            t.iter()
                                .chain(x.iter())
                                .chain(n.iter())
                                .map(|v| v.to_bits())
                                .collect::<Vec<_>>()
                        })
                        .map_err(|e| *e)
                };
                assert_eq!(
                    bits(&got),
                    bits(&want),
                    "case {case}, threshold {threshold}"
                );
                for (x, y) in [
                    (a.pivot_ratio, b.pivot_ratio),
                    (a.task_pivot_ratio, b.task_pivot_ratio),
                    (a.null_pivot_ratio, b.null_pivot_ratio),
                    (a.damping, b.damping),
                ] {
                    assert_eq!(
                        x.to_bits(),
                        y.to_bits(),
                        "case {case}, threshold {threshold}"
                    );
                }
                assert_eq!(a.singular, b.singular, "case {case}, threshold {threshold}");
                assert_eq!(a.fac[0].kind, b.fac[0].kind, "case {case}");
                assert_eq!(a.fac[1].kind, b.fac[1].kind, "case {case}");
            }
        }
        assert!(paired > 100, "the paired factorisation ran {paired} times");
    }

    /// J_r M_r^-1 J_r^T from Z and W is symmetric exactly and, with X from the back
    /// substitution, agrees with the products of an explicit M_r^-1 (nalgebra's Cholesky
    /// inverse) to round-off, from well to badly conditioned M_r.
    #[test]
    fn arm_inverse_inertia_products_match_the_explicit_inverse() {
        let mut rnd = uniform_pm1(0x510e_527f_ade6_82d1);
        for case in 0..300 {
            let g = Matrix7::from_fn(|_, _| rnd());
            let eps = 10f64.powi(-(case % 7));
            let m_r = g * g.transpose() + Matrix7::identity() * eps;
            let jr = Matrix6x7::from_fn(|_, _| rnd());
            let (l, d) = ldlt(&m_r).expect("SPD");
            let (w, a_r) = arm_inverse_inertia_products(&l, &d, &jr);
            let x = back_substituted(&l, w);
            let m_inv = Cholesky::new(m_r).expect("SPD").inverse();
            let (x_ref, a_ref) = (jr * m_inv, jr * m_inv * jr.transpose());
            assert_eq!(a_r, a_r.transpose(), "case {case}");
            let cond = 1.0 / eps;
            let tol = 1e-13 * cond.max(1.0);
            assert!((a_r - a_ref).amax() <= tol * a_ref.amax(), "case {case}");
            assert!((x - x_ref).amax() <= tol * x_ref.amax(), "case {case}");
        }
    }
}
