//! Issue 15, item 3: `config/summit-xl-steel.toml` (the vendor's node order, units and rate) on
//! `moca run`'s loop against the fakes of `run_common` (the sim's virtual drives given the
//! profile's encoder resolution and gear ratio, simulated time): the door mission starts and the
//! base drives with the vendor's node-ids for each wheel (front-left 1, back-left 2, front-right
//! 3, back-right 4), targets in the profile's counts (4000 counts per motor turn x 12.52 per
//! wheel turn, the wheel directions), at its base rate (every 7th 1 kHz tick).

mod run_common;

use moca_config::Config;
use moca_runtime::run::RunOptions;
use protocol::lcm::moca::WholebodyStatus as W;
use run_common::*;

fn steel() -> Config {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/summit-xl-steel.toml");
    Config::load(&p).unwrap()
}

#[test]
fn the_door_mission_drives_the_vendors_nodes_in_its_units_at_its_rate() {
    let cfg = steel();
    // The profile as the vendor's files give it (the figures the file cites).
    let ids = cfg.base.node_ids.as_array(); // fl fr rl rr
    assert_eq!(ids, [1, 3, 2, 4]);
    assert_eq!(cfg.base.encoder_counts_per_rev, 4000);
    assert_eq!(cfg.base.gear_ratio, 12.52);
    assert_eq!(cfg.can.base_divider, 7);
    let (mut lp, _ev, mut tel) = make_loop_with(&cfg, true, RunOptions::default());
    until_running(&mut lp, &mut tel);
    let s = steps(&mut lp, &mut tel, 2000);
    let last = s.last().unwrap();
    assert_eq!(last.run_state, W::RUN_RUNNING);
    assert_eq!(last.fault_flags, 0);
    assert!(
        last.wheel_target.iter().any(|w| w.abs() > 0.5),
        "the base drives: {:?}",
        last.wheel_target
    );
    let bus = &lp.base_mut().unwrap().0;
    // The rate: SYNC every 7 ms.
    let syncs: Vec<u64> = bus
        .trace
        .iter()
        .filter(|t| t.frame.id == 0x080)
        .map(|t| t.at_us)
        .collect();
    let tail = &syncs[syncs.len() - 100..];
    for w in tail.windows(2) {
        assert_eq!(w[1] - w[0], 7000, "SYNC period");
    }
    // The units and the order: each wheel's last target (rad/s, MOCA_STATUS) in counts/s is
    // what its vendor node-id got in the last RPDO1, times its direction.
    let k = 4000.0 * 12.52 / (2.0 * std::f64::consts::PI); // counts/s per wheel rad/s
    let dir = cfg.base.wheel_direction;
    for (i, &node) in ids.iter().enumerate() {
        let rpdo = bus
            .trace
            .iter()
            .rev()
            .find(|t| t.frame.id == 0x200 + node as u16)
            .unwrap();
        let got = i32::from_le_bytes(rpdo.frame.data()[2..6].try_into().unwrap()) as f64;
        let want = last.wheel_target[i] * k * dir[i] as f64;
        println!("wheel {i} -> node {node}: {got} counts/s, target {want:.0}");
        assert!(
            (got - want).abs() <= 0.03 * want.abs() + 5.0,
            "wheel {i} node {node}: {got} vs {want}"
        );
        // The drive follows it: its wheel turns the way the bridge reads it back.
        let actual = last.wheel_actual[i];
        assert!(
            actual.signum() == last.wheel_target[i].signum() && actual.abs() > 0.2,
            "wheel {i}: actual {actual} target {}",
            last.wheel_target[i]
        );
    }
}

/// Exact length in bits of a classic base-format data frame on the wire: SOF to CRC with the
/// stuff bits this frame's content actually needs (a sixth bit after five equal ones, the stuff
/// bit counting towards the next run; ISO 11898-1 10.5), then CRC delimiter, ACK slot and
/// delimiter, EOF and the 3-bit intermission (13 bits, never stuffed). Written here because no
/// crate models the bit level of a frame; the CRC is CRC-15/CAN (polynomial 0x4599) over SOF to
/// the end of the data.
fn frame_bits_exact(id: u16, data: &[u8]) -> u32 {
    let mut bits: Vec<bool> = vec![false]; // SOF (dominant)
    bits.extend((0..11).rev().map(|i| id >> i & 1 == 1));
    bits.extend([false, false, false]); // RTR, IDE, r0: data frame, base format
    bits.extend((0..4).rev().map(|i| (data.len() >> i) & 1 == 1));
    for b in data {
        bits.extend((0..8).rev().map(|i| b >> i & 1 == 1));
    }
    let mut crc: u16 = 0;
    for &b in &bits {
        let next = b ^ (crc >> 14 & 1 == 1);
        crc = (crc << 1) & 0x7fff;
        if next {
            crc ^= 0x4599;
        }
    }
    bits.extend((0..15).rev().map(|i| crc >> i & 1 == 1));
    let (mut stuffed, mut run, mut last) = (0u32, 0u32, None);
    for &b in &bits {
        if Some(b) == last {
            run += 1;
        } else {
            run = 1;
            last = Some(b);
        }
        if run == 5 {
            stuffed += 1;
            // the stuff bit, the complement, starts the next run
            last = Some(!b);
            run = 1;
        }
    }
    bits.len() as u32 + stuffed + 13
}

#[test]
fn exact_frame_bits_are_within_the_worst_case_and_reach_it() {
    use protocol::can::busload::frame_bits_worst_case;
    for n in 0..=8u8 {
        let wc = frame_bits_worst_case(n);
        // The content decides the stuffing: never more than the worst case, never less than none.
        for seed in 0..200u32 {
            let data: Vec<u8> = (0..n)
                .map(|i| (seed.wrapping_mul(2654435761).rotate_left(i as u32 * 5)) as u8)
                .collect();
            let b = frame_bits_exact((seed % 0x800) as u16, &data);
            assert!(
                b <= wc && b >= 47 + 8 * n as u32,
                "n={n}: {b} bits, worst case {wc}"
            );
        }
    }
    // Long runs of equal bits stuff, alternating bits do not: 8 zero bytes need far more
    // stuff bits than 8 bytes of 0x55 (only the header and the CRC can stuff there).
    let zeros = frame_bits_exact(0x201, &[0; 8]);
    let alternating = frame_bits_exact(0x201, &[0x55; 8]);
    assert!(
        zeros >= alternating + 10,
        "zeros {zeros} alternating {alternating}"
    );
}

/// Issue 15: the bus load of the SUMMIT-XL STEEL profile at base rates 100, 150, 250 and 500 Hz,
/// measured on the frames the loop and the virtual drives put on the bus over one second of the
/// door mission (exact bits with the stuffing each frame needs, and the worst case per frame) and
/// computed (`protocol::can::busload`, worst case), beside the bridge's own meter (MOCA_STATUS
/// `can_bus_load`). The loop's 1 kHz tick divides the rate: 150 Hz is a divider of 6.67, so the
/// measurement runs at divider 7 (142.9 Hz, the profile's) and the computation at both.
/// `cargo test --release -p bridge --test run_summit_profile bus_load -- --nocapture`
#[test]
fn bus_load_of_the_profile_at_100_150_250_500_hz() {
    use protocol::can::busload::{bus_load, frame_bits_worst_case, BusConfig};
    println!("rate Hz | computed worst case % | measured worst case % | measured exact % | bridge meter %");
    for divider in [10u32, 7, 4, 2] {
        let mut cfg = steel();
        cfg.can.base_divider = divider;
        let hz = cfg.can.base_rate_hz();
        let (mut lp, _ev, mut tel) = make_loop_with(&cfg, true, RunOptions::default());
        until_running(&mut lp, &mut tel);
        let s = steps(&mut lp, &mut tel, 1500);
        assert_eq!(s.last().unwrap().fault_flags, 0);
        let bus = &lp.base_mut().unwrap().0;
        let end = bus.trace.last().unwrap().at_us;
        let start = end - 1_000_000;
        let frames: Vec<&Traced> = bus
            .trace
            .iter()
            .chain(bus.rx_trace.iter())
            .filter(|t| t.at_us > start && t.at_us <= end)
            .collect();
        let wc: u64 = frames
            .iter()
            .map(|t| frame_bits_worst_case(t.frame.data().len() as u8) as u64)
            .sum();
        let exact: u64 = frames
            .iter()
            .map(|t| frame_bits_exact(t.frame.id, t.frame.data()) as u64)
            .sum();
        let rate = cfg.can.bitrate as f64;
        let (m_wc, m_exact) = (wc as f64 / rate, exact as f64 / rate);
        let mut bc = BusConfig::product(cfg.can.bitrate, hz, 4);
        bc.heartbeat_ms = cfg.can.heartbeat_producer_ms as u32;
        bc.master_heartbeat_ms = cfg.watchdog.master_heartbeat_ms as u32;
        let computed = bus_load(&bc).unwrap().load;
        let meter = s.last().unwrap().can_bus_load;
        println!(
            "{hz:7.1} | {:21.2} | {:21.2} | {:16.2} | {:14.2}",
            computed * 100.0,
            m_wc * 100.0,
            m_exact * 100.0,
            meter * 100.0
        );
        // The computation is the traffic: the same frames, within one cycle's worth.
        assert!(
            (m_wc - computed).abs() <= 0.02 * computed,
            "{hz} Hz: measured worst case {m_wc} vs computed {computed}"
        );
        // The stuffing actually needed is less than the worst case, not less than no stuffing.
        assert!(
            m_exact < m_wc && m_exact > 0.75 * m_wc,
            "{hz} Hz: exact {m_exact} wc {m_wc}"
        );
        // The bridge meters what it sends and receives (worst case per frame).
        assert!(
            (meter - m_wc).abs() <= 0.05 * m_wc,
            "{hz} Hz: bridge meter {meter} vs measured {m_wc}"
        );
        if divider == 7 {
            bc.cycle_hz = 150.0;
            println!(
                "  150.0 | {:21.2} | (computed at the vendor's desired_freq)",
                bus_load(&bc).unwrap().load * 100.0
            );
        }
    }
}
