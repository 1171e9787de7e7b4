//! The world's own parameters: where everything starts and how it behaves. The scenario
//! file (moca-scenario) maps onto them; the world never sees the file.

use crate::{ArmParams, BasePose, DoorParams, GraspParams, Mecanum, PushParams, WheelParams};

/// Everything [`crate::World::new`] needs besides the arm model.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldParams {
    /// Seed of the wheel noise and slip.
    pub seed: u64,
    /// Where the base starts (world frame).
    pub base_pose: BasePose,
    /// Wheel drives, noise and slip.
    pub wheels: WheelParams,
    /// Mecanum geometry.
    pub mecanum: Mecanum,
    /// Initial joint positions (rad).
    pub arm_q: [f64; 7],
    /// Initial joint velocities (rad/s).
    pub arm_dq: [f64; 7],
    /// The arm's physics.
    pub arm: ArmParams,
    /// The door.
    pub door: DoorParams,
    /// The grasp coupling.
    pub grasp: GraspParams,
    /// A push on the hand (none by default).
    pub push: PushParams,
}

impl WorldParams {
    /// Range checks; returns the field and the reason of the first problem.
    pub fn validate(&self) -> Result<(), (String, String)> {
        fn fin(field: &str, x: f64) -> Result<(), (String, String)> {
            if x.is_finite() {
                Ok(())
            } else {
                Err((field.to_string(), format!("{x} is not a finite number")))
            }
        }
        fn pos(field: &str, x: f64) -> Result<(), (String, String)> {
            fin(field, x)?;
            if x > 0.0 {
                Ok(())
            } else {
                Err((field.to_string(), format!("{x} must be positive")))
            }
        }
        fn nonneg(field: &str, x: f64) -> Result<(), (String, String)> {
            fin(field, x)?;
            if x >= 0.0 {
                Ok(())
            } else {
                Err((field.to_string(), format!("{x} must not be negative")))
            }
        }
        let b = &self.base_pose;
        fin("base.x", b.x)?;
        fin("base.y", b.y)?;
        fin("base.yaw", b.yaw)?;
        let w = &self.wheels;
        nonneg("base.wheels.time_constant", w.time_constant)?;
        pos("base.wheels.accel_limit", w.accel_limit)?;
        if w.counts_per_rev == 0 {
            return Err((
                "base.wheels.counts_per_rev".into(),
                "must be at least 1".into(),
            ));
        }
        nonneg("base.wheels.velocity_noise_std", w.velocity_noise_std)?;
        pos(
            "base.wheels.velocity_noise_ref_speed",
            w.velocity_noise_ref_speed,
        )?;
        nonneg("base.wheels.velocity_noise_tau", w.velocity_noise_tau)?;
        nonneg("base.wheels.slip_std", w.slip_std)?;
        nonneg("base.wheels.slip_mean", w.slip_mean)?;
        if w.slip_mean >= 1.0 {
            return Err((
                "base.wheels.slip_mean".into(),
                format!("{} must be below 1", w.slip_mean),
            ));
        }
        pos("base.mecanum.radius", self.mecanum.radius)?;
        pos("base.mecanum.lx", self.mecanum.lx)?;
        pos("base.mecanum.ly", self.mecanum.ly)?;
        let a = &self.arm;
        for i in 0..7 {
            fin(&format!("arm.q[{i}]"), self.arm_q[i])?;
            fin(&format!("arm.dq[{i}]"), self.arm_dq[i])?;
            nonneg(&format!("arm.friction[{i}]"), a.friction[i])?;
        }
        nonneg("arm.tau_ext_cutoff_hz", a.tau_ext_cutoff_hz)?;
        if a.substeps == 0 || a.substeps > 100 {
            return Err((
                "arm.substeps".into(),
                format!("{} must be in 1..=100", a.substeps),
            ));
        }
        let d = &self.door;
        fin("door.hinge[0]", d.hinge[0])?;
        fin("door.hinge[1]", d.hinge[1])?;
        fin("door.closed_yaw", d.closed_yaw)?;
        if d.opening_sign != 1.0 && d.opening_sign != -1.0 {
            return Err((
                "door.opening_sign".into(),
                format!("{} must be 1 or -1", d.opening_sign),
            ));
        }
        pos("door.width", d.width)?;
        pos("door.handle_height", d.handle_height)?;
        nonneg("door.handle_offset", d.handle_offset)?;
        if d.handle_offset >= d.width {
            return Err((
                "door.handle_offset".into(),
                format!(
                    "{} must be less than door.width {}",
                    d.handle_offset, d.width
                ),
            ));
        }
        fin("door.handle_standoff", d.handle_standoff)?;
        pos("door.inertia", d.inertia)?;
        nonneg("door.damping", d.damping)?;
        nonneg("door.spring", d.spring)?;
        fin("door.spring_rest_angle", d.spring_rest_angle)?;
        fin("door.min_angle", d.min_angle)?;
        fin("door.max_angle", d.max_angle)?;
        if d.max_angle <= d.min_angle {
            return Err((
                "door.max_angle".into(),
                format!("{} must exceed door.min_angle {}", d.max_angle, d.min_angle),
            ));
        }
        nonneg("door.closer_preload", d.closer_preload)?;
        nonneg("door.catch_torque", d.catch_torque)?;
        nonneg("door.catch_angle", d.catch_angle)?;
        nonneg("door.friction", d.friction)?;
        fin("door.initial_angle", d.initial_angle)?;
        if d.initial_angle < d.min_angle || d.initial_angle > d.max_angle {
            return Err((
                "door.initial_angle".into(),
                format!("{} is outside [min_angle, max_angle]", d.initial_angle),
            ));
        }
        let g = &self.grasp;
        pos("grasp.tolerance", g.tolerance)?;
        nonneg("grasp.stiffness", g.stiffness)?;
        nonneg("grasp.damping", g.damping)?;
        nonneg("grasp.rot_stiffness", g.rot_stiffness)?;
        nonneg("grasp.rot_damping", g.rot_damping)?;
        let p = &self.push;
        for (i, &x) in p.force.iter().enumerate() {
            fin(&format!("push.force[{i}]"), x)?;
        }
        for (i, &x) in p.torque.iter().enumerate() {
            fin(&format!("push.torque[{i}]"), x)?;
        }
        nonneg("push.start_s", p.start_s)?;
        if p.duration_s.is_nan() || p.duration_s < 0.0 {
            return Err((
                "push.duration_s".to_string(),
                format!("{} must be >= 0 (infinite: until the end)", p.duration_s),
            ));
        }
        Ok(())
    }
}
