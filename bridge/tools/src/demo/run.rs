//! One in-process mission run: the core against the sim's world.

use std::path::Path;

use controller::model::Model;
use moca_scenario::Scenario;
use moca_world::{ArmCommand, RobotMode, World};

use super::DemoError;
use moca_config::{Config, Mode};
use moca_core::drives::N_DRIVES;
use moca_core::mission::Gripper;
use moca_core::safety::NoPin;
use moca_core::tick::{ArmState, Core, CoreEvent, TickInput};

/// The sim's arm status as the core reads it: the driver stamps it `utime`, the arm's own
/// clock says `robot_utime` (µs; in-process both are the sim's time).
pub fn arm_state(world: &World, utime: i64, robot_utime: i64) -> ArmState {
    let st = world.arm_status();
    ArmState {
        q: st.q,
        dq: st.dq,
        tau_ext: ArmState::tau_ext_from_franka(&st.tau_ext_hat_filtered),
        accepts_torque: matches!(st.robot_mode, RobotMode::Idle | RobotMode::Move),
        robot_mode: st.robot_mode.as_i8(),
        utime,
        robot_utime,
    }
}

/// The mission as shipped, or with phases run in another mode, or cut short.
#[derive(Debug, Clone)]
pub struct MissionVariant {
    /// Mission text (TOML).
    pub toml: String,
    /// (phase index, mode) replacements.
    pub modes: Vec<(usize, Mode)>,
    /// Keep only the first `n` phases.
    pub phases: Option<usize>,
}

impl MissionVariant {
    /// The mission as written.
    pub fn new(toml: &str) -> Self {
        MissionVariant {
            toml: toml.to_string(),
            modes: Vec::new(),
            phases: None,
        }
    }

    /// Run phase `index` in `mode` and stop after it.
    pub fn phase_in(toml: &str, index: usize, mode: Mode) -> Self {
        MissionVariant {
            toml: toml.to_string(),
            modes: vec![(index, mode)],
            phases: Some(index + 1),
        }
    }

    /// The mission text with the replacements (edited with `toml_edit`, so
    /// comments and every other value stay as written).
    pub fn text(&self) -> Result<String, DemoError> {
        if self.modes.is_empty() && self.phases.is_none() {
            return Ok(self.toml.clone());
        }
        let mut doc: toml_edit::DocumentMut = self
            .toml
            .parse()
            .map_err(|e| DemoError::Mission(format!("{e}")))?;
        let phases = doc
            .get_mut("phase")
            .and_then(|p| p.as_array_of_tables_mut())
            .ok_or_else(|| DemoError::Mission("the mission has no [[phase]]".into()))?;
        for &(i, m) in &self.modes {
            let t = phases
                .get_mut(i)
                .ok_or_else(|| DemoError::Mission(format!("no phase[{i}]")))?;
            t["mode"] = toml_edit::value(m.name());
        }
        if let Some(n) = self.phases {
            while phases.len() > n {
                phases.remove(phases.len() - 1);
            }
        }
        Ok(doc.to_string())
    }
}

/// Run options.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// One line per phase on stderr.
    pub progress: bool,
    /// Give up after this much simulated time, s.
    pub max_s: f64,
    /// Record every n-th tick (1: every tick).
    pub record_every: usize,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            progress: false,
            max_s: 120.0,
            record_every: 1,
        }
    }
}

/// One phase of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseRecord {
    pub name: String,
    pub mode: Mode,
    pub start_s: f64,
    pub end_s: f64,
}

/// One recorded tick (ground truth from the sim, indices from the controller).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Time, s.
    pub t: f64,
    /// Mission phase index.
    pub phase: usize,
    /// TCP position, world.
    pub ee_world: [f64; 3],
    /// TCP position in the robot frame (at the base, on the floor, yaw of the base).
    pub ee_robot: [f64; 3],
    /// Target TCP position, world.
    pub target: [f64; 3],
    /// Base pose x, y, yaw (ground truth).
    pub base: [f64; 3],
    /// Base pose as the odometry believes it.
    pub odometry: [f64; 3],
    /// Arm joints.
    pub q: [f64; 7],
    /// sigma_min / sigma_max.
    pub manipulability: f64,
    /// omega(q_r).
    pub joint_limit_index: f64,
    /// Door angle, rad.
    pub door_angle: f64,
    /// |contact force|, N.
    pub contact_force: f64,
    /// Blend factor s.
    pub blend: f64,
    /// Limit flags of the tick (`wholebody_status.LIMIT_*`).
    pub limit_flags: i32,
    /// The controller ran this tick (running, no fault): the indices are its own, not the
    /// zeros a stopped core reports.
    pub controlled: bool,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct Run {
    /// The mission text run.
    pub mission: String,
    pub samples: Vec<Sample>,
    pub phases: Vec<PhaseRecord>,
    /// Fault reasons (core faults, failed grasps, mission failures, timeout).
    pub faults: Vec<String>,
    /// The mission completed.
    pub done: bool,
    /// Final door angle, deg.
    pub door_angle_deg: f64,
    /// Controller limit hits (ticks) + sim violations.
    pub limit_hits: u64,
    /// Ticks run.
    pub ticks: u64,
}

impl Run {
    /// End time, s.
    pub fn end_s(&self) -> f64 {
        self.ticks as f64 * 1e-3
    }

    /// The record of phase `name`.
    pub fn phase(&self, name: &str) -> Option<&PhaseRecord> {
        self.phases.iter().find(|p| p.name == name)
    }

    /// The samples of phase `index`.
    pub fn phase_samples(&self, index: usize) -> impl Iterator<Item = &Sample> {
        self.samples.iter().filter(move |s| s.phase == index)
    }
}

/// Run `variant` of the mission against the world of `scenario`, 1 kHz, until
/// it completes, fails, faults or `opts.max_s` passes: each tick reads the world into the
/// tick's input, runs the core, records what it did and steps the world with its outputs.
#[allow(clippy::manual_is_multiple_of)] // is_multiple_of needs Rust 1.87; the MSRV is 1.80
pub fn run_mission(
    cfg: &Config,
    model: &Model,
    scenario: &Scenario,
    variant: &MissionVariant,
    opts: &RunOptions,
) -> Result<Run, DemoError> {
    let text = variant.text()?;
    let (mut core, mut world, names) = set_up(cfg, model, scenario, &text)?;
    let divider = cfg.can.base_divider.max(1) as u64;
    let max_ticks = (opts.max_s * 1000.0) as u64;
    let every = opts.record_every.max(1) as u64;
    let mut rec = Recorder::new(names, (max_ticks / every) as usize / 2, opts.progress);
    let mut input = TickInput::new(cfg.drives().node_ids);
    let mut wheel_cmd = [0.0; N_DRIVES];
    let mut tick: u64 = 0;
    let wall = std::time::Instant::now();
    while tick < max_ticks {
        let now_us = tick * 1000;
        read_world(&world, &mut input, now_us, tick % divider == 0);
        // The world's model is at the state it reports: the core reuses its arm part.
        let out = core.tick_reusing(&input, now_us, Some(world.data()));
        let t = tick as f64 * 1e-3;
        rec.on_events(&out.events, t);
        rec.apply_gripper(&mut world, out.gripper);
        if out.base_due {
            wheel_cmd = out.wheel_targets;
        }
        let cmd = ArmCommand { tau: out.tau };
        if out.arm_active {
            let _ = world.step(&cmd, &wheel_cmd, 1e-3);
        } else {
            let _ = world.step_missed(&wheel_cmd, 1e-3);
        }
        if tick % every == 0 {
            rec.sample(&world, &out.telemetry, t);
        }
        rec.watch_reflex(&world, t);
        tick += 1;
        if rec.finished() {
            break;
        }
    }
    Ok(rec.finish(text, &core, &world, tick, opts, wall))
}

/// The core of the demo: no e-stop, no enable line.
type DemoCore = Core<NoPin, NoPin>;

/// The mission of `text`, the world of `scenario` and a started core on them, and the
/// mission's phase names.
fn set_up(
    cfg: &Config,
    model: &Model,
    scenario: &Scenario,
    text: &str,
) -> Result<(DemoCore, World, Vec<String>), DemoError> {
    let mission = moca_config::mission::from_toml_str(text, Path::new("config/missions/door.toml"))
        .map_err(|e| DemoError::Mission(e.to_string()))?;
    let names: Vec<String> = (0..mission.len())
        .map(|i| mission.phase_name(i).to_string())
        .collect();
    let modes: Vec<Mode> = mission.spec().phases.iter().map(|p| p.mode).collect();
    let world = World::new(model.clone(), &scenario.world())
        .map_err(|e| DemoError::Scenario(e.to_string()))?;
    let b = &scenario.base;
    let mut ccfg = cfg.controller_config(moca_config::Mode::default());
    ccfg.initial_mode = modes.first().copied().unwrap_or(Mode::Locomotion);
    let mut core = Core::new(
        &cfg.core_params(),
        model.clone(),
        ccfg,
        Some(mission),
        NoPin,
        NoPin,
        [b.x, b.y, b.yaw],
    )
    .map_err(|e| DemoError::Core(e.to_string()))?;
    core.start(0).map_err(|e| DemoError::Core(e.to_string()))?;
    Ok((core, world, names))
}

/// The world as the tick reads it: the arm status, the wheel velocities on a base tick, the
/// door's angle.
fn read_world(world: &World, input: &mut TickInput, now_us: u64, base_tick: bool) {
    input.arm = Some(arm_state(world, now_us as i64, now_us as i64));
    input.base.wheel_velocities = if base_tick {
        Some(world.wheel_velocities())
    } else {
        None
    };
    // The sim is the door's angle sensor (a real robot may estimate it from the hand).
    input.door_angle_rad = Some(world.door().angle());
}

/// What a run records as it goes: phases, samples, faults.
struct Recorder {
    names: Vec<String>,
    samples: Vec<Sample>,
    phases: Vec<PhaseRecord>,
    faults: Vec<String>,
    done: bool,
    cur_phase: usize,
    reflex_seen: Option<moca_world::ReflexReason>,
    progress: bool,
}

impl Recorder {
    /// Nothing recorded yet; room for `capacity` samples.
    fn new(names: Vec<String>, capacity: usize, progress: bool) -> Recorder {
        Recorder {
            names,
            samples: Vec::with_capacity(capacity),
            phases: Vec::new(),
            faults: Vec::new(),
            done: false,
            cur_phase: 0,
            reflex_seen: None,
            progress,
        }
    }

    /// The tick's events at time `t`: phase records, completion, faults.
    fn on_events(&mut self, events: &[CoreEvent], t: f64) {
        for e in events {
            match e {
                CoreEvent::PhaseStarted { index, mode } => self.phase_started(*index, *mode, t),
                CoreEvent::MissionDone => self.done = true,
                CoreEvent::MissionFailed(f) => self.faults.push(format!("mission: {f}")),
                CoreEvent::Fault(f) => self.faults.push(format!("fault: {f}")),
                CoreEvent::Controller(s) => {
                    if self.faults.len() < 16 {
                        self.faults.push(format!("controller: {s:?}"));
                    }
                }
                CoreEvent::CommandRefused(why) => {
                    self.faults.push(format!("command refused: {why}"))
                }
                CoreEvent::ArmStatusReturned { gap_us } => self
                    .faults
                    .push(format!("arm status back after {gap_us} us")),
                CoreEvent::Resumed | CoreEvent::ResumeRefused(_) => {}
            }
        }
    }

    /// Phase `index` started at `t`: the last phase ends, a new record starts.
    fn phase_started(&mut self, index: usize, mode: Mode, t: f64) {
        if let Some(last) = self.phases.last_mut() {
            last.end_s = t;
        }
        self.cur_phase = index;
        self.phases.push(PhaseRecord {
            name: self.names.get(index).cloned().unwrap_or_default(),
            mode,
            start_s: t,
            end_s: t,
        });
        if self.progress {
            eprintln!(
                "moca demo: {:7.3} s  phase {} '{}' ({})",
                t,
                index,
                self.names.get(index).map_or("?", |s| s.as_str()),
                mode
            );
        }
    }

    /// The gripper command, to the world's grasp (a failed grasp is a fault of the run).
    fn apply_gripper(&mut self, world: &mut World, gripper: Option<Gripper>) {
        match gripper {
            Some(Gripper::Closed) => {
                if let Err(e) = world.grasp() {
                    self.faults.push(format!("gripper: {e}"));
                }
            }
            Some(Gripper::Open) => {
                let _ = world.release();
            }
            None => {}
        }
    }

    /// One sample at `t`: the world's truth and the tick's telemetry.
    fn sample(&mut self, world: &World, tel: &protocol::lcm::moca::WholebodyStatus, t: f64) {
        let g = world.ground_truth();
        let p = g.ee_pose.translation.vector;
        let bp = g.base_pose;
        let (s, c) = bp.yaw.sin_cos();
        let (dx, dy) = (p.x - bp.x, p.y - bp.y);
        let f = g.contact_wrench;
        self.samples.push(Sample {
            t: t + 1e-3,
            phase: self.cur_phase,
            ee_world: [p.x, p.y, p.z],
            ee_robot: [c * dx + s * dy, -s * dx + c * dy, p.z],
            target: tel.ee_target_position,
            base: [bp.x, bp.y, bp.yaw],
            odometry: tel.base_pose,
            q: world.arm_status().q,
            manipulability: tel.manipulability,
            joint_limit_index: tel.joint_limit_index,
            door_angle: g.door_angle,
            contact_force: (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt(),
            blend: tel.blend,
            limit_flags: tel.limit_flags,
            controlled: tel.run_state == protocol::lcm::moca::WholebodyStatus::RUN_RUNNING
                && tel.fault_flags == 0,
        });
    }

    /// The first reflex of the sim's arm is a fault of the run.
    fn watch_reflex(&mut self, world: &World, t: f64) {
        if self.reflex_seen.is_none() {
            if let Some(r) = world.arm().reflex_reason() {
                self.reflex_seen = Some(r);
                self.faults
                    .push(format!("sim: arm reflex at {:.3} s: {r:?}", t));
            }
        }
    }

    /// The mission completed, failed or faulted: the run ends.
    fn finished(&self) -> bool {
        self.done
            || self
                .faults
                .iter()
                .any(|f| f.starts_with("mission") || f.starts_with("fault"))
    }

    /// The finished run after `ticks` ticks (progress on stderr when asked).
    fn finish(
        mut self,
        text: String,
        core: &DemoCore,
        world: &World,
        ticks: u64,
        opts: &RunOptions,
        wall: std::time::Instant,
    ) -> Run {
        let t_end = ticks as f64 * 1e-3;
        if let Some(last) = self.phases.last_mut() {
            last.end_s = t_end;
        }
        if !self.done && self.faults.is_empty() {
            self.faults.push(format!(
                "timeout: the mission did not complete in {:.0} s",
                opts.max_s
            ));
        }
        let v = world.arm().violation_counts();
        let limit_hits = core.limit_counts().total()
            + v.joint_position
            + v.joint_velocity
            + v.torque
            + v.torque_rate;
        let door_angle_deg = world.door().angle().to_degrees();
        if opts.progress && limit_hits > 0 {
            eprintln!(
                "moca demo: limit hits: controller {:?}, sim {:?}",
                core.limit_counts(),
                v
            );
        }
        if opts.progress {
            eprintln!(
                "moca demo: {:7.3} s  {} (door at {:.1} deg, {:.2} s wall)",
                t_end,
                if self.done {
                    "mission complete"
                } else {
                    "mission stopped"
                },
                door_angle_deg,
                wall.elapsed().as_secs_f64()
            );
        }
        Run {
            mission: text,
            samples: self.samples,
            phases: self.phases,
            faults: self.faults,
            done: self.done,
            door_angle_deg,
            limit_hits,
            ticks,
        }
    }
}
