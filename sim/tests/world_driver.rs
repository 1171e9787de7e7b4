//! The world's side of the fake drake-franka-driver: a torque applied every tick
//! (`step_commanded`), the driver's damping with FCI's gravity compensation, libfranka's
//! collision thresholds, the automatic error recovery and ticks without a controller.

use controller::model::Model;
use nalgebra::{SVector, Vector3};
use sim::panda_driver::DRIVER_KD;
use sim::scenario::{ArmSection, Scenario};
use sim::world::{ArmCommand, CollisionThresholds, CommandArrival, ReflexReason, RobotMode, World};

const DT: f64 = 1e-3;
const Q0: [f64; 7] = [0.0, -0.3, 0.0, -2.0, 0.0, 1.9, 0.785];

fn world(arm: ArmSection) -> World {
    World::new(Model::moca_default(), &Scenario::with_arm(arm).world()).unwrap()
}

fn damping(w: &World) -> ArmCommand {
    let dq = w.arm_status().dq;
    let mut tau = [0.0; 7];
    for i in 0..7 {
        tau[i] = -DRIVER_KD[i] * dq[i];
    }
    ArmCommand { tau }
}

fn speed(w: &World) -> f64 {
    SVector::<f64, 7>::from_column_slice(&w.arm_status().dq).norm()
}

#[test]
fn the_drivers_damping_brings_a_moving_arm_to_rest_and_gravity_is_compensated() {
    let mut a = ArmSection::at(Q0);
    a.dq = [0.3, -0.3, 0.3, 0.3, 0.5, -0.5, 0.5];
    let mut damped = world(a.clone());
    let mut coasting = world(a);
    for _ in 0..1000 {
        let c = damping(&damped);
        damped
            .step_commanded(&c, CommandArrival::Missed, &[0.0; 4], DT)
            .unwrap();
        // a zero command: FCI's gravity compensation only (the world adds g(q) itself)
        coasting
            .step_commanded(
                &ArmCommand::default(),
                CommandArrival::Missed,
                &[0.0; 4],
                DT,
            )
            .unwrap();
    }
    let (sd, sc) = (speed(&damped), speed(&coasting));
    eprintln!("after 1 s: damped |dq| {sd:.2e}, undamped {sc:.2e}");
    assert!(sd < 1e-3, "damping left |dq| = {sd}");
    assert!(sc > 0.1, "without damping the arm coasts on: |dq| = {sc}");
    // at rest under damping the arm holds where it stopped: gravity is compensated
    let q1 = damped.arm_status().q;
    for _ in 0..1000 {
        let c = damping(&damped);
        damped
            .step_commanded(&c, CommandArrival::Missed, &[0.0; 4], DT)
            .unwrap();
    }
    let q2 = damped.arm_status().q;
    for i in 0..7 {
        assert!(
            (q2[i] - q1[i]).abs() < 1e-4,
            "joint {i} sagged: {} -> {}",
            q1[i],
            q2[i]
        );
    }
    assert_eq!(damped.arm_status().robot_mode, RobotMode::Move);
}

#[test]
fn a_torque_applied_every_tick_moves_an_idle_arm_and_counts_arrivals() {
    let mut w = world(ArmSection::at(Q0));
    assert_eq!(w.arm_status().robot_mode, RobotMode::Idle);
    w.begin_control();
    assert_eq!(w.arm_status().robot_mode, RobotMode::Move);
    let cmd = ArmCommand { tau: [0.3; 7] };
    for _ in 0..90 {
        w.step_commanded(&cmd, CommandArrival::InTime, &[0.0; 4], DT)
            .unwrap();
    }
    for _ in 0..10 {
        w.step_commanded(&cmd, CommandArrival::Missed, &[0.0; 4], DT)
            .unwrap();
    }
    for _ in 0..50 {
        w.step_commanded(&cmd, CommandArrival::MissedBySim, &[0.0; 4], DT)
            .unwrap();
    }
    assert!((w.arm_status().control_command_success_rate - 0.9).abs() < 1e-12);
    assert_eq!(w.arm_status().tau_j_d, [0.3; 7]);
    assert!(speed(&w) > 1e-3);
    // an idle arm given a command by step_commanded takes it (the driver always commands)
    let mut idle = world(ArmSection::at(Q0));
    idle.step_commanded(&cmd, CommandArrival::Missed, &[0.0; 4], DT)
        .unwrap();
    assert_eq!(idle.arm_status().robot_mode, RobotMode::Move);
    assert!(idle
        .step_commanded(&cmd, CommandArrival::InTime, &[0.0; 4], 0.0)
        .is_err());
}

#[test]
fn error_recovery_leaves_the_arm_idle_and_still_without_a_controller() {
    let mut w = world(ArmSection::at(Q0));
    let cmd = ArmCommand { tau: [0.5; 7] };
    for _ in 0..200 {
        w.step_commanded(&cmd, CommandArrival::Missed, &[0.0; 4], DT)
            .unwrap();
    }
    assert!(speed(&w) > 1e-2);
    w.automatic_error_recovery();
    let s = w.arm_status();
    assert_eq!(s.robot_mode, RobotMode::Idle);
    assert_eq!(s.dq, [0.0; 7]);
    assert_eq!(s.tau_j_d, [0.0; 7]);
    assert_eq!(
        s.control_command_success_rate, 1.0,
        "a new session's window"
    );
    let (q, t) = (s.q, w.time());
    for _ in 0..500 {
        w.step_uncontrolled(&[1.0; 4], DT).unwrap();
    }
    let s = w.arm_status();
    assert_eq!(s.q, q, "no motion without a controller");
    assert_eq!(s.robot_mode, RobotMode::Idle);
    assert!((w.time() - t - 0.5).abs() < 1e-9, "time goes on");
    assert!(w.base().pose().x != 0.0, "the base goes on");
    // recovery also clears a reflex
    let mut c = ArmCommand::default();
    c.tau[0] = f64::NAN;
    w.step_commanded(&c, CommandArrival::InTime, &[0.0; 4], DT)
        .unwrap();
    assert_eq!(w.arm_status().robot_mode, RobotMode::Reflex);
    w.automatic_error_recovery();
    assert_eq!(w.arm_status().robot_mode, RobotMode::Idle);
    assert_eq!(w.arm().reflex_reason(), None);
}

/// A world whose door handle is at the initial TCP, grasped, and a pull of 8 cm towards the
/// robot by joint torques `J^T F` (a stiff spring on the TCP, joint damping).
fn pull(thresholds: Option<CollisionThresholds>, ticks: usize) -> World {
    let mut sc = Scenario::with_arm(ArmSection::at(Q0));
    let w0 = World::new(Model::moca_default(), &sc.world()).unwrap();
    let p = w0.data().ee_pose.translation.vector;
    let h = w0.door().handle_position();
    sc.door.hinge[0] += p[0] - h[0];
    sc.door.hinge[1] += p[1] - h[1];
    sc.door.handle_height = p[2];
    let mut w = World::new(Model::moca_default(), &sc.world()).unwrap();
    w.set_collision_behavior(thresholds);
    w.grasp().unwrap();
    let target = p + Vector3::new(-0.08, 0.0, 0.0);
    for _ in 0..ticks {
        let d = w.data();
        let e = target - d.ee_pose.translation.vector;
        let f = SVector::<f64, 3>::new(600.0 * e[0], 600.0 * e[1], 600.0 * e[2])
            - SVector::<f64, 3>::new(d.ee_twist[0], d.ee_twist[1], d.ee_twist[2]) * 50.0;
        let j = d.jacobian.fixed_view::<3, 7>(0, 3).into_owned();
        let dq = SVector::<f64, 7>::from_column_slice(&w.arm_status().dq);
        let tau = j.transpose() * f - dq * 2.0;
        let mut t = [0.0; 7];
        t.copy_from_slice(tau.as_slice());
        w.step_commanded(
            &ArmCommand { tau: t },
            CommandArrival::InTime,
            &[0.0; 4],
            DT,
        )
        .unwrap();
        if w.arm_status().robot_mode == RobotMode::Reflex {
            break;
        }
    }
    w
}

#[test]
fn external_wrench_is_the_robots_force_on_the_handle_in_the_arm_base_frame() {
    let w = pull(None, 300);
    let f = w.ground_truth().contact_wrench;
    let o = w.external_wrench();
    // the base stands at yaw 0 and the default mount has no rotation: the frames agree; the
    // hand holds the handle, so the wrench has a torque too (the robot's on the handle)
    for a in 0..6 {
        assert!(
            (o[a] + f[a]).abs() < 1e-12,
            "axis {a}: {} vs {}",
            o[a],
            f[a]
        );
    }
    assert!(
        o[3..].iter().any(|t| t.abs() > 1e-3),
        "torque {:?}",
        &o[3..]
    );
    let n = (o[0].powi(2) + o[1].powi(2) + o[2].powi(2)).sqrt();
    assert!(n > 5.0, "the pull should load the handle: {n} N");
    assert_eq!(
        w.arm_status().robot_mode,
        RobotMode::Move,
        "no thresholds set"
    );
}

#[test]
fn collision_thresholds_turn_a_large_external_force_or_torque_into_a_reflex() {
    // the driver's defaults (100 Nm, 100 N) are not reached by this pull
    let w = pull(Some(CollisionThresholds::uniform(100.0, 100.0)), 1500);
    assert_eq!(w.arm_status().robot_mode, RobotMode::Move);
    // a Cartesian threshold of 5 N is
    let w = pull(Some(CollisionThresholds::uniform(f64::INFINITY, 5.0)), 1500);
    assert_eq!(w.arm_status().robot_mode, RobotMode::Reflex);
    match w.arm().reflex_reason() {
        Some(ReflexReason::CartesianCollision { axis, value }) => {
            assert!(axis < 3 && value.abs() > 5.0, "{axis} {value}")
        }
        r => panic!("{r:?}"),
    }
    // a joint threshold of 1 Nm is
    let w = pull(Some(CollisionThresholds::uniform(1.0, f64::INFINITY)), 1500);
    match w.arm().reflex_reason() {
        Some(ReflexReason::JointCollision { joint, tau_ext }) => {
            assert!(joint < 7 && tau_ext.abs() > 1.0, "{joint} {tau_ext}")
        }
        r => panic!("{r:?}"),
    }
    assert_eq!(w.arm_status().dq, [0.0; 7], "the reflex stops the arm");
}
