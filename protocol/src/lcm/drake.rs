//! Drake's Panda messages (`protocol/lcm/drake/*.lcm`), wire-compatible
//! with drake-franka-driver.

use super::codec::{lcm_message, Prim};
use super::DecodeError;
use heapless::Vec;

/// Joint capacity of the Drake arrays (a Panda has 7 joints).
pub const MAX_JOINTS: usize = 7;

/// `drake.lcmt_panda_status`: the arm's state, 1 kHz on `PANDA_STATUS`.
/// Every array has `num_joints` elements on the wire; here each is a
/// `Vec` of capacity 7 and `encode` refuses arrays of different lengths.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PandaStatus {
    /// Driver wall clock, microseconds since the Unix epoch.
    pub utime: i64,
    /// libfranka `q` (rad).
    pub joint_position: Vec<f64, MAX_JOINTS>,
    /// `q_d` (rad).
    pub joint_position_desired: Vec<f64, MAX_JOINTS>,
    /// `dq` (rad/s).
    pub joint_velocity: Vec<f64, MAX_JOINTS>,
    /// `dq_d` (rad/s).
    pub joint_velocity_desired: Vec<f64, MAX_JOINTS>,
    /// `ddq_d` (rad/s^2).
    pub joint_acceleration_desired: Vec<f64, MAX_JOINTS>,
    /// `tau_J`, measured (Nm).
    pub joint_torque: Vec<f64, MAX_JOINTS>,
    /// `tau_J_d`, commanded without gravity (Nm).
    pub joint_torque_desired: Vec<f64, MAX_JOINTS>,
    /// `tau_ext_hat_filtered` (Nm).
    pub joint_torque_external: Vec<f64, MAX_JOINTS>,
    /// Fraction of commands that arrived in time, 0..1.
    pub control_command_success_rate: f64,
    /// libfranka robot mode, one of the `K_*` constants.
    pub robot_mode: i8,
    /// libfranka `time` in microseconds.
    pub robot_utime: i64,
    /// Bit mask of `CONTROL_MODE_*`.
    pub control_mode: i8,
}

impl PandaStatus {
    /// `kOther`
    pub const K_OTHER: i8 = 0;
    /// `kIdle`
    pub const K_IDLE: i8 = 1;
    /// `kMove`
    pub const K_MOVE: i8 = 2;
    /// `kGuiding`
    pub const K_GUIDING: i8 = 3;
    /// `kReflex`
    pub const K_REFLEX: i8 = 4;
    /// `kUserStopped`
    pub const K_USER_STOPPED: i8 = 5;
    /// `kAutomaticErrorRecovery`
    pub const K_AUTOMATIC_ERROR_RECOVERY: i8 = 6;
    /// `CONTROL_MODE_POSITION` bit.
    pub const CONTROL_MODE_POSITION: i8 = 1;
    /// `CONTROL_MODE_VELOCITY` bit.
    pub const CONTROL_MODE_VELOCITY: i8 = 2;
    /// `CONTROL_MODE_TORQUE` bit.
    pub const CONTROL_MODE_TORQUE: i8 = 4;
}

lcm_message! {
    PandaStatus, "drake.lcmt_panda_status";
    utime: scalar(i64),
    num_joints: count(joint_position, 7),
    joint_position: var(num_joints, 7),
    joint_position_desired: var(num_joints, 7),
    joint_velocity: var(num_joints, 7),
    joint_velocity_desired: var(num_joints, 7),
    joint_acceleration_desired: var(num_joints, 7),
    joint_torque: var(num_joints, 7),
    joint_torque_desired: var(num_joints, 7),
    joint_torque_external: var(num_joints, 7),
    control_command_success_rate: scalar(f64),
    robot_mode: scalar(i8),
    robot_utime: scalar(i64),
    control_mode: scalar(i8),
}

/// `drake.lcmt_panda_command`: the command to the arm on `PANDA_COMMAND`.
/// Each array has its own count on the wire (its `Vec` length); in torque
/// mode only `joint_torque` has 7 elements, see [`PandaCommand::torque`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PandaCommand {
    /// Wall clock, microseconds since the Unix epoch (the driver drops
    /// commands older than its `expire_sec`).
    pub utime: i64,
    /// Commanded positions (rad), `CONTROL_MODE_POSITION`.
    pub joint_position: Vec<f64, MAX_JOINTS>,
    /// Commanded velocities (rad/s), `CONTROL_MODE_VELOCITY`.
    pub joint_velocity: Vec<f64, MAX_JOINTS>,
    /// Commanded torques (Nm, gravity excluded), `CONTROL_MODE_TORQUE`.
    pub joint_torque: Vec<f64, MAX_JOINTS>,
    /// The `control_mode` mask the sender expects the driver to run.
    pub control_mode_expected: i8,
}

impl PandaCommand {
    /// A torque-mode command: 7 torques, no positions or velocities,
    /// `control_mode_expected = CONTROL_MODE_TORQUE`.
    pub fn torque(utime: i64, tau: &[f64; MAX_JOINTS]) -> Self {
        let mut joint_torque = Vec::new();
        // Cannot fail: 7 elements into capacity 7.
        let _ = joint_torque.extend_from_slice(tau);
        PandaCommand {
            utime,
            joint_position: Vec::new(),
            joint_velocity: Vec::new(),
            joint_torque,
            control_mode_expected: PandaStatus::CONTROL_MODE_TORQUE,
        }
    }
}

lcm_message! {
    PandaCommand, "drake.lcmt_panda_command";
    utime: scalar(i64),
    num_joint_position: count(joint_position, 7),
    joint_position: var(num_joint_position, 7),
    num_joint_velocity: count(joint_velocity, 7),
    joint_velocity: var(num_joint_velocity, 7),
    num_joint_torque: count(joint_torque, 7),
    joint_torque: var(num_joint_torque, 7),
    control_mode_expected: scalar(i8),
}

/// A zero-copy view of an encoded `drake.lcmt_panda_status` (smoltcp
/// style): [`PandaStatusView::new_checked`] validates once, exactly as
/// [`PandaStatus::decode`] does (fingerprint, count, length, finite
/// doubles), then the accessors read the big-endian bytes in place.
#[derive(Clone, Copy, Debug)]
pub struct PandaStatusView<'a> {
    bytes: &'a [u8],
    n: usize,
}

/// A view of one `double[num_joints]` array inside a message.
#[derive(Clone, Copy, Debug)]
pub struct F64Array<'a> {
    bytes: &'a [u8],
}

impl<'a> F64Array<'a> {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.bytes.len() / 8
    }
    /// `true` when empty.
    pub fn is_empty(&self) -> bool {
        self.bytes.is_empty()
    }
    /// Element `i`, or `None` past the end.
    pub fn get(&self, i: usize) -> Option<f64> {
        let b = self.bytes.get(i * 8..i * 8 + 8)?;
        f64::get(b).ok()
    }
    /// The elements in order.
    pub fn iter(&self) -> impl Iterator<Item = f64> + 'a {
        self.bytes
            .chunks_exact(8)
            .map(|b| f64::get(b).unwrap_or(0.0))
    }
    /// Copies the elements into `out` (up to the shorter length); returns
    /// how many were copied.
    pub fn copy_to(&self, out: &mut [f64]) -> usize {
        let mut k = 0;
        for (o, v) in out.iter_mut().zip(self.iter()) {
            *o = v;
            k += 1;
        }
        k
    }
}

const HEAD: usize = 8 + 8 + 4; // fingerprint, utime, num_joints
const TAIL: usize = 8 + 1 + 8 + 1; // success rate, robot_mode, robot_utime, control_mode

impl<'a> PandaStatusView<'a> {
    /// Validates `bytes` as one whole `lcmt_panda_status` with at most 7
    /// joints and only finite doubles.
    pub fn new_checked(bytes: &'a [u8]) -> Result<Self, DecodeError> {
        let v = Self::new_checked_allow_non_finite(bytes)?;
        // The eight arrays and control_command_success_rate, back to back.
        let doubles = &bytes[HEAD..HEAD + 8 * 8 * v.n + 8];
        for (k, b) in doubles.chunks_exact(8).enumerate() {
            let x = f64::get(b).unwrap_or(0.0);
            if !x.is_finite() {
                let (field, index) = if k < 8 * v.n {
                    (ARRAYS[k / v.n], k % v.n)
                } else {
                    ("control_command_success_rate", 0)
                };
                return Err(DecodeError::NonFinite { field, index });
            }
        }
        Ok(v)
    }

    /// As [`Self::new_checked`], but NaN and infinities are accepted.
    pub fn new_checked_allow_non_finite(bytes: &'a [u8]) -> Result<Self, DecodeError> {
        let fp = bytes.get(..8).ok_or(DecodeError::Truncated {
            needed: 8,
            available: bytes.len(),
        })?;
        let found = u64::from_be_bytes(fp.try_into().unwrap_or([0; 8]));
        if found != PandaStatus::FINGERPRINT {
            return Err(DecodeError::Fingerprint {
                expected: PandaStatus::FINGERPRINT,
                found,
            });
        }
        let head = bytes.get(..HEAD).ok_or(DecodeError::Truncated {
            needed: HEAD,
            available: bytes.len(),
        })?;
        let count = i32::from_be_bytes(head[16..20].try_into().unwrap_or([0; 4]));
        if !(0..=MAX_JOINTS as i32).contains(&count) {
            return Err(DecodeError::ArrayLength {
                field: "num_joints",
                count,
                capacity: MAX_JOINTS,
            });
        }
        let n = count as usize;
        let len = HEAD + 8 * 8 * n + TAIL;
        if bytes.len() < len {
            return Err(DecodeError::Truncated {
                needed: len,
                available: bytes.len(),
            });
        }
        if bytes.len() > len {
            return Err(DecodeError::TrailingBytes {
                extra: bytes.len() - len,
            });
        }
        Ok(PandaStatusView { bytes, n })
    }

    fn i64_at(&self, off: usize) -> i64 {
        i64::get(&self.bytes[off..off + 8]).unwrap_or(0)
    }
    fn array(&self, k: usize) -> F64Array<'a> {
        let start = HEAD + k * 8 * self.n;
        F64Array {
            bytes: &self.bytes[start..start + 8 * self.n],
        }
    }
    fn tail(&self) -> usize {
        HEAD + 8 * 8 * self.n
    }

    /// The bytes viewed.
    pub fn as_bytes(&self) -> &'a [u8] {
        self.bytes
    }
    /// `utime`
    pub fn utime(&self) -> i64 {
        self.i64_at(8)
    }
    /// `num_joints`
    pub fn num_joints(&self) -> usize {
        self.n
    }
    /// `joint_position` (q)
    pub fn joint_position(&self) -> F64Array<'a> {
        self.array(0)
    }
    /// `joint_position_desired`
    pub fn joint_position_desired(&self) -> F64Array<'a> {
        self.array(1)
    }
    /// `joint_velocity` (dq)
    pub fn joint_velocity(&self) -> F64Array<'a> {
        self.array(2)
    }
    /// `joint_velocity_desired`
    pub fn joint_velocity_desired(&self) -> F64Array<'a> {
        self.array(3)
    }
    /// `joint_acceleration_desired`
    pub fn joint_acceleration_desired(&self) -> F64Array<'a> {
        self.array(4)
    }
    /// `joint_torque` (tau_J)
    pub fn joint_torque(&self) -> F64Array<'a> {
        self.array(5)
    }
    /// `joint_torque_desired`
    pub fn joint_torque_desired(&self) -> F64Array<'a> {
        self.array(6)
    }
    /// `joint_torque_external`
    pub fn joint_torque_external(&self) -> F64Array<'a> {
        self.array(7)
    }
    /// `control_command_success_rate`
    pub fn control_command_success_rate(&self) -> f64 {
        let t = self.tail();
        f64::get(&self.bytes[t..t + 8]).unwrap_or(0.0)
    }
    /// `robot_mode`
    pub fn robot_mode(&self) -> i8 {
        self.bytes[self.tail() + 8] as i8
    }
    /// `robot_utime`
    pub fn robot_utime(&self) -> i64 {
        self.i64_at(self.tail() + 9)
    }
    /// `control_mode`
    pub fn control_mode(&self) -> i8 {
        self.bytes[self.tail() + 17] as i8
    }
}

const ARRAYS: [&str; 8] = [
    "joint_position",
    "joint_position_desired",
    "joint_velocity",
    "joint_velocity_desired",
    "joint_acceleration_desired",
    "joint_torque",
    "joint_torque_desired",
    "joint_torque_external",
];
