//! Bus-load figures, checked against hand computation.

use protocol::can::busload::*;

#[test]
fn frame_bits_by_hand() {
    // 8n + 47 + floor((34 + 8n - 1) / 4)
    assert_eq!(frame_bits_worst_case(0), 47 + 8); // 33/4 = 8
    assert_eq!(frame_bits_worst_case(1), 55 + 10); // 41/4 = 10
    assert_eq!(frame_bits_worst_case(4), 79 + 16); // 65/4 = 16
    assert_eq!(frame_bits_worst_case(6), 95 + 20); // 81/4 = 20
    assert_eq!(frame_bits_worst_case(8), 111 + 24); // 97/4 = 24
}

#[test]
fn product_cycle_at_1_mbit() {
    // SYNC 55 + 4 x (RPDO1 115 + TPDO1 115 + TPDO2 95) = 55 + 4 x 325 = 1355 bits per cycle.
    let c = BusConfig {
        heartbeat_ms: 0,
        ..BusConfig::product(1_000_000, 100.0, 4)
    };
    let l = bus_load(&c).unwrap();
    assert_eq!(l.bits_per_cycle, 1355.0);
    assert_eq!(l.bits_available, 10_000.0);
    assert!((l.load - 0.1355).abs() < 1e-12);
    // 1 kHz: 1355 bits in 1000 -> 135.5 %: the base cannot run at the arm's rate (protocols.md)
    let c1k = BusConfig {
        cycle_hz: 1000.0,
        ..c
    };
    assert!((bus_load(&c1k).unwrap().load - 1.355).abs() < 1e-12);
    assert!(matches!(
        check_bus_load(&c1k, 0.7),
        Err(BusLoadError::OverLimit { .. })
    ));
}

#[test]
fn heartbeats_amortised() {
    // 4 drives, heartbeat 100 ms, cycle 10 ms: 0.1 heartbeat per drive per cycle, 65 bits each:
    // 4 x 6.5 = 26 bits; 1355 + 26 = 1381 bits; at 500 kbit/s and 100 Hz: 5000 bits -> 27.62 %
    let c = BusConfig::product(500_000, 100.0, 4);
    let l = bus_load(&c).unwrap();
    assert!((l.bits_per_cycle - 1381.0).abs() < 1e-9);
    assert!((l.load - 0.2762).abs() < 1e-12);
    assert_eq!(check_bus_load(&c, 0.5).unwrap(), l);
}

#[test]
fn subsets_and_errors() {
    // only TPDO2 from 2 drives, no SYNC: 2 x 95 = 190 bits at 250 kbit/s, 50 Hz -> 5000 bits
    let c = BusConfig {
        bitrate: 250_000,
        cycle_hz: 50.0,
        drives: 2,
        sync: false,
        rpdo1: false,
        tpdo1: false,
        tpdo2: true,
        heartbeat_ms: 0,
        master_heartbeat_ms: 0,
    };
    let l = bus_load(&c).unwrap();
    assert_eq!(l.bits_per_cycle, 190.0);
    // the master's heartbeat every 20 ms at 50 Hz: one 1-byte frame (65 bits worst case) a cycle
    let m = BusConfig {
        master_heartbeat_ms: 20,
        ..c
    };
    assert_eq!(bus_load(&m).unwrap().bits_per_cycle, 190.0 + 65.0);
    assert!((l.load - 0.038).abs() < 1e-12);
    assert_eq!(
        bus_load(&BusConfig { bitrate: 0, ..c }),
        Err(BusLoadError::ZeroBitrate)
    );
    assert!(matches!(
        bus_load(&BusConfig {
            cycle_hz: f64::NAN,
            ..c
        }),
        Err(BusLoadError::InvalidCycleRate(_))
    ));
    assert!(matches!(
        bus_load(&BusConfig { cycle_hz: 0.0, ..c }),
        Err(BusLoadError::InvalidCycleRate(_))
    ));
    assert!(matches!(
        check_bus_load(&c, 1.5),
        Err(BusLoadError::InvalidLimit(_))
    ));
    let msg = format!(
        "{}",
        BusLoadError::OverLimit {
            load: 1.355,
            limit: 0.7
        }
    );
    assert!(msg.contains("135.5 %") && msg.contains("70.0 %"), "{msg}");
}
