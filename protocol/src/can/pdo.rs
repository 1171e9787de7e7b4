//! The product's PDO mapping (fixed; the master writes it to each drive at configuration).
//!
//! | PDO | COB-ID | comm. object | transmission type | mapping object | mapped objects (entry values) | bytes |
//! |---|---|---|---|---|---|---|
//! | RPDO1 | 0x200 + n | 0x1400 | 0xFF (event driven: acted on at reception) | 0x1600 | 0x6040:00 controlword u16 (0x60400010), 0x60FF:00 target velocity i32 (0x60FF0020) | 6 |
//! | TPDO1 | 0x180 + n | 0x1800 | 1 (every SYNC) | 0x1A00 | 0x6041:00 statusword u16 (0x60410010), 0x606C:00 velocity actual value i32 (0x606C0020) | 6 |
//! | TPDO2 | 0x280 + n | 0x1801 | 1 (every SYNC) | 0x1A01 | 0x6064:00 position actual value i32 (0x60640020) | 4 |
//!
//! A PDO whose length differs from its mapping is rejected (CiA 301 has the receiver raise EMCY
//! 0x8210 / 0x8220 in that case).

use super::{check_exact, Result};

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
/// RPDO1 transmission type: event driven.
pub const RPDO1_TRANSMISSION_TYPE: u8 = 0xFF;
/// TPDO1 / TPDO2 transmission type: synchronous, every SYNC.
pub const TPDO_TRANSMISSION_TYPE: u8 = 1;

macro_rules! pdo_packet {
    ($packet:ident, $len:expr) => {
        #[derive(Debug, Clone)]
        pub struct $packet<T: AsRef<[u8]>> {
            buffer: T,
        }
        impl<T: AsRef<[u8]>> $packet<T> {
            pub const LEN: u8 = $len;
            pub const fn new_unchecked(buffer: T) -> Self {
                $packet { buffer }
            }
            pub fn new_checked(buffer: T) -> Result<Self> {
                let p = Self::new_unchecked(buffer);
                p.check_len()?;
                Ok(p)
            }
            pub fn check_len(&self) -> Result<()> {
                check_exact(self.buffer.as_ref(), Self::LEN)
            }
            pub fn into_inner(self) -> T {
                self.buffer
            }
            #[allow(dead_code)]
            fn u16_at(&self, i: usize) -> u16 {
                let b = self.buffer.as_ref();
                u16::from_le_bytes([b[i], b[i + 1]])
            }
            fn i32_at(&self, i: usize) -> i32 {
                let b = self.buffer.as_ref();
                i32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
            }
        }
        impl<T: AsRef<[u8]> + AsMut<[u8]>> $packet<T> {
            #[allow(dead_code)]
            fn set_u16_at(&mut self, i: usize, v: u16) {
                self.buffer.as_mut()[i..i + 2].copy_from_slice(&v.to_le_bytes());
            }
            fn set_i32_at(&mut self, i: usize, v: i32) {
                self.buffer.as_mut()[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
    };
}

pdo_packet!(Rpdo1Packet, 6);
pdo_packet!(Tpdo1Packet, 6);
pdo_packet!(Tpdo2Packet, 4);

impl<T: AsRef<[u8]>> Rpdo1Packet<T> {
    pub fn controlword(&self) -> u16 {
        self.u16_at(0)
    }
    pub fn target_velocity(&self) -> i32 {
        self.i32_at(2)
    }
}
impl<T: AsRef<[u8]> + AsMut<[u8]>> Rpdo1Packet<T> {
    pub fn set_controlword(&mut self, v: u16) {
        self.set_u16_at(0, v)
    }
    pub fn set_target_velocity(&mut self, v: i32) {
        self.set_i32_at(2, v)
    }
}

impl<T: AsRef<[u8]>> Tpdo1Packet<T> {
    pub fn statusword(&self) -> u16 {
        self.u16_at(0)
    }
    pub fn velocity_actual(&self) -> i32 {
        self.i32_at(2)
    }
}
impl<T: AsRef<[u8]> + AsMut<[u8]>> Tpdo1Packet<T> {
    pub fn set_statusword(&mut self, v: u16) {
        self.set_u16_at(0, v)
    }
    pub fn set_velocity_actual(&mut self, v: i32) {
        self.set_i32_at(2, v)
    }
}

impl<T: AsRef<[u8]>> Tpdo2Packet<T> {
    pub fn position_actual(&self) -> i32 {
        self.i32_at(0)
    }
}
impl<T: AsRef<[u8]> + AsMut<[u8]>> Tpdo2Packet<T> {
    pub fn set_position_actual(&mut self, v: i32) {
        self.set_i32_at(0, v)
    }
}

/// RPDO1: 0x6040 controlword, 0x60FF target velocity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Rpdo1Repr {
    pub controlword: u16,
    pub target_velocity: i32,
}

impl Rpdo1Repr {
    pub fn parse<T: AsRef<[u8]>>(p: &Rpdo1Packet<T>) -> Result<Self> {
        p.check_len()?;
        Ok(Rpdo1Repr {
            controlword: p.controlword(),
            target_velocity: p.target_velocity(),
        })
    }
    pub const fn buffer_len(&self) -> usize {
        6
    }
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, p: &mut Rpdo1Packet<T>) {
        p.set_controlword(self.controlword);
        p.set_target_velocity(self.target_velocity);
    }
}

/// TPDO1: 0x6041 statusword, 0x606C velocity actual value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Tpdo1Repr {
    pub statusword: u16,
    pub velocity_actual: i32,
}

impl Tpdo1Repr {
    pub fn parse<T: AsRef<[u8]>>(p: &Tpdo1Packet<T>) -> Result<Self> {
        p.check_len()?;
        Ok(Tpdo1Repr {
            statusword: p.statusword(),
            velocity_actual: p.velocity_actual(),
        })
    }
    pub const fn buffer_len(&self) -> usize {
        6
    }
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, p: &mut Tpdo1Packet<T>) {
        p.set_statusword(self.statusword);
        p.set_velocity_actual(self.velocity_actual);
    }
}

/// TPDO2: 0x6064 position actual value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Tpdo2Repr {
    pub position_actual: i32,
}

impl Tpdo2Repr {
    pub fn parse<T: AsRef<[u8]>>(p: &Tpdo2Packet<T>) -> Result<Self> {
        p.check_len()?;
        Ok(Tpdo2Repr {
            position_actual: p.position_actual(),
        })
    }
    pub const fn buffer_len(&self) -> usize {
        4
    }
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, p: &mut Tpdo2Packet<T>) {
        p.set_position_actual(self.position_actual);
    }
}
