//! Expedited SDO transfers (CiA 301): initiate upload / download with up to 4 data bytes, and abort.
//!
//! Frame layout (always 8 bytes): byte 0 command specifier, bytes 1-2 index (LE), byte 3
//! sub-index, bytes 4-7 data (or the abort code, u32 LE). Requests travel client to server on
//! 0x600 + node-id ([`SdoRequest`]), responses server to client on 0x580 + node-id ([`SdoResponse`]).
//! Segmented and block transfers are outside this subset and are rejected with a typed error.

use super::{packet_view, Error, Result};

packet_view!(
    /// Zero-copy view of an SDO frame's 8 data bytes.
    SdoPacket,
    8
);

impl<T: AsRef<[u8]>> SdoPacket<T> {
    /// Byte 0, whole.
    pub fn command(&self) -> u8 {
        self.u8_at(0)
    }
    /// The command specifier (bits 7-5 of byte 0).
    pub fn specifier(&self) -> u8 {
        self.command() >> 5
    }
    /// n: the number of bytes of byte 4-7 that carry no data (bits 3-2), valid when e = s = 1.
    pub fn unused(&self) -> u8 {
        (self.command() >> 2) & 0x3
    }
    /// e: expedited transfer (bit 1).
    pub fn expedited(&self) -> bool {
        self.command() & 0x2 != 0
    }
    /// s: size indicated (bit 0).
    pub fn size_indicated(&self) -> bool {
        self.command() & 0x1 != 0
    }
    pub fn index(&self) -> u16 {
        u16::from_le_bytes(self.bytes_at(1))
    }
    pub fn subindex(&self) -> u8 {
        self.u8_at(3)
    }
    pub fn data(&self) -> [u8; 4] {
        self.bytes_at(4)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> SdoPacket<T> {
    pub fn set_command(&mut self, c: u8) {
        self.set_u8_at(0, c);
    }
    pub fn set_index(&mut self, i: u16) {
        self.set_bytes_at(1, i.to_le_bytes());
    }
    pub fn set_subindex(&mut self, s: u8) {
        self.set_u8_at(3, s);
    }
    pub fn set_data(&mut self, d: [u8; 4]) {
        self.set_bytes_at(4, d);
    }
}

/// 1 to 4 bytes of expedited data (little-endian values).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Expedited {
    len: u8,
    bytes: [u8; 4],
}

impl Expedited {
    /// `len` in 1..=4; bytes past `len` are zeroed.
    pub fn new(bytes: [u8; 4], len: u8) -> Result<Expedited> {
        if !(1..=4).contains(&len) {
            return Err(Error::SdoLength(len));
        }
        let mut b = [0u8; 4];
        b[..len as usize].copy_from_slice(&bytes[..len as usize]);
        Ok(Expedited { len, bytes: b })
    }
    pub fn from_u8(v: u8) -> Expedited {
        Expedited {
            len: 1,
            bytes: [v, 0, 0, 0],
        }
    }
    pub fn from_i8(v: i8) -> Expedited {
        Self::from_u8(v as u8)
    }
    pub fn from_u16(v: u16) -> Expedited {
        let b = v.to_le_bytes();
        Expedited {
            len: 2,
            bytes: [b[0], b[1], 0, 0],
        }
    }
    pub fn from_i16(v: i16) -> Expedited {
        Self::from_u16(v as u16)
    }
    pub fn from_u32(v: u32) -> Expedited {
        Expedited {
            len: 4,
            bytes: v.to_le_bytes(),
        }
    }
    pub fn from_i32(v: i32) -> Expedited {
        Self::from_u32(v as u32)
    }
    pub fn len(&self) -> u8 {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        false
    }
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len as usize]
    }
    /// The value zero-extended to 32 bits, whatever its length.
    pub fn as_u32(&self) -> u32 {
        u32::from_le_bytes(self.bytes)
    }
    /// The value sign-extended from its length to 32 bits.
    pub fn as_i32(&self) -> i32 {
        let shift = 32 - 8 * self.len as u32;
        ((self.as_u32() << shift) as i32) >> shift
    }
    pub(crate) fn raw(&self) -> [u8; 4] {
        self.bytes
    }
}

/// An SDO abort code (CiA 301 Table 22), with its meaning.
macro_rules! abort_codes {
    ($($name:ident = $code:expr, $text:expr;)*) => {
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum AbortCode {
            $(#[doc = $text] $name,)*
            /// A code CiA 301 does not list (or a manufacturer's).
            Other(u32),
        }
        impl AbortCode {
            pub const fn code(self) -> u32 {
                match self { $(AbortCode::$name => $code,)* AbortCode::Other(c) => c }
            }
            /// The canonical variant for a code: a listed code never becomes `Other`.
            pub const fn from_code(c: u32) -> AbortCode {
                match c { $($code => AbortCode::$name,)* c => AbortCode::Other(c) }
            }
            pub const fn text(self) -> &'static str {
                match self { $(AbortCode::$name => $text,)* AbortCode::Other(_) => "unlisted abort code" }
            }
            /// Every listed code, for tests and tables.
            pub const ALL: &'static [AbortCode] = &[$(AbortCode::$name,)*];
        }
    };
}

abort_codes! {
    ToggleBit = 0x0503_0000, "toggle bit not alternated";
    Timeout = 0x0504_0000, "SDO protocol timed out";
    InvalidCommand = 0x0504_0001, "client/server command specifier not valid or unknown";
    InvalidBlockSize = 0x0504_0002, "invalid block size (block mode only)";
    InvalidSequence = 0x0504_0003, "invalid sequence number (block mode only)";
    CrcError = 0x0504_0004, "CRC error (block mode only)";
    OutOfMemory = 0x0504_0005, "out of memory";
    UnsupportedAccess = 0x0601_0000, "unsupported access to an object";
    WriteOnly = 0x0601_0001, "attempt to read a write only object";
    ReadOnly = 0x0601_0002, "attempt to write a read only object";
    NoObject = 0x0602_0000, "object does not exist in the object dictionary";
    NotMappable = 0x0604_0041, "object cannot be mapped to the PDO";
    PdoLengthExceeded = 0x0604_0042, "the number and length of the objects to be mapped would exceed PDO length";
    ParameterIncompatible = 0x0604_0043, "general parameter incompatibility reason";
    InternalIncompatible = 0x0604_0047, "general internal incompatibility in the device";
    HardwareError = 0x0606_0000, "access failed due to a hardware error";
    LengthMismatch = 0x0607_0010, "data type does not match, length of service parameter does not match";
    LengthTooHigh = 0x0607_0012, "data type does not match, length of service parameter too high";
    LengthTooLow = 0x0607_0013, "data type does not match, length of service parameter too low";
    NoSubindex = 0x0609_0011, "sub-index does not exist";
    InvalidValue = 0x0609_0030, "invalid value for parameter (download only)";
    ValueTooHigh = 0x0609_0031, "value of parameter written too high (download only)";
    ValueTooLow = 0x0609_0032, "value of parameter written too low (download only)";
    MaxBelowMin = 0x0609_0036, "maximum value is less than minimum value";
    NoResource = 0x060A_0023, "resource not available: SDO connection";
    General = 0x0800_0000, "general error";
    CannotTransfer = 0x0800_0020, "data cannot be transferred or stored to the application";
    LocalControl = 0x0800_0021, "data cannot be transferred or stored to the application because of local control";
    DeviceState = 0x0800_0022, "data cannot be transferred or stored to the application because of the present device state";
    NoDictionary = 0x0800_0023, "object dictionary dynamic generation fails or no object dictionary is present";
    NoData = 0x0800_0024, "no data available";
}

/// Client-to-server SDO (COB-ID 0x600 + node-id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SdoRequest {
    /// Initiate download (write), expedited: ccs = 1.
    Download {
        index: u16,
        subindex: u8,
        data: Expedited,
    },
    /// Initiate upload (read): ccs = 2.
    Upload { index: u16, subindex: u8 },
    /// Abort transfer: cs = 4.
    Abort {
        index: u16,
        subindex: u8,
        code: AbortCode,
    },
}

/// Server-to-client SDO (COB-ID 0x580 + node-id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SdoResponse {
    /// Initiate download response: scs = 3.
    Download { index: u16, subindex: u8 },
    /// Initiate upload response, expedited: scs = 2.
    Upload {
        index: u16,
        subindex: u8,
        data: Expedited,
    },
    /// Abort transfer: cs = 4.
    Abort {
        index: u16,
        subindex: u8,
        code: AbortCode,
    },
}

const CCS_DOWNLOAD: u8 = 1;
const CS_UPLOAD: u8 = 2;
const SCS_DOWNLOAD: u8 = 3;
const CS_ABORT: u8 = 4;

fn expedited_cmd(cs: u8, d: &Expedited) -> u8 {
    (cs << 5) | ((4 - d.len) << 2) | 0x3
}

fn parse_expedited<T: AsRef<[u8]>>(p: &SdoPacket<T>) -> Result<Expedited> {
    if !p.expedited() {
        return Err(Error::SdoSegmented(p.command()));
    }
    // e = 1, s = 0: "unspecified number of bytes": take all four.
    let len = if p.size_indicated() {
        4 - p.unused()
    } else {
        4
    };
    Expedited::new(p.data(), len)
}

/// What an expedited-subset SDO frame carries, in either direction: data (the download request,
/// the upload response), nothing (the upload request, the download response), or an abort code.
#[derive(Clone, Copy)]
enum Body {
    Data(Expedited),
    Empty,
    Abort(AbortCode),
}

/// One direction's command specifiers: `data` for the frame with [`Body::Data`], `empty` for the
/// one with [`Body::Empty`] (the abort's, 4, is the same both ways).
#[derive(Clone, Copy)]
struct Specifiers {
    data: u8,
    empty: u8,
}

/// Client to server: initiate download (ccs 1) carries the data, initiate upload (ccs 2) none.
const REQUEST: Specifiers = Specifiers {
    data: CCS_DOWNLOAD,
    empty: CS_UPLOAD,
};
/// Server to client: initiate upload (scs 2) carries the data, initiate download (scs 3) none.
const RESPONSE: Specifiers = Specifiers {
    data: CS_UPLOAD,
    empty: SCS_DOWNLOAD,
};

impl Specifiers {
    /// (index, sub-index, body) of a frame, after the length check.
    fn parse<T: AsRef<[u8]>>(self, p: &SdoPacket<T>) -> Result<(u16, u8, Body)> {
        p.check_len()?;
        let body = match p.specifier() {
            cs if cs == self.data => Body::Data(parse_expedited(p)?),
            cs if cs == self.empty => Body::Empty,
            CS_ABORT => Body::Abort(AbortCode::from_code(u32::from_le_bytes(p.data()))),
            _ => return Err(Error::UnsupportedSdoCommand(p.command())),
        };
        Ok((p.index(), p.subindex(), body))
    }

    fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(
        self,
        (index, subindex, body): (u16, u8, Body),
        p: &mut SdoPacket<T>,
    ) {
        let (cmd, data) = match body {
            Body::Data(d) => (expedited_cmd(self.data, &d), d.raw()),
            Body::Empty => (self.empty << 5, [0; 4]),
            Body::Abort(code) => (CS_ABORT << 5, code.code().to_le_bytes()),
        };
        p.set_command(cmd);
        p.set_index(index);
        p.set_subindex(subindex);
        p.set_data(data);
    }
}

/// `parse`, `emit`, `buffer_len` and `index` of one direction's enum (`$ty`), whose variant
/// `$data` carries the expedited data and `$empty` none, through its [`Specifiers`].
macro_rules! sdo_codec {
    ($ty:ident, $spec:expr, data: $data:ident, empty: $empty:ident) => {
        impl $ty {
            pub fn parse<T: AsRef<[u8]>>(p: &SdoPacket<T>) -> Result<$ty> {
                let (index, subindex, body) = $spec.parse(p)?;
                Ok(match body {
                    Body::Data(data) => $ty::$data {
                        index,
                        subindex,
                        data,
                    },
                    Body::Empty => $ty::$empty { index, subindex },
                    Body::Abort(code) => $ty::Abort {
                        index,
                        subindex,
                        code,
                    },
                })
            }
            fn fields(&self) -> (u16, u8, Body) {
                match *self {
                    $ty::$data {
                        index,
                        subindex,
                        data,
                    } => (index, subindex, Body::Data(data)),
                    $ty::$empty { index, subindex } => (index, subindex, Body::Empty),
                    $ty::Abort {
                        index,
                        subindex,
                        code,
                    } => (index, subindex, Body::Abort(code)),
                }
            }
            pub const fn buffer_len(&self) -> usize {
                8
            }
            pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, p: &mut SdoPacket<T>) {
                $spec.emit(self.fields(), p);
            }
            pub fn index(&self) -> (u16, u8) {
                let (index, subindex, _) = self.fields();
                (index, subindex)
            }
        }
    };
}

sdo_codec!(SdoRequest, REQUEST, data: Download, empty: Upload);
sdo_codec!(SdoResponse, RESPONSE, data: Upload, empty: Download);
