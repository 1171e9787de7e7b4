//! The mission: the finite state machine of Sec. IV (its file, `config/missions/*.toml`, is
//! read by moca-config's `mission` module).
//!
//! A mission is a list of phases run in order. Each phase names a motion
//! mode, the time to blend into it (the sigmoid transition is the
//! controller's; the mission only says when and how long), a motion for the
//! end-effector target (hold, waypoints, or the arc of a door handle), a
//! completion condition, and the gripper state. During a phase's transition
//! the target holds still; its motion starts when the transition is over.
//!
//! [`Mission::tick`] is pure logic: time and feedback in, targets out; no
//! allocation and bounded time after [`Mission::new`].

use std::f64::consts::PI;
use std::fmt;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use controller::modes::Mode;

use crate::params::{Errors, FieldError};

/// Most waypoints in one phase.
pub const MAX_WAYPOINTS: usize = 32;
/// Longest phase name, bytes.
pub const MAX_NAME: usize = 32;

/// Desired state of the gripper.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum Gripper {
    Open,
    Closed,
}

/// What a phase does with the gripper when it starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum GripperAction {
    /// Leave it as it is.
    #[default]
    Keep,
    /// Grasp.
    Close,
    /// Release.
    Open,
}

/// The frame waypoints are written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "lowercase"))]
pub enum Frame {
    /// Absolute world-frame poses.
    World,
    /// Poses in the robot frame (Sigma_R: at the base, on the floor) as it is when the phase starts.
    Robot,
    /// Position offsets (world axes) from the target at the phase start;
    /// a quaternion is a world-axes rotation applied to the start orientation.
    Relative,
}

/// Time scaling between waypoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Interpolation {
    /// Rest to rest at every waypoint: s = 10 u^3 - 15 u^4 + 6 u^5.
    #[default]
    MinJerk,
    /// Quintic through the waypoints: velocity at a via point is the mean of
    /// the neighbouring segments' mean velocities, zero at the ends; zero
    /// acceleration at every waypoint. Orientation uses min-jerk slerp per segment.
    Quintic,
}

/// One waypoint of a trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct Waypoint {
    /// Position, metres (meaning per [`Frame`]).
    pub position: [f64; 3],
    /// Orientation w x y z; none keeps the previous waypoint's.
    pub quaternion: Option<[f64; 4]>,
    /// Time to get here from the previous waypoint, seconds.
    pub duration_s: f64,
}

/// The end-effector motion of a phase.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)
)]
pub enum Motion {
    /// Hold the target where the previous phase left it.
    Hold,
    /// Go through waypoints.
    Waypoints {
        frame: Frame,
        #[cfg_attr(feature = "serde", serde(default))]
        interpolation: Interpolation,
        waypoints: Vec<Waypoint>,
    },
    /// Carry the grasped handle along its arc about the door's hinge to `angle_deg`.
    DoorArc {
        angle_deg: f64,
        duration_s: f64,
        #[cfg_attr(feature = "serde", serde(default))]
        interpolation: Interpolation,
    },
}

impl Motion {
    fn duration(&self) -> f64 {
        match self {
            Motion::Hold => 0.0,
            Motion::Waypoints { waypoints, .. } => waypoints.iter().map(|w| w.duration_s).sum(),
            Motion::DoorArc { duration_s, .. } => *duration_s,
        }
    }
}

/// When a phase is complete.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize))]
#[cfg_attr(
    feature = "serde",
    serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)
)]
pub enum Until {
    /// When the motion is over.
    #[default]
    MotionEnd,
    /// `seconds` after the phase started (including its transition), and not before the motion is over.
    Duration { seconds: f64 },
    /// After the motion, once the end effector is within tolerance of the final target.
    TargetReached {
        tolerance_m: f64,
        tolerance_deg: f64,
        timeout_s: f64,
    },
    /// Once the door angle is within tolerance of the motion's target angle.
    DoorAngle { tolerance_deg: f64, timeout_s: f64 },
    /// When the door's motion ends: after the motion, once the door turns slower than
    /// `rate_tolerance_deg_s` (over 0.1 s), or `timeout_s` after the motion while it still
    /// moves. Complete if the door is then opened at least `min_angle_deg`, else failed. A
    /// door 45 deg open is not open (a person, or MOCA, cannot pass): the shipped mission
    /// commands 90 deg and asks for 80.
    DoorOpened {
        min_angle_deg: f64,
        rate_tolerance_deg_s: f64,
        timeout_s: f64,
    },
}

/// The segment of the paper's task (Sec. IV, Fig. 3: P1 -> P2 -> P3 -> P4) a phase belongs
/// to: what MOCA_STATUS reports as `phase`, whatever mode the phase runs in (so that runs of
/// the same mission in other modes compare phase by phase).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(rename_all = "snake_case"))]
pub enum Stage {
    /// P1 -> P2: the base drives to the door.
    Locomotion,
    /// P2 -> P3: reach and grasp the handle.
    ReachGrasp,
    /// P3 -> P4: open the door.
    DoorOpening,
}

impl Stage {
    /// The default when a phase names none: a door arc opens the door, a base-relative
    /// waypoint motion is locomotion, anything else (world waypoints, hold) reaches/grasps.
    pub fn of_motion(m: &Motion) -> Stage {
        match m {
            Motion::DoorArc { .. } => Stage::DoorOpening,
            Motion::Waypoints {
                frame: Frame::Relative,
                ..
            } => Stage::Locomotion,
            _ => Stage::ReachGrasp,
        }
    }
}

/// One phase as written in the file.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct PhaseSpec {
    pub name: String,
    pub mode: Mode,
    /// The task segment (telemetry `phase`); default from the motion ([`Stage::of_motion`]).
    #[cfg_attr(feature = "serde", serde(default))]
    pub stage: Option<Stage>,
    /// Blend time into this phase's mode, seconds (0 switches at once).
    #[cfg_attr(feature = "serde", serde(default))]
    pub transition_s: f64,
    #[cfg_attr(feature = "serde", serde(default))]
    pub gripper: GripperAction,
    pub motion: Motion,
    #[cfg_attr(feature = "serde", serde(default))]
    pub until: Until,
}

/// The door of the scenario (world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct DoorSpec {
    /// x, y of the vertical hinge axis, m.
    pub hinge: [f64; 2],
    /// The handle's grasp point with the door closed, m.
    pub handle: [f64; 3],
    /// +1: opening turns the handle counter-clockwise about +z (seen from above); -1: clockwise.
    pub direction: i8,
}

/// A mission file.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(deny_unknown_fields))]
pub struct MissionSpec {
    pub name: String,
    /// Gripper state before the first phase.
    #[cfg_attr(feature = "serde", serde(default = "default_gripper"))]
    pub initial_gripper: Gripper,
    pub door: Option<DoorSpec>,
    #[cfg_attr(feature = "serde", serde(rename = "phase"))]
    pub phases: Vec<PhaseSpec>,
}

#[cfg(feature = "serde")]
fn default_gripper() -> Gripper {
    Gripper::Open
}

impl MissionSpec {
    /// Every value error (empty when the mission is valid).
    pub fn validate(&self) -> Vec<FieldError> {
        let mut e = Errors::default();
        if self.phases.is_empty() {
            e.push("phase", "a mission needs at least one [[phase]]");
        }
        if let Some(d) = &self.door {
            e.finite_all("door.hinge", &d.hinge);
            e.finite_all("door.handle", &d.handle);
            if d.direction != 1 && d.direction != -1 {
                e.push(
                    "door.direction",
                    format!("must be 1 or -1, got {}", d.direction),
                );
            }
            let r =
                ((d.handle[0] - d.hinge[0]).powi(2) + (d.handle[1] - d.hinge[1]).powi(2)).sqrt();
            if r < 0.05 {
                e.push(
                    "door.handle",
                    format!("is {r:.3} m from the hinge axis (needs at least 0.05 m)"),
                );
            }
        }
        for (i, p) in self.phases.iter().enumerate() {
            let base = format!("phase[{i}]");
            if p.name.is_empty() || p.name.len() > MAX_NAME {
                e.push(
                    format!("{base}.name"),
                    format!("must be 1 to {MAX_NAME} bytes"),
                );
            }
            if let Some(j) = self.phases[..i].iter().position(|o| o.name == p.name) {
                e.push(
                    format!("{base}.name"),
                    format!("'{}' is already the name of phase[{j}]", p.name),
                );
            }
            e.in_range(&format!("{base}.transition_s"), p.transition_s, 0.0, 60.0);
            match &p.motion {
                Motion::Hold => {}
                Motion::Waypoints { waypoints, .. } => {
                    if waypoints.is_empty() || waypoints.len() > MAX_WAYPOINTS {
                        e.push(
                            format!("{base}.motion.waypoints"),
                            format!(
                                "needs 1 to {MAX_WAYPOINTS} waypoints, got {}",
                                waypoints.len()
                            ),
                        );
                    }
                    for (k, w) in waypoints.iter().enumerate() {
                        let wp = format!("{base}.motion.waypoints[{k}]");
                        e.finite_all(&format!("{wp}.position"), &w.position);
                        e.positive(&format!("{wp}.duration_s"), w.duration_s);
                        if let Some(q) = w.quaternion {
                            let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
                            if !(n.is_finite() && (n - 1.0).abs() < 1e-3) {
                                e.push(
                                    format!("{wp}.quaternion"),
                                    format!("must be a unit quaternion w x y z, its norm is {n}"),
                                );
                            }
                        }
                    }
                }
                Motion::DoorArc {
                    angle_deg,
                    duration_s,
                    ..
                } => {
                    if self.door.is_none() {
                        e.push(
                            format!("{base}.motion"),
                            "a door_arc needs a [door] section",
                        );
                    }
                    e.in_range(
                        &format!("{base}.motion.angle_deg"),
                        *angle_deg,
                        -180.0,
                        180.0,
                    );
                    e.positive(&format!("{base}.motion.duration_s"), *duration_s);
                }
            }
            match p.until {
                Until::MotionEnd => {}
                Until::Duration { seconds } => {
                    e.positive(&format!("{base}.until.seconds"), seconds)
                }
                Until::TargetReached {
                    tolerance_m,
                    tolerance_deg,
                    timeout_s,
                } => {
                    e.positive(&format!("{base}.until.tolerance_m"), tolerance_m);
                    e.positive(&format!("{base}.until.tolerance_deg"), tolerance_deg);
                    e.non_negative(&format!("{base}.until.timeout_s"), timeout_s);
                }
                Until::DoorAngle {
                    tolerance_deg,
                    timeout_s,
                } => {
                    if !matches!(p.motion, Motion::DoorArc { .. }) {
                        e.push(
                            format!("{base}.until"),
                            "door_angle needs a door_arc motion",
                        );
                    }
                    e.positive(&format!("{base}.until.tolerance_deg"), tolerance_deg);
                    e.non_negative(&format!("{base}.until.timeout_s"), timeout_s);
                }
                Until::DoorOpened {
                    min_angle_deg,
                    rate_tolerance_deg_s,
                    timeout_s,
                } => {
                    match p.motion {
                        Motion::DoorArc { angle_deg, .. } if min_angle_deg > angle_deg => e.push(
                            format!("{base}.until.min_angle_deg"),
                            "must not exceed the door_arc's angle_deg",
                        ),
                        Motion::DoorArc { .. } => {}
                        _ => e.push(
                            format!("{base}.until"),
                            "door_opened needs a door_arc motion",
                        ),
                    }
                    e.positive(&format!("{base}.until.min_angle_deg"), min_angle_deg);
                    e.positive(
                        &format!("{base}.until.rate_tolerance_deg_s"),
                        rate_tolerance_deg_s,
                    );
                    e.non_negative(&format!("{base}.until.timeout_s"), timeout_s);
                }
            }
        }
        e.0
    }
}

/// What the mission sees of the robot each tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionFeedback {
    /// Measured end-effector position (world), m.
    pub ee_position: [f64; 3],
    /// Measured end-effector orientation (world), w x y z.
    pub ee_quaternion_wxyz: [f64; 4],
    /// Base pose x, y, yaw (world).
    pub base_pose: [f64; 3],
    /// Measured door angle, rad, when a sensor (or the sim) gives it; else it
    /// is estimated from the end effector's position about the hinge.
    pub door_angle_rad: Option<f64>,
}

impl MissionFeedback {
    fn is_finite(&self) -> bool {
        self.ee_position.iter().all(|x| x.is_finite())
            && self.ee_quaternion_wxyz.iter().all(|x| x.is_finite())
            && self.base_pose.iter().all(|x| x.is_finite())
            && !matches!(self.door_angle_rad, Some(a) if !a.is_finite())
    }
}

/// Why a mission failed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MissionFailure {
    /// The end effector did not reach the phase's final target in time.
    TargetNotReached {
        phase: usize,
        error_m: f64,
        error_deg: f64,
    },
    /// The door did not reach the target angle in time.
    DoorAngleNotReached {
        phase: usize,
        angle_deg: f64,
        target_deg: f64,
    },
}

impl fmt::Display for MissionFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            MissionFailure::TargetNotReached {
                phase,
                error_m,
                error_deg,
            } => write!(
                f,
                "phase {phase}: target not reached in time (position error {:.1} mm, orientation error {error_deg:.1} deg)",
                error_m * 1e3
            ),
            MissionFailure::DoorAngleNotReached {
                phase,
                angle_deg,
                target_deg,
            } => write!(
                f,
                "phase {phase}: door at {angle_deg:.1} deg did not reach {target_deg:.1} deg in time"
            ),
        }
    }
}

/// What the mission asks for this tick.
#[derive(Debug, Clone, PartialEq)]
pub struct MissionOutput {
    /// Index of the current phase.
    pub phase_index: usize,
    /// Its name.
    pub phase_name: heapless::String<MAX_NAME>,
    /// True on the tick a phase starts.
    pub phase_started: bool,
    /// The mode of the current phase.
    pub mode: Mode,
    /// Its task segment.
    pub stage: Stage,
    /// Its blend time from the previous mode, seconds.
    pub transition_s: f64,
    /// Target position (world), m.
    pub target_position: [f64; 3],
    /// Target orientation (world), w x y z.
    pub target_quaternion_wxyz: [f64; 4],
    /// Target twist (world): vx vy vz wx wy wz (the trajectory's derivative).
    pub target_twist: [f64; 6],
    /// Desired gripper state.
    pub gripper: Gripper,
    /// The door angle the mission believes in, rad (when there is a door).
    pub door_angle_rad: Option<f64>,
    /// The last phase is complete.
    pub done: bool,
    /// A completion condition timed out (the mission holds its target).
    pub failed: Option<MissionFailure>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Pose {
    p: Vector3<f64>,
    q: UnitQuaternion<f64>,
}

#[derive(Debug, Clone, Copy)]
struct Knot {
    p: Vector3<f64>,
    q: UnitQuaternion<f64>,
    /// Velocity at the knot (quintic only).
    v: Vector3<f64>,
    /// Time of arrival from the motion start.
    t: f64,
}

#[derive(Debug, Clone, Copy)]
struct Arc {
    theta0: f64,
    theta1: f64,
    /// Start position relative to the hinge, in the door frame at angle 0.
    p_rel: Vector3<f64>,
    q_rel: UnitQuaternion<f64>,
}

/// The runtime state machine.
#[derive(Debug, Clone)]
pub struct Mission {
    spec: MissionSpec,
    started: bool,
    phase: usize,
    phase_t0: f64,
    start: Pose,
    /// The target where the current phase first started: `relative` waypoints are offsets
    /// from it, also when the phase is resumed from elsewhere.
    origin: Pose,
    target: Pose,
    twist: [f64; 6],
    knots: heapless::Vec<Knot, { MAX_WAYPOINTS + 1 }>,
    arc: Option<Arc>,
    gripper: Gripper,
    done: bool,
    failed: Option<MissionFailure>,
    door_angle: Option<f64>,
    /// The door's angle 0.1 s or more ago (t, rad) and its rate over that interval (rad/s).
    door_sample: Option<(f64, f64)>,
    door_rate: Option<f64>,
    /// Set while a resume re-enters the phase.
    resuming: bool,
}

/// The shortest a resumed first segment gets, as a fraction of its duration (a resume right
/// at a waypoint still eases in and out over a fifth of the segment's time).
pub const RESUME_MIN_FRACTION: f64 = 0.2;

/// After a resume the first segment of a waypoint motion starts where the robot stopped:
/// its duration shrinks with the part of it left (the larger of the distance's and the
/// rotation's fraction, at least [`RESUME_MIN_FRACTION`], at most the full duration), the
/// later segments keep theirs. Without it a resume near a segment's end re-ran its whole
/// duration, and in Locomotion or CLM the nullspace carries the base forward under a still
/// hand meanwhile (issue 13: holding there is no equilibrium), leaving the reach cramped
/// (HIL 56's reboot case: the joint-limit guard in the reach, joint 4 at -3.047 rad).
fn retime_first_segment(knots: &mut heapless::Vec<Knot, { MAX_WAYPOINTS + 1 }>, origin: &Pose) {
    if knots.len() < 2 {
        return;
    }
    let (k0, k1) = (knots[0], knots[1]);
    let nominal_d = (k1.p - origin.p).norm();
    let nominal_a = origin.q.angle_to(&k1.q);
    let left_d = (k1.p - k0.p).norm();
    let left_a = k0.q.angle_to(&k1.q);
    let frac = |left: f64, nominal: f64| if nominal > 1e-6 { left / nominal } else { 0.0 };
    let f = frac(left_d, nominal_d)
        .max(frac(left_a, nominal_a))
        .clamp(RESUME_MIN_FRACTION, 1.0);
    if !f.is_finite() {
        return;
    }
    let cut = (1.0 - f) * (k1.t - k0.t);
    for k in knots.iter_mut().skip(1) {
        k.t -= cut;
    }
}

/// Minimum-jerk time scaling s(u), u in [0, 1], and ds/du.
pub fn min_jerk(u: f64) -> (f64, f64) {
    let u = u.clamp(0.0, 1.0);
    let s = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u);
    let ds = 30.0 * u * u * (1.0 - u) * (1.0 - u);
    (s, ds)
}

/// Quintic Hermite from (p0, v0, a=0) to (p1, v1, a=0) over `h` seconds at
/// time `t`: position and velocity.
fn quintic(p0: f64, v0: f64, p1: f64, v1: f64, h: f64, t: f64) -> (f64, f64) {
    let u = (t / h).clamp(0.0, 1.0);
    let (u2, u3, u4, u5) = (u * u, u * u * u, u.powi(4), u.powi(5));
    let h00 = 1.0 - 10.0 * u3 + 15.0 * u4 - 6.0 * u5;
    let h10 = u - 6.0 * u3 + 8.0 * u4 - 3.0 * u5;
    let h01 = 10.0 * u3 - 15.0 * u4 + 6.0 * u5;
    let h11 = -4.0 * u3 + 7.0 * u4 - 3.0 * u5;
    let d00 = -30.0 * u2 + 60.0 * u3 - 30.0 * u4;
    let d10 = 1.0 - 18.0 * u2 + 32.0 * u3 - 15.0 * u4;
    let d01 = 30.0 * u2 - 60.0 * u3 + 30.0 * u4;
    let d11 = -12.0 * u2 + 28.0 * u3 - 15.0 * u4;
    let p = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1;
    let v = (d00 * p0 + d10 * h * v0 + d01 * p1 + d11 * h * v1) / h;
    (p, v)
}

fn quat(q: [f64; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

fn wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

fn rz(angle: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angle)
}

fn wrap(a: f64) -> f64 {
    let mut a = a % (2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    } else if a < -PI {
        a += 2.0 * PI;
    }
    a
}

impl Mission {
    /// The mission of `spec`, or every value error of it ([`MissionSpec::validate`]).
    pub fn new(spec: MissionSpec) -> Result<Mission, Vec<FieldError>> {
        let errors = spec.validate();
        if errors.is_empty() {
            Ok(Mission::from_valid(spec))
        } else {
            Err(errors)
        }
    }

    /// A mission from an already validated spec.
    fn from_valid(spec: MissionSpec) -> Mission {
        let gripper = spec.initial_gripper;
        let id = Pose {
            p: Vector3::zeros(),
            q: UnitQuaternion::identity(),
        };
        Mission {
            spec,
            started: false,
            phase: 0,
            phase_t0: 0.0,
            start: id,
            origin: id,
            target: id,
            twist: [0.0; 6],
            knots: heapless::Vec::new(),
            arc: None,
            gripper,
            done: false,
            failed: None,
            door_angle: None,
            door_sample: None,
            door_rate: None,
            resuming: false,
        }
    }

    /// The mission as written.
    pub fn spec(&self) -> &MissionSpec {
        &self.spec
    }

    /// Number of phases.
    pub fn len(&self) -> usize {
        self.spec.phases.len()
    }

    /// Never true for a validated mission.
    pub fn is_empty(&self) -> bool {
        self.spec.phases.is_empty()
    }

    /// The name of phase `i`.
    pub fn phase_name(&self, i: usize) -> &str {
        self.spec.phases.get(i).map_or("", |p| p.name.as_str())
    }

    /// Start again from the first phase at the next tick.
    pub fn reset(&mut self) {
        *self = Mission::from_valid(self.spec.clone());
    }

    /// Door angle from the end effector's position about the hinge, rad.
    fn estimate_door_angle(&self, ee: &Vector3<f64>) -> Option<f64> {
        let d = self.spec.door?;
        let a_now = (ee.y - d.hinge[1]).atan2(ee.x - d.hinge[0]);
        let a_closed = (d.handle[1] - d.hinge[1]).atan2(d.handle[0] - d.hinge[0]);
        Some(wrap(a_now - a_closed) * d.direction as f64)
    }

    fn enter(&mut self, index: usize, t: f64, fb: &MissionFeedback) {
        self.origin = self.target;
        self.enter_from(index, t, fb);
    }

    /// Resume after a stop (the robot held where it came to rest, maybe far from where the
    /// mission's target had got to): the current phase starts again from the measured pose,
    /// towards the same goals (`relative` waypoints from where the phase first started; a door
    /// arc from the door's angle now), re-timed from `t`, its timeouts restarted. A finished or
    /// failed mission is not resumed (false).
    pub fn resume(&mut self, t: f64, fb: &MissionFeedback) -> bool {
        if !self.started || self.done || self.failed.is_some() || !fb.is_finite() {
            return false;
        }
        self.target = Pose {
            p: Vector3::from(fb.ee_position),
            q: quat(fb.ee_quaternion_wxyz),
        };
        self.resuming = true;
        self.enter_from(self.phase, t, fb);
        self.resuming = false;
        // The mode is already blended in: the motion starts now.
        self.phase_t0 = t - self.spec.phases[self.phase].transition_s;
        true
    }

    fn enter_from(&mut self, index: usize, t: f64, fb: &MissionFeedback) {
        self.phase = index;
        self.phase_t0 = t;
        self.start = self.target;
        self.twist = [0.0; 6];
        self.knots.clear();
        self.arc = None;
        let phase = &self.spec.phases[index];
        match phase.gripper {
            GripperAction::Keep => {}
            GripperAction::Close => self.gripper = Gripper::Closed,
            GripperAction::Open => self.gripper = Gripper::Open,
        }
        match &phase.motion {
            Motion::Hold => {}
            Motion::Waypoints {
                frame,
                interpolation,
                waypoints,
            } => {
                let (bp, bq) = {
                    let [x, y, yaw] = fb.base_pose;
                    (Vector3::new(x, y, 0.0), rz(yaw))
                };
                let mut prev = self.start;
                // Capacity MAX_WAYPOINTS + 1 is checked by validate(): pushes cannot fail.
                let _ = self.knots.push(Knot {
                    p: prev.p,
                    q: prev.q,
                    v: Vector3::zeros(),
                    t: 0.0,
                });
                let mut t_acc = 0.0;
                for w in waypoints {
                    let p = Vector3::from(w.position);
                    let (p, q) = match frame {
                        Frame::World => (p, w.quaternion.map_or(prev.q, quat)),
                        Frame::Robot => {
                            (bp + bq * p, w.quaternion.map_or(prev.q, |q| bq * quat(q)))
                        }
                        Frame::Relative => (
                            self.origin.p + p,
                            w.quaternion.map_or(prev.q, |q| quat(q) * self.origin.q),
                        ),
                    };
                    t_acc += w.duration_s;
                    let _ = self.knots.push(Knot {
                        p,
                        q,
                        v: Vector3::zeros(),
                        t: t_acc,
                    });
                    prev = Pose { p, q };
                }
                if self.resuming {
                    retime_first_segment(&mut self.knots, &self.origin);
                }
                if *interpolation == Interpolation::Quintic {
                    let n = self.knots.len();
                    for k in 1..n.saturating_sub(1) {
                        let a = self.knots[k - 1];
                        let b = self.knots[k];
                        let c = self.knots[k + 1];
                        let v1 = (b.p - a.p) / (b.t - a.t);
                        let v2 = (c.p - b.p) / (c.t - b.t);
                        self.knots[k].v = (v1 + v2) * 0.5;
                    }
                }
            }
            Motion::DoorArc { angle_deg, .. } => {
                if let Some(d) = self.spec.door {
                    let theta0 = fb
                        .door_angle_rad
                        .or_else(|| self.estimate_door_angle(&Vector3::from(fb.ee_position)))
                        .unwrap_or(0.0);
                    let dir = d.direction as f64;
                    let hinge = Vector3::new(d.hinge[0], d.hinge[1], 0.0);
                    let back = rz(-dir * theta0);
                    self.arc = Some(Arc {
                        theta0,
                        theta1: angle_deg.to_radians(),
                        p_rel: back * (self.start.p - hinge),
                        q_rel: back * self.start.q,
                    });
                }
            }
        }
    }

    /// Evaluate the current phase's motion at motion time `tm` (seconds after
    /// the transition); sets target and twist.
    fn evaluate(&mut self, tm: f64) {
        let phase = &self.spec.phases[self.phase];
        match &phase.motion {
            Motion::Hold => {
                self.target = self.start;
                self.twist = [0.0; 6];
            }
            Motion::Waypoints { interpolation, .. } => {
                let n = self.knots.len();
                let end = self.knots[n - 1];
                if tm >= end.t {
                    self.target = Pose { p: end.p, q: end.q };
                    self.twist = [0.0; 6];
                    return;
                }
                let k = (1..n).find(|&k| tm < self.knots[k].t).unwrap_or(n - 1);
                let a = self.knots[k - 1];
                let b = self.knots[k];
                let h = b.t - a.t;
                let tau = (tm - a.t).max(0.0);
                let (s, ds_du) = min_jerk(tau / h);
                let sdot = ds_du / h;
                let (p, v) = match interpolation {
                    Interpolation::MinJerk => (a.p + (b.p - a.p) * s, (b.p - a.p) * sdot),
                    Interpolation::Quintic => {
                        let mut p = Vector3::zeros();
                        let mut v = Vector3::zeros();
                        for i in 0..3 {
                            let (pi, vi) = quintic(a.p[i], a.v[i], b.p[i], b.v[i], h, tau);
                            p[i] = pi;
                            v[i] = vi;
                        }
                        (p, v)
                    }
                };
                let q = a.q.try_slerp(&b.q, s, 1e-9).unwrap_or(b.q);
                let w = (b.q * a.q.inverse()).scaled_axis() * sdot;
                self.target = Pose { p, q };
                self.twist = [v.x, v.y, v.z, w.x, w.y, w.z];
            }
            Motion::DoorArc {
                duration_s,
                interpolation,
                ..
            } => {
                let (Some(arc), Some(d)) = (self.arc, self.spec.door) else {
                    return;
                };
                let (s, ds_du) = match interpolation {
                    Interpolation::MinJerk => min_jerk(tm / duration_s),
                    Interpolation::Quintic => {
                        let (s, v) = quintic(0.0, 0.0, 1.0, 0.0, *duration_s, tm);
                        (s, v * duration_s)
                    }
                };
                let dir = d.direction as f64;
                let theta = arc.theta0 + (arc.theta1 - arc.theta0) * s;
                let theta_dot = (arc.theta1 - arc.theta0) * ds_du / duration_s;
                let hinge = Vector3::new(d.hinge[0], d.hinge[1], 0.0);
                let r = rz(dir * theta);
                let p = hinge + r * arc.p_rel;
                let q = r * arc.q_rel;
                let w = Vector3::new(0.0, 0.0, dir * theta_dot);
                let v = w.cross(&(p - hinge));
                self.target = Pose { p, q };
                self.twist = [v.x, v.y, v.z, w.x, w.y, w.z];
            }
        }
    }

    /// Is the current phase complete at phase time `tp` (motion time `tm`)?
    /// Sets `failed` on a timeout.
    fn complete(&mut self, tp: f64, tm: f64, fb: &MissionFeedback) -> bool {
        let phase = &self.spec.phases[self.phase];
        // A waypoint motion ends at its last knot (earlier than written after a resume).
        let motion_end = match (&phase.motion, self.knots.last()) {
            (Motion::Waypoints { .. }, Some(k)) => k.t,
            _ => phase.motion.duration(),
        };
        let over = tm >= motion_end;
        match phase.until {
            Until::MotionEnd => over,
            Until::Duration { seconds } => over && tp >= seconds,
            Until::TargetReached {
                tolerance_m,
                tolerance_deg,
                timeout_s,
            } => {
                if !over {
                    return false;
                }
                let err_p = (Vector3::from(fb.ee_position) - self.target.p).norm();
                let err_q = quat(fb.ee_quaternion_wxyz)
                    .angle_to(&self.target.q)
                    .to_degrees();
                if err_p <= tolerance_m && err_q <= tolerance_deg {
                    true
                } else {
                    if tm - motion_end > timeout_s {
                        self.failed = Some(MissionFailure::TargetNotReached {
                            phase: self.phase,
                            error_m: err_p,
                            error_deg: err_q,
                        });
                    }
                    false
                }
            }
            Until::DoorAngle {
                tolerance_deg,
                timeout_s,
            } => {
                let target = match phase.motion {
                    Motion::DoorArc { angle_deg, .. } => angle_deg,
                    _ => return over,
                };
                let angle = self.door_angle.unwrap_or(0.0).to_degrees();
                if (angle - target).abs() <= tolerance_deg {
                    true
                } else {
                    if over && tm - motion_end > timeout_s {
                        self.failed = Some(MissionFailure::DoorAngleNotReached {
                            phase: self.phase,
                            angle_deg: angle,
                            target_deg: target,
                        });
                    }
                    false
                }
            }
            Until::DoorOpened {
                min_angle_deg,
                rate_tolerance_deg_s,
                timeout_s,
            } => {
                if !over {
                    return false;
                }
                let still = matches!(self.door_rate, Some(r) if r.to_degrees().abs() < rate_tolerance_deg_s);
                if !still && tm - motion_end <= timeout_s {
                    return false;
                }
                let angle = self.door_angle.unwrap_or(0.0).to_degrees();
                if angle >= min_angle_deg {
                    true
                } else {
                    self.failed = Some(MissionFailure::DoorAngleNotReached {
                        phase: self.phase,
                        angle_deg: angle,
                        target_deg: min_angle_deg,
                    });
                    false
                }
            }
        }
    }

    /// Keeps the door's rate over the last 0.1 s or more (from its angle, measured or
    /// estimated).
    fn track_door_rate(&mut self, t: f64) {
        let Some(a) = self.door_angle else {
            self.door_sample = None;
            self.door_rate = None;
            return;
        };
        match self.door_sample {
            Some((t0, a0)) if t - t0 >= 0.1 => {
                self.door_rate = Some((a - a0) / (t - t0));
                self.door_sample = Some((t, a));
            }
            Some(_) => {}
            None => self.door_sample = Some((t, a)),
        }
    }

    /// One tick at time `t` (seconds, monotonic). The first tick starts the
    /// mission from the measured end-effector pose. Advances at most one
    /// phase per tick. Non-finite feedback is not used: the target holds.
    pub fn tick(&mut self, t: f64, fb: &MissionFeedback) -> MissionOutput {
        let mut started = false;
        let usable = fb.is_finite() && t.is_finite();
        if !self.started && usable {
            self.started = true;
            self.target = Pose {
                p: Vector3::from(fb.ee_position),
                q: quat(fb.ee_quaternion_wxyz),
            };
            self.enter(0, t, fb);
            started = true;
        }
        if self.started && usable && !self.done && self.failed.is_none() {
            self.door_angle = fb
                .door_angle_rad
                .or_else(|| self.estimate_door_angle(&Vector3::from(fb.ee_position)));
            self.track_door_rate(t);
            let phase = &self.spec.phases[self.phase];
            let tp = t - self.phase_t0;
            let tm = (tp - phase.transition_s).max(0.0);
            self.evaluate(tm);
            if self.complete(tp, tm, fb) {
                if self.phase + 1 < self.spec.phases.len() {
                    self.enter(self.phase + 1, t, fb);
                    self.evaluate(0.0);
                    started = true;
                } else {
                    self.done = true;
                    self.twist = [0.0; 6];
                }
            }
        }
        let phase = &self.spec.phases[self.phase];
        let mut name = heapless::String::new();
        // Names are validated to fit.
        let _ = name.push_str(&phase.name);
        MissionOutput {
            phase_index: self.phase,
            phase_name: name,
            phase_started: started,
            mode: phase.mode,
            stage: phase
                .stage
                .unwrap_or_else(|| Stage::of_motion(&phase.motion)),
            transition_s: phase.transition_s,
            target_position: self.target.p.into(),
            target_quaternion_wxyz: wxyz(&self.target.q),
            target_twist: if self.failed.is_some() {
                [0.0; 6]
            } else {
                self.twist
            },
            gripper: self.gripper,
            door_angle_rad: self.door_angle,
            done: self.done,
            failed: self.failed,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_jerk_boundaries_and_derivative() {
        assert_eq!(min_jerk(0.0), (0.0, 0.0));
        assert_eq!(min_jerk(1.0), (1.0, 0.0));
        assert!((min_jerk(0.5).0 - 0.5).abs() < 1e-12);
        for i in 1..100 {
            let u = i as f64 / 100.0;
            let h = 1e-6;
            let fd = (min_jerk(u + h).0 - min_jerk(u - h).0) / (2.0 * h);
            assert!((fd - min_jerk(u).1).abs() < 1e-6);
        }
    }

    #[test]
    fn quintic_matches_boundaries_and_its_derivative() {
        let (p0, v0, p1, v1, h) = (0.3, -0.2, 1.1, 0.5, 2.0);
        let (a, va) = quintic(p0, v0, p1, v1, h, 0.0);
        let (b, vb) = quintic(p0, v0, p1, v1, h, h);
        assert!((a - p0).abs() < 1e-12 && (va - v0).abs() < 1e-12);
        assert!((b - p1).abs() < 1e-12 && (vb - v1).abs() < 1e-12);
        for i in 1..50 {
            let t = h * i as f64 / 50.0;
            let e = 1e-6;
            let fd = (quintic(p0, v0, p1, v1, h, t + e).0 - quintic(p0, v0, p1, v1, h, t - e).0)
                / (2.0 * e);
            assert!((fd - quintic(p0, v0, p1, v1, h, t).1).abs() < 1e-6);
        }
    }
}
