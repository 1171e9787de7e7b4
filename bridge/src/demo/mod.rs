//! `moca demo door`: the door mission in-process against the sim's world (no
//! CAN, no LCM, no root), at 1 kHz simulated time as fast as the CPU allows.
//!
//! The loop is the robot's: [`crate::core::Core::tick`] reads the fake arm's
//! status every tick and the wheel velocities every `can.base_divider`-th tick
//! (as the CAN cycle delivers them); its wheel targets reach the drives on those
//! ticks only and are held in between; the world then advances 1 ms (wheel lag,
//! noise and slip as the scenario says). The gripper command grasps the handle.
//!
//! [`run_door`] runs the shipped mission, then re-runs phases in the other modes
//! with the same seed for the comparisons of Figs. 4-7, and writes
//! `summary.json`, `comparisons.json`, the plots (PNG) and their series (CSV).
//!
//! # How each figure is computed
//!
//! All positions are the sim's ground truth; the indices are the controller's
//! (computed from the measured arm state, which the sim reports exactly).
//! - `max_tracking_error_m[phase]`: max over the phase's ticks of
//!   |p_ee - p_target| (m), p_target the mission's target of that tick.
//! - `base_travel_m[phase]`: path length of the base's (x, y), sampled every
//!   100 ms (the wheel ripple's 1 ms random walk is not travel).
//! - `limit_hits`: ticks on which the controller clipped a torque, torque rate,
//!   base velocity or base acceleration, plus the sim's joint-position, joint
//!   velocity, torque and torque-rate violations.
//! - `fig4_joint_range_rad[mode]`: for the locomotion phase run in `mode`
//!   (locomotion, clm, mlm), max(q_i) - min(q_i) over the phase for each of the
//!   7 arm joints.
//! - `fig5_tracking_noise_m[mode]`: for the reach (manipulation) phase run in
//!   `mode` (manipulation, clm, mlm), the tracking error e(t) = p_ee - p_target
//!   over the phase's motion (after its transition) is high-passed per axis by
//!   subtracting its centred 0.5 s moving average; the figure is the RMS of
//!   |residual| (m).
//! - `fig6_mean_manipulability[mode]`, `fig6_mean_joint_limit_index[mode]`:
//!   for the door-opening phase run in `mode` (mlm, manipulation), the mean over
//!   the phase of sigma_min/sigma_max (eq. 33's Manip) and of omega(q_r) (34).
//! - `fig7_min_manipulability[mode]`, `fig7_min_joint_limit_index[mode]`: for
//!   the door-opening phase (the handle grasped, the door's spring, damping and
//!   inertia loading the hand) run in `mode` (mlm, clm), the minimum over the
//!   phase of the same two indices.

mod metrics;
mod run;

pub use metrics::{high_pass_rms, joint_ranges, path_length, Comparisons, PhaseRecord, Summary};
pub use run::{run_mission, MissionVariant, Run, RunOptions, Sample};

use std::path::{Path, PathBuf};

use crate::config::{Config, ModeName};
use crate::plot::{self, Band, Panel, PlotStats, Series};

/// Why the demo could not run or write its results.
#[derive(Debug, thiserror::Error)]
pub enum DemoError {
    #[error("configuration: {0}")]
    Config(String),
    #[error("model: {0}")]
    Model(String),
    #[error("scenario: {0}")]
    Scenario(String),
    #[error("mission: {0}")]
    Mission(String),
    #[error("core: {0}")]
    Core(String),
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("plot: {0}")]
    Plot(#[from] plot::PlotError),
}

/// What the demo is asked to do.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Output directory (created).
    pub out: PathBuf,
    /// The configuration (defaults: the paper's parameters, the shipped mission).
    pub config: Config,
    /// Mission text (default: the shipped `config/missions/door.toml`).
    pub mission_toml: String,
    /// Scenario (default: the shipped `sim/scenarios/door.toml`).
    pub scenario: sim::scenario::Scenario,
    /// One line per phase on stderr.
    pub progress: bool,
    /// Re-run phases in the other modes and write comparisons.json and Figs. 4-7.
    pub comparisons: bool,
    /// Write PNG plots (the CSV files are always written).
    pub plots: bool,
}

impl DemoOptions {
    /// The shipped door mission and scenario, writing into `out`.
    pub fn door(out: impl Into<PathBuf>) -> Self {
        DemoOptions {
            out: out.into(),
            config: crate::demo::demo_config(),
            mission_toml: crate::mission::DOOR_MISSION.to_string(),
            scenario: sim::scenario::Scenario::door(),
            progress: false,
            comparisons: true,
            plots: true,
        }
    }
}

/// The configuration the demo runs with: `config/moca-sim.toml` (built in) with
/// the shipped URDF.
pub fn demo_config() -> Config {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
    Config::from_toml_str(
        include_str!("../../../config/moca-sim.toml"),
        &dir.join("moca-sim.toml"),
        &dir,
    )
    .unwrap_or_default()
}

/// What the demo produced.
#[derive(Debug, Clone)]
pub struct DemoReport {
    pub summary: Summary,
    pub comparisons: Option<Comparisons>,
    /// Files written.
    pub files: Vec<PathBuf>,
    /// Per plot file, the samples drawn per series.
    pub plots: Vec<(PathBuf, PlotStats)>,
    /// The nominal run.
    pub run: Run,
    /// Simulated seconds of all runs (nominal + comparisons).
    pub simulated_s: f64,
}

fn write(path: &Path, text: &str, files: &mut Vec<PathBuf>) -> Result<(), DemoError> {
    std::fs::write(path, text).map_err(|source| DemoError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    files.push(path.to_path_buf());
    Ok(())
}

/// Run the door demo (see the module documentation).
pub fn run_door(opts: &DemoOptions) -> Result<DemoReport, DemoError> {
    std::fs::create_dir_all(&opts.out).map_err(|source| DemoError::Io {
        path: opts.out.clone(),
        source,
    })?;
    let model = opts
        .config
        .load_model()
        .map_err(|e| DemoError::Model(e.to_string()))?;
    let ro = RunOptions {
        progress: opts.progress,
        ..RunOptions::default()
    };
    let nominal = run_mission(
        &opts.config,
        &model,
        &opts.scenario,
        &MissionVariant::new(&opts.mission_toml),
        &ro,
    )?;
    let summary = Summary::of(&nominal);
    let mut simulated_s = nominal.end_s();
    let mut files = Vec::new();
    let mut plots = Vec::new();
    let out = &opts.out;

    // Fig. 3: the nominal run.
    let csv = out.join("fig3.csv");
    write(&csv, &metrics::fig3_csv(&nominal), &mut files)?;
    if opts.plots {
        let p = out.join("fig3.png");
        let stats = plot_fig3(&nominal, &p)?;
        files.push(p.clone());
        plots.push((p, stats));
    }
    write(
        &out.join("summary.json"),
        &serde_json::to_string_pretty(&summary.to_json()).unwrap_or_default(),
        &mut files,
    )?;

    let comparisons = if opts.comparisons {
        let quiet = RunOptions {
            progress: false,
            ..RunOptions::default()
        };
        let (c, runs) = metrics::compare(
            &opts.config,
            &model,
            &opts.scenario,
            &opts.mission_toml,
            &nominal,
            &quiet,
        )?;
        simulated_s += runs.iter().map(|r| r.1.end_s()).sum::<f64>();
        write(
            &out.join("comparisons.json"),
            &serde_json::to_string_pretty(&c.to_json()).unwrap_or_default(),
            &mut files,
        )?;
        for (name, text) in metrics::comparison_csvs(&c, &runs, &nominal) {
            write(&out.join(name), &text, &mut files)?;
        }
        if opts.plots {
            for (p, stats) in plot_comparisons(&c, &runs, &nominal, out)? {
                files.push(p.clone());
                plots.push((p, stats));
            }
        }
        Some(c)
    } else {
        None
    };
    Ok(DemoReport {
        summary,
        comparisons,
        files,
        plots,
        run: nominal,
        simulated_s,
    })
}

/// Colour index of a mode in plots (bands and series).
pub fn mode_index(m: ModeName) -> usize {
    match m {
        ModeName::Clm => 0,
        ModeName::Locomotion => 1,
        ModeName::Manipulation => 2,
        ModeName::Mlm => 3,
    }
}

fn bands(run: &Run) -> Vec<Band> {
    run.phases
        .iter()
        .map(|p| Band {
            start: p.start_s,
            end: p.end_s,
            label: format!("{} ({})", p.name, p.mode),
            color: mode_index(p.mode),
        })
        .collect()
}

fn series(name: &str, run: &Run, f: impl Fn(&Sample) -> f64) -> Series {
    Series {
        name: name.to_string(),
        points: run.samples.iter().map(|s| (s.t, f(s))).collect(),
    }
}

/// Fig. 3: EE position in the world and robot frames, base pose, mode bands.
pub fn plot_fig3(run: &Run, path: &Path) -> Result<PlotStats, DemoError> {
    let b = bands(run);
    let panels = vec![
        Panel {
            title: "end effector, world frame".into(),
            y_label: "m".into(),
            series: vec![
                series("x", run, |s| s.ee_world[0]),
                series("y", run, |s| s.ee_world[1]),
                series("z", run, |s| s.ee_world[2]),
            ],
            bands: b.clone(),
        },
        Panel {
            title: "end effector, robot frame".into(),
            y_label: "m".into(),
            series: vec![
                series("x", run, |s| s.ee_robot[0]),
                series("y", run, |s| s.ee_robot[1]),
                series("z", run, |s| s.ee_robot[2]),
            ],
            bands: b.clone(),
        },
        Panel {
            title: "base pose, world frame".into(),
            y_label: "m, rad".into(),
            series: vec![
                series("x", run, |s| s.base[0]),
                series("y", run, |s| s.base[1]),
                series("yaw", run, |s| s.base[2]),
            ],
            bands: b,
        },
    ];
    Ok(plot::line_chart(
        path,
        "Fig. 3: door opening (Locomotion -> Manipulation -> MLM)",
        "time (s)",
        &panels,
        (1200, 1100),
    )?)
}

fn plot_comparisons(
    c: &Comparisons,
    runs: &[(String, Run)],
    nominal: &Run,
    out: &Path,
) -> Result<Vec<(PathBuf, PlotStats)>, DemoError> {
    let mut res = Vec::new();
    // Fig. 4: joint ranges per joint, one line per mode.
    let p = out.join("fig4.png");
    let s: Vec<Series> = c
        .fig4_joint_range_rad
        .iter()
        .map(|(m, r)| Series {
            name: m.clone(),
            points: r
                .iter()
                .enumerate()
                .map(|(i, v)| ((i + 1) as f64, *v))
                .collect(),
        })
        .collect();
    let st = plot::line_chart(
        &p,
        "Fig. 4: arm joint ranges in the locomotion phase",
        "joint",
        &[Panel {
            title: "range max(q) - min(q)".into(),
            y_label: "rad".into(),
            series: s,
            bands: vec![],
        }],
        (900, 600),
    )?;
    res.push((p, st));

    // Fig. 5: high-passed tracking error norm over the reach phase.
    let p = out.join("fig5.png");
    let s: Vec<Series> = metrics::fig5_series(runs, nominal)
        .into_iter()
        .map(|(m, pts)| Series {
            name: m,
            points: pts,
        })
        .collect();
    let st = plot::line_chart(
        &p,
        "Fig. 5: end-effector tracking error (high-passed) in the manipulation phase",
        "time in phase (s)",
        &[Panel {
            title: "|e - moving average(e, 0.5 s)|".into(),
            y_label: "m".into(),
            series: s,
            bands: vec![],
        }],
        (900, 600),
    )?;
    res.push((p, st));

    // Figs. 6 and 7: indices over the door-opening phase.
    for (fig, modes) in [
        ("fig6", [ModeName::Mlm, ModeName::Manipulation]),
        ("fig7", [ModeName::Mlm, ModeName::Clm]),
    ] {
        let p = out.join(format!("{fig}.png"));
        let mut manip = Vec::new();
        let mut omega = Vec::new();
        for m in modes {
            let r = if fig == "fig7" {
                metrics::heavy_run(runs, nominal, m)
            } else {
                metrics::open_run(runs, nominal, m)
            };
            if let Some(r) = r {
                let (a, b) = metrics::open_series(r);
                manip.push(Series {
                    name: m.as_str().into(),
                    points: a,
                });
                omega.push(Series {
                    name: m.as_str().into(),
                    points: b,
                });
            }
        }
        let title = if fig == "fig6" {
            "Fig. 6: indices during door opening, MLM vs Manipulation"
        } else {
            "Fig. 7: indices under the interaction force, MLM vs CLM"
        };
        let st = plot::line_chart(
            &p,
            title,
            "time in phase (s)",
            &[
                Panel {
                    title: "manipulability sigma_min / sigma_max".into(),
                    y_label: "-".into(),
                    series: manip,
                    bands: vec![],
                },
                Panel {
                    title: "joint-limit index omega(q_r)".into(),
                    y_label: "-".into(),
                    series: omega,
                    bands: vec![],
                },
            ],
            (900, 800),
        )?;
        res.push((p, st));
    }
    Ok(res)
}
