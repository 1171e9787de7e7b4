//! Shared helpers for the wbc_* tests: a small deterministic RNG and random
//! well-conditioned whole-body Jacobians and SPD arm inertias (independent of the model).
#![allow(dead_code)]
use controller::wbc::{Matrix6x10, Matrix7, Vector10, Vector7};
use nalgebra::{Vector3, Vector6};

/// SplitMix64: deterministic, seedable, good enough for test sampling.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [a, b).
    pub fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }
    /// Log-uniform in [a, b).
    pub fn log_range(&mut self, a: f64, b: f64) -> f64 {
        (a.ln() + (b.ln() - a.ln()) * self.uniform()).exp()
    }
    pub fn vec3(&mut self, a: f64, b: f64) -> Vector3<f64> {
        Vector3::from_fn(|_, _| self.range(a, b))
    }
    pub fn vec6(&mut self, a: f64, b: f64) -> Vector6<f64> {
        Vector6::from_fn(|_, _| self.range(a, b))
    }
    pub fn vec7(&mut self, a: f64, b: f64) -> Vector7 {
        Vector7::from_fn(|_, _| self.range(a, b))
    }
    pub fn vec10(&mut self, a: f64, b: f64) -> Vector10 {
        Vector10::from_fn(|_, _| self.range(a, b))
    }
}

/// Random whole-body Jacobian with MOCA's structure: J_v = [e_x, e_y, e_z x (p - p_base)]
/// (x, y, yaw of the base, rank 3) and a random, well-conditioned 6x7 J_r.
pub fn random_jacobian(rng: &mut Rng) -> Matrix6x10 {
    loop {
        let mut j = Matrix6x10::zeros();
        j[(0, 0)] = 1.0;
        j[(1, 1)] = 1.0;
        let (px, py) = (rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
        j[(0, 2)] = -py;
        j[(1, 2)] = px;
        j[(5, 2)] = 1.0;
        for r in 0..6 {
            for c in 3..10 {
                j[(r, c)] = rng.range(-1.0, 1.0);
            }
        }
        let jr = j.fixed_columns::<7>(3).into_owned();
        let sv = (jr * jr.transpose()).symmetric_eigenvalues();
        if sv.min() / sv.max() > 1e-3 {
            return j;
        }
    }
}

/// Random SPD 7x7 arm inertia with eigenvalues in [0.05, 5] (kg m^2-like).
pub fn random_spd7(rng: &mut Rng) -> Matrix7 {
    let a = Matrix7::from_fn(|_, _| rng.range(-1.0, 1.0));
    let q = a.qr().q();
    let d = Vector7::from_fn(|_, _| rng.log_range(0.05, 5.0));
    let m = q * Matrix7::from_diagonal(&d) * q.transpose();
    (m + m.transpose()) * 0.5
}

/// Table III M_v.
pub fn m_v() -> Vector3<f64> {
    Vector3::new(40.0, 40.0, 8.0)
}

/// Relative error |a - b| / max(|b|, floor).
pub fn rel(a: f64, b: f64, floor: f64) -> f64 {
    (a - b).abs() / b.abs().max(floor)
}
