//! Issue 7: `moca run` reports the base's bus in `moca.wholebody_status`: the measured bus load
//! (against `moca check`'s calculator for the same schedule and against the frames the fake bus
//! carried), error frames, malformed and unknown frames, each drive's heartbeat age and CiA 402 state. The
//! loop runs against the fakes of `run_common` (the sim's virtual drives, simulated time).

mod run_common;

use moca_core::bus_stats::{BUCKET_US, WINDOW_BUCKETS};
use moca_core::can_errors::{class, crtl, ErrorFrame};
use moca_runtime::run::{BusRx, Clock, RunOptions};
use moca_runtime::telemetry::TelemetryConsumer;
use protocol::can::busload::{bus_load, frame_bits_worst_case, BusConfig};
use protocol::can::message::RawFrame;
use protocol::lcm::moca::WholebodyStatus as W;
use run_common::*;

/// Step `n` ticks; the last telemetry sample.
fn steps(lp: &mut TestLoop, tel: &mut TelemetryConsumer<W>, n: usize) -> W {
    let mut last = None;
    for _ in 0..n {
        assert!(lp.step().is_none(), "{:?}", lp.stage());
        while let Some(s) = tel.pop() {
            last = Some(s);
        }
    }
    last.expect("telemetry")
}

/// Worst-case bits of the traced frames in [from, to).
fn traced_bits(t: &[Traced], from: u64, to: u64) -> u64 {
    t.iter()
        .filter(|x| x.at_us >= from && x.at_us < to)
        .map(|x| frame_bits_worst_case(x.frame.data().len() as u8) as u64)
        .sum()
}

#[test]
fn bus_load_matches_the_schedule_and_the_frames_carried() {
    let cfg = sim_config();
    let (mut lp, _ev, mut tel) = make_loop(false, RunOptions::default());
    until_running(&mut lp, &mut tel);
    // Two seconds of steady running: the 1 s window holds only cyclic traffic.
    let s = steps(&mut lp, &mut tel, 2000);
    let now = lp.clock().now_us();

    // 1. The schedule as `moca check` computes it: SYNC + RPDO1 + TPDO1 + TPDO2 per base cycle
    //    and the drives' heartbeats, at the configured bit rate and base rate.
    let mut bc = BusConfig::product(cfg.can.bitrate, cfg.can.base_rate_hz(), 4);
    bc.heartbeat_ms = cfg.can.heartbeat_producer_ms as u32;
    bc.master_heartbeat_ms = cfg.watchdog.master_heartbeat_ms as u32;
    let want = bus_load(&bc).unwrap().load;
    let rel = (s.can_bus_load - want).abs() / want;
    println!(
        "measured bus load {:.4}, schedule {:.4} ({:.2} % apart)",
        s.can_bus_load,
        want,
        rel * 100.0
    );
    assert!(rel < 0.03, "measured {} vs schedule {want}", s.can_bus_load);

    // 2. The frames the fake bus carried in the window the meter covers (whole buckets).
    let from = (now / BUCKET_US + 1 - WINDOW_BUCKETS as u64) * BUCKET_US;
    let bus = &lp.base_mut().unwrap().0;
    let bits = traced_bits(&bus.trace, from, now + 1) + traced_bits(&bus.rx_trace, from, now + 1);
    let carried = bits as f64 / (cfg.can.bitrate as f64 * (now - from) as f64 * 1e-6);
    assert!(
        (s.can_bus_load - carried).abs() < 1e-9,
        "meter {} vs trace {carried}",
        s.can_bus_load
    );

    // Healthy drives: all enabled, heartbeats younger than the producer time, nothing counted.
    assert_eq!(s.drive_state, [W::DRIVE_OPERATION_ENABLED; 4]);
    // Issue 15: each drive's statusword as the drive sent it, its bits 4 (voltage enabled) and
    // 9 (remote) set on an enabled drive; the state decoded from the same word.
    let nodes = cfg.base.node_ids.as_array();
    for (i, &n) in nodes.iter().enumerate() {
        let sw = s.drive_statusword[i];
        let own = lp.base_mut().unwrap().0.drive(n).statusword() as i16;
        assert_eq!(
            sw & !0x0400,
            own & !0x0400,
            "drive {n}: 0x{sw:04X} vs 0x{own:04X}"
        );
        assert_eq!(
            sw & 0x006F,
            0x0027,
            "drive {n}: operation enabled 0x{sw:04X}"
        );
        assert_ne!(
            sw & W::STATUSWORD_VOLTAGE_ENABLED,
            0,
            "drive {n}: 0x{sw:04X}"
        );
        assert_ne!(sw & W::STATUSWORD_REMOTE, 0, "drive {n}: 0x{sw:04X}");
    }
    for a in s.heartbeat_age_ms {
        assert!(
            (0..=cfg.can.heartbeat_producer_ms as i32).contains(&a),
            "{a}"
        );
    }
    assert_eq!((s.can_error_frames, s.can_rx_malformed), (0, 0));
}

#[test]
fn heartbeat_age_grows_while_a_drive_is_silent() {
    let cfg = sim_config();
    let (mut lp, _ev, mut tel) = make_loop(false, RunOptions::default());
    until_running(&mut lp, &mut tel);
    steps(&mut lp, &mut tel, 100);
    let nodes = cfg.base.node_ids.as_array();
    let silent = 2; // rear left
    lp.base_mut()
        .unwrap()
        .0
        .drive(nodes[silent])
        .set_heartbeat_stopped(true);
    let mut ages = Vec::new();
    for _ in 0..45 {
        let s = steps(&mut lp, &mut tel, 1);
        ages.push(s.heartbeat_age_ms);
    }
    // The silent drive's age grows by 1 ms per 1 ms tick (once its last beat is behind it).
    let a: Vec<i32> = ages.iter().map(|x| x[silent]).collect();
    let producer = cfg.can.heartbeat_producer_ms as i32;
    for w in a.windows(2).skip(producer as usize) {
        assert_eq!(w[1] - w[0], 1, "{a:?}");
    }
    assert!(*a.last().unwrap() >= 45 - 1, "{a:?}");
    // The others keep beating.
    for (i, n) in ages.iter().flat_map(|x| x.iter().enumerate()) {
        if i != silent {
            assert!(*n <= producer, "drive {i}: {n} ms");
        }
    }
}

#[test]
fn error_and_malformed_frames_are_counted() {
    let cfg = sim_config();
    let (mut lp, _ev, mut tel) = make_loop(false, RunOptions::default());
    until_running(&mut lp, &mut tel);
    let s0 = steps(&mut lp, &mut tel, 10);
    assert_eq!((s0.can_error_frames, s0.can_rx_malformed), (0, 0));
    // A controller error frame at warning level (CAN_ERR_CRTL, RX warning), twice.
    for k in 1..=2 {
        lp.base_mut().unwrap().0.inject_error = Some(ErrorFrame {
            class: class::CRTL,
            data: [0, crtl::RX_WARNING, 0, 0, 0, 0, 0, 0],
        });
        let s = steps(&mut lp, &mut tel, 1);
        assert_eq!(s.can_error_frames, k);
    }
    // A TPDO1 of a known drive with 2 bytes instead of 6: counted as malformed and dropped.
    let node = cfg.base.node_ids.as_array()[1];
    let bad = RawFrame::new(0x180 + node as u16, &[0x37, 0x06]).unwrap();
    lp.base_mut().unwrap().0.inject(BusRx::Frame(bad));
    let s = steps(&mut lp, &mut tel, 1);
    assert_eq!(s.can_rx_malformed, 1);
    assert_eq!(s.can_error_frames, 2);
    // Foreign traffic: an unused identifier (0x7FF, as a flood's cangen -I 7FF) and a frame the
    // product does not read at all (extended/remote): both counted as unknown, and dropped.
    let before = s.can_rx_unknown;
    let foreign = RawFrame::new(0x7FF, &[1, 2, 3]).unwrap();
    lp.base_mut().unwrap().0.inject(BusRx::Frame(foreign));
    lp.base_mut().unwrap().0.inject(BusRx::Ignored);
    let s = steps(&mut lp, &mut tel, 1);
    assert_eq!(s.can_rx_unknown - before, 2);
    assert_eq!((s.can_rx_malformed, s.can_error_frames), (1, 2));
}
