//! The wheel drives' sections: `[base]` (geometry, drive units, node-ids) and `[can]` (the
//! bus and the CANopen master's options).

use std::fmt;

use serde::de::{self, Deserializer, Visitor};
use serde::Deserialize;

use moca_core::drives::{Drives, PerWheel, Wheel};

use crate::{Errors, VelocityUnit};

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
    /// How the drives' identity (0x1000, 0x1018:01..04), read at start-up, is checked against
    /// `[base.identity]`: "strict" (a mismatch refuses start-up), "warn" (default: a mismatch
    /// is a warning) or "off" (not read).
    pub identity_check: IdentityCheckMode,
    /// `[base.identity]`: the drives' expected identity.
    pub identity: IdentitySection,
}

/// `identity_check` of `[base]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IdentityCheckMode {
    Off,
    #[default]
    Warn,
    Strict,
}

/// Expected values of a drive's identity objects (CiA 301); a missing one is not checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IdentityFields {
    /// 0x1000 device type.
    pub device_type: Option<u32>,
    /// 0x1018:01 vendor-id.
    pub vendor_id: Option<u32>,
    /// 0x1018:02 product code.
    pub product_code: Option<u32>,
    /// 0x1018:03 revision number.
    pub revision: Option<u32>,
    /// 0x1018:04 serial number.
    pub serial_number: Option<u32>,
}

impl IdentityFields {
    /// These fields, each missing one taken from `all`.
    pub fn or(&self, all: &IdentityFields) -> IdentityFields {
        IdentityFields {
            device_type: self.device_type.or(all.device_type),
            vendor_id: self.vendor_id.or(all.vendor_id),
            product_code: self.product_code.or(all.product_code),
            revision: self.revision.or(all.revision),
            serial_number: self.serial_number.or(all.serial_number),
        }
    }
}

/// `[base.identity]`: the fields of [`IdentityFields`] for every drive, and a sub-table per
/// wheel (`[base.identity.front_left]`, ...) whose fields override them for that drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IdentitySection {
    pub device_type: Option<u32>,
    pub vendor_id: Option<u32>,
    pub product_code: Option<u32>,
    pub revision: Option<u32>,
    pub serial_number: Option<u32>,
    pub front_left: IdentityFields,
    pub front_right: IdentityFields,
    pub rear_left: IdentityFields,
    pub rear_right: IdentityFields,
}

impl IdentitySection {
    /// The expected identity of each wheel's drive, in [`Wheel::ALL`] order.
    pub fn per_wheel(&self) -> PerWheel<IdentityFields> {
        let all = IdentityFields {
            device_type: self.device_type,
            vendor_id: self.vendor_id,
            product_code: self.product_code,
            revision: self.revision,
            serial_number: self.serial_number,
        };
        [
            self.front_left,
            self.front_right,
            self.rear_left,
            self.rear_right,
        ]
        .map(|w| w.or(&all))
    }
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
            identity_check: IdentityCheckMode::Warn,
            identity: IdentitySection::default(),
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
    /// The drives' preferred mode of operation (0x6060): a drive whose supported drive modes
    /// (0x6502) lack it gets the other velocity mode.
    pub mode_of_operation: DriveMode,
    /// Write the PDO mapping at start-up (off for drives that store theirs).
    pub configure_pdo_mapping: bool,
    /// Profile acceleration 0x6083 written to a drive in profile velocity mode, the drive's
    /// velocity units per second (> 0).
    pub profile_acceleration: u32,
    /// Profile deceleration 0x6084 written to a drive in profile velocity mode (> 0).
    pub profile_deceleration: u32,
    /// A drive still in fault after a reset edge (under-voltage: the motor power is off) gets
    /// it again after this, ms, doubling up to `fault_reset_retry_max_ms` (0: no retries).
    pub fault_reset_retry_ms: u32,
    /// The longest wait between two reset edges, ms.
    pub fault_reset_retry_max_ms: u32,
    /// Entries of a drive's error history (0x1003) read after a fault EMCY (0-8, 0: none).
    pub error_history_len: u8,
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
            // 300 000 counts/s^2: 19 wheel rad/s^2 with the default 4096 counts x 24:1, well
            // above what [limits.base] lets the controller ask for, so the drive's ramp does
            // not add lag to the commanded one.
            profile_acceleration: 300_000,
            profile_deceleration: 300_000,
            fault_reset_retry_ms: 1000,
            fault_reset_retry_max_ms: 10_000,
            error_history_len: 8,
        }
    }
}

impl CanSection {
    /// The base cycle rate, Hz, given the 1 kHz tick.
    pub fn base_rate_hz(&self) -> f64 {
        1000.0 / self.base_divider.max(1) as f64
    }
}

impl BaseSection {
    /// The checks of `[base]`: geometry, units, wheel directions and node-ids.
    pub(crate) fn validate(&self, e: &mut Errors) {
        e.in_range("base.wheel_radius", self.wheel_radius, 0.01, 1.0);
        e.in_range("base.lx", self.lx, 0.01, 2.0);
        e.in_range("base.ly", self.ly, 0.01, 2.0);
        e.in_range("base.gear_ratio", self.gear_ratio, 0.01, 10_000.0);
        if self.encoder_counts_per_rev == 0 {
            e.push("base.encoder_counts_per_rev", "must be > 0");
        }
        for (i, &d) in self.wheel_direction.iter().enumerate() {
            if d != 1 && d != -1 {
                e.push(
                    format!("base.wheel_direction[{i}]"),
                    format!("must be 1 or -1, got {d}"),
                );
            }
        }
        self.node_ids.validate(e);
        let per_wheel = self.identity.per_wheel();
        if self.identity_check == IdentityCheckMode::Strict
            && per_wheel.iter().all(|f| *f == IdentityFields::default())
        {
            e.push(
                "base.identity_check",
                "\"strict\" needs an expected identity: set [base.identity] (e.g. vendor_id, product_code) or per wheel [base.identity.front_left] (e.g. serial_number)",
            );
        }
        if self.identity_check == IdentityCheckMode::Off
            && per_wheel.iter().any(|f| *f != IdentityFields::default())
        {
            e.push(
                "base.identity_check",
                "\"off\" does not read the identity, so [base.identity] would not be checked: use \"warn\" or \"strict\", or remove [base.identity]",
            );
        }
    }
}

impl WheelNodeIds {
    /// The checks of `[base.node_ids]`: valid CANopen node-ids, each used once.
    fn validate(&self, e: &mut Errors) {
        let ids = self.as_array();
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
    }
}

impl CanSection {
    /// The checks of `[can]` on its own (the heartbeat against `[watchdog]` is a
    /// cross-section check of [`crate::Config`]).
    pub(crate) fn validate(&self, e: &mut Errors) {
        let i = &self.interface;
        if i.is_empty() || i.len() > 15 || i.contains(['/', ' ']) {
            e.push(
                "can.interface",
                format!(
                    "'{i}' is not a network interface name (1 to 15 characters, no '/' or space)"
                ),
            );
        }
        if !(10_000..=1_000_000).contains(&self.bitrate) {
            e.push(
                "can.bitrate",
                format!(
                    "must be in 10000..=1000000 bit/s (classic CAN), got {}",
                    self.bitrate
                ),
            );
        }
        if !(1..=1000).contains(&self.base_divider) {
            e.push(
                "can.base_divider",
                format!("must be in 1..=1000 ticks, got {}", self.base_divider),
            );
        }
        if self.heartbeat_producer_ms == 0 {
            e.push(
                "can.heartbeat_producer_ms",
                "must be > 0 (0 turns the drives' heartbeat off)",
            );
        }
        if self.sdo_timeout_ms == 0 {
            e.push("can.sdo_timeout_ms", "must be > 0");
        }
        if self.boot_timeout_ms == 0 {
            e.push("can.boot_timeout_ms", "must be > 0");
        }
        if self.profile_acceleration == 0 {
            e.push("can.profile_acceleration", "must be > 0 (0x6083)");
        }
        if self.profile_deceleration == 0 {
            e.push("can.profile_deceleration", "must be > 0 (0x6084)");
        }
        if !(self.max_bus_load > 0.0 && self.max_bus_load <= 1.0) {
            e.push(
                "can.max_bus_load",
                format!("must be in (0, 1], got {}", self.max_bus_load),
            );
        }
        if self.fault_reset_retry_ms > 0
            && self.fault_reset_retry_max_ms < self.fault_reset_retry_ms
        {
            e.push(
                "can.fault_reset_retry_max_ms",
                format!(
                    "must be at least can.fault_reset_retry_ms ({}), got {}",
                    self.fault_reset_retry_ms, self.fault_reset_retry_max_ms
                ),
            );
        }
        let most = moca_core::canopen_master::ERROR_HISTORY_LEN;
        if self.error_history_len as usize > most {
            e.push(
                "can.error_history_len",
                format!("must be in 0..={most}, got {}", self.error_history_len),
            );
        }
    }
}
