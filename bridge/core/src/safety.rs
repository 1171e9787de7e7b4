//! Safety supervision as pure logic: watchdogs, latched faults, the
//! emergency-stop input and the enable output.
//!
//! The control loop reports what it sees ([`Supervisor::on_status`],
//! [`Supervisor::on_heartbeat`], [`Supervisor::report`]) and asks once per
//! tick ([`Supervisor::check`]) whether it may command the robot. Any fault
//! latches: the loop then sends the stop command (quick stop to the drives,
//! no torque command to the arm, so its driver falls to zero torque) until an
//! explicit [`Supervisor::resume`] succeeds, which it does only once the cause
//! is gone. The first fault is kept with a reason a person can act on.
//!
//! Time is a monotonic microsecond count passed in by the caller, so every
//! watchdog is testable without clocks. No allocation, no panic, bounded time.

use core::fmt;

use embedded_hal::digital::{InputPin, OutputPin, PinState};

use crate::drives::N_DRIVES;

/// What went wrong.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// No arm status for longer than the status timeout.
    StatusTimeout { age_us: u64, timeout_us: u64 },
    /// A drive's heartbeat stopped.
    HeartbeatLost {
        node_id: u8,
        age_us: u64,
        timeout_us: u64,
    },
    /// A drive sent an emergency message.
    Emcy {
        node_id: u8,
        error_code: u16,
        error_register: u8,
    },
    /// A drive left "operation enabled" (CiA 402 statusword).
    DriveNotEnabled { node_id: u8, statusword: u16 },
    /// A configured drive sent a boot-up message: it rebooted (a brown-out, a reset).
    DriveRebooted { node_id: u8 },
    /// The base's CAN bus: bus-off, a controller or transceiver fault, the interface down or
    /// gone ([`crate::can_errors`]; error frames at warning or passive level are no fault).
    CanBus(crate::can_errors::CanFault),
    /// The emergency-stop input is active.
    EmergencyStop,
    /// The emergency-stop input could not be read (treated as pressed).
    EmergencyStopUnreadable,
    /// The enable output could not be driven.
    EnableOutputFailed,
    /// An input was NaN or infinite.
    NonFiniteInput { what: &'static str },
    /// An input was outside its allowed range.
    OutOfRange {
        what: &'static str,
        value: f64,
        limit: f64,
    },
    /// A stop was requested (LCM MOCA_STOP, SIGINT/SIGTERM, the operator).
    StopRequested { by: &'static str },
    /// Joint `joint` (0-based) moved towards its limit into the guard band: stopped under
    /// control before the arm's own joint-limit reflex.
    JointLimit { joint: u8, q: f64, limit: f64 },
    /// Two publishers on the arm's status channel: interleaved, inconsistent streams.
    ArmStatusConflict,
    /// The controller could not compute a command (refused input, a singular WBC).
    Controller {
        status: controller::controller::Status,
    },
    /// The arm's driver is not in a mode that accepts torque commands (libfranka robot mode,
    /// drake numbering: 1 idle and 2 move do; 4 is a reflex, 5 user stopped, 6 automatic error
    /// recovery, 3 guiding, 0 other).
    ArmMode { robot_mode: i8 },
}

/// A name and a hint for a libfranka robot mode (drake `lcmt_panda_status.robot_mode`).
fn robot_mode_hint(mode: i8) -> (&'static str, &'static str) {
    match mode {
        0 => ("other", "check the arm's state in Franka Desk"),
        3 => ("guiding", "release the guiding button"),
        4 => (
            "reflex",
            "the arm stopped on a collision or limit: clear the cause, run automatic error recovery",
        ),
        5 => (
            "user stopped",
            "release the arm's user stop (the external activation device)",
        ),
        6 => (
            "automatic error recovery",
            "wait for the recovery to end",
        ),
        _ => ("unknown", "check the driver and the arm"),
    }
}

impl FaultKind {
    /// The `wholebody_status.FAULT_*` bit of this fault (for MOCA_STATUS and MOCA_EVENT).
    pub fn code(&self) -> i32 {
        use protocol::lcm::moca::WholebodyStatus as W;
        match self {
            FaultKind::StatusTimeout { .. } => W::FAULT_ARM_STALE,
            FaultKind::HeartbeatLost { .. } => W::FAULT_DRIVE_HEARTBEAT,
            FaultKind::Emcy { .. } => W::FAULT_DRIVE_EMCY,
            FaultKind::DriveNotEnabled { .. } | FaultKind::DriveRebooted { .. } => {
                W::FAULT_DRIVE_STATE
            }
            FaultKind::CanBus(_) => W::FAULT_CAN_BUS,
            FaultKind::EmergencyStop
            | FaultKind::EmergencyStopUnreadable
            | FaultKind::EnableOutputFailed => W::FAULT_ESTOP,
            FaultKind::NonFiniteInput { .. } | FaultKind::OutOfRange { .. } => {
                W::FAULT_ARM_NON_FINITE
            }
            FaultKind::ArmMode { .. } => W::FAULT_ARM_MODE,
            // FAULT_ESTOP is "stop command / emergency stop" in wholebody_status.lcm: a stop
            // command (or a signal) is told apart from a fault by RUN_STOPPED, not by the flag.
            FaultKind::StopRequested { .. } => W::FAULT_ESTOP,
            FaultKind::Controller { .. } => W::FAULT_CONTROLLER,
            FaultKind::JointLimit { .. } => W::FAULT_ARM_JOINT_LIMIT,
            FaultKind::ArmStatusConflict => W::FAULT_ARM_CONFLICT,
        }
    }
}

impl fmt::Display for FaultKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            FaultKind::StatusTimeout { age_us, timeout_us } => write!(
                f,
                "no arm status for {:.1} ms (timeout {:.1} ms): is the Franka driver running and is the LCM network up?",
                age_us as f64 / 1e3,
                timeout_us as f64 / 1e3
            ),
            FaultKind::HeartbeatLost {
                node_id,
                age_us,
                timeout_us,
            } => write!(
                f,
                "drive {node_id} heartbeat lost: silent for {} ms (consumer time {} ms): check its power and CAN cable",
                age_us / 1000,
                timeout_us / 1000
            ),
            FaultKind::Emcy {
                node_id,
                error_code,
                error_register,
            } => write!(
                f,
                "drive {node_id} emergency: error code 0x{error_code:04X}, error register 0x{error_register:02X}: see the drive's manual, clear the cause, then resume"
            ),
            FaultKind::DriveNotEnabled {
                node_id,
                statusword,
            } => write!(
                f,
                "drive {node_id} left operation enabled (statusword 0x{statusword:04X}): check its fault, then resume (fault reset)"
            ),
            FaultKind::DriveRebooted { node_id } => write!(
                f,
                "drive {node_id} rebooted (boot-up mid-run: check its supply): configured again, MOCA_RESUME re-enables it"
            ),
            FaultKind::CanBus(k) => write!(f, "{k}"),
            FaultKind::EmergencyStop => {
                write!(f, "emergency stop pressed: release it, then resume")
            }
            FaultKind::EmergencyStopUnreadable => write!(
                f,
                "emergency-stop input cannot be read (treated as pressed): check the GPIO line"
            ),
            FaultKind::EnableOutputFailed => write!(
                f,
                "the enable output cannot be driven: check the GPIO line"
            ),
            FaultKind::NonFiniteInput { what } => {
                write!(f, "non-finite value in {what}: input refused")
            }
            FaultKind::OutOfRange { what, value, limit } => {
                write!(f, "{what} = {value} is beyond its limit {limit}: input refused")
            }
            FaultKind::StopRequested { by } => write!(f, "stop requested by {by}"),
            FaultKind::ArmStatusConflict => write!(
                f,
                "two publishers on the arm's status channel (interleaved, inconsistent PANDA_STATUS streams): find the second one (lcm-spy shows the channel's rate) before resuming"
            ),
            FaultKind::JointLimit { joint, q, limit } => write!(
                f,
                "joint {} at {q:.3} rad moved to within {:.3} rad of its limit {limit:.4}: stopped before the arm's joint-limit reflex; move the target so the arm can leave the limit, then resume",
                joint + 1,
                (limit - q).abs()
            ),
            FaultKind::Controller { status } => write!(
                f,
                "the controller could not compute a command ({status:?}): the arm is stopped under control; check the target and the pose, then resume"
            ),
            FaultKind::ArmMode { robot_mode } => {
                let (name, hint) = robot_mode_hint(robot_mode);
                write!(
                    f,
                    "the arm is not in torque mode (robot_mode = {robot_mode}, {name}): {hint}, then resume"
                )
            }
        }
    }
}

/// A latched fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    pub kind: FaultKind,
    /// When it was detected, µs (the caller's clock).
    pub at_us: u64,
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.kind)
    }
}

/// Why a resume was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ResumeError {
    /// Nothing to resume from.
    NotFaulted,
    /// The cause is still there.
    StillFaulty(FaultKind),
    /// The resume request does not acknowledge the latched fault: `latched` are its
    /// `WholebodyStatus::FAULT_*` bits, `acknowledged` those the request named.
    NotAcknowledged { latched: i32, acknowledged: i32 },
}

/// A resume request that acknowledges every fault (in-process callers: the demo, the tests).
pub const ACK_ALL: i32 = -1;

impl fmt::Display for ResumeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ResumeError::NotFaulted => write!(f, "not in a fault"),
            ResumeError::StillFaulty(k) => write!(f, "cannot resume: {k}"),
            ResumeError::NotAcknowledged {
                latched,
                acknowledged,
            } => write!(
                f,
                "MOCA_RESUME acknowledges faults 0x{acknowledged:x}, but the latched fault is 0x{latched:x}: send acknowledge_faults covering it (wholebody_status FAULT_* bits, as MOCA_STATUS fault_flags shows)"
            ),
        }
    }
}

/// The supervisor's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum State {
    /// Not started: outputs disabled, watchdogs not armed.
    Idle,
    /// Commanding the robot.
    Running,
    /// Stopped by a latched fault.
    Faulted(Fault),
}

/// What the loop must do this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Command the robot.
    Run,
    /// Send the stop command. `new` is true on the tick the fault latched
    /// (publish the event and log the reason then).
    Stop { fault: Fault, new: bool },
    /// Not started.
    Idle,
}

/// Watchdog times.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SafetyConfig {
    /// Longest allowed gap between arm status messages, µs.
    pub status_timeout_us: u64,
    /// Consumer heartbeat time of the drives, µs.
    pub heartbeat_timeout_us: u64,
    /// Level of the emergency-stop input when pressed (active low for a
    /// normally-closed contact, so a broken wire also stops).
    pub estop_active: PinState,
}

/// A pin that does not exist: the emergency stop is never pressed, and
/// enabling does nothing (for the sim and the demo).
#[derive(Debug, Default, Clone, Copy)]
pub struct NoPin;

impl embedded_hal::digital::ErrorType for NoPin {
    type Error = core::convert::Infallible;
}

impl InputPin for NoPin {
    fn is_high(&mut self) -> Result<bool, Self::Error> {
        Ok(true)
    }
    fn is_low(&mut self) -> Result<bool, Self::Error> {
        Ok(false)
    }
}

impl OutputPin for NoPin {
    fn set_low(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
    fn set_high(&mut self) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// A pin that is configured or not: `Absent` behaves as [`NoPin`] (the e-stop never pressed,
/// enabling drives nothing), `Present` is the real pin. `moca run` builds its supervisor on
/// these, so one loop type serves a robot with GPIO and a bench without.
#[derive(Debug)]
pub enum MaybePin<P> {
    /// Not configured.
    Absent,
    /// The configured pin.
    Present(P),
}

impl<P> MaybePin<P> {
    /// A pin is configured.
    pub fn is_present(&self) -> bool {
        matches!(self, MaybePin::Present(_))
    }
    /// The pin, if configured.
    pub fn into_inner(self) -> Option<P> {
        match self {
            MaybePin::Absent => None,
            MaybePin::Present(p) => Some(p),
        }
    }
}

impl<P: embedded_hal::digital::ErrorType> embedded_hal::digital::ErrorType for MaybePin<P> {
    type Error = P::Error;
}

impl<P: InputPin> InputPin for MaybePin<P> {
    fn is_high(&mut self) -> Result<bool, Self::Error> {
        match self {
            MaybePin::Absent => Ok(true),
            MaybePin::Present(p) => p.is_high(),
        }
    }
    fn is_low(&mut self) -> Result<bool, Self::Error> {
        match self {
            MaybePin::Absent => Ok(false),
            MaybePin::Present(p) => p.is_low(),
        }
    }
}

impl<P: OutputPin> OutputPin for MaybePin<P> {
    fn set_low(&mut self) -> Result<(), Self::Error> {
        match self {
            MaybePin::Absent => Ok(()),
            MaybePin::Present(p) => p.set_low(),
        }
    }
    fn set_high(&mut self) -> Result<(), Self::Error> {
        match self {
            MaybePin::Absent => Ok(()),
            MaybePin::Present(p) => p.set_high(),
        }
    }
}

/// Why the configured e-stop or enable pin could not be had.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct PinError {
    /// `safety.estop` or `safety.enable`.
    pub field: &'static str,
    /// What went wrong, for a person.
    pub reason: String,
}

/// The safety supervisor. `E` is the emergency-stop input, `O` the enable
/// output (high = the robot may move).
#[derive(Debug)]
pub struct Supervisor<E, O> {
    cfg: SafetyConfig,
    estop: E,
    enable: O,
    state: State,
    /// The fault has been returned with `new: true` once.
    announced: bool,
    last_status_us: u64,
    drives: heapless::Vec<(u8, u64), N_DRIVES>,
    enable_level: Option<bool>,
    /// Faults that happened while already faulted (not latched, counted).
    suppressed: u32,
}

impl<E: InputPin, O: OutputPin> Supervisor<E, O> {
    /// A supervisor for the drives `node_ids` (at most [`N_DRIVES`]; extra ones are ignored).
    /// The enable output is driven low at once.
    pub fn new(cfg: SafetyConfig, estop: E, enable: O, node_ids: &[u8]) -> Self {
        let mut drives = heapless::Vec::new();
        for &id in node_ids.iter().take(N_DRIVES) {
            let _ = drives.push((id, 0));
        }
        let mut s = Supervisor {
            cfg,
            estop,
            enable,
            state: State::Idle,
            announced: true,
            last_status_us: 0,
            drives,
            enable_level: None,
            suppressed: 0,
        };
        let _ = s.drive_enable(false);
        s
    }

    /// The current state.
    pub fn state(&self) -> State {
        self.state
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<Fault> {
        match self.state {
            State::Faulted(f) => Some(f),
            _ => None,
        }
    }

    /// Faults seen while already faulted.
    pub fn suppressed(&self) -> u32 {
        self.suppressed
    }

    /// Release the pins.
    pub fn release(self) -> (E, O) {
        (self.estop, self.enable)
    }

    fn drive_enable(&mut self, on: bool) -> Result<(), ()> {
        if self.enable_level == Some(on) {
            return Ok(());
        }
        let r = if on {
            self.enable.set_high()
        } else {
            self.enable.set_low()
        };
        match r {
            Ok(()) => {
                self.enable_level = Some(on);
                Ok(())
            }
            Err(_) => {
                self.enable_level = None;
                Err(())
            }
        }
    }

    fn estop_pressed(&mut self) -> Result<bool, ()> {
        let high = self.estop.is_high().map_err(|_| ())?;
        Ok(match self.cfg.estop_active {
            PinState::High => high,
            PinState::Low => !high,
        })
    }

    /// The first active cause at `now_us`, if any (e-stop, status, heartbeats).
    fn active_cause(&mut self, now_us: u64) -> Option<FaultKind> {
        match self.estop_pressed() {
            Err(()) => return Some(FaultKind::EmergencyStopUnreadable),
            Ok(true) => return Some(FaultKind::EmergencyStop),
            Ok(false) => {}
        }
        let age = now_us.saturating_sub(self.last_status_us);
        if age > self.cfg.status_timeout_us {
            return Some(FaultKind::StatusTimeout {
                age_us: age,
                timeout_us: self.cfg.status_timeout_us,
            });
        }
        for &(node_id, last) in &self.drives {
            let age = now_us.saturating_sub(last);
            if age > self.cfg.heartbeat_timeout_us {
                return Some(FaultKind::HeartbeatLost {
                    node_id,
                    age_us: age,
                    timeout_us: self.cfg.heartbeat_timeout_us,
                });
            }
        }
        None
    }

    /// Arm the watchdogs and start running, as if a status and every
    /// heartbeat had just arrived. Refused (with the cause) when the
    /// emergency stop is pressed.
    pub fn start(&mut self, now_us: u64) -> Result<(), ResumeError> {
        self.last_status_us = now_us;
        for d in self.drives.iter_mut() {
            d.1 = now_us;
        }
        self.go(now_us)
    }

    fn go(&mut self, now_us: u64) -> Result<(), ResumeError> {
        if let Some(cause) = self.active_cause(now_us) {
            return Err(ResumeError::StillFaulty(cause));
        }
        if self.drive_enable(true).is_err() {
            return Err(ResumeError::StillFaulty(FaultKind::EnableOutputFailed));
        }
        self.state = State::Running;
        Ok(())
    }

    /// An arm status arrived at `now_us`. Returns the silence it ends (µs) when that was
    /// longer than the status timeout: the stream stopped and came back (a driver restart).
    pub fn on_status(&mut self, now_us: u64) -> Option<u64> {
        let gap = now_us.saturating_sub(self.last_status_us);
        self.last_status_us = now_us;
        (gap > self.cfg.status_timeout_us).then_some(gap)
    }

    /// A heartbeat from `node_id` arrived (a drive that reports a state other
    /// than operational while running is a fault the loop reports).
    pub fn on_heartbeat(&mut self, node_id: u8, now_us: u64) {
        if let Some(d) = self.drives.iter_mut().find(|d| d.0 == node_id) {
            d.1 = now_us;
        }
    }

    /// Report a fault seen by the loop (EMCY, statusword, CAN error, bad input, stop request).
    pub fn report(&mut self, kind: FaultKind, now_us: u64) {
        match self.state {
            State::Running | State::Idle => {
                self.state = State::Faulted(Fault {
                    kind,
                    at_us: now_us,
                });
                self.announced = false;
                let _ = self.drive_enable(false);
            }
            State::Faulted(_) => self.suppressed = self.suppressed.saturating_add(1),
        }
    }

    /// Check `values` for NaN/inf; a bad one latches [`FaultKind::NonFiniteInput`].
    /// Returns whether they were all finite.
    pub fn check_finite(&mut self, what: &'static str, values: &[f64], now_us: u64) -> bool {
        if values.iter().all(|v| v.is_finite()) {
            true
        } else {
            self.report(FaultKind::NonFiniteInput { what }, now_us);
            false
        }
    }

    /// Check |value| <= limit; otherwise latch [`FaultKind::OutOfRange`].
    pub fn check_range(&mut self, what: &'static str, value: f64, limit: f64, now_us: u64) -> bool {
        if value.is_finite() && value.abs() <= limit {
            true
        } else if !value.is_finite() {
            self.report(FaultKind::NonFiniteInput { what }, now_us);
            false
        } else {
            self.report(FaultKind::OutOfRange { what, value, limit }, now_us);
            false
        }
    }

    /// Once per tick: run the watchdogs and the emergency stop, and say what to do.
    pub fn check(&mut self, now_us: u64) -> Verdict {
        if self.state == State::Running {
            if let Some(cause) = self.active_cause(now_us) {
                self.report(cause, now_us);
            } else if self.drive_enable(true).is_err() {
                self.report(FaultKind::EnableOutputFailed, now_us);
            }
        }
        match self.state {
            State::Idle => Verdict::Idle,
            State::Running => Verdict::Run,
            State::Faulted(fault) => {
                let _ = self.drive_enable(false);
                let new = !self.announced;
                self.announced = true;
                Verdict::Stop { fault, new }
            }
        }
    }

    /// Leave the fault state: only when the emergency stop is released and
    /// the status and every heartbeat are fresh. (An EMCY or a drive fault is
    /// cleared by the CANopen master's fault reset before resuming.)
    pub fn resume(&mut self, now_us: u64) -> Result<(), ResumeError> {
        match self.state {
            State::Faulted(_) => {
                self.go(now_us)?;
                self.suppressed = 0;
                Ok(())
            }
            _ => Err(ResumeError::NotFaulted),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use embedded_hal_mock::eh1::digital::{Mock as PinMock, State as S, Transaction as T};

    const CFG: SafetyConfig = SafetyConfig {
        status_timeout_us: 10_000,
        heartbeat_timeout_us: 50_000,
        estop_active: PinState::Low,
    };

    /// A supervisor on plain pins for the watchdog tests.
    fn sup() -> Supervisor<NoPin, NoPin> {
        let mut s = Supervisor::new(CFG, NoPin, NoPin, &[1, 2, 3, 4]);
        s.start(0).unwrap();
        s
    }

    /// Run 1 kHz ticks from `t0` feeding status and heartbeats until `stop_feed_at`
    /// (for `what`), and return the time the verdict turned to Stop.
    fn time_to_stop(
        mut s: Supervisor<NoPin, NoPin>,
        starve_status: bool,
        starve_node: Option<u8>,
    ) -> (u64, Fault) {
        let cut = 100_000;
        let mut t = 0;
        loop {
            t += 1000;
            if !(starve_status && t > cut) {
                s.on_status(t);
            }
            for id in 1..=4u8 {
                if !(starve_node == Some(id) && t > cut) && t % 20_000 == 0 {
                    s.on_heartbeat(id, t);
                }
            }
            if let Verdict::Stop { fault, new } = s.check(t) {
                assert!(new);
                return (t - cut, fault);
            }
            assert!(t < 10_000_000, "never stopped");
        }
    }

    #[test]
    fn status_timeout_stops_within_one_tick_of_the_timeout() {
        let (delay, f) = time_to_stop(sup(), true, None);
        assert!(matches!(f.kind, FaultKind::StatusTimeout { .. }), "{f}");
        // The last status came at the cut; the fault is seen on the first tick past 10 ms.
        assert!(
            delay > 10_000 && delay <= 11_000,
            "stopped after {delay} us"
        );
    }

    #[test]
    fn heartbeat_loss_stops_within_one_tick_of_the_consumer_time() {
        let (delay, f) = time_to_stop(sup(), false, Some(3));
        match f.kind {
            FaultKind::HeartbeatLost { node_id, .. } => assert_eq!(node_id, 3),
            k => panic!("{k}"),
        }
        // Last heartbeat at the cut (100 ms is a multiple of 20 ms).
        assert!(
            delay > 50_000 && delay <= 51_000,
            "stopped after {delay} us"
        );
        assert!(f.to_string().contains("drive 3 heartbeat lost"), "{f}");
    }

    #[test]
    fn faults_latch_until_resume_and_resume_needs_the_cause_gone() {
        let mut s = sup();
        s.on_status(1000);
        assert_eq!(s.check(1000), Verdict::Run);
        s.report(
            FaultKind::Emcy {
                node_id: 2,
                error_code: 0x2310,
                error_register: 0x03,
            },
            1500,
        );
        let v = s.check(2000);
        let Verdict::Stop { fault, new } = v else {
            panic!("{v:?}")
        };
        assert!(new);
        assert!(fault.to_string().contains("0x2310"), "{fault}");
        // Stays stopped; later faults are counted, not latched over the first.
        s.report(FaultKind::CanBus(crate::can_errors::CanFault::BusOff), 2500);
        for t in (3000..20_000).step_by(1000) {
            s.on_status(t);
            for id in 1..=4 {
                s.on_heartbeat(id, t);
            }
            match s.check(t) {
                Verdict::Stop { fault: f, new } => {
                    assert!(!new);
                    assert_eq!(f, fault);
                }
                v => panic!("{v:?}"),
            }
        }
        assert_eq!(s.suppressed(), 1);
        s.resume(20_000).unwrap();
        assert_eq!(s.check(20_000), Verdict::Run);
        // A resume with a stale status is refused.
        s.report(FaultKind::StopRequested { by: "test" }, 21_000);
        let r = s.resume(40_000);
        assert!(
            matches!(
                r,
                Err(ResumeError::StillFaulty(FaultKind::StatusTimeout { .. }))
            ),
            "{r:?}"
        );
        assert!(matches!(s.check(40_000), Verdict::Stop { .. }));
        assert_eq!(sup().resume(0), Err(ResumeError::NotFaulted));
    }

    #[test]
    fn every_reported_kind_stops_and_explains() {
        let kinds = [
            FaultKind::Emcy {
                node_id: 1,
                error_code: 0x8110,
                error_register: 0x11,
            },
            FaultKind::DriveNotEnabled {
                node_id: 4,
                statusword: 0x0218,
            },
            FaultKind::CanBus(crate::can_errors::CanFault::BusOff),
            FaultKind::CanBus(crate::can_errors::CanFault::InterfaceDown {
                iface: crate::can_errors::IfaceName::new("can0"),
            }),
            FaultKind::NonFiniteInput {
                what: "joint_position",
            },
            FaultKind::OutOfRange {
                what: "joint_velocity[2]",
                value: 9.0,
                limit: 2.175,
            },
            FaultKind::StopRequested { by: "SIGTERM" },
            FaultKind::ArmMode { robot_mode: 4 },
        ];
        for k in kinds {
            let mut s = sup();
            s.report(k, 500);
            match s.check(1000) {
                Verdict::Stop { fault, new: true } => {
                    assert_eq!(fault.kind, k);
                    // Every kind sets a status flag (a stop: FAULT_ESTOP, as the .lcm says).
                    assert_ne!(fault.kind.code(), 0);
                    if matches!(k, FaultKind::StopRequested { .. }) {
                        assert_eq!(
                            fault.kind.code(),
                            protocol::lcm::moca::WholebodyStatus::FAULT_ESTOP
                        );
                    }
                    assert_eq!(fault.at_us, 500);
                    assert!(fault.to_string().len() > 15);
                }
                v => panic!("{k}: {v:?}"),
            }
        }
    }

    #[test]
    fn input_checks_refuse_bad_values() {
        let mut s = sup();
        s.on_status(100);
        assert!(s.check_finite("q", &[0.0, 1.0], 100));
        assert!(s.check_range("dq", 1.0, 2.0, 100));
        assert_eq!(s.check(100), Verdict::Run);
        assert!(!s.check_finite("q", &[0.0, f64::NAN], 200));
        assert!(matches!(
            s.fault().unwrap().kind,
            FaultKind::NonFiniteInput { what: "q" }
        ));
        let mut s = sup();
        assert!(!s.check_range("dq", -3.0, 2.0, 100));
        assert!(matches!(
            s.fault().unwrap().kind,
            FaultKind::OutOfRange { .. }
        ));
    }

    #[test]
    fn emergency_stop_drops_enable_on_the_same_tick() {
        // Active low: high = released, low = pressed.
        let estop = PinMock::new(&[
            T::get(S::High), // start
            T::get(S::High), // tick 1
            T::get(S::Low),  // tick 2: pressed
            T::get(S::Low),  // resume refused
            T::get(S::High), // resume accepted
            T::get(S::High), // tick 3
        ]);
        let enable = PinMock::new(&[
            T::set(S::Low),  // new(): disabled
            T::set(S::High), // start
            T::set(S::Low),  // tick 2: e-stop
            T::set(S::High), // resume
        ]);
        let mut s = Supervisor::new(CFG, estop, enable, &[]);
        s.start(0).unwrap();
        s.on_status(1000);
        assert_eq!(s.check(1000), Verdict::Run);
        s.on_status(2000);
        match s.check(2000) {
            Verdict::Stop { fault, new: true } => {
                assert_eq!(fault.kind, FaultKind::EmergencyStop);
                assert_eq!(fault.at_us, 2000);
            }
            v => panic!("{v:?}"),
        }
        s.on_status(3000);
        assert_eq!(
            s.resume(3000),
            Err(ResumeError::StillFaulty(FaultKind::EmergencyStop))
        );
        s.resume(3000).unwrap();
        assert_eq!(s.check(3000), Verdict::Run);
        let (mut e, mut o) = s.release();
        e.done();
        o.done();
    }

    #[test]
    fn unreadable_estop_counts_as_pressed_and_start_is_refused_while_pressed() {
        use embedded_hal_mock::eh1::MockError;
        let estop = PinMock::new(&[
            T::get(S::Low),
            T::get(S::High).with_error(MockError::Io(std::io::ErrorKind::NotConnected)),
        ]);
        let enable = PinMock::new(&[T::set(S::Low)]);
        let mut s = Supervisor::new(CFG, estop, enable, &[]);
        assert_eq!(
            s.start(0),
            Err(ResumeError::StillFaulty(FaultKind::EmergencyStop))
        );
        assert_eq!(s.state(), State::Idle);
        assert_eq!(
            s.start(0),
            Err(ResumeError::StillFaulty(FaultKind::EmergencyStopUnreadable))
        );
        let (mut e, mut o) = s.release();
        e.done();
        o.done();
    }

    #[test]
    fn arm_mode_is_its_own_fault_with_an_actionable_reason() {
        let k = FaultKind::ArmMode { robot_mode: 4 };
        assert_eq!(
            k.code(),
            protocol::lcm::moca::WholebodyStatus::FAULT_ARM_MODE
        );
        let text = k.to_string();
        // "robot_mode = 4": the HIL checks find a reflex by this text.
        assert!(text.contains("robot_mode = 4, reflex"), "{text}");
        assert!(text.contains("error recovery"), "{text}");
        let u = FaultKind::ArmMode { robot_mode: 5 }.to_string();
        assert!(u.contains("user stop"), "{u}");
    }
}
