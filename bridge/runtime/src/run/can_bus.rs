//! [`BaseBus`] over SocketCAN (the socketcan crate): a raw socket, non-blocking, with every
//! error class enabled (`CAN_RAW_ERR_FILTER`), so the controller's error states arrive as error
//! frames the loop classifies ([`moca_core::can_errors`]); a down or removed interface is
//! [`LinkError::CanLinkDown`].

use protocol::can::frame::{raw_from_frame, raw_to_frame};
use protocol::can::message::RawFrame;
use socketcan::{CanFrame, CanSocket, EmbeddedFrame, Socket, SocketOptions};

use moca_core::can_errors::ErrorFrame;

use super::io::{BaseBus, BusRx, LinkError};

/// The drives' bus.
pub struct SocketCanBus {
    sock: CanSocket,
    iface: String,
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
        Ok(SocketCanBus {
            sock,
            iface: iface.to_string(),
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
        match self.sock.read_frame() {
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
