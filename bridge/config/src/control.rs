//! The controller's sections: `[model]`, `[modes]`, `[impedance]`, `[nullspace]`, `[wbc]`
//! and `[base_admittance]`, each with the checks of its values.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::{self, Deserializer, Visitor};
use serde::Deserialize;

use crate::{Diag, Errors, Mode};

/// The overrides of one mode in the file; what is missing is Table II's value.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeOverride {
    /// S_v^t, one number or [x, y, yaw].
    pub s_v_task: Option<Diag<3>>,
    /// S_v^n, one number or [x, y, yaw].
    pub s_v_null: Option<Diag<3>>,
    /// S_r, one number or 7 numbers.
    pub s_r: Option<Diag<7>>,
    /// K_n, one number or 10 numbers.
    pub k_n: Option<Diag<10>>,
}

/// `[modes]`: the mode table, one `[modes.NAME]` table of overrides per mode (any of
/// [`Mode::NAMES`]; another name is refused).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModesSection {
    /// Indexed by [`Mode::index`].
    pub overrides: [ModeOverride; controller::modes::N_MODES],
}

impl<'de> Deserialize<'de> for ModesSection {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = ModesSection;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a table of modes")
            }
            fn visit_map<A: de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<ModesSection, A::Error> {
                let mut out = ModesSection::default();
                while let Some(key) = map.next_key::<String>()? {
                    let mode: Mode = key
                        .parse()
                        .map_err(|_| de::Error::unknown_field(&key, &Mode::NAMES))?;
                    out.overrides[mode.index()] = map.next_value()?;
                }
                Ok(out)
            }
        }
        d.deserialize_map(V)
    }
}

/// `[model]`: the robot description. Keys left out keep the URDF's values.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelSection {
    /// The URDF; a relative path is relative to the configuration file.
    pub urdf: PathBuf,
    /// Position of the arm's base (link0) on the mobile base, metres (r_mr of eq. 32).
    pub mount_xyz: Option<[f64; 3]>,
    /// Orientation of the arm's base on the mobile base, roll pitch yaw, radians.
    pub mount_rpy: Option<[f64; 3]>,
    /// Payload (hand) mass, kg.
    pub payload_mass: Option<f64>,
    /// Payload centre of mass in the flange frame, m.
    pub payload_com: Option<[f64; 3]>,
    /// Payload inertia about its centre of mass (ixx ixy ixz iyy iyz izz), kg m^2.
    pub payload_inertia: Option<[f64; 6]>,
    /// Tool centre point in the flange frame, m.
    pub tcp_offset: Option<[f64; 3]>,
    /// The URDF link whose origin is the tool centre point.
    pub tcp_link: Option<String>,
}

/// The URDF shipped in the repository, used when no configuration names one.
pub fn default_urdf_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../controller/urdf/moca.urdf")
}

impl Default for ModelSection {
    fn default() -> Self {
        ModelSection {
            urdf: default_urdf_path(),
            mount_xyz: None,
            mount_rpy: None,
            payload_mass: None,
            payload_com: None,
            payload_inertia: None,
            tcp_offset: None,
            tcp_link: None,
        }
    }
}

/// `[impedance]`: the Cartesian impedance (Table III).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImpedanceSection {
    /// Translational stiffness K_tra, N/m (one number or [x, y, z]).
    pub k_tra: Diag<3>,
    /// Rotational stiffness K_rot, Nm/rad (one number or [x, y, z]).
    pub k_rot: Diag<3>,
    /// Damping ratio xi of the double diagonalization.
    pub damping_ratio: f64,
}

impl Default for ImpedanceSection {
    fn default() -> Self {
        ImpedanceSection {
            k_tra: Diag::splat(600.0),
            k_rot: Diag::splat(30.0),
            damping_ratio: 0.7,
        }
    }
}

/// `[nullspace]`: the secondary-task command tau0 (eqs. 32-34).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NullspaceSection {
    /// Gain on the manipulability gradient for the base part of tau0 (eq. 33).
    pub manipulability_gain: f64,
    /// Gain on the joint-limit-index gradient for the arm part of tau0 (eq. 34).
    pub joint_limit_gain: f64,
    /// Nullspace joint damping per coordinate (x y yaw q1..q7), in tau0 before
    /// K_n (not in the paper; 0 disables it). One number or 10.
    pub joint_damping: Diag<10>,
    /// Base step of the central difference of eq. (33): metres and radians.
    pub gradient_step: f64,
    /// Damping of the pseudo-inverse J_r^+ of eq. (32) (0: Moore-Penrose).
    pub pinv_damping: f64,
}

impl Default for NullspaceSection {
    fn default() -> Self {
        let mut d = [0.02; 10];
        d[..3].fill(0.0);
        NullspaceSection {
            manipulability_gain: 1.0,
            joint_limit_gain: 1.0,
            joint_damping: Diag(d),
            gradient_step: 1e-4,
            pinv_damping: 1e-3,
        }
    }
}

/// `[wbc]`: numerical options of the whole-body controller.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WbcSection {
    /// Unit-normalised Cholesky pivot ratio of a matrix the WBC inverts (Lambda^-1 and the
    /// weighted matrices of (15) and (20)) below which it is damped and the configuration
    /// counts as singular (`controller::wbc::normalized_pivot_ratio`).
    pub singularity_threshold: f64,
    /// Relative Tikhonov damping (of the matrix's diagonal) reached at a pivot ratio of zero.
    pub singularity_max_damping: f64,
    /// Steepness of the transition sigmoid (Sec. IV).
    pub sigmoid_steepness: f64,
    /// Add C_r(q, dq) dq to the arm command (FCI compensates gravity, not Coriolis).
    pub coriolis_compensation: bool,
}

impl Default for WbcSection {
    fn default() -> Self {
        WbcSection {
            singularity_threshold: 1e-4,
            singularity_max_damping: 5e-5,
            sigmoid_steepness: 10.0,
            coriolis_compensation: true,
        }
    }
}

/// `[base_admittance]`: the base's admittance (eq. 2, Table III).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdmittanceSection {
    /// M_v: kg, kg, kg m^2.
    pub m_v: [f64; 3],
    /// D_v: kg/s, kg/s, kg m^2/s.
    pub d_v: [f64; 3],
    /// Gain on the external wrench F_ext estimated from the arm's external torques (the
    /// environment's wrench on the hand, PANDA_STATUS' sign turned), whose base share drives
    /// the base admittance as tau_v_ext (eq. 2). The share follows the mode's first-task
    /// weights, like the task wrench (`WbcWorkspace::tau_task_with_external`): CLM and
    /// Locomotion (S_v^t = 1) pass all of J_v^T F_ext (the base yields to a push on the hand
    /// and to the door's reaction), Manipulation and MLM (S_v^t = 1000) about a thousandth
    /// (the base holds; the arm's impedance takes the push), transitions blend the two.
    /// Default 1.0, as `ControllerConfig`'s; 0 decouples the base from external forces.
    pub external_wrench_gain: f64,
    /// Damping of the pseudo-inverse that estimates that wrench from tau_ext.
    pub external_wrench_damping: f64,
}

impl Default for AdmittanceSection {
    fn default() -> Self {
        AdmittanceSection {
            m_v: [40.0, 40.0, 8.0],
            d_v: [128.0, 128.0, 25.6],
            external_wrench_gain: 1.0,
            external_wrench_damping: 1e-2,
        }
    }
}

impl ModelSection {
    /// The checks of `[model]`.
    pub(crate) fn validate(&self, e: &mut Errors) {
        if self.urdf.as_os_str().is_empty() {
            e.push("model.urdf", "must name a URDF file");
        }
        if let Some(v) = &self.mount_xyz {
            e.finite_all("model.mount_xyz", v);
        }
        if let Some(v) = &self.mount_rpy {
            e.finite_all("model.mount_rpy", v);
        }
        if let Some(v) = self.payload_mass {
            e.in_range("model.payload_mass", v, 0.0, 3.0);
        }
        if let Some(v) = &self.payload_com {
            e.finite_all("model.payload_com", v);
        }
        if let Some(v) = &self.payload_inertia {
            e.finite_all("model.payload_inertia", v);
        }
        if let Some(v) = &self.tcp_offset {
            e.finite_all("model.tcp_offset", v);
        }
        if let Some(l) = &self.tcp_link {
            if l.is_empty() || l.len() > 64 {
                e.push("model.tcp_link", "must be a link name of 1 to 64 bytes");
            }
        }
    }
}

impl ModesSection {
    /// The checks of `[modes]`: every effective weight and gain of every mode is positive.
    pub(crate) fn validate(&self, e: &mut Errors) {
        for mode in Mode::ALL {
            let p = self.params(mode);
            let base = format!("modes.{mode}");
            e.positive_all(&format!("{base}.s_v_task"), p.s_v_task.as_slice());
            e.positive_all(&format!("{base}.s_v_null"), p.s_v_null.as_slice());
            e.positive_all(&format!("{base}.s_r"), p.s_r.as_slice());
            e.positive_all(&format!("{base}.k_n"), p.k_n.as_slice());
        }
    }
}

impl ImpedanceSection {
    /// The checks of `[impedance]`.
    pub(crate) fn validate(&self, e: &mut Errors) {
        e.positive_all("impedance.k_tra", &self.k_tra.0);
        e.positive_all("impedance.k_rot", &self.k_rot.0);
        e.in_range("impedance.damping_ratio", self.damping_ratio, 0.0, 10.0);
        if self.damping_ratio == 0.0 {
            e.push(
                "impedance.damping_ratio",
                "must be > 0 (0 leaves the arm undamped)",
            );
        }
    }
}

impl NullspaceSection {
    /// The checks of `[nullspace]`.
    pub(crate) fn validate(&self, e: &mut Errors) {
        e.non_negative("nullspace.manipulability_gain", self.manipulability_gain);
        e.non_negative("nullspace.joint_limit_gain", self.joint_limit_gain);
        for (i, &d) in self.joint_damping.0.iter().enumerate() {
            e.non_negative(&format!("nullspace.joint_damping[{i}]"), d);
        }
        e.in_range("nullspace.gradient_step", self.gradient_step, 1e-7, 0.1);
        e.in_range("nullspace.pinv_damping", self.pinv_damping, 0.0, 1.0);
        if self.gradient_step == 0.0 {
            e.push("nullspace.gradient_step", "must be > 0");
        }
    }
}

impl WbcSection {
    /// The checks of `[wbc]`.
    pub(crate) fn validate(&self, e: &mut Errors) {
        e.in_range(
            "wbc.singularity_threshold",
            self.singularity_threshold,
            0.0,
            1.0,
        );
        if self.singularity_threshold == 0.0 {
            e.push("wbc.singularity_threshold", "must be > 0");
        }
        e.in_range(
            "wbc.singularity_max_damping",
            self.singularity_max_damping,
            0.0,
            1.0,
        );
        e.in_range("wbc.sigmoid_steepness", self.sigmoid_steepness, 1e-3, 100.0);
    }
}

impl AdmittanceSection {
    /// The checks of `[base_admittance]`.
    pub(crate) fn validate(&self, e: &mut Errors) {
        e.positive_all("base_admittance.m_v", &self.m_v);
        e.positive_all("base_admittance.d_v", &self.d_v);
        e.in_range(
            "base_admittance.external_wrench_gain",
            self.external_wrench_gain,
            0.0,
            1.0,
        );
        e.in_range(
            "base_admittance.external_wrench_damping",
            self.external_wrench_damping,
            0.0,
            1.0,
        );
    }
}
