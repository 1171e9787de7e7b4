//! The one tick of the robot as pure logic, shared by `moca run` (which wraps
//! LCM and CAN I/O around it) and `moca demo` (which wraps the sim's world
//! around it), ros2_control style: the caller reads its inputs into a
//! [`TickInput`], calls [`Core::tick`] and writes the [`TickOutput`].
//!
//! One tick:
//! 1. safety: the arm status is checked (finite, robot mode), drive health and
//!    bus errors are reported, stop/resume requests are applied, and the
//!    [`Supervisor`] says whether the robot may be commanded;
//! 2. odometry: the last measured wheel velocities are integrated into the
//!    base pose (mecanum forward kinematics, SE(2) exponential);
//! 3. setpoint: live commands go to the [`Commander`], which asks the mission
//!    (or follows the live target) for this tick's mode, target and gripper;
//! 4. control: the [`Controller`] computes the arm torque and the base
//!    velocity reference (torque and torque-rate limited; base velocity and
//!    acceleration limited);
//! 5. output: on a fault (any stop cause) the arm gets the controlled stop on every
//!    status (`arm_active` stays true): joint damping from the last command within the
//!    torque-rate limit until it is still, then a joint impedance hold where it came to
//!    rest (`controller::stop`), until a resume, which ramps the Cartesian stiffness back
//!    from zero; the wheel targets are zero and `quick_stop` is set; wheel
//!    targets are due every `base_divider`-th tick; the gripper command is an
//!    edge; the telemetry sample is the `moca.wholebody_status` message.
//!
//! Everything is allocated in [`Core::new`]; `tick` never allocates and never
//! panics (tested with a counting allocator, `tests/core_alloc.rs`).

use controller::base::{base_to_world, base_twist, MecanumGeometry, Odometry};
use controller::controller::{
    ConfigError as ControllerConfigError, Controller, ControllerConfig, ControllerInput, Status,
};
use controller::kinematics::{update as model_update, Data};
use controller::limits::limit_arm_torque;
use controller::model::Model;
use controller::modes::Mode;
use controller::stop::{JointStop, StopGains};
use controller::wbc::{Vector10, Vector7};
use embedded_hal::digital::{InputPin, OutputPin};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3, Vector4, Vector6};
use protocol::lcm::moca::WholebodyStatus;

use crate::command::{Commander, LiveCommand, Setpoint};
use crate::drives::{Drives, PerWheel, N_DRIVES};
use crate::mission::{Gripper, Mission, MissionFailure, MissionFeedback};
use crate::safety::{Fault, FaultKind, SafetyConfig, Supervisor, Verdict};

/// Most live commands taken in one tick.
pub const MAX_COMMANDS: usize = 8;
/// Most events reported by one tick.
pub const MAX_EVENTS: usize = 8;

/// The deceleration (rad/s^2) the joint-limit guard assumes the controlled stop achieves:
/// measured 14 rad/s^2 on joint 2 from 0.85 rad/s in the sim with the stop's default damping
/// (bridge/tests/core_push.rs), taken lower.
pub const JOINT_STOP_DECEL: f64 = 10.0;

/// The arm's status as read this tick (from `drake.lcmt_panda_status`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    /// Joint angles q_r, rad.
    pub q: [f64; 7],
    /// Joint velocities dq_r, rad/s.
    pub dq: [f64; 7],
    /// External joint torques, Nm: the torque the environment applies to the arm, as the
    /// controller's `tau_ext` is defined. PANDA_STATUS carries the opposite sign (see
    /// [`ArmState::tau_ext_from_franka`], the one place it is turned).
    pub tau_ext: [f64; 7],
    /// The driver accepts torque commands in this state (libfranka's kIdle or kMove: the
    /// link that reads the driver's status decides; the tick only needs to know whether).
    pub accepts_torque: bool,
    /// The driver's robot mode as it reported it, for the fault's reason.
    pub robot_mode: i8,
    /// Timestamp of the status, µs (the driver's wall clock: drake's `utime`).
    pub utime: i64,
    /// The arm's own clock, µs (drake's `robot_utime`, libfranka's robot time): the control
    /// clock. The mission, the controller's integrators and the arm torque ramp advance by its
    /// steps, so a stalled or slowed arm (a lockstep sim) is followed, never outrun.
    pub robot_utime: i64,
}

impl ArmState {
    /// The environment's torque on the arm from PANDA_STATUS `joint_torque_external`.
    ///
    /// That field is libfranka's `tau_ext_hat_filtered` (drake-franka-driver copies it
    /// unchanged): the error between the measured and the model's expected joint torques, with
    /// libfranka's convention for the matching wrench `O_F_ext_hat_K`, "forces applied by the
    /// robot to the environment are positive" (protocols.md). The controller's
    /// `tau_ext` is the environment's torque on the arm, so F_ext = (J_r^T)^+ tau_ext is the
    /// push itself and the base admittance yields to it: negated here. Every source of arm
    /// states (the LCM link, the in-process demo) goes through this function.
    pub fn tau_ext_from_franka(tau_ext_hat_filtered: &[f64; 7]) -> [f64; 7] {
        tau_ext_hat_filtered.map(|t| -t)
    }
}

/// The base as read this tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseState {
    /// Wheel velocities FL, FR, RL, RR (rad/s, wheel frame, mirrored drives already
    /// corrected) when a fresh TPDO arrived this tick; the last ones are held otherwise.
    pub wheel_velocities: Option<PerWheel<f64>>,
    /// Wheel angles turned since the last reading (rad, FL, FR, RL, RR, mirrored drives
    /// corrected), from the encoders (0x6064), when fresh ones arrived this tick. Once any
    /// arrive, the odometry integrates these instead of velocity x dt.
    pub wheel_angle_deltas: Option<PerWheel<f64>>,
    /// An external pose estimate (x, y, yaw) that replaces the odometry this tick.
    pub pose_override: Option<[f64; 3]>,
}

/// One drive's health as the CANopen master sees it this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveHealth {
    /// CANopen node-id.
    pub node_id: u8,
    /// A heartbeat (or any TPDO proving the drive alive) arrived this tick.
    pub heartbeat: bool,
    /// The drive reports "operation enabled" (CiA 402 statusword).
    pub operation_enabled: bool,
    /// The last statusword.
    pub statusword: u16,
    /// An EMCY (error code, error register) arrived this tick.
    pub emcy: Option<(u16, u8)>,
    /// The drive sent a boot-up message this tick after it had been configured: it rebooted.
    pub rebooted: bool,
}

impl DriveHealth {
    /// A healthy, enabled drive that sent its heartbeat this tick.
    pub fn healthy(node_id: u8) -> Self {
        DriveHealth {
            node_id,
            heartbeat: true,
            operation_enabled: true,
            statusword: 0x0637,
            emcy: None,
            rebooted: false,
        }
    }
}

/// Everything read at the start of a tick.
#[derive(Debug, Clone, PartialEq)]
pub struct TickInput {
    /// The arm status, when one arrived this tick (none: the status watchdog runs).
    pub arm: Option<ArmState>,
    /// Base odometry input.
    pub base: BaseState,
    /// The drives.
    pub drives: [DriveHealth; N_DRIVES],
    /// A CAN bus fault this tick (bus-off, a controller problem, the interface down or gone:
    /// [`crate::can_errors`]); error frames that only count are not here.
    pub can_fault: Option<crate::can_errors::CanFault>,
    /// Live commands, already checked ([`LiveCommand::try_from`]).
    pub commands: heapless::Vec<LiveCommand, MAX_COMMANDS>,
    /// A stop was requested this tick, by whom.
    pub stop: Option<&'static str>,
    /// A resume was requested this tick, acknowledging these `WholebodyStatus::FAULT_*` bits
    /// ([`crate::safety::ACK_ALL`]: all); it acts only if they cover the latched fault.
    pub resume: Option<i32>,
    /// The arm link saw two publishers on the status channel.
    pub arm_status_conflict: bool,
    /// A measured door angle (rad), if a sensor gives one; else the mission estimates it.
    pub door_angle_rad: Option<f64>,
}

impl TickInput {
    /// No arm status, healthy drives `node_ids`, no command.
    pub fn new(node_ids: PerWheel<u8>) -> Self {
        TickInput {
            arm: None,
            base: BaseState::default(),
            drives: node_ids.map(DriveHealth::healthy),
            can_fault: None,
            commands: heapless::Vec::new(),
            stop: None,
            resume: None,
            arm_status_conflict: false,
            door_angle_rad: None,
        }
    }
}

/// Something the run loop should publish (MOCA_EVENT) and log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CoreEvent {
    /// A fault latched this tick; the robot is stopped until a resume.
    Fault(Fault),
    /// A resume succeeded.
    Resumed,
    /// A resume was refused, with the reason.
    ResumeRefused(crate::safety::ResumeError),
    /// The controller refused the state or failed (a stop cause: the stop path takes over).
    Controller(Status),
    /// Mission phase `index` started.
    PhaseStarted { index: usize, mode: Mode },
    /// The mission is complete.
    MissionDone,
    /// The mission failed (a completion condition timed out).
    MissionFailed(MissionFailure),
    /// A live command was refused by its bounds (workspace, step, state), with the reason.
    CommandRefused(crate::command::BoundsError),
    /// The arm's status stream came back after a silence longer than the status timeout
    /// (`gap_us`): drake-franka-driver exits after any reflex or exception and its supervisor
    /// restarts it. The stop stays latched until an explicit resume.
    ArmStatusReturned { gap_us: u64 },
}

/// Everything to write at the end of a tick.
#[derive(Debug, Clone, PartialEq)]
pub struct TickOutput {
    /// Arm torque command (Nm, no gravity), torque and torque-rate limited; the stop's on a fault.
    pub tau: [f64; 7],
    /// Send the torque command: on every accepted status once started, stopped or not (false
    /// without a status to answer, and before the start).
    pub arm_active: bool,
    /// Wheel velocity targets FL, FR, RL, RR (rad/s), limited; zero on a fault.
    pub wheel_targets: PerWheel<f64>,
    /// This is a base tick: send SYNC and the targets now.
    pub base_due: bool,
    /// Quick-stop the drives (a fault latched or persists).
    pub quick_stop: bool,
    /// The arm's stop holds the pose it came to rest in (the arm is still).
    pub arm_held: bool,
    /// The gripper command, on the tick the desired state changes.
    pub gripper: Option<Gripper>,
    /// The telemetry sample.
    pub telemetry: WholebodyStatus,
    /// Events of this tick (fault reasons, phase changes).
    pub events: heapless::Vec<CoreEvent, MAX_EVENTS>,
}

impl TickOutput {
    /// Nothing to send yet: zero torque (not sent), zero wheel targets, no event.
    fn idle(base_due: bool) -> TickOutput {
        TickOutput {
            tau: [0.0; 7],
            arm_active: false,
            wheel_targets: [0.0; N_DRIVES],
            base_due,
            quick_stop: false,
            arm_held: false,
            gripper: None,
            telemetry: WholebodyStatus::default(),
            events: heapless::Vec::new(),
        }
    }
}

/// Why a core cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// The controller configuration is invalid.
    #[error("controller configuration: {0:?}")]
    Controller(ControllerConfigError),
    /// `can.base_divider` is zero.
    #[error("can.base_divider must be at least 1")]
    BaseDivider,
}

/// Limit hits counted since the start (ticks with the flag set).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LimitCounts {
    pub arm_torque: u64,
    pub arm_torque_rate: u64,
    pub base_velocity: u64,
    pub base_acceleration: u64,
}

impl LimitCounts {
    /// Ticks on which any limit was hit.
    pub fn total(&self) -> u64 {
        self.arm_torque + self.arm_torque_rate + self.base_velocity + self.base_acceleration
    }
}

/// The tick's own parameters (the controller has its own, [`ControllerConfig`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoreParams {
    /// The base cycle (SYNC + wheel targets) runs every `base_divider`-th tick (>= 1).
    pub base_divider: u32,
    /// The wheel drives.
    pub drives: Drives,
    /// Watchdogs and the e-stop level.
    pub safety: SafetyConfig,
    /// The arm's controlled stop: damping, then the hold (`controller::stop`).
    pub stop: StopGains,
    /// A resume ramps the Cartesian stiffness from 0 to K over this time (s; 0: at once).
    pub resume_ramp_s: f64,
    /// A joint moving towards its limit within this of it is a stop cause (rad; 0: off).
    pub joint_limit_guard_rad: f64,
    /// Where a live target may go.
    pub targets: crate::command::TargetBounds,
}

fn quat(q: PerWheel<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]))
}

/// The arm's command period (FCI: 1 kHz), s.
pub const ARM_PERIOD_S: f64 = 1e-3;

/// The robot's tick (see the module documentation).
pub struct Core<E: InputPin, O: OutputPin> {
    model: Model,
    data: Data,
    controller: Controller,
    commander: Commander,
    safety: Supervisor<E, O>,
    mecanum: MecanumGeometry,
    base_divider: u64,
    ticks: u64,
    last_us: Option<u64>,
    /// The control clock: the arm's time (robot_utime steps) summed over accepted statuses, µs.
    arm_t_us: u64,
    last_robot_us: Option<i64>,
    /// Encoder deltas have arrived: the odometry no longer integrates velocity x dt.
    encoder_odometry: bool,
    /// The wheel targets of the last controller update (held between arm statuses).
    last_wheel_targets: PerWheel<f64>,
    /// The telemetry of the last controller update (the base of a tick without a status).
    last_tel: WholebodyStatus,
    odometry: Odometry,
    wheels: Vector4<f64>,
    arm: Option<ArmState>,
    prev_tau: Vector7,
    gripper: Option<Gripper>,
    transition: f64,
    limits: LimitCounts,
    mode: Mode,
    setpoint: Option<Setpoint>,
    done_announced: bool,
    failed_announced: bool,
    /// The arm's controlled stop.
    joint_stop: JointStop,
    /// The arm time (s) of the last resume: the Cartesian stiffness ramps from it.
    resumed_at: Option<f64>,
    resume_ramp_s: f64,
    joint_limit_guard_rad: f64,
    targets: crate::command::TargetBounds,
}

impl<E: InputPin, O: OutputPin> Core<E, O> {
    /// Build once: the model (built once from the URDF), the controller from `controller`, the mission (none: live commands lead), the
    /// supervisor on the e-stop input and enable output, the base at `base_pose`.
    pub fn new(
        params: &CoreParams,
        model: Model,
        controller: ControllerConfig,
        mission: Option<Mission>,
        estop: E,
        enable: O,
        base_pose: [f64; 3],
    ) -> Result<Self, CoreError> {
        if params.base_divider == 0 {
            return Err(CoreError::BaseDivider);
        }
        let controller_cfg = controller;
        let controller = Controller::new(&model, controller_cfg).map_err(CoreError::Controller)?;
        let safety = Supervisor::new(params.safety, estop, enable, &params.drives.node_ids);
        let mode: Mode = controller_cfg.initial_mode;
        Ok(Core {
            data: Data::new(&model),
            model,
            controller,
            commander: Commander::new(mission, mode),
            safety,
            mecanum: controller_cfg.mecanum,
            base_divider: params.base_divider as u64,
            ticks: 0,
            last_us: None,
            arm_t_us: 0,
            last_robot_us: None,
            encoder_odometry: false,
            last_wheel_targets: [0.0; N_DRIVES],
            last_tel: WholebodyStatus::default(),
            odometry: Odometry::new(base_pose.into()),
            wheels: Vector4::zeros(),
            arm: None,
            prev_tau: Vector7::zeros(),
            gripper: None,
            transition: 0.0,
            limits: LimitCounts::default(),
            mode,
            setpoint: None,
            done_announced: false,
            failed_announced: false,
            joint_stop: JointStop::new(params.stop),
            resumed_at: None,
            resume_ramp_s: params.resume_ramp_s,
            joint_limit_guard_rad: params.joint_limit_guard_rad,
            targets: params.targets,
        })
    }

    /// Arm the watchdogs and start commanding at `now_us` (after the drives are enabled).
    pub fn start(&mut self, now_us: u64) -> Result<(), crate::safety::ResumeError> {
        self.safety.start(now_us)
    }

    /// A refused start-up (a drive that failed its configuration, an active cause that
    /// refuses [`Self::start`]): the stop latched from idle, named by `by`, so that an arm
    /// already answered while starting gets the controlled stop on each status (joint damping,
    /// then the hold) instead of silence; the enable output stays low.
    pub fn refuse_start(&mut self, now_us: u64, by: &'static str) {
        self.safety
            .report(crate::safety::FaultKind::StopRequested { by }, now_us);
    }

    /// Whether a resume acknowledging `ack` (`WholebodyStatus::FAULT_*` bits) covers the
    /// latched fault (the tick checks it again when the resume arrives there).
    pub fn check_acknowledge(&self, ack: i32) -> Result<(), crate::safety::ResumeError> {
        match self.safety.fault() {
            None => Err(crate::safety::ResumeError::NotFaulted),
            Some(f) if ack & f.kind.code() == f.kind.code() => Ok(()),
            Some(f) => Err(crate::safety::ResumeError::NotAcknowledged {
                latched: f.kind.code(),
                acknowledged: ack,
            }),
        }
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The model data of the last tick (TCP pose, Jacobians).
    pub fn data(&self) -> &Data {
        &self.data
    }

    /// The controller.
    pub fn controller(&self) -> &Controller {
        &self.controller
    }

    /// The supervisor.
    pub fn safety(&self) -> &Supervisor<E, O> {
        &self.safety
    }

    /// Take the e-stop input and the enable output back (the tests check their mocks).
    pub fn into_pins(self) -> (E, O) {
        self.safety.release()
    }

    /// The base pose estimate (x, y, yaw).
    pub fn base_pose(&self) -> [f64; 3] {
        [
            self.odometry.pose.x,
            self.odometry.pose.y,
            self.odometry.pose.z,
        ]
    }

    /// Limit hits since the start.
    pub fn limit_counts(&self) -> LimitCounts {
        self.limits
    }

    /// The torque that answers a status before the core starts (the drives still booting):
    /// joint damping tau = -D dq with the stop's damping (by default the driver's own kd),
    /// within the arm's torque limits. Zeros would leave an arm that is moving, or pushed,
    /// coasting on FCI's gravity compensation alone.
    pub fn starting_torque(&self, arm: &ArmState) -> [f64; 7] {
        let d = &self.joint_stop.gains().damping;
        let lim = &self.controller.config().arm_limits.tau_max;
        let mut tau = [0.0; 7];
        for i in 0..7 {
            let t = -d[i] * arm.dq[i];
            tau[i] = if t.is_finite() {
                t.clamp(-lim[i], lim[i])
            } else {
                0.0
            };
        }
        tau
    }

    /// The setpoint of the last tick.
    pub fn setpoint(&self) -> Option<&Setpoint> {
        self.setpoint.as_ref()
    }

    /// Ticks run.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    fn q10(&self, arm: &ArmState) -> (Vector10, Vector10) {
        let mut q = Vector10::zeros();
        let mut dq = Vector10::zeros();
        q[0] = self.odometry.pose.x;
        q[1] = self.odometry.pose.y;
        q[2] = self.odometry.pose.z;
        let v = base_to_world(
            &base_twist(&self.mecanum, &self.wheels),
            self.odometry.pose.z,
        );
        dq[0] = v.x;
        dq[1] = v.y;
        dq[2] = v.z;
        for i in 0..7 {
            q[3 + i] = arm.q[i];
            dq[3 + i] = arm.dq[i];
        }
        (q, dq)
    }

    fn check_arm(&mut self, a: &ArmState, now_us: u64) -> bool {
        let ok = self.safety.check_finite("arm status q", &a.q, now_us)
            && self.safety.check_finite("arm status dq", &a.dq, now_us)
            && self
                .safety
                .check_finite("arm status tau_ext_hat_filtered", &a.tau_ext, now_us);
        if !ok {
            return false;
        }
        for i in 0..7 {
            // 0.1 rad beyond the URDF limits is a broken reading, not a pose.
            let (lo, hi) = (self.model.q_min[i] - 0.1, self.model.q_max[i] + 0.1);
            if a.q[i] < lo || a.q[i] > hi {
                let limit = if a.q[i] < lo { lo } else { hi };
                self.safety.report(
                    FaultKind::OutOfRange {
                        what: "arm status q",
                        value: a.q[i],
                        limit,
                    },
                    now_us,
                );
                return false;
            }
        }
        // The guard band: a joint moving towards its limit, this close to it, stops the robot
        // under control (the nullspace can carry a joint there, e.g. holding a pose in CLM:
        // issue 13). Moving away from it is allowed, so a resume can leave the band.
        // The band grows with the speed towards the limit by the distance the stop needs to
        // brake it (dq^2 / (2 JOINT_STOP_DECEL)).
        let g = self.joint_limit_guard_rad;
        if g > 0.0 {
            for i in 0..7 {
                let (lo, hi) = (self.model.q_min[i], self.model.q_max[i]);
                let band = g + a.dq[i] * a.dq[i] / (2.0 * JOINT_STOP_DECEL);
                let towards = if a.q[i] < lo + band && a.dq[i] < 0.0 {
                    Some(lo)
                } else if a.q[i] > hi - band && a.dq[i] > 0.0 {
                    Some(hi)
                } else {
                    None
                };
                if let Some(limit) = towards {
                    self.safety.report(
                        FaultKind::JointLimit {
                            joint: i as u8,
                            q: a.q[i],
                            limit,
                        },
                        now_us,
                    );
                    // The status itself is good: the stop answers it.
                    break;
                }
            }
        }
        if !a.accepts_torque {
            self.safety.report(
                FaultKind::ArmMode {
                    robot_mode: a.robot_mode,
                },
                now_us,
            );
            return false;
        }
        true
    }

    /// One tick at `now_us` (monotonic µs). See the module documentation: its numbered
    /// stages are the calls below, in order.
    pub fn tick(&mut self, input: &TickInput, now_us: u64) -> TickOutput {
        self.tick_reusing(input, now_us, None)
    }

    /// [`Core::tick`], with `arm_model` a model workspace of the same arm updated at the
    /// state the arm status reports (an in-process simulator's, `sim::world::World::data`):
    /// when its arm angles and rates are the status's, bit for bit, the controller copies the
    /// arm's part of the model update from it rather than computing it again
    /// ([`Controller::update_reusing`]); the output is the same, bit for bit, as
    /// [`Core::tick`]'s.
    pub fn tick_reusing(
        &mut self,
        input: &TickInput,
        now_us: u64,
        arm_model: Option<&Data>,
    ) -> TickOutput {
        let mut events: heapless::Vec<CoreEvent, MAX_EVENTS> = heapless::Vec::new();
        let (dt, base_due) = self.advance_loop_clock(now_us);

        // 1. Safety: read what arrived.
        let fresh = self.read_arm(input, now_us, &mut events);
        let arm_dt = self.advance_arm_clock(fresh);
        let t = self.arm_t_us as f64 * 1e-6;
        // The controller's step (integrators and the torque rate limit): at most one FCI
        // period. After missed statuses the arm's clock jumps, but the arm still holds the last
        // command (or zero): the next command may change by one period's rate, no more.
        let ctrl_dt = arm_dt.min(ARM_PERIOD_S);
        self.read_base_health(input, now_us);
        self.apply_requests(input, now_us, &mut events);
        let verdict = self.safety.check(now_us);
        if let Verdict::Stop { fault, new: true } = verdict {
            let _ = events.push(CoreEvent::Fault(fault));
            self.joint_stop.restart();
        }

        // 2. Odometry.
        self.update_odometry(input, arm_dt);

        // 3. + 4. Setpoint and control, or 5. the stop path.
        let mut out = TickOutput::idle(base_due);
        let mut tel = self.telemetry_header(input, now_us, dt);
        let run = matches!(verdict, Verdict::Run) && self.arm.is_some();
        match (run, fresh, self.arm) {
            (true, false, _) => self.hold_between_statuses(&mut out, &mut tel),
            (true, true, Some(arm)) => {
                let ctx = ControlClock {
                    t,
                    ctrl_dt,
                    arm_model,
                };
                self.control(input, &arm, ctx, &mut out, &mut tel, &mut events)
            }
            _ => self.stop(verdict, fresh, ctrl_dt, &mut out, &mut tel),
        }

        self.state_telemetry(&mut tel, &out);
        if run && fresh {
            self.last_tel = tel.clone();
        }
        out.telemetry = tel;
        out.events = events;
        out
    }

    /// The loop's clock: this tick's period `dt` (s, 1 ms on the first tick, at most 10 ms)
    /// and whether this is a base tick.
    #[allow(clippy::manual_is_multiple_of)] // is_multiple_of needs Rust 1.87; the MSRV is 1.80
    fn advance_loop_clock(&mut self, now_us: u64) -> (f64, bool) {
        let dt = match self.last_us {
            Some(l) if now_us > l => ((now_us - l) as f64 * 1e-6).min(0.01),
            _ => 1e-3,
        };
        self.last_us = Some(now_us);
        let base_due = self.ticks % self.base_divider == 0;
        self.ticks = self.ticks.wrapping_add(1);
        (dt, base_due)
    }

    /// Stage 1a: the arm status, if one arrived, checked. `true` (fresh): an accepted status
    /// arrived this tick. Only then do the mission, the controller and the torque ramp
    /// advance, by the arm's own time step (libfranka's callback runs once per robot state,
    /// with the robot's period).
    fn read_arm(
        &mut self,
        input: &TickInput,
        now_us: u64,
        events: &mut heapless::Vec<CoreEvent, MAX_EVENTS>,
    ) -> bool {
        if let Some(a) = &input.arm {
            if let Some(gap_us) = self.safety.on_status(now_us) {
                if !matches!(self.safety.state(), crate::safety::State::Idle) {
                    let _ = events.push(CoreEvent::ArmStatusReturned { gap_us });
                }
            }
            if self.check_arm(a, now_us) {
                self.arm = Some(*a);
                return true;
            }
        }
        false
    }

    /// Stage 1b: the control clock advances by the arm's time step on a fresh status (s;
    /// 0 otherwise).
    fn advance_arm_clock(&mut self, fresh: bool) -> f64 {
        match (fresh, self.arm) {
            (true, Some(a)) => {
                let step = match self.last_robot_us {
                    Some(l) if a.robot_utime > l => ((a.robot_utime - l) as f64 * 1e-6).min(0.01),
                    // The first status, or an arm clock that did not advance: one nominal tick.
                    _ => 1e-3,
                };
                self.last_robot_us = Some(a.robot_utime);
                self.arm_t_us = self.arm_t_us.saturating_add((step * 1e6).round() as u64);
                step
            }
            _ => 0.0,
        }
    }

    /// Stage 1c: the drives' heartbeats, EMCYs and states and the bus errors, reported to the
    /// supervisor.
    fn read_base_health(&mut self, input: &TickInput, now_us: u64) {
        let running = matches!(self.safety.state(), crate::safety::State::Running);
        for d in &input.drives {
            if d.heartbeat {
                self.safety.on_heartbeat(d.node_id, now_us);
            }
            // Before "left operation enabled": a reboot is why it left, and the cause to name.
            if d.rebooted {
                self.safety
                    .report(FaultKind::DriveRebooted { node_id: d.node_id }, now_us);
            }
            if let Some((error_code, error_register)) = d.emcy {
                self.safety.report(
                    FaultKind::Emcy {
                        node_id: d.node_id,
                        error_code,
                        error_register,
                    },
                    now_us,
                );
            }
            if running && !d.operation_enabled {
                self.safety.report(
                    FaultKind::DriveNotEnabled {
                        node_id: d.node_id,
                        statusword: d.statusword,
                    },
                    now_us,
                );
            }
        }
        if let Some(k) = input.can_fault {
            self.safety.report(FaultKind::CanBus(k), now_us);
        }
    }

    /// Stage 1d: a stop request latches a fault; a resume request clears one when the
    /// supervisor allows it.
    fn apply_requests(
        &mut self,
        input: &TickInput,
        now_us: u64,
        events: &mut heapless::Vec<CoreEvent, MAX_EVENTS>,
    ) {
        if let Some(by) = input.stop {
            self.safety.report(FaultKind::StopRequested { by }, now_us);
        }
        if input.arm_status_conflict {
            self.safety.report(FaultKind::ArmStatusConflict, now_us);
        }
        if let (Some(ack), Some(_)) = (input.resume, self.safety.fault()) {
            let resumed = self
                .check_acknowledge(ack)
                .and_then(|()| self.safety.resume(now_us));
            match resumed {
                Ok(()) => {
                    let _ = events.push(CoreEvent::Resumed);
                    // While stopped the arm was held (the stop torque was commanded on every
                    // status) and the base stood: the torque-rate limit ramps from the hold's
                    // torque, the admittance restarts at rest, the Cartesian stiffness ramps
                    // from zero.
                    self.controller.reset_from(self.mode, &self.prev_tau);
                    self.resumed_at = Some(self.arm_t_us as f64 * 1e-6);
                    self.last_wheel_targets = [0.0; N_DRIVES];
                    // Resume where the robot is, not where the mission was: the mission's
                    // current phase again from the measured pose, or (no mission, or a live
                    // command took over) a hold of the measured pose.
                    if self.arm.is_some() {
                        let fb = self.feedback(input);
                        let t = self.arm_t_us as f64 * 1e-6;
                        self.commander.resume_here(t, &fb);
                    }
                }
                Err(e) => {
                    let _ = events.push(CoreEvent::ResumeRefused(e));
                }
            }
        }
    }

    /// Stage 2: the base pose from the wheels (encoder deltas when the drives send them,
    /// velocity x the arm's step otherwise), or an external estimate.
    fn update_odometry(&mut self, input: &TickInput, arm_dt: f64) {
        if let Some(w) = input.base.wheel_velocities {
            if w.iter().all(|x| x.is_finite()) {
                self.wheels = Vector4::from(w);
            }
        }
        if let Some(d) = input.base.wheel_angle_deltas {
            if d.iter().all(|x| x.is_finite()) {
                self.encoder_odometry = true;
                // Forward kinematics is linear in the wheel rates: the angles turned give the
                // twist integrated over the interval, whatever its length.
                self.odometry
                    .integrate_wheels(&self.mecanum, &Vector4::from(d), 1.0);
            }
        }
        match input.base.pose_override {
            Some(p) if p.iter().all(|x| x.is_finite()) => self.odometry.pose = p.into(),
            // Without encoders (the in-process demo): velocity x the arm's time step, the
            // clock the world (or the robot) moved by.
            _ if !self.encoder_odometry => {
                self.odometry
                    .integrate_wheels(&self.mecanum, &self.wheels, arm_dt)
            }
            _ => {}
        }
    }

    /// The telemetry sample's clocks (and no bus: `moca run` fills the bus members in; the
    /// demo reports load 0, ages -1).
    fn telemetry_header(&self, input: &TickInput, now_us: u64, dt: f64) -> WholebodyStatus {
        let mut tel = WholebodyStatus {
            utime: input.arm.map_or(now_us as i64, |a| a.utime),
            robot_utime: self.arm.map_or(0, |a| a.robot_utime),
            period_us: (dt * 1e6) as i32,
            ..WholebodyStatus::default()
        };
        crate::bus_stats::no_bus(&mut tel);
        tel
    }

    /// Running, but no new arm status this tick: nothing for the arm (the run loop answers
    /// statuses only), the base keeps the last targets, the mission waits.
    fn hold_between_statuses(&self, out: &mut TickOutput, tel: &mut WholebodyStatus) {
        out.tau = self.prev_tau.into();
        out.wheel_targets = self.last_wheel_targets;
        *tel = WholebodyStatus {
            period_us: tel.period_us,
            ..self.last_tel.clone()
        };
    }

    /// Stages 3 and 4 on a fresh status: the setpoint (live commands, the mission), then the
    /// controller, its limits and the outputs.
    #[allow(clippy::too_many_arguments)] // the tick's stage: inputs, clocks and its outputs
    fn control(
        &mut self,
        input: &TickInput,
        arm: &ArmState,
        ctx: ControlClock<'_>,
        out: &mut TickOutput,
        tel: &mut WholebodyStatus,
        events: &mut heapless::Vec<CoreEvent, MAX_EVENTS>,
    ) {
        let ControlClock {
            t,
            ctrl_dt,
            arm_model,
        } = ctx;
        let (q, dq) = self.q10(arm);
        if self.ticks == 1 || self.setpoint.is_none() {
            // First tick: the mission starts from the measured pose.
            model_update(&self.model, &mut self.data, &q, &dq);
        }
        let sp = self.setpoint_of(input, t, events);
        let target = Isometry3::from_parts(
            Translation3::from(Vector3::from(sp.target_position)),
            quat(sp.target_quaternion_wxyz),
        );
        let mut ci = ControllerInput::new(q, target, sp.mode);
        ci.dq = dq;
        ci.tau_ext = Vector7::from(arm.tau_ext);
        ci.target_twist = Vector6::from(sp.target_twist);
        ci.transition_time = self.transition;
        ci.stiffness_scale = self.stiffness_scale(t);
        let co =
            self.controller
                .update_reusing(&self.model, &mut self.data, &ci, ctrl_dt, arm_model);
        if co.status != Status::Ok {
            let _ = events.push(CoreEvent::Controller(co.status));
            tel.fault_flags |= WholebodyStatus::FAULT_CONTROLLER;
            // A controller that cannot compute a command is a stop cause: from the next
            // status on, the stop path commands the arm.
            let now_us = self.last_us.unwrap_or(0);
            self.safety
                .report(FaultKind::Controller { status: co.status }, now_us);
        }
        self.count_limits(&co.telemetry.limits, tel);
        self.prev_tau = co.tau_arm;
        out.tau = co.tau_arm.into();
        out.arm_active = true;
        for i in 0..N_DRIVES {
            let w = co.wheel_speeds[i];
            out.wheel_targets[i] = if w.is_finite() { w } else { 0.0 };
        }
        self.last_wheel_targets = out.wheel_targets;
        if self.gripper != Some(sp.gripper) {
            // The initial state is not an edge unless it differs from open.
            if self.gripper.is_some() || sp.gripper != Gripper::Open {
                out.gripper = Some(sp.gripper);
            }
            self.gripper = Some(sp.gripper);
        }
        control_telemetry(&co.telemetry, &sp, tel);
        self.mode = sp.mode;
        self.setpoint = Some(sp);
    }

    /// Stage 3: live commands to the commander, this tick's setpoint from it, and the events
    /// it raises (a new phase, the mission done or failed).
    fn setpoint_of(
        &mut self,
        input: &TickInput,
        t: f64,
        events: &mut heapless::Vec<CoreEvent, MAX_EVENTS>,
    ) -> Setpoint {
        for c in &input.commands {
            match self.admit(c) {
                Ok(()) => self.commander.command(*c, t),
                Err(why) => {
                    let _ = events.push(CoreEvent::CommandRefused(why));
                }
            }
        }
        let fb = self.feedback(input);
        let sp = self.commander.tick(t, &fb);
        if let Some(tr) = sp.mode_switch {
            self.transition = tr;
        }
        if let Some(i) = sp.phase_index {
            let new_phase = self.setpoint.as_ref().and_then(|p| p.phase_index) != Some(i);
            if new_phase {
                let _ = events.push(CoreEvent::PhaseStarted {
                    index: i,
                    mode: sp.mode,
                });
            }
        }
        if sp.mission_done && !self.done_announced {
            self.done_announced = true;
            let _ = events.push(CoreEvent::MissionDone);
        }
        if let (Some(f), false) = (sp.mission_failed, self.failed_announced) {
            self.failed_announced = true;
            let _ = events.push(CoreEvent::MissionFailed(f));
        }
        sp
    }

    /// The limit hits of this update: counted, and flagged in the telemetry.
    fn count_limits(&mut self, l: &controller::limits::LimitFlags, tel: &mut WholebodyStatus) {
        self.limits.arm_torque += l.arm_torque as u64;
        self.limits.arm_torque_rate += l.arm_torque_rate as u64;
        self.limits.base_velocity += l.base_velocity as u64;
        self.limits.base_acceleration += l.base_acceleration as u64;
        let flag = |on: bool, bit: i32| if on { bit } else { 0 };
        tel.limit_flags = flag(l.arm_torque, WholebodyStatus::LIMIT_ARM_TORQUE)
            | flag(l.arm_torque_rate, WholebodyStatus::LIMIT_ARM_TORQUE_RATE)
            | flag(l.base_velocity, WholebodyStatus::LIMIT_BASE_VELOCITY)
            | flag(
                l.base_acceleration,
                WholebodyStatus::LIMIT_BASE_ACCELERATION,
            );
    }

    /// Stage 5, the stop path. Stopped (a latched fault or stop request) the arm gets the
    /// controlled stop on every status: joint damping until it is still, then the hold
    /// (`controller::stop`), ramped from the last command within the torque-rate limit. It is
    /// commanded, never left to the driver's expiry. Before the start the torque ramps to zero
    /// and nothing is sent. The base stops (quick stop on a fault).
    fn stop(
        &mut self,
        verdict: Verdict,
        fresh: bool,
        ctrl_dt: f64,
        out: &mut TickOutput,
        tel: &mut WholebodyStatus,
    ) {
        let limits = self.controller.config().arm_limits;
        let stopped = matches!(verdict, Verdict::Stop { .. });
        let desired = match (stopped, fresh, self.arm) {
            (true, true, Some(a)) => {
                out.arm_active = true;
                self.joint_stop
                    .torque(&Vector7::from(a.q), &Vector7::from(a.dq), ctrl_dt)
            }
            (true, _, _) => self.prev_tau,
            _ => Vector7::zeros(),
        };
        // One ramp step per arm status (the only ticks whose torque is sent).
        let (tau, _, _) = limit_arm_torque(&self.prev_tau, &desired, &limits, ctrl_dt);
        self.prev_tau = tau;
        self.last_wheel_targets = [0.0; N_DRIVES];
        out.tau = tau.into();
        out.arm_held = stopped && self.joint_stop.is_holding();
        match verdict {
            Verdict::Stop { fault, .. } => {
                out.quick_stop = true;
                tel.fault_flags |= fault.kind.code();
                tel.run_state = match fault.kind {
                    FaultKind::StopRequested { .. } => WholebodyStatus::RUN_STOPPED,
                    _ => WholebodyStatus::RUN_FAULT,
                };
            }
            _ => tel.run_state = WholebodyStatus::RUN_STARTING,
        }
        // The model follows the arm's statuses, not the loop's idle ticks.
        if let (true, Some(a)) = (fresh, self.arm) {
            let (q, dq) = self.q10(&a);
            model_update(&self.model, &mut self.data, &q, &dq);
        }
        tel.mode = self.mode.code();
        tel.mode_from = tel.mode;
        tel.mode_to = tel.mode;
        tel.blend = 0.0;
        // The phase stopped in (DONE after the mission), IDLE before any.
        tel.phase = self
            .setpoint
            .as_ref()
            .map_or(WholebodyStatus::PHASE_IDLE, |sp| sp.phase_code);
    }

    /// The Cartesian stiffness scale at arm time `t`: ramping from 0 to 1 over
    /// `resume_ramp_s` after a resume, 1 otherwise.
    fn stiffness_scale(&self, t: f64) -> f64 {
        match self.resumed_at {
            Some(t0) if self.resume_ramp_s > 0.0 => ((t - t0) / self.resume_ramp_s).clamp(0.0, 1.0),
            _ => 1.0,
        }
    }

    /// The telemetry's state members: joints, base, hand, wheels.
    fn state_telemetry(&self, tel: &mut WholebodyStatus, out: &TickOutput) {
        let (q, dq) = match self.arm {
            Some(a) => self.q10(&a),
            None => (Vector10::zeros(), Vector10::zeros()),
        };
        for i in 0..10 {
            tel.q[i] = q[i];
            tel.dq[i] = dq[i];
        }
        tel.base_pose = self.base_pose();
        tel.base_twist = [dq[0], dq[1], dq[2]];
        let p = self.data.ee_pose.translation.vector;
        tel.ee_position = [p.x, p.y, p.z];
        let r = self.data.ee_pose.rotation;
        tel.ee_quaternion = [r.w, r.i, r.j, r.k];
        tel.wheel_target = out.wheel_targets;
        tel.wheel_actual = self.wheels.into();
    }

    /// A live command's bounds: a target inside the workspace box around the base and within
    /// a step of the current target; a mode change not during a transition.
    fn admit(&self, c: &LiveCommand) -> Result<(), crate::command::BoundsError> {
        match c {
            LiveCommand::Target { position, .. } => self.targets.check(
                position,
                &self.base_pose(),
                &self.commander.current_target(),
            ),
            LiveCommand::Mode { .. } => {
                let b = self.controller.blend();
                if b.from != b.to && b.s() < 1.0 {
                    Err(crate::command::BoundsError::InTransition { blend: b.s() })
                } else {
                    Ok(())
                }
            }
            LiveCommand::Gripper(_) => Ok(()),
        }
    }

    fn feedback(&self, input: &TickInput) -> MissionFeedback {
        let p = self.data.ee_pose.translation.vector;
        let r = self.data.ee_pose.rotation;
        MissionFeedback {
            ee_position: [p.x, p.y, p.z],
            ee_quaternion_wxyz: [r.w, r.i, r.j, r.k],
            base_pose: self.base_pose(),
            door_angle_rad: input.door_angle_rad,
        }
    }
}

/// The telemetry of a controller update: mode and blend, phase, target, wrench, torques and
/// the nullspace indices.
fn control_telemetry(
    tm: &controller::controller::Telemetry,
    sp: &Setpoint,
    tel: &mut WholebodyStatus,
) {
    tel.mode = tm.mode_from.code();
    tel.mode_from = tm.mode_from.code();
    tel.mode_to = tm.mode_to.code();
    if tm.blend >= 1.0 {
        tel.mode = tel.mode_to;
    }
    // wholebody_status.lcm: mode_from = mode_to and blend = 0 when no transition runs
    // (the controller reports a finished blend as 1).
    tel.blend = if tel.mode_from == tel.mode_to {
        0.0
    } else {
        tm.blend
    };
    tel.phase = sp.phase_code;
    tel.ee_target_position = sp.target_position;
    tel.ee_target_quaternion = sp.target_quaternion_wxyz;
    for i in 0..6 {
        tel.f_c[i] = tm.f_c[i];
    }
    for i in 0..10 {
        tel.tau_task[i] = tm.tau_task[i];
        tel.tau_null[i] = tm.tau_null[i];
        tel.tau[i] = tm.tau[i];
    }
    tel.manipulability = tm.manipulability;
    tel.joint_limit_index = tm.joint_limit_index;
    tel.run_state = WholebodyStatus::RUN_RUNNING;
}

/// The control stage's clocks (mission time t, the controller's step) and the optional
/// arm model to reuse ([`Core::tick_reusing`]).
#[derive(Clone, Copy)]
struct ControlClock<'a> {
    t: f64,
    ctrl_dt: f64,
    arm_model: Option<&'a Data>,
}
