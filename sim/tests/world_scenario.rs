//! Scenario files: the shipped door scenario is valid and sets up the Sec. IV
//! task; broken files fail with the file, the field and the reason.

use std::path::Path;

use controller::model::Model;
use sim::scenario::{Scenario, ScenarioError, DOOR_Q0, DOOR_TOML};
use sim::world::{World, WorldError};

const MANIFEST: &str = env!("CARGO_MANIFEST_DIR");

#[test]
fn the_shipped_door_scenario_parses_and_matches_the_task() {
    let path = Path::new(MANIFEST).join("scenarios/door.toml");
    let sc = Scenario::from_file(&path).expect("door.toml is valid");
    assert_eq!(sc, Scenario::door());
    assert_eq!((sc.base.x, sc.base.y, sc.base.yaw), (0.0, 0.0, 0.0));
    assert_eq!(sc.arm.q, DOOR_Q0);
    assert_eq!(sc.base.wheels.time_constant, 0.05);
    assert_eq!(
        (
            sc.base.wheels.velocity_noise_std,
            sc.base.wheels.velocity_noise_ref_speed
        ),
        (0.05, 2.5)
    );
    assert_eq!(sc.grasp.tolerance, 0.03);
    assert_eq!(sc.door, sim::world::DoorParams::default());

    let model = Model::moca_default();
    // Joint-limit margins of the initial configuration: at least 0.5 rad everywhere.
    for i in 0..7 {
        let m = (sc.arm.q[i] - model.q_min[i]).min(model.q_max[i] - sc.arm.q[i]);
        assert!(m > 0.5, "joint {} margin {m} rad", i + 1);
    }

    // At P2 (1.312 m forward) the handle is 0.5-0.7 m ahead, at 0.9-1.0 m height,
    // within the arm's reach from panda_link0, and near the TCP of the initial pose.
    let mut at_p2 = sc.clone();
    at_p2.base.x = 1.312;
    let w = World::new(model, &at_p2.world()).unwrap();
    let h = w.door().handle_position();
    assert!((0.5..=0.7).contains(&(h[0] - 1.312)), "handle {h:?}");
    assert!((0.9..=1.0).contains(&h[2]));
    let link0 = w.data().arm_base_pose.translation.vector;
    let reach =
        ((h[0] - link0[0]).powi(2) + (h[1] - link0[1]).powi(2) + (h[2] - link0[2]).powi(2)).sqrt();
    assert!(reach < 0.8, "handle {reach} m from panda_link0");
    let p = w.ground_truth().ee_pose.translation.vector;
    let to_tcp = ((h[0] - p[0]).powi(2) + (h[1] - p[1]).powi(2) + (h[2] - p[2]).powi(2)).sqrt();
    assert!(to_tcp < 0.15, "handle {to_tcp} m from the initial TCP");
    // The hinge is to one side: opening sweeps the handle along an arc that
    // comes back past the base's front (x = 1.312 + 0.42) beyond ~40 degrees.
    let mut open = at_p2.clone();
    open.door.initial_angle = 0.8;
    let w = World::new(Model::moca_default(), &open.world()).unwrap();
    let h = w.door().handle_position();
    assert!(
        h[0] < 1.312 + 0.42 && h[1] < -0.2,
        "handle at 0.8 rad: {h:?}"
    );
}

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::from_toml_str(text, "test.toml")
}

#[test]
fn a_minimal_scenario_needs_only_the_arm() {
    let sc = parse("[arm]\nq = [0.0, -0.3, 0.0, -2.0, 0.0, 1.9, 0.785]\n").unwrap();
    assert_eq!(sc.seed, 0);
    assert_eq!(sc.arm.dq, [0.0; 7]);
    assert!(sc.arm.gravity_compensation && sc.arm.joint_limits);
    assert_eq!(sc.arm.substeps, 1);
}

#[test]
fn wrong_type_names_file_field_line_and_reason() {
    let text = DOOR_TOML.replace("width = 0.9", "width = \"wide\"");
    let e = parse(&text).unwrap_err();
    match &e {
        ScenarioError::Parse {
            file,
            field,
            position,
            reason,
        } => {
            assert_eq!(file, Path::new("test.toml"));
            assert_eq!(field, "door.width");
            let line = DOOR_TOML
                .lines()
                .position(|l| l.starts_with("width = 0.9"))
                .unwrap()
                + 1;
            assert_eq!(position.map(|p| p.0), Some(line));
            assert!(reason.contains("invalid type"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    let msg = e.to_string();
    assert!(
        msg.starts_with("scenario test.toml:") && msg.contains("field `door.width`"),
        "{msg}"
    );
}

#[test]
fn unknown_field_is_an_error_not_a_silent_default() {
    let text = DOOR_TOML.replace("inertia = 4.05", "inertai = 4.05");
    match parse(&text).unwrap_err() {
        ScenarioError::Parse { field, reason, .. } => {
            assert!(field.starts_with("door"), "{field}");
            assert!(reason.contains("inertai"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    let text = DOOR_TOML.replace("[grasp]", "[grasp]\nforce = 3.0");
    assert!(matches!(parse(&text), Err(ScenarioError::Parse { .. })));
}

#[test]
fn short_q_is_an_error() {
    let text = DOOR_TOML.replace(
        "q = [0.0, -0.6134, 0.0, -2.3095, 0.0, 1.6961, 0.0]",
        "q = [0.0, -0.3]",
    );
    match parse(&text).unwrap_err() {
        ScenarioError::Parse { field, .. } => assert_eq!(field, "arm.q"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn senseless_values_name_the_field() {
    for (from, to, field) in [
        ("inertia = 4.05", "inertia = -1.0", "door.inertia"),
        ("tolerance = 0.03", "tolerance = 0.0", "grasp.tolerance"),
        (
            "opening_sign = 1.0",
            "opening_sign = 0.5",
            "door.opening_sign",
        ),
        ("max_angle = 1.9", "max_angle = -0.1", "door.max_angle"),
        (
            "time_constant = 0.05",
            "time_constant = -0.05",
            "base.wheels.time_constant",
        ),
        (
            "slip_mean = 0.0",
            "slip_mean = 1.5",
            "base.wheels.slip_mean",
        ),
        ("substeps = 1", "substeps = 0", "arm.substeps"),
        (
            "velocity_noise_ref_speed = 2.5",
            "velocity_noise_ref_speed = 0.0",
            "base.wheels.velocity_noise_ref_speed",
        ),
        (
            "velocity_noise_std = 0.05",
            "velocity_noise_std = -0.05",
            "base.wheels.velocity_noise_std",
        ),
        (
            "handle_offset = 0.07",
            "handle_offset = 2.0",
            "door.handle_offset",
        ),
    ] {
        assert!(DOOR_TOML.contains(from), "{from}");
        let e = parse(&DOOR_TOML.replace(from, to)).unwrap_err();
        match &e {
            ScenarioError::Invalid {
                field: f, reason, ..
            } => {
                assert_eq!(f, field);
                assert!(!reason.is_empty());
            }
            other => panic!("{from} -> {to}: {other:?}"),
        }
        assert!(e.to_string().contains(field));
    }
}

#[test]
fn malformed_toml_and_missing_file() {
    match parse("[arm\nq = 1").unwrap_err() {
        ScenarioError::Parse {
            field, position, ..
        } => {
            assert_eq!(field, "");
            assert_eq!(position.map(|p| p.0), Some(1));
        }
        other => panic!("{other:?}"),
    }
    let e = Scenario::from_file(Path::new("/nonexistent/door.toml")).unwrap_err();
    assert!(matches!(e, ScenarioError::Io { .. }));
    assert!(e.to_string().contains("/nonexistent/door.toml"));
}

#[test]
fn out_of_limit_initial_q_is_refused_by_the_world() {
    let mut sc = Scenario::door();
    sc.arm.q[3] = 0.0; // q4 must stay below -0.0698
    match World::new(Model::moca_default(), &sc.world()) {
        Err(WorldError::InitialJointOutOfLimits { joint, .. }) => assert_eq!(joint, 3),
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_scenario_built_in_code_is_checked_too() {
    let mut sc = Scenario::door();
    sc.door.inertia = f64::NAN;
    match World::new(Model::moca_default(), &sc.world()) {
        Err(WorldError::InvalidScenario { field, .. }) => assert_eq!(field, "door.inertia"),
        other => panic!("{other:?}"),
    }
}

/// Issue 15: the virtual drives' `[drives]` section: identities for all and per wheel, a
/// swapped cable, and its errors naming the field.
#[test]
fn drives_section_identities_swap_and_errors() {
    let arm = "[arm]\nq = [0.0, -0.3, 0.0, -2.0, 0.0, 1.9, 0.785]\n";
    let sc = parse(&format!(
        "[drives]\nvendor_id = 0x29C\nswap_identities = [\"front_left\", \"rear_right\"]\n\
         [drives.front_left]\nserial_number = 11\nsupported_drive_modes = 0x4\n{arm}"
    ))
    .unwrap();
    let ids = sc.drives.identities();
    assert_eq!(
        ids[3].serial_number,
        Some(11),
        "front left's identity at rear right"
    );
    assert_eq!(ids[3].supported_drive_modes, Some(0x4));
    assert_eq!(ids[0].serial_number, None);
    assert!(ids.iter().all(|i| i.vendor_id == Some(0x29C)));
    for (bad, field) in [
        (
            "swap_identities = [\"front_left\", \"middle\"]",
            "drives.swap_identities[1]",
        ),
        (
            "swap_identities = [\"rear_left\", \"rear_left\"]",
            "drives.swap_identities",
        ),
    ] {
        match parse(&format!("[drives]\n{bad}\n{arm}")) {
            Err(ScenarioError::Invalid {
                field: f, reason, ..
            }) => {
                assert_eq!(f, field, "{reason}")
            }
            other => panic!("{other:?}"),
        }
    }
    match parse(&format!("[drives.front_left]\nserial = 1\n{arm}")) {
        Err(ScenarioError::Parse { field, .. }) => assert_eq!(field, "drives.front_left.serial"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn drive_injections_are_read_and_bad_ones_name_their_field() {
    let arm = "[arm]\nq = [0.0, -0.3, 0.0, -2.0, 0.0, 1.9, 0.785]\n";
    let ok = format!(
        "{arm}[[drives.inject]]\nkind = \"fault\"\ncode = 0x3220\nnode = 1\nat = 0.5\n\n[[drives.inject]]\nkind = \"power-on\"\nat = 9\n"
    );
    let sc = Scenario::from_toml_str(&ok, "t.toml").unwrap();
    assert_eq!(sc.drives.inject.len(), 2);
    assert_eq!(sc.drives.inject[0].code, Some(0x3220));
    for (extra, field) in [
        (
            "kind = \"power-off\"\ncode = 1\nat = 1\n",
            "drives.inject[0].code",
        ),
        (
            "kind = \"warning\"\nnode = 0\nat = 1\n",
            "drives.inject[0].node",
        ),
        ("kind = \"warning\"\nat = -1\n", "drives.inject[0].at"),
        (
            "kind = \"fault\"\ncode = 0\nat = 1\n",
            "drives.inject[0].code",
        ),
    ] {
        let text = format!("{arm}[[drives.inject]]\n{extra}");
        match Scenario::from_toml_str(&text, "t.toml") {
            Err(ScenarioError::Invalid { field: f, .. }) => assert_eq!(f, field, "{extra}"),
            other => panic!("{extra}: {other:?}"),
        }
    }
    let text = format!("{arm}[[drives.inject]]\nkind = \"boom\"\nat = 1\n");
    let e = Scenario::from_toml_str(&text, "t.toml").unwrap_err();
    assert!(e.to_string().contains("drives.inject"), "{e}");
}
