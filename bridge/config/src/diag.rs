//! [`Diag`]: how the file writes a diagonal matrix (one number, or one per coordinate).

use std::fmt;

use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::Deserialize;

/// A diagonal given either as one number (times the identity) or as N numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Diag<const N: usize>(pub [f64; N]);

impl<const N: usize> Diag<N> {
    /// `value` times the identity.
    pub const fn splat(value: f64) -> Self {
        Diag([value; N])
    }
}

impl<'de, const N: usize> Deserialize<'de> for Diag<N> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<const N: usize>;
        impl<'de, const N: usize> Visitor<'de> for V<N> {
            type Value = Diag<N>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write!(f, "one number or an array of {N} numbers")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Diag<N>, E> {
                Ok(Diag([v; N]))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Diag<N>, E> {
                Ok(Diag([v as f64; N]))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Diag<N>, E> {
                Ok(Diag([v as f64; N]))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Diag<N>, A::Error> {
                let mut out = [0.0; N];
                for (i, slot) in out.iter_mut().enumerate() {
                    *slot = seq
                        .next_element::<f64>()?
                        .ok_or_else(|| de::Error::invalid_length(i, &self))?;
                }
                if seq.next_element::<de::IgnoredAny>()?.is_some() {
                    return Err(de::Error::invalid_length(N + 1, &self));
                }
                Ok(Diag(out))
            }
        }
        d.deserialize_any(V::<N>)
    }
}
