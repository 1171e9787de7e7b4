//! Scenario files (TOML): where the base and the arm start, the door, the
//! wheels' lag, noise and slip, friction, and the seed.
//!
//! Every section and field is optional except `arm.q`; missing ones take the
//! defaults of the world's parameter structs. Unknown fields are errors (a
//! typo must not silently fall back to a default). Errors name the file, the
//! field (its dotted path) and the reason, with the line and column when the
//! TOML parser knows them.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::world::{ArmParams, DoorParams, GraspParams, Mecanum, WheelParams};

/// The shipped door scenario of Sec. IV (`sim/scenarios/door.toml`).
pub const DOOR_TOML: &str = include_str!("../scenarios/door.toml");

/// Where the base starts and how its wheels behave.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BaseSection {
    /// Initial x (m) in the world.
    pub x: f64,
    /// Initial y (m).
    pub y: f64,
    /// Initial yaw (rad).
    pub yaw: f64,
    /// Wheel drives, noise and slip.
    pub wheels: WheelParams,
    /// Mecanum geometry.
    pub mecanum: Mecanum,
}

impl Default for BaseSection {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
            wheels: WheelParams::default(),
            mecanum: Mecanum::default(),
        }
    }
}

/// Where the arm starts and its physics.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmSection {
    /// Initial joint positions (rad).
    pub q: [f64; 7],
    /// Initial joint velocities (rad/s).
    #[serde(default)]
    pub dq: [f64; 7],
    /// Viscous friction (Nm s/rad) per joint.
    #[serde(default = "default_friction")]
    pub friction: [f64; 7],
    /// FCI gravity compensation (keep true; false is a physics-test mode).
    #[serde(default = "default_true")]
    pub gravity_compensation: bool,
    /// tau_ext_hat_filtered low-pass cut-off (Hz).
    #[serde(default = "default_cutoff")]
    pub tau_ext_cutoff_hz: f64,
    /// Reflex on torque / torque-rate / velocity violations, as the real arm does.
    #[serde(default)]
    pub reflex_on_limit_violation: bool,
    /// Physics sub-steps per tick.
    #[serde(default = "default_substeps")]
    pub substeps: u32,
    /// Hard joint stops with reflex (keep true; false is a physics-test mode).
    #[serde(default = "default_true")]
    pub joint_limits: bool,
    /// The base's acceleration and turning act on the arm (keep true).
    #[serde(default = "default_true")]
    pub base_inertial_effects: bool,
}

fn default_friction() -> [f64; 7] {
    ArmParams::default().friction
}
fn default_true() -> bool {
    true
}
fn default_cutoff() -> f64 {
    ArmParams::default().tau_ext_cutoff_hz
}
fn default_substeps() -> u32 {
    1
}

impl ArmSection {
    /// A section with `q` and every other field at its default.
    pub fn at(q: [f64; 7]) -> Self {
        let p = ArmParams::default();
        Self {
            q,
            dq: [0.0; 7],
            friction: p.friction,
            gravity_compensation: p.gravity_compensation,
            tau_ext_cutoff_hz: p.tau_ext_cutoff_hz,
            reflex_on_limit_violation: p.reflex_on_limit_violation,
            substeps: p.substeps,
            joint_limits: p.joint_limits,
            base_inertial_effects: p.base_inertial_effects,
        }
    }

    /// The arm parameters of this section.
    pub fn params(&self) -> ArmParams {
        ArmParams {
            friction: self.friction,
            gravity_compensation: self.gravity_compensation,
            tau_ext_cutoff_hz: self.tau_ext_cutoff_hz,
            reflex_on_limit_violation: self.reflex_on_limit_violation,
            substeps: self.substeps,
            joint_limits: self.joint_limits,
            base_inertial_effects: self.base_inertial_effects,
        }
    }
}

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// A name for logs.
    #[serde(default)]
    pub name: String,
    /// Seed of the wheel noise and slip.
    #[serde(default)]
    pub seed: u64,
    /// The base.
    #[serde(default)]
    pub base: BaseSection,
    /// The arm.
    pub arm: ArmSection,
    /// The door.
    #[serde(default)]
    pub door: DoorParams,
    /// The grasp coupling.
    #[serde(default)]
    pub grasp: GraspParams,
}

/// A scenario error: which file, which field, why.
#[derive(Debug, Clone, PartialEq)]
pub enum ScenarioError {
    /// The file could not be read.
    Io {
        /// The file.
        file: PathBuf,
        /// The OS's reason.
        reason: String,
    },
    /// The TOML is malformed or a field has the wrong type or name.
    Parse {
        /// The file (or the label given to [`Scenario::from_toml_str`]).
        file: PathBuf,
        /// Dotted path of the field (empty when the TOML itself is malformed).
        field: String,
        /// Line and column (1-based), when known.
        position: Option<(usize, usize)>,
        /// What is wrong.
        reason: String,
    },
    /// A value parses but makes no sense.
    Invalid {
        /// The file.
        file: PathBuf,
        /// Dotted path of the field.
        field: String,
        /// What is wrong.
        reason: String,
    },
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ScenarioError::Io { file, reason } => {
                write!(f, "scenario {}: cannot read: {reason}", file.display())
            }
            ScenarioError::Parse {
                file,
                field,
                position,
                reason,
            } => {
                write!(f, "scenario {}", file.display())?;
                if let Some((l, c)) = position {
                    write!(f, ":{l}:{c}")?;
                }
                if !field.is_empty() {
                    write!(f, ": field `{field}`")?;
                }
                write!(f, ": {reason}")
            }
            ScenarioError::Invalid {
                file,
                field,
                reason,
            } => write!(f, "scenario {}: field `{field}`: {reason}", file.display()),
        }
    }
}

impl std::error::Error for ScenarioError {}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

impl Scenario {
    /// The shipped door scenario of Sec. IV.
    pub fn door() -> Scenario {
        // The shipped file is parsed and validated by a test.
        Self::from_toml_str(DOOR_TOML, "sim/scenarios/door.toml")
            .unwrap_or_else(|_| Self::with_arm(ArmSection::at(DOOR_Q0)))
    }

    /// A scenario with default base, door and grasp, and the given arm section.
    pub fn with_arm(arm: ArmSection) -> Scenario {
        Scenario {
            name: String::new(),
            seed: 0,
            base: BaseSection::default(),
            arm,
            door: DoorParams::default(),
            grasp: GraspParams::default(),
        }
    }

    /// Reads and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::Io {
            file: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn from_toml_str(text: &str, file: impl AsRef<Path>) -> Result<Scenario, ScenarioError> {
        let file = file.as_ref().to_path_buf();
        let de = toml::Deserializer::new(text);
        let s: Scenario = serde_path_to_error::deserialize(de).map_err(|e| {
            let field = e.path().to_string();
            let inner = e.into_inner();
            ScenarioError::Parse {
                file: file.clone(),
                field: if field == "." { String::new() } else { field },
                position: inner.span().map(|s| line_col(text, s.start)),
                reason: inner.message().trim().to_string(),
            }
        })?;
        s.validate()
            .map_err(|(field, reason)| ScenarioError::Invalid {
                file,
                field,
                reason,
            })?;
        Ok(s)
    }

    /// Range checks; returns the field and the reason of the first problem.
    pub fn validate(&self) -> Result<(), (String, String)> {
        fn fin(field: &str, x: f64) -> Result<(), (String, String)> {
            if x.is_finite() {
                Ok(())
            } else {
                Err((field.to_string(), format!("{x} is not a finite number")))
            }
        }
        fn pos(field: &str, x: f64) -> Result<(), (String, String)> {
            fin(field, x)?;
            if x > 0.0 {
                Ok(())
            } else {
                Err((field.to_string(), format!("{x} must be positive")))
            }
        }
        fn nonneg(field: &str, x: f64) -> Result<(), (String, String)> {
            fin(field, x)?;
            if x >= 0.0 {
                Ok(())
            } else {
                Err((field.to_string(), format!("{x} must not be negative")))
            }
        }
        let b = &self.base;
        fin("base.x", b.x)?;
        fin("base.y", b.y)?;
        fin("base.yaw", b.yaw)?;
        let w = &b.wheels;
        nonneg("base.wheels.time_constant", w.time_constant)?;
        pos("base.wheels.accel_limit", w.accel_limit)?;
        if w.counts_per_rev == 0 {
            return Err((
                "base.wheels.counts_per_rev".into(),
                "must be at least 1".into(),
            ));
        }
        nonneg("base.wheels.velocity_noise_std", w.velocity_noise_std)?;
        pos(
            "base.wheels.velocity_noise_ref_speed",
            w.velocity_noise_ref_speed,
        )?;
        nonneg("base.wheels.velocity_noise_tau", w.velocity_noise_tau)?;
        nonneg("base.wheels.slip_std", w.slip_std)?;
        nonneg("base.wheels.slip_mean", w.slip_mean)?;
        if w.slip_mean >= 1.0 {
            return Err((
                "base.wheels.slip_mean".into(),
                format!("{} must be below 1", w.slip_mean),
            ));
        }
        pos("base.mecanum.radius", b.mecanum.radius)?;
        pos("base.mecanum.lx", b.mecanum.lx)?;
        pos("base.mecanum.ly", b.mecanum.ly)?;
        let a = &self.arm;
        for i in 0..7 {
            fin(&format!("arm.q[{i}]"), a.q[i])?;
            fin(&format!("arm.dq[{i}]"), a.dq[i])?;
            nonneg(&format!("arm.friction[{i}]"), a.friction[i])?;
        }
        nonneg("arm.tau_ext_cutoff_hz", a.tau_ext_cutoff_hz)?;
        if a.substeps == 0 || a.substeps > 100 {
            return Err((
                "arm.substeps".into(),
                format!("{} must be in 1..=100", a.substeps),
            ));
        }
        let d = &self.door;
        fin("door.hinge[0]", d.hinge[0])?;
        fin("door.hinge[1]", d.hinge[1])?;
        fin("door.closed_yaw", d.closed_yaw)?;
        if d.opening_sign != 1.0 && d.opening_sign != -1.0 {
            return Err((
                "door.opening_sign".into(),
                format!("{} must be 1 or -1", d.opening_sign),
            ));
        }
        pos("door.width", d.width)?;
        pos("door.handle_height", d.handle_height)?;
        nonneg("door.handle_offset", d.handle_offset)?;
        if d.handle_offset >= d.width {
            return Err((
                "door.handle_offset".into(),
                format!(
                    "{} must be less than door.width {}",
                    d.handle_offset, d.width
                ),
            ));
        }
        fin("door.handle_standoff", d.handle_standoff)?;
        pos("door.inertia", d.inertia)?;
        nonneg("door.damping", d.damping)?;
        nonneg("door.spring", d.spring)?;
        fin("door.spring_rest_angle", d.spring_rest_angle)?;
        fin("door.min_angle", d.min_angle)?;
        fin("door.max_angle", d.max_angle)?;
        if d.max_angle <= d.min_angle {
            return Err((
                "door.max_angle".into(),
                format!("{} must exceed door.min_angle {}", d.max_angle, d.min_angle),
            ));
        }
        fin("door.initial_angle", d.initial_angle)?;
        if d.initial_angle < d.min_angle || d.initial_angle > d.max_angle {
            return Err((
                "door.initial_angle".into(),
                format!("{} is outside [min_angle, max_angle]", d.initial_angle),
            ));
        }
        let g = &self.grasp;
        pos("grasp.tolerance", g.tolerance)?;
        nonneg("grasp.stiffness", g.stiffness)?;
        nonneg("grasp.damping", g.damping)?;
        Ok(())
    }
}

/// The door scenario's initial arm configuration (rad).
pub const DOOR_Q0: [f64; 7] = [0.0, -0.3, 0.0, -2.0, 0.0, 1.9, 0.785];
