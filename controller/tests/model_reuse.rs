//! Reusing the arm's part of another workspace's model update (an in-process simulator's
//! model at the state it reports): the result is bit for bit the full update's, and a
//! workspace at another arm state is not reused.

use controller::controller::{Controller, ControllerConfig, ControllerInput};
use controller::kinematics::{
    update, update_without_gravity, update_without_gravity_reusing, Data,
};
use controller::model::Model;
use controller::modes::Mode;
use nalgebra::{Isometry3, SVector, Translation3, UnitQuaternion, Vector3};

type Q = SVector<f64, 10>;

fn state(k: usize) -> (Q, Q) {
    let t = k as f64 * 1e-3;
    let q = Q::from_fn(|i, _| 0.3 * ((1.0 + 0.3 * i as f64) * t + i as f64).sin());
    let dq = Q::from_fn(|i, _| 0.2 * ((0.7 + 0.2 * i as f64) * t).cos());
    (q, dq)
}

fn assert_same(a: &Data, b: &Data) {
    assert_eq!(a.q, b.q);
    assert_eq!(a.dq, b.dq);
    assert_eq!(a.base_pose, b.base_pose);
    assert_eq!(a.arm_base_pose, b.arm_base_pose);
    assert_eq!(a.ee_pose, b.ee_pose);
    assert_eq!(a.arm.ee_pose_arm, b.arm.ee_pose_arm);
    assert_eq!(a.jacobian, b.jacobian);
    assert_eq!(a.arm.jacobian_arm, b.arm.jacobian_arm);
    assert_eq!(a.ee_twist, b.ee_twist);
    assert_eq!(a.arm.mass_arm, b.arm.mass_arm);
    assert_eq!(a.arm.coriolis_arm, b.arm.coriolis_arm);
    assert_eq!(a.arm.link_rot, b.arm.link_rot);
    assert_eq!(a.arm.link_pos, b.arm.link_pos);
    assert_eq!(a.arm.tcp_rot_arm, b.arm.tcp_rot_arm);
    assert_eq!(a.arm.tcp_pos_arm, b.arm.tcp_pos_arm);
}

#[test]
fn reused_arm_part_gives_the_full_update_bit_for_bit() {
    let model = Model::moca_default();
    let (mut full, mut reused, mut sim) = (Data::new(&model), Data::new(&model), Data::new(&model));
    for k in 0..200 {
        let (q, dq) = state(k);
        // The simulator's truth: same arm, another base pose and velocity.
        let (mut qs, mut dqs) = (q, dq);
        qs[0] += 0.01;
        qs[2] -= 0.02;
        dqs[1] += 0.1;
        update(&model, &mut sim, &qs, &dqs);
        update_without_gravity(&model, &mut full, &q, &dq);
        assert!(update_without_gravity_reusing(
            &model,
            &mut reused,
            &q,
            &dq,
            Some(&sim)
        ));
        assert_same(&full, &reused);
    }
    // Another arm state (one joint rate one ulp off): not reused, still the full update.
    let (q, dq) = state(7);
    let mut dqs = dq;
    dqs[6] = f64::from_bits(dqs[6].to_bits() + 1);
    update(&model, &mut sim, &q, &dqs);
    assert!(!update_without_gravity_reusing(
        &model,
        &mut reused,
        &q,
        &dq,
        Some(&sim)
    ));
    update_without_gravity(&model, &mut full, &q, &dq);
    assert_same(&full, &reused);
}

#[test]
fn controller_with_a_reused_model_commands_the_same() {
    let model = Model::moca_default();
    let (mut d1, mut d2, mut sim) = (Data::new(&model), Data::new(&model), Data::new(&model));
    let mut c1 = Controller::new(&model, ControllerConfig::default()).unwrap();
    let mut c2 = c1.clone();
    let (q0, _) = state(0);
    update(&model, &mut sim, &q0, &Q::zeros());
    let target = Isometry3::from_parts(
        Translation3::from(sim.ee_pose.translation.vector + Vector3::new(0.05, -0.03, 0.02)),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.1, 0.1)) * sim.ee_pose.rotation,
    );
    for k in 0..300 {
        let (q, dq) = state(k);
        let mut qs = q;
        qs[1] -= 0.005;
        update(&model, &mut sim, &qs, &dq);
        let mode = if k < 150 { Mode::Locomotion } else { Mode::Mlm };
        let mut input = ControllerInput::new(q, target, mode);
        input.dq = dq;
        input.transition_time = 0.1;
        let a = c1.update(&model, &mut d1, &input, 1e-3);
        let b = c2.update_reusing(&model, &mut d2, &input, 1e-3, Some(&sim));
        assert_eq!(a, b, "tick {k}");
    }
}
