//! [`ArmLink`] over LCM (liblcm through `moca-lcm`): PANDA_STATUS in, PANDA_COMMAND out, the
//! live command channels in, MOCA_GRIPPER_CMD out.
//!
//! The status is checked in the handler with the protocol's zero-copy view (fingerprint, array
//! counts and length, finite doubles), then for 7 joints and freshness (utime newer than the last
//! one, and delayed by at most [`STATUS_MAX_AGE_US`] beyond the fastest delivery seen: the
//! driver PC's clock may be off ours by any amount), and copied into an
//! [`ArmState`]; refusals are counted by reason. Handlers run on the calling thread inside
//! `lcm_handle`; they write into a slot behind an uncontended mutex (no allocation).
//! Waiting is `ppoll` on liblcm's descriptor with a microsecond deadline (`lcm_handle_timeout`
//! only takes milliseconds).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use moca_lcm::{Channel, Lcm};
use protocol::lcm::drake::{PandaCommand, PandaStatus, PandaStatusView};
use protocol::lcm::moca::{
    EeTargetCommand, GripperCommand, ModeCommand, ResumeCommand, StopCommand,
};
use protocol::lcm::DecodeError;

use super::io::{ArmLink, CommandRefusal, Inbox, LinkCounters, LinkError, RefusalReason};
use moca_config::ChannelsSection;
use moca_core::command::LiveCommand;
use moca_core::mission::Gripper;
use moca_core::tick::ArmState;

/// A status delayed more than this beyond the fastest delivery seen is stale (the driver PC's
/// clock offset is taken out by the offset floor; 0.1 s is drake-franka-driver's default
/// expire_sec: a command answering an older status would be dropped by the driver anyway).
pub const STATUS_MAX_AGE_US: i64 = 100_000;

/// Most messages handled in one wait before the loop ticks (bounds the time of one wait).
const MAX_MESSAGES_PER_WAIT: usize = 64;

#[derive(Default)]
struct Shared {
    inbox: Inbox,
    counters: LinkCounters,
    last_utime: i64,
    /// The smallest (our wall clock - the status's utime) seen, µs, rising by
    /// [`OFFSET_FLOOR_RISE_US`] a status: the driver PC's clock offset plus the fastest
    /// delivery. Freshness is judged against it, so two PCs whose clocks disagree (by seconds)
    /// still work, and a status delayed beyond [`STATUS_MAX_AGE_US`] is still stale.
    offset_floor: Option<i64>,
}

/// How fast the offset floor may rise per status (µs): 1 µs a status is 1 ms/s, far more
/// than two NTP-disciplined clocks drift, far less than a delay that matters.
pub const OFFSET_FLOOR_RISE_US: i64 = 1;

fn wall_us() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64)
}

/// Check one PANDA_STATUS message; on success the state, else the counter bumped.
fn accept_status(bytes: &[u8], s: &mut Shared, now_wall: i64) -> Option<ArmState> {
    let v = match PandaStatusView::new_checked(bytes) {
        Ok(v) => v,
        Err(DecodeError::Fingerprint { .. }) => {
            s.counters.status_fingerprint += 1;
            return None;
        }
        Err(DecodeError::NonFinite { .. }) => {
            s.counters.status_non_finite += 1;
            return None;
        }
        Err(_) => {
            s.counters.status_malformed += 1;
            return None;
        }
    };
    if v.num_joints() != 7 {
        s.counters.status_joints += 1;
        return None;
    }
    let utime = v.utime();
    let offset = now_wall.saturating_sub(utime);
    let floor = s.offset_floor.map_or(offset, |f| {
        f.saturating_add(OFFSET_FLOOR_RISE_US).min(offset)
    });
    s.offset_floor = Some(floor);
    if utime <= s.last_utime || offset.saturating_sub(floor) > STATUS_MAX_AGE_US {
        s.counters.status_stale += 1;
        return None;
    }
    s.last_utime = utime;
    let mut a = ArmState {
        q: [0.0; 7],
        dq: [0.0; 7],
        tau_ext: [0.0; 7],
        // libfranka's robot modes that accept torque commands: kIdle, kMove.
        accepts_torque: matches!(v.robot_mode(), PandaStatus::K_IDLE | PandaStatus::K_MOVE),
        robot_mode: v.robot_mode(),
        utime,
        robot_utime: v.robot_utime(),
    };
    v.joint_position().copy_to(&mut a.q);
    v.joint_velocity().copy_to(&mut a.dq);
    let mut franka_tau_ext = [0.0; 7];
    v.joint_torque_external().copy_to(&mut franka_tau_ext);
    a.tau_ext = ArmState::tau_ext_from_franka(&franka_tau_ext);
    s.counters.status_ok += 1;
    Some(a)
}

fn push_command(s: &mut Shared, channel: &'static str, c: Result<LiveCommand, RefusalReason>) {
    let why = match c {
        Ok(c) => match s.inbox.commands.push(c) {
            Ok(()) => return,
            Err(_) => RefusalReason::QueueFull,
        },
        Err(why) => why,
    };
    s.counters.commands_refused += 1;
    s.counters.last_refusal = Some(CommandRefusal { channel, why });
}

/// A channel name for the refusal log lines, once at start-up (kept for the process's life).
fn static_name(name: &str) -> &'static str {
    Box::leak(name.to_owned().into_boxed_str())
}

/// A publish-only arm link for the panic hook ([`crate::panic_stop`]): an LCM instance of its
/// own on the arm's URL that subscribes to nothing, so it neither competes for the statuses
/// nor shares state with the loop's link.
pub struct PanicArm {
    lcm: Lcm,
    command: Channel,
    buf: [u8; PandaCommand::MAX_ENCODED_LEN],
}

impl PanicArm {
    /// Open `url` for publishing PANDA_COMMAND.
    pub fn open(url: &str, ch: &ChannelsSection) -> Result<PanicArm, moca_lcm::Error> {
        Ok(PanicArm {
            lcm: Lcm::new(url)?,
            command: Channel::new(&ch.panda_command)?,
            buf: [0; PandaCommand::MAX_ENCODED_LEN],
        })
    }
}

impl ArmLink for PanicArm {
    fn wait(&mut self, _timeout: Duration, _inbox: &mut Inbox) -> Result<bool, LinkError> {
        Ok(false)
    }
    fn send_torque(&mut self, utime: i64, tau: &[f64; 7]) -> Result<(), LinkError> {
        let cmd = PandaCommand::torque(utime, tau);
        self.lcm
            .publish_message(&self.command, &cmd, &mut self.buf)
            .map(|_| ())
            .map_err(|e| LinkError::Lcm(format!("publish PANDA_COMMAND: {e}")))
    }
    fn send_gripper(&mut self, _utime: i64, _gripper: Gripper) -> Result<(), LinkError> {
        Ok(())
    }
    fn counters(&self) -> LinkCounters {
        LinkCounters::default()
    }
}

/// The arm over LCM.
pub struct LcmArm {
    lcm: Lcm,
    shared: Arc<Mutex<Shared>>,
    command: Channel,
    gripper: Channel,
    buf: [u8; PandaCommand::MAX_ENCODED_LEN],
    gbuf: [u8; GripperCommand::MAX_ENCODED_LEN],
}

impl LcmArm {
    /// Open `url` and subscribe to the status and the live command channels.
    pub fn open(url: &str, ch: &ChannelsSection) -> Result<LcmArm, moca_lcm::Error> {
        let mut lcm = Lcm::new(url)?;
        let shared = Arc::new(Mutex::new(Shared::default()));
        let sh = shared.clone();
        let sub = lcm.subscribe(&ch.panda_status, move |m| {
            if let Ok(mut s) = sh.lock() {
                if let Some(a) = accept_status(m.data, &mut s, wall_us()) {
                    if s.inbox.status.replace(a).is_some() {
                        s.counters.status_skipped += 1;
                    }
                }
            }
        })?;
        lcm.set_queue_capacity(&sub, 200)?;
        let sh = shared.clone();
        let name = static_name(&ch.moca_mode_cmd);
        lcm.subscribe(&ch.moca_mode_cmd, move |m| {
            if let Ok(mut s) = sh.lock() {
                let c = ModeCommand::decode(m.data)
                    .map_err(RefusalReason::Decode)
                    .and_then(|c| LiveCommand::try_from(&c).map_err(RefusalReason::Invalid));
                push_command(&mut s, name, c);
            }
        })?;
        let sh = shared.clone();
        let name = static_name(&ch.moca_target_cmd);
        lcm.subscribe(&ch.moca_target_cmd, move |m| {
            if let Ok(mut s) = sh.lock() {
                let c = EeTargetCommand::decode(m.data)
                    .map_err(RefusalReason::Decode)
                    .and_then(|c| LiveCommand::try_from(&c).map_err(RefusalReason::Invalid));
                push_command(&mut s, name, c);
            }
        })?;
        let sh = shared.clone();
        let name = static_name(&ch.moca_gripper_cmd);
        lcm.subscribe(&ch.moca_gripper_cmd, move |m| {
            // The bridge publishes on this channel too (to the gripper); LCM loops it back.
            // Only commands from others count: the bridge's own are marked by width < 0.
            if let Ok(mut s) = sh.lock() {
                match GripperCommand::decode(m.data) {
                    Ok(c) if c.width < 0.0 => {}
                    Ok(c) => {
                        let c = LiveCommand::try_from(&c).map_err(RefusalReason::Invalid);
                        push_command(&mut s, name, c);
                    }
                    Err(e) => push_command(&mut s, name, Err(RefusalReason::Decode(e))),
                }
            }
        })?;
        let sh = shared.clone();
        let name = static_name(&ch.moca_stop);
        lcm.subscribe(&ch.moca_stop, move |m| {
            if let Ok(mut s) = sh.lock() {
                match StopCommand::decode(m.data) {
                    Ok(_) => s.inbox.stop = true,
                    Err(e) => push_command(&mut s, name, Err(RefusalReason::Decode(e))),
                }
            }
        })?;
        let sh = shared.clone();
        let name = static_name(&ch.moca_resume);
        lcm.subscribe(&ch.moca_resume, move |m| {
            if let Ok(mut s) = sh.lock() {
                match ResumeCommand::decode(m.data) {
                    Ok(_) => s.inbox.resume = true,
                    Err(e) => push_command(&mut s, name, Err(RefusalReason::Decode(e))),
                }
            }
        })?;
        Ok(LcmArm {
            command: Channel::new(&ch.panda_command)?,
            gripper: Channel::new(&ch.moca_gripper_cmd)?,
            lcm,
            shared,
            buf: [0; PandaCommand::MAX_ENCODED_LEN],
            gbuf: [0; GripperCommand::MAX_ENCODED_LEN],
        })
    }

    fn readable(&self, timeout: Duration) -> Result<bool, LinkError> {
        let mut fds = [libc::pollfd {
            fd: self.lcm.fileno(),
            events: libc::POLLIN,
            revents: 0,
        }];
        let ts = libc::timespec {
            tv_sec: timeout.as_secs() as libc::time_t,
            tv_nsec: timeout.subsec_nanos() as libc::c_long,
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
        let r = unsafe { libc::ppoll(fds.as_mut_ptr(), 1, &ts, core::ptr::null()) };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                return Ok(false);
            }
            return Err(LinkError::Lcm(format!("poll on the LCM descriptor: {e}")));
        }
        Ok(r > 0 && fds[0].revents & libc::POLLIN != 0)
    }

    fn handle_one(&mut self) -> Result<(), LinkError> {
        self.lcm
            .handle()
            .map_err(|e| LinkError::Lcm(format!("lcm_handle: {e}")))
    }
}

impl ArmLink for LcmArm {
    fn wait(&mut self, timeout: Duration, inbox: &mut Inbox) -> Result<bool, LinkError> {
        let deadline = Instant::now() + timeout;
        let mut handled = 0;
        loop {
            // Everything already waiting first (a status may be in since the last tick).
            while handled < MAX_MESSAGES_PER_WAIT && self.readable(Duration::ZERO)? {
                self.handle_one()?;
                handled += 1;
            }
            let have = self
                .shared
                .lock()
                .map(|s| s.inbox.status.is_some())
                .unwrap_or(false);
            let left = deadline.saturating_duration_since(Instant::now());
            if have || left.is_zero() || handled >= MAX_MESSAGES_PER_WAIT {
                break;
            }
            if self.readable(left)? {
                self.handle_one()?;
                handled += 1;
            }
        }
        let mut s = self
            .shared
            .lock()
            .map_err(|_| LinkError::Lcm("a handler panicked".into()))?;
        let got = s.inbox.take();
        if inbox.status.is_some() && got.status.is_some() {
            s.counters.status_skipped += 1;
        }
        if got.status.is_some() {
            inbox.status = got.status;
        }
        for c in got.commands {
            if inbox.commands.push(c).is_err() {
                s.counters.commands_refused += 1;
            }
        }
        inbox.stop |= got.stop;
        inbox.resume |= got.resume;
        Ok(inbox.status.is_some())
    }

    fn send_torque(&mut self, utime: i64, tau: &[f64; 7]) -> Result<(), LinkError> {
        let cmd = PandaCommand::torque(utime, tau);
        match self.lcm.publish_message(&self.command, &cmd, &mut self.buf) {
            Ok(_) => Ok(()),
            Err(e) => {
                if let Ok(mut s) = self.shared.lock() {
                    s.counters.send_failed += 1;
                }
                Err(LinkError::Lcm(format!("publish PANDA_COMMAND: {e}")))
            }
        }
    }

    fn send_gripper(&mut self, utime: i64, gripper: Gripper) -> Result<(), LinkError> {
        let cmd = GripperCommand {
            utime,
            action: match gripper {
                Gripper::Open => 0,
                Gripper::Closed => 1,
            },
            // Negative width: "the gripper's default"; also marks the bridge's own message.
            width: -1.0,
            force: 20.0,
        };
        self.lcm
            .publish_message(&self.gripper, &cmd, &mut self.gbuf)
            .map(|_| ())
            .map_err(|e| LinkError::Lcm(format!("publish the gripper command: {e}")))
    }

    fn counters(&self) -> LinkCounters {
        self.shared.lock().map(|s| s.counters).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::lcm::drake::PandaStatus;

    fn status(utime: i64, n: usize) -> Vec<u8> {
        let mut s = PandaStatus {
            utime,
            robot_mode: PandaStatus::K_MOVE,
            ..Default::default()
        };
        for _ in 0..n {
            let _ = s.joint_position.push(0.1);
            let _ = s.joint_position_desired.push(0.0);
            let _ = s.joint_velocity.push(0.0);
            let _ = s.joint_velocity_desired.push(0.0);
            let _ = s.joint_acceleration_desired.push(0.0);
            let _ = s.joint_torque.push(0.0);
            let _ = s.joint_torque_desired.push(0.0);
            let _ = s.joint_torque_external.push(0.0);
        }
        let mut buf = vec![0u8; PandaStatus::MAX_ENCODED_LEN];
        let n = s.encode(&mut buf).unwrap();
        buf.truncate(n);
        buf
    }

    #[test]
    fn status_checks_count_each_refusal() {
        let mut s = Shared::default();
        let now = 1_000_000_000;
        assert!(accept_status(&status(now - 10, 7), &mut s, now).is_some());
        // the same utime again: stale
        assert!(accept_status(&status(now - 10, 7), &mut s, now).is_none());
        assert_eq!(s.counters.status_stale, 1);
        // too old
        assert!(accept_status(&status(now - 200_000, 7), &mut s, now).is_none());
        assert_eq!(s.counters.status_stale, 2);
        // 6 joints
        assert!(accept_status(&status(now - 5, 6), &mut s, now).is_none());
        assert_eq!(s.counters.status_joints, 1);
        // wrong fingerprint
        let mut b = status(now - 4, 7);
        b[0] ^= 0xFF;
        assert!(accept_status(&b, &mut s, now).is_none());
        assert_eq!(s.counters.status_fingerprint, 1);
        // truncated
        let b = status(now - 3, 7);
        assert!(accept_status(&b[..b.len() - 3], &mut s, now).is_none());
        assert_eq!(s.counters.status_malformed, 1);
        // NaN in q
        let mut b = status(now - 2, 7);
        b[20..28].copy_from_slice(&f64::NAN.to_be_bytes());
        assert!(accept_status(&b, &mut s, now).is_none());
        assert_eq!(s.counters.status_non_finite, 1);
        assert_eq!(s.counters.status_ok, 1);
        let a = accept_status(&status(now - 1, 7), &mut s, now).unwrap();
        assert_eq!(a.q, [0.1; 7]);
        assert_eq!(a.robot_mode, PandaStatus::K_MOVE);
    }

    #[test]
    fn a_driver_clock_seconds_off_ours_is_fine_but_a_delayed_status_is_stale() {
        // The driver PC's clock 10 s behind ours: every status looks 10 s old by our clock.
        let mut s = Shared::default();
        let off = 10_000_000;
        let mut now = 2_000_000_000;
        for _ in 0..100 {
            now += 1000;
            assert!(accept_status(&status(now - off - 300, 7), &mut s, now).is_some());
        }
        // And 10 s ahead: the same.
        let mut s2 = Shared::default();
        for k in 1..100 {
            assert!(
                accept_status(&status(now + off + k * 1000, 7), &mut s2, now + k * 1000).is_some()
            );
        }
        // One status held up 150 ms beyond the usual delivery: stale, counted.
        now += 150_000;
        assert!(accept_status(&status(now - off - 150_300, 7), &mut s, now).is_none());
        assert_eq!(s.counters.status_stale, 1);
        // The stream goes on: accepted again.
        now += 1000;
        assert!(accept_status(&status(now - off - 300, 7), &mut s, now).is_some());
    }

    #[test]
    fn refused_commands_keep_their_channel_and_reason() {
        use protocol::lcm::moca::EeTargetCommand;
        let mut s = Shared::default();
        // Decoded, but refused: a zero quaternion.
        let c = LiveCommand::try_from(&EeTargetCommand::default()).map_err(RefusalReason::Invalid);
        push_command(&mut s, "MOCA_TARGET_CMD", c);
        assert_eq!(s.counters.commands_refused, 1);
        let r = s.counters.last_refusal.unwrap();
        assert_eq!(r.channel, "MOCA_TARGET_CMD");
        let text = r.to_string();
        assert!(
            text.starts_with("MOCA_TARGET_CMD: quaternion norm 0"),
            "{text}"
        );
        assert!(s.inbox.commands.is_empty());
        // Wrong type on the channel: a decode error naming the fingerprint.
        let c = EeTargetCommand::decode(&status(1, 7))
            .map_err(RefusalReason::Decode)
            .and_then(|c| LiveCommand::try_from(&c).map_err(RefusalReason::Invalid));
        push_command(&mut s, "MOCA_TARGET_CMD", c);
        assert_eq!(s.counters.commands_refused, 2);
        let text = s.counters.last_refusal.unwrap().to_string();
        assert!(text.contains("Fingerprint"), "{text}");
    }
}
