//! The mobile base: four wheel drives with a first-order lag, an acceleration
//! limit, encoder quantization, optional seeded velocity noise and wheel slip,
//! and the mecanum forward kinematics integrating the base pose in the world.
//!
//! # Noise and slip scale with wheel speed
//! A wheel standing still neither ripples nor slips: its encoder reads a constant.
//! - Ripple: each wheel carries a unit Ornstein-Uhlenbeck process `x` (stationary
//!   variance 1, correlation time `velocity_noise_tau`), scaled by the amplitude
//!   `sigma(w) = velocity_noise_std * min(|w| / velocity_noise_ref_speed, 1)` of the
//!   wheel's lagged speed `w`: the realised speed is `w + sigma(w) x`. At a steady
//!   speed `w` the ripple is a stationary Gaussian with standard deviation `sigma(w)`
//!   and autocorrelation `exp(-|t| / velocity_noise_tau)`; from `velocity_noise_ref_speed`
//!   up it saturates at `velocity_noise_std` (see [`WheelParams::ripple_std`]).
//! - Slip: a fraction `s` of the wheel speed (the ground sees `w (1 - s)`), so the
//!   slip velocity `s w` scales with the speed by construction and is zero at rest.
//!
//! # Conventions
//! - Wheel order: FL, FR, RL, RR (indices 0..[`N_WHEELS`], a [`PerWheel`] array).
//! - Base frame: x forward, y left, z up; yaw about world z, counter-clockwise positive.
//! - A positive wheel speed (rad/s) rolls that wheel's contact point forward: all four
//!   wheels at the same positive speed drive the base straight ahead (+x). Mirroring of
//!   the right-hand motors is the drives' business, not the kinematics'.
//! - Rollers at 45 degrees in the usual "X" (O-ring seen from above) layout: the
//!   rollers of FL and RR lie along (1, 1), those of FR and RL along (1, -1) in the
//!   ground plane, so that
//!   `w_FL = (vx - vy - l wz)/r`, `w_FR = (vx + vy + l wz)/r`,
//!   `w_RL = (vx + vy - l wz)/r`, `w_RR = (vx - vy + l wz)/r`, `l = lx + ly`.
//!   Forward kinematics is the (exact) least-squares inverse of these four rows.
//!
//! The arm does not push the base (the paper's assumption): the base moves only
//! by its wheels.
//!
//! # True vs measured
//! - True (ground truth only: [`Base::pose`], [`Base::velocity_world`]): the base is
//!   moved by the wheels' ground speeds, which carry the velocity ripple and the slip.
//! - Measured (the encoders: [`Base::wheel_velocities`], [`Base::encoder_counts`],
//!   quantized by `counts_per_rev`): the ripple but not the slip (slip is seen only by
//!   the ground). The sim's runner reports these as the drives' 0x606C / 0x6064.
//! - Neither: [`Base::wheel_velocities_ideal`] (the velocity loop's lagged speed,
//!   before ripple) and [`Base::motion`] (what the arm feels, without ripple or slip).

use super::inertial::BaseMotion;
use super::rng::Rng;

/// The number of wheels of the sim's base (see [`PerWheel`]).
pub const N_WHEELS: usize = 4;

/// One value per wheel of the sim's base, in the order FL, FR, RL, RR (indices [`FL`], [`FR`],
/// [`RL`], [`RR`]), the order of the mecanum kinematics ([`Mecanum::forward`],
/// [`Mecanum::inverse`]); drive `i` of the virtual base is wheel `i`.
///
/// This is the virtual robot's own wheel set: the sim is the robot on the other end of the
/// wire and does not depend on the bridge's crates, so it does not share their per-wheel type.
/// `PerWheel<f64>` is the same type as `[f64; 4]`.
pub type PerWheel<T> = [T; N_WHEELS];

/// Wheel order FL, FR, RL, RR: front left.
pub const FL: usize = 0;
/// Front right.
pub const FR: usize = 1;
/// Rear left.
pub const RL: usize = 2;
/// Rear right.
pub const RR: usize = 3;

/// Mecanum geometry (defaults: SUMMIT-XL STEEL figures).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct Mecanum {
    /// Wheel radius (m).
    pub radius: f64,
    /// Half the wheelbase: |x| of the wheel centres (m).
    pub lx: f64,
    /// Half the track: |y| of the wheel centres (m).
    pub ly: f64,
}

impl Default for Mecanum {
    fn default() -> Self {
        Self {
            radius: 0.12,
            lx: 0.2225,
            ly: 0.2045,
        }
    }
}

impl Mecanum {
    /// Base twist (vx, vy, wz) in the base frame from wheel speeds (rad/s, FL FR RL RR).
    pub fn forward(&self, w: &PerWheel<f64>) -> [f64; 3] {
        let r4 = self.radius / 4.0;
        let l = self.lx + self.ly;
        [
            r4 * (w[FL] + w[FR] + w[RL] + w[RR]),
            r4 * (-w[FL] + w[FR] + w[RL] - w[RR]),
            r4 / l * (-w[FL] + w[FR] - w[RL] + w[RR]),
        ]
    }

    /// Wheel speeds (rad/s, FL FR RL RR) that realise the base-frame twist (vx, vy, wz).
    pub fn inverse(&self, t: &[f64; 3]) -> PerWheel<f64> {
        let l = self.lx + self.ly;
        let r = self.radius;
        [
            (t[0] - t[1] - l * t[2]) / r,
            (t[0] + t[1] + l * t[2]) / r,
            (t[0] + t[1] - l * t[2]) / r,
            (t[0] - t[1] + l * t[2]) / r,
        ]
    }
}

/// Wheel-drive and ground parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct WheelParams {
    /// First-order lag time constant of the velocity loop (s). Zero: no lag.
    pub time_constant: f64,
    /// Wheel acceleration limit (rad/s^2).
    pub accel_limit: f64,
    /// Encoder counts per wheel revolution (motor encoder counts x gear ratio).
    pub counts_per_rev: u32,
    /// Standard deviation of the velocity ripple (rad/s) added to a realised wheel speed at
    /// or above `velocity_noise_ref_speed`; below it the ripple shrinks in proportion to the
    /// wheel speed, down to none at standstill ([`WheelParams::ripple_std`]). The encoder
    /// sees the ripple too. 0: no ripple.
    pub velocity_noise_std: f64,
    /// Wheel speed (rad/s, > 0) from which the ripple has its full `velocity_noise_std`:
    /// `sigma(w) = velocity_noise_std * min(|w| / velocity_noise_ref_speed, 1)`.
    pub velocity_noise_ref_speed: f64,
    /// Correlation time of the velocity ripple (s): a first-order Gauss-Markov
    /// (Ornstein-Uhlenbeck) process of unit stationary variance, scaled by
    /// `sigma(w)`. 0: white noise, drawn afresh every step (which averages out
    /// within milliseconds and barely moves the base).
    pub velocity_noise_tau: f64,
    /// Mean slip fraction between wheel and ground (0: none): the ground sees
    /// `w (1 - s)`, the encoder sees `w`.
    pub slip_mean: f64,
    /// Standard deviation of the per-tick slip fraction (clamped to [0, 1]).
    pub slip_std: f64,
}

impl Default for WheelParams {
    fn default() -> Self {
        Self {
            time_constant: 0.05,
            accel_limit: 30.0,
            // 4096 quadrature counts per motor revolution, 24:1 gear.
            counts_per_rev: 4096 * 24,
            velocity_noise_std: 0.0,
            // 0.3 m/s at the rim of a 0.12 m wheel: a brisk base speed.
            velocity_noise_ref_speed: 2.5,
            velocity_noise_tau: 0.2,
            slip_mean: 0.0,
            slip_std: 0.0,
        }
    }
}

impl WheelParams {
    /// Standard deviation of the velocity ripple (rad/s) of a wheel turning at `w` (rad/s):
    /// `velocity_noise_std * min(|w| / velocity_noise_ref_speed, 1)`; 0 at standstill.
    /// A non-positive or non-finite reference speed gives the full `velocity_noise_std`
    /// whenever the wheel turns.
    pub fn ripple_std(&self, w: f64) -> f64 {
        let a = w.abs();
        if !a.is_finite() || a == 0.0 {
            return 0.0;
        }
        let r = self.velocity_noise_ref_speed;
        let scale = if r > 0.0 && r.is_finite() {
            (a / r).min(1.0)
        } else {
            1.0
        };
        self.velocity_noise_std * scale
    }
}

/// Base pose in the world: (x, y, yaw).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BasePose {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// yaw (rad).
    pub yaw: f64,
}

/// The four wheels and the base they move.
#[derive(Debug, Clone)]
pub struct Base {
    params: WheelParams,
    geometry: Mecanum,
    /// Realised wheel speeds seen by the encoders (rad/s), before ripple.
    omega: PerWheel<f64>,
    /// Realised wheel speeds including ripple (rad/s): what the encoders integrate.
    omega_measured: PerWheel<f64>,
    /// Wheel angles (rad) as the encoders see them.
    angle: PerWheel<f64>,
    /// Ground speeds of the wheels after slip (rad/s): what moves the base.
    omega_ground: PerWheel<f64>,
    pose: BasePose,
    /// World-frame base velocity (xdot, ydot, yawdot).
    velocity_world: [f64; 3],
    /// World-frame velocity of the noise- and slip-free lagged wheel speeds.
    smooth_velocity: [f64; 3],
    motion: BaseMotion,
    /// Unit Ornstein-Uhlenbeck state per wheel (stationary variance 1); the ripple is
    /// this times [`WheelParams::ripple_std`] of the wheel's speed.
    ripple_unit: PerWheel<f64>,
    rng: Rng,
}

impl Base {
    /// A base at `pose`, wheels at rest, noise drawn from `seed`.
    pub fn new(params: WheelParams, geometry: Mecanum, pose: BasePose, seed: u64) -> Self {
        Self {
            params,
            geometry,
            omega: [0.0; N_WHEELS],
            omega_measured: [0.0; N_WHEELS],
            angle: [0.0; N_WHEELS],
            omega_ground: [0.0; N_WHEELS],
            pose,
            velocity_world: [0.0; 3],
            smooth_velocity: [0.0; 3],
            motion: BaseMotion::default(),
            ripple_unit: [0.0; N_WHEELS],
            rng: Rng::seed_from_u64(seed),
        }
    }

    /// Advances the wheels by `dt` towards `cmd` (rad/s, FL FR RL RR) and integrates the pose.
    /// Non-finite commands are treated as zero.
    #[allow(clippy::needless_range_loop)] // five per-wheel arrays indexed together
    pub fn step(&mut self, cmd: &PerWheel<f64>, dt: f64) {
        let p = &self.params;
        // Exact discretisation of the first-order lag over dt, then the acceleration limit.
        let alpha = if p.time_constant > 0.0 {
            1.0 - (-dt / p.time_constant).exp()
        } else {
            1.0
        };
        let max_dw = p.accel_limit * dt;
        // Exact discretisation of the unit Ornstein-Uhlenbeck process over dt.
        let (rho, kick) = if p.velocity_noise_tau > 0.0 {
            let rho = (-dt / p.velocity_noise_tau).exp();
            (rho, (1.0 - rho * rho).sqrt())
        } else {
            (0.0, 1.0)
        };
        for i in 0..N_WHEELS {
            let c = if cmd[i].is_finite() { cmd[i] } else { 0.0 };
            let dw = (alpha * (c - self.omega[i])).clamp(-max_dw, max_dw);
            self.omega[i] += dw;
            // The process runs on at standstill (the seed's sequence does not depend on the
            // speeds); its amplitude follows the wheel speed, so a still wheel does not ripple.
            let mut ripple = 0.0;
            if p.velocity_noise_std > 0.0 {
                self.ripple_unit[i] = rho * self.ripple_unit[i] + kick * self.rng.normal();
                ripple = p.ripple_std(self.omega[i]) * self.ripple_unit[i];
            }
            self.omega_measured[i] = self.omega[i] + ripple;
            self.angle[i] += self.omega_measured[i] * dt;
            let slip = if p.slip_mean > 0.0 || p.slip_std > 0.0 {
                (p.slip_mean + p.slip_std * self.rng.normal()).clamp(0.0, 1.0)
            } else {
                0.0
            };
            self.omega_ground[i] = self.omega_measured[i] * (1.0 - slip);
        }
        let t = self.geometry.forward(&self.omega_ground);
        // Midpoint yaw: second-order accurate for constant twist.
        let yaw_mid = self.pose.yaw + 0.5 * t[2] * dt;
        let (s, c) = yaw_mid.sin_cos();
        let vx = c * t[0] - s * t[1];
        let vy = s * t[0] + c * t[1];
        self.velocity_world = [vx, vy, t[2]];
        // The motion the arm feels: from the drives' lagged speeds without the
        // velocity ripple and slip (a white ripple, differentiated at 1 kHz,
        // would shake the arm with an unphysical tens of m/s^2; the ripple models
        // odometry and ground noise, not forces).
        let ts = self.geometry.forward(&self.omega);
        let smooth = [c * ts[0] - s * ts[1], s * ts[0] + c * ts[1], ts[2]];
        self.motion = BaseMotion {
            accel: [
                (smooth[0] - self.smooth_velocity[0]) / dt,
                (smooth[1] - self.smooth_velocity[1]) / dt,
            ],
            yaw_rate: smooth[2],
            yaw_accel: (smooth[2] - self.smooth_velocity[2]) / dt,
        };
        self.smooth_velocity = smooth;
        self.pose.x += vx * dt;
        self.pose.y += vy * dt;
        self.pose.yaw += t[2] * dt;
    }

    /// The base's (smooth) acceleration and turning over the last step, as the arm feels them.
    pub fn motion(&self) -> BaseMotion {
        self.motion
    }

    /// Ground-truth base pose in the world.
    pub fn pose(&self) -> BasePose {
        self.pose
    }

    /// Ground-truth world-frame base velocity (xdot, ydot, yawdot).
    pub fn velocity_world(&self) -> [f64; 3] {
        self.velocity_world
    }

    /// Realised wheel speeds (rad/s, FL FR RL RR) as the encoders see them (with ripple).
    pub fn wheel_velocities(&self) -> PerWheel<f64> {
        self.omega_measured
    }

    /// Lagged wheel speeds (rad/s) without ripple: the drives' velocity loop state.
    pub fn wheel_velocities_ideal(&self) -> PerWheel<f64> {
        self.omega
    }

    /// Wheel angles (rad) as integrated by the encoders (unquantized).
    pub fn wheel_angles(&self) -> PerWheel<f64> {
        self.angle
    }

    /// Encoder positions (counts, floor-quantized wheel angle).
    pub fn encoder_counts(&self) -> PerWheel<i64> {
        let k = self.params.counts_per_rev as f64 / core::f64::consts::TAU;
        let mut c = [0i64; N_WHEELS];
        for (ci, a) in c.iter_mut().zip(self.angle.iter()) {
            *ci = (a * k).floor() as i64;
        }
        c
    }

    /// Wheel parameters.
    pub fn params(&self) -> &WheelParams {
        &self.params
    }

    /// Mecanum geometry.
    pub fn geometry(&self) -> &Mecanum {
        &self.geometry
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ripple_std_is_proportional_to_the_speed_then_saturates() {
        let p = WheelParams {
            velocity_noise_std: 0.05,
            velocity_noise_ref_speed: 2.5,
            ..WheelParams::default()
        };
        for (w, want) in [
            (0.0, 0.0),
            (1.25, 0.025),
            (-1.25, 0.025),
            (2.5, 0.05),
            (10.0, 0.05),
            (f64::NAN, 0.0),
        ] {
            assert!((p.ripple_std(w) - want).abs() < 1e-15, "w {w}");
        }
    }

    #[test]
    fn inverse_then_forward_is_identity() {
        let m = Mecanum::default();
        let t = [0.3, -0.2, 0.7];
        let back = m.forward(&m.inverse(&t));
        for k in 0..3 {
            assert!((back[k] - t[k]).abs() < 1e-12);
        }
    }
}
