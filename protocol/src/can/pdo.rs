//! The product's PDO mapping (fixed; the master writes it to each drive at configuration).
//!
//! | PDO | COB-ID | comm. object | transmission type | mapping object | mapped objects (entry values) | bytes |
//! |---|---|---|---|---|---|---|
//! | RPDO1 | 0x200 + n | 0x1400 | 1 (synchronous: acted on at the SYNC after reception) | 0x1600 | 0x6040:00 controlword u16 (0x60400010), 0x60FF:00 target velocity i32 (0x60FF0020) | 6 |
//! | TPDO1 | 0x180 + n | 0x1800 | 1 (every SYNC) | 0x1A00 | 0x6041:00 statusword u16 (0x60410010), 0x606C:00 velocity actual value i32 (0x606C0020) | 6 |
//! | TPDO2 | 0x280 + n | 0x1801 | 1 (every SYNC) | 0x1A01 | 0x6064:00 position actual value i32 (0x60640020) | 4 |
//!
//! A PDO whose length differs from its mapping is rejected (CiA 301 has the receiver raise EMCY
//! 0x8210 / 0x8220 in that case).

use super::{packet_view, Result};

/// A PDO mapping entry value (index << 16 | subindex << 8 | bit length), as in 0x1600..0x1A3F.
pub const fn mapping_entry(index: u16, subindex: u8, bits: u8) -> u32 {
    ((index as u32) << 16) | ((subindex as u32) << 8) | bits as u32
}

/// RPDO1's mapping entries, in order.
pub const RPDO1_MAPPING: [u32; 2] = [mapping_entry(0x6040, 0, 16), mapping_entry(0x60FF, 0, 32)];
/// TPDO1's mapping entries, in order.
pub const TPDO1_MAPPING: [u32; 2] = [mapping_entry(0x6041, 0, 16), mapping_entry(0x606C, 0, 32)];
/// TPDO2's mapping entries, in order.
pub const TPDO2_MAPPING: [u32; 1] = [mapping_entry(0x6064, 0, 32)];
/// RPDO1 transmission type: synchronous (CiA 301 types 0..=240: the drive acts on the RPDO at
/// the next SYNC after its reception), so all four wheels take their new targets at the same
/// instant, however the frames were spread on the bus; costs one base cycle of latency.
pub const RPDO1_TRANSMISSION_TYPE: u8 = 1;
/// TPDO1 / TPDO2 transmission type: synchronous, every SYNC.
pub const TPDO_TRANSMISSION_TYPE: u8 = 1;

/// A PDO of fixed mapping: its zero-copy view `$packet` ([`packet_view`]) with a getter and a
/// setter per mapped object (little-endian at its byte offset), and its `$repr` with `parse`
/// (length checked) and `emit`.
macro_rules! pdo {
    (
        $(#[$pdoc:meta])* $packet:ident,
        $(#[$rdoc:meta])* $repr:ident,
        $len:expr,
        { $($(#[$fdoc:meta])* $field:ident / $setter:ident: $ty:ty = $at:expr),* $(,)? }
    ) => {
        packet_view!($(#[$pdoc])* $packet, $len);

        impl<T: AsRef<[u8]>> $packet<T> {
            $($(#[$fdoc])*
            pub fn $field(&self) -> $ty {
                <$ty>::from_le_bytes(self.bytes_at($at))
            })*
        }

        impl<T: AsRef<[u8]> + AsMut<[u8]>> $packet<T> {
            $(pub fn $setter(&mut self, v: $ty) {
                self.set_bytes_at($at, v.to_le_bytes())
            })*
        }

        $(#[$rdoc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
        pub struct $repr {
            $($(#[$fdoc])* pub $field: $ty,)*
        }

        impl $repr {
            pub fn parse<T: AsRef<[u8]>>(p: &$packet<T>) -> Result<Self> {
                p.check_len()?;
                Ok($repr {
                    $($field: p.$field(),)*
                })
            }
            pub const fn buffer_len(&self) -> usize {
                $len
            }
            pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, p: &mut $packet<T>) {
                $(p.$setter(self.$field);)*
            }
        }
    };
}

pdo!(
    /// Zero-copy view of RPDO1's 6 data bytes.
    Rpdo1Packet,
    /// RPDO1: 0x6040 controlword, 0x60FF target velocity.
    Rpdo1Repr,
    6,
    {
        /// 0x6040 controlword.
        controlword / set_controlword: u16 = 0,
        /// 0x60FF target velocity.
        target_velocity / set_target_velocity: i32 = 2,
    }
);

pdo!(
    /// Zero-copy view of TPDO1's 6 data bytes.
    Tpdo1Packet,
    /// TPDO1: 0x6041 statusword, 0x606C velocity actual value.
    Tpdo1Repr,
    6,
    {
        /// 0x6041 statusword.
        statusword / set_statusword: u16 = 0,
        /// 0x606C velocity actual value.
        velocity_actual / set_velocity_actual: i32 = 2,
    }
);

pdo!(
    /// Zero-copy view of TPDO2's 4 data bytes.
    Tpdo2Packet,
    /// TPDO2: 0x6064 position actual value.
    Tpdo2Repr,
    4,
    {
        /// 0x6064 position actual value.
        position_actual / set_position_actual: i32 = 0,
    }
);
