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

/// (sum of the squared strictly-upper entries, sum of the squared diagonal entries).
#[inline]
fn off_and_diag<const N: usize>(a: &SMatrix<f64, N, N>) -> (f64, f64) {
    let mut off = 0.0;
    let mut diag = 0.0;
    for p in 0..N {
        diag += a[(p, p)] * a[(p, p)];
        for q in (p + 1)..N {
            off += a[(p, q)] * a[(p, q)];
        }
    }
    (off, diag)
}

/// One cyclic Jacobi sweep (Golub & Van Loan, Alg. 8.5.3): A <- J^T A J, V <- V J.
#[inline]
fn jacobi_sweep<const N: usize>(a: &mut SMatrix<f64, N, N>, v: &mut SMatrix<f64, N, N>) {
    for p in 0..N.saturating_sub(1) {
        for q in (p + 1)..N {
            let apq = a[(p, q)];
            if apq == 0.0 {
                continue;
            }
            let (t, c) = jacobi_rotation((a[(q, q)] - a[(p, p)]) / (2.0 * apq));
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

/// One cyclic Jacobi sweep on a symmetric 6x6 A, using the symmetry (Golub & Van Loan,
/// Alg. 8.5.2's update: a_pp -= t a_pq, a_qq += t a_pq, a_pq = 0, one pass over the other
/// rows): about half the work of [`jacobi_sweep`]'s two full passes.
#[inline]
fn jacobi_sweep_sym6(a: &mut Matrix6<f64>, v: &mut Matrix6<f64>) {
    for p in 0..5 {
        for q in (p + 1)..6 {
            let apq = a[(p, q)];
            if apq == 0.0 {
                continue;
            }
            let dqp = a[(q, q)] - a[(p, p)];
            let (t, c) = if apq.abs() < 1e-4 * dqp.abs() {
                // Small rotation (the rule after a warm start): t = tan(atan(2x)/2) =
                // x - x^3 + 2x^5 - ..., x = a_pq / (a_qq - a_pp), |x| < 1e-4 (the next term,
                // 5x^7, is below 1e-16 x); c = 1/sqrt(1+t^2) = 1 - t^2/2 + 3t^4/8 - ...
                // (next term 5t^6/16 < 1e-24). No square root, one division.
                let x = apq / dqp;
                let x2 = x * x;
                let t = x * (1.0 - x2 * (1.0 - 2.0 * x2));
                let t2 = t * t;
                (t, 1.0 - t2 * (0.5 - 0.375 * t2))
            } else if apq.abs() < 1e-2 * dqp.abs() {
                // A moderate one (a tick of a fast motion): the same series further, t = sum
                // (-1)^n C_n x^(2n+1) (Catalan numbers) to 14 x^9 (next term 42 x^11 < 5e-21
                // x for |x| < 1e-2) and c = (1+t^2)^-1/2 to 35 t^8/128 (next 63 t^10/256 <
                // 3e-21): polynomials in place of the dependent square roots and divisions
                // of the exact rotation.
                let x = apq / dqp;
                let x2 = x * x;
                let t = x * (1.0 - x2 * (1.0 - x2 * (2.0 - x2 * (5.0 - 14.0 * x2))));
                let t2 = t * t;
                let c = 1.0 - t2 * (0.5 - t2 * (0.375 - t2 * (0.3125 - 0.273_437_5 * t2)));
                (t, c)
            } else {
                jacobi_rotation(dqp / (2.0 * apq))
            };
            let s = t * c;
            a[(p, p)] -= t * apq;
            a[(q, q)] += t * apq;
            a[(p, q)] = 0.0;
            a[(q, p)] = 0.0;
            for k in 0..6 {
                if k != p && k != q {
                    let (akp, akq) = (a[(k, p)], a[(k, q)]);
                    let (np, nq) = (c * akp - s * akq, s * akp + c * akq);
                    a[(k, p)] = np;
                    a[(p, k)] = np;
                    a[(k, q)] = nq;
                    a[(q, k)] = nq;
                }
            }
            for k in 0..6 {
                let (vkp, vkq) = (v[(k, p)], v[(k, q)]);
                v[(k, p)] = c * vkp - s * vkq;
                v[(k, q)] = s * vkp + c * vkq;
            }
        }
    }
}

/// The Jacobi rotation (t = tan, c = cos) that zeroes a_pq, from theta = (a_qq - a_pp) /
/// (2 a_pq): the smaller root t = sign(theta) / (|theta| + sqrt(theta^2 + 1)) (Golub & Van
/// Loan, Alg. 8.5.1), 1 / (2 theta) where theta^2 would overflow.
#[inline]
fn jacobi_rotation(theta: f64) -> (f64, f64) {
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
    (t, 1.0 / crate::wbc::fm::sqrt(t * t + 1.0))
}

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
    if !crate::all_finite(a.as_slice()) {
        return None;
    }
    let (mut a, mut v) = match v0 {
        Some(v0) if crate::all_finite(v0.as_slice()) => (v0.transpose() * a * v0, *v0),
        _ => (*a, SMatrix::<f64, N, N>::identity()),
    };
    for _ in 0..MAX_JACOBI_SWEEPS {
        let (off, diag) = off_and_diag(&a);
        if off <= 1e-32 * diag || off == 0.0 {
            return Some((a.diagonal(), v));
        }
        jacobi_sweep(&mut a, &mut v);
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

/// Relative accuracy to which [`GeometricMeanDamping`] stops its Jacobi sweeps: the
/// neglected third-order term of the square root, about |E|^3 / (16 s_min^5), is kept
/// below this times s_max (E: the off-diagonal rest, s: the square roots of the diagonal;
/// see [`spd_sqrt6`]).
const SQRT_REL_TOL: f64 = 1e-15;

/// Modified Gram-Schmidt on the columns of `v` (the warm start drifts from orthogonal by
/// round-off over many ticks; a non-orthogonal V would bias V^T M V). `None` if a column
/// collapses or is not finite.
fn orthonormalize6(v: &Matrix6<f64>) -> Option<Matrix6<f64>> {
    let mut v = *v;
    orthonormalize6_mut(&mut v).then_some(v)
}

/// [`orthonormalize6`] in place; `false` where it is `None` (`v` then partly written).
///
/// Modified Gram-Schmidt, arranged for a short serial chain (it was the tick's largest
/// after the factorisations, ~0.14 us of 2.2; perf, tick bench):
/// - right-looking: once column i is normalised, its projection leaves every later column in
///   one step, and those updates are independent of each other;
/// - column i's projections leave the later columns unnormalised, v_j -= ((v_i . v_j) /
///   (v_i . v_i)) v_i (the same as (q_i . v_j) q_i to round-off): the chain from one column
///   to the next is a dot product and a division, and the square root that normalises
///   column i runs beside it instead of on it;
/// - the six-term sums are summed pairwise (depth 3 instead of a chain of 5 additions).
///
/// The same projections as the left-looking loop, to round-off: on the test's 1000
/// near-orthogonal warm starts the entries are within 3.4e-16 of
/// [`orthonormalize6_left_looking`]'s and V^T V within 6.7e-16 of I. Over the column-major array as
/// [`crate::wbc::ldlt_into`]: no index checks.
#[inline]
fn orthonormalize6_mut(v: &mut Matrix6<f64>) -> bool {
    #[inline(always)]
    fn dot6(a: &[f64; 6], b: &[f64; 6]) -> f64 {
        ((a[0] * b[0] + a[1] * b[1]) + (a[2] * b[2] + a[3] * b[3])) + (a[4] * b[4] + a[5] * b[5])
    }
    let c = &mut v.data.0;
    for i in 0..6 {
        let ci = c[i];
        let n2 = dot6(&ci, &ci);
        if !(n2 > 0.25 && n2.is_finite()) {
            return false;
        }
        let inv2 = 1.0 / n2;
        for cj in c.iter_mut().skip(i + 1) {
            let d = dot6(&ci, cj) * inv2;
            for k in 0..6 {
                cj[k] -= d * ci[k];
            }
        }
        let inv = 1.0 / crate::wbc::fm::sqrt(n2);
        for x in c[i].iter_mut() {
            *x *= inv;
        }
    }
    true
}

/// The left-looking modified Gram-Schmidt [`orthonormalize6_mut`] replaced (its loop order
/// and sums, sequential), kept as the reference its test compares with.
#[cfg(test)]
fn orthonormalize6_left_looking(v: &mut Matrix6<f64>) -> bool {
    for j in 0..6 {
        for i in 0..j {
            let mut d = 0.0;
            for k in 0..6 {
                d += v[(k, i)] * v[(k, j)];
            }
            for k in 0..6 {
                v[(k, j)] -= d * v[(k, i)];
            }
        }
        let mut n2 = 0.0;
        for k in 0..6 {
            n2 += v[(k, j)] * v[(k, j)];
        }
        if !(n2 > 0.25 && n2.is_finite()) {
            return false;
        }
        let inv = 1.0 / crate::wbc::fm::sqrt(n2);
        for k in 0..6 {
            v[(k, j)] *= inv;
        }
    }
    true
}

/// Principal square root S = V diag(sqrt w) V^T of a symmetric positive definite 6x6 M by
/// Jacobi on V0^T M V0 (V0: a warm start, e.g. last tick's V), stopped early with a
/// second-order correction: in the basis V, with A = diag(w) + E, S = diag(s) + F + G with
/// F_ij = E_ij / (s_i + s_j) (the Newton step of S^2 = A) and G_ij = -(F^2)_ij / (s_i + s_j)
/// (the next term, only when the first order is not already within the tolerance), exact to
/// third order in E; one 6x6 product, cheaper than the Jacobi sweep the first-order
/// correction alone needed more (2.0 -> 1.0 sweeps a tick on the tick bench's 1 kHz
/// trajectory).
/// Returns (S, V); `None` if M is not SPD or not finite or the sweeps did not converge.
pub fn spd_sqrt6(
    m: &Matrix6<f64>,
    v0: Option<&Matrix6<f64>>,
) -> Option<(Matrix6<f64>, Matrix6<f64>)> {
    if !crate::all_finite(m.as_slice()) {
        return None;
    }
    let (a, v) = match v0.and_then(orthonormalize6) {
        Some(v0) => (congruence(m, &v0), v0),
        None => ((m + m.transpose()) * 0.5, Matrix6::identity()),
    };
    spd_sqrt6_sweeps(a, v)
}

/// V^T M V of a symmetric M: T = M V, then the upper triangle of V^T T (dots of
/// contiguous columns), mirrored (symmetric by construction; 342 multiply-adds instead of
/// 432 and a symmetrisation).
#[inline]
fn congruence(m: &Matrix6<f64>, v: &Matrix6<f64>) -> Matrix6<f64> {
    let t = m * v;
    let mut a = Matrix6::zeros();
    for j in 0..6 {
        let tj = t.column(j);
        for i in 0..=j {
            let x = v.column(i).dot(&tj);
            a[(i, j)] = x;
            a[(j, i)] = x;
        }
    }
    a
}

/// [`spd_sqrt6`] from A = V^T M V (symmetric) and the orthonormal V.
fn spd_sqrt6_sweeps(
    mut a: Matrix6<f64>,
    mut v: Matrix6<f64>,
) -> Option<(Matrix6<f64>, Matrix6<f64>)> {
    let mut converged = false;
    let mut second_order = false;
    for _ in 0..MAX_JACOBI_SWEEPS {
        let (off, diag) = off_and_diag(&a);
        let (mut w_min, mut w_max) = (f64::INFINITY, 0.0f64);
        for i in 0..6 {
            w_min = w_min.min(a[(i, i)]);
            w_max = w_max.max(a[(i, i)]);
        }
        if off == 0.0 || off <= 1e-32 * diag {
            converged = true;
            break;
        }
        if w_min > 0.0 {
            // |E|_F^2 = 2 off. Else, after the second-order correction the residual is
            // |F G + G F + G^2| <= |E|^3 / (8 s_min^4) (1 + |E| / (8 s_min^2)) (|F| <=
            // |E| / (2 s_min), |G| <= |F|^2 / (2 s_min)), so the square root is off by about
            // |E|^3 / (16 s_min^5): kept below tol s_max with a factor 2 of margin, and the
            // expansion only used for |E| <= 1e-3 w_min.
            let (s_min, s_max) = (crate::wbc::fm::sqrt(w_min), crate::wbc::fm::sqrt(w_max));
            let s_min2 = s_min * s_min;
            // First order enough: |G| <= |E|^2 / (8 s_min^3) <= tol s_max.
            if 2.0 * off <= 8.0 * SQRT_REL_TOL * s_max * s_min2 * s_min {
                converged = true;
                break;
            }
            let e = crate::wbc::fm::sqrt(2.0 * off);
            if e <= 1e-3 * w_min
                && e * e * e <= 8.0 * SQRT_REL_TOL * s_max * s_min2 * s_min2 * s_min
            {
                converged = true;
                second_order = true;
                break;
            }
        }
        jacobi_sweep_sym6(&mut a, &mut v);
    }
    if !converged {
        return None;
    }
    let mut s = Vector6::zeros();
    for i in 0..6 {
        let w = a[(i, i)];
        if w.is_nan() || w <= 0.0 {
            return None;
        }
        s[i] = crate::wbc::fm::sqrt(w);
    }
    // First order: F_ij = E_ij / (s_i + s_j) solves diag(s) F + F diag(s) = E, and
    // (diag(s) + F)^2 = A + F^2. Second order: G solves diag(s) G + G diag(s) = -F^2
    // (its diagonal too); (diag(s) + F + G)^2 = A + F G + G F + G^2.
    let mut f = Matrix6::zeros();
    for i in 0..6 {
        for j in (i + 1)..6 {
            let x = 0.5 * (a[(i, j)] + a[(j, i)]) / (s[i] + s[j]);
            f[(i, j)] = x;
            f[(j, i)] = x;
        }
    }
    let mut sa = f;
    if second_order {
        let f2 = f * f;
        for i in 0..6 {
            sa[(i, i)] = s[i] - f2[(i, i)] / (2.0 * s[i]);
            for j in (i + 1)..6 {
                let g = -0.5 * (f2[(i, j)] + f2[(j, i)]) / (s[i] + s[j]);
                sa[(i, j)] += g;
                sa[(j, i)] += g;
            }
        }
    } else {
        for i in 0..6 {
            sa[(i, i)] = s[i];
        }
    }
    let r = v * sa * v.transpose();
    let r = (r + r.transpose()) * 0.5;
    if crate::all_finite(r.as_slice()) {
        Some((r, v))
    } else {
        None
    }
}

/// Relative size |E| / w_min of the off-diagonal rest up to which the third-order series of
/// [`spd_sqrt6_tracked`] is used (as the second order of [`spd_sqrt6`]).
const SERIES_MAX_REL_OFF: f64 = 1e-3;

/// [`spd_sqrt6`] for a square root tracked from tick to tick: the warm start is extrapolated
/// from the last two ticks' eigenvector estimates, V0 = orth(2 V_1 - V_2) (`v1` the last,
/// `v2` the one before; `v1` alone when `v2` is None or the extrapolation collapses),
/// which on a smooth trajectory leaves an off-diagonal rest O(h^2) instead of O(h) (the
/// tick bench's 1 kHz trajectory: |E| / w_min 0.14 -> 4e-4, median). When that rest is
/// within [`SERIES_MAX_REL_OFF`] of the smallest eigenvalue the square root is the series
/// S = diag(s) + F + G + H in the basis V0, exact to fourth order in E (F, G as in
/// [`spd_sqrt6`]; H solves diag(s) H + H diag(s) = -(F G + G F); the residual of S^2 = A is
/// F H + H F + G^2 + ..., |.| <= 5 |F|^4 / sigma^2 (1 + 1e-3), sigma = 2 s_min, so S is
/// off by at most 5 |E|^4 / (128 s_min^7): kept below [`SQRT_REL_TOL`] s_max with a factor
/// 2 of margin, the same tolerance as [`spd_sqrt6`]), with no Jacobi sweep; the
/// eigenvectors for the next tick are V0 (I + Omega), Omega_ij = E_ij / (w_j - w_i) (first
/// order; orthonormalised by the next call; a pair of close eigenvalues, |E_ij| > 0.1
/// |w_j - w_i|, is left unrotated). Otherwise Jacobi sweeps as [`spd_sqrt6`], from V0.
/// Returns (S, the next tick's V); `None` as [`spd_sqrt6`].
pub fn spd_sqrt6_tracked(
    m: &Matrix6<f64>,
    v1: Option<&Matrix6<f64>>,
    v2: Option<&Matrix6<f64>>,
) -> Option<(Matrix6<f64>, Matrix6<f64>)> {
    let (mut s, mut v) = (Matrix6::zeros(), Matrix6::zeros());
    spd_sqrt6_tracked_into(m, v1, v2, &mut s, &mut v).then_some((s, v))
}

/// The series' second-order term G_ij = -(F^2)_ij / (s_i + s_j) (`rs` holds the
/// 1 / (s_i + s_j)). F is symmetric, so F^2 is too, bit for bit ((F^2)_ij and (F^2)_ji sum
/// the same products f_ik f_kj in the same order), and the old -((F^2)_ij + (F^2)_ji) / 2
/// is -(F^2)_ij exactly: the lower triangle, mirrored, is the whole product (21 of its 36
/// dot products).
#[inline]
fn series_g(f: &Matrix6<f64>, rs: &Matrix6<f64>) -> Matrix6<f64> {
    let fc = &f.data.0;
    let mut g = Matrix6::zeros();
    for j in 0..6 {
        for i in j..6 {
            let mut x = 0.0;
            for (k, col) in fc.iter().enumerate() {
                x += col[i] * fc[j][k];
            }
            let v = -x * rs[(i, j)];
            g[(i, j)] = v;
            g[(j, i)] = v;
        }
    }
    g
}

/// [`spd_sqrt6_tracked`] into `s_out` (S) and `v_out` (the next tick's V), which are
/// written only when it succeeds (returns true): the tick's damping keeps its matrices in
/// place instead of returning them through an `Option` of a tuple (two 6x6 copies a tick).
pub fn spd_sqrt6_tracked_into(
    m: &Matrix6<f64>,
    v1: Option<&Matrix6<f64>>,
    v2: Option<&Matrix6<f64>>,
    s_out: &mut Matrix6<f64>,
    v_out: &mut Matrix6<f64>,
) -> bool {
    let put = |r: Option<(Matrix6<f64>, Matrix6<f64>)>,
               s_out: &mut Matrix6<f64>,
               v_out: &mut Matrix6<f64>| {
        match r {
            Some((s, v)) => {
                *s_out = s;
                *v_out = v;
                true
            }
            None => false,
        }
    };
    if !crate::all_finite(m.as_slice()) {
        return false;
    }
    let mut v0 = Matrix6::zeros();
    let ok = match (v1, v2) {
        (Some(v1), Some(v2)) => {
            v0 = v1 * 2.0 - v2;
            orthonormalize6_mut(&mut v0) || {
                v0 = *v1;
                orthonormalize6_mut(&mut v0)
            }
        }
        (Some(v1), None) => {
            v0 = *v1;
            orthonormalize6_mut(&mut v0)
        }
        _ => false,
    };
    if !ok {
        let r = spd_sqrt6_sweeps((m + m.transpose()) * 0.5, Matrix6::identity());
        return put(r, s_out, v_out);
    }
    let a = congruence(m, &v0);
    let (off, _) = off_and_diag(&a);
    let (mut w_min, mut w_max) = (f64::INFINITY, 0.0f64);
    for i in 0..6 {
        w_min = w_min.min(a[(i, i)]);
        w_max = w_max.max(a[(i, i)]);
    }
    let e = crate::wbc::fm::sqrt(2.0 * off);
    let series = w_min > 0.0
        && w_min.is_finite()
        && w_max.is_finite()
        && e <= SERIES_MAX_REL_OFF * w_min
        && {
            let (s_min, s_max) = (crate::wbc::fm::sqrt(w_min), crate::wbc::fm::sqrt(w_max));
            let s_min2 = s_min * s_min;
            let e2 = e * e;
            e2 * e2 <= 12.8 * SQRT_REL_TOL * s_max * s_min2 * s_min2 * s_min2 * s_min
        };
    if !series {
        return put(spd_sqrt6_sweeps(a, v0), s_out, v_out);
    }
    let mut s = Vector6::zeros();
    for i in 0..6 {
        s[i] = crate::wbc::fm::sqrt(a[(i, i)]);
    }
    // 1 / (s_i + s_j), shared by F, G and H (21 divisions instead of 87).
    let mut rs = Matrix6::zeros();
    for i in 0..6 {
        for j in i..6 {
            let r = 1.0 / (s[i] + s[j]);
            rs[(i, j)] = r;
            rs[(j, i)] = r;
        }
    }
    let mut f = Matrix6::zeros();
    let mut omega = Matrix6::identity();
    for i in 0..6 {
        for j in (i + 1)..6 {
            let aij = a[(i, j)];
            let x = aij * rs[(i, j)];
            f[(i, j)] = x;
            f[(j, i)] = x;
            let gap = a[(j, j)] - a[(i, i)];
            if aij.abs() <= 0.1 * gap.abs() {
                let o = aij / gap;
                omega[(i, j)] = o;
                omega[(j, i)] = -o;
            }
        }
    }
    let g = series_g(&f, &rs);
    let p = f * g;
    let mut sa = f + g;
    for i in 0..6 {
        sa[(i, i)] += s[i];
        for j in 0..6 {
            sa[(i, j)] -= (p[(i, j)] + p[(j, i)]) * rs[(i, j)];
        }
    }
    let r = congruence(&sa, &v0.transpose());
    if crate::all_finite(r.as_slice()) {
        *s_out = r;
        *v_out = v0 * omega;
        true
    } else {
        false
    }
}

/// The damping design in the matrix geometric mean form, for a damping ratio common to
/// all modes: D = 2 xi K^{1/2} (K^{-1/2} Lambda K^{-1/2})^{1/2} K^{1/2} (Table III),
/// which equals the double diagonalization's Q diag(2 xi sqrt(k0)) Q^T (with
/// Lambda = Q Q^T, K = Q K0 Q^T: K^{-1/2} Lambda K^{-1/2} = (K^{-1/2} Q)(K^{-1/2} Q)^T and
/// D = Lambda (Lambda^-1 K)^{1/2} 2 xi = 2 xi Lambda # K). K is fixed per controller, so
/// K^{+-1/2} are computed once here; a tick needs one SPD 6x6 square root, warm-started.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeometricMeanDamping {
    /// K^{1/2}.
    k_half: Matrix6<f64>,
    /// K^{-1/2}.
    k_inv_half: Matrix6<f64>,
    /// When K is diagonal (then the products are scalings): the matrices
    /// 1 / (h_i h_j) and 2 xi h_i h_j of h = diag(K)^{1/2}, for [`Self::whitened`] and
    /// [`Self::colored`] (built once: 36 divisions a tick became products).
    k_half_diag: Option<(Matrix6<f64>, Matrix6<f64>)>,
    /// 2 xi.
    two_xi: f64,
}

/// Result of [`GeometricMeanDamping::design`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeometricMeanDesign {
    /// D = 2 xi Lambda # K.
    pub d: Matrix6<f64>,
    /// Eigenvectors of K^{-1/2} Lambda K^{-1/2}, for the next warm start (from
    /// [`GeometricMeanDamping::design_tracked`]'s series: an estimate, orthonormal to first
    /// order; every warm start is orthonormalised before use).
    pub v: Matrix6<f64>,
}

impl GeometricMeanDamping {
    /// `None` when the xi_i differ (use [`double_diagonalization`]), a xi is negative or
    /// not finite, or K is not symmetric positive definite.
    pub fn new(k: &Matrix6<f64>, xi: &Vector6<f64>) -> Option<Self> {
        let x0 = xi[0];
        if !(x0.is_finite() && x0 >= 0.0) || xi.iter().any(|x| *x != x0) {
            return None;
        }
        let k = (k + k.transpose()) * 0.5;
        let (w, v) = symmetric_eigen6(&k)?;
        if !w.iter().all(|x| x.is_finite() && *x > 0.0) {
            return None;
        }
        let sq = w.map(crate::wbc::fm::sqrt);
        let k_half = v * Matrix6::from_diagonal(&sq) * v.transpose();
        let k_inv_half = v * Matrix6::from_diagonal(&sq.map(|x| 1.0 / x)) * v.transpose();
        let is_diag = (0..6).all(|i| (0..6).all(|j| i == j || k[(i, j)] == 0.0));
        let two_xi = 2.0 * x0;
        let k_half_diag = is_diag.then(|| {
            let h = k.diagonal().map(crate::wbc::fm::sqrt);
            (
                Matrix6::from_fn(|i, j| 1.0 / (h[i] * h[j])),
                Matrix6::from_fn(|i, j| two_xi * (h[i] * h[j])),
            )
        });
        Some(Self {
            k_half: (k_half + k_half.transpose()) * 0.5,
            k_inv_half: (k_inv_half + k_inv_half.transpose()) * 0.5,
            k_half_diag,
            two_xi,
        })
    }

    /// D for `lambda`, warm-started from `v_prev` (a previous [`GeometricMeanDesign::v`]).
    /// Bounded time (at most [`MAX_JACOBI_SWEEPS`] sweeps), no allocation.
    pub fn design(
        &self,
        lambda: &Matrix6<f64>,
        v_prev: Option<&Matrix6<f64>>,
    ) -> Result<GeometricMeanDesign, DampingError> {
        self.design_with(lambda, |m| spd_sqrt6(m, v_prev))
    }

    /// [`GeometricMeanDamping::design`] for a Lambda tracked from tick to tick: the square
    /// root by [`spd_sqrt6_tracked`] from the last two designs' `v` (`v_prev` the last,
    /// `v_prev2` the one before). The same D to the same tolerance; on a smooth trajectory
    /// no Jacobi sweep.
    #[inline]
    pub fn design_tracked(
        &self,
        lambda: &Matrix6<f64>,
        v_prev: Option<&Matrix6<f64>>,
        v_prev2: Option<&Matrix6<f64>>,
    ) -> Result<GeometricMeanDesign, DampingError> {
        let (mut d, mut v) = (Matrix6::zeros(), Matrix6::zeros());
        self.design_tracked_into(lambda, v_prev, v_prev2, &mut d, &mut v)?;
        Ok(GeometricMeanDesign { d, v })
    }

    /// [`GeometricMeanDamping::design_tracked`] into `d` and `v` (the tick's own matrices,
    /// without the copies of a returned design), which are written only when it succeeds.
    /// `v` must not be `v_prev` or `v_prev2` (the borrows say so).
    pub fn design_tracked_into(
        &self,
        lambda: &Matrix6<f64>,
        v_prev: Option<&Matrix6<f64>>,
        v_prev2: Option<&Matrix6<f64>>,
        d: &mut Matrix6<f64>,
        v: &mut Matrix6<f64>,
    ) -> Result<(), DampingError> {
        let m = self.whitened(lambda);
        let mut s = Matrix6::zeros();
        // M is SPD iff Lambda is; a failure is Lambda's (or non-convergence).
        if !spd_sqrt6_tracked_into(&m, v_prev, v_prev2, &mut s, v) {
            return Err(DampingError::InertiaNotPositiveDefinite);
        }
        self.colored(&s, d);
        Ok(())
    }

    /// K^{-1/2} Lambda K^{-1/2} (symmetrised), whose square root the design takes.
    #[inline]
    fn whitened(&self, lambda: &Matrix6<f64>) -> Matrix6<f64> {
        let sym = (lambda + lambda.transpose()) * 0.5;
        match &self.k_half_diag {
            Some((inv_hh, _)) => sym.component_mul(inv_hh),
            None => {
                let m = self.k_inv_half * sym * self.k_inv_half;
                (m + m.transpose()) * 0.5
            }
        }
    }

    /// D = 2 xi K^{1/2} S K^{1/2} (symmetrised) from the square root S, into `d`.
    #[inline]
    fn colored(&self, s: &Matrix6<f64>, d: &mut Matrix6<f64>) {
        *d = match &self.k_half_diag {
            Some((_, two_xi_hh)) => s.component_mul(two_xi_hh),
            None => {
                let d = self.k_half * s * self.k_half * self.two_xi;
                (d + d.transpose()) * 0.5
            }
        };
    }

    #[inline]
    fn design_with(
        &self,
        lambda: &Matrix6<f64>,
        sqrt: impl FnOnce(&Matrix6<f64>) -> Option<(Matrix6<f64>, Matrix6<f64>)>,
    ) -> Result<GeometricMeanDesign, DampingError> {
        let m = self.whitened(lambda);
        // M is SPD iff Lambda is; a failure is Lambda's (or non-convergence).
        let (s, v) = sqrt(&m).ok_or(DampingError::InertiaNotPositiveDefinite)?;
        let mut d = Matrix6::zeros();
        self.colored(&s, &mut d);
        Ok(GeometricMeanDesign { d, v })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The tick's Gram-Schmidt gives the left-looking one's columns to round-off and fails
    /// where it fails: near-orthogonal warm starts (the tick's case), random matrices and
    /// matrices with a collapsing column.
    #[test]
    fn gram_schmidt_matches_the_left_looking_one() {
        let mut rnd = crate::uniform_pm1(0x6a09_e667_f3bc_c908);
        let (mut ok, mut failed) = (0, 0);
        for case in 0..3000 {
            let q = crate::damping::symmetric_eigen6(&{
                let a = Matrix6::from_fn(|_, _| rnd());
                a + a.transpose()
            })
            .map(|(_, v)| v)
            .unwrap_or_else(Matrix6::identity);
            let v0 = match case % 3 {
                0 => q + Matrix6::from_fn(|_, _| 1e-6 * rnd()),
                1 => Matrix6::from_fn(|_, _| rnd()),
                _ => {
                    let mut m = q;
                    let c = m.column(0).into_owned();
                    m.set_column(3, &(c * (1.0 + 1e-3 * rnd())));
                    m
                }
            };
            let (mut a, mut b) = (v0, v0);
            let (ra, rb) = (
                orthonormalize6_mut(&mut a),
                orthonormalize6_left_looking(&mut b),
            );
            assert_eq!(ra, rb, "case {case}");
            if ra {
                ok += 1;
                let tol = if case % 3 == 0 { 1e-15 } else { 1e-12 };
                assert!((a - b).amax() < tol, "case {case}: {:e}", (a - b).amax());
                let ortho = (a.transpose() * a - Matrix6::identity()).amax();
                assert!(ortho < 1e-14, "case {case}: {ortho:e}");
            } else {
                failed += 1;
            }
        }
        assert!(ok > 1000 && failed > 500, "ok {ok}, failed {failed}");
    }

    /// [`series_g`] is the old -(F^2 + F^2^T)/2 / (s_i + s_j) with nalgebra's full product,
    /// bit for bit, on random symmetric F with a zero diagonal (the series' F).
    #[test]
    fn series_g_is_the_full_product_form_bit_for_bit() {
        let mut rnd = crate::uniform_pm1(0x1f83_d9ab_fb41_bd6b);
        for case in 0..500 {
            let f = {
                let a = Matrix6::from_fn(|_, _| 1e-3 * rnd());
                let mut s = a + a.transpose();
                for i in 0..6 {
                    s[(i, i)] = 0.0;
                }
                s
            };
            let rs = Matrix6::from_fn(|i, j| 1.0 / (2.0 + rnd().abs() + (i + j) as f64));
            let rs = (rs + rs.transpose()) * 0.5;
            let f2 = f * f;
            let old = Matrix6::from_fn(|i, j| -0.5 * (f2[(i, j)] + f2[(j, i)]) * rs[(i, j)]);
            let new = series_g(&f, &rs);
            for (a, b) in old.iter().zip(new.iter()) {
                assert_eq!(a.to_bits(), b.to_bits(), "case {case}");
            }
        }
    }
}
