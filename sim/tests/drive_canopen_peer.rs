//! A real peer: the Python `canopen` package (PyPI) as CANopen master over socketcan drives one
//! virtual drive (`sim::can_endpoint`) to operation enabled and reads its velocity back.
//!
//! Runs only under `tests/hil/hil-run` (`MOCA_HIL=1`, `HIL_IFACE`); otherwise it says that it skips.
//! `tests/hil/hil-cargo-test -p sim --test drive_canopen_peer -- --nocapture`
//! Python: `$MOCA_PYTHON`, else the workspace's `.venv/bin/python` (needs canopen, python-can).

use protocol::can::NodeId;
use sim::can_endpoint::CanEndpoint;
use std::io::Write;
use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Node 7: distinct from the other HIL tests' identifiers.
const NODE: u8 = 7;

fn python() -> PathBuf {
    std::env::var("MOCA_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python"))
}

#[test]
fn python_canopen_master_enables_a_virtual_drive() {
    if std::env::var("MOCA_HIL").as_deref() != Ok("1") {
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED python_canopen_master_enables_a_virtual_drive: MOCA_HIL is not 1 (run under tests/hil/hil-run)"
        );
        return;
    }
    let iface = std::env::var("HIL_IFACE").unwrap_or_else(|_| "vcan0".into());
    let mut ep = CanEndpoint::open_nodes(&iface, &[NodeId::new(NODE).unwrap()])
        .unwrap_or_else(|e| panic!("{e}"));
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let sim = std::thread::spawn(move || {
        let t0 = Instant::now();
        let mut last = t0;
        while !stop2.load(Ordering::Relaxed) {
            let now = Instant::now();
            let dt = (now - last).as_secs_f64().max(1e-4);
            last = now;
            ep.step(now - t0, dt).unwrap();
            std::thread::sleep(Duration::from_millis(1));
        }
        ep.stats()
    });
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/drive_canopen_peer.py");
    let out = Command::new(python())
        .arg(&script)
        .arg(&iface)
        .arg(NODE.to_string())
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python().display()));
    stop.store(true, Ordering::Relaxed);
    let stats = sim.join().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}\nendpoint: {stats:?}");
    assert!(
        out.status.success(),
        "canopen peer failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("canopen peer: 1 passed, 0 failed"));
    assert!(stats.rx > 10 && stats.tx > 10, "{stats:?}");
}
