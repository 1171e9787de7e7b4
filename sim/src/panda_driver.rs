//! The fake drake-franka-driver in torque mode: its control callback and its control loop as a
//! pure state machine ([`FakeDriver`]), without LCM, clocks or the world (the runner wires it:
//! [`crate::panda_lcm`], [`crate::runner`]).
//!
//! Source: RobotLocomotion/drake-franka-driver, `franka-driver/franka_driver.cc`, run with
//! `--control_mode=torque`: `PandaDriver::DoTorqueControl` (libfranka's 1 kHz control callback)
//! and `PandaDriver::ControlLoop` (its caller). Each behaviour names where it comes from:
//!
//! - Status every tick (`DoTorqueControl` calls `PublishRobotState` first): `utime` is the
//!   driver's wall clock, `std::chrono::system_clock` in microseconds since the Unix epoch
//!   ([`FakeDriver::wall_utime`]: the true wall clock plus the `--clock-offset-ms` of the fake
//!   driver's PC).
//! - Then it drains LCM (`while (lcm_.handleTimeout(0) > 0) {}`); `HandleCommandMessage` does
//!   `command_ = *command` for every message, so the newest wins. `command_` is NOT consumed by
//!   a tick: it is applied on every tick until a newer one replaces it or it expires
//!   ([`TorqueSource::Held`]).
//! - `--latch` (`if (!command_ && latch_) command_ = command_prev_;`): in torque mode
//!   `command_prev_` is never assigned (only `DoVelocityControl`, `DoPositionControl` and
//!   `DoPositionControlViaTorque` do `command_prev_ = command_`; `DoTorqueControl` only resets
//!   it, on expiry), so there is never a previous command to latch and the flag changes nothing
//!   in torque mode. [`FakeDriver`] keeps the same two fields and the same assignments.
//! - Expiry (`if (command_ && std::abs(now - command_->utime) > expire_usec_)`, `now` the wall
//!   clock, `expire_usec_` = `--expire_sec` x 1e6, default 0.1 s): warning "Torque command
//!   expiration! Engaging gravity compensation and damping controller.", `command_.reset()`,
//!   `command_prev_.reset()`. Judged against the command's own `utime`, not its arrival, and
//!   before the mode checks (an expired wrong-mode command only expires).
//! - No command (before the first one, or after an expiry, until a fresh one arrives): "Gravity
//!   compensation and damping controller", `tau = -kd * dq` with kd from
//!   `SetGainsForJointStiffnessErrorToTorque` ([`DRIVER_KD`]) times `--torque_kd_scale`
//!   ([`TorqueSource::Damping`]); FCI adds gravity itself (the world does, with
//!   `gravity_compensation`).
//! - A command that is not a torque command (`DRAKE_THROW_UNLESS` on `control_mode_expected ==
//!   CONTROL_MODE_TORQUE`, `num_joint_position == 0`, `num_joint_velocity == 0`,
//!   `num_joint_torque == kNdof`) throws inside the callback ([`DriverException::NotTorqueCommand`]).
//! - `ControlLoop`'s `catch (const std::exception& ex)`: every exception out of
//!   `robot_.control(...)`, the callback's and libfranka's (a reflex: joint position or velocity
//!   limit, torque or torque rate, a non-finite torque, a collision above the thresholds that
//!   `DoNonRealtimeControlSetup` sets with `setCollisionBehavior(--joint_torque_limit,
//!   --cartesian_force_limit)`, 100 Nm and 100 N by default: [`DriverException::Reflex`]) is
//!   logged ("Control loop exception: [...]", with the last and the current robot state),
//!   `command_.reset()`, "Running recovery", `robot_.automaticErrorRecovery()`; then
//!   `ControlLoop` returns, `DoMain` returns and the process exits: its status stream stops
//!   ([`FakeDriver::exception`], [`DriverTick::Down`]).
//! - Restart: not the driver's; a supervisor (systemd `Restart=`) starts a new process
//!   (`--restart-after-s`, [`DriverConfig::restart_after`]): no `command_`, no `command_prev_`,
//!   and messages sent while it was down are lost (nobody was subscribed)
//!   ([`DriverTick::Restarted`]).

use std::fmt;
use std::time::Duration;

use protocol::lcm::{PandaCommand, PandaStatus};

use crate::world::{CollisionThresholds, ReflexReason};

/// `SetGainsForJointStiffnessErrorToTorque`'s kd (Nm s/rad), before `--torque_kd_scale`.
pub const DRIVER_KD: [f64; 7] = [37.5, 50.0, 37.5, 25.0, 5.0, 3.75, 2.5];

/// The driver's flags that matter in torque mode (drake-franka-driver's defaults), and the
/// supervisor's and the PC's clock for the fake one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriverConfig {
    /// `--expire_sec` (0.1 s): a command whose utime differs more from the driver's wall clock
    /// is dropped.
    pub expire: Duration,
    /// `--torque_kd_scale` (1.0): scales [`DRIVER_KD`].
    pub torque_kd_scale: f64,
    /// `--latch` (false): see the module documentation (no effect in torque mode).
    pub latch: bool,
    /// `--joint_torque_limit` (100 Nm): collision threshold on every joint's external torque.
    pub joint_torque_limit: f64,
    /// `--cartesian_force_limit` (100): collision threshold on every component of the external
    /// wrench (N, Nm).
    pub cartesian_force_limit: f64,
    /// The fake driver's PC clock minus the true wall clock (us): shifts the status utime and
    /// the clock commands expire against (`--clock-offset-ms`, 0).
    pub clock_offset_us: i64,
    /// A supervisor restarts the driver this long after it exited (`--restart-after-s`; `None`:
    /// it stays down, as with no supervisor).
    pub restart_after: Option<Duration>,
}

impl Default for DriverConfig {
    fn default() -> Self {
        DriverConfig {
            expire: Duration::from_millis(100),
            torque_kd_scale: 1.0,
            latch: false,
            joint_torque_limit: 100.0,
            cartesian_force_limit: 100.0,
            clock_offset_us: 0,
            restart_after: None,
        }
    }
}

impl DriverConfig {
    /// The damping gains: [`DRIVER_KD`] x `torque_kd_scale`.
    pub fn kd(&self) -> [f64; 7] {
        DRIVER_KD.map(|k| k * self.torque_kd_scale)
    }

    /// The collision thresholds the driver sets (`DoNonRealtimeControlSetup`).
    pub fn collision_thresholds(&self) -> CollisionThresholds {
        CollisionThresholds::uniform(self.joint_torque_limit, self.cartesian_force_limit)
    }
}

/// `command_` as the driver holds it: what it checks and applies.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeldCommand {
    /// The command's utime (us since the epoch, by the sender's clock).
    pub utime: i64,
    /// `control_mode_expected`.
    pub control_mode_expected: i8,
    /// Counts of positions, velocities, torques.
    pub counts: [usize; 3],
    /// The torques (zeros past the count).
    pub tau: [f64; 7],
}

impl From<&PandaCommand> for HeldCommand {
    fn from(c: &PandaCommand) -> Self {
        let mut tau = [0.0; 7];
        for (t, &x) in tau.iter_mut().zip(c.joint_torque.iter()) {
            *t = x;
        }
        HeldCommand {
            utime: c.utime,
            control_mode_expected: c.control_mode_expected,
            counts: [
                c.joint_position.len(),
                c.joint_velocity.len(),
                c.joint_torque.len(),
            ],
            tau,
        }
    }
}

impl HeldCommand {
    /// The `DRAKE_THROW_UNLESS` checks of `DoTorqueControl`.
    pub fn is_torque_command(&self) -> bool {
        self.control_mode_expected == PandaStatus::CONTROL_MODE_TORQUE && self.counts == [0, 0, 7]
    }
}

/// What ended the control loop (`ControlLoop`'s catch).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DriverException {
    /// `DRAKE_THROW_UNLESS` in `DoTorqueControl`: not a torque-mode command.
    NotTorqueCommand {
        /// `control_mode_expected` of the command.
        expected: i8,
        /// Counts of positions, velocities, torques.
        counts: [usize; 3],
    },
    /// libfranka's ControlException: the arm went into kReflex.
    Reflex(ReflexReason),
}

impl fmt::Display for DriverException {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            DriverException::NotTorqueCommand { expected, counts } => write!(
                f,
                "DRAKE_THROW_UNLESS failed: command with control_mode_expected {expected} and counts (positions, velocities, torques) {counts:?}; torque mode wants 4 and [0, 0, 7]"
            ),
            DriverException::Reflex(r) => write!(f, "libfranka: control exception: reflex {r:?}"),
        }
    }
}

/// Where the torque of a tick came from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TorqueSource {
    /// The command that arrived this tick.
    Fresh,
    /// `command_` from an earlier tick, not yet expired.
    Held {
        /// The driver's wall clock minus its utime (us).
        age_us: i64,
    },
    /// The gravity compensation and damping controller: no command (yet, or any more).
    Damping {
        /// The command dropped as expired in this tick, if one was.
        expired: Option<Expiry>,
    },
}

/// A command dropped as expired.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Expiry {
    /// The driver's wall clock minus the command's utime (us).
    pub age_us: i64,
    /// It arrived in this very tick (else it was held from an earlier one).
    pub fresh: bool,
}

/// One tick of the fake driver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DriverTick {
    /// The callback returned a torque (Nm, gravity excluded).
    Torque {
        /// The torque.
        tau: [f64; 7],
        /// Where it came from.
        source: TorqueSource,
    },
    /// The callback threw: the caller logs it, runs the error recovery on the arm; the driver
    /// has exited (no status from this tick on).
    Exception(DriverException),
    /// The driver is not running (it exited; no restart yet): no status, no torque; a command
    /// received is lost.
    Down,
    /// A supervisor started the driver again in this tick: the arm gets no torque in this tick,
    /// the status stream resumes at its end; a command received is lost (it arrived before the
    /// new process subscribed).
    Restarted,
}

/// What the driver counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DriverStats {
    /// Ticks that applied a command that arrived in the tick.
    pub fresh: u64,
    /// Ticks that applied a held command (arrived earlier, not expired).
    pub held: u64,
    /// Ticks of the damping controller.
    pub damping: u64,
    /// Commands dropped as expired (fresh or held).
    pub expired: u64,
    /// Exceptions (each ends the process).
    pub exits: u64,
    /// Restarts by the supervisor.
    pub restarts: u64,
    /// Commands received while the driver was down (lost).
    pub lost: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    Running,
    Down {
        /// True wall clock of the exit (us).
        since: i64,
        why: DriverException,
    },
}

/// drake-franka-driver's torque-mode control loop (see the module documentation).
#[derive(Debug, Clone)]
pub struct FakeDriver {
    cfg: DriverConfig,
    kd: [f64; 7],
    state: State,
    command: Option<HeldCommand>,
    command_prev: Option<HeldCommand>,
    stats: DriverStats,
}

impl FakeDriver {
    /// A driver that has just started (no command yet).
    pub fn new(cfg: DriverConfig) -> FakeDriver {
        FakeDriver {
            kd: cfg.kd(),
            cfg,
            state: State::Running,
            command: None,
            command_prev: None,
            stats: DriverStats::default(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &DriverConfig {
        &self.cfg
    }

    /// The counters so far.
    pub fn stats(&self) -> DriverStats {
        self.stats
    }

    /// True while the driver process runs (publishes statuses).
    pub fn is_running(&self) -> bool {
        self.state == State::Running
    }

    /// Why the driver is down, and since when (true wall clock, us); `None` while it runs.
    pub fn down(&self) -> Option<(DriverException, i64)> {
        match self.state {
            State::Running => None,
            State::Down { since, why } => Some((why, since)),
        }
    }

    /// `command_` (the command it applies while it does not expire).
    pub fn command(&self) -> Option<&HeldCommand> {
        self.command.as_ref()
    }

    /// The driver's wall clock at true wall time `true_wall` (us since the epoch): what it
    /// stamps statuses with and judges expiry against.
    pub fn wall_utime(&self, true_wall: i64) -> i64 {
        true_wall.saturating_add(self.cfg.clock_offset_us)
    }

    /// One FCI tick after the status was published: `incoming` is the newest command received
    /// since the last tick, `true_wall` the true wall clock (us since the epoch), `dq` the
    /// arm's joint velocities (rad/s) of the state the status carried.
    pub fn step(
        &mut self,
        incoming: Option<&PandaCommand>,
        true_wall: i64,
        dq: &[f64; 7],
    ) -> DriverTick {
        if let State::Down { since, .. } = self.state {
            self.stats.lost += incoming.is_some() as u64;
            let due = self.cfg.restart_after.is_some_and(|r| {
                true_wall.saturating_sub(since) >= r.as_micros().min(i64::MAX as u128) as i64
            });
            if !due {
                return DriverTick::Down;
            }
            // a new process: nothing held, nothing to latch
            self.state = State::Running;
            self.command = None;
            self.command_prev = None;
            self.stats.restarts += 1;
            return DriverTick::Restarted;
        }
        // HandleCommandMessage: command_ = *command (the newest of the drained ones)
        let fresh = incoming.is_some();
        if let Some(c) = incoming {
            self.command = Some(HeldCommand::from(c));
        }
        if self.command.is_none() && self.cfg.latch {
            self.command = self.command_prev;
        }
        let now = self.wall_utime(true_wall);
        let mut expired = None;
        if let Some(c) = &self.command {
            let age_us = now.saturating_sub(c.utime);
            if age_us.unsigned_abs() as u128 > self.cfg.expire.as_micros() {
                expired = Some(Expiry { age_us, fresh });
                self.command = None;
                self.command_prev = None;
                self.stats.expired += 1;
            }
        }
        let Some(c) = self.command else {
            self.stats.damping += 1;
            let mut tau = [0.0; 7];
            for ((t, k), v) in tau.iter_mut().zip(&self.kd).zip(dq) {
                *t = -k * v;
            }
            return DriverTick::Torque {
                tau,
                source: TorqueSource::Damping { expired },
            };
        };
        if !c.is_torque_command() {
            let e = DriverException::NotTorqueCommand {
                expected: c.control_mode_expected,
                counts: c.counts,
            };
            self.exception(e, true_wall);
            return DriverTick::Exception(e);
        }
        let source = if fresh {
            self.stats.fresh += 1;
            TorqueSource::Fresh
        } else {
            self.stats.held += 1;
            TorqueSource::Held {
                age_us: now.saturating_sub(c.utime),
            }
        };
        DriverTick::Torque { tau: c.tau, source }
    }

    /// `ControlLoop`'s catch at true wall time `true_wall`: `command_.reset()`, and the process
    /// exits (the caller logs the state and runs the arm's error recovery). Ignored while down.
    pub fn exception(&mut self, why: DriverException, true_wall: i64) {
        if self.state != State::Running {
            return;
        }
        self.command = None;
        self.stats.exits += 1;
        self.state = State::Down {
            since: true_wall,
            why,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T0: i64 = 1_700_000_000_000_000;
    const MS: i64 = 1000;

    fn drv(f: impl FnOnce(&mut DriverConfig)) -> FakeDriver {
        let mut c = DriverConfig::default();
        f(&mut c);
        FakeDriver::new(c)
    }

    fn tau(t: &DriverTick) -> [f64; 7] {
        match t {
            DriverTick::Torque { tau, .. } => *tau,
            t => panic!("no torque: {t:?}"),
        }
    }

    fn damping(kd: &[f64; 7], dq: &[f64; 7]) -> [f64; 7] {
        let mut t = [0.0; 7];
        for ((t, k), v) in t.iter_mut().zip(kd).zip(dq) {
            *t = -k * v;
        }
        t
    }

    const DQ: [f64; 7] = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7];
    const TAU: [f64; 7] = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0];

    #[test]
    fn before_the_first_command_the_driver_damps() {
        let mut d = drv(|_| {});
        let t = d.step(None, T0, &DQ);
        assert_eq!(
            t,
            DriverTick::Torque {
                tau: damping(&DRIVER_KD, &DQ),
                source: TorqueSource::Damping { expired: None }
            }
        );
        assert_eq!(tau(&t)[1], 10.0);
        // --torque-kd-scale scales the gains
        let mut d = drv(|c| c.torque_kd_scale = 2.0);
        assert_eq!(tau(&d.step(None, T0, &DQ))[0], -7.5);
        assert_eq!(d.stats().damping, 1);
    }

    #[test]
    fn a_command_not_renewed_is_applied_until_it_expires_then_damping() {
        let mut d = drv(|_| {});
        let c = PandaCommand::torque(T0, &TAU);
        assert_eq!(
            d.step(Some(&c), T0 + MS, &DQ),
            DriverTick::Torque {
                tau: TAU,
                source: TorqueSource::Fresh
            }
        );
        // not consumed: applied every tick, up to 100 ms after its utime (inclusive)
        for k in 2..=100 {
            let t = d.step(None, T0 + k * MS, &DQ);
            assert_eq!(
                t,
                DriverTick::Torque {
                    tau: TAU,
                    source: TorqueSource::Held { age_us: k * MS }
                },
                "tick {k}"
            );
        }
        // one microsecond later: expired, dropped, damping from then on
        let t = d.step(None, T0 + 100 * MS + 1, &DQ);
        assert_eq!(
            t,
            DriverTick::Torque {
                tau: damping(&DRIVER_KD, &DQ),
                source: TorqueSource::Damping {
                    expired: Some(Expiry {
                        age_us: 100 * MS + 1,
                        fresh: false
                    })
                }
            }
        );
        assert!(d.command().is_none());
        let t = d.step(None, T0 + 102 * MS, &[0.0; 7]);
        assert_eq!(
            t,
            DriverTick::Torque {
                tau: [0.0; 7],
                source: TorqueSource::Damping { expired: None }
            }
        );
        let s = d.stats();
        assert_eq!((s.fresh, s.held, s.expired, s.damping), (1, 99, 1, 2));
    }

    #[test]
    fn a_fresh_command_after_expiry_is_applied_again() {
        let mut d = drv(|_| {});
        d.step(Some(&PandaCommand::torque(T0, &TAU)), T0, &DQ);
        assert!(matches!(
            d.step(None, T0 + 200 * MS, &DQ),
            DriverTick::Torque {
                source: TorqueSource::Damping { expired: Some(_) },
                ..
            }
        ));
        let c = PandaCommand::torque(T0 + 300 * MS, &[0.5; 7]);
        assert_eq!(
            d.step(Some(&c), T0 + 300 * MS, &DQ),
            DriverTick::Torque {
                tau: [0.5; 7],
                source: TorqueSource::Fresh
            }
        );
        assert_eq!(tau(&d.step(None, T0 + 301 * MS, &DQ)), [0.5; 7]);
    }

    #[test]
    fn a_command_too_old_or_too_new_on_arrival_expires_at_once() {
        let mut d = drv(|_| {});
        for skew in [-100 * MS - 1, 100 * MS + 1] {
            let c = PandaCommand::torque(T0 - skew, &TAU);
            assert_eq!(
                d.step(Some(&c), T0, &DQ),
                DriverTick::Torque {
                    tau: damping(&DRIVER_KD, &DQ),
                    source: TorqueSource::Damping {
                        expired: Some(Expiry {
                            age_us: skew,
                            fresh: true
                        })
                    }
                }
            );
        }
        // exactly at the limit: applied
        let c = PandaCommand::torque(T0 - 100 * MS, &TAU);
        assert_eq!(tau(&d.step(Some(&c), T0, &DQ)), TAU);
    }

    #[test]
    fn latch_has_nothing_to_latch_in_torque_mode() {
        // DoTorqueControl never assigns command_prev_ and resets it on expiry: with --latch the
        // driver behaves exactly as without it, tick for tick.
        let run = |latch| {
            let mut d = drv(|c| c.latch = latch);
            let c = PandaCommand::torque(T0, &TAU);
            let mut out = vec![d.step(None, T0 - 5 * MS, &DQ)];
            out.push(d.step(Some(&c), T0, &DQ));
            for k in 1..=150 {
                out.push(d.step(None, T0 + k * MS, &DQ));
            }
            (out, d.stats())
        };
        let (with, s) = run(true);
        assert_eq!(run(false), (with.clone(), s));
        // before the first command and after the expiry: damping, not the old command
        assert_eq!(tau(&with[0]), damping(&DRIVER_KD, &DQ));
        assert_eq!(tau(&with[151]), damping(&DRIVER_KD, &DQ));
        assert_eq!(s.expired, 1);
    }

    #[test]
    fn a_wrong_mode_command_is_an_exception_and_ends_the_stream() {
        let mut bad = PandaCommand::torque(T0, &TAU);
        bad.control_mode_expected = PandaStatus::CONTROL_MODE_POSITION;
        let mut six = PandaCommand::torque(T0, &TAU);
        six.joint_torque.pop();
        let mut with_v = PandaCommand::torque(T0, &TAU);
        let _ = with_v.joint_velocity.push(0.0);
        for (c, expected, counts) in [
            (&bad, 1, [0, 0, 7]),
            (&six, 4, [0, 0, 6]),
            (&with_v, 4, [0, 1, 7]),
        ] {
            let mut d = drv(|_| {});
            d.step(Some(&PandaCommand::torque(T0, &TAU)), T0, &DQ);
            let e = DriverException::NotTorqueCommand { expected, counts };
            assert_eq!(d.step(Some(c), T0 + MS, &DQ), DriverTick::Exception(e));
            assert!(!d.is_running());
            assert_eq!(d.down(), Some((e, T0 + MS)));
            assert!(d.command().is_none(), "command_.reset()");
            // the process is gone: no torque, no status, commands lost, no restart without one
            let good = PandaCommand::torque(T0 + 2 * MS, &TAU);
            for k in 2..2000 {
                assert_eq!(d.step(Some(&good), T0 + k * MS, &DQ), DriverTick::Down);
            }
            assert_eq!(
                (d.stats().exits, d.stats().lost, d.stats().restarts),
                (1, 1998, 0)
            );
        }
    }

    #[test]
    fn an_expired_wrong_mode_command_only_expires() {
        // the expiry check comes before DRAKE_THROW_UNLESS
        let mut d = drv(|_| {});
        let mut bad = PandaCommand::torque(T0 - 500 * MS, &TAU);
        bad.control_mode_expected = PandaStatus::CONTROL_MODE_VELOCITY;
        assert!(matches!(
            d.step(Some(&bad), T0, &DQ),
            DriverTick::Torque {
                source: TorqueSource::Damping { expired: Some(_) },
                ..
            }
        ));
        assert!(d.is_running());
    }

    #[test]
    fn a_reflex_ends_the_stream() {
        let mut d = drv(|_| {});
        d.step(Some(&PandaCommand::torque(T0, &TAU)), T0, &DQ);
        let r = ReflexReason::JointPositionLimit {
            joint: 5,
            limit: 3.7525,
        };
        d.exception(DriverException::Reflex(r), T0 + MS);
        assert_eq!(d.down(), Some((DriverException::Reflex(r), T0 + MS)));
        assert_eq!(d.step(None, T0 + 2 * MS, &DQ), DriverTick::Down);
        // a second exception while down changes nothing
        d.exception(
            DriverException::Reflex(ReflexReason::NonFiniteCommand),
            T0 + 3 * MS,
        );
        assert_eq!(d.stats().exits, 1);
        assert_eq!(d.down().unwrap().0, DriverException::Reflex(r));
    }

    #[test]
    fn a_supervisor_restarts_the_driver_after_s_with_nothing_held() {
        let mut d = drv(|c| c.restart_after = Some(Duration::from_millis(500)));
        d.step(Some(&PandaCommand::torque(T0, &TAU)), T0, &DQ);
        d.exception(DriverException::Reflex(ReflexReason::NonFiniteCommand), T0);
        let c = PandaCommand::torque(T0 + 400 * MS, &TAU);
        assert_eq!(d.step(Some(&c), T0 + 499 * MS, &DQ), DriverTick::Down);
        // 500 ms after the exit: a new process; the command of that tick is lost too
        assert_eq!(d.step(Some(&c), T0 + 500 * MS, &DQ), DriverTick::Restarted);
        assert!(d.is_running() && d.command().is_none());
        // nothing held: damping until a fresh command
        assert_eq!(
            d.step(None, T0 + 501 * MS, &DQ),
            DriverTick::Torque {
                tau: damping(&DRIVER_KD, &DQ),
                source: TorqueSource::Damping { expired: None }
            }
        );
        let c = PandaCommand::torque(T0 + 502 * MS, &[0.25; 7]);
        assert_eq!(tau(&d.step(Some(&c), T0 + 502 * MS, &DQ)), [0.25; 7]);
        let s = d.stats();
        assert_eq!((s.exits, s.restarts, s.lost), (1, 1, 2));
        // and it can exit and restart again
        d.exception(
            DriverException::Reflex(ReflexReason::NonFiniteCommand),
            T0 + 600 * MS,
        );
        assert_eq!(d.step(None, T0 + 1100 * MS, &DQ), DriverTick::Restarted);
        assert_eq!(d.stats().restarts, 2);
    }

    #[test]
    fn a_clock_offset_shifts_the_stamped_utime_and_the_expiry_judgement() {
        let off = 300 * MS;
        let mut d = drv(|c| c.clock_offset_us = off);
        assert_eq!(d.wall_utime(T0), T0 + off);
        let mut n = drv(|c| c.clock_offset_us = -off);
        assert_eq!(n.wall_utime(T0), T0 - off);
        // a sender stamping with the true wall clock is 300 ms off: every command expires
        let own = PandaCommand::torque(T0, &TAU);
        for d in [&mut d, &mut n] {
            assert!(matches!(
                d.step(Some(&own), T0, &DQ),
                DriverTick::Torque {
                    source: TorqueSource::Damping {
                        expired: Some(Expiry { fresh: true, .. })
                    },
                    ..
                }
            ));
        }
        // a sender copying the status utime (the driver's clock) is in time, and the command
        // is held until 100 ms past that utime by the driver's clock
        let copy = PandaCommand::torque(d.wall_utime(T0), &TAU);
        assert_eq!(tau(&d.step(Some(&copy), T0, &DQ)), TAU);
        assert_eq!(tau(&d.step(None, T0 + 100 * MS, &DQ)), TAU);
        assert!(matches!(
            d.step(None, T0 + 100 * MS + 1, &DQ),
            DriverTick::Torque {
                source: TorqueSource::Damping {
                    expired: Some(Expiry {
                        age_us: 100_001,
                        fresh: false
                    })
                },
                ..
            }
        ));
    }
}
