//! The figures of a run, for `moca demo door`: a per-tick record, the
//! summary (`summary.json`), the mode comparisons (`comparisons.json`) and
//! the CSV files behind the plots. The JSON keys are a contract for people
//! and scripts comparing runs (issue 5).
//!
//! How each figure is computed:
//! - `max_tracking_error_m[phase]`: the largest |x_EE - x_target| (position,
//!   world frame) over the phase's ticks.
//! - `base_travel_m[phase]`: the length of the base's path in the plane
//!   (sum of |Δ(x, y)| between ticks) over the phase.
//! - `limit_hits`: ticks on which any output limit clipped (torque, torque
//!   rate, base velocity or acceleration).
//! - `fig4_joint_range_rad[mode]`: per arm joint, max − min of q_i over the
//!   locomotion phase run in that mode.
//! - `fig5_tracking_noise_m[mode]`: over the manipulation phase run in that
//!   mode, the standard deviation of the position tracking error about its
//!   0.5 s centred moving average (the fluctuation, not the slow lag).
//! - `fig6_mean_*`, `fig7_min_*`: mean and minimum of sigma_min/sigma_max
//!   and of omega(q_r) over the door-opening phase run in that mode.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use serde::Serialize;

use crate::config::ModeName;

/// What the demo records each tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord {
    /// Time, s.
    pub t: f64,
    /// Mission phase index.
    pub phase: usize,
    /// The mode in force (the one being blended to).
    pub mode: ModeName,
    /// End-effector position, world frame.
    pub ee_world: [f64; 3],
    /// End-effector position in the robot frame (Sigma_R).
    pub ee_robot: [f64; 3],
    /// Target position, world frame.
    pub target_world: [f64; 3],
    /// Base x, y, yaw (world).
    pub base_pose: [f64; 3],
    /// Door angle, rad.
    pub door_angle: f64,
    /// Arm joint angles.
    pub q_arm: [f64; 7],
    /// sigma_min / sigma_max.
    pub manipulability: f64,
    /// omega(q_r), eq. (34).
    pub joint_limit_index: f64,
    /// Some output limit clipped on this tick.
    pub limit_hit: bool,
}

/// One phase in `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PhaseSummary {
    pub name: String,
    pub mode: String,
    pub start_s: f64,
    pub end_s: f64,
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub phases: Vec<PhaseSummary>,
    pub door_angle_deg: f64,
    pub max_tracking_error_m: BTreeMap<String, f64>,
    pub base_travel_m: BTreeMap<String, f64>,
    pub limit_hits: u64,
    pub faults: Vec<String>,
}

/// `comparisons.json`.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Comparisons {
    pub fig4_joint_range_rad: BTreeMap<String, [f64; 7]>,
    pub fig5_tracking_noise_m: BTreeMap<String, f64>,
    pub fig6_mean_manipulability: BTreeMap<String, f64>,
    pub fig6_mean_joint_limit_index: BTreeMap<String, f64>,
    pub fig7_min_manipulability: BTreeMap<String, f64>,
    pub fig7_min_joint_limit_index: BTreeMap<String, f64>,
}

/// The records of one run, with the phase names.
#[derive(Debug, Clone, Default)]
pub struct Recorder {
    pub phase_names: Vec<String>,
    pub records: Vec<TickRecord>,
    pub faults: Vec<String>,
}

fn dist2(a: &[f64], b: &[f64]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn dist3(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

/// Per-joint max − min.
pub fn joint_range(records: &[TickRecord]) -> [f64; 7] {
    let mut lo = [f64::INFINITY; 7];
    let mut hi = [f64::NEG_INFINITY; 7];
    for r in records {
        for i in 0..7 {
            lo[i] = lo[i].min(r.q_arm[i]);
            hi[i] = hi[i].max(r.q_arm[i]);
        }
    }
    let mut out = [0.0; 7];
    for i in 0..7 {
        out[i] = if records.is_empty() {
            0.0
        } else {
            hi[i] - lo[i]
        };
    }
    out
}

/// Standard deviation of the position tracking error about its centred
/// moving average over `window_s`.
pub fn tracking_noise(records: &[TickRecord], window_s: f64) -> f64 {
    let e: Vec<f64> = records
        .iter()
        .map(|r| dist3(&r.ee_world, &r.target_world))
        .collect();
    if e.len() < 3 {
        return 0.0;
    }
    let dt = (records[records.len() - 1].t - records[0].t) / (records.len() - 1) as f64;
    let half = if dt > 0.0 {
        ((window_s / dt) / 2.0).round().max(1.0) as usize
    } else {
        1
    };
    // Prefix sums for the moving average.
    let mut prefix = vec![0.0; e.len() + 1];
    for (i, v) in e.iter().enumerate() {
        prefix[i + 1] = prefix[i] + v;
    }
    let mut acc = 0.0;
    for i in 0..e.len() {
        let a = i.saturating_sub(half);
        let b = (i + half + 1).min(e.len());
        let mean = (prefix[b] - prefix[a]) / (b - a) as f64;
        acc += (e[i] - mean).powi(2);
    }
    (acc / e.len() as f64).sqrt()
}

impl Recorder {
    /// A recorder for a mission with these phase names.
    pub fn new(phase_names: Vec<String>) -> Recorder {
        Recorder {
            phase_names,
            records: Vec::new(),
            faults: Vec::new(),
        }
    }

    /// The records of phase `i`.
    pub fn phase(&self, i: usize) -> Vec<TickRecord> {
        self.records
            .iter()
            .filter(|r| r.phase == i)
            .copied()
            .collect()
    }

    /// The figures of `summary.json`.
    pub fn summary(&self) -> Summary {
        let mut phases = Vec::new();
        let mut max_err = BTreeMap::new();
        let mut travel = BTreeMap::new();
        for (i, name) in self.phase_names.iter().enumerate() {
            let recs = self.phase(i);
            let (Some(first), Some(last)) = (recs.first(), recs.last()) else {
                continue;
            };
            phases.push(PhaseSummary {
                name: name.clone(),
                mode: first.mode.as_str().to_string(),
                start_s: first.t,
                end_s: last.t,
            });
            let e = recs
                .iter()
                .map(|r| dist3(&r.ee_world, &r.target_world))
                .fold(0.0, f64::max);
            max_err.insert(name.clone(), e);
            let d: f64 = recs
                .windows(2)
                .map(|w| dist2(&w[0].base_pose, &w[1].base_pose))
                .sum();
            travel.insert(name.clone(), d);
        }
        Summary {
            phases,
            door_angle_deg: self
                .records
                .last()
                .map_or(0.0, |r| r.door_angle.to_degrees()),
            max_tracking_error_m: max_err,
            base_travel_m: travel,
            limit_hits: self.records.iter().filter(|r| r.limit_hit).count() as u64,
            faults: self.faults.clone(),
        }
    }

    /// Write the per-tick figures (Fig. 3's data) as CSV.
    pub fn write_csv(&self, path: &Path) -> std::io::Result<()> {
        let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
        writeln!(
            f,
            "t_s,phase,mode,ee_world_x,ee_world_y,ee_world_z,ee_robot_x,ee_robot_y,ee_robot_z,\
             target_x,target_y,target_z,base_x,base_y,base_yaw,door_angle_rad,\
             q1,q2,q3,q4,q5,q6,q7,manipulability,joint_limit_index,limit_hit"
        )?;
        for r in &self.records {
            write!(
                f,
                "{},{},{}",
                r.t,
                self.phase_names.get(r.phase).map_or("", |s| s),
                r.mode
            )?;
            for v in r
                .ee_world
                .iter()
                .chain(&r.ee_robot)
                .chain(&r.target_world)
                .chain(&r.base_pose)
                .chain(std::iter::once(&r.door_angle))
                .chain(&r.q_arm)
                .chain([&r.manipulability, &r.joint_limit_index])
            {
                write!(f, ",{v}")?;
            }
            writeln!(f, ",{}", r.limit_hit as u8)?;
        }
        f.flush()
    }
}

/// Write `value` as pretty JSON to `path`.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(std::io::Error::other)?;
    std::fs::write(path, text + "\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(t: f64, phase: usize, mode: ModeName) -> TickRecord {
        TickRecord {
            t,
            phase,
            mode,
            ee_world: [0.0; 3],
            ee_robot: [0.0; 3],
            target_world: [0.0; 3],
            base_pose: [0.0; 3],
            door_angle: 0.0,
            q_arm: [0.0; 7],
            manipulability: 0.5,
            joint_limit_index: -0.1,
            limit_hit: false,
        }
    }

    #[test]
    fn summary_has_the_contract_keys_and_figures() {
        let mut r = Recorder::new(vec!["locomotion".into(), "reach".into()]);
        for k in 0..=100 {
            let t = k as f64 * 0.01;
            let mut x = rec(t, 0, ModeName::Locomotion);
            x.base_pose = [t, 0.0, 0.0]; // 1 m in 1 s
            x.ee_world = [t + 0.6, 0.0, 0.9];
            x.target_world = [t + 0.6 + if k == 50 { 0.03 } else { 0.01 }, 0.0, 0.9];
            r.records.push(x);
        }
        for k in 101..=200 {
            let mut x = rec(k as f64 * 0.01, 1, ModeName::Manipulation);
            x.base_pose = [1.0, 0.0, 0.0];
            x.limit_hit = k % 50 == 0;
            x.door_angle = 0.5;
            r.records.push(x);
        }
        r.faults.push("drive 2 heartbeat lost".into());
        let s = r.summary();
        let v = serde_json::to_value(&s).unwrap();
        for k in [
            "phases",
            "door_angle_deg",
            "max_tracking_error_m",
            "base_travel_m",
            "limit_hits",
            "faults",
        ] {
            assert!(v.get(k).is_some(), "{k}");
        }
        assert_eq!(v["phases"][0]["name"], "locomotion");
        assert_eq!(v["phases"][1]["mode"], "manipulation");
        assert_eq!(v["phases"][1]["start_s"], 1.01);
        assert!((s.max_tracking_error_m["locomotion"] - 0.03).abs() < 1e-12);
        assert!((s.base_travel_m["locomotion"] - 1.0).abs() < 1e-9);
        assert_eq!(s.base_travel_m["reach"], 0.0);
        assert_eq!(s.limit_hits, 2);
        assert!((s.door_angle_deg - 0.5f64.to_degrees()).abs() < 1e-12);
        assert_eq!(s.faults, vec!["drive 2 heartbeat lost".to_string()]);
    }

    #[test]
    fn comparisons_have_the_contract_keys() {
        let c = Comparisons::default();
        let v = serde_json::to_value(&c).unwrap();
        for k in [
            "fig4_joint_range_rad",
            "fig5_tracking_noise_m",
            "fig6_mean_manipulability",
            "fig6_mean_joint_limit_index",
            "fig7_min_manipulability",
            "fig7_min_joint_limit_index",
        ] {
            assert!(v.get(k).is_some(), "{k}");
        }
    }

    #[test]
    fn joint_range_and_tracking_noise() {
        let mut rs = Vec::new();
        for k in 0..1000 {
            let t = k as f64 * 0.001;
            let mut r = rec(t, 0, ModeName::Clm);
            r.q_arm[1] = (t * 6.0).sin() * 0.2;
            // A slow lag of 1 cm plus a +-2 mm square ripple at 250 Hz.
            let ripple = if k % 4 < 2 { 0.002 } else { -0.002 };
            r.target_world = [0.0, 0.0, 0.0];
            r.ee_world = [0.01 + ripple, 0.0, 0.0];
            rs.push(r);
        }
        let range = joint_range(&rs);
        assert!((range[1] - 0.4).abs() < 1e-3, "{}", range[1]);
        assert_eq!(range[0], 0.0);
        let n = tracking_noise(&rs, 0.5);
        assert!((n - 0.002).abs() < 2e-4, "{n}");
        // Without ripple there is no noise, whatever the lag.
        for r in &mut rs {
            r.ee_world = [0.01, 0.0, 0.0];
        }
        assert!(tracking_noise(&rs, 0.5) < 1e-12);
    }

    #[test]
    fn csv_has_a_header_and_a_row_per_tick() {
        let mut r = Recorder::new(vec!["a".into()]);
        r.records.push(rec(0.0, 0, ModeName::Mlm));
        r.records.push(rec(0.001, 0, ModeName::Mlm));
        let p = std::env::temp_dir().join(format!("moca-report-{}.csv", std::process::id()));
        r.write_csv(&p).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<_> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        let cols = lines[0].split(',').count();
        assert!(lines[1..].iter().all(|l| l.split(',').count() == cols));
        assert!(lines[1].starts_with("0,a,mlm,"));
    }
}
