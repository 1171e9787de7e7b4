//! [`BaseBus`] over SocketCAN (the socketcan crate): a raw socket, non-blocking, with every
//! error class enabled (`CAN_RAW_ERR_FILTER`), so the controller's error states arrive as error
//! frames the loop classifies ([`moca_core::can_errors`]); a down or removed interface is
//! [`LinkError::CanLinkDown`]. With `SO_RXQ_OVFL` the kernel reports how many received frames
//! it dropped because the socket's receive queue was full ([`BaseBus::rx_dropped`]): frames
//! lost before the loop could read them (a stalled tick under bus load) are counted, not silent.

use protocol::can::frame::{raw_from_frame, raw_to_frame};
use protocol::can::message::RawFrame;
use std::os::fd::AsRawFd;

use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Socket, SocketOptions};

use moca_core::can_errors::ErrorFrame;

use super::io::{BaseBus, BusRx, LinkError};

/// The receive buffer asked for (the kernel doubles it for its bookkeeping). The default
/// (net.core.rmem_default, 208 KiB) holds about 200 CAN frames, as each costs its skb's
/// truesize (~1 KiB), not 16 bytes: a tick that stalls while the bus is busy overflows it.
pub const RECEIVE_BUFFER_BYTES: libc::c_int = 1 << 20;

/// SO_RCVBUFFORCE (CAP_NET_ADMIN: moca runs as root on the robot PC, for SCHED_FIFO), else
/// SO_RCVBUF, which the kernel caps at net.core.rmem_max. Best effort: the socket works with
/// the default buffer, only with less slack.
fn set_receive_buffer(sock: &CanSocket, bytes: libc::c_int) {
    if sock
        .set_socket_option(libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, &bytes)
        .is_err()
    {
        let _ = sock.set_socket_option(libc::SOL_SOCKET, libc::SO_RCVBUF, &bytes);
    }
}

/// The drives' bus.
pub struct SocketCanBus {
    sock: CanSocket,
    iface: String,
    /// `SO_RXQ_OVFL` is on: every frame read carries the kernel's drop count.
    overflow_counted: bool,
    /// The kernel's count of frames dropped on this socket (the last one reported).
    dropped: u32,
}

/// Aligned room for the control messages of one `recvmsg`: `SO_RXQ_OVFL`'s u32 (`CMSG_SPACE(4)`
/// = 24 bytes on 64-bit Linux), with headroom for a timestamp should one be enabled.
#[repr(C, align(8))]
struct CmsgBuf([u8; 64]);

/// One classic CAN frame by `recvmsg`, with the drop count of `SO_RXQ_OVFL` if the kernel sent
/// it. Written here because socketcan 3.6 reads frames with `read` (no control messages) and
/// parses only timestamps in its own `recvmsg`; the drop count needs the control message.
fn recv_counting_drops(fd: libc::c_int) -> std::io::Result<(libc::can_frame, Option<u32>)> {
    // SAFETY: can_frame is plain old data; all-zero bytes are a valid value.
    let mut frame: libc::can_frame = unsafe { core::mem::zeroed() };
    let mut ctrl = CmsgBuf([0; 64]);
    let mut iov = libc::iovec {
        iov_base: (&mut frame as *mut libc::can_frame).cast(),
        iov_len: core::mem::size_of::<libc::can_frame>(),
    };
    // SAFETY: msghdr is plain old data; the fields that matter are set below.
    let mut msg: libc::msghdr = unsafe { core::mem::zeroed() };
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = ctrl.0.as_mut_ptr().cast();
    msg.msg_controllen = ctrl.0.len() as _;
    // SAFETY: msg points at iov (one buffer of the frame's size) and ctrl, both live for the
    // call; recvmsg writes at most their lengths.
    let n = unsafe { libc::recvmsg(fd, &mut msg, libc::MSG_DONTWAIT) };
    if n < 0 {
        return Err(std::io::Error::last_os_error());
    }
    if n as usize != core::mem::size_of::<libc::can_frame>() {
        // a short frame (a classic raw socket returns whole frames): no allocation here
        return Err(std::io::ErrorKind::InvalidData.into());
    }
    let mut dropped = None;
    // SAFETY: the CMSG_* macros walk the control buffer recvmsg filled, within
    // msg_controllen; CMSG_DATA of an SO_RXQ_OVFL message holds a u32 (read unaligned).
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET
                && (*c).cmsg_type == libc::SO_RXQ_OVFL
                && (*c).cmsg_len as usize >= libc::CMSG_LEN(4) as usize
            {
                dropped = Some(core::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<u32>()));
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
    }
    Ok((frame, dropped))
}

impl SocketCanBus {
    /// Open `iface` (e.g. `can0`, `vcan0`).
    pub fn open(iface: &str) -> Result<SocketCanBus, LinkError> {
        let sock = CanSocket::open(iface).map_err(|e| {
            LinkError::Can(format!(
                "cannot open CAN interface {iface}: {e} (does it exist and is it up? \
                 `ip link set {iface} up type can bitrate 1000000`)"
            ))
        })?;
        sock.set_nonblocking(true)
            .map_err(|e| LinkError::Can(format!("{iface}: non-blocking: {e}")))?;
        sock.set_error_filter_accept_all()
            .map_err(|e| LinkError::Can(format!("{iface}: error frames: {e}")))?;
        set_receive_buffer(&sock, RECEIVE_BUFFER_BYTES);
        // Best effort: a kernel without it (before 2.6.33) still runs, uncounted.
        let overflow_counted = sock
            .set_socket_option(libc::SOL_SOCKET, libc::SO_RXQ_OVFL, &(1 as libc::c_int))
            .is_ok();
        Ok(SocketCanBus {
            sock,
            iface: iface.to_string(),
            overflow_counted,
            dropped: 0,
        })
    }

    /// A socket that only sends (it receives nothing: every frame filtered out), for the
    /// panic hook's quick stop ([`crate::panic_stop`]).
    pub fn open_send_only(iface: &str) -> Result<SocketCanBus, LinkError> {
        let bus = Self::open(iface)?;
        bus.sock
            .set_filter_drop_all()
            .map_err(|e| LinkError::Can(format!("{iface}: filter: {e}")))?;
        bus.sock
            .set_error_filter_drop_all()
            .map_err(|e| LinkError::Can(format!("{iface}: error filter: {e}")))?;
        Ok(bus)
    }
}

impl BaseBus for SocketCanBus {
    fn recv(&mut self) -> Result<Option<BusRx>, LinkError> {
        let read = if self.overflow_counted {
            recv_counting_drops(self.sock.as_raw_fd()).map(|(f, dropped)| {
                if let Some(d) = dropped {
                    self.dropped = d;
                }
                CanFrame::from(f)
            })
        } else {
            self.sock.read_frame()
        };
        match read {
            Ok(CanFrame::Error(e)) => {
                let mut data = [0u8; 8];
                let d = e.data();
                let n = d.len().min(8);
                data[..n].copy_from_slice(&d[..n]);
                Ok(Some(BusRx::Error(ErrorFrame {
                    class: e.error_bits(),
                    data,
                })))
            }
            Ok(f @ CanFrame::Data(_)) => Ok(Some(match raw_from_frame(&f) {
                Ok(raw) => BusRx::Frame(raw),
                Err(_) => BusRx::Ignored,
            })),
            Ok(CanFrame::Remote(_)) => Ok(Some(BusRx::Ignored)),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(None),
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => Ok(None),
            Err(e) => Err(LinkError::from_can_io(&e, || {
                format!("{}: read: {e}", self.iface)
            })),
        }
    }

    fn rx_dropped(&self) -> Option<u64> {
        self.overflow_counted.then_some(u64::from(self.dropped))
    }

    fn send(&mut self, frame: &RawFrame) -> Result<(), LinkError> {
        let f: CanFrame = raw_to_frame(frame)
            .map_err(|e| LinkError::Can(format!("frame 0x{:03X}: {e:?}", frame.id)))?;
        self.sock.write_frame(&f).map_err(|e| {
            LinkError::from_can_io(&e, || {
                format!("{}: send 0x{:03X}: {e}", self.iface, frame.id)
            })
        })
    }
}
