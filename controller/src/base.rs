//! The mobile base: admittance (eq. 2, Table III), frame change, mecanum kinematics,
//! odometry, and the external wrench fed to the admittance.
//!
//! Admittance: M_v qdd_v + D_v qd_v = tau_v + tau_v_ext, integrated with an implicit
//! (backward) Euler step per axis, qd(k+1) = (M qd(k) + dt tau) / (M + dt D), stable for
//! any dt. Its state is the world-frame velocity reference (xd, yd, yawd); it is rotated
//! into the base frame, limited there ([`crate::limits::limit_base_velocity`]), and the
//! limited command is rotated back into the state (so the limits also bound the state).
//!
//! Mecanum wheels, X configuration (rollers at 45 deg), wheel order **FL, FR, RL, RR**,
//! each wheel speed in rad/s, positive when the wheel rolls the robot forward:
//!   w_FL = (vx - vy - (lx+ly) wz) / r,   w_FR = (vx + vy + (lx+ly) wz) / r,
//!   w_RL = (vx + vy - (lx+ly) wz) / r,   w_RR = (vx - vy + (lx+ly) wz) / r,
//! with lx the half wheelbase (x) and ly the half track (y). Motor-side sign conventions
//! (mirrored mounting) belong to the drive layer.
use crate::limits::{limit_base_velocity, BaseLimits};
use crate::wbc::{fm, Matrix6x3, Matrix6x7, Vector7};
use nalgebra::{Vector3, Vector4, Vector6};

/// Admittance parameters (Table III): M_v = diag(40, 40, 8), D_v = diag(128, 128, 25.6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdmittanceConfig {
    /// M_v diagonal (kg, kg, kg m^2).
    pub m_v: Vector3<f64>,
    /// D_v diagonal (kg/s, kg/s, kg m^2/s).
    pub d_v: Vector3<f64>,
}

impl Default for AdmittanceConfig {
    fn default() -> Self {
        Self {
            m_v: Vector3::new(40.0, 40.0, 8.0),
            d_v: Vector3::new(128.0, 128.0, 25.6),
        }
    }
}

/// Mecanum geometry: wheel radius r, half wheelbase lx, half track ly (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MecanumGeometry {
    /// Wheel radius (m). Default 0.12.
    pub wheel_radius: f64,
    /// Half wheelbase, centre to axle along x (m). Default 0.2225.
    pub lx: f64,
    /// Half track, centre to wheel along y (m). Default 0.2045.
    pub ly: f64,
}

impl Default for MecanumGeometry {
    fn default() -> Self {
        Self {
            wheel_radius: 0.12,
            lx: 0.2225,
            ly: 0.2045,
        }
    }
}

/// Rotate a world-frame planar twist (vx, vy, wz) into the base frame at `yaw`.
pub fn world_to_base(v: &Vector3<f64>, yaw: f64) -> Vector3<f64> {
    let (s, c) = crate::trig::sin_cos(yaw);
    Vector3::new(c * v.x + s * v.y, -s * v.x + c * v.y, v.z)
}

/// Rotate a base-frame planar twist into the world frame at `yaw`.
pub fn base_to_world(v: &Vector3<f64>, yaw: f64) -> Vector3<f64> {
    let (s, c) = crate::trig::sin_cos(yaw);
    Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
}

/// Mecanum inverse kinematics: base-frame twist (vx, vy, wz) -> wheel speeds FL, FR, RL, RR (rad/s).
pub fn wheel_speeds(g: &MecanumGeometry, v: &Vector3<f64>) -> Vector4<f64> {
    let l = g.lx + g.ly;
    let r = g.wheel_radius;
    Vector4::new(
        (v.x - v.y - l * v.z) / r,
        (v.x + v.y + l * v.z) / r,
        (v.x + v.y - l * v.z) / r,
        (v.x - v.y + l * v.z) / r,
    )
}

/// Mecanum forward kinematics: wheel speeds FL, FR, RL, RR (rad/s) -> base-frame twist
/// (least squares; exact inverse of [`wheel_speeds`] on its range).
pub fn base_twist(g: &MecanumGeometry, w: &Vector4<f64>) -> Vector3<f64> {
    let l = g.lx + g.ly;
    let r = g.wheel_radius;
    Vector3::new(
        r * 0.25 * (w[0] + w[1] + w[2] + w[3]),
        r * 0.25 * (-w[0] + w[1] + w[2] - w[3]),
        r * 0.25 * (-w[0] + w[1] - w[2] + w[3]) / l,
    )
}

/// Planar odometry: the base pose (x, y, yaw) in the world.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Odometry {
    /// (x, y, yaw).
    pub pose: Vector3<f64>,
}

impl Odometry {
    /// Start at `pose`.
    pub fn new(pose: Vector3<f64>) -> Self {
        Self { pose }
    }

    /// Integrate a constant base-frame twist over `dt` exactly (SE(2) exponential).
    pub fn integrate(&mut self, twist_base: &Vector3<f64>, dt: f64) {
        if !(dt.is_finite() && dt > 0.0 && crate::all_finite(twist_base.as_slice())) {
            return;
        }
        let th = twist_base.z * dt;
        let (vx, vy) = (twist_base.x * dt, twist_base.y * dt);
        // Local displacement: V(th) (vx, vy), V = [[sin th/th, -(1-cos th)/th], [(1-cos th)/th, sin th/th]].
        let (a, b) = if th.abs() < 1e-9 {
            (1.0 - th * th / 6.0, th / 2.0)
        } else {
            (fm::sin(th) / th, (1.0 - fm::cos(th)) / th)
        };
        let local = Vector3::new(a * vx - b * vy, b * vx + a * vy, th);
        let w = base_to_world(&local, self.pose.z);
        self.pose.x += w.x;
        self.pose.y += w.y;
        self.pose.z += th;
    }

    /// Integrate wheel speeds (FL, FR, RL, RR) over `dt`.
    pub fn integrate_wheels(&mut self, g: &MecanumGeometry, wheels: &Vector4<f64>, dt: f64) {
        let t = base_twist(g, wheels);
        self.integrate(&t, dt);
    }
}

/// F_ext = gain * (J_r^T)^+ tau_ext: the wrench the environment applies at the TCP, estimated
/// from the arm's external joint torque (damped: F_ext = (J_r J_r^T + damping^2 I)^-1 J_r
/// tau_ext). `gain = 0` disables it. The controller distributes its base share like the task
/// wrench ([`crate::wbc::WbcWorkspace::tau_task_with_external`]).
pub fn external_wrench(
    j_r: &Matrix6x7,
    tau_ext: &Vector7,
    damping: f64,
    gain: f64,
) -> Vector6<f64> {
    if gain == 0.0 || tau_ext.as_slice().iter().all(|x| *x == 0.0) {
        return Vector6::zeros();
    }
    // (J_r^T)^+ tau = (J_r J_r^T + d^2 I)^-1 J_r tau: one solve, no explicit inverse.
    let a = j_r * j_r.transpose() + nalgebra::Matrix6::identity() * (damping * damping);
    match crate::wbc::ldlt(&a) {
        Some((l, d)) => {
            let mut x = j_r * tau_ext;
            crate::wbc::ldlt_solve_mut(&l, &d, &mut x);
            x * gain
        }
        None => Vector6::zeros(),
    }
}

/// tau_v_ext = J_v^T F_ext with F_ext from [`external_wrench`]: the whole external wrench on
/// the base, which is what the weighted distribution gives in CLM (all weights 1).
pub fn external_base_torque(
    j_v: &Matrix6x3,
    j_r: &Matrix6x7,
    tau_ext: &Vector7,
    damping: f64,
    gain: f64,
) -> Vector3<f64> {
    j_v.transpose() * external_wrench(j_r, tau_ext, damping, gain)
}

/// Output of one admittance step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseCommand {
    /// Velocity reference in the world frame (xd, yd, yawd), after limits.
    pub v_world: Vector3<f64>,
    /// The same in the base frame (vx, vy, wz): what the drives get.
    pub v_base: Vector3<f64>,
    /// Velocity limit hit.
    pub velocity_limited: bool,
    /// Acceleration limit hit.
    pub acceleration_limited: bool,
}

/// The base admittance with its state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseAdmittance {
    /// World-frame velocity reference (state).
    pub v_world: Vector3<f64>,
    /// Last base-frame command (for the acceleration limit).
    pub v_base: Vector3<f64>,
}

impl BaseAdmittance {
    /// At rest.
    pub fn new() -> Self {
        Self::default()
    }

    /// Reset to rest.
    pub fn reset(&mut self) {
        *self = Self::default();
    }

    /// One step of M_v qdd + D_v qd = tau_v + tau_ext (eq. 2), then limits.
    pub fn step(
        &mut self,
        cfg: &AdmittanceConfig,
        limits: &BaseLimits,
        tau_v: &Vector3<f64>,
        tau_ext: &Vector3<f64>,
        yaw: f64,
        dt: f64,
    ) -> BaseCommand {
        let mut v_des = self.v_world;
        if dt.is_finite() && dt > 0.0 {
            for k in 0..3 {
                let f = tau_v[k] + tau_ext[k];
                let den = cfg.m_v[k] + dt * cfg.d_v[k];
                if den > 0.0 && f.is_finite() {
                    v_des[k] = (cfg.m_v[k] * self.v_world[k] + dt * f) / den;
                }
            }
        }
        self.command(limits, &v_des, yaw, dt)
    }

    /// Bring the reference towards `v_world_desired` within the limits (also the stop path).
    pub fn command(
        &mut self,
        limits: &BaseLimits,
        v_world_desired: &Vector3<f64>,
        yaw: f64,
        dt: f64,
    ) -> BaseCommand {
        let yaw = if yaw.is_finite() { yaw } else { 0.0 };
        let vb_des = world_to_base(v_world_desired, yaw);
        let (vb, hv, ha) = limit_base_velocity(&self.v_base, &vb_des, limits, dt);
        self.v_base = vb;
        self.v_world = base_to_world(&vb, yaw);
        BaseCommand {
            v_world: self.v_world,
            v_base: vb,
            velocity_limited: hv,
            acceleration_limited: ha,
        }
    }
}
