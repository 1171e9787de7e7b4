//! J_bar^T tau_task = F_c and J_bar^T tau_null = 0 (to 1e-9 relative) at >= 1000 random
//! configurations, in every mode of Table II, for random positive weights, and during
//! transitions. J_bar comes from the general reference form (10x10 inverse of M).
mod wbc_common;
use controller::modes::{sigmoid, Mode, ModeParams};
use controller::wbc::{j_bar, Matrix10x6, Vector10, WbcWorkspace};
use nalgebra::Vector6;
use wbc_common::*;

const N: usize = 1200;
const TOL: f64 = 1e-9;

struct Check {
    worst_task: f64,
    worst_null: f64,
}

impl Check {
    fn new() -> Self {
        Check {
            worst_task: 0.0,
            worst_null: 0.0,
        }
    }
    fn task(&mut self, jb: &Matrix10x6, tau: &Vector10, f: &Vector6<f64>) {
        let e = (jb.transpose() * tau - f).norm() / f.norm();
        self.worst_task = self.worst_task.max(e);
    }
    fn null(&mut self, jb: &Matrix10x6, tau: &Vector10, scale: f64) {
        // Relative to what J_bar^T could make of a vector of tau_null's size.
        let e = (jb.transpose() * tau).norm() / (jb.norm() * tau.norm().max(scale * 1e-12));
        self.worst_null = self.worst_null.max(e);
    }
    fn assert(&self, what: &str) {
        assert!(
            self.worst_task < TOL,
            "{what}: J_bar^T tau_task - F_c rel {}",
            self.worst_task
        );
        assert!(
            self.worst_null < TOL,
            "{what}: J_bar^T tau_null rel {}",
            self.worst_null
        );
    }
}

fn params(mode: Mode) -> ModeParams {
    ModeParams::table2(mode)
}

#[test]
fn constraints_hold_in_every_table2_mode() {
    let mut rng = Rng::new(1);
    let mut ws = WbcWorkspace::default();
    let mut checks = [Check::new(), Check::new(), Check::new(), Check::new()];
    for _ in 0..N {
        let j = random_jacobian(&mut rng);
        let mr = random_spd7(&mut rng);
        let mv = m_v();
        let jb = j_bar(&j, &mv, &mr).unwrap();
        ws.prepare(&j, &mv, &mr).unwrap();
        assert!(!ws.singular);
        let f = rng.vec6(-50.0, 50.0);
        let tau0 = rng.vec10(-1.0, 1.0);
        for m in Mode::ALL {
            let p = params(m);
            let tt = ws.tau_task(&p.s_v_task, &p.s_r, &f).unwrap();
            let tn = ws.tau_null(&p.s_v_null, &p.s_r, &p.k_n, &tau0).unwrap();
            let c = &mut checks[m.index()];
            c.task(&jb, &tt, &f);
            c.null(&jb, &tn, p.k_n.norm() * tau0.norm());
        }
    }
    for m in Mode::ALL {
        checks[m.index()].assert(m.name());
        eprintln!(
            "{}: worst task {:.2e}, worst null {:.2e}",
            m.name(),
            checks[m.index()].worst_task,
            checks[m.index()].worst_null
        );
    }
}

#[test]
fn constraints_hold_for_random_positive_diagonal_weights() {
    let mut damped = 0;
    let mut rng = Rng::new(2);
    let mut ws = WbcWorkspace::default();
    let mut c = Check::new();
    for _ in 0..N {
        let j = random_jacobian(&mut rng);
        let mr = random_spd7(&mut rng);
        let mv = rng.vec3(1.0, 100.0);
        let jb = j_bar(&j, &mv, &mr).unwrap();
        ws.prepare(&j, &mv, &mr).unwrap();
        let p = ModeParams {
            // Weights over [0.1, 1e3] per entry (Table II uses 1 and 1000); every entry
            // independent, so S_r is not a multiple of I.
            s_v_task: nalgebra::Vector3::from_fn(|_, _| rng.log_range(1e-1, 1e3)),
            s_v_null: nalgebra::Vector3::from_fn(|_, _| rng.log_range(1e-1, 1e3)),
            s_r: controller::wbc::Vector7::from_fn(|_, _| rng.log_range(1e-1, 1e3)),
            k_n: Vector10::from_fn(|_, _| rng.log_range(1.0, 1e3)),
        };
        p.validate().unwrap();
        let f = rng.vec6(-50.0, 50.0);
        let tau0 = rng.vec10(-1.0, 1.0);
        let tt = ws.tau_task(&p.s_v_task, &p.s_r, &f).unwrap();
        let tn = ws.tau_null(&p.s_v_null, &p.s_r, &p.k_n, &tau0).unwrap();
        if ws.singular {
            // Weights four decades apart can make the weighted matrix of (15) or (20)
            // itself near-singular (J is regular): it is damped then, and the constraints
            // hold only approximately (the module documentation of `wbc`). Table II's
            // weights (1 and 1000, S_r = I) are checked undamped above.
            damped += 1;
            continue;
        }
        c.task(&jb, &tt, &f);
        c.null(&jb, &tn, p.k_n.norm() * tau0.norm());
    }
    c.assert("random weights");
    eprintln!(
        "random weights: task {:.2e}, null {:.2e}; {damped} of {N} damped",
        c.worst_task, c.worst_null
    );
    // Measured: 390 of 1200 (the matrices of (15) and (20) are measured themselves since
    // issue 13; their unit-normalised pivot ratio falls below 1e-4 for a third of these
    // weight sets). The exact constraints are checked on the others.
    assert!(damped <= N / 2, "{damped} of {N} damped");
}

#[test]
fn constraints_hold_during_transitions_between_any_two_modes() {
    let mut rng = Rng::new(3);
    let mut ws = WbcWorkspace::default();
    let mut c = Check::new();
    let mut count = 0;
    for _ in 0..N {
        let j = random_jacobian(&mut rng);
        let mr = random_spd7(&mut rng);
        let mv = m_v();
        let jb = j_bar(&j, &mv, &mr).unwrap();
        ws.prepare(&j, &mv, &mr).unwrap();
        let f = rng.vec6(-50.0, 50.0);
        let tau0 = rng.vec10(-1.0, 1.0);
        let a = Mode::ALL[(rng.next_u64() % 4) as usize];
        let b = Mode::ALL[(rng.next_u64() % 4) as usize];
        let s = sigmoid(rng.uniform(), 10.0);
        let (pa, pb) = (params(a), params(b));
        let tt = ws.tau_task(&pa.s_v_task, &pa.s_r, &f).unwrap() * (1.0 - s)
            + ws.tau_task(&pb.s_v_task, &pb.s_r, &f).unwrap() * s;
        let tn = ws.tau_null(&pa.s_v_null, &pa.s_r, &pa.k_n, &tau0).unwrap() * (1.0 - s)
            + ws.tau_null(&pb.s_v_null, &pb.s_r, &pb.k_n, &tau0).unwrap() * s;
        c.task(&jb, &tt, &f);
        c.null(&jb, &tn, 200.0 * tau0.norm());
        count += 1;
    }
    assert!(count >= 1000);
    c.assert("transitions");
}

/// The check must be able to fail: a tau_task from the wrong weights in one block
/// (base weighted differently in the two factors of (15)) violates the constraint.
#[test]
fn check_detects_a_wrong_projection() {
    let mut rng = Rng::new(4);
    let j = random_jacobian(&mut rng);
    let mr = random_spd7(&mut rng);
    let mv = m_v();
    let jb = j_bar(&j, &mv, &mr).unwrap();
    let mut ws = WbcWorkspace::default();
    ws.prepare(&j, &mv, &mr).unwrap();
    let p = params(Mode::Manipulation);
    let f = rng.vec6(-50.0, 50.0);
    let mut tt = ws.tau_task(&p.s_v_task, &p.s_r, &f).unwrap();
    tt[0] *= 1000.0; // undo the 1/S_v on x only
    let e = (jb.transpose() * tt - f).norm() / f.norm();
    assert!(
        e > 1e-6,
        "a corrupted tau_task must fail the check, got {e}"
    );
}
