//! How `moca run` reports itself: when stderr is a terminal, a one-line live status (stage, mode,
//! phase, loop rate, late commands, refused statuses, faults, limit hits, CAN errors, drive
//! heartbeat age, measured bus load) redrawn about 5 times a second under the log lines; otherwise (systemd's
//! journal, a pipe, a file) plain structured `tracing` lines without colours.

use std::io::{IsTerminal, Write};
use std::sync::atomic::Ordering;
use std::time::Instant;

use controller::modes::Mode;
use protocol::lcm::moca::{Event, WholebodyStatus};

use crate::run::{LoopShared, STAGE_DONE, STAGE_RUNNING, STAGE_STARTING, STAGE_STOPPING};

/// Is stderr a terminal?
pub fn stderr_is_terminal() -> bool {
    std::io::stderr().is_terminal()
}

/// Install the `tracing` subscriber on stderr: `level` (or `RUST_LOG`), ANSI colours only on a
/// terminal, no timestamps under systemd (`JOURNAL_STREAM` set: the journal stamps each line).
pub fn init_tracing(level: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    let tty = stderr_is_terminal();
    let b = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(tty)
        .with_target(false);
    let _ = if std::env::var_os("JOURNAL_STREAM").is_some() {
        b.without_time().try_init()
    } else {
        b.try_init()
    };
}

/// The mode's name for a `wholebody_status.MODE_*` code.
pub fn mode_name(code: i32) -> &'static str {
    i8::try_from(code)
        .ok()
        .and_then(Mode::from_code)
        .map_or("?", Mode::name)
}

/// The phase's name for a `wholebody_status.PHASE_*` code.
pub fn phase_name(code: i32) -> &'static str {
    match code as i8 {
        WholebodyStatus::PHASE_IDLE => "idle",
        WholebodyStatus::PHASE_LOCOMOTION => "locomotion",
        WholebodyStatus::PHASE_REACH_GRASP => "reach+grasp",
        WholebodyStatus::PHASE_DOOR_OPENING => "door opening",
        WholebodyStatus::PHASE_DONE => "done",
        WholebodyStatus::PHASE_MANUAL => "manual",
        _ => "?",
    }
}

fn stage_name(code: i32) -> &'static str {
    match code {
        STAGE_STARTING => "starting",
        STAGE_RUNNING => "running",
        STAGE_STOPPING => "stopping",
        STAGE_DONE => "done",
        _ => "?",
    }
}

/// A snapshot of the loop's figures and the rate since the previous one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapshot {
    pub stage: i32,
    pub run_state: i32,
    pub mode: i32,
    pub phase: i32,
    /// Ticks with a status per second since the previous snapshot.
    pub rate_hz: f64,
    pub late: u64,
    pub commands: u64,
    pub max_latency_us: u64,
    pub refused: u64,
    pub faults: u64,
    pub limit_hits: u64,
    pub can_errors: u64,
    pub heartbeat_age_us: i64,
    /// Measured CAN bus load, per mille.
    pub bus_load_permille: u64,
    /// Drives (bit i: wheel i, FL FR RL RR) with statusword bit 4 (voltage enabled) clear.
    pub drives_no_voltage: u32,
    /// Drives with statusword bit 9 (remote) clear.
    pub drives_local: u32,
    /// EMCY warnings since the start (no stop).
    pub emcy_warnings: u64,
}

/// The wheels of a drive bit mask, e.g. "FL RR".
fn wheels_named(mask: u32) -> String {
    let mut out = String::new();
    for (i, n) in ["FL", "FR", "RL", "RR"].iter().enumerate() {
        if mask & (1 << i) != 0 {
            if !out.is_empty() {
                out.push(' ');
            }
            out.push_str(n);
        }
    }
    out
}

/// Render one status line (no newline).
pub fn render(s: &Snapshot, last_fault: &str) -> String {
    let state = match s.run_state as i8 {
        WholebodyStatus::RUN_FAULT => "FAULT",
        WholebodyStatus::RUN_STOPPED => "STOPPED",
        WholebodyStatus::RUN_RUNNING => "ok",
        _ => "-",
    };
    let mut line = format!(
        "moca {} [{}] mode {} phase {} | {:.0} Hz | late {}/{} max {} us | refused {} | faults {} | limits {} | can err {}",
        stage_name(s.stage),
        state,
        mode_name(s.mode),
        phase_name(s.phase),
        s.rate_hz,
        s.late,
        s.commands,
        s.max_latency_us,
        s.refused,
        s.faults,
        s.limit_hits,
        s.can_errors,
    );
    if s.heartbeat_age_us >= 0 {
        // A base is attached: its heartbeat age and the measured bus load.
        line.push_str(&format!(
            " | hb {} ms | bus {:.1} %",
            s.heartbeat_age_us / 1000,
            s.bus_load_permille as f64 / 10.0
        ));
        // Statusword bits 4 and 9, named when they are off (CiA 402).
        if s.drives_no_voltage != 0 {
            line.push_str(&format!(
                " | no voltage (sw bit 4): {}",
                wheels_named(s.drives_no_voltage)
            ));
        }
        if s.drives_local != 0 {
            line.push_str(&format!(
                " | not remote (sw bit 9): {}",
                wheels_named(s.drives_local)
            ));
        }
        if s.emcy_warnings > 0 {
            line.push_str(&format!(" | emcy warnings {}", s.emcy_warnings));
        }
    }
    if !last_fault.is_empty() {
        line.push_str(" | ");
        line.push_str(last_fault);
    }
    line
}

/// The live line on a terminal.
#[derive(Debug)]
pub struct StatusLine {
    last: Option<(Instant, u64)>,
    last_fault: String,
    width: usize,
    drawn: bool,
}

impl StatusLine {
    /// A status line if stderr is a terminal, else `None` (plain logs only).
    pub fn for_stderr() -> Option<StatusLine> {
        stderr_is_terminal().then(StatusLine::new)
    }

    /// A status line (whatever stderr is).
    pub fn new() -> StatusLine {
        let width = std::env::var("COLUMNS")
            .ok()
            .and_then(|c| c.parse().ok())
            .unwrap_or(160);
        StatusLine {
            last: None,
            last_fault: String::new(),
            width,
            drawn: false,
        }
    }

    /// Take a snapshot of `shared` now.
    pub fn snapshot(&mut self, shared: &LoopShared) -> Snapshot {
        let now = Instant::now();
        let ticks = shared.status_ticks.load(Ordering::Relaxed);
        let rate_hz = match self.last {
            Some((t, n)) if now > t => (ticks.saturating_sub(n)) as f64 / (now - t).as_secs_f64(),
            _ => 0.0,
        };
        self.last = Some((now, ticks));
        Snapshot {
            stage: shared.stage.load(Ordering::Relaxed),
            run_state: shared.run_state.load(Ordering::Relaxed),
            mode: shared.mode.load(Ordering::Relaxed),
            phase: shared.phase.load(Ordering::Relaxed),
            rate_hz,
            late: shared.late.load(Ordering::Relaxed),
            commands: shared.commands_sent.load(Ordering::Relaxed),
            max_latency_us: shared.max_latency_us.load(Ordering::Relaxed),
            refused: shared.status_refused.load(Ordering::Relaxed),
            faults: shared.faults.load(Ordering::Relaxed),
            limit_hits: shared.limit_hits.load(Ordering::Relaxed),
            can_errors: shared.can_errors.load(Ordering::Relaxed),
            heartbeat_age_us: shared.heartbeat_age_us.load(Ordering::Relaxed),
            bus_load_permille: shared.bus_load_permille.load(Ordering::Relaxed),
            drives_no_voltage: shared.drives_no_voltage.load(Ordering::Relaxed),
            drives_local: shared.drives_local.load(Ordering::Relaxed),
            emcy_warnings: shared.emcy_warnings.load(Ordering::Relaxed),
        }
    }

    /// Remember the last fault's reason for the line.
    pub fn note_event(&mut self, e: &Event) {
        if e.severity == Event::SEVERITY_FAULT {
            self.last_fault = e.reason.as_str().to_string();
        }
    }

    /// Redraw the line (carriage return, cut to the terminal width, erase to the end).
    pub fn draw(&mut self, shared: &LoopShared) {
        let s = self.snapshot(shared);
        let mut line = render(&s, &self.last_fault);
        if line.chars().count() > self.width.saturating_sub(1) {
            line = line.chars().take(self.width.saturating_sub(1)).collect();
        }
        let mut err = std::io::stderr().lock();
        let _ = write!(err, "\r{line}\x1b[K");
        let _ = err.flush();
        self.drawn = true;
    }

    /// Erase the line (before a log line is printed).
    pub fn clear(&mut self) {
        if self.drawn {
            let mut err = std::io::stderr().lock();
            let _ = write!(err, "\r\x1b[K");
            let _ = err.flush();
            self.drawn = false;
        }
    }
}

impl Default for StatusLine {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_names_mode_phase_rate_late_and_faults() {
        let shared = LoopShared::default();
        shared.stage.store(STAGE_RUNNING, Ordering::Relaxed);
        shared
            .run_state
            .store(WholebodyStatus::RUN_FAULT as i32, Ordering::Relaxed);
        shared
            .mode
            .store(WholebodyStatus::MODE_MLM as i32, Ordering::Relaxed);
        shared.phase.store(
            WholebodyStatus::PHASE_DOOR_OPENING as i32,
            Ordering::Relaxed,
        );
        shared.late.store(3, Ordering::Relaxed);
        shared.commands_sent.store(1000, Ordering::Relaxed);
        shared.faults.store(1, Ordering::Relaxed);
        shared.heartbeat_age_us.store(12_000, Ordering::Relaxed);
        shared.bus_load_permille.store(123, Ordering::Relaxed);
        let mut l = StatusLine::new();
        let _ = l.snapshot(&shared);
        std::thread::sleep(std::time::Duration::from_millis(50));
        shared.status_ticks.store(50, Ordering::Relaxed);
        let s = l.snapshot(&shared);
        assert!(s.rate_hz > 100.0 && s.rate_hz < 1100.0, "{}", s.rate_hz);
        let text = render(&s, "fault: no arm status for 12 ms");
        for want in [
            "running",
            "FAULT",
            "mode mlm",
            "phase door opening",
            "late 3/1000",
            "faults 1",
            "hb 12 ms",
            "bus 12.3 %",
            "no arm status",
        ] {
            assert!(text.contains(want), "{want:?} not in {text:?}");
        }
        assert!(!text.contains("voltage") && !text.contains("remote"));
        // a drive without voltage and one in local mode are named
        shared.drives_no_voltage.store(0b1001, Ordering::Relaxed);
        shared.drives_local.store(0b0010, Ordering::Relaxed);
        shared.emcy_warnings.store(3, Ordering::Relaxed);
        let text = render(&l.snapshot(&shared), "");
        for want in [
            "no voltage (sw bit 4): FL RR",
            "not remote (sw bit 9): FR",
            "emcy warnings 3",
        ] {
            assert!(text.contains(want), "{want:?} not in {text:?}");
        }
    }
}
