//! CANopen (CiA 301) with the CiA 402 drive profile: the subset the base's four wheel drives speak.
//!
//! Style follows smoltcp: each object has a zero-copy `Packet<T: AsRef<[u8]>>` view over the frame's
//! data bytes (`new_checked`, accessors, setters on `AsMut`) and a plain `Repr` with `parse` and
//! `emit`. [`Message::classify`] turns any received (identifier, data) pair into a typed [`Message`];
//! identifiers outside the product's set become [`Message::Unknown`] (callers count them).
//!
//! No crate on crates.io offers a no_std, zero-copy, allocation-free CiA 301/402 codec with this
//! split (the `canopen` style crates are std, or master stacks with their own I/O), so this is
//! written by hand; the frames themselves go through `embedded_can::Frame` ([`frame`]).
//!
//! # The product's bus (COB-IDs, 11-bit, node-id `n` in 1..=127; drives default to 1..=4)
//!
//! | object | COB-ID | bytes | content |
//! |---|---|---|---|
//! | NMT | 0x000 | 2 | command, node-id (0 = all) |
//! | SYNC | 0x080 | 0 (or 1: counter) | |
//! | EMCY | 0x080 + n | 8 | error code u16, error register u8, 5 vendor bytes |
//! | TPDO1 | 0x180 + n | 6 | 0x6041 statusword u16, 0x606C velocity actual value i32 |
//! | TPDO2 | 0x280 + n | 4 | 0x6064 position actual value i32 |
//! | RPDO1 | 0x200 + n | 6 | 0x6040 controlword u16, 0x60FF target velocity i32 |
//! | SDO tx (server to client) | 0x580 + n | 8 | expedited upload/download responses, abort |
//! | SDO rx (client to server) | 0x600 + n | 8 | expedited upload/download requests, abort |
//! | heartbeat | 0x700 + n | 1 | NMT state |
//!
//! PDO communication parameters (see [`pdo`]): RPDO1 transmission type 1 (synchronous: the
//! drive acts on it at the SYNC after reception), TPDO1 and TPDO2 transmission type 1 (sent on
//! every SYNC).
//! Multi-byte values are little-endian. Velocity and position are in the drive's units
//! (encoder counts per second and counts); see `sim::drive` for the defaults.

pub mod busload;
pub mod cia402;
pub mod emcy;
pub mod frame;
pub mod message;
pub mod nmt;
pub mod pdo;
pub mod sdo;

pub use frame::{from_frame, to_frame};
pub use message::Message;

use core::fmt;

/// Declares the zero-copy view of one object's data bytes, smoltcp-style:
/// `$name<T: AsRef<[u8]>>` with `LEN`, `new_unchecked`, `new_checked` and `check_len` (exactly
/// `LEN` bytes, else the typed [`Error::Truncated`] / [`Error::TooLong`]) and `into_inner`, plus
/// the private field helpers (`u8_at`, `bytes_at` and their setters on `AsMut`; multi-byte
/// values go through `from_le_bytes` / `to_le_bytes`) that each object's accessors use.
macro_rules! packet_view {
    ($(#[$attr:meta])* $name:ident, $len:expr) => {
        $(#[$attr])*
        #[derive(Debug, Clone)]
        pub struct $name<T: AsRef<[u8]>> {
            buffer: T,
        }

        impl<T: AsRef<[u8]>> $name<T> {
            /// The object's data length, bytes.
            pub const LEN: u8 = $len;
            /// A view without the length check (accessors panic on a short buffer, as smoltcp's).
            pub const fn new_unchecked(buffer: T) -> Self {
                $name { buffer }
            }
            /// A view of exactly `LEN` bytes, or the typed length error.
            pub fn new_checked(buffer: T) -> $crate::can::Result<Self> {
                let p = Self::new_unchecked(buffer);
                p.check_len()?;
                Ok(p)
            }
            /// `Truncated` below `LEN` bytes, `TooLong` above.
            pub fn check_len(&self) -> $crate::can::Result<()> {
                $crate::can::check_exact(self.buffer.as_ref(), Self::LEN)
            }
            /// The buffer, given back.
            pub fn into_inner(self) -> T {
                self.buffer
            }
            #[allow(dead_code)]
            fn u8_at(&self, i: usize) -> u8 {
                self.buffer.as_ref()[i]
            }
            #[allow(dead_code)]
            fn bytes_at<const N: usize>(&self, i: usize) -> [u8; N] {
                let mut b = [0u8; N];
                b.copy_from_slice(&self.buffer.as_ref()[i..i + N]);
                b
            }
        }

        impl<T: AsRef<[u8]> + AsMut<[u8]>> $name<T> {
            #[allow(dead_code)]
            fn set_u8_at(&mut self, i: usize, v: u8) {
                self.buffer.as_mut()[i] = v;
            }
            #[allow(dead_code)]
            fn set_bytes_at<const N: usize>(&mut self, i: usize, v: [u8; N]) {
                self.buffer.as_mut()[i..i + N].copy_from_slice(&v);
            }
        }
    };
}
pub(crate) use packet_view;

/// Everything a CAN decoder can reject, each saying what was wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error {
    /// Fewer data bytes than the object needs.
    Truncated { need: u8, got: u8 },
    /// More data bytes than the object allows.
    TooLong { max: u8, got: u8 },
    /// A standard identifier above 0x7FF.
    IdOutOfRange(u32),
    /// An extended (29-bit) identifier: CANopen's objects use standard identifiers.
    ExtendedId(u32),
    /// A remote (RTR) frame: the product uses no remote requests.
    RemoteFrame(u16),
    /// A node-id outside 1..=127 (0 only means "all" in an NMT command).
    InvalidNodeId(u8),
    /// An NMT command byte that CiA 301 does not define.
    UnknownNmtCommand(u8),
    /// A heartbeat state byte that CiA 301 does not define.
    UnknownNmtState(u8),
    /// An SDO command specifier outside the expedited subset (segmented, block or unknown).
    UnsupportedSdoCommand(u8),
    /// An SDO initiate with e = 0: a segmented transfer, which this subset does not support.
    SdoSegmented(u8),
    /// An expedited SDO payload length outside 1..=4.
    SdoLength(u8),
    /// A frame would not fit the `embedded_can::Frame` implementation (its `new` returned `None`).
    FrameConstruction,
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Error::Truncated { need, got } => {
                write!(f, "truncated: need {need} data bytes, got {got}")
            }
            Error::TooLong { max, got } => {
                write!(f, "too long: at most {max} data bytes, got {got}")
            }
            Error::IdOutOfRange(id) => write!(f, "identifier {id:#x} is above 0x7FF"),
            Error::ExtendedId(id) => write!(
                f,
                "extended identifier {id:#x}: CANopen uses 11-bit identifiers"
            ),
            Error::RemoteFrame(id) => write!(f, "remote frame on {id:#x}: not used on this bus"),
            Error::InvalidNodeId(n) => write!(f, "node-id {n} is outside 1..=127"),
            Error::UnknownNmtCommand(c) => write!(f, "unknown NMT command {c:#04x}"),
            Error::UnknownNmtState(s) => write!(f, "unknown NMT state {s:#04x} in heartbeat"),
            Error::UnsupportedSdoCommand(c) => {
                write!(
                    f,
                    "SDO command byte {c:#04x} is not an expedited initiate or abort"
                )
            }
            Error::SdoSegmented(c) => write!(
                f,
                "SDO command byte {c:#04x} starts a segmented transfer (unsupported)"
            ),
            Error::SdoLength(n) => write!(f, "expedited SDO length {n} is outside 1..=4"),
            Error::FrameConstruction => {
                write!(f, "the CAN frame type refused the identifier or data")
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for Error {}

pub type Result<T> = core::result::Result<T, Error>;

/// A CANopen node-id, 1..=127.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct NodeId(u8);

impl NodeId {
    /// A node-id in 1..=127, or `Error::InvalidNodeId`.
    pub const fn new(id: u8) -> Result<NodeId> {
        if id >= 1 && id <= 127 {
            Ok(NodeId(id))
        } else {
            Err(Error::InvalidNodeId(id))
        }
    }
    pub const fn get(self) -> u8 {
        self.0
    }
}

/// An 11-bit CAN identifier (COB-ID).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct CanId(u16);

impl CanId {
    pub const NMT: CanId = CanId(0x000);
    pub const SYNC: CanId = CanId(0x080);

    /// An identifier in 0..=0x7FF, or `Error::IdOutOfRange`.
    pub const fn new(id: u16) -> Result<CanId> {
        if id <= 0x7FF {
            Ok(CanId(id))
        } else {
            Err(Error::IdOutOfRange(id as u32))
        }
    }
    pub const fn raw(self) -> u16 {
        self.0
    }
    /// The function code's base (the identifier's top 4 bits, as a COB-ID base: 0x000, 0x080, ...).
    pub const fn function_base(self) -> u16 {
        self.0 & 0x780
    }
    /// The low 7 bits: the node-id of a per-node object (0 for NMT and SYNC).
    pub const fn node_bits(self) -> u8 {
        (self.0 & 0x7F) as u8
    }
    /// `base + node`, e.g. `CanId::for_node(cob::TPDO1, n)`.
    pub const fn for_node(base: u16, node: NodeId) -> CanId {
        CanId((base & 0x780) | node.0 as u16)
    }
}

/// COB-ID bases of the CiA 301 predefined connection set.
pub mod cob {
    pub const NMT: u16 = 0x000;
    pub const SYNC: u16 = 0x080;
    pub const EMCY: u16 = 0x080;
    pub const TPDO1: u16 = 0x180;
    pub const RPDO1: u16 = 0x200;
    pub const TPDO2: u16 = 0x280;
    pub const RPDO2: u16 = 0x300;
    pub const TPDO3: u16 = 0x380;
    pub const RPDO3: u16 = 0x400;
    pub const TPDO4: u16 = 0x480;
    pub const RPDO4: u16 = 0x500;
    pub const SDO_TX: u16 = 0x580;
    pub const SDO_RX: u16 = 0x600;
    pub const HEARTBEAT: u16 = 0x700;
}

/// Object dictionary indices used by the product (CiA 301 / CiA 402).
pub mod od {
    /// CiA 301 0x1000 device type (u32: profile number in the low 16 bits, 402 for a drive).
    pub const DEVICE_TYPE: u16 = 0x1000;
    /// CiA 301 0x1018 identity object: sub 1 vendor-id, 2 product code, 3 revision number,
    /// 4 serial number (each u32).
    pub const IDENTITY: u16 = 0x1018;
    pub const CONSUMER_HEARTBEAT_TIME: u16 = 0x1016;
    pub const PRODUCER_HEARTBEAT_TIME: u16 = 0x1017;
    pub const RPDO1_COMMUNICATION: u16 = 0x1400;
    pub const RPDO1_MAPPING: u16 = 0x1600;
    pub const TPDO1_COMMUNICATION: u16 = 0x1800;
    pub const TPDO2_COMMUNICATION: u16 = 0x1801;
    pub const TPDO1_MAPPING: u16 = 0x1A00;
    pub const TPDO2_MAPPING: u16 = 0x1A01;
    pub const CONTROLWORD: u16 = 0x6040;
    pub const STATUSWORD: u16 = 0x6041;
    pub const ABORT_CONNECTION_OPTION_CODE: u16 = 0x6007;
    pub const QUICK_STOP_OPTION_CODE: u16 = 0x605A;
    pub const QUICK_STOP_DECELERATION: u16 = 0x6085;
    /// 0x6007 value: quick stop on a connection loss (heartbeat / life guarding event).
    pub const ABORT_CONNECTION_QUICK_STOP: i16 = 3;
    pub const MODES_OF_OPERATION: u16 = 0x6060;
    pub const MODES_OF_OPERATION_DISPLAY: u16 = 0x6061;
    pub const POSITION_ACTUAL_VALUE: u16 = 0x6064;
    pub const VELOCITY_ACTUAL_VALUE: u16 = 0x606C;
    pub const PROFILE_ACCELERATION: u16 = 0x6083;
    pub const PROFILE_DECELERATION: u16 = 0x6084;
    pub const TARGET_VELOCITY: u16 = 0x60FF;
    /// CiA 402 0x60C2 interpolation time period: sub 1 value (u8), sub 2 index (i8, the power
    /// of ten of the second): the period is value x 10^index s.
    pub const INTERPOLATION_TIME_PERIOD: u16 = 0x60C2;
    /// CiA 402 0x6502 supported drive modes (u32, one bit per mode).
    pub const SUPPORTED_DRIVE_MODES: u16 = 0x6502;
    /// 0x6502 bit of profile velocity mode (bit 2).
    pub const SUPPORTS_PROFILE_VELOCITY: u32 = 1 << 2;
    /// 0x6502 bit of cyclic synchronous velocity mode (bit 8).
    pub const SUPPORTS_CYCLIC_SYNC_VELOCITY: u32 = 1 << 8;
    /// 0x6060 value: profile velocity mode.
    pub const MODE_PROFILE_VELOCITY: i8 = 3;
    /// 0x6060 value: cyclic synchronous velocity mode.
    pub const MODE_CYCLIC_SYNC_VELOCITY: i8 = 9;
}

/// Check that `data` has exactly `n` bytes.
pub(crate) fn check_exact(data: &[u8], n: u8) -> Result<()> {
    if data.len() < n as usize {
        Err(Error::Truncated {
            need: n,
            got: data.len() as u8,
        })
    } else {
        check_max(data, n)
    }
}

/// Check that `data` has at most `n` bytes.
pub(crate) fn check_max(data: &[u8], n: u8) -> Result<()> {
    if data.len() > n as usize {
        Err(Error::TooLong {
            max: n,
            got: data.len().min(255) as u8,
        })
    } else {
        Ok(())
    }
}
