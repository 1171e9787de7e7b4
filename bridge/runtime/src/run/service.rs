//! The service thread of `moca run` (not real-time): takes the control thread's events off their
//! SPSC queue, logs each one as a `tracing` line and publishes it on MOCA_EVENT over a LCM
//! instance of its own; when stderr is a terminal it also redraws the status line about 5 times
//! a second ([`crate::status_line`]).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use moca_lcm::{Channel, Lcm};
use protocol::lcm::moca::Event;

use super::LoopShared;
use crate::status_line::StatusLine;
use crate::telemetry::TelemetryConsumer;

/// What the service thread did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServiceStats {
    pub events: u64,
    pub published: u64,
    pub failed: u64,
}

fn log(e: &Event) {
    let reason = e.reason.as_str();
    match e.severity {
        Event::SEVERITY_FAULT => tracing::error!(code = e.code, utime = e.utime, "{reason}"),
        Event::SEVERITY_WARNING => tracing::warn!(code = e.code, utime = e.utime, "{reason}"),
        _ => tracing::info!(code = e.code, utime = e.utime, "{reason}"),
    }
}

/// Spawn the service thread; it runs until `stop` is set, then drains the queue.
pub fn spawn(
    url: &str,
    channel: &str,
    mut rx: TelemetryConsumer<Event>,
    shared: Arc<LoopShared>,
    status_line: Option<StatusLine>,
    stop: Arc<AtomicBool>,
) -> Result<std::thread::JoinHandle<ServiceStats>, String> {
    let lcm = Lcm::new(url).map_err(|e| format!("LCM {url}: {e}"))?;
    let chan = Channel::new(channel).map_err(|e| format!("channel {channel}: {e}"))?;
    let h = std::thread::Builder::new()
        .name("moca-service".into())
        .spawn(move || {
            let mut buf = vec![0u8; Event::MAX_ENCODED_LEN];
            let mut s = ServiceStats::default();
            let mut line = status_line;
            let mut last_draw = Instant::now() - Duration::from_secs(1);
            loop {
                let stopping = stop.load(Ordering::Acquire);
                while let Some(e) = rx.pop() {
                    s.events += 1;
                    if let Some(l) = &mut line {
                        l.clear();
                    }
                    log(&e);
                    if let Some(l) = &mut line {
                        l.note_event(&e);
                    }
                    match lcm.publish_message(&chan, &e, &mut buf) {
                        Ok(_) => s.published += 1,
                        Err(_) => s.failed += 1,
                    }
                }
                if stopping {
                    if let Some(l) = &mut line {
                        l.clear();
                    }
                    return s;
                }
                if let Some(l) = &mut line {
                    if last_draw.elapsed() >= Duration::from_millis(200) {
                        last_draw = Instant::now();
                        l.draw(&shared);
                    }
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        })
        .map_err(|e| format!("cannot start the service thread: {e}"))?;
    Ok(h)
}
