//! The fake Panda on LCM, behaving like drake-franka-driver in torque mode.
//!
//! - Publishes `drake.lcmt_panda_status` on `PANDA_STATUS` once per tick ([`PandaLcm::publish_status`]):
//!   `utime` = the wall clock in microseconds since the Unix epoch (as the driver stamps it),
//!   `robot_utime` = sim time, `control_mode` = 4 (torque), `robot_mode` from the world (kReflex
//!   after a joint stop), `joint_torque_external` = the world's filtered external torque
//!   (libfranka's `tau_ext_hat_filtered`), `control_command_success_rate` from the world.
//!   In torque mode `q_d = q`, `dq_d = dq`, `ddq_d = 0`.
//! - Takes `drake.lcmt_panda_command` on `PANDA_COMMAND` ([`PandaLcm::take_command`], once per
//!   tick): the newest command since the last tick is judged as the driver does:
//!   - `control_mode_expected != 4`, or counts other than (0 positions, 0 velocities, 7 torques):
//!     a mode error, counted and reported (log line and `MOCA_EVENT`, rate-limited), the arm gets
//!     zero torque;
//!   - `|wall clock - utime| > expire` (default 0.1 s, the driver's `expire_sec`): dropped, the
//!     arm gets zero torque;
//!   - no command since the last tick: missing; the world repeats the previous command (as FCI
//!     does) and the success rate drops.
//!
//!   Commands are decoded with non-finite values allowed, so a NaN torque reaches the world,
//!   which goes into reflex as libfranka does; undecodable bytes are counted and ignored.
//! - Gripper: `moca.gripper_command` on `MOCA_GRIPPER_CMD`; a grasp closes the hand on the door
//!   handle when the TCP is within the scenario's tolerance and fails visibly otherwise (a log
//!   line and a `moca.event` warning on `MOCA_EVENT`), see [`PandaLcm::apply_gripper`].

use std::fmt::Write as _;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use moca_lcm::{Channel, Lcm};
use protocol::lcm::{Event, GripperCommand, PandaCommand, PandaStatus};

use crate::world::{ArmCommand, World};

/// Channel names and the driver's expiry.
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
    /// drake-franka-driver's `expire_sec` (default 0.1 s).
    pub expire: Duration,
}

impl Default for PandaConfig {
    fn default() -> Self {
        PandaConfig {
            status_channel: "PANDA_STATUS".into(),
            command_channel: "PANDA_COMMAND".into(),
            gripper_channel: "MOCA_GRIPPER_CMD".into(),
            event_channel: "MOCA_EVENT".into(),
            expire: Duration::from_millis(100),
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

/// How the command of one tick was judged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommandVerdict {
    /// A fresh torque command: apply it.
    Apply(ArmCommand),
    /// No command since the last tick (counts against the success rate).
    Missing,
    /// `|wall clock - utime|` exceeded the expiry: dropped, zero torque.
    Expired {
        /// Wall clock minus the command's utime (us).
        age_us: i64,
    },
    /// Not a torque-mode command: an error, zero torque.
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
    /// Commands applied.
    pub commands_applied: u64,
    /// Ticks without a command.
    pub commands_missing: u64,
    /// Commands dropped as expired.
    pub commands_expired: u64,
    /// Commands with the wrong mode or counts (errors).
    pub mode_errors: u64,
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
    /// Highest command utime ever received (for lockstep).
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
    /// Tick of the last mode-error event (rate limit: one per second of ticks).
    last_mode_event: Option<u64>,
    ticks: u64,
}

fn lock(inbox: &Mutex<Inbox>) -> std::sync::MutexGuard<'_, Inbox> {
    // A handler that panicked is resumed by moca-lcm; the data stays usable.
    inbox.lock().unwrap_or_else(|p| p.into_inner())
}

fn fill(v: &mut heapless::Vec<f64, 7>, x: &[f64; 7]) {
    v.clear();
    let _ = v.extend_from_slice(x); // 7 into capacity 7
}

impl PandaLcm {
    /// Opens LCM at `url` and subscribes to the command and gripper channels.
    pub fn new(url: &str, cfg: PandaConfig) -> Result<PandaLcm, PandaError> {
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
            last_mode_event: None,
            ticks: 0,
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

    /// The highest command utime received so far (lockstep waits for it to reach a status utime).
    pub fn newest_command_utime(&self) -> Option<i64> {
        lock(&self.inbox).newest_utime
    }

    /// Publishes the world's arm state; `wall_utime` is the status `utime`.
    pub fn publish_status(&mut self, world: &World, wall_utime: i64) {
        let a = world.arm_status();
        let s = &mut self.status;
        s.utime = wall_utime;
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
    }

    /// Takes the newest command since the last call and judges it at wall time `wall_utime`.
    /// Counts the verdict; a mode error is also reported (log line and event, at most one a second).
    pub fn take_command(&mut self, wall_utime: i64) -> CommandVerdict {
        self.ticks += 1;
        let cmd = {
            let mut ib = lock(&self.inbox);
            self.stats.commands_received = ib.received;
            self.stats.commands_superseded = ib.superseded;
            self.stats.decode_errors = ib.decode_errors;
            ib.latest.take()
        };
        let verdict = judge(cmd.as_ref(), wall_utime, self.cfg.expire);
        match verdict {
            CommandVerdict::Apply(_) => self.stats.commands_applied += 1,
            CommandVerdict::Missing => self.stats.commands_missing += 1,
            CommandVerdict::Expired { .. } => self.stats.commands_expired += 1,
            CommandVerdict::ModeMismatch { expected, counts } => {
                self.stats.mode_errors += 1;
                let due = match self.last_mode_event {
                    None => true,
                    Some(t) => self.ticks.saturating_sub(t) >= 1000,
                };
                if due {
                    self.last_mode_event = Some(self.ticks);
                    let mut r = heapless::String::<120>::new();
                    let _ = write!(
                        r,
                        "moca-sim: command mode error: control_mode_expected {expected}, counts {counts:?} (want 4, [0, 0, 7]); zero torque"
                    );
                    eprintln!("{r} ({} so far)", self.stats.mode_errors);
                    self.publish_event(Event::SEVERITY_FAULT, 2, &r, wall_utime);
                }
            }
        }
        verdict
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

    /// The counters so far (receive counters as of the last [`PandaLcm::take_command`]).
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

/// The driver's judgement of one tick's command (pure; see the module documentation).
pub fn judge(cmd: Option<&PandaCommand>, wall_utime: i64, expire: Duration) -> CommandVerdict {
    let Some(c) = cmd else {
        return CommandVerdict::Missing;
    };
    let counts = [
        c.joint_position.len(),
        c.joint_velocity.len(),
        c.joint_torque.len(),
    ];
    if c.control_mode_expected != PandaStatus::CONTROL_MODE_TORQUE || counts != [0, 0, 7] {
        return CommandVerdict::ModeMismatch {
            expected: c.control_mode_expected,
            counts,
        };
    }
    let age_us = wall_utime.saturating_sub(c.utime);
    if age_us.unsigned_abs() as u128 > expire.as_micros() {
        return CommandVerdict::Expired { age_us };
    }
    let mut tau = [0.0; 7];
    tau.copy_from_slice(&c.joint_torque);
    CommandVerdict::Apply(ArmCommand { tau })
}

#[cfg(test)]
mod tests {
    use super::*;

    const E: Duration = Duration::from_millis(100);

    #[test]
    fn torque_command_in_time_is_applied() {
        let c = PandaCommand::torque(1_000_000, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
        match judge(Some(&c), 1_050_000, E) {
            CommandVerdict::Apply(a) => assert_eq!(a.tau[6], 7.0),
            v => panic!("{v:?}"),
        }
        assert_eq!(judge(None, 0, E), CommandVerdict::Missing);
    }

    #[test]
    fn older_or_newer_than_expire_is_dropped() {
        let c = PandaCommand::torque(1_000_000, &[0.0; 7]);
        assert_eq!(
            judge(Some(&c), 1_100_001, E),
            CommandVerdict::Expired { age_us: 100_001 }
        );
        assert_eq!(
            judge(Some(&c), 899_999, E),
            CommandVerdict::Expired { age_us: -100_001 }
        );
        assert!(matches!(
            judge(Some(&c), 1_100_000, E),
            CommandVerdict::Apply(_)
        ));
    }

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

    #[test]
    fn wrong_mode_or_counts_is_a_mode_error() {
        let mut c = PandaCommand::torque(0, &[0.0; 7]);
        c.control_mode_expected = PandaStatus::CONTROL_MODE_POSITION;
        assert!(matches!(
            judge(Some(&c), 0, E),
            CommandVerdict::ModeMismatch { expected: 1, .. }
        ));
        let mut c = PandaCommand::torque(0, &[0.0; 7]);
        c.joint_torque.pop();
        assert_eq!(
            judge(Some(&c), 0, E),
            CommandVerdict::ModeMismatch {
                expected: 4,
                counts: [0, 0, 6]
            }
        );
        let mut c = PandaCommand::torque(0, &[0.0; 7]);
        let _ = c.joint_position.push(0.0);
        assert!(matches!(
            judge(Some(&c), 0, E),
            CommandVerdict::ModeMismatch { .. }
        ));
    }
}
