//! Physics of the fake Panda: energy conservation, M^-1 tau, stability at the
//! paper's gains, joint stops with reflex, limit bookkeeping.
#![allow(clippy::needless_range_loop)] // joint-indexed numerics read best with indices

use controller::kinematics::{update, Data};
use controller::model::{Model, GRAVITY};
use nalgebra::{SVector, Vector3};
use sim::scenario::{ArmSection, Scenario};
use sim::world::{ArmCommand, ReflexReason, RobotMode, World};

const DT: f64 = 1e-3;
const Q0: [f64; 7] = [0.0, -0.3, 0.0, -2.0, 0.0, 1.9, 0.785];

fn world(arm: ArmSection) -> World {
    World::new(Model::moca_default(), &Scenario::with_arm(arm).world()).unwrap()
}

fn frictionless(q: [f64; 7]) -> ArmSection {
    let mut a = ArmSection::at(q);
    a.friction = [0.0; 7];
    a
}

/// Potential energy of the arm from the link frames of the model's forward
/// kinematics and the link masses and centres of mass (independent of the
/// model's RNEA gravity and of its own potential-energy function).
fn potential(model: &Model, q: &[f64; 7]) -> f64 {
    let mut d = Data::new(model);
    let mut q10 = SVector::<f64, 10>::zeros();
    for i in 0..7 {
        q10[3 + i] = q[i];
    }
    update(model, &mut d, &q10, &SVector::zeros());
    let r0 = d.arm_base_pose.rotation;
    let p0 = d.arm_base_pose.translation.vector;
    let mut v = 0.0;
    for i in 0..7 {
        let inert = &model.inertias[i];
        let c = p0 + r0 * (d.arm.link_pos[i] + d.arm.link_rot[i] * inert.com);
        v += inert.mass * GRAVITY * c.z;
    }
    v
}

fn kinetic(w: &World) -> f64 {
    let dq = SVector::<f64, 7>::from_column_slice(&w.arm_status().dq);
    0.5 * (dq.transpose() * w.data().arm.mass_arm * dq)[(0, 0)]
}

#[test]
fn potential_energy_gradient_is_the_model_gravity() {
    // Sanity of the test's own energy function: dV/dq by central differences = g(q).
    let model = Model::moca_default();
    let w = world(ArmSection::at(Q0));
    let g = w.data().gravity_arm;
    for i in 0..7 {
        let h = 1e-6;
        let (mut qp, mut qm) = (Q0, Q0);
        qp[i] += h;
        qm[i] -= h;
        let dv = (potential(&model, &qp) - potential(&model, &qm)) / (2.0 * h);
        assert!(
            (dv - g[i]).abs() < 1e-5,
            "joint {i}: dV/dq {dv} vs g {}",
            g[i]
        );
    }
}

/// Runs the frictionless arm with no joint stops, zero command, FCI gravity
/// compensation off and gravity scaled by `g_scale`, for `secs` seconds with
/// `substeps` physics sub-steps per 1 ms tick; returns (max kinetic energy,
/// max |E - E0|).
fn free_swing(
    g_scale: f64,
    secs: f64,
    substeps: u32,
    q0: [f64; 7],
    dq0: [f64; 7],
    compensated: bool,
) -> (f64, f64) {
    let mut a = frictionless(q0);
    a.dq = dq0;
    a.gravity_compensation = compensated;
    a.joint_limits = false;
    a.substeps = substeps;
    let mut model = Model::moca_default();
    model.gravity = Vector3::new(0.0, 0.0, -GRAVITY * g_scale);
    let mut w = World::new(model.clone(), &Scenario::with_arm(a).world()).unwrap();
    let pe = |q: &[f64; 7]| {
        if compensated {
            0.0
        } else {
            g_scale * potential(&model, q)
        }
    };
    let e0 = kinetic(&w) + pe(&q0);
    let (mut max_drift, mut max_ke) = (0.0f64, 0.0f64);
    for _ in 0..(secs * 1000.0).round() as usize {
        w.step(&ArmCommand::default(), &[0.0; 4], DT).unwrap();
        let ke = kinetic(&w);
        max_drift = max_drift.max((ke + pe(&w.arm_status().q) - e0).abs());
        max_ke = max_ke.max(ke);
    }
    (max_ke, max_drift)
}

// The integrator is semi-implicit Euler (first order): its energy error is
// O(dt) and shrinks in proportion to the sub-step. The tests bound the drift at
// the production setting (1 kHz, no sub-steps) and check the first-order
// convergence, which also shows that C(q, dq) is consistent with M(q) and g(q)
// (a model inconsistency would leave a drift that does not vanish with dt).

#[test]
fn free_swing_under_low_gravity_keeps_energy_for_10_s() {
    // A free 7-link pendulum at full gravity tumbles at 100+ rad/s within
    // seconds (the distal links are light): g/100 keeps the joint speeds within
    // a few times the Panda's limits over 10 s while the arm still swings through
    // large angles.
    let (ke1, d1) = free_swing(0.01, 10.0, 1, Q0, [0.0; 7], false);
    let (_, d4) = free_swing(0.01, 10.0, 4, Q0, [0.0; 7], false);
    eprintln!("g/100, 10 s: max KE {ke1:.3} J, drift {d1:.2e} J (1 substep), {d4:.2e} J (4)");
    assert!(ke1 > 0.3, "the arm must really swing (max KE {ke1} J)");
    assert!(d1 < 5e-3 * ke1, "drift {d1} J vs max KE {ke1} J");
    assert!(d4 < 0.35 * d1, "first-order convergence: {d4} vs {d1}");
}

#[test]
fn free_fall_under_full_gravity_keeps_energy_for_1_s() {
    let (ke1, d1) = free_swing(1.0, 1.0, 1, Q0, [0.0; 7], false);
    let (_, d4) = free_swing(1.0, 1.0, 4, Q0, [0.0; 7], false);
    eprintln!("g, 1 s: max KE {ke1:.2} J, drift {d1:.3} J (1 substep), {d4:.3} J (4)");
    assert!(ke1 > 50.0, "the arm must really fall (max KE {ke1} J)");
    assert!(d1 < 0.03 * ke1, "drift {d1} J vs max KE {ke1} J");
    assert!(d4 < 0.35 * d1, "first-order convergence: {d4} vs {d1}");
}

#[test]
fn weightless_coasting_conserves_kinetic_energy_for_10_s() {
    // FCI mode (gravity compensated), zero command: 1/2 dq^T M dq stays constant.
    let q = [0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0];
    let dq = [0.4, -0.3, 0.5, 0.3, -0.6, 0.4, 0.8];
    let (ke1, d1) = free_swing(1.0, 10.0, 1, q, dq, true);
    let (_, d4) = free_swing(1.0, 10.0, 4, q, dq, true);
    eprintln!("coasting, 10 s: KE {ke1:.4} J, drift {d1:.2e} J (1 substep), {d4:.2e} J (4)");
    assert!(d1 < 0.02 * ke1, "drift {d1} of {ke1}");
    assert!(d4 < 0.35 * d1, "first-order convergence: {d4} vs {d1}");
}

#[test]
fn friction_dissipates() {
    let mut a = ArmSection::at([0.0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.0]);
    a.dq = [0.4, -0.3, 0.5, 0.3, -0.6, 0.4, 0.8];
    a.friction = [1.0; 7];
    let mut w = world(a);
    let e0 = kinetic(&w);
    for _ in 0..1000 {
        w.step(&ArmCommand::default(), &[0.0; 4], DT).unwrap();
    }
    assert!(kinetic(&w) < 0.5 * e0);
}

#[test]
fn a_torque_from_rest_accelerates_by_m_inverse_tau() {
    let mut w = world(frictionless(Q0));
    let m = w.data().arm.mass_arm;
    let tau = [2.0, -3.0, 1.5, 2.5, 0.5, -0.4, 0.3];
    w.step(&ArmCommand { tau }, &[0.0; 4], DT).unwrap();
    let s = w.arm_status();
    let expect = m
        .lu()
        .solve(&SVector::<f64, 7>::from_column_slice(&tau))
        .unwrap();
    for i in 0..7 {
        let ddq = s.dq[i] / DT;
        assert!(
            (ddq - expect[i]).abs() < 1e-9 * (1.0 + expect[i].abs()),
            "joint {i}: ddq {ddq} vs M^-1 tau {}",
            expect[i]
        );
        // Semi-implicit Euler: q moves by dt * dq_new.
        assert!((s.q[i] - Q0[i] - DT * s.dq[i]).abs() < 1e-15);
    }
    // FCI: the measured torque includes gravity, the desired one excludes it.
    let g = {
        let mut w2 = world(frictionless(Q0));
        w2.step(&ArmCommand::default(), &[0.0; 4], DT).unwrap();
        w2.arm_status().tau_j
    };
    for i in 0..7 {
        assert_eq!(s.tau_j_d[i], tau[i]);
        assert!((s.tau_j[i] - tau[i] - g[i]).abs() < 1e-9);
    }
    assert!(
        g[1].abs() > 1.0,
        "gravity torque on joint 2 should be sizeable"
    );
}

#[test]
fn gravity_compensated_arm_at_rest_stays_put() {
    let mut w = world(ArmSection::at(Q0));
    for _ in 0..2000 {
        w.step(&ArmCommand::default(), &[0.0; 4], DT).unwrap();
    }
    let s = w.arm_status();
    for i in 0..7 {
        assert!((s.q[i] - Q0[i]).abs() < 1e-12);
    }
    assert_eq!(s.robot_mode, RobotMode::Move);
}

/// Cartesian impedance at the paper's gains (K_tra 600 N/m, K_rot 30 Nm/rad, xi 0.7)
/// plus joint damping, holding a TCP target offset 5 cm from the start.
fn impedance_command(
    w: &World,
    target: &Vector3<f64>,
    rot0: &nalgebra::UnitQuaternion<f64>,
) -> ArmCommand {
    let d = w.data();
    let p = d.ee_pose.translation.vector;
    let r = d.ee_pose.rotation;
    let e_rot = (r * rot0.inverse()).scaled_axis();
    let twist = d.ee_twist;
    let (k_t, k_r) = (600.0, 30.0);
    // D = 2 xi sqrt(K m) with a ~2 kg apparent mass and ~0.05 kg m^2 inertia.
    let (d_t, d_r) = (
        2.0 * 0.7 * (k_t * 2.0f64).sqrt(),
        2.0 * 0.7 * (k_r * 0.05f64).sqrt(),
    );
    let mut f = SVector::<f64, 6>::zeros();
    for a in 0..3 {
        f[a] = -k_t * (p[a] - target[a]) - d_t * twist[a];
        f[3 + a] = -k_r * e_rot[a] - d_r * twist[3 + a];
    }
    let j = d.jacobian.fixed_view::<6, 7>(0, 3).into_owned();
    let dq = SVector::<f64, 7>::from_column_slice(&w.arm_status().dq);
    let tau = j.transpose() * f - dq * 0.5;
    let mut t = [0.0; 7];
    for i in 0..7 {
        t[i] = tau[i];
    }
    ArmCommand { tau: t }
}

#[test]
fn stable_under_cartesian_impedance_at_the_papers_gains() {
    let mut w = world(ArmSection::at(Q0));
    let p0 = w.data().ee_pose.translation.vector;
    let rot0 = w.data().ee_pose.rotation;
    let target = p0 + Vector3::new(0.05, -0.03, 0.04);
    for _ in 0..4000 {
        let c = impedance_command(&w, &target, &rot0);
        w.step(&c, &[0.0; 4], DT).unwrap();
    }
    let err = (w.data().ee_pose.translation.vector - target).norm();
    let speed = SVector::<f64, 7>::from_column_slice(&w.arm_status().dq).norm();
    eprintln!("impedance: final error {err:.2e} m, |dq| {speed:.2e}");
    // The nullspace is only damped, so a small residual error from nullspace drift is fine.
    assert!(err < 2e-3, "final error {err}");
    assert!(speed < 1e-2, "still moving: |dq| = {speed}");
    assert_eq!(w.arm_status().robot_mode, RobotMode::Move);
}

#[test]
fn stable_when_grasping_the_handle_under_impedance() {
    // The grasp spring (2000 N/m, 50 Ns/m) in series with the impedance: no blow-up,
    // the arm and the door settle.
    let mut sc = Scenario::with_arm(ArmSection::at(Q0));
    let w0 = World::new(Model::moca_default(), &sc.world()).unwrap();
    let p = w0.data().ee_pose.translation.vector;
    let h = w0.door().handle_position();
    sc.door.hinge[0] += p[0] - h[0];
    sc.door.hinge[1] += p[1] - h[1];
    sc.door.handle_height = p[2];
    let mut w = World::new(Model::moca_default(), &sc.world()).unwrap();
    w.grasp().unwrap();
    let rot0 = w.data().ee_pose.rotation;
    // Pull 8 cm towards the robot: the door opens a little against its spring.
    let target = p + Vector3::new(-0.08, 0.0, 0.0);
    for _ in 0..5000 {
        let c = impedance_command(&w, &target, &rot0);
        w.step(&c, &[0.0; 4], DT).unwrap();
    }
    let gt = w.ground_truth();
    let speed = SVector::<f64, 7>::from_column_slice(&w.arm_status().dq).norm();
    eprintln!(
        "grasped: door {:.4} rad, |dq| {speed:.2e}, force {:?}",
        gt.door_angle,
        &gt.contact_wrench[..3]
    );
    assert!(
        gt.door_angle > 0.02,
        "the door should have opened, angle {}",
        gt.door_angle
    );
    assert!(speed < 1e-2, "still moving: |dq| = {speed}");
    // Static balance: the hinge torque of the hand's wrench equals the closer's torque at
    // that angle, within the hinge's Coulomb friction (the door sticks anywhere in that band).
    let closing = sc.door.closing_torque(gt.door_angle);
    let hinge_torque = w.door().last_torque();
    assert!(
        (hinge_torque - closing).abs() <= sc.door.friction + 0.02 * closing + 1e-3,
        "hinge torque {hinge_torque} vs closer {closing} +- friction {}",
        sc.door.friction
    );
    // tau_ext_hat_filtered = -J^T W_env (libfranka's sign) once settled: the handle's force
    // and, since the hand holds it, its torque.
    let j = w.data().jacobian.fixed_view::<6, 7>(0, 3).into_owned();
    let f = nalgebra::Vector6::from_column_slice(&gt.contact_wrench);
    let expect = -(j.transpose() * f);
    let got = w.arm_status().tau_ext_hat_filtered;
    for i in 0..7 {
        assert!(
            (got[i] - expect[i]).abs() < 1e-2 + 1e-2 * expect[i].abs(),
            "joint {i}: {} vs {}",
            got[i],
            expect[i]
        );
    }
    assert!(expect.norm() > 0.5, "contact torques should be noticeable");
}

#[test]
fn joint_limit_raises_reflex_and_holds_until_recovered() {
    let mut w = world(frictionless(Q0));
    let q_max1 = w.model().q_max[0];
    let mut t = 0;
    while w.arm_status().robot_mode != RobotMode::Reflex {
        // Joint 1 pushed towards its upper stop (torque ramped within the rate
        // limit), the other joints held by a joint-space PD.
        let s = w.arm_status();
        let mut cmd = ArmCommand::default();
        cmd.tau[0] = (0.5 * t as f64).min(5.0);
        for i in 1..7 {
            cmd.tau[i] = (-100.0 * (s.q[i] - Q0[i]) - 10.0 * s.dq[i]).clamp(-10.0, 10.0);
        }
        w.step(&cmd, &[0.0; 4], DT).unwrap();
        t += 1;
        assert!(t < 20_000, "never reached the joint limit");
    }
    assert_eq!(w.arm().violation_counts().torque_rate, 0);
    let s = w.arm_status();
    assert!(
        (s.q[0] - q_max1).abs() < 1e-12,
        "clamped to the stop: q1 = {}",
        s.q[0]
    );
    assert!(s.dq.iter().all(|&v| v == 0.0));
    assert!(matches!(
        w.arm().reflex_reason(),
        Some(ReflexReason::JointPositionLimit { joint: 0, .. })
    ));
    assert_eq!(s.robot_mode.as_i8(), 4);
    // Commands are ignored in reflex.
    let mut away = ArmCommand::default();
    away.tau[0] = -5.0;
    away.tau[3] = 5.0;
    for _ in 0..100 {
        w.step(&away, &[0.0; 4], DT).unwrap();
    }
    assert_eq!(w.arm_status().q, s.q);
    assert_eq!(w.arm_status().tau_j_d, [0.0; 7]);
    // Recovery, then torque away from the stop moves the arm again.
    assert!(w.recover().is_ok());
    assert!(w.recover().is_err());
    assert_eq!(w.arm_status().robot_mode, RobotMode::Idle);
    let mut small = ArmCommand::default();
    small.tau[0] = -0.5;
    for _ in 0..100 {
        w.step(&small, &[0.0; 4], DT).unwrap();
    }
    assert_eq!(w.arm_status().robot_mode, RobotMode::Move);
    assert!(w.arm_status().q[0] < q_max1);
}

#[test]
fn torque_and_rate_violations_are_reported_and_saturated() {
    let mut w = world(ArmSection::at(Q0));
    let mut cmd = ArmCommand::default();
    cmd.tau[5] = 0.5;
    w.step(&cmd, &[0.0; 4], DT).unwrap();
    assert!(!w.arm().tick_violations().any());
    cmd.tau[5] = 30.0; // above 12 Nm and a 29.5 Nm jump in 1 ms
    w.step(&cmd, &[0.0; 4], DT).unwrap();
    let v = *w.arm().tick_violations();
    assert!(v.torque[5] && v.torque_rate[5]);
    assert_eq!(w.arm_status().tau_j_d[5], 12.0);
    assert_eq!(w.arm().violation_counts().torque, 1);
    assert_eq!(w.arm().violation_counts().torque_rate, 1);
    assert_eq!(w.arm_status().robot_mode, RobotMode::Move);

    // The strict mode turns the same command into a reflex, like the real arm.
    let mut a = ArmSection::at(Q0);
    a.reflex_on_limit_violation = true;
    let mut strict = world(a);
    strict.step(&cmd, &[0.0; 4], DT).unwrap();
    assert_eq!(strict.arm_status().robot_mode, RobotMode::Reflex);
}

#[test]
fn missed_commands_lower_the_success_rate() {
    let mut w = world(ArmSection::at(Q0));
    // Before the first command the arm is idle and stays so on missed ticks.
    w.step_missed(&[0.0; 4], DT).unwrap();
    assert_eq!(w.arm_status().robot_mode, RobotMode::Idle);
    w.step(&ArmCommand::default(), &[0.0; 4], DT).unwrap();
    assert_eq!(w.arm_status().robot_mode, RobotMode::Move);
    let mut w = world(ArmSection::at(Q0));
    let cmd = ArmCommand { tau: [0.3; 7] };
    for _ in 0..90 {
        w.step(&cmd, &[0.0; 4], DT).unwrap();
    }
    for _ in 0..10 {
        w.step_missed(&[0.0; 4], DT).unwrap();
    }
    assert!((w.arm_status().control_command_success_rate - 0.9).abs() < 1e-12);
    // A missed tick repeats the last command.
    assert_eq!(w.arm_status().tau_j_d, [0.3; 7]);
    assert!(w.step(&cmd, &[0.0; 4], 0.0).is_err());
    assert!(w.step(&cmd, &[0.0; 4], f64::NAN).is_err());
}

#[test]
fn ticks_the_sim_itself_cut_short_do_not_lower_the_success_rate() {
    let mut w = world(ArmSection::at(Q0));
    let cmd = ArmCommand { tau: [0.3; 7] };
    for _ in 0..90 {
        w.step(&cmd, &[0.0; 4], DT).unwrap();
    }
    for _ in 0..10 {
        w.step_missed(&[0.0; 4], DT).unwrap();
    }
    let t = w.time();
    // A catch-up burst of 50 ticks: the command is repeated, time goes on, the rate stays.
    for _ in 0..50 {
        w.step_missed_by_sim(&[0.0; 4], DT).unwrap();
    }
    assert!((w.time() - t - 50.0 * DT).abs() < 1e-9);
    assert_eq!(w.arm_status().tau_j_d, [0.3; 7]);
    assert!((w.arm_status().control_command_success_rate - 0.9).abs() < 1e-12);
    // ... whereas 50 missed by the bridge would have halved it (checked the same way).
    for _ in 0..50 {
        w.step_missed(&[0.0; 4], DT).unwrap();
    }
    assert!((w.arm_status().control_command_success_rate - 0.4).abs() < 1e-12);
    assert!(w.step_missed_by_sim(&[0.0; 4], 0.0).is_err());
}

#[test]
fn stepping_is_deterministic() {
    let run = || {
        let mut sc = Scenario::door();
        sc.base.wheels.velocity_noise_std = 0.1;
        sc.base.wheels.slip_std = 0.05;
        let mut w = World::new(Model::moca_default(), &sc.world()).unwrap();
        for k in 0..500 {
            let t = k as f64 * 1e-3;
            w.step(&ArmCommand { tau: [t.sin(); 7] }, &[3.0, 2.0, 3.0, 2.0], DT)
                .unwrap();
        }
        (w.arm_status(), w.ground_truth().base_pose)
    };
    assert_eq!(run(), run());
}
