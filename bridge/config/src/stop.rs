//! `[stop]`: the arm's controlled stop (a category-2 stop: joint damping until the arm is
//! still, then a joint impedance hold where it stopped; see `controller::stop`) and the
//! resume from it.

use serde::Deserialize;

use crate::{Diag, Errors};

/// `[stop]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct StopSection {
    /// Joint damping D of the stop (Nm s/rad), one number or 7; default drake-franka-driver's
    /// kd (37.5, 50, 37.5, 25, 5, 3.75, 2.5), what the driver damps with once a command
    /// expires.
    pub damping: Diag<7>,
    /// Joint stiffness K of the hold (Nm/rad), one number or 7; default libfranka's joint
    /// impedance example (600, 600, 600, 600, 250, 150, 50).
    pub hold_stiffness: Diag<7>,
    /// The arm is still when every joint is slower than this (rad/s) ...
    pub still_velocity: f64,
    /// ... for this long (s); then the hold starts.
    pub still_time_s: f64,
    /// A resume ramps the Cartesian stiffness from 0 to Table III's K over this time (s).
    pub resume_ramp_s: f64,
    /// A joint that moves towards its limit within this of it (rad), plus the distance the
    /// stop needs to brake its speed (dq^2 / 20 rad/s^2), is a stop cause: the controlled stop,
    /// before the arm's own joint-limit reflex (which ends the driver). 0 turns the guard off.
    /// The shipped door mission comes within 0.05 rad of joints 4 and 5's limits.
    pub joint_limit_guard_rad: f64,
}

impl Default for StopSection {
    fn default() -> Self {
        let g = controller::stop::StopGains::default();
        StopSection {
            damping: Diag(controller::stop::DRIVER_KD),
            hold_stiffness: Diag(controller::stop::HOLD_STIFFNESS),
            still_velocity: g.still_velocity,
            still_time_s: g.still_time,
            resume_ramp_s: 1.0,
            joint_limit_guard_rad: 0.02,
        }
    }
}

impl StopSection {
    /// The checks of `[stop]`.
    pub(crate) fn validate(&self, e: &mut Errors) {
        e.positive_all("stop.damping", &self.damping.0);
        for (i, &k) in self.hold_stiffness.0.iter().enumerate() {
            e.in_range(&format!("stop.hold_stiffness[{i}]"), k, 0.0, 3000.0);
        }
        e.in_range("stop.still_velocity", self.still_velocity, 1e-4, 0.5);
        e.in_range("stop.still_time_s", self.still_time_s, 0.0, 5.0);
        e.in_range("stop.resume_ramp_s", self.resume_ramp_s, 0.0, 30.0);
        e.in_range(
            "stop.joint_limit_guard_rad",
            self.joint_limit_guard_rad,
            0.0,
            0.5,
        );
    }

    /// The stop's gains in the controller's types.
    pub fn gains(&self) -> controller::stop::StopGains {
        controller::stop::StopGains {
            damping: self.damping.0.into(),
            stiffness: self.hold_stiffness.0.into(),
            still_velocity: self.still_velocity,
            still_time: self.still_time_s,
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::load::tests_parse as parse;

    #[test]
    fn defaults_are_the_drivers_damping_and_libfrankas_stiffness() {
        let c = parse("").unwrap();
        assert_eq!(c.stop.damping.0[1], 50.0);
        assert_eq!(c.stop.hold_stiffness.0[6], 50.0);
        let c = parse("[stop]\ndamping = 10\nresume_ramp_s = 2.5\n").unwrap();
        assert_eq!(c.stop.damping.0, [10.0; 7]);
        assert_eq!(c.stop.resume_ramp_s, 2.5);
        let err = parse("[stop]\ndamping = [1, 1, 1, 1, 1, 1, -1]\n").unwrap_err();
        assert_eq!(err.field_errors()[0].path, "stop.damping[6]");
    }
}
