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
//! products on a Cholesky inverse of the 7x7 M_r) runs the robot. It needs one 7x7
//! Cholesky, one 6x6 Cholesky (Lambda) and one 6x6 LU per task and mode, and never
//! forms a 10x10 matrix; the general forms (9) and (12) need 10x10 products, a 10x10
//! inverse of M and three 6x6 inverses per call, and are kept as the references the
//! tests check the block forms against. Measured medians on the 2-core dev machine
//! (`cargo bench -p controller --bench tick -- percentiles`): prepare 0.93 us, tau_task
//! 0.34 us and tau_null 0.34 us, i.e. 1.6 us per tick and mode, against 3.35 us for (9)
//! and 4.9 us for (12). Both agree to < 1e-9 for any positive diagonal weights
//! (`tests/wbc_forms.rs`).
//!
//! # Singularities and damping
//!
//! J M^-1 J^T (= Lambda^-1) loses rank when J does. The workspace measures it by the
//! ratio r = min(L_ii^2) / max(L_ii^2) of the Cholesky pivots of Lambda^-1 (a cheap
//! proxy of the inverse condition number). When r < `SingularityConfig::threshold`
//! the configuration is reported `singular` and every 6x6 matrix that is inverted
//! (Lambda^-1, and the weighted J M^-1 S^-1 J^T of (15) and J M^-1 I_S^-1 sqrt(S) J^T of
//! (20)) gets relative Tikhonov damping X + mu^2 (tr X / 6) I with
//! mu^2 = `max_damping` (1 - r / threshold)^2, which is zero at the threshold and grows
//! smoothly (C1) as the rank is lost. The damped result stays finite; the constraints
//! J_bar^T tau_task = F_c and J_bar^T tau_null = 0 then hold only approximately,
//! which is inherent: F_c cannot be realised in a lost direction.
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
    (
        j.fixed_columns::<3>(0).into_owned(),
        j.fixed_columns::<7>(3).into_owned(),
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

fn check_base(m_v: &Vector3<f64>) -> Result<(), WbcError> {
    if m_v.iter().all(|&x| x.is_finite() && x > 0.0) {
        Ok(())
    } else {
        Err(WbcError::BaseInertiaNotPositive)
    }
}

fn check_weights(s_v: &Vector3<f64>, s_r: &Vector7) -> Result<(), WbcError> {
    if s_v
        .iter()
        .chain(s_r.iter())
        .all(|&x| x.is_finite() && x > 0.0)
    {
        Ok(())
    } else {
        Err(WbcError::WeightNotPositive)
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

/// Damped least-squares pseudo-inverse J^+ = J^T (J J^T + damping^2 I)^-1 of a 6x7 matrix
/// (damping = 0 gives the Moore-Penrose inverse of a full-rank J). `None` if singular.
pub fn damped_pinv_6x7(j: &Matrix6x7, damping: f64) -> Option<SMatrix<f64, 7, 6>> {
    let a = j * j.transpose() + Matrix6::identity() * (damping * damping);
    let c = Cholesky::new(a)?;
    Some(j.transpose() * c.inverse())
}

/// Singularity handling of [`WbcWorkspace`] (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SingularityConfig {
    /// Pivot ratio min(L_ii^2)/max(L_ii^2) of chol(Lambda^-1) below which J counts as singular.
    pub threshold: f64,
    /// Relative Tikhonov damping mu^2 reached when the pivot ratio is zero.
    pub max_damping: f64,
}

impl Default for SingularityConfig {
    fn default() -> Self {
        Self {
            threshold: 1e-6,
            max_damping: 1e-3,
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
    /// M_v diagonal.
    pub m_v: Vector3<f64>,
    /// M_r^-1.
    pub mr_inv: Matrix7,
    /// X = J_r M_r^-1 (6x7).
    pub x: Matrix6x7,
    /// Lambda^-1 = J M^-1 J^T.
    pub lambda_inv: Matrix6<f64>,
    /// Lambda (damped when singular).
    pub lambda: Matrix6<f64>,
    /// Cholesky pivot ratio of Lambda^-1 (1 = perfectly conditioned, 0 = rank lost).
    pub pivot_ratio: f64,
    /// Relative damping mu^2 applied to every 6x6 inversion this tick (0 when regular).
    pub damping: f64,
    /// J counted as singular this tick.
    pub singular: bool,
    /// Singularity handling.
    pub config: SingularityConfig,
}

impl Default for WbcWorkspace {
    fn default() -> Self {
        Self::new(SingularityConfig::default())
    }
}

fn damp6(a: &Matrix6<f64>, mu2: f64) -> Matrix6<f64> {
    if mu2 > 0.0 {
        let t = a.trace() / 6.0;
        a + Matrix6::identity() * (mu2 * t.abs())
    } else {
        *a
    }
}

impl WbcWorkspace {
    /// Zeroed workspace.
    pub fn new(config: SingularityConfig) -> Self {
        Self {
            jv: Matrix6x3::zeros(),
            jr: Matrix6x7::zeros(),
            m_v: Vector3::new(1.0, 1.0, 1.0),
            mr_inv: Matrix7::identity(),
            x: Matrix6x7::zeros(),
            lambda_inv: Matrix6::identity(),
            lambda: Matrix6::identity(),
            pivot_ratio: 1.0,
            damping: 0.0,
            singular: false,
            config,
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
        check_base(m_v)?;
        let (jv, jr) = split_jacobian(j);
        self.jv = jv;
        self.jr = jr;
        self.m_v = *m_v;
        let chol = Cholesky::new(*m_r).ok_or(WbcError::ArmInertiaNotPositiveDefinite)?;
        self.mr_inv = chol.inverse();
        self.x = jr * self.mr_inv;
        let mut l_inv = self.x * jr.transpose();
        for k in 0..3 {
            let c = jv.column(k);
            l_inv += (c * c.transpose()) / m_v[k];
        }
        // Symmetrise against round-off.
        self.lambda_inv = (l_inv + l_inv.transpose()) * 0.5;
        if !self.lambda_inv.iter().all(|x| x.is_finite()) {
            return Err(WbcError::Singular);
        }
        // Pivot ratio from a Cholesky of Lambda^-1 (rank loss shows as a vanishing pivot).
        let chol = Cholesky::new(self.lambda_inv);
        let ratio = match &chol {
            Some(c) => {
                let l = c.l_dirty();
                let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
                for i in 0..6 {
                    let d = l[(i, i)] * l[(i, i)];
                    lo = lo.min(d);
                    hi = hi.max(d);
                }
                if hi > 0.0 {
                    lo / hi
                } else {
                    0.0
                }
            }
            None => 0.0,
        };
        self.pivot_ratio = ratio;
        let th = self.config.threshold;
        if ratio < th {
            let u = 1.0 - ratio / th;
            self.damping = self.config.max_damping * u * u;
            self.singular = true;
        } else {
            self.damping = 0.0;
            self.singular = false;
        }
        self.lambda = match chol {
            Some(c) if self.damping == 0.0 => c.inverse(),
            _ => Cholesky::new(damp6(&self.lambda_inv, self.damping))
                .ok_or(WbcError::Singular)?
                .inverse(),
        };
        Ok(())
    }

    /// J M^-1 D_v J_v^T + J_r M_r^-1 D_r J_r^T for diagonal weights (d_v, d_r).
    fn weighted(&self, d_v: &Vector3<f64>, d_r: &Vector7) -> Matrix6<f64> {
        let mut a = Matrix6::zeros();
        for k in 0..3 {
            let c = self.jv.column(k);
            a += (c * c.transpose()) * (d_v[k] / self.m_v[k]);
        }
        for k in 0..7 {
            a += (self.x.column(k) * self.jr.column(k).transpose()) * d_r[k];
        }
        a
    }

    /// Lambda_wv^-1 + Lambda_wr^-1 of (15) for the task weights, damped, factorised.
    fn task_lu(
        &self,
        s_v: &Vector3<f64>,
        s_r: &Vector7,
    ) -> Result<LU<f64, nalgebra::Const<6>, nalgebra::Const<6>>, WbcError> {
        check_weights(s_v, s_r)?;
        let a = self.weighted(&s_v.map(|x| 1.0 / x), &s_r.map(|x| 1.0 / x));
        Ok(LU::new(damp6(&a, self.damping)))
    }

    /// S^-1 J^T y: the weighted torque of (15) from y = (...)^-1 Lambda^-1 F.
    fn weighted_torque(&self, s_v: &Vector3<f64>, s_r: &Vector7, y: &Vector6<f64>) -> Vector10 {
        let mut tau = Vector10::zeros();
        let tv = self.jv.transpose() * y;
        let tr = self.jr.transpose() * y;
        for k in 0..3 {
            tau[k] = tv[k] / s_v[k];
        }
        for k in 0..7 {
            tau[3 + k] = tr[k] / s_r[k];
        }
        tau
    }

    /// tau_task by the block form (15): S^-1 J^T (Lambda_wv^-1 + Lambda_wr^-1)^-1 Lambda^-1 F_c.
    pub fn tau_task(
        &self,
        s_v: &Vector3<f64>,
        s_r: &Vector7,
        f_c: &Vector6<f64>,
    ) -> Result<Vector10, WbcError> {
        let lu = self.task_lu(s_v, s_r)?;
        let y = lu
            .solve(&(self.lambda_inv * f_c))
            .ok_or(WbcError::Singular)?;
        let tau = self.weighted_torque(s_v, s_r, &y);
        if tau.iter().all(|x| x.is_finite()) {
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
        &self,
        s_v: &Vector3<f64>,
        s_r: &Vector7,
        f_c: &Vector6<f64>,
        f_ext: &Vector6<f64>,
    ) -> Result<(Vector10, Vector3<f64>), WbcError> {
        let lu = self.task_lu(s_v, s_r)?;
        let mut rhs = nalgebra::Matrix6x2::<f64>::zeros();
        rhs.set_column(0, &(self.lambda_inv * f_c));
        rhs.set_column(1, &(self.lambda_inv * f_ext));
        let y = lu.solve(&rhs).ok_or(WbcError::Singular)?;
        let tau = self.weighted_torque(s_v, s_r, &y.column(0).into_owned());
        let ext = (self.jv.transpose() * y.column(1)).component_div(s_v);
        if tau.iter().chain(ext.iter()).all(|x| x.is_finite()) {
            Ok((tau, ext))
        } else {
            Err(WbcError::Singular)
        }
    }

    /// tau_null = P_W K_n tau_0 by the corrected block form (20), without forming P_W:
    /// u = I_S^-1 K_n tau0; tau_null = u - I_S^-1 sqrt(S) J^T G J M^-1 u.
    pub fn tau_null(
        &self,
        s_v: &Vector3<f64>,
        s_r: &Vector7,
        k_n: &Vector10,
        tau0: &Vector10,
    ) -> Result<Vector10, WbcError> {
        check_weights(s_v, s_r)?;
        let cv = s_v.map(|x| fm::sqrt(x) / (1.0 + x));
        let cr = s_r.map(|x| fm::sqrt(x) / (1.0 + x));
        let b = self.weighted(&cv, &cr);
        let lu = LU::new(damp6(&b, self.damping));
        let mut u = k_n.component_mul(tau0);
        for k in 0..3 {
            u[k] /= 1.0 + s_v[k];
        }
        for k in 0..7 {
            u[3 + k] /= 1.0 + s_r[k];
        }
        let uv: Vector3<f64> = u.fixed_rows::<3>(0).component_div(&self.m_v);
        let ur: Vector7 = self.mr_inv * u.fixed_rows::<7>(3);
        let w = self.jv * uv + self.jr * ur;
        let z = lu.solve(&w).ok_or(WbcError::Singular)?;
        let tv = self.jv.transpose() * z;
        let tr = self.jr.transpose() * z;
        let mut tau = u;
        for k in 0..3 {
            tau[k] -= cv[k] * tv[k];
        }
        for k in 0..7 {
            tau[3 + k] -= cr[k] * tr[k];
        }
        if tau.iter().all(|x| x.is_finite()) {
            Ok(tau)
        } else {
            Err(WbcError::Singular)
        }
    }

    /// The full P_W of the block form (20) for telemetry / inspection (not on the tick path).
    pub fn projector(&self, s_v: &Vector3<f64>, s_r: &Vector7) -> Result<Matrix10, WbcError> {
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
        let ur: Vector7 = self.mr_inv * v.fixed_rows::<7>(3);
        self.lambda * (self.jv * uv + self.jr * ur)
    }
}
