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
use crate::canopen_master::CanopenMaster;
use crate::config::{Config, LogLevel, ModeName};
use crate::core::Core;
use crate::mission::Mission;
use crate::safety::NoPin;
use crate::signals::StopSignals;
use crate::status_line::{init_tracing, StatusLine};
use crate::telemetry::{channel, spawn_publisher};
use crate::units::DriveUnits;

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

fn setup_and_run(cfg: &Config, args: &RunArgs) -> Result<u8, String> {
    let mut cfg = cfg.clone();
    if let Some(t) = args.status_timeout_ms {
        if !(t.is_finite() && (1.0..=MAX_STATUS_TIMEOUT_MS).contains(&t)) {
            return Err(format!(
                "--status-timeout-ms {t} must be in [1, {MAX_STATUS_TIMEOUT_MS}] ms"
            ));
        }
        tracing::warn!(
            "--status-timeout-ms {t}: the arm status watchdog is {t} ms instead of the              configuration's {} ms (for test benches only, never on a robot)",
            cfg.watchdog.status_timeout_ms
        );
        cfg.watchdog.status_timeout_ms = t;
    }
    let cfg = &cfg;
    let model = cfg.load_model().map_err(|e| format!("model: {e}"))?;
    let mission = match (&cfg.mission.file, args.no_mission) {
        (Some(f), false) => {
            Some(Mission::from_file(f).map_err(|e| format!("mission {}: {e}", f.display()))?)
        }
        _ => None,
    };
    if args.exit_after_mission && mission.is_none() {
        return Err("--exit-after-mission needs a mission (mission.file)".into());
    }
    let initial = mission
        .as_ref()
        .and_then(|m| m.spec().phases.first().map(|p| p.mode))
        .unwrap_or(ModeName::Clm);
    let mut ccfg = crate::core::controller_config(cfg, &model);
    ccfg.initial_mode = initial.into();
    // The e-stop and enable pins: GPIO when configured and built with the feature.
    if cfg.safety.estop.is_some() || cfg.safety.enable.is_some() {
        tracing::warn!(
            "safety.estop / safety.enable are configured but this build drives no GPIO \
             (build with --features gpio); running without the emergency-stop input"
        );
    }
    let core = Core::new(cfg, model, ccfg, mission, NoPin, NoPin, [0.0; 3])
        .map_err(|e| format!("core: {e}"))?;
    let opts = RunOptions {
        exit_after_mission: args.exit_after_mission,
        start_timeout_us: (cfg.can.boot_timeout_ms as u64 + 20_000) * 1000,
        ..RunOptions::default()
    };
    let (tel_tx, tel_rx) = channel::<WholebodyStatus>();
    let (ev_tx, ev_rx) = channel::<Event>();
    let signals = StopSignals::install().map_err(|e| format!("signal handlers: {e}"))?;
    let shared = Arc::new(super::LoopShared::default());
    let stop = Arc::new(AtomicBool::new(false));
    let publisher = spawn_publisher(
        &cfg.lcm.url,
        &cfg.lcm.channels.moca_status,
        tel_rx,
        cfg.logging.telemetry_divider,
        stop.clone(),
    )
    .map_err(|e| format!("telemetry publisher: {e}"))?;
    let svc = service::spawn(
        &cfg.lcm.url,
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
    let arm = LcmArm::open(&cfg.lcm.url, &cfg.lcm.channels)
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
    let mut lp = RunLoop::new(
        core,
        arm,
        base,
        super::SystemClock::new(),
        DriveUnits::new(&cfg.base),
        cfg.base.node_ids.as_array(),
        opts,
    )
    .with_telemetry(tel_tx)
    .with_events(ev_tx)
    .with_signals(signals)
    .with_shared(shared);
    tracing::info!(
        "moca run: config {}, LCM {}, base {}, mission {}",
        args.config.display(),
        cfg.lcm.url,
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
        status_refused = counters.status_refused(),
        status_fingerprint = counters.status_fingerprint,
        status_malformed = counters.status_malformed,
        status_non_finite = counters.status_non_finite,
        status_stale = counters.status_stale,
        commands_refused = counters.commands_refused,
        can_errors = st.can_errors,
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
