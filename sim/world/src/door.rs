//! A hinged door with a vertical hinge axis, a closing spring, hinge damping
//! and end stops; its handle can be grasped by the tool centre point.
//!
//! # Geometry
//! The hinge axis is vertical through `hinge = (hx, hy)` in the world. The door
//! leaf points from the hinge towards its free edge along `u(phi) = (cos phi, sin phi)`
//! with `phi = closed_yaw + opening_sign * angle`: `angle = 0` is closed, positive
//! angles open it. `n(phi) = opening_sign * (-sin phi, cos phi)` is the leaf normal
//! on the side the door opens towards (the side that pulls it open). The handle sits
//! `width - handle_offset` from the hinge along `u`, `handle_standoff` off the leaf
//! along `n`, at `handle_height` above the floor.
//!
//! # Dynamics
//! `inertia * angle'' = tau - damping * angle' - closer(angle) - catch(angle) - friction`,
//! with
//! - the closer `closer = closer_preload + spring * (angle - spring_rest_angle)` (a
//!   preloaded spring closer: it holds a closed door against its frame with
//!   `closer_preload`),
//! - the magnetic catch `catch = catch_torque * (1 - angle / catch_angle)` over the first
//!   `catch_angle` of opening, zero beyond (a closed door breaks away from its catch at
//!   `catch_torque`; a real magnet's pull falls faster with the gap, linear is the simplest
//!   shape with the same break-away and range),
//! - Coulomb hinge friction of magnitude `friction`, opposing the motion, and holding the
//!   door still (stiction) while the other torques stay below it.
//!
//! Integrated with symplectic Euler (explicit spring, catch and external torque, implicit
//! damping and friction: the friction is the one that stops the door within the step, or
//! its full magnitude): for the free door without friction this keeps the oscillator's
//! energy (no numerical damping) and is stable for `omega * dt < 2`. The end stops
//! `min_angle`, `max_angle` are inelastic (the velocity into the stop is removed).
//!
//! # The defaults
//! A 0.9 m closet leaf of 15 kg (inertia m w^2 / 3 = 4.05 kg m^2). The forces a person
//! feels at the handle (0.83 m from the hinge) are chosen inside what the accessibility
//! rules allow for an interior hinged door: at most 5 lbf (22.2 N) to push or pull it open,
//! the force to release a latch not counted (2010 ADA Standards for Accessible Design,
//! 404.2.9): the catch breaks away at 12.5 N m (15 N at the handle, issue 13 asks for
//! 10-20 N) within the first 3 deg; the closer's preload 3 N m (3.6 N) and its spring
//! 2 N m/rad (at 90 deg 6.1 N m, 7.4 N); hinge friction 1 N m (1.2 N). Opened at 90 deg the
//! handle needs about 8.6 N of pull, less than the 22.2 N limit.

use nalgebra::{UnitQuaternion, Vector3};

/// Door parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Deserialize),
    serde(default, deny_unknown_fields)
)]
pub struct DoorParams {
    /// Hinge axis position (x, y) in the world (m).
    pub hinge: [f64; 2],
    /// World yaw of the leaf direction (hinge -> free edge) when closed (rad).
    pub closed_yaw: f64,
    /// +1: opening turns the leaf counter-clockwise seen from above; -1: clockwise.
    pub opening_sign: f64,
    /// Leaf width, hinge to free edge (m).
    pub width: f64,
    /// Handle height above the floor (m).
    pub handle_height: f64,
    /// Handle distance from the free edge, along the leaf (m).
    pub handle_offset: f64,
    /// Handle distance from the leaf surface on the opening side (m).
    pub handle_standoff: f64,
    /// Moment of inertia about the hinge axis (kg m^2).
    pub inertia: f64,
    /// Hinge viscous damping (N m s/rad).
    pub damping: f64,
    /// Closing spring stiffness (N m/rad).
    pub spring: f64,
    /// Spring rest angle (rad); 0: the spring closes the door.
    pub spring_rest_angle: f64,
    /// Lower end stop (rad); 0: the frame.
    pub min_angle: f64,
    /// Upper end stop (rad).
    pub max_angle: f64,
    /// Angle at the start (rad).
    pub initial_angle: f64,
    /// Closer torque at `spring_rest_angle` (N m, closing): the closer's preload.
    pub closer_preload: f64,
    /// Holding torque of the catch at the closed door (N m, closing); 0: no catch.
    pub catch_torque: f64,
    /// Opening over which the catch's pull fades to zero (rad).
    pub catch_angle: f64,
    /// Coulomb friction torque of the hinge (N m).
    pub friction: f64,
}

impl Default for DoorParams {
    /// The door of the shipped Sec. IV scenario (`sim/scenarios/door.toml`).
    fn default() -> Self {
        Self {
            hinge: [2.02, -0.76],
            closed_yaw: core::f64::consts::FRAC_PI_2,
            opening_sign: 1.0,
            width: 0.9,
            handle_height: 0.95,
            handle_offset: 0.07,
            handle_standoff: 0.06,
            // 15 kg leaf of 0.9 m: m w^2 / 3.
            inertia: 4.05,
            damping: 2.0,
            spring: 2.0,
            spring_rest_angle: 0.0,
            min_angle: 0.0,
            max_angle: 1.9,
            initial_angle: 0.0,
            closer_preload: 3.0,
            catch_torque: 12.5,
            catch_angle: 3.0_f64.to_radians(),
            friction: 1.0,
        }
    }
}

impl DoorParams {
    /// The same door with neither catch, closer preload nor hinge friction: a plain
    /// spring-damper (the analytic oscillator of the tests).
    pub fn plain(self) -> Self {
        Self {
            closer_preload: 0.0,
            catch_torque: 0.0,
            friction: 0.0,
            ..self
        }
    }

    /// The closing torque of the closer and the catch at `angle` (N m, closing sense).
    pub fn closing_torque(&self, angle: f64) -> f64 {
        let catch = if self.catch_angle > 0.0 && angle < self.catch_angle {
            self.catch_torque * (1.0 - angle.max(0.0) / self.catch_angle)
        } else {
            0.0
        };
        self.closer_preload + self.spring * (angle - self.spring_rest_angle) + catch
    }
}

/// The door's state.
#[derive(Debug, Clone)]
pub struct Door {
    params: DoorParams,
    angle: f64,
    rate: f64,
    /// Grasp point in the door frame (along u, along n, height), when grasped.
    attachment: Option<[f64; 3]>,
    /// The hand's orientation in the door frame at the grasp (the door frame turned back by
    /// the leaf's yaw), when grasped: the hand holds the handle, it is not a ball joint.
    attachment_rotation: Option<UnitQuaternion<f64>>,
    /// Torque about the hinge (in the opening sense) applied during the last step.
    last_torque: f64,
}

impl Door {
    /// A door at its initial angle, at rest, not grasped.
    pub fn new(params: DoorParams) -> Self {
        Self {
            params,
            angle: params.initial_angle,
            rate: 0.0,
            attachment: None,
            attachment_rotation: None,
            last_torque: 0.0,
        }
    }

    fn leaf_yaw(&self) -> f64 {
        self.params.closed_yaw + self.params.opening_sign * self.angle
    }

    fn frame(&self) -> ([f64; 2], [f64; 2]) {
        let p = &self.params;
        let phi = p.closed_yaw + p.opening_sign * self.angle;
        let (s, c) = phi.sin_cos();
        ([c, s], [-p.opening_sign * s, p.opening_sign * c])
    }

    fn to_world(&self, local: &[f64; 3]) -> [f64; 3] {
        let (u, n) = self.frame();
        let h = self.params.hinge;
        [
            h[0] + local[0] * u[0] + local[1] * n[0],
            h[1] + local[0] * u[1] + local[1] * n[1],
            local[2],
        ]
    }

    /// Velocity of a point fixed to the door at world position `p`.
    fn point_velocity(&self, p: &[f64; 3]) -> [f64; 3] {
        let wz = self.params.opening_sign * self.rate;
        let h = self.params.hinge;
        [-wz * (p[1] - h[1]), wz * (p[0] - h[0]), 0.0]
    }

    /// World position of the handle (m).
    pub fn handle_position(&self) -> [f64; 3] {
        let p = &self.params;
        self.to_world(&[
            p.width - p.handle_offset,
            p.handle_standoff,
            p.handle_height,
        ])
    }

    /// Door angle (rad), 0 = closed.
    pub fn angle(&self) -> f64 {
        self.angle
    }

    /// Door angular rate (rad/s).
    pub fn rate(&self) -> f64 {
        self.rate
    }

    /// Parameters.
    pub fn params(&self) -> &DoorParams {
        &self.params
    }

    /// True while something holds the door.
    pub fn is_attached(&self) -> bool {
        self.attachment.is_some()
    }

    /// Fixes the grasp point to the door at world position `p` and the hand's world
    /// orientation `r` to the handle (both move with the door).
    pub fn attach(&mut self, p: &[f64; 3], r: &UnitQuaternion<f64>) {
        let (u, n) = self.frame();
        let h = self.params.hinge;
        let d = [p[0] - h[0], p[1] - h[1]];
        self.attachment = Some([d[0] * u[0] + d[1] * u[1], d[0] * n[0] + d[1] * n[1], p[2]]);
        self.attachment_rotation =
            Some(UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -self.leaf_yaw()) * r);
    }

    /// Lets go.
    pub fn detach(&mut self) {
        self.attachment = None;
        self.attachment_rotation = None;
    }

    /// World orientation and angular velocity (rad/s, world) the held hand is coupled to,
    /// when grasped: its orientation at the grasp, turned with the leaf.
    pub fn attachment_rotation(&self) -> Option<(UnitQuaternion<f64>, [f64; 3])> {
        self.attachment_rotation.map(|r| {
            (
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.leaf_yaw()) * r,
                [0.0, 0.0, self.params.opening_sign * self.rate],
            )
        })
    }

    /// Hinge torque (opening sense) of a torque `t` (world, N m) applied to the leaf.
    pub fn torque_of_moment(&self, t: &[f64; 3]) -> f64 {
        self.params.opening_sign * t[2]
    }

    /// World position and velocity of the grasp point, when grasped.
    pub fn attachment(&self) -> Option<([f64; 3], [f64; 3])> {
        self.attachment.map(|l| {
            let p = self.to_world(&l);
            (p, self.point_velocity(&p))
        })
    }

    /// Torque about the hinge, in the opening sense, of force `f` applied at world point `p`.
    pub fn torque_of(&self, p: &[f64; 3], f: &[f64; 3]) -> f64 {
        let h = self.params.hinge;
        let tz = (p[0] - h[0]) * f[1] - (p[1] - h[1]) * f[0];
        self.params.opening_sign * tz
    }

    /// Torque about the hinge applied during the last step (N m, opening sense).
    pub fn last_torque(&self) -> f64 {
        self.last_torque
    }

    /// Advances the door by `dt` under the external hinge torque `tau` (opening sense).
    pub fn step(&mut self, tau: f64, dt: f64) {
        let p = &self.params;
        self.last_torque = tau;
        let closing = p.closing_torque(self.angle);
        let den = p.inertia + dt * p.damping;
        let free = (p.inertia * self.rate + dt * (tau - closing)) / den;
        // Implicit Coulomb friction: the friction impulse dt * friction either stops the
        // door within the step (stiction) or takes its full magnitude against the motion.
        let stop = dt * p.friction / den;
        self.rate = if free.abs() <= stop {
            0.0
        } else {
            free - stop * free.signum()
        };
        self.angle += dt * self.rate;
        if self.angle < p.min_angle {
            self.angle = p.min_angle;
            self.rate = self.rate.max(0.0);
        } else if self.angle > p.max_angle {
            self.angle = p.max_angle;
            self.rate = self.rate.min(0.0);
        }
    }
}
