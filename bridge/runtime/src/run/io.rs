//! The two wires of `moca run` behind small traits, so the loop runs against
//! in-memory fakes in the tests: [`ArmLink`] (the Panda's status and command,
//! live commands, the gripper) and [`BaseBus`] (the wheel drives' CAN bus).
//! The real ones are [`super::lcm_link::LcmArm`] and [`super::can_bus::SocketCanBus`].

use std::time::Duration;

use protocol::can::message::RawFrame;

use moca_core::command::{CommandError, LiveCommand};
use moca_core::mission::Gripper;
use moca_core::tick::{ArmState, MAX_COMMANDS};
use protocol::lcm::DecodeError;

/// Why a live command was refused (for the operator: logged by the loop).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RefusalReason {
    /// Not a message of the channel's type (fingerprint), truncated, or with NaN/inf.
    Decode(DecodeError),
    /// Decoded, but its values are refused.
    Invalid(CommandError),
    /// More commands in one tick than the loop takes.
    QueueFull,
    /// Refused by the channel's gate (rate, freshness, order: `moca_core::gate`).
    Gate(moca_core::gate::GateRefusal),
}

/// The last refused live command: on which channel, and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandRefusal {
    pub channel: &'static str,
    pub why: RefusalReason,
}

impl core::fmt::Display for CommandRefusal {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match &self.why {
            RefusalReason::Decode(e) => write!(f, "{}: not decodable: {e:?}", self.channel),
            RefusalReason::Invalid(e) => write!(f, "{}: {e}", self.channel),
            RefusalReason::Gate(e) => write!(f, "{}: {e}", self.channel),
            RefusalReason::QueueFull => {
                write!(f, "{}: too many commands in one tick", self.channel)
            }
        }
    }
}

/// Counters of what arrived on the arm link (monotonic since the start).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkCounters {
    /// Statuses accepted.
    pub status_ok: u64,
    /// Statuses refused: wrong fingerprint (another type on the channel).
    pub status_fingerprint: u64,
    /// Statuses refused: truncated, trailing bytes, bad array count.
    pub status_malformed: u64,
    /// Statuses refused: a NaN or an infinity in a field.
    pub status_non_finite: u64,
    /// Statuses refused: not 7 joints.
    pub status_joints: u64,
    /// Statuses refused: utime not newer than the last one, or older than the maximum age.
    pub status_stale: u64,
    /// Accepted statuses replaced by a newer one before the loop read them.
    pub status_skipped: u64,
    /// Statuses refused: utime ahead of the last accepted by more than the wall time since
    /// plus [`crate::run::lcm_link::STATUS_JUMP_US`] (a forged or foreign status).
    pub status_jump: u64,
    /// Times the link re-anchored on a stream after refusing 100 statuses in a row as older
    /// than the one it had accepted (that one was foreign, or the driver's clock stepped back).
    pub status_reanchored: u64,
    /// Windows of 1000 statuses in which both accepted and refused-by-order statuses were
    /// many: two publishers on the status channel (a fault).
    pub status_conflicts: u64,
    /// Live commands refused (undecodable or out of range; the two below included).
    pub commands_refused: u64,
    /// Of them: above their channel's rate (dropped before decoding).
    pub commands_rate_limited: u64,
    /// Of them: utime outside the window of this PC's clock, or not after the channel's last.
    pub commands_stale: u64,
    /// The last refused live command.
    pub last_refusal: Option<CommandRefusal>,
    /// Commands that could not be sent (the transport refused).
    pub send_failed: u64,
}

impl LinkCounters {
    /// Every status refused.
    pub fn status_refused(&self) -> u64 {
        self.status_fingerprint
            + self.status_malformed
            + self.status_non_finite
            + self.status_joints
            + self.status_stale
            + self.status_jump
    }
}

/// What arrived on the arm link since the last wait.
#[derive(Debug, Clone, Default)]
pub struct Inbox {
    /// The newest accepted status.
    pub status: Option<ArmState>,
    /// Live commands, checked.
    pub commands: heapless::Vec<LiveCommand, MAX_COMMANDS>,
    /// A stop request (MOCA_STOP).
    pub stop: bool,
    /// A resume request (MOCA_RESUME) and the fault bits it acknowledges (the newest one).
    pub resume: Option<i32>,
    /// Two publishers on the status channel were seen (interleaved, inconsistent streams).
    pub status_conflict: bool,
}

impl Inbox {
    /// Take everything, leaving an empty inbox.
    pub fn take(&mut self) -> Inbox {
        core::mem::take(self)
    }
}

/// A transport error (the link refused or is broken).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LinkError {
    #[error("LCM: {0}")]
    Lcm(String),
    #[error("CAN: {0}")]
    Can(String),
    /// The CAN interface is down (ENETDOWN) or gone (ENODEV, ENXIO): told apart from other
    /// errors so that the loop names the interface at once (no allocation: it is on the
    /// control path).
    #[error("CAN: the interface is {}", if *.gone { "gone" } else { "down" })]
    CanLinkDown { gone: bool },
}

impl LinkError {
    /// A CAN I/O error: [`LinkError::CanLinkDown`] for a down or missing interface, else `other`
    /// (built only then).
    pub fn from_can_io(e: &std::io::Error, other: impl FnOnce() -> String) -> LinkError {
        match e.raw_os_error() {
            Some(libc_errno::ENETDOWN) => LinkError::CanLinkDown { gone: false },
            Some(libc_errno::ENODEV) | Some(libc_errno::ENXIO) => {
                LinkError::CanLinkDown { gone: true }
            }
            _ => LinkError::Can(other()),
        }
    }
}

/// The errno values the CAN link tells apart (Linux, asm-generic/errno*.h).
pub mod libc_errno {
    /// No such device or address (a send on a socket whose interface was removed).
    pub const ENXIO: i32 = 6;
    /// No such device (the interface was unregistered).
    pub const ENODEV: i32 = 19;
    /// Network is down (`ip link set ... down`).
    pub const ENETDOWN: i32 = 100;
}

/// The arm's link (LCM to drake-franka-driver, or a fake).
pub trait ArmLink {
    /// Wait at most `timeout` for the next arm status; everything else that
    /// arrives meanwhile (live commands, stop, resume) goes to `inbox` too.
    /// Returns whether a status is in `inbox`.
    fn wait(&mut self, timeout: Duration, inbox: &mut Inbox) -> Result<bool, LinkError>;
    /// Publish the torque command (`utime`: wall clock, µs since the epoch).
    fn send_torque(&mut self, utime: i64, tau: &[f64; 7]) -> Result<(), LinkError>;
    /// Publish a gripper command.
    fn send_gripper(&mut self, utime: i64, gripper: Gripper) -> Result<(), LinkError>;
    /// What arrived so far.
    fn counters(&self) -> LinkCounters;
    /// How long the last [`wait`](Self::wait) spent handling what arrived, ns, from the moment
    /// it found input waiting to its return (not the waiting itself); `None` where the link
    /// does not measure it (the fakes).
    fn receive_ns(&self) -> Option<u64> {
        None
    }
}

/// One thing read from the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BusRx {
    /// A standard data frame.
    Frame(RawFrame),
    /// An error frame: its class bits (`CAN_ERR_*`, linux/can/error.h) and data
    /// ([`moca_core::can_errors`] classifies it).
    Error(moca_core::can_errors::ErrorFrame),
    /// A frame the product does not use (extended id, remote frame, CAN FD).
    Ignored,
}

/// `CAN_ERR_BUSOFF` (linux/can/error.h): the controller went bus-off.
pub const CAN_ERR_BUSOFF: u32 = moca_core::can_errors::class::BUSOFF;

/// The base's CAN bus (SocketCAN, or a fake).
pub trait BaseBus {
    /// The next frame that arrived, without waiting (`None`: nothing is waiting).
    fn recv(&mut self) -> Result<Option<BusRx>, LinkError>;
    /// Send a frame without waiting (a full transmit queue is an error, counted by the caller).
    fn send(&mut self, frame: &RawFrame) -> Result<(), LinkError>;
    /// Received frames the kernel dropped so far (its receive queue was full), if the bus can
    /// tell (SocketCAN's `SO_RXQ_OVFL`: the kernel stamps each frame with the count when it
    /// queues it, so the count arrives with the first frame queued after the drops).
    fn rx_dropped(&self) -> Option<u64> {
        None
    }
}

/// Monotonic and wall clocks (a fake in the tests).
pub trait Clock {
    /// Monotonic microseconds.
    fn now_us(&self) -> u64;
    /// Wall clock, microseconds since the Unix epoch.
    fn wall_us(&self) -> i64;
}

/// The system's clocks.
#[derive(Debug, Clone, Copy)]
pub struct SystemClock {
    t0: std::time::Instant,
}

impl SystemClock {
    /// Monotonic time counts from now.
    pub fn new() -> Self {
        SystemClock {
            t0: std::time::Instant::now(),
        }
    }
}

impl Default for SystemClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for SystemClock {
    fn now_us(&self) -> u64 {
        self.t0.elapsed().as_micros() as u64
    }
    fn wall_us(&self) -> i64 {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as i64)
    }
}

#[cfg(test)]
mod tests {
    use super::{libc_errno, LinkError};

    #[test]
    fn a_down_or_missing_interface_is_told_apart_from_other_can_errors() {
        let e = |n| std::io::Error::from_raw_os_error(n);
        let other = || "other".to_string();
        assert_eq!(
            LinkError::from_can_io(&e(libc_errno::ENETDOWN), other),
            LinkError::CanLinkDown { gone: false }
        );
        for n in [libc_errno::ENODEV, libc_errno::ENXIO] {
            assert_eq!(
                LinkError::from_can_io(&e(n), other),
                LinkError::CanLinkDown { gone: true }
            );
        }
        // EIO (5), ENOBUFS (105): not the interface's state.
        for n in [5, 105] {
            assert_eq!(
                LinkError::from_can_io(&e(n), other),
                LinkError::Can("other".into())
            );
        }
        // The mapping agrees with the platform's errno values.
        assert_eq!(
            e(libc_errno::ENETDOWN).kind(),
            std::io::ErrorKind::NetworkDown
        );
    }
}
