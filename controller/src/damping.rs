//! Impedance damping by double diagonalization (Table III, ref. \[19\] Albu-Schaeffer et al.).
//!
//! Find Q with Lambda = Q Q^T and K = Q K0 Q^T, K0 diagonal: Cholesky Lambda = L L^T,
//! symmetric eigendecomposition L^-1 K L^-T = V K0 V^T, Q = L V; then
//! D = Q diag(2 xi_i sqrt(k0_i)) Q^T, which gives each decoupled mode of
//! Lambda xdd + D xd + K x = 0 the damping ratio xi_i (0.7 in Table III).
use nalgebra::{Cholesky, Matrix6, SMatrix, SVector, Vector6};

/// Default damping ratio (Table III).
pub const XI: f64 = 0.7;

/// Sweep cap of the Jacobi eigen-solver: bounded time on the control path (6x6
/// symmetric matrices converge in 5-8 sweeps).
pub const MAX_JACOBI_SWEEPS: usize = 30;

/// Eigen-decomposition A = V diag(w) V^T of a symmetric NxN matrix by the cyclic Jacobi
/// method (Golub & Van Loan, Alg. 8.5.3), optionally warm-started from a previous
/// eigenvector matrix `v0` (Jacobi then runs on V0^T A V0, nearly diagonal when A changed
/// little, and typically needs 1-2 sweeps instead of 6-8). Written by hand because
/// nalgebra 0.33's `SymmetricEigen` returned, for some of the matrices of
/// `tests/wbc_damping.rs`, a decomposition with a relative recomposition error up to 0.17
/// (at every tolerance tried); Jacobi is accurate to round-off and its time is bounded by
/// the sweep cap. `None` if not converged within [`MAX_JACOBI_SWEEPS`] or not finite.
pub fn symmetric_eigen<const N: usize>(
    a: &SMatrix<f64, N, N>,
    v0: Option<&SMatrix<f64, N, N>>,
) -> Option<(SVector<f64, N>, SMatrix<f64, N, N>)> {
    if !a.iter().all(|x| x.is_finite()) {
        return None;
    }
    let (mut a, mut v) = match v0 {
        Some(v0) if v0.iter().all(|x| x.is_finite()) => (v0.transpose() * a * v0, *v0),
        _ => (*a, SMatrix::<f64, N, N>::identity()),
    };
    for _ in 0..MAX_JACOBI_SWEEPS {
        let mut off = 0.0;
        let mut diag = 0.0;
        for p in 0..N {
            diag += a[(p, p)] * a[(p, p)];
            for q in (p + 1)..N {
                off += a[(p, q)] * a[(p, q)];
            }
        }
        if off <= 1e-32 * diag || off == 0.0 {
            return Some((a.diagonal(), v));
        }
        for p in 0..N.saturating_sub(1) {
            for q in (p + 1)..N {
                let apq = a[(p, q)];
                if apq == 0.0 {
                    continue;
                }
                let theta = (a[(q, q)] - a[(p, p)]) / (2.0 * apq);
                let t = if theta.abs() > 1e150 {
                    0.5 / theta
                } else {
                    let r = crate::wbc::fm::sqrt(theta * theta + 1.0);
                    if theta >= 0.0 {
                        1.0 / (theta + r)
                    } else {
                        -1.0 / (-theta + r)
                    }
                };
                let c = 1.0 / crate::wbc::fm::sqrt(t * t + 1.0);
                let s = t * c;
                for k in 0..N {
                    let (akp, akq) = (a[(k, p)], a[(k, q)]);
                    a[(k, p)] = c * akp - s * akq;
                    a[(k, q)] = s * akp + c * akq;
                }
                for k in 0..N {
                    let (apk, aqk) = (a[(p, k)], a[(q, k)]);
                    a[(p, k)] = c * apk - s * aqk;
                    a[(q, k)] = s * apk + c * aqk;
                }
                for k in 0..N {
                    let (vkp, vkq) = (v[(k, p)], v[(k, q)]);
                    v[(k, p)] = c * vkp - s * vkq;
                    v[(k, q)] = s * vkp + c * vkq;
                }
            }
        }
    }
    None
}

/// [`symmetric_eigen`] for 6x6, cold start.
pub fn symmetric_eigen6(a: &Matrix6<f64>) -> Option<(Vector6<f64>, Matrix6<f64>)> {
    symmetric_eigen(a, None)
}

/// Why the damping design failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DampingError {
    /// Lambda is not symmetric positive definite.
    InertiaNotPositiveDefinite,
    /// L^-1 K L^-T has a non-positive eigenvalue (K not SPD) or the solver did not converge.
    StiffnessNotPositiveDefinite,
    /// A damping ratio is negative or not finite.
    BadDampingRatio,
}

/// Result of the double diagonalization.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DampingDesign {
    /// Q with Lambda = Q Q^T, K = Q diag(k0) Q^T.
    pub q: Matrix6<f64>,
    /// Generalised eigenvalues k0 of (K, Lambda).
    pub k0: Vector6<f64>,
    /// D = Q diag(2 xi sqrt(k0)) Q^T.
    pub d: Matrix6<f64>,
    /// Eigenvectors V of L^-1 K L^-T (Q = L V), for warm starts.
    pub v: Matrix6<f64>,
}

/// Double diagonalization damping design (Table III, ref. \[19\]).
pub fn double_diagonalization(
    lambda: &Matrix6<f64>,
    k: &Matrix6<f64>,
    xi: &Vector6<f64>,
) -> Result<DampingDesign, DampingError> {
    double_diagonalization_warm(lambda, k, xi, None)
}

/// [`double_diagonalization`] with the eigen-solver warm-started from the eigenvectors V
/// of a previous design (`v_prev`, e.g. last tick's; [`DampingDesign::v`]). Same result
/// to round-off; faster when Lambda changed little.
pub fn double_diagonalization_warm(
    lambda: &Matrix6<f64>,
    k: &Matrix6<f64>,
    xi: &Vector6<f64>,
    v_prev: Option<&Matrix6<f64>>,
) -> Result<DampingDesign, DampingError> {
    if !xi.iter().all(|x| x.is_finite() && *x >= 0.0) {
        return Err(DampingError::BadDampingRatio);
    }
    let sym = (lambda + lambda.transpose()) * 0.5;
    let l = Cholesky::new(sym)
        .ok_or(DampingError::InertiaNotPositiveDefinite)?
        .unpack();
    let l_inv = l
        .solve_lower_triangular(&Matrix6::identity())
        .ok_or(DampingError::InertiaNotPositiveDefinite)?;
    let a = l_inv * k * l_inv.transpose();
    let a = (a + a.transpose()) * 0.5;
    let (k0, vecs) =
        symmetric_eigen(&a, v_prev).ok_or(DampingError::StiffnessNotPositiveDefinite)?;
    if !k0.iter().all(|x| x.is_finite() && *x > 0.0) {
        return Err(DampingError::StiffnessNotPositiveDefinite);
    }
    let q = l * vecs;
    let mut dd = Vector6::zeros();
    for i in 0..6 {
        dd[i] = 2.0 * xi[i] * crate::wbc::fm::sqrt(k0[i]);
    }
    let d = q * Matrix6::from_diagonal(&dd) * q.transpose();
    Ok(DampingDesign {
        q,
        k0,
        d: (d + d.transpose()) * 0.5,
        v: vecs,
    })
}
