//! The arm's controlled stop, a category-2 stop (IEC 60204-1: stopped under control, power
//! kept on): joint damping tau = -D dq until the arm is still, then a joint impedance hold
//! tau = K (q_hold - q) - D dq on the pose where it came to rest. FCI compensates gravity,
//! so neither term carries it.
//!
//! Why a command and not silence: drake-franka-driver applies the last command it received
//! every millisecond until the command expires (`expire_sec`, 0.1 s), and only then damps
//! (RobotLocomotion/drake-franka-driver, `franka_driver.cc`, `DoTorqueControl`). A bridge
//! that stops by falling silent leaves the arm pushed by its last torque for that long, and
//! then free in the nullspace of gravity with the driver's damping only.
//!
//! The caller rate-limits and saturates the result (`limits::limit_arm_torque`), so the
//! torque ramps from the last command into the stop within the torque-rate limit.
use nalgebra::SVector;

type Vector7 = SVector<f64, 7>;

/// drake-franka-driver's joint damping kd (Nm s/rad), the gains it damps with when a command
/// expires (`SetGainsForJointStiffnessErrorToTorque`, `torque_kd_scale` 1).
pub const DRIVER_KD: [f64; 7] = [37.5, 50.0, 37.5, 25.0, 5.0, 3.75, 2.5];

/// libfranka's joint impedance example stiffness (Nm/rad, `joint_impedance_control.cpp`'s
/// `k_gains`): the hold's default.
pub const HOLD_STIFFNESS: [f64; 7] = [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0];

/// The stop's gains and when the arm counts as still.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopGains {
    /// Joint damping D (Nm s/rad), in both phases.
    pub damping: Vector7,
    /// Joint stiffness K of the hold (Nm/rad).
    pub stiffness: Vector7,
    /// The arm is still when every |dq| is below this (rad/s) ...
    pub still_velocity: f64,
    /// ... for this long (s).
    pub still_time: f64,
}

impl Default for StopGains {
    /// The driver's damping, libfranka's example stiffness, still below 0.01 rad/s for 0.1 s.
    fn default() -> Self {
        StopGains {
            damping: Vector7::from(DRIVER_KD),
            stiffness: Vector7::from(HOLD_STIFFNESS),
            still_velocity: 0.01,
            still_time: 0.1,
        }
    }
}

/// Where the stop is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopPhase {
    /// Damping the arm to rest; it has been still for `still_for` s.
    Damping { still_for: f64 },
    /// Holding the pose `q_hold` where the arm came to rest.
    Hold { q_hold: Vector7 },
}

/// The stop's state (no allocation; one per arm).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointStop {
    gains: StopGains,
    phase: StopPhase,
}

impl JointStop {
    /// A stop that starts by damping.
    pub fn new(gains: StopGains) -> Self {
        JointStop {
            gains,
            phase: StopPhase::Damping { still_for: 0.0 },
        }
    }

    /// Start again from the damping phase (a new stop).
    pub fn restart(&mut self) {
        self.phase = StopPhase::Damping { still_for: 0.0 };
    }

    /// The phase.
    pub fn phase(&self) -> StopPhase {
        self.phase
    }

    /// The arm is held (it came to rest).
    pub fn is_holding(&self) -> bool {
        matches!(self.phase, StopPhase::Hold { .. })
    }

    /// The gains.
    pub fn gains(&self) -> &StopGains {
        &self.gains
    }

    /// The stop torque at (q, dq) after a step of `dt` s (before the caller's limits):
    /// -D dq while damping (switching to the hold once the arm has been still for
    /// `still_time`), K (q_hold - q) - D dq while holding. Non-finite inputs give zero terms.
    pub fn torque(&mut self, q: &Vector7, dq: &Vector7, dt: f64) -> Vector7 {
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
        let g = &self.gains;
        if let StopPhase::Damping { still_for } = self.phase {
            let still = dq.iter().all(|v| v.abs() < g.still_velocity);
            let still_for = if still { still_for + dt } else { 0.0 };
            self.phase = if still && still_for >= g.still_time && q.iter().all(|x| x.is_finite()) {
                StopPhase::Hold { q_hold: *q }
            } else {
                StopPhase::Damping { still_for }
            };
        }
        let mut tau = Vector7::zeros();
        for i in 0..7 {
            let v = if dq[i].is_finite() { dq[i] } else { 0.0 };
            tau[i] = -g.damping[i] * v;
            if let StopPhase::Hold { q_hold } = self.phase {
                if q[i].is_finite() {
                    tau[i] += g.stiffness[i] * (q_hold[i] - q[i]);
                }
            }
        }
        tau
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn damps_until_still_then_holds_where_it_stopped() {
        let mut s = JointStop::new(StopGains::default());
        let q = Vector7::repeat(0.3);
        let dq = Vector7::repeat(0.5);
        let t = s.torque(&q, &dq, 1e-3);
        assert_eq!(t[1], -50.0 * 0.5);
        assert!(!s.is_holding());
        // Still for less than still_time: damping only.
        let zero = Vector7::zeros();
        for _ in 0..50 {
            s.torque(&q, &zero, 1e-3);
        }
        assert!(!s.is_holding());
        for _ in 0..60 {
            s.torque(&q, &zero, 1e-3);
        }
        assert!(s.is_holding());
        // Pushed away from the hold pose: pulled back.
        let mut q2 = q;
        q2[0] += 0.01;
        let t = s.torque(&q2, &zero, 1e-3);
        assert!((t[0] + 600.0 * 0.01).abs() < 1e-12, "{t}");
        // A motion restarts nothing: the hold stays on its pose.
        assert_eq!(s.phase(), StopPhase::Hold { q_hold: q });
        s.restart();
        assert!(!s.is_holding());
    }

    #[test]
    fn a_moving_arm_never_counts_as_still_and_nan_gives_no_torque() {
        let mut s = JointStop::new(StopGains::default());
        let q = Vector7::zeros();
        let mut dq = Vector7::zeros();
        dq[6] = 0.02;
        for _ in 0..1000 {
            s.torque(&q, &dq, 1e-3);
        }
        assert!(!s.is_holding());
        dq[6] = f64::NAN;
        let t = s.torque(&q, &dq, 1e-3);
        assert!(t.iter().all(|x| x.is_finite()));
    }
}
