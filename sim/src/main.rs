//! moca-sim: the virtual MOCA on the same wires as the real one (the fake Panda on LCM, four
//! CiA 402 wheel drives on SocketCAN, a door), see `sim::runner`.
//!
//! ```text
//! moca-sim --can vcan0 --lcm 'udpm://239.255.76.67:7667?ttl=0' [--scenario FILE] --clock realtime|lockstep [--no-base]
//!          [--rt-priority N] [--no-mlockall]
//!          [--expire-sec S] [--torque-kd-scale K] [--latch] [--joint-torque-limit NM]
//!          [--cartesian-force-limit N] [--clock-offset-ms MS] [--restart-after-s S]
//! ```
//! The fake arm's driver flags are drake-franka-driver's (`franka_driver.cc`, same names with
//! dashes, same defaults); `--clock-offset-ms` and `--restart-after-s` are the sim's: the
//! driver PC's clock and its supervisor (see `sim::panda_driver`).
//! Exit status: 0 after a clean stop (SIGINT, SIGTERM, `--duration`), 2 for bad arguments, a bad
//! scenario, a missing CAN interface or LCM, 1 for a failure while running.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use clap::{Parser, ValueEnum};
use controller::model::Model;
use protocol::can::NodeId;
use sim::can_endpoint::EndpointError;
use sim::panda_driver::DriverConfig;
use sim::runner::{world_for, BaseConfig, ClockMode, FaultSpec, RunConfig, RunError, Runner};
use sim::scenario::Scenario;
use sim::world::{PerWheel, N_WHEELS};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Clock {
    /// 1 kHz by the wall clock (absolute deadlines), late ticks reported.
    Realtime,
    /// One tick per bridge command answering the last status.
    Lockstep,
}

/// The virtual MOCA: a fake Panda (drake-franka-driver's LCM types), four CiA 402 wheel drives
/// on SocketCAN and a door, stepped at 1 kHz.
#[derive(Debug, Parser)]
#[command(name = "moca-sim", version)]
struct Args {
    /// SocketCAN interface of the wheel drives; `none` runs without a base.
    #[arg(long, default_value = "vcan0", value_name = "IFACE")]
    can: String,
    /// Run without the base on CAN: the wheels are commanded to zero and the base stays put.
    #[arg(long)]
    no_base: bool,
    /// liblcm provider URL (`ttl=0` keeps packets on this machine).
    #[arg(
        long,
        default_value = "udpm://239.255.76.67:7667?ttl=0",
        value_name = "URL"
    )]
    lcm: String,
    /// Scenario file (TOML); default: the shipped door scenario of Sec. IV.
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// How the sim keeps time.
    #[arg(long, value_enum, default_value = "realtime")]
    clock: Clock,
    /// Stop after this much sim time (s).
    #[arg(long, value_name = "S", alias = "exit-after")]
    duration: Option<f64>,
    /// drake-franka-driver's --expire_sec: a command whose utime differs more from the driver's
    /// wall clock is dropped, and the driver damps until a fresh one arrives.
    #[arg(long, default_value_t = 0.1, value_name = "S")]
    expire_sec: f64,
    /// drake-franka-driver's --torque_kd_scale: scales the damping -kd * dq it applies without a
    /// command (kd = 37.5, 50, 37.5, 25, 5, 3.75, 2.5 Nm s/rad).
    #[arg(long, default_value_t = 1.0, value_name = "K")]
    torque_kd_scale: f64,
    /// drake-franka-driver's --latch: re-use the previous command when there is none; in torque
    /// mode the driver never keeps a previous command, so this changes nothing (as there).
    #[arg(long)]
    latch: bool,
    /// drake-franka-driver's --joint_torque_limit: collision threshold on each joint's external
    /// torque (Nm); above it the arm reflexes and the driver exits.
    #[arg(long, default_value_t = 100.0, value_name = "NM")]
    joint_torque_limit: f64,
    /// drake-franka-driver's --cartesian_force_limit: collision threshold on each component of
    /// the external wrench at the TCP (N, Nm); above it the arm reflexes and the driver exits.
    #[arg(long, default_value_t = 100.0, value_name = "N")]
    cartesian_force_limit: f64,
    /// The fake driver's PC clock runs this far ahead of the true wall clock (ms, may be
    /// negative): shifts the status utime and the clock commands expire against.
    #[arg(
        long,
        default_value_t = 0,
        allow_negative_numbers = true,
        value_name = "MS"
    )]
    clock_offset_ms: i64,
    /// A supervisor (systemd Restart=) restarts the fake driver this long after it exited
    /// (s); without it the driver stays down (no PANDA_STATUS) until moca-sim ends.
    #[arg(long, value_name = "S")]
    restart_after_s: Option<f64>,
    /// Lockstep: longest wait for one command before the tick runs as missed (ms).
    #[arg(long, default_value_t = 500, value_name = "MS")]
    lockstep_timeout_ms: u64,
    /// SCHED_FIFO priority of the sim's loop (as `chrt -f N`, with mlockall), applied where
    /// permitted and reported where not; 0: keep the default policy. Default: 80 with
    /// `--clock realtime` on two or more CPUs; 0 on one CPU (a FIFO loop behind its schedule
    /// would starve the rest) and in lockstep (which waits for the bridge).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(0..=99))]
    rt_priority: Option<u8>,
    /// Do not mlockall (by default the realtime clock locks the process' memory, where permitted).
    #[arg(long)]
    no_mlockall: bool,
    /// Realtime: a tick waking later than this after its deadline is late (us).
    #[arg(long, default_value_t = 200, value_name = "US")]
    late_threshold_us: u64,
    /// Drive node-ids: front left, front right, rear left, rear right.
    #[arg(long, value_delimiter = ',', num_args = N_WHEELS, default_values_t = [1u8, 2, 3, 4], value_name = "ID")]
    nodes: Vec<u8>,
    /// Mounting direction per wheel (+1 / -1), as the bridge's base.wheel_direction.
    #[arg(long, value_delimiter = ',', num_args = N_WHEELS, default_values_t = [1i8, -1, 1, -1], allow_negative_numbers = true, value_name = "D")]
    wheel_direction: Vec<i8>,
    /// Producer heartbeat of the drives from boot (ms; 0: off until a master writes 0x1017).
    #[arg(long, default_value_t = 0, value_name = "MS")]
    heartbeat_ms: u16,
    /// Fault injection KIND:NODE@SECONDS (repeatable): fault[=CODE], warning[=CODE], power-off,
    /// power-on, heartbeat-stop, heartbeat-resume, silence, silence-end, reboot; NODE a node-id
    /// or all. E.g. fault=0x2310:2@1.5. Added to the scenario's [[drives.inject]].
    #[arg(long, value_name = "SPEC")]
    inject: Vec<FaultSpec>,
    /// Ground truth rate (Hz) on the truth channel; 0 turns it off.
    #[arg(long, default_value_t = 100, value_name = "HZ")]
    truth_hz: u32,
    /// Channel of drake.lcmt_panda_status.
    #[arg(long, default_value = "PANDA_STATUS")]
    status_channel: String,
    /// Channel of drake.lcmt_panda_command.
    #[arg(long, default_value = "PANDA_COMMAND")]
    command_channel: String,
    /// Channel of moca.gripper_command.
    #[arg(long, default_value = "MOCA_GRIPPER_CMD")]
    gripper_channel: String,
    /// Channel for moca.event.
    #[arg(long, default_value = "MOCA_EVENT")]
    event_channel: String,
    /// Channel of moca.sim_ground_truth.
    #[arg(long, default_value = "MOCA_SIM_TRUTH")]
    truth_channel: String,
}

fn fail(code: u8, msg: impl std::fmt::Display) -> ExitCode {
    eprintln!("moca-sim: error: {msg}");
    ExitCode::from(code)
}

fn main() -> ExitCode {
    let args = Args::parse();
    // the driver's own checks (DoMain): expire_sec >= 0 and finite, limits > 0
    if !(args.expire_sec.is_finite() && args.expire_sec >= 0.0) {
        return fail(
            2,
            format!(
                "--expire-sec {} must be a number of seconds >= 0",
                args.expire_sec
            ),
        );
    }
    if !(args.torque_kd_scale.is_finite() && args.torque_kd_scale >= 0.0) {
        return fail(
            2,
            format!(
                "--torque-kd-scale {} must be a finite number >= 0",
                args.torque_kd_scale
            ),
        );
    }
    for (flag, v) in [
        ("--joint-torque-limit", args.joint_torque_limit),
        ("--cartesian-force-limit", args.cartesian_force_limit),
    ] {
        if v.is_nan() || v <= 0.0 {
            return fail(2, format!("{flag} {v} must be positive"));
        }
    }
    if let Some(r) = args.restart_after_s {
        if !(r.is_finite() && r >= 0.0) {
            return fail(
                2,
                format!("--restart-after-s {r} must be a number of seconds >= 0"),
            );
        }
    }
    let Some(clock_offset_us) = args.clock_offset_ms.checked_mul(1000) else {
        return fail(
            2,
            format!("--clock-offset-ms {} is out of range", args.clock_offset_ms),
        );
    };
    if let Some(d) = args.duration {
        if !(d.is_finite() && d >= 0.0) {
            return fail(
                2,
                format!("--duration {d} must be a number of seconds >= 0"),
            );
        }
    }
    let mut nodes: PerWheel<NodeId> = [NodeId::new(1).expect("node-id"); N_WHEELS];
    for (i, &n) in args.nodes.iter().enumerate().take(N_WHEELS) {
        match NodeId::new(n) {
            Ok(id) => nodes[i] = id,
            Err(_) => return fail(2, format!("--nodes: {n} is not a node-id (1-127)")),
        }
    }
    if let Some(&d) = args.wheel_direction.iter().find(|&&d| d != 1 && d != -1) {
        return fail(2, format!("--wheel-direction: {d} is not +1 or -1"));
    }
    let scenario = match &args.scenario {
        Some(p) => match Scenario::from_file(p) {
            Ok(s) => s,
            Err(e) => return fail(2, e),
        },
        None => Scenario::door(),
    };
    let with_base = !(args.no_base || args.can == "none");
    let world = match world_for(Model::moca_default(), &scenario, with_base) {
        Ok(w) => w,
        Err(e) => {
            let file = args
                .scenario
                .as_ref()
                .map_or("the shipped door scenario".to_string(), |p| {
                    p.display().to_string()
                });
            return fail(2, format!("scenario {file}: {e}"));
        }
    };

    let mut cfg = RunConfig::new(&args.lcm);
    cfg.panda.status_channel = args.status_channel;
    cfg.panda.command_channel = args.command_channel;
    cfg.panda.gripper_channel = args.gripper_channel;
    cfg.panda.event_channel = args.event_channel;
    let (Ok(expire), Ok(restart_after)) = (
        Duration::try_from_secs_f64(args.expire_sec),
        args.restart_after_s
            .map(Duration::try_from_secs_f64)
            .transpose(),
    ) else {
        return fail(2, "--expire-sec or --restart-after-s is out of range");
    };
    cfg.panda.driver = DriverConfig {
        expire,
        torque_kd_scale: args.torque_kd_scale,
        latch: args.latch,
        joint_torque_limit: args.joint_torque_limit,
        cartesian_force_limit: args.cartesian_force_limit,
        clock_offset_us,
        restart_after,
    };
    cfg.truth_channel = args.truth_channel;
    // ticks per ground-truth message at 1 kHz; 0 Hz turns it off
    cfg.truth_divider = 1000u32.checked_div(args.truth_hz).map_or(0, |d| d.max(1));
    cfg.clock = match args.clock {
        Clock::Realtime => ClockMode::Realtime {
            late_threshold: Duration::from_micros(args.late_threshold_us),
        },
        Clock::Lockstep => ClockMode::Lockstep {
            timeout: Duration::from_millis(args.lockstep_timeout_ms.max(1)),
        },
    };
    cfg.duration = args.duration;
    // the scenario's `[[drives.inject]]` first, then the flags'
    cfg.faults = sim::runner::scenario_injections(&scenario);
    cfg.faults.extend(args.inject);
    if with_base {
        let mut b = BaseConfig::new(&args.can);
        b.nodes = nodes;
        for (i, &d) in args.wheel_direction.iter().enumerate().take(N_WHEELS) {
            b.wheel_direction[i] = d as f64;
        }
        b.heartbeat_ms = args.heartbeat_ms;
        cfg.base = Some(b);
    }

    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        // a second signal while the first is pending ends the process at once
        if let Err(e) = signal_hook::flag::register_conditional_shutdown(sig, 1, stop.clone())
            .and_then(|_| signal_hook::flag::register(sig, stop.clone()))
        {
            return fail(1, format!("cannot install the signal handlers: {e}"));
        }
    }

    // Real-time options for this (the loop's) thread before liblcm and CAN are opened, so that
    // any helper thread they start inherits them.
    // By default only with the realtime clock and at least two CPUs: on one CPU (user-mode-linux
    // guests) a SCHED_FIFO loop that falls behind its schedule catches up without sleeping and
    // would starve the bridge and everything else.
    let realtime = args.clock == Clock::Realtime;
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let by_default = realtime && cpus >= 2;
    let prio = args.rt_priority.unwrap_or(if by_default { 80 } else { 0 });
    let rt = sim::rt::apply(&sim::rt::RtRequest {
        fifo_priority: (prio > 0).then_some(prio),
        mlockall: (by_default || args.rt_priority.is_some_and(|p| p > 0)) && !args.no_mlockall,
    });
    let why = if realtime && cpus < 2 && args.rt_priority.is_none() {
        " (one CPU: not by default, see --rt-priority)"
    } else {
        ""
    };
    eprintln!("moca-sim: real-time: {rt}{why}");

    let mut runner = match Runner::new(world, &scenario, cfg.clone()) {
        Ok(r) => r,
        Err(RunError::Can(e @ EndpointError::NoInterface { .. })) => {
            return fail(
                2,
                format!(
                    "{e}\n  (on a kernel without SocketCAN, like this project's dev and CI machines, run it under \
                     tests/hil/hil-run, which provides vcan0; or run without the base: --no-base)"
                ),
            )
        }
        Err(e) => return fail(2, e),
    };
    eprintln!(
        "moca-sim: scenario '{}', clock {:?}, LCM {}, base {}",
        scenario.name,
        args.clock,
        cfg.lcm_url,
        cfg.base
            .as_ref()
            .map_or("none (wheels still)".to_string(), |b| format!(
                "on {} nodes {:?}",
                b.iface,
                b.nodes.map(|n| n.get())
            ))
    );
    let d = &cfg.panda.driver;
    eprintln!(
        "moca-sim: panda driver (drake-franka-driver, torque mode): expire_sec {}, torque_kd_scale {}, latch {}, joint_torque_limit {} Nm, cartesian_force_limit {}; clock offset {} ms; {}",
        d.expire.as_secs_f64(),
        d.torque_kd_scale,
        d.latch,
        d.joint_torque_limit,
        d.cartesian_force_limit,
        d.clock_offset_us / 1000,
        d.restart_after.map_or("no restart after an exit".to_string(), |r| format!(
            "restarted {} s after an exit",
            r.as_secs_f64()
        ))
    );
    match runner.run(&stop) {
        Ok(report) => {
            eprintln!("{report}");
            ExitCode::SUCCESS
        }
        Err(e) => fail(1, e),
    }
}
