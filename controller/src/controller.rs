//! The MOCA whole-body controller: one [`Controller::update`] per 1 kHz tick, libfranka
//! style (robot state and period in, command out).
//!
//! One tick:
//! 1. check the input (finite q, dq, tau_ext, target; positive period): a bad input is
//!    refused, and the command ramps to zero within the limits ([`Status::Refused`]);
//! 2. the model: kinematics, J (6x10), M_r, C_r dq_r ([`crate::kinematics::update`]);
//! 3. Lambda, its singularity measure ([`WbcWorkspace::prepare`]) and the damping D by
//!    double diagonalization; F_c = -K e - D (xdot - xdot_d) ([`crate::impedance`]);
//! 4. tau_0: manipulability gradient (32)-(33) for the base, joint-limit gradient (34)
//!    for the arm, minus nullspace joint damping ([`crate::nullspace`]);
//! 5. tau = (1 - s)(tau_task + tau_null)_A + s (tau_task + tau_null)_B for the mode blend
//!    ([`crate::modes`]; s = 1 and A = B when settled), by the block forms (15), (20);
//! 6. arm: tau_r + C_r dq_r (no gravity: FCI compensates it), limited in torque and
//!    torque rate; base: tau_v (+ the external wrench's base share, weighted as the task's) into the
//!    admittance, limited, rotated into the base frame, mecanum wheel speeds.
//!
//! `update` never allocates and never panics; its time is bounded (fixed-size
//! algebra, capped iterations).
//!
//! Conventions: a refused or faulted tick does not advance the mode blend (the
//! transition pauses), keeps the base admittance state and rate-limits the arm torque
//! towards zero. `tau_ext` is the joint torque the environment applies to the arm, so
//! F_ext = (J_r^T)^+ tau_ext is the wrench the environment applies at the TCP (a source
//! with the opposite sign must be negated by the caller). The mode command is sent
//! every tick; see [`ModeBlend::command`] for reversals and latching.
use crate::base::{
    external_wrench, wheel_speeds, AdmittanceConfig, BaseAdmittance, MecanumGeometry,
};
use crate::damping::{
    double_diagonalization, double_diagonalization_warm, DampingError, GeometricMeanDamping, XI,
};
use crate::impedance::{pose_error, stiffness, K_ROT, K_TRA};
use crate::kinematics::{update as model_update, update_without_gravity_reusing, ArmAngles, Data};
use crate::limits::{limit_arm_torque, ArmLimits, BaseLimits, LimitFlags};
use crate::model::Model;
use crate::modes::{Mode, ModeBlend, ModeParamError, ModeTable, DEFAULT_STEEPNESS, N_MODES};
use crate::nullspace::{
    base_manipulability_gradient_analytic_and_manip, base_manipulability_gradient_at_offsets,
    joint_limit_index, joint_limit_index_gradient, manipulability, tau0 as make_tau0,
    NullspaceConfig, ANALYTIC_GRADIENT_MIN_GAP,
};
use crate::wbc::{SingularityConfig, Vector10, Vector7, WbcError, WbcWorkspace, Weights};
use nalgebra::{Isometry3, Matrix6, Vector3, Vector4, Vector6};

/// Every gain, weight and limit of the controller. `Default` = the paper (Tables II, III)
/// plus the documented choices of this crate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    /// Mode weights and nullspace gains (Table II).
    pub modes: ModeTable,
    /// Translational stiffness diagonal (N/m), Table III: 600.
    pub k_tra: Vector3<f64>,
    /// Rotational stiffness diagonal (Nm/rad), Table III: 30.
    pub k_rot: Vector3<f64>,
    /// Damping ratios of the double diagonalization, Table III: 0.7.
    pub xi: Vector6<f64>,
    /// Base admittance M_v, D_v (Table III); M_v is also the base block of M in the WBC.
    pub admittance: AdmittanceConfig,
    /// Base velocity and acceleration limits.
    pub base_limits: BaseLimits,
    /// Arm torque and torque-rate limits (Franka FCI).
    pub arm_limits: ArmLimits,
    /// tau_0 gains, difference step, nullspace joint damping.
    pub nullspace: NullspaceConfig,
    /// Singularity threshold and damping of the WBC inversions.
    pub singularity: SingularityConfig,
    /// Mecanum geometry.
    pub mecanum: MecanumGeometry,
    /// Gain of the external wrench whose weighted base share drives the base admittance
    /// (`WbcWorkspace::tau_task_with_external`; 0 disables). Default 1.
    pub external_wrench_gain: f64,
    /// Damping of (J_r^T)^+ in the external wrench estimate. Default 1e-2.
    pub external_wrench_damping: f64,
    /// Add C_r(q, dq) dq_r to the arm command. Default true.
    pub coriolis_compensation: bool,
    /// Mode at start-up. Default Locomotion (the door task starts with it).
    pub initial_mode: Mode,
    /// Steepness of the transition sigmoid ([`crate::modes::sigmoid`]). Default 10.
    pub sigmoid_steepness: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            modes: ModeTable::default(),
            k_tra: Vector3::repeat(K_TRA),
            k_rot: Vector3::repeat(K_ROT),
            xi: Vector6::repeat(XI),
            admittance: AdmittanceConfig::default(),
            base_limits: BaseLimits::default(),
            arm_limits: ArmLimits::default(),
            nullspace: NullspaceConfig::default(),
            singularity: SingularityConfig::default(),
            mecanum: MecanumGeometry::default(),
            external_wrench_gain: 1.0,
            external_wrench_damping: 1e-2,
            coriolis_compensation: true,
            initial_mode: Mode::Locomotion,
            sigmoid_steepness: DEFAULT_STEEPNESS,
        }
    }
}

/// A configuration value that cannot be used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ConfigError {
    /// A mode's weight or gain (which mode, which entry).
    Mode(Mode, ModeParamError),
    /// A named scalar or vector entry is not finite or out of range.
    Value {
        /// Config field name.
        field: &'static str,
        /// Entry index (0 for scalars).
        index: usize,
        /// What is wrong.
        reason: &'static str,
    },
}

fn check_pos(field: &'static str, v: &[f64]) -> Result<(), ConfigError> {
    for (index, &x) in v.iter().enumerate() {
        if !x.is_finite() {
            return Err(ConfigError::Value {
                field,
                index,
                reason: "not finite",
            });
        }
        if x <= 0.0 {
            return Err(ConfigError::Value {
                field,
                index,
                reason: "must be positive",
            });
        }
    }
    Ok(())
}

fn check_nonneg(field: &'static str, v: &[f64]) -> Result<(), ConfigError> {
    for (index, &x) in v.iter().enumerate() {
        if !x.is_finite() {
            return Err(ConfigError::Value {
                field,
                index,
                reason: "not finite",
            });
        }
        if x < 0.0 {
            return Err(ConfigError::Value {
                field,
                index,
                reason: "must not be negative",
            });
        }
    }
    Ok(())
}

impl ControllerConfig {
    /// The defaults with the arm limits of `model` (tau_max, torque rate).
    pub fn for_model(model: &Model) -> Self {
        Self {
            arm_limits: ArmLimits {
                tau_max: model.tau_max,
                tau_rate_max: model.dtau_max,
            },
            ..Self::default()
        }
    }

    /// Check every value; the error names the field and entry.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.modes
            .validate()
            .map_err(|(m, e)| ConfigError::Mode(m, e))?;
        check_pos("k_tra", self.k_tra.as_slice())?;
        check_pos("k_rot", self.k_rot.as_slice())?;
        check_nonneg("xi", self.xi.as_slice())?;
        check_pos("admittance.m_v", self.admittance.m_v.as_slice())?;
        check_nonneg("admittance.d_v", self.admittance.d_v.as_slice())?;
        let b = &self.base_limits;
        check_pos("base_limits", &[b.v_max, b.w_max, b.a_max, b.alpha_max])?;
        check_pos("arm_limits.tau_max", self.arm_limits.tau_max.as_slice())?;
        check_pos("arm_limits.tau_rate_max", &[self.arm_limits.tau_rate_max])?;
        let n = &self.nullspace;
        check_nonneg("nullspace.manipulability_gain", &[n.manipulability_gain])?;
        check_nonneg("nullspace.joint_limit_gain", &[n.joint_limit_gain])?;
        check_pos("nullspace.step", &[n.step])?;
        check_nonneg("nullspace.pinv_damping", &[n.pinv_damping])?;
        check_nonneg("nullspace.joint_damping", n.joint_damping.as_slice())?;
        check_pos("singularity.threshold", &[self.singularity.threshold])?;
        check_nonneg("singularity.max_damping", &[self.singularity.max_damping])?;
        let g = &self.mecanum;
        check_pos("mecanum", &[g.wheel_radius, g.lx, g.ly])?;
        check_nonneg("external_wrench_gain", &[self.external_wrench_gain])?;
        check_nonneg("external_wrench_damping", &[self.external_wrench_damping])?;
        check_pos("sigmoid_steepness", &[self.sigmoid_steepness])?;
        Ok(())
    }
}

/// One tick's input (robot state, target, mode command).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerInput {
    /// q = (x, y, yaw, q1..q7): base pose from odometry, arm joint angles.
    pub q: Vector10,
    /// dq: base velocity (world frame x, y, yaw rates) and arm joint velocities.
    pub dq: Vector10,
    /// External joint torques of the arm (what the environment applies; Franka's
    /// tau_ext_hat_filtered), for the base's external wrench.
    pub tau_ext: Vector7,
    /// Target TCP pose in the world.
    pub target: Isometry3<f64>,
    /// Target TCP twist in the world (feed-forward of the damping term); zero if none.
    pub target_twist: Vector6<f64>,
    /// Commanded mode.
    pub mode: Mode,
    /// Transition time to the commanded mode (s).
    pub transition_time: f64,
    /// Scale of the Cartesian stiffness, in [0, 1] (1: Table III's K). A resume from the
    /// stop's hold ramps it from 0 so the arm does not jump to a target it drifted from.
    pub stiffness_scale: f64,
}

impl ControllerInput {
    /// At rest at `q`, holding `target`, in `mode`.
    pub fn new(q: Vector10, target: Isometry3<f64>, mode: Mode) -> Self {
        Self {
            q,
            dq: Vector10::zeros(),
            tau_ext: Vector7::zeros(),
            target,
            target_twist: Vector6::zeros(),
            mode,
            transition_time: 0.0,
            stiffness_scale: 1.0,
        }
    }
}

/// Why an input was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputError {
    /// `q[index]` is not finite.
    NonFiniteQ { index: usize },
    /// `dq[index]` is not finite.
    NonFiniteDq { index: usize },
    /// `tau_ext[index]` is not finite.
    NonFiniteTauExt { index: usize },
    /// The target pose is not finite (or its quaternion is not unit).
    BadTarget,
    /// The target twist is not finite.
    NonFiniteTargetTwist,
    /// The period dt is not finite and positive.
    BadPeriod,
    /// The stiffness scale is not in [0, 1].
    BadStiffnessScale,
}

/// Outcome of a tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Status {
    /// Command computed.
    #[default]
    Ok,
    /// Input refused; the command ramps to zero within the limits.
    Refused(InputError),
    /// The WBC could not be computed (e.g. M_r not SPD, non-finite model output); the
    /// command ramps to zero within the limits.
    Fault(WbcError),
}

/// Figures of one tick, for telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Telemetry {
    /// Pose error e (Franka convention).
    pub pose_error: Vector6<f64>,
    /// F_c.
    pub f_c: Vector6<f64>,
    /// tau_0 (before K_n).
    pub tau0: Vector10,
    /// Blended tau_task.
    pub tau_task: Vector10,
    /// Blended tau_null.
    pub tau_null: Vector10,
    /// tau = tau_task + tau_null (before Coriolis and limits).
    pub tau: Vector10,
    /// sigma_min / sigma_max of the translational arm Jacobian.
    pub manipulability: f64,
    /// omega(q_r) (34).
    pub joint_limit_index: f64,
    /// Blend factor s (1 when settled).
    pub blend: f64,
    /// Mode blended from.
    pub mode_from: Mode,
    /// Mode blended to (the active mode when settled).
    pub mode_to: Mode,
    /// J counted as singular (damped inversions).
    pub singular: bool,
    /// Cholesky pivot ratio of Lambda^-1.
    pub pivot_ratio: f64,
    /// The damping design failed this tick and the last good D was used.
    pub damping_fallback: bool,
    /// Limits hit this tick.
    pub limits: LimitFlags,
}

/// One tick's command.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControllerOutput {
    /// Arm torque command (Nm): tau_r + C_r dq_r, no gravity, after limits.
    pub tau_arm: Vector7,
    /// Base velocity reference in the world frame (xd, yd, yawd), after limits.
    pub base_velocity_world: Vector3<f64>,
    /// Base velocity reference in the base frame (vx, vy, wz), after limits.
    pub base_velocity_base: Vector3<f64>,
    /// Wheel speeds FL, FR, RL, RR (rad/s).
    pub wheel_speeds: Vector4<f64>,
    /// Figures of this tick.
    pub telemetry: Telemetry,
    /// Ok, refused or fault.
    pub status: Status,
}

/// What [`Controller::evaluate`] is asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvaluationRequest {
    /// Configuration (x, y, yaw, q1..q7).
    pub q: Vector10,
    /// Velocity.
    pub dq: Vector10,
    /// Mode whose weights are used.
    pub mode: Mode,
    /// Target pose (None: F_c = 0).
    pub target: Option<Isometry3<f64>>,
    /// tau_0 to use (None: computed as on the tick path).
    pub tau0: Option<Vector10>,
}

/// Everything the WBC computes at one configuration for one mode (for inspection tools
/// such as `moca inspect`; not on the tick path).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Evaluation {
    /// Lambda (6x6).
    pub lambda: Matrix6<f64>,
    /// F_c (zero without a target).
    pub wrench: Vector6<f64>,
    /// tau_0 used.
    pub tau0: Vector10,
    /// P_W of the mode (10x10, block form (20)).
    pub projector: nalgebra::SMatrix<f64, 10, 10>,
    /// tau_task of the mode.
    pub tau_task: Vector10,
    /// tau_null = P_W K_n tau_0.
    pub tau_null: Vector10,
    /// tau_task + tau_null (before limits).
    pub tau: Vector10,
    /// sigma_min / sigma_max.
    pub manipulability: f64,
    /// omega(q_r).
    pub joint_limit_index: f64,
    /// Singular flag.
    pub singular: bool,
}

/// The last two damping designs' eigenvectors (6x6) and a slot for the next, in place: the
/// warm starts of [`GeometricMeanDamping::design_tracked_into`]. Rotating the roles instead of
/// moving `Option<Matrix6>`s saves three 6x6 copies a tick (memcpy, callgrind, tick bench).
#[derive(Debug, Clone)]
struct EigenHistory {
    v: [Matrix6<f64>; 3],
    /// `v[phase]` is the last, `v[(phase + 1) % 3]` the one before, the third the next.
    phase: usize,
    /// How many of the last and the one before are valid (0, 1 or 2).
    len: u8,
}

impl Default for EigenHistory {
    fn default() -> Self {
        Self {
            v: [Matrix6::zeros(); 3],
            phase: 0,
            len: 0,
        }
    }
}

impl EigenHistory {
    fn clear(&mut self) {
        self.len = 0;
    }

    /// The last design's eigenvectors.
    fn last(&self) -> Option<&Matrix6<f64>> {
        (self.len >= 1).then_some(&self.v[self.phase])
    }

    /// (the last, the one before, the slot for the next).
    fn roles(
        &mut self,
    ) -> (
        Option<&Matrix6<f64>>,
        Option<&Matrix6<f64>>,
        &mut Matrix6<f64>,
    ) {
        let len = self.len;
        let [a, b, c] = &mut self.v;
        let (v1, v2, out) = match self.phase {
            0 => (&*a, &*b, c),
            1 => (&*b, &*c, a),
            _ => (&*c, &*a, b),
        };
        ((len >= 1).then_some(v1), (len >= 2).then_some(v2), out)
    }

    /// The slot for the next, written, becomes the last; the last becomes the one before.
    fn rotate(&mut self) {
        self.phase = (self.phase + 2) % 3;
        self.len = (self.len + 1).min(2);
    }

    /// `v` is the last, and there is none before.
    fn set_only(&mut self, v: &Matrix6<f64>) {
        self.v[self.phase] = *v;
        self.len = 1;
    }

    /// The one before is dropped (the last stays).
    fn forget_before(&mut self) {
        self.len = self.len.min(1);
    }
}

/// The controller with all its state, preallocated.
#[derive(Debug, Clone)]
pub struct Controller {
    config: ControllerConfig,
    k: Matrix6<f64>,
    d: Matrix6<f64>,
    /// The damping design's eigenvectors: the last tick's (the warm start), the geometric-mean
    /// design's of the tick before (with the last, the extrapolated warm start of
    /// [`GeometricMeanDamping::design_tracked`]) and the slot the next design writes. The
    /// roles rotate over the three ([`EigenHistory`]); nothing is copied.
    damping_v: EigenHistory,
    /// The geometric-mean damping design when all xi_i are equal (Table III); else None
    /// and the double diagonalization runs.
    damping_gm: Option<GeometricMeanDamping>,
    ws: WbcWorkspace,
    /// Each mode's (task, nullspace) weights of (15) and (20), built once from `config.modes`
    /// (indexed by [`Mode::index`]); an `Err` stops the tick in that mode as the per-tick check
    /// did.
    weights: [Result<(Weights, Weights), WbcError>; N_MODES],
    blend: ModeBlend,
    admittance: BaseAdmittance,
    prev_tau: Vector7,
}

impl Controller {
    /// A controller for `model` with `config` (validated). Everything is allocated here.
    pub fn new(model: &Model, config: ControllerConfig) -> Result<Self, ConfigError> {
        let _ = model;
        config.validate()?;
        let k = stiffness(&config.k_tra, &config.k_rot);
        // Initial D (used only if the first design fails): unit-inertia design.
        let d = Matrix6::from_diagonal(&Vector6::from_fn(|i, _| {
            2.0 * config.xi[i] * crate::wbc::fm::sqrt(k[(i, i)])
        }));
        let mut blend = ModeBlend::new(config.initial_mode);
        blend.steepness = config.sigmoid_steepness;
        Ok(Self {
            config,
            k,
            d,
            damping_v: EigenHistory::default(),
            damping_gm: GeometricMeanDamping::new(&k, &config.xi),
            ws: WbcWorkspace::new(config.singularity),
            weights: Mode::ALL.map(|m| {
                let p = config.modes.get(m);
                Ok((
                    Weights::new(&p.s_v_task, &p.s_r)?,
                    Weights::new(&p.s_v_null, &p.s_r)?,
                ))
            }),
            blend,
            admittance: BaseAdmittance::new(),
            prev_tau: Vector7::zeros(),
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// The mode blend state.
    pub fn blend(&self) -> &ModeBlend {
        &self.blend
    }

    /// The WBC workspace of the last tick (Lambda, M_r^-1, singularity).
    pub fn workspace(&self) -> &WbcWorkspace {
        &self.ws
    }

    /// The impedance damping D of the last tick.
    pub fn damping_matrix(&self) -> &Matrix6<f64> {
        &self.d
    }

    /// Back to rest: zero previous torque, base admittance at rest, settled in `mode`.
    pub fn reset(&mut self, mode: Mode) {
        self.reset_from(mode, &Vector7::zeros());
    }

    /// Start again in `mode` from the arm torque `tau` last commanded (e.g. the stop's hold):
    /// the torque-rate limit ramps from it, so a resume does not jump.
    pub fn reset_from(&mut self, mode: Mode, tau: &Vector7) {
        self.prev_tau = *tau;
        self.damping_v.clear();
        self.admittance.reset();
        self.blend = ModeBlend::new(mode);
        self.blend.steepness = self.config.sigmoid_steepness;
    }

    fn check_input(input: &ControllerInput, dt: f64) -> Result<(), InputError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(InputError::BadPeriod);
        }
        if let Some(index) = input.q.as_slice().iter().position(|x| !x.is_finite()) {
            return Err(InputError::NonFiniteQ { index });
        }
        if let Some(index) = input.dq.as_slice().iter().position(|x| !x.is_finite()) {
            return Err(InputError::NonFiniteDq { index });
        }
        if let Some(index) = input.tau_ext.as_slice().iter().position(|x| !x.is_finite()) {
            return Err(InputError::NonFiniteTauExt { index });
        }
        let t = &input.target;
        let qn = t.rotation.coords.norm();
        if !crate::all_finite(t.translation.vector.as_slice())
            || !crate::all_finite(t.rotation.coords.as_slice())
            || (qn - 1.0).abs() > 1e-6
        {
            return Err(InputError::BadTarget);
        }
        if !crate::all_finite(input.target_twist.as_slice()) {
            return Err(InputError::NonFiniteTargetTwist);
        }
        if !(0.0..=1.0).contains(&input.stiffness_scale) {
            return Err(InputError::BadStiffnessScale);
        }
        Ok(())
    }

    /// The stop path: torque and base velocity ramp to zero within the limits.
    fn stop(&mut self, yaw: f64, dt: f64, status: Status) -> ControllerOutput {
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 1e-3 };
        let (tau, hit_t, hit_r) = limit_arm_torque(
            &self.prev_tau,
            &Vector7::zeros(),
            &self.config.arm_limits,
            dt,
        );
        self.prev_tau = tau;
        let c = self
            .admittance
            .command(&self.config.base_limits, &Vector3::zeros(), yaw, dt);
        let mut out = ControllerOutput {
            tau_arm: tau,
            base_velocity_world: c.v_world,
            base_velocity_base: c.v_base,
            wheel_speeds: wheel_speeds(&self.config.mecanum, &c.v_base),
            status,
            ..ControllerOutput::default()
        };
        out.telemetry.limits = LimitFlags {
            arm_torque: hit_t,
            arm_torque_rate: hit_r,
            base_velocity: c.velocity_limited,
            base_acceleration: c.acceleration_limited,
        };
        out.telemetry.mode_from = self.blend.from;
        out.telemetry.mode_to = self.blend.to;
        out.telemetry.blend = self.blend.s();
        out
    }

    /// tau_0 at the state in `data` (after the model update).
    fn compute_tau0(&self, model: &Model, data: &Data) -> (Vector10, f64, f64) {
        let q_r: Vector7 = data.q.fixed_rows::<7>(3).into_owned();
        let n = &self.config.nullspace;
        let r = data.ee_pose.translation.vector - data.base_pose.translation.vector;
        // Manip comes with the analytic gradient (the same eigenvalues, bit for bit).
        let mut manip = None;
        let grad_base = if n.manipulability_gain != 0.0 {
            // Analytic; (33)'s central differences where Manip bends sharply.
            match base_manipulability_gradient_analytic_and_manip(
                &data.arm.jacobian_arm,
                &self.ws.jr,
                &r,
                n.pinv_damping,
                ANALYTIC_GRADIENT_MIN_GAP,
            ) {
                Some((g, m)) => {
                    manip = Some(m);
                    g
                }
                None => {
                    let angles = ArmAngles::new(&q_r);
                    base_manipulability_gradient_at_offsets(
                        &self.ws.jr,
                        &r,
                        n.step,
                        n.pinv_damping,
                        |d| angles.translational_jacobian_at_offset(model, d),
                    )
                }
            }
        } else {
            Vector3::zeros()
        };
        let grad_w = joint_limit_index_gradient(&q_r, &model.q_min, &model.q_max);
        let t0 = make_tau0(n, &grad_base, &grad_w, &data.dq);
        let manip = manip.unwrap_or_else(|| {
            manipulability(&data.arm.jacobian_arm.fixed_rows::<3>(0).into_owned())
        });
        let omega = joint_limit_index(&q_r, &model.q_min, &model.q_max);
        (t0, manip, omega)
    }

    /// One tick: state and period in, command out (see the module documentation). `data`
    /// is updated to the input's state except `gravity_arm`, which the tick does not use
    /// ([`crate::kinematics::update_without_gravity`]; [`Controller::evaluate`] fills it).
    pub fn update(
        &mut self,
        model: &Model,
        data: &mut Data,
        input: &ControllerInput,
        dt: f64,
    ) -> ControllerOutput {
        self.update_reusing(model, data, input, dt, None)
    }

    /// [`Controller::update`], with the arm's part of the model update taken from `arm`
    /// when that workspace was updated at the input's arm angles and rates, bit for bit (a
    /// simulator's model of the same arm at the state it reports, in-process): see
    /// [`crate::kinematics::update_without_gravity_reusing`]. The output is the same, bit
    /// for bit, as [`Controller::update`]'s.
    pub fn update_reusing(
        &mut self,
        model: &Model,
        data: &mut Data,
        input: &ControllerInput,
        dt: f64,
        arm: Option<&Data>,
    ) -> ControllerOutput {
        let yaw = if input.q[2].is_finite() {
            input.q[2]
        } else {
            0.0
        };
        if let Err(e) = Self::check_input(input, dt) {
            return self.stop(yaw, dt, Status::Refused(e));
        }
        self.blend.command(input.mode, input.transition_time);

        // Model (without g_r: the tick never reads it, FCI compensates gravity).
        update_without_gravity_reusing(model, data, &input.q, &input.dq, arm);
        let m_v = self.config.admittance.m_v;
        if let Err(e) = self.ws.prepare(&data.jacobian, &m_v, &data.arm.mass_arm) {
            return self.stop(yaw, dt, Status::Fault(e));
        }

        // Impedance.
        let mut damping_fallback = false;
        // Warm-started from last tick's eigenvectors. Common xi: one SPD square root
        // (geometric-mean form, same D); else, or if that fails, the double diagonalization.
        let fast = self.damping_gm.as_ref().is_some_and(|g| {
            let (v1, v2, out) = self.damping_v.roles();
            g.design_tracked_into(&self.ws.lambda, v1, v2, &mut self.d, out)
                .is_ok()
        });
        if fast {
            self.damping_v.rotate();
        } else {
            let v_prev = if self.damping_gm.is_some() {
                None // the fast path's eigenvectors are of another matrix
            } else {
                self.damping_v.last()
            };
            match double_diagonalization_warm(&self.ws.lambda, &self.k, &self.config.xi, v_prev) {
                Ok(design) => {
                    self.d = design.d;
                    self.damping_v.set_only(&design.v);
                }
                Err(DampingError::InertiaNotPositiveDefinite)
                | Err(DampingError::StiffnessNotPositiveDefinite)
                | Err(DampingError::BadDampingRatio) => {
                    damping_fallback = true;
                    self.damping_v.forget_before();
                }
            }
        }
        let e = pose_error(&data.ee_pose, &input.target);
        let f_c =
            -(self.k * e) * input.stiffness_scale - self.d * (data.ee_twist - input.target_twist);

        // Secondary task input.
        let (t0, manip, omega) = self.compute_tau0(model, data);

        // Mode blend.
        let s = self.blend.s();
        let (a, b) = (self.blend.from, self.blend.to);
        // The environment's wrench at the TCP; its base share follows the weights (eq. 2's
        // tau_v^ext, see `tau_task_with_external`).
        let f_ext = external_wrench(
            &self.ws.jr,
            &input.tau_ext,
            self.config.external_wrench_damping,
            self.config.external_wrench_gain,
        );
        let modes = &self.config.modes;
        let (mut tau_task, mut tau_v_ext, mut tau_null) =
            match mode_torques(&mut self.ws, &self.weights, modes, b, &f_c, &f_ext, &t0) {
                Ok(r) => r,
                Err(e) => return self.stop(yaw, dt, Status::Fault(e)),
            };
        if a != b && s < 1.0 {
            match mode_torques(&mut self.ws, &self.weights, modes, a, &f_c, &f_ext, &t0) {
                Ok((t, x, n)) => {
                    tau_task = t * (1.0 - s) + tau_task * s;
                    tau_v_ext = x * (1.0 - s) + tau_v_ext * s;
                    tau_null = n * (1.0 - s) + tau_null * s;
                }
                Err(e) => return self.stop(yaw, dt, Status::Fault(e)),
            }
        }
        let tau = tau_task + tau_null;
        if !crate::all_finite(tau.as_slice()) {
            return self.stop(yaw, dt, Status::Fault(WbcError::Singular));
        }

        // Arm command.
        let mut tau_r: Vector7 = tau.fixed_rows::<7>(3).into_owned();
        if self.config.coriolis_compensation {
            tau_r += data.arm.coriolis_arm;
        }
        let (tau_arm, hit_t, hit_r) =
            limit_arm_torque(&self.prev_tau, &tau_r, &self.config.arm_limits, dt);
        self.prev_tau = tau_arm;

        // Base command.
        let tau_v: Vector3<f64> = tau.fixed_rows::<3>(0).into_owned();
        let c = self.admittance.step(
            &self.config.admittance,
            &self.config.base_limits,
            &tau_v,
            &tau_v_ext,
            yaw,
            dt,
        );

        let telemetry = Telemetry {
            pose_error: e,
            f_c,
            tau0: t0,
            tau_task,
            tau_null,
            tau,
            manipulability: manip,
            joint_limit_index: omega,
            blend: s,
            mode_from: a,
            mode_to: b,
            singular: self.ws.singular,
            pivot_ratio: self.ws.pivot_ratio,
            damping_fallback,
            limits: LimitFlags {
                arm_torque: hit_t,
                arm_torque_rate: hit_r,
                base_velocity: c.velocity_limited,
                base_acceleration: c.acceleration_limited,
            },
        };
        self.blend.advance(dt);
        ControllerOutput {
            tau_arm,
            base_velocity_world: c.v_world,
            base_velocity_base: c.v_base,
            wheel_speeds: wheel_speeds(&self.config.mecanum, &c.v_base),
            telemetry,
            status: Status::Ok,
        }
    }

    /// The WBC at one configuration in one mode, stateless (for `moca inspect`): the
    /// model is updated into `data`; `target` None gives F_c = 0; `tau0` None computes it.
    pub fn evaluate(
        &mut self,
        model: &Model,
        data: &mut Data,
        req: &EvaluationRequest,
    ) -> Result<Evaluation, WbcError> {
        let (q, dq, mode) = (&req.q, &req.dq, req.mode);
        let (target, tau0) = (req.target.as_ref(), req.tau0.as_ref());
        if !(crate::all_finite(q.as_slice()) && crate::all_finite(dq.as_slice())) {
            return Err(WbcError::Singular);
        }
        model_update(model, data, q, dq);
        self.ws.prepare(
            &data.jacobian,
            &self.config.admittance.m_v,
            &data.arm.mass_arm,
        )?;
        let wrench = match target {
            Some(t) => {
                if let Ok(dd) = double_diagonalization(&self.ws.lambda, &self.k, &self.config.xi) {
                    self.d = dd.d;
                }
                -(self.k * pose_error(&data.ee_pose, t)) - self.d * data.ee_twist
            }
            None => Vector6::zeros(),
        };
        let (t0_c, manip, omega) = self.compute_tau0(model, data);
        let t0 = tau0.copied().unwrap_or(t0_c);
        let p = *self.config.modes.get(mode);
        let tau_task = self.ws.tau_task(&p.s_v_task, &p.s_r, &wrench)?;
        let tau_null = self.ws.tau_null(&p.s_v_null, &p.s_r, &p.k_n, &t0)?;
        Ok(Evaluation {
            lambda: self.ws.lambda,
            wrench,
            tau0: t0,
            projector: self.ws.projector(&p.s_v_null, &p.s_r)?,
            tau_task,
            tau_null,
            tau: tau_task + tau_null,
            manipulability: manip,
            joint_limit_index: omega,
            singular: self.ws.singular,
        })
    }
}

/// One mode's (tau_task, tau_v_ext, tau_null) ([`WbcWorkspace::tau_task_and_null_weighted`])
/// with its weights built once ([`Controller::new`]), borrowed in place (a copy of the
/// pair was 640 bytes a mode a tick, and is more now).
#[allow(clippy::type_complexity)]
fn mode_torques(
    ws: &mut WbcWorkspace,
    weights: &[Result<(Weights, Weights), WbcError>; N_MODES],
    modes: &ModeTable,
    mode: Mode,
    f_c: &Vector6<f64>,
    f_ext: &Vector6<f64>,
    t0: &Vector10,
) -> Result<(Vector10, Vector3<f64>, Vector10), WbcError> {
    let (task, null) = weights[mode.index()].as_ref().map_err(|e| *e)?;
    ws.tau_task_and_null_weighted(task, null, f_c, f_ext, &modes.get(mode).k_n, t0)
}

/// M = blockdiag(M_v, M_r) for telemetry and inspection (10x10).
pub fn whole_body_mass(m_v: &Vector3<f64>, data: &Data) -> nalgebra::SMatrix<f64, 10, 10> {
    crate::wbc::mass_matrix(m_v, &data.arm.mass_arm)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The history's roles after pushes, a reset and a fallback are those of the two
    /// `Option<Matrix6>` it replaced (the last, the one before), over several rotations.
    #[test]
    fn eigen_history_keeps_the_last_two_designs() {
        let mut h = EigenHistory::default();
        let mut want: (Option<Matrix6<f64>>, Option<Matrix6<f64>>) = (None, None);
        for k in 0..10 {
            let (v1, v2, out) = h.roles();
            assert_eq!((v1.copied(), v2.copied()), want, "push {k}");
            *out = Matrix6::repeat(k as f64);
            h.rotate();
            want = (Some(Matrix6::repeat(k as f64)), want.0);
            assert_eq!(h.last().copied(), want.0, "push {k}");
            if k == 4 {
                h.forget_before();
                want.1 = None;
            }
            if k == 6 {
                h.set_only(&Matrix6::repeat(-1.0));
                want = (Some(Matrix6::repeat(-1.0)), None);
            }
        }
        h.clear();
        let (v1, v2, _) = h.roles();
        assert!(v1.is_none() && v2.is_none());
    }
}
