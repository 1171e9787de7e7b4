//! The virtual base on a SocketCAN interface: the four [`Drive`]s (pure logic) behind one raw CAN
//! socket (the `socketcan` crate). The caller owns the clock: call [`CanEndpoint::step`] once per
//! sim tick.

use crate::drive::{Drive, DriveSet};
use protocol::can::frame::{raw_from_frame, raw_to_frame};
use protocol::can::message::RawFrame;
use protocol::can::NodeId;
use socketcan::{CanFrame, CanSocket, Socket};
use std::fmt;
use std::io;
use std::time::Duration;

/// Why the endpoint could not open or use the interface.
#[derive(Debug)]
pub enum EndpointError {
    /// The interface does not exist (ENODEV).
    NoInterface { name: String },
    /// The kernel has no SocketCAN (PF_CAN) at all.
    NoSocketCan { name: String, source: io::Error },
    /// Any other I/O error, with what was being done.
    Io {
        what: &'static str,
        name: String,
        source: io::Error,
    },
}

impl fmt::Display for EndpointError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            EndpointError::NoInterface { name } => write!(
                f,
                "CAN interface '{name}' does not exist; create it with: ip link add dev {name} type vcan; ip link set up {name}"
            ),
            EndpointError::NoSocketCan { name, source } => write!(
                f,
                "cannot open CAN interface '{name}': this kernel has no SocketCAN ({source}); on a kernel with CAN: \
                 modprobe vcan; ip link add dev {name} type vcan; ip link set up {name} (here: run under tests/hil/hil-run)"
            ),
            EndpointError::Io { what, name, source } => write!(f, "CAN interface '{name}': {what}: {source}"),
        }
    }
}

impl std::error::Error for EndpointError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            EndpointError::NoInterface { .. } => None,
            EndpointError::NoSocketCan { source, .. } | EndpointError::Io { source, .. } => {
                Some(source)
            }
        }
    }
}

/// Counters of what the endpoint saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EndpointStats {
    pub rx: u64,
    pub tx: u64,
    /// Error frames, extended or remote frames: not for the drives.
    pub rx_ignored: u64,
    /// Frames the kernel queue refused (ENOBUFS / would block), or not sent while the interface
    /// was down.
    pub tx_dropped: u64,
    /// Reads and sends that found the interface down (ENETDOWN).
    pub link_down: u64,
}

/// ENETDOWN (Linux): the interface is down (`ip link set ... down`).
const ENETDOWN: i32 = 100;

/// The drives on one SocketCAN interface.
pub struct CanEndpoint {
    name: String,
    socket: CanSocket,
    drives: DriveSet,
    stats: EndpointStats,
}

fn open_error(name: &str, e: io::Error) -> EndpointError {
    match e.raw_os_error() {
        Some(19) => EndpointError::NoInterface { name: name.into() },
        // EAFNOSUPPORT (97) / EPROTONOSUPPORT (93): no PF_CAN in this kernel
        Some(97) | Some(93) => EndpointError::NoSocketCan {
            name: name.into(),
            source: e,
        },
        _ if e.kind() == io::ErrorKind::NotFound => {
            EndpointError::NoInterface { name: name.into() }
        }
        _ => EndpointError::Io {
            what: "open",
            name: name.into(),
            source: e,
        },
    }
}

impl CanEndpoint {
    /// Open `ifname` with drives at `nodes` (default configuration each).
    pub fn open_nodes(ifname: &str, nodes: &[NodeId]) -> Result<CanEndpoint, EndpointError> {
        Self::open(ifname, DriveSet::with_nodes(nodes).drives().to_vec())
    }

    /// Open `ifname` with these drives. The interface must exist; the error says how to create it.
    pub fn open(ifname: &str, drives: Vec<Drive>) -> Result<CanEndpoint, EndpointError> {
        if !std::path::Path::new("/sys/class/net").join(ifname).exists() {
            return Err(EndpointError::NoInterface {
                name: ifname.into(),
            });
        }
        let socket = CanSocket::open(ifname).map_err(|e| open_error(ifname, e))?;
        socket
            .set_nonblocking(true)
            .map_err(|e| EndpointError::Io {
                what: "set non-blocking",
                name: ifname.into(),
                source: e,
            })?;
        Ok(CanEndpoint {
            name: ifname.into(),
            socket,
            drives: DriveSet::new(drives),
            stats: EndpointStats::default(),
        })
    }

    pub fn drives(&self) -> &[Drive] {
        self.drives.drives()
    }
    pub fn drives_mut(&mut self) -> &mut [Drive] {
        self.drives.drives_mut()
    }
    pub fn stats(&self) -> EndpointStats {
        self.stats
    }

    /// One sim tick: receive every pending frame and hand it to every drive (as on a bus), then
    /// advance the drives by `dt` seconds, and send everything they produced.
    pub fn step(&mut self, now: Duration, dt: f64) -> Result<(), EndpointError> {
        let mut out: Vec<RawFrame> = Vec::new();
        loop {
            match self.socket.read_frame() {
                Ok(frame) => {
                    let raw = match &frame {
                        CanFrame::Data(_) => raw_from_frame(&frame).ok(),
                        _ => None,
                    };
                    match raw {
                        Some(raw) => {
                            self.stats.rx += 1;
                            self.drives.on_frame(raw.id, raw.data(), now, &mut out);
                        }
                        None => self.stats.rx_ignored += 1,
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                // The interface went down (a test takes vcan0 down mid-run, as a master PC's
                // adapter can go down): the drives are on their own bus and run on, unheard and
                // hearing nothing, as real ones do; their master watch (0x1016) reacts.
                Err(e) if e.raw_os_error() == Some(ENETDOWN) => {
                    self.stats.link_down += 1;
                    break;
                }
                Err(e) => {
                    return Err(EndpointError::Io {
                        what: "read",
                        name: self.name.clone(),
                        source: e,
                    })
                }
            }
        }
        self.drives.tick(now, dt, &mut out);
        for raw in out {
            self.send(&raw)?;
        }
        Ok(())
    }

    fn send(&mut self, raw: &RawFrame) -> Result<(), EndpointError> {
        let Ok(frame) = raw_to_frame::<CanFrame>(raw) else {
            return Ok(()); // a drive never produces an invalid frame; nothing to send
        };
        match self.socket.write_frame(&frame) {
            Ok(()) => {
                self.stats.tx += 1;
                Ok(())
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock || e.raw_os_error() == Some(105) => {
                self.stats.tx_dropped += 1; // ENOBUFS: the queue is full, as on a saturated bus
                Ok(())
            }
            Err(e) if e.raw_os_error() == Some(ENETDOWN) => {
                self.stats.tx_dropped += 1;
                self.stats.link_down += 1;
                Ok(())
            }
            Err(e) => Err(EndpointError::Io {
                what: "write",
                name: self.name.clone(),
                source: e,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_interface_says_how_to_create_it() {
        let e = CanEndpoint::open_nodes("mocanope0", &[NodeId::new(1).unwrap()])
            .err()
            .expect("must fail");
        let msg = e.to_string();
        assert!(matches!(e, EndpointError::NoInterface { .. }), "{msg}");
        assert!(msg.contains("'mocanope0' does not exist"), "{msg}");
        assert!(
            msg.contains("ip link add dev mocanope0 type vcan; ip link set up mocanope0"),
            "{msg}"
        );
    }

    #[test]
    fn open_errors_are_classified() {
        let e = open_error("vcan0", io::Error::from_raw_os_error(97));
        assert!(e.to_string().contains("no SocketCAN"), "{e}");
        let e = open_error("vcan0", io::Error::from_raw_os_error(19));
        assert!(matches!(e, EndpointError::NoInterface { .. }));
        let e = open_error("vcan0", io::Error::from_raw_os_error(1));
        assert!(matches!(e, EndpointError::Io { .. }));
    }
}
