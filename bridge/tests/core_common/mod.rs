//! The set-up the `Core` tests share: the demo configuration's core on the door mission,
//! started at t = 0, with the sim's world it commands and an empty tick input; and [`Rig`],
//! that set-up with its clocks, whose `tick` each test file writes for what it tests.
#![allow(dead_code)] // each test file uses a part
use moca_core::safety::NoPin;
use moca_core::tick::{Core, TickInput, TickOutput};
use moca_tools::demo::demo_config;
use sim::scenario::Scenario;
use sim::world::{ArmCommand, World, WorldParams};

pub fn door_core() -> (Core<NoPin, NoPin>, World, TickInput) {
    let (mut core, world, input) = door_core_unstarted();
    core.start(0).expect("start");
    (core, world, input)
}

/// [`door_core`] before `Core::start`.
pub fn door_core_unstarted() -> (Core<NoPin, NoPin>, World, TickInput) {
    let cfg = demo_config();
    let model = cfg.load_model().expect("model");
    let world = World::new(model.clone(), &Scenario::door().world()).expect("world");
    let core = Core::new(
        &cfg.core_params(),
        model.clone(),
        cfg.controller_config(moca_config::Mode::default()),
        Some(moca_config::mission::door()),
        NoPin,
        NoPin,
        [0.0; 3],
    )
    .expect("core");
    (core, world, TickInput::new(cfg.base.node_ids.as_array()))
}

/// [`door_core`] with the wheel targets last commanded and two clocks, µs: the loop's
/// (wall) and the arm's (robot_utime).
pub struct Rig {
    pub core: Core<NoPin, NoPin>,
    pub world: World,
    pub input: TickInput,
    pub wheels: [f64; 4],
    pub wall_us: u64,
    pub robot_us: u64,
}

impl Rig {
    pub fn new() -> Rig {
        let (core, world, input) = door_core();
        Rig::from_parts(core, world, input)
    }

    /// A rig around a core, a world and an input made elsewhere (e.g. a core never started).
    pub fn from_parts(core: Core<NoPin, NoPin>, world: World, input: TickInput) -> Rig {
        Rig {
            core,
            world,
            input,
            wheels: [0.0; 4],
            wall_us: 0,
            robot_us: 0,
        }
    }

    /// The true arm's fastest joint, rad/s.
    pub fn arm_speed(&self) -> f64 {
        self.world
            .arm_status()
            .dq
            .iter()
            .map(|v| v.abs())
            .fold(0.0, f64::max)
    }

    /// Takes a tick's output as the robot would: the wheel targets when the base is due,
    /// then, with `step_world`, one world millisecond under its torque.
    pub fn apply(&mut self, out: &TickOutput, step_world: bool) {
        if out.base_due {
            self.wheels = out.wheel_targets;
        }
        if step_world {
            self.world
                .step(&ArmCommand { tau: out.tau }, &self.wheels, 1e-3)
                .unwrap();
        }
    }
}

/// The demo configuration's core without a mission (it holds its start pose in `mode`; live
/// commands lead), started at t = 0, on the world of `params`.
pub fn manual_rig(mode: moca_config::Mode, params: &WorldParams) -> Rig {
    let cfg = demo_config();
    let model = cfg.load_model().expect("model");
    let world = World::new(model.clone(), params).expect("world");
    let mut core = Core::new(
        &cfg.core_params(),
        model,
        cfg.controller_config(mode),
        None,
        NoPin,
        NoPin,
        [0.0; 3],
    )
    .expect("core");
    core.start(0).expect("start");
    Rig {
        core,
        world,
        input: TickInput::new(cfg.base.node_ids.as_array()),
        wheels: [0.0; 4],
        wall_us: 0,
        robot_us: 0,
    }
}
