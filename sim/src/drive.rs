//! A virtual CiA 402 velocity drive: pure logic, no I/O (frames in, frames out, time passed in).
//!
//! - NMT: initialisation -> boot-up message -> pre-operational; start / stop / pre-operational /
//!   reset node / reset communication; heartbeat producer with the period in 0x1017 (ms, 0 = off).
//!   SDO in pre-operational and operational; PDOs only in operational.
//! - SDO server, expedited transfers, for the objects listed in [`Drive::od_read`]: unknown
//!   objects, unknown sub-indices, wrong sizes, read-only objects, invalid values are answered
//!   with the CiA 301 abort codes.
//! - PDOs driven by their communication (0x1400, 0x1800, 0x1801) and mapping (0x1600, 0x1A00,
//!   0x1A01) objects, so a master can remap them with the standard procedure (invalidate the
//!   COB-ID, sub 0 = 0, entries, sub 0 = n, validate). The defaults are the product's mapping
//!   ([`protocol::can::pdo`]) or, with [`MappingDefaults::Cia402`], CiA 402's predefined one.
//!   Synchronous TPDOs (type 1..=240) go out on SYNC; RPDOs of type 0xFF act at reception,
//!   synchronous RPDOs at the next SYNC.
//! - CiA 402 state machine ([`protocol::can::cia402::apply_controlword`]); the wheel follows the
//!   target velocity only in operation enabled and in a velocity mode (0x6060 = 3 or 9); with the
//!   halt bit or without a velocity mode it ramps to zero with 0x6084, and in every other state
//!   (quick stop, fault reaction, no power) it is braked to zero at the physical limit. Quick stop
//!   ends in switch on disabled once stopped for option codes 0-2 (default 2), stays for 5-6.
//! - Modes (CiA 402): 0x6502 supported drive modes (configurable, default profile velocity and
//!   cyclic synchronous velocity; a drive may lack the object); 0x6060 takes only a supported
//!   velocity mode. CSV: the setpoint goes to the velocity loop below; PV: the profile generator
//!   ramps the demand linearly to the target with 0x6083 / 0x6084 (at most the physical limit).
//!   0x60C2 interpolation time period is stored (a real CSV drive interpolates over it; this one
//!   applies each setpoint at once).
//! - Identity (CiA 301): 0x1000 device type, 0x1018:01..04 vendor-id, product code, revision,
//!   serial number ([`DriveIdentity`], configurable; the sim's scenario sets them).
//! - Wheel physics (CSV): first-order lag (time constant, default 50 ms) with an acceleration
//!   limit (the lower of the physical limit and 0x6083 / 0x6084), integrated exactly over each
//!   tick; the
//!   encoder quantizes the position (0x6064 = floor of counts); 0x606C is the rounded velocity.
//! - External encoder feedback ([`Drive::set_feedback`]): in the sim the drive's own
//!   integration is the velocity loop only (what the motor is told to do), and the world's wheel
//!   (with its velocity ripple and encoder quantization) is what the encoder measures. Once fed,
//!   0x606C and 0x6064 (SDO and TPDOs) report the fed values instead of the drive's own; off by
//!   default ([`Drive::clear_feedback`] turns it off again), so a drive alone behaves as above.
//! - RPDO timeout: with 0x1400:05 (event timer, ms) > 0, a powered drive in NMT operational that
//!   receives no RPDO1 for longer than that (after the first one) faults with EMCY 0x8250 and
//!   stops, instead of running on with the last target when the master dies.
//! - Heartbeat consumer (CiA 301 0x1016:01 = node-id << 16 | time in ms, one entry): once it has
//!   heard the watched node's heartbeat, a drive in NMT operational that hears none for longer
//!   than the time raises a heartbeat event: EMCY 0x8130 and the reaction of the abort
//!   connection option code 0x6007 (0 none, 1 fault, 2 disable voltage, 3 quick stop; CiA 402),
//!   then watches again from the next heartbeat. This is how a real drive learns that its master
//!   died (SIGKILL, a crash, a cable) and stops on its own. 0x6085 (quick-stop deceleration)
//!   limits the quick stop's ramp. Sources: CiA 301 (0x1016: monitoring starts with the first
//!   heartbeat received; a heartbeat event on a timeout), CiA 402 (0x6007 codes, its default 1,
//!   so an unconfigured drive faults rather than quick-stops; consumer time 0 = off, the
//!   default, so a drive nobody configured ignores a silent master, as real ones do).
//! - Faults for tests: [`Drive::inject_fault`] (EMCY, fault reaction, fault),
//!   [`Drive::inject_warning`] (an EMCY only, the state unchanged), a stopped heartbeat, bus
//!   silence (nothing received, nothing sent). Every injected error code goes into the
//!   pre-defined error field 0x1003 (CiA 301: sub 0 the count, sub 1 the newest, 8 kept).
//! - Motor power ([`Drive::set_motor_power`], what an e-stop cuts): off clears statusword bit 4
//!   (voltage enabled) and faults the drive with 0x3220 (DC link under-voltage), and no fault
//!   reset takes until it is on again. Bit 9 (remote) is always set: the drive obeys the bus.
//!
//! Units (defaults, configurable in [`DriveConfig`]): velocity in motor encoder counts per second,
//! position in counts; 4096 counts per motor revolution and a 24:1 gear between motor and wheel,
//! so 1 wheel rad/s = 4096 * 24 / (2 pi) = 15 646 counts/s. The real drives' gear ratio and encoder
//! resolution are not public (protocols.md): these are assumptions, not the SUMMIT-XL's figures.

use core::time::Duration;
use heapless::Vec;
use protocol::can::cia402::{apply_controlword, quick_stop_ends_disabled, Controlword, State};
use protocol::can::emcy::{EmcyRepr, ErrorRegister};
use protocol::can::message::RawFrame;
use protocol::can::nmt::{NmtCommand, NmtState};
use protocol::can::sdo::{AbortCode, Expedited, SdoRequest, SdoResponse};
use protocol::can::{cob, od, pdo, CanId, Message, NodeId};

/// Frames a drive sends in answer to one call.
pub type Out = Vec<RawFrame, 8>;

/// Which PDO mapping a drive has after boot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MappingDefaults {
    /// RPDO1 controlword + target velocity, TPDO1 statusword + velocity actual, TPDO2 position.
    Product,
    /// CiA 402's predefined mapping: RPDO1 controlword; TPDO1 statusword; TPDO2 statusword +
    /// modes of operation display (the master must remap for velocity control).
    Cia402,
}

/// Configuration of one virtual drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveConfig {
    pub node: NodeId,
    /// First-order lag of the wheel velocity, seconds (default 0.05).
    pub time_constant_s: f64,
    /// Physical acceleration limit, counts/s^2 (default 600 000, about 38 wheel rad/s^2).
    pub max_accel: f64,
    /// Motor encoder counts per motor revolution (default 4096).
    pub counts_per_rev: u32,
    /// Motor revolutions per wheel revolution (default 24).
    pub gear_ratio: f64,
    /// Producer heartbeat time (0x1017) after boot, ms (default 0: off, as CiA 301).
    pub heartbeat_ms: u16,
    /// Default of 0x6083 and 0x6084, counts/s^2 (default 300 000).
    pub profile_accel: u32,
    pub mapping: MappingDefaults,
    /// Standard deviation of the noise on the measured velocity 0x606C, counts/s (default 0).
    /// Gaussian, one sample per tick, from a xorshift generator seeded with `noise_seed`, so a
    /// run is reproducible. The true wheel velocity and the encoder position are not affected.
    pub velocity_noise: f64,
    pub noise_seed: u64,
    /// A drive without the objects of a master's watch (0x1016 heartbeat consumer, 0x6007
    /// abort connection option, 0x6085 quick-stop deceleration): it answers "object does not
    /// exist" (default false).
    pub without_master_watch: bool,
    /// The identity object 0x1018:01..04 (CiA 301).
    pub identity: DriveIdentity,
    /// A drive with only the mandatory vendor-id in 0x1018 (sub 0 = 1; CiA 301 makes sub-indices
    /// 2..4 optional): product code, revision and serial number answer "sub-index does not
    /// exist" (default false).
    pub without_identity_details: bool,
    /// 0x6502 supported drive modes (CiA 402: bit 2 profile velocity, bit 8 cyclic synchronous
    /// velocity); default both. `None`: a drive without the object ("object does not exist").
    /// 0x6060 refuses a velocity mode whose bit is clear.
    pub supported_modes: Option<u32>,
    /// A drive without 0x60C2 interpolation time period (not every CSV drive has it: it
    /// answers "object does not exist"; default false).
    pub without_interpolation_period: bool,
}

/// A virtual drive's identity (CiA 301 0x1018). The vendor-id is CiA's assignment to the
/// maker; a virtual drive has none (0, "not assigned"); the serial number is the node-id by
/// default, so every drive on the bus is told apart and a swap is seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DriveIdentity {
    /// 0x1018:01 vendor-id (default 0).
    pub vendor_id: u32,
    /// 0x1018:02 product code (default 0x0402_0001: the sim's velocity drive).
    pub product_code: u32,
    /// 0x1018:03 revision number (major << 16 | minor; default 1.0).
    pub revision: u32,
    /// 0x1018:04 serial number (default: the node-id).
    pub serial_number: u32,
}

impl DriveIdentity {
    /// The defaults of a drive at `node`.
    pub fn new(node: NodeId) -> DriveIdentity {
        DriveIdentity {
            vendor_id: 0,
            product_code: 0x0402_0001,
            revision: 0x0001_0000,
            serial_number: node.get() as u32,
        }
    }
}

/// 0x1000 device type of the virtual drive (CiA 301): device profile 402 in the low word, and in
/// the high word CiA 402's "additional information": type 0x02, servo drive.
pub const DEVICE_TYPE: u32 = 0x0002_0192;

impl DriveConfig {
    pub fn new(node: NodeId) -> DriveConfig {
        DriveConfig {
            node,
            time_constant_s: 0.05,
            max_accel: 600_000.0,
            counts_per_rev: 4096,
            gear_ratio: 24.0,
            heartbeat_ms: 0,
            profile_accel: 300_000,
            mapping: MappingDefaults::Product,
            velocity_noise: 0.0,
            noise_seed: 0x9E37_79B9_7F4A_7C15,
            without_master_watch: false,
            identity: DriveIdentity::new(node),
            without_identity_details: false,
            supported_modes: Some(
                od::SUPPORTS_PROFILE_VELOCITY | od::SUPPORTS_CYCLIC_SYNC_VELOCITY,
            ),
            without_interpolation_period: false,
        }
    }
    /// Counts/s per wheel rad/s.
    pub fn counts_per_wheel_rad(&self) -> f64 {
        self.counts_per_rev as f64 * self.gear_ratio / core::f64::consts::TAU
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct PdoComm {
    cob_id: u32,
    transmission_type: u8,
    inhibit_100us: u16,
    event_timer_ms: u16,
}

impl PdoComm {
    fn valid(&self) -> bool {
        self.cob_id & 0x8000_0000 == 0
    }
    fn id(&self) -> u16 {
        (self.cob_id & 0x7FF) as u16
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct PdoMap {
    count: u8,
    entries: [u32; 8],
}

impl PdoMap {
    fn new(e: &[u32]) -> PdoMap {
        let mut entries = [0; 8];
        entries[..e.len()].copy_from_slice(e);
        PdoMap {
            count: e.len() as u8,
            entries,
        }
    }
    fn bytes(&self) -> usize {
        self.entries[..self.count as usize]
            .iter()
            .map(|e| (e & 0xFF) as usize / 8)
            .sum()
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Tpdo {
    comm: PdoComm,
    map: PdoMap,
    sync_count: u8,
    next_event: Duration,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Rpdo {
    comm: PdoComm,
    map: PdoMap,
    pending: Option<RawFrame>,
    /// Last reception, for the RPDO timeout (0x1400:05 event timer); armed by the first RPDO.
    last_rx: Option<Duration>,
}

/// Direction a mapped object may go.
#[derive(Clone, Copy, PartialEq)]
enum Dir {
    Rx,
    Tx,
}

/// One virtual CiA 402 drive.
#[derive(Debug, Clone)]
pub struct Drive {
    cfg: DriveConfig,
    booted: bool,
    nmt: NmtState,
    state: State,
    controlword: Controlword,
    quick_stop_option: i16,
    mode: i8,
    profile_accel: u32,
    profile_decel: u32,
    target_velocity: i32,
    /// 0x60C2:01/02 interpolation time period (value, index: value x 10^index s).
    interpolation_period: (u8, i8),
    heartbeat_ms: u16,
    next_heartbeat: Duration,
    /// 0x1016:01: (watched node-id, consumer time ms); time 0 = off.
    consumer: (u8, u16),
    /// When the watched node's heartbeat was last heard (None: not yet, or after an event).
    consumer_heard: Option<Duration>,
    /// 0x6007 abort connection option code.
    abort_connection_option: i16,
    /// 0x6085 quick-stop deceleration, counts/s^2.
    quick_stop_decel: u32,
    error_register: u8,
    fault_code: u16,
    rpdo1: Rpdo,
    tpdo: [Tpdo; 2],
    // physics, in counts and counts/s
    velocity: f64,
    position: f64,
    velocity_noise_sample: f64,
    rng: u64,
    /// External encoder feedback (velocity counts/s, position counts), see [`Drive::set_feedback`].
    feedback: Option<(i32, i32)>,
    // faults for tests
    heartbeat_stopped: bool,
    silent: bool,
    pending_emcy: Option<EmcyRepr>,
    now: Duration,
    /// The encoder count at the last reboot: 0x6064 counts from there.
    position_offset: i32,
    /// CiA 301 0x1003 pre-defined error field: the errors signalled by EMCY, newest first
    /// (`error_history[..error_count]`); kept across fault resets, cleared at power-on.
    error_history: [u32; ERROR_HISTORY_LEN],
    error_count: u8,
    /// The power stage's supply (the motor power an e-stop cuts): off clears statusword bit 4
    /// and holds the drive in an under-voltage fault that no reset clears until it is back.
    motor_power: bool,
}

/// Entries the virtual drive keeps in 0x1003.
pub const ERROR_HISTORY_LEN: usize = 8;

impl Drive {
    pub fn new(cfg: DriveConfig) -> Drive {
        let mut d = Drive {
            cfg,
            booted: false,
            nmt: NmtState::BootUp,
            state: State::NotReadyToSwitchOn,
            controlword: Controlword(0),
            quick_stop_option: 2,
            mode: 0,
            profile_accel: cfg.profile_accel,
            profile_decel: cfg.profile_accel,
            target_velocity: 0,
            interpolation_period: (1, -3),
            consumer: (0, 0),
            consumer_heard: None,
            abort_connection_option: 1,
            quick_stop_decel: cfg.max_accel as u32,
            heartbeat_ms: cfg.heartbeat_ms,
            next_heartbeat: Duration::ZERO,
            error_register: 0,
            fault_code: 0,
            rpdo1: Rpdo {
                comm: Self::comm(cob::RPDO1, &cfg, 0xFF),
                map: PdoMap::new(&[]),
                pending: None,
                last_rx: None,
            },
            tpdo: [
                Tpdo {
                    comm: Self::comm(cob::TPDO1, &cfg, 1),
                    map: PdoMap::new(&[]),
                    sync_count: 0,
                    next_event: Duration::ZERO,
                },
                Tpdo {
                    comm: Self::comm(cob::TPDO2, &cfg, 1),
                    map: PdoMap::new(&[]),
                    sync_count: 0,
                    next_event: Duration::ZERO,
                },
            ],
            velocity: 0.0,
            position: 0.0,
            velocity_noise_sample: 0.0,
            rng: seed_rng(cfg.noise_seed),
            feedback: None,
            heartbeat_stopped: false,
            silent: false,
            pending_emcy: None,
            now: Duration::ZERO,
            position_offset: 0,
            error_history: [0; ERROR_HISTORY_LEN],
            error_count: 0,
            motor_power: true,
        };
        d.reset_communication();
        d
    }

    fn comm(base: u16, cfg: &DriveConfig, transmission_type: u8) -> PdoComm {
        PdoComm {
            cob_id: CanId::for_node(base, cfg.node).raw() as u32,
            transmission_type,
            inhibit_100us: 0,
            event_timer_ms: 0,
        }
    }

    /// Communication objects (0x1000-0x1FFF) to their defaults.
    fn reset_communication(&mut self) {
        let cfg = self.cfg;
        self.heartbeat_ms = cfg.heartbeat_ms;
        self.rpdo1 = Rpdo {
            comm: Self::comm(cob::RPDO1, &cfg, 0xFF),
            map: PdoMap::new(&[]),
            pending: None,
            last_rx: None,
        };
        self.tpdo[0].comm = Self::comm(cob::TPDO1, &cfg, 1);
        self.tpdo[1].comm = Self::comm(cob::TPDO2, &cfg, 1);
        match cfg.mapping {
            MappingDefaults::Product => {
                self.rpdo1.map = PdoMap::new(&pdo::RPDO1_MAPPING);
                self.tpdo[0].map = PdoMap::new(&pdo::TPDO1_MAPPING);
                self.tpdo[1].map = PdoMap::new(&pdo::TPDO2_MAPPING);
            }
            MappingDefaults::Cia402 => {
                self.rpdo1.map = PdoMap::new(&[pdo::mapping_entry(od::CONTROLWORD, 0, 16)]);
                self.tpdo[0].map = PdoMap::new(&[pdo::mapping_entry(od::STATUSWORD, 0, 16)]);
                self.tpdo[1].map = PdoMap::new(&[
                    pdo::mapping_entry(od::STATUSWORD, 0, 16),
                    pdo::mapping_entry(od::MODES_OF_OPERATION_DISPLAY, 0, 8),
                ]);
            }
        }
        for t in &mut self.tpdo {
            t.sync_count = 0;
        }
    }

    /// Application objects to their defaults (reset node).
    fn reset_application(&mut self) {
        self.state = State::SwitchOnDisabled;
        self.controlword = Controlword(0);
        self.quick_stop_option = 2;
        self.abort_connection_option = 1;
        self.quick_stop_decel = self.cfg.max_accel as u32;
        self.mode = 0;
        self.profile_accel = self.cfg.profile_accel;
        self.profile_decel = self.cfg.profile_accel;
        self.target_velocity = 0;
        self.interpolation_period = (1, -3);
        self.error_register = 0;
        self.fault_code = 0;
    }

    // ---- observers ----

    pub fn node(&self) -> NodeId {
        self.cfg.node
    }
    pub fn config(&self) -> &DriveConfig {
        &self.cfg
    }
    /// The NMT state (`BootUp` until the first tick has booted the node).
    pub fn nmt_state(&self) -> NmtState {
        self.nmt
    }
    pub fn state(&self) -> State {
        self.state
    }
    pub fn statusword(&self) -> u16 {
        let mut sw = self.state.statusword_bits() | 0x0200; // remote
        if self.state != State::NotReadyToSwitchOn && self.motor_power {
            sw |= 0x0010; // voltage enabled
        }
        if self.state == State::OperationEnabled
            && (self.velocity - self.target_velocity as f64).abs() < 1.0
        {
            sw |= 0x0400; // target reached
        }
        sw
    }
    pub fn controlword(&self) -> Controlword {
        self.controlword
    }
    pub fn mode_of_operation(&self) -> i8 {
        self.mode
    }
    pub fn target_velocity(&self) -> i32 {
        self.target_velocity
    }
    pub fn heartbeat_ms(&self) -> u16 {
        self.heartbeat_ms
    }
    /// 0x606C: the measured velocity, counts/s. With external feedback ([`Drive::set_feedback`])
    /// the fed velocity; otherwise the drive's own velocity plus the configured noise, rounded.
    pub fn velocity_actual(&self) -> i32 {
        match self.feedback {
            Some((v, _)) => v,
            None => (self.velocity + self.velocity_noise_sample)
                .round()
                .clamp(i32::MIN as f64, i32::MAX as f64) as i32,
        }
    }
    /// 0x6064: the encoder count since power-on ([`Drive::reboot`] starts it from 0). With
    /// external feedback the fed count; otherwise the floor of the drive's own integrated
    /// position (wrapping in i32).
    pub fn position_actual(&self) -> i32 {
        self.position_actual_raw()
            .wrapping_sub(self.position_offset)
    }
    fn position_actual_raw(&self) -> i32 {
        match self.feedback {
            Some((_, p)) => p,
            None => (self.position.floor() as i64) as i32,
        }
    }
    /// External encoder: from now on 0x606C reports `velocity_counts` (counts/s) and 0x6064
    /// `position_counts` (counts), in SDO answers and TPDOs, until the next call or
    /// [`Drive::clear_feedback`]. The drive's own velocity loop (lag, acceleration limits,
    /// statusword "target reached", [`Drive::wheel_velocity`]) is unchanged, and the configured
    /// `velocity_noise` no longer applies (the feeder's measurement has its own noise).
    /// The sim's runner feeds the world's wheel encoders here every tick.
    pub fn set_feedback(&mut self, velocity_counts: i32, position_counts: i32) {
        self.feedback = Some((velocity_counts, position_counts));
    }
    /// Back to the drive's own integration for 0x606C and 0x6064.
    pub fn clear_feedback(&mut self) {
        self.feedback = None;
    }
    /// The fed encoder values (velocity counts/s, position counts), if any.
    pub fn feedback(&self) -> Option<(i32, i32)> {
        self.feedback
    }
    /// The wheel velocity the drive's velocity loop realises, rad/s: what the motor is commanded
    /// to turn (the sim's world wheels follow it); not a measurement.
    pub fn wheel_velocity(&self) -> f64 {
        self.velocity / self.cfg.counts_per_wheel_rad()
    }
    /// The wheel angle integrated from [`Drive::wheel_velocity`], rad.
    pub fn wheel_angle(&self) -> f64 {
        self.position / self.cfg.counts_per_wheel_rad()
    }
    pub fn fault_code(&self) -> u16 {
        self.fault_code
    }

    // ---- fault injection ----

    /// A drive fault with an EMCY error code (e.g. 0x2310 over-current): fault reaction, then fault.
    pub fn inject_fault(&mut self, code: u16) {
        self.record_error(code);
        self.fault_code = code;
        self.error_register |= ErrorRegister::GENERIC | class_bit(code);
        self.state = State::FaultReactionActive;
        self.pending_emcy = Some(EmcyRepr {
            error_code: code,
            error_register: ErrorRegister(self.error_register),
            vendor: [0; 5],
        });
    }
    /// An EMCY warning with this error code (e.g. 0x8120 CAN error passive): the EMCY carries the
    /// error register with the generic and communication bits added (not kept: the condition
    /// is momentary), the code goes into 0x1003; the drive's state is unchanged.
    pub fn inject_warning(&mut self, code: u16) {
        self.record_error(code);
        self.pending_emcy = Some(EmcyRepr {
            error_code: code,
            error_register: ErrorRegister(
                self.error_register | ErrorRegister::GENERIC | ErrorRegister::COMMUNICATION,
            ),
            vendor: [0; 5],
        });
    }
    /// The motor power (the power stage's supply, which an e-stop cuts) off or on. Off: statusword
    /// bit 4 (voltage enabled) clears and the drive faults with 0x3220 (CiA 402 DC link
    /// under-voltage), unless it is in fault already; a fault reset is refused (the drive stays
    /// in fault) until the power is back. On: bit 4 again, and the next fault reset clears it.
    pub fn set_motor_power(&mut self, on: bool) {
        let was = self.motor_power;
        self.motor_power = on;
        if was && !on && !matches!(self.state, State::Fault | State::FaultReactionActive) {
            self.inject_fault(protocol::can::emcy::code::DC_LINK_UNDER_VOLTAGE);
        }
    }
    /// Whether the motor power is on ([`Drive::set_motor_power`]).
    pub fn motor_power(&self) -> bool {
        self.motor_power
    }
    /// The pre-defined error field 0x1003, newest first.
    pub fn error_history(&self) -> &[u32] {
        &self.error_history[..self.error_count as usize]
    }
    /// An error into 0x1003 at sub 1, the older ones down by one (the oldest drops out).
    fn record_error(&mut self, code: u16) {
        self.error_history.copy_within(0..ERROR_HISTORY_LEN - 1, 1);
        self.error_history[0] = code as u32;
        self.error_count = (self.error_count + 1).min(ERROR_HISTORY_LEN as u8);
    }
    /// 0x1003: sub 0 the count, subs 1..=count the entries (CiA 301: a sub past the count is
    /// "no data": abort 0x0800 0024 is not in this subset, so "no such sub-index").
    fn error_history_read(&self, sub: u8) -> Result<Expedited, AbortCode> {
        match sub {
            0 => Ok(Expedited::from_u8(self.error_count)),
            s if s <= self.error_count => {
                Ok(Expedited::from_u32(self.error_history[s as usize - 1]))
            }
            _ => Err(AbortCode::NoSubindex),
        }
    }
    /// Stop (true) or resume (false) the heartbeat, everything else unchanged.
    pub fn set_heartbeat_stopped(&mut self, stopped: bool) {
        self.heartbeat_stopped = stopped;
    }
    /// Bus silence: the drive neither receives nor sends (a cut cable or a dead transceiver).
    pub fn set_bus_silent(&mut self, silent: bool) {
        self.silent = silent;
    }
    /// A reboot, as after a brown-out (the logic supply dipped and came back): every object to
    /// its power-on default (CiA 301: the communication and application objects are reset at
    /// power-on; what the master wrote is gone unless it was stored with 0x1010, which this
    /// master does not do), the power stage off (switch on disabled: the wheel brakes), the
    /// encoder count from 0 (an incremental encoder counts from power-on), then on the next
    /// tick the boot-up message (heartbeat 0x700 + id, state 0x00) and pre-operational.
    pub fn reboot(&mut self) {
        self.reset_application();
        self.reset_communication();
        self.consumer = (0, 0);
        self.consumer_heard = None;
        self.pending_emcy = None;
        self.nmt = NmtState::BootUp;
        self.booted = false;
        self.position_offset = self.position_actual_raw();
        self.rpdo1.last_rx = None;
        self.error_history = [0; ERROR_HISTORY_LEN];
        self.error_count = 0;
    }

    // ---- the two entry points ----

    /// A frame received at `now`. Returns the frames to send in answer.
    pub fn on_frame(&mut self, id: u16, data: &[u8], now: Duration) -> Out {
        let mut out = Out::new();
        if self.silent || !self.booted {
            return out;
        }
        self.now = now;
        // RPDOs are matched by their configured COB-ID (a master may change it) and decoded by
        // the configured mapping, not by the product's fixed layout.
        if self.rpdo1.comm.valid() && id == self.rpdo1.comm.id() {
            if self.nmt == NmtState::Operational {
                self.on_rpdo(id, data, &mut out);
            }
            return out;
        }
        // Anything malformed is ignored, as a CANopen device does.
        let Ok(msg) = Message::classify(id, data) else {
            return out;
        };
        match msg {
            Message::Nmt(r) if r.target.addresses(self.cfg.node) => {
                self.on_nmt(r.command, &mut out)
            }
            Message::Sync(_) if self.nmt == NmtState::Operational => self.on_sync(&mut out),
            Message::Heartbeat { node, .. }
                if self.consumer.1 > 0 && node.get() == self.consumer.0 =>
            {
                self.consumer_heard = Some(now);
            }
            Message::SdoRequest { node, sdo } if node == self.cfg.node && self.sdo_allowed() => {
                if let Some(resp) = self.on_sdo(sdo) {
                    let _ = out.push(RawFrame::from(Message::SdoResponse { node, sdo: resp }));
                }
            }
            _ => {}
        }
        out
    }

    /// Time passes: `now` is the current time, `dt` (s) the step since the last tick.
    /// Boots the node on the first call; integrates the wheel; sends heartbeats, EMCY and
    /// event-timer TPDOs.
    pub fn tick(&mut self, now: Duration, dt: f64) -> Out {
        let mut out = Out::new();
        self.now = now;
        if !self.booted {
            self.booted = true;
            self.state = State::SwitchOnDisabled; // transition 1, automatic after initialisation
            self.boot(&mut out);
        }
        self.step_physics(dt);
        match self.state {
            State::FaultReactionActive => self.state = State::Fault, // 14
            State::QuickStopActive
                if self.velocity == 0.0 && quick_stop_ends_disabled(self.quick_stop_option) =>
            {
                self.state = State::SwitchOnDisabled // 12, automatic for option codes 0-4
            }
            _ => {}
        }
        // RPDO timeout (CiA 301 event timer of an RPDO): the master stopped commanding; a drive
        // that is powered faults (EMCY 0x8250) and stops rather than run on the last target.
        let timer = self.rpdo1.comm.event_timer_ms;
        if let Some(last) = self.rpdo1.last_rx {
            let powered = matches!(self.state, State::OperationEnabled | State::QuickStopActive);
            if timer > 0
                && self.nmt == NmtState::Operational
                && powered
                && now.saturating_sub(last) > Duration::from_millis(timer as u64)
            {
                self.rpdo1.last_rx = None;
                self.inject_fault(0x8250);
                self.state = State::FaultReactionActive;
            }
        }
        // Heartbeat consumer: the watched node (the master) fell silent.
        if let (Some(heard), (_, ms)) = (self.consumer_heard, self.consumer) {
            if ms > 0
                && self.nmt == NmtState::Operational
                && now.saturating_sub(heard) > Duration::from_millis(ms as u64)
            {
                self.consumer_heard = None;
                self.on_connection_lost();
            }
        }
        if let Some(e) = self.pending_emcy.take() {
            let _ = out.push(RawFrame::from(Message::Emcy {
                node: self.cfg.node,
                emcy: e,
            }));
        }
        if self.heartbeat_ms > 0 && now >= self.next_heartbeat {
            if !self.heartbeat_stopped {
                let _ = out.push(RawFrame::from(Message::Heartbeat {
                    node: self.cfg.node,
                    state: self.nmt,
                }));
            }
            self.next_heartbeat = now + Duration::from_millis(self.heartbeat_ms as u64);
        }
        if self.nmt == NmtState::Operational {
            for i in 0..2 {
                let t = self.tpdo[i];
                if t.comm.valid()
                    && t.comm.transmission_type >= 254
                    && t.comm.event_timer_ms > 0
                    && now >= t.next_event
                {
                    if let Some(f) = self.tpdo_frame(i) {
                        let _ = out.push(f);
                    }
                    self.tpdo[i].next_event =
                        now + Duration::from_millis(t.comm.event_timer_ms as u64);
                }
            }
        }
        if self.silent {
            out.clear();
        }
        out
    }

    /// The heartbeat event (0x6007's reaction, CiA 402): EMCY 0x8130 (life guard / heartbeat
    /// error, communication bit of the error register) and a quick stop, a disable voltage or a
    /// fault.
    fn on_connection_lost(&mut self) {
        self.error_register |= 0x10; // communication error
        self.pending_emcy = Some(EmcyRepr {
            error_code: 0x8130,
            error_register: ErrorRegister(self.error_register),
            vendor: [0; 5],
        });
        let enabled = matches!(
            self.state,
            State::OperationEnabled | State::SwitchedOn | State::ReadyToSwitchOn
        );
        match self.abort_connection_option {
            3 if self.state == State::OperationEnabled => self.state = State::QuickStopActive,
            2 if enabled => self.state = State::SwitchOnDisabled,
            1 => {
                self.inject_fault(0x8130);
                self.state = State::FaultReactionActive;
            }
            _ => {}
        }
    }

    fn boot(&mut self, out: &mut Out) {
        self.nmt = NmtState::PreOperational;
        let _ = out.push(RawFrame::from(Message::Heartbeat {
            node: self.cfg.node,
            state: NmtState::BootUp,
        }));
        self.next_heartbeat = self.now + Duration::from_millis(self.heartbeat_ms as u64);
    }

    fn sdo_allowed(&self) -> bool {
        matches!(self.nmt, NmtState::PreOperational | NmtState::Operational)
    }

    fn on_nmt(&mut self, c: NmtCommand, out: &mut Out) {
        match c {
            NmtCommand::Start => self.nmt = NmtState::Operational,
            NmtCommand::Stop => self.nmt = NmtState::Stopped,
            NmtCommand::EnterPreOperational => self.nmt = NmtState::PreOperational,
            NmtCommand::ResetNode => {
                self.reset_application();
                self.reset_communication();
                self.boot(out);
            }
            NmtCommand::ResetCommunication => {
                self.reset_communication();
                self.boot(out);
            }
        }
    }

    fn on_sync(&mut self, out: &mut Out) {
        if let Some(f) = self.rpdo1.pending.take() {
            self.apply_rpdo(f.data());
        }
        for i in 0..2 {
            let t = self.tpdo[i];
            if !t.comm.valid() || !(1..=240).contains(&t.comm.transmission_type) {
                continue;
            }
            let c = self.tpdo[i].sync_count + 1;
            if c >= t.comm.transmission_type {
                self.tpdo[i].sync_count = 0;
                if let Some(f) = self.tpdo_frame(i) {
                    let _ = out.push(f);
                }
            } else {
                self.tpdo[i].sync_count = c;
            }
        }
    }

    fn rpdo_length_error(&mut self, got: usize, out: &mut Out) {
        let need = self.rpdo1.map.bytes();
        let code = if got < need { 0x8210 } else { 0x8220 };
        let _ = out.push(RawFrame::from(Message::Emcy {
            node: self.cfg.node,
            emcy: EmcyRepr {
                error_code: code,
                error_register: ErrorRegister(self.error_register | ErrorRegister::COMMUNICATION),
                vendor: [0; 5],
            },
        }));
    }

    fn on_rpdo(&mut self, id: u16, data: &[u8], out: &mut Out) {
        if data.len() < self.rpdo1.map.bytes() {
            self.rpdo_length_error(data.len(), out);
            return;
        }
        self.rpdo1.last_rx = Some(self.now);
        if self.rpdo1.comm.transmission_type <= 240 {
            self.rpdo1.pending = RawFrame::new(id, data).ok();
        } else {
            self.apply_rpdo(data);
        }
    }

    fn apply_rpdo(&mut self, data: &[u8]) {
        let mut at = 0usize;
        let map = self.rpdo1.map;
        for &e in &map.entries[..map.count as usize] {
            let n = (e & 0xFF) as usize / 8;
            let mut b = [0u8; 4];
            b[..n].copy_from_slice(&data[at..at + n]);
            at += n;
            let _ = self.write_mapped(
                (e >> 16) as u16,
                Expedited::new(b, n as u8).unwrap_or(Expedited::from_u8(0)),
            );
        }
    }

    fn tpdo_frame(&self, i: usize) -> Option<RawFrame> {
        let t = &self.tpdo[i];
        let mut data = [0u8; 8];
        let mut at = 0usize;
        for &e in &t.map.entries[..t.map.count as usize] {
            let n = (e & 0xFF) as usize / 8;
            let v = self
                .od_read((e >> 16) as u16, ((e >> 8) & 0xFF) as u8)
                .ok()?;
            data[at..at + n].copy_from_slice(&v.as_u32().to_le_bytes()[..n]);
            at += n;
        }
        RawFrame::new(t.comm.id(), &data[..at]).ok()
    }

    fn set_controlword(&mut self, cw: Controlword) {
        let prev = self.controlword;
        let before = self.state;
        self.state = apply_controlword(self.state, prev, cw, self.quick_stop_option);
        if before == State::Fault && !self.motor_power {
            // under-voltage: the cause persists, the reset does not take
            self.state = State::Fault;
        }
        self.controlword = cw;
        if before == State::Fault && self.state != State::Fault {
            // fault reset: error cleared, EMCY "error reset"
            self.fault_code = 0;
            self.error_register = 0;
            self.pending_emcy = Some(EmcyRepr {
                error_code: 0,
                error_register: ErrorRegister(0),
                vendor: [0; 5],
            });
        }
    }

    fn step_physics(&mut self, dt: f64) {
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        let velocity_mode = matches!(
            self.mode,
            od::MODE_PROFILE_VELOCITY | od::MODE_CYCLIC_SYNC_VELOCITY
        );
        let v0 = self.velocity;
        let new_v = match self.state {
            // Profile velocity (CiA 402 pv): the drive's profile generator ramps the demand to
            // the target linearly with 0x6083 (speeding up) and 0x6084 (slowing down), at most
            // the physical limit; the velocity loop follows the ramp.
            State::OperationEnabled
                if self.mode == od::MODE_PROFILE_VELOCITY && !self.controlword.halt() =>
            {
                let setpoint = self.target_velocity as f64;
                let speeding_up = setpoint.abs() > v0.abs() && setpoint * v0 >= 0.0;
                let profile = if speeding_up {
                    self.profile_accel
                } else {
                    self.profile_decel
                };
                let max_dv = self.cfg.max_accel.min(profile as f64) * dt;
                v0 + (setpoint - v0).clamp(-max_dv, max_dv)
            }
            // Cyclic synchronous velocity: the setpoint goes to the velocity loop (lag and
            // acceleration limit).
            State::OperationEnabled if velocity_mode && !self.controlword.halt() => {
                // following: first-order lag, exact over dt, then the acceleration limit
                let setpoint = self.target_velocity as f64;
                let speeding_up = setpoint.abs() > v0.abs();
                let profile = if speeding_up {
                    self.profile_accel
                } else {
                    self.profile_decel
                };
                let max_dv = self.cfg.max_accel.min(profile as f64) * dt;
                let tau = self.cfg.time_constant_s.max(1e-6);
                let lagged = v0 + (setpoint - v0) * (1.0 - (-dt / tau).exp());
                let v = v0 + (lagged - v0).clamp(-max_dv, max_dv);
                if (v - setpoint).abs() < 1e-3 {
                    setpoint
                } else {
                    v
                }
            }
            // halt, or enabled without a velocity mode: ramp down with the profile deceleration
            State::OperationEnabled => {
                ramp_to_zero(v0, self.cfg.max_accel.min(self.profile_decel as f64) * dt)
            }
            // quick stop: the quick-stop ramp (0x6085), at most the physical limit
            State::QuickStopActive => ramp_to_zero(
                v0,
                self.cfg.max_accel.min(self.quick_stop_decel as f64) * dt,
            ),
            // fault reaction, and every state without power: stop at the physical limit
            _ => ramp_to_zero(v0, self.cfg.max_accel * dt),
        };
        self.position += 0.5 * (v0 + new_v) * dt;
        self.velocity = new_v;
        if self.cfg.velocity_noise > 0.0 {
            self.velocity_noise_sample = self.cfg.velocity_noise * self.gaussian();
        }
    }

    /// A standard normal sample (Box-Muller over xorshift64): deterministic for a seed.
    fn gaussian(&mut self) -> f64 {
        let mut uniform = || {
            self.rng ^= self.rng << 13;
            self.rng ^= self.rng >> 7;
            self.rng ^= self.rng << 17;
            ((self.rng >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let (u1, u2) = (uniform(), uniform());
        (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos()
    }

    // ---- object dictionary ----

    /// The answer to a request (none to a client's abort).
    fn on_sdo(&mut self, req: SdoRequest) -> Option<SdoResponse> {
        Some(match req {
            SdoRequest::Upload { index, subindex } => match self.od_read(index, subindex) {
                Ok(data) => SdoResponse::Upload {
                    index,
                    subindex,
                    data,
                },
                Err(code) => SdoResponse::Abort {
                    index,
                    subindex,
                    code,
                },
            },
            SdoRequest::Download {
                index,
                subindex,
                data,
            } => match self.od_write(index, subindex, data) {
                Ok(()) => SdoResponse::Download { index, subindex },
                Err(code) => SdoResponse::Abort {
                    index,
                    subindex,
                    code,
                },
            },
            SdoRequest::Abort { .. } => return None,
        })
    }

    /// Read an object. Objects: 0x1000 device type, 0x1001 error register, 0x1016, 0x1017, 0x1018
    /// identity, 0x1400, 0x1600, 0x1800, 0x1801, 0x1A00, 0x1A01, 0x6007, 0x6040, 0x6041, 0x605A,
    /// 0x6060, 0x6061, 0x6064, 0x606C, 0x6083, 0x6084, 0x6085, 0x60FF.
    pub fn od_read(&self, index: u16, sub: u8) -> Result<Expedited, AbortCode> {
        let single = |e: Expedited| {
            if sub == 0 {
                Ok(e)
            } else {
                Err(AbortCode::NoSubindex)
            }
        };
        match index {
            od::DEVICE_TYPE => single(Expedited::from_u32(DEVICE_TYPE)),
            0x1001 => single(Expedited::from_u8(self.error_register)),
            protocol::can::emcy::PRE_DEFINED_ERROR_FIELD => self.error_history_read(sub),
            od::PRODUCER_HEARTBEAT_TIME => single(Expedited::from_u16(self.heartbeat_ms)),
            od::CONSUMER_HEARTBEAT_TIME
            | od::ABORT_CONNECTION_OPTION_CODE
            | od::QUICK_STOP_DECELERATION
                if self.cfg.without_master_watch =>
            {
                Err(AbortCode::NoObject)
            }
            od::CONSUMER_HEARTBEAT_TIME => match sub {
                0 => Ok(Expedited::from_u8(1)),
                1 => Ok(Expedited::from_u32(
                    ((self.consumer.0 as u32) << 16) | self.consumer.1 as u32,
                )),
                _ => Err(AbortCode::NoSubindex),
            },
            od::ABORT_CONNECTION_OPTION_CODE => {
                single(Expedited::from_i16(self.abort_connection_option))
            }
            od::QUICK_STOP_DECELERATION => single(Expedited::from_u32(self.quick_stop_decel)),
            // CiA 301 identity: sub 0 the highest sub-index, then vendor-id, product code,
            // revision number, serial number.
            od::IDENTITY if self.cfg.without_identity_details => match sub {
                0 => Ok(Expedited::from_u8(1)),
                1 => Ok(Expedited::from_u32(self.cfg.identity.vendor_id)),
                _ => Err(AbortCode::NoSubindex),
            },
            od::IDENTITY => match sub {
                0 => Ok(Expedited::from_u8(4)),
                1 => Ok(Expedited::from_u32(self.cfg.identity.vendor_id)),
                2 => Ok(Expedited::from_u32(self.cfg.identity.product_code)),
                3 => Ok(Expedited::from_u32(self.cfg.identity.revision)),
                4 => Ok(Expedited::from_u32(self.cfg.identity.serial_number)),
                _ => Err(AbortCode::NoSubindex),
            },
            od::RPDO1_COMMUNICATION => comm_read(&self.rpdo1.comm, sub, false),
            od::TPDO1_COMMUNICATION => comm_read(&self.tpdo[0].comm, sub, true),
            od::TPDO2_COMMUNICATION => comm_read(&self.tpdo[1].comm, sub, true),
            od::RPDO1_MAPPING => map_read(&self.rpdo1.map, sub),
            od::TPDO1_MAPPING => map_read(&self.tpdo[0].map, sub),
            od::TPDO2_MAPPING => map_read(&self.tpdo[1].map, sub),
            od::CONTROLWORD => single(Expedited::from_u16(self.controlword.0)),
            od::STATUSWORD => single(Expedited::from_u16(self.statusword())),
            od::QUICK_STOP_OPTION_CODE => single(Expedited::from_i16(self.quick_stop_option)),
            od::MODES_OF_OPERATION => single(Expedited::from_i8(self.mode)),
            od::MODES_OF_OPERATION_DISPLAY => single(Expedited::from_i8(self.mode)),
            od::POSITION_ACTUAL_VALUE => single(Expedited::from_i32(self.position_actual())),
            od::VELOCITY_ACTUAL_VALUE => single(Expedited::from_i32(self.velocity_actual())),
            od::PROFILE_ACCELERATION => single(Expedited::from_u32(self.profile_accel)),
            od::PROFILE_DECELERATION => single(Expedited::from_u32(self.profile_decel)),
            od::TARGET_VELOCITY => single(Expedited::from_i32(self.target_velocity)),
            od::SUPPORTED_DRIVE_MODES => match self.cfg.supported_modes {
                Some(bits) => single(Expedited::from_u32(bits)),
                None => Err(AbortCode::NoObject),
            },
            od::INTERPOLATION_TIME_PERIOD if self.cfg.without_interpolation_period => {
                Err(AbortCode::NoObject)
            }
            od::INTERPOLATION_TIME_PERIOD => match sub {
                0 => Ok(Expedited::from_u8(2)),
                1 => Ok(Expedited::from_u8(self.interpolation_period.0)),
                2 => Ok(Expedited::from_i8(self.interpolation_period.1)),
                _ => Err(AbortCode::NoSubindex),
            },
            _ => Err(AbortCode::NoObject),
        }
    }

    /// Write an object (SDO download). Checks existence, access, size, then the value.
    pub fn od_write(&mut self, index: u16, sub: u8, data: Expedited) -> Result<(), AbortCode> {
        // existence (and sub-index) first: read tells
        let current = self.od_read(index, sub)?;
        let size = |n: u8| -> Result<(), AbortCode> {
            match data.len().cmp(&n) {
                core::cmp::Ordering::Greater => Err(AbortCode::LengthTooHigh),
                core::cmp::Ordering::Less => Err(AbortCode::LengthTooLow),
                core::cmp::Ordering::Equal => Ok(()),
            }
        };
        match index {
            0x1000
            | 0x1001
            | 0x1018
            | od::STATUSWORD
            | od::MODES_OF_OPERATION_DISPLAY
            | od::POSITION_ACTUAL_VALUE
            | od::VELOCITY_ACTUAL_VALUE
            | od::SUPPORTED_DRIVE_MODES => Err(AbortCode::ReadOnly),
            // The period of the SYNCs a CSV drive interpolates its setpoints over (CiA 402).
            // This drive stores it and applies each setpoint at once (no interpolation).
            od::INTERPOLATION_TIME_PERIOD => match sub {
                0 => Err(AbortCode::ReadOnly),
                1 => {
                    size(1)?;
                    self.interpolation_period.0 = data.as_u32() as u8;
                    Ok(())
                }
                _ => {
                    size(1)?;
                    let index = data.as_i32() as i8;
                    // CiA 402 allows -128..=63; a drive takes microseconds to seconds
                    if !(-6..=0).contains(&index) {
                        return Err(AbortCode::InvalidValue);
                    }
                    self.interpolation_period.1 = index;
                    Ok(())
                }
            },
            od::CONSUMER_HEARTBEAT_TIME if sub == 0 => Err(AbortCode::ReadOnly),
            od::CONSUMER_HEARTBEAT_TIME => {
                size(4)?;
                let v = data.as_u32();
                let node = ((v >> 16) & 0xFF) as u8;
                if v & 0xFF00_0000 != 0 || node > 127 {
                    return Err(AbortCode::InvalidValue);
                }
                self.consumer = (node, v as u16);
                self.consumer_heard = None;
                Ok(())
            }
            od::ABORT_CONNECTION_OPTION_CODE => {
                size(2)?;
                let c = data.as_i32() as i16;
                if (0..=3).contains(&c) {
                    self.abort_connection_option = c;
                    Ok(())
                } else {
                    Err(AbortCode::InvalidValue)
                }
            }
            od::QUICK_STOP_DECELERATION => {
                size(4)?;
                match data.as_u32() {
                    0 => Err(AbortCode::ValueTooLow),
                    v => {
                        self.quick_stop_decel = v;
                        Ok(())
                    }
                }
            }
            od::PRODUCER_HEARTBEAT_TIME => {
                size(2)?;
                self.heartbeat_ms = data.as_u32() as u16;
                self.next_heartbeat = self.now + Duration::from_millis(self.heartbeat_ms as u64);
                Ok(())
            }
            od::RPDO1_COMMUNICATION | od::TPDO1_COMMUNICATION | od::TPDO2_COMMUNICATION => {
                let tx = index != od::RPDO1_COMMUNICATION;
                let comm = match index {
                    od::RPDO1_COMMUNICATION => &mut self.rpdo1.comm,
                    od::TPDO1_COMMUNICATION => &mut self.tpdo[0].comm,
                    _ => &mut self.tpdo[1].comm,
                };
                match sub {
                    0 => Err(AbortCode::ReadOnly),
                    1 => {
                        size(4)?;
                        let v = data.as_u32();
                        // the identifier may change only while the PDO is invalid (CiA 301)
                        if comm.valid()
                            && v & 0x8000_0000 == 0
                            && (v & 0x7FF) != comm.cob_id & 0x7FF
                        {
                            return Err(AbortCode::InvalidValue);
                        }
                        if v & 0x2000_0000 != 0 || (v & 0x7FF) == 0 {
                            return Err(AbortCode::InvalidValue); // 29-bit ids, id 0
                        }
                        comm.cob_id = v & 0xC000_07FF;
                        Ok(())
                    }
                    2 => {
                        size(1)?;
                        let t = data.as_u32() as u8;
                        if (241..=251).contains(&t) || (tx && t == 0) {
                            return Err(AbortCode::InvalidValue);
                        }
                        comm.transmission_type = t;
                        Ok(())
                    }
                    3 => {
                        size(2)?;
                        if comm.valid() {
                            return Err(AbortCode::DeviceState);
                        }
                        comm.inhibit_100us = data.as_u32() as u16;
                        Ok(())
                    }
                    5 => {
                        size(2)?;
                        comm.event_timer_ms = data.as_u32() as u16;
                        Ok(())
                    }
                    _ => Err(AbortCode::NoSubindex),
                }
            }
            od::RPDO1_MAPPING | od::TPDO1_MAPPING | od::TPDO2_MAPPING => {
                let dir = if index == od::RPDO1_MAPPING {
                    Dir::Rx
                } else {
                    Dir::Tx
                };
                let (comm, map) = match index {
                    od::RPDO1_MAPPING => (self.rpdo1.comm, &mut self.rpdo1.map),
                    od::TPDO1_MAPPING => (self.tpdo[0].comm, &mut self.tpdo[0].map),
                    _ => (self.tpdo[1].comm, &mut self.tpdo[1].map),
                };
                if comm.valid() {
                    return Err(AbortCode::DeviceState); // invalidate the PDO first
                }
                if sub == 0 {
                    size(1)?;
                    let n = data.as_u32() as u8;
                    if n > 8 {
                        return Err(AbortCode::ValueTooHigh);
                    }
                    let mut bits = 0u32;
                    for &e in &map.entries[..n as usize] {
                        if mappable(e, dir).is_none() {
                            return Err(AbortCode::NotMappable);
                        }
                        bits += e & 0xFF;
                    }
                    if bits > 64 {
                        return Err(AbortCode::PdoLengthExceeded);
                    }
                    map.count = n;
                    Ok(())
                } else {
                    size(4)?;
                    if map.count != 0 {
                        return Err(AbortCode::DeviceState); // sub 0 must be 0 while mapping
                    }
                    let e = data.as_u32();
                    if mappable(e, dir).is_none() {
                        return Err(AbortCode::NotMappable);
                    }
                    map.entries[sub as usize - 1] = e;
                    Ok(())
                }
            }
            od::CONTROLWORD
            | od::QUICK_STOP_OPTION_CODE
            | od::MODES_OF_OPERATION
            | od::TARGET_VELOCITY
            | od::PROFILE_ACCELERATION
            | od::PROFILE_DECELERATION => {
                size(current.len())?;
                self.write_mapped(index, data)
            }
            _ => Err(AbortCode::NoObject),
        }
    }

    /// Write an application object (from an SDO or an RPDO); the size is already checked.
    fn write_mapped(&mut self, index: u16, data: Expedited) -> Result<(), AbortCode> {
        match index {
            od::CONTROLWORD => {
                self.set_controlword(Controlword(data.as_u32() as u16));
                Ok(())
            }
            od::TARGET_VELOCITY => {
                self.target_velocity = data.as_i32();
                Ok(())
            }
            od::MODES_OF_OPERATION => {
                let m = data.as_i32() as i8;
                let bit = match m {
                    od::MODE_PROFILE_VELOCITY => od::SUPPORTS_PROFILE_VELOCITY,
                    od::MODE_CYCLIC_SYNC_VELOCITY => od::SUPPORTS_CYCLIC_SYNC_VELOCITY,
                    _ => 0,
                };
                let supported = match self.cfg.supported_modes {
                    Some(bits) => bits & bit != 0,
                    None => bit != 0,
                };
                if supported || m == 0 {
                    self.mode = m;
                    Ok(())
                } else {
                    // a velocity drive: no position or torque modes, and only those of 0x6502
                    Err(AbortCode::InvalidValue)
                }
            }
            od::QUICK_STOP_OPTION_CODE => {
                let q = data.as_i32() as i16;
                if (0..=8).contains(&q) && q != 3 && q != 4 && q != 7 && q != 8 {
                    self.quick_stop_option = q;
                    Ok(())
                } else {
                    Err(AbortCode::InvalidValue) // 0, 1, 2, 5, 6 supported (no current/voltage limit stop)
                }
            }
            od::PROFILE_ACCELERATION | od::PROFILE_DECELERATION => {
                let v = data.as_u32();
                if v == 0 {
                    return Err(AbortCode::ValueTooLow);
                }
                if index == od::PROFILE_ACCELERATION {
                    self.profile_accel = v;
                } else {
                    self.profile_decel = v;
                }
                Ok(())
            }
            _ => Err(AbortCode::NotMappable),
        }
    }
}

/// A non-zero xorshift state from any seed (splitmix64's finaliser).
fn seed_rng(seed: u64) -> u64 {
    let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    if z == 0 {
        1
    } else {
        z
    }
}

fn ramp_to_zero(v: f64, max_dv: f64) -> f64 {
    if v.abs() <= max_dv {
        0.0
    } else {
        v - max_dv.copysign(v)
    }
}

fn class_bit(code: u16) -> u8 {
    match code >> 12 {
        0x2 => ErrorRegister::CURRENT,
        0x3 => ErrorRegister::VOLTAGE,
        0x4 => ErrorRegister::TEMPERATURE,
        0x8 => ErrorRegister::COMMUNICATION,
        _ => ErrorRegister::MANUFACTURER,
    }
}

/// Whether a mapping entry names an object mappable in that direction (its size must match).
fn mappable(e: u32, dir: Dir) -> Option<()> {
    let index = (e >> 16) as u16;
    let sub = ((e >> 8) & 0xFF) as u8;
    let bits = (e & 0xFF) as u8;
    let need = match (dir, index) {
        (Dir::Rx, od::CONTROLWORD) => 16,
        (Dir::Rx, od::TARGET_VELOCITY) => 32,
        (Dir::Rx, od::MODES_OF_OPERATION) => 8,
        (Dir::Tx, od::STATUSWORD) => 16,
        (Dir::Tx, od::VELOCITY_ACTUAL_VALUE) => 32,
        (Dir::Tx, od::POSITION_ACTUAL_VALUE) => 32,
        (Dir::Tx, od::MODES_OF_OPERATION_DISPLAY) => 8,
        _ => return None,
    };
    (sub == 0 && bits == need).then_some(())
}

fn comm_read(c: &PdoComm, sub: u8, tx: bool) -> Result<Expedited, AbortCode> {
    match sub {
        0 => Ok(Expedited::from_u8(5)),
        1 => Ok(Expedited::from_u32(c.cob_id)),
        2 => Ok(Expedited::from_u8(c.transmission_type)),
        3 if tx => Ok(Expedited::from_u16(c.inhibit_100us)),
        5 => Ok(Expedited::from_u16(c.event_timer_ms)),
        _ => Err(AbortCode::NoSubindex),
    }
}

fn map_read(m: &PdoMap, sub: u8) -> Result<Expedited, AbortCode> {
    match sub {
        0 => Ok(Expedited::from_u8(m.count)),
        1..=8 => Ok(Expedited::from_u32(m.entries[sub as usize - 1])),
        _ => Err(AbortCode::NoSubindex),
    }
}

/// Several drives on one in-process bus (no CAN, no I/O): a frame goes to every drive, and what
/// they answer is appended to `out`. Drives do not listen to each other's frames (none of their
/// objects reacts to another drive's), so those need no loop-back. Used by [`crate::can_endpoint`]
/// and by in-process runs (a CANopen master and the drives in one process).
#[derive(Debug, Clone)]
pub struct DriveSet {
    drives: std::vec::Vec<Drive>,
}

impl DriveSet {
    pub fn new(drives: std::vec::Vec<Drive>) -> DriveSet {
        DriveSet { drives }
    }
    /// Drives with the default configuration at these node-ids.
    pub fn with_nodes(nodes: &[NodeId]) -> DriveSet {
        DriveSet::new(
            nodes
                .iter()
                .map(|&n| Drive::new(DriveConfig::new(n)))
                .collect(),
        )
    }
    pub fn drives(&self) -> &[Drive] {
        &self.drives
    }
    pub fn drives_mut(&mut self) -> &mut [Drive] {
        &mut self.drives
    }
    /// The drive with this node-id.
    pub fn drive_mut(&mut self, node: NodeId) -> Option<&mut Drive> {
        self.drives.iter_mut().find(|d| d.node() == node)
    }
    /// A frame on the bus at `now`: every drive sees it; answers are appended to `out`.
    pub fn on_frame(
        &mut self,
        id: u16,
        data: &[u8],
        now: Duration,
        out: &mut std::vec::Vec<RawFrame>,
    ) {
        for d in &mut self.drives {
            out.extend(d.on_frame(id, data, now));
        }
    }
    /// Time passes for every drive; what they send is appended to `out`.
    pub fn tick(&mut self, now: Duration, dt: f64, out: &mut std::vec::Vec<RawFrame>) {
        for d in &mut self.drives {
            out.extend(d.tick(now, dt));
        }
    }
}
