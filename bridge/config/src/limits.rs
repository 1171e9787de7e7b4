//! `[limits]`: the limits on the arm's and the base's commands, and the hardware's own
//! limits they must stay within.

use serde::Deserialize;

use crate::Errors;

/// Franka's joint torque limits (protocols.md), Nm.
pub const FRANKA_TAU_MAX: [f64; 7] = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];
/// Franka's torque-rate limit, Nm/s.
pub const FRANKA_TAU_RATE_MAX: f64 = 1000.0;
/// The base's top speed (SUMMIT-XL STEEL), m/s.
pub const BASE_TOP_SPEED: f64 = 3.0;

/// `[limits.arm]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmLimits {
    /// Torque limit per joint, Nm (at most Franka's).
    pub tau_max: [f64; 7],
    /// Torque-rate limit, Nm/s (at most Franka's 1000).
    pub tau_rate_max: f64,
}

impl Default for ArmLimits {
    fn default() -> Self {
        ArmLimits {
            tau_max: FRANKA_TAU_MAX,
            tau_rate_max: FRANKA_TAU_RATE_MAX,
        }
    }
}

/// `[limits.base]`: on the base-frame command (vx, vy, wz).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaseLimits {
    /// Limit on |(vx, vy)|, m/s.
    pub max_velocity: f64,
    /// Limit on |wz|, rad/s.
    pub max_angular_velocity: f64,
    /// Limit on the change of (vx, vy) per second, m/s^2.
    pub max_acceleration: f64,
    /// Limit on the change of wz per second, rad/s^2.
    pub max_angular_acceleration: f64,
}

impl Default for BaseLimits {
    fn default() -> Self {
        BaseLimits {
            max_velocity: 0.5,
            max_angular_velocity: 0.8,
            max_acceleration: 1.0,
            max_angular_acceleration: 1.5,
        }
    }
}

/// `[limits]`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsSection {
    /// `[limits.arm]`: the arm's torque command.
    pub arm: ArmLimits,
    /// `[limits.base]`: the base's velocity command.
    pub base: BaseLimits,
}

impl ArmLimits {
    /// The checks of `[limits.arm]`: within Franka's limits.
    pub(crate) fn validate(&self, e: &mut Errors) {
        for (i, (&t, &max)) in self.tau_max.iter().zip(FRANKA_TAU_MAX.iter()).enumerate() {
            if !(t.is_finite() && t > 0.0 && t <= max) {
                e.push(
                    format!("limits.arm.tau_max[{i}]"),
                    format!(
                        "must be in (0, {max}] Nm (Franka's limit of joint {}), got {t}",
                        i + 1
                    ),
                );
            }
        }
        if !(self.tau_rate_max.is_finite()
            && self.tau_rate_max > 0.0
            && self.tau_rate_max <= FRANKA_TAU_RATE_MAX)
        {
            e.push(
                "limits.arm.tau_rate_max",
                format!(
                    "must be in (0, {FRANKA_TAU_RATE_MAX}] Nm/s (Franka's limit), got {}",
                    self.tau_rate_max
                ),
            );
        }
    }
}

impl BaseLimits {
    /// The checks of `[limits.base]`: positive and within what the base can do.
    pub(crate) fn validate(&self, e: &mut Errors) {
        let base_limits = [
            ("max_velocity", self.max_velocity, BASE_TOP_SPEED, "m/s"),
            (
                "max_angular_velocity",
                self.max_angular_velocity,
                2.0 * std::f64::consts::PI,
                "rad/s",
            ),
            ("max_acceleration", self.max_acceleration, 10.0, "m/s^2"),
            (
                "max_angular_acceleration",
                self.max_angular_acceleration,
                20.0,
                "rad/s^2",
            ),
        ];
        for (name, v, hi, unit) in base_limits {
            if !(v.is_finite() && v > 0.0 && v <= hi) {
                e.push(
                    format!("limits.base.{name}"),
                    format!("must be in (0, {hi}] {unit}, got {v}"),
                );
            }
        }
    }
}

impl LimitsSection {
    /// The checks of `[limits]`: the arm's, then the base's.
    pub(crate) fn validate(&self, e: &mut Errors) {
        self.arm.validate(e);
        self.base.validate(e);
    }
}

#[cfg(test)]
mod tests {
    use crate::load::tests_parse as parse;

    #[test]
    fn torque_limit_above_franka_refused() {
        let err = parse("[limits.arm]\ntau_max = [87, 87, 87, 87, 12, 12, 13]\n").unwrap_err();
        assert_eq!(err.field_errors()[0].path, "limits.arm.tau_max[6]");
    }
}
