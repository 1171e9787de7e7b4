//! The fake Panda on LCM, behaving like drake-franka-driver in torque mode; the driver's logic
//! itself (what it applies each tick, expiry, damping, exceptions, restart) is the pure
//! [`crate::panda_driver::FakeDriver`], documented there with where each behaviour comes from
//! (`franka_driver.cc`, `DoTorqueControl` / `ControlLoop`).
//!
//! - Publishes `drake.lcmt_panda_status` on `PANDA_STATUS` once per tick while the driver runs
//!   ([`PandaLcm::publish_status`]): `utime` = the fake driver's wall clock in microseconds since
//!   the Unix epoch (the true wall clock plus `--clock-offset-ms`), `robot_utime` = sim time,
//!   `control_mode` = 4 (torque), `robot_mode` from the world (kMove under the driver's torque
//!   control), `joint_torque_external` = the world's filtered external torque (libfranka's
//!   `tau_ext_hat_filtered`), `control_command_success_rate` from the world: the share of the
//!   last 100 ticks a bridge command arrived for (a deliberate difference: on the real driver
//!   libfranka's figure only sees the driver's own callback, which answers every tick with the
//!   held command or its damping, so it stays near 1 when the bridge misses). In torque mode
//!   `q_d = q`, `dq_d = dq`, `ddq_d = 0`. After the driver exited (an exception) nothing is
//!   published until a supervisor restarts it (`--restart-after-s`).
//! - Takes `drake.lcmt_panda_command` on `PANDA_COMMAND` ([`PandaLcm::control_tick`], once per
//!   tick): the newest command since the last tick replaces the driver's `command_`, which is
//!   applied every tick until a newer one arrives or it expires (then the driver's damping
//!   `-kd * dq`, gravity compensated by the world); a command that is not a torque command
//!   (`control_mode_expected != 4`, or counts other than (0 positions, 0 velocities, 7 torques))
//!   is an exception, and so is a reflex of the world's arm ([`PandaLcm::control_exception`]):
//!   the state is logged, the arm recovered to kIdle, the driver exits (its status stream stops).
//!
//!   Commands are decoded with non-finite values allowed, so a NaN torque reaches the world,
//!   which goes into reflex as libfranka does (there: an exception from its finite check);
//!   undecodable bytes are counted and ignored.
//! - Gripper: `moca.gripper_command` on `MOCA_GRIPPER_CMD` (a separate driver on the real robot,
//!   so it keeps working while the arm's driver is down); a grasp closes the hand on the door
//!   handle when the TCP is within the scenario's tolerance and fails visibly otherwise (a log
//!   line and a `moca.event` warning on `MOCA_EVENT`), see [`PandaLcm::apply_gripper`].

use std::sync::{Arc, Mutex};
use std::time::Duration;

use moca_lcm::{Channel, Lcm};
use protocol::lcm::{Event, GripperCommand, PandaCommand, PandaStatus};

use crate::panda_driver::{
    DriverConfig, DriverException, DriverTick, Expiry, FakeDriver, TorqueSource,
};
use crate::world::{ArmCommand, World};

/// Channel names and the driver's flags.
#[derive(Debug, Clone, PartialEq)]
pub struct PandaConfig {
    /// `drake.lcmt_panda_status` (default `PANDA_STATUS`).
    pub status_channel: String,
    /// `drake.lcmt_panda_command` (default `PANDA_COMMAND`).
    pub command_channel: String,
    /// `moca.gripper_command` (default `MOCA_GRIPPER_CMD`).
    pub gripper_channel: String,
    /// `moca.event` (default `MOCA_EVENT`).
    pub event_channel: String,
    /// The fake drake-franka-driver's flags (expiry, damping, collision thresholds), clock
    /// offset and supervisor.
    pub driver: DriverConfig,
}

impl Default for PandaConfig {
    fn default() -> Self {
        PandaConfig {
            status_channel: "PANDA_STATUS".into(),
            command_channel: "PANDA_COMMAND".into(),
            gripper_channel: "MOCA_GRIPPER_CMD".into(),
            event_channel: "MOCA_EVENT".into(),
            driver: DriverConfig::default(),
        }
    }
}

/// Why the endpoint could not start or publish.
#[derive(Debug, thiserror::Error)]
pub enum PandaError {
    /// liblcm could not create the instance (no multicast route, bad URL).
    #[error("cannot open LCM: {source}")]
    Create {
        /// The provider URL.
        url: String,
        /// liblcm's error.
        source: moca_lcm::Error,
    },
    /// Subscribing or handling failed.
    #[error("LCM {what}: {source}")]
    Lcm {
        /// What was being done.
        what: &'static str,
        /// liblcm's error.
        source: moca_lcm::Error,
    },
}

/// What arrived for one tick, as the success rate ([`AnswerStats`]) judges it (the driver's
/// reaction is the [`DriverTick`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommandVerdict {
    /// A fresh torque command, in time: applied.
    Apply(ArmCommand),
    /// No command since the last tick (counts against the success rate; the driver applies its
    /// held command or its damping).
    Missing,
    /// A fresh command, but `|driver wall clock - utime|` exceeded the expiry: dropped, damping.
    Expired {
        /// Driver wall clock minus the command's utime (us).
        age_us: i64,
    },
    /// Not a torque-mode command: an exception, the driver exits.
    ModeMismatch {
        /// `control_mode_expected` of the command.
        expected: i8,
        /// Counts of positions, velocities, torques.
        counts: [usize; 3],
    },
}

/// What the endpoint counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PandaStats {
    /// Status messages published.
    pub status_published: u64,
    /// Status publishes liblcm refused.
    pub publish_errors: u64,
    /// Commands received (decoded).
    pub commands_received: u64,
    /// Commands that arrived in the same tick as a newer one (only the newest counts).
    pub commands_superseded: u64,
    /// Commands applied in the tick they arrived.
    pub commands_applied: u64,
    /// Ticks (while the driver ran) without a command.
    pub commands_missing: u64,
    /// Ticks that applied a held command again (arrived in an earlier tick, not yet expired).
    pub commands_held: u64,
    /// Commands dropped as expired (on arrival, or held until they expired).
    pub commands_expired: u64,
    /// Ticks of the driver's damping controller (before the first command, after an expiry).
    pub damping_ticks: u64,
    /// Commands with the wrong mode or counts (each an exception).
    pub mode_errors: u64,
    /// Times the driver exited (an exception: a wrong command or a reflex).
    pub driver_exits: u64,
    /// Times the supervisor restarted it.
    pub driver_restarts: u64,
    /// Commands received while the driver was down (lost).
    pub commands_lost: u64,
    /// Bytes on the command or gripper channel that did not decode.
    pub decode_errors: u64,
    /// Gripper commands received.
    pub gripper_commands: u64,
    /// Successful grasps.
    pub grasps: u64,
    /// Failed grasps or releases.
    pub gripper_failures: u64,
    /// Events published.
    pub events: u64,
}

/// How the answer to one status was judged by [`AnswerStats::record`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// A valid torque command arrived in time.
    InTime,
    /// None in time although the bridge had the full window: the bridge's miss.
    Missed,
    /// None in time, but the sim ran the next tick before the bridge had its window (a
    /// catch-up tick after the sim stalled): the sim's miss, not charged to the bridge.
    CutBySim,
    /// No command has arrived yet: no client, nothing judged.
    NoClient,
}

/// The success rate as drake-franka-driver passes on libfranka's: commands received in time
/// over status messages sent, counted per status; with the statuses the sim itself left no time
/// to answer kept apart, so that a stall of the sim is not blamed on the bridge.
///
/// Judging starts with the first command (a client connected). The answer to status k is
/// judged when tick k + 1 takes its command: in time if that command
/// is a valid torque command ([`CommandVerdict::Apply`]: fresh since tick k, in torque mode, not
/// expired). A tick without one is the bridge's miss if at least `min_window` passed between
/// publishing status k and taking the command ([`AnswerStats::MIN_WINDOW_FRACTION`] of the
/// period: a tick on schedule gives about a whole period), and the sim's otherwise. An expired
/// or wrong-mode command is always the bridge's.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AnswerStats {
    /// Statuses whose answer was judged (every status but the last).
    pub judged: u64,
    /// Statuses before the first command arrived (no client yet, as before libfranka's control
    /// loop starts): not judged.
    pub before_first_command: u64,
    /// Answered in time.
    pub in_time: u64,
    /// Not answered in time within the full window (missing, expired, mode error).
    pub missed: u64,
    /// Not answered because the sim ran the next tick early.
    pub cut_by_sim: u64,
    /// The shortest window the bridge was given for a status it answered or missed (us).
    pub min_fair_window_us: Option<u64>,
}

impl AnswerStats {
    /// The share of a period the bridge is owed to answer a status.
    pub const MIN_WINDOW_FRACTION: f64 = 0.5;

    /// Judges the answer to the previous status: `verdict` of the tick taking it, `window` from
    /// publishing that status to taking the command, `min_window` the bridge's due.
    pub fn record(
        &mut self,
        verdict: &CommandVerdict,
        window: Duration,
        min_window: Duration,
    ) -> Answer {
        let first_yet = self.judged > 0;
        if !first_yet && *verdict == CommandVerdict::Missing {
            self.before_first_command += 1;
            return Answer::NoClient;
        }
        self.judged += 1;
        let a = match verdict {
            CommandVerdict::Apply(_) => Answer::InTime,
            CommandVerdict::Missing if window < min_window => Answer::CutBySim,
            _ => Answer::Missed,
        };
        match a {
            Answer::InTime => self.in_time += 1,
            Answer::Missed => self.missed += 1,
            Answer::CutBySim => self.cut_by_sim += 1,
            Answer::NoClient => {}
        }
        if a != Answer::CutBySim {
            let w = window.as_micros().min(u64::MAX as u128) as u64;
            self.min_fair_window_us = Some(self.min_fair_window_us.map_or(w, |m| m.min(w)));
        }
        a
    }

    /// The bridge's success rate: answered in time over the statuses it had its window for
    /// (1 before any).
    pub fn success_rate(&self) -> f64 {
        let n = self.in_time + self.missed;
        if n == 0 {
            1.0
        } else {
            self.in_time as f64 / n as f64
        }
    }

    /// Answered in time over all statuses judged, the sim's own misses included (1 before any).
    pub fn raw_success_rate(&self) -> f64 {
        if self.judged == 0 {
            1.0
        } else {
            self.in_time as f64 / self.judged as f64
        }
    }
}

#[derive(Debug, Default)]
struct Inbox {
    latest: Option<PandaCommand>,
    /// Highest command utime received since the last status was published (for lockstep).
    newest_utime: Option<i64>,
    received: u64,
    superseded: u64,
    decode_errors: u64,
    gripper: heapless::Deque<GripperCommand, 16>,
    gripper_received: u64,
}

/// The fake arm's LCM side. One liblcm instance, used by the runner for the ground truth too.
pub struct PandaLcm {
    lcm: Lcm,
    cfg: PandaConfig,
    status_ch: Channel,
    event_ch: Channel,
    inbox: Arc<Mutex<Inbox>>,
    buf: Vec<u8>,
    status: PandaStatus,
    stats: PandaStats,
    driver: FakeDriver,
}

fn lock(inbox: &Mutex<Inbox>) -> std::sync::MutexGuard<'_, Inbox> {
    // A handler that panicked is resumed by moca-lcm; the data stays usable.
    inbox.lock().unwrap_or_else(|p| p.into_inner())
}

/// `[a, b, ...]` with 4 decimals (rad, rad/s).
fn joints(x: &[f64]) -> String {
    let v: Vec<String> = x.iter().map(|v| format!("{v:.4}")).collect();
    format!("[{}]", v.join(", "))
}

fn fill(v: &mut heapless::Vec<f64, 7>, x: &[f64; 7]) {
    v.clear();
    let _ = v.extend_from_slice(x); // 7 into capacity 7
}

impl PandaLcm {
    /// Opens LCM at `url` and subscribes to the command and gripper channels.
    pub fn new(url: &str, cfg: PandaConfig) -> Result<PandaLcm, PandaError> {
        let cfg_driver = cfg.driver;
        let mut lcm = Lcm::new(url).map_err(|source| PandaError::Create {
            url: url.into(),
            source,
        })?;
        let chan = |name: &str| {
            Channel::new(name).map_err(|source| PandaError::Lcm {
                what: "channel name",
                source,
            })
        };
        let status_ch = chan(&cfg.status_channel)?;
        let event_ch = chan(&cfg.event_channel)?;
        let inbox = Arc::new(Mutex::new(Inbox::default()));
        let ib = inbox.clone();
        let sub = lcm
            .subscribe(&cfg.command_channel, move |m| {
                let mut ib = lock(&ib);
                match PandaCommand::decode_allow_non_finite(m.data) {
                    Ok(c) => {
                        ib.received += 1;
                        ib.newest_utime = Some(ib.newest_utime.map_or(c.utime, |u| u.max(c.utime)));
                        if ib.latest.replace(c).is_some() {
                            ib.superseded += 1;
                        }
                    }
                    Err(_) => ib.decode_errors += 1,
                }
            })
            .map_err(|source| PandaError::Lcm {
                what: "subscribe to the command channel",
                source,
            })?;
        lcm.set_queue_capacity(&sub, 1000)
            .map_err(|source| PandaError::Lcm {
                what: "queue capacity",
                source,
            })?;
        let ib = inbox.clone();
        lcm.subscribe(&cfg.gripper_channel, move |m| {
            let mut ib = lock(&ib);
            match GripperCommand::decode(m.data) {
                Ok(c) => {
                    ib.gripper_received += 1;
                    if ib.gripper.is_full() {
                        ib.gripper.pop_front();
                    }
                    let _ = ib.gripper.push_back(c);
                }
                Err(_) => ib.decode_errors += 1,
            }
        })
        .map_err(|source| PandaError::Lcm {
            what: "subscribe to the gripper channel",
            source,
        })?;
        Ok(PandaLcm {
            lcm,
            cfg,
            status_ch,
            event_ch,
            inbox,
            buf: vec![0; PandaStatus::MAX_ENCODED_LEN.max(Event::MAX_ENCODED_LEN)],
            status: PandaStatus::default(),
            stats: PandaStats::default(),
            driver: FakeDriver::new(cfg_driver),
        })
    }

    /// The liblcm instance (to publish other messages on it).
    pub fn lcm(&self) -> &Lcm {
        &self.lcm
    }

    /// The configuration.
    pub fn config(&self) -> &PandaConfig {
        &self.cfg
    }

    /// Handles every message already waiting; returns how many.
    pub fn drain(&mut self) -> Result<usize, PandaError> {
        let mut n = 0;
        while self.poll(Duration::ZERO)? {
            n += 1;
        }
        Ok(n)
    }

    /// Waits up to `timeout` for one message and handles it; true if one was handled.
    /// A signal interrupting the wait (EINTR) is no error: it returns false.
    pub fn poll(&mut self, timeout: Duration) -> Result<bool, PandaError> {
        match self.lcm.handle_timeout(timeout) {
            Ok(b) => Ok(b),
            Err(moca_lcm::Error::Handle { .. })
                if std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted =>
            {
                Ok(false)
            }
            Err(source) => Err(PandaError::Lcm {
                what: "handle",
                source,
            }),
        }
    }

    /// The highest command utime received since the last status was published (lockstep waits
    /// for it to reach that status' utime).
    pub fn newest_command_utime(&self) -> Option<i64> {
        lock(&self.inbox).newest_utime
    }

    /// The fake driver.
    pub fn driver(&self) -> &FakeDriver {
        &self.driver
    }

    /// Publishes the world's arm state if the driver runs, stamped with its wall clock at true
    /// wall time `true_wall`; returns the stamped utime (`None`: the driver is down, nothing
    /// published).
    pub fn publish_status(&mut self, world: &World, true_wall: i64) -> Option<i64> {
        if !self.driver.is_running() {
            return None;
        }
        let utime = self.driver.wall_utime(true_wall);
        lock(&self.inbox).newest_utime = None;
        let a = world.arm_status();
        let s = &mut self.status;
        s.utime = utime;
        fill(&mut s.joint_position, &a.q);
        fill(&mut s.joint_position_desired, &a.q);
        fill(&mut s.joint_velocity, &a.dq);
        fill(&mut s.joint_velocity_desired, &a.dq);
        fill(&mut s.joint_acceleration_desired, &[0.0; 7]);
        fill(&mut s.joint_torque, &a.tau_j);
        fill(&mut s.joint_torque_desired, &a.tau_j_d);
        fill(&mut s.joint_torque_external, &a.tau_ext_hat_filtered);
        s.control_command_success_rate = a.control_command_success_rate;
        s.robot_mode = a.robot_mode.as_i8();
        s.robot_utime = (a.time * 1e6).round() as i64;
        s.control_mode = PandaStatus::CONTROL_MODE_TORQUE;
        match self
            .lcm
            .publish_message(&self.status_ch, &self.status, &mut self.buf)
        {
            Ok(_) => self.stats.status_published += 1,
            Err(_) => self.stats.publish_errors += 1,
        }
        Some(utime)
    }

    /// One tick of the fake driver at true wall time `true_wall`, `dq` the arm's velocities of
    /// the last status: takes the newest command since the last tick and steps the
    /// [`FakeDriver`]. Returns what arrived (for the success rate) and what the driver does;
    /// counts both, logs expiries (rate-limited) and the restart. An exception
    /// ([`DriverTick::Exception`]) still has to be handled with [`PandaLcm::control_exception`].
    pub fn control_tick(&mut self, true_wall: i64, dq: &[f64; 7]) -> (CommandVerdict, DriverTick) {
        let cmd = {
            let mut ib = lock(&self.inbox);
            self.stats.commands_received = ib.received;
            self.stats.commands_superseded = ib.superseded;
            self.stats.decode_errors = ib.decode_errors;
            ib.latest.take()
        };
        let running = self.driver.is_running();
        let tick = self.driver.step(cmd.as_ref(), true_wall, dq);
        let d = self.driver.stats();
        self.stats.commands_applied = d.fresh;
        self.stats.commands_held = d.held;
        self.stats.commands_expired = d.expired;
        self.stats.damping_ticks = d.damping;
        self.stats.driver_exits = d.exits;
        self.stats.driver_restarts = d.restarts;
        self.stats.commands_lost = d.lost;
        if running && cmd.is_none() {
            self.stats.commands_missing += 1;
        }
        let verdict = match tick {
            DriverTick::Torque {
                tau,
                source: TorqueSource::Fresh,
            } => CommandVerdict::Apply(ArmCommand { tau }),
            DriverTick::Torque {
                source:
                    TorqueSource::Damping {
                        expired:
                            Some(Expiry {
                                age_us,
                                fresh: true,
                            }),
                    },
                ..
            } => CommandVerdict::Expired { age_us },
            DriverTick::Exception(DriverException::NotTorqueCommand { expected, counts }) => {
                self.stats.mode_errors += 1;
                CommandVerdict::ModeMismatch { expected, counts }
            }
            _ => CommandVerdict::Missing,
        };
        if let DriverTick::Torque {
            source: TorqueSource::Damping { expired: Some(e) },
            ..
        } = tick
        {
            let n = d.expired;
            if n <= 3 || n.is_power_of_two() {
                eprintln!(
                    "moca-sim: panda driver: Torque command expiration! Engaging gravity compensation and damping controller. (a {} command, {:.1} ms from the driver's clock, expire_sec {}; {n} so far)",
                    if e.fresh { "fresh" } else { "held" },
                    e.age_us as f64 / 1e3,
                    self.cfg.driver.expire.as_secs_f64()
                );
            }
        }
        if tick == DriverTick::Restarted {
            let msg = "moca-sim: panda driver restarted by its supervisor (--restart-after-s): PANDA_STATUS resumes; no command yet (damping until a fresh one)";
            eprintln!("{msg}");
            self.publish_event(Event::SEVERITY_INFO, 0, msg, true_wall);
        }
        (verdict, tick)
    }

    /// `ControlLoop`'s catch, for the exception `why` at true wall time `true_wall`: logs one
    /// line with the reason and the last published and the current `q`, `dq`, runs the arm's
    /// automatic error recovery (kIdle, still), and the driver exits (its status stream stops);
    /// prints and publishes (`MOCA_EVENT`, fault) that it exited and why.
    pub fn control_exception(&mut self, why: DriverException, world: &mut World, true_wall: i64) {
        let a = world.arm_status();
        eprintln!(
            "moca-sim: panda driver: Control loop exception: [{why}] at t = {:.3} s (driver utime {}); last state q = {} dq = {}; current q = {} dq = {}, robot_mode {:?}; running recovery",
            a.time,
            self.driver.wall_utime(true_wall),
            joints(&self.status.joint_position),
            joints(&self.status.joint_velocity),
            joints(&a.q),
            joints(&a.dq),
            a.robot_mode
        );
        world.automatic_error_recovery();
        self.driver.exception(why, true_wall);
        let d = self.driver.stats();
        self.stats.driver_exits = d.exits;
        let restart = match self.cfg.driver.restart_after {
            Some(r) => format!("its supervisor restarts it in {} s", r.as_secs_f64()),
            None => "no restart (no --restart-after-s)".to_string(),
        };
        let msg = format!(
            "moca-sim: panda driver exited (control loop exception: {why}): PANDA_STATUS stops, the arm is idle; {restart}; the CAN drives and the ground truth keep running"
        );
        eprintln!("{msg}");
        self.publish_event(Event::SEVERITY_FAULT, 2, &msg, true_wall);
    }

    /// Publishes a `moca.event` (`reason` is cut to 120 bytes).
    pub fn publish_event(&mut self, severity: i8, code: i32, reason: &str, wall_utime: i64) {
        let mut r = heapless::String::<120>::new();
        for ch in reason.chars() {
            if r.push(ch).is_err() {
                break;
            }
        }
        let ev = Event {
            utime: wall_utime,
            severity,
            code,
            reason: r,
        };
        if self
            .lcm
            .publish_message(&self.event_ch, &ev, &mut self.buf)
            .is_ok()
        {
            self.stats.events += 1;
        }
    }

    /// Applies the gripper commands received since the last call to `world`: a grasp succeeds
    /// when the TCP is within the tolerance of the handle; every outcome is logged and published
    /// as an event (info on success, warning on failure).
    pub fn apply_gripper(&mut self, world: &mut World, wall_utime: i64) {
        loop {
            let c = {
                let mut ib = lock(&self.inbox);
                self.stats.gripper_commands = ib.gripper_received;
                ib.gripper.pop_front()
            };
            let Some(c) = c else { break };
            let (ok, msg) = match c.action {
                GripperCommand::ACTION_GRASP => match world.grasp() {
                    Ok(d) => (
                        true,
                        format!(
                            "moca-sim: grasp: holding the handle (TCP {:.3} m from it)",
                            d
                        ),
                    ),
                    Err(e) => (false, format!("moca-sim: {e}")),
                },
                GripperCommand::ACTION_RELEASE => match world.release() {
                    Ok(()) => (true, "moca-sim: release: the hand is open".to_string()),
                    Err(e) => (false, format!("moca-sim: {e}")),
                },
                other => (false, format!("moca-sim: gripper: unknown action {other}")),
            };
            if ok {
                if c.action == GripperCommand::ACTION_GRASP {
                    self.stats.grasps += 1;
                }
            } else {
                self.stats.gripper_failures += 1;
            }
            eprintln!("{msg}");
            let sev = if ok {
                Event::SEVERITY_INFO
            } else {
                Event::SEVERITY_WARNING
            };
            self.publish_event(sev, 0, &msg, wall_utime);
        }
    }

    /// The counters so far (receive counters as of the last [`PandaLcm::control_tick`]).
    pub fn stats(&self) -> PandaStats {
        let mut s = self.stats;
        let ib = lock(&self.inbox);
        s.commands_received = ib.received;
        s.commands_superseded = ib.superseded;
        s.decode_errors = ib.decode_errors;
        s.gripper_commands = ib.gripper_received;
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_are_charged_to_the_bridge_only_when_it_had_its_window() {
        let ms = Duration::from_millis(1);
        let half = ms / 2;
        let apply = CommandVerdict::Apply(ArmCommand::default());
        let mut a = AnswerStats::default();
        assert_eq!((a.success_rate(), a.raw_success_rate()), (1.0, 1.0));
        // no client yet: not judged
        for _ in 0..5 {
            assert_eq!(
                a.record(&CommandVerdict::Missing, ms, half),
                Answer::NoClient
            );
        }
        assert_eq!((a.judged, a.before_first_command), (0, 5));
        // on schedule: 8 answered, 2 missed
        for k in 0..10 {
            let v = if k < 8 {
                apply
            } else {
                CommandVerdict::Missing
            };
            a.record(&v, ms, half);
        }
        // a catch-up burst: 30 statuses followed at once by the next tick, none answered
        for _ in 0..30 {
            let r = a.record(&CommandVerdict::Missing, Duration::from_micros(40), half);
            assert_eq!(r, Answer::CutBySim);
        }
        // answered even in a short window: in time
        assert_eq!(
            a.record(&apply, Duration::from_micros(40), half),
            Answer::InTime
        );
        // expired or wrong mode: the bridge's, however short the window
        let expired = CommandVerdict::Expired { age_us: 200_000 };
        assert_eq!(
            a.record(&expired, Duration::from_micros(40), half),
            Answer::Missed
        );
        assert_eq!(
            (a.judged, a.in_time, a.missed, a.cut_by_sim),
            (42, 9, 3, 30)
        );
        assert_eq!(a.success_rate(), 9.0 / 12.0);
        assert_eq!(a.raw_success_rate(), 9.0 / 42.0);
        assert_eq!(a.min_fair_window_us, Some(40));
    }
}
