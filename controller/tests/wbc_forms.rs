//! General forms (9), (12) vs block forms (15), (20, corrected) vs the runtime workspace,
//! and the analytic limit forms (24)-(31) approached as the weight grows.
mod wbc_common;
use controller::modes::{Mode, ModeParams};
use controller::wbc::*;
use nalgebra::{Matrix3, Vector3};
use wbc_common::*;

fn rel_mat<const R: usize, const C: usize>(
    a: &nalgebra::SMatrix<f64, R, C>,
    b: &nalgebra::SMatrix<f64, R, C>,
) -> f64 {
    (a - b).norm() / b.norm().max(1e-300)
}

#[test]
fn general_and_block_forms_agree() {
    let mut rng = Rng::new(10);
    let mut ws = WbcWorkspace::default();
    let (mut wt, mut wp, mut wtw, mut wpw) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut damped = 0;
    for i in 0..1000 {
        let j = random_jacobian(&mut rng);
        let mr = random_spd7(&mut rng);
        let mv = m_v();
        let (sv_t, sv_n, sr) = if i % 2 == 0 {
            let p = ModeParams::table2(Mode::ALL[i / 2 % 4]);
            (p.s_v_task, p.s_v_null, p.s_r)
        } else {
            (
                Vector3::from_fn(|_, _| rng.log_range(1e-2, 1e4)),
                Vector3::from_fn(|_, _| rng.log_range(1e-2, 1e4)),
                Vector7::from_fn(|_, _| rng.log_range(1e-2, 1e2)),
            )
        };
        let f = rng.vec6(-50.0, 50.0);
        let tg = tau_task_general(&j, &mv, &mr, &sv_t, &sr, &f).unwrap();
        let tb = tau_task_block(&j, &mv, &mr, &sv_t, &sr, &f).unwrap();
        wt = wt.max(rel_mat(&tb, &tg));
        let pg = weighted_projector_general(&j, &mv, &mr, &sv_n, &sr).unwrap();
        let pb = weighted_projector_block(&j, &mv, &mr, &sv_n, &sr).unwrap();
        wp = wp.max(rel_mat(&pb, &pg));
        ws.prepare(&j, &mv, &mr).unwrap();
        let tw = ws.tau_task(&sv_t, &sr, &f).unwrap();
        let k_n = rng.vec10(1.0, 300.0);
        let tau0 = rng.vec10(-1.0, 1.0);
        let tn_ref = tau_null(&pg, &k_n, &tau0);
        let nw = ws.tau_null(&sv_n, &sr, &k_n, &tau0).unwrap();
        if ws.singular {
            // Random weights six decades apart can make the weighted matrix of (15) or (20)
            // itself near-singular: the workspace damps it then (module documentation of
            // `wbc`) and differs from the exact forms. Table II's weights never are.
            assert!(
                i % 2 == 1,
                "Table II weights damped: pivot ratio {}",
                ws.pivot_ratio
            );
            damped += 1;
            continue;
        }
        wtw = wtw.max(rel_mat(&tw, &tg));
        wpw = wpw.max(rel_mat(&nw, &tn_ref));
    }
    eprintln!(
        "tau_task block {wt:.2e}, P_W block {wp:.2e}, workspace task {wtw:.2e}, null {wpw:.2e}; \
         {damped} of 500 random weight sets damped"
    );
    // Measured: 154 of 500.
    assert!(damped <= 250, "{damped} of 500 damped");
    assert!(wt < 1e-9, "tau_task (15) vs (9): {wt}");
    assert!(wp < 1e-9, "P_W (20) vs (12): {wp}");
    assert!(wtw < 1e-9, "workspace tau_task vs (9): {wtw}");
    assert!(wpw < 1e-9, "workspace tau_null vs (12): {wpw}");
}

#[test]
fn clm_and_mlm_secondary_limit_forms_are_exact_at_identity_weights() {
    let mut rng = Rng::new(12);
    for _ in 0..200 {
        let j = random_jacobian(&mut rng);
        let mr = random_spd7(&mut rng);
        let mv = m_v();
        let f = rng.vec6(-50.0, 50.0);
        let one3 = Vector3::repeat(1.0);
        let one7 = Vector7::repeat(1.0);
        // (24)
        let t = tau_task_general(&j, &mv, &mr, &one3, &one7, &f).unwrap();
        assert!(rel_mat(&t, &tau_task_clm_limit(&j, &f)) < 1e-9);
        // (25) = (31)
        let p = weighted_projector_general(&j, &mv, &mr, &one3, &one7).unwrap();
        let pl = weighted_projector_clm_limit(&j, &mv, &mr).unwrap();
        assert!(rel_mat(&p, &pl) < 1e-9);
    }
}

/// Error between the weighted form at weight S and the limit form, for the sequence
/// S = 10, 1e2, 1e3, 1e4, 1e6: must shrink strictly at each step.
fn assert_strictly_shrinking(name: &str, errs: &[f64]) {
    eprintln!("{name}: {errs:?}");
    for w in errs.windows(2) {
        assert!(w[1] < w[0], "{name}: error does not shrink: {errs:?}");
    }
    assert!(
        errs[errs.len() - 1] < 1e-2 * errs[0],
        "{name}: not converging: {errs:?}"
    );
}

const WEIGHTS: [f64; 5] = [10.0, 1e2, 1e3, 1e4, 1e6];

#[test]
fn manipulation_and_mlm_limit_forms_are_approached() {
    let mut rng = Rng::new(13);
    let one7 = Vector7::repeat(1.0);
    for _ in 0..50 {
        let j = random_jacobian(&mut rng);
        let mr = random_spd7(&mut rng);
        let mv = m_v();
        let f = rng.vec6(-50.0, 50.0);
        // (28) = (30): first task, S_v^t -> infinity.
        let lim_t = tau_task_manipulation_limit(&j, &mv, &mr, &f).unwrap();
        assert_eq!(
            lim_t.fixed_rows::<3>(0).norm(),
            0.0,
            "base gets exactly zero in (28)"
        );
        let errs: Vec<f64> = WEIGHTS
            .iter()
            .map(|&s| {
                let t = tau_task_general(&j, &mv, &mr, &Vector3::repeat(s), &one7, &f).unwrap();
                rel_mat(&t, &lim_t)
            })
            .collect();
        assert_strictly_shrinking("tau_task -> (28)", &errs);
        // (29): secondary task, S_v^n -> infinity.
        let lim_p = weighted_projector_manipulation_limit(&j, &mr).unwrap();
        assert_eq!(lim_p.fixed_rows::<3>(0).norm(), 0.0);
        assert_eq!(lim_p.fixed_columns::<3>(0).norm(), 0.0);
        let errs: Vec<f64> = WEIGHTS
            .iter()
            .map(|&s| {
                let p =
                    weighted_projector_general(&j, &mv, &mr, &Vector3::repeat(s), &one7).unwrap();
                rel_mat(&p, &lim_p)
            })
            .collect();
        assert_strictly_shrinking("P_W -> (29)", &errs);
    }
}

/// Table II's Manipulation weight (1000) leaves the base a small first-task share and a
/// ~3 % secondary share (sqrt(S)/(1+S)); the limit forms give exactly zero.
#[test]
fn table2_manipulation_base_share_is_small_but_nonzero() {
    let mut rng = Rng::new(14);
    let j = random_jacobian(&mut rng);
    let mr = random_spd7(&mut rng);
    let mv = m_v();
    let p = ModeParams::table2(Mode::Manipulation);
    let f = rng.vec6(-50.0, 50.0);
    let t = tau_task_block(&j, &mv, &mr, &p.s_v_task, &p.s_r, &f).unwrap();
    let ratio = t.fixed_rows::<3>(0).norm() / t.norm();
    assert!(ratio > 0.0 && ratio < 1e-2, "first-task base share {ratio}");
    let c = 1000f64.sqrt() / 1001.0;
    assert!((c - 0.0316).abs() < 1e-3);
}

/// Locomotion's pure forms (26)-(27) need Lambda_v = (J_v M_v^-1 J_v^T)^-1: it does not
/// exist (rank 3), and the weighted first task blows up as S_r grows.
#[test]
fn locomotion_pure_limit_does_not_exist() {
    let mut rng = Rng::new(15);
    let j = random_jacobian(&mut rng);
    let mr = random_spd7(&mut rng);
    let mv = m_v();
    let (jv, _) = split_jacobian(&j);
    let lv_inv = jv * Matrix3::from_diagonal(&mv.map(|x| 1.0 / x)) * jv.transpose();
    let ev = lv_inv.symmetric_eigenvalues();
    let mut sorted: Vec<f64> = ev.iter().copied().collect();
    sorted.sort_by(|a, b| a.partial_cmp(b).unwrap());
    assert!(
        sorted[2].abs() < 1e-12 * sorted[5],
        "rank of Lambda_v^-1 must be 3: {sorted:?}"
    );
    let f = rng.vec6(-50.0, 50.0);
    let norms: Vec<f64> = WEIGHTS
        .iter()
        .map(|&s| {
            tau_task_general(&j, &mv, &mr, &Vector3::repeat(1.0), &Vector7::repeat(s), &f)
                .map(|t| t.fixed_rows::<3>(0).norm())
                .unwrap_or(f64::INFINITY)
        })
        .collect();
    eprintln!("locomotion base torque vs S_r: {norms:?}");
    for w in norms.windows(2) {
        assert!(
            w[1] > w[0],
            "base torque should grow without bound: {norms:?}"
        );
    }
}

#[test]
fn bad_weights_and_inertia_are_rejected() {
    let mut rng = Rng::new(16);
    let j = random_jacobian(&mut rng);
    let mr = random_spd7(&mut rng);
    let mut ws = WbcWorkspace::default();
    assert_eq!(
        ws.prepare(&j, &Vector3::new(40.0, 0.0, 8.0), &mr),
        Err(WbcError::BaseInertiaNotPositive)
    );
    assert_eq!(
        ws.prepare(&j, &m_v(), &(-mr)),
        Err(WbcError::ArmInertiaNotPositiveDefinite)
    );
    ws.prepare(&j, &m_v(), &mr).unwrap();
    let f = rng.vec6(-1.0, 1.0);
    assert_eq!(
        ws.tau_task(&Vector3::new(1.0, -1.0, 1.0), &Vector7::repeat(1.0), &f),
        Err(WbcError::WeightNotPositive)
    );
    assert_eq!(
        ws.tau_null(
            &Vector3::repeat(1.0),
            &Vector7::repeat(f64::NAN),
            &Vector10::repeat(1.0),
            &Vector10::zeros()
        ),
        Err(WbcError::WeightNotPositive)
    );
}

/// A rank-deficient J: the workspace reports `singular`, stays finite, and the damping
/// only acts near the singularity.
#[test]
fn singular_jacobian_is_reported_and_damped() {
    let mut rng = Rng::new(17);
    let mr = random_spd7(&mut rng);
    let mv = m_v();
    let mut j = random_jacobian(&mut rng);
    // Kill the wz row's support: base yaw and arm contribute nothing to wx (row 3) -> rank 5.
    for c in 0..10 {
        j[(3, c)] = 0.0;
    }
    let mut ws = WbcWorkspace::default();
    ws.prepare(&j, &mv, &mr).unwrap();
    assert!(ws.singular, "pivot ratio {}", ws.pivot_ratio);
    assert!(ws.damping > 0.0);
    let p = ModeParams::table2(Mode::Clm);
    let f = rng.vec6(-50.0, 50.0);
    let tt = ws.tau_task(&p.s_v_task, &p.s_r, &f).unwrap();
    let tn = ws
        .tau_null(&p.s_v_null, &p.s_r, &p.k_n, &rng.vec10(-1.0, 1.0))
        .unwrap();
    assert!(tt.iter().chain(tn.iter()).all(|x| x.is_finite()));
    assert!(ws.lambda.iter().all(|x| x.is_finite()));
    // Regular J: not singular, zero damping.
    let j = random_jacobian(&mut rng);
    ws.prepare(&j, &mv, &mr).unwrap();
    assert!(!ws.singular);
    assert_eq!(ws.damping, 0.0);
}

#[test]
fn the_external_wrench_reaches_the_base_as_the_weights_distribute_it() {
    // The base share of F_ext (tau_task_with_external) is the base rows of the general form (9)
    // applied to F_ext; the task part is tau_task of F_c unchanged. In CLM it is all of
    // J_v^T F_ext; in Manipulation about a thousandth of it.
    let mut rng = Rng::new(33);
    let mut ws = WbcWorkspace::default();
    let (mut worst_ext, mut worst_task) = (0.0f64, 0.0f64);
    let mut ratio_manip = 0.0f64;
    for i in 0..400 {
        let j = random_jacobian(&mut rng);
        let mr = random_spd7(&mut rng);
        let mv = m_v();
        let mode = Mode::ALL[i % 4];
        let p = ModeParams::table2(mode);
        let f_c = rng.vec6(-50.0, 50.0);
        let f_ext = rng.vec6(-30.0, 30.0);
        ws.prepare(&j, &mv, &mr).unwrap();
        let (tt, ext) = ws
            .tau_task_with_external(&p.s_v_task, &p.s_r, &f_c, &f_ext)
            .unwrap();
        worst_task = worst_task.max(rel_mat(
            &tt,
            &ws.tau_task(&p.s_v_task, &p.s_r, &f_c).unwrap(),
        ));
        let g = tau_task_general(&j, &mv, &mr, &p.s_v_task, &p.s_r, &f_ext).unwrap();
        let g_v: Vector3<f64> = g.fixed_rows::<3>(0).into_owned();
        worst_ext = worst_ext.max((ext - g_v).norm() / g_v.norm().max(1e-9));
        let (jv, _) = split_jacobian(&j);
        let full = jv.transpose() * f_ext;
        match mode {
            Mode::Clm | Mode::Locomotion => {
                assert!(
                    (ext - full).norm() <= 1e-9 * full.norm().max(1.0),
                    "{mode:?}: {ext} vs {full}"
                )
            }
            Mode::Manipulation => ratio_manip = ratio_manip.max(ext.norm() / full.norm()),
            Mode::Mlm => {}
        }
    }
    eprintln!("external base share vs (9): {worst_ext:.2e}; task {worst_task:.2e}; Manipulation/CLM at most {ratio_manip:.2e}");
    assert!(worst_ext < 1e-9, "{worst_ext}");
    assert!(worst_task < 1e-12, "{worst_task}");
    assert!(
        ratio_manip < 1e-2,
        "Manipulation passes {ratio_manip} of the external wrench to the base"
    );
}
