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
use moca_core::gate::{ChannelGate, GateConfig, GateRefusal};
use moca_core::mission::Gripper;
use moca_core::tick::ArmState;

/// A status delayed more than this beyond the fastest delivery seen is stale (the driver PC's
/// clock offset is taken out by the offset floor; 0.1 s is drake-franka-driver's default
/// expire_sec: a command answering an older status would be dropped by the driver anyway).
pub const STATUS_MAX_AGE_US: i64 = 100_000;

/// A status whose utime is ahead of the last accepted one by more than the wall time since, plus
/// this (µs), is refused: a forged status from the future cannot lock the driver's stream out.
pub const STATUS_JUMP_US: i64 = 100_000;

/// After this many statuses in a row refused as older than the accepted one, the link
/// re-anchors on the stream that keeps coming (the one it had accepted was foreign).
pub const STATUS_REANCHOR_AFTER: u32 = 100;

/// Statuses per window of the two-publisher check, and how many accepted and how many refused
/// by order within one make it a conflict.
const CONFLICT_WINDOW: u32 = 1000;
const CONFLICT_MIN: u32 = 50;

/// Most operator messages handled in one wait when the operator interface has a URL of its own.
const MAX_OPERATOR_PER_WAIT: usize = 16;

/// Most messages handled in one wait before the loop ticks (bounds the time of one wait).
const MAX_MESSAGES_PER_WAIT: usize = 64;

/// The gated operator channels (MOCA_STOP has no gate).
#[derive(Clone, Copy)]
enum Gated {
    Mode = 0,
    Target = 1,
    Gripper = 2,
    Resume = 3,
}

#[derive(Default)]
struct Shared {
    inbox: Inbox,
    counters: LinkCounters,
    gate: GateConfig,
    gates: [ChannelGate; 4],
    last_utime: i64,
    /// The smallest (our wall clock - the status's utime) seen, µs, rising by
    /// [`OFFSET_FLOOR_RISE_US`] a status: the driver PC's clock offset plus the fastest
    /// delivery. Freshness is judged against it, so two PCs whose clocks disagree (by seconds)
    /// still work, and a status delayed beyond [`STATUS_MAX_AGE_US`] is still stale.
    offset_floor: Option<i64>,
    /// The last accepted status' utime and our wall clock then (µs).
    last_accepted: Option<(i64, i64)>,
    /// Statuses refused in a row as not newer than the last accepted one.
    order_refusals_in_row: u32,
    /// The two-publisher window: statuses seen, accepted, refused by order or jump.
    window: (u32, u32, u32),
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
    s.window.0 += 1;
    if s.window.0 >= CONFLICT_WINDOW {
        let (_, ok, bad) = s.window;
        if ok >= CONFLICT_MIN && bad >= CONFLICT_MIN {
            s.counters.status_conflicts += 1;
            s.inbox.status_conflict = true;
        }
        s.window = (0, 0, 0);
    }
    // A jump ahead beyond the wall time since the last accepted status: not the driver's.
    if let Some((lu, lw)) = s.last_accepted {
        let elapsed = now_wall.saturating_sub(lw).max(0);
        if utime.saturating_sub(lu) > elapsed.saturating_add(STATUS_JUMP_US) {
            s.counters.status_jump += 1;
            s.window.2 += 1;
            return None;
        }
    }
    let floor = s.offset_floor.map_or(offset, |f| {
        f.saturating_add(OFFSET_FLOOR_RISE_US).min(offset)
    });
    if utime <= s.last_utime {
        s.order_refusals_in_row += 1;
        s.window.2 += 1;
        if s.order_refusals_in_row < STATUS_REANCHOR_AFTER {
            s.counters.status_stale += 1;
            return None;
        }
        // The stream that keeps coming is the driver's: anchor on it again.
        s.counters.status_reanchored += 1;
        s.offset_floor = Some(offset);
    } else if offset.saturating_sub(floor) > STATUS_MAX_AGE_US {
        s.counters.status_stale += 1;
        return None;
    } else {
        s.offset_floor = Some(floor);
    }
    s.order_refusals_in_row = 0;
    s.window.1 += 1;
    s.last_utime = utime;
    s.last_accepted = Some((utime, now_wall));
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

/// Steps 1 (rate, before decoding), then decode, then 3 and 4 (utime) of the channel's gate
/// (`moca_core::gate`); a refusal is counted and remembered for the log.
fn gated<M>(
    s: &mut Shared,
    which: Gated,
    channel: &'static str,
    data: &[u8],
    decode: impl FnOnce(&[u8]) -> Result<M, DecodeError>,
    utime: impl FnOnce(&M) -> i64,
) -> Option<M> {
    let now = wall_us();
    let cfg = s.gate;
    let g = &mut s.gates[which as usize];
    let r = g
        .admit_rate(&cfg, now)
        .map_err(RefusalReason::Gate)
        .and_then(|()| decode(data).map_err(RefusalReason::Decode))
        .and_then(|m| {
            g.admit_utime(&cfg, utime(&m), now)
                .map(|()| m)
                .map_err(RefusalReason::Gate)
        });
    match r {
        Ok(m) => Some(m),
        Err(why) => {
            match why {
                RefusalReason::Gate(GateRefusal::RateLimited) => {
                    s.counters.commands_rate_limited += 1
                }
                RefusalReason::Gate(_) => s.counters.commands_stale += 1,
                _ => {}
            }
            s.counters.commands_refused += 1;
            s.counters.last_refusal = Some(CommandRefusal { channel, why });
            None
        }
    }
}

/// A live command's message through the channel's gate, then into a [`LiveCommand`] (its own
/// checks) and the inbox; every refusal counted with its reason.
fn gated_live<M>(
    s: &mut Shared,
    which: Gated,
    channel: &'static str,
    data: &[u8],
    decode: impl FnOnce(&[u8]) -> Result<M, DecodeError>,
    utime: impl FnOnce(&M) -> i64,
) where
    for<'a> LiveCommand: TryFrom<&'a M, Error = moca_core::command::CommandError>,
{
    if let Some(m) = gated(s, which, channel, data, decode, utime) {
        let c = LiveCommand::try_from(&m).map_err(RefusalReason::Invalid);
        push_command(s, channel, c);
    }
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
    /// The operator interface's instance, when it has a URL of its own (else `lcm` carries
    /// both).
    op: Option<Lcm>,
    shared: Arc<Mutex<Shared>>,
    command: Channel,
    gripper: Channel,
    buf: [u8; PandaCommand::MAX_ENCODED_LEN],
    gbuf: [u8; GripperCommand::MAX_ENCODED_LEN],
    /// The last wait's handling time, ns ([`ArmLink::receive_ns`]).
    receive_ns: Option<u64>,
}

impl LcmArm {
    /// Open `url` (the arm link: PANDA_STATUS in, PANDA_COMMAND and the gripper's commands out)
    /// and `operator_url` (the operator interface: the live command channels in, whose
    /// commands pass `gate`, `moca_core::gate`); the same URL gives one instance for both.
    pub fn open(
        url: &str,
        operator_url: &str,
        ch: &ChannelsSection,
        gate: GateConfig,
    ) -> Result<LcmArm, moca_lcm::Error> {
        let mut lcm = Lcm::new(url)?;
        let mut op = if operator_url == url {
            None
        } else {
            Some(Lcm::new(operator_url)?)
        };
        let shared = Arc::new(Mutex::new(Shared {
            gate,
            ..Shared::default()
        }));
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
        let ol = op.as_mut().unwrap_or(&mut lcm);
        let sh = shared.clone();
        let name = static_name(&ch.moca_mode_cmd);
        ol.subscribe(&ch.moca_mode_cmd, move |m| {
            if let Ok(mut s) = sh.lock() {
                gated_live(
                    &mut s,
                    Gated::Mode,
                    name,
                    m.data,
                    ModeCommand::decode,
                    |c| c.utime,
                );
            }
        })?;
        let sh = shared.clone();
        let name = static_name(&ch.moca_target_cmd);
        ol.subscribe(&ch.moca_target_cmd, move |m| {
            if let Ok(mut s) = sh.lock() {
                gated_live(
                    &mut s,
                    Gated::Target,
                    name,
                    m.data,
                    EeTargetCommand::decode,
                    |c| c.utime,
                );
            }
        })?;
        let sh = shared.clone();
        let name = static_name(&ch.moca_gripper_cmd);
        ol.subscribe(&ch.moca_gripper_cmd, move |m| {
            // The bridge publishes on this channel too (to the gripper); LCM loops it back.
            // Only commands from others count: the bridge's own are marked by width < 0.
            if let Ok(mut s) = sh.lock() {
                if matches!(GripperCommand::decode(m.data), Ok(c) if c.width < 0.0) {
                    return;
                }
                gated_live(
                    &mut s,
                    Gated::Gripper,
                    name,
                    m.data,
                    GripperCommand::decode,
                    |c| c.utime,
                );
            }
        })?;
        let sh = shared.clone();
        let name = static_name(&ch.moca_stop);
        ol.subscribe(&ch.moca_stop, move |m| {
            if let Ok(mut s) = sh.lock() {
                match StopCommand::decode(m.data) {
                    Ok(_) => s.inbox.stop = true,
                    Err(e) => push_command(&mut s, name, Err(RefusalReason::Decode(e))),
                }
            }
        })?;
        let sh = shared.clone();
        let name = static_name(&ch.moca_resume);
        ol.subscribe(&ch.moca_resume, move |m| {
            if let Ok(mut s) = sh.lock() {
                if let Some(c) = gated(
                    &mut s,
                    Gated::Resume,
                    name,
                    m.data,
                    ResumeCommand::decode,
                    |c| c.utime,
                ) {
                    s.inbox.resume = Some(c.acknowledge_faults);
                }
            }
        })?;
        Ok(LcmArm {
            command: Channel::new(&ch.panda_command)?,
            gripper: Channel::new(&ch.moca_gripper_cmd)?,
            lcm,
            op,
            shared,
            buf: [0; PandaCommand::MAX_ENCODED_LEN],
            gbuf: [0; GripperCommand::MAX_ENCODED_LEN],
            receive_ns: None,
        })
    }

    fn readable(&self, timeout: Duration) -> Result<bool, LinkError> {
        readable_fd(self.lcm.fileno(), timeout)
    }

    fn handle_one(&mut self) -> Result<(), LinkError> {
        self.lcm
            .handle()
            .map_err(|e| LinkError::Lcm(format!("lcm_handle: {e}")))
    }

    /// The operator interface's messages that are waiting, at most
    /// [`MAX_OPERATOR_PER_WAIT`] (a flood there costs the loop a bounded time; the kernel
    /// drops the rest when the socket's buffer is full).
    fn drain_operator(&mut self) -> Result<(), LinkError> {
        let Some(op) = self.op.as_mut() else {
            return Ok(());
        };
        for _ in 0..MAX_OPERATOR_PER_WAIT {
            if !readable_fd(op.fileno(), Duration::ZERO)? {
                break;
            }
            op.handle()
                .map_err(|e| LinkError::Lcm(format!("lcm_handle (operator): {e}")))?;
        }
        Ok(())
    }
}

/// Whether `fd` is readable within `timeout` (ppoll: microseconds, not liblcm's milliseconds).
fn readable_fd(fd: i32, timeout: Duration) -> Result<bool, LinkError> {
    let mut fds = [libc::pollfd {
        fd,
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

impl ArmLink for LcmArm {
    fn wait(&mut self, timeout: Duration, inbox: &mut Inbox) -> Result<bool, LinkError> {
        let deadline = Instant::now() + timeout;
        let mut handled = 0;
        // When this wait found input waiting (for receive_ns).
        let mut ready_at: Option<Instant> = None;
        self.drain_operator()?;
        loop {
            // Everything already waiting first (a status may be in since the last tick).
            while handled < MAX_MESSAGES_PER_WAIT && self.readable(Duration::ZERO)? {
                ready_at.get_or_insert_with(Instant::now);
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
                ready_at.get_or_insert_with(Instant::now);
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
        if got.resume.is_some() {
            inbox.resume = got.resume;
        }
        inbox.status_conflict |= got.status_conflict;
        drop(s);
        self.receive_ns = ready_at.map(|t| {
            u64::try_from(Instant::now().saturating_duration_since(t).as_nanos())
                .unwrap_or(u64::MAX)
        });
        Ok(inbox.status.is_some())
    }

    fn receive_ns(&self) -> Option<u64> {
        self.receive_ns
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

    #[test]
    fn a_forged_status_from_the_future_cannot_lock_the_drivers_stream_out() {
        let mut s = Shared::default();
        let mut now = 3_000_000_000;
        for _ in 0..50 {
            now += 1000;
            assert!(accept_status(&status(now - 300, 7), &mut s, now).is_some());
        }
        // One forged status 10 s ahead: refused as a jump, counted; the stream goes on.
        assert!(accept_status(&status(now + 10_000_000, 7), &mut s, now).is_none());
        assert_eq!(s.counters.status_jump, 1);
        for _ in 0..50 {
            now += 1000;
            assert!(accept_status(&status(now - 300, 7), &mut s, now).is_some());
        }
        // A driver restart (2 s of silence) is no jump: its utime advanced with the wall clock.
        now += 2_000_000;
        assert!(accept_status(&status(now - 300, 7), &mut s, now).is_some());
        assert_eq!(s.counters.status_jump, 1);
    }

    #[test]
    fn a_forged_first_status_is_left_behind_by_the_stream_that_keeps_coming() {
        let mut s = Shared::default();
        let mut now = 4_000_000_000;
        // The forged one arrives before the driver's first: nothing to judge it by.
        assert!(accept_status(&status(now + 10_000_000, 7), &mut s, now).is_some());
        let mut refused = 0;
        for _ in 0..200 {
            now += 1000;
            if accept_status(&status(now - 300, 7), &mut s, now).is_none() {
                refused += 1;
            }
        }
        assert_eq!(
            refused,
            STATUS_REANCHOR_AFTER - 1,
            "0.1 s of statuses refused, then re-anchored"
        );
        assert_eq!(s.counters.status_reanchored, 1);
    }

    #[test]
    fn two_interleaved_publishers_are_a_conflict() {
        let mut s = Shared::default();
        let mut now = 5_000_000_000;
        for k in 0..2 * CONFLICT_WINDOW as i64 {
            now += 500;
            // the driver, and a second stream 50 ms behind it
            let u = if k % 2 == 0 { now - 300 } else { now - 50_000 };
            accept_status(&status(u, 7), &mut s, now);
        }
        assert!(s.counters.status_conflicts >= 1, "{:?}", s.counters);
        assert!(s.inbox.status_conflict);
        // One stream alone is none.
        let mut s = Shared::default();
        for _ in 0..2 * CONFLICT_WINDOW {
            now += 1000;
            accept_status(&status(now - 300, 7), &mut s, now);
        }
        assert_eq!(s.counters.status_conflicts, 0);
    }

    #[test]
    fn the_gate_refuses_replayed_and_flooding_commands_before_they_reach_the_loop() {
        use protocol::lcm::moca::ModeCommand;
        let mut s = Shared::default();
        let enc = |utime: i64| {
            let c = ModeCommand {
                utime,
                mode: 2,
                transition_s: 1.0,
            };
            let mut b = vec![0u8; ModeCommand::MAX_ENCODED_LEN];
            let n = c.encode(&mut b).unwrap();
            b.truncate(n);
            b
        };
        let now = wall_us();
        // a fresh one passes
        let m = gated(
            &mut s,
            Gated::Mode,
            "MOCA_MODE_CMD",
            &enc(now),
            ModeCommand::decode,
            |c| c.utime,
        );
        assert!(m.is_some());
        // the same again (a replay): refused, out of order
        let m = gated(
            &mut s,
            Gated::Mode,
            "MOCA_MODE_CMD",
            &enc(now),
            ModeCommand::decode,
            |c| c.utime,
        );
        assert!(m.is_none());
        // from a log an hour ago: refused, stale
        let m = gated(
            &mut s,
            Gated::Mode,
            "MOCA_MODE_CMD",
            &enc(now - 3_600_000_000),
            ModeCommand::decode,
            |c| c.utime,
        );
        assert!(m.is_none());
        assert_eq!(s.counters.commands_stale, 2);
        let why = s.counters.last_refusal.unwrap().to_string();
        assert!(why.contains("replayed or delayed"), "{why}");
        // a flood: the burst passes, the rest is dropped before decoding
        let mut passed = 0;
        for k in 1..=1000 {
            if gated(
                &mut s,
                Gated::Target,
                "MOCA_TARGET_CMD",
                &enc(wall_us() + k),
                ModeCommand::decode,
                |c| c.utime,
            )
            .is_some()
            {
                passed += 1;
            }
        }
        assert!(passed <= 12, "{passed} of a 1000-message flood passed");
        assert!(s.counters.commands_rate_limited >= 988);
    }

    #[test]
    fn the_operator_interface_on_a_url_of_its_own_takes_the_commands_the_arm_link_does_not() {
        use protocol::lcm::moca::ModeCommand;
        // Two ports of their own (ttl=0: this machine only; needs the multicast route).
        let base = 7890 + (std::process::id() % 50) as u16 * 2;
        let arm_url = format!("udpm://239.255.76.67:{base}?ttl=0");
        let op_url = format!("udpm://239.255.76.67:{}?ttl=0", base + 1);
        let ch = ChannelsSection::default();
        let mut link = LcmArm::open(&arm_url, &op_url, &ch, GateConfig::default()).expect("open");
        let arm_side = Lcm::new(&arm_url).unwrap();
        let op_side = Lcm::new(&op_url).unwrap();
        let mode = |utime| ModeCommand {
            utime,
            mode: 2,
            transition_s: 1.0,
        };
        let chan = Channel::new(&ch.moca_mode_cmd).unwrap();
        let mut buf = [0u8; 64];
        // On the arm link's URL a mode command is nobody's business: not taken.
        arm_side
            .publish_message(&chan, &mode(wall_us()), &mut buf)
            .unwrap();
        // On the operator URL it is.
        op_side
            .publish_message(&chan, &mode(wall_us() + 1), &mut buf)
            .unwrap();
        // And a status on the arm link.
        let st = Channel::new(&ch.panda_status).unwrap();
        arm_side.publish(&st, &status(wall_us(), 7)).unwrap();
        let mut inbox = Inbox::default();
        let end = Instant::now() + Duration::from_secs(2);
        while Instant::now() < end && (inbox.status.is_none() || inbox.commands.is_empty()) {
            link.wait(Duration::from_millis(20), &mut inbox).unwrap();
        }
        assert!(inbox.status.is_some(), "the status on the arm link arrived");
        assert_eq!(
            inbox.commands.len(),
            1,
            "only the operator interface's mode command"
        );
        std::thread::sleep(Duration::from_millis(50));
        link.wait(Duration::from_millis(20), &mut inbox).unwrap();
        assert_eq!(inbox.commands.len(), 1);
    }
}
