//! `moca`: the MOCA bridge executable: `moca run`, `moca check` and `moca drives probe`
//! (moca-runtime) and, with
//! the `tools` feature (on by default), `moca demo`, `moca plot` and `moca inspect`
//! (moca-tools). The robot's build leaves the tools out:
//! `cargo build --release -p bridge --no-default-features --features gpio`.
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
#[cfg(feature = "tools")]
use moca_config::{Config, Mode};
use moca_runtime::check::{check, CheckOptions};
#[cfg(feature = "tools")]
use moca_tools::inspect::{inspect, parse_numbers, parse_target, InspectArgs};

/// `--mode`: one of the mode names.
#[cfg(feature = "tools")]
fn mode_arg() -> impl clap::builder::TypedValueParser<Value = Mode> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(Mode::NAMES)
        .map(|s: String| Mode::from_name(&s).unwrap_or_default())
}

/// moca: the whole-body controller bridge of the MOCA mobile manipulator
/// (Panda arm over LCM, four CANopen wheel drives), after Wu et al., RA-L 2021.
#[derive(Parser, Debug)]
#[command(name = "moca", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
#[allow(clippy::large_enum_variant)] // parsed once
enum Command {
    /// Validate a configuration: every value, the URDF, the mission, the CAN
    /// bus load at the chosen base rate, and that the interfaces exist.
    ///
    /// Prints each problem as FILE:LINE:COLUMN: field: reason and exits 1 if
    /// there is any; prints what it checked and exits 0 otherwise.
    Check {
        /// The configuration file (TOML), e.g. config/moca-robot.toml.
        #[arg(long, value_name = "FILE")]
        config: PathBuf,
        /// Do not check the CAN interface, the LCM multicast route, the CPUs
        /// and the log directory (to check a file on another machine).
        #[arg(long)]
        no_interfaces: bool,
    },
    #[cfg(feature = "tools")]
    /// Print the model and the controller at one configuration as one JSON
    /// object (for debugging a pose and for external checks).
    ///
    /// Keys: urdf, root_link, tcp_link, mode, ee_position, ee_quaternion_wxyz,
    /// jacobian [6][10] (rows vx vy vz wx wy wz, world frame, at the TCP),
    /// mass_matrix [10][10], coriolis [10], gravity [10], lambda [6][6],
    /// wrench [6], tau0 [10], projector [10][10], tau_task [10], tau_null [10],
    /// tau [10] (before limits), manipulability, joint_limit_index.
    /// Bad input exits 2 with one line naming the argument.
    Inspect {
        /// Configuration file; without it, the built-in defaults (the paper's parameters).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
        /// Generalized coordinates "x y yaw q1 q2 q3 q4 q5 q6 q7" (m, rad).
        #[arg(long, value_name = "\"x y yaw q1..q7\"", allow_hyphen_values = true, value_parser = parse_numbers::<10>)]
        q: [f64; 10],
        /// Generalized velocities, 10 numbers (default zeros).
        #[arg(long, value_name = "\"10 numbers\"", allow_hyphen_values = true, value_parser = parse_numbers::<10>)]
        dq: Option<[f64; 10]>,
        /// Motion mode whose weights are used.
        #[arg(long, value_parser = mode_arg(), default_value = "clm")]
        mode: Mode,
        /// End-effector target "x y z qw qx qy qz" (world); without it the wrench is zero.
        #[arg(long, value_name = "\"x y z qw qx qy qz\"", allow_hyphen_values = true, value_parser = parse_target)]
        target: Option<[f64; 7]>,
        /// Use this nullspace command tau0 (10 numbers) instead of computing it.
        #[arg(long, value_name = "\"10 numbers\"", allow_hyphen_values = true, value_parser = parse_numbers::<10>)]
        tau0: Option<[f64; 10]>,
    },
    /// Run the robot: the 1 kHz loop driven by the arm's status on LCM, the wheel drives on
    /// CAN, the mission (or live commands), safety. SIGINT/SIGTERM stop the robot in a
    /// controlled way before exit.
    ///
    /// On a terminal a live status line (mode, phase, loop rate, late commands, faults);
    /// otherwise plain log lines (systemd's journal). Exit status: 0 after a controlled stop or
    /// a completed mission, 1 on a fault or a failed mission (with --exit-after-mission) or a
    /// stop before the mission completed, 2 when set-up fails (configuration, LCM, CAN, drives).
    Run {
        /// The configuration file (TOML), e.g. config/moca-robot.toml.
        #[arg(long, value_name = "FILE")]
        config: PathBuf,
        /// Exit 0 once the mission has completed; non-zero with the reason on a fault.
        #[arg(long)]
        exit_after_mission: bool,
        /// Run without the base (no CAN): the arm over LCM only, the wheels stay still.
        #[arg(long)]
        no_base: bool,
        /// Ignore mission.file: hold the start pose and follow live commands only.
        #[arg(long, conflicts_with = "exit_after_mission")]
        no_mission: bool,
        /// TEST BENCHES ONLY (e.g. user-mode-linux, which stalls for tens of ms): widen the arm
        /// status watchdog to MS (1-1000) beyond the configuration's production cap of 10 ms.
        /// Logged as a WARN line naming the value. Never on a robot.
        #[arg(long, value_name = "MS")]
        status_timeout_ms: Option<f64>,
        /// TEST BENCHES ONLY: panic S seconds after the start, to test that the panic hook
        /// stops the arm and the base. Logged as a WARN line. Never on a robot.
        #[arg(long, value_name = "S", hide = true)]
        inject_panic_after_s: Option<f64>,
    },
    #[cfg(feature = "tools")]
    /// Plot a recorded LCM event log (from lcm-logger): the figures of `moca demo`
    /// (Fig. 3 with phase bands, mode and blend, indices, joints, wheels, loop timing;
    /// Figs. 4-7 when the log holds runs in the modes they compare), CSV and
    /// plot_stats.json (samples drawn per series) in DIR.
    ///
    /// Malformed status messages are counted and skipped. Exit status: 0 when the
    /// files are written, 1 when the log has no decodable status sample, 2 when
    /// the log cannot be read or the files cannot be written.
    Plot {
        /// The LCM event log, e.g. run.lcmlog.
        #[arg(value_name = "LOGFILE")]
        log: PathBuf,
        /// Output directory (created).
        #[arg(long, value_name = "DIR", default_value = "out/plot")]
        out: PathBuf,
        /// The status channel (moca.wholebody_status).
        #[arg(long, value_name = "CHANNEL", default_value = moca_tools::plot_log::DEFAULT_CHANNEL)]
        channel: String,
    },
    /// Commissioning of the base's wheel drives (CANopen, the configuration's interface).
    Drives {
        #[command(subcommand)]
        drives: DrivesCommand,
    },
    #[cfg(feature = "tools")]
    /// Run a demonstration in-process against the sim's world (no CAN, no LCM, no root).
    Demo {
        #[command(subcommand)]
        demo: DemoCommand,
    },
}

#[derive(Subcommand, Debug)]
enum DrivesCommand {
    /// For each node of [base.node_ids]: NMT reset communication, its boot-up, then a table of
    /// its identity (0x1000, 0x1018:01..04), supported drive modes (0x6502), the units the
    /// configuration implies and the objects `moca run` writes at configuration.
    ///
    /// With --jog --node N (and a confirmation typed on the terminal): configures that drive as
    /// `moca run` does, enables it, turns its wheel slowly for a fixed time, stops and disables
    /// it, and reports the encoder counts per wheel turn and the direction against
    /// [base] (verdict within 1 %). The drive is left disabled, also on an error or Ctrl-C.
    /// Exit status: 0 done (jog verdict ok), 1 jog verdict not ok, 2 an error.
    Probe {
        /// The configuration file (TOML), e.g. config/summit-xl-steel.toml.
        #[arg(long, value_name = "FILE")]
        config: PathBuf,
        /// Turn one wheel (needs --node).
        #[arg(long, requires = "node")]
        jog: bool,
        /// The node-id of the wheel to jog.
        #[arg(long, value_name = "N", requires = "jog")]
        node: Option<u8>,
        /// The jog's wheel speed, rad/s (0.05-2).
        #[arg(long, value_name = "RAD_S", default_value_t = 0.5, value_parser = jog_speed)]
        jog_speed: f64,
        /// How long the speed is commanded, s (0.2-30; 12.57 at 0.5 rad/s is one wheel turn).
        #[arg(long, value_name = "S", default_value_t = 2.0, value_parser = jog_seconds)]
        jog_seconds: f64,
        /// Skip the typed confirmation (tests, benches with the base on blocks).
        #[arg(long)]
        yes_i_am_clear_of_the_wheels: bool,
    },
}

fn ranged(s: &str, lo: f64, hi: f64) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{v} is outside {lo}..={hi}"))
    }
}

fn jog_speed(s: &str) -> Result<f64, String> {
    ranged(s, 0.05, 2.0)
}

fn jog_seconds(s: &str) -> Result<f64, String> {
    ranged(s, 0.2, 30.0)
}

#[cfg(feature = "tools")]
#[derive(Subcommand, Debug)]
enum DemoCommand {
    /// The door mission of Sec. IV at 1 kHz simulated time, as fast as possible:
    /// progress per phase on stderr, a summary on stdout, and summary.json,
    /// comparisons.json, Fig. 3-7 PNGs and CSVs in the output directory.
    Door {
        /// Output directory.
        #[arg(long, value_name = "DIR", default_value = "out/demo")]
        out: PathBuf,
        /// Mission file (default: the shipped config/missions/door.toml).
        #[arg(long, value_name = "FILE")]
        mission: Option<PathBuf>,
        /// Sim scenario file (default: the shipped sim/scenarios/door.toml).
        #[arg(long, value_name = "FILE")]
        scenario: Option<PathBuf>,
        /// Skip the mode comparisons (Figs. 4-7).
        #[arg(long)]
        no_comparisons: bool,
        /// Configuration (default: the shipped config/moca-sim.toml).
        #[arg(long, value_name = "FILE")]
        config: Option<PathBuf>,
    },
}

/// Print a clap error as one line (help and version are printed as they are).
fn one_line(e: clap::Error) -> ExitCode {
    use clap::error::ErrorKind;
    if matches!(
        e.kind(),
        ErrorKind::DisplayHelp
            | ErrorKind::DisplayVersion
            | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    ) {
        let _ = e.print();
        return ExitCode::SUCCESS;
    }
    let text = e.to_string();
    let mut parts = Vec::new();
    for line in text.lines() {
        let l = line.trim();
        if l.starts_with("Usage:") || l.starts_with("For more information") {
            break;
        }
        if !l.is_empty() {
            parts.push(l.to_string());
        }
    }
    eprintln!("{}", parts.join(" "));
    ExitCode::from(2)
}

#[cfg(feature = "tools")]
fn demo_door(
    out: PathBuf,
    mission: Option<PathBuf>,
    scenario: Option<PathBuf>,
    no_comparisons: bool,
    config: Option<PathBuf>,
) -> ExitCode {
    let mut opts = moca_tools::demo::DemoOptions::door(out);
    if let Some(c) = config {
        match Config::load(&c) {
            Ok(cfg) => opts.config = cfg,
            Err(e) => {
                let msg = e.to_string().lines().collect::<Vec<_>>().join("; ");
                eprintln!("error: --config: {msg}");
                return ExitCode::from(2);
            }
        }
    }
    opts.progress = true;
    opts.comparisons = !no_comparisons;
    if let Some(m) = mission {
        match std::fs::read_to_string(&m) {
            Ok(t) => opts.mission_toml = t,
            Err(e) => {
                eprintln!("error: --mission {}: {e}", m.display());
                return ExitCode::from(2);
            }
        }
    }
    if let Some(s) = scenario {
        match moca_scenario::Scenario::from_file(&s) {
            Ok(sc) => opts.scenario = sc,
            Err(e) => {
                eprintln!("error: --scenario: {e}");
                return ExitCode::from(2);
            }
        }
    }
    let wall = std::time::Instant::now();
    match moca_tools::demo::run_door(&opts) {
        Ok(r) => {
            let wall_s = wall.elapsed().as_secs_f64();
            print!("{}", r.summary.text());
            if let Some(c) = &r.comparisons {
                // The figures in full are in comparisons.json.
                print!("{}", c.claims_text());
            }
            println!(
                "wall time {wall_s:.2} s for {:.1} s simulated, all runs and files included ({:.0}x real time)",
                r.simulated_s,
                r.simulated_s / wall_s.max(1e-9)
            );
            println!("wrote {} files to {}", r.files.len(), opts.out.display());
            if r.summary.faults.is_empty() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(e) => {
            eprintln!("error: moca demo door: {e}");
            ExitCode::from(2)
        }
    }
}

#[cfg(feature = "tools")]
fn plot_cmd(log: PathBuf, out: PathBuf, channel: String) -> ExitCode {
    match moca_tools::plot_log::plot_log(&log, &out, &channel) {
        Ok(r) => {
            print!("{}", r.text());
            ExitCode::SUCCESS
        }
        Err(e @ moca_tools::plot_log::PlotLogError::NoSamples { .. }) => {
            eprintln!("error: moca plot: {e}");
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("error: moca plot: {e}");
            ExitCode::from(2)
        }
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => return one_line(e),
    };
    match cli.command {
        Command::Check {
            config,
            no_interfaces,
        } => {
            let r = check(
                &config,
                CheckOptions {
                    interfaces: !no_interfaces,
                },
            );
            for n in &r.notes {
                println!("ok: {n}");
            }
            for w in &r.warnings {
                eprintln!("warning: {w}");
            }
            for p in &r.problems {
                eprintln!("{p}");
            }
            if r.ok() {
                println!("moca check: {} is valid", config.display());
                ExitCode::SUCCESS
            } else {
                eprintln!(
                    "moca check: {} problem{} in {}",
                    r.problems.len(),
                    if r.problems.len() == 1 { "" } else { "s" },
                    config.display()
                );
                ExitCode::from(1)
            }
        }
        #[cfg(feature = "tools")]
        Command::Inspect {
            config,
            q,
            dq,
            mode,
            target,
            tau0,
        } => {
            let cfg = match &config {
                Some(p) => match Config::load(p) {
                    Ok(c) => c,
                    Err(e) => {
                        let msg = e.to_string().lines().collect::<Vec<_>>().join("; ");
                        eprintln!("error: --config: {msg}");
                        return ExitCode::from(2);
                    }
                },
                None => Config::default(),
            };
            let model = match cfg.load_model() {
                Ok(m) => m,
                Err(e) => {
                    eprintln!("error: model: {e}");
                    return ExitCode::from(2);
                }
            };
            let args = InspectArgs {
                q,
                dq: dq.unwrap_or([0.0; 10]),
                mode,
                target,
                tau0,
            };
            match inspect(&cfg, &model, &args) {
                Ok(v) => {
                    println!("{v}");
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(2)
                }
            }
        }
        #[cfg(feature = "tools")]
        Command::Plot { log, out, channel } => plot_cmd(log, out, channel),
        #[cfg(feature = "tools")]
        Command::Demo {
            demo:
                DemoCommand::Door {
                    out,
                    mission,
                    scenario,
                    no_comparisons,
                    config,
                },
        } => demo_door(out, mission, scenario, no_comparisons, config),
        Command::Drives {
            drives:
                DrivesCommand::Probe {
                    config,
                    jog,
                    node,
                    jog_speed,
                    jog_seconds,
                    yes_i_am_clear_of_the_wheels,
                },
        } => {
            use moca_runtime::probe::{JogOptions, ProbeArgs};
            let jog = node.filter(|_| jog).map(|n| JogOptions {
                node: n,
                speed_rad_s: jog_speed,
                seconds: jog_seconds,
            });
            ExitCode::from(moca_runtime::probe::run(&ProbeArgs {
                config,
                jog,
                yes_clear_of_wheels: yes_i_am_clear_of_the_wheels,
            }))
        }
        Command::Run {
            config,
            exit_after_mission,
            no_base,
            no_mission,
            status_timeout_ms,
            inject_panic_after_s,
        } => ExitCode::from(moca_runtime::run::app::run(
            &moca_runtime::run::app::RunArgs {
                config,
                exit_after_mission,
                no_base,
                no_mission,
                status_timeout_ms,
                inject_panic_after_s,
            },
        )),
    }
}
