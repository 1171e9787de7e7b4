//! The sections around the control loop: `[watchdog]`, `[mission]`, `[logging]`,
//! `[realtime]` and `[safety]` (the e-stop and enable lines).

use std::path::PathBuf;

use serde::Deserialize;

use crate::Errors;

/// `[watchdog]`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogSection {
    /// Longest gap between two arm status messages before a fault, ms (at most 10).
    pub status_timeout_ms: f64,
    /// Consumer heartbeat time for the drives, ms (longer than the producer time).
    pub heartbeat_consumer_ms: u16,
    /// drake-franka-driver's `--expire_sec` as the driver is run, in ms (its default 100):
    /// how long the driver keeps applying moca's last command after moca falls silent.
    /// Not sent anywhere; `moca check` compares it with the watchdog
    /// (config/systemd/drake-franka-driver.service runs the driver with it).
    pub driver_expire_ms: f64,
    /// The master's (moca's) heartbeat period on the drives' bus, ms (0: none, and the drives
    /// are not told to watch it).
    pub master_heartbeat_ms: u16,
    /// Each drive's consumer time for that heartbeat (0x1016:01), ms: if moca dies (SIGKILL, a
    /// crash, a cable), every drive quick-stops this long after its last heartbeat (0x6007).
    pub master_consumer_ms: u16,
}

impl Default for WatchdogSection {
    fn default() -> Self {
        WatchdogSection {
            status_timeout_ms: 10.0,
            heartbeat_consumer_ms: 50,
            driver_expire_ms: 100.0,
            master_heartbeat_ms: 20,
            master_consumer_ms: 100,
        }
    }
}

/// `[mission]`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MissionSection {
    /// The mission file; a relative path is relative to the configuration file.
    pub file: Option<PathBuf>,
}

/// Log verbosity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogLevel {
    /// Errors only.
    Error,
    /// Errors and warnings.
    Warn,
    /// And what moca does (the default).
    Info,
    /// And details for debugging.
    Debug,
    /// Everything.
    Trace,
}

/// `[logging]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LoggingSection {
    /// The most verbose level logged.
    pub level: LogLevel,
    /// Log file (appended); none logs to standard error only.
    pub file: Option<PathBuf>,
    /// Publish every `telemetry_divider`-th tick's sample on MOCA_STATUS (0 disables telemetry).
    pub telemetry_divider: u32,
}

impl Default for LoggingSection {
    fn default() -> Self {
        LoggingSection {
            level: LogLevel::Info,
            file: None,
            telemetry_divider: 10,
        }
    }
}

/// `[realtime]`: options for the control thread.
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RealtimeSection {
    /// SCHED_FIFO priority of the control thread (1..=99); none keeps SCHED_OTHER.
    pub sched_fifo_priority: Option<u8>,
    /// CPUs the control thread may run on; empty leaves the affinity alone.
    pub cpu_affinity: Vec<usize>,
    /// Lock all pages in memory (mlockall).
    pub mlockall: bool,
    /// Refuse to start when an option cannot be applied (otherwise: report it and go on).
    pub required: bool,
}

/// A logic level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Level {
    /// Low (0).
    Low,
    /// High (1).
    High,
}

/// One GPIO line of a Linux GPIO character device.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GpioLine {
    /// The chip, e.g. `/dev/gpiochip0`.
    pub chip: PathBuf,
    /// The line offset on the chip.
    pub line: u32,
    /// The level that means "active" (e-stop pressed, or robot enabled).
    pub active: Level,
}

/// `[safety]`: the emergency-stop input and the enable output (Linux GPIO,
/// with the `gpio` feature). Without them the e-stop is never pressed and
/// enabling drives nothing (the sim, the demo).
#[derive(Debug, Clone, PartialEq, Eq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetySection {
    /// E-stop input; `active = "low"` for a normally-closed contact (a broken wire stops too).
    pub estop: Option<GpioLine>,
    /// Enable output (e.g. the drives' safe-torque-off relay).
    pub enable: Option<GpioLine>,
}

impl WatchdogSection {
    /// The checks of `[watchdog]` on its own (the heartbeat against `[can]` is a
    /// cross-section check of [`crate::Config`]).
    pub(crate) fn validate(&self, e: &mut Errors) {
        if !(self.status_timeout_ms.is_finite()
            && self.status_timeout_ms >= 1.0
            && self.status_timeout_ms <= 10.0)
        {
            e.push(
                "watchdog.status_timeout_ms",
                format!(
                    "must be in [1, 10] ms (the arm publishes every 1 ms), got {}",
                    self.status_timeout_ms
                ),
            );
        }
        e.in_range(
            "watchdog.driver_expire_ms",
            self.driver_expire_ms,
            1.0,
            1000.0,
        );
    }
}

impl MissionSection {
    /// The checks of `[mission]`.
    pub(crate) fn validate(&self, e: &mut Errors) {
        if let Some(f) = &self.file {
            if f.as_os_str().is_empty() {
                e.push("mission.file", "must name a file (or leave the key out)");
            }
        }
    }
}

impl SafetySection {
    /// The configured lines by name (`estop`, `enable`).
    fn gpio_lines(&self) -> [(&'static str, &Option<GpioLine>); 2] {
        [("estop", &self.estop), ("enable", &self.enable)]
    }

    /// The checks of `[safety]`: chips named, the build can drive them, two distinct lines.
    pub(crate) fn validate(&self, e: &mut Errors) {
        for (name, l) in self.gpio_lines() {
            if let Some(l) = l {
                if l.chip.as_os_str().is_empty() {
                    e.push(
                        format!("safety.{name}.chip"),
                        "must name a GPIO chip, e.g. /dev/gpiochip0",
                    );
                }
            }
        }
        if !cfg!(feature = "gpio") {
            // A robot configured with an e-stop never runs without it: a build that cannot
            // read GPIO refuses the configuration instead of ignoring the lines.
            for (name, l) in self.gpio_lines() {
                if l.is_some() {
                    e.push(
                        format!("safety.{name}"),
                        "is configured, but this moca was built without the `gpio` feature and \
                         cannot read or drive GPIO lines: rebuild with `--features gpio` (the \
                         default), or remove the line on a machine without one (sim, bench)",
                    );
                }
            }
        }
        if let (Some(a), Some(b)) = (&self.estop, &self.enable) {
            if a.chip == b.chip && a.line == b.line {
                e.push(
                    "safety.enable.line",
                    format!("line {} is already the e-stop input", b.line),
                );
            }
        }
    }
}

impl RealtimeSection {
    /// The checks of `[realtime]`.
    pub(crate) fn validate(&self, e: &mut Errors) {
        if let Some(p) = self.sched_fifo_priority {
            if !(1..=99).contains(&p) {
                e.push(
                    "realtime.sched_fifo_priority",
                    format!("must be in 1..=99, got {p}"),
                );
            }
        }
        for (i, &cpu) in self.cpu_affinity.iter().enumerate() {
            if cpu >= 1024 {
                e.push(
                    format!("realtime.cpu_affinity[{i}]"),
                    format!("CPU {cpu} is beyond the 1024 CPUs of a cpu_set_t"),
                );
            }
            if self.cpu_affinity[..i].contains(&cpu) {
                e.push(
                    format!("realtime.cpu_affinity[{i}]"),
                    format!("CPU {cpu} is listed twice"),
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::load::tests_parse as parse;

    /// A configured e-stop is accepted only by a build that can read it (the `gpio` feature,
    /// on by default); without the feature the file is refused with the field, line and why.
    /// `cargo test -p bridge --lib --no-default-features config::` runs the refusing side.
    #[test]
    fn safety_lines_need_the_gpio_feature() {
        let r =
            parse("[safety]\nestop = { chip = \"/dev/gpiochip0\", line = 17, active = \"low\" }\n");
        if cfg!(feature = "gpio") {
            assert!(r.is_ok(), "{r:?}");
        } else {
            let err = r.unwrap_err();
            let fe = &err.field_errors()[0];
            assert_eq!(fe.path, "safety.estop");
            assert!(
                fe.reason.contains("without the `gpio` feature"),
                "{}",
                fe.reason
            );
            assert_eq!(fe.line_col.map(|l| l.0), Some(2));
            assert!(err.to_string().starts_with("test.toml:2:"), "{err}");
        }
    }
}
