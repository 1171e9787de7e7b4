//! Bus load of the base's cyclic traffic, with worst-case bit stuffing.
//!
//! A classic CAN frame with an 11-bit identifier and `n` data bytes is `8n + 47` bits (SOF,
//! arbitration, control, data, CRC, delimiters, ACK, EOF and the 3-bit intermission). Stuff bits
//! are inserted after 5 equal bits in the 34 + 8n bits from SOF to the end of the CRC; in the worst
//! case that is `floor((34 + 8n - 1) / 4)` extra bits (Davis et al., "Controller Area Network
//! (CAN) schedulability analysis", 2007). So 55 bits for SYNC (n = 0) up to 135 bits for n = 8.

use core::fmt;

/// Worst-case length in bits of a classic base-format data frame with `data_len` bytes (0..=8),
/// stuff bits and intermission included.
pub const fn frame_bits_worst_case(data_len: u8) -> u32 {
    let n = data_len as u32;
    8 * n + 47 + (34 + 8 * n - 1) / 4
}

/// The cyclic traffic of one base cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusConfig {
    /// Bit rate in bit/s (e.g. 1_000_000, 500_000).
    pub bitrate: u32,
    /// The base cycle rate in Hz (SYNC rate).
    pub cycle_hz: f64,
    /// Number of drives on the bus.
    pub drives: u8,
    /// A SYNC frame (0 bytes) each cycle.
    pub sync: bool,
    /// RPDO1 (6 bytes) to every drive each cycle.
    pub rpdo1: bool,
    /// TPDO1 (6 bytes) from every drive each cycle.
    pub tpdo1: bool,
    /// TPDO2 (4 bytes) from every drive each cycle.
    pub tpdo2: bool,
    /// Heartbeat producer time of each drive in ms (1-byte frames, amortised over the cycles);
    /// 0 for none.
    pub heartbeat_ms: u32,
    /// The master's own heartbeat period in ms (one 1-byte frame); 0 for none.
    pub master_heartbeat_ms: u32,
}

impl BusConfig {
    /// The product's default traffic for `drives` drives at `bitrate` and `cycle_hz`: SYNC,
    /// RPDO1, TPDO1, TPDO2 every cycle and a 100 ms heartbeat.
    pub fn product(bitrate: u32, cycle_hz: f64, drives: u8) -> BusConfig {
        BusConfig {
            bitrate,
            cycle_hz,
            drives,
            sync: true,
            rpdo1: true,
            tpdo1: true,
            tpdo2: true,
            heartbeat_ms: 100,
            master_heartbeat_ms: 0,
        }
    }
}

/// The result of [`bus_load`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusLoad {
    /// Worst-case bits on the bus per base cycle (heartbeats amortised, so fractional).
    pub bits_per_cycle: f64,
    /// Bits the bus can carry in one base cycle (bitrate / cycle rate).
    pub bits_available: f64,
    /// `bits_per_cycle / bits_available`: 1.0 is a saturated bus.
    pub load: f64,
}

/// Why a configuration was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BusLoadError {
    /// Bit rate 0.
    ZeroBitrate,
    /// Cycle rate not finite or not positive.
    InvalidCycleRate(f64),
    /// The load limit is not in (0, 1].
    InvalidLimit(f64),
    /// The worst-case load exceeds the limit.
    OverLimit { load: f64, limit: f64 },
}

impl fmt::Display for BusLoadError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            BusLoadError::ZeroBitrate => write!(f, "CAN bit rate is 0"),
            BusLoadError::InvalidCycleRate(r) => write!(f, "base cycle rate {r} Hz is not a positive number"),
            BusLoadError::InvalidLimit(l) => write!(f, "bus load limit {l} is not in (0, 1]"),
            BusLoadError::OverLimit { load, limit } => write!(
                f,
                "worst-case CAN bus load {:.1} % exceeds the limit {:.1} %: lower the base cycle rate or the PDOs per cycle",
                load * 100.0,
                limit * 100.0
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for BusLoadError {}

/// Worst-case bits per base cycle and the load fraction.
pub fn bus_load(c: &BusConfig) -> Result<BusLoad, BusLoadError> {
    if c.bitrate == 0 {
        return Err(BusLoadError::ZeroBitrate);
    }
    if !(c.cycle_hz.is_finite() && c.cycle_hz > 0.0) {
        return Err(BusLoadError::InvalidCycleRate(c.cycle_hz));
    }
    let drives = c.drives as u32;
    let mut bits: u32 = 0;
    if c.sync {
        bits += frame_bits_worst_case(0);
    }
    if c.rpdo1 {
        bits += drives * frame_bits_worst_case(6);
    }
    if c.tpdo1 {
        bits += drives * frame_bits_worst_case(6);
    }
    if c.tpdo2 {
        bits += drives * frame_bits_worst_case(4);
    }
    let mut bits_per_cycle = bits as f64;
    if c.heartbeat_ms > 0 {
        // heartbeats per cycle = cycle period / heartbeat period
        let per_cycle = 1000.0 / (c.cycle_hz * c.heartbeat_ms as f64);
        bits_per_cycle += drives as f64 * frame_bits_worst_case(1) as f64 * per_cycle;
    }
    if c.master_heartbeat_ms > 0 {
        let per_cycle = 1000.0 / (c.cycle_hz * c.master_heartbeat_ms as f64);
        bits_per_cycle += frame_bits_worst_case(1) as f64 * per_cycle;
    }
    let bits_available = c.bitrate as f64 / c.cycle_hz;
    Ok(BusLoad {
        bits_per_cycle,
        bits_available,
        load: bits_per_cycle / bits_available,
    })
}

/// [`bus_load`], refusing a configuration whose load exceeds `limit` (a fraction in (0, 1]).
pub fn check_bus_load(c: &BusConfig, limit: f64) -> Result<BusLoad, BusLoadError> {
    if !(limit > 0.0 && limit <= 1.0) {
        return Err(BusLoadError::InvalidLimit(limit));
    }
    let l = bus_load(c)?;
    if l.load > limit {
        Err(BusLoadError::OverLimit {
            load: l.load,
            limit,
        })
    } else {
        Ok(l)
    }
}
