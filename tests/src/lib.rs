//! Shared helpers for the integration and HIL tests.

use std::io::Write;

/// The HIL interface to test on, or `None` (after saying why, on stderr) when not under
/// `tests/hil/hil-run`, which sets `MOCA_HIL=1` and `HIL_IFACE` (default `vcan0`). With
/// `MOCA_HIL=1` a missing interface is a failure: the runner promised one.
pub fn hil_iface(test: &str) -> Option<String> {
    if std::env::var("MOCA_HIL").as_deref() != Ok("1") {
        // Direct write to fd 2: visible even when libtest captures output.
        let _ = writeln!(
            std::io::stderr(),
            "SKIPPED {test}: MOCA_HIL is not 1 (run under tests/hil/hil-run, which provides vcan0)"
        );
        return None;
    }
    let iface = std::env::var("HIL_IFACE").unwrap_or_else(|_| "vcan0".to_owned());
    assert!(
        std::path::Path::new("/sys/class/net").join(&iface).exists(),
        "MOCA_HIL=1 but interface {iface} does not exist: is the runner broken?"
    );
    Some(iface)
}
