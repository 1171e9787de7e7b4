//! The LCM type fingerprint, computed at compile time.
//!
//! lcm-gen hashes, for every member in declaration order: the member name,
//! the primitive type name (compound members contribute their own
//! fingerprint instead; this crate has none), the number of dimensions,
//! and for each dimension its mode (0 constant, 1 variable) and its size
//! token as written (`"10"` or `"num_joints"`). Every string enters as its
//! length followed by its bytes; each step is
//! `v = ((v << 8) ^ (v >> 55)) + c` on a signed 64-bit value starting at
//! `0x12345678`, with `c` a C `char` (signed). The struct name is not part
//! of the hash. The generated code then adds nested types' hashes (none
//! here) and rotates left by one bit; that rotated value is the 8-byte
//! big-endian prefix of every message.
//!
//! Written from the description of lcm-gen's `lcm_struct_hash`; the
//! `lcm_fingerprint` test checks every type against the constant the
//! Debian `lcm-gen` binary emits.

/// One array dimension of an LCM member.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dim {
    /// Fixed size, with the size token as written in the `.lcm` file.
    Const(&'static str),
    /// Variable size, taken from the earlier integer member of this name.
    Var(&'static str),
}

/// One member of an LCM struct, as lcm-gen hashes it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Member {
    /// Member name.
    pub name: &'static str,
    /// LCM primitive type name (`int64_t`, `double`, `string`, ...).
    pub lcm_type: &'static str,
    /// Array dimensions, outermost first (empty for a scalar).
    pub dims: &'static [Dim],
}

const fn hash_update(v: i64, c: i8) -> i64 {
    ((v << 8) ^ (v >> 55)).wrapping_add(c as i64)
}

const fn hash_string_update(mut v: i64, s: &str) -> i64 {
    let b = s.as_bytes();
    // lcm-gen passes strlen() through a `char`.
    v = hash_update(v, b.len() as u8 as i8);
    let mut i = 0;
    while i < b.len() {
        v = hash_update(v, b[i] as i8);
        i += 1;
    }
    v
}

/// lcm-gen's `lcm_struct_hash` over the members (before the rotation).
pub const fn base_hash(members: &[Member]) -> u64 {
    let mut v: i64 = 0x1234_5678;
    let mut i = 0;
    while i < members.len() {
        let m = &members[i];
        v = hash_string_update(v, m.name);
        v = hash_string_update(v, m.lcm_type);
        v = hash_update(v, m.dims.len() as u8 as i8);
        let mut j = 0;
        while j < m.dims.len() {
            match m.dims[j] {
                Dim::Const(size) => {
                    v = hash_update(v, 0);
                    v = hash_string_update(v, size);
                }
                Dim::Var(size) => {
                    v = hash_update(v, 1);
                    v = hash_string_update(v, size);
                }
            }
            j += 1;
        }
        i += 1;
    }
    v as u64
}

/// The on-wire fingerprint of a struct without nested types: the base hash
/// rotated left by one bit.
pub const fn fingerprint(members: &[Member]) -> u64 {
    base_hash(members).rotate_left(1)
}
