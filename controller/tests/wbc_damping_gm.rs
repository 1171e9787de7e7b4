//! The geometric-mean damping design (one SPD square root, warm-started) against the
//! double diagonalization it replaces on the tick path (common xi): the same D to 1e-9
//! relative (Frobenius) on random SPD Lambda and K, ill-conditioned ones included, cold and
//! warm-started along drifting sequences; bad inputs are refused; the controller's tick
//! uses it and its D is the double diagonalization's.
mod wbc_common;
use controller::controller::{Controller, ControllerConfig, ControllerInput};
use controller::damping::{double_diagonalization, spd_sqrt6, GeometricMeanDamping, XI};
use controller::impedance::default_stiffness;
use controller::kinematics::{update as model_update, Data};
use controller::model::Model;
use controller::modes::Mode;
use controller::wbc::Vector10;
use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};
use wbc_common::*;

fn random_spd6(rng: &mut Rng, lo: f64, hi: f64) -> Matrix6<f64> {
    let a = Matrix6::from_fn(|_, _| rng.range(-1.0, 1.0));
    let q = a.qr().q();
    let d = Vector6::from_fn(|_, _| rng.log_range(lo, hi));
    let m = q * Matrix6::from_diagonal(&d) * q.transpose();
    (m + m.transpose()) * 0.5
}

fn random_k(rng: &mut Rng, i: usize) -> Matrix6<f64> {
    match i % 4 {
        0 => default_stiffness(),
        1 => Matrix6::from_diagonal(&Vector6::from_fn(|_, _| rng.log_range(1.0, 1e4))),
        _ => random_spd6(rng, 1.0, 1000.0),
    }
}

fn rel_err(a: &Matrix6<f64>, b: &Matrix6<f64>) -> f64 {
    (a - b).norm() / b.norm()
}

fn random_rotation(rng: &mut Rng) -> Matrix6<f64> {
    Matrix6::from_fn(|_, _| rng.range(-1.0, 1.0)).qr().q()
}

/// A case with a known answer, no eigen-solver involved: (Lambda, K, D/(2 xi), cond
/// Lambda * cond K). Class 0: K of Table III, 1: random diagonal K (1..1e4), both with
/// K^-1/2 Lambda K^-1/2 = U diag(m) U^T, D = 2 xi K^1/2 U diag(sqrt m) U^T K^1/2;
/// class 2: general, Q = U diag(sigma) W^T, Lambda = Q Q^T, K = Q diag(k0) Q^T,
/// D = Q diag(2 xi sqrt k0) Q^T (the definition). `spread`: the eigenvalue range of m or
/// sigma^2 (the conditioning of Lambda).
fn known_case(
    rng: &mut Rng,
    class: usize,
    spread: f64,
) -> (Matrix6<f64>, Matrix6<f64>, Matrix6<f64>) {
    let u = random_rotation(rng);
    let top = rng.log_range(0.1, 100.0);
    let e = Vector6::from_fn(|i, _| match i {
        0 => top,
        1 => top / spread,
        _ => top / rng.log_range(1.0, spread),
    });
    if class < 2 {
        let kd = if class == 0 {
            default_stiffness().diagonal()
        } else {
            Vector6::from_fn(|_, _| rng.log_range(1.0, 1e4))
        };
        let h = Matrix6::from_diagonal(&kd.map(f64::sqrt));
        let lam = h * u * Matrix6::from_diagonal(&e) * u.transpose() * h;
        let d = h * u * Matrix6::from_diagonal(&e.map(f64::sqrt)) * u.transpose() * h;
        (
            (lam + lam.transpose()) * 0.5,
            Matrix6::from_diagonal(&kd),
            d,
        )
    } else {
        let w = random_rotation(rng);
        let q = u * Matrix6::from_diagonal(&e.map(f64::sqrt)) * w.transpose();
        let k0 = Vector6::from_fn(|_, _| rng.log_range(1.0, 1e3));
        let lam = q * q.transpose();
        let k = q * Matrix6::from_diagonal(&k0) * q.transpose();
        let d = q * Matrix6::from_diagonal(&k0.map(f64::sqrt)) * q.transpose();
        (
            (lam + lam.transpose()) * 0.5,
            (k + k.transpose()) * 0.5,
            (d + d.transpose()) * 0.5,
        )
    }
}

/// Cold (no warm start): D_gm against the known answer and against the double
/// diagonalization. The double diagonalization's own error grows like eps cond(Lambda)
/// cond(K) (it diagonalizes L^-1 K L^-T, whose small eigenvalues carry Lambda's large
/// directions), the geometric mean's like eps sqrt(cond): the two agree to 1e-9 wherever
/// the double diagonalization is itself that exact (cond Lambda <= ~1e6), and
/// beyond that D_gm is checked against the known answer and to be no less exact.
#[test]
fn cold_design_equals_double_diagonalization() {
    let mut rng = Rng::new(1601);
    let spreads = [1e2, 1e4, 1e6, 1e8, 1e10];
    // [class][spread]: worst |D_gm - D_dd|, |D_gm - D|, |D_dd - D| (relative to |D|).
    let mut worst = [[[0.0f64; 3]; 5]; 3];
    for i in 0..45000 {
        let class = i % 3;
        let si = (i / 3) % spreads.len();
        let (lam, k, d_exact) = known_case(&mut rng, class, spreads[si]);
        let x = rng.range(0.05, 2.0);
        let xi = Vector6::repeat(x);
        let d_exact = d_exact * (2.0 * x);
        let gm = GeometricMeanDamping::new(&k, &xi).expect("common xi, SPD K");
        let fast = gm.design(&lam, None).unwrap();
        let dd = double_diagonalization(&lam, &k, &xi).unwrap();
        assert_eq!(fast.d, fast.d.transpose());
        let e_gd = rel_err(&fast.d, &dd.d);
        let e_g = rel_err(&fast.d, &d_exact);
        let e_d = rel_err(&dd.d, &d_exact);
        let spread = spreads[si];
        if spread <= 1e6 {
            assert!(
                e_gd < 1e-9,
                "D_gm vs D_dd {e_gd:e}, class {class}, spread {spread:e}"
            );
        }
        if class < 2 {
            // Diagonal K (the tick's): exact to 1e-9 at every conditioning, and more
            // exact than the double diagonalization once that one's error shows.
            assert!(
                e_g < 1e-9,
                "D_gm vs exact {e_g:e}, class {class}, spread {spread:e}"
            );
            if e_d > 1e-10 {
                assert!(e_g < e_d, "D_gm ({e_g:e}) less exact than D_dd ({e_d:e})");
            }
        } else {
            // General K (cond K up to 1e3 cond Lambda here): the error of either method
            // grows like eps cond; 1e-9 up to spread 1e6, then linearly.
            assert!(
                e_g < 1e-9 * (spread / 1e6).max(1.0),
                "D_gm vs exact {e_g:e}, spread {spread:e}"
            );
        }
        let w = &mut worst[class][si];
        w[0] = w[0].max(e_gd);
        w[1] = w[1].max(e_g);
        w[2] = w[2].max(e_d);
    }
    for (class, name) in ["K Table III", "K diagonal", "K general"]
        .iter()
        .enumerate()
    {
        for (si, sp) in spreads.iter().enumerate() {
            let w = worst[class][si];
            eprintln!(
                "{name:<11} cond ~{sp:.0e}: |D_gm - D_dd| {:.1e}, |D_gm - D| {:.1e}, |D_dd - D| {:.1e}",
                w[0], w[1], w[2]
            );
        }
    }
}

/// Warm-started along drifting Lambda (as from tick to tick, with jumps now and then):
/// the same D as a cold start, and as the double diagonalization where that one is exact
/// (cond Lambda <= 1e6, see above).
#[test]
fn warm_design_along_drifting_lambda_equals_double_diagonalization() {
    let mut rng = Rng::new(1602);
    let (mut worst_cold, mut worst_dd) = (0.0f64, 0.0f64);
    for run in 0..40 {
        let k = random_k(&mut rng, run);
        let xi = Vector6::repeat(XI);
        let gm = GeometricMeanDamping::new(&k, &xi).unwrap();
        let (lo, hi) = if run % 2 == 0 {
            (0.05, 50.0)
        } else {
            (1e-4, 1e2)
        };
        let mut lam = random_spd6(&mut rng, lo, hi);
        let mut v = None;
        for step in 0..500 {
            let p = if step % 100 == 99 {
                random_spd6(&mut rng, lo, hi)
            } else {
                random_spd6(&mut rng, 1e-5 * lo, 1e-3 * lo)
            };
            lam += p;
            let warm = gm.design(&lam, v.as_ref()).unwrap();
            let cold = gm.design(&lam, None).unwrap();
            let dd = double_diagonalization(&lam, &k, &xi).unwrap();
            worst_cold = worst_cold.max(rel_err(&warm.d, &cold.d));
            worst_dd = worst_dd.max(rel_err(&warm.d, &dd.d));
            v = Some(warm.v);
        }
    }
    eprintln!("worst warm: vs cold {worst_cold:.2e}, vs double diagonalization {worst_dd:.2e}");
    assert!(worst_cold < 1e-10, "{worst_cold}");
    assert!(worst_dd < 1e-9, "{worst_dd}");
}

/// Tracked (the tick's path: the warm start extrapolated from the last two designs, the
/// series instead of Jacobi sweeps when the rest is small) along smooth Lambda(t) =
/// U(t) diag(e(t)) U(t)^T sampled at 1 kHz, with a random jump now and then and the
/// square root's own tests: the same D as a cold start (1e-10) and the known answer.
#[test]
fn tracked_design_along_smooth_lambda_equals_cold_and_the_known_answer() {
    let mut rng = Rng::new(1604);
    let (mut worst_cold, mut worst_known) = (0.0f64, 0.0f64);
    for run in 0..24 {
        let k = random_k(&mut rng, run);
        let xi = Vector6::repeat(XI);
        let gm = GeometricMeanDamping::new(&k, &xi).unwrap();
        // Lambda(t) = exp-ish rotation: U0 R(t) with R(t) from a fixed skew generator.
        let u0 = random_rotation(&mut rng);
        let g = Matrix6::from_fn(|_, _| rng.range(-1.0, 1.0));
        let g = (g - g.transpose()) * rng.log_range(0.1, 3.0);
        let e0 = Vector6::from_fn(|_, _| rng.log_range(1e-2, 1e2));
        let (mut v1, mut v2): (Option<Matrix6<f64>>, Option<Matrix6<f64>>) = (None, None);
        let mut u = u0;
        for step in 0..400 {
            let t = step as f64 * 1e-3;
            // One Cayley step of the generator per tick (orthogonal to round-off).
            let h = g * 0.5e-3;
            let step_rot =
                (Matrix6::identity() - h).try_inverse().unwrap() * (Matrix6::identity() + h);
            u = step_rot * u;
            if step % 150 == 149 {
                u = random_rotation(&mut rng);
            }
            let e = e0.map(|x| x * (1.0 + 0.3 * (3.0 * t).sin()));
            let m = u * Matrix6::from_diagonal(&e) * u.transpose();
            let m = (m + m.transpose()) * 0.5;
            let kh = if run % 4 < 2 {
                Matrix6::from_diagonal(&k.diagonal().map(f64::sqrt))
            } else {
                let (w, q) = controller::damping::symmetric_eigen6(&k).unwrap();
                q * Matrix6::from_diagonal(&w.map(f64::sqrt)) * q.transpose()
            };
            let lam = kh * m * kh;
            let lam = (lam + lam.transpose()) * 0.5;
            let known = kh
                * u
                * Matrix6::from_diagonal(&e.map(f64::sqrt))
                * u.transpose()
                * kh
                * (2.0 * XI);
            let tracked = gm.design_tracked(&lam, v1.as_ref(), v2.as_ref()).unwrap();
            let cold = gm.design(&lam, None).unwrap();
            worst_cold = worst_cold.max(rel_err(&tracked.d, &cold.d));
            worst_known = worst_known.max(rel_err(&tracked.d, &known));
            v2 = v1;
            v1 = Some(tracked.v);
        }
    }
    eprintln!("worst tracked: vs cold {worst_cold:.2e}, vs known {worst_known:.2e}");
    assert!(worst_cold < 1e-10, "{worst_cold}");
    assert!(worst_known < 1e-10, "{worst_known}");
}

#[test]
fn square_root_squares_back_and_survives_a_bad_warm_start() {
    let mut rng = Rng::new(1603);
    let mut worst = 0.0f64;
    for i in 0..5000 {
        let m = random_spd6(&mut rng, 1e-6, 1e2);
        // Warm starts: none, a rotation, a non-orthogonal matrix, a singular one, NaN.
        let w = match i % 5 {
            0 => None,
            1 => Some(random_spd6(&mut rng, 1.0, 2.0).qr().q()),
            2 => Some(Matrix6::from_fn(|_, _| rng.range(-1.0, 1.0))),
            3 => Some(Matrix6::zeros()),
            _ => Some(Matrix6::repeat(f64::NAN)),
        };
        let (s, v) = spd_sqrt6(&m, w.as_ref()).unwrap();
        worst = worst.max(rel_err(&(s * s), &m));
        assert!((v.transpose() * v - Matrix6::identity()).norm() < 1e-12);
    }
    eprintln!("worst |S^2 - M| / |M|: {worst:.2e}");
    assert!(worst < 1e-12, "{worst}");
}

#[test]
fn bad_inputs_are_refused() {
    let k = default_stiffness();
    let mut xi = Vector6::repeat(XI);
    xi[3] = 0.5;
    assert!(GeometricMeanDamping::new(&k, &xi).is_none(), "per-mode xi");
    assert!(GeometricMeanDamping::new(&k, &Vector6::repeat(f64::NAN)).is_none());
    assert!(GeometricMeanDamping::new(&k, &Vector6::repeat(-0.1)).is_none());
    let mut kb = k;
    kb[(0, 0)] = -5.0;
    assert!(GeometricMeanDamping::new(&kb, &Vector6::repeat(XI)).is_none());
    let gm = GeometricMeanDamping::new(&k, &Vector6::repeat(XI)).unwrap();
    let mut lam = Matrix6::identity();
    lam[(2, 2)] = -1.0;
    assert!(gm.design(&lam, None).is_err());
    assert!(gm.design(&Matrix6::zeros(), None).is_err());
    assert!(gm.design(&Matrix6::repeat(f64::NAN), None).is_err());
    assert!(gm.design(&Matrix6::repeat(f64::INFINITY), None).is_err());
}

/// The tick's D (geometric-mean form, warm-started) is the double diagonalization of the
/// tick's Lambda, along a 1 kHz trajectory.
#[test]
fn controller_tick_damping_equals_double_diagonalization() {
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let cfg = ControllerConfig::default();
    let k = default_stiffness();
    assert_eq!(cfg.xi, Vector6::repeat(XI));
    let mut c = Controller::new(&model, cfg).unwrap();
    let q0 = Vector10::from_column_slice(&[0.2, -0.1, 0.3, 0.1, -0.7, 0.1, -2.2, 0.1, 1.6, 0.7]);
    model_update(&model, &mut data, &q0, &Vector10::zeros());
    let target = Isometry3::from_parts(
        Translation3::from(data.ee_pose.translation.vector + Vector3::new(0.05, -0.03, 0.02)),
        UnitQuaternion::identity() * data.ee_pose.rotation,
    );
    let mut worst = 0.0f64;
    for step in 0..3000 {
        let t = step as f64 * 1e-3;
        let mut q = q0;
        for i in 0..10 {
            q[i] += 0.3 * ((1.0 + 0.3 * i as f64) * t).sin();
        }
        let out = c.update(
            &model,
            &mut data,
            &ControllerInput::new(q, target, Mode::Mlm),
            1e-3,
        );
        assert!(!out.telemetry.damping_fallback);
        let dd = double_diagonalization(&c.workspace().lambda, &k, &cfg.xi).unwrap();
        worst = worst.max(rel_err(c.damping_matrix(), &dd.d));
    }
    eprintln!("worst tick |D - D_dd| / |D_dd|: {worst:.2e}");
    assert!(worst < 1e-9, "{worst}");
}

/// The warm square root stops after fewer sweeps with a second-order correction when M
/// changed little (as from tick to tick): it equals the cold one (Jacobi to convergence)
/// to 1e-12 and squares back to M to 1e-12, along slow drifts (the second-order regime)
/// and faster ones.
#[test]
fn warm_square_root_with_second_order_correction_equals_the_cold_one() {
    let mut rng = Rng::new(1604);
    let mut worst = (0.0f64, 0.0f64);
    for run in 0..40 {
        let (lo, hi) = if run % 2 == 0 {
            (0.05, 50.0)
        } else {
            (1e-3, 1e2)
        };
        let rate = [1e-7, 1e-6, 1e-5, 1e-4][run % 4];
        let mut m = random_spd6(&mut rng, lo, hi);
        let mut v = None;
        for _ in 0..300 {
            m += random_spd6(&mut rng, rate * lo, 10.0 * rate * lo);
            let (s, vw) = spd_sqrt6(&m, v.as_ref()).unwrap();
            let (s_cold, _) = spd_sqrt6(&m, None).unwrap();
            worst.0 = worst.0.max(rel_err(&s, &s_cold));
            worst.1 = worst.1.max(rel_err(&(s * s), &m));
            v = Some(vw);
        }
    }
    eprintln!(
        "worst warm sqrt: vs cold {:.2e}, |S^2 - M| {:.2e}",
        worst.0, worst.1
    );
    assert!(worst.0 < 1e-12, "{}", worst.0);
    assert!(worst.1 < 1e-12, "{}", worst.1);
}
