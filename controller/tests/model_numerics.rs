//! The model against independent numerical checks: finite differences of
//! forward kinematics (Jacobian), of M_r (Christoffel symbols for C_r) and of
//! the potential energy (gravity); M_r symmetric positive definite.

use std::path::Path;

use controller::dynamics::potential_energy;
use controller::kinematics::{arm_translational_jacobian, forward_kinematics, update, Data};
use controller::model::{Model, ModelConfig};
use nalgebra::{SMatrix, SVector, UnitQuaternion, Vector3};

type Q = SVector<f64, 10>;

/// Deterministic xorshift64* generator (no dependency needed for uniform samples).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }
}

fn model() -> Model {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("urdf/moca.urdf");
    Model::from_urdf_file(&p, &ModelConfig::default()).unwrap()
}

fn random_q(m: &Model, r: &mut Rng) -> Q {
    let mut q = Q::zeros();
    q[0] = r.uniform(-3.0, 3.0);
    q[1] = r.uniform(-3.0, 3.0);
    q[2] = r.uniform(-3.1, 3.1);
    for i in 0..7 {
        q[3 + i] = r.uniform(m.q_min[i], m.q_max[i]);
    }
    q
}

fn random_dq(m: &Model, r: &mut Rng) -> Q {
    let mut dq = Q::zeros();
    for i in 0..3 {
        dq[i] = r.uniform(-1.0, 1.0);
    }
    for i in 0..7 {
        dq[3 + i] = r.uniform(-m.dq_max[i], m.dq_max[i]);
    }
    dq
}

const N: usize = 200;

#[test]
fn jacobian_matches_finite_differences_of_fk() {
    let m = model();
    let mut d = Data::new(&m);
    let mut dp = Data::new(&m);
    let mut dm = Data::new(&m);
    let mut r = Rng(0x1234_5678_9abc_def1);
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    for _ in 0..N {
        let q = random_q(&m, &mut r);
        update(&m, &mut d, &q, &Q::zeros());
        let mut fd = SMatrix::<f64, 6, 10>::zeros();
        let mut fd_arm = SMatrix::<f64, 6, 7>::zeros();
        for k in 0..10 {
            let mut e = Q::zeros();
            e[k] = h;
            forward_kinematics(&m, &mut dp, &(q + e));
            forward_kinematics(&m, &mut dm, &(q - e));
            let v = (dp.ee_pose.translation.vector - dm.ee_pose.translation.vector) / (2.0 * h);
            // angular velocity in the world: log(R+ R-^T) / 2h
            let w = (dp.ee_pose.rotation * dm.ee_pose.rotation.inverse()).scaled_axis() / (2.0 * h);
            fd.fixed_view_mut::<3, 1>(0, k).copy_from(&v);
            fd.fixed_view_mut::<3, 1>(3, k).copy_from(&w);
            if k >= 3 {
                let v = (dp.arm.ee_pose_arm.translation.vector
                    - dm.arm.ee_pose_arm.translation.vector)
                    / (2.0 * h);
                let w = (dp.arm.ee_pose_arm.rotation * dm.arm.ee_pose_arm.rotation.inverse())
                    .scaled_axis()
                    / (2.0 * h);
                fd_arm.fixed_view_mut::<3, 1>(0, k - 3).copy_from(&v);
                fd_arm.fixed_view_mut::<3, 1>(3, k - 3).copy_from(&w);
            }
        }
        let e = (d.jacobian - fd)
            .abs()
            .max()
            .max((d.arm.jacobian_arm - fd_arm).abs().max());
        assert!(
            e < 1e-7,
            "Jacobian vs finite differences: {e:e}\n{}\n{}",
            d.jacobian,
            fd
        );
        worst = worst.max(e);
        // Base columns exactly as specified: x, y unit, yaw = (-(p_y - y), p_x - x, 0, 0, 0, 1).
        let p = d.ee_pose.translation.vector;
        let yaw_col = SVector::<f64, 6>::new(-(p.y - q[1]), p.x - q[0], 0.0, 0.0, 0.0, 1.0);
        assert!((d.jacobian.column(2) - yaw_col).norm() < 1e-12);
        assert_eq!(
            d.jacobian.column(0),
            SVector::<f64, 6>::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        );
        assert_eq!(
            d.jacobian.column(1),
            SVector::<f64, 6>::new(0.0, 1.0, 0.0, 0.0, 0.0, 0.0)
        );
        let qr = SVector::<f64, 7>::from_column_slice(&q.as_slice()[3..]);
        assert!(
            (arm_translational_jacobian(&m, &qr) - fd_arm.fixed_rows::<3>(0))
                .abs()
                .max()
                < 1e-7
        );
    }
    eprintln!("worst |J - J_fd| = {worst:e}");
}

#[test]
fn ee_twist_is_jacobian_times_dq_and_matches_pose_rate() {
    let m = model();
    let mut d = Data::new(&m);
    let mut dp = Data::new(&m);
    let mut dm = Data::new(&m);
    let mut r = Rng(77);
    let h = 1e-6;
    for _ in 0..50 {
        let q = random_q(&m, &mut r);
        let dq = random_dq(&m, &mut r);
        update(&m, &mut d, &q, &dq);
        assert!((d.ee_twist - d.jacobian * dq).norm() < 1e-14);
        forward_kinematics(&m, &mut dp, &(q + dq * h));
        forward_kinematics(&m, &mut dm, &(q - dq * h));
        let v = (dp.ee_pose.translation.vector - dm.ee_pose.translation.vector) / (2.0 * h);
        let w = (dp.ee_pose.rotation * dm.ee_pose.rotation.inverse()).scaled_axis() / (2.0 * h);
        assert!((d.ee_twist.fixed_rows::<3>(0) - v).norm() < 1e-6);
        assert!((d.ee_twist.fixed_rows::<3>(3) - w).norm() < 1e-6);
        // base pose and TCP pose compose consistently
        let p = d.base_pose * m.mount * d.arm.ee_pose_arm;
        assert!((p.translation.vector - d.ee_pose.translation.vector).norm() < 1e-12);
        assert!((d.base_pose.translation.vector - Vector3::new(q[0], q[1], 0.0)).norm() < 1e-15);
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), q[2]);
        assert!(d.base_pose.rotation.angle_to(&yaw) < 1e-12);
    }
}

#[test]
fn mass_matrix_symmetric_positive_definite() {
    let m = model();
    let mut d = Data::new(&m);
    let mut r = Rng(99);
    for _ in 0..1000 {
        let q = random_q(&m, &mut r);
        update(&m, &mut d, &q, &Q::zeros());
        let mm = d.arm.mass_arm;
        assert!((mm - mm.transpose()).abs().max() < 1e-15);
        let eig = mm.symmetric_eigenvalues();
        assert!(eig.min() > 1e-4, "min eigenvalue {}", eig.min());
        assert!(mm.cholesky().is_some());
    }
}

#[test]
fn mass_matrix_matches_kinetic_energy_of_bodies() {
    // Independent of the CRBA: T = sum 1/2 (m |v_c|^2 + w^T I_c w) with body COM velocities and angular
    // velocities from finite differences of forward kinematics; 2T = dq^T M dq.
    let m = model();
    let mut d = Data::new(&m);
    let mut dp = Data::new(&m);
    let mut dm = Data::new(&m);
    let mut r = Rng(5);
    let h = 1e-6;
    for _ in 0..100 {
        let q = random_q(&m, &mut r);
        let dq = random_dq(&m, &mut r);
        update(&m, &mut d, &q, &dq);
        let mut dqa = dq;
        dqa[0] = 0.0;
        dqa[1] = 0.0;
        dqa[2] = 0.0;
        forward_kinematics(&m, &mut dp, &(q + dqa * h));
        forward_kinematics(&m, &mut dm, &(q - dqa * h));
        let mut two_t = 0.0;
        for i in 0..7 {
            let b = &m.inertias[i];
            let cp = dp.arm.link_pos[i] + dp.arm.link_rot[i] * b.com;
            let cm = dm.arm.link_pos[i] + dm.arm.link_rot[i] * b.com;
            let vc = (cp - cm) / (2.0 * h);
            // quaternions: Rotation3's axis-angle (acos of the trace) is imprecise for tiny angles
            let rp = UnitQuaternion::from_matrix(&dp.arm.link_rot[i]);
            let rm = UnitQuaternion::from_matrix(&dm.arm.link_rot[i]);
            let w = (rp * rm.inverse()).scaled_axis() / (2.0 * h);
            let ri = d.arm.link_rot[i];
            let ic = ri * b.inertia_com * ri.transpose();
            two_t += b.mass * vc.norm_squared() + w.dot(&(ic * w));
        }
        let dqr = SVector::<f64, 7>::from_column_slice(&dq.as_slice()[3..]);
        let e = (dqr.dot(&(d.arm.mass_arm * dqr)) - two_t).abs();
        assert!(e < 1e-6 * two_t.max(1.0), "2T mismatch {e:e}");
    }
}

#[test]
fn coriolis_matches_christoffel_symbols_of_mass_matrix() {
    let m = model();
    let mut d = Data::new(&m);
    let mut dp = Data::new(&m);
    let mut dm = Data::new(&m);
    let mut r = Rng(2024);
    let h = 1e-6;
    let mut worst: f64 = 0.0;
    for _ in 0..N {
        let q = random_q(&m, &mut r);
        let dq = random_dq(&m, &mut r);
        update(&m, &mut d, &q, &dq);
        // dM/dq_k by central differences
        let mut dmdq = [SMatrix::<f64, 7, 7>::zeros(); 7];
        for (k, dmk) in dmdq.iter_mut().enumerate() {
            let mut e = Q::zeros();
            e[3 + k] = h;
            update(&m, &mut dp, &(q + e), &Q::zeros());
            update(&m, &mut dm, &(q - e), &Q::zeros());
            *dmk = (dp.arm.mass_arm - dm.arm.mass_arm) / (2.0 * h);
        }
        // (C dq)_i = sum_jk Gamma_ijk dq_j dq_k, Gamma_ijk = 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i)
        let v = &dq.as_slice()[3..];
        let mut c = SVector::<f64, 7>::zeros();
        for i in 0..7 {
            for j in 0..7 {
                for k in 0..7 {
                    let g = 0.5 * (dmdq[k][(i, j)] + dmdq[j][(i, k)] - dmdq[i][(j, k)]);
                    c[i] += g * v[j] * v[k];
                }
            }
        }
        let e = (d.arm.coriolis_arm - c).abs().max();
        assert!(
            e < 1e-6,
            "C dq vs Christoffel: {e:e}\n{}\n{}",
            d.arm.coriolis_arm,
            c
        );
        worst = worst.max(e);
        // The base velocity does not enter the arm's Coriolis term (fixed-base model).
        let mut dq2 = dq;
        dq2[0] += 1.0;
        dq2[2] -= 0.5;
        update(&m, &mut dp, &q, &dq2);
        assert_eq!(dp.arm.coriolis_arm, d.arm.coriolis_arm);
    }
    eprintln!("worst |C dq - Christoffel| = {worst:e}");
}

#[test]
fn gravity_matches_finite_differences_of_potential_energy() {
    let m = model();
    let mut d = Data::new(&m);
    let mut r = Rng(31337);
    let h = 1e-6;
    for _ in 0..N {
        let q = random_q(&m, &mut r);
        update(&m, &mut d, &q, &Q::zeros());
        for k in 0..7 {
            let mut e = Q::zeros();
            e[3 + k] = h;
            let g = (potential_energy(&m, &(q + e)) - potential_energy(&m, &(q - e))) / (2.0 * h);
            assert!(
                (d.gravity_arm[k] - g).abs() < 1e-6,
                "g[{k}] {} vs dV/dq {}",
                d.gravity_arm[k],
                g
            );
        }
        // a flat base: gravity does not depend on x, y, yaw
        let mut q2 = q;
        q2[0] += 0.7;
        q2[2] += 1.3;
        let mut d2 = Data::new(&m);
        update(&m, &mut d2, &q2, &Q::zeros());
        assert!((d2.gravity_arm - d.gravity_arm).abs().max() < 1e-12);
        // coriolis is zero at rest
        assert_eq!(d.arm.coriolis_arm, SVector::<f64, 7>::zeros());
    }
    // At q = 0 joint 1 carries no gravity torque (vertical axis).
    update(&m, &mut d, &Q::zeros(), &Q::zeros());
    assert!(d.gravity_arm[0].abs() < 1e-12);
}

#[test]
fn non_finite_input_does_not_panic() {
    let m = Model::moca_default();
    let mut d = Data::new(&m);
    let mut q = Q::zeros();
    q[5] = f64::NAN;
    q[0] = f64::INFINITY;
    update(&m, &mut d, &q, &Q::repeat(f64::NAN));
    assert!(d.arm.mass_arm.iter().any(|v| v.is_nan()));
}

#[test]
fn tilted_mount_gravity_and_jacobian() {
    // A mount rotated about all axes exercises the link0 <-> world rotations that the
    // default (upright) mount leaves at identity.
    let cfg = ModelConfig {
        mount_xyz: Some([0.1, 0.05, 0.4]),
        mount_rpy: Some([0.3, -0.2, 0.9]),
        ..Default::default()
    };
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("urdf/moca.urdf");
    let m = Model::from_urdf_file(&p, &cfg).unwrap();
    let mut d = Data::new(&m);
    let mut dp = Data::new(&m);
    let mut dm = Data::new(&m);
    let mut r = Rng(4242);
    let h = 1e-6;
    for _ in 0..50 {
        let q = random_q(&m, &mut r);
        update(&m, &mut d, &q, &Q::zeros());
        for k in 0..10 {
            let mut e = Q::zeros();
            e[k] = h;
            forward_kinematics(&m, &mut dp, &(q + e));
            forward_kinematics(&m, &mut dm, &(q - e));
            let v = (dp.ee_pose.translation.vector - dm.ee_pose.translation.vector) / (2.0 * h);
            let w = (dp.ee_pose.rotation * dm.ee_pose.rotation.inverse()).scaled_axis() / (2.0 * h);
            assert!(
                (d.jacobian.fixed_view::<3, 1>(0, k) - v).norm() < 1e-7,
                "v column {k}"
            );
            assert!(
                (d.jacobian.fixed_view::<3, 1>(3, k) - w).norm() < 1e-7,
                "w column {k}"
            );
            if k >= 3 {
                let g =
                    (potential_energy(&m, &(q + e)) - potential_energy(&m, &(q - e))) / (2.0 * h);
                assert!(
                    (d.gravity_arm[k - 3] - g).abs() < 1e-6,
                    "g[{}] {} vs {}",
                    k - 3,
                    d.gravity_arm[k - 3],
                    g
                );
            }
        }
    }
}
