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

use moca_world::{
    ArmParams, BasePose, DoorParams, GraspParams, Mecanum, PushParams, WheelParams, WorldParams,
};

/// The shipped door scenario of Sec. IV (`sim/scenarios/door.toml`).
pub const DOOR_TOML: &str = include_str!("../../scenarios/door.toml");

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

/// The wheel names, in the drives' order (FL FR RL RR), as in the bridge's configuration.
pub const WHEEL_NAMES: [&str; 4] = ["front_left", "front_right", "rear_left", "rear_right"];

/// One virtual drive's identity (CiA 301 0x1018:01..04); a missing field keeps the sim's
/// default (`sim::drive::DriveIdentity`: vendor-id 0, product code 0x04020001, revision
/// 0x00010000, serial number = node-id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DriveIdentitySection {
    /// 0x1018:01 vendor-id.
    pub vendor_id: Option<u32>,
    /// 0x1018:02 product code.
    pub product_code: Option<u32>,
    /// 0x1018:03 revision number.
    pub revision: Option<u32>,
    /// 0x1018:04 serial number.
    pub serial_number: Option<u32>,
    /// 0x6502 supported drive modes (CiA 402 bits: 0x4 profile velocity, 0x100 cyclic
    /// synchronous velocity; default 0x104, both): e.g. 0x4 for a drive without CSV.
    pub supported_drive_modes: Option<u32>,
}

impl DriveIdentitySection {
    /// These fields, each missing one taken from `all`.
    pub fn or(&self, all: &DriveIdentitySection) -> DriveIdentitySection {
        DriveIdentitySection {
            vendor_id: self.vendor_id.or(all.vendor_id),
            product_code: self.product_code.or(all.product_code),
            revision: self.revision.or(all.revision),
            serial_number: self.serial_number.or(all.serial_number),
            supported_drive_modes: self.supported_drive_modes.or(all.supported_drive_modes),
        }
    }
}

/// `[drives]`: the virtual CiA 402 drives' identity and supported drive modes, for every drive (the fields of
/// [`DriveIdentitySection`] here) and per wheel (`[drives.front_left]`, ...), and a swapped
/// cable: `swap_identities = ["front_left", "front_right"]` gives those two drives each
/// other's identity (the drive at the front left's node-id is the front right's), as when two
/// drives' cables or node-id switches are swapped.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DrivesSection {
    // For every drive: [`DriveIdentitySection`]'s fields, written out again because serde's
    // `flatten` cannot be combined with `deny_unknown_fields` (a misspelt key must stay an
    // error naming it); [`Self::identities`] puts them back into one.
    pub vendor_id: Option<u32>,
    pub product_code: Option<u32>,
    pub revision: Option<u32>,
    pub serial_number: Option<u32>,
    pub supported_drive_modes: Option<u32>,
    pub front_left: DriveIdentitySection,
    pub front_right: DriveIdentitySection,
    pub rear_left: DriveIdentitySection,
    pub rear_right: DriveIdentitySection,
    /// Two wheel names whose drives swap identities (none by default).
    pub swap_identities: Option<[String; 2]>,
    /// Injections, in any order; each applies once, at its time.
    pub inject: Vec<DriveInjection>,
}

impl DrivesSection {
    /// The identity fields of each wheel's drive (FL FR RL RR), the swap applied.
    pub fn identities(&self) -> [DriveIdentitySection; 4] {
        let all = DriveIdentitySection {
            vendor_id: self.vendor_id,
            product_code: self.product_code,
            revision: self.revision,
            serial_number: self.serial_number,
            supported_drive_modes: self.supported_drive_modes,
        };
        let mut out = [
            self.front_left,
            self.front_right,
            self.rear_left,
            self.rear_right,
        ]
        .map(|w| w.or(&all));
        if let Some((a, b)) = self.swap() {
            out.swap(a, b);
        }
        out
    }
    /// The wheel indices of `swap_identities`, when both names are wheels.
    pub fn swap(&self) -> Option<(usize, usize)> {
        let [a, b] = self.swap_identities.as_ref()?;
        let at = |n: &str| WHEEL_NAMES.iter().position(|w| *w == n);
        Some((at(a)?, at(b)?))
    }
    fn validate(&self) -> Result<(), (String, String)> {
        if let Some([a, b]) = &self.swap_identities {
            for (k, n) in [a, b].into_iter().enumerate() {
                if !WHEEL_NAMES.contains(&n.as_str()) {
                    return Err((
                        format!("drives.swap_identities[{k}]"),
                        format!("'{n}' is not a wheel: one of {}", WHEEL_NAMES.join(", ")),
                    ));
                }
            }
            if a == b {
                return Err((
                    "drives.swap_identities".into(),
                    format!("swaps '{a}' with itself: name two different wheels"),
                ));
            }
        }
        Ok(())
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
    /// A constant push on the hand (`[push] force = [fx, fy, fz]` N and `torque = [tx, ty,
    /// tz]` Nm in the world frame, `start_s`, `duration_s`); none by default.
    #[serde(default)]
    pub push: PushParams,
    /// The virtual drives: their identity (and a swapped cable), and what is injected into
    /// them and when (`[[drives.inject]]`); the sim's defaults and no injection when absent.
    /// Injections are used by moca-sim with a base on CAN, added to its `--inject` flags.
    #[serde(default)]
    pub drives: DrivesSection,
}

/// What an injection does to a drive.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InjectKind {
    /// A drive fault with `code` (default 0x2310 over-current): EMCY, fault reaction, fault.
    Fault,
    /// An EMCY warning with `code` (default 0x8120 CAN error passive), the state unchanged.
    Warning,
    /// The motor power off (an e-stop): statusword bit 4 clear, under-voltage fault 0x3220
    /// that no reset clears until `power-on`.
    PowerOff,
    /// The motor power back.
    PowerOn,
    /// The heartbeat stops.
    HeartbeatStop,
    /// The heartbeat resumes.
    HeartbeatResume,
    /// The drive neither receives nor sends.
    Silence,
    /// Bus silence ends.
    SilenceEnd,
    /// The drive reboots (a brown-out).
    Reboot,
}

/// One injection: `kind` on drive `node` (all drives if absent) at sim time `at` (s).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveInjection {
    pub kind: InjectKind,
    /// The EMCY error code (fault and warning only).
    #[serde(default)]
    pub code: Option<u16>,
    /// The drive's node-id (1-127); absent: every drive.
    #[serde(default)]
    pub node: Option<u8>,
    /// When, s of sim time (finite, >= 0).
    pub at: f64,
}

impl DrivesSection {
    /// The field and the reason of the first bad injection.
    fn validate_injections(&self) -> Result<(), (String, String)> {
        for (i, j) in self.inject.iter().enumerate() {
            let field = |f: &str| format!("drives.inject[{i}].{f}");
            if !(j.at.is_finite() && j.at >= 0.0) {
                return Err((
                    field("at"),
                    format!("must be finite and >= 0, got {}", j.at),
                ));
            }
            if let Some(n) = j.node {
                if !(1..=127).contains(&n) {
                    return Err((
                        field("node"),
                        format!("must be a node-id in 1-127, got {n}"),
                    ));
                }
            }
            if j.code.is_some() && !matches!(j.kind, InjectKind::Fault | InjectKind::Warning) {
                return Err((
                    field("code"),
                    "only a fault or a warning takes a code".into(),
                ));
            }
            if j.code == Some(0) {
                return Err((
                    field("code"),
                    "0x0000 is the error reset, not an error".into(),
                ));
            }
        }
        Ok(())
    }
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
            push: PushParams::default(),
            drives: DrivesSection::default(),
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

    /// The world's parameters of this scenario.
    pub fn world(&self) -> WorldParams {
        let b = &self.base;
        WorldParams {
            seed: self.seed,
            base_pose: BasePose {
                x: b.x,
                y: b.y,
                yaw: b.yaw,
            },
            wheels: b.wheels,
            mecanum: b.mecanum,
            arm_q: self.arm.q,
            arm_dq: self.arm.dq,
            arm: self.arm.params(),
            door: self.door,
            grasp: self.grasp,
            push: self.push,
        }
    }

    /// Range checks (the world's, [`WorldParams::validate`]); returns the field and the
    /// reason of the first problem.
    pub fn validate(&self) -> Result<(), (String, String)> {
        self.world().validate()?;
        self.drives.validate()?;
        self.drives.validate_injections()
    }
}

/// The door scenario's initial arm configuration (rad): the nullspace's equilibrium in
/// Locomotion (sim/scenarios/door.toml says how it was found).
pub const DOOR_Q0: [f64; 7] = [0.0, -0.6134, 0.0, -2.3095, 0.0, 1.6961, 0.0];
