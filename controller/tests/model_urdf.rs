//! The MOCA URDF, its parse into `Model`, the hard-wired default, config
//! overrides and every start-up error.

use std::path::{Path, PathBuf};

use controller::kinematics::{forward_kinematics, Data};
use controller::model::{
    name, Model, ModelConfig, ModelError, PANDA_DQ_MAX, PANDA_Q_MAX, PANDA_Q_MIN, PANDA_TAU_MAX,
};
use nalgebra::{SVector, Vector3};

fn urdf_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("urdf/moca.urdf")
}

fn urdf_text() -> String {
    std::fs::read_to_string(urdf_path()).unwrap()
}

fn parsed() -> Model {
    Model::from_urdf_file(&urdf_path(), &ModelConfig::default()).unwrap()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

#[test]
fn parses_names_and_limits() {
    let m = parsed();
    assert_eq!(m.root_link.as_str(), "moca_base_link");
    assert_eq!(m.base_link.as_str(), "panda_link0");
    assert_eq!(m.tcp_link.as_str(), "moca_tcp");
    let p = m.urdf_path.clone().unwrap();
    assert!(
        p.is_absolute() && p.ends_with("controller/urdf/moca.urdf"),
        "{p:?}"
    );
    for i in 0..7 {
        assert_eq!(m.joints[i].name.as_str(), format!("panda_joint{}", i + 1));
        assert_eq!(m.joints[i].link.as_str(), format!("panda_link{}", i + 1));
        assert_eq!(m.q_min[i], PANDA_Q_MIN[i]);
        assert_eq!(m.q_max[i], PANDA_Q_MAX[i]);
        assert_eq!(m.dq_max[i], PANDA_DQ_MAX[i]);
        assert_eq!(m.tau_max[i], PANDA_TAU_MAX[i]);
        assert_eq!(m.joint_axes[i].into_inner(), Vector3::z());
    }
    assert_eq!(
        m.tau_max.as_slice(),
        &[87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
    );
    // Mount and TCP defaults as documented in the URDF.
    assert!((m.mount.translation.vector - Vector3::new(0.2, 0.0, 0.45)).norm() < 1e-15);
    assert!((m.flange.translation.vector - Vector3::new(0.0, 0.0, 0.107)).norm() < 1e-15);
    assert!((m.tcp.translation.vector - Vector3::new(0.0, 0.0, 0.227)).norm() < 1e-15);
    // Body 7 carries link 7 and the 0.5 kg SoftHand.
    assert!(close(m.inertias[6].mass, 0.735522 + 0.5, 1e-12));
    assert!(close(m.payload.mass, 0.5, 1e-12));
    // Its COM: (0.735522 * c7 + 0.5 * (0, 0, 0.157)) / m.
    let c = (Vector3::new(0.010517, -0.004252, 0.061597) * 0.735522
        + Vector3::new(0.0, 0.0, 0.157) * 0.5)
        / 1.235522;
    assert!((m.inertias[6].com - c).norm() < 1e-12);
}

#[test]
fn default_equals_parsed_urdf() {
    let a = parsed();
    let b = Model::moca_default();
    let tol = 1e-12;
    let iso_close = |x: &nalgebra::Isometry3<f64>, y: &nalgebra::Isometry3<f64>| {
        (x.translation.vector - y.translation.vector).norm() < tol
            && x.rotation.angle_to(&y.rotation) < 1e-9
    };
    for i in 0..7 {
        assert_eq!(a.joints[i].name, b.joints[i].name);
        assert_eq!(a.joints[i].link, b.joints[i].link);
        assert!(
            iso_close(&a.joint_origins[i], &b.joint_origins[i]),
            "origin {i}"
        );
        assert!((a.joint_axes[i].into_inner() - b.joint_axes[i].into_inner()).norm() < tol);
        assert!(
            close(a.inertias[i].mass, b.inertias[i].mass, tol),
            "mass {i}"
        );
        assert!(
            (a.inertias[i].com - b.inertias[i].com).norm() < tol,
            "com {i}"
        );
        assert!(
            (a.inertias[i].inertia_com - b.inertias[i].inertia_com).norm() < tol,
            "inertia {i}"
        );
    }
    assert_eq!(a.q_min, b.q_min);
    assert_eq!(a.q_max, b.q_max);
    assert_eq!(a.dq_max, b.dq_max);
    assert_eq!(a.tau_max, b.tau_max);
    assert_eq!(a.ddq_max, b.ddq_max);
    assert!(iso_close(&a.mount, &b.mount));
    assert!(iso_close(&a.flange, &b.flange));
    assert!(iso_close(&a.tcp, &b.tcp));
    assert_eq!(a.root_link, b.root_link);
    assert_eq!(a.base_link, b.base_link);
    assert_eq!(a.tcp_link, b.tcp_link);
    assert!(b.urdf_path.is_none());
}

#[test]
fn flange_at_zero_configuration() {
    // robot.md: at q = 0 the flange is at x = 0.088, z = 0.926 in link0, z axis down.
    let m = parsed();
    let mut d = Data::new(&m);
    forward_kinematics(&m, &mut d, &SVector::zeros());
    let flange_pos = d.arm.link_pos[6] + d.arm.link_rot[6] * m.flange.translation.vector;
    let flange_rot = d.arm.link_rot[6] * m.flange.rotation.to_rotation_matrix().into_inner();
    assert!(
        (flange_pos - Vector3::new(0.088, 0.0, 0.926)).norm() < 1e-12,
        "{flange_pos}"
    );
    assert!((flange_rot.column(2) - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    // TCP 0.12 m further along the flange z (down); in the world the root link at the origin.
    assert!(
        (d.arm.ee_pose_arm.translation.vector - Vector3::new(0.088, 0.0, 0.806)).norm() < 1e-12
    );
    assert!((d.ee_pose.translation.vector - Vector3::new(0.288, 0.0, 1.256)).norm() < 1e-12);
}

#[test]
fn config_overrides() {
    let cfg = ModelConfig {
        mount_xyz: Some([0.1, -0.05, 0.5]),
        mount_rpy: Some([0.0, 0.0, 0.3]),
        payload_mass: Some(1.0),
        payload_com: Some([0.0, 0.0, 0.08]),
        tcp_offset: Some([0.0, 0.01, 0.2]),
        ..Default::default()
    };
    let m = Model::from_urdf_file(&urdf_path(), &cfg).unwrap();
    assert!((m.mount.translation.vector - Vector3::new(0.1, -0.05, 0.5)).norm() < 1e-15);
    assert!(close(m.mount.rotation.angle(), 0.3, 1e-12));
    assert!(close(m.inertias[6].mass, 1.735522, 1e-12));
    assert!((m.payload.com - Vector3::new(0.0, 0.0, 0.107 + 0.08)).norm() < 1e-12);
    // inertia scaled by the mass ratio 1.0 / 0.5
    assert!(close(m.payload.inertia_com[(2, 2)], 0.0008, 1e-12));
    assert!((m.tcp.translation.vector - Vector3::new(0.0, 0.01, 0.307)).norm() < 1e-12);
    // The built-in default takes the same overrides.
    let b = Model::moca_with(&cfg).unwrap();
    assert!((b.tcp.translation.vector - m.tcp.translation.vector).norm() < 1e-12);
    assert!(close(b.inertias[6].mass, m.inertias[6].mass, 1e-12));
    // Bad override values are refused by name.
    let bad = ModelConfig {
        payload_mass: Some(-1.0),
        ..Default::default()
    };
    match Model::moca_with(&bad) {
        Err(ModelError::BadConfig { field, .. }) => assert_eq!(field, "payload_mass"),
        other => panic!("{other:?}"),
    }
    let bad = ModelConfig {
        tcp_offset: Some([f64::NAN, 0.0, 0.0]),
        ..Default::default()
    };
    assert!(matches!(
        Model::from_urdf_file(&urdf_path(), &bad),
        Err(ModelError::BadConfig {
            field: "tcp_offset",
            ..
        })
    ));
}

fn err_of(text: &str) -> ModelError {
    Model::from_urdf_str(text, &ModelConfig::default()).unwrap_err()
}

#[test]
fn error_unparsable_urdf() {
    let e = err_of("<robot name=\"x\"><link name=");
    assert!(matches!(e, ModelError::Parse { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(msg.starts_with("<string>: URDF does not parse"), "{msg}");
    let missing = Path::new("/nonexistent/moca.urdf");
    let e = Model::from_urdf_file(missing, &ModelConfig::default()).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/moca.urdf"), "{e}");
}

#[test]
fn error_missing_joint() {
    // Joint 4 made fixed: the chain has 6 revolute joints.
    let t = urdf_text().replace(
        "<joint name=\"panda_joint4\" type=\"revolute\">",
        "<joint name=\"panda_joint4\" type=\"fixed\">",
    );
    let e = err_of(&t);
    assert_eq!(
        e,
        ModelError::MissingJoint {
            file: "<string>".into(),
            link: name("moca_tcp"),
            found: 6
        }
    );
    assert!(e.to_string().contains("expected 7 revolute joints"), "{e}");
}

#[test]
fn error_removed_joint_breaks_tree() {
    let t = urdf_text();
    let a = t.find("<joint name=\"panda_joint5\"").unwrap();
    let b = a + t[a..].find("</joint>").unwrap() + "</joint>".len();
    let t = format!("{}{}", &t[..a], &t[b..]);
    let e = err_of(&t);
    assert!(
        matches!(e, ModelError::BadTree { ref link, .. } if link.as_str() == "panda_link5"),
        "{e:?}"
    );
}

#[test]
fn error_links_not_connected_to_the_root() {
    // Two extra links, each the other's parent: no chain from the root reaches them. This
    // panicked once (an index into the placed links); it is a tree error naming one of them.
    let extra = r#"<link name="orphan_a"/><link name="orphan_b"/>
<joint name="orphan_ab" type="fixed"><parent link="orphan_a"/><child link="orphan_b"/></joint>
<joint name="orphan_ba" type="fixed"><parent link="orphan_b"/><child link="orphan_a"/></joint>
</robot>"#;
    let t = urdf_text().replace("</robot>", extra);
    let e = err_of(&t);
    assert!(
        matches!(e, ModelError::BadTree { ref link, .. } if link.as_str().starts_with("orphan_")),
        "{e:?}"
    );
}

#[test]
fn error_non_positive_definite_inertia() {
    let t = urdf_text().replace("ixx=\"0.037242\"", "ixx=\"-0.037242\"");
    let e = err_of(&t);
    match &e {
        ModelError::BadInertia { link, reason, .. } => {
            assert_eq!(link.as_str(), "panda_link3");
            assert!(reason.contains("positive definite"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    assert!(e.to_string().contains("panda_link3"));
}

#[test]
fn error_non_positive_mass() {
    let t = urdf_text().replace("<mass value=\"1.225946\"/>", "<mass value=\"0\"/>");
    let e = err_of(&t);
    assert!(
        matches!(&e, ModelError::BadInertia { link, reason, .. } if link.as_str() == "panda_link5" && reason.contains("mass")),
        "{e:?}"
    );
    // A negative payload mass in the URDF is refused as well.
    let t = urdf_text().replace("<mass value=\"0.5\"/>", "<mass value=\"-0.5\"/>");
    let e = err_of(&t);
    assert!(
        matches!(&e, ModelError::BadInertia { link, .. } if link.as_str() == "softhand_link"),
        "{e:?}"
    );
}

#[test]
fn error_missing_tcp_link() {
    let cfg = ModelConfig {
        tcp_link: Some(name("no_such_tcp")),
        ..Default::default()
    };
    let e = Model::from_urdf_file(&urdf_path(), &cfg).unwrap_err();
    assert!(
        matches!(&e, ModelError::MissingLink { link, .. } if link.as_str() == "no_such_tcp"),
        "{e:?}"
    );
    assert!(e.to_string().contains("moca.urdf"), "{e}");
    let t = urdf_text().replace("\"moca_tcp\"", "\"other_tcp\"");
    assert!(matches!(err_of(&t), ModelError::MissingLink { .. }));
}

#[test]
fn error_bad_joints() {
    let t = urdf_text().replace(
        "<joint name=\"panda_joint2\" type=\"revolute\">",
        "<joint name=\"panda_joint2\" type=\"prismatic\">",
    );
    assert!(
        matches!(err_of(&t), ModelError::BadJoint { ref joint, .. } if joint.as_str() == "panda_joint2")
    );
    let t = urdf_text().replace(
        "<limit lower=\"-0.0175\" upper=\"3.7525\" effort=\"12\"",
        "<limit lower=\"-0.0175\" upper=\"3.7525\" effort=\"0\"",
    );
    assert!(
        matches!(err_of(&t), ModelError::BadJoint { ref joint, reason, .. } if joint.as_str() == "panda_joint6" && reason.contains("effort"))
    );
}

#[test]
fn other_tcp_link_on_the_chain() {
    // The flange as TCP: a valid model whose TCP sits 0.107 m beyond link 7.
    let cfg = ModelConfig {
        tcp_link: Some(name("panda_link8")),
        ..Default::default()
    };
    let m = Model::from_urdf_file(&urdf_path(), &cfg).unwrap();
    assert!((m.tcp.translation.vector - Vector3::new(0.0, 0.0, 0.107)).norm() < 1e-15);
    // the SoftHand, beyond the TCP, is still merged into body 7
    assert!(close(m.inertias[6].mass, 1.235522, 1e-12));
}
