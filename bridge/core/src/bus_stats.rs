//! What `moca run` reports about the base's CAN bus in `moca.wholebody_status` (issue 7): the
//! bus load measured from the frames actually sent and received, the error frames, the frames
//! dropped as malformed, each drive's heartbeat age and CiA 402 state.
//!
//! The load is a sliding window of [`WINDOW_BUCKETS`] buckets of [`BUCKET_US`] (1 s in all),
//! each summing the worst-case length of its frames ([`frame_bits_worst_case`], the same
//! per-frame figure as `moca check`'s [`protocol::can::busload::bus_load`], so a steady bus
//! measures what the check predicted for its schedule). Written by hand: it is a fixed ring of
//! ten counters, allocation-free for the control thread.

use protocol::can::busload::frame_bits_worst_case;
use protocol::can::cia402::State;
use protocol::lcm::moca::WholebodyStatus;

/// Length of one bucket of the sliding window, µs.
pub const BUCKET_US: u64 = 100_000;
/// Buckets in the window (1 s).
pub const WINDOW_BUCKETS: usize = 10;

/// Measured bus load over a sliding window.
#[derive(Debug, Clone)]
pub struct BusLoadMeter {
    bitrate: u32,
    bits: [u64; WINDOW_BUCKETS],
    /// Index (time / BUCKET_US) of the newest bucket.
    head: u64,
    started_us: Option<u64>,
}

impl BusLoadMeter {
    /// A meter for a bus at `bitrate` bit/s.
    pub fn new(bitrate: u32) -> Self {
        BusLoadMeter {
            bitrate,
            bits: [0; WINDOW_BUCKETS],
            head: 0,
            started_us: None,
        }
    }

    /// The bit rate.
    pub fn bitrate(&self) -> u32 {
        self.bitrate
    }

    /// Move the window to `now_us`, clearing the buckets that left it.
    fn advance(&mut self, now_us: u64) {
        let start = *self.started_us.get_or_insert(now_us);
        let idx = now_us.max(start) / BUCKET_US;
        if idx > self.head {
            let gone = (idx - self.head).min(WINDOW_BUCKETS as u64);
            for k in 1..=gone {
                self.bits[((self.head + k) % WINDOW_BUCKETS as u64) as usize] = 0;
            }
            self.head = idx;
        }
    }

    /// A data frame of `data_len` bytes (0..=8) was sent or received at `now_us`.
    pub fn frame(&mut self, now_us: u64, data_len: usize) {
        self.bits(now_us, frame_bits_worst_case(data_len.min(8) as u8) as u64);
    }

    /// `bits` went over the bus at `now_us` (frames already summed by the caller).
    pub fn bits(&mut self, now_us: u64, bits: u64) {
        self.advance(now_us);
        let i = (self.head % WINDOW_BUCKETS as u64) as usize;
        self.bits[i] = self.bits[i].saturating_add(bits);
    }

    /// The load at `now_us`: the bits of the window's frames over what the bus carries in the
    /// time the window covers (at most 1 s; less just after the start). 0 before any frame.
    pub fn load(&mut self, now_us: u64) -> f64 {
        self.advance(now_us);
        let Some(start) = self.started_us else {
            return 0.0;
        };
        let window_start = (self.head + 1)
            .saturating_sub(WINDOW_BUCKETS as u64)
            .saturating_mul(BUCKET_US)
            .max(start);
        let covered_us = now_us.saturating_sub(window_start);
        if covered_us == 0 || self.bitrate == 0 {
            return 0.0;
        }
        let bits: u64 = self.bits.iter().sum();
        bits as f64 / (self.bitrate as f64 * covered_us as f64 * 1e-6)
    }
}

/// The `wholebody_status.DRIVE_*` code of a CiA 402 state (`DRIVE_UNKNOWN` for none).
pub fn drive_state_code(s: Option<State>) -> i8 {
    use WholebodyStatus as W;
    match s {
        None => W::DRIVE_UNKNOWN,
        Some(State::NotReadyToSwitchOn) => W::DRIVE_NOT_READY_TO_SWITCH_ON,
        Some(State::SwitchOnDisabled) => W::DRIVE_SWITCH_ON_DISABLED,
        Some(State::ReadyToSwitchOn) => W::DRIVE_READY_TO_SWITCH_ON,
        Some(State::SwitchedOn) => W::DRIVE_SWITCHED_ON,
        Some(State::OperationEnabled) => W::DRIVE_OPERATION_ENABLED,
        Some(State::QuickStopActive) => W::DRIVE_QUICK_STOP_ACTIVE,
        Some(State::FaultReactionActive) => W::DRIVE_FAULT_REACTION_ACTIVE,
        Some(State::Fault) => W::DRIVE_FAULT,
    }
}

/// Heartbeat age in ms at `now_us` of a heartbeat last seen at `last_us` (-1: never), saturated.
pub fn heartbeat_age_ms(last_us: Option<u64>, now_us: u64) -> i32 {
    match last_us {
        None => -1,
        Some(t) => (now_us.saturating_sub(t) / 1000).min(i32::MAX as u64) as i32,
    }
}

/// The bus members of a status with no bus (the demo, `--no-base`): load 0, no errors, every
/// heartbeat age -1 and every drive state unknown.
pub fn no_bus(tel: &mut WholebodyStatus) {
    tel.can_bus_load = 0.0;
    tel.can_error_frames = 0;
    tel.can_rx_malformed = 0;
    tel.can_rx_unknown = 0;
    tel.heartbeat_age_ms = [-1; 4];
    tel.drive_state = [WholebodyStatus::DRIVE_UNKNOWN; 4];
    tel.drive_statusword = [0; 4];
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_traffic_measures_its_bits_over_the_bit_rate() {
        // 100 frames of 8 bytes per 100 ms at 1 Mbit/s: 100 * 135 bits / 0.1 s = 13.5 %.
        let mut m = BusLoadMeter::new(1_000_000);
        assert_eq!(m.load(0), 0.0);
        for k in 0..5000u64 {
            m.frame(k * 1000, 8);
        }
        let l = m.load(5_000_000);
        assert!((l - 0.135).abs() < 0.002, "{l}");
        // Half the rate for 2 s: the window forgets the old traffic.
        for k in 0..1000u64 {
            m.frame(5_000_000 + k * 2000, 8);
        }
        let l = m.load(7_000_000);
        assert!((l - 0.0675).abs() < 0.002, "{l}");
        // Silence for longer than the window: 0.
        assert_eq!(m.load(9_000_000), 0.0);
    }

    #[test]
    fn the_first_partial_window_is_not_diluted() {
        let mut m = BusLoadMeter::new(500_000);
        // 55-bit SYNCs every ms for 50 ms from t = 10 s: 55 bit/ms of 500 bit/ms = 11 %.
        for k in 0..50u64 {
            m.frame(10_000_000 + k * 1000, 0);
        }
        let l = m.load(10_050_000);
        assert!((l - 0.11).abs() < 0.005, "{l}");
    }

    #[test]
    fn codes_and_ages() {
        assert_eq!(drive_state_code(None), -1);
        assert_eq!(drive_state_code(Some(State::OperationEnabled)), 4);
        assert_eq!(drive_state_code(Some(State::Fault)), 7);
        assert_eq!(heartbeat_age_ms(None, 5), -1);
        assert_eq!(heartbeat_age_ms(Some(1000), 251_999), 250);
        assert_eq!(heartbeat_age_ms(Some(0), u64::MAX), i32::MAX);
    }
}
