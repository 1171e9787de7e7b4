//! Impedance damping by double diagonalization (Table III, ref. [19] Albu-Schaeffer et al.).
//!
//! Find Q with Lambda = Q Q^T and K = Q K0 Q^T, K0 diagonal: Cholesky Lambda = L L^T,
//! symmetric eigendecomposition L^-1 K L^-T = V K0 V^T, Q = L V; then
//! D = Q diag(2 xi_i sqrt(k0_i)) Q^T, which gives each decoupled mode of
//! Lambda xdd + D xd + K x = 0 the damping ratio xi_i (0.7 in Table III).
use nalgebra::{Cholesky, Matrix6, SymmetricEigen, Vector6};

/// Default damping ratio (Table III).
pub const XI: f64 = 0.7;

/// Iteration cap of the eigen-solver: bounded time on the control path.
pub const MAX_EIGEN_ITERATIONS: usize = 200;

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
}

/// Double diagonalization damping design (Table III, ref. [19]).
pub fn double_diagonalization(
    lambda: &Matrix6<f64>,
    k: &Matrix6<f64>,
    xi: &Vector6<f64>,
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
    let eig = SymmetricEigen::try_new(a, f64::EPSILON, MAX_EIGEN_ITERATIONS)
        .ok_or(DampingError::StiffnessNotPositiveDefinite)?;
    let k0 = eig.eigenvalues;
    if !k0.iter().all(|x| x.is_finite() && *x > 0.0) {
        return Err(DampingError::StiffnessNotPositiveDefinite);
    }
    let q = l * eig.eigenvectors;
    let mut dd = Vector6::zeros();
    for i in 0..6 {
        dd[i] = 2.0 * xi[i] * crate::wbc::fm::sqrt(k0[i]);
    }
    let d = q * Matrix6::from_diagonal(&dd) * q.transpose();
    Ok(DampingDesign {
        q,
        k0,
        d: (d + d.transpose()) * 0.5,
    })
}
