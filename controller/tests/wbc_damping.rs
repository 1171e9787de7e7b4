//! Double diagonalization: D symmetric positive definite; Q Q^T = Lambda, Q K0 Q^T = K,
//! and each mode gets damping ratio xi (Q^-1 D Q^-T = diag(2 xi sqrt(k0))).
mod wbc_common;
use controller::damping::{double_diagonalization, double_diagonalization_warm, DampingError, XI};
use controller::impedance::default_stiffness;
use nalgebra::{Matrix6, Vector6};
use wbc_common::*;

fn random_spd6(rng: &mut Rng, lo: f64, hi: f64) -> Matrix6<f64> {
    let a = Matrix6::from_fn(|_, _| rng.range(-1.0, 1.0));
    let q = a.qr().q();
    let d = Vector6::from_fn(|_, _| rng.log_range(lo, hi));
    let m = q * Matrix6::from_diagonal(&d) * q.transpose();
    (m + m.transpose()) * 0.5
}

#[test]
fn damping_is_spd_and_reconstructs_lambda_and_k() {
    let mut rng = Rng::new(20);
    let xi = Vector6::repeat(XI);
    let (mut worst_l, mut worst_k) = (0.0f64, 0.0f64);
    for i in 0..20000 {
        let lam = random_spd6(&mut rng, 0.05, 50.0);
        let k = if i % 2 == 0 {
            default_stiffness()
        } else {
            random_spd6(&mut rng, 1.0, 1000.0)
        };
        let d = double_diagonalization(&lam, &k, &xi).unwrap();
        let el = (d.q * d.q.transpose() - lam).norm() / lam.norm();
        let k0 = Matrix6::from_diagonal(&d.k0);
        let ek = (d.q * k0 * d.q.transpose() - k).norm() / k.norm();
        worst_l = worst_l.max(el);
        worst_k = worst_k.max(ek);
        assert_eq!(d.d, d.d.transpose(), "D symmetric");
        let ev = d.d.symmetric_eigenvalues();
        assert!(ev.min() > 0.0, "D positive definite: {ev}");
        // Modal damping ratios.
        let qi = d.q.try_inverse().unwrap();
        let modal = qi * d.d * qi.transpose();
        for r in 0..6 {
            for c in 0..6 {
                let want = if r == c {
                    2.0 * XI * d.k0[r].sqrt()
                } else {
                    0.0
                };
                assert!(
                    (modal[(r, c)] - want).abs() < 1e-8 * (1.0 + want),
                    "modal {r},{c}"
                );
            }
        }
    }
    eprintln!("worst relative reconstruction: Lambda {worst_l:.2e}, K {worst_k:.2e}");
    assert!(worst_l < 1e-12, "Q Q^T = Lambda: {worst_l}");
    assert!(worst_k < 1e-11, "Q K0 Q^T = K: {worst_k}");
}

/// Scalar sanity check against the textbook: Lambda = m I, K = k I -> D = 2 xi sqrt(k m) I.
#[test]
fn scalar_case_matches_textbook() {
    let (m, k) = (3.0, 600.0);
    let d = double_diagonalization(
        &(Matrix6::identity() * m),
        &(Matrix6::identity() * k),
        &Vector6::repeat(0.7),
    )
    .unwrap();
    let want = 2.0 * 0.7 * (k * m).sqrt();
    assert!((d.d - Matrix6::identity() * want).norm() < 1e-9 * want);
}

#[test]
fn bad_inputs_are_rejected() {
    let xi = Vector6::repeat(0.7);
    let k = default_stiffness();
    let mut lam = Matrix6::identity();
    lam[(2, 2)] = -1.0;
    assert_eq!(
        double_diagonalization(&lam, &k, &xi),
        Err(DampingError::InertiaNotPositiveDefinite)
    );
    let mut kb = k;
    kb[(0, 0)] = -5.0;
    assert_eq!(
        double_diagonalization(&Matrix6::identity(), &kb, &xi),
        Err(DampingError::StiffnessNotPositiveDefinite)
    );
    assert_eq!(
        double_diagonalization(&Matrix6::identity(), &k, &Vector6::repeat(f64::NAN)),
        Err(DampingError::BadDampingRatio)
    );
}

/// The warm start (from a previous design's eigenvectors) gives the same D as a cold start.
#[test]
fn warm_start_gives_the_same_design() {
    let mut rng = Rng::new(21);
    let xi = Vector6::repeat(XI);
    let k = default_stiffness();
    let mut lam = random_spd6(&mut rng, 0.05, 50.0);
    let mut v = None;
    for _ in 0..2000 {
        let p = random_spd6(&mut rng, 1e-4, 1e-3);
        lam += p; // small drift, as from one tick to the next
        let cold = double_diagonalization(&lam, &k, &xi).unwrap();
        let warm = double_diagonalization_warm(&lam, &k, &xi, v.as_ref()).unwrap();
        assert!((cold.d - warm.d).norm() < 1e-11 * cold.d.norm());
        v = Some(warm.v);
    }
    // Even from an unrelated start it converges to the same D.
    let other = double_diagonalization(&random_spd6(&mut rng, 0.05, 50.0), &k, &xi).unwrap();
    let warm = double_diagonalization_warm(&lam, &k, &xi, Some(&other.v)).unwrap();
    let cold = double_diagonalization(&lam, &k, &xi).unwrap();
    assert!((cold.d - warm.d).norm() < 1e-11 * cold.d.norm());
}
