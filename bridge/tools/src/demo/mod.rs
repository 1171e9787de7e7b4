//! `moca demo door`: the door mission in-process against the sim's world (no
//! CAN, no LCM, no root), at 1 kHz simulated time as fast as the CPU allows.
//!
//! The loop is the robot's: [`moca_core::tick::Core::tick`] reads the fake arm's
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
//!   the door-opening phase run in `mode` (mlm, clm) with large interaction forces (the
//!   door stuck in its catch, FIG7_CATCH x its holding torque, and FIG7_DOOR_LOAD x its
//!   damping and spring), in the paper's configuration (FIG7_EXTERNAL_WRENCH_GAIN: the hand's
//!   wrench not fed to the base), the minimum over the phase after its transition of the
//!   same two indices; `fig7_drop_manipulability[mode]`, `fig7_drop_joint_limit_index[mode]`:
//!   claim 5 as the paper reads it, the value where the transition ends minus that minimum
//!   (ticks the controller ran only); `fig7_max_handle_force_n[mode]`: the largest force at
//!   the handle over the same window.

mod metrics;
mod run;

pub use metrics::{
    fig7_drop_holds, fig7_experiment, high_pass_rms, joint_ranges, path_length, Claim, Comparisons,
    Summary, FIG7_CATCH, FIG7_DOOR_LOAD, FIG7_EXTERNAL_WRENCH_GAIN,
};
pub use run::{arm_state, run_mission, MissionVariant, PhaseRecord, Run, RunOptions, Sample};

use std::path::{Path, PathBuf};

use crate::plot::{self, Band, Figure, FigureSeries, PlotStats, Series};
use moca_config::Config;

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
    #[error(transparent)]
    Io(#[from] plot::WriteError),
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
    pub scenario: moca_scenario::Scenario,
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
            mission_toml: moca_config::mission::DOOR_MISSION.to_string(),
            scenario: moca_scenario::Scenario::door(),
            progress: false,
            comparisons: true,
            plots: true,
        }
    }
}

/// The configuration the demo runs with: `config/moca-sim.toml` (built in) with
/// the shipped URDF.
pub fn demo_config() -> Config {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    Config::from_toml_str(
        include_str!("../../../../config/moca-sim.toml"),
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

/// Run the door demo (see the module documentation).
pub fn run_door(opts: &DemoOptions) -> Result<DemoReport, DemoError> {
    plot::create_dir(&opts.out)?;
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
    plot::write_file(&csv, &metrics::fig3_csv(&nominal), &mut files)?;
    if opts.plots {
        let p = out.join("fig3.png");
        let stats = plot_fig3(&nominal, &p)?;
        files.push(p.clone());
        plots.push((p, stats));
    }
    plot::write_file(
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
        plot::write_file(
            &out.join("comparisons.json"),
            &serde_json::to_string_pretty(&c.to_json()).unwrap_or_default(),
            &mut files,
        )?;
        for (name, text) in metrics::comparison_csvs(&c, &runs, &nominal) {
            plot::write_file(&out.join(name), &text, &mut files)?;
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

/// The shaded bands of a run's phases (`name (mode)`, coloured by mode).
pub fn phase_bands(phases: &[PhaseRecord]) -> Vec<Band> {
    phases
        .iter()
        .map(|p| Band {
            start: p.start_s,
            end: p.end_s,
            label: format!("{} ({})", p.name, p.mode),
            // Colour of the mode: its index in Table II.
            color: p.mode.index(),
        })
        .collect()
}

fn series(name: &str, run: &Run, f: impl Fn(&Sample) -> f64) -> Series {
    Series {
        name: name.to_string(),
        points: run.samples.iter().map(|s| (s.t, f(s))).collect(),
    }
}

/// Fig. 3's series: EE position in the world and robot frames, base pose
/// (every sample), the phases' mode bands.
pub fn fig3_series(run: &Run) -> FigureSeries {
    type Pick = fn(&Sample) -> [f64; 3];
    let panels: [(Pick, [&str; 3]); 3] = [
        (|s| s.ee_world, ["x", "y", "z"]),
        (|s| s.ee_robot, ["x", "y", "z"]),
        (|s| s.base, ["x", "y", "yaw"]),
    ];
    let mut f = FigureSeries::new(
        Figure::Fig3,
        panels
            .iter()
            .map(|(pick, names)| {
                (0..3)
                    .map(|a| series(names[a], run, |s| pick(s)[a]))
                    .collect()
            })
            .collect(),
    );
    f.bands = phase_bands(&run.phases);
    f
}

/// Fig. 3 ([`fig3_series`]) drawn into `path`.
pub fn plot_fig3(run: &Run, path: &Path) -> Result<PlotStats, DemoError> {
    Ok(fig3_series(run).draw(path)?)
}

/// Figs. 4-7's series from the comparison runs.
fn comparison_figures(c: &Comparisons, runs: &[(String, Run)], nominal: &Run) -> Vec<FigureSeries> {
    let mut figs = vec![
        // Fig. 4: joint ranges per joint, one line per mode.
        FigureSeries::new(
            Figure::Fig4,
            vec![c
                .fig4_joint_range_rad
                .iter()
                .map(|(m, r)| plot::joint_range_series(m.as_str(), r))
                .collect()],
        ),
        // Fig. 5: high-passed tracking error norm over the reach phase.
        FigureSeries::new(Figure::Fig5, vec![metrics::fig5_series(runs, nominal)]),
    ];
    // Figs. 6 and 7: indices over the door-opening phase.
    for fig in [Figure::Fig6, Figure::Fig7] {
        let mut f = FigureSeries::empty(fig);
        for &m in fig.compared_modes() {
            if let Some(r) = metrics::index_run(fig, runs, nominal, m) {
                let (a, b) = metrics::open_series(r);
                f.push([a, b].map(|points| Series {
                    name: m.name().into(),
                    points,
                }));
            }
        }
        figs.push(f);
    }
    figs
}

fn plot_comparisons(
    c: &Comparisons,
    runs: &[(String, Run)],
    nominal: &Run,
    out: &Path,
) -> Result<Vec<(PathBuf, PlotStats)>, DemoError> {
    comparison_figures(c, runs, nominal)
        .iter()
        .map(|f| {
            let p = out.join(f.figure.png());
            let st = f.draw(&p)?;
            Ok((p, st))
        })
        .collect()
}
