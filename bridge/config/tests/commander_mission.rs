//! The commander with a mission from a file: the mission leads until a live command takes
//! over; the telemetry phase is the task stage.

use std::path::Path;

use controller::modes::Mode;
use moca_core::command::{Commander, LiveCommand};
use moca_core::mission::MissionFeedback;
use protocol::lcm::moca::WholebodyStatus;

const DOWN: [f64; 4] = [0.0, 1.0, 0.0, 0.0];

fn fb(p: [f64; 3]) -> MissionFeedback {
    MissionFeedback {
        ee_position: p,
        ee_quaternion_wxyz: DOWN,
        base_pose: [0.0; 3],
        door_angle_rad: None,
    }
}

#[test]
fn the_mission_leads_until_a_live_command_takes_over() {
    let mission = moca_config::mission::from_toml_str(
            r#"
name = "m"
[[phase]]
name = "go"
mode = "locomotion"
motion = { type = "waypoints", frame = "relative", waypoints = [ { position = [1.0, 0.0, 0.0], duration_s = 2.0 } ] }
[[phase]]
name = "reach"
mode = "manipulation"
transition_s = 1.0
motion = { type = "hold" }
until = { type = "duration", seconds = 5.0 }
"#,
            Path::new("m.toml"),
        )
        .unwrap();
    let mut c = Commander::new(Some(mission), Mode::Clm);
    let s = c.tick(0.0, &fb([0.5, 0.0, 0.9]));
    assert_eq!((s.mode, s.mode_switch), (Mode::Locomotion, Some(0.0)));
    assert_eq!(s.phase_code, WholebodyStatus::PHASE_LOCOMOTION);
    assert_eq!(c.tick(1.0, &fb([0.5, 0.0, 0.9])).mode_switch, None);
    let s = c.tick(2.0, &fb([1.5, 0.0, 0.9]));
    assert_eq!(
        (s.mode, s.mode_switch, s.phase_index),
        (Mode::Manipulation, Some(1.0), Some(1))
    );
    assert_eq!(s.phase_code, WholebodyStatus::PHASE_REACH_GRASP);
    // A live target takes over from where the mission's target is.
    c.command(
        LiveCommand::Target {
            position: [1.5, 0.5, 0.9],
            quaternion_wxyz: DOWN,
            duration_s: 0.0,
        },
        3.0,
    );
    assert!(c.is_manual());
    let s = c.tick(3.0, &fb([1.5, 0.0, 0.9]));
    assert_eq!(s.target_position, [1.5, 0.5, 0.9]);
    assert_eq!(s.phase_index, None);
    assert_eq!(s.phase_code, WholebodyStatus::PHASE_MANUAL);
    // hold_here makes the measured pose the target.
    c.hold_here(&fb([1.4, 0.4, 0.85]));
    assert_eq!(
        c.tick(3.1, &fb([1.4, 0.4, 0.85])).target_position,
        [1.4, 0.4, 0.85]
    );
}

#[test]
fn the_telemetry_phase_is_the_task_stage_not_the_mode() {
    // The same mission in CLM throughout: the phases still report locomotion, reach and
    // door opening (an explicit stage, or the default from the motion).
    let mission = moca_config::mission::from_toml_str(
            r#"
name = "m"
[[phase]]
name = "go"
mode = "clm"
motion = { type = "waypoints", frame = "relative", waypoints = [ { position = [1.0, 0.0, 0.0], duration_s = 1.0 } ] }
[[phase]]
name = "reach"
mode = "clm"
motion = { type = "hold" }
until = { type = "duration", seconds = 1.0 }
[[phase]]
name = "push"
mode = "clm"
stage = "door_opening"
motion = { type = "hold" }
until = { type = "duration", seconds = 1.0 }
"#,
            Path::new("m.toml"),
        )
        .unwrap();
    let mut c = Commander::new(Some(mission), Mode::Clm);
    let codes: Vec<i8> = [0.0, 1.0, 2.0]
        .iter()
        .map(|&t| c.tick(t, &fb([0.5 + t, 0.0, 0.9])).phase_code)
        .collect();
    assert_eq!(
        codes,
        [
            WholebodyStatus::PHASE_LOCOMOTION,
            WholebodyStatus::PHASE_REACH_GRASP,
            WholebodyStatus::PHASE_DOOR_OPENING
        ]
    );
    // The shipped door mission names its stages, and they equal the defaults.
    let spec: moca_core::mission::MissionSpec =
        toml::from_str(moca_config::mission::DOOR_MISSION).unwrap();
    let stages: Vec<_> = spec.phases.iter().map(|p| p.stage).collect();
    use moca_core::mission::Stage as S;
    assert_eq!(
        stages,
        [
            Some(S::Locomotion),
            Some(S::ReachGrasp),
            Some(S::ReachGrasp),
            Some(S::DoorOpening)
        ]
    );
    for p in &spec.phases {
        assert_eq!(p.stage, Some(S::of_motion(&p.motion)), "{}", p.name);
    }
}
