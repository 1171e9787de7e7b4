//! The set-up the `Core` tests share: the demo configuration's core on the door mission,
//! started at t = 0, with the sim's world it commands and an empty tick input.
use bridge::core::{controller_config, Core, TickInput};
use bridge::demo::demo_config;
use bridge::mission::Mission;
use bridge::safety::NoPin;
use sim::scenario::Scenario;
use sim::world::World;

pub fn door_core() -> (Core<NoPin, NoPin>, World, TickInput) {
    let cfg = demo_config();
    let model = cfg.load_model().expect("model");
    let world = World::new(model.clone(), &Scenario::door()).expect("world");
    let mut core = Core::new(
        &cfg,
        model.clone(),
        controller_config(&cfg, &model),
        Some(Mission::door()),
        NoPin,
        NoPin,
        [0.0; 3],
    )
    .expect("core");
    core.start(0).expect("start");
    (core, world, TickInput::new(cfg.base.node_ids.as_array()))
}
