//! The demo's figures: summary, comparisons (see the module documentation of
//! [`crate::demo`] for how each is computed) and their CSV series.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use controller::model::Model;
use moca_scenario::Scenario;
use serde_json::{json, Map, Value};

use super::run::{run_mission, MissionVariant, PhaseRecord, Run, RunOptions};
use super::DemoError;
use crate::plot::{self, Figure, Series};
use moca_config::{Config, Mode};

/// The contents of `summary.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub phases: Vec<PhaseRecord>,
    /// The door's angle at the end (deg).
    pub door_angle_deg: f64,
    /// The angle the mission's door arc commands (deg).
    pub door_commanded_deg: Option<f64>,
    /// Phase name -> max |p_ee - p_target|, m.
    pub max_tracking_error_m: Vec<(String, f64)>,
    /// Phase name -> base path length (sampled every 100 ms), m.
    pub base_travel_m: Vec<(String, f64)>,
    pub limit_hits: u64,
    pub faults: Vec<String>,
    /// Phase name -> the arm's joint positions at the phase's end, rad (where a phase leaves
    /// the arm: the posture the next phase starts from).
    pub q_at_phase_end_rad: Vec<(String, [f64; 7])>,
}

/// Path length of planar points.
pub fn path_length(p: &[[f64; 2]]) -> f64 {
    p.windows(2)
        .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt())
        .sum()
}

/// max(q_i) - min(q_i) per joint.
pub fn joint_ranges<'a>(q: impl Iterator<Item = &'a [f64; 7]>) -> [f64; 7] {
    let mut lo = [f64::INFINITY; 7];
    let mut hi = [f64::NEG_INFINITY; 7];
    let mut any = false;
    for q in q {
        any = true;
        for i in 0..7 {
            lo[i] = lo[i].min(q[i]);
            hi[i] = hi[i].max(q[i]);
        }
    }
    if !any {
        return [0.0; 7];
    }
    std::array::from_fn(|i| hi[i] - lo[i])
}

/// The high-passed residual of a 3-D signal sampled every `dt` seconds: the
/// signal minus its centred moving average over `window_s` (shrunk at the
/// ends), per axis. Returns the residual norms.
pub fn high_pass(e: &[[f64; 3]], dt: f64, window_s: f64) -> Vec<f64> {
    let n = e.len();
    let half = ((window_s / dt) / 2.0).round().max(1.0) as usize;
    // Prefix sums per axis.
    let mut pre = vec![[0.0; 3]; n + 1];
    for i in 0..n {
        for a in 0..3 {
            pre[i + 1][a] = pre[i][a] + e[i][a];
        }
    }
    (0..n)
        .map(|i| {
            let lo = i.saturating_sub(half);
            let hi = (i + half + 1).min(n);
            let k = (hi - lo) as f64;
            let mut s = 0.0;
            for a in 0..3 {
                let mean = (pre[hi][a] - pre[lo][a]) / k;
                s += (e[i][a] - mean).powi(2);
            }
            s.sqrt()
        })
        .collect()
}

/// RMS of the high-passed residual norm ([`high_pass`]).
pub fn high_pass_rms(e: &[[f64; 3]], dt: f64, window_s: f64) -> f64 {
    let r = high_pass(e, dt, window_s);
    if r.is_empty() {
        return 0.0;
    }
    (r.iter().map(|x| x * x).sum::<f64>() / r.len() as f64).sqrt()
}

fn err(s: &super::Sample) -> f64 {
    (0..3)
        .map(|a| (s.ee_world[a] - s.target[a]).powi(2))
        .sum::<f64>()
        .sqrt()
}

impl Summary {
    /// The figures of a run.
    pub fn of(run: &Run) -> Summary {
        let mut max_err = Vec::new();
        let mut travel = Vec::new();
        let mut q_end = Vec::new();
        for (i, p) in run.phases.iter().enumerate() {
            if let Some(s) = run.phase_samples(i).last() {
                q_end.push((p.name.clone(), s.q));
            }
            let e = run.phase_samples(i).map(err).fold(0.0, f64::max);
            max_err.push((p.name.clone(), e));
            let pts: Vec<[f64; 2]> = run
                .phase_samples(i)
                .step_by(100)
                .map(|s| [s.base[0], s.base[1]])
                .chain(run.phase_samples(i).last().map(|s| [s.base[0], s.base[1]]))
                .collect();
            travel.push((p.name.clone(), path_length(&pts)));
        }
        Summary {
            phases: run.phases.clone(),
            door_commanded_deg: commanded_door_angle_deg(&run.mission),
            door_angle_deg: run.door_angle_deg,
            max_tracking_error_m: max_err,
            base_travel_m: travel,
            limit_hits: run.limit_hits,
            faults: run.faults.clone(),
            q_at_phase_end_rad: q_end,
        }
    }

    /// `summary.json` (the keys are a contract).
    pub fn to_json(&self) -> Value {
        let obj = |v: &[(String, f64)]| {
            let mut m = Map::new();
            for (k, x) in v {
                m.insert(k.clone(), json!(x));
            }
            Value::Object(m)
        };
        json!({
            "phases": self.phases.iter().map(|p| json!({
                "name": p.name, "mode": p.mode.name(), "start_s": p.start_s, "end_s": p.end_s,
            })).collect::<Vec<_>>(),
            "door_angle_deg": self.door_angle_deg,
            "door_commanded_deg": self.door_commanded_deg,
            "max_tracking_error_m": obj(&self.max_tracking_error_m),
            "base_travel_m": obj(&self.base_travel_m),
            "limit_hits": self.limit_hits,
            "faults": self.faults,
            "q_at_phase_end_rad": self.q_at_phase_end_rad.iter()
                .map(|(k, q)| (k.clone(), json!(q))).collect::<Map<String, Value>>(),
        })
    }

    /// A few lines for people.
    pub fn text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "phase          mode          start_s   end_s  max_err_mm  base_travel_m"
        );
        for (i, p) in self.phases.iter().enumerate() {
            let _ = writeln!(
                s,
                "{:<14} {:<12} {:>8.3} {:>7.3} {:>11.1} {:>14.3}",
                p.name,
                p.mode.name(),
                p.start_s,
                p.end_s,
                self.max_tracking_error_m.get(i).map_or(0.0, |x| x.1) * 1e3,
                self.base_travel_m.get(i).map_or(0.0, |x| x.1),
            );
        }
        match self.door_commanded_deg {
            Some(c) => {
                let _ = writeln!(
                    s,
                    "door angle reached: {:.2} deg (commanded {c:.1} deg)",
                    self.door_angle_deg
                );
            }
            None => {
                let _ = writeln!(s, "door angle reached: {:.2} deg", self.door_angle_deg);
            }
        }
        let _ = writeln!(s, "limit hits: {}", self.limit_hits);
        if self.faults.is_empty() {
            let _ = writeln!(s, "faults: none");
        } else {
            for f in &self.faults {
                let _ = writeln!(s, "fault: {f}");
            }
        }
        s
    }
}

/// The contents of `comparisons.json` (mode name -> figure).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Comparisons {
    pub fig4_joint_range_rad: BTreeMap<String, [f64; 7]>,
    pub fig5_tracking_noise_m: BTreeMap<String, f64>,
    pub fig6_mean_manipulability: BTreeMap<String, f64>,
    pub fig6_mean_joint_limit_index: BTreeMap<String, f64>,
    pub fig7_min_manipulability: BTreeMap<String, f64>,
    pub fig7_min_joint_limit_index: BTreeMap<String, f64>,
    /// Claim 5 as the paper reads it: how far each index falls after the grasp below its
    /// value at the end of the transition into the opening phase (value there - minimum
    /// after; > 0 is a drop).
    pub fig7_drop_manipulability: BTreeMap<String, f64>,
    pub fig7_drop_joint_limit_index: BTreeMap<String, f64>,
    /// The largest force at the handle during the opening (N), per mode.
    pub fig7_max_handle_force_n: BTreeMap<String, f64>,
    /// Faults of each comparison run (run name -> reasons), for honesty.
    pub run_faults: BTreeMap<String, Vec<String>>,
}

impl Comparisons {
    /// `comparisons.json` (the keys are a contract; `run_faults` is extra).
    pub fn to_json(&self) -> Value {
        json!({
            "fig4_joint_range_rad": self.fig4_joint_range_rad,
            "fig5_tracking_noise_m": self.fig5_tracking_noise_m,
            "fig6_mean_manipulability": self.fig6_mean_manipulability,
            "fig6_mean_joint_limit_index": self.fig6_mean_joint_limit_index,
            "fig7_min_manipulability": self.fig7_min_manipulability,
            "fig7_min_joint_limit_index": self.fig7_min_joint_limit_index,
            "fig7_drop_manipulability": self.fig7_drop_manipulability,
            "fig7_drop_joint_limit_index": self.fig7_drop_joint_limit_index,
            "fig7_max_handle_force_n": self.fig7_max_handle_force_n,
            "run_faults": self.run_faults,
        })
    }
}

/// One of the paper's claims as measured (`Comparisons::claims`).
#[derive(Debug, Clone, PartialEq)]
pub struct Claim {
    /// 1..5 (paper-notes.md).
    pub number: u8,
    /// "Fig. 4".
    pub figure: &'static str,
    /// What the paper states.
    pub paper: &'static str,
    /// The measured values, per mode, as a person reads them.
    pub measured: String,
    /// Whether the measured values bear the statement out.
    pub holds: bool,
}

fn fmt_modes(m: &BTreeMap<String, f64>, scale: f64, unit: &str) -> String {
    m.iter()
        .map(|(k, v)| format!("{k} {:.4}{unit}", v * scale))
        .collect::<Vec<_>>()
        .join(", ")
}

impl Comparisons {
    /// Claims 2-5 of the paper (Figs. 4-7) against the measured figures. A claim whose
    /// figures are missing (a run did not happen) is not listed.
    pub fn claims(&self) -> Vec<Claim> {
        let mut out = Vec::new();
        let r = &self.fig4_joint_range_rad;
        if let (Some(l), Some(c), Some(m)) = (r.get("locomotion"), r.get("clm"), r.get("mlm")) {
            let less: Vec<usize> = (0..7).filter(|&j| l[j] < c[j] && l[j] < m[j]).collect();
            let fmt = |v: &[f64; 7]| {
                v.iter()
                    .map(|x| format!("{x:.3}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            out.push(Claim {
                number: 2,
                figure: "Fig. 4",
                paper: "in the locomotion phase every arm joint moves less in Locomotion mode than in CLM and MLM (most visibly joints 2, 3, 4)",
                measured: format!(
                    "joint ranges (rad, joints 1-7): locomotion {}; clm {}; mlm {}; less in Locomotion for joints {:?}",
                    fmt(l),
                    fmt(c),
                    fmt(m),
                    less.iter().map(|j| j + 1).collect::<Vec<_>>()
                ),
                holds: less.len() == 7,
            });
        }
        let n = &self.fig5_tracking_noise_m;
        if let (Some(m), Some(c), Some(l)) = (n.get("manipulation"), n.get("clm"), n.get("mlm")) {
            out.push(Claim {
                number: 3,
                figure: "Fig. 5",
                paper: "in the manipulation phase the tracking error is least noisy in Manipulation mode (robot: 5 mm CLM, 4 mm MLM)",
                measured: format!("high-passed tracking error RMS: {}", fmt_modes(n, 1e3, " mm")),
                holds: m < c && m < l,
            });
        }
        let (mm, mo) = (
            &self.fig6_mean_manipulability,
            &self.fig6_mean_joint_limit_index,
        );
        if let (Some(a), Some(b), Some(c), Some(d)) = (
            mm.get("mlm"),
            mm.get("manipulation"),
            mo.get("mlm"),
            mo.get("manipulation"),
        ) {
            out.push(Claim {
                number: 4,
                figure: "Fig. 6",
                paper: "during door opening sigma_min/sigma_max and omega stay higher in MLM than in Manipulation mode",
                measured: format!(
                    "mean sigma_min/sigma_max: {}; mean omega: {}",
                    fmt_modes(mm, 1.0, ""),
                    fmt_modes(mo, 1.0, "")
                ),
                holds: a > b && c > d,
            });
        }
        let (dm, dw) = (
            &self.fig7_drop_manipulability,
            &self.fig7_drop_joint_limit_index,
        );
        if let (Some(a), Some(b), Some(c), Some(d)) =
            (dm.get("clm"), dm.get("mlm"), dw.get("clm"), dw.get("mlm"))
        {
            out.push(Claim {
                number: 5,
                figure: "Fig. 7",
                paper: "under large interaction forces after the grasp both indices drop markedly in CLM, not in MLM",
                measured: format!(
                    "drop after the transition of sigma_min/sigma_max: {} ({}); of omega: {} ({}); max handle force: {}",
                    fmt_modes(dm, 1.0, ""),
                    if fig7_drop_holds(*a, *b) { "holds" } else { "does not hold" },
                    fmt_modes(dw, 1.0, ""),
                    if fig7_drop_holds(*c, *d) { "holds" } else { "does not hold" },
                    fmt_modes(&self.fig7_max_handle_force_n, 1.0, " N")
                ),
                holds: fig7_drop_holds(*a, *b) && fig7_drop_holds(*c, *d),
            });
        }
        out
    }

    /// The claims as a person reads them: claim, figure, paper, measured, holds or not.
    pub fn claims_text(&self) -> String {
        let mut s = String::new();
        for c in self.claims() {
            let _ = writeln!(
                s,
                "claim {} ({}): {}\n  paper:    {}\n  measured: {}",
                c.number,
                c.figure,
                if c.holds { "HOLDS" } else { "DOES NOT HOLD" },
                c.paper,
                c.measured
            );
        }
        s
    }
}

/// Claim 5's reading of "drops markedly in CLM, not in MLM": CLM's drop is at least twice
/// MLM's and a clear one (0.01 in either index's units; both indices span about 0.1-0.6).
pub fn fig7_drop_holds(clm: f64, mlm: f64) -> bool {
    clm > 0.01 && clm >= 2.0 * mlm.max(0.0)
}

/// Index of the first phase with `mode` in the nominal run.
fn phase_of(nominal: &Run, mode: Mode) -> Option<usize> {
    nominal.phases.iter().position(|p| p.mode == mode)
}

/// The angle the mission's last door arc commands (deg), if it has one.
fn commanded_door_angle_deg(mission: &str) -> Option<f64> {
    let m = moca_config::mission::from_toml_str(mission, std::path::Path::new("m.toml")).ok()?;
    m.spec().phases.iter().rev().find_map(|p| match p.motion {
        moca_core::mission::Motion::DoorArc { angle_deg, .. } => Some(angle_deg),
        _ => None,
    })
}

/// Seconds of transition of phase `i` of a mission text.
fn transition_s(mission: &str, i: usize) -> f64 {
    moca_config::mission::from_toml_str(mission, std::path::Path::new("m.toml"))
        .ok()
        .and_then(|m| m.spec().phases.get(i).map(|p| p.transition_s))
        .unwrap_or(0.0)
}

/// Tracking errors of phase `i` after its transition.
fn phase_errors(run: &Run, i: usize) -> Vec<[f64; 3]> {
    let t0 = run.phases.get(i).map_or(0.0, |p| p.start_s) + transition_s(&run.mission, i);
    run.phase_samples(i)
        .filter(|s| s.t >= t0)
        .map(|s| std::array::from_fn(|a| s.ee_world[a] - s.target[a]))
        .collect()
}

/// Window of the high-pass of Fig. 5, s.
pub const FIG5_WINDOW_S: f64 = 0.5;

/// Re-run the phases in the other modes and compute the comparisons. Returns
/// the figures and the runs (named `"<phase>:<mode>"`).
pub fn compare(
    cfg: &Config,
    model: &Model,
    scenario: &Scenario,
    mission: &str,
    nominal: &Run,
    opts: &RunOptions,
) -> Result<(Comparisons, Vec<(String, Run)>), DemoError> {
    let mut c = Comparisons::default();
    let mut runs = Vec::new();
    let loco = phase_of(nominal, Mode::Locomotion);
    let manip = phase_of(nominal, Mode::Manipulation);
    let open = phase_of(nominal, Mode::Mlm);
    let variant = |i: usize, m: Mode, runs: &mut Vec<(String, Run)>| -> Result<(), DemoError> {
        let r = run_mission(
            cfg,
            model,
            scenario,
            &MissionVariant::phase_in(mission, i, m),
            opts,
        )?;
        let name = format!("{}:{}", nominal.phases[i].name, m.name());
        runs.push((name, r));
        Ok(())
    };
    if let Some(i) = loco {
        variant(i, Mode::Clm, &mut runs)?;
        variant(i, Mode::Mlm, &mut runs)?;
    }
    if let Some(i) = manip {
        variant(i, Mode::Clm, &mut runs)?;
        variant(i, Mode::Mlm, &mut runs)?;
    }
    if let Some(i) = open {
        variant(i, Mode::Manipulation, &mut runs)?;
        // Fig. 7: large interaction forces after the grasp: the same door stuck in its
        // catch (FIG7_CATCH x its holding torque) and with FIG7_DOOR_LOAD x its hinge
        // damping and closing spring, opened in MLM and in CLM, in the paper's
        // configuration: the hand's wrench not fed to the base admittance (see
        // FIG7_EXTERNAL_WRENCH_GAIN).
        let (paper_cfg, heavy) = fig7_experiment(cfg, scenario);
        for m in [Mode::Mlm, Mode::Clm] {
            let r = run_mission(
                &paper_cfg,
                model,
                &heavy,
                &MissionVariant::phase_in(mission, i, m),
                opts,
            )?;
            runs.push((
                format!("{}:{}:{}", nominal.phases[i].name, m.name(), HEAVY),
                r,
            ));
        }
    }
    for (name, r) in &runs {
        // A comparison run that stops at its last phase is complete; only real faults count.
        let f: Vec<String> = r
            .faults
            .iter()
            .filter(|f| !f.starts_with("timeout"))
            .cloned()
            .collect();
        c.run_faults.insert(name.clone(), f);
    }
    let get = |i: usize, m: Mode| -> Option<&Run> {
        let nominal_mode = nominal.phases.get(i).map(|p| p.mode);
        if nominal_mode == Some(m) {
            Some(nominal)
        } else {
            let name = format!("{}:{}", nominal.phases.get(i)?.name, m.name());
            runs.iter().find(|(n, _)| *n == name).map(|(_, r)| r)
        }
    };
    if let Some(i) = loco {
        for m in [Mode::Locomotion, Mode::Clm, Mode::Mlm] {
            if let Some(r) = get(i, m) {
                let rng = joint_ranges(r.phase_samples(i).map(|s| &s.q));
                c.fig4_joint_range_rad.insert(m.name().into(), rng);
            }
        }
    }
    if let Some(i) = manip {
        for m in [Mode::Manipulation, Mode::Clm, Mode::Mlm] {
            if let Some(r) = get(i, m) {
                let e = phase_errors(r, i);
                c.fig5_tracking_noise_m
                    .insert(m.name().into(), high_pass_rms(&e, 1e-3, FIG5_WINDOW_S));
            }
        }
    }
    if let Some(i) = open {
        for m in [Mode::Mlm, Mode::Manipulation, Mode::Clm] {
            if let Some(r) = get(i, m) {
                let (mut sm, mut so, mut n) = (0.0, 0.0, 0usize);
                let (mut mm, mut mo) = (f64::INFINITY, f64::INFINITY);
                for s in r.phase_samples(i) {
                    sm += s.manipulability;
                    so += s.joint_limit_index;
                    n += 1;
                    mm = mm.min(s.manipulability);
                    mo = mo.min(s.joint_limit_index);
                }
                let n = n.max(1) as f64;
                if m != Mode::Clm {
                    c.fig6_mean_manipulability.insert(m.name().into(), sm / n);
                    c.fig6_mean_joint_limit_index
                        .insert(m.name().into(), so / n);
                }
                let _ = (mm, mo);
            }
        }
        for m in [Mode::Mlm, Mode::Clm] {
            if let Some(r) = heavy_run(&runs, nominal, m) {
                let t0 = r.phases.get(i).map_or(0.0, |p| p.start_s) + transition_s(&r.mission, i);
                let (mut mm, mut mo) = (f64::INFINITY, f64::INFINITY);
                let mut at_t0 = None;
                let mut f_max = 0.0f64;
                // Only ticks the controller ran: a stopped core reports zeros.
                for s in r.phase_samples(i).filter(|s| s.t >= t0 && s.controlled) {
                    at_t0.get_or_insert((s.manipulability, s.joint_limit_index));
                    mm = mm.min(s.manipulability);
                    mo = mo.min(s.joint_limit_index);
                    f_max = f_max.max(s.contact_force);
                }
                c.fig7_min_manipulability.insert(m.name().into(), mm);
                c.fig7_min_joint_limit_index.insert(m.name().into(), mo);
                if let Some((m0, o0)) = at_t0 {
                    c.fig7_drop_manipulability.insert(m.name().into(), m0 - mm);
                    c.fig7_drop_joint_limit_index
                        .insert(m.name().into(), o0 - mo);
                }
                c.fig7_max_handle_force_n.insert(m.name().into(), f_max);
            }
        }
    }
    Ok((c, runs))
}

/// (x, y) points of a plotted series.
pub type Points = Vec<(f64, f64)>;

/// Factor on the door's hinge damping and closing spring for Fig. 7's runs.
pub const FIG7_DOOR_LOAD: f64 = 10.0;
/// Factor on the door catch's holding torque for Fig. 7's runs: 2 x 12.5 N m, a door that
/// sticks (30 N at the handle to break it away, against the 15 N of the shipped one).
pub const FIG7_CATCH: f64 = 2.0;
/// The external-wrench gain of Fig. 7's runs: 0, the paper's configuration. Its eq. (2)'s
/// tau_v^ext are "the external torques for the base"; and its Sec. IV explains Fig. 7 by "large
/// interaction forces applied to the door handle ... resulting in unexpected movement of the
/// base in the CLM control mode", which happens only when the hand's wrench is not fed back
/// to the base: fed back (our default, 1.0, so that the base yields to a push on the hand,
/// issue 11), its base share cancels the task's while the door holds the hand, and the base
/// does not move (measured, `moca demo door` with this constant at 1.0: no drop in either
/// mode, 0.0000 against 0.0199 in CLM at 0.0).
pub const FIG7_EXTERNAL_WRENCH_GAIN: f64 = 0.0;
const HEAVY: &str = "heavy_door";

/// The configuration and the world of Fig. 7's runs: `scenario`'s door with FIG7_CATCH x its
/// catch and FIG7_DOOR_LOAD x its hinge damping and closing spring, and `cfg` with the hand's
/// wrench not fed to the base (FIG7_EXTERNAL_WRENCH_GAIN).
pub fn fig7_experiment(cfg: &Config, scenario: &Scenario) -> (Config, Scenario) {
    let mut heavy = scenario.clone();
    heavy.door.damping *= FIG7_DOOR_LOAD;
    heavy.door.spring *= FIG7_DOOR_LOAD;
    heavy.door.catch_torque *= FIG7_CATCH;
    let mut paper_cfg = cfg.clone();
    paper_cfg.base_admittance.external_wrench_gain = FIG7_EXTERNAL_WRENCH_GAIN;
    (paper_cfg, heavy)
}

/// Fig. 7's run (heavy door) whose door-opening phase ran in `mode`.
pub fn heavy_run<'a>(runs: &'a [(String, Run)], nominal: &Run, mode: Mode) -> Option<&'a Run> {
    let i = phase_of(nominal, Mode::Mlm)?;
    let name = format!("{}:{}:{}", nominal.phases[i].name, mode.name(), HEAVY);
    runs.iter().find(|(n, _)| *n == name).map(|(_, r)| r)
}

/// The run whose door-opening phase ran in `mode`.
pub fn open_run<'a>(runs: &'a [(String, Run)], nominal: &'a Run, mode: Mode) -> Option<&'a Run> {
    let i = phase_of(nominal, Mode::Mlm)?;
    if mode == Mode::Mlm {
        return Some(nominal);
    }
    let name = format!("{}:{}", nominal.phases[i].name, mode.name());
    runs.iter().find(|(n, _)| *n == name).map(|(_, r)| r)
}

/// The run of Fig. 6 ([`open_run`]) or Fig. 7 ([`heavy_run`]) whose
/// door-opening phase ran in `mode`.
pub fn index_run<'a>(
    fig: Figure,
    runs: &'a [(String, Run)],
    nominal: &'a Run,
    mode: Mode,
) -> Option<&'a Run> {
    if fig == Figure::Fig7 {
        heavy_run(runs, nominal, mode)
    } else {
        open_run(runs, nominal, mode)
    }
}

/// Manipulability and omega over the door-opening phase, time from its start.
pub fn open_series(r: &Run) -> (Points, Points) {
    let i = r.phases.len().saturating_sub(1);
    let t0 = r.phases.get(i).map_or(0.0, |p| p.start_s);
    let a = r
        .phase_samples(i)
        .map(|s| (s.t - t0, s.manipulability))
        .collect();
    let b = r
        .phase_samples(i)
        .map(|s| (s.t - t0, s.joint_limit_index))
        .collect();
    (a, b)
}

/// High-passed tracking error norm over the manipulation phase, per mode
/// (Fig. 5's lines, named by mode).
pub fn fig5_series(runs: &[(String, Run)], nominal: &Run) -> Vec<Series> {
    let Some(i) = phase_of(nominal, Mode::Manipulation) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for m in [Mode::Manipulation, Mode::Clm, Mode::Mlm] {
        let r = if m == Mode::Manipulation {
            Some(nominal)
        } else {
            let name = format!("{}:{}", nominal.phases[i].name, m.name());
            runs.iter().find(|(n, _)| *n == name).map(|(_, r)| r)
        };
        if let Some(r) = r {
            let e = phase_errors(r, i);
            let h = high_pass(&e, 1e-3, FIG5_WINDOW_S);
            out.push(Series {
                name: m.name().to_string(),
                points: h
                    .iter()
                    .enumerate()
                    .map(|(k, v)| (k as f64 * 1e-3, *v))
                    .collect(),
            });
        }
    }
    out
}

/// Fig. 3's series as CSV (every 10th tick).
pub fn fig3_csv(run: &Run) -> String {
    let mut s = String::from(
        "t_s,phase,mode,ee_world_x,ee_world_y,ee_world_z,ee_robot_x,ee_robot_y,ee_robot_z,\
         target_x,target_y,target_z,base_x,base_y,base_yaw,odom_x,odom_y,odom_yaw,\
         manipulability,joint_limit_index,door_angle_rad,contact_force_n,blend,limit_flags\n",
    );
    for x in run.samples.iter().step_by(10) {
        let mode = run.phases.get(x.phase).map_or("", |p| p.mode.name());
        let _ = writeln!(
            s,
            "{:.3},{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.3},{:.4},{}",
            x.t, x.phase, mode,
            x.ee_world[0], x.ee_world[1], x.ee_world[2],
            x.ee_robot[0], x.ee_robot[1], x.ee_robot[2],
            x.target[0], x.target[1], x.target[2],
            x.base[0], x.base[1], x.base[2],
            x.odometry[0], x.odometry[1], x.odometry[2],
            x.manipulability, x.joint_limit_index, x.door_angle, x.contact_force, x.blend, x.limit_flags
        );
    }
    s
}

/// CSV files behind Figs. 4-7: (file name, text).
pub fn comparison_csvs(
    c: &Comparisons,
    runs: &[(String, Run)],
    nominal: &Run,
) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut s = String::from("joint");
    let modes: Vec<&String> = c.fig4_joint_range_rad.keys().collect();
    for m in &modes {
        let _ = write!(s, ",{m}");
    }
    s.push('\n');
    for j in 0..7 {
        let _ = write!(s, "{}", j + 1);
        for m in &modes {
            let _ = write!(s, ",{:.6}", c.fig4_joint_range_rad[*m][j]);
        }
        s.push('\n');
    }
    out.push(("fig4.csv".to_string(), s));

    let f5 = fig5_series(runs, nominal);
    out.push((
        "fig5.csv".to_string(),
        plot::long_csv(
            ["mode", "t_in_phase_s", "highpassed_error_m"],
            &f5,
            10,
            Some((3, 7)),
        ),
    ));

    for fig in [Figure::Fig6, Figure::Fig7] {
        let mut rows = Vec::new();
        for &m in fig.compared_modes() {
            if let Some(r) = index_run(fig, runs, nominal, m) {
                let i = r.phases.len().saturating_sub(1);
                let t0 = r.phases.get(i).map_or(0.0, |p| p.start_s);
                for x in r.phase_samples(i).step_by(10) {
                    rows.push(format!(
                        "{},{:.3},{:.6},{:.6},{:.3}",
                        m.name(),
                        x.t - t0,
                        x.manipulability,
                        x.joint_limit_index,
                        x.contact_force
                    ));
                }
            }
        }
        let mut s =
            String::from("mode,t_in_phase_s,manipulability,joint_limit_index,contact_force_n\n");
        for r in rows {
            s.push_str(&r);
            s.push('\n');
        }
        out.push((format!("{}.csv", fig.name()), s));
    }
    out
}
