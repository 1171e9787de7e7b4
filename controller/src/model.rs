//! The immutable robot model of MOCA (Pinocchio-style `Model`; the per-tick
//! workspace is [`Data`](crate::kinematics::Data)).
//!
//! The model is the Panda's 7-joint chain from the arm's base frame
//! (`panda_link0`) to the tool centre point, mounted on the root link that the
//! planar base carries. The base's x, y, yaw are three virtual joints added by
//! the controller, so the whole-body configuration is q = (x, y, yaw, q1..q7).
//!
//! Built once at start-up, either from the URDF (`std` feature, with urdf-rs)
//! by [`Model::from_urdf_file`] / [`Model::from_urdf_str`], or without any I/O
//! by [`Model::moca_default`], which hard-wires the numbers of
//! `controller/urdf/moca.urdf` (a test checks both agree). Fixed joints are
//! merged: everything rigidly attached after joint 7 (flange, SoftHand, TCP)
//! goes into link 7's inertia and the fixed link7->TCP transform; everything
//! fixed between the root link and `panda_link0` is the mount transform.

use core::fmt;

use nalgebra::{Isometry3, Matrix3, Translation3, Unit, UnitQuaternion, Vector3};

/// Number of arm joints.
pub const NA: usize = 7;
/// Number of whole-body coordinates (x, y, yaw, q1..q7).
pub const NQ: usize = 10;
/// Standard gravity (m/s^2), along -z of the world.
pub const GRAVITY: f64 = 9.81;

/// A link or joint name (URDF names of the model fit easily; longer ones are refused).
pub type Name = heapless::String<64>;

/// Where a model came from, for error messages: the URDF path (std) or a fixed label.
#[cfg(feature = "std")]
pub type Source = std::string::String;
/// Where a model came from, for error messages (no_std: a fixed label).
#[cfg(not(feature = "std"))]
pub type Source = &'static str;

/// Franka FCI joint position lower limits (rad), protocols.md.
pub const PANDA_Q_MIN: [f64; NA] = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
/// Franka FCI joint position upper limits (rad), protocols.md.
pub const PANDA_Q_MAX: [f64; NA] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
/// Franka FCI joint velocity limits (rad/s), protocols.md.
pub const PANDA_DQ_MAX: [f64; NA] = [2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100];
/// Franka FCI joint acceleration limits (rad/s^2), protocols.md (not a URDF quantity).
pub const PANDA_DDQ_MAX: [f64; NA] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
/// Franka FCI joint torque limits (Nm), protocols.md.
pub const PANDA_TAU_MAX: [f64; NA] = [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0];
/// Franka FCI torque-rate limit (Nm/s) on every joint.
pub const PANDA_DTAU_MAX: f64 = 1000.0;

/// Name of the flange link (the frame payload and TCP overrides are given in).
pub const FLANGE_LINK: &str = "panda_link8";
/// Default TCP link name.
pub const DEFAULT_TCP_LINK: &str = "moca_tcp";

/// Rigid-body inertia of one body: mass, centre of mass and rotational inertia
/// about the centre of mass, both in the body's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the body frame (m).
    pub com: Vector3<f64>,
    /// Rotational inertia about the COM in body axes (kg m^2).
    pub inertia_com: Matrix3<f64>,
}

impl Inertia {
    /// A massless body.
    pub fn zero() -> Self {
        Inertia {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia_com: Matrix3::zeros(),
        }
    }

    /// From URDF-style numbers: mass, COM, (ixx, ixy, ixz, iyy, iyz, izz) about the COM.
    pub fn from_urdf(mass: f64, com: [f64; 3], i: [f64; 6]) -> Self {
        Inertia {
            mass,
            com: Vector3::new(com[0], com[1], com[2]),
            inertia_com: Matrix3::new(i[0], i[1], i[2], i[1], i[3], i[4], i[2], i[4], i[5]),
        }
    }

    /// The same body described in a parent frame, where `t` maps body-frame points to the parent frame.
    pub fn transformed(&self, t: &Isometry3<f64>) -> Self {
        let r = t.rotation.to_rotation_matrix();
        let r = r.matrix();
        Inertia {
            mass: self.mass,
            com: (t * nalgebra::Point3::from(self.com)).coords,
            inertia_com: r * self.inertia_com * r.transpose(),
        }
    }

    /// The union of two bodies given in the same frame (parallel-axis theorem).
    pub fn add(&self, o: &Inertia) -> Self {
        let m = self.mass + o.mass;
        if m <= 0.0 {
            return Inertia {
                mass: 0.0,
                com: Vector3::zeros(),
                inertia_com: self.inertia_com + o.inertia_com,
            };
        }
        let c = (self.com * self.mass + o.com * o.mass) / m;
        let shift = |b: &Inertia| {
            let d = b.com - c;
            (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * b.mass
        };
        Inertia {
            mass: m,
            com: c,
            inertia_com: self.inertia_com + shift(self) + o.inertia_com + shift(o),
        }
    }

    /// Rotational inertia about the body frame's origin (not the COM).
    pub fn inertia_origin(&self) -> Matrix3<f64> {
        let c = self.com;
        self.inertia_com + (Matrix3::identity() * c.norm_squared() - c * c.transpose()) * self.mass
    }

    #[cfg(feature = "std")]
    fn all_zero(&self) -> bool {
        self.mass == 0.0 && self.inertia_com.iter().all(|v| *v == 0.0)
    }

    /// Why this inertia is not a physical body, if it is not (mass > 0, finite, inertia symmetric positive definite).
    pub fn check(&self) -> Result<(), &'static str> {
        if !self.mass.is_finite()
            || self.com.iter().any(|v| !v.is_finite())
            || self.inertia_com.iter().any(|v| !v.is_finite())
        {
            return Err("non-finite mass, centre of mass or inertia");
        }
        if self.mass <= 0.0 {
            return Err("non-positive mass");
        }
        if self.inertia_com.cholesky().is_none() {
            return Err("inertia about the COM is not positive definite");
        }
        Ok(())
    }
}

/// Optional overrides applied on top of the URDF (or the built-in default).
/// `ModelConfig::default()` leaves the URDF as it is.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ModelConfig {
    /// Mount translation of `panda_link0` in the root link (m).
    pub mount_xyz: Option<[f64; 3]>,
    /// Mount rotation (URDF roll, pitch, yaw; rad).
    pub mount_rpy: Option<[f64; 3]>,
    /// Payload mass (kg): replaces everything rigidly attached after link 7 except link 7 itself.
    pub payload_mass: Option<f64>,
    /// Payload centre of mass in the flange frame (m).
    pub payload_com: Option<[f64; 3]>,
    /// Payload inertia about its COM in flange axes (ixx, ixy, ixz, iyy, iyz, izz). Without it, the
    /// URDF payload's inertia is scaled by the mass ratio.
    pub payload_inertia: Option<[f64; 6]>,
    /// TCP position in the flange frame (m); the TCP's orientation relative to the flange is kept.
    pub tcp_offset: Option<[f64; 3]>,
    /// Name of the TCP link (default [`DEFAULT_TCP_LINK`]).
    pub tcp_link: Option<Name>,
}

/// What is wrong with a URDF or a model configuration. Every variant names
/// the source (file path, `<string>` or `<built-in>`), the element and the reason.
#[derive(Clone, Debug, PartialEq)]
pub enum ModelError {
    /// The file cannot be read or the URDF does not parse.
    #[cfg(feature = "std")]
    Parse {
        /// Source file.
        file: Source,
        /// Parser's message.
        reason: std::string::String,
    },
    /// A link the model needs is not in the URDF (the TCP link, the flange for an override).
    MissingLink {
        /// Source file.
        file: Source,
        /// The missing link.
        link: Name,
    },
    /// The chain from the root link to the TCP link does not have exactly 7 revolute joints.
    MissingJoint {
        /// Source file.
        file: Source,
        /// The TCP link whose chain was searched.
        link: Name,
        /// How many revolute/continuous joints the chain has.
        found: usize,
    },
    /// The kinematic tree is malformed (several roots, a link with two parents, a loop).
    BadTree {
        /// Source file.
        file: Source,
        /// The offending link.
        link: Name,
        /// Why.
        reason: &'static str,
    },
    /// A joint the model cannot use (unsupported type, zero axis, bad limits).
    BadJoint {
        /// Source file.
        file: Source,
        /// The joint.
        joint: Name,
        /// Why.
        reason: &'static str,
    },
    /// A link's inertial is not a physical body (non-positive mass, non-positive-definite inertia).
    BadInertia {
        /// Source file.
        file: Source,
        /// The link.
        link: Name,
        /// Why.
        reason: &'static str,
    },
    /// A [`ModelConfig`] override is not usable.
    BadConfig {
        /// Source file.
        file: Source,
        /// The field of ModelConfig.
        field: &'static str,
        /// Why.
        reason: &'static str,
    },
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            #[cfg(feature = "std")]
            ModelError::Parse { file, reason } => write!(f, "{file}: URDF does not parse: {reason}"),
            ModelError::MissingLink { file, link } => write!(f, "{file}: link `{link}`: missing"),
            ModelError::MissingJoint { file, link, found } => write!(
                f,
                "{file}: link `{link}`: expected 7 revolute joints in the chain from the root link to it, found {found}"
            ),
            ModelError::BadTree { file, link, reason } => write!(f, "{file}: link `{link}`: {reason}"),
            ModelError::BadJoint { file, joint, reason } => write!(f, "{file}: joint `{joint}`: {reason}"),
            ModelError::BadInertia { file, link, reason } => write!(f, "{file}: link `{link}` inertial: {reason}"),
            ModelError::BadConfig { file, field, reason } => write!(f, "{file}: model config `{field}`: {reason}"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ModelError {}

/// A name, truncated to the capacity of [`Name`] (for error messages and stored names).
pub fn name(s: &str) -> Name {
    let mut n = Name::new();
    for ch in s.chars() {
        if n.push(ch).is_err() {
            break;
        }
    }
    n
}

/// One revolute joint of the arm as the model stores it.
#[derive(Clone, Debug, PartialEq)]
pub struct JointInfo {
    /// URDF name.
    pub name: Name,
    /// URDF name of the joint's child link (the moving link).
    pub link: Name,
    /// Joint origin in the previous link's frame (link0 for joint 1).
    pub origin: Isometry3<f64>,
    /// Rotation axis in the joint's (child link's) frame, unit length.
    pub axis: Unit<Vector3<f64>>,
}

/// Everything the model is made of before the derived caches (shared by the
/// URDF parser and the hard-wired default).
#[derive(Clone, Debug)]
struct Parts {
    root_link: Name,
    base_link: Name,
    tcp_link: Name,
    joints: [JointInfo; NA],
    /// Each arm link's own inertia (link 7 without payload), in its frame.
    links: [Inertia; NA],
    /// Everything rigid after link 7 except link 7 itself, in link 7's frame.
    payload: Inertia,
    mount: Isometry3<f64>,
    flange: Option<Isometry3<f64>>,
    tcp: Isometry3<f64>,
    q_min: [f64; NA],
    q_max: [f64; NA],
    dq_max: [f64; NA],
    tau_max: [f64; NA],
}

/// The immutable MOCA model (built once). See the module doc.
#[derive(Clone, Debug)]
pub struct Model {
    /// The 7 arm joints (origins in the parent link, axes in the child link).
    pub joints: [JointInfo; NA],
    /// Joint origins (same as `joints[i].origin`), parent link -> joint frame at q_i = 0.
    pub joint_origins: [Isometry3<f64>; NA],
    /// Joint axes (same as `joints[i].axis`).
    pub joint_axes: [Unit<Vector3<f64>>; NA],
    /// Inertia of each moving body in its link frame; body 7 includes flange, payload and TCP links.
    pub inertias: [Inertia; NA],
    /// The payload merged into body 7 (everything rigid after link 7 except link 7 itself), link-7 frame.
    pub payload: Inertia,
    /// Lower joint limits (rad).
    pub q_min: nalgebra::SVector<f64, NA>,
    /// Upper joint limits (rad).
    pub q_max: nalgebra::SVector<f64, NA>,
    /// Joint velocity limits (rad/s).
    pub dq_max: nalgebra::SVector<f64, NA>,
    /// Joint acceleration limits (rad/s^2), FCI.
    pub ddq_max: nalgebra::SVector<f64, NA>,
    /// Joint torque limits (Nm).
    pub tau_max: nalgebra::SVector<f64, NA>,
    /// Torque-rate limit (Nm/s), FCI.
    pub dtau_max: f64,
    /// Root link -> arm base frame (`panda_link0`). r_mr of eq. 32 (from the base frame's origin to the
    /// arm base's, in the world) is its translation rotated by the base yaw:
    /// `data.arm_base_pose.translation.vector - data.base_pose.translation.vector`.
    pub mount: Isometry3<f64>,
    /// Link 7 -> flange (`panda_link8`), identity if the URDF has no flange link.
    pub flange: Isometry3<f64>,
    /// Link 7 -> TCP.
    pub tcp: Isometry3<f64>,
    /// Gravity in the world frame (m/s^2).
    pub gravity: Vector3<f64>,
    /// The root link (carried by the planar base).
    pub root_link: Name,
    /// The arm's base link (parent of joint 1).
    pub base_link: Name,
    /// The TCP link.
    pub tcp_link: Name,
    /// Absolute path of the URDF this model was parsed from (None for strings and the built-in default).
    #[cfg(feature = "std")]
    pub urdf_path: Option<std::path::PathBuf>,
    // Caches for the kinematics (derived, not independent data).
    pub(crate) origin_rot: [Matrix3<f64>; NA],
    pub(crate) axis_z: [bool; NA],
    pub(crate) tcp_rot: Matrix3<f64>,
}

fn iso(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

fn source_label(s: &'static str) -> Source {
    #[cfg(feature = "std")]
    {
        std::string::String::from(s)
    }
    #[cfg(not(feature = "std"))]
    {
        s
    }
}

/// A `BadConfig` error for the [`ModelConfig`] field `field`.
fn bad_config(file: &Source, field: &'static str, reason: &'static str) -> ModelError {
    ModelError::BadConfig {
        file: Source::clone(file),
        field,
        reason,
    }
}

const HP: f64 = core::f64::consts::FRAC_PI_2;

impl Model {
    /// The built-in MOCA model: the numbers of `controller/urdf/moca.urdf`, hard-wired (no I/O, no_std).
    pub fn moca_default() -> Model {
        Self::build(Self::default_parts())
    }

    /// The built-in model with overrides (no_std).
    pub fn moca_with(cfg: &ModelConfig) -> Result<Model, ModelError> {
        let mut p = Self::default_parts();
        if let Some(t) = &cfg.tcp_link {
            if t.as_str() != DEFAULT_TCP_LINK {
                return Err(ModelError::MissingLink {
                    file: source_label("<built-in>"),
                    link: t.clone(),
                });
            }
        }
        Self::apply_config(&mut p, cfg, &source_label("<built-in>"))?;
        Self::validate(&p, &source_label("<built-in>"))?;
        Ok(Self::build(p))
    }

    fn default_parts() -> Parts {
        let o: [([f64; 3], [f64; 3]); NA] = [
            ([0.0, 0.0, 0.333], [0.0, 0.0, 0.0]),
            ([0.0, 0.0, 0.0], [-HP, 0.0, 0.0]),
            ([0.0, -0.316, 0.0], [HP, 0.0, 0.0]),
            ([0.0825, 0.0, 0.0], [HP, 0.0, 0.0]),
            ([-0.0825, 0.384, 0.0], [-HP, 0.0, 0.0]),
            ([0.0, 0.0, 0.0], [HP, 0.0, 0.0]),
            ([0.088, 0.0, 0.0], [HP, 0.0, 0.0]),
        ];
        let joint = |i: usize| {
            let digit = (b'1' + i as u8) as char;
            let mut n = name("panda_joint");
            let _ = n.push(digit);
            let mut l = name("panda_link");
            let _ = l.push(digit);
            JointInfo {
                name: n,
                link: l,
                origin: iso(o[i].0, o[i].1),
                axis: Vector3::z_axis(),
            }
        };
        let links = [
            Inertia::from_urdf(
                4.970684,
                [0.003875, 0.002081, -0.04762],
                [0.70337, -0.000139, 0.006772, 0.70661, 0.019169, 0.009117],
            ),
            Inertia::from_urdf(
                0.646926,
                [-0.003141, -0.02872, 0.003495],
                [0.007962, -0.003925, 0.010254, 0.02811, 0.000704, 0.025995],
            ),
            Inertia::from_urdf(
                3.228604,
                [0.027518, 0.039252, -0.066502],
                [0.037242, -0.004761, -0.011396, 0.036155, -0.012805, 0.01083],
            ),
            Inertia::from_urdf(
                3.587895,
                [-0.05317, 0.104419, 0.027454],
                [0.025853, 0.007796, -0.001332, 0.019552, 0.008641, 0.028323],
            ),
            Inertia::from_urdf(
                1.225946,
                [-0.011953, 0.041065, -0.038437],
                [0.035549, -0.002117, -0.004037, 0.029474, 0.000229, 0.008627],
            ),
            Inertia::from_urdf(
                1.666555,
                [0.060149, -0.014117, -0.010517],
                [0.001964, 0.000109, -0.001158, 0.004354, 0.000341, 0.005433],
            ),
            Inertia::from_urdf(
                0.735522,
                [0.010517, -0.004252, 0.061597],
                [
                    0.012516, -0.000428, -0.001196, 0.010027, -0.000741, 0.004815,
                ],
            ),
        ];
        let flange = iso([0.0, 0.0, 0.107], [0.0; 3]);
        // SoftHand: 0.5 kg, COM 0.05 m beyond the flange, solid cylinder r = 0.04 m, h = 0.1 m.
        let hand = Inertia::from_urdf(
            0.5,
            [0.0, 0.0, 0.05],
            [
                0.000616666666666667,
                0.0,
                0.0,
                0.000616666666666667,
                0.0,
                0.0004,
            ],
        );
        Parts {
            root_link: name("moca_base_link"),
            base_link: name("panda_link0"),
            tcp_link: name(DEFAULT_TCP_LINK),
            joints: [
                joint(0),
                joint(1),
                joint(2),
                joint(3),
                joint(4),
                joint(5),
                joint(6),
            ],
            links,
            payload: hand.transformed(&flange),
            mount: iso([0.2, 0.0, 0.45], [0.0; 3]),
            flange: Some(flange),
            tcp: flange * iso([0.0, 0.0, 0.12], [0.0; 3]),
            q_min: PANDA_Q_MIN,
            q_max: PANDA_Q_MAX,
            dq_max: PANDA_DQ_MAX,
            tau_max: PANDA_TAU_MAX,
        }
    }

    /// Apply the overrides of `cfg` to `p`: the mount, then (given in the flange frame, so the
    /// flange link must exist) the payload and the TCP offset.
    fn apply_config(p: &mut Parts, cfg: &ModelConfig, file: &Source) -> Result<(), ModelError> {
        Self::apply_mount(p, cfg, file)?;
        let needs_flange = cfg.payload_mass.is_some()
            || cfg.payload_com.is_some()
            || cfg.payload_inertia.is_some()
            || cfg.tcp_offset.is_some();
        if !needs_flange {
            return Ok(());
        }
        let flange = match p.flange {
            Some(f) => f,
            None => {
                return Err(ModelError::MissingLink {
                    file: Source::clone(file),
                    link: name(FLANGE_LINK),
                })
            }
        };
        Self::apply_payload(p, cfg, &flange, file)?;
        Self::apply_tcp_offset(p, cfg, &flange, file)
    }

    /// The mount overrides (`mount_xyz`, `mount_rpy`; each keeps the URDF's other part).
    fn apply_mount(p: &mut Parts, cfg: &ModelConfig, file: &Source) -> Result<(), ModelError> {
        if cfg.mount_xyz.is_none() && cfg.mount_rpy.is_none() {
            return Ok(());
        }
        let xyz = cfg.mount_xyz.unwrap_or([
            p.mount.translation.x,
            p.mount.translation.y,
            p.mount.translation.z,
        ]);
        let rpy = match cfg.mount_rpy {
            Some(r) => r,
            None => {
                let (r, pi, y) = p.mount.rotation.euler_angles();
                [r, pi, y]
            }
        };
        if !crate::all_finite(&xyz) {
            return Err(bad_config(file, "mount_xyz", "not finite"));
        }
        if !crate::all_finite(&rpy) {
            return Err(bad_config(file, "mount_rpy", "not finite"));
        }
        // Keep the exact original rotation when only the translation is overridden.
        let rot = if cfg.mount_rpy.is_some() {
            iso([0.0; 3], rpy).rotation
        } else {
            p.mount.rotation
        };
        p.mount = Isometry3::from_parts(Translation3::new(xyz[0], xyz[1], xyz[2]), rot);
        Ok(())
    }

    /// The payload overrides (mass, COM, inertia in the flange frame; unset ones keep the
    /// URDF payload's, its inertia scaled by the mass ratio).
    fn apply_payload(
        p: &mut Parts,
        cfg: &ModelConfig,
        flange: &Isometry3<f64>,
        file: &Source,
    ) -> Result<(), ModelError> {
        if cfg.payload_mass.is_none() && cfg.payload_com.is_none() && cfg.payload_inertia.is_none()
        {
            return Ok(());
        }
        let old = p.payload.transformed(&flange.inverse());
        let mass = cfg.payload_mass.unwrap_or(old.mass);
        if !mass.is_finite() || mass < 0.0 {
            return Err(bad_config(file, "payload_mass", "must be finite and >= 0"));
        }
        let com = match cfg.payload_com {
            Some(c) if !crate::all_finite(&c) => {
                return Err(bad_config(file, "payload_com", "not finite"))
            }
            Some(c) => Vector3::new(c[0], c[1], c[2]),
            None => old.com,
        };
        let inertia_com = match cfg.payload_inertia {
            Some(i) => {
                let m = Inertia::from_urdf(1.0, [0.0; 3], i).inertia_com;
                if !crate::all_finite(&i) || (mass > 0.0 && m.cholesky().is_none()) {
                    return Err(bad_config(
                        file,
                        "payload_inertia",
                        "not symmetric positive definite",
                    ));
                }
                m
            }
            None if old.mass > 0.0 => old.inertia_com * (mass / old.mass),
            None => Matrix3::zeros(),
        };
        p.payload = Inertia {
            mass,
            com,
            inertia_com,
        }
        .transformed(flange);
        Ok(())
    }

    /// The TCP offset override (position in the flange frame; the TCP's orientation relative to
    /// the flange is kept).
    fn apply_tcp_offset(
        p: &mut Parts,
        cfg: &ModelConfig,
        flange: &Isometry3<f64>,
        file: &Source,
    ) -> Result<(), ModelError> {
        if let Some(t) = cfg.tcp_offset {
            if !crate::all_finite(&t) {
                return Err(bad_config(file, "tcp_offset", "not finite"));
            }
            let rel_rot = flange.rotation.inverse() * p.tcp.rotation;
            p.tcp = flange * Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), rel_rot);
        }
        Ok(())
    }

    fn validate(p: &Parts, file: &Source) -> Result<(), ModelError> {
        for i in 0..NA {
            if let Err(reason) = p.links[i].check() {
                // The child link of joint i carries body i's own inertia.
                return Err(ModelError::BadInertia {
                    file: Source::clone(file),
                    link: p.joints[i].link.clone(),
                    reason,
                });
            }
            let j = &p.joints[i];
            let lim_ok =
                p.q_min[i].is_finite() && p.q_max[i].is_finite() && p.q_min[i] < p.q_max[i];
            if !lim_ok {
                return Err(ModelError::BadJoint {
                    file: Source::clone(file),
                    joint: j.name.clone(),
                    reason: "limit lower must be below upper (both finite)",
                });
            }
            if !(p.tau_max[i] > 0.0 && p.tau_max[i].is_finite()) {
                return Err(ModelError::BadJoint {
                    file: Source::clone(file),
                    joint: j.name.clone(),
                    reason: "limit effort must be positive",
                });
            }
            if !(p.dq_max[i] > 0.0 && p.dq_max[i].is_finite()) {
                return Err(ModelError::BadJoint {
                    file: Source::clone(file),
                    joint: j.name.clone(),
                    reason: "limit velocity must be positive",
                });
            }
        }
        if p.payload.mass < 0.0 || !p.payload.mass.is_finite() {
            return Err(ModelError::BadInertia {
                file: Source::clone(file),
                link: p.tcp_link.clone(),
                reason: "payload mass negative or not finite",
            });
        }
        Ok(())
    }

    fn build(p: Parts) -> Model {
        let mut inertias = p.links;
        inertias[NA - 1] = p.links[NA - 1].add(&p.payload);
        let origins: [Isometry3<f64>; NA] = core::array::from_fn(|i| p.joints[i].origin);
        let axes: [Unit<Vector3<f64>>; NA] = core::array::from_fn(|i| p.joints[i].axis);
        let origin_rot =
            core::array::from_fn(|i| origins[i].rotation.to_rotation_matrix().into_inner());
        let axis_z = core::array::from_fn(|i| axes[i].into_inner() == Vector3::z());
        Model {
            joint_origins: origins,
            joint_axes: axes,
            joints: p.joints,
            inertias,
            payload: p.payload,
            q_min: p.q_min.into(),
            q_max: p.q_max.into(),
            dq_max: p.dq_max.into(),
            ddq_max: PANDA_DDQ_MAX.into(),
            tau_max: p.tau_max.into(),
            dtau_max: PANDA_DTAU_MAX,
            mount: p.mount,
            flange: p.flange.unwrap_or_else(Isometry3::identity),
            tcp: p.tcp,
            gravity: Vector3::new(0.0, 0.0, -GRAVITY),
            root_link: p.root_link,
            base_link: p.base_link,
            tcp_link: p.tcp_link,
            #[cfg(feature = "std")]
            urdf_path: None,
            origin_rot,
            axis_z,
            tcp_rot: p.tcp.rotation.to_rotation_matrix().into_inner(),
        }
    }

    /// Mid-range of the joint limits (q_mid of eq. 34).
    pub fn q_mid(&self) -> nalgebra::SVector<f64, NA> {
        (self.q_min + self.q_max) * 0.5
    }
}

#[cfg(feature = "std")]
mod parse {
    //! URDF -> Parts (std only: urdf-rs allocates).
    use super::*;
    use std::collections::HashMap;
    use std::path::Path;
    use urdf_rs::{JointType, Robot};

    fn pose(p: &urdf_rs::Pose) -> Isometry3<f64> {
        iso(p.xyz.0, p.rpy.0)
    }

    fn inertia(l: &urdf_rs::Link) -> Inertia {
        let i = &l.inertial;
        Inertia::from_urdf(
            i.mass.value,
            [0.0; 3],
            [
                i.inertia.ixx,
                i.inertia.ixy,
                i.inertia.ixz,
                i.inertia.iyy,
                i.inertia.iyz,
                i.inertia.izz,
            ],
        )
        .transformed(&pose(&i.origin))
    }

    impl Model {
        /// Parse the URDF file at `path` and build the model (see the module doc).
        pub fn from_urdf_file(path: &Path, cfg: &ModelConfig) -> Result<Model, ModelError> {
            let abs = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
            let file: Source = abs.display().to_string();
            let text = std::fs::read_to_string(path).map_err(|e| ModelError::Parse {
                file: file.clone(),
                reason: format!("cannot read the file: {e}"),
            })?;
            let mut m = Self::from_source(&text, cfg, file)?;
            m.urdf_path = Some(abs);
            Ok(m)
        }

        /// Parse URDF text and build the model (errors name the source `<string>`).
        pub fn from_urdf_str(urdf: &str, cfg: &ModelConfig) -> Result<Model, ModelError> {
            Self::from_source(urdf, cfg, "<string>".to_string())
        }

        fn from_source(text: &str, cfg: &ModelConfig, file: Source) -> Result<Model, ModelError> {
            let robot = urdf_rs::read_from_string(text).map_err(|e| ModelError::Parse {
                file: file.clone(),
                reason: e.to_string(),
            })?;
            let mut p = parts_from_robot(&robot, cfg, &file)?;
            Self::apply_config(&mut p, cfg, &file)?;
            Self::validate(&p, &file)?;
            Ok(Self::build(p))
        }
    }

    /// The rigid body a link belongs to: the base (root link's body) or arm body k (0-based).
    #[derive(Clone, Copy, PartialEq)]
    enum Body {
        Base,
        Arm(usize),
    }

    /// URDF -> Parts: index the tree and find its root, find the chain from the root to the
    /// TCP link and its 7 arm joints, place every link on its body, then read the inertias
    /// (each arm link's own, and the payload: what is rigid after link 7), the joints, their
    /// limits, and the mount, flange and TCP transforms. Checks run in this order, so a URDF
    /// with several faults reports the first.
    fn parts_from_robot(
        robot: &Robot,
        cfg: &ModelConfig,
        file: &Source,
    ) -> Result<Parts, ModelError> {
        let tree = Tree::index(robot, file)?;
        let root = tree.root(robot, file)?;
        let tcp_name = tree.tcp_link(cfg, file)?;
        let chain = tree.chain_to(tcp_name, robot.joints.len(), file)?;
        let arm = arm_joints(&chain, tcp_name, file)?;
        let placed = place_links(robot, root, &arm, file)?;
        let (links, payload) = read_inertias(robot, &placed, file)?;
        let joints = read_joints(&arm, &placed, file)?;
        let base_link = arm[0].parent.link.as_str();
        Ok(Parts {
            root_link: name(root),
            base_link: name(base_link),
            tcp_link: name(tcp_name),
            joints,
            links,
            payload,
            mount: placed.transform(base_link),
            flange: placed.flange(),
            tcp: placed.transform(tcp_name),
            // Continuous joints take the URDF's limit values too (validate() refuses lower >= upper).
            q_min: read_limit(&arm, |l| l.lower),
            q_max: read_limit(&arm, |l| l.upper),
            dq_max: read_limit(&arm, |l| l.velocity),
            tau_max: read_limit(&arm, |l| l.effort),
        })
    }

    /// A `BadTree` error for `link`.
    fn bad_tree(file: &Source, link: &str, reason: &'static str) -> ModelError {
        ModelError::BadTree {
            file: file.clone(),
            link: name(link),
            reason,
        }
    }

    /// A `BadJoint` error for `joint`.
    fn bad_joint(file: &Source, joint: &str, reason: &'static str) -> ModelError {
        ModelError::BadJoint {
            file: file.clone(),
            joint: name(joint),
            reason,
        }
    }

    /// A `MissingLink` error for `link`.
    fn missing_link(file: &Source, link: &str) -> ModelError {
        ModelError::MissingLink {
            file: file.clone(),
            link: name(link),
        }
    }

    /// The URDF's links by name and the parent joint of each link.
    struct Tree<'a> {
        links: HashMap<&'a str, &'a urdf_rs::Link>,
        parent: HashMap<&'a str, &'a urdf_rs::Joint>,
    }

    impl<'a> Tree<'a> {
        /// Index links and parent joints, refusing joints to unknown links and links with two parents.
        fn index(robot: &'a Robot, file: &Source) -> Result<Self, ModelError> {
            let links: HashMap<&str, &urdf_rs::Link> =
                robot.links.iter().map(|l| (l.name.as_str(), l)).collect();
            let mut parent: HashMap<&str, &urdf_rs::Joint> = HashMap::new();
            for j in &robot.joints {
                for l in [&j.parent.link, &j.child.link] {
                    if !links.contains_key(l.as_str()) {
                        return Err(missing_link(file, l));
                    }
                }
                if parent.insert(j.child.link.as_str(), j).is_some() {
                    return Err(bad_tree(
                        file,
                        &j.child.link,
                        "link is the child of two joints",
                    ));
                }
            }
            Ok(Tree { links, parent })
        }

        /// The single link without a parent joint (the root link the planar base carries).
        fn root(&self, robot: &'a Robot, file: &Source) -> Result<&'a str, ModelError> {
            let roots: Vec<&str> = robot
                .links
                .iter()
                .map(|l| l.name.as_str())
                .filter(|l| !self.parent.contains_key(l))
                .collect();
            match roots.as_slice() {
                [r] => Ok(*r),
                [] => Err(bad_tree(
                    file,
                    &robot.name,
                    "no root link (the joints form a loop)",
                )),
                [_, second, ..] => Err(bad_tree(
                    file,
                    second,
                    "more than one root link (link not connected to the tree)",
                )),
            }
        }

        /// The TCP link's name (`cfg.tcp_link` or [`DEFAULT_TCP_LINK`]), which must be in the URDF.
        fn tcp_link<'c>(&self, cfg: &'c ModelConfig, file: &Source) -> Result<&'c str, ModelError> {
            let tcp_name: &str = cfg
                .tcp_link
                .as_ref()
                .map(|s| s.as_str())
                .unwrap_or(DEFAULT_TCP_LINK);
            if !self.links.contains_key(tcp_name) {
                return Err(missing_link(file, tcp_name));
            }
            Ok(tcp_name)
        }

        /// The joints from the root link down to `tcp` (root first), refusing a loop.
        fn chain_to(
            &self,
            tcp: &str,
            n_joints: usize,
            file: &Source,
        ) -> Result<Vec<&'a urdf_rs::Joint>, ModelError> {
            let mut path: Vec<&urdf_rs::Joint> = Vec::new();
            let mut cur = tcp;
            while let Some(j) = self.parent.get(cur) {
                if path.len() > n_joints {
                    return Err(bad_tree(file, cur, "loop in the kinematic tree"));
                }
                path.push(j);
                cur = j.parent.link.as_str();
            }
            path.reverse();
            Ok(path)
        }
    }

    /// The chain's moving joints, which must be exactly 7 (the chain may also hold fixed joints).
    fn arm_joints<'a>(
        chain: &[&'a urdf_rs::Joint],
        tcp: &str,
        file: &Source,
    ) -> Result<Vec<&'a urdf_rs::Joint>, ModelError> {
        let moving: Vec<&urdf_rs::Joint> = chain
            .iter()
            .copied()
            .filter(|j| matches!(j.joint_type, JointType::Revolute | JointType::Continuous))
            .collect();
        for j in chain {
            if !matches!(
                j.joint_type,
                JointType::Revolute | JointType::Continuous | JointType::Fixed
            ) {
                return Err(bad_joint(file, &j.name, "joint type not supported on the root-to-tcp chain (revolute, continuous, fixed only)"));
            }
        }
        if moving.len() != NA {
            return Err(ModelError::MissingJoint {
                file: file.clone(),
                link: name(tcp),
                found: moving.len(),
            });
        }
        Ok(moving)
    }

    /// Every link reachable from the root, placed on its body, and the arm joints' frames.
    struct Placement<'a> {
        /// Each link's body and the body frame -> link frame transform.
        place: HashMap<&'a str, (Body, Isometry3<f64>)>,
        /// Arm joint k's origin in body k-1's frame (joint 1's in link0's, not the root's).
        origins: [Isometry3<f64>; NA],
        /// Arm joint k's child link (the link whose frame is body k's).
        child_links: [&'a str; NA],
    }

    impl Placement<'_> {
        /// The transform from `link`'s body frame to the link (panics if `link` was not placed).
        fn transform(&self, link: &str) -> Isometry3<f64> {
            self.place[link].1
        }

        /// Link 7 -> flange, if the URDF has the flange link rigidly attached to link 7.
        fn flange(&self) -> Option<Isometry3<f64>> {
            self.place.get(FLANGE_LINK).and_then(|(b, t)| {
                if *b == Body::Arm(NA - 1) {
                    Some(*t)
                } else {
                    None
                }
            })
        }
    }

    /// Walk the whole tree from the root: each link's body and body -> link transform.
    fn place_links<'a>(
        robot: &'a Robot,
        root: &'a str,
        arm: &[&urdf_rs::Joint],
        file: &Source,
    ) -> Result<Placement<'a>, ModelError> {
        let mut children: HashMap<&str, Vec<&urdf_rs::Joint>> = HashMap::new();
        for j in &robot.joints {
            children.entry(j.parent.link.as_str()).or_default().push(j);
        }
        let mut placed = Placement {
            place: HashMap::new(),
            origins: [Isometry3::identity(); NA],
            child_links: [""; NA],
        };
        placed
            .place
            .insert(root, (Body::Base, Isometry3::identity()));
        let mut stack = vec![root];
        while let Some(l) = stack.pop() {
            let (body, t) = placed.place[l];
            for j in children.get(l).map(|v| v.as_slice()).unwrap_or(&[]) {
                let entry = place_child(&mut placed, j, body, &t, arm, file)?;
                placed.place.insert(j.child.link.as_str(), entry);
                stack.push(j.child.link.as_str());
            }
        }
        Ok(placed)
    }

    /// Body and body -> link transform of joint `j`'s child, whose parent is on `body` at `t`:
    /// a fixed joint keeps the body, arm joint k starts body k (and records its origin).
    fn place_child<'a>(
        placed: &mut Placement<'a>,
        j: &'a urdf_rs::Joint,
        body: Body,
        t: &Isometry3<f64>,
        arm: &[&urdf_rs::Joint],
        file: &Source,
    ) -> Result<(Body, Isometry3<f64>), ModelError> {
        let o = pose(&j.origin);
        match j.joint_type {
            JointType::Fixed => Ok((body, t * o)),
            JointType::Revolute | JointType::Continuous => {
                match arm.iter().position(|a| a.name == j.name) {
                    Some(k) => {
                        let expected_parent = if k == 0 { Body::Base } else { Body::Arm(k - 1) };
                        if body != expected_parent {
                            return Err(bad_joint(file, &j.name, "unexpected joint order"));
                        }
                        // Joint 1's origin stays in link0's frame; the root->link0 part is the mount.
                        placed.origins[k] = if k == 0 { o } else { t * o };
                        placed.child_links[k] = j.child.link.as_str();
                        Ok((Body::Arm(k), Isometry3::identity()))
                    }
                    None => Err(bad_joint(
                        file,
                        &j.name,
                        "moving joint off the root-to-tcp chain is not supported",
                    )),
                }
            }
            _ => Err(bad_joint(
                file,
                &j.name,
                "joint type not supported (revolute, continuous, fixed only)",
            )),
        }
    }

    /// Each arm body's own inertia and the payload (link-7 body minus link 7), checked, in body frames.
    fn read_inertias(
        robot: &Robot,
        placed: &Placement<'_>,
        file: &Source,
    ) -> Result<([Inertia; NA], Inertia), ModelError> {
        let mut own = [Inertia::zero(); NA];
        let mut payload = Inertia::zero();
        for l in &robot.links {
            let li = inertia(l);
            let lname = l.name.as_str();
            let is_arm_link = placed.child_links.contains(&lname);
            // Arm links must be physical bodies; other links may also carry no inertial at all.
            if is_arm_link || !li.all_zero() {
                li.check().map_err(|reason| ModelError::BadInertia {
                    file: file.clone(),
                    link: name(lname),
                    reason,
                })?;
            }
            let Some(&(body, t)) = placed.place.get(lname) else {
                // A link no chain from the root reaches (e.g. two links that are each
                // other's parent): refused, never a panic.
                return Err(bad_tree(file, lname, "is not connected to the root link"));
            };
            if let Body::Arm(k) = body {
                let lt = li.transformed(&t);
                if is_arm_link {
                    own[k] = lt;
                } else if k == NA - 1 {
                    payload = payload.add(&lt);
                } else {
                    own[k] = own[k].add(&lt);
                }
            }
        }
        // Fixed links merged into bodies 1..6 are in `own` too; validate() checks the sums.
        Ok((own, payload))
    }

    /// The 7 arm joints: names, child links, origins and unit axes (refusing zero or non-finite axes).
    fn read_joints(
        arm: &[&urdf_rs::Joint],
        placed: &Placement<'_>,
        file: &Source,
    ) -> Result<[JointInfo; NA], ModelError> {
        for j in arm {
            let a = j.axis.xyz.0;
            let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            if !(n.is_finite() && n > 1e-9) {
                return Err(bad_joint(file, &j.name, "zero or non-finite axis"));
            }
        }
        Ok(core::array::from_fn(|k| {
            let a = arm[k].axis.xyz.0;
            JointInfo {
                name: name(&arm[k].name),
                link: name(placed.child_links[k]),
                origin: placed.origins[k],
                axis: Unit::new_normalize(Vector3::new(a[0], a[1], a[2])),
            }
        }))
    }

    /// One limit field (lower, upper, velocity or effort) of the 7 arm joints.
    fn read_limit(
        arm: &[&urdf_rs::Joint],
        field: impl Fn(&urdf_rs::JointLimit) -> f64,
    ) -> [f64; NA] {
        core::array::from_fn(|k| field(&arm[k].limit))
    }
}
