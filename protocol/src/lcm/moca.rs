//! The product's own LCM types (`protocol/lcm/moca/*.lcm`, package `moca`).
//! Joint order in 10-vectors: base x, y, yaw, then arm joints 1..7.

use super::codec::lcm_message;

/// Capacity of `moca.stop_command.reason` and `moca.event.reason` (bytes).
pub const REASON_CAPACITY: usize = 120;

/// `moca.wholebody_status`: the controller's state every tick (1 kHz,
/// `MOCA_STATUS`). Fixed size ([`WholebodyStatus::MAX_ENCODED_LEN`] bytes).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WholebodyStatus {
    /// Controller wall clock, microseconds since the Unix epoch.
    pub utime: i64,
    /// Mode in force (`MODE_*`); during a transition the mode being left.
    pub mode: i8,
    /// Transition source mode.
    pub mode_from: i8,
    /// Transition target mode.
    pub mode_to: i8,
    /// Sigmoid blend factor s in tau = (1 - s) tau_from + s tau_to, 0..1.
    pub blend: f64,
    /// Mission phase (`PHASE_*`).
    pub phase: i8,
    /// Generalized coordinates [x, y, yaw, q1..q7].
    pub q: [f64; 10],
    /// Generalized velocities.
    pub dq: [f64; 10],
    /// Base pose x, y (m), yaw (rad), world.
    pub base_pose: [f64; 3],
    /// Base twist vx, vy (m/s), wz (rad/s), world.
    pub base_twist: [f64; 3],
    /// End-effector position (m), world.
    pub ee_position: [f64; 3],
    /// End-effector orientation, quaternion w, x, y, z.
    pub ee_quaternion: [f64; 4],
    /// End-effector target position (m).
    pub ee_target_position: [f64; 3],
    /// End-effector target orientation, quaternion w, x, y, z.
    pub ee_target_quaternion: [f64; 4],
    /// Cartesian task wrench F_c (force N, torque Nm), world.
    pub f_c: [f64; 6],
    /// Task torque tau_task = J^T F_c (eq. 9).
    pub tau_task: [f64; 10],
    /// Nullspace torque tau_null = P^T tau_0 (eq. 9).
    pub tau_null: [f64; 10],
    /// Total torque before limiting.
    pub tau: [f64; 10],
    /// sigma_min / sigma_max of the arm's translational Jacobian (eq. 33).
    pub manipulability: f64,
    /// Joint-limit index omega(q_r) (eq. 34).
    pub joint_limit_index: f64,
    /// Wheel speed targets (rad/s), FL, FR, RL, RR.
    pub wheel_target: [f64; 4],
    /// Wheel speed actuals (rad/s), FL, FR, RL, RR.
    pub wheel_actual: [f64; 4],
    /// Measured period of this tick (us).
    pub period_us: i32,
    /// Compute time of this tick (us).
    pub compute_us: i32,
    /// Late ticks since start.
    pub late_ticks: i32,
    /// Bridge run state (`RUN_*`).
    pub run_state: i8,
    /// Fault bit mask (`FAULT_*`).
    pub fault_flags: i32,
    /// Limit-hit bit mask (`LIMIT_*`).
    pub limit_flags: i32,
    // Appended in issue 7: the members above keep their offsets.
    /// CAN bus load: fraction 0..1 of the bit rate used by the frames sent
    /// and received over the last second (worst-case stuffed lengths).
    pub can_bus_load: f64,
    /// CAN error frames since the start (bus-off included).
    pub can_error_frames: i32,
    /// Received frames with a known identifier but a wrong length or
    /// content, counted and dropped, since the start.
    pub can_rx_malformed: i32,
    /// Received frames the product does not use (unknown identifiers, extended
    /// or remote frames), counted and dropped, since the start.
    pub can_rx_unknown: i32,
    /// Age of each drive's last heartbeat (ms), FL, FR, RL, RR; -1: never seen.
    pub heartbeat_age_ms: [i32; 4],
    /// CiA 402 state of each drive (`DRIVE_*`), FL, FR, RL, RR.
    pub drive_state: [i8; 4],
    /// The arm's clock (PANDA_STATUS `robot_utime`, us) of the arm status this tick's
    /// command answered; 0 before the first.
    pub robot_utime: i64,
    /// Operator commands refused since the start.
    pub commands_refused: i32,
    /// Of them, refused by the gate (utime window, order, rate).
    pub commands_gated: i32,
    /// PANDA_STATUS messages refused since the start.
    pub status_refused: i32,
    // Appended in issue 15.
    /// The base's CAN controller state (`CAN_STATE_*`).
    pub can_bus_state: i8,
    /// Error frames since the start counted without a stop (warning / passive level, protocol
    /// errors, lost arbitration, no acknowledge, restarts).
    pub can_bus_warnings: i32,
    /// Each drive's last statusword (0x6041), FL, FR, RL, RR; 0 before the first. Bit 4
    /// ([`WholebodyStatus::STATUSWORD_VOLTAGE_ENABLED`]), bit 9
    /// ([`WholebodyStatus::STATUSWORD_REMOTE`]).
    pub drive_statusword: [i16; 4],
}

impl WholebodyStatus {
    /// Combined locomotion-manipulation (Table II).
    pub const MODE_CLM: i8 = 0;
    /// Locomotion (CLM with a higher nullspace gain).
    pub const MODE_LOCOMOTION: i8 = 1;
    /// Manipulation (base weighted 1000).
    pub const MODE_MANIPULATION: i8 = 2;
    /// Manipulation-prioritized locomotion-manipulation.
    pub const MODE_MLM: i8 = 3;
    /// No mission running.
    pub const PHASE_IDLE: i8 = 0;
    /// P1 -> P2: base drives forward.
    pub const PHASE_LOCOMOTION: i8 = 1;
    /// P2 -> P3: reach and grasp the handle.
    pub const PHASE_REACH_GRASP: i8 = 2;
    /// P3 -> P4: open the door.
    pub const PHASE_DOOR_OPENING: i8 = 3;
    /// Mission finished.
    pub const PHASE_DONE: i8 = 4;
    /// Operator commands, no mission.
    pub const PHASE_MANUAL: i8 = 5;
    /// Starting up.
    pub const RUN_STARTING: i8 = 0;
    /// Running.
    pub const RUN_RUNNING: i8 = 1;
    /// Stopped by a stop command.
    pub const RUN_STOPPED: i8 = 2;
    /// Stopped by a fault.
    pub const RUN_FAULT: i8 = 3;
    /// No fresh `PANDA_STATUS`.
    pub const FAULT_ARM_STALE: i32 = 1;
    /// Driver not in torque mode.
    pub const FAULT_ARM_MODE: i32 = 2;
    /// NaN / infinity in the arm status.
    pub const FAULT_ARM_NON_FINITE: i32 = 4;
    /// A drive left operation enabled.
    pub const FAULT_DRIVE_STATE: i32 = 8;
    /// A drive's heartbeat timed out.
    pub const FAULT_DRIVE_HEARTBEAT: i32 = 16;
    /// A drive sent EMCY.
    pub const FAULT_DRIVE_EMCY: i32 = 32;
    /// CAN bus-off / error passive.
    pub const FAULT_CAN_BUS: i32 = 64;
    /// Compute exceeded the period.
    pub const FAULT_OVERRUN: i32 = 128;
    /// Stop command / emergency stop.
    pub const FAULT_ESTOP: i32 = 256;
    /// The controller refused the state.
    pub const FAULT_CONTROLLER: i32 = 512;
    pub const FAULT_ARM_JOINT_LIMIT: i32 = 1024;
    pub const FAULT_ARM_CONFLICT: i32 = 2048;
    /// Arm torque limit clipped.
    pub const LIMIT_ARM_TORQUE: i32 = 1;
    /// Arm torque-rate limit clipped.
    pub const LIMIT_ARM_TORQUE_RATE: i32 = 2;
    /// Arm joint-position guard active.
    pub const LIMIT_ARM_JOINT_POSITION: i32 = 4;
    /// Arm joint-velocity guard active.
    pub const LIMIT_ARM_JOINT_VELOCITY: i32 = 8;
    /// Base velocity limit clipped.
    pub const LIMIT_BASE_VELOCITY: i32 = 16;
    /// Base acceleration limit clipped.
    pub const LIMIT_BASE_ACCELERATION: i32 = 32;
    /// Wheel speed limit clipped.
    pub const LIMIT_WHEEL_SPEED: i32 = 64;
    /// No statusword yet, or no base.
    pub const DRIVE_UNKNOWN: i8 = -1;
    /// CiA 402 "not ready to switch on".
    pub const DRIVE_NOT_READY_TO_SWITCH_ON: i8 = 0;
    /// CiA 402 "switch on disabled".
    pub const DRIVE_SWITCH_ON_DISABLED: i8 = 1;
    /// CiA 402 "ready to switch on".
    pub const DRIVE_READY_TO_SWITCH_ON: i8 = 2;
    /// CiA 402 "switched on".
    pub const DRIVE_SWITCHED_ON: i8 = 3;
    /// CiA 402 "operation enabled".
    pub const DRIVE_OPERATION_ENABLED: i8 = 4;
    /// CiA 402 "quick stop active".
    pub const DRIVE_QUICK_STOP_ACTIVE: i8 = 5;
    /// CiA 402 "fault reaction active".
    pub const DRIVE_FAULT_REACTION_ACTIVE: i8 = 6;
    /// CiA 402 "fault".
    pub const DRIVE_FAULT: i8 = 7;
    /// CAN error active: normal.
    pub const CAN_STATE_ACTIVE: i8 = 0;
    /// An error counter past the warning level (96).
    pub const CAN_STATE_WARNING: i8 = 1;
    /// Error passive (an error counter past 127).
    pub const CAN_STATE_PASSIVE: i8 = 2;
    /// Bus-off.
    pub const CAN_STATE_BUS_OFF: i8 = 3;
    /// The interface is down or gone.
    pub const CAN_STATE_DOWN: i8 = 4;
    /// Statusword bit 4: voltage enabled (the power stage has its supply).
    pub const STATUSWORD_VOLTAGE_ENABLED: i16 = 0x0010;
    /// Statusword bit 9: remote (the drive takes its controlword from the bus).
    pub const STATUSWORD_REMOTE: i16 = 0x0200;
}

lcm_message! {
    WholebodyStatus, "moca.wholebody_status";
    utime: scalar(i64),
    mode: scalar(i8),
    mode_from: scalar(i8),
    mode_to: scalar(i8),
    blend: scalar(f64),
    phase: scalar(i8),
    q: array(10),
    dq: array(10),
    base_pose: array(3),
    base_twist: array(3),
    ee_position: array(3),
    ee_quaternion: array(4),
    ee_target_position: array(3),
    ee_target_quaternion: array(4),
    f_c: array(6),
    tau_task: array(10),
    tau_null: array(10),
    tau: array(10),
    manipulability: scalar(f64),
    joint_limit_index: scalar(f64),
    wheel_target: array(4),
    wheel_actual: array(4),
    period_us: scalar(i32),
    compute_us: scalar(i32),
    late_ticks: scalar(i32),
    run_state: scalar(i8),
    fault_flags: scalar(i32),
    limit_flags: scalar(i32),
    can_bus_load: scalar(f64),
    can_error_frames: scalar(i32),
    can_rx_malformed: scalar(i32),
    can_rx_unknown: scalar(i32),
    heartbeat_age_ms: ints(i32, 4),
    drive_state: ints(i8, 4),
    robot_utime: scalar(i64),
    commands_refused: scalar(i32),
    commands_gated: scalar(i32),
    status_refused: scalar(i32),
    can_bus_state: scalar(i8),
    can_bus_warnings: scalar(i32),
    drive_statusword: ints(i16, 4),
}

/// `moca.mode_command`: switch the motion mode (`MOCA_MODE_CMD`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ModeCommand {
    /// Sender wall clock, microseconds since the Unix epoch.
    pub utime: i64,
    /// Target mode, a `WholebodyStatus::MODE_*`.
    pub mode: i8,
    /// Sigmoid transition duration (s), >= 0.
    pub transition_s: f64,
}

lcm_message! {
    ModeCommand, "moca.mode_command";
    utime: scalar(i64),
    mode: scalar(i8),
    transition_s: scalar(f64),
}

/// `moca.ee_target_command`: a new end-effector target (`MOCA_TARGET_CMD`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EeTargetCommand {
    /// Sender wall clock, microseconds since the Unix epoch.
    pub utime: i64,
    /// Target position (m), world.
    pub position: [f64; 3],
    /// Target orientation, quaternion w, x, y, z.
    pub quaternion: [f64; 4],
    /// Time to reach the target (s); 0 = step target.
    pub duration_s: f64,
}

lcm_message! {
    EeTargetCommand, "moca.ee_target_command";
    utime: scalar(i64),
    position: array(3),
    quaternion: array(4),
    duration_s: scalar(f64),
}

/// `moca.gripper_command`: grasp or release (`MOCA_GRIPPER_CMD`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GripperCommand {
    /// Sender wall clock, microseconds since the Unix epoch.
    pub utime: i64,
    /// `ACTION_RELEASE` or `ACTION_GRASP`.
    pub action: i8,
    /// Grasp: target width (m); release: width to open to.
    pub width: f64,
    /// Grasp force (N).
    pub force: f64,
}

impl GripperCommand {
    /// Open.
    pub const ACTION_RELEASE: i8 = 0;
    /// Close with `force`.
    pub const ACTION_GRASP: i8 = 1;
}

lcm_message! {
    GripperCommand, "moca.gripper_command";
    utime: scalar(i64),
    action: scalar(i8),
    width: scalar(f64),
    force: scalar(f64),
}

/// `moca.stop_command`: stop now, latched until a resume (`MOCA_STOP`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StopCommand {
    /// Sender wall clock, microseconds since the Unix epoch.
    pub utime: i64,
    /// Why, for the log.
    pub reason: heapless::String<REASON_CAPACITY>,
}

lcm_message! {
    StopCommand, "moca.stop_command";
    utime: scalar(i64),
    reason: string(120),
}

/// `moca.resume_command`: leave a latched stop (`MOCA_RESUME`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ResumeCommand {
    /// Sender wall clock, microseconds since the Unix epoch.
    pub utime: i64,
    /// `WholebodyStatus::FAULT_*` bits the sender acknowledges.
    pub acknowledge_faults: i32,
}

lcm_message! {
    ResumeCommand, "moca.resume_command";
    utime: scalar(i64),
    acknowledge_faults: scalar(i32),
}

/// `moca.event`: a fault or notable event with a reason (`MOCA_EVENT`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Event {
    /// Wall clock, microseconds since the Unix epoch.
    pub utime: i64,
    /// `SEVERITY_*`.
    pub severity: i8,
    /// A `WholebodyStatus::FAULT_*` bit for faults, 0 for information.
    pub code: i32,
    /// Human-readable reason.
    pub reason: heapless::String<REASON_CAPACITY>,
}

impl Event {
    /// Information.
    pub const SEVERITY_INFO: i8 = 0;
    /// Warning.
    pub const SEVERITY_WARNING: i8 = 1;
    /// Fault (the bridge stops).
    pub const SEVERITY_FAULT: i8 = 2;
}

lcm_message! {
    Event, "moca.event";
    utime: scalar(i64),
    severity: scalar(i8),
    code: scalar(i32),
    reason: string(120),
}

/// `moca.sim_ground_truth`: the simulator's ground truth (`MOCA_SIM_TRUTH`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SimGroundTruth {
    /// Simulation time, microseconds.
    pub utime: i64,
    /// Base pose x, y (m), yaw (rad), world.
    pub base_pose: [f64; 3],
    /// End-effector position (m), world.
    pub ee_position: [f64; 3],
    /// End-effector orientation, quaternion w, x, y, z.
    pub ee_quaternion: [f64; 4],
    /// Door hinge angle (rad), 0 = closed.
    pub door_angle: f64,
    /// Contact wrench on the end-effector (force N, torque Nm), world.
    pub contact_wrench: [f64; 6],
}

lcm_message! {
    SimGroundTruth, "moca.sim_ground_truth";
    utime: scalar(i64),
    base_pose: array(3),
    ee_position: array(3),
    ee_quaternion: array(4),
    door_angle: scalar(f64),
    contact_wrench: array(6),
}
