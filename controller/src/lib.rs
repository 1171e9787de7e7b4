//! MOCA whole-body controller: the robot model, its kinematics and dynamics,
//! and the weighted whole-body Cartesian impedance controller of Wu et al.,
//! RA-L 2021. No I/O, no heap allocation on the control path.
#![cfg_attr(not(feature = "std"), no_std)]

// Robot model (Pinocchio-style Model / Data split), kinematics, dynamics. Layers,
// bottom up: model; data (the workspace) and chain (the joint-frame recursion);
// dynamics (CRBA, RNEA); kinematics (FK, Jacobians and the per-tick `update` that
// also runs the dynamics). `Data` and `base_pose` are public as `kinematics::*`.
mod chain;
mod data;
pub mod dynamics;
pub mod kinematics;
pub mod model;

// The weighted whole-body Cartesian impedance controller and its parts.
pub mod base;
pub mod controller;
pub mod damping;
pub mod impedance;
pub mod limits;
pub mod modes;
pub mod nullspace;
pub mod stop;
pub mod trig;
pub mod wbc;

/// Whether every value is finite (over a matrix's `as_slice()`: a slice loop, not
/// nalgebra's element iterator of a view).
#[inline]
pub(crate) fn all_finite(v: &[f64]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Uniform numbers in [-1, 1) from a xorshift64 generator seeded by `seed`: the unit
/// tests' reproducible random inputs (one generator for every module's tests).
#[cfg(test)]
pub(crate) fn uniform_pm1(mut seed: u64) -> impl FnMut() -> f64 {
    move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}
