//! Where the setpoint of each tick comes from: the mission, or live commands
//! (MOCA_MODE_CMD, MOCA_TARGET_CMD, MOCA_GRIPPER_CMD). Pure logic.
//!
//! The first live mode or target command takes over from the mission (the
//! status phase becomes MANUAL) and the mission is not resumed. A live target
//! moves along a minimum-jerk path from the current target over its
//! `duration_s` (0: a step; the impedance pulls there directly). After a
//! fault, [`Commander::hold_here`] makes the measured pose the target, so
//! that a resume does not jump. Stop and resume commands go to the
//! [`crate::safety::Supervisor`], not here.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use protocol::lcm::moca::{EeTargetCommand, GripperCommand, ModeCommand, WholebodyStatus};

use crate::mission::{min_jerk, Gripper, Mission, MissionFailure, MissionFeedback, Stage};
use controller::modes::Mode;

/// A checked live command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LiveCommand {
    /// Blend into `mode` over `transition_s`.
    Mode { mode: Mode, transition_s: f64 },
    /// Go to a pose (world) over `duration_s`.
    Target {
        position: [f64; 3],
        quaternion_wxyz: [f64; 4],
        duration_s: f64,
    },
    /// Grasp or release.
    Gripper(Gripper),
}

/// Where a live end-effector target may go (issue 12): inside a box around the base (in the
/// base's frame: x forward, y left, z up from the floor, m) and within a step of the current
/// target. A sender on the network cannot send the arm 2 m away or through the floor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetBounds {
    /// The box's lower corner (base frame, m).
    pub box_min: [f64; 3],
    /// The box's upper corner (base frame, m).
    pub box_max: [f64; 3],
    /// Longest step from the current target (m).
    pub max_step_m: f64,
}

impl Default for TargetBounds {
    /// The Panda's reach (0.855 m) about its mount 0.2 m ahead of the base centre and 0.45 m
    /// up, clipped at 5 cm above the floor; steps of 0.5 m.
    fn default() -> Self {
        TargetBounds {
            box_min: [-0.65, -0.9, 0.05],
            box_max: [1.1, 0.9, 1.35],
            max_step_m: 0.5,
        }
    }
}

/// Why a live command was refused by the core (its values were valid on their own).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum BoundsError {
    #[error("target ({x:.3}, {y:.3}, {z:.3}) m in the base's frame is outside the workspace box [{lo:?}, {hi:?}]")]
    OutsideWorkspace {
        x: f64,
        y: f64,
        z: f64,
        lo: [f64; 3],
        hi: [f64; 3],
    },
    #[error(
        "target {step:.3} m from the current one, more than the {max:.3} m a command may move it"
    )]
    StepTooLarge { step: f64, max: f64 },
    #[error(
        "mode change while a transition is in progress (blend {blend:.2}): wait for it to end"
    )]
    InTransition { blend: f64 },
}

impl TargetBounds {
    /// Checks a target `p` (world) against the base pose `[x, y, yaw]` and the current target.
    pub fn check(
        &self,
        p: &[f64; 3],
        base: &[f64; 3],
        current: &[f64; 3],
    ) -> Result<(), BoundsError> {
        let (c, s) = (base[2].cos(), base[2].sin());
        let (dx, dy) = (p[0] - base[0], p[1] - base[1]);
        let local = [c * dx + s * dy, -s * dx + c * dy, p[2]];
        // NaN fails both comparisons: outside.
        if (0..3).any(|i| !(self.box_min[i]..=self.box_max[i]).contains(&local[i])) {
            return Err(BoundsError::OutsideWorkspace {
                x: local[0],
                y: local[1],
                z: local[2],
                lo: self.box_min,
                hi: self.box_max,
            });
        }
        let step = ((p[0] - current[0]).powi(2)
            + (p[1] - current[1]).powi(2)
            + (p[2] - current[2]).powi(2))
        .sqrt();
        if step.is_nan() || step > self.max_step_m {
            return Err(BoundsError::StepTooLarge {
                step,
                max: self.max_step_m,
            });
        }
        Ok(())
    }
}

/// Why a live command was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CommandError {
    #[error("unknown mode {0} (expected {})", ModeCodes)]
    UnknownMode(i8),
    #[error("{0} is not finite")]
    NonFinite(&'static str),
    #[error("{what} = {value} must be between 0 and {max} s")]
    BadDuration {
        what: &'static str,
        value: f64,
        max: f64,
    },
    #[error("quaternion norm {0} is not 1")]
    NotUnitQuaternion(f64),
    #[error("unknown gripper action {0} (expected 0 release, 1 grasp)")]
    UnknownGripperAction(i8),
}

/// Longest transition or target duration accepted, seconds.
pub const MAX_DURATION_S: f64 = 600.0;

fn duration(what: &'static str, v: f64) -> Result<f64, CommandError> {
    if !v.is_finite() {
        Err(CommandError::NonFinite(what))
    } else if !(0.0..=MAX_DURATION_S).contains(&v) {
        Err(CommandError::BadDuration {
            what,
            value: v,
            max: MAX_DURATION_S,
        })
    } else {
        Ok(v)
    }
}

/// Every mode's wire code and name, for messages: `0 clm, 1 locomotion, ...`.
pub struct ModeCodes;

impl core::fmt::Display for ModeCodes {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        for (i, m) in Mode::ALL.iter().enumerate() {
            if i > 0 {
                f.write_str(", ")?;
            }
            write!(f, "{} {}", m.code(), m.name())?;
        }
        Ok(())
    }
}

impl TryFrom<&ModeCommand> for LiveCommand {
    type Error = CommandError;
    fn try_from(c: &ModeCommand) -> Result<Self, CommandError> {
        Ok(LiveCommand::Mode {
            mode: Mode::from_code(c.mode).ok_or(CommandError::UnknownMode(c.mode))?,
            transition_s: duration("transition_s", c.transition_s)?,
        })
    }
}

impl TryFrom<&EeTargetCommand> for LiveCommand {
    type Error = CommandError;
    fn try_from(c: &EeTargetCommand) -> Result<Self, CommandError> {
        if !c.position.iter().all(|x| x.is_finite()) {
            return Err(CommandError::NonFinite("position"));
        }
        if !c.quaternion.iter().all(|x| x.is_finite()) {
            return Err(CommandError::NonFinite("quaternion"));
        }
        let n = c.quaternion.iter().map(|x| x * x).sum::<f64>().sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return Err(CommandError::NotUnitQuaternion(n));
        }
        Ok(LiveCommand::Target {
            position: c.position,
            quaternion_wxyz: c.quaternion,
            duration_s: duration("duration_s", c.duration_s)?,
        })
    }
}

impl TryFrom<&GripperCommand> for LiveCommand {
    type Error = CommandError;
    fn try_from(c: &GripperCommand) -> Result<Self, CommandError> {
        match c.action {
            GripperCommand::ACTION_GRASP => Ok(LiveCommand::Gripper(Gripper::Closed)),
            GripperCommand::ACTION_RELEASE => Ok(LiveCommand::Gripper(Gripper::Open)),
            other => Err(CommandError::UnknownGripperAction(other)),
        }
    }
}

/// The setpoint of one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    /// The mode asked for.
    pub mode: Mode,
    /// On the tick a (new) mode is asked for: blend into it over this many seconds.
    pub mode_switch: Option<f64>,
    /// Target position (world), m.
    pub target_position: [f64; 3],
    /// Target orientation (world), w x y z.
    pub target_quaternion_wxyz: [f64; 4],
    /// Target twist (world).
    pub target_twist: [f64; 6],
    /// Desired gripper state.
    pub gripper: Gripper,
    /// `wholebody_status.PHASE_*`.
    pub phase_code: i8,
    /// The mission phase, while the mission leads.
    pub phase_index: Option<usize>,
    /// The mission is complete.
    pub mission_done: bool,
    /// The mission failed (a completion condition timed out).
    pub mission_failed: Option<MissionFailure>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Pose {
    p: Vector3<f64>,
    q: UnitQuaternion<f64>,
}

fn quat(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// Chooses between the mission and live commands.
#[derive(Debug, Clone)]
pub struct Commander {
    mission: Option<Mission>,
    manual: bool,
    live: bool,
    started: bool,
    mode: Mode,
    pending_mode: Option<f64>,
    gripper: Gripper,
    start: Pose,
    goal: Pose,
    t0: Option<f64>,
    duration: f64,
    last: Pose,
    done: bool,
    failed: Option<MissionFailure>,
}

impl Commander {
    /// With a mission, it leads from the first tick; without one, the robot
    /// holds its measured pose in `idle_mode` until a live command arrives.
    pub fn new(mission: Option<Mission>, idle_mode: Mode) -> Commander {
        let id = Pose {
            p: Vector3::zeros(),
            q: UnitQuaternion::identity(),
        };
        let gripper = mission
            .as_ref()
            .map_or(Gripper::Open, |m| m.spec().initial_gripper);
        Commander {
            manual: mission.is_none(),
            mission,
            live: false,
            started: false,
            mode: idle_mode,
            pending_mode: None,
            gripper,
            start: id,
            goal: id,
            t0: None,
            duration: 0.0,
            last: id,
            done: false,
            failed: None,
        }
    }

    /// Whether live commands lead (no mission, or one was overridden).
    pub fn is_manual(&self) -> bool {
        self.manual
    }

    /// Take a live command at time `t`.
    pub fn command(&mut self, cmd: LiveCommand, t: f64) {
        match cmd {
            LiveCommand::Mode { mode, transition_s } => {
                self.take_over();
                self.mode = mode;
                self.pending_mode = Some(transition_s);
            }
            LiveCommand::Target {
                position,
                quaternion_wxyz,
                duration_s,
            } => {
                self.take_over();
                self.start = self.last;
                self.goal = Pose {
                    p: Vector3::from(position),
                    q: quat(quaternion_wxyz),
                };
                self.t0 = Some(t);
                self.duration = duration_s;
            }
            LiveCommand::Gripper(g) => self.gripper = g,
        }
    }

    /// The target position the commander last gave (world, m).
    pub fn current_target(&self) -> [f64; 3] {
        self.last.p.into()
    }

    fn take_over(&mut self) {
        self.live = true;
        if !self.manual {
            self.manual = true;
            self.start = self.last;
            self.goal = self.last;
            self.t0 = None;
        }
    }

    /// After a resume at mission time `t`: a mission that leads (no live command took over,
    /// not finished or failed) resumes its current phase from the measured pose
    /// ([`Mission::resume`]); otherwise the measured pose becomes the target and live
    /// commands lead ([`Commander::hold_here`]).
    pub fn resume_here(&mut self, t: f64, fb: &MissionFeedback) {
        if !self.manual {
            if let Some(m) = self.mission.as_mut() {
                if m.resume(t, fb) {
                    self.last = Pose {
                        p: Vector3::from(fb.ee_position),
                        q: quat(fb.ee_quaternion_wxyz),
                    };
                    return;
                }
            }
        }
        self.hold_here(fb);
    }

    /// Make the measured pose the target (after a fault, before resuming);
    /// live commands lead from now on.
    pub fn hold_here(&mut self, fb: &MissionFeedback) {
        self.manual = true;
        self.start_at(fb);
        self.t0 = None;
    }

    /// The measured pose becomes the start, the goal and the last target.
    fn start_at(&mut self, fb: &MissionFeedback) {
        let here = Pose {
            p: Vector3::from(fb.ee_position),
            q: quat(fb.ee_quaternion_wxyz),
        };
        self.start = here;
        self.goal = here;
        self.last = here;
        self.started = true;
    }

    /// The setpoint at time `t`.
    pub fn tick(&mut self, t: f64, fb: &MissionFeedback) -> Setpoint {
        let first = !self.started;
        if first && fb.ee_position.iter().all(|x| x.is_finite()) {
            self.start_at(fb);
        }
        if !self.manual {
            if let Some(m) = self.mission.as_mut() {
                let out = m.tick(t, fb);
                let mut mode_switch = None;
                if out.phase_started && (out.mode != self.mode || first) {
                    mode_switch = Some(if first { 0.0 } else { out.transition_s });
                }
                self.mode = out.mode;
                self.gripper = out.gripper;
                self.done = out.done;
                self.failed = out.failed;
                self.last = Pose {
                    p: Vector3::from(out.target_position),
                    q: quat(out.target_quaternion_wxyz),
                };
                let phase_code = if out.done {
                    WholebodyStatus::PHASE_DONE
                } else {
                    match out.stage {
                        Stage::Locomotion => WholebodyStatus::PHASE_LOCOMOTION,
                        Stage::ReachGrasp => WholebodyStatus::PHASE_REACH_GRASP,
                        Stage::DoorOpening => WholebodyStatus::PHASE_DOOR_OPENING,
                    }
                };
                return Setpoint {
                    mode: out.mode,
                    mode_switch,
                    target_position: out.target_position,
                    target_quaternion_wxyz: out.target_quaternion_wxyz,
                    target_twist: out.target_twist,
                    gripper: out.gripper,
                    phase_code,
                    phase_index: Some(out.phase_index),
                    mission_done: out.done,
                    mission_failed: out.failed,
                };
            }
        }
        // Live commands lead.
        let mut twist = [0.0; 6];
        let pose = match self.t0 {
            Some(t0) if self.duration > 0.0 && t - t0 < self.duration => {
                let (s, ds) = min_jerk((t - t0) / self.duration);
                let sdot = ds / self.duration;
                let d = self.goal.p - self.start.p;
                let w = (self.goal.q * self.start.q.inverse()).scaled_axis() * sdot;
                twist = [d.x * sdot, d.y * sdot, d.z * sdot, w.x, w.y, w.z];
                Pose {
                    p: self.start.p + d * s,
                    q: self
                        .start
                        .q
                        .try_slerp(&self.goal.q, s, 1e-9)
                        .unwrap_or(self.goal.q),
                }
            }
            _ => self.goal,
        };
        self.last = pose;
        let mode_switch = if first && self.started {
            Some(0.0)
        } else {
            self.pending_mode.take()
        };
        Setpoint {
            mode: self.mode,
            mode_switch,
            target_position: pose.p.into(),
            target_quaternion_wxyz: [pose.q.w, pose.q.i, pose.q.j, pose.q.k],
            target_twist: twist,
            gripper: self.gripper,
            phase_code: if self.live || self.mission.is_some() {
                WholebodyStatus::PHASE_MANUAL
            } else {
                WholebodyStatus::PHASE_IDLE
            },
            phase_index: None,
            mission_done: self.done,
            mission_failed: self.failed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DOWN: [f64; 4] = [0.0, 1.0, 0.0, 0.0];

    fn fb(p: [f64; 3]) -> MissionFeedback {
        MissionFeedback {
            ee_position: p,
            ee_quaternion_wxyz: DOWN,
            base_pose: [0.0; 3],
            door_angle_rad: None,
        }
    }

    #[test]
    fn the_modes_wire_codes_are_the_lcm_types_constants() {
        // One home for the mode (controller::modes::Mode); the .lcm files define the same
        // numbers as MODE_* constants (protocol). The two must agree.
        let lcm = [
            (Mode::Clm, WholebodyStatus::MODE_CLM),
            (Mode::Locomotion, WholebodyStatus::MODE_LOCOMOTION),
            (Mode::Manipulation, WholebodyStatus::MODE_MANIPULATION),
            (Mode::Mlm, WholebodyStatus::MODE_MLM),
        ];
        assert_eq!(lcm.len(), Mode::ALL.len(), "a mode without an LCM constant");
        for (m, code) in lcm {
            assert_eq!(m.code(), code, "{m}");
            assert_eq!(Mode::from_code(code), Some(m));
        }
        assert_eq!(
            CommandError::UnknownMode(7).to_string(),
            "unknown mode 7 (expected 0 clm, 1 locomotion, 2 manipulation, 3 mlm)"
        );
    }

    #[test]
    fn lcm_commands_are_checked() {
        let m = ModeCommand {
            utime: 0,
            mode: 3,
            transition_s: 2.0,
        };
        assert_eq!(
            LiveCommand::try_from(&m),
            Ok(LiveCommand::Mode {
                mode: Mode::Mlm,
                transition_s: 2.0
            })
        );
        let bad = ModeCommand { mode: 7, ..m };
        assert_eq!(
            LiveCommand::try_from(&bad),
            Err(CommandError::UnknownMode(7))
        );
        let bad = ModeCommand {
            transition_s: -1.0,
            ..m
        };
        assert!(matches!(
            LiveCommand::try_from(&bad),
            Err(CommandError::BadDuration { .. })
        ));
        let t = EeTargetCommand {
            utime: 0,
            position: [1.0, 0.0, 0.5],
            quaternion: DOWN,
            duration_s: 1.0,
        };
        assert!(LiveCommand::try_from(&t).is_ok());
        let bad = EeTargetCommand {
            position: [f64::NAN, 0.0, 0.0],
            ..t
        };
        assert_eq!(
            LiveCommand::try_from(&bad),
            Err(CommandError::NonFinite("position"))
        );
        let bad = EeTargetCommand {
            quaternion: [0.5, 0.0, 0.0, 0.0],
            ..t
        };
        assert!(matches!(
            LiveCommand::try_from(&bad),
            Err(CommandError::NotUnitQuaternion(_))
        ));
        let g = GripperCommand {
            utime: 0,
            action: GripperCommand::ACTION_GRASP,
            width: 0.0,
            force: 10.0,
        };
        assert_eq!(
            LiveCommand::try_from(&g),
            Ok(LiveCommand::Gripper(Gripper::Closed))
        );
        let bad = GripperCommand { action: 5, ..g };
        assert_eq!(
            LiveCommand::try_from(&bad),
            Err(CommandError::UnknownGripperAction(5))
        );
    }

    #[test]
    fn without_a_mission_it_holds_then_follows_live_targets() {
        let mut c = Commander::new(None, Mode::Manipulation);
        let here = [0.7, 0.0, 0.9];
        let s = c.tick(0.0, &fb(here));
        assert_eq!(s.target_position, here);
        assert_eq!(s.mode_switch, Some(0.0));
        assert_eq!(s.phase_code, WholebodyStatus::PHASE_IDLE);
        assert_eq!(c.tick(0.5, &fb(here)).mode_switch, None);
        c.command(
            LiveCommand::Target {
                position: [0.9, 0.2, 0.9],
                quaternion_wxyz: DOWN,
                duration_s: 2.0,
            },
            1.0,
        );
        let mid = c.tick(2.0, &fb(here));
        assert!((mid.target_position[0] - 0.8).abs() < 1e-12);
        assert!((mid.target_position[1] - 0.1).abs() < 1e-12);
        assert!(mid.target_twist[0] > 0.0);
        assert_eq!(mid.phase_code, WholebodyStatus::PHASE_MANUAL);
        let end = c.tick(3.5, &fb(here));
        assert_eq!(end.target_position, [0.9, 0.2, 0.9]);
        assert_eq!(end.target_twist, [0.0; 6]);
        c.command(
            LiveCommand::Mode {
                mode: Mode::Mlm,
                transition_s: 1.5,
            },
            4.0,
        );
        let s = c.tick(4.0, &fb(here));
        assert_eq!((s.mode, s.mode_switch), (Mode::Mlm, Some(1.5)));
        assert_eq!(s.phase_code, WholebodyStatus::PHASE_MANUAL);
        assert_eq!(c.tick(4.001, &fb(here)).mode_switch, None);
    }

    #[test]
    fn a_mode_command_alone_makes_the_phase_manual() {
        let mut c = Commander::new(None, Mode::Clm);
        let here = [0.7, 0.0, 0.9];
        assert_eq!(
            c.tick(0.0, &fb(here)).phase_code,
            WholebodyStatus::PHASE_IDLE
        );
        c.command(
            LiveCommand::Mode {
                mode: Mode::Manipulation,
                transition_s: 0.5,
            },
            0.1,
        );
        let s = c.tick(0.1, &fb(here));
        assert_eq!(s.phase_code, WholebodyStatus::PHASE_MANUAL);
        assert_eq!(s.target_position, here);
    }
}
