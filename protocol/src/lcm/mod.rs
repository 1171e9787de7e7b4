//! LCM messages: Drake's Panda types (`drake.lcmt_panda_status`,
//! `drake.lcmt_panda_command`) and the product's own (`moca.*`).
//!
//! The `.lcm` files in `protocol/lcm/` are the source of truth. The Rust
//! types are **written by hand and checked against them**, not generated
//! by a build script, because:
//! - the Rust side needs facts the `.lcm` language has no place for: the
//!   fixed capacity of every variable array and string (7 joints, N bytes),
//!   which `heapless` type to use, and documentation in Rust terms;
//! - a build.rs parser would be a second, untested implementation of
//!   lcm-gen's grammar, while the authoritative parser is lcm-gen itself;
//! - each member is still written once: the `lcm_message!` macro derives
//!   the fingerprint, encoder, decoder, length, visitor and test builder
//!   from one member list per type.
//!
//! The check: the fingerprint covers every member's name, type, array
//! dimensions and their order, so `tests/lcm_fingerprint.rs` (Rust
//! `BASE_HASH` = the constant `lcm-gen -c` emits for the `.lcm` file, and
//! `FINGERPRINT` = what lcm-gen's Python code computes at run time) fails
//! for any divergence of the member list; `tests/lcm_peer.rs` checks the
//! bytes field for field against lcm-gen's Python code in both directions,
//! and `scripts/build-lcm-jar.sh` + `tests/lcm_java.rs` against its Java code.
//!
//! Encoding and decoding allocate nothing: `encode` writes into the
//! caller's buffer, `decode` returns a value with fixed-capacity arrays.
//! [`PandaStatusView`] reads the 1 kHz arm status in place.
//!
//! Non-finite doubles: `decode` refuses them with
//! [`DecodeError::NonFinite`] (naming the field and index), so a NaN from
//! the wire can never reach the controller; `decode_allow_non_finite`
//! accepts them for tools that only display data. `encode` refuses them too.

pub mod codec;
pub mod drake;
pub mod fingerprint;
pub mod moca;

pub use codec::{FieldSource, FieldValue, FieldVisitor, IntSlice, LcmMessage};
pub use drake::{F64Array, PandaCommand, PandaStatus, PandaStatusView, MAX_JOINTS};
pub use moca::{
    EeTargetCommand, Event, GripperCommand, ModeCommand, ResumeCommand, SimGroundTruth,
    StopCommand, WholebodyStatus, REASON_CAPACITY,
};

use core::fmt;

/// Why bytes were refused as an LCM message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DecodeError {
    /// The input ends before the message does.
    Truncated {
        /// Bytes needed to read the next item.
        needed: usize,
        /// Bytes available.
        available: usize,
    },
    /// The 8-byte prefix is not this type's fingerprint.
    Fingerprint {
        /// This type's fingerprint.
        expected: u64,
        /// What the input carries.
        found: u64,
    },
    /// An array count is negative or exceeds the fixed capacity.
    ArrayLength {
        /// The count member.
        field: &'static str,
        /// Its value on the wire.
        count: i32,
        /// The Rust capacity.
        capacity: usize,
    },
    /// A string length (NUL included) is < 1 or exceeds the capacity.
    StringLength {
        /// The string member.
        field: &'static str,
        /// Length on the wire (NUL included).
        length: i32,
        /// Capacity in bytes (NUL excluded).
        capacity: usize,
    },
    /// A string's last byte is not NUL.
    StringNotTerminated {
        /// The string member.
        field: &'static str,
    },
    /// A NUL byte inside a string (C peers would see a shorter string).
    StringInteriorNul {
        /// The string member.
        field: &'static str,
    },
    /// A string is not UTF-8.
    StringNotUtf8 {
        /// The string member.
        field: &'static str,
    },
    /// A boolean byte other than 0 or 1.
    InvalidBool {
        /// The boolean member.
        field: &'static str,
        /// The byte found.
        value: u8,
    },
    /// A NaN or infinite double (refused so that the caller never uses it).
    NonFinite {
        /// The member.
        field: &'static str,
        /// Element index (0 for a scalar).
        index: usize,
    },
    /// Bytes left after the message.
    TrailingBytes {
        /// How many.
        extra: usize,
    },
}

/// Why a value could not be encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EncodeError {
    /// The output buffer is shorter than `encoded_len()`.
    BufferTooSmall {
        /// Bytes needed.
        needed: usize,
        /// Buffer length.
        available: usize,
    },
    /// Arrays sharing one count member have different lengths.
    LengthMismatch {
        /// The count member.
        count: &'static str,
        /// The count (length of the first array using it).
        count_value: usize,
        /// The array whose length differs.
        field: &'static str,
        /// Its length.
        len: usize,
    },
    /// A NaN or infinite double.
    NonFinite {
        /// The member.
        field: &'static str,
        /// Element index (0 for a scalar).
        index: usize,
    },
    /// A NUL byte inside a string.
    StringInteriorNul {
        /// The string member.
        field: &'static str,
    },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            DecodeError::Truncated { needed, available } => write!(
                f,
                "LCM message truncated: needs at least {needed} bytes, got {available}"
            ),
            DecodeError::Fingerprint { expected, found } => write!(
                f,
                "LCM fingerprint mismatch: expected {expected:#018x}, found {found:#018x} (wrong type on this channel?)"
            ),
            DecodeError::ArrayLength {
                field,
                count,
                capacity,
            } => write!(f, "LCM array count {field} = {count} outside 0..={capacity}"),
            DecodeError::StringLength {
                field,
                length,
                capacity,
            } => write!(
                f,
                "LCM string {field} length {length} (NUL included) outside 1..={}",
                capacity + 1
            ),
            DecodeError::StringNotTerminated { field } => {
                write!(f, "LCM string {field} is not NUL-terminated")
            }
            DecodeError::StringInteriorNul { field } => {
                write!(f, "LCM string {field} contains a NUL byte")
            }
            DecodeError::StringNotUtf8 { field } => write!(f, "LCM string {field} is not UTF-8"),
            DecodeError::InvalidBool { field, value } => {
                write!(f, "LCM boolean {field} = {value}, expected 0 or 1")
            }
            DecodeError::NonFinite { field, index } => {
                write!(f, "LCM double {field}[{index}] is NaN or infinite")
            }
            DecodeError::TrailingBytes { extra } => {
                write!(f, "{extra} bytes after the end of the LCM message")
            }
        }
    }
}

impl fmt::Display for EncodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            EncodeError::BufferTooSmall { needed, available } => write!(
                f,
                "LCM encode buffer too small: needs {needed} bytes, has {available}"
            ),
            EncodeError::LengthMismatch {
                count,
                count_value,
                field,
                len,
            } => write!(
                f,
                "LCM array {field} has {len} elements but {count} = {count_value}"
            ),
            EncodeError::NonFinite { field, index } => {
                write!(f, "LCM double {field}[{index}] is NaN or infinite")
            }
            EncodeError::StringInteriorNul { field } => {
                write!(f, "LCM string {field} contains a NUL byte")
            }
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for DecodeError {}
#[cfg(feature = "std")]
impl std::error::Error for EncodeError {}
