//! The fake Panda: joint-space rigid-body dynamics of the same model the
//! controller uses, FCI-style gravity compensation, viscous friction, hard
//! joint stops with reflex, torque and torque-rate limit bookkeeping, and the
//! status figures libfranka reports.
//!
//! # Dynamics
//! `M(q) ddq = tau_motor + tau_ext + tau_base - C(q, dq) dq - g(q) - B dq`
//! (`tau_base`: the inertial forces of the moving base, see `world::inertial`), with
//! `tau_motor = tau_cmd + g(q)` when gravity compensation is on (FCI: the
//! commanded torque excludes gravity, the robot adds `g(q)` itself), so the two
//! `g` cancel and the arm moves as if weightless under `tau_cmd`; with it off
//! (`gravity_compensation = false`, a physics-test mode) `tau_motor = tau_cmd`
//! and the arm falls under gravity. The world integrates this with a linearly
//! implicit (semi-implicit) Euler step, see [`ImplicitTerms`].
//!
//! # Reported signals (libfranka names)
//! - `tau_J`: measured link-side torque, `tau_applied + g(q)` (gravity compensation
//!   on) or `tau_applied` (off).
//! - `tau_J_d`: the commanded torque as applied (after saturation), without gravity.
//! - `tau_ext_hat_filtered`: `-J^T F_env` through a first-order low-pass filter
//!   (default cut-off 100 Hz, like `franka::lowpassFilter`'s default). `F_env` is the
//!   force the environment (the door handle) exerts on the TCP; libfranka reports the
//!   counter-force, the wrench the robot exerts on the environment (libfranka issue #26),
//!   hence the minus sign.

use nalgebra::{SMatrix, SVector};

/// Number of arm joints.
pub const N: usize = 7;
/// 7-vector.
pub type Vec7 = SVector<f64, N>;
/// 7x7 matrix.
pub type Mat7 = SMatrix<f64, N, N>;

/// libfranka's `RobotMode`, with drake's lcmt_panda_status numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(i8)]
pub enum RobotMode {
    /// kOther.
    Other = 0,
    /// kIdle: no command has been applied yet (or recovered); the arm holds still.
    Idle = 1,
    /// kMove: torque commands are being applied.
    Move = 2,
    /// kGuiding.
    Guiding = 3,
    /// kReflex: a limit was hit; brakes hold the arm and commands are ignored.
    Reflex = 4,
    /// kUserStopped.
    UserStopped = 5,
    /// kAutomaticErrorRecovery.
    AutomaticErrorRecovery = 6,
}

impl RobotMode {
    /// The lcmt_panda_status `robot_mode` byte.
    pub fn as_i8(self) -> i8 {
        self as i8
    }
}

/// Why the arm went into reflex.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReflexReason {
    /// Joint `joint` (0-based) hit its position limit `limit` (rad).
    JointPositionLimit {
        /// Joint index, 0-based.
        joint: usize,
        /// The limit it hit (rad).
        limit: f64,
    },
    /// Joint `joint` commanded `tau` beyond `tau_max` (only with `reflex_on_limit_violation`).
    TorqueLimit {
        /// Joint index, 0-based.
        joint: usize,
        /// Commanded torque (Nm).
        tau: f64,
    },
    /// Joint `joint` commanded a torque step beyond the rate limit (only with `reflex_on_limit_violation`).
    TorqueRateLimit {
        /// Joint index, 0-based.
        joint: usize,
        /// Commanded rate (Nm/s).
        rate: f64,
    },
    /// Joint `joint` exceeded its velocity limit (only with `reflex_on_limit_violation`).
    VelocityLimit {
        /// Joint index, 0-based.
        joint: usize,
        /// Joint velocity (rad/s).
        dq: f64,
    },
    /// A command had a NaN or infinite torque (always a reflex, as libfranka rejects it).
    NonFiniteCommand,
    /// The external torque estimate of joint `joint` exceeded the collision threshold
    /// ([`CollisionThresholds::joint_torque`], libfranka's `setCollisionBehavior`).
    JointCollision {
        /// Joint index, 0-based.
        joint: usize,
        /// The estimate `tau_ext_hat_filtered` (Nm).
        tau_ext: f64,
    },
    /// A component of the external wrench estimate exceeded the Cartesian collision threshold
    /// ([`CollisionThresholds::cartesian`]).
    CartesianCollision {
        /// Component of `O_F_ext_hat_K`: 0-2 force x y z (N), 3-5 torque about x y z (Nm).
        axis: usize,
        /// Its value.
        value: f64,
    },
}

/// libfranka's `Robot::setCollisionBehavior` thresholds (the upper ones; drake-franka-driver
/// sets lower = upper): an external torque or wrench estimate above them is a collision, and
/// the robot stops in kReflex. The world checks them while the arm is under torque control,
/// once set ([`crate::World::set_collision_behavior`]; off by default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CollisionThresholds {
    /// Limit on `|tau_ext_hat_filtered[i]|` per joint (Nm).
    pub joint_torque: [f64; N],
    /// Limit on each component of `|O_F_ext_hat_K|`, the external wrench at the TCP in the
    /// arm's base frame (forces N, torques Nm).
    pub cartesian: [f64; 6],
}

impl CollisionThresholds {
    /// The same limit on every joint and on every Cartesian component, as the driver's
    /// `--joint_torque_limit` and `--cartesian_force_limit` set them.
    pub fn uniform(joint_torque: f64, cartesian: f64) -> Self {
        Self {
            joint_torque: [joint_torque; N],
            cartesian: [cartesian; 6],
        }
    }

    /// The first threshold exceeded by the joint estimate `tau_ext` or the wrench `wrench`.
    pub fn exceeded(&self, tau_ext: &[f64; N], wrench: &[f64; 6]) -> Option<ReflexReason> {
        for (joint, (&t, &lim)) in tau_ext.iter().zip(&self.joint_torque).enumerate() {
            if t.abs() > lim {
                return Some(ReflexReason::JointCollision { joint, tau_ext: t });
            }
        }
        for (axis, (&w, &lim)) in wrench.iter().zip(&self.cartesian).enumerate() {
            if w.abs() > lim {
                return Some(ReflexReason::CartesianCollision { axis, value: w });
            }
        }
        None
    }
}

/// How the torque of one [`crate::World::step_commanded`] reached the arm, for
/// `control_command_success_rate`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CommandArrival {
    /// A command arrived for this tick: counts as in time.
    InTime,
    /// None arrived (the torque is a held one or the driver's own): counts as missed.
    Missed,
    /// None arrived because the sim itself ran the tick early: left out of the rate.
    MissedBySim,
}

/// What went wrong in one tick, per joint.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickViolations {
    /// |tau_cmd| > tau_max (the torque was saturated).
    pub torque: [bool; N],
    /// |tau_cmd - tau_prev| / dt > dtau_max.
    pub torque_rate: [bool; N],
    /// The joint reached its position stop.
    pub joint_position: [bool; N],
    /// |dq| > dq_max after the step.
    pub joint_velocity: [bool; N],
    /// The command contained NaN or infinity.
    pub non_finite: bool,
}

impl TickViolations {
    /// True if anything was violated.
    pub fn any(&self) -> bool {
        self.non_finite
            || self.torque.iter().any(|&b| b)
            || self.torque_rate.iter().any(|&b| b)
            || self.joint_position.iter().any(|&b| b)
            || self.joint_velocity.iter().any(|&b| b)
    }
}

/// Cumulative counts of ticks with a violation, per kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ViolationCounts {
    /// Ticks with a torque above tau_max.
    pub torque: u64,
    /// Ticks with a torque rate above dtau_max.
    pub torque_rate: u64,
    /// Ticks with a joint at its position stop.
    pub joint_position: u64,
    /// Ticks with a joint above its velocity limit.
    pub joint_velocity: u64,
    /// Ticks with a non-finite command.
    pub non_finite: u64,
}

/// control_command_success_rate bookkeeping: the fraction of the last
/// `WINDOW` ticks whose command arrived in time (1.0 before any tick).
#[derive(Debug, Clone)]
pub struct SuccessRate {
    ring: [bool; Self::WINDOW],
    next: usize,
    filled: usize,
    hits: usize,
}

impl Default for SuccessRate {
    fn default() -> Self {
        Self {
            ring: [false; Self::WINDOW],
            next: 0,
            filled: 0,
            hits: 0,
        }
    }
}

impl SuccessRate {
    /// Window length (ticks).
    pub const WINDOW: usize = 100;

    /// Records whether this tick's command arrived in time.
    pub fn record(&mut self, arrived: bool) {
        if self.filled == Self::WINDOW {
            if self.ring[self.next] {
                self.hits -= 1;
            }
        } else {
            self.filled += 1;
        }
        self.ring[self.next] = arrived;
        if arrived {
            self.hits += 1;
        }
        self.next = (self.next + 1) % Self::WINDOW;
    }

    /// Fraction of the window's ticks that had their command in time.
    pub fn rate(&self) -> f64 {
        if self.filled == 0 {
            1.0
        } else {
            self.hits as f64 / self.filled as f64
        }
    }
}

/// Arm parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmParams {
    /// Viscous joint friction (Nm s/rad) per joint.
    pub friction: [f64; N],
    /// FCI gravity compensation (true on the real arm). False: gravity acts on the
    /// commanded torque (physics-test mode).
    pub gravity_compensation: bool,
    /// Cut-off of the tau_ext_hat_filtered low-pass (Hz).
    pub tau_ext_cutoff_hz: f64,
    /// Go into reflex on torque, torque-rate or velocity violations too (the real arm
    /// does). False: saturate the torque, count and report, keep going.
    pub reflex_on_limit_violation: bool,
    /// Physics sub-steps per `World::step` (>= 1).
    pub substeps: u32,
    /// Hard joint stops with reflex (true on the real arm). False: the joints pass
    /// through their limits freely (a physics-test mode, for energy checks).
    pub joint_limits: bool,
    /// The base's acceleration and turning act on the arm's links (as on the real
    /// robot). False: the arm's base is inertial.
    pub base_inertial_effects: bool,
}

impl Default for ArmParams {
    fn default() -> Self {
        Self {
            friction: [0.1; N],
            gravity_compensation: true,
            tau_ext_cutoff_hz: 100.0,
            reflex_on_limit_violation: false,
            substeps: 1,
            joint_limits: true,
            base_inertial_effects: true,
        }
    }
}

/// A torque command for the arm (Nm), gravity excluded as on FCI.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmCommand {
    /// Joint torques (Nm).
    pub tau: [f64; N],
}

/// The lcmt_panda_status-like figures of the arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmStatus {
    /// Joint positions (rad).
    pub q: [f64; N],
    /// Joint velocities (rad/s).
    pub dq: [f64; N],
    /// Measured link-side joint torques (Nm), gravity included when compensated.
    pub tau_j: [f64; N],
    /// Commanded torques as applied (Nm), gravity excluded.
    pub tau_j_d: [f64; N],
    /// Filtered external torque estimate (Nm), libfranka's sign.
    pub tau_ext_hat_filtered: [f64; N],
    /// Fraction of the last 100 ticks whose command arrived in time.
    pub control_command_success_rate: f64,
    /// Robot mode.
    pub robot_mode: RobotMode,
    /// Sim time (s) since the start.
    pub time: f64,
}

/// The stiff terms the world treats implicitly in one arm step: joint-space
/// damping `D_q` and stiffness `K_q` of the coupling (`J^T D J`, `J^T K J`), plus
/// the friction `B` from the parameters. The velocity update solves
/// `(M + dt (B + D_q) + dt^2 K_q) dq' = M dq + dt (tau_net) + dt D_q dq`,
/// where `tau_net` holds every force evaluated at the start of the step
/// (command, coupling force, -C dq, gravity when not compensated).
#[derive(Debug, Clone, Copy, Default)]
pub struct ImplicitTerms {
    /// Joint-space damping of the coupling (Nm s/rad).
    pub damping: Mat7,
    /// Joint-space stiffness of the coupling (Nm/rad).
    pub stiffness: Mat7,
}

/// The arm's state and bookkeeping.
#[derive(Debug, Clone)]
pub struct Arm {
    pub(crate) params: ArmParams,
    pub(crate) q: Vec7,
    pub(crate) dq: Vec7,
    pub(crate) tau_prev: Vec7,
    pub(crate) tau_j: Vec7,
    pub(crate) tau_j_d: Vec7,
    pub(crate) tau_ext_filtered: Vec7,
    pub(crate) mode: RobotMode,
    pub(crate) reflex: Option<ReflexReason>,
    pub(crate) tick: TickViolations,
    pub(crate) counts: ViolationCounts,
    pub(crate) success: SuccessRate,
}

/// x with A x = b for a symmetric positive definite A (its lower triangle read), by
/// Cholesky: `None` where a pivot is zero, negative or NaN. The operations of nalgebra
/// 0.33's `a.cholesky()?.solve(&b)`, in its order (column-wise axpy factorisation, forward
/// substitution by columns, back substitution by dot products summed from zero), so the
/// result is the same bit for bit (`moca demo door --out`: identical files); written out
/// for the fixed size because nalgebra's loops run over dynamic views, about half the
/// world's step time in this factorisation (issue 16).
fn cholesky_solve(mut a: Mat7, mut b: Vec7) -> Option<Vec7> {
    for j in 0..N {
        for k in 0..j {
            let factor = -a[(j, k)];
            for i in j..N {
                a[(i, j)] += factor * a[(i, k)];
            }
        }
        let diag = a[(j, j)];
        // nalgebra: zero, or no real square root (negative, NaN).
        if diag.is_nan() || diag <= 0.0 {
            return None;
        }
        let denom = diag.sqrt();
        a[(j, j)] = denom;
        for i in (j + 1)..N {
            a[(i, j)] /= denom;
        }
    }
    for i in 0..N {
        let coeff = b[i] / a[(i, i)];
        b[i] = coeff;
        for k in (i + 1)..N {
            b[k] += -coeff * a[(k, i)];
        }
    }
    for i in (0..N).rev() {
        let mut dot = 0.0;
        for k in (i + 1)..N {
            dot += a[(k, i)] * b[k];
        }
        b[i] = (b[i] - dot) / a[(i, i)];
    }
    Some(b)
}

impl Arm {
    /// An arm at `q`, `dq`, idle.
    pub fn new(params: ArmParams, q: Vec7, dq: Vec7) -> Self {
        Self {
            params,
            q,
            dq,
            tau_prev: Vec7::zeros(),
            tau_j: Vec7::zeros(),
            tau_j_d: Vec7::zeros(),
            tau_ext_filtered: Vec7::zeros(),
            mode: RobotMode::Idle,
            reflex: None,
            tick: TickViolations::default(),
            counts: ViolationCounts::default(),
            success: SuccessRate::default(),
        }
    }

    /// Checks the command against the limits, updates the bookkeeping, and
    /// returns the torque to apply (saturated to `tau_max`), or `None` when the
    /// arm is not accepting torque (reflex).
    pub(crate) fn admit_command(
        &mut self,
        cmd: &ArmCommand,
        tau_max: &Vec7,
        dtau_max: f64,
        dt: f64,
    ) -> Option<Vec7> {
        self.tick = TickViolations::default();
        if self.mode == RobotMode::Reflex {
            return None;
        }
        if cmd.tau.iter().any(|t| !t.is_finite()) {
            self.tick.non_finite = true;
            self.counts.non_finite += 1;
            self.enter_reflex(ReflexReason::NonFiniteCommand);
            return None;
        }
        self.mode = RobotMode::Move;
        let mut tau = Vec7::from_column_slice(&cmd.tau);
        let mut first: Option<ReflexReason> = None;
        // Small tolerance so a command saturated exactly at the limit passes.
        let rate_tol = 1e-9;
        for i in 0..N {
            let rate = (tau[i] - self.tau_prev[i]) / dt;
            if rate.abs() > dtau_max * (1.0 + rate_tol) {
                self.tick.torque_rate[i] = true;
                first.get_or_insert(ReflexReason::TorqueRateLimit { joint: i, rate });
            }
            if tau[i].abs() > tau_max[i] {
                self.tick.torque[i] = true;
                first.get_or_insert(ReflexReason::TorqueLimit {
                    joint: i,
                    tau: tau[i],
                });
                tau[i] = tau[i].clamp(-tau_max[i], tau_max[i]);
            }
        }
        if self.tick.torque.iter().any(|&b| b) {
            self.counts.torque += 1;
        }
        if self.tick.torque_rate.iter().any(|&b| b) {
            self.counts.torque_rate += 1;
        }
        if let (true, Some(r)) = (self.params.reflex_on_limit_violation, first) {
            self.enter_reflex(r);
            return None;
        }
        self.tau_prev = tau;
        Some(tau)
    }

    pub(crate) fn enter_reflex(&mut self, reason: ReflexReason) {
        if self.mode != RobotMode::Reflex {
            self.reflex = Some(reason);
        }
        self.mode = RobotMode::Reflex;
        self.dq = Vec7::zeros();
        self.tau_prev = Vec7::zeros();
        self.tau_j_d = Vec7::zeros();
    }

    /// Linearly implicit Euler velocity update, then the position update with the
    /// new velocity (semi-implicit Euler). `mass` is M(q), `tau_net` every
    /// explicit force (see [`ImplicitTerms`]).
    pub(crate) fn integrate(
        &mut self,
        mass: &Mat7,
        tau_net: &Vec7,
        implicit: &ImplicitTerms,
        dt: f64,
    ) -> bool {
        // Free (no coupling: the terms are zero), only friction is implicit; the sums
        // with zero terms are skipped, the result is the same.
        // (Over the slices: nalgebra's matrix == walks an element iterator, measured at a third
        // of this function's time.)
        let zero = |m: &Mat7| m.as_slice().iter().all(|&x| x == 0.0);
        let free = zero(&implicit.damping) && zero(&implicit.stiffness);
        let mut a = if free {
            *mass
        } else {
            mass + implicit.damping * dt + implicit.stiffness * (dt * dt)
        };
        for i in 0..N {
            a[(i, i)] += dt * self.params.friction[i];
        }
        let rhs = if free {
            mass * self.dq + tau_net * dt
        } else {
            mass * self.dq + tau_net * dt + implicit.damping * self.dq * dt
        };
        match cholesky_solve(a, rhs) {
            Some(dq) => {
                self.dq = dq;
                self.q += self.dq * dt;
                true
            }
            None => false,
        }
    }

    /// Hard stops: clamps q into [q_min, q_max], removes the velocity into the
    /// stop and raises a reflex for the first joint found there.
    pub(crate) fn enforce_limits(&mut self, q_min: &Vec7, q_max: &Vec7, dq_max: &Vec7) {
        let mut hit = None;
        for i in (0..N).filter(|_| self.params.joint_limits) {
            if self.q[i] > q_max[i] {
                self.q[i] = q_max[i];
                self.tick.joint_position[i] = true;
                hit.get_or_insert(ReflexReason::JointPositionLimit {
                    joint: i,
                    limit: q_max[i],
                });
            } else if self.q[i] < q_min[i] {
                self.q[i] = q_min[i];
                self.tick.joint_position[i] = true;
                hit.get_or_insert(ReflexReason::JointPositionLimit {
                    joint: i,
                    limit: q_min[i],
                });
            }
        }
        let mut vel = None;
        for i in 0..N {
            if self.dq[i].abs() > dq_max[i] {
                self.tick.joint_velocity[i] = true;
                vel.get_or_insert(ReflexReason::VelocityLimit {
                    joint: i,
                    dq: self.dq[i],
                });
            }
        }
        if vel.is_some() {
            self.counts.joint_velocity += 1;
        }
        if let Some(r) = hit {
            self.counts.joint_position += 1;
            self.enter_reflex(r);
        } else if let (true, Some(r)) = (self.params.reflex_on_limit_violation, vel) {
            self.enter_reflex(r);
        }
    }

    /// First-order low-pass update of the external torque estimate.
    pub(crate) fn filter_tau_ext(&mut self, raw: &Vec7, dt: f64) {
        let fc = self.params.tau_ext_cutoff_hz;
        let alpha = if fc > 0.0 {
            let tc = 1.0 / (core::f64::consts::TAU * fc);
            dt / (dt + tc)
        } else {
            1.0
        };
        self.tau_ext_filtered += (raw - self.tau_ext_filtered) * alpha;
    }

    /// Joint positions.
    pub fn q(&self) -> &Vec7 {
        &self.q
    }

    /// Joint velocities.
    pub fn dq(&self) -> &Vec7 {
        &self.dq
    }

    /// Robot mode.
    pub fn mode(&self) -> RobotMode {
        self.mode
    }

    /// Why the arm is (or last was) in reflex.
    pub fn reflex_reason(&self) -> Option<ReflexReason> {
        self.reflex
    }

    /// Violations of the last tick.
    pub fn tick_violations(&self) -> &TickViolations {
        &self.tick
    }

    /// Violation counts since the start.
    pub fn violation_counts(&self) -> &ViolationCounts {
        &self.counts
    }

    /// Parameters.
    pub fn params(&self) -> &ArmParams {
        &self.params
    }

    /// Success-rate bookkeeping.
    pub fn success_rate(&self) -> &SuccessRate {
        &self.success
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The written-out solve is nalgebra's `cholesky().solve()` bit for bit on random SPD
    /// matrices of condition up to ~1e8 (the world's M + dt D + dt^2 K), and refuses what
    /// nalgebra refuses (indefinite, zero pivot, NaN).
    #[test]
    fn cholesky_solve_is_nalgebras_bit_for_bit() {
        let mut rng = crate::rng::Rng::seed_from_u64(7);
        for n in 0..2000 {
            let g = Mat7::from_fn(|_, _| rng.normal());
            let scale = 10f64.powf(8.0 * rng.uniform());
            let a = g * g.transpose() + Mat7::from_diagonal_element(1.0 / scale);
            let b = Vec7::from_fn(|_, _| rng.normal());
            let want = a.cholesky().map(|c| c.solve(&b)).expect("SPD");
            let got = cholesky_solve(a, b).expect("SPD");
            for i in 0..N {
                assert_eq!(got[i].to_bits(), want[i].to_bits(), "matrix {n}, row {i}");
            }
        }
        let mut indefinite = Mat7::identity();
        indefinite[(3, 3)] = -1.0;
        let mut zero = Mat7::identity();
        zero[(6, 6)] = 0.0;
        let mut nan = Mat7::identity();
        nan[(2, 0)] = f64::NAN;
        for m in [indefinite, zero, nan] {
            assert!(m.cholesky().is_none());
            assert!(cholesky_solve(m, Vec7::repeat(1.0)).is_none());
        }
    }

    #[test]
    fn success_rate_window() {
        let mut s = SuccessRate::default();
        assert_eq!(s.rate(), 1.0);
        for _ in 0..50 {
            s.record(true);
        }
        for _ in 0..50 {
            s.record(false);
        }
        assert!((s.rate() - 0.5).abs() < 1e-12);
        for _ in 0..100 {
            s.record(true);
        }
        assert_eq!(s.rate(), 1.0);
        s.record(false);
        assert!((s.rate() - 0.99).abs() < 1e-12);
    }

    #[test]
    fn rate_and_torque_limits_are_reported() {
        let mut a = Arm::new(ArmParams::default(), Vec7::zeros(), Vec7::zeros());
        let tau_max = Vec7::from_column_slice(&[87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]);
        let mut c = ArmCommand::default();
        c.tau[0] = 0.5; // 500 Nm/s: fine
        assert!(a.admit_command(&c, &tau_max, 1000.0, 1e-3).is_some());
        assert!(!a.tick_violations().any());
        c.tau[0] = 2.0; // 1500 Nm/s
        c.tau[4] = 20.0; // beyond 12 Nm and beyond the rate
        let t = a.admit_command(&c, &tau_max, 1000.0, 1e-3).unwrap();
        assert!(a.tick_violations().torque_rate[0]);
        assert!(a.tick_violations().torque[4]);
        assert!(!a.tick_violations().torque[0]);
        assert_eq!(t[4], 12.0);
        assert_eq!(a.violation_counts().torque, 1);
        assert_eq!(a.violation_counts().torque_rate, 1);
        assert_eq!(a.mode(), RobotMode::Move);
    }

    #[test]
    fn strict_mode_reflexes_on_violation_and_nan_always_does() {
        let p = ArmParams {
            reflex_on_limit_violation: true,
            ..ArmParams::default()
        };
        let tau_max = Vec7::repeat(87.0);
        let mut a = Arm::new(p, Vec7::zeros(), Vec7::zeros());
        let mut c = ArmCommand::default();
        c.tau[2] = 5.0;
        assert!(a.admit_command(&c, &tau_max, 1000.0, 1e-3).is_none());
        assert_eq!(a.mode(), RobotMode::Reflex);
        assert!(matches!(
            a.reflex_reason(),
            Some(ReflexReason::TorqueRateLimit { joint: 2, .. })
        ));

        let mut b = Arm::new(ArmParams::default(), Vec7::zeros(), Vec7::zeros());
        c.tau[2] = f64::NAN;
        assert!(b.admit_command(&c, &tau_max, 1000.0, 1e-3).is_none());
        assert_eq!(b.reflex_reason(), Some(ReflexReason::NonFiniteCommand));
    }
}
