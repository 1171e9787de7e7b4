//! The loop that ties the [`World`], the fake Panda on LCM ([`PandaLcm`]), the virtual base on
//! SocketCAN ([`CanEndpoint`]), the ground truth and a clock together.
//!
//! One tick (dt, normally 1 ms):
//! 1. wait: `realtime` sleeps to the next absolute 1 kHz deadline; `lockstep` waits until the
//!    bridge's command answering the last status has arrived: a command received after that
//!    status was published whose `utime` is >= the status' `utime` or >= the true wall clock when
//!    it was published (the bridge stamps its commands with its wall clock after it read the
//!    status, or copies the status' utime; either passes, also with a `--clock-offset-ms` of the
//!    fake driver's clock, which shifts the status' utime but not the bridge's clock). Status
//!    utimes stay wall-clock based so the bridge's staleness checks pass. If none arrives within
//!    the lockstep timeout the tick runs as a missed one (the driver applies its held command if
//!    it has not expired meanwhile, else its damping; success rate down), and the timeout is
//!    counted and logged, so the sim never hangs. While the fake driver is down (it exited and
//!    publishes no status, so there is nothing to answer) lockstep ticks at the wall-clock rate,
//!    so that the drives, their heartbeats and the ground truth keep going;
//! 2. every LCM message waiting is handled; the newest arm command goes to the fake
//!    drake-franka-driver ([`crate::panda_driver`]), which applies it, or its held command, or
//!    its damping, or throws (a wrong command; a reflex of the arm after the step, see 5): then
//!    the state is logged, the arm recovered (kIdle, still) and the driver exits: no more
//!    PANDA_STATUS until its supervisor restarts it (`--restart-after-s`); gripper commands
//!    grasp or release;
//! 3. fault injections that are due (sim time) are applied to the drives;
//! 4. the drives take their CAN frames and advance (their velocity loop, lag and acceleration
//!    limits, and the CiA 402 state machine: a wheel turns only in operation enabled); their
//!    wheel speeds (times the mounting direction, +1 / -1) drive the world's wheels;
//! 5. the world steps; its wheel encoders are fed back into the drives ([`feed_encoders`]), so the
//!    next SYNC's TPDOs and SDO reads of 0x606C / 0x6064 report them; a reflex of the arm in the
//!    step (joint limits, the torque checks, a non-finite torque, the driver's collision
//!    thresholds) is the driver's exception (its last status stays the one before the reflex, as
//!    libfranka throws before the next callback); the status (while the driver runs; and every
//!    N-th tick the ground truth) is published.
//!
//! The wall clock is the same in both clock modes: `SystemTime` in microseconds since the Unix
//! epoch ([`wall_utime`]), shifted by the fake driver's `--clock-offset-ms`; it stamps the
//! statuses and is what commands expire against, as on the real driver. In lockstep the sim's
//! time runs at the bridge's pace, not the wall clock's, but a command is judged when the tick
//! that takes it runs, right after it arrived: a bridge that answers promptly is in time, one
//! whose answer took longer than `--expire-sec` (by the wall clock) is not, and a held command
//! is applied on a tick that timed out only if the lockstep wait was shorter than the expiry
//! (with the default 500 ms timeout and 0.1 s expiry: never, the driver damps).
//!
//! The success rate (drake-franka-driver passes on libfranka's): commands received in time over
//! status messages sent, judged per status when the next tick takes its command
//! ([`AnswerStats`]). A status the sim itself left the bridge no time to answer (the next tick
//! ran less than half a period after it: a catch-up after a stall of the sim) is counted as the
//! sim's, not the bridge's, and is left out of the world's `control_command_success_rate`
//! ([`World::step_missed_by_sim`]); the clock's missed deadlines are the sim's missed ticks.
//!
//! Without a base (`--no-base` / `--can none`) the wheels are commanded to zero: the base stays
//! where the scenario puts it.
//!
//! With a base, the drives' own velocity loop is the wheels' lag and acceleration limit (the
//! scenario's `base.wheels.time_constant` and `accel_limit` configure the drives, and the world's
//! wheels follow the drives' speed without a second lag); the world adds the scenario's velocity
//! ripple and slip.
//!
//! What is "true" and what is "measured":
//! - true (ground truth, LCM ground-truth channel only): the base pose and velocity, moved by the
//!   wheels' ground speeds, which carry the velocity ripple *and* the slip;
//! - measured (what the bridge reads over CAN): 0x606C / 0x6064 of each drive are the world's
//!   wheel encoders ([`World::wheel_velocities`], [`World::encoder_counts`], quantized by the
//!   scenario's `counts_per_rev`), which carry the ripple but not the slip: slip is seen only by
//!   the ground, so odometry from the encoders drifts from the ground truth as on the robot;
//! - commanded (neither): the drives' own velocity loop ([`Drive::wheel_velocity`]), which the
//!   world's wheels follow before ripple and slip.

use std::fmt;
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use protocol::can::NodeId;

use crate::can_endpoint::{CanEndpoint, EndpointError, EndpointStats};
use crate::clock::{wall_utime, ClockStats, RealtimeClock};
use crate::drive::{Drive, DriveConfig, DriveIdentity};
use crate::ground_truth::GroundTruthPublisher;
use crate::panda_driver::{DriverException, DriverTick};
use crate::panda_lcm::{
    Answer, AnswerStats, CommandVerdict, PandaConfig, PandaError, PandaLcm, PandaStats,
};
use crate::scenario::Scenario;
use crate::world::{ArmCommand, CommandArrival, PerWheel, RobotMode, StepError, World, N_WHEELS};

/// How the sim keeps time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClockMode {
    /// 1 kHz by the wall clock; a wake-up later than `late_threshold` counts as late.
    Realtime {
        /// Lateness that makes a tick late.
        late_threshold: Duration,
    },
    /// One tick per answered status; `timeout` bounds each wait.
    Lockstep {
        /// Longest wait for the command of one tick.
        timeout: Duration,
    },
}

/// What to inject into a drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    /// A drive fault with this EMCY error code (fault reaction, then fault).
    DriveFault(u16),
    /// The heartbeat stops.
    HeartbeatStop,
    /// The heartbeat resumes.
    HeartbeatResume,
    /// The drive neither receives nor sends.
    BusSilence,
    /// Bus silence ends.
    BusSilenceEnd,
    /// The drive reboots (a brown-out: power lost and back): boot-up message, defaults.
    Reboot,
    /// An EMCY warning with this error code, the drive's state unchanged.
    Warning(u16),
    /// The motor power off (an e-stop cut it): statusword bit 4 clear, under-voltage fault.
    PowerOff,
    /// The motor power back.
    PowerOn,
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FaultKind::DriveFault(c) => write!(f, "drive fault 0x{c:04X}"),
            FaultKind::HeartbeatStop => write!(f, "heartbeat stop"),
            FaultKind::HeartbeatResume => write!(f, "heartbeat resume"),
            FaultKind::BusSilence => write!(f, "bus silence"),
            FaultKind::BusSilenceEnd => write!(f, "end of bus silence"),
            FaultKind::Reboot => write!(f, "reboot (brown-out)"),
            FaultKind::Warning(c) => write!(f, "EMCY warning 0x{c:04X}"),
            FaultKind::PowerOff => write!(f, "motor power off"),
            FaultKind::PowerOn => write!(f, "motor power on"),
        }
    }
}

/// A fault injection: `kind` on drive `node` (all drives if `None`) at sim time `at` (s).
///
/// Text form (the `--inject` flag): `KIND:NODE@SECONDS`, NODE a node-id or `all`, KIND one of
/// `fault` (optionally `fault=0x2310`, default 0x2310 over-current), `warning` (optionally
/// `warning=0x8110`, default 0x8120 CAN error passive), `power-off`, `power-on`,
/// `heartbeat-stop`, `heartbeat-resume`, `silence`, `silence-end`, `reboot`. Example:
/// `fault=0x7300:2@1.5`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultSpec {
    /// What.
    pub kind: FaultKind,
    /// Which drive (`None`: all).
    pub node: Option<NodeId>,
    /// When (sim time, s).
    pub at: f64,
}

/// Why a fault specification does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("fault injection '{text}': {reason} (form: KIND:NODE@SECONDS, KIND fault[=CODE] | warning[=CODE] | power-off | power-on | heartbeat-stop | heartbeat-resume | silence | silence-end | reboot, NODE 1-127 or all)")]
pub struct FaultSpecError {
    /// The text given.
    pub text: String,
    /// What is wrong.
    pub reason: String,
}

impl FromStr for FaultSpec {
    type Err = FaultSpecError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = |reason: String| FaultSpecError {
            text: s.into(),
            reason,
        };
        let (what, at) = s
            .split_once('@')
            .ok_or_else(|| err("no '@SECONDS'".into()))?;
        let at: f64 = at
            .trim()
            .parse()
            .map_err(|_| err(format!("'{at}' is not a number of seconds")))?;
        if !(at.is_finite() && at >= 0.0) {
            return Err(err(format!("time {at} must be finite and >= 0")));
        }
        let (kind, node) = what
            .split_once(':')
            .ok_or_else(|| err("no ':NODE'".into()))?;
        let node = match node.trim() {
            "all" => None,
            n => {
                let v: u8 = n
                    .parse()
                    .map_err(|_| err(format!("node '{n}' is not a number")))?;
                Some(NodeId::new(v).map_err(|_| err(format!("node-id {v} is not in 1-127")))?)
            }
        };
        let (kname, code) = match kind.split_once('=') {
            Some((k, c)) => (k, Some(c)),
            None => (kind, None),
        };
        let parse_code = |c: Option<&str>, default: u16| -> Result<u16, FaultSpecError> {
            match c {
                None => Ok(default),
                Some(c) => {
                    let c = c.trim();
                    let r = match c.strip_prefix("0x").or_else(|| c.strip_prefix("0X")) {
                        Some(h) => u16::from_str_radix(h, 16),
                        None => c.parse(),
                    };
                    r.map_err(|_| err(format!("error code '{c}' is not a u16")))
                }
            }
        };
        let kind = match (kname.trim(), code) {
            ("fault", c) => FaultKind::DriveFault(parse_code(c, 0x2310)?),
            ("warning", c) => FaultKind::Warning(parse_code(c, 0x8120)?),
            ("power-off", None) => FaultKind::PowerOff,
            ("power-on", None) => FaultKind::PowerOn,
            ("heartbeat-stop", None) => FaultKind::HeartbeatStop,
            ("heartbeat-resume", None) => FaultKind::HeartbeatResume,
            ("silence", None) => FaultKind::BusSilence,
            ("silence-end", None) => FaultKind::BusSilenceEnd,
            ("reboot", None) => FaultKind::Reboot,
            (k, Some(_)) if k != "fault" && k != "warning" => {
                return Err(err(format!("'{k}' takes no =CODE")))
            }
            (k, _) => return Err(err(format!("unknown kind '{k}'"))),
        };
        Ok(FaultSpec { kind, node, at })
    }
}

/// The scenario's drive injections (`[[drives.inject]]`) as fault specifications (validated
/// when the scenario was read).
pub fn scenario_injections(scenario: &Scenario) -> Vec<FaultSpec> {
    use moca_scenario::InjectKind as K;
    scenario
        .drives
        .inject
        .iter()
        .map(|j| FaultSpec {
            kind: match j.kind {
                K::Fault => FaultKind::DriveFault(j.code.unwrap_or(0x2310)),
                K::Warning => FaultKind::Warning(j.code.unwrap_or(0x8120)),
                K::PowerOff => FaultKind::PowerOff,
                K::PowerOn => FaultKind::PowerOn,
                K::HeartbeatStop => FaultKind::HeartbeatStop,
                K::HeartbeatResume => FaultKind::HeartbeatResume,
                K::Silence => FaultKind::BusSilence,
                K::SilenceEnd => FaultKind::BusSilenceEnd,
                K::Reboot => FaultKind::Reboot,
            },
            node: j.node.and_then(|n| NodeId::new(n).ok()),
            at: j.at,
        })
        .collect()
}

/// The virtual base's configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseConfig {
    /// SocketCAN interface.
    pub iface: String,
    /// Node-ids, front left, front right, rear left, rear right (default 1-4).
    pub nodes: PerWheel<NodeId>,
    /// +1 or -1 per wheel: -1 where a drive is mounted mirrored (default 1, -1, 1, -1, as the
    /// bridge's `base.wheel_direction`): wheel rad/s = direction x drive velocity.
    pub wheel_direction: PerWheel<f64>,
    /// Producer heartbeat time of the drives after boot (ms, 0 = off until a master sets 0x1017).
    pub heartbeat_ms: u16,
}

impl BaseConfig {
    /// Defaults on `iface`.
    pub fn new(iface: &str) -> BaseConfig {
        let n = |i| NodeId::new(i).expect("1-4 are node-ids");
        BaseConfig {
            iface: iface.into(),
            nodes: [n(1), n(2), n(3), n(4)],
            wheel_direction: [1.0, -1.0, 1.0, -1.0],
            heartbeat_ms: 0,
        }
    }
}

/// Everything the runner needs besides the world.
#[derive(Debug, Clone, PartialEq)]
pub struct RunConfig {
    /// liblcm provider URL.
    pub lcm_url: String,
    /// The fake arm's channels and its driver's flags.
    pub panda: PandaConfig,
    /// Ground-truth channel.
    pub truth_channel: String,
    /// Ground truth every this many ticks (10: 100 Hz at 1 kHz; 0: off).
    pub truth_divider: u32,
    /// The clock.
    pub clock: ClockMode,
    /// Tick (s), default 0.001.
    pub dt: f64,
    /// Stop after this much sim time (s).
    pub duration: Option<f64>,
    /// The base on CAN (`None`: no base, wheels still).
    pub base: Option<BaseConfig>,
    /// Fault injections.
    pub faults: Vec<FaultSpec>,
}

impl RunConfig {
    /// Defaults: realtime clock, 1 kHz, ground truth at 100 Hz, no base.
    pub fn new(lcm_url: &str) -> RunConfig {
        RunConfig {
            lcm_url: lcm_url.into(),
            panda: PandaConfig::default(),
            truth_channel: crate::ground_truth::CHANNEL.into(),
            truth_divider: 10,
            clock: ClockMode::Realtime {
                late_threshold: RealtimeClock::DEFAULT_LATE_THRESHOLD,
            },
            dt: 0.001,
            duration: None,
            base: None,
            faults: Vec::new(),
        }
    }
}

/// Why the runner could not start or go on.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The LCM side.
    #[error(transparent)]
    Lcm(#[from] PandaError),
    /// The CAN side.
    #[error(transparent)]
    Can(#[from] EndpointError),
    /// The ground-truth channel name.
    #[error("ground-truth channel: {0}")]
    Truth(moca_lcm::Error),
    /// The world refused a step.
    #[error(transparent)]
    Step(#[from] StepError),
    /// A fault injection names a node that is not one of the drives.
    #[error(
        "fault injection at {at} s names node {node}, which is not one of the drives {nodes:?}"
    )]
    UnknownNode {
        /// The node.
        node: u8,
        /// When.
        at: f64,
        /// The drives' node-ids.
        nodes: Vec<u8>,
    },
    /// A fault injection needs the base.
    #[error(
        "fault injections need the base on CAN (they are given, but the sim runs without a base)"
    )]
    FaultsWithoutBase,
    /// dt is not a positive finite number.
    #[error("tick dt = {0} s is not a positive finite number")]
    BadDt(f64),
}

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunReport {
    /// Ticks stepped.
    pub ticks: u64,
    /// Sim time at the end (s).
    pub sim_time: f64,
    /// Wall time of the loop.
    pub wall: Duration,
    /// Realtime clock counters (zero in lockstep).
    pub clock: ClockStats,
    /// Lockstep waits that timed out.
    pub lockstep_timeouts: u64,
    /// Realtime: stalls of the sim, ticks waking 5 ms or more late (not counting the catch-up
    /// ticks after one).
    pub stalls: u64,
    /// The fake arm's counters.
    pub panda: PandaStats,
    /// The answers to the statuses: the bridge's success rate and the sim's own misses.
    pub answers: AnswerStats,
    /// The CAN endpoint's counters (zero without a base).
    pub can: EndpointStats,
    /// Ground-truth messages published.
    pub truth_published: u64,
    /// Times the arm went into reflex.
    pub reflexes: u64,
    /// Fault injections applied.
    pub faults_applied: u64,
    /// Longest tick computation (wake-up or command to status published).
    pub compute_max: Duration,
    /// Sum of the tick computations (for the mean).
    pub compute_total: Duration,
}

impl RunReport {
    /// Ticks per wall second.
    pub fn ticks_per_second(&self) -> f64 {
        self.ticks as f64 / self.wall.as_secs_f64().max(1e-9)
    }
}

impl fmt::Display for RunReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let p = &self.panda;
        let c = &self.clock;
        let mean_late_us = if c.ticks > 0 {
            c.total_lateness.as_secs_f64() * 1e6 / c.ticks as f64
        } else {
            0.0
        };
        writeln!(
            f,
            "moca-sim: {} ticks, sim time {:.3} s, wall {:.3} s, {:.0} ticks/s",
            self.ticks,
            self.sim_time,
            self.wall.as_secs_f64(),
            self.ticks_per_second()
        )?;
        writeln!(
            f,
            "moca-sim: clock: late ticks {} (> threshold), overruns {}, skipped {}, max lateness {} us, mean {:.1} us; lockstep timeouts {}; tick compute max {} us, mean {:.1} us",
            c.late_ticks,
            c.overruns,
            c.skipped,
            c.max_lateness.as_micros(),
            mean_late_us,
            self.lockstep_timeouts,
            self.compute_max.as_micros(),
            self.compute_total.as_secs_f64() * 1e6 / self.ticks.max(1) as f64
        )?;
        writeln!(
            f,
            "moca-sim: arm: status {} (publish errors {}), commands received {} applied {} missing {} expired {} mode errors {} decode errors {} superseded {}, reflexes {}; driver: held-command ticks {} damping ticks {} exits {} restarts {} commands lost while down {}",
            p.status_published,
            p.publish_errors,
            p.commands_received,
            p.commands_applied,
            p.commands_missing,
            p.commands_expired,
            p.mode_errors,
            p.decode_errors,
            p.commands_superseded,
            self.reflexes,
            p.commands_held,
            p.damping_ticks,
            p.driver_exits,
            p.driver_restarts,
            p.commands_lost
        )?;
        let a = &self.answers;
        writeln!(
            f,
            "moca-sim: success rate {:.4}: {} of {} statuses answered in time (the bridge missed {}; shortest window it had {} us); sim's own misses: {} missed deadlines (overruns {}, skipped {}), {} statuses cut short by the sim (raw rate {:.4} of all {})",
            a.success_rate(),
            a.in_time,
            a.in_time + a.missed,
            a.missed,
            a.min_fair_window_us.map_or("-".to_string(), |w| w.to_string()),
            c.missed_deadlines(),
            c.overruns,
            c.skipped,
            a.cut_by_sim,
            a.raw_success_rate(),
            a.judged
        )?;
        writeln!(
            f,
            "moca-sim: summary ticks={} statuses={} before_first_command={} judged={} in_time={} bridge_missed={} cut_by_sim={} success_rate={:.6} raw_success_rate={:.6} missed_deadlines={} overruns={} skipped={} late_ticks={} stalls={} max_lateness_us={} sim_time_s={:.3} wall_s={:.3} expired={} held_ticks={} damping_ticks={} driver_exits={} driver_restarts={}",
            self.ticks,
            p.status_published,
            a.before_first_command,
            a.judged,
            a.in_time,
            a.missed,
            a.cut_by_sim,
            a.success_rate(),
            a.raw_success_rate(),
            c.missed_deadlines(),
            c.overruns,
            c.skipped,
            c.late_ticks,
            self.stalls,
            c.max_lateness.as_micros(),
            self.sim_time,
            self.wall.as_secs_f64(),
            p.commands_expired,
            p.commands_held,
            p.damping_ticks,
            p.driver_exits,
            p.driver_restarts
        )?;
        write!(
            f,
            "moca-sim: gripper commands {} grasps {} failures {}; ground truth {}; CAN rx {} tx {} dropped {}; faults applied {}",
            p.gripper_commands,
            p.grasps,
            p.gripper_failures,
            self.truth_published,
            self.can.rx,
            self.can.tx,
            self.can.tx_dropped,
            self.faults_applied
        )
    }
}

struct BaseLink {
    ep: CanEndpoint,
    direction: PerWheel<f64>,
}

impl BaseLink {
    /// The drives take their frames and advance; returns the wheel speeds (rad/s) they realise.
    fn step(&mut self, now: Duration, dt: f64) -> Result<PerWheel<f64>, EndpointError> {
        self.ep.step(now, dt)?;
        Ok(wheel_commands(self.ep.drives(), &self.direction))
    }
}

/// The world's wheel commands (rad/s, FL FR RL RR) from the drives' velocity loops:
/// `direction[i] x` drive `i`'s [`Drive::wheel_velocity`]. Wheels without a drive get 0.
pub fn wheel_commands(drives: &[Drive], direction: &PerWheel<f64>) -> PerWheel<f64> {
    let mut w = [0.0; N_WHEELS];
    for (i, d) in drives.iter().enumerate().take(N_WHEELS) {
        w[i] = direction[i] * d.wheel_velocity();
    }
    w
}

/// One wheel's encoder in a drive's units: (0x606C counts/s, 0x6064 counts) from the world's
/// wheel speed `wheel_velocity` (rad/s, with ripple) and encoder count `encoder_count` (counts
/// of `world_counts_per_rev` per wheel revolution, already quantized by the world). The drive
/// counts the other way where it is mounted mirrored (`direction` < 0). When the drive's counts
/// per wheel revolution (`counts_per_rev x gear_ratio`) equal the world's, as
/// [`drive_configs`] makes them, the world's count is passed on as it is (wrapping in i32);
/// otherwise it is rescaled and floored.
pub fn drive_feedback(
    cfg: &DriveConfig,
    direction: f64,
    wheel_velocity: f64,
    encoder_count: i64,
    world_counts_per_rev: u32,
) -> (i32, i32) {
    let sign: i64 = if direction < 0.0 { -1 } else { 1 };
    let v = (sign as f64 * wheel_velocity * cfg.counts_per_wheel_rad()).round();
    let v = if v.is_finite() {
        v.clamp(i32::MIN as f64, i32::MAX as f64) as i32
    } else {
        0
    };
    let drive_per_rev = cfg.counts_per_rev as f64 * cfg.gear_ratio;
    let count = if drive_per_rev == world_counts_per_rev as f64 || world_counts_per_rev == 0 {
        sign.wrapping_mul(encoder_count)
    } else {
        (sign as f64 * encoder_count as f64 * drive_per_rev / world_counts_per_rev as f64).floor()
            as i64
    };
    (v, count as i32)
}

/// Feeds the world's wheel encoders (with ripple, without slip) into the drives as their 0x606C
/// and 0x6064 ([`Drive::set_feedback`]); drive `i` is wheel `i` (FL FR RL RR).
pub fn feed_encoders(drives: &mut [Drive], direction: &PerWheel<f64>, world: &World) {
    let w = world.wheel_velocities();
    let c = world.encoder_counts();
    let per_rev = world.base().params().counts_per_rev;
    for (i, d) in drives.iter_mut().enumerate().take(N_WHEELS) {
        let (v, p) = drive_feedback(d.config(), direction[i], w[i], c[i], per_rev);
        d.set_feedback(v, p);
    }
}

/// The drives configured from the scenario's wheels: their velocity loop is the wheels' lag and
/// acceleration limit; counts per wheel revolution as the scenario's encoder.
pub fn drive_configs(base: &BaseConfig, scenario: &Scenario) -> PerWheel<DriveConfig> {
    let w = &scenario.base.wheels;
    let mut cfgs = base.nodes.map(|n| {
        let mut c = DriveConfig::new(n);
        c.time_constant_s = w.time_constant.max(0.0);
        if w.counts_per_rev.checked_rem(24) == Some(0) {
            c.gear_ratio = 24.0;
            c.counts_per_rev = w.counts_per_rev / 24;
        } else {
            c.gear_ratio = 1.0;
            c.counts_per_rev = w.counts_per_rev;
        }
        c.max_accel = w.accel_limit * c.counts_per_wheel_rad();
        c.heartbeat_ms = base.heartbeat_ms;
        c
    });
    // The scenario's identities ([drives]), a swap applied: the drive at wheel i's node-id
    // answers with identity i (its defaults are those of its node-id before the swap).
    let defaults = cfgs.map(|c| c.identity);
    let mut order = [0, 1, 2, 3];
    if let Some((a, b)) = scenario.drives.swap() {
        order.swap(a, b);
    }
    let fields = scenario.drives.identities();
    for (i, c) in cfgs.iter_mut().enumerate() {
        let d = defaults[order[i]];
        let f = fields[i];
        c.identity = DriveIdentity {
            vendor_id: f.vendor_id.unwrap_or(d.vendor_id),
            product_code: f.product_code.unwrap_or(d.product_code),
            revision: f.revision.unwrap_or(d.revision),
            serial_number: f.serial_number.unwrap_or(d.serial_number),
        };
        if let Some(bits) = f.supported_drive_modes {
            c.supported_modes = Some(bits);
        }
    }
    cfgs
}

/// The world of `scenario` as the runner needs it: with a base on CAN the drives do the wheels'
/// lag and acceleration limit, so the world's wheels follow them directly.
pub fn world_for(
    model: controller::model::Model,
    scenario: &Scenario,
    with_base: bool,
) -> Result<World, crate::world::WorldError> {
    let mut sc = scenario.clone();
    if with_base {
        sc.base.wheels.time_constant = 0.0;
        sc.base.wheels.accel_limit = f64::MAX;
    }
    World::new(model, &sc.world())
}

/// Realtime: a tick waking or computing this late is logged (the bridge's status watchdog is
/// 10 ms).
const STALL_LOG: Duration = Duration::from_millis(5);

/// The sim loop.
pub struct Runner {
    world: World,
    cfg: RunConfig,
    panda: PandaLcm,
    truth: GroundTruthPublisher,
    base: Option<BaseLink>,
    faults: Vec<(FaultSpec, bool)>,
    report: RunReport,
    /// When the last status was published (the bridge's window to answer it starts).
    last_status_at: Instant,
    /// The last tick published a status, which the next tick's command answers.
    status_outstanding: bool,
    /// Lockstep while the driver is down: the next wall-clock deadline.
    down_deadline: Option<Instant>,
}

impl Runner {
    /// Opens LCM (and CAN when `cfg.base` is set) around `world` (build it with [`world_for`]).
    pub fn new(mut world: World, scenario: &Scenario, cfg: RunConfig) -> Result<Runner, RunError> {
        if !(cfg.dt.is_finite() && cfg.dt > 0.0) {
            return Err(RunError::BadDt(cfg.dt));
        }
        // the driver's DoNonRealtimeControlSetup, then its torque control starts
        world.set_collision_behavior(Some(cfg.panda.driver.collision_thresholds()));
        world.begin_control();
        let base = match &cfg.base {
            Some(b) => {
                let mut drives: Vec<Drive> = drive_configs(b, scenario)
                    .into_iter()
                    .map(Drive::new)
                    .collect();
                feed_encoders(&mut drives, &b.wheel_direction, &world);
                let ep = CanEndpoint::open(&b.iface, drives)?;
                Some(BaseLink {
                    ep,
                    direction: b.wheel_direction,
                })
            }
            None => None,
        };
        if base.is_none() && !cfg.faults.is_empty() {
            return Err(RunError::FaultsWithoutBase);
        }
        if let Some(b) = &cfg.base {
            for f in &cfg.faults {
                if let Some(n) = f.node {
                    if !b.nodes.contains(&n) {
                        return Err(RunError::UnknownNode {
                            node: n.get(),
                            at: f.at,
                            nodes: b.nodes.iter().map(|n| n.get()).collect(),
                        });
                    }
                }
            }
        }
        let panda = PandaLcm::new(&cfg.lcm_url, cfg.panda.clone())?;
        let truth = GroundTruthPublisher::new(&cfg.truth_channel, cfg.truth_divider)
            .map_err(RunError::Truth)?;
        let faults = cfg.faults.iter().map(|&f| (f, false)).collect();
        Ok(Runner {
            world,
            cfg,
            panda,
            truth,
            base,
            faults,
            report: RunReport {
                ticks: 0,
                sim_time: 0.0,
                wall: Duration::ZERO,
                clock: ClockStats::default(),
                lockstep_timeouts: 0,
                stalls: 0,
                panda: PandaStats::default(),
                answers: AnswerStats::default(),
                can: EndpointStats::default(),
                truth_published: 0,
                reflexes: 0,
                faults_applied: 0,
                compute_max: Duration::ZERO,
                compute_total: Duration::ZERO,
            },
            last_status_at: Instant::now(),
            status_outstanding: false,
            down_deadline: None,
        })
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Runs until `stop` is set or the duration has passed.
    pub fn run(&mut self, stop: &AtomicBool) -> Result<RunReport, RunError> {
        let t0 = Instant::now();
        let r = match self.cfg.clock {
            ClockMode::Realtime { late_threshold } => self.run_realtime(stop, late_threshold),
            ClockMode::Lockstep { timeout } => self.run_lockstep(stop, timeout),
        };
        self.report.wall = t0.elapsed();
        self.report.sim_time = self.world.time();
        self.report.panda = self.panda.stats();
        self.report.truth_published = self.truth.published();
        if let Some(b) = &self.base {
            self.report.can = b.ep.stats();
        }
        r.map(|()| self.report)
    }

    fn done(&self, stop: &AtomicBool) -> bool {
        stop.load(Ordering::Relaxed)
            || self
                .cfg
                .duration
                .is_some_and(|d| self.world.time() >= d - 0.5 * self.cfg.dt)
    }

    fn run_realtime(&mut self, stop: &AtomicBool, late: Duration) -> Result<(), RunError> {
        let mut clock = RealtimeClock::new(Duration::from_secs_f64(self.cfg.dt), late);
        self.publish();
        let mut in_stall = false;
        while !self.done(stop) {
            let t = clock.wait();
            // A stall of the sim (not the catch-up ticks after it) is logged with its wall time,
            // to set against the bridge's log; rate-limited.
            if t.lateness >= STALL_LOG && !in_stall {
                self.report.stalls += 1;
                let stalls = self.report.stalls;
                if stalls <= 20 || stalls.is_power_of_two() {
                    eprintln!(
                        "moca-sim: clock: stall {stalls}: the tick of t = {:.3} s woke {:.1} ms late (wall utime {})",
                        self.world.time(),
                        t.lateness.as_secs_f64() * 1e3,
                        wall_utime()
                    );
                }
            }
            in_stall = t.overrun;
            let t0 = Instant::now();
            self.tick()?;
            let c = t0.elapsed();
            if c >= STALL_LOG {
                eprintln!(
                    "moca-sim: clock: the tick of t = {:.3} s took {:.1} ms to compute (wall utime {})",
                    self.world.time(),
                    c.as_secs_f64() * 1e3,
                    wall_utime()
                );
            }
        }
        self.report.clock = clock.stats();
        Ok(())
    }

    fn run_lockstep(&mut self, stop: &AtomicBool, timeout: Duration) -> Result<(), RunError> {
        let mut floor = self.publish();
        while !self.done(stop) {
            let Some(floor_utime) = floor else {
                // the driver is down: no status to answer; tick by the wall clock
                if !self.wait_down_tick(stop)? {
                    return Ok(());
                }
                floor = self.tick()?;
                continue;
            };
            self.down_deadline = None;
            let deadline = Instant::now() + timeout;
            loop {
                if self
                    .panda
                    .newest_command_utime()
                    .is_some_and(|u| u >= floor_utime)
                {
                    break;
                }
                if stop.load(Ordering::Relaxed) {
                    return Ok(());
                }
                let now = Instant::now();
                if now >= deadline {
                    self.report.lockstep_timeouts += 1;
                    let n = self.report.lockstep_timeouts;
                    if n <= 3 || n.is_power_of_two() {
                        eprintln!(
                            "moca-sim: lockstep: no command for the status of t = {:.3} s within {} ms; stepping as a missed tick ({n} timeouts so far)",
                            self.world.time(),
                            timeout.as_millis()
                        );
                    }
                    break;
                }
                // liblcm waits in whole milliseconds; a message ends the wait at once
                let left = (deadline - now).max(Duration::from_millis(1));
                self.panda.poll(left.min(Duration::from_millis(100)))?;
            }
            floor = self.tick()?;
        }
        Ok(())
    }

    /// Lockstep while the driver is down: waits for the next wall-clock deadline (one dt after
    /// the last, restarted from now after falling 100 ms behind), handling LCM meanwhile.
    /// False if `stop` was set.
    fn wait_down_tick(&mut self, stop: &AtomicBool) -> Result<bool, RunError> {
        let dt = Duration::from_secs_f64(self.cfg.dt);
        let now = Instant::now();
        let next = match self.down_deadline {
            Some(d) if now.saturating_duration_since(d) < Duration::from_millis(100) => d + dt,
            _ => now + dt,
        };
        self.down_deadline = Some(next);
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(false);
            }
            let now = Instant::now();
            if now >= next {
                return Ok(true);
            }
            let left = next - now;
            if left >= Duration::from_millis(1) {
                // liblcm waits in whole milliseconds (rounded down)
                self.panda.poll(left)?;
            } else {
                self.panda.drain()?;
                std::thread::sleep(left);
            }
        }
    }

    /// Publishes the status now (if the driver runs) and every N-th tick the ground truth;
    /// returns the lockstep floor of the status: the lower of its utime and the true wall clock
    /// (`None`: no status, the driver is down).
    fn publish(&mut self) -> Option<i64> {
        let u = wall_utime();
        let stamped = self.panda.publish_status(&self.world, u);
        self.status_outstanding = stamped.is_some();
        if stamped.is_some() {
            self.last_status_at = Instant::now();
        }
        let g = self.world.ground_truth();
        self.truth.tick(self.panda.lcm(), &g);
        stamped.map(|s| s.min(u))
    }

    /// One tick after the wait; returns the lockstep floor of the status it published.
    fn tick(&mut self) -> Result<Option<i64>, RunError> {
        let t0 = Instant::now();
        let u = self.tick_inner()?;
        let c = t0.elapsed();
        self.report.compute_max = self.report.compute_max.max(c);
        self.report.compute_total += c;
        Ok(u)
    }

    fn tick_inner(&mut self) -> Result<Option<i64>, RunError> {
        let dt = self.cfg.dt;
        self.panda.drain()?;
        let wall = wall_utime();
        let dq = self.world.arm_status().dq;
        let (verdict, out) = self.panda.control_tick(wall, &dq);
        let window = self.last_status_at.elapsed();
        let min_window = Duration::from_secs_f64(dt * AnswerStats::MIN_WINDOW_FRACTION);
        // a status is answered only if one was published (not while the driver is down)
        let answer = self
            .status_outstanding
            .then(|| self.report.answers.record(&verdict, window, min_window));
        self.panda.apply_gripper(&mut self.world, wall);
        let now = Duration::from_secs_f64(self.world.time());
        self.apply_faults(now)?;
        let wheels = match &mut self.base {
            Some(b) => b.step(now, dt)?,
            None => [0.0; N_WHEELS],
        };
        let before = self.world.arm().mode();
        match out {
            DriverTick::Torque { tau, .. } => {
                // a command that arrived counts as in time for the world's success rate (also
                // when the driver dropped it as expired), a tick without one as missed
                let arrival = match (verdict, answer) {
                    (CommandVerdict::Apply(_) | CommandVerdict::Expired { .. }, _) => {
                        CommandArrival::InTime
                    }
                    (_, Some(Answer::CutBySim)) => CommandArrival::MissedBySim,
                    _ => CommandArrival::Missed,
                };
                self.world
                    .step_commanded(&ArmCommand { tau }, arrival, &wheels, dt)?
            }
            DriverTick::Exception(e) => {
                self.panda.control_exception(e, &mut self.world, wall);
                self.world.step_uncontrolled(&wheels, dt)?
            }
            DriverTick::Down => self.world.step_uncontrolled(&wheels, dt)?,
            DriverTick::Restarted => {
                self.world.step_uncontrolled(&wheels, dt)?;
                // the new process' torque control starts (its first status at the end of this tick)
                self.world
                    .set_collision_behavior(Some(self.cfg.panda.driver.collision_thresholds()));
                self.world.begin_control();
            }
        }
        if let Some(b) = &mut self.base {
            feed_encoders(b.ep.drives_mut(), &b.direction, &self.world);
        }
        let after = self.world.arm().mode();
        if after == RobotMode::Reflex && before != RobotMode::Reflex {
            self.report.reflexes += 1;
            let reason = self.world.arm().reflex_reason();
            let msg = format!(
                "moca-sim: arm reflex at t = {:.3} s: {:?}",
                self.world.time(),
                reason
            );
            eprintln!("{msg}");
            self.panda
                .publish_event(protocol::lcm::Event::SEVERITY_FAULT, 0, &msg, wall);
            if let Some(r) = reason {
                // libfranka throws on the next update: the driver's control loop ends
                self.panda
                    .control_exception(DriverException::Reflex(r), &mut self.world, wall);
            }
        }
        self.report.ticks += 1;
        Ok(self.publish())
    }

    fn apply_faults(&mut self, now: Duration) -> Result<(), RunError> {
        let Some(b) = &mut self.base else {
            return Ok(());
        };
        let t = now.as_secs_f64();
        for (f, done) in self.faults.iter_mut() {
            if *done || f.at > t + 1e-9 {
                continue;
            }
            *done = true;
            self.report.faults_applied += 1;
            for d in b.ep.drives_mut() {
                if f.node.is_some_and(|n| n != d.node()) {
                    continue;
                }
                match f.kind {
                    FaultKind::DriveFault(code) => d.inject_fault(code),
                    FaultKind::HeartbeatStop => d.set_heartbeat_stopped(true),
                    FaultKind::HeartbeatResume => d.set_heartbeat_stopped(false),
                    FaultKind::BusSilence => d.set_bus_silent(true),
                    FaultKind::BusSilenceEnd => d.set_bus_silent(false),
                    FaultKind::Reboot => d.reboot(),
                    FaultKind::Warning(code) => d.inject_warning(code),
                    FaultKind::PowerOff => d.set_motor_power(false),
                    FaultKind::PowerOn => d.set_motor_power(true),
                }
            }
            eprintln!(
                "moca-sim: injected {} on {} at t = {:.3} s",
                f.kind,
                f.node
                    .map_or("all drives".to_string(), |n| format!("node {}", n.get())),
                t
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_specs_parse() {
        let f: FaultSpec = "fault=0x7300:2@1.5".parse().unwrap();
        assert_eq!(f.kind, FaultKind::DriveFault(0x7300));
        assert_eq!(f.node.map(|n| n.get()), Some(2));
        assert_eq!(f.at, 1.5);
        let f: FaultSpec = "fault:1@0".parse().unwrap();
        assert_eq!(f.kind, FaultKind::DriveFault(0x2310));
        let f: FaultSpec = "silence:all@3".parse().unwrap();
        assert_eq!((f.kind, f.node), (FaultKind::BusSilence, None));
        let f: FaultSpec = "heartbeat-stop:4@2.25".parse().unwrap();
        assert_eq!(f.kind, FaultKind::HeartbeatStop);
        let f: FaultSpec = "warning:3@1".parse().unwrap();
        assert_eq!(f.kind, FaultKind::Warning(0x8120));
        let f: FaultSpec = "warning=0x8110:3@1".parse().unwrap();
        assert_eq!(f.kind, FaultKind::Warning(0x8110));
        let f: FaultSpec = "power-off:all@2".parse().unwrap();
        assert_eq!((f.kind, f.node), (FaultKind::PowerOff, None));
        let f: FaultSpec = "power-on:all@4".parse().unwrap();
        assert_eq!(f.kind, FaultKind::PowerOn);
    }

    #[test]
    fn scenario_injections_become_fault_specs() {
        let text = format!(
            "{}\n[[drives.inject]]\nkind = \"warning\"\ncode = 0x8110\nnode = 2\nat = 1.0\n\n[[drives.inject]]\nkind = \"power-off\"\nat = 2.5\n",
            "[arm]\nq = [0.0, -0.3, 0.0, -2.0, 0.0, 1.9, 0.785]"
        );
        let sc = Scenario::from_toml_str(&text, "t.toml").unwrap();
        let f = scenario_injections(&sc);
        assert_eq!(f.len(), 2);
        assert_eq!(f[0].kind, FaultKind::Warning(0x8110));
        assert_eq!(f[0].node.map(|n| n.get()), Some(2));
        assert_eq!(
            (f[1].kind, f[1].node, f[1].at),
            (FaultKind::PowerOff, None, 2.5)
        );
    }

    #[test]
    fn bad_fault_specs_say_why() {
        for (s, why) in [
            ("fault:1", "no '@SECONDS'"),
            ("fault@1", "no ':NODE'"),
            ("fault:0@1", "node-id 0 is not in 1-127"),
            ("fault:x@1", "node 'x' is not a number"),
            ("boom:1@1", "unknown kind 'boom'"),
            ("silence=3:1@1", "'silence' takes no =CODE"),
            ("power-off=3:1@1", "'power-off' takes no =CODE"),
            ("warning=0xZZ:1@1", "error code '0xZZ' is not a u16"),
            ("fault=0xZZ:1@1", "error code '0xZZ' is not a u16"),
            ("fault:1@-2", "must be finite and >= 0"),
        ] {
            let e = s.parse::<FaultSpec>().unwrap_err();
            assert!(e.to_string().contains(why), "{s}: {e}");
        }
    }

    #[test]
    fn drives_take_the_scenario_wheel_units() {
        let sc = Scenario::door();
        let c = drive_configs(&BaseConfig::new("vcan0"), &sc);
        let w = &sc.base.wheels;
        for (i, c) in c.iter().enumerate() {
            assert_eq!(c.node.get(), i as u8 + 1);
            let per_rev = c.counts_per_wheel_rad() * std::f64::consts::TAU;
            assert!((per_rev - w.counts_per_rev as f64).abs() < 1e-6);
            assert!((c.max_accel / c.counts_per_wheel_rad() - w.accel_limit).abs() < 1e-9);
            assert_eq!(c.time_constant_s, w.time_constant);
        }
    }
}
