//! `moca run`: the loop on the robot's PC, driven by the arm's 1 kHz status the way libfranka
//! calls its control callback.
//!
//! One [`RunLoop::step`]:
//! 1. wait for the next arm status with a deadline ([`ArmLink::wait`], `ppoll` on the LCM
//!    descriptor); live commands, stop and resume that arrive meanwhile are collected. No status
//!    by the deadline ([`RunOptions::wait`]): the tick runs without one, so the status watchdog
//!    and the base keep running;
//! 2. read every CAN frame that arrived ([`BaseBus::recv`]) into the CANopen master; error
//!    frames and bus-off become faults; the master's timeouts run;
//! 3. [`Core::tick`]: safety, odometry, setpoint, control, limits;
//! 4. write: the torque command in the same tick (wall-clock utime, torque mode), or none on a
//!    fault (the driver falls to zero torque); every `can.base_divider`-th tick the wheel targets
//!    and the master's SYNC and RPDO1s; the gripper edge; the telemetry sample into the SPSC
//!    queue; events into a second SPSC queue (the service thread publishes MOCA_EVENT and logs).
//!
//! Stages: starting (drives boot, configure and enable; zero torque answers each status so that
//! the driver and a lockstep sim keep ticking) -> running -> stopping (a signal, a finished
//! mission with `--exit-after-mission`, or a fault with it: the base quick-stops, the arm gets
//! the controlled stop on every status (joint damping, then the hold once it is still) until it
//! has been held for [`RunOptions::held_ticks`] statuses (or [`RunOptions::stop_timeout_us`]
//! passed), then the drives are disabled) -> done with an [`Exit`]. Once `moca` exits, the
//! driver applies the last command (the hold) until it expires and then damps.
//!
//! Nothing in `step` allocates (tested with a counting allocator, `tests/run_alloc.rs`).

pub mod app;
pub mod can_bus;
pub mod io;
pub mod lcm_link;
pub mod service;

use core::fmt::Write as _;
use std::sync::atomic::{AtomicI32, AtomicI64, AtomicU32, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use embedded_hal::digital::{InputPin, OutputPin};
use protocol::can::cia402::Statusword;
use protocol::lcm::moca::{Event, WholebodyStatus, REASON_CAPACITY};

use crate::signals::StopSignals;
use crate::telemetry::TelemetryProducer;
pub use io::{ArmLink, BaseBus, BusRx, Clock, Inbox, LinkCounters, LinkError, SystemClock};
use moca_core::bus_stats::{drive_state_code, heartbeat_age_ms, BusLoadMeter};
use moca_core::can_errors::{BusLevel, BusMonitor, CanFault, IfaceName};
use moca_core::canopen_master::{
    CanopenMaster, DriveFault, HistoryOutcome, MasterEvent, MasterOut, Request,
};
use moca_core::drives::{PerWheel, N_DRIVES};
use moca_core::safety::FaultKind;
use moca_core::tick::{Core, CoreEvent, DriveHealth, TickInput, TickOutput};
use moca_core::units::DriveUnits;

/// Text of a reason, without allocation.
pub type Reason = heapless::String<REASON_CAPACITY>;

/// Writes into a heapless string and cuts at its capacity (on a character boundary) instead of
/// dropping a whole argument that does not fit, as `heapless::String`'s own `write_str` does.
pub struct Cut<'a, const N: usize>(pub &'a mut heapless::String<N>);

impl<const N: usize> core::fmt::Write for Cut<'_, N> {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        for c in s.chars() {
            if self.0.push(c).is_err() {
                break;
            }
        }
        Ok(())
    }
}

/// Format into a reason, cut to its capacity.
pub fn reason(args: core::fmt::Arguments<'_>) -> Reason {
    let mut r = Reason::new();
    let _ = Cut(&mut r).write_fmt(args);
    r
}

/// Options of the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    /// Exit 0 when the mission completes, non-zero on a fault.
    pub exit_after_mission: bool,
    /// Longest wait for a status before a tick runs without one.
    pub wait: Duration,
    /// A command sent later than this after its status arrived is late, µs.
    pub late_us: u64,
    /// Statuses answered with the stop's hold (the arm still) before a controlled stop exits.
    pub held_ticks: u32,
    /// Longest time for the drives to boot, configure and enable, µs.
    pub start_timeout_us: u64,
    /// Longest time the arm and the base get to come to rest in a controlled stop before the
    /// drives are disabled and the loop exits anyway, µs.
    pub stop_timeout_us: u64,
    /// Longest time for the drives to re-enable after a resume request, µs.
    pub resume_timeout_us: u64,
    /// TEST BENCHES ONLY: panic this long after the start (µs), to test the panic hook
    /// ([`crate::panic_stop`]) over the wires.
    pub inject_panic_after_us: Option<u64>,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            exit_after_mission: false,
            wait: Duration::from_millis(2),
            late_us: 1000,
            held_ticks: 10,
            start_timeout_us: 30_000_000,
            stop_timeout_us: 3_000_000,
            resume_timeout_us: 3_000_000,
            inject_panic_after_us: None,
        }
    }
}

/// How the loop ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Exit {
    /// Process exit status: 0 success, 1 a fault or a failed mission, 2 start-up failed.
    pub code: u8,
    /// Why, for a person.
    pub reason: Reason,
}

impl Exit {
    fn new(code: u8, reason: core::fmt::Arguments<'_>) -> Exit {
        Exit {
            code,
            reason: self::reason(reason),
        }
    }
}

/// Where the loop is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Stage {
    /// Drives booting and enabling; the core not started.
    Starting,
    /// Commanding the robot (or faulted, waiting for a resume).
    Running,
    /// A controlled stop before exit.
    Stopping {
        since_us: u64,
        held_sent: u32,
        disabled_at_us: Option<u64>,
        /// Base cycles sent while stopping, before the disable (the quick stop's cycles).
        stop_cycles: u32,
        /// Base cycles sent since the drives were disabled.
        disable_cycles: u32,
        exit: Exit,
    },
    /// Finished.
    Done(Exit),
}

/// Stage codes in [`LoopShared::stage`].
pub const STAGE_STARTING: i32 = 0;
/// Running.
pub const STAGE_RUNNING: i32 = 1;
/// Stopping.
pub const STAGE_STOPPING: i32 = 2;
/// Done.
pub const STAGE_DONE: i32 = 3;

/// Figures the control thread publishes for the status line (lock-free).
#[derive(Debug, Default)]
pub struct LoopShared {
    pub ticks: AtomicU64,
    pub status_ticks: AtomicU64,
    pub late: AtomicU64,
    pub commands_sent: AtomicU64,
    pub max_latency_us: AtomicU64,
    pub status_refused: AtomicU64,
    pub faults: AtomicU64,
    pub stage: AtomicI32,
    pub run_state: AtomicI32,
    pub mode: AtomicI32,
    pub phase: AtomicI32,
    pub fault_flags: AtomicI32,
    pub limit_hits: AtomicU64,
    pub can_errors: AtomicU64,
    pub unknown_frames: AtomicU64,
    /// Received CAN frames the kernel dropped (the socket's receive queue full; `SO_RXQ_OVFL`).
    pub can_rx_dropped: AtomicU64,
    /// Largest drive heartbeat age, µs (-1: no base).
    pub heartbeat_age_us: AtomicI64,
    /// Measured CAN bus load over the last second, per mille (0: no base).
    pub bus_load_permille: AtomicU64,
    /// Drives (bit i: wheel i, FL FR RL RR) whose last statusword has bit 4 (voltage
    /// enabled) clear: no supply to the power stage (an e-stop cut it).
    pub drives_no_voltage: AtomicU32,
    /// Drives whose last statusword has bit 9 (remote) clear: in local mode, deaf to the bus.
    pub drives_local: AtomicU32,
    /// EMCY warnings of all drives since the start (counted, no stop).
    pub emcy_warnings: AtomicU64,
}

/// 1000 bins of `W` units each (the last takes the rest), a count and the exact maximum: the
/// one histogram behind [`Latency`] (µs) and [`NsHistogram`] (ns). Fixed size: recording
/// allocates nothing.
#[derive(Debug, Clone)]
struct Bins<const W: u64> {
    bins: [u32; 1000],
    n: u64,
    max: u64,
}

impl<const W: u64> Default for Bins<W> {
    fn default() -> Self {
        Bins {
            bins: [0; 1000],
            n: 0,
            max: 0,
        }
    }
}

impl<const W: u64> Bins<W> {
    fn record(&mut self, v: u64) {
        let i = ((v / W) as usize).min(self.bins.len() - 1);
        self.bins[i] = self.bins[i].saturating_add(1);
        self.n += 1;
        self.max = self.max.max(v);
    }
    /// The `p`-quantile (0..1): the upper edge of its bin; in the last bin, which has no
    /// upper edge, the maximum.
    fn quantile(&self, p: f64) -> u64 {
        if self.n == 0 {
            return 0;
        }
        let want = ((self.n as f64) * p).ceil().max(1.0) as u64;
        let mut acc = 0u64;
        for (i, &b) in self.bins.iter().enumerate() {
            acc += b as u64;
            if acc >= want {
                if i + 1 == self.bins.len() {
                    return self.max;
                }
                return ((i as u64 + 1) * W).min(self.max.max(1));
            }
        }
        self.max
    }
}

/// Latency histogram, 10 µs bins up to 10 ms (allocation-free).
#[derive(Debug, Clone, Default)]
pub struct Latency(Bins<10>);

impl Latency {
    /// Record one sample.
    pub fn record(&mut self, us: u64) {
        self.0.record(us);
    }
    /// Samples.
    pub fn count(&self) -> u64 {
        self.0.n
    }
    /// Largest sample, µs.
    pub fn max_us(&self) -> u64 {
        self.0.max
    }
    /// The `p`-quantile (0..1), µs (upper edge of its bin; in the last bin, the maximum).
    pub fn quantile_us(&self, p: f64) -> u64 {
        self.0.quantile(p)
    }
}

/// A histogram of durations in 100 ns bins up to 100 µs (the last bin takes the rest, and a
/// quantile that falls in it reads the exact maximum), for [`Stages`] (allocation-free).
#[derive(Debug, Clone, Default)]
pub struct NsHistogram(Bins<100>);

impl NsHistogram {
    /// Record one duration.
    pub fn record(&mut self, d: Duration) {
        self.0
            .record(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX));
    }
    /// Samples.
    pub fn count(&self) -> u64 {
        self.0.n
    }
    /// Largest sample, ns.
    pub fn max_ns(&self) -> u64 {
        self.0.max
    }
    /// The `p`-quantile (0..1), ns (upper edge of its bin; in the last bin, the maximum).
    pub fn quantile_ns(&self, p: f64) -> u64 {
        self.0.quantile(p)
    }
}

/// Where a status tick's time goes, stage by stage (issue 16's latency path), on every tick
/// that answered a status. [`LoopStats::latency`] spans `read + tick + write`; `receive` comes
/// before it (the status is handled before the loop's clock is read).
#[derive(Debug, Clone, Default)]
pub struct Stages {
    /// The arm link's own handling of the status, [`ArmLink::receive_ns`] (over LCM: from the
    /// descriptor found readable to the status in the inbox: liblcm's recvfrom and dispatch,
    /// the gate and the decode); empty for a link that does not measure it.
    pub receive: NsHistogram,
    /// From the status taken to the core's tick: stop requests, the base's frames, resume, start.
    pub read: NsHistogram,
    /// The core's tick ([`Core::tick`]).
    pub tick: NsHistogram,
    /// The torque command encoded and published ([`ArmLink::send_torque`]; over LCM the
    /// sendto, in which the kernel delivers a loopback multicast to every local subscriber).
    pub write: NsHistogram,
}

/// What the loop counted.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    /// Ticks run.
    pub ticks: u64,
    /// Ticks with a status.
    pub status_ticks: u64,
    /// Torque commands sent.
    pub commands_sent: u64,
    /// Commands later than `late_us` after their status.
    pub late: u64,
    /// Status received -> command sent, µs.
    pub latency: Latency,
    /// The same path stage by stage, ns (boxed: its 16 KB of bins off the stack, allocated
    /// once with the loop, never on a tick).
    pub stages: Box<Stages>,
    /// CAN error frames seen, plus failed reads.
    pub can_errors: u64,
    /// CAN error frames seen (bus-off included).
    pub can_error_frames: u64,
    /// CAN data frames sent.
    pub can_frames_sent: u64,
    /// CAN data frames received.
    pub can_frames_received: u64,
    /// Worst-case bits of the frames sent and received ([`BusLoadMeter`]'s input).
    pub can_bits: u64,
    /// Frames read that the product does not use (extended, remote, CAN FD): dropped.
    pub can_ignored: u64,
    /// CAN frames that could not be sent.
    pub can_send_failed: u64,
    /// Events dropped because the event queue was full.
    pub events_dropped: u64,
    /// Live commands the core refused by their bounds (workspace, step, state).
    pub commands_out_of_bounds: u64,
}

/// The loop: the core plus the I/O.
pub struct RunLoop<A: ArmLink, B: BaseBus, C: Clock, E: InputPin, O: OutputPin> {
    core: Core<E, O>,
    arm: A,
    base: Option<(B, CanopenMaster<N_DRIVES>)>,
    clock: C,
    units: DriveUnits,
    node_ids: PerWheel<u8>,
    opts: RunOptions,
    telemetry: Option<TelemetryProducer<WholebodyStatus>>,
    events: Option<TelemetryProducer<Event>>,
    shared: Arc<LoopShared>,
    signals: Option<StopSignals>,
    stage: Stage,
    started_at_us: u64,
    seen_status: bool,
    stop_request: Option<&'static str>,
    /// A resume waiting for the drives to re-enable: since when, and its acknowledged faults.
    pending_resume: Option<(u64, i32)>,
    tpdo_counts: PerWheel<u32>,
    stats: LoopStats,
    input: TickInput,
    inbox: Inbox,
    refused_reported: u64,
    commands_refused_reported: u64,
    unknown_reported: u64,
    /// The kernel's CAN receive drops already reported.
    dropped_reported: u64,
    /// When each drive's last heartbeat arrived (None: never), control clock µs.
    heartbeat_at_us: PerWheel<Option<u64>>,
    /// The bus load over the last second.
    bus_load: BusLoadMeter,
    /// `stats.can_bits` already handed to `bus_load`.
    bits_metered: u64,
    tpdo2_counts: PerWheel<u32>,
    /// Each drive's last position actual value (0x6064, counts): the odometry's reference.
    last_positions: PerWheel<Option<i32>>,
    /// The CAN controller's error state and the error frames, classified (issue 15).
    bus_monitor: BusMonitor,
    /// `bus_monitor.warnings` already reported.
    warnings_reported: u64,
    /// The CAN interface's name (for the fault that says it is down).
    can_iface: IfaceName,
    /// The interface is down (`Some(false)`) or gone (`Some(true)`): the last read or send said
    /// so and no send has succeeded since.
    can_link_down: Option<bool>,
    /// The loop has logged the interface down (to log its return once).
    can_down_logged: bool,
}

/// A growing counter's report is due on its first increase, then at most once per 1000 ticks
/// (a second): the increase since the last report, which becomes `count`.
fn throttled(ticks: u64, count: u64, reported: &mut u64) -> Option<u64> {
    if count > *reported && (*reported == 0 || matches!(ticks % 1000, 0)) {
        let new = count - *reported;
        *reported = count;
        Some(new)
    } else {
        None
    }
}

fn to_duration(us: u64) -> Duration {
    Duration::from_micros(us)
}

impl<A: ArmLink, B: BaseBus, C: Clock, E: InputPin, O: OutputPin> RunLoop<A, B, C, E, O> {
    /// Build the loop (allocates; call before the control thread runs). `base` is the bus and
    /// its master, or `None` to run without a base (`--no-base`: the drives are assumed healthy
    /// and the wheel targets go nowhere).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        core: Core<E, O>,
        arm: A,
        base: Option<(B, CanopenMaster<N_DRIVES>)>,
        clock: C,
        units: DriveUnits,
        node_ids: PerWheel<u8>,
        opts: RunOptions,
    ) -> Self {
        RunLoop {
            core,
            arm,
            base,
            clock,
            units,
            node_ids,
            opts,
            telemetry: None,
            events: None,
            shared: Arc::new(LoopShared::default()),
            signals: None,
            stage: Stage::Starting,
            started_at_us: 0,
            seen_status: false,
            stop_request: None,
            pending_resume: None,
            tpdo_counts: [0; N_DRIVES],
            stats: LoopStats::default(),
            input: TickInput::new(node_ids),
            inbox: Inbox::default(),
            refused_reported: 0,
            commands_refused_reported: 0,
            unknown_reported: 0,
            dropped_reported: 0,
            heartbeat_at_us: [None; N_DRIVES],
            bus_load: BusLoadMeter::new(1_000_000),
            bits_metered: 0,
            tpdo2_counts: [0; N_DRIVES],
            last_positions: [None; N_DRIVES],
            bus_monitor: BusMonitor::default(),
            warnings_reported: 0,
            can_iface: IfaceName::new("can"),
            can_link_down: None,
            can_down_logged: false,
        }
    }

    /// The base's CAN interface is `name` (`can.interface`): the fault of a down or missing
    /// interface names it.
    pub fn with_can_interface(mut self, name: &str) -> Self {
        self.can_iface = IfaceName::new(name);
        self
    }

    /// Send telemetry samples into this queue.
    pub fn with_telemetry(mut self, q: TelemetryProducer<WholebodyStatus>) -> Self {
        self.telemetry = Some(q);
        self
    }
    /// Send events into this queue.
    pub fn with_events(mut self, q: TelemetryProducer<Event>) -> Self {
        self.events = Some(q);
        self
    }
    /// The base bus runs at `bitrate` bit/s (`can.bitrate`; default 1 Mbit/s): the reference
    /// of the measured bus load.
    pub fn with_can_bitrate(mut self, bitrate: u32) -> Self {
        self.bus_load = BusLoadMeter::new(bitrate);
        self
    }
    /// Publish the status-line figures into `shared` (made before the loop, for other threads).
    pub fn with_shared(mut self, shared: Arc<LoopShared>) -> Self {
        self.shared = shared;
        self
    }
    /// Poll these signal handlers for a controlled stop.
    pub fn with_signals(mut self, s: StopSignals) -> Self {
        self.signals = Some(s);
        self
    }
    /// The figures shared with the status line.
    pub fn shared(&self) -> Arc<LoopShared> {
        self.shared.clone()
    }
    /// Ask for a controlled stop (as a signal does).
    pub fn request_stop(&mut self, by: &'static str) {
        self.stop_request = Some(by);
    }
    /// Where the loop is.
    pub fn stage(&self) -> &Stage {
        &self.stage
    }
    /// The core.
    pub fn core(&self) -> &Core<E, O> {
        &self.core
    }
    /// The arm link.
    pub fn arm(&self) -> &A {
        &self.arm
    }
    /// The arm link, mutable (tests).
    pub fn arm_mut(&mut self) -> &mut A {
        &mut self.arm
    }
    /// The bus and master.
    pub fn base_mut(&mut self) -> Option<&mut (B, CanopenMaster<N_DRIVES>)> {
        self.base.as_mut()
    }
    /// The master.
    pub fn master(&self) -> Option<&CanopenMaster<N_DRIVES>> {
        self.base.as_ref().map(|(_, m)| m)
    }
    /// The clock.
    pub fn clock(&self) -> &C {
        &self.clock
    }
    /// What the loop counted.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// Begin: reset and boot the drives (call once, just before the first step).
    pub fn begin(&mut self) {
        let now = self.clock.now_us();
        self.started_at_us = now;
        if let Some((bus, m)) = &mut self.base {
            let out = m.start(to_duration(now));
            m.enable();
            send_all(bus, out, &mut self.stats, &mut self.can_link_down);
        }
        self.event(
            Event::SEVERITY_INFO,
            0,
            format_args!(
                "moca run: starting ({})",
                if self.base.is_some() {
                    "booting the drives"
                } else {
                    "no base"
                }
            ),
        );
    }

    /// Run until done; returns the exit.
    pub fn run(&mut self) -> Exit {
        if self.stats.ticks == 0 && matches!(self.stage, Stage::Starting) {
            self.begin();
        }
        loop {
            if let Some(e) = self.step() {
                return e;
            }
        }
    }

    fn event(&mut self, severity: i8, code: i32, reason: core::fmt::Arguments<'_>) {
        let e = Event {
            utime: self.clock.wall_us(),
            severity,
            code,
            reason: self::reason(reason),
        };
        if let Some(q) = &mut self.events {
            if !q.push(e) {
                self.stats.events_dropped += 1;
            }
        }
    }

    fn enter_stopping(&mut self, now: u64, exit: Exit) {
        if matches!(self.stage, Stage::Stopping { .. } | Stage::Done(_)) {
            return;
        }
        self.event(
            Event::SEVERITY_INFO,
            0,
            format_args!("moca run: controlled stop ({})", exit.reason),
        );
        self.stage = Stage::Stopping {
            since_us: now,
            held_sent: 0,
            disabled_at_us: None,
            stop_cycles: 0,
            disable_cycles: 0,
            exit,
        };
    }

    /// One tick (see the module documentation). `Some` when the loop is done.
    pub fn step(&mut self) -> Option<Exit> {
        if let Stage::Done(e) = &self.stage {
            return Some(e.clone());
        }
        // 1. Wait for the arm and read it.
        let (got, now) = self.wait_for_input();
        let t_read = Instant::now();
        let resume = self.read_arm(got);
        self.read_stop_requests(now);
        // 2. Read the base.
        self.read_base(now);
        self.handle_resume(resume, now);
        self.keep_stop_latched();
        if let Some(exit) = self.start_when_ready(now) {
            return Some(exit);
        }
        if let Some(after) = self.opts.inject_panic_after_us {
            if matches!(self.stage, Stage::Running)
                && now.saturating_sub(self.started_at_us) >= after
            {
                panic!("injected panic (--inject-panic-after-s, a test bench's): the panic hook must stop the robot");
            }
        }
        // 3. The core.
        let t_tick = Instant::now();
        let out = self.tick(now);
        // 4. Write: the arm first, then the base, the telemetry and the events.
        let t_write = Instant::now();
        let wall = self.clock.wall_us();
        self.write_arm(&out, got, now, wall);
        if got {
            let t_end = Instant::now();
            let st = &mut *self.stats.stages;
            if let Some(ns) = self.arm.receive_ns() {
                st.receive.record(Duration::from_nanos(ns));
            }
            st.read.record(t_tick.saturating_duration_since(t_read));
            st.tick.record(t_write.saturating_duration_since(t_tick));
            st.write.record(t_end.saturating_duration_since(t_write));
        }
        self.write_base(&out, now);
        // The link's counters, read once a tick (a copy under its mutex).
        let counters = self.arm.counters();
        self.publish_telemetry(&out, wall, now, &counters);
        self.handle_events(&out, now);
        self.report_counters(&counters);
        self.finish_when_stopped(now)
    }

    /// Wait for the next arm status (at most [`RunOptions::wait`]); returns whether one came
    /// and the time of this tick (monotonic µs, taken when the wait ended).
    ///
    /// The loop's clock is the monotonic wall clock: the watchdogs, the base cycle and the stop
    /// timing run on it. The mission and the controller run on the arm's own clock (robot_utime,
    /// as libfranka hands its callback the robot's time step): the core advances them only on a
    /// fresh status, so against a slowed or stalled arm (a lockstep sim) the mission follows the
    /// arm instead of outrunning it.
    fn wait_for_input(&mut self) -> (bool, u64) {
        let got = match self.arm.wait(self.opts.wait, &mut self.inbox) {
            Ok(g) => g,
            Err(e) => {
                self.event(
                    Event::SEVERITY_FAULT,
                    0,
                    format_args!("moca run: arm link: {e}"),
                );
                false
            }
        };
        (got, self.clock.now_us())
    }

    /// Take what the wait collected into the tick's input (the status if one came, the live
    /// commands, MOCA_STOP); returns the MOCA_RESUME that arrived (its acknowledged faults).
    fn read_arm(&mut self, got: bool) -> Option<i32> {
        let mut inbox = self.inbox.take();
        self.input.arm = None;
        if got {
            self.input.arm = inbox.status;
            self.seen_status = true;
            self.stats.status_ticks += 1;
            self.input.commands = core::mem::take(&mut inbox.commands);
        } else {
            // The core takes live commands on a tick with a status (the controller runs then):
            // keep them for that tick instead of dropping them.
            self.input.commands.clear();
            self.inbox.commands = core::mem::take(&mut inbox.commands);
        }
        self.input.stop = None;
        self.input.resume = None;
        self.input.arm_status_conflict = inbox.status_conflict;
        if inbox.stop {
            self.input.stop = Some("MOCA_STOP");
        }
        inbox.resume
    }

    /// A signal or [`RunLoop::request_stop`] stops the robot and begins the controlled stop.
    fn read_stop_requests(&mut self, now: u64) {
        let signal = self.signals.as_ref().and_then(|s| s.pending());
        if let Some(sig) = signal.or(self.stop_request.take()) {
            if !matches!(self.stage, Stage::Stopping { .. }) {
                self.input.stop = Some(sig);
                let code = if self.opts.exit_after_mission { 1 } else { 0 };
                let exit = if code == 0 {
                    Exit::new(0, format_args!("stopped by {sig}"))
                } else {
                    Exit::new(
                        1,
                        format_args!("stopped by {sig} before the mission completed"),
                    )
                };
                self.enter_stopping(now, exit);
            }
        }
    }

    /// Resume: re-enable the drives first, then let the core resume (or give up after
    /// [`RunOptions::resume_timeout_us`]).
    fn handle_resume(&mut self, resume: Option<i32>, now: u64) {
        if let Some(ack) = resume {
            // A resume that does not acknowledge the latched fault touches nothing (the core
            // refuses it again and says why).
            if let Err(e) = self.core.check_acknowledge(ack) {
                self.event(
                    Event::SEVERITY_WARNING,
                    0,
                    format_args!("resume refused: {e}"),
                );
            } else if let Some(gone) = self.can_link_down {
                let iface = self.can_iface;
                self.event(
                    Event::SEVERITY_WARNING,
                    WholebodyStatus::FAULT_CAN_BUS,
                    format_args!(
                        "resume refused: CAN interface {} is {}",
                        iface,
                        if gone { "gone" } else { "still down" }
                    ),
                );
            } else {
                match &mut self.base {
                    Some((_, m)) => {
                        m.fault_reset();
                        m.enable();
                        self.pending_resume = Some((now, ack));
                    }
                    None => self.input.resume = Some(ack),
                }
            }
        }
        if let Some((t, ack)) = self.pending_resume {
            let ready = self.drives_ready();
            if ready {
                self.input.resume = Some(ack);
                self.pending_resume = None;
            } else if now.saturating_sub(t) > self.opts.resume_timeout_us {
                self.pending_resume = None;
                let why = self
                    .base
                    .as_ref()
                    .and_then(|(_, m)| m.first_fault())
                    .map_or("not in operation enabled", |(_, f)| f.describe());
                self.event(
                    Event::SEVERITY_WARNING,
                    0,
                    format_args!("moca run: resume refused: the drives did not enable: {why}"),
                );
            }
        }
    }

    /// Keep the stop latched while stopping (a mission end latches it here).
    fn keep_stop_latched(&mut self) {
        if matches!(self.stage, Stage::Stopping { .. }) && self.input.stop.is_none() {
            self.input.stop = Some("moca run (stopping)");
        }
    }

    /// Starting -> running once the drives are enabled and a status came; `Some` when the
    /// start failed (a drive fault, a timeout, the core refused).
    fn start_when_ready(&mut self, now: u64) -> Option<Exit> {
        if self.stage != Stage::Starting {
            return None;
        }
        let ready = self.drives_ready();
        if ready && self.seen_status {
            match self.core.start(now) {
                Ok(()) => {
                    self.stage = Stage::Running;
                    self.event(
                        Event::SEVERITY_INFO,
                        0,
                        format_args!(
                            "moca run: running after {:.1} s",
                            now.saturating_sub(self.started_at_us) as f64 * 1e-6
                        ),
                    );
                }
                Err(e) => {
                    let exit = Exit::new(2, format_args!("cannot start: {e}"));
                    return self.refuse_start(now, exit);
                }
            }
        } else if let Some((node, f)) = self.base.as_ref().and_then(|(_, m)| m.first_fault()) {
            let exit = Exit::new(2, format_args!("drive {}: {f}", node.get()));
            return self.refuse_start(now, exit);
        } else if now.saturating_sub(self.started_at_us) > self.opts.start_timeout_us {
            let exit = if self.seen_status {
                Exit::new(
                    2,
                    format_args!("the drives did not reach operation enabled"),
                )
            } else {
                Exit::new(2, format_args!("no valid arm status arrived"))
            };
            return self.refuse_start(now, exit);
        }
        None
    }

    /// A refused start-up. Once the arm has been answered (the start-up's damping), moca does
    /// not fall silent on it: the core latches the stop from idle ([`Core::refuse_start`],
    /// whatever refused the start: a drive's fault, an active cause such as the e-stop), so the
    /// arm is damped and then held as at any stop, the drives (never enabled) are told to stay
    /// disabled, and the exit follows the hold ([`Self::finish_when_stopped`]). Without an arm
    /// status there is nothing to answer: the exit is at once.
    fn refuse_start(&mut self, now: u64, exit: Exit) -> Option<Exit> {
        if !self.seen_status {
            self.finish(exit.clone());
            return Some(exit);
        }
        self.event(
            Event::SEVERITY_FAULT,
            0,
            format_args!("moca run: start-up refused: {}", exit.reason),
        );
        self.core.refuse_start(now, "moca run (start-up refused)");
        self.enter_stopping(now, exit);
        None
    }

    /// Run the core on this tick's input.
    fn tick(&mut self, now: u64) -> TickOutput {
        let out = self.core.tick(&self.input, now);
        self.stats.ticks += 1;
        out
    }

    /// The torque command in answer to this tick's status (joint damping while starting), its latency
    /// since `rx_us`, then the gripper edge.
    fn write_arm(&mut self, out: &TickOutput, got: bool, rx_us: u64, wall: i64) {
        let mut sent = false;
        // A command carries the utime of the status it answers, as libfranka's callback
        // answers the state it was given: drake-franka-driver drops a command whose utime is
        // more than expire_sec from ITS wall clock, so this holds whatever our clock says.
        let stamp = match (got, self.input.arm) {
            (true, Some(a)) => {
                crate::panic_stop::note_status(a.utime);
                a.utime
            }
            _ => wall,
        };
        match &mut self.stage {
            // Only in answer to a status (as libfranka's callback): a tick without one runs
            // the watchdogs and the base, and sends nothing to the arm.
            Stage::Running if out.arm_active && got => {
                sent = self.arm.send_torque(stamp, &out.tau).is_ok();
            }
            Stage::Starting if got => {
                // The driver's own damping, not zeros, until the core starts.
                let tau = match self.input.arm {
                    Some(a) => self.core.starting_torque(&a),
                    None => [0.0; 7],
                };
                sent = self.arm.send_torque(stamp, &tau).is_ok();
            }
            Stage::Stopping { held_sent, .. } if got => {
                sent = self.arm.send_torque(stamp, &out.tau).is_ok();
                if out.arm_held {
                    *held_sent += 1;
                }
            }
            _ => {}
        }
        if sent && got {
            let lat = self.clock.now_us().saturating_sub(rx_us);
            self.stats.latency.record(lat);
            self.stats.commands_sent += 1;
            if lat > self.opts.late_us {
                self.stats.late += 1;
            }
        }
        if let Some(g) = out.gripper {
            let _ = self.arm.send_gripper(wall, g);
        }
    }

    /// The base: the quick stop, the disable once it stands still while stopping, and on a base
    /// tick the wheel targets with the master's SYNC and RPDO1s.
    fn write_base(&mut self, out: &TickOutput, now: u64) {
        let Some((bus, m)) = &mut self.base else {
            return;
        };
        if out.quick_stop && self.pending_resume.is_none() && m.request() == Request::Enabled {
            m.quick_stop();
        }
        if let Stage::Stopping {
            since_us,
            disabled_at_us,
            stop_cycles,
            disable_cycles,
            ..
        } = &mut self.stage
        {
            if out.base_due {
                if disabled_at_us.is_some() {
                    *disable_cycles += 1;
                } else {
                    *stop_cycles += 1;
                }
            }
            let mut counts: PerWheel<i32> = [0; N_DRIVES];
            for (c, d) in counts.iter_mut().zip(m.drives()) {
                *c = d.velocity_actual;
            }
            // Standing still: every wheel below 0.05 rad/s (the drives' 0x606C is noisy).
            let still = self
                .units
                .from_drive(&counts)
                .iter()
                .all(|w| w.abs() < 0.05);
            // The quick stop goes out first, whatever the wheels read: a drive in operation
            // enabled with a target is told to stop on its ramp before its power stage is
            // switched off. Still counts only once two cycles of the quick stop went out (the
            // drives' velocity after it has come back); a wheel slower than the threshold would
            // otherwise be disabled in the very cycle that should carry the quick stop (seen in
            // CI: a SIGTERM early in the mission gave controlword 0x0000 and no 0x0002).
            if disabled_at_us.is_none()
                && ((still && *stop_cycles >= 2)
                    || now.saturating_sub(*since_us) > self.opts.stop_timeout_us)
            {
                m.disable();
                *disabled_at_us = Some(now);
            }
        }
        if out.base_due {
            m.set_target_velocities(self.units.to_drive(&out.wheel_targets));
            let frames = m.cycle(to_duration(now));
            send_all(bus, frames, &mut self.stats, &mut self.can_link_down);
        }
    }

    /// The telemetry sample into its queue (with the bus members) and the status-line figures
    /// into [`LoopShared`].
    fn publish_telemetry(&mut self, out: &TickOutput, wall: i64, now: u64, c: &LinkCounters) {
        let mut tel = out.telemetry.clone();
        // MOCA_STATUS.utime is the bridge's wall clock (µs since the epoch) on every tick, as
        // wholebody_status.lcm says: one clock, monotonic for lcm-logger, lcm-spy, moca plot.
        tel.utime = wall;
        self.bus_telemetry(&mut tel, now);
        // The refusals (issue 12): what the link's checks and the core's bounds turned away.
        let sat = |x: u64| x.min(i32::MAX as u64) as i32;
        tel.commands_refused = sat(c.commands_refused + self.stats.commands_out_of_bounds);
        tel.commands_gated = sat(c.commands_stale + c.commands_rate_limited);
        tel.status_refused = sat(c.status_refused());
        self.publish_shared(&tel, now, c);
        if let Some(q) = &mut self.telemetry {
            q.push(tel);
        }
    }

    /// The core's events into the event queue; with `--exit-after-mission` a fault or the
    /// mission's end begins the controlled stop.
    fn handle_events(&mut self, out: &TickOutput, now: u64) {
        let stopping = matches!(self.stage, Stage::Stopping { .. });
        let mut fault_exit = None;
        for ev in &out.events {
            if let Some(e) = self.core_event(ev, stopping) {
                fault_exit = Some(e);
            }
        }
        if let Some(e) = fault_exit {
            self.enter_stopping(now, e);
        }
    }

    /// One core event into the event queue; `Some`: the exit it asks for with
    /// `--exit-after-mission` (none while already `stopping`).
    fn core_event(&mut self, ev: &CoreEvent, stopping: bool) -> Option<Exit> {
        let exits = self.opts.exit_after_mission && !stopping;
        match ev {
            CoreEvent::Fault(f) if matches!(f.kind, FaultKind::StopRequested { .. }) => {
                // A requested stop is not a fault of the robot.
                self.event(
                    Event::SEVERITY_INFO,
                    f.kind.code(),
                    format_args!("stopped: {f}; MOCA_RESUME continues"),
                );
                exits.then(|| Exit::new(1, format_args!("{f}")))
            }
            CoreEvent::Fault(f) => {
                self.shared.faults.fetch_add(1, Ordering::Relaxed);
                let code = f.kind.code();
                self.event(
                    Event::SEVERITY_FAULT,
                    code,
                    format_args!("fault: {f}; the robot is stopped until MOCA_RESUME"),
                );
                exits.then(|| Exit::new(1, format_args!("fault: {f}")))
            }
            CoreEvent::Resumed => {
                self.event(Event::SEVERITY_INFO, 0, format_args!("resumed"));
                None
            }
            CoreEvent::ResumeRefused(e) => {
                self.event(
                    Event::SEVERITY_WARNING,
                    0,
                    format_args!("resume refused: {e}"),
                );
                None
            }
            CoreEvent::Controller(s) => {
                self.event(
                    Event::SEVERITY_WARNING,
                    WholebodyStatus::FAULT_CONTROLLER,
                    format_args!("controller: {s:?} (the command ramps to zero)"),
                );
                None
            }
            CoreEvent::PhaseStarted { index, mode } => {
                self.event(
                    Event::SEVERITY_INFO,
                    0,
                    format_args!("phase {index} started ({})", mode.name()),
                );
                None
            }
            CoreEvent::CommandRefused(why) => {
                self.stats.commands_out_of_bounds += 1;
                self.event(
                    Event::SEVERITY_WARNING,
                    0,
                    format_args!("live command refused: {why}; the target stays"),
                );
                None
            }
            CoreEvent::ArmStatusReturned { gap_us } => {
                self.event(
                    Event::SEVERITY_WARNING,
                    0,
                    format_args!(
                        "PANDA_STATUS is back after {:.1} s of silence: drake-franka-driver \
                         exits after a reflex or an exception and was restarted (see its log: \
                         journalctl -u drake-franka-driver); the arm is held, MOCA_RESUME continues",
                        *gap_us as f64 / 1e6
                    ),
                );
                None
            }
            CoreEvent::MissionDone => {
                self.event(Event::SEVERITY_INFO, 0, format_args!("mission complete"));
                exits.then(|| Exit::new(0, format_args!("mission complete")))
            }
            CoreEvent::MissionFailed(f) => {
                self.event(
                    Event::SEVERITY_FAULT,
                    0,
                    format_args!("mission failed: {f}"),
                );
                exits.then(|| Exit::new(1, format_args!("mission failed: {f}")))
            }
        }
    }

    /// Stopping -> done once the base is disabled (three base cycles of disable voltage sent)
    /// and the arm has had its zeros (or the stop timed out); `Some` then.
    fn finish_when_stopped(&mut self, now: u64) -> Option<Exit> {
        if let Stage::Stopping {
            since_us,
            held_sent,
            disable_cycles,
            exit,
            ..
        } = &self.stage
        {
            let base_done = self.base.is_none() || *disable_cycles >= 3;
            let arm_done = *held_sent >= self.opts.held_ticks
                || now.saturating_sub(*since_us) > self.opts.stop_timeout_us;
            if base_done && arm_done {
                let e = exit.clone();
                self.finish(e.clone());
                return Some(e);
            }
        }
        None
    }

    /// No base, or every drive in operation enabled.
    fn drives_ready(&self) -> bool {
        match &self.base {
            Some((_, m)) => m.all_operation_enabled(),
            None => true,
        }
    }

    fn finish(&mut self, exit: Exit) {
        self.event(
            if exit.code == 0 {
                Event::SEVERITY_INFO
            } else {
                Event::SEVERITY_FAULT
            },
            0,
            format_args!("moca run: exit {}: {}", exit.code, exit.reason),
        );
        self.shared.stage.store(STAGE_DONE, Ordering::Relaxed);
        self.stage = Stage::Done(exit);
    }

    /// Read the base into the tick's input: the frames that arrived, the drives' health and
    /// wheel velocities, the odometry, the master's events (healthy drives without a base).
    fn read_base(&mut self, now: u64) {
        let mut health = self.node_ids.map(DriveHealth::healthy);
        self.input.can_fault = None;
        self.input.base.wheel_velocities = None;
        self.input.base.wheel_angle_deltas = None;
        if self.base.is_some() {
            let beat = self.receive_frames(now);
            self.read_drives(&beat, &mut health);
            self.read_odometry();
            self.drain_master_events(&mut health);
        }
        self.input.drives = health;
    }

    /// Every CAN frame that arrived into the master (error frames and bus-off into the input),
    /// then the master's timeouts; returns which drives sent a heartbeat.
    fn receive_frames(&mut self, now: u64) -> PerWheel<bool> {
        let mut beat = [false; N_DRIVES];
        let Some((bus, m)) = &mut self.base else {
            return beat;
        };
        // Bounded: a flooded bus cannot hold the tick (the rest waits for the next one).
        for _ in 0..256 {
            match bus.recv() {
                Ok(Some(BusRx::Frame(f))) => {
                    self.stats.can_frames_received += 1;
                    self.stats.can_bits += frame_bits(f.data().len());
                    if f.id & 0x780 == 0x700 {
                        let node = (f.id & 0x7F) as u8;
                        if let Some(i) = self.node_ids.iter().position(|&n| n == node) {
                            beat[i] = true;
                            self.heartbeat_at_us[i] = Some(now);
                        }
                    }
                    let out = m.on_frame(f.id, f.data(), to_duration(now));
                    send_all(bus, out, &mut self.stats, &mut self.can_link_down);
                }
                Ok(Some(BusRx::Error(f))) => {
                    // Classified (issue 15): warning and passive levels, protocol errors and
                    // the like are counted, never a stop; bus-off and controller faults are.
                    self.stats.can_errors += 1;
                    self.stats.can_error_frames += 1;
                    if let Some(k) = self.bus_monitor.on_error_frame(&f) {
                        self.input.can_fault = Some(k);
                    }
                }
                Ok(Some(BusRx::Ignored)) => self.stats.can_ignored += 1,
                Ok(None) => break,
                Err(LinkError::CanLinkDown { gone }) => {
                    self.stats.can_errors += 1;
                    self.can_link_down = Some(gone);
                    break;
                }
                Err(_) => {
                    self.stats.can_errors += 1;
                    break;
                }
            }
        }
        let out = m.tick(to_duration(now));
        send_all(bus, out, &mut self.stats, &mut self.can_link_down);
        // A down or missing interface is a fault that names it, at once (within a tick of the
        // first failed read or send), not the drives' heartbeats lost a consumer time later.
        if let Some(gone) = self.can_link_down {
            let iface = self.can_iface;
            self.input.can_fault = Some(if gone {
                CanFault::InterfaceGone { iface }
            } else {
                CanFault::InterfaceDown { iface }
            });
            self.can_down_logged = true;
        } else if self.can_down_logged {
            self.can_down_logged = false;
            let iface = self.can_iface;
            self.event(
                Event::SEVERITY_INFO,
                0,
                format_args!(
                    "CAN interface {iface} is up again: frames are sent; MOCA_RESUME resumes"
                ),
            );
        }
        beat
    }

    /// Each drive's health, and the wheel velocities when a drive's TPDO1 is new.
    fn read_drives(&mut self, beat: &PerWheel<bool>, health: &mut PerWheel<DriveHealth>) {
        let Some((_, m)) = &self.base else {
            return;
        };
        let mut fresh = false;
        let mut counts: PerWheel<i32> = [0; N_DRIVES];
        for (i, d) in m.drives().iter().enumerate() {
            health[i] = DriveHealth {
                node_id: d.node.get(),
                heartbeat: beat[i],
                operation_enabled: d.operation_enabled(),
                statusword: d.statusword.unwrap_or(0),
                emcy: None,
                rebooted: false,
            };
            counts[i] = d.velocity_actual;
            if d.tpdo1_count != self.tpdo_counts[i] {
                self.tpdo_counts[i] = d.tpdo1_count;
                fresh = true;
            }
        }
        if fresh {
            self.input.base.wheel_velocities = Some(self.units.from_drive(&counts));
        }
    }

    /// Odometry from the encoders (TPDO2, 0x6064): the wheel angle turned since the last
    /// reading, whatever the clocks did meanwhile (velocity x dt overcounts whenever the loop's
    /// and the drives' time steps differ: a stall, a lockstep sim).
    fn read_odometry(&mut self) {
        let Some((_, m)) = &self.base else {
            return;
        };
        let mut turned: PerWheel<i32> = [0; N_DRIVES];
        let mut moved = false;
        for (i, d) in m.drives().iter().enumerate() {
            if d.tpdo2_count != self.tpdo2_counts[i] {
                self.tpdo2_counts[i] = d.tpdo2_count;
                if let Some(last) = self.last_positions[i] {
                    turned[i] = d.position_actual.wrapping_sub(last);
                    moved = true;
                }
                self.last_positions[i] = Some(d.position_actual);
            }
        }
        self.input.base.wheel_angle_deltas = moved.then(|| self.units.wheel_angles(&turned));
    }

    /// The master's events of this tick into the event queue; a fault EMCY also goes into its
    /// drive's health (the master latches it; the event carries the code). A warning EMCY comes
    /// as `MasterEvent::EmcyWarning`: logged, never a stop.
    fn drain_master_events(&mut self, health: &mut PerWheel<DriveHealth>) {
        let Some((_, m)) = &mut self.base else {
            return;
        };
        while let Some(ev) = m.pop_event() {
            if let MasterEvent::Rebooted(node) = &ev {
                if let Some(i) = self.node_ids.iter().position(|&n| n == node.get()) {
                    health[i].rebooted = true;
                    // Its encoder counts from power-on again: the next TPDO2 is the odometry's
                    // new reference, not a jump.
                    self.last_positions[i] = None;
                }
            }
            if let MasterEvent::Emcy { node, emcy } = &ev {
                if emcy.error_code != 0 {
                    if let Some(i) = self.node_ids.iter().position(|&n| n == node.get()) {
                        health[i].emcy = Some((emcy.error_code, emcy.error_register.0));
                    }
                }
            }
            let e = master_event(&ev, self.clock.wall_us());
            push_event(&mut self.events, e, &mut self.stats);
        }
    }

    /// Report the refused statuses, the refused live commands and the CAN frames of unknown
    /// ids (each throttled).
    fn report_counters(&mut self, c: &LinkCounters) {
        let ticks = self.stats.ticks;
        // Each counter below is reported at once on its first increase, then at most once per
        // second with the totals.
        if throttled(ticks, c.status_refused(), &mut self.refused_reported).is_some() {
            self.event(
                Event::SEVERITY_WARNING,
                0,
                format_args!(
                    "PANDA_STATUS refused: {} fingerprint, {} malformed, {} non-finite, {} joints, {} stale, {} jumps ahead (forged or foreign)",
                    c.status_fingerprint,
                    c.status_malformed,
                    c.status_non_finite,
                    c.status_joints,
                    c.status_stale,
                    c.status_jump
                ),
            );
        }
        // Refused live commands: the last reason and the total.
        if throttled(
            ticks,
            c.commands_refused,
            &mut self.commands_refused_reported,
        )
        .is_some()
        {
            if let Some(r) = c.last_refusal {
                self.event(
                    Event::SEVERITY_WARNING,
                    0,
                    format_args!(
                        "live command refused: {r} ({} refused so far)",
                        c.commands_refused
                    ),
                );
            }
        }
        // Error frames that only count (issue 15): the level and the total, throttled.
        let warnings = self.bus_monitor.warnings;
        if let Some(new) = throttled(ticks, warnings, &mut self.warnings_reported) {
            let b = self.bus_monitor;
            self.event(
                Event::SEVERITY_WARNING,
                0,
                format_args!(
                    "CAN: {warnings} error frames counted ({new} since the last report), the controller {:?} (TX errors {}, RX errors {}): no stop, CAN retransmits; many of them mean EMI, a loose connector or a missing terminator",
                    b.level, b.tx_errors, b.rx_errors
                ),
            );
        }
        // Frames with ids none of our drives uses (another node, a flood): ignored, never
        // forwarded.
        let unknown = self.base.as_ref().map_or(0, |(_, m)| m.unknown_frames());
        if let Some(new) = throttled(ticks, unknown, &mut self.unknown_reported) {
            self.event(
                Event::SEVERITY_WARNING,
                0,
                format_args!(
                    "CAN: {unknown} frames with ids none of our drives uses ({new} since the last report), ignored"
                ),
            );
        }
        // Frames lost before the loop read them: the drives' TPDOs, heartbeats and EMCYs may be
        // among them (the watchdogs still hold: a lost heartbeat is a late one).
        let dropped = self
            .base
            .as_ref()
            .and_then(|(b, _)| b.rx_dropped())
            .unwrap_or(0);
        if let Some(new) = throttled(ticks, dropped, &mut self.dropped_reported) {
            self.event(
                Event::SEVERITY_WARNING,
                0,
                format_args!(
                    "CAN: the kernel dropped {dropped} received frames ({new} since the last report): the socket's receive queue was full (a stalled tick under bus load?)"
                ),
            );
        }
    }

    /// The bus members of the status (issue 7): measured load, error frames, malformed frames,
    /// heartbeat ages and drive states; load 0 and ages -1 without a base.
    fn bus_telemetry(&mut self, tel: &mut WholebodyStatus, now: u64) {
        let Some((_, m)) = &self.base else {
            moca_core::bus_stats::no_bus(tel);
            return;
        };
        let new_bits = self.stats.can_bits.saturating_sub(self.bits_metered);
        self.bits_metered = self.stats.can_bits;
        self.bus_load.bits(now, new_bits);
        tel.can_bus_load = self.bus_load.load(now);
        tel.can_error_frames = self.stats.can_error_frames.min(i32::MAX as u64) as i32;
        tel.can_bus_warnings = self.bus_monitor.warnings.min(i32::MAX as u64) as i32;
        tel.can_bus_state = if self.can_link_down.is_some() {
            WholebodyStatus::CAN_STATE_DOWN
        } else {
            match self.bus_monitor.level {
                BusLevel::Active => WholebodyStatus::CAN_STATE_ACTIVE,
                BusLevel::Warning => WholebodyStatus::CAN_STATE_WARNING,
                BusLevel::Passive => WholebodyStatus::CAN_STATE_PASSIVE,
                BusLevel::BusOff => WholebodyStatus::CAN_STATE_BUS_OFF,
            }
        };
        tel.can_rx_malformed = m.malformed_frames().min(i32::MAX as u64) as i32;
        tel.can_rx_unknown =
            (m.unknown_frames() + self.stats.can_ignored).min(i32::MAX as u64) as i32;
        for (i, d) in m.drives().iter().enumerate().take(N_DRIVES) {
            tel.heartbeat_age_ms[i] = heartbeat_age_ms(self.heartbeat_at_us[i], now);
            tel.drive_state[i] = drive_state_code(d.state);
            // The raw statusword (bits 4 voltage enabled and 9 remote among them), as i16.
            tel.drive_statusword[i] = d.statusword.unwrap_or(0) as i16;
        }
    }

    fn publish_shared(&self, tel: &WholebodyStatus, now: u64, c: &LinkCounters) {
        let s = &self.shared;
        s.ticks.store(self.stats.ticks, Ordering::Relaxed);
        s.status_ticks
            .store(self.stats.status_ticks, Ordering::Relaxed);
        s.late.store(self.stats.late, Ordering::Relaxed);
        s.commands_sent
            .store(self.stats.commands_sent, Ordering::Relaxed);
        s.max_latency_us
            .store(self.stats.latency.max_us(), Ordering::Relaxed);
        s.status_refused
            .store(c.status_refused(), Ordering::Relaxed);
        s.stage.store(
            match self.stage {
                Stage::Starting => STAGE_STARTING,
                Stage::Running => STAGE_RUNNING,
                Stage::Stopping { .. } => STAGE_STOPPING,
                Stage::Done(_) => STAGE_DONE,
            },
            Ordering::Relaxed,
        );
        s.run_state.store(tel.run_state as i32, Ordering::Relaxed);
        s.mode.store(tel.mode as i32, Ordering::Relaxed);
        s.phase.store(tel.phase as i32, Ordering::Relaxed);
        s.fault_flags.store(tel.fault_flags, Ordering::Relaxed);
        s.limit_hits
            .store(self.core.limit_counts().total(), Ordering::Relaxed);
        s.can_errors.store(self.stats.can_errors, Ordering::Relaxed);
        s.bus_load_permille.store(
            (tel.can_bus_load * 1000.0).round().max(0.0) as u64,
            Ordering::Relaxed,
        );
        match &self.base {
            Some((b, m)) => {
                s.unknown_frames
                    .store(m.unknown_frames(), Ordering::Relaxed);
                s.can_rx_dropped
                    .store(b.rx_dropped().unwrap_or(0), Ordering::Relaxed);
                // A drive never heard from counts from the start of the loop.
                let age = self
                    .heartbeat_at_us
                    .iter()
                    .map(|t| now.saturating_sub(t.unwrap_or(0)) as i64)
                    .max()
                    .unwrap_or(-1);
                s.heartbeat_age_us.store(age, Ordering::Relaxed);
                let (mut no_voltage, mut local, mut warnings) = (0u32, 0u32, 0u64);
                for (i, d) in m.drives().iter().enumerate().take(N_DRIVES) {
                    warnings += d.emcy_warnings as u64;
                    // Only a statusword heard: none yet is not "off".
                    if let Some(sw) = d.statusword {
                        if sw & Statusword::VOLTAGE_ENABLED == 0 {
                            no_voltage |= 1 << i;
                        }
                        if sw & Statusword::REMOTE == 0 {
                            local |= 1 << i;
                        }
                    }
                }
                s.drives_no_voltage.store(no_voltage, Ordering::Relaxed);
                s.drives_local.store(local, Ordering::Relaxed);
                s.emcy_warnings.store(warnings, Ordering::Relaxed);
            }
            None => s.heartbeat_age_us.store(-1, Ordering::Relaxed),
        }
    }
}

fn push_event(q: &mut Option<TelemetryProducer<Event>>, e: Event, stats: &mut LoopStats) {
    if let Some(q) = q {
        if !q.push(e) {
            stats.events_dropped += 1;
        }
    }
}

/// The MOCA_EVENT of a master event (an EMCY or a drive fault is a warning, the rest
/// information), stamped `utime`.
fn master_event(ev: &MasterEvent, utime: i64) -> Event {
    let mut e = Event {
        utime,
        severity: Event::SEVERITY_INFO,
        code: 0,
        reason: heapless::String::new(),
    };
    match ev {
        MasterEvent::Emcy { node, emcy } => {
            e.severity = Event::SEVERITY_WARNING;
            e.code = WholebodyStatus::FAULT_DRIVE_EMCY;
            let _ = write!(
                Cut(&mut e.reason),
                "drive {}: EMCY 0x{:04X} register 0x{:02X}",
                node.get(),
                emcy.error_code,
                emcy.error_register.0
            );
        }
        MasterEvent::BootUp(n) => {
            let _ = write!(Cut(&mut e.reason), "drive {}: boot-up", n.get());
        }
        MasterEvent::Configured(n) => {
            let _ = write!(Cut(&mut e.reason), "drive {}: configured", n.get());
        }
        MasterEvent::Started => {
            let _ = write!(Cut(&mut e.reason), "drives: NMT start");
        }
        MasterEvent::StateChanged { node, from, to } => {
            let _ = write!(
                Cut(&mut e.reason),
                "drive {}: {from:?} -> {to:?}",
                node.get()
            );
        }
        MasterEvent::Fault { node, fault } => {
            e.severity = Event::SEVERITY_WARNING;
            let _ = write!(Cut(&mut e.reason), "drive {}: {fault}", node.get());
            if matches!(fault, DriveFault::IdentityMismatch { .. }) {
                // It refuses the start-up (the cause; the exit names it again).
                e.severity = Event::SEVERITY_FAULT;
            }
        }
        MasterEvent::FaultCleared(n) => {
            let _ = write!(Cut(&mut e.reason), "drive {}: fault cleared", n.get());
        }
        MasterEvent::Rebooted(n) => {
            e.severity = Event::SEVERITY_WARNING;
            e.code = WholebodyStatus::FAULT_DRIVE_STATE;
            let _ = write!(
                Cut(&mut e.reason),
                "drive {}: boot-up message mid-run: it rebooted (brown-out?); configuring it again",
                n.get()
            );
        }
        MasterEvent::OptionalSkipped {
            node,
            index,
            subindex,
        } => {
            e.severity = Event::SEVERITY_WARNING;
            let _ = write!(
                Cut(&mut e.reason),
                "drive {}: has no object 0x{index:04X}:{subindex}: skipped (the drive keeps its default)",
                node.get()
            );
        }
        MasterEvent::Identity { node, identity } => {
            let f = |v: Option<u32>| v.map_or(-1, |v| v as i64);
            let _ = write!(
                Cut(&mut e.reason),
                "drive {}: device type 0x{:X} vendor-id 0x{:X} product 0x{:X} revision 0x{:X} serial {} (-1: not read)",
                node.get(),
                f(identity.device_type),
                f(identity.vendor_id),
                f(identity.product_code),
                f(identity.revision),
                f(identity.serial_number)
            );
        }
        MasterEvent::ModeChosen {
            node,
            mode,
            supported,
        } => {
            let name = match *mode {
                protocol::can::od::MODE_CYCLIC_SYNC_VELOCITY => "cyclic synchronous velocity",
                protocol::can::od::MODE_PROFILE_VELOCITY => "profile velocity",
                _ => "not a velocity mode",
            };
            match supported {
                Some(bits) => {
                    let _ = write!(
                        Cut(&mut e.reason),
                        "drive {}: mode of operation {mode} ({name}); supported drive modes 0x6502 = 0x{bits:08X}",
                        node.get()
                    );
                }
                None => {
                    e.severity = Event::SEVERITY_WARNING;
                    let _ = write!(
                        Cut(&mut e.reason),
                        "drive {}: no supported drive modes 0x6502: keeping the configured mode {mode} ({name})",
                        node.get()
                    );
                }
            }
        }
        MasterEvent::IdentityMismatch {
            node,
            object,
            expected,
            found,
        } => {
            e.severity = Event::SEVERITY_WARNING;
            let _ = write!(
                Cut(&mut e.reason),
                "drive {}: {} is 0x{found:X}, the configuration expects 0x{expected:X} (identity_check = \"warn\": going on)",
                node.get(),
                object.name()
            );
        }
        MasterEvent::EmcyWarning { node, emcy, count } => {
            // No stop: the drive still runs (`EmcySeverity`); code 0, not a fault bit.
            e.severity = Event::SEVERITY_WARNING;
            let _ = write!(
                Cut(&mut e.reason),
                "drive {}: EMCY warning 0x{:04X} register 0x{:02X} ({}), {count} so far: no stop",
                node.get(),
                emcy.error_code,
                emcy.error_register.0,
                emcy.text()
            );
        }
        MasterEvent::ErrorHistory { node, history } => {
            e.severity = Event::SEVERITY_WARNING;
            e.code = WholebodyStatus::FAULT_DRIVE_EMCY;
            let _ = write!(
                Cut(&mut e.reason),
                "drive {}: error history 0x1003: {} recorded, newest first:",
                node.get(),
                history.count
            );
            for c in history.codes() {
                let _ = write!(Cut(&mut e.reason), " 0x{c:04X}");
            }
            match history.outcome {
                HistoryOutcome::Complete => {}
                o => {
                    let _ = write!(Cut(&mut e.reason), " ({o:?})");
                }
            }
        }
        MasterEvent::PowerBits {
            node,
            voltage_enabled,
            remote,
        } => {
            if !(*voltage_enabled && *remote) {
                e.severity = Event::SEVERITY_WARNING;
            }
            let _ = write!(
                Cut(&mut e.reason),
                "drive {}: {}, {}",
                node.get(),
                if *voltage_enabled {
                    "voltage enabled (statusword bit 4)"
                } else {
                    "no voltage (statusword bit 4 clear: motor power off, e-stop?)"
                },
                if *remote {
                    "remote (bit 9)"
                } else {
                    "not remote (bit 9 clear: local mode, the bus cannot command it)"
                }
            );
        }
        MasterEvent::FaultResetRetry {
            node,
            attempt,
            next_in_ms,
            voltage_enabled,
        } => {
            e.severity = Event::SEVERITY_WARNING;
            e.code = WholebodyStatus::FAULT_DRIVE_STATE;
            let _ = write!(
                Cut(&mut e.reason),
                "drive {}: still in fault, fault reset attempt {attempt} (next in {:.1} s){}",
                node.get(),
                *next_in_ms as f64 * 1e-3,
                if *voltage_enabled {
                    ""
                } else {
                    ": no voltage (sw bit 4 clear: motor power off?)"
                }
            );
        }
    }
    e
}

/// Send `frames`; a send refused because the interface is down or gone marks `link_down`, a
/// send that succeeds clears it (the interface is up again).
fn send_all<B: BaseBus>(
    bus: &mut B,
    frames: MasterOut,
    stats: &mut LoopStats,
    link_down: &mut Option<bool>,
) {
    for f in &frames {
        match bus.send(f) {
            Ok(()) => {
                stats.can_frames_sent += 1;
                stats.can_bits += frame_bits(f.data().len());
                *link_down = None;
            }
            Err(LinkError::CanLinkDown { gone }) => {
                stats.can_send_failed += 1;
                *link_down = Some(gone);
            }
            Err(_) => stats.can_send_failed += 1,
        }
    }
}

/// Worst-case bits of a data frame of `len` bytes on the wire (stuffing included).
fn frame_bits(len: usize) -> u64 {
    protocol::can::busload::frame_bits_worst_case(len.min(8) as u8) as u64
}

#[cfg(test)]
mod tests {
    use super::throttled;

    #[test]
    fn ns_histogram_quantiles_are_bin_edges_and_the_tail_keeps_its_maximum() {
        use super::NsHistogram;
        use std::time::Duration;
        let mut h = NsHistogram::default();
        assert_eq!(h.quantile_ns(0.5), 0);
        for ns in [50, 150, 250, 350] {
            h.record(Duration::from_nanos(ns));
        }
        // Upper edges of the 100 ns bins: 50 -> 100, 150 -> 200 ...
        assert_eq!(h.quantile_ns(0.5), 200);
        assert_eq!(h.quantile_ns(0.75), 300);
        assert_eq!(h.quantile_ns(1.0), 350);
        // Beyond the last bin (100 us): counted in it, the maximum exact.
        h.record(Duration::from_millis(5));
        assert_eq!(h.count(), 5);
        assert_eq!(h.max_ns(), 5_000_000);
        assert_eq!(h.quantile_ns(1.0), 5_000_000);
        assert_eq!(h.quantile_ns(0.8), 400);
    }

    #[test]
    fn a_counter_is_reported_at_once_then_once_a_second() {
        let mut reported = 0;
        assert_eq!(throttled(7, 0, &mut reported), None, "nothing counted");
        assert_eq!(
            throttled(7, 3, &mut reported),
            Some(3),
            "first increase: at once"
        );
        assert_eq!(
            throttled(8, 5, &mut reported),
            None,
            "then not before the second"
        );
        assert_eq!(
            throttled(1000, 9, &mut reported),
            Some(6),
            "the totals since the last report"
        );
        assert_eq!(
            throttled(2000, 9, &mut reported),
            None,
            "no increase, no report"
        );
        assert_eq!(reported, 9);
    }
}
