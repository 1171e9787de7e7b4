//! The world as a library: the fake Panda on the mobile base, the four wheel
//! drives and the door, stepped together. Pure computation, no I/O, no
//! allocation per step, deterministic given the scenario's seed.
//!
//! One [`World::step`] (normally 1 ms):
//! 1. the arm command is checked against the torque and torque-rate limits
//!    ([`arm`]); in reflex or idle the arm is held by its brakes;
//! 2. per physics sub-step: the handle coupling force (a spring-damper between
//!    the TCP and the grasp point on the door) is evaluated at the current
//!    state; the arm's velocities are updated by a linearly implicit Euler step
//!    (friction and the coupling's stiffness and damping implicit, everything
//!    else explicit) and its positions with the new velocities; the door gets the
//!    opposite force as a hinge torque; the wheels and base advance ([`base`]);
//!    the joint stops are enforced; the model is updated at the new state, so
//!    that every accessor describes the same instant; with collision thresholds set
//!    ([`World::set_collision_behavior`], libfranka's `setCollisionBehavior`) an
//!    external torque or wrench estimate above them is a reflex.
//!
//! Stepping: [`World::step`] / [`World::step_missed`] (the world repeats the last
//! command on a missed tick, FCI-style), or, under a driver that answers every tick
//! itself (the sim's fake drake-franka-driver), [`World::step_commanded`] with the
//! torque of each tick and [`World::step_uncontrolled`] while no controller runs;
//! [`World::begin_control`] and [`World::automatic_error_recovery`] start and end
//! a control session.

pub mod arm;
pub mod base;
pub mod door;
pub mod inertial;
pub mod params;
pub mod rng;

use controller::kinematics::{update, Data};
use controller::model::Model;
use nalgebra::{Isometry3, SMatrix, SVector, UnitQuaternion, Vector3};

pub use arm::{
    ArmCommand, ArmParams, ArmStatus, CollisionThresholds, CommandArrival, ReflexReason, RobotMode,
    SuccessRate, TickViolations, ViolationCounts,
};
pub use base::{BasePose, Mecanum, PerWheel, WheelParams, N_WHEELS};
pub use door::DoorParams;
pub use params::WorldParams;

use arm::{Arm, ImplicitTerms, Mat7, Vec7};
use base::Base;
use door::Door;

/// Handle grasp parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct GraspParams {
    /// A grasp succeeds when the TCP is this close to the handle (m).
    pub tolerance: f64,
    /// Coupling spring stiffness between TCP and grasp point (N/m).
    pub stiffness: f64,
    /// Coupling damping (N s/m).
    pub damping: f64,
    /// Rotational coupling stiffness between the hand and the handle (N m/rad): the hand
    /// holds the handle, so the door takes torque as well as force. 0: a ball joint.
    pub rot_stiffness: f64,
    /// Rotational coupling damping (N m s/rad).
    pub rot_damping: f64,
}

impl Default for GraspParams {
    /// The grasp of the shipped scenario: a stiff point coupling (2000 N/m) and a softer
    /// rotational one (20 N m/rad), since a soft hand (MOCA's Pisa/IIT SoftHand) gives most
    /// about the handle; both estimates, not measured figures.
    fn default() -> Self {
        Self {
            tolerance: 0.03,
            stiffness: 2000.0,
            damping: 50.0,
            rot_stiffness: 20.0,
            rot_damping: 0.5,
        }
    }
}

/// A constant force on the TCP (world frame) over a time window: a person pushing the hand
/// (issue 11's external-torque test). It enters the arm's dynamics as `J^T f`, like the
/// handle's force, and so the arm's external-torque estimate; the base is moved by its
/// wheels only (as the real one, whose drives hold their speed against a push).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct PushParams {
    /// The force (N, world frame), zero: no push.
    pub force: [f64; 3],
    /// A torque (Nm, world frame) with it, applied through the angular rows of the TCP's
    /// Jacobian (a hand turned by a person; the step-response test's known torque). Zero
    /// by default.
    pub torque: [f64; 3],
    /// Sim time it starts (s).
    pub start_s: f64,
    /// How long it lasts (s); infinite: until the end.
    pub duration_s: f64,
}

impl Default for PushParams {
    fn default() -> Self {
        Self {
            force: [0.0; 3],
            torque: [0.0; 3],
            start_s: 0.0,
            duration_s: f64::INFINITY,
        }
    }
}

impl PushParams {
    /// The force at sim time `t` (zero outside the window).
    pub fn force_at(&self, t: f64) -> [f64; 3] {
        if self.active(t) {
            self.force
        } else {
            [0.0; 3]
        }
    }

    /// The torque at sim time `t` (zero outside the window).
    pub fn torque_at(&self, t: f64) -> [f64; 3] {
        if self.active(t) {
            self.torque
        } else {
            [0.0; 3]
        }
    }

    fn active(&self, t: f64) -> bool {
        t >= self.start_s && t - self.start_s < self.duration_s
    }
}

/// Ground truth, for tests and plots (not what the real robot reports).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    /// Sim time (s).
    pub time: f64,
    /// Base pose in the world.
    pub base_pose: BasePose,
    /// Base velocity in the world (xdot, ydot, yawdot).
    pub base_velocity: [f64; 3],
    /// TCP pose in the world.
    pub ee_pose: Isometry3<f64>,
    /// TCP twist in the world (v then w).
    pub ee_twist: [f64; 6],
    /// Door angle (rad), 0 closed.
    pub door_angle: f64,
    /// Door rate (rad/s).
    pub door_rate: f64,
    /// Handle position in the world.
    pub handle_position: [f64; 3],
    /// True while the hand holds the handle.
    pub grasped: bool,
    /// Wrench the door (and a push) exerts on the TCP (world frame, force then torque)
    /// during the last step.
    pub contact_wrench: [f64; 6],
}

/// Why a world cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    /// The initial joint position is outside the model's limits.
    #[error("initial arm.q[{joint}] = {q} rad is outside the joint limits [{min}, {max}]")]
    InitialJointOutOfLimits {
        /// Joint index, 0-based.
        joint: usize,
        /// The value.
        q: f64,
        /// Lower limit.
        min: f64,
        /// Upper limit.
        max: f64,
    },
    /// A scenario number is not finite.
    #[error("scenario field `{0}` is not a finite number")]
    NonFinite(&'static str),
    /// A scenario built in code fails the checks a scenario file gets.
    #[error("scenario field `{field}`: {reason}")]
    InvalidScenario {
        /// Dotted path of the field.
        field: String,
        /// What is wrong.
        reason: String,
    },
}

/// Why a step was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum StepError {
    /// dt must be finite and positive.
    #[error("time step dt = {0} s is not a positive finite number")]
    InvalidTimeStep(f64),
}

/// Why a grasp failed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GraspError {
    /// The TCP is too far from the handle.
    #[error("grasp failed: the TCP is {distance:.3} m from the handle, more than the tolerance {tolerance:.3} m")]
    TooFar {
        /// TCP-handle distance (m).
        distance: f64,
        /// Tolerance (m).
        tolerance: f64,
    },
    /// The hand already holds the handle.
    #[error("grasp failed: the hand already holds the handle")]
    AlreadyGrasped,
}

/// Why a release failed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ReleaseError {
    /// Nothing to release.
    #[error("release failed: the hand holds nothing")]
    NotGrasped,
}

/// Why an error recovery failed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RecoverError {
    /// Recovery only makes sense in reflex.
    #[error("error recovery refused: the arm is not in reflex (mode {0:?})")]
    NotInReflex(RobotMode),
}

/// The simulated world.
#[derive(Debug, Clone)]
pub struct World {
    model: Model,
    data: Data,
    arm: Arm,
    base: Base,
    door: Door,
    grasp: GraspParams,
    push: PushParams,
    last_cmd: ArmCommand,
    contact_force: [f64; 3],
    contact_torque: [f64; 3],
    ee_twist: [f64; 6],
    time: f64,
    collision: Option<CollisionThresholds>,
}

fn finite(x: f64, field: &'static str) -> Result<(), WorldError> {
    if x.is_finite() {
        Ok(())
    } else {
        Err(WorldError::NonFinite(field))
    }
}

/// A time step must be finite and positive.
fn check_dt(dt: f64) -> Result<(), StepError> {
    if dt.is_finite() && dt > 0.0 {
        Ok(())
    } else {
        Err(StepError::InvalidTimeStep(dt))
    }
}

impl World {
    /// Builds the world of `params` around the arm `model`.
    pub fn new(model: Model, params: &WorldParams) -> Result<World, WorldError> {
        params
            .validate()
            .map_err(|(field, reason)| WorldError::InvalidScenario { field, reason })?;
        let q = Vec7::from_column_slice(&params.arm_q);
        let dq = Vec7::from_column_slice(&params.arm_dq);
        for i in 0..arm::N {
            finite(q[i], "arm.q")?;
            finite(dq[i], "arm.dq")?;
            if q[i] < model.q_min[i] || q[i] > model.q_max[i] {
                return Err(WorldError::InitialJointOutOfLimits {
                    joint: i,
                    q: q[i],
                    min: model.q_min[i],
                    max: model.q_max[i],
                });
            }
        }
        let pose = params.base_pose;
        finite(pose.x, "base.x")?;
        finite(pose.y, "base.y")?;
        finite(pose.yaw, "base.yaw")?;
        let data = Data::new(&model);
        let mut w = World {
            arm: Arm::new(params.arm, q, dq),
            base: Base::new(params.wheels, params.mecanum, pose, params.seed),
            door: Door::new(params.door),
            grasp: params.grasp,
            push: params.push,
            model,
            data,
            last_cmd: ArmCommand::default(),
            contact_force: [0.0; 3],
            contact_torque: [0.0; 3],
            ee_twist: [0.0; 6],
            time: 0.0,
            collision: None,
        };
        w.refresh_model();
        Ok(w)
    }

    fn q10(&self) -> (SVector<f64, 10>, SVector<f64, 10>) {
        let p = self.base.pose();
        let v = self.base.velocity_world();
        let mut q = SVector::<f64, 10>::zeros();
        let mut dq = SVector::<f64, 10>::zeros();
        q[0] = p.x;
        q[1] = p.y;
        q[2] = p.yaw;
        dq[0] = v[0];
        dq[1] = v[1];
        dq[2] = v[2];
        for i in 0..arm::N {
            q[3 + i] = self.arm.q[i];
            dq[3 + i] = self.arm.dq[i];
        }
        (q, dq)
    }

    fn refresh_model(&mut self) {
        let (q, dq) = self.q10();
        update(&self.model, &mut self.data, &q, &dq);
        let t = self.data.jacobian * dq;
        for k in 0..6 {
            self.ee_twist[k] = t[k];
        }
    }

    /// TCP position in the world, at the current state.
    fn tcp(&self) -> [f64; 3] {
        let p = self.data.ee_pose.translation.vector;
        [p[0], p[1], p[2]]
    }

    /// One tick with the command `cmd` arriving in time.
    pub fn step(
        &mut self,
        cmd: &ArmCommand,
        wheel_cmd: &PerWheel<f64>,
        dt: f64,
    ) -> Result<(), StepError> {
        check_dt(dt)?;
        self.arm.success.record(true);
        self.last_cmd = *cmd;
        self.advance(Some(cmd), wheel_cmd, dt);
        Ok(())
    }

    /// One tick whose arm command did not arrive in time: the previous command is
    /// applied again (as FCI does) and the success rate drops. While the arm is
    /// idle (no command yet, or just recovered) it stays idle and held.
    pub fn step_missed(&mut self, wheel_cmd: &PerWheel<f64>, dt: f64) -> Result<(), StepError> {
        check_dt(dt)?;
        self.arm.success.record(false);
        self.step_missed_by_sim(wheel_cmd, dt)
    }

    /// One tick without a fresh command because the sim itself ran it before the bridge could
    /// answer the last status (a catch-up tick after the sim stalled): as [`World::step_missed`],
    /// but the success rate is not charged (the tick is left out of its window).
    pub fn step_missed_by_sim(
        &mut self,
        wheel_cmd: &PerWheel<f64>,
        dt: f64,
    ) -> Result<(), StepError> {
        check_dt(dt)?;
        let cmd = self.last_cmd;
        let cmd = (self.arm.mode != RobotMode::Idle).then_some(&cmd);
        self.advance(cmd, wheel_cmd, dt);
        Ok(())
    }

    /// One tick under a torque controller that answers every tick (drake-franka-driver's
    /// callback: the bridge's command, a held one, or its damping): `cmd` is applied whether or
    /// not the arm was idle (it goes to kMove), and `arrival` says whether a command arrived for
    /// this tick (for the success rate; the applied command is not repeated on later ticks by
    /// the world, the caller passes one every tick).
    pub fn step_commanded(
        &mut self,
        cmd: &ArmCommand,
        arrival: CommandArrival,
        wheel_cmd: &PerWheel<f64>,
        dt: f64,
    ) -> Result<(), StepError> {
        check_dt(dt)?;
        match arrival {
            CommandArrival::InTime => self.arm.success.record(true),
            CommandArrival::Missed => self.arm.success.record(false),
            CommandArrival::MissedBySim => {}
        }
        self.last_cmd = *cmd;
        self.advance(Some(cmd), wheel_cmd, dt);
        Ok(())
    }

    /// One tick without a control session (no driver running, or it just stopped): the arm
    /// takes no torque and is held still, whatever its mode; the base, the wheels and the door
    /// go on. The success rate is not touched.
    pub fn step_uncontrolled(
        &mut self,
        wheel_cmd: &PerWheel<f64>,
        dt: f64,
    ) -> Result<(), StepError> {
        check_dt(dt)?;
        self.advance(None, wheel_cmd, dt);
        Ok(())
    }

    /// A torque control session starts (libfranka's `Robot::control`): an idle arm goes to
    /// kMove, as FCI reports it while a controller runs. Other modes are left alone.
    pub fn begin_control(&mut self) {
        if self.arm.mode == RobotMode::Idle {
            self.arm.mode = RobotMode::Move;
        }
    }

    /// libfranka's `Robot::automaticErrorRecovery` after the control session ended with an
    /// exception (a reflex, or the controller threw): from any mode the arm is idle (kIdle) and
    /// still, its reflex cleared, the torque history and the success-rate window reset (a new
    /// session starts afresh).
    pub fn automatic_error_recovery(&mut self) {
        let a = &mut self.arm;
        a.mode = RobotMode::Idle;
        a.reflex = None;
        a.dq = Vec7::zeros();
        a.tau_prev = Vec7::zeros();
        a.tau_j_d = Vec7::zeros();
        a.success = SuccessRate::default();
        self.last_cmd = ArmCommand::default();
    }

    /// Sets libfranka's collision behaviour (`Robot::setCollisionBehavior`, upper thresholds):
    /// while the arm is under torque, an external torque or wrench estimate above them puts it
    /// into kReflex ([`ReflexReason::JointCollision`], [`ReflexReason::CartesianCollision`]).
    /// `None` (the default): no collision detection.
    pub fn set_collision_behavior(&mut self, thresholds: Option<CollisionThresholds>) {
        self.collision = thresholds;
    }

    /// The collision thresholds in force.
    pub fn collision_behavior(&self) -> Option<&CollisionThresholds> {
        self.collision.as_ref()
    }

    /// libfranka's `O_F_ext_hat_K` as the world estimates it: the wrench the robot exerts on
    /// the environment at the TCP (the negative of the door's wrench on it), expressed in the
    /// arm's base frame (`panda_link0`: the mobile base's yaw, then the mount rotation).
    pub fn external_wrench(&self) -> [f64; 6] {
        let (f, t) = (self.contact_force, self.contact_torque);
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.base.pose().yaw)
            * self.model.mount.rotation;
        let fo = r.inverse_transform_vector(&Vector3::new(-f[0], -f[1], -f[2]));
        let to = r.inverse_transform_vector(&Vector3::new(-t[0], -t[1], -t[2]));
        [fo[0], fo[1], fo[2], to[0], to[1], to[2]]
    }

    /// Advances one tick: `cmd` is admitted as the arm's torque (checked against the limits),
    /// `None` holds the arm (no torque, brakes).
    fn advance(&mut self, cmd: Option<&ArmCommand>, wheel_cmd: &PerWheel<f64>, dt: f64) {
        let tau = match cmd {
            None => {
                self.arm.tick = TickViolations::default();
                None
            }
            Some(cmd) => self
                .arm
                .admit_command(cmd, &self.model.tau_max, self.model.dtau_max, dt),
        };
        let n = self.arm.params.substeps.max(1);
        let h = dt / n as f64;
        let (k, d) = (self.grasp.stiffness, self.grasp.damping);
        let (kr, dr) = (self.grasp.rot_stiffness, self.grasp.rot_damping);
        for _ in 0..n {
            // The base moves by its wheels alone; its motion over this sub-step
            // shakes the arm (see `inertial`).
            self.base.step(wheel_cmd, h);
            // Coupling force at the current state (the model data is current).
            let p = self.tcp();
            let v = [self.ee_twist[0], self.ee_twist[1], self.ee_twist[2]];
            let attach = self.door.attachment();
            let f = match attach {
                Some((pa, va)) => {
                    let mut f = [0.0; 3];
                    for a in 0..3 {
                        f[a] = -k * (p[a] - pa[a]) - d * (v[a] - va[a]);
                    }
                    f
                }
                None => [0.0; 3],
            };
            // The hand holds the handle: a torsional spring-damper between the hand's
            // orientation and the one it had at the grasp, turned with the leaf.
            let t_grasp = match self.door.attachment_rotation() {
                Some((r_ref, w_ref)) if attach.is_some() => {
                    let e = (self.data.ee_pose.rotation * r_ref.inverse()).scaled_axis();
                    let w = [self.ee_twist[3], self.ee_twist[4], self.ee_twist[5]];
                    let mut t = [0.0; 3];
                    for a in 0..3 {
                        t[a] = -kr * e[a] - dr * (w[a] - w_ref[a]);
                    }
                    t
                }
                _ => [0.0; 3],
            };
            let f_door = f;
            let push = self.push.force_at(self.time);
            let f = [f[0] + push[0], f[1] + push[1], f[2] + push[2]];
            self.contact_force = f;
            // Linear and angular rows of the world Jacobian, arm columns.
            let jl: SMatrix<f64, 3, 7> = self.data.jacobian.fixed_view::<3, 7>(0, 3).into_owned();
            let ja: SMatrix<f64, 3, 7> = self.data.jacobian.fixed_view::<3, 7>(3, 3).into_owned();
            let fv = SVector::<f64, 3>::new(f[0], f[1], f[2]);
            let push_t = self.push.torque_at(self.time);
            let tv = SVector::<f64, 3>::new(
                t_grasp[0] + push_t[0],
                t_grasp[1] + push_t[1],
                t_grasp[2] + push_t[2],
            );
            self.contact_torque = [tv[0], tv[1], tv[2]];
            let tau_ext = jl.transpose() * fv + ja.transpose() * tv;
            let g = self.data.gravity_arm;
            match tau {
                Some(tau) => {
                    let mut tau_net = tau + tau_ext - self.data.arm.coriolis_arm;
                    if self.arm.params.base_inertial_effects {
                        tau_net += inertial::base_inertial_torque(
                            &self.model,
                            &self.data,
                            &self.base.motion(),
                            &self.arm.dq,
                        );
                    }
                    if !self.arm.params.gravity_compensation {
                        tau_net -= g;
                    }
                    let implicit = if attach.is_some() {
                        let jtj: Mat7 = jl.transpose() * jl;
                        let jtj_a: Mat7 = ja.transpose() * ja;
                        ImplicitTerms {
                            damping: jtj * d + jtj_a * dr,
                            stiffness: jtj * k + jtj_a * kr,
                        }
                    } else {
                        ImplicitTerms::default()
                    };
                    let mass = self.data.arm.mass_arm;
                    if !self.arm.integrate(&mass, &tau_net, &implicit, h) {
                        // M + dt(...) not positive definite: cannot happen for a valid
                        // model; hold the arm rather than integrate garbage.
                        self.arm.dq = Vec7::zeros();
                    }
                    self.arm.tau_j_d = tau;
                    self.arm.tau_j = if self.arm.params.gravity_compensation {
                        tau + g
                    } else {
                        tau
                    };
                }
                None => {
                    // Idle or reflex: the brakes hold the arm.
                    self.arm.dq = Vec7::zeros();
                    self.arm.tau_j_d = Vec7::zeros();
                    // The brakes carry gravity and the contact: the sensors see them.
                    self.arm.tau_j = if self.arm.params.gravity_compensation {
                        g - tau_ext
                    } else {
                        -tau_ext
                    };
                }
            }
            self.arm.filter_tau_ext(&(-tau_ext), h);
            if let Some((pa, _)) = attach {
                // The door takes the reaction of the coupling (not the push).
                let tau_door = self
                    .door
                    .torque_of(&pa, &[-f_door[0], -f_door[1], -f_door[2]])
                    + self
                        .door
                        .torque_of_moment(&[-t_grasp[0], -t_grasp[1], -t_grasp[2]]);
                self.door.step(tau_door, h);
            } else {
                self.door.step(0.0, h);
            }
            if tau.is_some() {
                self.arm
                    .enforce_limits(&self.model.q_min, &self.model.q_max, &self.model.dq_max);
            }
            self.refresh_model();
            if let (Some(_), Some(c)) = (tau, self.collision) {
                if self.arm.mode != RobotMode::Reflex {
                    let mut t = [0.0; arm::N];
                    t.copy_from_slice(self.arm.tau_ext_filtered.as_slice());
                    if let Some(r) = c.exceeded(&t, &self.external_wrench()) {
                        self.arm.enter_reflex(r);
                    }
                }
            }
            self.time += h;
        }
    }

    /// Closes the hand on the handle: succeeds when the TCP is within the grasp
    /// tolerance of the handle; returns the TCP-handle distance. The grasp point
    /// is where the TCP is (so the coupling starts unstretched) and moves with the door.
    pub fn grasp(&mut self) -> Result<f64, GraspError> {
        if self.door.is_attached() {
            return Err(GraspError::AlreadyGrasped);
        }
        let p = self.tcp();
        let h = self.door.handle_position();
        let distance =
            ((p[0] - h[0]).powi(2) + (p[1] - h[1]).powi(2) + (p[2] - h[2]).powi(2)).sqrt();
        if distance <= self.grasp.tolerance {
            let r = self.data.ee_pose.rotation;
            self.door.attach(&p, &r);
            Ok(distance)
        } else {
            Err(GraspError::TooFar {
                distance,
                tolerance: self.grasp.tolerance,
            })
        }
    }

    /// Opens the hand.
    pub fn release(&mut self) -> Result<(), ReleaseError> {
        if !self.door.is_attached() {
            return Err(ReleaseError::NotGrasped);
        }
        self.door.detach();
        self.contact_force = [0.0; 3];
        self.contact_torque = [0.0; 3];
        Ok(())
    }

    /// Automatic error recovery after a reflex: the arm becomes idle and accepts
    /// torque again from the next command.
    pub fn recover(&mut self) -> Result<(), RecoverError> {
        if self.arm.mode != RobotMode::Reflex {
            return Err(RecoverError::NotInReflex(self.arm.mode));
        }
        self.arm.mode = RobotMode::Idle;
        self.arm.reflex = None;
        Ok(())
    }

    /// The arm's status, as lcmt_panda_status carries it.
    pub fn arm_status(&self) -> ArmStatus {
        let a = &self.arm;
        let mut s = ArmStatus {
            q: [0.0; 7],
            dq: [0.0; 7],
            tau_j: [0.0; 7],
            tau_j_d: [0.0; 7],
            tau_ext_hat_filtered: [0.0; 7],
            control_command_success_rate: a.success.rate(),
            robot_mode: a.mode,
            time: self.time,
        };
        for i in 0..arm::N {
            s.q[i] = a.q[i];
            s.dq[i] = a.dq[i];
            s.tau_j[i] = a.tau_j[i];
            s.tau_j_d[i] = a.tau_j_d[i];
            s.tau_ext_hat_filtered[i] = a.tau_ext_filtered[i];
        }
        s
    }

    /// The arm (mode, reflex reason, violations).
    pub fn arm(&self) -> &Arm {
        &self.arm
    }

    /// Realised wheel speeds as the encoders see them (rad/s, FL FR RL RR).
    pub fn wheel_velocities(&self) -> PerWheel<f64> {
        self.base.wheel_velocities()
    }

    /// Wheel angles as the encoders integrate them (rad, unquantized).
    pub fn wheel_positions(&self) -> PerWheel<f64> {
        self.base.wheel_angles()
    }

    /// Encoder positions (counts).
    pub fn encoder_counts(&self) -> PerWheel<i64> {
        self.base.encoder_counts()
    }

    /// The base (wheel parameters, geometry, pose).
    pub fn base(&self) -> &Base {
        &self.base
    }

    /// The door.
    pub fn door(&self) -> &Door {
        &self.door
    }

    /// The arm model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The model data at the current state (M, C dq, g, Jacobians, TCP pose).
    pub fn data(&self) -> &Data {
        &self.data
    }

    /// Sim time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Ground truth at the current state.
    pub fn ground_truth(&self) -> GroundTruth {
        let (f, t) = (self.contact_force, self.contact_torque);
        GroundTruth {
            time: self.time,
            base_pose: self.base.pose(),
            base_velocity: self.base.velocity_world(),
            ee_pose: self.data.ee_pose,
            ee_twist: self.ee_twist,
            door_angle: self.door.angle(),
            door_rate: self.door.rate(),
            handle_position: self.door.handle_position(),
            grasped: self.door.is_attached(),
            contact_wrench: [f[0], f[1], f[2], t[0], t[1], t[2]],
        }
    }
}
