//! SIGINT and SIGTERM as a stop request the control loop polls (never an
//! abrupt exit while the robot moves): the first signal sets a flag, the
//! loop brings the robot to a controlled stop and exits; a second SIGINT or
//! SIGTERM while the first is pending terminates at once (exit status 1).
//! `signal-hook` does the async-signal-safe part.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

use signal_hook::consts::{SIGINT, SIGTERM};

/// The installed handlers' flag.
#[derive(Debug, Clone)]
pub struct StopSignals {
    last: Arc<AtomicUsize>,
}

impl StopSignals {
    /// Install the handlers for SIGINT and SIGTERM.
    pub fn install() -> std::io::Result<StopSignals> {
        let last = Arc::new(AtomicUsize::new(0));
        let pending = Arc::new(AtomicBool::new(false));
        for sig in [SIGINT, SIGTERM] {
            // Order matters: the shutdown check runs before the flag is set,
            // so only a second signal terminates.
            signal_hook::flag::register_conditional_shutdown(sig, 1, pending.clone())?;
            signal_hook::flag::register(sig, pending.clone())?;
            signal_hook::flag::register_usize(sig, last.clone(), sig as usize)?;
        }
        Ok(StopSignals { last })
    }

    /// The name of the signal that asked to stop, if one did (cheap, lock-free).
    pub fn pending(&self) -> Option<&'static str> {
        match self.last.load(Ordering::Relaxed) {
            0 => None,
            s if s == SIGINT as usize => Some("SIGINT"),
            s if s == SIGTERM as usize => Some("SIGTERM"),
            _ => Some("a signal"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigterm_becomes_a_stop_request_not_an_exit() {
        let s = StopSignals::install().unwrap();
        assert_eq!(s.pending(), None);
        signal_hook::low_level::raise(SIGTERM).unwrap();
        // Delivery to this process is synchronous for raise(); allow a moment anyway.
        for _ in 0..100 {
            if s.pending().is_some() {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        assert_eq!(s.pending(), Some("SIGTERM"));
    }
}
