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
//! `inertia * angle'' = tau - damping * angle' - spring * (angle - spring_rest_angle)`,
//! integrated with symplectic Euler (explicit spring and external torque, implicit
//! damping): for the free door this keeps the oscillator's energy (no numerical
//! damping) and is stable for `omega * dt < 2`. The end stops `min_angle`,
//! `max_angle` are inelastic (the velocity into the stop is removed).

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
        }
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
            last_torque: 0.0,
        }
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

    /// Fixes the grasp point to the door at world position `p` (it moves with the door).
    pub fn attach(&mut self, p: &[f64; 3]) {
        let (u, n) = self.frame();
        let h = self.params.hinge;
        let d = [p[0] - h[0], p[1] - h[1]];
        self.attachment = Some([d[0] * u[0] + d[1] * u[1], d[0] * n[0] + d[1] * n[1], p[2]]);
    }

    /// Lets go.
    pub fn detach(&mut self) {
        self.attachment = None;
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
        let spring = -p.spring * (self.angle - p.spring_rest_angle);
        self.rate = (p.inertia * self.rate + dt * (tau + spring)) / (p.inertia + dt * p.damping);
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
