//! The arm's joint-frame recursion (links 1..7 in link0) and the root link's
//! placement in the world: the geometry that both `kinematics` and `dynamics`
//! (the potential energy) start from. Below both, so neither imports the other
//! for it.

#[allow(unused_imports)] // sin_cos in no_std builds (libm through simba)
use nalgebra::ComplexField;
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use crate::model::{Model, NA};

/// Rotation of joint i's frame in its parent's frame at the angle whose sine is `s` and cosine
/// `c`: origin rotation times the joint rotation.
#[inline(always)]
fn joint_rot_sc(model: &Model, i: usize, s: f64, c: f64) -> Matrix3<f64> {
    let a = &model.origin_rot[i];
    if model.axis_z[i] {
        // a * Rz(q), by columns.
        let c0 = a.column(0) * c + a.column(1) * s;
        let c1 = a.column(1) * c - a.column(0) * s;
        Matrix3::from_columns(&[c0, c1, a.column(2).into_owned()])
    } else {
        let k = model.joint_axes[i].cross_matrix();
        a * (Matrix3::identity() + k * s + k * k * (1.0 - c))
    }
}

/// The arm chain in link0: rotations and origins of links 1..7 for arm angles `q_r`.
#[inline(always)]
pub(crate) fn arm_chain(
    model: &Model,
    q_r: &[f64; NA],
    rot: &mut [Matrix3<f64>; NA],
    pos: &mut [Vector3<f64>; NA],
) {
    // The seven at once (`crate::trig`: vectorised lanes where sin_cos was 7 scalar calls).
    let sc: [(f64, f64); NA] = crate::trig::sin_cos_lanes(q_r);
    arm_chain_sc(model, &sc, rot, pos);
}

/// [`arm_chain`] from the joint angles' sines and cosines `sc[i] = (sin q_i, cos q_i)`.
#[inline(always)]
pub(crate) fn arm_chain_sc(
    model: &Model,
    sc: &[(f64, f64); NA],
    rot: &mut [Matrix3<f64>; NA],
    pos: &mut [Vector3<f64>; NA],
) {
    let mut r_prev = Matrix3::identity();
    let mut p_prev = Vector3::zeros();
    for i in 0..NA {
        let t = &model.joint_origins[i].translation.vector;
        let p = p_prev + r_prev * t;
        let r = r_prev * joint_rot_sc(model, i, sc[i].0, sc[i].1);
        rot[i] = r;
        pos[i] = p;
        r_prev = r;
        p_prev = p;
    }
}

/// Root link pose in the world for base coordinates (x, y, yaw).
pub fn base_pose(x: f64, y: f64, yaw: f64) -> Isometry3<f64> {
    // The rotation about z by yaw: the unit quaternion (cos yaw/2, 0, 0, sin yaw/2), as
    // nalgebra's from_axis_angle builds it, with the half angle's sine and cosine from
    // `crate::trig` instead of the scalar sin_cos.
    let (s, c) = crate::trig::sin_cos(yaw * 0.5);
    Isometry3::from_parts(
        Translation3::new(x, y, 0.0),
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(c, 0.0, 0.0, s)),
    )
}
