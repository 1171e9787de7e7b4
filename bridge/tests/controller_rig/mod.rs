//! The controller alone on the sim's world, without the core (no mission, no safety
//! supervisor, no stop path): what `bridge/tests/wbc_singularity.rs` and
//! `bridge/tests/step_response.rs` drive. One [`ControllerRig::tick`] is one millisecond: the
//! world's state (ground truth base pose and velocity, as perfect odometry; the arm's status)
//! into [`Controller::update`], its torque and wheel speeds into [`World::step`]. The
//! controller's configuration is the demo's (`config/moca-sim.toml`), the model its URDF.
#![allow(dead_code)] // each test file uses a part
use controller::controller::{Controller, ControllerConfig, ControllerInput, ControllerOutput};
use controller::kinematics::{update as model_update, Data};
use controller::model::Model;
use controller::modes::Mode;
use controller::wbc::{Vector10, Vector7};
use moca_tools::demo::demo_config;
use nalgebra::{Isometry3, Vector6};
use sim::world::{ArmCommand, World, WorldParams};

pub const DT: f64 = 1e-3;

pub struct ControllerRig {
    pub model: Model,
    pub data: Data,
    pub controller: Controller,
    pub world: World,
    pub mode: Mode,
    pub last: ControllerOutput,
}

/// The demo's controller configuration, starting in `mode`.
pub fn config(mode: Mode) -> ControllerConfig {
    demo_config().controller_config(mode)
}

impl ControllerRig {
    /// The world of `params`, the controller of `config` settled in `mode`.
    pub fn new(mode: Mode, config: ControllerConfig, params: &WorldParams) -> ControllerRig {
        let model = demo_config().load_model().expect("model");
        let world = World::new(model.clone(), params).expect("world");
        let mut controller = Controller::new(&model, config).expect("controller");
        controller.reset(mode);
        let data = Data::new(&model);
        ControllerRig {
            model,
            data,
            controller,
            world,
            mode,
            last: ControllerOutput::default(),
        }
    }

    /// (q, dq) of the whole body as the world has them.
    pub fn state(&self) -> (Vector10, Vector10) {
        let g = self.world.ground_truth();
        let st = self.world.arm_status();
        let mut q = Vector10::zeros();
        let mut dq = Vector10::zeros();
        q[0] = g.base_pose.x;
        q[1] = g.base_pose.y;
        q[2] = g.base_pose.yaw;
        for k in 0..3 {
            dq[k] = g.base_velocity[k];
        }
        for i in 0..7 {
            q[3 + i] = st.q[i];
            dq[3 + i] = st.dq[i];
        }
        (q, dq)
    }

    /// The TCP pose at the world's current state (the model's forward kinematics).
    pub fn tcp(&self) -> Isometry3<f64> {
        self.world.ground_truth().ee_pose
    }

    /// The TCP pose of the whole-body configuration `q` (for targets from joint paths).
    pub fn fk(&self, q: &Vector10) -> Isometry3<f64> {
        let mut d = Data::new(&self.model);
        model_update(&self.model, &mut d, q, &Vector10::zeros());
        d.ee_pose
    }

    /// One millisecond: the controller on the world's state towards `target` (with the
    /// feed-forward twist `twist`), the world stepped under its command.
    pub fn tick(&mut self, target: &Isometry3<f64>, twist: &Vector6<f64>) -> &ControllerOutput {
        let (q, dq) = self.state();
        let st = self.world.arm_status();
        let mut input = ControllerInput::new(q, *target, self.mode);
        input.dq = dq;
        input.target_twist = *twist;
        // Franka's tau_ext_hat_filtered is what the arm applies to the environment; the
        // controller takes what the environment applies (the core's tau_ext_from_franka).
        input.tau_ext = Vector7::from_fn(|i, _| -st.tau_ext_hat_filtered[i]);
        self.last = self
            .controller
            .update(&self.model, &mut self.data, &input, DT);
        let tau: [f64; 7] = self.last.tau_arm.into();
        let wheels: [f64; 4] = self.last.wheel_speeds.into();
        self.world
            .step(&ArmCommand { tau }, &wheels, DT)
            .expect("world step");
        &self.last
    }
}
