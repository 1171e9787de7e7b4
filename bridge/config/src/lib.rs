//! The one configuration file of `moca` (TOML).
//!
//! Every section and every field is optional: what is missing takes the
//! paper's value (Tables II and III) or the stated default, so an empty file
//! is a valid configuration for the simulator. Unknown keys are refused
//! (`deny_unknown_fields`), so a typo never silently falls back to a default.
//!
//! Loading reports errors the way a compiler does:
//! `FILE:LINE:COLUMN: dotted.field.path: reason`. Syntax and type errors come
//! from `toml` (with their span) through `serde_path_to_error` (the field
//! path); value errors come from [`Config::validate`] and are located in the
//! file with `toml_edit`'s spans.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::Deserialize;

pub mod mission;

use moca_core::drives::{Drives, PerWheel, Wheel, N_DRIVES};

pub use controller::modes::Mode;

/// A diagonal given either as one number (times the identity) or as N numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Diag<const N: usize>(pub [f64; N]);

impl<const N: usize> Diag<N> {
    /// `value` times the identity.
    pub const fn splat(value: f64) -> Self {
        Diag([value; N])
    }
}

impl<'de, const N: usize> Deserialize<'de> for Diag<N> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<const N: usize>;
        impl<'de, const N: usize> Visitor<'de> for V<N> {
            type Value = Diag<N>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "one number or an array of {N} numbers")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Diag<N>, E> {
                Ok(Diag([v; N]))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Diag<N>, E> {
                Ok(Diag([v as f64; N]))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Diag<N>, E> {
                Ok(Diag([v as f64; N]))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Diag<N>, A::Error> {
                let mut out = [0.0; N];
                for (i, slot) in out.iter_mut().enumerate() {
                    *slot = seq
                        .next_element::<f64>()?
                        .ok_or_else(|| de::Error::invalid_length(i, &self))?;
                }
                if seq.next_element::<de::IgnoredAny>()?.is_some() {
                    return Err(de::Error::invalid_length(N + 1, &self));
                }
                Ok(Diag(out))
            }
        }
        d.deserialize_any(V::<N>)
    }
}

/// The overrides of one mode in the file; what is missing is Table II's value.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeOverride {
    /// S_v^t, one number or [x, y, yaw].
    pub s_v_task: Option<Diag<3>>,
    /// S_v^n, one number or [x, y, yaw].
    pub s_v_null: Option<Diag<3>>,
    /// S_r, one number or 7 numbers.
    pub s_r: Option<Diag<7>>,
    /// K_n, one number or 10 numbers.
    pub k_n: Option<Diag<10>>,
}

/// `[modes]`: the mode table, one `[modes.NAME]` table of overrides per mode (any of
/// [`Mode::NAMES`]; another name is refused).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModesSection {
    /// Indexed by [`Mode::index`].
    pub overrides: [ModeOverride; controller::modes::N_MODES],
}

impl<'de> Deserialize<'de> for ModesSection {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = ModesSection;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a table of modes")
            }
            fn visit_map<A: de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<ModesSection, A::Error> {
                let mut out = ModesSection::default();
                while let Some(key) = map.next_key::<String>()? {
                    let mode: Mode = key
                        .parse()
                        .map_err(|_| de::Error::unknown_field(&key, &Mode::NAMES))?;
                    out.overrides[mode.index()] = map.next_value()?;
                }
                Ok(out)
            }
        }
        d.deserialize_map(V)
    }
}

impl ModesSection {
    /// The effective parameters of `mode`: Table II with this file's overrides.
    pub fn params(&self, mode: Mode) -> controller::modes::ModeParams {
        let o = &self.overrides[mode.index()];
        let mut p = controller::modes::ModeParams::table2(mode);
        if let Some(Diag(v)) = o.s_v_task {
            p.s_v_task = v.into();
        }
        if let Some(Diag(v)) = o.s_v_null {
            p.s_v_null = v.into();
        }
        if let Some(Diag(v)) = o.s_r {
            p.s_r = v.into();
        }
        if let Some(Diag(v)) = o.k_n {
            p.k_n = v.into();
        }
        p
    }
}

/// `[model]`: the robot description. Keys left out keep the URDF's values.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelSection {
    /// The URDF; a relative path is relative to the configuration file.
    pub urdf: PathBuf,
    /// Position of the arm's base (link0) on the mobile base, metres (r_mr of eq. 32).
    pub mount_xyz: Option<[f64; 3]>,
    /// Orientation of the arm's base on the mobile base, roll pitch yaw, radians.
    pub mount_rpy: Option<[f64; 3]>,
    /// Payload (hand) mass, kg.
    pub payload_mass: Option<f64>,
    /// Payload centre of mass in the flange frame, m.
    pub payload_com: Option<[f64; 3]>,
    /// Payload inertia about its centre of mass (ixx ixy ixz iyy iyz izz), kg m^2.
    pub payload_inertia: Option<[f64; 6]>,
    /// Tool centre point in the flange frame, m.
    pub tcp_offset: Option<[f64; 3]>,
    /// The URDF link whose origin is the tool centre point.
    pub tcp_link: Option<String>,
}

/// The URDF shipped in the repository, used when no configuration names one.
pub fn default_urdf_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../controller/urdf/moca.urdf")
}

impl Default for ModelSection {
    fn default() -> Self {
        ModelSection {
            urdf: default_urdf_path(),
            mount_xyz: None,
            mount_rpy: None,
            payload_mass: None,
            payload_com: None,
            payload_inertia: None,
            tcp_offset: None,
            tcp_link: None,
        }
    }
}

/// `[impedance]`: the Cartesian impedance (Table III).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImpedanceSection {
    /// Translational stiffness K_tra, N/m (one number or [x, y, z]).
    pub k_tra: Diag<3>,
    /// Rotational stiffness K_rot, Nm/rad (one number or [x, y, z]).
    pub k_rot: Diag<3>,
    /// Damping ratio xi of the double diagonalization.
    pub damping_ratio: f64,
}

impl Default for ImpedanceSection {
    fn default() -> Self {
        ImpedanceSection {
            k_tra: Diag::splat(600.0),
            k_rot: Diag::splat(30.0),
            damping_ratio: 0.7,
        }
    }
}

/// `[nullspace]`: the secondary-task command tau0 (eqs. 32-34).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NullspaceSection {
    /// Gain on the manipulability gradient for the base part of tau0 (eq. 33).
    pub manipulability_gain: f64,
    /// Gain on the joint-limit-index gradient for the arm part of tau0 (eq. 34).
    pub joint_limit_gain: f64,
    /// Nullspace joint damping per coordinate (x y yaw q1..q7), in tau0 before
    /// K_n (not in the paper; 0 disables it). One number or 10.
    pub joint_damping: Diag<10>,
    /// Base step of the central difference of eq. (33): metres and radians.
    pub gradient_step: f64,
    /// Damping of the pseudo-inverse J_r^+ of eq. (32) (0: Moore-Penrose).
    pub pinv_damping: f64,
}

impl Default for NullspaceSection {
    fn default() -> Self {
        let mut d = [0.02; 10];
        d[..3].fill(0.0);
        NullspaceSection {
            manipulability_gain: 1.0,
            joint_limit_gain: 1.0,
            joint_damping: Diag(d),
            gradient_step: 1e-4,
            pinv_damping: 1e-3,
        }
    }
}

/// `[wbc]`: numerical options of the whole-body controller.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WbcSection {
    /// Pivot ratio of chol(Lambda^-1) below which J counts as singular (damped inverse then).
    pub singularity_threshold: f64,
    /// Relative Tikhonov damping reached at a pivot ratio of zero.
    pub singularity_max_damping: f64,
    /// Steepness of the transition sigmoid (Sec. IV).
    pub sigmoid_steepness: f64,
    /// Add C_r(q, dq) dq to the arm command (FCI compensates gravity, not Coriolis).
    pub coriolis_compensation: bool,
}

impl Default for WbcSection {
    fn default() -> Self {
        WbcSection {
            singularity_threshold: 1e-6,
            singularity_max_damping: 1e-3,
            sigmoid_steepness: 10.0,
            coriolis_compensation: true,
        }
    }
}

/// `[base_admittance]`: the base's admittance (eq. 2, Table III).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdmittanceSection {
    /// M_v: kg, kg, kg m^2.
    pub m_v: [f64; 3],
    /// D_v: kg/s, kg/s, kg m^2/s.
    pub d_v: [f64; 3],
    /// Gain on the external wrench estimated from the arm's external torques, fed to the base
    /// admittance as tau_v_ext (eq. 2). Default 1.0, as `ControllerConfig`'s: the paper's
    /// whole-body behaviour (the base yields to a wrench on the hand); 0 decouples the base.
    pub external_wrench_gain: f64,
    /// Damping of the pseudo-inverse that estimates that wrench from tau_ext.
    pub external_wrench_damping: f64,
}

impl Default for AdmittanceSection {
    fn default() -> Self {
        AdmittanceSection {
            m_v: [40.0, 40.0, 8.0],
            d_v: [128.0, 128.0, 25.6],
            external_wrench_gain: 1.0,
            external_wrench_damping: 1e-2,
        }
    }
}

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
    pub arm: ArmLimits,
    pub base: BaseLimits,
}

pub use moca_core::units::VelocityUnit;

/// `[base.node_ids]`: the CANopen node-id of each wheel's drive, one key per wheel
/// ([`Wheel::NAMES`]; another key is refused, a missing one keeps its default).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WheelNodeIds(pub Drives);

impl WheelNodeIds {
    /// In [`Wheel::ALL`] order.
    pub fn as_array(&self) -> PerWheel<u8> {
        self.0.node_ids
    }
}

impl<'de> Deserialize<'de> for WheelNodeIds {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = WheelNodeIds;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a table of node-ids per wheel")
            }
            fn visit_map<A: de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<WheelNodeIds, A::Error> {
                let mut out = Drives::default();
                while let Some(key) = map.next_key::<String>()? {
                    let wheel = Wheel::from_name(&key)
                        .ok_or_else(|| de::Error::unknown_field(&key, &Wheel::NAMES))?;
                    out.node_ids[wheel.index()] = map.next_value()?;
                }
                Ok(WheelNodeIds(out))
            }
        }
        d.deserialize_map(V)
    }
}

/// `[base]`: geometry and drive units of the mecanum base (protocols.md).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaseSection {
    /// Wheel radius, m.
    pub wheel_radius: f64,
    /// Half the wheelbase (wheel centre x offset), m.
    pub lx: f64,
    /// Half the track (wheel centre y offset), m.
    pub ly: f64,
    /// Motor revolutions per wheel revolution.
    pub gear_ratio: f64,
    /// Encoder counts per motor revolution.
    pub encoder_counts_per_rev: u32,
    /// Unit of the drives' velocity objects.
    pub velocity_unit: VelocityUnit,
    /// +1 or -1 per wheel (front left, front right, rear left, rear right):
    /// -1 where a drive is mounted mirrored.
    pub wheel_direction: PerWheel<i8>,
    /// CANopen node-ids of the drives.
    pub node_ids: WheelNodeIds,
}

impl Default for BaseSection {
    fn default() -> Self {
        BaseSection {
            wheel_radius: 0.12,
            lx: 0.2225,
            ly: 0.2045,
            gear_ratio: 24.0,
            encoder_counts_per_rev: 4096,
            velocity_unit: VelocityUnit::CountsPerSecond,
            wheel_direction: [1, -1, 1, -1],
            node_ids: WheelNodeIds::default(),
        }
    }
}

/// `[can]`: the CAN bus to the drives.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CanSection {
    /// SocketCAN interface name.
    pub interface: String,
    /// Bit rate of the bus, bit/s (for the bus-load check).
    pub bitrate: u32,
    /// The base cycle runs every `base_divider`-th 1 kHz tick (SYNC + RPDOs).
    pub base_divider: u32,
    /// Producer heartbeat time configured into the drives (0x1017), ms.
    pub heartbeat_producer_ms: u16,
    /// Timeout of one SDO transfer during configuration, ms.
    pub sdo_timeout_ms: u32,
    /// Highest worst-case bus load allowed at the base cycle rate (0..1].
    pub max_bus_load: f64,
    /// Retries of a timed-out SDO request before the drive is failed.
    pub sdo_retries: u8,
    /// Time from start to each drive's boot-up message, ms.
    pub boot_timeout_ms: u32,
    /// The drives' mode of operation (0x6060).
    pub mode_of_operation: DriveMode,
    /// Write the PDO mapping at start-up (off for drives that store theirs).
    pub configure_pdo_mapping: bool,
}

/// CiA 402 velocity modes of operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DriveMode {
    /// 9: cyclic synchronous velocity (targets every SYNC).
    CyclicSynchronousVelocity,
    /// 3: profile velocity (the drive ramps itself).
    ProfileVelocity,
}

impl Default for CanSection {
    fn default() -> Self {
        CanSection {
            interface: "can0".into(),
            bitrate: 1_000_000,
            base_divider: 10,
            heartbeat_producer_ms: 20,
            sdo_timeout_ms: 100,
            max_bus_load: 0.5,
            sdo_retries: 2,
            boot_timeout_ms: 2000,
            mode_of_operation: DriveMode::CyclicSynchronousVelocity,
            configure_pdo_mapping: true,
        }
    }
}

impl CanSection {
    /// The base cycle rate, Hz, given the 1 kHz tick.
    pub fn base_rate_hz(&self) -> f64 {
        1000.0 / self.base_divider.max(1) as f64
    }
}

/// `[lcm.channels]`.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChannelsSection {
    pub panda_status: String,
    pub panda_command: String,
    pub moca_status: String,
    pub moca_event: String,
    pub moca_mode_cmd: String,
    pub moca_target_cmd: String,
    pub moca_gripper_cmd: String,
    pub moca_stop: String,
    pub moca_resume: String,
}

impl Default for ChannelsSection {
    fn default() -> Self {
        ChannelsSection {
            panda_status: "PANDA_STATUS".into(),
            panda_command: "PANDA_COMMAND".into(),
            moca_status: "MOCA_STATUS".into(),
            moca_event: "MOCA_EVENT".into(),
            moca_mode_cmd: "MOCA_MODE_CMD".into(),
            moca_target_cmd: "MOCA_TARGET_CMD".into(),
            moca_gripper_cmd: "MOCA_GRIPPER_CMD".into(),
            moca_stop: "MOCA_STOP".into(),
            moca_resume: "MOCA_RESUME".into(),
        }
    }
}

impl ChannelsSection {
    /// (field name, channel) for every channel.
    pub fn all(&self) -> [(&'static str, &str); 9] {
        [
            ("panda_status", &self.panda_status),
            ("panda_command", &self.panda_command),
            ("moca_status", &self.moca_status),
            ("moca_event", &self.moca_event),
            ("moca_mode_cmd", &self.moca_mode_cmd),
            ("moca_target_cmd", &self.moca_target_cmd),
            ("moca_gripper_cmd", &self.moca_gripper_cmd),
            ("moca_stop", &self.moca_stop),
            ("moca_resume", &self.moca_resume),
        ]
    }
}

/// `[lcm]`.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LcmSection {
    /// LCM provider URL, e.g. `udpm://239.255.76.67:7667?ttl=0`.
    pub url: String,
    pub channels: ChannelsSection,
}

impl Default for LcmSection {
    fn default() -> Self {
        LcmSection {
            url: "udpm://239.255.76.67:7667?ttl=0".into(),
            channels: ChannelsSection::default(),
        }
    }
}

/// `[watchdog]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogSection {
    /// Longest gap between two arm status messages before a fault, ms (at most 10).
    pub status_timeout_ms: f64,
    /// Consumer heartbeat time for the drives, ms (longer than the producer time).
    pub heartbeat_consumer_ms: u16,
}

impl Default for WatchdogSection {
    fn default() -> Self {
        WatchdogSection {
            status_timeout_ms: 10.0,
            heartbeat_consumer_ms: 50,
        }
    }
}

/// `[mission]`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionSection {
    /// The mission file; a relative path is relative to the configuration file.
    pub file: Option<PathBuf>,
}

/// Log verbosity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogLevel {
    Error,
    Warn,
    Info,
    Debug,
    Trace,
}

/// `[logging]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggingSection {
    pub level: LogLevel,
    /// Log file (appended); none logs to standard error only.
    pub file: Option<PathBuf>,
    /// Publish every `telemetry_divider`-th tick's sample on MOCA_STATUS (0 disables telemetry).
    pub telemetry_divider: u32,
}

impl Default for LoggingSection {
    fn default() -> Self {
        LoggingSection {
            level: LogLevel::Info,
            file: None,
            telemetry_divider: 10,
        }
    }
}

/// `[realtime]`: options for the control thread.
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeSection {
    /// SCHED_FIFO priority of the control thread (1..=99); none keeps SCHED_OTHER.
    pub sched_fifo_priority: Option<u8>,
    /// CPUs the control thread may run on; empty leaves the affinity alone.
    pub cpu_affinity: Vec<usize>,
    /// Lock all pages in memory (mlockall).
    pub mlockall: bool,
    /// Refuse to start when an option cannot be applied (otherwise: report it and go on).
    pub required: bool,
}

/// A logic level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Level {
    Low,
    High,
}

/// One GPIO line of a Linux GPIO character device.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GpioLine {
    /// The chip, e.g. `/dev/gpiochip0`.
    pub chip: PathBuf,
    /// The line offset on the chip.
    pub line: u32,
    /// The level that means "active" (e-stop pressed, or robot enabled).
    pub active: Level,
}

/// `[safety]`: the emergency-stop input and the enable output (Linux GPIO,
/// with the `gpio` feature). Without them the e-stop is never pressed and
/// enabling drives nothing (the sim, the demo).
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetySection {
    /// E-stop input; `active = "low"` for a normally-closed contact (a broken wire stops too).
    pub estop: Option<GpioLine>,
    /// Enable output (e.g. the drives' safe-torque-off relay).
    pub enable: Option<GpioLine>,
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub model: ModelSection,
    pub modes: ModesSection,
    pub impedance: ImpedanceSection,
    pub nullspace: NullspaceSection,
    pub wbc: WbcSection,
    pub base_admittance: AdmittanceSection,
    pub limits: LimitsSection,
    pub base: BaseSection,
    pub can: CanSection,
    pub lcm: LcmSection,
    pub watchdog: WatchdogSection,
    pub mission: MissionSection,
    pub logging: LoggingSection,
    pub realtime: RealtimeSection,
    pub safety: SafetySection,
}

pub use moca_core::params::{Errors, FieldError};

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The file is not TOML, or a value has the wrong type or an unknown key.
    #[error("{}", render(file, std::slice::from_ref(error)))]
    Parse { file: PathBuf, error: FieldError },
    /// The file parsed, but values are invalid (all of them are listed).
    #[error("{}", render(file, errors))]
    Invalid {
        file: PathBuf,
        errors: Vec<FieldError>,
    },
}

impl ConfigError {
    /// Every field error (one for a parse error, none for an I/O error).
    pub fn field_errors(&self) -> &[FieldError] {
        match self {
            ConfigError::Io { .. } => &[],
            ConfigError::Parse { error, .. } => std::slice::from_ref(error),
            ConfigError::Invalid { errors, .. } => errors,
        }
    }
}

/// `FILE:LINE:COL: path: reason`, one line per error.
pub fn render(file: &Path, errors: &[FieldError]) -> String {
    let mut out = String::new();
    for (i, e) in errors.iter().enumerate() {
        if i > 0 {
            out.push('\n');
        }
        match e.line_col {
            Some((l, c)) => out.push_str(&format!("{}:{l}:{c}: {e}", file.display())),
            None => out.push_str(&format!("{}: {e}", file.display())),
        }
    }
    out
}

/// 1-based line and column of a byte offset.
pub fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(src.len());
    let before = src.get(..offset).unwrap_or(src);
    let offset = before.len();
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(offset, |p| offset - p - 1) + 1;
    (line, col)
}

/// The byte span of a dotted path (`a.b[2].c`) in a TOML document, or of
/// its nearest ancestor that is in the document.
pub fn locate(src: &str, path: &str) -> Option<std::ops::Range<usize>> {
    let doc = toml_edit::ImDocument::parse(src).ok()?;
    let mut item: &toml_edit::Item = doc.as_item();
    let mut best = None;
    for seg in split_path(path) {
        let next = match seg {
            Seg::Key(k) => item.get(k),
            Seg::Index(i) => item.get(i),
        };
        match next {
            Some(n) => {
                item = n;
                if let Some(s) = item_span(item) {
                    best = Some(s);
                }
            }
            None => break,
        }
    }
    best
}

fn item_span(item: &toml_edit::Item) -> Option<std::ops::Range<usize>> {
    match item {
        toml_edit::Item::Value(v) => v.span(),
        toml_edit::Item::Table(t) => t.span(),
        toml_edit::Item::ArrayOfTables(a) => a.span(),
        toml_edit::Item::None => None,
    }
}

enum Seg<'a> {
    Key(&'a str),
    Index(usize),
}

fn split_path(path: &str) -> Vec<Seg<'_>> {
    let mut out = Vec::new();
    for part in path.split('.').filter(|p| !p.is_empty()) {
        let (key, mut rest) = match part.find('[') {
            Some(p) => (&part[..p], &part[p..]),
            None => (part, ""),
        };
        if !key.is_empty() {
            out.push(Seg::Key(key));
        }
        while let Some(close) = rest.find(']') {
            if let Ok(i) = rest[1..close].parse() {
                out.push(Seg::Index(i));
            }
            rest = &rest[close + 1..];
        }
    }
    out
}

impl Config {
    /// Read, parse and validate `path`; relative paths inside are resolved
    /// against the file's directory.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let src = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Config::from_toml_str(&src, path, dir)
    }

    /// Parse and validate `src` (named `file` in errors); relative paths are
    /// resolved against `dir`.
    pub fn from_toml_str(src: &str, file: &Path, dir: &Path) -> Result<Config, ConfigError> {
        let mut cfg = parse_toml::<Config>(src, file)?;
        cfg.resolve_paths(dir);
        let errors = cfg.validate();
        if errors.is_empty() {
            Ok(cfg)
        } else {
            Err(ConfigError::Invalid {
                file: file.to_path_buf(),
                errors: locate_all(src, errors),
            })
        }
    }

    fn resolve_paths(&mut self, dir: &Path) {
        let abs = |p: &Path| {
            if p.is_absolute() {
                p.to_path_buf()
            } else {
                dir.join(p)
            }
        };
        self.model.urdf = abs(&self.model.urdf);
        if let Some(f) = &self.mission.file {
            self.mission.file = Some(abs(f));
        }
        if let Some(f) = &self.logging.file {
            self.logging.file = Some(abs(f));
        }
    }

    /// Every value error in this configuration (empty when it is valid).
    /// Pure: looks at no file and no interface (`moca check` does that).
    pub fn validate(&self) -> Vec<FieldError> {
        let mut e = Errors::default();
        let m = &self.model;
        if m.urdf.as_os_str().is_empty() {
            e.push("model.urdf", "must name a URDF file");
        }
        if let Some(v) = &m.mount_xyz {
            e.finite_all("model.mount_xyz", v);
        }
        if let Some(v) = &m.mount_rpy {
            e.finite_all("model.mount_rpy", v);
        }
        if let Some(v) = m.payload_mass {
            e.in_range("model.payload_mass", v, 0.0, 3.0);
        }
        if let Some(v) = &m.payload_com {
            e.finite_all("model.payload_com", v);
        }
        if let Some(v) = &m.payload_inertia {
            e.finite_all("model.payload_inertia", v);
        }
        if let Some(v) = &m.tcp_offset {
            e.finite_all("model.tcp_offset", v);
        }
        if let Some(l) = &m.tcp_link {
            if l.is_empty() || l.len() > 64 {
                e.push("model.tcp_link", "must be a link name of 1 to 64 bytes");
            }
        }

        for mode in Mode::ALL {
            let p = self.modes.params(mode);
            let base = format!("modes.{mode}");
            e.positive_all(&format!("{base}.s_v_task"), p.s_v_task.as_slice());
            e.positive_all(&format!("{base}.s_v_null"), p.s_v_null.as_slice());
            e.positive_all(&format!("{base}.s_r"), p.s_r.as_slice());
            e.positive_all(&format!("{base}.k_n"), p.k_n.as_slice());
        }

        let imp = &self.impedance;
        e.positive_all("impedance.k_tra", &imp.k_tra.0);
        e.positive_all("impedance.k_rot", &imp.k_rot.0);
        e.in_range("impedance.damping_ratio", imp.damping_ratio, 0.0, 10.0);
        if imp.damping_ratio == 0.0 {
            e.push(
                "impedance.damping_ratio",
                "must be > 0 (0 leaves the arm undamped)",
            );
        }

        let ns = &self.nullspace;
        e.non_negative("nullspace.manipulability_gain", ns.manipulability_gain);
        e.non_negative("nullspace.joint_limit_gain", ns.joint_limit_gain);
        for (i, &d) in ns.joint_damping.0.iter().enumerate() {
            e.non_negative(&format!("nullspace.joint_damping[{i}]"), d);
        }
        e.in_range("nullspace.gradient_step", ns.gradient_step, 1e-7, 0.1);
        e.in_range("nullspace.pinv_damping", ns.pinv_damping, 0.0, 1.0);
        if ns.gradient_step == 0.0 {
            e.push("nullspace.gradient_step", "must be > 0");
        }

        let w = &self.wbc;
        e.in_range(
            "wbc.singularity_threshold",
            w.singularity_threshold,
            0.0,
            1.0,
        );
        if w.singularity_threshold == 0.0 {
            e.push("wbc.singularity_threshold", "must be > 0");
        }
        e.in_range(
            "wbc.singularity_max_damping",
            w.singularity_max_damping,
            0.0,
            1.0,
        );
        e.in_range("wbc.sigmoid_steepness", w.sigmoid_steepness, 1e-3, 100.0);

        let ad = &self.base_admittance;
        e.positive_all("base_admittance.m_v", &ad.m_v);
        e.positive_all("base_admittance.d_v", &ad.d_v);
        e.in_range(
            "base_admittance.external_wrench_gain",
            ad.external_wrench_gain,
            0.0,
            1.0,
        );
        e.in_range(
            "base_admittance.external_wrench_damping",
            ad.external_wrench_damping,
            0.0,
            1.0,
        );

        let la = &self.limits.arm;
        for (i, (&t, &max)) in la.tau_max.iter().zip(FRANKA_TAU_MAX.iter()).enumerate() {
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
        if !(la.tau_rate_max.is_finite()
            && la.tau_rate_max > 0.0
            && la.tau_rate_max <= FRANKA_TAU_RATE_MAX)
        {
            e.push(
                "limits.arm.tau_rate_max",
                format!(
                    "must be in (0, {FRANKA_TAU_RATE_MAX}] Nm/s (Franka's limit), got {}",
                    la.tau_rate_max
                ),
            );
        }
        let lb = &self.limits.base;
        let base_limits = [
            ("max_velocity", lb.max_velocity, BASE_TOP_SPEED, "m/s"),
            (
                "max_angular_velocity",
                lb.max_angular_velocity,
                2.0 * std::f64::consts::PI,
                "rad/s",
            ),
            ("max_acceleration", lb.max_acceleration, 10.0, "m/s^2"),
            (
                "max_angular_acceleration",
                lb.max_angular_acceleration,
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

        let b = &self.base;
        e.in_range("base.wheel_radius", b.wheel_radius, 0.01, 1.0);
        e.in_range("base.lx", b.lx, 0.01, 2.0);
        e.in_range("base.ly", b.ly, 0.01, 2.0);
        e.in_range("base.gear_ratio", b.gear_ratio, 0.01, 10_000.0);
        if b.encoder_counts_per_rev == 0 {
            e.push("base.encoder_counts_per_rev", "must be > 0");
        }
        for (i, &d) in b.wheel_direction.iter().enumerate() {
            if d != 1 && d != -1 {
                e.push(
                    format!("base.wheel_direction[{i}]"),
                    format!("must be 1 or -1, got {d}"),
                );
            }
        }
        let ids = b.node_ids.as_array();
        for (i, &id) in ids.iter().enumerate() {
            if !(1..=127).contains(&id) {
                e.push(
                    format!("base.node_ids.{}", Wheel::NAMES[i]),
                    format!("a CANopen node-id must be in 1..=127, got {id}"),
                );
            }
            if let Some(j) = ids[..i].iter().position(|&o| o == id) {
                e.push(
                    format!("base.node_ids.{}", Wheel::NAMES[i]),
                    format!("node-id {id} is already used by {}", Wheel::NAMES[j]),
                );
            }
        }

        let c = &self.can;
        if c.interface.is_empty() || c.interface.len() > 15 || c.interface.contains(['/', ' ']) {
            e.push(
                "can.interface",
                format!(
                    "'{}' is not a network interface name (1 to 15 characters, no '/' or space)",
                    c.interface
                ),
            );
        }
        if !(10_000..=1_000_000).contains(&c.bitrate) {
            e.push(
                "can.bitrate",
                format!(
                    "must be in 10000..=1000000 bit/s (classic CAN), got {}",
                    c.bitrate
                ),
            );
        }
        if !(1..=1000).contains(&c.base_divider) {
            e.push(
                "can.base_divider",
                format!("must be in 1..=1000 ticks, got {}", c.base_divider),
            );
        }
        if c.heartbeat_producer_ms == 0 {
            e.push(
                "can.heartbeat_producer_ms",
                "must be > 0 (0 turns the drives' heartbeat off)",
            );
        }
        if c.sdo_timeout_ms == 0 {
            e.push("can.sdo_timeout_ms", "must be > 0");
        }
        if c.boot_timeout_ms == 0 {
            e.push("can.boot_timeout_ms", "must be > 0");
        }
        if !(c.max_bus_load > 0.0 && c.max_bus_load <= 1.0) {
            e.push(
                "can.max_bus_load",
                format!("must be in (0, 1], got {}", c.max_bus_load),
            );
        }

        let l = &self.lcm;
        if let Err(why) = check_lcm_url(&l.url) {
            e.push("lcm.url", why);
        }
        let chans = l.channels.all();
        for (i, (name, ch)) in chans.iter().enumerate() {
            let path = format!("lcm.channels.{name}");
            if ch.is_empty() || ch.len() > 63 {
                e.push(
                    &path,
                    format!("must be 1 to 63 characters, got {}", ch.len()),
                );
            } else if !ch.chars().all(|c| c.is_ascii_graphic()) {
                e.push(
                    &path,
                    format!("'{ch}' must be printable ASCII without spaces"),
                );
            }
            if let Some((other, _)) = chans[..i].iter().find(|(_, o)| o == ch) {
                e.push(
                    &path,
                    format!("channel '{ch}' is already used by lcm.channels.{other}"),
                );
            }
        }

        let w = &self.watchdog;
        if !(w.status_timeout_ms.is_finite()
            && w.status_timeout_ms >= 1.0
            && w.status_timeout_ms <= 10.0)
        {
            e.push(
                "watchdog.status_timeout_ms",
                format!(
                    "must be in [1, 10] ms (the arm publishes every 1 ms), got {}",
                    w.status_timeout_ms
                ),
            );
        }
        if w.heartbeat_consumer_ms <= c.heartbeat_producer_ms {
            e.push(
                "watchdog.heartbeat_consumer_ms",
                format!(
                    "must be longer than can.heartbeat_producer_ms ({} ms), got {} ms",
                    c.heartbeat_producer_ms, w.heartbeat_consumer_ms
                ),
            );
        }

        if let Some(f) = &self.mission.file {
            if f.as_os_str().is_empty() {
                e.push("mission.file", "must name a file (or leave the key out)");
            }
        }

        for (name, l) in [
            ("estop", &self.safety.estop),
            ("enable", &self.safety.enable),
        ] {
            if let Some(l) = l {
                if l.chip.as_os_str().is_empty() {
                    e.push(
                        format!("safety.{name}.chip"),
                        "must name a GPIO chip, e.g. /dev/gpiochip0",
                    );
                }
            }
        }
        if !cfg!(feature = "gpio") {
            // A robot configured with an e-stop never runs without it: a build that cannot
            // read GPIO refuses the configuration instead of ignoring the lines.
            for (name, l) in [
                ("estop", &self.safety.estop),
                ("enable", &self.safety.enable),
            ] {
                if l.is_some() {
                    e.push(
                        format!("safety.{name}"),
                        "is configured, but this moca was built without the `gpio` feature and \
                         cannot read or drive GPIO lines: rebuild with `--features gpio` (the \
                         default), or remove the line on a machine without one (sim, bench)",
                    );
                }
            }
        }
        if let (Some(a), Some(b)) = (&self.safety.estop, &self.safety.enable) {
            if a.chip == b.chip && a.line == b.line {
                e.push(
                    "safety.enable.line",
                    format!("line {} is already the e-stop input", b.line),
                );
            }
        }

        let r = &self.realtime;
        if let Some(p) = r.sched_fifo_priority {
            if !(1..=99).contains(&p) {
                e.push(
                    "realtime.sched_fifo_priority",
                    format!("must be in 1..=99, got {p}"),
                );
            }
        }
        for (i, &cpu) in r.cpu_affinity.iter().enumerate() {
            if cpu >= 1024 {
                e.push(
                    format!("realtime.cpu_affinity[{i}]"),
                    format!("CPU {cpu} is beyond the 1024 CPUs of a cpu_set_t"),
                );
            }
            if r.cpu_affinity[..i].contains(&cpu) {
                e.push(
                    format!("realtime.cpu_affinity[{i}]"),
                    format!("CPU {cpu} is listed twice"),
                );
            }
        }
        e.0
    }
}

/// Check an LCM provider URL: `udpm://ADDR:PORT[?opts]` (multicast address),
/// `memq://`, or `file://PATH[?opts]`.
pub fn check_lcm_url(url: &str) -> Result<(), String> {
    let Some((scheme, rest)) = url.split_once("://") else {
        return Err(format!(
            "'{url}' is not an LCM URL (expected udpm://ADDR:PORT?ttl=N)"
        ));
    };
    let (target, opts) = rest.split_once('?').unwrap_or((rest, ""));
    for opt in opts.split('&').filter(|o| !o.is_empty()) {
        let Some((k, v)) = opt.split_once('=') else {
            return Err(format!("option '{opt}' is not key=value"));
        };
        if k == "ttl" {
            match v.parse::<u8>() {
                Ok(_) => {}
                Err(_) => return Err(format!("ttl must be 0..=255, got '{v}'")),
            }
        }
    }
    match scheme {
        "udpm" => {
            if target.is_empty() {
                return Ok(()); // liblcm's default group and port
            }
            let addr: std::net::SocketAddrV4 = target
                .parse()
                .map_err(|_| format!("'{target}' is not IPV4:PORT (e.g. 239.255.76.67:7667)"))?;
            if !addr.ip().is_multicast() {
                return Err(format!(
                    "{} is not a multicast address (224.0.0.0/4)",
                    addr.ip()
                ));
            }
            if addr.port() == 0 {
                return Err("port must be > 0".into());
            }
            Ok(())
        }
        "memq" => Ok(()),
        "file" => {
            if target.is_empty() {
                Err("file:// needs a path".into())
            } else {
                Ok(())
            }
        }
        other => Err(format!(
            "unknown LCM provider '{other}' (expected udpm, memq or file)"
        )),
    }
}

/// Deserialize `src` as `T`, turning a failure into a located [`FieldError`].
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    src: &str,
    file: &Path,
) -> Result<T, ConfigError> {
    let de = toml::Deserializer::new(src);
    serde_path_to_error::deserialize(de).map_err(|err| {
        let path = err.path().to_string();
        let inner = err.into_inner();
        let line_col = inner.span().map(|s| line_col(src, s.start));
        let path = if path == "." { String::new() } else { path };
        ConfigError::Parse {
            file: file.to_path_buf(),
            error: FieldError {
                path,
                reason: inner.message().trim().to_string(),
                line_col,
            },
        }
    })
}

/// Give each error the line and column of its field (or nearest ancestor).
pub fn locate_all(src: &str, mut errors: Vec<FieldError>) -> Vec<FieldError> {
    for e in &mut errors {
        if e.line_col.is_none() {
            e.line_col = locate(src, &e.path).map(|s| line_col(src, s.start));
        }
    }
    errors
}

/// Conversions into the controller crate's types.
impl Config {
    /// The model overrides for [`controller::model::Model::from_urdf_file`].
    pub fn model_config(&self) -> controller::model::ModelConfig {
        let m = &self.model;
        controller::model::ModelConfig {
            mount_xyz: m.mount_xyz,
            mount_rpy: m.mount_rpy,
            payload_mass: m.payload_mass,
            payload_com: m.payload_com,
            payload_inertia: m.payload_inertia,
            tcp_offset: m.tcp_offset,
            tcp_link: m.tcp_link.as_deref().map(controller::model::name),
        }
    }

    /// Load the URDF with this configuration's overrides.
    pub fn load_model(&self) -> Result<controller::model::Model, controller::model::ModelError> {
        controller::model::Model::from_urdf_file(&self.model.urdf, &self.model_config())
    }

    /// The effective parameters of `mode` in the controller's types.
    pub fn mode_params(&self, mode: Mode) -> controller::modes::ModeParams {
        self.modes.params(mode)
    }

    /// The whole mode table in the controller's types.
    pub fn mode_table(&self) -> controller::modes::ModeTable {
        let mut t = controller::modes::ModeTable::default();
        for m in Mode::ALL {
            *t.get_mut(m) = self.mode_params(m);
        }
        t
    }

    /// Stiffness K = blockdiag(K_tra, K_rot) (Table III).
    pub fn stiffness(&self) -> nalgebra::Matrix6<f64> {
        controller::impedance::stiffness(
            &self.impedance.k_tra.0.into(),
            &self.impedance.k_rot.0.into(),
        )
    }

    /// M_v of the base admittance (Table III).
    pub fn m_v(&self) -> nalgebra::Vector3<f64> {
        self.base_admittance.m_v.into()
    }

    /// The gains of tau0 in the controller's types.
    pub fn nullspace_config(&self) -> controller::nullspace::NullspaceConfig {
        let n = &self.nullspace;
        controller::nullspace::NullspaceConfig {
            manipulability_gain: n.manipulability_gain,
            joint_limit_gain: n.joint_limit_gain,
            step: n.gradient_step,
            pinv_damping: n.pinv_damping,
            joint_damping: n.joint_damping.0.into(),
        }
    }

    /// Arm output limits in the controller's types.
    pub fn arm_limits(&self) -> controller::limits::ArmLimits {
        controller::limits::ArmLimits {
            tau_max: self.limits.arm.tau_max.into(),
            tau_rate_max: self.limits.arm.tau_rate_max,
        }
    }

    /// Base output limits in the controller's types.
    pub fn base_limits(&self) -> controller::limits::BaseLimits {
        let b = &self.limits.base;
        controller::limits::BaseLimits {
            v_max: b.max_velocity,
            w_max: b.max_angular_velocity,
            a_max: b.max_acceleration,
            alpha_max: b.max_angular_acceleration,
        }
    }
}

impl Config {
    /// The CANopen master's configuration for the drives (in [`Wheel::ALL`] order). Call on
    /// a validated configuration: node-ids are in 1..=127.
    pub fn master_config(
        &self,
    ) -> Result<moca_core::canopen_master::MasterConfig<N_DRIVES>, protocol::can::Error> {
        use protocol::can::NodeId;
        let ids = self.base.node_ids.as_array();
        let mut nodes = [NodeId::new(1)?; N_DRIVES];
        for (n, &id) in nodes.iter_mut().zip(ids.iter()) {
            *n = NodeId::new(id)?;
        }
        let mut m = moca_core::canopen_master::MasterConfig::new(nodes);
        m.heartbeat_producer_ms = self.can.heartbeat_producer_ms;
        m.heartbeat_consumer_ms = self.watchdog.heartbeat_consumer_ms;
        m.sdo_timeout_ms = self.can.sdo_timeout_ms;
        m.sdo_retries = self.can.sdo_retries;
        m.boot_timeout_ms = self.can.boot_timeout_ms;
        m.mode_of_operation = match self.can.mode_of_operation {
            DriveMode::CyclicSynchronousVelocity => protocol::can::od::MODE_CYCLIC_SYNC_VELOCITY,
            DriveMode::ProfileVelocity => protocol::can::od::MODE_PROFILE_VELOCITY,
        };
        m.configure_pdo_mapping = self.can.configure_pdo_mapping;
        Ok(m)
    }
}

impl Config {
    /// The drives of `[base.node_ids]`.
    pub fn drives(&self) -> Drives {
        self.base.node_ids.0
    }

    /// The drive units of `[base]`.
    pub fn unit_params(&self) -> moca_core::units::UnitParams {
        let b = &self.base;
        moca_core::units::UnitParams {
            gear_ratio: b.gear_ratio,
            encoder_counts_per_rev: b.encoder_counts_per_rev,
            velocity_unit: b.velocity_unit,
            wheel_direction: b.wheel_direction,
        }
    }

    /// The watchdogs of `[watchdog]` and the e-stop level of `[safety]`.
    pub fn safety_params(&self) -> moca_core::safety::SafetyConfig {
        use embedded_hal::digital::PinState;
        moca_core::safety::SafetyConfig {
            status_timeout_us: (self.watchdog.status_timeout_ms * 1000.0) as u64,
            heartbeat_timeout_us: self.watchdog.heartbeat_consumer_ms as u64 * 1000,
            estop_active: match &self.safety.estop {
                Some(l) if l.active == Level::High => PinState::High,
                _ => PinState::Low,
            },
        }
    }

    /// The tick's own parameters (everything but the controller's).
    pub fn core_params(&self) -> moca_core::tick::CoreParams {
        moca_core::tick::CoreParams {
            base_divider: self.can.base_divider,
            drives: self.drives(),
            safety: self.safety_params(),
        }
    }

    /// The controller's configuration, starting in `initial_mode`.
    pub fn controller_config(
        &self,
        initial_mode: Mode,
    ) -> controller::controller::ControllerConfig {
        use controller::base::{AdmittanceConfig, MecanumGeometry};
        use controller::controller::ControllerConfig;
        use controller::wbc::SingularityConfig;
        ControllerConfig {
            modes: self.mode_table(),
            k_tra: self.impedance.k_tra.0.into(),
            k_rot: self.impedance.k_rot.0.into(),
            xi: nalgebra::Vector6::repeat(self.impedance.damping_ratio),
            admittance: AdmittanceConfig {
                m_v: self.base_admittance.m_v.into(),
                d_v: self.base_admittance.d_v.into(),
            },
            base_limits: self.base_limits(),
            arm_limits: self.arm_limits(),
            nullspace: self.nullspace_config(),
            singularity: SingularityConfig {
                threshold: self.wbc.singularity_threshold,
                max_damping: self.wbc.singularity_max_damping,
            },
            mecanum: MecanumGeometry {
                wheel_radius: self.base.wheel_radius,
                lx: self.base.lx,
                ly: self.base.ly,
            },
            external_wrench_gain: self.base_admittance.external_wrench_gain,
            external_wrench_damping: self.base_admittance.external_wrench_damping,
            coriolis_compensation: self.wbc.coriolis_compensation,
            initial_mode,
            sigmoid_steepness: self.wbc.sigmoid_steepness,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(src: &str) -> Result<Config, ConfigError> {
        Config::from_toml_str(src, Path::new("test.toml"), Path::new("/cfg"))
    }

    #[test]
    fn empty_file_is_the_paper() {
        let c = parse("").unwrap();
        assert_eq!(
            c.modes.params(Mode::Locomotion).k_n.as_slice(),
            &[200.0; 10]
        );
        assert_eq!(
            c.modes.params(Mode::Manipulation).s_v_task.as_slice(),
            &[1000.0; 3]
        );
        assert_eq!(c.modes.params(Mode::Mlm).s_v_null.as_slice(), &[1.0; 3]);
        assert_eq!(c.impedance.k_tra.0, [600.0; 3]);
        assert_eq!(c.watchdog.status_timeout_ms, 10.0);
        assert_eq!(c.lcm.channels.moca_resume, "MOCA_RESUME");
    }

    #[test]
    fn mode_override_keeps_the_other_table_values() {
        let c = parse("[modes.manipulation]\nk_n = [1,2,3,4,5,6,7,8,9,10]\n").unwrap();
        let p = c.modes.params(Mode::Manipulation);
        assert_eq!(p.k_n[9], 10.0);
        assert_eq!(p.s_v_task.as_slice(), &[1000.0; 3]);
    }

    #[test]
    fn relative_paths_follow_the_file() {
        let c = parse("[model]\nurdf = \"a/b.urdf\"\n[mission]\nfile = \"m.toml\"\n").unwrap();
        assert_eq!(c.model.urdf, Path::new("/cfg/a/b.urdf"));
        assert_eq!(c.mission.file.as_deref(), Some(Path::new("/cfg/m.toml")));
    }

    #[test]
    fn value_error_names_field_and_line() {
        let src = "[limits]\n[limits.base]\nmax_velocity = -1.0\n";
        let err = parse(src).unwrap_err();
        let fe = err.field_errors();
        assert_eq!(fe.len(), 1, "{err}");
        assert_eq!(fe[0].path, "limits.base.max_velocity");
        assert!(fe[0].reason.contains("got -1"), "{}", fe[0].reason);
        assert_eq!(fe[0].line_col.map(|l| l.0), Some(3));
        assert!(err.to_string().starts_with("test.toml:3:"), "{err}");
    }

    #[test]
    fn element_error_points_at_the_element() {
        let src = "[modes.clm]\ns_r = [1, 1, 0, 1, 1, 1, 1]\n";
        let err = parse(src).unwrap_err();
        let fe = &err.field_errors()[0];
        assert_eq!(fe.path, "modes.clm.s_r[2]");
        assert_eq!(fe.line_col, Some((2, 14)));
    }

    #[test]
    fn unknown_key_is_refused_with_its_path() {
        let err = parse("[watchdog]\nstatus_timeout = 5\n").unwrap_err();
        let fe = &err.field_errors()[0];
        assert!(matches!(err, ConfigError::Parse { .. }));
        assert_eq!(fe.path, "watchdog.status_timeout");
        assert!(
            fe.reason.contains("unknown field `status_timeout`"),
            "{}",
            fe.reason
        );
        assert_eq!(fe.line_col.map(|l| l.0), Some(2));
    }

    #[test]
    fn wrong_type_names_the_field() {
        let err = parse("[can]\nbase_divider = \"ten\"\n").unwrap_err();
        let fe = &err.field_errors()[0];
        assert_eq!(fe.path, "can.base_divider");
        assert_eq!(fe.line_col.map(|l| l.0), Some(2));
        let err = parse("[impedance]\nk_tra = [1, 2]\n").unwrap_err();
        assert_eq!(err.field_errors()[0].path, "impedance.k_tra");
    }

    #[test]
    fn syntax_error_has_a_line() {
        let err = parse("[can\n").unwrap_err();
        assert_eq!(err.field_errors()[0].line_col.map(|l| l.0), Some(1));
    }

    #[test]
    fn all_errors_are_listed() {
        let src = "[watchdog]\nstatus_timeout_ms = 50\nheartbeat_consumer_ms = 10\n\
                   [base.node_ids]\nfront_left = 1\nfront_right = 1\nrear_left = 3\nrear_right = 200\n\
                   [lcm]\nurl = \"udpm://10.0.0.1:7667\"\n[lcm.channels]\nmoca_stop = \"PANDA_STATUS\"\n";
        let err = parse(src).unwrap_err();
        let paths: Vec<_> = err.field_errors().iter().map(|e| e.path.as_str()).collect();
        for want in [
            "watchdog.status_timeout_ms",
            "watchdog.heartbeat_consumer_ms",
            "base.node_ids.front_right",
            "base.node_ids.rear_right",
            "lcm.url",
            "lcm.channels.moca_stop",
        ] {
            assert!(paths.contains(&want), "{want} missing from {paths:?}");
        }
        assert!(
            err.field_errors().iter().all(|e| e.line_col.is_some()),
            "{err}"
        );
    }

    #[test]
    fn torque_limit_above_franka_refused() {
        let err = parse("[limits.arm]\ntau_max = [87, 87, 87, 87, 12, 12, 13]\n").unwrap_err();
        assert_eq!(err.field_errors()[0].path, "limits.arm.tau_max[6]");
    }

    #[test]
    fn lcm_urls() {
        assert!(check_lcm_url("udpm://239.255.76.67:7667?ttl=0").is_ok());
        assert!(check_lcm_url("memq://").is_ok());
        assert!(check_lcm_url("udpm://239.255.76.67:7667?ttl=300").is_err());
        assert!(check_lcm_url("udpm://127.0.0.1:7667").is_err());
        assert!(check_lcm_url("tcp://x").is_err());
        assert!(check_lcm_url("239.255.76.67").is_err());
    }

    #[test]
    fn defaults_agree_with_the_controller() {
        let c = Config::default();
        for m in Mode::ALL {
            assert_eq!(
                c.mode_params(m),
                controller::modes::ModeParams::table2(m),
                "{m}"
            );
            assert_eq!(m, m);
        }
        assert_eq!(
            c.nullspace_config(),
            controller::nullspace::NullspaceConfig::default()
        );
        assert_eq!(c.arm_limits(), controller::limits::ArmLimits::default());
        assert_eq!(c.stiffness(), controller::impedance::default_stiffness());
        assert_eq!(c.model_config(), controller::model::ModelConfig::default());
        let cc = c.controller_config(Mode::Mlm);
        let want = controller::controller::ControllerConfig {
            initial_mode: controller::modes::Mode::Mlm,
            base_limits: cc.base_limits,
            ..Default::default()
        };
        assert_eq!(cc, want);
        assert!(cc.validate().is_ok());
        let model = c.load_model().expect("the shipped URDF loads");
        assert_eq!(model.tcp_link.as_str(), controller::model::DEFAULT_TCP_LINK);
    }

    #[test]
    fn master_config_follows_the_file() {
        let c = parse(
            "[can]\nheartbeat_producer_ms = 25\nmode_of_operation = \"profile_velocity\"\n\
             [watchdog]\nheartbeat_consumer_ms = 80\n[base.node_ids]\nfront_left = 11\n\
             front_right = 12\nrear_left = 13\nrear_right = 14\n",
        )
        .unwrap();
        let m = c.master_config().unwrap();
        assert_eq!(m.nodes.map(|n| n.get()), [11, 12, 13, 14]);
        assert_eq!((m.heartbeat_producer_ms, m.heartbeat_consumer_ms), (25, 80));
        assert_eq!(
            m.mode_of_operation,
            protocol::can::od::MODE_PROFILE_VELOCITY
        );
        let d = Config::default().master_config().unwrap();
        assert_eq!(
            d.mode_of_operation,
            protocol::can::od::MODE_CYCLIC_SYNC_VELOCITY
        );
    }

    #[test]
    fn line_col_counts_from_one() {
        assert_eq!(line_col("ab\ncd", 0), (1, 1));
        assert_eq!(line_col("ab\ncd", 4), (2, 2));
    }

    /// The file's default for the external wrench gain is the controller's (the paper's
    /// behaviour: tau_v_ext of eq. 2 drives the base), so a file that leaves it out behaves as
    /// the controller documents.
    #[test]
    fn external_wrench_gain_default_is_the_controllers() {
        let want = controller::controller::ControllerConfig::default().external_wrench_gain;
        assert_eq!(AdmittanceSection::default().external_wrench_gain, want);
        let c = parse("[base_admittance]\nm_v = [40.0, 40.0, 8.0]\n").unwrap();
        assert_eq!(c.base_admittance.external_wrench_gain, want);
        assert_eq!(c.controller_config(Mode::Clm).external_wrench_gain, want);
        assert_eq!(want, 1.0);
    }

    /// A configured e-stop is accepted only by a build that can read it (the `gpio` feature,
    /// on by default); without the feature the file is refused with the field, line and why.
    /// `cargo test -p bridge --lib --no-default-features config::` runs the refusing side.
    #[test]
    fn safety_lines_need_the_gpio_feature() {
        let r =
            parse("[safety]\nestop = { chip = \"/dev/gpiochip0\", line = 17, active = \"low\" }\n");
        if cfg!(feature = "gpio") {
            assert!(r.is_ok(), "{r:?}");
        } else {
            let err = r.unwrap_err();
            let fe = &err.field_errors()[0];
            assert_eq!(fe.path, "safety.estop");
            assert!(
                fe.reason.contains("without the `gpio` feature"),
                "{}",
                fe.reason
            );
            assert_eq!(fe.line_col.map(|l| l.0), Some(2));
            assert!(err.to_string().starts_with("test.toml:2:"), "{err}");
        }
    }
}
