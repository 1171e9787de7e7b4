//! `moca run --config FILE`: build everything (configuration, model, mission, core, LCM, CAN,
//! the telemetry and service threads), apply the real-time options to the control thread
//! (this one), run [`RunLoop`] until it is done, and return the exit status.
//!
//! The world frame is the base's pose at start (odometry starts at 0, 0, 0).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use protocol::lcm::moca::{Event, WholebodyStatus};

use super::can_bus::SocketCanBus;
use super::lcm_link::LcmArm;
use super::{service, RunLoop, RunOptions};
use crate::safety_pins::safety_pins;
use crate::signals::StopSignals;
use crate::status_line::{init_tracing, StatusLine};
use crate::telemetry::{channel, spawn_publisher};
use moca_config::{Config, LogLevel, Mode};
use moca_core::canopen_master::CanopenMaster;
use moca_core::safety::{MaybePin, PinError};
use moca_core::tick::Core;
use moca_core::units::DriveUnits;

/// The arguments of `moca run`.
#[derive(Debug, Clone)]
pub struct RunArgs {
    pub config: PathBuf,
    pub exit_after_mission: bool,
    /// Run without the base (no CAN): LCM and the arm only.
    pub no_base: bool,
    /// Do not run the mission file: live commands only.
    pub no_mission: bool,
    /// Override `watchdog.status_timeout_ms` beyond the configuration's [1, 10] ms, for test
    /// benches that stall (user-mode-linux); logged as a warning. Never on a robot.
    pub status_timeout_ms: Option<f64>,
    /// TEST BENCHES ONLY: panic this many seconds after the start (the panic hook's test).
    pub inject_panic_after_s: Option<f64>,
}

/// Largest `--status-timeout-ms`.
pub const MAX_STATUS_TIMEOUT_MS: f64 = 1000.0;

fn level(l: LogLevel) -> &'static str {
    match l {
        LogLevel::Error => "error",
        LogLevel::Warn => "warn",
        LogLevel::Info => "info",
        LogLevel::Debug => "debug",
        LogLevel::Trace => "trace",
    }
}

/// Run; returns the process exit status (0 done, 1 a fault or failed mission, 2 set-up failed).
pub fn run(args: &RunArgs) -> u8 {
    let cfg = match Config::load(&args.config) {
        Ok(c) => c,
        Err(e) => {
            init_tracing("info");
            let msg = e.to_string().lines().collect::<Vec<_>>().join("; ");
            tracing::error!("--config {}: {msg}", args.config.display());
            return 2;
        }
    };
    init_tracing(level(cfg.logging.level));
    match setup_and_run(&cfg, args) {
        Ok(code) => code,
        Err(e) => {
            tracing::error!("moca run: {e}");
            2
        }
    }
}

/// The e-stop pin type of this build (a Linux GPIO line with the `gpio` feature).
#[cfg(feature = "gpio")]
pub type GpioPin = linux_embedded_hal::CdevPin;
/// Without the `gpio` feature there is no GPIO pin (a configured line is refused).
#[cfg(not(feature = "gpio"))]
pub type GpioPin = moca_core::safety::NoPin;

/// The e-stop input and enable output of `cfg.safety`, as `moca run` opens them: Linux GPIO
/// lines (`gpio` feature), `Absent` where none is configured. Without the feature a configured
/// line is an error (the configuration's validation refuses it first).
pub fn open_safety_pins(cfg: &Config) -> Result<(MaybePin<GpioPin>, MaybePin<GpioPin>), PinError> {
    #[cfg(feature = "gpio")]
    {
        safety_pins(
            &cfg.safety,
            crate::gpio::open_estop,
            crate::gpio::open_enable,
        )
    }
    #[cfg(not(feature = "gpio"))]
    {
        let no = |_: &moca_config::GpioLine| {
            Err::<GpioPin, _>("this moca was built without the `gpio` feature")
        };
        safety_pins(&cfg.safety, no, no)
    }
}

fn log_safety_pins(cfg: &Config, estop: bool, enable: bool) {
    let line = |l: &Option<moca_config::GpioLine>| match l {
        Some(l) => format!("{} line {} active {:?}", l.chip.display(), l.line, l.active),
        None => "none".to_string(),
    };
    if estop {
        tracing::info!("emergency stop: {}", line(&cfg.safety.estop));
    } else {
        tracing::warn!(
            "no emergency-stop input configured (safety.estop): only MOCA_STOP and signals stop \
             the robot"
        );
    }
    if enable {
        tracing::info!("enable output: {}", line(&cfg.safety.enable));
    }
}

/// Apply `--status-timeout-ms`: a test-only widening of `watchdog.status_timeout_ms` beyond the
/// configuration's production cap of 10 ms, up to [`MAX_STATUS_TIMEOUT_MS`] (user-mode-linux
/// stalls for tens of ms). Returns the WARN line `moca run` logs, naming the value, or an error
/// for a value out of range.
pub fn widen_status_timeout(cfg: &mut Config, ms: Option<f64>) -> Result<Option<String>, String> {
    let Some(t) = ms else {
        return Ok(None);
    };
    if !(t.is_finite() && (1.0..=MAX_STATUS_TIMEOUT_MS).contains(&t)) {
        return Err(format!(
            "--status-timeout-ms {t} must be in [1, {MAX_STATUS_TIMEOUT_MS}] ms"
        ));
    }
    let warning = format!(
        "--status-timeout-ms {t}: the arm status watchdog is {t} ms instead of the \
         configuration's {} ms (a test-only widening for benches that stall, never on a robot)",
        cfg.watchdog.status_timeout_ms
    );
    cfg.watchdog.status_timeout_ms = t;
    Ok(Some(warning))
}

fn setup_and_run(cfg: &Config, args: &RunArgs) -> Result<u8, String> {
    let mut cfg = cfg.clone();
    if let Some(warning) = widen_status_timeout(&mut cfg, args.status_timeout_ms)? {
        tracing::warn!("{warning}");
    }
    let cfg = &cfg;
    let model = cfg.load_model().map_err(|e| format!("model: {e}"))?;
    let mission = match (&cfg.mission.file, args.no_mission) {
        (Some(f), false) => Some(
            moca_config::mission::from_file(f)
                .map_err(|e| format!("mission {}: {e}", f.display()))?,
        ),
        _ => None,
    };
    if args.exit_after_mission && mission.is_none() {
        return Err("--exit-after-mission needs a mission (mission.file)".into());
    }
    let initial = mission
        .as_ref()
        .and_then(|m| m.spec().phases.first().map(|p| p.mode))
        .unwrap_or(Mode::Clm);
    let mut ccfg = cfg.controller_config(moca_config::Mode::default());
    ccfg.initial_mode = initial;
    // The e-stop input and the enable output: a configured line that cannot be opened (or a
    // build without GPIO) refuses to run, never runs without it.
    let (estop, enable) =
        open_safety_pins(cfg).map_err(|e| format!("{}: {e}", args.config.display()))?;
    log_safety_pins(cfg, estop.is_present(), enable.is_present());
    let core = Core::new(
        &cfg.core_params(),
        model,
        ccfg,
        mission,
        estop,
        enable,
        [0.0; 3],
    )
    .map_err(|e| format!("core: {e}"))?;
    let opts = RunOptions {
        exit_after_mission: args.exit_after_mission,
        start_timeout_us: (cfg.can.boot_timeout_ms as u64 + 20_000) * 1000,
        inject_panic_after_us: args.inject_panic_after_s.map(|s| {
            tracing::warn!("--inject-panic-after-s {s}: moca will panic {s} s after the start (a test bench's option, never on a robot)");
            (s.max(0.0) * 1e6) as u64
        }),
        ..RunOptions::default()
    };
    let (tel_tx, tel_rx) = channel::<WholebodyStatus>();
    let (ev_tx, ev_rx) = channel::<Event>();
    let signals = StopSignals::install().map_err(|e| format!("signal handlers: {e}"))?;
    let shared = Arc::new(super::LoopShared::default());
    let stop = Arc::new(AtomicBool::new(false));
    let publisher = spawn_publisher(
        &cfg.lcm.operator_url,
        &cfg.lcm.channels.moca_status,
        tel_rx,
        cfg.logging.telemetry_divider,
        stop.clone(),
    )
    .map_err(|e| format!("telemetry publisher: {e}"))?;
    let svc = service::spawn(
        &cfg.lcm.operator_url,
        &cfg.lcm.channels.moca_event,
        ev_rx,
        shared.clone(),
        StatusLine::for_stderr(),
        stop.clone(),
    )?;
    // Real-time options on this (the control) thread, after the helpers are spawned so they
    // keep the default policy, and before the arm's LCM instance and the CAN socket are made,
    // so that a helper thread liblcm may start for them inherits the policy.
    let rt = crate::rt::apply(&cfg.realtime);
    tracing::info!("real-time: {rt}");
    if let Some(why) = rt.refused(&cfg.realtime) {
        stop.store(true, Ordering::Release);
        return Err(format!("realtime.required is set and {why}"));
    }
    let fail = |e: String| {
        stop.store(true, Ordering::Release);
        e
    };
    let arm = LcmArm::open(
        &cfg.lcm.url,
        &cfg.lcm.operator_url,
        &cfg.lcm.channels,
        cfg.lcm.commands.gate(),
    )
    .map_err(|e| fail(format!("LCM {}: {e}", cfg.lcm.url)))?;
    let base = if args.no_base {
        None
    } else {
        let bus = SocketCanBus::open(&cfg.can.interface).map_err(|e| fail(e.to_string()))?;
        let mut mc = cfg
            .master_config()
            .map_err(|e| fail(format!("base.node_ids: {e:?}")))?;
        mc.rpdo_timeout_ms = mc.rpdo_timeout_ms.max(
            // A few base cycles of slack, at least the default.
            (cfg.can.base_divider as u16).saturating_mul(10),
        );
        Some((bus, CanopenMaster::new(mc)))
    };
    // The panic hook's own links (crate::panic_stop): a panic anywhere stops the arm's last
    // torque at once (the driver damps) and quick-stops the drives, best effort.
    match super::lcm_link::PanicArm::open(&cfg.lcm.url, &cfg.lcm.channels) {
        Ok(panic_arm) => {
            let panic_base = if args.no_base {
                None
            } else {
                SocketCanBus::open_send_only(&cfg.can.interface)
                    .ok()
                    .map(|b| (b, cfg.base.node_ids.as_array()))
            };
            if panic_base.is_none() && !args.no_base {
                tracing::warn!("panic stop: no CAN socket of its own: a panic will not quick-stop the drives");
            }
            crate::panic_stop::install(
                panic_arm,
                panic_base,
                (cfg.watchdog.driver_expire_ms * 1000.0) as i64,
            );
        }
        Err(e) => tracing::warn!("panic stop: no LCM instance of its own ({e}): a panic leaves the arm to the driver's expiry"),
    }
    let mut lp = RunLoop::new(
        core,
        arm,
        base,
        super::SystemClock::new(),
        DriveUnits::new(&cfg.unit_params()),
        cfg.base.node_ids.as_array(),
        opts,
    )
    .with_can_bitrate(cfg.can.bitrate)
    .with_can_interface(&cfg.can.interface)
    .with_telemetry(tel_tx)
    .with_events(ev_tx)
    .with_signals(signals)
    .with_shared(shared);
    tracing::info!(
        "moca run: config {}, LCM {} (operator interface {}), base {}, mission {}",
        args.config.display(),
        cfg.lcm.url,
        cfg.lcm.operator_url,
        if args.no_base {
            "none (--no-base)".to_string()
        } else {
            format!(
                "{} nodes {:?}",
                cfg.can.interface,
                cfg.base.node_ids.as_array()
            )
        },
        if args.no_mission {
            "none".to_string()
        } else {
            cfg.mission
                .file
                .as_ref()
                .map_or("none".to_string(), |f| f.display().to_string())
        }
    );
    let exit = lp.run();
    let st = lp.stats().clone();
    let counters = super::ArmLink::counters(lp.arm());
    stop.store(true, Ordering::Release);
    let svc_stats = svc.join().ok();
    let pub_stats = publisher.join().ok();
    let l = &st.latency;
    tracing::info!(
        ticks = st.ticks,
        status_ticks = st.status_ticks,
        commands = st.commands_sent,
        late = st.late,
        p50_us = l.quantile_us(0.5),
        p99_us = l.quantile_us(0.99),
        max_us = l.max_us(),
        receive_p50_ns = st.stages.receive.quantile_ns(0.5),
        tick_p50_ns = st.stages.tick.quantile_ns(0.5),
        tick_p99_ns = st.stages.tick.quantile_ns(0.99),
        write_p50_ns = st.stages.write.quantile_ns(0.5),
        status_refused = counters.status_refused(),
        status_fingerprint = counters.status_fingerprint,
        status_malformed = counters.status_malformed,
        status_non_finite = counters.status_non_finite,
        status_stale = counters.status_stale,
        status_jump = counters.status_jump,
        status_reanchored = counters.status_reanchored,
        status_conflicts = counters.status_conflicts,
        commands_refused = counters.commands_refused,
        commands_rate_limited = counters.commands_rate_limited,
        commands_stale = counters.commands_stale,
        commands_out_of_bounds = st.commands_out_of_bounds,
        can_errors = st.can_errors,
        can_error_frames = st.can_error_frames,
        can_frames_sent = st.can_frames_sent,
        can_frames_received = st.can_frames_received,
        can_unknown_frames = lp.shared().unknown_frames.load(Ordering::Relaxed),
        can_rx_dropped = lp.shared().can_rx_dropped.load(Ordering::Relaxed),
        events_dropped = st.events_dropped,
        "moca run: summary"
    );
    if let (Some(s), Some(p)) = (svc_stats, pub_stats) {
        tracing::debug!(?s, ?p, "service and telemetry threads");
    }
    if exit.code == 0 {
        tracing::info!("moca run: {}", exit.reason);
    } else {
        tracing::error!("moca run: exit {}: {}", exit.code, exit.reason);
    }
    Ok(exit.code)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_timeout_widening_is_test_only_and_warned() {
        let mut c = Config::default();
        assert_eq!(widen_status_timeout(&mut c, None), Ok(None));
        assert_eq!(c.watchdog.status_timeout_ms, 10.0);
        let w = widen_status_timeout(&mut c, Some(1000.0)).unwrap().unwrap();
        assert!(
            w.contains("--status-timeout-ms 1000") && w.contains("never on a robot"),
            "{w}"
        );
        assert_eq!(c.watchdog.status_timeout_ms, 1000.0);
        for bad in [0.5, 1000.5, f64::NAN] {
            assert!(widen_status_timeout(&mut c, Some(bad)).is_err(), "{bad}");
        }
        // The file keeps its production cap: 1000 ms there is refused.
        let dir = std::path::Path::new("/cfg");
        let r = Config::from_toml_str("[watchdog]\nstatus_timeout_ms = 1000\n", dir, dir);
        assert!(r.is_err());
    }
}
