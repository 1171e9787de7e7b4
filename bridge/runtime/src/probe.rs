//! `moca drives probe`: commissioning of the base's wheel drives, behind [`BaseBus`] and
//! [`Clock`] so that it runs against the sim's virtual drives in the tests.
//!
//! For each node of `[base.node_ids]`: NMT reset communication, the boot-up message, the
//! identity (0x1000, 0x1018:01..04) and the supported drive modes (0x6502) read by SDO, the
//! units the configuration implies, and the objects `moca run` writes at configuration (the
//! master's own sequence, [`config_step_for`], not a copy of it).
//!
//! The jog ([`Probe::jog`]): one drive configured as `moca run` configures it (the same
//! sequence, written), NMT start, the master's heartbeat (the drive's consumer watches it: a
//! probe that dies leaves a drive that stops on its own), the CiA 402 path to operation
//! enabled by SDO controlword ([`next_controlword_to_enable`]), a small wheel speed for a fixed
//! time as 0x60FF in the drive's units, zero, then disabled (always, also on an error or a
//! signal). Each controlword and target also goes out in RPDO1 before every SYNC at the base
//! cycle, as `moca run` sends them (a CSV drive wants its cyclic set-point; the RPDO timeout
//! 0x1400:05 written at configuration then watches the probe too). 0x6064 is read before and after. The drive's own encoder sits on the motor: it
//! checks the velocity unit and the encoder resolution against the position (counts per
//! *commanded* wheel turn), not the gear; the gear and the direction need the wheel's real
//! turn, which an observer ([`WheelObserver`]: the operator at the wheel, or the sim's truth
//! in the tests) gives (counts per *observed* wheel turn). The verdict uses the observed turn
//! when there is one.

use std::fmt::Write as _;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use moca_core::canopen_master::{
    config_step_for, ConfigOp, Identity, IdentityObject, MasterConfig,
};
use moca_core::drives::{Wheel, N_DRIVES};
use moca_core::units::{DriveUnits, UnitParams, VelocityUnit};
use protocol::can::cia402::{next_controlword_to_enable, Command, Controlword, State};
use protocol::can::message::RawFrame;
use protocol::can::nmt::{NmtCommand, NmtRepr, NmtState, NmtTarget, SyncRepr};
use protocol::can::pdo::Rpdo1Repr;
use protocol::can::sdo::{AbortCode, Expedited, SdoRequest, SdoResponse};
use protocol::can::{od, Message, NodeId};

use crate::run::io::{BaseBus, BusRx, Clock, LinkError};

/// Why the probe stopped: the node and what failed on it (an SDO's object, a timeout, ...).
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeError {
    /// The node concerned (0: the bus itself).
    pub node: u8,
    pub what: String,
}

impl core::fmt::Display for ProbeError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.node == 0 {
            write!(f, "{}", self.what)
        } else {
            write!(f, "node {}: {}", self.node, self.what)
        }
    }
}

impl std::error::Error for ProbeError {}

fn bus_err(e: LinkError) -> ProbeError {
    ProbeError {
        node: 0,
        what: e.to_string(),
    }
}

/// CiA 402 0x6502 bits and their short names.
const MODE_BITS: [(u32, &str); 10] = [
    (1 << 0, "pp"),
    (1 << 1, "vl"),
    (1 << 2, "pv"),
    (1 << 3, "tq"),
    (1 << 5, "hm"),
    (1 << 6, "ip"),
    (1 << 7, "csp"),
    (1 << 8, "csv"),
    (1 << 9, "cst"),
    (1 << 10, "cstca"),
];

/// 0x6502 decoded: "csv pv" etc. (manufacturer bits 16..31 as "manufacturer 0x...").
pub fn decode_modes(bits: u32) -> String {
    let mut v: Vec<String> = MODE_BITS
        .iter()
        .filter(|(b, _)| bits & b != 0)
        .map(|(_, n)| n.to_string())
        .collect();
    if bits & 0xFFFF_0000 != 0 {
        v.push(format!("manufacturer 0x{:04X}", bits >> 16));
    }
    if v.is_empty() {
        "none".into()
    } else {
        v.join(" ")
    }
}

/// One object read by the probe: its value, or that the drive lacks it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Read {
    Value(u32),
    /// "object / sub-index does not exist".
    Absent(AbortCode),
}

impl Read {
    pub fn value(self) -> Option<u32> {
        match self {
            Read::Value(v) => Some(v),
            Read::Absent(_) => None,
        }
    }
    fn hex(self) -> String {
        match self {
            Read::Value(v) => format!("0x{v:08X}"),
            Read::Absent(_) => "absent".into(),
        }
    }
}

/// What the probe found on one node.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeReport {
    pub node: u8,
    pub wheel: Wheel,
    /// In [`IdentityObject::ALL`] order.
    pub identity: [(IdentityObject, Read); 5],
    /// 0x6502.
    pub supported_modes: Read,
    /// The mode `moca run` would choose (0x6060 code).
    pub mode: i8,
    /// The configuration steps `moca run` performs on this node, in order.
    pub steps: Vec<ConfigOp>,
    /// What `[base.identity]` expects of it (`None` fields: not checked).
    pub expected: Identity,
}

/// The units `[base]` implies for one wheel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelUnits {
    pub counts_per_motor_turn: u32,
    pub gear_ratio: f64,
    pub counts_per_wheel_turn: f64,
    /// Drive velocity units (0x60FF) per wheel rad/s, signed by the wheel's direction.
    pub velocity_per_rad_s: f64,
    pub velocity_unit: VelocityUnit,
    pub direction: i8,
}

impl WheelUnits {
    pub fn new(u: &UnitParams, wheel: Wheel) -> WheelUnits {
        // to_drive rounds: 1000 rad/s, divided back
        let mut big = [0.0; N_DRIVES];
        big[wheel.index()] = 1000.0;
        let v = DriveUnits::new(u).to_drive(&big)[wheel.index()] as f64 / 1000.0;
        WheelUnits {
            counts_per_motor_turn: u.encoder_counts_per_rev,
            gear_ratio: u.gear_ratio,
            counts_per_wheel_turn: u.encoder_counts_per_rev as f64 * u.gear_ratio,
            velocity_per_rad_s: v,
            velocity_unit: u.velocity_unit,
            direction: u.wheel_direction[wheel.index()],
        }
    }
}

fn unit_name(u: VelocityUnit) -> &'static str {
    match u {
        VelocityUnit::Rpm => "rpm (motor)",
        VelocityUnit::CountsPerSecond => "counts/s",
        VelocityUnit::MilliradPerSecond => "mrad/s (motor)",
    }
}

/// One configuration step as text: `write 0x1017:00 = 20 (0x00000014)`, ...
pub fn step_text(op: &ConfigOp) -> String {
    // 32-bit values unsigned (COB-IDs, mapping entries), shorter ones as their signed type
    let val = |d: &Expedited| {
        let w = 2 * d.len() as usize;
        if d.len() >= 4 {
            format!("{} (0x{:0w$X})", d.as_u32(), d.as_u32())
        } else {
            format!("{} (0x{:0w$X})", d.as_i32(), d.as_u32())
        }
    };
    match op {
        ConfigOp::Write {
            index,
            subindex,
            data,
        } => format!("write 0x{index:04X}:{subindex:02X} = {}", val(data)),
        ConfigOp::Expect {
            index,
            subindex,
            value,
        } => format!("read  0x{index:04X}:{subindex:02X}, expect {value}"),
        ConfigOp::Optional {
            index,
            subindex,
            data,
            verify: false,
        } => format!(
            "write 0x{index:04X}:{subindex:02X} = {} (optional)",
            val(data)
        ),
        ConfigOp::Optional {
            index,
            subindex,
            data,
            verify: true,
        } => format!(
            "read  0x{index:04X}:{subindex:02X}, expect {} (read-back)",
            data.as_i32()
        ),
        ConfigOp::ReadIdentity(o) => {
            let (i, s) = o.address();
            format!("read  0x{i:04X}:{s:02X} ({})", o.name())
        }
        ConfigOp::ReadSupportedModes => "read  0x6502:00 (supported drive modes)".into(),
    }
}

fn mode_name(m: i8) -> &'static str {
    match m {
        od::MODE_CYCLIC_SYNC_VELOCITY => "csv (9)",
        od::MODE_PROFILE_VELOCITY => "pv (3)",
        _ => "not a velocity mode",
    }
}

/// The probe table of every node, as printed by `moca drives probe`.
pub fn table_text(nodes: &[NodeReport], units: &UnitParams) -> String {
    let mut s = String::new();
    for n in nodes {
        let u = WheelUnits::new(units, n.wheel);
        let _ = writeln!(s, "node {} {}", n.node, n.wheel.name());
        for (o, r) in &n.identity {
            let check = match (n.expected.get(*o), r.value()) {
                (None, _) => String::new(),
                (Some(e), Some(v)) if e == v => "  (as [base.identity])".into(),
                (Some(e), _) => format!("  MISMATCH: [base.identity] expects 0x{e:08X}"),
            };
            let _ = writeln!(s, "  {:<28} {}{check}", o.name(), r.hex());
        }
        let modes = match n.supported_modes {
            Read::Value(b) => format!("0x{b:08X} {}", decode_modes(b)),
            Read::Absent(_) => "absent".into(),
        };
        let _ = writeln!(s, "  {:<28} {modes}", "supported modes 0x6502");
        let _ = writeln!(
            s,
            "  {:<28} {}",
            "moca run's mode 0x6060",
            mode_name(n.mode)
        );
        let _ = writeln!(
            s,
            "  units: {} counts/motor turn x gear {} = {} counts/wheel turn; 1 wheel rad/s = {:.3} {}; wheel_direction {:+}",
            u.counts_per_motor_turn,
            u.gear_ratio,
            u.counts_per_wheel_turn,
            u.velocity_per_rad_s,
            unit_name(u.velocity_unit),
            u.direction
        );
        let _ = writeln!(s, "  moca run's configuration ({} steps):", n.steps.len());
        for op in &n.steps {
            let _ = writeln!(s, "    {}", step_text(op));
        }
    }
    s
}

/// The wheel's real turn during the jog: the operator at the wheel, or the sim's truth.
pub trait WheelObserver<B> {
    /// Before the wheel turns (the operator marks the wheel).
    fn before(&mut self, bus: &mut B, node: u8);
    /// After it stopped: the angle it turned, rad, positive the way that drives the base
    /// forward; `None`: not observed.
    fn after(&mut self, bus: &mut B, node: u8, commanded_rad: f64) -> Option<f64>;
}

/// No observer: the gear and the direction are not checked.
pub struct NoObserver;

impl<B> WheelObserver<B> for NoObserver {
    fn before(&mut self, _: &mut B, _: u8) {}
    fn after(&mut self, _: &mut B, _: u8, _: f64) -> Option<f64> {
        None
    }
}

/// What the jog commands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JogOptions {
    pub node: u8,
    /// Wheel speed, rad/s (forward for the wheel).
    pub speed_rad_s: f64,
    /// How long the speed is commanded, s.
    pub seconds: f64,
}

impl JogOptions {
    pub fn new(node: u8) -> JogOptions {
        JogOptions {
            node,
            speed_rad_s: 0.5,
            seconds: 2.0,
        }
    }
}

/// What the jog measured, before it is judged.
struct Measured {
    target: i32,
    commanded_s: f64,
    p0: i32,
    p1: i32,
}

/// The jog's figures and verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct JogReport {
    pub node: u8,
    pub wheel: Wheel,
    /// 0x60FF written, the drive's units.
    pub target: i32,
    /// Time the target was commanded, s.
    pub commanded_s: f64,
    /// Commanded wheel angle, rad (forward).
    pub commanded_rad: f64,
    pub position_before: i32,
    pub position_after: i32,
    /// Counts per commanded forward wheel turn (signed).
    pub counts_per_commanded_turn: f64,
    /// The observed forward angle, rad, and counts per observed forward wheel turn (signed).
    pub observed: Option<(f64, f64)>,
    /// Configured counts per forward wheel turn: wheel_direction x counts x gear.
    pub expected: f64,
    pub ok: bool,
    pub verdict: String,
    /// The CiA 402 state the drive was left in.
    pub final_state: State,
}

impl JogReport {
    pub fn delta(&self) -> i64 {
        self.position_after as i64 - self.position_before as i64
    }
    pub fn text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "jog node {} {}: 0x60FF = {} for {:.3} s (commanded {:.4} rad = {:.4} wheel turns)",
            self.node,
            self.wheel.name(),
            self.target,
            self.commanded_s,
            self.commanded_rad,
            self.commanded_rad / core::f64::consts::TAU
        );
        let _ = writeln!(
            s,
            "  0x6064 {} -> {} ({:+} counts)",
            self.position_before,
            self.position_after,
            self.delta()
        );
        let _ = writeln!(
            s,
            "  counts per commanded wheel turn {:.1} (configured {:.1})",
            self.counts_per_commanded_turn, self.expected
        );
        match self.observed {
            Some((rad, c)) => {
                let _ = writeln!(
                    s,
                    "  observed {:.4} rad: counts per observed wheel turn {:.1} (configured {:.1})",
                    rad, c, self.expected
                );
            }
            None => {
                let _ = writeln!(s, "  observed: not given");
            }
        }
        let _ = writeln!(
            s,
            "  verdict: {} {}",
            if self.ok { "ok:" } else { "CHECK:" },
            self.verdict
        );
        let _ = writeln!(s, "  left in {}", self.final_state.name());
        s
    }
}

/// The verdict on `measured` counts per forward wheel turn against `expected` (signed).
fn judge(
    measured: f64,
    expected: f64,
    wheel: Wheel,
    direction: i8,
    observed: bool,
) -> (bool, String) {
    let i = wheel.index();
    if measured == 0.0 || !measured.is_finite() {
        return (
            false,
            "the encoder did not move: is the drive powered (motor power, e-stop), the brake released, the encoder wired?".into(),
        );
    }
    if measured.signum() != expected.signum() {
        return (
            false,
            if observed {
                format!(
                    "the encoder counts against base.wheel_direction[{i}] = {direction:+}: set it to {:+} (or check the motor's wiring)",
                    -direction
                )
            } else {
                "the position 0x6064 counts against the velocity 0x60FF: check the drive's polarity objects (0x607E)".into()
            },
        );
    }
    let rel = measured.abs() / expected.abs() - 1.0;
    if rel.abs() <= 0.01 {
        let what = if observed {
            "counts per wheel turn and direction agree with [base]"
        } else {
            "the drive follows the velocity unit and the encoder resolution of [base] (the gear is not checked without an observed turn)"
        };
        (true, format!("{what} ({:+.2} %)", rel * 100.0))
    } else {
        (
            false,
            format!(
                "{:.1} counts per wheel turn, configured {:.1} ({:+.1} %, ratio {:.4}): check base.encoder_counts_per_rev, base.gear_ratio{}",
                measured.abs(),
                expected.abs(),
                rel * 100.0,
                measured.abs() / expected.abs(),
                if observed { "" } else { " and base.velocity_unit" }
            ),
        )
    }
}

/// The probe over a bus and a clock; `pause` lets time pass while nothing is waiting (a
/// sleep, or a fake clock's advance).
pub struct Probe<'a, B: BaseBus, C: Clock, P: FnMut(Duration)> {
    pub bus: B,
    clock: &'a C,
    pause: P,
    cfg: MasterConfig<N_DRIVES>,
    units: UnitParams,
    /// A stop request (SIGINT, SIGTERM): the jog stops the wheel and disables the drive.
    stop: Option<&'a AtomicBool>,
    /// The master's heartbeat is on (the drive's consumer watches it).
    heartbeat: bool,
    next_heartbeat_us: u64,
    /// SYNC at the base cycle, after the jogged drive's RPDO1 (`rpdo`), as `moca run` sends
    /// them (the drive takes the RPDO1 at the SYNC; its RPDO timeout 0x1400:05 watches it).
    sync: bool,
    /// The jogged drive's RPDO1: controlword and target velocity, the same as written by SDO.
    rpdo: Option<(NodeId, u16, i32)>,
    next_sync_us: u64,
    last_boot: Option<u8>,
}

impl<'a, B: BaseBus, C: Clock, P: FnMut(Duration)> Probe<'a, B, C, P> {
    pub fn new(
        bus: B,
        clock: &'a C,
        pause: P,
        cfg: MasterConfig<N_DRIVES>,
        units: UnitParams,
    ) -> Self {
        Probe {
            bus,
            clock,
            pause,
            cfg,
            units,
            stop: None,
            heartbeat: false,
            next_heartbeat_us: 0,
            sync: false,
            rpdo: None,
            next_sync_us: 0,
            last_boot: None,
        }
    }

    pub fn with_stop(mut self, stop: &'a AtomicBool) -> Self {
        self.stop = Some(stop);
        self
    }

    fn wheel_of(&self, node: u8) -> Result<Wheel, ProbeError> {
        self.cfg
            .nodes
            .iter()
            .position(|n| n.get() == node)
            .map(|i| Wheel::ALL[i])
            .ok_or_else(|| ProbeError {
                node,
                what: "not in [base.node_ids]".into(),
            })
    }

    fn send(&mut self, m: Message) -> Result<(), ProbeError> {
        self.bus.send(&RawFrame::from(m)).map_err(bus_err)
    }

    /// Read what arrived; the periodic frames; `f` sees each data frame. Then let time pass.
    fn pump(&mut self, f: &mut dyn FnMut(Message)) -> Result<(), ProbeError> {
        while let Some(rx) = self.bus.recv().map_err(bus_err)? {
            if let BusRx::Frame(fr) = rx {
                if let Ok(m) = Message::classify(fr.id, fr.data()) {
                    if let Message::Heartbeat {
                        node,
                        state: NmtState::BootUp,
                    } = m
                    {
                        self.last_boot = Some(node.get());
                    }
                    f(m);
                }
            }
        }
        let now = self.clock.now_us();
        if self.heartbeat && now >= self.next_heartbeat_us {
            let node = NodeId::new(self.cfg.master_node_id).map_err(|_| ProbeError {
                node: 0,
                what: format!("master node-id {} invalid", self.cfg.master_node_id),
            })?;
            self.send(Message::Heartbeat {
                node,
                state: NmtState::Operational,
            })?;
            self.next_heartbeat_us = now + self.cfg.master_heartbeat_ms.max(1) as u64 * 1000;
        }
        if self.sync && now >= self.next_sync_us {
            if let Some((node, controlword, target_velocity)) = self.rpdo {
                self.send(Message::Rpdo1 {
                    node,
                    pdo: Rpdo1Repr {
                        controlword,
                        target_velocity,
                    },
                })?;
            }
            self.send(Message::Sync(SyncRepr { counter: None }))?;
            self.next_sync_us = now + self.cfg.cycle_period_us.max(1000) as u64;
        }
        (self.pause)(Duration::from_micros(500));
        Ok(())
    }

    /// Let `us` pass, pumping.
    fn wait_us(&mut self, us: u64) -> Result<(), ProbeError> {
        let end = self.clock.now_us() + us;
        while self.clock.now_us() < end {
            self.pump(&mut |_| {})?;
        }
        Ok(())
    }

    fn stop_requested(&self) -> bool {
        self.stop.is_some_and(|s| s.load(Ordering::Relaxed))
    }

    /// One SDO transfer to `node`, with the configured timeout and retries. An abort is an
    /// error naming the object, except "no such object / sub-index" where `absent_ok`.
    fn sdo(&mut self, node: u8, req: SdoRequest, absent_ok: bool) -> Result<Read, ProbeError> {
        let n = NodeId::new(node).map_err(|_| ProbeError {
            node,
            what: "invalid node-id".into(),
        })?;
        let (index, subindex) = req.index();
        let obj = format!("0x{index:04X}:{subindex:02X}");
        for _try in 0..=self.cfg.sdo_retries {
            self.send(Message::SdoRequest { node: n, sdo: req })?;
            let deadline = self.clock.now_us() + self.cfg.sdo_timeout_ms as u64 * 1000;
            let mut answer: Option<SdoResponse> = None;
            while answer.is_none() && self.clock.now_us() < deadline {
                self.pump(&mut |m| {
                    if let Message::SdoResponse { node: from, sdo } = m {
                        if from == n && sdo.index() == (index, subindex) {
                            answer = Some(sdo);
                        }
                    }
                })?;
            }
            match (answer, req) {
                (None, _) => continue,
                (Some(SdoResponse::Upload { data, .. }), SdoRequest::Upload { .. }) => {
                    return Ok(Read::Value(data.as_u32()))
                }
                (Some(SdoResponse::Download { .. }), SdoRequest::Download { data, .. }) => {
                    return Ok(Read::Value(data.as_u32()))
                }
                (Some(SdoResponse::Abort { code, .. }), _) => {
                    if absent_ok && matches!(code, AbortCode::NoObject | AbortCode::NoSubindex) {
                        return Ok(Read::Absent(code));
                    }
                    return Err(ProbeError {
                        node,
                        what: format!(
                            "SDO abort on {obj}: {} (0x{:08X})",
                            code.text(),
                            code.code()
                        ),
                    });
                }
                (Some(other), _) => {
                    return Err(ProbeError {
                        node,
                        what: format!("SDO on {obj}: unexpected answer {other:?}"),
                    })
                }
            }
        }
        Err(ProbeError {
            node,
            what: format!(
                "SDO timeout on {obj}: no answer in {} ms after {} tries",
                self.cfg.sdo_timeout_ms,
                self.cfg.sdo_retries as u32 + 1
            ),
        })
    }

    fn read(&mut self, node: u8, index: u16, subindex: u8) -> Result<u32, ProbeError> {
        match self.sdo(node, SdoRequest::Upload { index, subindex }, false)? {
            Read::Value(v) => Ok(v),
            // not returned without `absent_ok`; an error all the same
            Read::Absent(code) => Err(ProbeError {
                node,
                what: format!("0x{index:04X}:{subindex:02X}: {}", code.text()),
            }),
        }
    }

    fn write(
        &mut self,
        node: u8,
        index: u16,
        subindex: u8,
        data: Expedited,
    ) -> Result<(), ProbeError> {
        self.sdo(
            node,
            SdoRequest::Download {
                index,
                subindex,
                data,
            },
            false,
        )
        .map(|_| ())
    }

    /// The controlword, by SDO and in the RPDO1 that follows.
    fn set_controlword(&mut self, node: u8, cw: Controlword) -> Result<(), ProbeError> {
        if let Some(r) = &mut self.rpdo {
            r.1 = cw.0;
        }
        self.write(node, od::CONTROLWORD, 0, Expedited::from_u16(cw.0))
    }

    /// The target velocity, by SDO and in the RPDO1 that follows.
    fn set_target(&mut self, node: u8, v: i32) -> Result<(), ProbeError> {
        if let Some(r) = &mut self.rpdo {
            r.2 = v;
        }
        self.write(node, od::TARGET_VELOCITY, 0, Expedited::from_i32(v))
    }

    /// NMT reset communication of `node` and its boot-up message.
    pub fn boot(&mut self, node: u8) -> Result<(), ProbeError> {
        let n = NodeId::new(node).map_err(|_| ProbeError {
            node,
            what: "invalid node-id".into(),
        })?;
        // what is waiting (an earlier boot-up) is not this boot's
        self.pump(&mut |_| {})?;
        self.last_boot = None;
        self.send(Message::Nmt(NmtRepr {
            command: NmtCommand::ResetCommunication,
            target: NmtTarget::Node(n),
        }))?;
        let deadline = self.clock.now_us() + self.cfg.boot_timeout_ms as u64 * 1000;
        while self.clock.now_us() < deadline {
            self.pump(&mut |_| {})?;
            if self.last_boot == Some(node) {
                return Ok(());
            }
        }
        Err(ProbeError {
            node,
            what: format!(
                "no boot-up message within {} ms after NMT reset communication: check power, wiring, node-id and bit rate",
                self.cfg.boot_timeout_ms
            ),
        })
    }

    /// Boot and read one node.
    pub fn probe_node(&mut self, node: u8) -> Result<NodeReport, ProbeError> {
        let wheel = self.wheel_of(node)?;
        self.boot(node)?;
        let mut identity = IdentityObject::ALL.map(|o| (o, Read::Value(0)));
        for (o, r) in identity.iter_mut() {
            let (index, subindex) = o.address();
            // 0x1000 and 0x1018:01 are mandatory (CiA 301), the rest may be absent
            let mandatory = matches!(o, IdentityObject::DeviceType | IdentityObject::VendorId);
            *r = self.sdo(node, SdoRequest::Upload { index, subindex }, !mandatory)?;
        }
        let supported_modes = self.sdo(
            node,
            SdoRequest::Upload {
                index: od::SUPPORTED_DRIVE_MODES,
                subindex: 0,
            },
            true,
        )?;
        let n = NodeId::new(node).expect("checked by wheel_of");
        let sm = supported_modes.value();
        let mode = moca_core::canopen_master::choose_mode(self.cfg.mode_of_operation, sm);
        let steps = (0..=u8::MAX)
            .map_while(|i| config_step_for(&self.cfg, n, sm, i))
            .collect();
        Ok(NodeReport {
            node,
            wheel,
            identity,
            supported_modes,
            mode,
            steps,
            expected: self.cfg.identity[wheel.index()],
        })
    }

    /// Boot and read every node of `[base.node_ids]`, in their order.
    pub fn probe_all(&mut self) -> Result<Vec<NodeReport>, ProbeError> {
        let nodes = self.cfg.nodes;
        nodes.iter().map(|n| self.probe_node(n.get())).collect()
    }

    /// Perform `moca run`'s configuration steps on `node` (writes checked, read-backs
    /// compared; an optional object the drive lacks is skipped).
    fn configure(&mut self, r: &NodeReport) -> Result<(), ProbeError> {
        let node = r.node;
        for op in &r.steps {
            match *op {
                ConfigOp::Write {
                    index,
                    subindex,
                    data,
                } => self.write(node, index, subindex, data)?,
                ConfigOp::Expect {
                    index,
                    subindex,
                    value,
                } => {
                    let got = self.read(node, index, subindex)?;
                    if got & 0xFF != value & 0xFF {
                        return Err(ProbeError {
                            node,
                            what: format!(
                                "0x{index:04X}:{subindex:02X} reads {got}, expected {value}"
                            ),
                        });
                    }
                }
                ConfigOp::Optional {
                    index,
                    subindex,
                    data,
                    verify,
                } => {
                    let req = if verify {
                        SdoRequest::Upload { index, subindex }
                    } else {
                        SdoRequest::Download {
                            index,
                            subindex,
                            data,
                        }
                    };
                    if let (true, Read::Value(v)) = (verify, self.sdo(node, req, true)?) {
                        let mask = if data.len() >= 4 {
                            u32::MAX
                        } else {
                            (1u32 << (8 * data.len())) - 1
                        };
                        if v & mask != data.as_u32() & mask {
                            return Err(ProbeError {
                                node,
                                what: format!(
                                    "0x{index:04X}:{subindex:02X} reads back {v}, written {}",
                                    data.as_u32()
                                ),
                            });
                        }
                    }
                }
                ConfigOp::ReadIdentity(_) | ConfigOp::ReadSupportedModes => {
                    let req = op_request(op);
                    self.sdo(node, req, true)?;
                }
            }
        }
        Ok(())
    }

    fn state(&mut self, node: u8) -> Result<State, ProbeError> {
        let sw = self.read(node, od::STATUSWORD, 0)? as u16;
        State::from_statusword(sw).ok_or_else(|| ProbeError {
            node,
            what: format!("statusword 0x6041 = 0x{sw:04X} is no CiA 402 state"),
        })
    }

    /// Jog one wheel (see the module's text). The drive is left disabled whatever happens.
    pub fn jog<O: WheelObserver<B>>(
        &mut self,
        r: &NodeReport,
        opts: &JogOptions,
        observer: &mut O,
    ) -> Result<JogReport, ProbeError> {
        let node = r.node;
        self.configure(r)?;
        let n = NodeId::new(node).expect("checked");
        self.send(Message::Nmt(NmtRepr {
            command: NmtCommand::Start,
            target: NmtTarget::Node(n),
        }))?;
        self.heartbeat = self.cfg.master_heartbeat_ms > 0;
        // SYNC and RPDO1 (disable voltage, 0) from now on, as moca run sends them
        self.sync = true;
        self.rpdo = Some((n, Command::DisableVoltage.controlword().0, 0));
        let result = self.jog_enabled(r, opts, observer);
        let left = self.leave_disabled(node);
        self.heartbeat = false;
        self.sync = false;
        self.rpdo = None;
        // back to pre-operational: the drive's consumer of our heartbeat is off there
        let _ = self.send(Message::Nmt(NmtRepr {
            command: NmtCommand::EnterPreOperational,
            target: NmtTarget::Node(n),
        }));
        let final_state = left?;
        let Measured {
            target,
            commanded_s,
            p0,
            p1,
        } = result?;
        // asked only now: the drive is disabled while the operator looks
        let wheel = r.wheel;
        let u = WheelUnits::new(&self.units, wheel);
        // the wheel speed the rounded target stands for (forward), over the time it was sent
        let commanded_rad = target as f64 / u.velocity_per_rad_s * commanded_s;
        let delta = p1 as i64 - p0 as i64;
        let expected = u.direction as f64 * u.counts_per_wheel_turn;
        let per_commanded = delta as f64 / (commanded_rad / core::f64::consts::TAU);
        let observed = observer
            .after(&mut self.bus, node, commanded_rad)
            .filter(|a| a.is_finite() && *a != 0.0)
            .map(|a| (a, delta as f64 / (a / core::f64::consts::TAU)));
        let (ok, verdict) = match observed {
            Some((_, c)) => {
                // both must hold: the unit check on the commanded turn, the gear on the observed
                let (ok_c, v_c) = judge(per_commanded, expected, wheel, u.direction, false);
                let (ok_o, v_o) = judge(c, expected, wheel, u.direction, true);
                match (ok_c, ok_o) {
                    (true, true) => (true, v_o),
                    (true, false) => (false, v_o),
                    (false, true) => (false, v_c),
                    (false, false) => (false, format!("{v_o}; and {v_c}")),
                }
            }
            None => judge(per_commanded, expected, wheel, u.direction, false),
        };
        Ok(JogReport {
            node,
            wheel,
            target,
            commanded_s,
            commanded_rad,
            position_before: p0,
            position_after: p1,
            counts_per_commanded_turn: per_commanded,
            observed,
            expected,
            ok,
            verdict,
            final_state,
        })
    }

    fn jog_enabled<O: WheelObserver<B>>(
        &mut self,
        r: &NodeReport,
        opts: &JogOptions,
        observer: &mut O,
    ) -> Result<Measured, ProbeError> {
        let node = r.node;
        let wheel = r.wheel;
        let mut speeds = [0.0; N_DRIVES];
        speeds[wheel.index()] = opts.speed_rad_s;
        let target = DriveUnits::new(&self.units).to_drive(&speeds)[wheel.index()];
        self.set_target(node, 0)?;
        let p0 = self.read(node, od::POSITION_ACTUAL_VALUE, 0)? as i32;
        observer.before(&mut self.bus, node);
        // the CiA 402 path to operation enabled
        let mut last = Controlword(0);
        let deadline = self.clock.now_us() + 2_000_000;
        loop {
            let s = self.state(node)?;
            if s == State::OperationEnabled {
                break;
            }
            if self.stop_requested() {
                return Err(ProbeError {
                    node,
                    what: "interrupted (signal) before the wheel turned: drive disabled".into(),
                });
            }
            if self.clock.now_us() > deadline {
                return Err(ProbeError {
                    node,
                    what: format!("not in operation enabled after 2 s (in {})", s.name()),
                });
            }
            let cw = next_controlword_to_enable(s, last);
            self.set_controlword(node, cw)?;
            last = cw;
        }
        self.set_target(node, target)?;
        let t0 = self.clock.now_us();
        let end = t0 + (opts.seconds * 1e6) as u64;
        let mut next_check = t0;
        while self.clock.now_us() < end {
            if self.stop_requested() {
                return Err(ProbeError {
                    node,
                    what: "interrupted (signal): wheel stopped, drive disabled".into(),
                });
            }
            if self.clock.now_us() >= next_check {
                let s = self.state(node)?;
                if s != State::OperationEnabled {
                    return Err(ProbeError {
                        node,
                        what: format!("left operation enabled during the jog (now {})", s.name()),
                    });
                }
                next_check += 100_000;
            } else {
                self.pump(&mut |_| {})?;
            }
        }
        self.set_target(node, 0)?;
        let commanded_s = (self.clock.now_us() - t0) as f64 * 1e-6;
        // the wheel coasts to a stop on the drive's ramp: wait for it
        let deadline = self.clock.now_us() + 3_000_000;
        loop {
            self.wait_us(20_000)?;
            let v = self.read(node, od::VELOCITY_ACTUAL_VALUE, 0)? as i32;
            if v == 0 {
                break;
            }
            if self.clock.now_us() > deadline {
                return Err(ProbeError {
                    node,
                    what: format!("still turning 3 s after target 0 (0x606C = {v})"),
                });
            }
        }
        let p1 = self.read(node, od::POSITION_ACTUAL_VALUE, 0)? as i32;
        Ok(Measured {
            target,
            commanded_s,
            p0,
            p1,
        })
    }

    /// Target 0, a quick stop where the drive is powered, then disable voltage; checked. Runs
    /// after every jog (ok, error or signal).
    fn leave_disabled(&mut self, node: u8) -> Result<State, ProbeError> {
        let _ = self.set_target(node, 0);
        if let Ok(State::OperationEnabled) = self.state(node) {
            let _ = self.set_controlword(node, Command::QuickStop.controlword());
            // stop on the quick-stop ramp (at most 3 s)
            let deadline = self.clock.now_us() + 3_000_000;
            while self.clock.now_us() < deadline {
                if self.wait_us(20_000).is_err() {
                    break;
                }
                match self.read(node, od::VELOCITY_ACTUAL_VALUE, 0) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {}
                }
            }
        }
        self.set_controlword(node, Command::DisableVoltage.controlword())?;
        let s = self.state(node)?;
        if s.is_enabled() {
            return Err(ProbeError {
                node,
                what: format!("still {} after disable voltage", s.name()),
            });
        }
        Ok(s)
    }
}

fn op_request(op: &ConfigOp) -> SdoRequest {
    match *op {
        ConfigOp::ReadIdentity(o) => {
            let (index, subindex) = o.address();
            SdoRequest::Upload { index, subindex }
        }
        _ => SdoRequest::Upload {
            index: od::SUPPORTED_DRIVE_MODES,
            subindex: 0,
        },
    }
}

/// The operator at the wheel: asked for the angle the wheel turned (on a terminal only).
pub struct OperatorObserver {
    /// Ask (stdin is a terminal); otherwise nothing is observed.
    pub ask: bool,
}

impl<B> WheelObserver<B> for OperatorObserver {
    fn before(&mut self, _: &mut B, node: u8) {
        if self.ask {
            eprintln!(
                "node {node}: mark the wheel's rim and the floor beside it; the wheel turns now"
            );
        }
    }
    fn after(&mut self, _: &mut B, _: u8, commanded_rad: f64) -> Option<f64> {
        if !self.ask {
            return None;
        }
        eprint!(
            "How far did the wheel turn, degrees, positive = the way that drives the base forward \
             (commanded {:.1}; Enter: not observed)? ",
            commanded_rad.to_degrees()
        );
        let mut line = String::new();
        std::io::stdin().read_line(&mut line).ok()?;
        line.trim().parse::<f64>().ok().map(f64::to_radians)
    }
}

/// `moca drives probe`'s arguments.
#[derive(Debug, Clone)]
pub struct ProbeArgs {
    pub config: std::path::PathBuf,
    /// `--jog --node N`.
    pub jog: Option<JogOptions>,
    /// Skip the typed confirmation (for tests and scripted benches).
    pub yes_clear_of_wheels: bool,
}

/// The real command over the configuration's CAN interface. Exit status: 0 probed (and the
/// jog's verdict ok), 1 the jog's verdict is not ok, 2 an error (configuration, bus, a drive).
pub fn run(args: &ProbeArgs) -> u8 {
    use std::io::IsTerminal;
    let cfg = match moca_config::Config::load(&args.config) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return 2;
        }
    };
    let mc = match cfg.master_config() {
        Ok(m) => m,
        Err(e) => {
            eprintln!("error: {}: base.node_ids: {e:?}", args.config.display());
            return 2;
        }
    };
    if let Some(j) = &args.jog {
        if !mc.nodes.iter().any(|n| n.get() == j.node) {
            eprintln!(
                "error: --node {}: not in [base.node_ids] of {} ({:?})",
                j.node,
                args.config.display(),
                mc.nodes.map(|n| n.get())
            );
            return 2;
        }
        let tty = std::io::stdin().is_terminal();
        if !args.yes_clear_of_wheels {
            if !tty {
                eprintln!("error: --jog turns a wheel: it needs a confirmation typed on a terminal (stdin is not one), or --yes-i-am-clear-of-the-wheels");
                return 2;
            }
            eprint!(
                "--jog turns wheel node {} at {} rad/s for {} s. Lift the base or clear the wheel. Type the node id or \"yes\" to go on: ",
                j.node, j.speed_rad_s, j.seconds
            );
            let mut line = String::new();
            let _ = std::io::stdin().read_line(&mut line);
            let t = line.trim();
            if t != "yes" && t != j.node.to_string() {
                eprintln!("not confirmed: nothing turned");
                return 2;
            }
        }
    }
    let bus = match crate::run::can_bus::SocketCanBus::open(&cfg.can.interface) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("error: {e}");
            return 2;
        }
    };
    let clock = crate::run::io::SystemClock::new();
    // SIGINT/SIGTERM: a flag the jog polls (stop the wheel, disable, exit 2); registered
    // only for the jog, so that Ctrl-C ends the table at once
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    if args.jog.is_some() {
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            if let Err(e) = signal_hook::flag::register(sig, stop.clone()) {
                eprintln!("error: signal handler: {e}");
                return 2;
            }
        }
    }
    let mut probe =
        Probe::new(bus, &clock, std::thread::sleep, mc, cfg.unit_params()).with_stop(&stop);
    let nodes = match probe.probe_all() {
        Ok(n) => n,
        Err(e) => {
            eprintln!("error: {e}");
            return 2;
        }
    };
    print!("{}", table_text(&nodes, &cfg.unit_params()));
    let Some(j) = &args.jog else {
        return 0;
    };
    let r = nodes.iter().find(|r| r.node == j.node).expect("checked");
    let mut obs = OperatorObserver {
        ask: std::io::stdin().is_terminal(),
    };
    match probe.jog(r, j, &mut obs) {
        Ok(rep) => {
            print!("{}", rep.text());
            if rep.ok {
                0
            } else {
                1
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            2
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{decode_modes, judge};
    use moca_core::drives::Wheel;

    #[test]
    fn supported_drive_modes_are_decoded_by_their_cia402_bits() {
        assert_eq!(decode_modes(0x0104), "pv csv");
        assert_eq!(
            decode_modes(0x0000_03FF & !0x10),
            "pp vl pv tq hm ip csp csv cst"
        );
        assert_eq!(decode_modes(0x0001_0000), "manufacturer 0x0001");
        assert_eq!(decode_modes(0), "none");
    }

    #[test]
    fn the_verdict_is_ok_within_one_percent_and_names_what_to_check() {
        let w = Wheel::FrontRight;
        assert!(judge(-50_500.0, -50_080.0, w, -1, true).0);
        let (ok, v) = judge(-50_700.0, -50_080.0, w, -1, true);
        assert!(!ok && v.contains("base.gear_ratio"), "{v}");
        let (ok, v) = judge(50_080.0, -50_080.0, w, -1, true);
        assert!(
            !ok && v.contains("base.wheel_direction[1] = -1: set it to +1"),
            "{v}"
        );
        let (ok, v) = judge(0.0, 50_080.0, w, 1, false);
        assert!(!ok && v.contains("did not move"), "{v}");
    }
}
