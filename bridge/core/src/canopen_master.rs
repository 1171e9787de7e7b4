//! The CANopen master for the base's wheel drives: pure logic, no I/O. The bridge's loop owns the
//! socket: it passes every received frame to [`CanopenMaster::on_frame`], calls
//! [`CanopenMaster::tick`] every loop tick (timeouts, configuration SDOs, NMT) and
//! [`CanopenMaster::cycle`] every base cycle (SYNC + RPDO1s), and sends the frames they return.
//! Nothing here allocates after construction (heapless buffers).
//!
//! Sequence per drive: NMT reset communication (all nodes) -> wait for the boot-up message ->
//! expedited SDO configuration ([`config_step`]: the identity 0x1000 and 0x1018:01..04, read
//! and checked ([`IdentityCheck`]), producer heartbeat 0x1017, supported drive modes 0x6502
//! read and the mode chosen ([`choose_mode`]), mode of operation 0x6060 with its objects (CSV:
//! interpolation time period 0x60C2:01/02; PV: profile acceleration and deceleration 0x6083,
//! 0x6084; each read back), the product's PDO mapping with the CiA 301 procedure, the RPDO timeout 0x1400:05,
//! read-back of 0x6061; the drive's protection against a silent master: heartbeat consumer
//! 0x1016:01 watching the master's heartbeat, abort connection option 0x6007 = quick stop,
//! quick-stop option 0x605A and deceleration 0x6085, each read back, each skipped with a
//! warning by a drive that lacks it) -> NMT start; the master's own heartbeat from then on
//! once every drive is configured -> the CiA 402 path to operation enabled through RPDO1's
//! controlword when enabling is requested -> velocity targets in operation enabled only.
//! Heartbeat consumer: a drive whose heartbeat is older than the consumer time is lost. EMCY
//! messages are decoded and classified by code and error register (`EmcySeverity`): a warning
//! is counted and reported, a fault latched and followed by a read of the drive's error history
//! 0x1003 on an SDO path of its own. Any fault is latched per drive until [`fault_reset`]
//! (which also performs the drive's two-step fault reset, retried with a backoff while the
//! drive stays in fault) clears what has recovered; while any
//! drive has a latched fault, every drive is quick-stopped (a mecanum base must not run on three
//! wheels) and no target velocity is sent.
//!
//! [`fault_reset`]: CanopenMaster::fault_reset

use core::time::Duration;
use heapless::{Deque, Vec};
use protocol::can::cia402::{
    next_controlword_to_enable, stop_controlword, Command, Controlword, State, Statusword,
};
use protocol::can::emcy::{EmcyRepr, EmcySeverity, PRE_DEFINED_ERROR_FIELD};
use protocol::can::message::RawFrame;
use protocol::can::nmt::{NmtCommand, NmtRepr, NmtState, NmtTarget, SyncRepr};
use protocol::can::pdo::{self, Rpdo1Repr};
use protocol::can::sdo::{AbortCode, Expedited, SdoRequest, SdoResponse};
use protocol::can::{cob, od, CanId, Message, NodeId};

/// Frames to send from one call (at most one per drive plus SYNC/NMT).
pub type MasterOut = Vec<RawFrame, 16>;

/// The master's configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MasterConfig<const N: usize> {
    pub nodes: [NodeId; N],
    /// Written to each drive's 0x1017, ms (> 0).
    pub heartbeat_producer_ms: u16,
    /// A heartbeat older than this is a lost drive, ms (longer than the producer time).
    pub heartbeat_consumer_ms: u16,
    /// Time for one SDO answer, ms.
    pub sdo_timeout_ms: u32,
    /// Retries of a timed-out SDO request before the drive is failed.
    pub sdo_retries: u8,
    /// Time from `start` to each drive's boot-up message, ms.
    pub boot_timeout_ms: u32,
    /// 0x6060: 9 cyclic synchronous velocity (default) or 3 profile velocity: the preferred
    /// mode. A drive whose 0x6502 (supported drive modes) lacks it gets the other velocity mode
    /// ([`choose_mode`]); one without 0x6502 gets this one.
    pub mode_of_operation: i8,
    /// Write the product's PDO mapping (off for drives whose mapping is stored already).
    pub configure_pdo_mapping: bool,
    /// RPDO timeout written to each drive's 0x1400:05, ms: a drive that hears no RPDO1 for
    /// this long faults and stops (the master or its loop died). 0 leaves it unset.
    pub rpdo_timeout_ms: u16,
    /// The master's node-id on the bus: its heartbeat is 0x700 + this.
    pub master_node_id: u8,
    /// The master's heartbeat period, ms (0: none, and the drives are not told to watch it).
    pub master_heartbeat_ms: u16,
    /// Each drive's consumer time for the master's heartbeat (0x1016:01), ms: a drive that
    /// hears none for this long reacts as 0x6007 says (the master died: SIGKILL, a crash, a
    /// cable). Longer than a few master periods.
    pub master_consumer_ms: u16,
    /// 0x6007 abort connection option code (3: quick stop).
    pub abort_connection_option: i16,
    /// 0x605A quick-stop option code (2: stop on the quick-stop ramp, then switch on
    /// disabled), the same on every drive so that the base stops straight.
    pub quick_stop_option: i16,
    /// 0x6085 quick-stop deceleration, the drive's velocity units per second.
    pub quick_stop_deceleration: u32,
    /// How the identity read at configuration (0x1000, 0x1018:01..04) is checked against
    /// `identity` (default [`IdentityCheck::Warn`]).
    pub identity_check: IdentityCheck,
    /// The identity each drive is expected to have, in the order of `nodes` (a `None` field is
    /// not checked; all `None` by default).
    pub identity: [Identity; N],
    /// 0x6083 profile acceleration written in profile velocity mode, the drive's velocity
    /// units per second.
    pub profile_acceleration: u32,
    /// 0x6084 profile deceleration written in profile velocity mode.
    pub profile_deceleration: u32,
    /// The base cycle period (SYNC to SYNC), µs: written to 0x60C2 in cyclic synchronous
    /// velocity mode ([`interpolation_time_period`]).
    pub cycle_period_us: u32,
    /// On a fault EMCY, read this many entries of the drive's pre-defined error field 0x1003
    /// (its newest first) by SDO and report them ([`MasterEvent::ErrorHistory`]); at most
    /// [`ERROR_HISTORY_LEN`], 0: not read.
    pub error_history_len: u8,
    /// A drive that stays in CiA 402 fault after a reset edge (an under-voltage fault while the
    /// motor power is off) gets the edge again after this, ms, doubling each time up to
    /// `fault_reset_retry_max_ms` (as Robotnik's robotnik_base_hw `auto_recovery` retries,
    /// there every 10 s), until it resets or the request changes. 0: one edge, no retries.
    pub fault_reset_retry_ms: u32,
    /// The longest wait between two reset edges, ms.
    pub fault_reset_retry_max_ms: u32,
}

/// The mode of operation for a drive: `preferred` (0x6060 code) where 0x6502 (`supported`,
/// CiA 402 supported drive modes) has its bit, else the other velocity mode it has (cyclic
/// synchronous velocity, bit 8, before profile velocity, bit 2); `preferred` when the drive
/// has no 0x6502 (`None`), neither velocity mode, or `preferred` is no velocity mode (its
/// 0x6060 write or read-back then fails).
pub fn choose_mode(preferred: i8, supported: Option<u32>) -> i8 {
    let Some(bits) = supported else {
        return preferred;
    };
    let bit = |m: i8| match m {
        od::MODE_CYCLIC_SYNC_VELOCITY => od::SUPPORTS_CYCLIC_SYNC_VELOCITY,
        od::MODE_PROFILE_VELOCITY => od::SUPPORTS_PROFILE_VELOCITY,
        _ => 0,
    };
    if bit(preferred) == 0 {
        return preferred; // not a velocity mode: as configured (the drive will refuse it)
    }
    [
        preferred,
        od::MODE_CYCLIC_SYNC_VELOCITY,
        od::MODE_PROFILE_VELOCITY,
    ]
    .into_iter()
    .find(|&m| bits & bit(m) != 0)
    .unwrap_or(preferred)
}

/// 0x60C2 (CiA 402 interpolation time period) of a period of `us` µs: (value 0x60C2:01,
/// index 0x60C2:02) with value x 10^index s = the period; milliseconds (index -3) when the
/// period is a whole number of them up to 255 ms, else the finest index whose value fits
/// (rounded).
pub fn interpolation_time_period(us: u32) -> (u8, i8) {
    if us.is_multiple_of(1000) && us / 1000 <= 255 {
        return ((us / 1000) as u8, -3);
    }
    let (mut v, mut index) = (us, -6i8);
    while v > 255 {
        v = (v + 5) / 10;
        index += 1;
    }
    (v as u8, index)
}

/// How strictly the master checks each drive's identity against the configured one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IdentityCheck {
    /// Not read.
    Off,
    /// Read and reported ([`MasterEvent::Identity`]); a mismatch is a warning
    /// ([`MasterEvent::IdentityMismatch`]) and an object the drive lacks is skipped.
    Warn,
    /// Read; a mismatch fails the drive ([`DriveFault::IdentityMismatch`]) and start-up is
    /// refused (no NMT start). An object with an expected value must exist; one without is
    /// skipped with a warning when the drive lacks it.
    Strict,
}

/// One object of a drive's identity (CiA 301).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IdentityObject {
    /// 0x1000 device type.
    DeviceType,
    /// 0x1018:01 vendor-id (assigned by CiA).
    VendorId,
    /// 0x1018:02 product code.
    ProductCode,
    /// 0x1018:03 revision number.
    Revision,
    /// 0x1018:04 serial number.
    SerialNumber,
}

impl IdentityObject {
    /// In the order the master reads them.
    pub const ALL: [IdentityObject; 5] = [
        IdentityObject::DeviceType,
        IdentityObject::VendorId,
        IdentityObject::ProductCode,
        IdentityObject::Revision,
        IdentityObject::SerialNumber,
    ];
    /// (index, sub-index) in the object dictionary.
    pub const fn address(self) -> (u16, u8) {
        match self {
            IdentityObject::DeviceType => (od::DEVICE_TYPE, 0),
            IdentityObject::VendorId => (od::IDENTITY, 1),
            IdentityObject::ProductCode => (od::IDENTITY, 2),
            IdentityObject::Revision => (od::IDENTITY, 3),
            IdentityObject::SerialNumber => (od::IDENTITY, 4),
        }
    }
    /// Its name with its object number, for messages.
    pub const fn name(self) -> &'static str {
        match self {
            IdentityObject::DeviceType => "device type 0x1000",
            IdentityObject::VendorId => "vendor-id 0x1018:01",
            IdentityObject::ProductCode => "product code 0x1018:02",
            IdentityObject::Revision => "revision number 0x1018:03",
            IdentityObject::SerialNumber => "serial number 0x1018:04",
        }
    }
}

/// A drive's identity (CiA 301 0x1000 and 0x1018:01..04): as read (`None`: not read, or the
/// drive lacks it) or as expected (`None`: not checked).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Identity {
    pub device_type: Option<u32>,
    pub vendor_id: Option<u32>,
    pub product_code: Option<u32>,
    pub revision: Option<u32>,
    pub serial_number: Option<u32>,
}

impl Identity {
    pub fn get(&self, o: IdentityObject) -> Option<u32> {
        *self.field(o)
    }
    pub fn set(&mut self, o: IdentityObject, v: Option<u32>) {
        *self.field_mut(o) = v;
    }
    fn field(&self, o: IdentityObject) -> &Option<u32> {
        match o {
            IdentityObject::DeviceType => &self.device_type,
            IdentityObject::VendorId => &self.vendor_id,
            IdentityObject::ProductCode => &self.product_code,
            IdentityObject::Revision => &self.revision,
            IdentityObject::SerialNumber => &self.serial_number,
        }
    }
    fn field_mut(&mut self, o: IdentityObject) -> &mut Option<u32> {
        match o {
            IdentityObject::DeviceType => &mut self.device_type,
            IdentityObject::VendorId => &mut self.vendor_id,
            IdentityObject::ProductCode => &mut self.product_code,
            IdentityObject::Revision => &mut self.revision,
            IdentityObject::SerialNumber => &mut self.serial_number,
        }
    }
}

impl<const N: usize> MasterConfig<N> {
    pub fn new(nodes: [NodeId; N]) -> Self {
        MasterConfig {
            nodes,
            heartbeat_producer_ms: 20,
            heartbeat_consumer_ms: 50,
            sdo_timeout_ms: 100,
            sdo_retries: 2,
            boot_timeout_ms: 2000,
            mode_of_operation: od::MODE_CYCLIC_SYNC_VELOCITY,
            configure_pdo_mapping: true,
            rpdo_timeout_ms: 100,
            master_node_id: 127,
            master_heartbeat_ms: 20,
            master_consumer_ms: 100,
            abort_connection_option: od::ABORT_CONNECTION_QUICK_STOP,
            quick_stop_option: 2,
            quick_stop_deceleration: 300_000,
            identity_check: IdentityCheck::Warn,
            identity: [Identity::default(); N],
            profile_acceleration: 300_000,
            profile_deceleration: 300_000,
            cycle_period_us: 10_000,
            error_history_len: ERROR_HISTORY_LEN as u8,
            fault_reset_retry_ms: 1000,
            fault_reset_retry_max_ms: 10_000,
        }
    }
}

/// Most entries of a drive's pre-defined error field (0x1003) the master reads.
pub const ERROR_HISTORY_LEN: usize = 8;

/// How a read of a drive's pre-defined error field ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HistoryOutcome {
    /// Every entry asked for was read.
    Complete,
    /// The drive aborted the read (no 0x1003, or fewer entries than sub 0 said): the entries
    /// read before it are kept.
    Aborted(AbortCode),
    /// The drive did not answer after the SDO retries.
    TimedOut,
    /// Sub 0 was out of CiA 301's range (more than 254): counted as malformed, then read up to
    /// [`MasterConfig::error_history_len`] entries.
    BadCount,
}

/// A drive's pre-defined error field (CiA 301 0x1003) as read after a fault EMCY.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ErrorHistory {
    /// Sub 0: the number of errors the drive has recorded (as it said, 0 when unread).
    pub count: u8,
    /// Entries read, newest first: error code in the low 16 bits, manufacturer information in
    /// the high 16 bits. Only `errors[..read]` are valid.
    pub errors: [u32; ERROR_HISTORY_LEN],
    /// How many entries were read.
    pub read: u8,
    pub outcome: HistoryOutcome,
}

impl ErrorHistory {
    fn new() -> Self {
        ErrorHistory {
            count: 0,
            errors: [0; ERROR_HISTORY_LEN],
            read: 0,
            outcome: HistoryOutcome::Complete,
        }
    }
    /// The error codes read (low 16 bits of each entry), newest first.
    pub fn codes(&self) -> impl Iterator<Item = u16> + '_ {
        self.errors[..(self.read as usize).min(ERROR_HISTORY_LEN)]
            .iter()
            .map(|e| *e as u16)
    }
}

/// A read of 0x1003 in progress: the sub-index asked for, when, retries, what was read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct HistoryRead {
    sub: u8,
    /// Entries to read (from sub 0, bounded).
    want: u8,
    sent: Duration,
    tries: u8,
    history: ErrorHistory,
}

/// Where a drive is in the master's sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DrivePhase {
    /// Before `start`.
    Idle,
    /// Waiting for the boot-up message.
    WaitBoot,
    /// SDO configuration, at this step of [`config_step`].
    Configuring(u8),
    /// Configured, waiting for the others before NMT start.
    Configured,
    /// NMT start sent: PDOs flow.
    Operational,
    /// Failed during boot or configuration: needs a new `start`.
    Failed,
}

/// Why the master considers a drive faulty (latched until `fault_reset`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriveFault {
    /// No boot-up message within the boot timeout.
    BootTimeout,
    /// An SDO request was not answered after all retries.
    SdoTimeout { index: u16, subindex: u8 },
    /// The drive aborted a configuration SDO.
    SdoAbort {
        index: u16,
        subindex: u8,
        code: AbortCode,
    },
    /// The mode of operation display does not show the configured mode.
    ModeMismatch { expected: i8, got: i8 },
    /// No heartbeat within the consumer time.
    HeartbeatLost,
    /// A boot-up message or a heartbeat in another NMT state while running.
    UnexpectedNmtState(NmtState),
    /// A boot-up message after the drive was configured: it rebooted (a brown-out, a reset),
    /// lost its configuration and is configured again; `fault_reset` clears it once it is.
    Rebooted,
    /// An EMCY with a non-zero error code.
    Emcy { error_code: u16 },
    /// The drive reports CiA 402 fault.
    DriveFault,
    /// The drive left operation enabled while enabled was requested.
    LeftOperationEnabled(State),
    /// Strict identity check: the drive at this node-id is not the configured one.
    IdentityMismatch {
        object: IdentityObject,
        expected: u32,
        found: u32,
    },
}

impl DriveFault {
    /// A sentence a person can act on.
    pub fn describe(&self) -> &'static str {
        match self {
            DriveFault::BootTimeout => {
                "no boot-up message: check power, wiring, node-id and bit rate"
            }
            DriveFault::SdoTimeout { .. } => "the drive does not answer SDO requests",
            DriveFault::SdoAbort { .. } => "the drive refused a configuration value (SDO abort)",
            DriveFault::ModeMismatch { .. } => {
                "the drive does not accept the velocity mode of operation"
            }
            DriveFault::HeartbeatLost => "heartbeat lost: the drive or its CAN link is down",
            DriveFault::UnexpectedNmtState(_) => "the drive changed NMT state on its own",
            DriveFault::Rebooted => {
                "the drive rebooted (boot-up message mid-run: a brown-out or a reset; check its supply): configured again, MOCA_RESUME re-enables it"
            }
            DriveFault::Emcy { .. } => "the drive sent an emergency message",
            DriveFault::DriveFault => "the drive is in CiA 402 fault",
            DriveFault::LeftOperationEnabled(_) => "the drive left operation enabled",
            DriveFault::IdentityMismatch { .. } => {
                "the drive at this node-id is not the configured one (identity mismatch: swapped cables, a wrong node-id or a replaced drive); start-up refused"
            }
        }
    }
}

/// The fault as a person reads it: what was found first (an identity mismatch names the object,
/// what the configuration expects and what the drive answered), then what to do about it. Other
/// faults: [`DriveFault::describe`] with the details in Rust's notation.
impl core::fmt::Display for DriveFault {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            DriveFault::IdentityMismatch {
                object,
                expected,
                found,
            } => write!(
                f,
                "{} is 0x{found:X}, the configuration expects 0x{expected:X}: {}",
                object.name(),
                self.describe()
            ),
            other => write!(f, "{} ({other:?})", other.describe()),
        }
    }
}

/// Something the bridge should log or act on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MasterEvent {
    BootUp(NodeId),
    Configured(NodeId),
    /// NMT start sent to all drives.
    Started,
    StateChanged {
        node: NodeId,
        from: Option<State>,
        to: Option<State>,
    },
    Emcy {
        node: NodeId,
        emcy: EmcyRepr,
    },
    Fault {
        node: NodeId,
        fault: DriveFault,
    },
    /// `fault_reset` cleared the drive's latched faults.
    FaultCleared(NodeId),
    /// A configured drive sent a boot-up message (it rebooted): the configuration starts again.
    Rebooted(NodeId),
    /// The drive lacks an optional object (it answered "no such object"): skipped.
    OptionalSkipped {
        node: NodeId,
        index: u16,
        subindex: u8,
    },
    /// The identity read at configuration (also in [`DriveStatus::identity`]).
    Identity {
        node: NodeId,
        identity: Identity,
    },
    /// The mode of operation chosen for the drive (0x6060 code) from its supported drive modes
    /// 0x6502 (`None`: it has no 0x6502, and keeps the configured mode: a warning).
    ModeChosen {
        node: NodeId,
        mode: i8,
        supported: Option<u32>,
    },
    /// Identity check "warn": the drive's identity differs from the configured one (in
    /// "strict" this is [`DriveFault::IdentityMismatch`] instead).
    IdentityMismatch {
        node: NodeId,
        object: IdentityObject,
        expected: u32,
        found: u32,
    },
    /// A warning-class EMCY ([`EmcySeverity::Warning`]): counted (`count`: this drive's
    /// warnings so far), no stop.
    EmcyWarning {
        node: NodeId,
        emcy: EmcyRepr,
        count: u32,
    },
    /// The drive's pre-defined error field (0x1003), read after a fault EMCY.
    ErrorHistory {
        node: NodeId,
        history: ErrorHistory,
    },
    /// The drive stayed in fault after the previous reset edge: edge number `attempt` (2, 3,
    /// ...) is sent now, the next one in `next_in_ms` if this one fails too;
    /// `voltage_enabled` is statusword bit 4 (clear: its power stage has no supply).
    FaultResetRetry {
        node: NodeId,
        attempt: u32,
        next_in_ms: u32,
        voltage_enabled: bool,
    },
    /// Statusword bit 4 (voltage enabled) or bit 9 (remote) changed, or the first statusword
    /// has one of them clear: their new values.
    PowerBits {
        node: NodeId,
        voltage_enabled: bool,
        remote: bool,
    },
}

/// What the master knows of one drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveStatus {
    pub node: NodeId,
    pub phase: DrivePhase,
    /// From the last heartbeat.
    pub nmt: Option<NmtState>,
    pub statusword: Option<u16>,
    pub state: Option<State>,
    /// 0x606C from TPDO1, counts/s.
    pub velocity_actual: i32,
    /// 0x6064 from TPDO2, counts.
    pub position_actual: i32,
    /// TPDO1 frames received (freshness check for callers).
    pub tpdo1_count: u32,
    /// TPDO2s received (wrapping): a new count means a fresh position actual value.
    pub tpdo2_count: u32,
    pub last_emcy: Option<EmcyRepr>,
    /// An EMCY with a non-zero code that no error reset EMCY has cleared.
    pub emcy_active: bool,
    /// The first latched fault.
    pub fault: Option<DriveFault>,
    /// The controlword last sent.
    pub controlword: Controlword,
    /// The target velocity last sent.
    pub target_sent: i32,
    last_heartbeat: Option<Duration>,
    heartbeat_lost: bool,
    sdo_pending: Option<(SdoRequest, Duration, u8)>,
    phase_since: Duration,
    /// The identity read at configuration (0x1000, 0x1018:01..04; `None` where not read).
    pub identity: Identity,
    /// 0x6502 supported drive modes as read (`None`: not yet, or the drive has none).
    pub supported_modes: Option<u32>,
    /// The mode of operation chosen for it (0x6060 code), once 0x6502 was asked.
    pub mode: Option<i8>,
    /// Warning-class EMCYs received ([`EmcySeverity::Warning`]), wrapping.
    pub emcy_warnings: u32,
    /// The last read of the drive's pre-defined error field (0x1003), after a fault EMCY.
    pub error_history: Option<ErrorHistory>,
    /// A read of 0x1003 in progress (its own SDO path, apart from the configuration's).
    history_read: Option<HistoryRead>,
    /// Fault-reset edges sent since the last `fault_reset` (0: none yet).
    pub reset_attempts: u32,
    /// A fault reset in progress: when the next edge is due (`None`: at once).
    reset_retry: Option<Option<Duration>>,
}

impl DriveStatus {
    fn new(node: NodeId) -> Self {
        DriveStatus {
            node,
            phase: DrivePhase::Idle,
            nmt: None,
            statusword: None,
            state: None,
            velocity_actual: 0,
            position_actual: 0,
            tpdo1_count: 0,
            tpdo2_count: 0,
            last_emcy: None,
            emcy_active: false,
            fault: None,
            controlword: Controlword(0),
            target_sent: 0,
            last_heartbeat: None,
            heartbeat_lost: false,
            sdo_pending: None,
            phase_since: Duration::ZERO,
            identity: Identity::default(),
            supported_modes: None,
            mode: None,
            emcy_warnings: 0,
            error_history: None,
            history_read: None,
            reset_attempts: 0,
            reset_retry: None,
        }
    }
    pub fn heartbeat_lost(&self) -> bool {
        self.heartbeat_lost
    }
    pub fn operation_enabled(&self) -> bool {
        self.state == Some(State::OperationEnabled)
    }
}

/// What the master asks of the drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Request {
    /// Disable voltage: no torque, wheels braked by the drive.
    Disabled,
    /// Walk the 402 path to operation enabled and follow the targets.
    Enabled,
    /// Quick stop (then stay stopped until `enable`).
    QuickStop,
}

/// One step of the SDO configuration of a drive: a download, or an upload whose value is checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConfigOp {
    Write {
        index: u16,
        subindex: u8,
        data: Expedited,
    },
    /// Read and expect this value (zero-extended).
    Expect {
        index: u16,
        subindex: u8,
        value: u32,
    },
    /// An object a drive may lack: written, then read back; a drive that answers "no such
    /// object" (or sub-index) skips it with a warning ([`MasterEvent::OptionalSkipped`]).
    Optional {
        index: u16,
        subindex: u8,
        data: Expedited,
        /// false: the write; true: its read-back.
        verify: bool,
    },
    /// Read one identity object and check it ([`MasterConfig::identity_check`]).
    ReadIdentity(IdentityObject),
    /// Read 0x6502 (supported drive modes) to choose the mode ([`choose_mode`]); a drive
    /// without it keeps the configured mode with a warning.
    ReadSupportedModes,
}

impl ConfigOp {
    fn request(&self) -> SdoRequest {
        match *self {
            ConfigOp::Write {
                index,
                subindex,
                data,
            } => SdoRequest::Download {
                index,
                subindex,
                data,
            },
            ConfigOp::Expect {
                index, subindex, ..
            } => SdoRequest::Upload { index, subindex },
            ConfigOp::Optional {
                index,
                subindex,
                data,
                verify: false,
            } => SdoRequest::Download {
                index,
                subindex,
                data,
            },
            ConfigOp::Optional {
                index,
                subindex,
                verify: true,
                ..
            } => SdoRequest::Upload { index, subindex },
            ConfigOp::ReadIdentity(o) => {
                let (index, subindex) = o.address();
                SdoRequest::Upload { index, subindex }
            }
            ConfigOp::ReadSupportedModes => SdoRequest::Upload {
                index: od::SUPPORTED_DRIVE_MODES,
                subindex: 0,
            },
        }
    }
}

/// Step `i` of the configuration of drive `node`, or `None` past the end, for a drive whose
/// 0x6502 is not known (the configured mode's steps).
pub fn config_step<const N: usize>(cfg: &MasterConfig<N>, node: NodeId, i: u8) -> Option<ConfigOp> {
    config_step_for(cfg, node, None, i)
}

/// Step `i` of the configuration of drive `node` whose supported drive modes (0x6502) are
/// `supported`: the steps after the 0x6502 read are those of the mode [`choose_mode`] picks
/// (the steps before it do not depend on it, so the sequence is one).
pub fn config_step_for<const N: usize>(
    cfg: &MasterConfig<N>,
    node: NodeId,
    supported: Option<u32>,
    i: u8,
) -> Option<ConfigOp> {
    let mode = choose_mode(cfg.mode_of_operation, supported);
    let w = |index, subindex, data| {
        Some(ConfigOp::Write {
            index,
            subindex,
            data,
        })
    };
    let cob = |base: u16| CanId::for_node(base, node).raw() as u32;
    const INVALID: u32 = 0x8000_0000;
    // Room for every step (the longest sequence is under 48; a test checks its length).
    let mut steps: Vec<ConfigOp, 64> = Vec::new();
    let mut push = |op: Option<ConfigOp>| {
        if let Some(op) = op {
            let _ = steps.push(op);
        }
    };
    // Who is there, before anything is written to it (CiA 301 0x1000, 0x1018).
    if cfg.identity_check != IdentityCheck::Off {
        for o in IdentityObject::ALL {
            push(Some(ConfigOp::ReadIdentity(o)));
        }
    }
    push(w(
        od::PRODUCER_HEARTBEAT_TIME,
        0,
        Expedited::from_u16(cfg.heartbeat_producer_ms),
    ));
    push(Some(ConfigOp::ReadSupportedModes));
    push(w(od::MODES_OF_OPERATION, 0, Expedited::from_i8(mode)));
    // The mode's own objects, each written and read back (skipped with a warning by a drive
    // that lacks it): CSV the SYNC period the drive interpolates over (0x60C2), PV the ramps of
    // its profile generator (0x6083, 0x6084).
    let mode_objects = if mode == od::MODE_CYCLIC_SYNC_VELOCITY {
        let (value, index) = interpolation_time_period(cfg.cycle_period_us);
        [
            (od::INTERPOLATION_TIME_PERIOD, 1, Expedited::from_u8(value)),
            (od::INTERPOLATION_TIME_PERIOD, 2, Expedited::from_i8(index)),
        ]
    } else {
        [
            (
                od::PROFILE_ACCELERATION,
                0,
                Expedited::from_u32(cfg.profile_acceleration),
            ),
            (
                od::PROFILE_DECELERATION,
                0,
                Expedited::from_u32(cfg.profile_deceleration),
            ),
        ]
    };
    if mode == od::MODE_CYCLIC_SYNC_VELOCITY || mode == od::MODE_PROFILE_VELOCITY {
        for (index, subindex, data) in mode_objects {
            for verify in [false, true] {
                push(Some(ConfigOp::Optional {
                    index,
                    subindex,
                    data,
                    verify,
                }));
            }
        }
    }
    if cfg.configure_pdo_mapping {
        let pdos: [(u16, u16, u16, u8, &[u32]); 3] = [
            (
                od::RPDO1_COMMUNICATION,
                od::RPDO1_MAPPING,
                cob::RPDO1,
                pdo::RPDO1_TRANSMISSION_TYPE,
                &pdo::RPDO1_MAPPING,
            ),
            (
                od::TPDO1_COMMUNICATION,
                od::TPDO1_MAPPING,
                cob::TPDO1,
                pdo::TPDO_TRANSMISSION_TYPE,
                &pdo::TPDO1_MAPPING,
            ),
            (
                od::TPDO2_COMMUNICATION,
                od::TPDO2_MAPPING,
                cob::TPDO2,
                pdo::TPDO_TRANSMISSION_TYPE,
                &pdo::TPDO2_MAPPING,
            ),
        ];
        for (comm, map, base, ttype, entries) in pdos {
            push(w(comm, 1, Expedited::from_u32(INVALID | cob(base))));
            push(w(map, 0, Expedited::from_u8(0)));
            for (k, e) in entries.iter().enumerate() {
                push(w(map, k as u8 + 1, Expedited::from_u32(*e)));
            }
            push(w(map, 0, Expedited::from_u8(entries.len() as u8)));
            push(w(comm, 2, Expedited::from_u8(ttype)));
            push(w(comm, 1, Expedited::from_u32(cob(base))));
        }
    }
    if cfg.rpdo_timeout_ms > 0 {
        push(w(
            od::RPDO1_COMMUNICATION,
            5,
            Expedited::from_u16(cfg.rpdo_timeout_ms),
        ));
    }
    // The drive's protection against a silent master (each written, then read back).
    if cfg.master_heartbeat_ms > 0 && cfg.master_consumer_ms > 0 {
        let opt = |index, subindex, data: Expedited| {
            [false, true].map(|verify| ConfigOp::Optional {
                index,
                subindex,
                data,
                verify,
            })
        };
        let consumer = ((cfg.master_node_id as u32 & 0x7F) << 16) | cfg.master_consumer_ms as u32;
        for op in opt(
            od::CONSUMER_HEARTBEAT_TIME,
            1,
            Expedited::from_u32(consumer),
        )
        .into_iter()
        .chain(opt(
            od::ABORT_CONNECTION_OPTION_CODE,
            0,
            Expedited::from_i16(cfg.abort_connection_option),
        )) {
            push(Some(op));
        }
    }
    for op in [
        (
            od::QUICK_STOP_OPTION_CODE,
            Expedited::from_i16(cfg.quick_stop_option),
        ),
        (
            od::QUICK_STOP_DECELERATION,
            Expedited::from_u32(cfg.quick_stop_deceleration),
        ),
    ] {
        for verify in [false, true] {
            push(Some(ConfigOp::Optional {
                index: op.0,
                subindex: 0,
                data: op.1,
                verify,
            }));
        }
    }
    push(Some(ConfigOp::Expect {
        index: od::MODES_OF_OPERATION_DISPLAY,
        subindex: 0,
        value: mode as u8 as u32,
    }));
    steps.get(i as usize).copied()
}

/// The CANopen master for `N` drives.
#[derive(Debug, Clone)]
pub struct CanopenMaster<const N: usize> {
    cfg: MasterConfig<N>,
    drives: [DriveStatus; N],
    request: Request,
    targets: [i32; N],
    started: bool,
    nmt_started: bool,
    events: Deque<MasterEvent, 64>,
    events_dropped: u32,
    unknown_frames: u64,
    malformed_frames: u64,
    /// When the master's last heartbeat went out.
    master_heartbeat_at: Option<Duration>,
}

impl<const N: usize> CanopenMaster<N> {
    pub fn new(cfg: MasterConfig<N>) -> Self {
        CanopenMaster {
            cfg,
            drives: cfg.nodes.map(DriveStatus::new),
            request: Request::Disabled,
            targets: [0; N],
            started: false,
            nmt_started: false,
            events: Deque::new(),
            events_dropped: 0,
            unknown_frames: 0,
            malformed_frames: 0,
            master_heartbeat_at: None,
        }
    }

    pub fn config(&self) -> &MasterConfig<N> {
        &self.cfg
    }
    pub fn drives(&self) -> &[DriveStatus; N] {
        &self.drives
    }
    pub fn request(&self) -> Request {
        self.request
    }
    /// Frames with identifiers the product does not use.
    pub fn unknown_frames(&self) -> u64 {
        self.unknown_frames
    }
    /// Frames on the product's identifiers that failed to parse.
    pub fn malformed_frames(&self) -> u64 {
        self.malformed_frames
    }
    /// Events lost because nobody popped them.
    pub fn events_dropped(&self) -> u32 {
        self.events_dropped
    }
    pub fn pop_event(&mut self) -> Option<MasterEvent> {
        self.events.pop_front()
    }
    /// NMT start has been sent (every drive configured).
    pub fn is_started(&self) -> bool {
        self.nmt_started
    }
    /// Every drive in operation enabled, none faulty.
    pub fn all_operation_enabled(&self) -> bool {
        self.drives
            .iter()
            .all(|d| d.operation_enabled() && d.fault.is_none())
    }
    /// The first drive with a latched fault.
    pub fn first_fault(&self) -> Option<(NodeId, DriveFault)> {
        self.drives
            .iter()
            .find_map(|d| d.fault.map(|f| (d.node, f)))
    }

    fn event(&mut self, e: MasterEvent) {
        if self.events.is_full() {
            self.events.pop_front();
            self.events_dropped += 1;
        }
        let _ = self.events.push_back(e);
    }

    fn latch(&mut self, i: usize, fault: DriveFault) {
        if self.drives[i].fault.is_none() {
            self.drives[i].fault = Some(fault);
        }
        let node = self.drives[i].node;
        self.event(MasterEvent::Fault { node, fault });
    }

    /// Begin (or restart): reset communication of every node and wait for their boot-up.
    pub fn start(&mut self, now: Duration) -> MasterOut {
        self.started = true;
        self.nmt_started = false;
        for d in &mut self.drives {
            *d = DriveStatus::new(d.node);
            d.phase = DrivePhase::WaitBoot;
            d.phase_since = now;
        }
        let mut out = MasterOut::new();
        let _ = out.push(RawFrame::from(Message::Nmt(NmtRepr {
            command: NmtCommand::ResetCommunication,
            target: NmtTarget::All,
        })));
        out
    }

    /// Request operation enabled (the drives follow the targets once there).
    pub fn enable(&mut self) {
        self.request = Request::Enabled;
    }
    /// Quick stop every drive (stays stopped until `enable`).
    pub fn quick_stop(&mut self) {
        self.request = Request::QuickStop;
        self.targets = [0; N];
    }
    /// Disable voltage on every drive.
    pub fn disable(&mut self) {
        self.request = Request::Disabled;
        self.targets = [0; N];
    }
    /// Target velocities (counts/s), in the order of `nodes`; sent only in operation enabled.
    pub fn set_target_velocities(&mut self, v: [i32; N]) {
        self.targets = v;
    }

    /// Clear latched faults that have recovered (heartbeat back, no active EMCY, drive not in
    /// fault) and walk drives in CiA 402 fault through the two-step fault reset (on the next
    /// cycles, when enabled is requested): such a drive keeps its latched fault until it has
    /// left fault; one that stays there gets the edge again with a backoff
    /// ([`MasterConfig::fault_reset_retry_ms`], [`MasterEvent::FaultResetRetry`]) until it
    /// takes, the next `fault_reset` or `disable`. Returns
    /// whether every drive is now free of faults.
    pub fn fault_reset(&mut self) -> bool {
        let mut all = true;
        for i in 0..N {
            if self.drives[i].fault.is_some() && self.recovered(i) {
                self.drives[i].fault = None;
                let node = self.drives[i].node;
                self.event(MasterEvent::FaultCleared(node));
            }
            // drives in 402 fault: the cycle sends the reset edge, and again until it takes
            if matches!(
                self.drives[i].state,
                Some(State::Fault | State::FaultReactionActive)
            ) {
                self.drives[i].reset_retry = Some(None);
                self.drives[i].reset_attempts = 0;
            }
            all &= self.drives[i].fault.is_none();
        }
        all
    }

    /// The configured identity of `node` (nothing expected for a node not in `nodes`).
    fn expected_identity(&self, node: NodeId) -> Identity {
        self.index_of(node)
            .map(|k| self.cfg.identity[k])
            .unwrap_or_default()
    }

    /// Whether drive `i`'s latched fault has gone: heartbeat back, no active EMCY, not in 402
    /// fault, configured and started (a rebooted drive once it is configured again).
    fn recovered(&self, i: usize) -> bool {
        let d = &self.drives[i];
        !d.heartbeat_lost
            && !d.emcy_active
            && d.state != Some(State::Fault)
            && d.state != Some(State::FaultReactionActive)
            && !matches!(
                d.phase,
                DrivePhase::Failed
                    | DrivePhase::WaitBoot
                    | DrivePhase::Configuring(_)
                    | DrivePhase::Configured
            )
    }

    /// The controlword of a fault reset in progress on drive `i` (`None`: none, the normal
    /// path decides). In fault: bit 7 low, and its rising edge when due; the first edge at
    /// once, then after `fault_reset_retry_ms`, doubling up to `fault_reset_retry_max_ms`
    /// (Robotnik's `auto_recovery` retries every 10 s; the doubling is ours). Once the drive
    /// has left fault its latched fault is cleared (if nothing else holds it) and the normal
    /// path walks it to operation enabled. The retries go on under a quick-stop request too
    /// (the run loop's stop after a resume timed out: the reset only takes the drive to switch
    /// on disabled, the next resume enables it), not once the drives are disabled.
    fn reset_controlword(&mut self, i: usize, now: Duration) -> Option<Controlword> {
        let d = &self.drives[i];
        let due = d.reset_retry?;
        if self.request == Request::Disabled {
            return None; // resumes when the drives are asked for again
        }
        match d.state {
            Some(State::Fault) => {}
            Some(State::FaultReactionActive) => return Some(Command::DisableVoltage.controlword()),
            _ => {
                // the reset took: its error is gone with it
                self.drives[i].reset_retry = None;
                self.drives[i].emcy_active = false;
                if self.drives[i].fault.is_some() && self.recovered(i) {
                    self.drives[i].fault = None;
                    let node = self.drives[i].node;
                    self.event(MasterEvent::FaultCleared(node));
                }
                return None;
            }
        }
        let low = Command::DisableVoltage.controlword();
        if d.controlword.fault_reset() || due.is_some_and(|t| now < t) {
            return Some(low);
        }
        let attempt = d.reset_attempts.saturating_add(1);
        let node = d.node;
        let voltage_enabled = d
            .statusword
            .is_some_and(|sw| sw & Statusword::VOLTAGE_ENABLED != 0);
        let base = self.cfg.fault_reset_retry_ms;
        let next_in_ms = if base == 0 {
            0
        } else {
            let doubled = (base as u64) << (attempt - 1).min(20);
            doubled.min(self.cfg.fault_reset_retry_max_ms.max(base) as u64) as u32
        };
        self.drives[i].reset_attempts = attempt;
        self.drives[i].reset_retry = if base == 0 {
            Some(Some(Duration::MAX)) // one edge only (still watched for its success)
        } else {
            Some(Some(now + Duration::from_millis(next_in_ms as u64)))
        };
        if attempt > 1 {
            self.event(MasterEvent::FaultResetRetry {
                node,
                attempt,
                next_in_ms,
                voltage_enabled,
            });
        }
        Some(Command::FaultReset.controlword())
    }

    fn index_of(&self, node: NodeId) -> Option<usize> {
        self.drives.iter().position(|d| d.node == node)
    }

    /// A frame received at `now`. Returns frames to send at once (the next configuration SDO).
    pub fn on_frame(&mut self, id: u16, data: &[u8], now: Duration) -> MasterOut {
        let mut out = MasterOut::new();
        let msg = match Message::classify(id, data) {
            Ok(Message::Unknown { .. }) => {
                self.unknown_frames += 1;
                return out;
            }
            Ok(m) => m,
            Err(_) => {
                self.malformed_frames += 1;
                return out;
            }
        };
        let Some(i) = msg.node().and_then(|n| self.index_of(n)) else {
            return out; // our own SYNC/NMT echoed, or another node's traffic
        };
        match msg {
            Message::Heartbeat { state, .. } => self.on_heartbeat(i, state, now, &mut out),
            // A running drive's only SDO traffic is the error-history read.
            Message::SdoResponse { sdo, .. } if self.history_reading(i) => {
                self.on_history_response(i, sdo, now, &mut out)
            }
            Message::SdoResponse { sdo, .. } => self.on_sdo_response(i, sdo, now, &mut out),
            Message::Tpdo1 { pdo, .. } => {
                let d = &mut self.drives[i];
                d.tpdo1_count = d.tpdo1_count.wrapping_add(1);
                d.velocity_actual = pdo.velocity_actual;
                let before = d.statusword;
                d.statusword = Some(pdo.statusword);
                self.watch_power_bits(i, before, pdo.statusword);
                let d = &mut self.drives[i];
                let new = State::from_statusword(pdo.statusword);
                let old = d.state;
                d.state = new;
                if new != old {
                    let node = d.node;
                    self.event(MasterEvent::StateChanged {
                        node,
                        from: old,
                        to: new,
                    });
                    if new == Some(State::Fault) || new == Some(State::FaultReactionActive) {
                        self.latch(i, DriveFault::DriveFault);
                    } else if old == Some(State::OperationEnabled)
                        && self.request == Request::Enabled
                    {
                        if let Some(s) = new {
                            self.latch(i, DriveFault::LeftOperationEnabled(s));
                        }
                    }
                }
            }
            Message::Tpdo2 { pdo, .. } => {
                let d = &mut self.drives[i];
                d.tpdo2_count = d.tpdo2_count.wrapping_add(1);
                d.position_actual = pdo.position_actual;
            }
            Message::Emcy { emcy, .. } => {
                let node = self.drives[i].node;
                self.drives[i].last_emcy = Some(emcy);
                // Classified by its code and error register (the rule and its sources:
                // `EmcySeverity`): a warning is counted and reported, a fault latches and the
                // drive's error history (0x1003) is read.
                match emcy.severity() {
                    EmcySeverity::Reset => {
                        self.event(MasterEvent::Emcy { node, emcy });
                        self.drives[i].emcy_active = false;
                    }
                    EmcySeverity::Warning => {
                        let d = &mut self.drives[i];
                        d.emcy_warnings = d.emcy_warnings.wrapping_add(1);
                        let count = d.emcy_warnings;
                        self.event(MasterEvent::EmcyWarning { node, emcy, count });
                    }
                    EmcySeverity::Fault => {
                        self.event(MasterEvent::Emcy { node, emcy });
                        self.drives[i].emcy_active = true;
                        self.latch(
                            i,
                            DriveFault::Emcy {
                                error_code: emcy.error_code,
                            },
                        );
                        self.begin_history_read(i, now, &mut out);
                    }
                }
            }
            _ => {}
        }
        out
    }

    fn on_heartbeat(&mut self, i: usize, state: NmtState, now: Duration, out: &mut MasterOut) {
        let d = &mut self.drives[i];
        d.last_heartbeat = Some(now);
        d.heartbeat_lost = false;
        d.nmt = Some(state);
        let node = d.node;
        match (d.phase, state) {
            (DrivePhase::WaitBoot, NmtState::BootUp) => {
                d.phase = DrivePhase::Configuring(0);
                d.phase_since = now;
                self.event(MasterEvent::BootUp(node));
                self.send_config(i, now, out);
            }
            (
                DrivePhase::Configuring(_) | DrivePhase::Configured | DrivePhase::Operational,
                NmtState::BootUp,
            ) => {
                // It rebooted (a brown-out, a reset): its objects are back at their power-on
                // defaults, so the master's configuration is gone. Latched (the base stops: a
                // mecanum base must not run on three wheels), and the whole configuration runs
                // again at once; once the drive is configured it is started (NMT start to it
                // alone), and `fault_reset` (MOCA_RESUME) walks it to operation enabled.
                self.event(MasterEvent::Rebooted(node));
                self.latch(i, DriveFault::Rebooted);
                let d = &mut self.drives[i];
                d.state = None;
                d.statusword = None;
                d.emcy_active = false;
                d.sdo_pending = None;
                d.phase = DrivePhase::Configuring(0);
                d.phase_since = now;
                self.send_config(i, now, out);
            }
            (DrivePhase::Operational, s) if s != NmtState::Operational => {
                self.latch(i, DriveFault::UnexpectedNmtState(s))
            }
            _ => {}
        }
    }

    fn send_config(&mut self, i: usize, now: Duration, out: &mut MasterOut) {
        let d = &mut self.drives[i];
        let DrivePhase::Configuring(step) = d.phase else {
            return;
        };
        match config_step_for(&self.cfg, d.node, d.supported_modes, step) {
            Some(op) => {
                let req = op.request();
                d.sdo_pending = Some((req, now, 0));
                let _ = out.push(RawFrame::from(Message::SdoRequest {
                    node: d.node,
                    sdo: req,
                }));
            }
            None => {
                d.phase = DrivePhase::Configured;
                d.sdo_pending = None;
                d.last_heartbeat = Some(now); // the consumer starts now
                let node = d.node;
                self.event(MasterEvent::Configured(node));
            }
        }
    }

    fn on_sdo_response(&mut self, i: usize, resp: SdoResponse, now: Duration, out: &mut MasterOut) {
        let d = &self.drives[i];
        let (DrivePhase::Configuring(step), Some((req, _, _))) = (d.phase, d.sdo_pending) else {
            return; // an answer nobody asked for
        };
        if resp.index() != req.index() {
            self.malformed_frames += 1;
            return;
        }
        let Some(op) = config_step_for(&self.cfg, d.node, d.supported_modes, step) else {
            return;
        };
        let ok = match (op, resp) {
            (ConfigOp::Write { .. }, SdoResponse::Download { .. }) => Ok(()),
            (ConfigOp::Optional { verify: false, .. }, SdoResponse::Download { .. }) => Ok(()),
            (
                ConfigOp::Optional {
                    data, verify: true, ..
                },
                SdoResponse::Upload { data: got, .. },
            ) => {
                // Read back: the drive keeps what it was told (zero-extended comparison of the
                // written bytes).
                let mask = match data.len() {
                    1 => 0xFF,
                    2 => 0xFFFF,
                    3 => 0xFF_FFFF,
                    _ => u32::MAX,
                };
                if got.as_u32() & mask == data.as_u32() & mask {
                    Ok(())
                } else {
                    let (index, subindex) = req.index();
                    Err(DriveFault::SdoAbort {
                        index,
                        subindex,
                        code: AbortCode::InvalidValue,
                    })
                }
            }
            (
                ConfigOp::Optional {
                    index, subindex, ..
                },
                SdoResponse::Abort {
                    code: AbortCode::NoObject | AbortCode::NoSubindex,
                    ..
                },
            ) => {
                // A drive without this object: skipped (and its read-back with it).
                let node = d.node;
                let skip = if matches!(op, ConfigOp::Optional { verify: false, .. }) {
                    2
                } else {
                    1
                };
                self.event(MasterEvent::OptionalSkipped {
                    node,
                    index,
                    subindex,
                });
                self.drives[i].phase = DrivePhase::Configuring(step + skip);
                self.send_config(i, now, out);
                return;
            }
            (ConfigOp::ReadIdentity(object), SdoResponse::Upload { data, .. }) => {
                let found = data.as_u32();
                self.drives[i].identity.set(object, Some(found));
                let node = self.drives[i].node;
                let expected = self.expected_identity(node).get(object);
                match expected {
                    Some(expected) if expected != found => {
                        if self.cfg.identity_check == IdentityCheck::Strict {
                            Err(DriveFault::IdentityMismatch {
                                object,
                                expected,
                                found,
                            })
                        } else {
                            self.event(MasterEvent::IdentityMismatch {
                                node,
                                object,
                                expected,
                                found,
                            });
                            Ok(())
                        }
                    }
                    _ => Ok(()),
                }
            }
            (
                ConfigOp::ReadIdentity(object),
                SdoResponse::Abort {
                    code: AbortCode::NoObject | AbortCode::NoSubindex,
                    ..
                },
            ) if self.cfg.identity_check != IdentityCheck::Strict
                || self.expected_identity(d.node).get(object).is_none() =>
            {
                // Optional unless strict with an expected value: skipped with a warning.
                let node = d.node;
                let (index, subindex) = object.address();
                self.event(MasterEvent::OptionalSkipped {
                    node,
                    index,
                    subindex,
                });
                Ok(())
            }
            (ConfigOp::ReadSupportedModes, SdoResponse::Upload { data, .. }) => {
                let node = d.node;
                let supported = Some(data.as_u32());
                let mode = choose_mode(self.cfg.mode_of_operation, supported);
                self.drives[i].supported_modes = supported;
                self.drives[i].mode = Some(mode);
                self.event(MasterEvent::ModeChosen {
                    node,
                    mode,
                    supported,
                });
                Ok(())
            }
            (
                ConfigOp::ReadSupportedModes,
                SdoResponse::Abort {
                    code: AbortCode::NoObject | AbortCode::NoSubindex,
                    ..
                },
            ) => {
                // No 0x6502: the configured mode, with a warning.
                let node = d.node;
                let mode = self.cfg.mode_of_operation;
                self.drives[i].supported_modes = None;
                self.drives[i].mode = Some(mode);
                self.event(MasterEvent::OptionalSkipped {
                    node,
                    index: od::SUPPORTED_DRIVE_MODES,
                    subindex: 0,
                });
                self.event(MasterEvent::ModeChosen {
                    node,
                    mode,
                    supported: None,
                });
                Ok(())
            }
            (ConfigOp::Expect { value, .. }, SdoResponse::Upload { data, .. }) => {
                if data.as_u32() == value {
                    Ok(())
                } else {
                    Err(DriveFault::ModeMismatch {
                        expected: value as i8,
                        got: data.as_u32() as i8,
                    })
                }
            }
            (
                _,
                SdoResponse::Abort {
                    index,
                    subindex,
                    code,
                },
            ) => Err(DriveFault::SdoAbort {
                index,
                subindex,
                code,
            }),
            (_, _) => Err(DriveFault::SdoAbort {
                index: req.index().0,
                subindex: req.index().1,
                code: AbortCode::InvalidCommand,
            }),
        };
        if let (ConfigOp::ReadIdentity(IdentityObject::SerialNumber), Ok(())) = (op, ok) {
            let node = self.drives[i].node;
            let identity = self.drives[i].identity;
            self.event(MasterEvent::Identity { node, identity });
        }
        match ok {
            Ok(()) => {
                self.drives[i].phase = DrivePhase::Configuring(step + 1);
                self.send_config(i, now, out);
            }
            Err(f) => {
                self.drives[i].phase = DrivePhase::Failed;
                self.drives[i].sdo_pending = None;
                self.latch(i, f);
            }
        }
    }

    /// Every loop tick: boot and SDO timeouts (with retries), NMT start once all drives are
    /// configured, heartbeat consumer.
    pub fn tick(&mut self, now: Duration) -> MasterOut {
        let mut out = MasterOut::new();
        if !self.started {
            return out;
        }
        let sdo_timeout = Duration::from_millis(self.cfg.sdo_timeout_ms as u64);
        let boot_timeout = Duration::from_millis(self.cfg.boot_timeout_ms as u64);
        let hb_timeout = Duration::from_millis(self.cfg.heartbeat_consumer_ms as u64);
        for i in 0..N {
            let d = self.drives[i];
            match d.phase {
                DrivePhase::WaitBoot if now.saturating_sub(d.phase_since) > boot_timeout => {
                    self.drives[i].phase = DrivePhase::Failed;
                    self.latch(i, DriveFault::BootTimeout);
                }
                DrivePhase::Configuring(_) => {
                    if let Some((req, sent, tries)) = d.sdo_pending {
                        if now.saturating_sub(sent) > sdo_timeout {
                            if tries >= self.cfg.sdo_retries {
                                self.drives[i].phase = DrivePhase::Failed;
                                self.drives[i].sdo_pending = None;
                                let (index, subindex) = req.index();
                                self.latch(i, DriveFault::SdoTimeout { index, subindex });
                            } else {
                                self.drives[i].sdo_pending = Some((req, now, tries + 1));
                                let _ = out.push(RawFrame::from(Message::SdoRequest {
                                    node: d.node,
                                    sdo: req,
                                }));
                            }
                        }
                    }
                }
                _ => {}
            }
            // heartbeat consumer, from the end of configuration on
            if matches!(
                self.drives[i].phase,
                DrivePhase::Configured | DrivePhase::Operational
            ) {
                if let Some(t) = self.drives[i].last_heartbeat {
                    if now.saturating_sub(t) > hb_timeout && !self.drives[i].heartbeat_lost {
                        self.drives[i].heartbeat_lost = true;
                        self.latch(i, DriveFault::HeartbeatLost);
                    }
                }
            }
        }
        self.history_tick(now, &mut out);
        // The master's heartbeat (its NMT state: operational once it started the drives), which
        // every drive's consumer watches: a master that dies stops being heard.
        if self.cfg.master_heartbeat_ms > 0 {
            let period = Duration::from_millis(self.cfg.master_heartbeat_ms as u64);
            let due = match self.master_heartbeat_at {
                None => true,
                Some(t) => now.saturating_sub(t) >= period,
            };
            if due {
                self.master_heartbeat_at = Some(now);
                let state = if self.nmt_started {
                    NmtState::Operational
                } else {
                    NmtState::PreOperational
                };
                if let Ok(node) = NodeId::new(self.cfg.master_node_id) {
                    let _ = out.push(RawFrame::from(Message::Heartbeat { node, state }));
                }
            }
        }
        // A drive configured again after a reboot, while the others run: start it alone.
        if self.nmt_started {
            for i in 0..N {
                if self.drives[i].phase == DrivePhase::Configured {
                    self.drives[i].phase = DrivePhase::Operational;
                    let _ = out.push(RawFrame::from(Message::Nmt(NmtRepr {
                        command: NmtCommand::Start,
                        target: NmtTarget::Node(self.drives[i].node),
                    })));
                }
            }
        }
        if !self.nmt_started
            && self
                .drives
                .iter()
                .all(|d| d.phase == DrivePhase::Configured)
        {
            self.nmt_started = true;
            for d in &mut self.drives {
                d.phase = DrivePhase::Operational;
            }
            let _ = out.push(RawFrame::from(Message::Nmt(NmtRepr {
                command: NmtCommand::Start,
                target: NmtTarget::All,
            })));
            self.event(MasterEvent::Started);
        }
        out
    }

    /// Statusword bits 4 (voltage enabled: the power stage has its supply) and 9 (remote: the
    /// drive obeys the bus), reported when they change (or are clear in the first statusword).
    fn watch_power_bits(&mut self, i: usize, before: Option<u16>, now_sw: u16) {
        const BITS: u16 = Statusword::VOLTAGE_ENABLED | Statusword::REMOTE;
        let changed = match before {
            Some(b) => (b ^ now_sw) & BITS != 0,
            None => now_sw & BITS != BITS,
        };
        if changed {
            let node = self.drives[i].node;
            self.event(MasterEvent::PowerBits {
                node,
                voltage_enabled: now_sw & Statusword::VOLTAGE_ENABLED != 0,
                remote: now_sw & Statusword::REMOTE != 0,
            });
        }
    }

    /// Whether drive `i` has a read of its error history (0x1003) running.
    fn history_reading(&self, i: usize) -> bool {
        let d = &self.drives[i];
        d.history_read.is_some() && d.phase == DrivePhase::Operational && d.sdo_pending.is_none()
    }

    /// After a fault EMCY: read the drive's pre-defined error field (0x1003, sub 0 then subs
    /// 1..n, n bounded by `error_history_len`) on a path of its own, one expedited upload at a
    /// time. Only a running drive (its configuration owns the SDO channel otherwise), one read
    /// at a time. As ros_canopen's EMCY diagnostics read 0x1003 (sub 0 the count, each entry
    /// code | info << 16); that read is on request, this one follows the fault.
    fn begin_history_read(&mut self, i: usize, now: Duration, out: &mut MasterOut) {
        let d = &self.drives[i];
        if self.cfg.error_history_len == 0
            || d.phase != DrivePhase::Operational
            || d.sdo_pending.is_some()
            || d.history_read.is_some()
        {
            return;
        }
        self.drives[i].history_read = Some(HistoryRead {
            sub: 0,
            want: 0,
            sent: now,
            tries: 0,
            history: ErrorHistory::new(),
        });
        self.send_history_request(i, out);
    }

    fn send_history_request(&mut self, i: usize, out: &mut MasterOut) {
        let d = &self.drives[i];
        if let Some(h) = d.history_read {
            let _ = out.push(RawFrame::from(Message::SdoRequest {
                node: d.node,
                sdo: SdoRequest::Upload {
                    index: PRE_DEFINED_ERROR_FIELD,
                    subindex: h.sub,
                },
            }));
        }
    }

    fn finish_history_read(&mut self, i: usize, outcome: HistoryOutcome) {
        if let Some(h) = self.drives[i].history_read.take() {
            let mut history = h.history;
            if history.outcome == HistoryOutcome::Complete {
                history.outcome = outcome;
            }
            self.drives[i].error_history = Some(history);
            let node = self.drives[i].node;
            self.event(MasterEvent::ErrorHistory { node, history });
        }
    }

    /// An SDO answer while the error history is read.
    fn on_history_response(
        &mut self,
        i: usize,
        resp: SdoResponse,
        now: Duration,
        out: &mut MasterOut,
    ) {
        let Some(mut h) = self.drives[i].history_read else {
            return;
        };
        if resp.index() != (PRE_DEFINED_ERROR_FIELD, h.sub) {
            self.malformed_frames += 1; // an answer to something else: wait for ours
            return;
        }
        match resp {
            SdoResponse::Upload { data, .. } => {
                let v = data.as_u32();
                if h.sub == 0 {
                    // CiA 301: 0-254 errors; anything else is bad input, counted.
                    if v > 254 {
                        self.malformed_frames += 1;
                        h.history.outcome = HistoryOutcome::BadCount;
                    }
                    h.history.count = v.min(255) as u8;
                    let cap = (self.cfg.error_history_len as usize).min(ERROR_HISTORY_LEN);
                    h.want = (v as usize).min(cap) as u8;
                } else {
                    h.history.errors[h.sub as usize - 1] = v;
                    h.history.read = h.sub;
                }
                if h.sub >= h.want {
                    self.drives[i].history_read = Some(h);
                    self.finish_history_read(i, HistoryOutcome::Complete);
                } else {
                    h.sub += 1;
                    h.sent = now;
                    h.tries = 0;
                    self.drives[i].history_read = Some(h);
                    self.send_history_request(i, out);
                }
            }
            SdoResponse::Abort { code, .. } => {
                self.drives[i].history_read = Some(h);
                self.finish_history_read(i, HistoryOutcome::Aborted(code));
            }
            _ => {
                self.malformed_frames += 1;
            }
        }
    }

    /// Error-history reads: an unanswered request is sent again (`sdo_retries`), then the read
    /// ends as timed out; a drive that left operational (a reboot: its configuration takes the
    /// SDO channel) drops its read.
    fn history_tick(&mut self, now: Duration, out: &mut MasterOut) {
        let sdo_timeout = Duration::from_millis(self.cfg.sdo_timeout_ms as u64);
        for i in 0..N {
            let Some(h) = self.drives[i].history_read else {
                continue;
            };
            if self.drives[i].phase != DrivePhase::Operational {
                self.drives[i].history_read = None;
            } else if now.saturating_sub(h.sent) > sdo_timeout {
                if h.tries >= self.cfg.sdo_retries {
                    self.finish_history_read(i, HistoryOutcome::TimedOut);
                } else {
                    self.drives[i].history_read = Some(HistoryRead {
                        sent: now,
                        tries: h.tries + 1,
                        ..h
                    });
                    self.send_history_request(i, out);
                }
            }
        }
    }

    /// The controlword for drive `i` this cycle.
    fn controlword_for(&self, i: usize) -> Controlword {
        let d = &self.drives[i];
        let Some(state) = d.state else {
            return Command::DisableVoltage.controlword();
        };
        // one faulty wheel stops the whole base: a mecanum base must not run on three wheels
        let faulty = self.first_fault().is_some();
        match self.request {
            Request::Disabled => Command::DisableVoltage.controlword(),
            Request::QuickStop => stop_controlword(state),
            // a latched fault stops the drive until fault_reset clears it
            Request::Enabled if faulty => stop_controlword(state),
            Request::Enabled => next_controlword_to_enable(state, d.controlword),
        }
    }

    /// Every base cycle: SYNC, then RPDO1 (controlword + target velocity) to every drive.
    /// Before NMT start this sends nothing.
    pub fn cycle(&mut self, now: Duration) -> MasterOut {
        let mut out = MasterOut::new();
        if !self.nmt_started {
            return out;
        }
        let _ = out.push(RawFrame::from(Message::Sync(SyncRepr { counter: None })));
        for i in 0..N {
            let cw = match self.reset_controlword(i, now) {
                Some(cw) => cw,
                None => self.controlword_for(i),
            };
            let d = &self.drives[i];
            let follow = self.request == Request::Enabled
                && d.operation_enabled()
                && self.first_fault().is_none();
            let target = if follow { self.targets[i] } else { 0 };
            let node = d.node;
            self.drives[i].controlword = cw;
            self.drives[i].target_sent = target;
            let _ = out.push(RawFrame::from(Message::Rpdo1 {
                node,
                pdo: Rpdo1Repr {
                    controlword: cw.0,
                    target_velocity: target,
                },
            }));
        }
        out
    }
}
