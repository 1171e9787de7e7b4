//! The base's motion acts on the arm: the inertial torques against the model's
//! RNEA (translation) and against the centrifugal potential (turning); in the
//! world, an accelerating base swings the unpowered arm back.
#![allow(clippy::needless_range_loop)]

use controller::kinematics::{update, Data};
use controller::model::Model;
use nalgebra::{SVector, Vector3};
use sim::scenario::{ArmSection, Scenario, DOOR_Q0};
use sim::world::inertial::{base_inertial_torque, BaseMotion};
use sim::world::{ArmCommand, World};

fn data_at(model: &Model, base: [f64; 3], q: &[f64; 7]) -> Data {
    let mut d = Data::new(model);
    let mut q10 = SVector::<f64, 10>::zeros();
    q10[0] = base[0];
    q10[1] = base[1];
    q10[2] = base[2];
    for i in 0..7 {
        q10[3 + i] = q[i];
    }
    update(model, &mut d, &q10, &SVector::zeros());
    d
}

#[test]
fn translation_acts_like_gravity_of_minus_a() {
    let model = Model::moca_default();
    let base = [0.3, -0.2, 0.7];
    let d = data_at(&model, base, &DOOR_Q0);
    let a = [1.3, -0.8];
    let motion = BaseMotion {
        accel: a,
        yaw_rate: 0.0,
        yaw_accel: 0.0,
    };
    let tau = base_inertial_torque(&model, &d, &motion, &SVector::zeros());
    // A base accelerating by a is a gravity field -a: the force on the arm is
    // minus the holding torque of the RNEA for that field.
    let mut m2 = model.clone();
    m2.gravity = Vector3::new(-a[0], -a[1], 0.0);
    let d2 = data_at(&m2, base, &DOOR_Q0);
    for i in 0..7 {
        assert!(
            (tau[i] + d2.gravity_arm[i]).abs() < 1e-9,
            "joint {i}: {} vs {}",
            tau[i],
            -d2.gravity_arm[i]
        );
    }
    assert!(tau.norm() > 1.0);
}

/// Centrifugal potential -1/2 w^2 sum m rho^2 of point-mass links about the yaw axis.
fn centrifugal_potential(model: &Model, base: [f64; 3], q: &[f64; 7], w: f64) -> f64 {
    let d = data_at(model, base, q);
    let mut v = 0.0;
    for i in 0..7 {
        let b = &model.inertias[i];
        let c =
            d.arm_base_pose * nalgebra::Point3::from(d.arm.link_pos[i] + d.arm.link_rot[i] * b.com);
        let rho2 = (c.x - base[0]).powi(2) + (c.y - base[1]).powi(2);
        v -= 0.5 * w * w * b.mass * rho2;
    }
    v
}

#[test]
fn turning_gives_the_centrifugal_generalised_force() {
    let model = Model::moca_default();
    let base = [1.0, 0.5, -0.4];
    let w = 0.9;
    let d = data_at(&model, base, &DOOR_Q0);
    let motion = BaseMotion {
        accel: [0.0; 2],
        yaw_rate: w,
        yaw_accel: 0.0,
    };
    let tau = base_inertial_torque(&model, &d, &motion, &SVector::zeros());
    for i in 0..7 {
        let h = 1e-6;
        let (mut qp, mut qm) = (DOOR_Q0, DOOR_Q0);
        qp[i] += h;
        qm[i] -= h;
        let q_fd = -(centrifugal_potential(&model, base, &qp, w)
            - centrifugal_potential(&model, base, &qm, w))
            / (2.0 * h);
        assert!(
            (tau[i] - q_fd).abs() < 1e-6,
            "joint {i}: {} vs {}",
            tau[i],
            q_fd
        );
    }
}

#[test]
fn coriolis_term_does_no_work() {
    // 2 w z x v is perpendicular to each link's velocity v: its power dq . tau is zero.
    let model = Model::moca_default();
    let d = data_at(&model, [0.0; 3], &DOOR_Q0);
    let dq = SVector::<f64, 7>::from_column_slice(&[0.3, -0.5, 0.2, 0.4, -0.1, 0.6, 0.2]);
    let with = base_inertial_torque(
        &model,
        &d,
        &BaseMotion {
            accel: [0.0; 2],
            yaw_rate: 0.7,
            yaw_accel: 0.0,
        },
        &dq,
    );
    let without = base_inertial_torque(
        &model,
        &d,
        &BaseMotion {
            accel: [0.0; 2],
            yaw_rate: 0.7,
            yaw_accel: 0.0,
        },
        &SVector::zeros(),
    );
    let coriolis = with - without;
    assert!(coriolis.norm() > 1e-2);
    assert!(
        coriolis.dot(&dq).abs() < 1e-12,
        "power {}",
        coriolis.dot(&dq)
    );
}

#[test]
fn an_accelerating_base_swings_the_unpowered_arm_back() {
    let run = |effects: bool| {
        let mut a = ArmSection::at(DOOR_Q0);
        a.base_inertial_effects = effects;
        let mut sc = Scenario::with_arm(a);
        sc.base.wheels.accel_limit = 1e3;
        let mut w = World::new(Model::moca_default(), &sc.world()).unwrap();
        let x0 = w.data().arm.ee_pose_arm.translation.vector.x;
        for _ in 0..100 {
            w.step(&ArmCommand::default(), &[5.0; 4], 1e-3).unwrap();
        }
        (
            w.data().arm.ee_pose_arm.translation.vector.x - x0,
            w.ground_truth().base_pose.x,
        )
    };
    let (dx_on, base_on) = run(true);
    let (dx_off, base_off) = run(false);
    assert_eq!(base_on, base_off, "the arm does not push the base");
    assert!(base_on > 0.01);
    assert_eq!(dx_off, 0.0);
    assert!(
        dx_on < -1e-3,
        "the TCP lags behind in the arm's frame: {dx_on}"
    );
}
