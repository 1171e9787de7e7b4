//! The door mission's geometry is the sim's door scenario's (one door, two files).
use std::path::PathBuf;

use moca_core::mission::Motion;
use sim::scenario::Scenario;
use sim::world::door::Door;

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
}

#[test]
fn mission_door_is_the_sim_scenario_door() {
    let scenario = Scenario::from_file(&repo("sim/scenarios/door.toml")).expect("scenario");
    let mission =
        moca_config::mission::from_file(&repo("config/missions/door.toml")).expect("mission");
    let door = mission.spec().door.expect("the door mission has a [door]");
    let sim_door = Door::new(scenario.door);
    assert_eq!(door.hinge, scenario.door.hinge);
    let h = sim_door.handle_position();
    for (i, (m, s)) in door.handle.iter().zip(h).enumerate() {
        assert!((m - s).abs() < 1e-9, "handle[{i}]: mission {m} vs sim {s}");
    }
    assert_eq!(door.direction as f64, scenario.door.opening_sign);
    // The reach phase ends at the handle, and the door's target angle is within its stops.
    let spec = mission.spec();
    let reach_end = spec
        .phases
        .iter()
        .find_map(|p| match &p.motion {
            Motion::Waypoints { waypoints, .. } if p.name == "reach" => waypoints.last().copied(),
            _ => None,
        })
        .expect("a reach phase");
    for (m, s) in reach_end.position.iter().zip(h) {
        assert!((m - s).abs() < 1e-9);
    }
    let angle = spec
        .phases
        .iter()
        .find_map(|p| match p.motion {
            Motion::DoorArc { angle_deg, .. } => Some(angle_deg.to_radians()),
            _ => None,
        })
        .expect("a door_arc phase");
    assert!(angle > scenario.door.min_angle && angle < scenario.door.max_angle);
    // Locomotion: the end-effector target moves the paper's 1.312 m (P1 -> P2) and holds
    // there while the base catches up (bridge/tests/demo_door.rs measures the base's travel).
    match &spec.phases[0].motion {
        Motion::Waypoints { waypoints, .. } => assert_eq!(waypoints[0].position, [1.312, 0.0, 0.0]),
        m => panic!("{m:?}"),
    }
}
