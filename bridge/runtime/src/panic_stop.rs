//! What a panic leaves behind (issue 11): a last, best-effort stop from the panic hook.
//!
//! After a panic the loop that commanded the controlled stop on every status is gone. Left
//! alone, drake-franka-driver applies the last torque command it received until that command
//! expires (`--expire_sec`, 0.1 s by default), and the drives keep their last target velocity
//! until their RPDO timer or heartbeat consumer reacts (issue 15). So the hook, before the
//! default hook prints the panic:
//! - sends the arm a torque-mode command of zero torques stamped `expire_sec` + 1 s BEFORE the
//!   last status' utime (the driver's clock): drake-franka-driver does `command_ = *command`
//!   and then drops it as expired in the same control tick
//!   (`std::abs(now - command_->utime) > expire_usec_`: "Torque command expiration! Engaging
//!   gravity compensation and damping controller."), so the last torque stops now, not up to 100 ms later, and the driver's own
//!   damping (tau = -kd dq) brings the arm to rest. Should the driver not drop it (an
//!   `--expire_sec` above the margin), it applies zeros: FCI still compensates gravity. The
//!   hold cannot be kept without the loop: the driver's damping is the best a dead process can
//!   leave;
//! - sends every drive an RPDO1 with the CiA 402 quick-stop command (controlword 0x0002) and
//!   target velocity 0, then a SYNC (for drives whose RPDO is synchronous), so the base brakes
//!   on its quick-stop ramp instead of driving on.
//!
//! Both go out through links of their own, opened at start-up (a second LCM instance on the
//! arm's URL, a second CAN socket on the interface), so the hook never touches the loop's
//! sockets, whatever state the panic left them in; the hook takes its mutex with `try_lock`
//! (a panic inside the hook itself cannot deadlock) and runs at most once.
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::Mutex;

use moca_core::drives::PerWheel;
use protocol::can::cia402::Controlword;
use protocol::can::message::{Message, RawFrame};
use protocol::can::nmt::SyncRepr;
use protocol::can::pdo::Rpdo1Repr;

use crate::run::io::{ArmLink, BaseBus};

/// The last status utime the loop answered (the driver's clock, µs); `i64::MIN`: none yet.
static LAST_STATUS_UTIME: AtomicI64 = AtomicI64::new(i64::MIN);
/// The stop has run (it runs once).
static DONE: AtomicBool = AtomicBool::new(false);
type StopFn = Box<dyn FnMut() -> PanicStopReport + Send>;
static STOP: Mutex<Option<StopFn>> = Mutex::new(None);

/// The loop notes every status it answers (one relaxed store).
pub fn note_status(utime: i64) {
    LAST_STATUS_UTIME.store(utime, Ordering::Relaxed);
}

/// Quick stop (CiA 402 "xxxx x01x": enable voltage, quick stop low).
pub const QUICK_STOP_CONTROLWORD: u16 = Controlword::ENABLE_VOLTAGE;

/// What the stop sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PanicStopReport {
    /// The arm's expired zero-torque command went out (its utime).
    pub arm_command_utime: Option<i64>,
    /// Drives sent the quick stop.
    pub drives_stopped: usize,
    /// Sends that failed.
    pub failed: usize,
}

/// The stop itself: the arm's command and the drives' quick stop (see the module doc).
/// `last_status_utime` is the driver's clock of the last status answered (none: the driver
/// never spoke, nothing was commanded, nothing is sent to the arm).
pub fn stop_now<A: ArmLink + ?Sized, B: BaseBus + ?Sized>(
    arm: &mut A,
    base: Option<(&mut B, &PerWheel<u8>)>,
    last_status_utime: Option<i64>,
    expire_us: i64,
) -> PanicStopReport {
    let mut r = PanicStopReport::default();
    if let Some(u) = last_status_utime {
        let stamp = u.saturating_sub(expire_us.saturating_add(1_000_000));
        match arm.send_torque(stamp, &[0.0; 7]) {
            Ok(()) => r.arm_command_utime = Some(stamp),
            Err(_) => r.failed += 1,
        }
    }
    if let Some((bus, nodes)) = base {
        for &id in nodes.iter() {
            // The node ids were checked when the configuration was read; a bad one is skipped.
            let Ok(node) = protocol::can::NodeId::new(id) else {
                r.failed += 1;
                continue;
            };
            let f = RawFrame::from(Message::Rpdo1 {
                node,
                pdo: Rpdo1Repr {
                    controlword: QUICK_STOP_CONTROLWORD,
                    target_velocity: 0,
                },
            });
            match bus.send(&f) {
                Ok(()) => r.drives_stopped += 1,
                Err(_) => r.failed += 1,
            }
        }
        if bus
            .send(&RawFrame::from(Message::Sync(SyncRepr { counter: None })))
            .is_err()
        {
            r.failed += 1;
        }
    }
    r
}

/// Installs the panic hook with the stop's own links (`base`: a CAN bus of its own and the
/// node ids). The previous hook (printing the panic) runs after the stop.
pub fn install<A, B>(mut arm: A, mut base: Option<(B, PerWheel<u8>)>, expire_us: i64)
where
    A: ArmLink + Send + 'static,
    B: BaseBus + Send + 'static,
{
    let f: StopFn = Box::new(move || {
        let last = LAST_STATUS_UTIME.load(Ordering::Relaxed);
        let last = (last != i64::MIN).then_some(last);
        let base = base.as_mut().map(|(b, n)| (b, &*n));
        stop_now(&mut arm, base, last, expire_us)
    });
    if let Ok(mut s) = STOP.lock() {
        *s = Some(f);
    }
    let prev = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        if let Some(r) = run_once() {
            eprintln!(
                "moca: panic: best-effort stop sent: arm {}, {} drives quick-stopped, {} sends failed",
                match r.arm_command_utime {
                    Some(u) => format!("expired zero-torque command (utime {u}): the driver damps"),
                    None => "nothing (no status answered yet)".to_string(),
                },
                r.drives_stopped,
                r.failed
            );
        }
        prev(info);
    }));
}

/// Runs the installed stop once (`None`: not installed, already run, or the hook's mutex is
/// held).
pub fn run_once() -> Option<PanicStopReport> {
    if DONE.swap(true, Ordering::AcqRel) {
        return None;
    }
    let mut g = STOP.try_lock().ok()?;
    g.as_mut().map(|f| f())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::io::{Inbox, LinkCounters, LinkError};
    use moca_core::mission::Gripper;
    use std::time::Duration;

    #[derive(Default)]
    struct Arm {
        sent: Vec<(i64, [f64; 7])>,
    }
    impl ArmLink for Arm {
        fn wait(&mut self, _: Duration, _: &mut Inbox) -> Result<bool, LinkError> {
            Ok(false)
        }
        fn send_torque(&mut self, utime: i64, tau: &[f64; 7]) -> Result<(), LinkError> {
            self.sent.push((utime, *tau));
            Ok(())
        }
        fn send_gripper(&mut self, _: i64, _: Gripper) -> Result<(), LinkError> {
            Ok(())
        }
        fn counters(&self) -> LinkCounters {
            LinkCounters::default()
        }
    }
    #[derive(Default)]
    struct Bus {
        sent: Vec<RawFrame>,
        fail: bool,
    }
    impl BaseBus for Bus {
        fn recv(&mut self) -> Result<Option<crate::run::io::BusRx>, LinkError> {
            Ok(None)
        }
        fn send(&mut self, f: &RawFrame) -> Result<(), LinkError> {
            if self.fail {
                return Err(LinkError::Can("down".into()));
            }
            self.sent.push(*f);
            Ok(())
        }
    }

    #[test]
    fn the_arm_gets_an_already_expired_zero_command_and_every_drive_a_quick_stop() {
        let (mut arm, mut bus) = (Arm::default(), Bus::default());
        let nodes = [1, 2, 3, 4];
        let r = stop_now(&mut arm, Some((&mut bus, &nodes)), Some(5_000_000), 100_000);
        assert_eq!(arm.sent.len(), 1);
        let (u, tau) = arm.sent[0];
        assert_eq!(tau, [0.0; 7]);
        // drake-franka-driver expires it on arrival: |now - utime| > expire_sec, with now at
        // or after the last status.
        assert!(5_000_000 - u > 100_000, "stamp {u}");
        assert_eq!(r.arm_command_utime, Some(u));
        assert_eq!(r.drives_stopped, 4);
        assert_eq!(r.failed, 0);
        let mut stopped = vec![];
        for f in &bus.sent[..4] {
            match Message::classify(f.id, f.data()).expect("a valid frame") {
                Message::Rpdo1 { node, pdo } => {
                    assert_eq!(
                        Controlword(pdo.controlword).command(),
                        protocol::can::cia402::Command::QuickStop
                    );
                    assert_eq!(pdo.target_velocity, 0);
                    stopped.push(node.get());
                }
                m => panic!("expected an RPDO1, got {m:?}"),
            }
        }
        assert_eq!(stopped, nodes);
        let sync = &bus.sent[4];
        assert!(matches!(
            Message::classify(sync.id, sync.data()),
            Ok(Message::Sync(_))
        ));
    }

    #[test]
    fn before_any_status_the_arm_gets_nothing_and_failures_are_counted() {
        let (mut arm, mut bus) = (
            Arm::default(),
            Bus {
                fail: true,
                ..Bus::default()
            },
        );
        let r = stop_now(&mut arm, Some((&mut bus, &[1, 2, 3, 4])), None, 100_000);
        assert!(arm.sent.is_empty());
        assert_eq!(r.arm_command_utime, None);
        assert_eq!((r.drives_stopped, r.failed), (0, 5));
    }
}
