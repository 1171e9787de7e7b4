//! `moca plot LOGFILE --out DIR`: the plots of `moca demo` from a recorded LCM
//! event log (`lcm-logger`), for runs on the robot or against the sim.
//!
//! The log is read with [`crate::lcmlog`] (resynchronising over corrupt
//! bytes; a truncated last event, as when the logger is killed, ends the log
//! without failing). Every event on the status channel (default
//! `MOCA_STATUS`) is decoded as `moca.wholebody_status`; events that do not
//! decode (wrong type, short, non-finite values) are counted as malformed with
//! their reason and skipped.
//!
//! # Runs
//! Time is the logger's receive time of each event (the log's timestamp):
//! one clock for the whole log, whatever clock the publisher put into
//! `utime` (kept in `status.csv`). The samples (in log order) are split into
//! runs; a new run starts at a sample received more than [`RUN_GAP_US`] after
//! the previous one with the phase IDLE or LOCOMOTION (a stall in a later phase
//! is not a new run), or more than that before it (concatenated logs; smaller
//! steps back are clock jitter, as inside user-mode-linux), or whose mission phase
//! goes back to IDLE or LOCOMOTION after REACH_GRASP, DOOR_OPENING or DONE
//! (the next mission started). Time in a run is seconds since its first
//! sample. The phases of a run are its
//! stretches of constant `phase`; a phase's mode is the `mode_to` of its last
//! sample (the mode the phase ran in, or was changing into).
//!
//! # Files
//! Per run (in DIR for one run, in `DIR/runK/` for several): `fig3.png`
//! ([`crate::demo::fig3_series`]: end effector in the world and robot frames,
//! base pose, phase bands), `mode.png` (mode, transition target, blend),
//! `indices.png` (manipulability, joint-limit index), `joints.png` (q1..q7),
//! `wheels.png` (targets, actuals), `timing.png` (period, compute time, late
//! ticks), `status.csv` (every sample) and `summary.json`
//! ([`crate::demo::Summary`]). The robot frame is the base's: EE minus base
//! position, rotated by -yaw; z unchanged.
//!
//! With several runs, the comparisons of Figs. 4-7 between runs whose phase
//! ran in different modes (the first run per mode is used), each drawn only
//! when the log has the modes it compares: Fig. 4 joint ranges in the
//! LOCOMOTION phase (at least two modes), Fig. 5 high-passed tracking error in
//! REACH_GRASP after the transition (at least two modes; on the arm's clock,
//! `robot_utime`, where every sample has it), Fig. 6 door opening
//! MLM vs Manipulation, Fig. 7 door opening MLM vs CLM; `comparisons.json` and
//! a CSV per figure. `plot_stats.json` lists, per PNG, the samples given and
//! drawn per series (so tests check the plots are not empty without looking).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use protocol::lcm::WholebodyStatus;
use serde_json::{json, Value};

use crate::demo::{self, Comparisons, PhaseRecord, Run, Sample, Summary};
use crate::lcmlog::LogReader;
use crate::plot::{self, Figure, FigureSeries, Panel, PlotStats, Series};
use moca_config::Mode;

/// The status channel.
pub const DEFAULT_CHANNEL: &str = "MOCA_STATUS";
/// A gap in receive time longer than this starts a new run, µs.
pub const RUN_GAP_US: i64 = 1_000_000;
/// Window of Fig. 5's moving average, s (as `moca demo`).
pub const FIG5_WINDOW_S: f64 = 0.5;

/// Why `moca plot` could not produce its files.
#[derive(Debug, thiserror::Error)]
pub enum PlotLogError {
    #[error("cannot read {path}: {source}")]
    Open {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: no decodable {channel} sample ({events} events, {malformed} malformed)")]
    NoSamples {
        path: PathBuf,
        channel: String,
        events: u64,
        malformed: u64,
    },
    #[error(transparent)]
    Io(#[from] plot::WriteError),
    #[error("plot: {0}")]
    Plot(#[from] plot::PlotError),
}

/// A status sample and the time the logger received it.
#[derive(Debug, Clone, PartialEq)]
pub struct Logged {
    /// The event's timestamp, µs since the Unix epoch.
    pub t_us: i64,
    pub status: WholebodyStatus,
}

impl std::ops::Deref for Logged {
    type Target = WholebodyStatus;
    fn deref(&self) -> &WholebodyStatus {
        &self.status
    }
}

/// The status samples of a log.
#[derive(Debug, Clone, Default)]
pub struct StatusLog {
    /// Events read.
    pub events: u64,
    /// Events on the status channel that did not decode, by reason.
    pub malformed: BTreeMap<String, u64>,
    /// Events per other channel.
    pub other_channels: BTreeMap<String, u64>,
    /// Corrupt bytes skipped.
    pub skipped_bytes: u64,
    /// The error that ended the log early (e.g. a truncated last event).
    pub log_error: Option<String>,
    /// Decoded samples, split into runs (see the module documentation).
    pub runs: Vec<Vec<Logged>>,
}

impl StatusLog {
    /// Malformed status events.
    pub fn malformed_count(&self) -> u64 {
        self.malformed.values().sum()
    }

    /// Decoded status samples.
    pub fn sample_count(&self) -> usize {
        self.runs.iter().map(Vec::len).sum()
    }
}

/// Read the status samples on `channel` from the log at `path`.
pub fn read_status_log(path: &Path, channel: &str) -> Result<StatusLog, PlotLogError> {
    let reader = LogReader::open(path).map_err(|e| PlotLogError::Open {
        path: path.to_path_buf(),
        source: match e {
            crate::lcmlog::LogError::Io(io) => io,
            other => std::io::Error::other(other.to_string()),
        },
    })?;
    let mut reader = reader.resync(true);
    let mut log = StatusLog::default();
    let mut samples = Vec::new();
    for ev in reader.by_ref() {
        let ev = match ev {
            Ok(ev) => ev,
            Err(e) => {
                log.log_error = Some(e.to_string());
                break;
            }
        };
        log.events += 1;
        if ev.channel != channel {
            *log.other_channels.entry(ev.channel).or_default() += 1;
            continue;
        }
        match WholebodyStatus::decode(&ev.data) {
            Ok(status) => samples.push(Logged {
                t_us: ev.timestamp_us,
                status,
            }),
            Err(e) => {
                // Grouped by the error's kind (its variant name).
                let d = format!("{e:?}");
                let kind = d.split([' ', '{', '(']).next().unwrap_or("").to_string();
                *log.malformed.entry(kind).or_default() += 1
            }
        }
    }
    log.skipped_bytes = reader.skipped_bytes();
    log.runs = split_runs(samples);
    Ok(log)
}

/// Split samples into runs (see the module documentation).
pub fn split_runs(samples: Vec<Logged>) -> Vec<Vec<Logged>> {
    let mut runs: Vec<Vec<Logged>> = Vec::new();
    for s in samples {
        let new = match runs.last().and_then(|r| r.last()) {
            None => true,
            Some(p) => {
                let later = matches!(
                    p.phase,
                    WholebodyStatus::PHASE_REACH_GRASP
                        | WholebodyStatus::PHASE_DOOR_OPENING
                        | WholebodyStatus::PHASE_DONE
                );
                let early = matches!(
                    s.phase,
                    WholebodyStatus::PHASE_IDLE | WholebodyStatus::PHASE_LOCOMOTION
                );
                // Receive time steps back by up to ~0.5 s inside user-mode-linux (its guest
                // clock is not monotonic): only a step back beyond RUN_GAP_US splits. A gap
                // splits where the next sample could start a mission (IDLE or LOCOMOTION): a
                // stall of the publisher in the middle of a later phase does not.
                p.t_us - s.t_us > RUN_GAP_US
                    || (s.t_us - p.t_us > RUN_GAP_US && early)
                    || (later && early)
            }
        };
        if new {
            runs.push(Vec::new());
        }
        if let Some(r) = runs.last_mut() {
            r.push(s);
        }
    }
    runs
}

/// The mode constant as a [`Mode`] (unknown values: CLM, the default mode).
pub fn mode_name(m: i8) -> Mode {
    Mode::from_code(m).unwrap_or_default()
}

/// The phase constant's name.
pub fn phase_name(p: i8) -> String {
    match p {
        WholebodyStatus::PHASE_IDLE => "idle".into(),
        WholebodyStatus::PHASE_LOCOMOTION => "locomotion".into(),
        WholebodyStatus::PHASE_REACH_GRASP => "reach_grasp".into(),
        WholebodyStatus::PHASE_DOOR_OPENING => "door_opening".into(),
        WholebodyStatus::PHASE_DONE => "done".into(),
        WholebodyStatus::PHASE_MANUAL => "manual".into(),
        other => format!("phase{other}"),
    }
}

/// EE position in the robot frame: rotate (ee - base) by -yaw about z.
pub fn ee_robot(s: &WholebodyStatus) -> [f64; 3] {
    let (dx, dy) = (
        s.ee_position[0] - s.base_pose[0],
        s.ee_position[1] - s.base_pose[1],
    );
    let (sy, cy) = s.base_pose[2].sin_cos();
    [cy * dx + sy * dy, -sy * dx + cy * dy, s.ee_position[2]]
}

fn t_of(s: &Logged, t0: i64) -> f64 {
    (s.t_us - t0) as f64 * 1e-6
}

/// A run of log samples as the demo's [`Run`] (for its figures); `phase` of
/// each sample is the index of its phase record. Door angle and contact force
/// are not in the status: NaN.
pub fn to_demo_run(samples: &[Logged]) -> Run {
    let t0 = samples.first().map_or(0, |s| s.t_us);
    let mut phases: Vec<PhaseRecord> = Vec::new();
    let mut out = Vec::with_capacity(samples.len());
    let mut last_phase = None;
    let mut limit_hits = 0;
    for s in samples {
        let t = t_of(s, t0);
        if last_phase != Some(s.phase) {
            phases.push(PhaseRecord {
                name: phase_name(s.phase),
                mode: mode_name(s.mode_to),
                start_s: t,
                end_s: t,
            });
            last_phase = Some(s.phase);
        }
        if let Some(p) = phases.last_mut() {
            p.end_s = t;
            p.mode = mode_name(s.mode_to);
        }
        if s.limit_flags != 0 {
            limit_hits += 1;
        }
        out.push(Sample {
            t,
            phase: phases.len() - 1,
            ee_world: s.ee_position,
            ee_robot: ee_robot(s),
            target: s.ee_target_position,
            base: s.base_pose,
            odometry: s.base_pose,
            q: std::array::from_fn(|i| s.q[3 + i]),
            manipulability: s.manipulability,
            joint_limit_index: s.joint_limit_index,
            door_angle: f64::NAN,
            contact_force: f64::NAN,
            blend: s.blend,
            limit_flags: s.limit_flags,
            controlled: s.run_state == WholebodyStatus::RUN_RUNNING && s.fault_flags == 0,
        });
    }
    let faults = samples
        .iter()
        .map(|s| s.fault_flags)
        .filter(|&f| f != 0)
        .fold(0, |a, f| a | f);
    Run {
        mission: String::new(),
        samples: out,
        phases,
        faults: if faults != 0 {
            vec![format!("fault_flags {faults:#x} seen in the status")]
        } else {
            Vec::new()
        },
        done: samples
            .last()
            .is_some_and(|s| s.phase == WholebodyStatus::PHASE_DONE),
        door_angle_deg: f64::NAN,
        limit_hits,
        ticks: samples.len() as u64,
    }
}

/// One PNG written: the samples given and drawn per series.
#[derive(Debug, Clone, PartialEq)]
pub struct PlotFile {
    pub path: PathBuf,
    pub stats: PlotStats,
    /// (panel, series name, points given), in the order of `stats.series`.
    pub given: Vec<(usize, String, usize)>,
}

/// One run found in the log.
#[derive(Debug, Clone)]
pub struct RunInfo {
    pub samples: usize,
    /// Receive time of its first sample, µs since the Unix epoch.
    pub start_us: i64,
    pub span_s: f64,
    pub phases: Vec<PhaseRecord>,
    /// Where its files went.
    pub dir: PathBuf,
}

/// What `moca plot` did.
#[derive(Debug, Clone)]
pub struct PlotLogReport {
    pub log: PathBuf,
    pub channel: String,
    pub events: u64,
    pub samples: usize,
    pub malformed: BTreeMap<String, u64>,
    pub other_channels: BTreeMap<String, u64>,
    pub skipped_bytes: u64,
    pub log_error: Option<String>,
    pub runs: Vec<RunInfo>,
    /// Comparison figures drawn (fig4 .. fig7).
    pub comparisons: Vec<String>,
    pub files: Vec<PathBuf>,
    pub plots: Vec<PlotFile>,
}

impl PlotLogReport {
    /// `plot_stats.json`.
    pub fn to_json(&self) -> Value {
        json!({
            "log": self.log.display().to_string(),
            "channel": self.channel,
            "events": self.events,
            "samples": self.samples,
            "malformed": self.malformed.values().sum::<u64>(),
            "malformed_reasons": self.malformed,
            "other_channels": self.other_channels,
            "skipped_bytes": self.skipped_bytes,
            "log_error": self.log_error,
            "runs": self.runs.iter().map(|r| json!({
                "samples": r.samples, "start_us": r.start_us, "span_s": r.span_s,
                "dir": r.dir.display().to_string(),
                "phases": r.phases.iter().map(|p| json!({
                    "name": p.name, "mode": p.mode.name(), "start_s": p.start_s, "end_s": p.end_s,
                })).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
            "comparisons": self.comparisons,
            "plots": self.plots.iter().map(|p| json!({
                "file": p.path.display().to_string(),
                "bands": p.stats.bands,
                "series": p.stats.series.iter().zip(&p.given).map(|(d, g)| json!({
                    "panel": d.0, "name": d.1, "drawn": d.2, "given": g.2,
                })).collect::<Vec<_>>(),
            })).collect::<Vec<_>>(),
        })
    }

    /// The summary for people.
    pub fn text(&self) -> String {
        let mut s = String::new();
        let malformed: u64 = self.malformed.values().sum();
        let _ = writeln!(
            s,
            "{}: {} events, {} {} samples, {} malformed, {} runs",
            self.log.display(),
            self.events,
            self.samples,
            self.channel,
            malformed,
            self.runs.len()
        );
        for (why, n) in &self.malformed {
            let _ = writeln!(s, "  malformed: {n} x {why}");
        }
        for (c, n) in &self.other_channels {
            let _ = writeln!(s, "  other channel {c}: {n} events");
        }
        if self.skipped_bytes > 0 {
            let _ = writeln!(s, "  skipped {} corrupt bytes", self.skipped_bytes);
        }
        if let Some(e) = &self.log_error {
            let _ = writeln!(s, "  log ends early: {e}");
        }
        for (k, r) in self.runs.iter().enumerate() {
            let phases: Vec<String> = r
                .phases
                .iter()
                .map(|p| {
                    format!(
                        "{} ({}) {:.3}-{:.3} s",
                        p.name,
                        p.mode.name(),
                        p.start_s,
                        p.end_s
                    )
                })
                .collect();
            let _ = writeln!(
                s,
                "run {}: {} samples over {:.3} s -> {}; phases: {}",
                k + 1,
                r.samples,
                r.span_s,
                r.dir.display(),
                phases.join(", ")
            );
        }
        if !self.comparisons.is_empty() {
            let _ = writeln!(s, "comparisons: {}", self.comparisons.join(", "));
        }
        for p in &self.plots {
            let series: Vec<String> = p
                .stats
                .series
                .iter()
                .map(|(panel, name, n)| format!("{panel}:{name}={n}"))
                .collect();
            let _ = writeln!(s, "{}: drawn {}", p.path.display(), series.join(" "));
        }
        let _ = writeln!(s, "wrote {} files", self.files.len());
        s
    }
}

fn ts(name: &str, s: &[Logged], f: impl Fn(&Logged) -> f64) -> Series {
    let t0 = s.first().map_or(0, |s| s.t_us);
    Series {
        name: name.to_string(),
        points: s.iter().map(|x| (t_of(x, t0), f(x))).collect(),
    }
}

struct Sink<'a> {
    files: &'a mut Vec<PathBuf>,
    plots: &'a mut Vec<PlotFile>,
}

impl Sink<'_> {
    fn chart(
        &mut self,
        path: PathBuf,
        title: &str,
        x_label: &str,
        panels: Vec<Panel>,
        size: (u32, u32),
    ) -> Result<(), PlotLogError> {
        let stats = plot::line_chart(&path, title, x_label, &panels, size)?;
        let given = plot::given(panels.iter().map(|p| p.series.as_slice()));
        self.push(path, stats, given);
        Ok(())
    }

    /// One of the paper's figures, drawn into `dir`.
    fn figure(&mut self, dir: &Path, f: &FigureSeries) -> Result<(), PlotLogError> {
        let path = dir.join(f.figure.png());
        let stats = f.draw(&path)?;
        self.push(path, stats, f.given());
        Ok(())
    }

    /// A comparison figure: its CSV and PNG into `out`, its name into `drawn`.
    fn comparison(
        &mut self,
        out: &Path,
        f: &FigureSeries,
        csv: &str,
        drawn: &mut Vec<String>,
    ) -> Result<(), PlotLogError> {
        let name = f.figure.name();
        plot::write_file(&out.join(format!("{name}.csv")), csv, self.files)?;
        self.figure(out, f)?;
        drawn.push(name.into());
        Ok(())
    }

    fn push(&mut self, path: PathBuf, stats: PlotStats, given: Vec<(usize, String, usize)>) {
        self.files.push(path.clone());
        self.plots.push(PlotFile { path, stats, given });
    }
}

/// `status.csv`: every sample of a run.
pub fn status_csv(samples: &[Logged]) -> String {
    let mut s = String::from(
        "t_s,utime,phase,mode,mode_from,mode_to,blend,ee_x,ee_y,ee_z,ee_robot_x,ee_robot_y,ee_robot_z,\
         target_x,target_y,target_z,base_x,base_y,base_yaw,q1,q2,q3,q4,q5,q6,q7,manipulability,\
         joint_limit_index,wheel_target_fl,wheel_target_fr,wheel_target_rl,wheel_target_rr,\
         wheel_actual_fl,wheel_actual_fr,wheel_actual_rl,wheel_actual_rr,period_us,compute_us,\
         late_ticks,run_state,fault_flags,limit_flags\n",
    );
    let t0 = samples.first().map_or(0, |s| s.t_us);
    for x in samples {
        let r = ee_robot(x);
        let _ = write!(
            s,
            "{:.6},{},{},{},{},{},{}",
            t_of(x, t0),
            x.utime,
            x.phase,
            x.mode,
            x.mode_from,
            x.mode_to,
            x.blend
        );
        for v in x
            .ee_position
            .iter()
            .chain(&r)
            .chain(&x.ee_target_position)
            .chain(&x.base_pose)
            .chain(&x.q[3..])
            .chain([&x.manipulability, &x.joint_limit_index])
            .chain(&x.wheel_target)
            .chain(&x.wheel_actual)
        {
            let _ = write!(s, ",{v}");
        }
        let _ = writeln!(
            s,
            ",{},{},{},{},{},{}",
            x.period_us, x.compute_us, x.late_ticks, x.run_state, x.fault_flags, x.limit_flags
        );
    }
    s
}

fn plot_run(samples: &[Logged], dir: &Path, sink: &mut Sink) -> Result<Run, PlotLogError> {
    plot::create_dir(dir)?;
    let run = to_demo_run(samples);
    plot::write_file(&dir.join("status.csv"), &status_csv(samples), sink.files)?;
    plot::write_file(
        &dir.join("summary.json"),
        &serde_json::to_string_pretty(&Summary::of(&run).to_json()).unwrap_or_default(),
        sink.files,
    )?;
    // Fig. 3 from the demo's own series (the same picture as `moca demo`).
    sink.figure(dir, &demo::fig3_series(&run))?;

    let b = demo::phase_bands(&run.phases);
    let panel = |title: &str, y: &str, series: Vec<Series>| Panel {
        title: title.into(),
        y_label: y.into(),
        series,
        bands: b.clone(),
    };
    let s = samples;
    sink.chart(
        dir.join("mode.png"),
        "Motion mode and transition blend",
        "time (s)",
        vec![
            panel(
                "mode (0 CLM, 1 Locomotion, 2 Manipulation, 3 MLM)",
                "-",
                vec![
                    ts("mode", s, |x| x.mode as f64),
                    ts("mode_to", s, |x| x.mode_to as f64),
                ],
            ),
            panel("blend s", "-", vec![ts("blend", s, |x| x.blend)]),
        ],
        (1200, 700),
    )?;
    sink.chart(
        dir.join("indices.png"),
        "Manipulability (eq. 33) and joint-limit index (eq. 34)",
        "time (s)",
        vec![
            panel(
                "manipulability sigma_min / sigma_max",
                "-",
                vec![ts("manipulability", s, |x| x.manipulability)],
            ),
            panel(
                "joint-limit index omega(q_r)",
                "-",
                vec![ts("omega", s, |x| x.joint_limit_index)],
            ),
        ],
        (1200, 800),
    )?;
    sink.chart(
        dir.join("joints.png"),
        "Arm joint positions",
        "time (s)",
        vec![panel(
            "q1..q7",
            "rad",
            (0..7)
                .map(|i| ts(&format!("q{}", i + 1), s, move |x| x.q[3 + i]))
                .collect(),
        )],
        (1200, 600),
    )?;
    let wheels = ["FL", "FR", "RL", "RR"];
    sink.chart(
        dir.join("wheels.png"),
        "Wheel speeds",
        "time (s)",
        vec![
            panel(
                "targets",
                "rad/s",
                (0..4)
                    .map(|i| ts(wheels[i], s, move |x| x.wheel_target[i]))
                    .collect(),
            ),
            panel(
                "actuals",
                "rad/s",
                (0..4)
                    .map(|i| ts(wheels[i], s, move |x| x.wheel_actual[i]))
                    .collect(),
            ),
        ],
        (1200, 800),
    )?;
    sink.chart(
        dir.join("timing.png"),
        "Loop timing",
        "time (s)",
        vec![
            panel(
                "period and compute time",
                "us",
                vec![
                    ts("period", s, |x| x.period_us as f64),
                    ts("compute", s, |x| x.compute_us as f64),
                ],
            ),
            panel(
                "late ticks since start",
                "-",
                vec![ts("late_ticks", s, |x| x.late_ticks as f64)],
            ),
        ],
        (1200, 800),
    )?;
    Ok(run)
}

/// The samples of the first phase `phase` of a run, with its mode.
fn phase_of(samples: &[Logged], phase: i8) -> Option<(Mode, &[Logged])> {
    let a = samples.iter().position(|s| s.phase == phase)?;
    let len = samples[a..]
        .iter()
        .position(|s| s.phase != phase)
        .unwrap_or(samples.len() - a);
    let seg = &samples[a..a + len];
    Some((mode_name(seg.last()?.mode_to), seg))
}

/// Per mode, the first run's samples of `phase`.
fn by_mode(runs: &[Vec<Logged>], phase: i8) -> BTreeMap<&'static str, (usize, &[Logged])> {
    let mut m = BTreeMap::new();
    for (k, r) in runs.iter().enumerate() {
        if let Some((mode, seg)) = phase_of(r, phase) {
            m.entry(mode.name()).or_insert((k, seg));
        }
    }
    m
}

/// |e - centred moving average of e over `window_s`| per sample, by sample
/// time (dropped messages do not shift the window). The demo's own
/// `metrics::high_pass` is private to its module and assumes a fixed tick.
pub fn high_pass_timed(t: &[f64], e: &[[f64; 3]], window_s: f64) -> Vec<f64> {
    let n = e.len().min(t.len());
    let mut pre = vec![[0.0; 3]; n + 1];
    for i in 0..n {
        for a in 0..3 {
            pre[i + 1][a] = pre[i][a] + e[i][a];
        }
    }
    let (mut lo, mut hi) = (0usize, 0usize);
    (0..n)
        .map(|i| {
            while t[lo] < t[i] - 0.5 * window_s {
                lo += 1;
            }
            while hi < n && t[hi] <= t[i] + 0.5 * window_s {
                hi += 1;
            }
            let k = (hi - lo) as f64;
            (0..3)
                .map(|a| (e[i][a] - (pre[hi][a] - pre[lo][a]) / k).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect()
}

fn rel(seg: &[Logged]) -> Vec<f64> {
    let t0 = seg.first().map_or(0, |s| s.t_us);
    seg.iter().map(|s| t_of(s, t0)).collect()
}

/// Fig. 5's time axis, s from the segment's first sample: the arm's clock
/// (`robot_utime`, the time the tracking error evolves in) when every sample
/// carries it and it never runs back; else the receive time ([`rel`]). In a
/// lockstep or stalled run the two differ, and the 0.5 s high-pass window is
/// meant in the robot's time.
fn fig5_time(seg: &[Logged]) -> Vec<f64> {
    let arm_clock = seg.first().is_some_and(|s| s.robot_utime > 0)
        && seg.windows(2).all(|w| w[1].robot_utime >= w[0].robot_utime);
    if !arm_clock {
        return rel(seg);
    }
    let r0 = seg[0].robot_utime;
    seg.iter()
        .map(|s| (s.robot_utime - r0) as f64 * 1e-6)
        .collect()
}

/// A CSV of every point of `series` (`series,x,y`).
fn long_csv(x: &str, y: &str, series: &[Series]) -> String {
    plot::long_csv(["series", x, y], series, 1, None)
}

fn plot_comparisons(
    runs: &[Vec<Logged>],
    out: &Path,
    sink: &mut Sink,
    drawn: &mut Vec<String>,
) -> Result<Comparisons, PlotLogError> {
    let mut c = Comparisons::default();
    let label = |mode: &str, k: usize| format!("{mode} (run {})", k + 1);

    // Fig. 4: joint ranges in the locomotion phase.
    let loco = by_mode(runs, WholebodyStatus::PHASE_LOCOMOTION);
    if loco.len() >= 2 {
        let mut series = Vec::new();
        for (mode, (k, seg)) in &loco {
            let q: Vec<[f64; 7]> = seg
                .iter()
                .map(|s| std::array::from_fn(|i| s.q[3 + i]))
                .collect();
            let r = demo::joint_ranges(q.iter());
            c.fig4_joint_range_rad.insert(mode.to_string(), r);
            series.push(plot::joint_range_series(label(mode, *k), &r));
        }
        let csv = long_csv("joint", "range_rad", &series);
        let f = FigureSeries::new(Figure::Fig4, vec![series]);
        sink.comparison(out, &f, &csv, drawn)?;
    }

    // Fig. 5: high-passed tracking error in the reach phase, after the transition.
    let reach = by_mode(runs, WholebodyStatus::PHASE_REACH_GRASP);
    if reach.len() >= 2 {
        let mut series = Vec::new();
        for (mode, (k, seg)) in &reach {
            let settled = seg
                .iter()
                .position(|s| s.mode_from == s.mode_to && s.blend == 0.0)
                .unwrap_or(0);
            let seg = &seg[settled..];
            let t = fig5_time(seg);
            let e: Vec<[f64; 3]> = seg
                .iter()
                .map(|s| std::array::from_fn(|a| s.ee_position[a] - s.ee_target_position[a]))
                .collect();
            let h = high_pass_timed(&t, &e, FIG5_WINDOW_S);
            let rms = (h.iter().map(|x| x * x).sum::<f64>() / h.len().max(1) as f64).sqrt();
            c.fig5_tracking_noise_m.insert(mode.to_string(), rms);
            series.push(Series {
                name: label(mode, *k),
                points: t.into_iter().zip(h).collect(),
            });
        }
        let csv = long_csv("t_in_phase_s", "highpassed_error_m", &series);
        let f = FigureSeries::new(Figure::Fig5, vec![series]);
        sink.comparison(out, &f, &csv, drawn)?;
    }

    // Figs. 6 and 7: indices over the door-opening phase.
    let open = by_mode(runs, WholebodyStatus::PHASE_DOOR_OPENING);
    for fig in [Figure::Fig6, Figure::Fig7] {
        let modes = fig.compared_modes();
        if !modes.iter().all(|m| open.contains_key(m.name())) {
            continue;
        }
        let mut f = FigureSeries::empty(fig);
        for &m in modes {
            let (k, seg) = open[m.name()];
            let t = rel(seg);
            let a: Vec<f64> = seg.iter().map(|s| s.manipulability).collect();
            let b: Vec<f64> = seg.iter().map(|s| s.joint_limit_index).collect();
            // The figures' numbers come only from statuses of a running, fault-free core: a
            // stopped one reports zeros for both indices. A mission that a guard stops in the
            // opening (Manipulation mode runs the arm into a joint limit) records the zeros of
            // the stop until it exits, and they pulled the mean of omega towards 0 (HIL 53,
            // 2026-12-24: -0.0169 with 275 stopped statuses, -0.0219 over the running ones).
            let ran = |s: &WholebodyStatus| {
                s.run_state == WholebodyStatus::RUN_RUNNING && s.fault_flags == 0
            };
            let running = |v: &[f64]| -> Vec<f64> {
                seg.iter()
                    .zip(v)
                    .filter(|(s, _)| ran(s))
                    .map(|(_, x)| *x)
                    .collect()
            };
            let (ra, rb) = (running(&a), running(&b));
            let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
            let min = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
            if fig == Figure::Fig6 {
                c.fig6_mean_manipulability
                    .insert(m.name().into(), mean(&ra));
                c.fig6_mean_joint_limit_index
                    .insert(m.name().into(), mean(&rb));
            } else {
                c.fig7_min_manipulability.insert(m.name().into(), min(&ra));
                c.fig7_min_joint_limit_index
                    .insert(m.name().into(), min(&rb));
                // Claim 5 as the paper reads it: the drop below the value where the
                // transition into the opening has ended (the first sample outside a blend).
                if let Some(i0) = seg.iter().position(|s| s.mode_from == s.mode_to && ran(s)) {
                    let after = |v: &[f64]| {
                        seg[i0..]
                            .iter()
                            .zip(&v[i0..])
                            .filter(|(s, _)| ran(s))
                            .map(|(_, x)| *x)
                            .fold(f64::INFINITY, f64::min)
                    };
                    c.fig7_drop_manipulability
                        .insert(m.name().into(), a[i0] - after(&a));
                    c.fig7_drop_joint_limit_index
                        .insert(m.name().into(), b[i0] - after(&b));
                }
            }
            f.push([a, b].map(|v| Series {
                name: label(m.name(), k),
                points: t.iter().copied().zip(v).collect(),
            }));
        }
        let mut csv = long_csv("t_in_phase_s", "manipulability", &f.panels[0]);
        csv.push_str(&long_csv("t_in_phase_s", "joint_limit_index", &f.panels[1]));
        sink.comparison(out, &f, &csv, drawn)?;
    }
    Ok(c)
}

/// `moca plot`: read the log, write the files (see the module documentation).
pub fn plot_log(log_path: &Path, out: &Path, channel: &str) -> Result<PlotLogReport, PlotLogError> {
    let log = read_status_log(log_path, channel)?;
    if log.sample_count() == 0 {
        return Err(PlotLogError::NoSamples {
            path: log_path.to_path_buf(),
            channel: channel.to_string(),
            events: log.events,
            malformed: log.malformed_count(),
        });
    }
    plot::create_dir(out)?;
    let mut files = Vec::new();
    let mut plots = Vec::new();
    let mut sink = Sink {
        files: &mut files,
        plots: &mut plots,
    };
    let several = log.runs.len() > 1;
    let mut runs = Vec::new();
    for (k, r) in log.runs.iter().enumerate() {
        let dir = if several {
            out.join(format!("run{}", k + 1))
        } else {
            out.to_path_buf()
        };
        let run = plot_run(r, &dir, &mut sink)?;
        runs.push(RunInfo {
            samples: r.len(),
            start_us: r.first().map_or(0, |s| s.t_us),
            span_s: run.samples.last().map_or(0.0, |s| s.t),
            phases: run.phases,
            dir,
        });
    }
    let mut comparisons = Vec::new();
    if several {
        let c = plot_comparisons(&log.runs, out, &mut sink, &mut comparisons)?;
        if !comparisons.is_empty() {
            plot::write_file(
                &out.join("comparisons.json"),
                &serde_json::to_string_pretty(&c.to_json()).unwrap_or_default(),
                sink.files,
            )?;
        }
    }
    let mut report = PlotLogReport {
        log: log_path.to_path_buf(),
        channel: channel.to_string(),
        events: log.events,
        samples: log.sample_count(),
        malformed: log.malformed,
        other_channels: log.other_channels,
        skipped_bytes: log.skipped_bytes,
        log_error: log.log_error,
        runs,
        comparisons,
        files,
        plots,
    };
    let stats = serde_json::to_string_pretty(&report.to_json()).unwrap_or_default();
    plot::write_file(&out.join("plot_stats.json"), &stats, &mut report.files)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn st(t_us: i64, phase: i8) -> Logged {
        Logged {
            t_us,
            status: WholebodyStatus {
                utime: t_us,
                phase,
                ..Default::default()
            },
        }
    }

    #[test]
    fn runs_split_on_clock_reset_gap_and_phase_reset() {
        let v = vec![
            st(0, 1),
            st(1000, 2),
            st(2000, 3),
            st(3000, 1), // phase reset
            st(4000, 1),
            st(3_000_000, 1), // gap
            st(2_600_000, 1), // jitter back by 0.4 s: the same run
            st(1_000_000, 1), // clock back by 1.6 s
            st(3_000_000, 1), // gap
            st(3_001_000, 2),
            st(5_000_000, 2), // a 2 s stall inside REACH_GRASP: the same run
        ];
        let r = split_runs(v);
        assert_eq!(
            r.iter().map(Vec::len).collect::<Vec<_>>(),
            vec![3, 2, 2, 1, 3]
        );
    }

    #[test]
    fn publisher_clocks_do_not_split_runs() {
        // utime alternating between two clocks (as when a publisher stamps
        // some ticks with the arm's time): one run by receive time.
        let v: Vec<Logged> = (0..10)
            .map(|k| {
                let mut l = st(1_000_000 + 1000 * k, 1);
                l.status.utime = if k % 2 == 0 {
                    5 * k
                } else {
                    1_797_000_000_000_000 + k
                };
                l
            })
            .collect();
        let r = split_runs(v);
        assert_eq!(r.len(), 1);
        let run = to_demo_run(&r[0]);
        assert!((run.samples[9].t - 0.009).abs() < 1e-12);
    }

    #[test]
    fn fig5_runs_on_the_arms_clock_when_the_log_has_it() {
        // Received every 10 ms, but the arm's clock advanced 4 ms per sample (a
        // lockstep sim slower than real time): the arm's time is used.
        let mut v: Vec<Logged> = (0..5).map(|k| st(1_000_000 + 10_000 * k, 2)).collect();
        for (k, l) in v.iter_mut().enumerate() {
            l.status.robot_utime = 7_000_000 + 4000 * k as i64;
        }
        let t = fig5_time(&v);
        assert!((t[4] - 0.016).abs() < 1e-12, "{t:?}");
        // One sample without the arm's clock (none yet, or another publisher),
        // or the clock running back: receive time.
        let mut w = v.clone();
        w[0].status.robot_utime = 0;
        assert!((fig5_time(&w)[4] - 0.04).abs() < 1e-12);
        let mut w = v.clone();
        w[3].status.robot_utime = 1;
        assert!((fig5_time(&w)[4] - 0.04).abs() < 1e-12);
    }

    #[test]
    fn robot_frame() {
        let mut s = st(0, 1).status;
        s.base_pose = [1.0, 2.0, std::f64::consts::FRAC_PI_2];
        s.ee_position = [1.0, 3.0, 0.7];
        let r = ee_robot(&s);
        assert!((r[0] - 1.0).abs() < 1e-12 && r[1].abs() < 1e-12 && r[2] == 0.7);
    }

    #[test]
    fn high_pass_of_a_line_is_small_inside_and_of_a_step_is_not() {
        let t: Vec<f64> = (0..2000).map(|i| i as f64 * 1e-3).collect();
        let line: Vec<[f64; 3]> = t.iter().map(|&x| [x, 0.0, 0.0]).collect();
        let h = high_pass_timed(&t, &line, 0.5);
        assert!(h[1000] < 1e-9);
        let step: Vec<[f64; 3]> = t
            .iter()
            .map(|&x| [if x < 1.0 { 0.0 } else { 1.0 }, 0.0, 0.0])
            .collect();
        let h = high_pass_timed(&t, &step, 0.5);
        assert!((h[1000] - 0.5).abs() < 0.01, "{}", h[1000]);
    }
}
