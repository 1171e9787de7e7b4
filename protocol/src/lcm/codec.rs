//! The LCM wire encoding (big-endian, declaration order) and the
//! `lcm_message!` macro that writes every type's codec from one field list.

use super::{DecodeError, EncodeError};

/// A primitive LCM scalar type.
pub trait Prim: Copy + Sized {
    /// Name in `.lcm` files (`int64_t`, `double`, `boolean`, ...).
    const LCM_NAME: &'static str;
    /// Bytes on the wire.
    const SIZE: usize;
    /// Writes `self` big-endian into `out` (exactly `SIZE` bytes).
    fn put(self, out: &mut [u8]);
    /// Reads from exactly `SIZE` bytes; `Err(byte)` for an invalid boolean.
    fn get(b: &[u8]) -> Result<Self, u8>;
    /// `false` for NaN and infinities (integers are always finite).
    fn is_finite(self) -> bool {
        true
    }
    /// The value for a [`FieldVisitor`].
    fn value(self) -> FieldValue<'static>;
    /// A value from a [`FieldSource`] (integers are truncated to the type).
    fn from_source(src: &mut dyn FieldSource, name: &'static str) -> Self;
}

macro_rules! int_prim {
    ($t:ty, $name:literal, $variant:ident) => {
        impl Prim for $t {
            const LCM_NAME: &'static str = $name;
            const SIZE: usize = core::mem::size_of::<$t>();
            fn put(self, out: &mut [u8]) {
                out.copy_from_slice(&self.to_be_bytes());
            }
            fn get(b: &[u8]) -> Result<Self, u8> {
                let mut a = [0u8; core::mem::size_of::<$t>()];
                a.copy_from_slice(b);
                Ok(<$t>::from_be_bytes(a))
            }
            fn value(self) -> FieldValue<'static> {
                FieldValue::Int(self as i64)
            }
            fn from_source(src: &mut dyn FieldSource, name: &'static str) -> Self {
                src.int(name) as $t
            }
        }
        impl IntPrim for $t {
            fn slice(s: &[Self]) -> IntSlice<'_> {
                IntSlice::$variant(s)
            }
        }
    };
}
int_prim!(i8, "int8_t", I8);
int_prim!(i16, "int16_t", I16);
int_prim!(i32, "int32_t", I32);
int_prim!(i64, "int64_t", I64);

/// An integer [`Prim`] (the element type of an `ints(T, N)` array member).
pub trait IntPrim: Prim {
    /// The array as a [`FieldValue::Ints`] payload.
    fn slice(s: &[Self]) -> IntSlice<'_>;
}

/// A fixed-size integer array member, borrowed in its own element type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IntSlice<'a> {
    /// `int8_t name[N]`.
    I8(&'a [i8]),
    /// `int16_t name[N]`.
    I16(&'a [i16]),
    /// `int32_t name[N]`.
    I32(&'a [i32]),
    /// `int64_t name[N]`.
    I64(&'a [i64]),
}

impl IntSlice<'_> {
    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            IntSlice::I8(s) => s.len(),
            IntSlice::I16(s) => s.len(),
            IntSlice::I32(s) => s.len(),
            IntSlice::I64(s) => s.len(),
        }
    }
    /// No elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Element `i`, widened to `i64`.
    pub fn get(&self, i: usize) -> Option<i64> {
        match self {
            IntSlice::I8(s) => s.get(i).map(|&x| x as i64),
            IntSlice::I16(s) => s.get(i).map(|&x| x as i64),
            IntSlice::I32(s) => s.get(i).map(|&x| x as i64),
            IntSlice::I64(s) => s.get(i).copied(),
        }
    }
    /// The elements, widened to `i64`.
    pub fn iter(&self) -> impl Iterator<Item = i64> + '_ {
        (0..self.len()).filter_map(move |i| self.get(i))
    }
}

impl Prim for f64 {
    const LCM_NAME: &'static str = "double";
    const SIZE: usize = 8;
    fn put(self, out: &mut [u8]) {
        out.copy_from_slice(&self.to_be_bytes());
    }
    fn get(b: &[u8]) -> Result<Self, u8> {
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(f64::from_be_bytes(a))
    }
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
    fn value(self) -> FieldValue<'static> {
        FieldValue::Float(self)
    }
    fn from_source(src: &mut dyn FieldSource, name: &'static str) -> Self {
        src.float(name)
    }
}

impl Prim for bool {
    const LCM_NAME: &'static str = "boolean";
    const SIZE: usize = 1;
    fn put(self, out: &mut [u8]) {
        out[0] = self as u8;
    }
    fn get(b: &[u8]) -> Result<Self, u8> {
        match b[0] {
            0 => Ok(false),
            1 => Ok(true),
            other => Err(other),
        }
    }
    fn value(self) -> FieldValue<'static> {
        FieldValue::Bool(self)
    }
    fn from_source(src: &mut dyn FieldSource, name: &'static str) -> Self {
        src.int(name) & 1 == 1
    }
}

/// One field's value, as handed to a [`FieldVisitor`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum FieldValue<'a> {
    /// Any integer member (`int8_t` .. `int64_t`), including array counts.
    Int(i64),
    /// A `double` member.
    Float(f64),
    /// A `boolean` member.
    Bool(bool),
    /// A `string` member.
    Str(&'a str),
    /// A `double` array member (fixed or variable length).
    Floats(&'a [f64]),
    /// A fixed-size integer array member (`int8_t` .. `int64_t`).
    Ints(IntSlice<'a>),
}

/// Receives every wire field of a message in declaration order, with the
/// `.lcm` member names (array counts included): for logs, plots and the
/// peer tests. Allocates nothing by itself.
pub trait FieldVisitor {
    /// Called once per member.
    fn field(&mut self, name: &'static str, value: FieldValue<'_>);
}

/// Supplies field values to build a message (`from_source`): used by the
/// property tests to generate every type from one random stream.
pub trait FieldSource {
    /// An integer; the caller truncates it to the member's width.
    fn int(&mut self, name: &'static str) -> i64;
    /// A double.
    fn float(&mut self, name: &'static str) -> f64;
    /// A length in `0..=capacity` for a variable array or string.
    fn len(&mut self, name: &'static str, capacity: usize) -> usize;
    /// A character for a string (the caller skips NUL).
    fn char(&mut self, name: &'static str) -> char;
}

/// What every LCM message type offers (the same as its inherent
/// associated items), for code generic over message types: publishers,
/// log readers, tests.
pub trait LcmMessage: Sized {
    /// Full LCM type name (`package.struct`).
    const LCM_TYPE: &'static str;
    /// The members as lcm-gen hashes them.
    const MEMBERS: &'static [crate::lcm::fingerprint::Member];
    /// lcm-gen's struct hash (the constant in its generated code).
    const BASE_HASH: u64;
    /// The 8-byte fingerprint that prefixes every message.
    const FINGERPRINT: u64;
    /// Largest possible encoding.
    const MAX_ENCODED_LEN: usize;
    /// Bytes `encode` writes.
    fn encoded_len(&self) -> usize;
    /// Encodes into `buf`, returns the bytes written.
    fn encode(&self, buf: &mut [u8]) -> Result<usize, EncodeError>;
    /// Decodes one whole message, refusing non-finite doubles.
    fn decode(bytes: &[u8]) -> Result<Self, DecodeError>;
    /// Decodes one whole message, accepting non-finite doubles.
    fn decode_allow_non_finite(bytes: &[u8]) -> Result<Self, DecodeError>;
    /// Hands every wire member to `v`.
    fn visit(&self, v: &mut dyn FieldVisitor);
    /// Builds a value from `src`.
    fn from_source(src: &mut dyn FieldSource) -> Self;
}

/// Bounds-checked big-endian reader over the input bytes.
pub(crate) struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
    allow_non_finite: bool,
}

impl<'a> Reader<'a> {
    pub(crate) fn new(buf: &'a [u8], allow_non_finite: bool) -> Self {
        Reader {
            buf,
            pos: 0,
            allow_non_finite,
        }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], DecodeError> {
        let end = self.pos.checked_add(n).ok_or(DecodeError::Truncated {
            needed: usize::MAX,
            available: self.buf.len(),
        })?;
        match self.buf.get(self.pos..end) {
            Some(s) => {
                self.pos = end;
                Ok(s)
            }
            None => Err(DecodeError::Truncated {
                needed: end,
                available: self.buf.len(),
            }),
        }
    }

    pub(crate) fn fingerprint(&mut self, expected: u64) -> Result<(), DecodeError> {
        let found = i64::get(self.take(8)?).unwrap_or(0) as u64;
        if found != expected {
            return Err(DecodeError::Fingerprint { expected, found });
        }
        Ok(())
    }

    pub(crate) fn scalar<T: Prim>(
        &mut self,
        field: &'static str,
        index: usize,
    ) -> Result<T, DecodeError> {
        let b = self.take(T::SIZE)?;
        let v = T::get(b).map_err(|value| DecodeError::InvalidBool { field, value })?;
        if !self.allow_non_finite && !v.is_finite() {
            return Err(DecodeError::NonFinite { field, index });
        }
        Ok(v)
    }

    pub(crate) fn count(
        &mut self,
        field: &'static str,
        capacity: usize,
    ) -> Result<usize, DecodeError> {
        let count: i32 = self.scalar(field, 0)?;
        if count < 0 || count as usize > capacity {
            return Err(DecodeError::ArrayLength {
                field,
                count,
                capacity,
            });
        }
        Ok(count as usize)
    }

    pub(crate) fn doubles(
        &mut self,
        field: &'static str,
        out: &mut [f64],
    ) -> Result<(), DecodeError> {
        // One bounds check for the whole array, so truncation is reported
        // before any element is read.
        let bytes = self.take(out.len() * 8)?;
        for (i, (o, b)) in out.iter_mut().zip(bytes.chunks_exact(8)).enumerate() {
            let v = f64::get(b).unwrap_or(0.0);
            if !self.allow_non_finite && !v.is_finite() {
                return Err(DecodeError::NonFinite { field, index: i });
            }
            *o = v;
        }
        Ok(())
    }

    pub(crate) fn ints<T: Prim>(
        &mut self,
        field: &'static str,
        out: &mut [T],
    ) -> Result<(), DecodeError> {
        let bytes = self.take(out.len() * T::SIZE)?;
        for (o, b) in out.iter_mut().zip(bytes.chunks_exact(T::SIZE)) {
            *o = T::get(b).map_err(|value| DecodeError::InvalidBool { field, value })?;
        }
        Ok(())
    }

    pub(crate) fn var_doubles<const N: usize>(
        &mut self,
        field: &'static str,
        count: usize,
    ) -> Result<heapless::Vec<f64, N>, DecodeError> {
        let mut v = heapless::Vec::new();
        if v.resize(count, 0.0).is_err() {
            return Err(DecodeError::ArrayLength {
                field,
                count: count as i32,
                capacity: N,
            });
        }
        self.doubles(field, &mut v)?;
        Ok(v)
    }

    pub(crate) fn string<const N: usize>(
        &mut self,
        field: &'static str,
    ) -> Result<heapless::String<N>, DecodeError> {
        let length: i32 = self.scalar(field, 0)?;
        // The length counts the terminating NUL.
        if length < 1 || (length - 1) as usize > N {
            return Err(DecodeError::StringLength {
                field,
                length,
                capacity: N,
            });
        }
        let b = self.take(length as usize)?;
        let (body, nul) = b.split_at(b.len() - 1);
        if nul != [0] {
            return Err(DecodeError::StringNotTerminated { field });
        }
        if body.contains(&0) {
            return Err(DecodeError::StringInteriorNul { field });
        }
        let s = core::str::from_utf8(body).map_err(|_| DecodeError::StringNotUtf8 { field })?;
        let mut out = heapless::String::new();
        // Cannot fail: body.len() <= N was checked above.
        out.push_str(s).map_err(|_| DecodeError::StringLength {
            field,
            length,
            capacity: N,
        })?;
        Ok(out)
    }

    pub(crate) fn finish(self) -> Result<(), DecodeError> {
        let extra = self.buf.len() - self.pos;
        if extra != 0 {
            return Err(DecodeError::TrailingBytes { extra });
        }
        Ok(())
    }
}

/// Bounds-checked big-endian writer into the caller's buffer.
pub(crate) struct Writer<'a> {
    buf: &'a mut [u8],
    pos: usize,
}

impl<'a> Writer<'a> {
    pub(crate) fn new(buf: &'a mut [u8], needed: usize) -> Result<Self, EncodeError> {
        if buf.len() < needed {
            return Err(EncodeError::BufferTooSmall {
                needed,
                available: buf.len(),
            });
        }
        Ok(Writer { buf, pos: 0 })
    }

    fn take(&mut self, n: usize) -> Result<&mut [u8], EncodeError> {
        let available = self.buf.len();
        let end = self.pos + n;
        match self.buf.get_mut(self.pos..end) {
            Some(s) => {
                self.pos = end;
                Ok(s)
            }
            None => Err(EncodeError::BufferTooSmall {
                needed: end,
                available,
            }),
        }
    }

    pub(crate) fn scalar<T: Prim>(
        &mut self,
        field: &'static str,
        index: usize,
        v: T,
    ) -> Result<(), EncodeError> {
        if !v.is_finite() {
            return Err(EncodeError::NonFinite { field, index });
        }
        v.put(self.take(T::SIZE)?);
        Ok(())
    }

    pub(crate) fn doubles(&mut self, field: &'static str, v: &[f64]) -> Result<(), EncodeError> {
        for (index, x) in v.iter().enumerate() {
            self.scalar(field, index, *x)?;
        }
        Ok(())
    }

    pub(crate) fn ints<T: Prim>(
        &mut self,
        field: &'static str,
        v: &[T],
    ) -> Result<(), EncodeError> {
        for (index, x) in v.iter().enumerate() {
            self.scalar(field, index, *x)?;
        }
        Ok(())
    }

    pub(crate) fn string(&mut self, field: &'static str, s: &str) -> Result<(), EncodeError> {
        if s.as_bytes().contains(&0) {
            return Err(EncodeError::StringInteriorNul { field });
        }
        self.scalar(field, 0, (s.len() + 1) as i32)?;
        self.take(s.len())?.copy_from_slice(s.as_bytes());
        self.take(1)?[0] = 0;
        Ok(())
    }

    pub(crate) fn finish(self) -> usize {
        self.pos
    }
}

/// Declares the codec of one LCM struct from its member list, in `.lcm`
/// order. Field kinds:
/// - `scalar(T)`: a primitive (`i8`, `i16`, `i32`, `i64`, `f64`, `bool`);
/// - `array(N)`: `double name[N]`, Rust `[f64; N]`;
/// - `ints(T, N)`: an integer array `int32_t name[N]` (`T` one of `i8` ..
///   `i64`), Rust `[T; N]`;
/// - `count(first_array, CAP)`: an `int32_t` array count, not a Rust field:
///   encoded as `first_array.len()`; every array using it must have that length;
/// - `var(count, CAP)`: `double name[count]`, Rust `heapless::Vec<f64, CAP>`;
/// - `string(CAP)`: `string name`, Rust `heapless::String<CAP>`.
///
/// The struct itself is written by hand (with its documentation); the
/// macro writes `FINGERPRINT`, `MEMBERS`, `encode`, `decode`, `encoded_len`,
/// `visit` and `from_source`, so each member is listed once.
macro_rules! lcm_message {
    (
        $ty:ident, $lcm_name:literal;
        $( $f:ident : $kind:ident ( $($arg:tt)* ) ),+ $(,)?
    ) => {
        impl $ty {
            /// Full LCM type name (`package.struct`).
            pub const LCM_TYPE: &'static str = $lcm_name;
            /// The members as lcm-gen hashes them.
            pub const MEMBERS: &'static [$crate::lcm::fingerprint::Member] = &[
                $( lcm_message!(@member $f $kind ($($arg)*)) ),+
            ];
            /// lcm-gen's struct hash (the constant in its generated code).
            pub const BASE_HASH: u64 = $crate::lcm::fingerprint::base_hash(Self::MEMBERS);
            /// The 8-byte fingerprint that prefixes every message.
            pub const FINGERPRINT: u64 = $crate::lcm::fingerprint::fingerprint(Self::MEMBERS);
            /// Largest possible encoding (every array and string full).
            pub const MAX_ENCODED_LEN: usize = 8 $( + lcm_message!(@maxlen $kind ($($arg)*)) )+;

            /// Bytes that `encode` writes for this value, fingerprint included.
            pub fn encoded_len(&self) -> usize {
                8 $( + lcm_message!(@len self $f $kind ($($arg)*)) )+
            }

            /// Encodes into `buf` (fingerprint first); returns the number of
            /// bytes written. Refuses non-finite doubles, arrays whose length
            /// differs from their count's, and NUL inside strings. Allocates
            /// nothing.
            #[allow(unused_variables)]
            pub fn encode(&self, buf: &mut [u8]) -> Result<usize, $crate::lcm::EncodeError> {
                let mut w = $crate::lcm::codec::Writer::new(buf, self.encoded_len())?;
                w.scalar("fingerprint", 0, Self::FINGERPRINT as i64)?;
                $( lcm_message!(@enc w self $f $kind ($($arg)*)); )+
                Ok(w.finish())
            }

            /// Decodes one whole message: checks the fingerprint, every array
            /// count against its capacity, truncation, booleans (0 or 1),
            /// strings (length, NUL, UTF-8), trailing bytes, and refuses
            /// NaN or infinite doubles with [`DecodeError::NonFinite`]
            /// (use [`Self::decode_allow_non_finite`] to accept them, e.g.
            /// when reading a log). Allocates nothing.
            ///
            /// [`DecodeError::NonFinite`]: $crate::lcm::DecodeError::NonFinite
            pub fn decode(bytes: &[u8]) -> Result<Self, $crate::lcm::DecodeError> {
                Self::decode_impl(bytes, false)
            }

            /// As [`Self::decode`], but NaN and infinities are accepted.
            pub fn decode_allow_non_finite(bytes: &[u8]) -> Result<Self, $crate::lcm::DecodeError> {
                Self::decode_impl(bytes, true)
            }

            #[allow(unused_mut)]
            fn decode_impl(bytes: &[u8], allow_non_finite: bool) -> Result<Self, $crate::lcm::DecodeError> {
                let mut r = $crate::lcm::codec::Reader::new(bytes, allow_non_finite);
                r.fingerprint(Self::FINGERPRINT)?;
                let mut out = Self::default();
                $( lcm_message!(@dec r out $f $kind ($($arg)*)); )+
                r.finish()?;
                Ok(out)
            }

            /// Hands every wire member (counts included) to `v`, in order.
            pub fn visit(&self, v: &mut dyn $crate::lcm::FieldVisitor) {
                $( lcm_message!(@visit v self $f $kind ($($arg)*)); )+
            }

            /// Builds a value from `src` (property tests, fixtures).
            #[allow(unused_mut)]
            pub fn from_source(src: &mut dyn $crate::lcm::FieldSource) -> Self {
                let mut out = Self::default();
                $( lcm_message!(@src src out $f $kind ($($arg)*)); )+
                out
            }
        }

        impl $crate::lcm::LcmMessage for $ty {
            const LCM_TYPE: &'static str = $ty::LCM_TYPE;
            const MEMBERS: &'static [$crate::lcm::fingerprint::Member] = $ty::MEMBERS;
            const BASE_HASH: u64 = $ty::BASE_HASH;
            const FINGERPRINT: u64 = $ty::FINGERPRINT;
            const MAX_ENCODED_LEN: usize = $ty::MAX_ENCODED_LEN;
            fn encoded_len(&self) -> usize {
                $ty::encoded_len(self)
            }
            fn encode(&self, buf: &mut [u8]) -> Result<usize, $crate::lcm::EncodeError> {
                $ty::encode(self, buf)
            }
            fn decode(bytes: &[u8]) -> Result<Self, $crate::lcm::DecodeError> {
                $ty::decode(bytes)
            }
            fn decode_allow_non_finite(bytes: &[u8]) -> Result<Self, $crate::lcm::DecodeError> {
                $ty::decode_allow_non_finite(bytes)
            }
            fn visit(&self, v: &mut dyn $crate::lcm::FieldVisitor) {
                $ty::visit(self, v)
            }
            fn from_source(src: &mut dyn $crate::lcm::FieldSource) -> Self {
                $ty::from_source(src)
            }
        }
    };

    // ---- schema
    (@member $f:ident scalar ($t:ty)) => {
        $crate::lcm::fingerprint::Member { name: stringify!($f), lcm_type: <$t as $crate::lcm::codec::Prim>::LCM_NAME, dims: &[] }
    };
    (@member $f:ident array ($n:literal)) => {
        $crate::lcm::fingerprint::Member { name: stringify!($f), lcm_type: "double", dims: &[$crate::lcm::fingerprint::Dim::Const(stringify!($n))] }
    };
    (@member $f:ident ints ($t:ty, $n:literal)) => {
        $crate::lcm::fingerprint::Member { name: stringify!($f), lcm_type: <$t as $crate::lcm::codec::Prim>::LCM_NAME, dims: &[$crate::lcm::fingerprint::Dim::Const(stringify!($n))] }
    };
    (@member $f:ident count ($first:ident, $cap:literal)) => {
        $crate::lcm::fingerprint::Member { name: stringify!($f), lcm_type: "int32_t", dims: &[] }
    };
    (@member $f:ident var ($c:ident, $cap:literal)) => {
        $crate::lcm::fingerprint::Member { name: stringify!($f), lcm_type: "double", dims: &[$crate::lcm::fingerprint::Dim::Var(stringify!($c))] }
    };
    (@member $f:ident string ($cap:literal)) => {
        $crate::lcm::fingerprint::Member { name: stringify!($f), lcm_type: "string", dims: &[] }
    };

    // ---- lengths
    (@maxlen scalar ($t:ty)) => { <$t as $crate::lcm::codec::Prim>::SIZE };
    (@maxlen array ($n:literal)) => { 8 * $n };
    (@maxlen ints ($t:ty, $n:literal)) => { <$t as $crate::lcm::codec::Prim>::SIZE * $n };
    (@maxlen count ($first:ident, $cap:literal)) => { 4 };
    (@maxlen var ($c:ident, $cap:literal)) => { 8 * $cap };
    (@maxlen string ($cap:literal)) => { 4 + $cap + 1 };
    (@len $s:ident $f:ident scalar ($t:ty)) => { <$t as $crate::lcm::codec::Prim>::SIZE };
    (@len $s:ident $f:ident array ($n:literal)) => { 8 * $n };
    (@len $s:ident $f:ident ints ($t:ty, $n:literal)) => { <$t as $crate::lcm::codec::Prim>::SIZE * $n };
    (@len $s:ident $f:ident count ($first:ident, $cap:literal)) => { 4 };
    (@len $s:ident $f:ident var ($c:ident, $cap:literal)) => { 8 * $s.$f.len() };
    (@len $s:ident $f:ident string ($cap:literal)) => { 4 + $s.$f.len() + 1 };

    // ---- encode
    (@enc $w:ident $s:ident $f:ident scalar ($t:ty)) => {
        $w.scalar::<$t>(stringify!($f), 0, $s.$f)?
    };
    (@enc $w:ident $s:ident $f:ident array ($n:literal)) => {
        $w.doubles(stringify!($f), &$s.$f[..])?
    };
    (@enc $w:ident $s:ident $f:ident ints ($t:ty, $n:literal)) => {
        $w.ints::<$t>(stringify!($f), &$s.$f[..])?
    };
    (@enc $w:ident $s:ident $f:ident count ($first:ident, $cap:literal)) => {
        let $f = $s.$first.len();
        $w.scalar::<i32>(stringify!($f), 0, $f as i32)?
    };
    (@enc $w:ident $s:ident $f:ident var ($c:ident, $cap:literal)) => {
        if $s.$f.len() != $c {
            return Err($crate::lcm::EncodeError::LengthMismatch {
                count: stringify!($c),
                count_value: $c,
                field: stringify!($f),
                len: $s.$f.len(),
            });
        }
        $w.doubles(stringify!($f), &$s.$f[..])?
    };
    (@enc $w:ident $s:ident $f:ident string ($cap:literal)) => {
        $w.string(stringify!($f), $s.$f.as_str())?
    };

    // ---- decode
    (@dec $r:ident $o:ident $f:ident scalar ($t:ty)) => {
        $o.$f = $r.scalar::<$t>(stringify!($f), 0)?
    };
    (@dec $r:ident $o:ident $f:ident array ($n:literal)) => {
        $r.doubles(stringify!($f), &mut $o.$f[..])?
    };
    (@dec $r:ident $o:ident $f:ident ints ($t:ty, $n:literal)) => {
        $r.ints::<$t>(stringify!($f), &mut $o.$f[..])?
    };
    (@dec $r:ident $o:ident $f:ident count ($first:ident, $cap:literal)) => {
        let $f = $r.count(stringify!($f), $cap)?;
    };
    (@dec $r:ident $o:ident $f:ident var ($c:ident, $cap:literal)) => {
        $o.$f = $r.var_doubles::<$cap>(stringify!($f), $c)?
    };
    (@dec $r:ident $o:ident $f:ident string ($cap:literal)) => {
        $o.$f = $r.string::<$cap>(stringify!($f))?
    };

    // ---- visit
    (@visit $v:ident $s:ident $f:ident scalar ($t:ty)) => {
        $v.field(stringify!($f), $crate::lcm::codec::Prim::value($s.$f))
    };
    (@visit $v:ident $s:ident $f:ident array ($n:literal)) => {
        $v.field(stringify!($f), $crate::lcm::FieldValue::Floats(&$s.$f[..]))
    };
    (@visit $v:ident $s:ident $f:ident ints ($t:ty, $n:literal)) => {
        $v.field(stringify!($f), $crate::lcm::FieldValue::Ints(<$t as $crate::lcm::codec::IntPrim>::slice(&$s.$f[..])))
    };
    (@visit $v:ident $s:ident $f:ident count ($first:ident, $cap:literal)) => {
        $v.field(stringify!($f), $crate::lcm::FieldValue::Int($s.$first.len() as i64))
    };
    (@visit $v:ident $s:ident $f:ident var ($c:ident, $cap:literal)) => {
        $v.field(stringify!($f), $crate::lcm::FieldValue::Floats(&$s.$f[..]))
    };
    (@visit $v:ident $s:ident $f:ident string ($cap:literal)) => {
        $v.field(stringify!($f), $crate::lcm::FieldValue::Str($s.$f.as_str()))
    };

    // ---- build from a source
    (@src $src:ident $o:ident $f:ident scalar ($t:ty)) => {
        $o.$f = <$t as $crate::lcm::codec::Prim>::from_source($src, stringify!($f))
    };
    (@src $src:ident $o:ident $f:ident array ($n:literal)) => {
        for x in $o.$f.iter_mut() {
            *x = $src.float(stringify!($f));
        }
    };
    (@src $src:ident $o:ident $f:ident ints ($t:ty, $n:literal)) => {
        for x in $o.$f.iter_mut() {
            *x = <$t as $crate::lcm::codec::Prim>::from_source($src, stringify!($f));
        }
    };
    (@src $src:ident $o:ident $f:ident count ($first:ident, $cap:literal)) => {
        let $f = $src.len(stringify!($f), $cap).min($cap);
    };
    (@src $src:ident $o:ident $f:ident var ($c:ident, $cap:literal)) => {
        for _ in 0..$c {
            let _ = $o.$f.push($src.float(stringify!($f)));
        }
    };
    (@src $src:ident $o:ident $f:ident string ($cap:literal)) => {
        let n = $src.len(stringify!($f), $cap).min($cap);
        for _ in 0..n {
            let c = $src.char(stringify!($f));
            if c != '\0' && $o.$f.len() + c.len_utf8() <= $cap {
                let _ = $o.$f.push(c);
            }
        }
    };
}
pub(crate) use lcm_message;
