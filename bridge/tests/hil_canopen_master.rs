//! The CANopen master over a real SocketCAN interface against moca-sim's virtual drives
//! (`sim::can_endpoint`, in a thread): boot-up, configuration, operation enabled, velocity
//! following, heartbeat loss. The bridge's loop is stood in for by a 1 ms loop here.
//!
//! Runs only under `tests/hil/hil-run` (`MOCA_HIL=1`, `HIL_IFACE`); otherwise it says that it skips.
//! Named `hil_*` so that `scripts/test-all hil` builds and runs it with the other HIL test
//! binaries; alone: `tests/hil/hil-cargo-test -p bridge --test hil_canopen_master -- --nocapture`

use moca_core::canopen_master::{CanopenMaster, DriveFault, MasterConfig, MasterOut};
use protocol::can::frame::{raw_from_frame, raw_to_frame};
use protocol::can::NodeId;
use sim::can_endpoint::CanEndpoint;
use socketcan::{CanFrame, CanSocket, Socket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Node-ids 11-14: distinct from the other HIL tests.
fn nodes() -> [NodeId; 4] {
    [11, 12, 13, 14].map(|n| NodeId::new(n).unwrap())
}

fn send(sock: &CanSocket, out: MasterOut) {
    for raw in out {
        let f: CanFrame = raw_to_frame(&raw).unwrap();
        sock.write_frame(&f).unwrap();
    }
}

#[test]
fn master_over_socketcan_against_virtual_drives() {
    let Some(iface) = moca_tests::hil_iface("master_over_socketcan_against_virtual_drives") else {
        return;
    };
    let ep = Arc::new(Mutex::new(
        CanEndpoint::open_nodes(&iface, &nodes()).unwrap_or_else(|e| panic!("{e}")),
    ));
    let stop = Arc::new(AtomicBool::new(false));
    let sim = {
        let (ep, stop) = (ep.clone(), stop.clone());
        std::thread::spawn(move || {
            let t0 = Instant::now();
            let mut last = t0;
            while !stop.load(Ordering::Relaxed) {
                let now = Instant::now();
                ep.lock()
                    .unwrap()
                    .step(now - t0, (now - last).as_secs_f64().max(1e-4))
                    .unwrap();
                last = now;
                std::thread::sleep(Duration::from_millis(1));
            }
        })
    };

    let sock = CanSocket::open(&iface).unwrap();
    sock.set_nonblocking(true).unwrap();
    let mut cfg = MasterConfig::new(nodes());
    // generous under user-mode-linux, where a thread can stall for tens of ms
    cfg.heartbeat_producer_ms = 50;
    cfg.heartbeat_consumer_ms = 400;
    cfg.sdo_timeout_ms = 500;
    cfg.rpdo_timeout_ms = 0;
    let mut m = CanopenMaster::new(cfg);
    let t0 = Instant::now();
    send(&sock, m.start(Duration::ZERO));
    m.enable();
    let mut ticks = 0u64;
    let mut run = |m: &mut CanopenMaster<4>,
                   ms: u64,
                   until: &dyn Fn(&CanopenMaster<4>) -> bool|
     -> Option<Duration> {
        let start = Instant::now();
        while start.elapsed() < Duration::from_millis(ms) {
            let now = t0.elapsed();
            while let Ok(f) = sock.read_frame() {
                if let Ok(raw) = raw_from_frame(&f) {
                    let out = m.on_frame(raw.id, raw.data(), now);
                    send(&sock, out);
                }
            }
            let out = m.tick(now);
            send(&sock, out);
            if ticks.is_multiple_of(10) {
                let out = m.cycle(now);
                send(&sock, out);
            }
            ticks += 1;
            while m.pop_event().is_some() {}
            if until(m) {
                return Some(start.elapsed());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        None
    };
    let t = run(&mut m, 20_000, &|m| m.all_operation_enabled());
    assert!(
        t.is_some(),
        "not enabled: {:?} {:#?}",
        m.first_fault(),
        m.drives()
    );
    println!("operation enabled after {:?}", t.unwrap());
    let v = [5_000, -6_000, 7_000, -8_000];
    m.set_target_velocities(v);
    let t = run(&mut m, 20_000, &|m| {
        m.drives()
            .iter()
            .zip(v)
            .all(|(d, v)| d.velocity_actual == v)
    });
    assert!(t.is_some(), "velocities not followed: {:#?}", m.drives());
    assert!(m.first_fault().is_none());

    ep.lock().unwrap().drives_mut()[2].set_heartbeat_stopped(true);
    let t = run(&mut m, 5_000, &|m| m.first_fault().is_some());
    println!("heartbeat loss detected after {t:?}");
    assert_eq!(
        m.first_fault(),
        Some((nodes()[2], DriveFault::HeartbeatLost))
    );
    let t = run(&mut m, 10_000, &|m| {
        m.drives().iter().all(|d| d.velocity_actual == 0)
    });
    assert!(t.is_some(), "the base did not stop: {:#?}", m.drives());
    stop.store(true, Ordering::Relaxed);
    sim.join().unwrap();
    println!("endpoint: {:?}", ep.lock().unwrap().stats());
}
