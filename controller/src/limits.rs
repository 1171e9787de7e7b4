//! Output limits, always applied, in one place: arm torque and torque rate (Franka FCI,
//! protocols.md), base velocity and acceleration.
//!
//! Each limiter projects the desired command onto the set allowed this tick; the previous
//! command is in that set, so the rate (acceleration) limit survives the magnitude clamp
//! (projection onto a convex set containing the previous command is non-expansive).
//! A non-finite desired entry is replaced by 0 (the command ramps to zero).
use crate::wbc::Vector7;
use nalgebra::Vector3;

/// Franka's tau_max (Nm), joints 1..7.
pub const PANDA_TAU_MAX: [f64; 7] = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];
/// Franka's torque-rate limit (Nm/s): 1 Nm per 1 ms tick.
pub const PANDA_TAU_RATE_MAX: f64 = 1000.0;

/// Arm torque limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmLimits {
    /// |tau_i| <= tau_max_i (Nm).
    pub tau_max: Vector7,
    /// |tau_i(k) - tau_i(k-1)| <= tau_rate_max * dt (Nm/s).
    pub tau_rate_max: f64,
}

impl Default for ArmLimits {
    fn default() -> Self {
        Self {
            tau_max: Vector7::from_row_slice(&PANDA_TAU_MAX),
            tau_rate_max: PANDA_TAU_RATE_MAX,
        }
    }
}

/// Base command limits, all on the base-frame command (vx, vy, wz). The linear limits
/// act on the norm of (vx, vy), so they are the same in the world and base frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseLimits {
    /// |(vx, vy)| <= v_max (m/s). Default 1.0.
    pub v_max: f64,
    /// |wz| <= w_max (rad/s). Default 1.0.
    pub w_max: f64,
    /// |Delta(vx, vy)| <= a_max dt (m/s^2). Default 1.0.
    pub a_max: f64,
    /// |Delta wz| <= alpha_max dt (rad/s^2). Default 2.0.
    pub alpha_max: f64,
}

impl Default for BaseLimits {
    fn default() -> Self {
        Self {
            v_max: 1.0,
            w_max: 1.0,
            a_max: 1.0,
            alpha_max: 2.0,
        }
    }
}

/// Which limits were hit this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LimitFlags {
    /// An arm torque was clamped to tau_max.
    pub arm_torque: bool,
    /// An arm torque change was clamped to the rate limit.
    pub arm_torque_rate: bool,
    /// The base velocity was clamped.
    pub base_velocity: bool,
    /// The base acceleration was clamped.
    pub base_acceleration: bool,
}

impl LimitFlags {
    /// Any limit hit.
    pub fn any(&self) -> bool {
        self.arm_torque || self.arm_torque_rate || self.base_velocity || self.base_acceleration
    }
}

fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        0.0
    }
}

/// Arm torque: rate limit around `prev`, then saturation to tau_max.
/// Returns (command, torque limit hit, rate limit hit).
pub fn limit_arm_torque(
    prev: &Vector7,
    desired: &Vector7,
    limits: &ArmLimits,
    dt: f64,
) -> (Vector7, bool, bool) {
    let step = if dt.is_finite() && dt > 0.0 {
        limits.tau_rate_max.abs() * dt
    } else {
        0.0
    };
    let mut out = Vector7::zeros();
    let (mut hit_t, mut hit_r) = (false, false);
    for i in 0..7 {
        let d = finite_or_zero(desired[i]);
        let p = finite_or_zero(prev[i]);
        let mut v = d;
        if v > p + step {
            v = p + step;
            hit_r = true;
        } else if v < p - step {
            v = p - step;
            hit_r = true;
        }
        let m = limits.tau_max[i].abs();
        if v > m {
            v = m;
            hit_t = true;
        } else if v < -m {
            v = -m;
            hit_t = true;
        }
        out[i] = v;
    }
    (out, hit_t, hit_r)
}

/// Base command (vx, vy, wz): acceleration limit around `prev`, then velocity limit.
/// Returns (command, velocity limit hit, acceleration limit hit).
pub fn limit_base_velocity(
    prev: &Vector3<f64>,
    desired: &Vector3<f64>,
    limits: &BaseLimits,
    dt: f64,
) -> (Vector3<f64>, bool, bool) {
    let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
    let p = prev.map(finite_or_zero);
    let d = desired.map(finite_or_zero);
    let (mut hit_v, mut hit_a) = (false, false);
    // Acceleration: linear by norm, angular by magnitude.
    let mut dl = nalgebra::Vector2::new(d.x - p.x, d.y - p.y);
    let amax = limits.a_max.abs() * dt;
    let n = dl.norm();
    if n > amax {
        dl *= if n > 0.0 { amax / n } else { 0.0 };
        hit_a = true;
    }
    let mut dw = d.z - p.z;
    let wmax_step = limits.alpha_max.abs() * dt;
    if dw.abs() > wmax_step {
        dw = dw.signum() * wmax_step;
        hit_a = true;
    }
    let mut v = Vector3::new(p.x + dl.x, p.y + dl.y, p.z + dw);
    // Velocity.
    let vn = crate::wbc::fm::sqrt(v.x * v.x + v.y * v.y);
    let vmax = limits.v_max.abs();
    if vn > vmax {
        let s = vmax / vn;
        v.x *= s;
        v.y *= s;
        hit_v = true;
    }
    let wmax = limits.w_max.abs();
    if v.z.abs() > wmax {
        v.z = v.z.signum() * wmax;
        hit_v = true;
    }
    (v, hit_v, hit_a)
}
