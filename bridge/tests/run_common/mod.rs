//! In-memory fakes for `moca run`'s loop: a fake clock, a fake arm (a status every simulated
//! millisecond, commands recorded), and a fake CAN bus carrying the sim's virtual CiA 402 drives
//! (`sim::drive::Drive`, the same ones moca-sim runs), so the loop boots, configures and enables
//! real drive logic without sockets.
#![allow(dead_code)]

use std::cell::Cell;
use std::collections::VecDeque;
use std::rc::Rc;
use std::time::Duration;

use moca_config::{Config, Mode};
use moca_core::can_errors::ErrorFrame;
use moca_core::canopen_master::CanopenMaster;
use moca_core::mission::Gripper;
use moca_core::safety::NoPin;
use moca_core::tick::{ArmState, Core};
use moca_core::units::DriveUnits;
use moca_runtime::run::{
    ArmLink, BaseBus, BusRx, Clock, Inbox, LinkCounters, LinkError, RunLoop, RunOptions,
};
use moca_runtime::telemetry::{channel, TelemetryConsumer};
use protocol::can::message::RawFrame;
use protocol::can::NodeId;
use protocol::lcm::moca::{Event, WholebodyStatus};
use sim::drive::{Drive, DriveConfig};

/// The Panda's "ready" pose.
pub const Q_READY: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];

thread_local! {
    /// While set, the counting allocator (run_alloc.rs) ignores this thread's allocations:
    /// the fakes' own work is not the loop's.
    pub static IN_FAKE: Cell<bool> = const { Cell::new(false) };
}

fn fake<R>(f: impl FnOnce() -> R) -> R {
    IN_FAKE.with(|c| c.set(true));
    let r = f();
    IN_FAKE.with(|c| c.set(false));
    r
}

/// Simulated time shared by the fakes and the loop.
#[derive(Clone, Default)]
pub struct FakeClock(pub Rc<Cell<u64>>);

impl FakeClock {
    pub fn advance(&self, us: u64) {
        self.0.set(self.0.get() + us);
    }
}

impl Clock for FakeClock {
    fn now_us(&self) -> u64 {
        self.0.get()
    }
    fn wall_us(&self) -> i64 {
        1_700_000_000_000_000 + self.0.get() as i64
    }
}

/// One torque command as sent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sent {
    pub at_us: u64,
    pub utime: i64,
    pub tau: [f64; 7],
}

/// A fake arm: a status every millisecond (none while `silent`), commands recorded.
pub struct FakeArm {
    pub clock: FakeClock,
    pub silent: bool,
    pub q: [f64; 7],
    pub sent: Vec<Sent>,
    pub record: bool,
    pub commands_sent: u64,
    pub gripper: Vec<Gripper>,
    /// Put into the inbox with the next status.
    pub pending: Inbox,
}

impl FakeArm {
    pub fn new(clock: FakeClock) -> FakeArm {
        FakeArm {
            clock,
            silent: false,
            q: Q_READY,
            sent: Vec::with_capacity(200_000),
            record: true,
            commands_sent: 0,
            gripper: Vec::new(),
            pending: Inbox::default(),
        }
    }
}

impl ArmLink for FakeArm {
    fn wait(&mut self, timeout: Duration, inbox: &mut Inbox) -> Result<bool, LinkError> {
        if self.silent {
            self.clock.advance(timeout.as_micros() as u64);
        } else {
            self.clock.advance(1000);
            inbox.status = Some(ArmState {
                q: self.q,
                dq: [0.0; 7],
                tau_ext: [0.0; 7],
                accepts_torque: true,
                robot_mode: 2,
                utime: self.clock.wall_us(),
                robot_utime: self.clock.now_us() as i64,
            });
        }
        let p = core::mem::take(&mut self.pending);
        for c in p.commands {
            let _ = inbox.commands.push(c);
        }
        inbox.stop |= p.stop;
        if p.resume.is_some() {
            inbox.resume = p.resume;
        }
        Ok(inbox.status.is_some())
    }
    fn send_torque(&mut self, utime: i64, tau: &[f64; 7]) -> Result<(), LinkError> {
        self.commands_sent += 1;
        if self.record {
            let at_us = self.clock.now_us();
            fake(|| {
                self.sent.push(Sent {
                    at_us,
                    utime,
                    tau: *tau,
                })
            });
        }
        Ok(())
    }
    fn send_gripper(&mut self, _utime: i64, g: Gripper) -> Result<(), LinkError> {
        fake(|| self.gripper.push(g));
        Ok(())
    }
    fn counters(&self) -> LinkCounters {
        LinkCounters::default()
    }
}

/// One frame on the fake bus, with its time.
#[derive(Debug, Clone, Copy)]
pub struct Traced {
    pub at_us: u64,
    pub frame: RawFrame,
}

/// The sim's virtual drives on an in-memory bus.
pub struct FakeBus {
    pub clock: FakeClock,
    pub drives: Vec<Drive>,
    rx: VecDeque<BusRx>,
    last_tick_us: Option<u64>,
    /// Frames the loop sent (a candump of the master's side).
    pub trace: Vec<Traced>,
    pub record: bool,
    /// An error frame to deliver on the next read (class bits, data).
    pub inject_error: Option<ErrorFrame>,
    /// The interface is down (`Some(false)`) or gone (`Some(true)`): the first read after it
    /// went down fails as SocketCAN's does (the socket's pending ENETDOWN), every send fails,
    /// and nothing passes between the loop and the drives.
    pub link_down: Option<bool>,
    down_read_reported: bool,
    /// Frames the loop received (the drives' side), while `record`.
    pub rx_trace: Vec<Traced>,
    /// The kernel's receive drop count this bus reports (`None`: it cannot tell).
    pub rx_dropped: Option<u64>,
}

impl FakeBus {
    pub fn new(clock: FakeClock, nodes: [u8; 4]) -> FakeBus {
        Self::with_units(clock, nodes, 4096, 24.0)
    }
    /// Drives with this encoder resolution (counts per motor turn) and gear ratio.
    pub fn with_units(clock: FakeClock, nodes: [u8; 4], counts_per_rev: u32, gear: f64) -> FakeBus {
        let drives = nodes
            .iter()
            .map(|&n| {
                let mut c = DriveConfig::new(NodeId::new(n).unwrap());
                c.counts_per_rev = counts_per_rev;
                c.gear_ratio = gear;
                Drive::new(c)
            })
            .collect();
        FakeBus {
            clock,
            drives,
            rx: VecDeque::with_capacity(4096),
            last_tick_us: None,
            trace: Vec::with_capacity(400_000),
            record: true,
            inject_error: None,
            link_down: None,
            down_read_reported: false,
            rx_trace: Vec::with_capacity(400_000),
            rx_dropped: None,
        }
    }
    /// Deliver `rx` on a coming read (after what is already waiting).
    pub fn inject(&mut self, rx: BusRx) {
        self.rx.push_back(rx);
    }
    pub fn drive(&mut self, node: u8) -> &mut Drive {
        self.drives
            .iter_mut()
            .find(|d| d.node().get() == node)
            .unwrap()
    }
    fn advance(&mut self) {
        let now = self.clock.now_us();
        if self.last_tick_us == Some(now) {
            return;
        }
        let dt = self
            .last_tick_us
            .map_or(1e-3, |l| (now.saturating_sub(l)) as f64 * 1e-6);
        self.last_tick_us = Some(now);
        for d in &mut self.drives {
            for f in d.tick(Duration::from_micros(now), dt) {
                self.rx.push_back(BusRx::Frame(f));
            }
        }
    }
}

impl BaseBus for FakeBus {
    fn rx_dropped(&self) -> Option<u64> {
        self.rx_dropped
    }
    fn recv(&mut self) -> Result<Option<BusRx>, LinkError> {
        fake(|| {
            if let Some(c) = self.inject_error.take() {
                return Ok(Some(BusRx::Error(c)));
            }
            if let Some(gone) = self.link_down {
                // The drives run on, unheard.
                self.advance();
                self.rx.clear();
                if !self.down_read_reported {
                    self.down_read_reported = true;
                    return Err(LinkError::CanLinkDown { gone });
                }
                return Ok(None);
            }
            self.down_read_reported = false;
            self.advance();
            let rx = self.rx.pop_front();
            if let (true, Some(BusRx::Frame(f))) = (self.record, rx) {
                self.rx_trace.push(Traced {
                    at_us: self.clock.now_us(),
                    frame: f,
                });
            }
            Ok(rx)
        })
    }
    fn send(&mut self, frame: &RawFrame) -> Result<(), LinkError> {
        fake(|| {
            if let Some(gone) = self.link_down {
                return Err(LinkError::CanLinkDown { gone });
            }
            let now = self.clock.now_us();
            if self.record {
                self.trace.push(Traced {
                    at_us: now,
                    frame: *frame,
                });
            }
            for d in &mut self.drives {
                for f in d.on_frame(frame.id, frame.data(), Duration::from_micros(now)) {
                    self.rx.push_back(BusRx::Frame(f));
                }
            }
            Ok(())
        })
    }
}

pub type TestLoop = RunLoop<FakeArm, FakeBus, FakeClock, NoPin, NoPin>;

/// The sim configuration (config/moca-sim.toml) as shipped.
pub fn sim_config() -> Config {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/moca-sim.toml");
    Config::load(&p).unwrap()
}

/// A loop over the fakes; `mission`: the shipped door mission, else live commands only.
pub fn make_loop(
    mission: bool,
    opts: RunOptions,
) -> (
    TestLoop,
    TelemetryConsumer<Event>,
    TelemetryConsumer<WholebodyStatus>,
) {
    make_loop_with(&sim_config(), mission, opts)
}

/// A loop over the fakes for configuration `cfg` (its node-ids, base rate and drive units; the
/// fake drives get its encoder resolution and gear ratio).
pub fn make_loop_with(
    cfg: &Config,
    mission: bool,
    opts: RunOptions,
) -> (
    TestLoop,
    TelemetryConsumer<Event>,
    TelemetryConsumer<WholebodyStatus>,
) {
    let model = cfg.load_model().unwrap();
    let mut cc = cfg.controller_config(moca_config::Mode::default());
    cc.initial_mode = Mode::Locomotion;
    let m = if mission {
        Some(moca_config::mission::from_file(cfg.mission.file.as_ref().unwrap()).unwrap())
    } else {
        None
    };
    let core = Core::new(&cfg.core_params(), model, cc, m, NoPin, NoPin, [0.0; 3]).unwrap();
    let clock = FakeClock::default();
    let arm = FakeArm::new(clock.clone());
    let nodes = cfg.base.node_ids.as_array();
    let bus = FakeBus::with_units(
        clock.clone(),
        nodes,
        cfg.base.encoder_counts_per_rev,
        cfg.base.gear_ratio,
    );
    let master = CanopenMaster::new(cfg.master_config().unwrap());
    let (etx, erx) = channel::<Event>();
    let (ttx, trx) = channel::<WholebodyStatus>();
    let lp = RunLoop::new(
        core,
        arm,
        Some((bus, master)),
        clock,
        DriveUnits::new(&cfg.unit_params()),
        nodes,
        opts,
    )
    .with_can_bitrate(cfg.can.bitrate)
    .with_can_interface(&cfg.can.interface)
    .with_events(etx)
    .with_telemetry(ttx);
    (lp, erx, trx)
}

/// Step until running (panics after 10 s of simulated time).
pub fn until_running(lp: &mut TestLoop, telemetry: &mut TelemetryConsumer<WholebodyStatus>) {
    lp.begin();
    for _ in 0..10_000 {
        assert!(
            lp.step().is_none(),
            "exited while starting: {:?}",
            lp.stage()
        );
        while telemetry.pop().is_some() {}
        if *lp.stage() == moca_runtime::run::Stage::Running {
            return;
        }
    }
    panic!(
        "not running after 10 s: {:?} {:#?}",
        lp.stage(),
        lp.master().map(|m| m.drives())
    );
}

/// Drain events into strings.
pub fn events(rx: &mut TelemetryConsumer<Event>) -> Vec<(i8, String)> {
    let mut v = Vec::new();
    while let Some(e) = rx.pop() {
        v.push((e.severity, e.reason.as_str().to_string()));
    }
    v
}

/// Step `n` ticks of `lp`; every telemetry sample on the way (each tick must keep running).
pub fn steps(
    lp: &mut TestLoop,
    tel: &mut TelemetryConsumer<WholebodyStatus>,
    n: usize,
) -> Vec<WholebodyStatus> {
    let mut v = Vec::new();
    for _ in 0..n {
        assert!(lp.step().is_none(), "{:?}", lp.stage());
        while let Some(s) = tel.pop() {
            v.push(s);
        }
    }
    v
}
