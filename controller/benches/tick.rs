//! Controller timing. Two parts:
//! - a per-call sampler printing median and p99 (and max) over 20 000 single calls, for
//!   the model update alone, each component, and the full tick in each mode and in a
//!   transition (criterion reports means/medians, not p99);
//! - criterion groups for the same calls.
//!
//! Run: `cargo bench -p controller --bench tick` (add `-- --quick` for a short run,
//! or `-- percentiles` to print only part 1, or `-- ticks MODE N` to run N ticks of one
//! mode and nothing else, e.g. under `valgrind --tool=callgrind`).
use controller::controller::{Controller, ControllerConfig, ControllerInput};
use controller::damping::{
    double_diagonalization, double_diagonalization_warm, GeometricMeanDamping,
};
use controller::impedance::default_stiffness;
use controller::kinematics::{arm_translational_jacobian, update as model_update, ArmAngles, Data};
use controller::model::Model;
use controller::modes::{Mode, ModeParams};
use controller::nullspace::{
    base_manipulability_gradient, base_manipulability_gradient_analytic,
    base_manipulability_gradient_at_offsets, manipulability,
};
use controller::wbc::{
    tau_task_block, tau_task_general, weighted_projector_block, weighted_projector_general,
    Vector10, Vector7, WbcWorkspace,
};
use criterion::{black_box, Criterion};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3, Vector6};
use std::time::{Duration, Instant};

struct Fixture {
    model: Model,
    data: Data,
    q: Vector10,
    dq: Vector10,
    target: Isometry3<f64>,
}

fn fixture() -> Fixture {
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let q = Vector10::from_column_slice(&[0.2, -0.1, 0.3, 0.1, -0.7, 0.1, -2.2, 0.1, 1.6, 0.7]);
    let mut dq = Vector10::zeros();
    dq[4] = 0.2;
    dq[6] = -0.1;
    dq[0] = 0.05;
    model_update(&model, &mut data, &q, &dq);
    let target = Isometry3::from_parts(
        Translation3::from(data.ee_pose.translation.vector + Vector3::new(0.05, -0.03, 0.02)),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.1, 0.1)) * data.ee_pose.rotation,
    );
    Fixture {
        model,
        data,
        q,
        dq,
        target,
    }
}

fn sample<F: FnMut()>(name: &str, n: usize, mut f: F) {
    for _ in 0..n / 10 {
        f();
    }
    let mut t: Vec<u64> = Vec::with_capacity(n);
    for _ in 0..n {
        let s = Instant::now();
        f();
        t.push(s.elapsed().as_nanos() as u64);
    }
    t.sort_unstable();
    let p = |x: f64| t[((n as f64 * x) as usize).min(n - 1)] as f64 / 1000.0;
    println!(
        "{name:<34} median {:>7.2} us   p99 {:>7.2} us   max {:>8.2} us   (n = {n})",
        p(0.5),
        p(0.99),
        t[n - 1] as f64 / 1000.0
    );
}

/// A controller settled in `mode` (or transitioning from `from` when given, held in the
/// transition: its duration is longer than the run). Each call advances along a
/// precomputed 1 kHz joint trajectory (so warm starts see realistic tick-to-tick changes).
fn tick_closure(fx: &mut Fixture, mode: Mode, from: Option<Mode>) -> impl FnMut() + '_ {
    let mut c = Controller::new(&fx.model, ControllerConfig::default()).unwrap();
    c.reset(from.unwrap_or(mode));
    let traj: Vec<(Vector10, Vector10)> = (0..4096)
        .map(|k| {
            let t = k as f64 * 1e-3;
            let mut q = fx.q;
            let mut dq = fx.dq;
            for i in 0..10 {
                let w = 1.0 + 0.3 * i as f64;
                q[i] += 0.2 * (w * t).sin();
                dq[i] += 0.2 * w * (w * t).cos();
            }
            (q, dq)
        })
        .collect();
    let mut k = 0usize;
    let (model, data, target) = (&fx.model, &mut fx.data, fx.target);
    move || {
        let (q, dq) = traj[k & 4095];
        k += 1;
        let mut input = ControllerInput {
            dq,
            ..ControllerInput::new(q, target, mode)
        };
        input.transition_time = 1e9;
        let out = c.update(model, data, black_box(&input), 1e-3);
        black_box(out);
    }
}

fn percentiles() {
    let n = 20_000;
    let mut fx = fixture();
    println!("--- per-call timing (Instant around each call) ---");
    {
        let (model, data, q, dq) = (&fx.model, &mut fx.data, fx.q, fx.dq);
        sample("model update (FK, J, CRBA, RNEA)", n, || {
            model_update(model, data, black_box(&q), black_box(&dq))
        });
    }
    let j = fx.data.jacobian;
    let mr = fx.data.arm.mass_arm;
    let mv = Vector3::new(40.0, 40.0, 8.0);
    let p = ModeParams::table2(Mode::Mlm);
    let f = Vector6::new(10.0, -5.0, 3.0, 1.0, 0.5, -0.2);
    let tau0 = Vector10::repeat(0.01);
    let mut ws = WbcWorkspace::default();
    sample("wbc prepare (M_r^-1, Lambda)", n, || {
        ws.prepare(black_box(&j), &mv, &mr).unwrap()
    });
    sample("tau_task block, workspace (15)", n, || {
        black_box(ws.tau_task(&p.s_v_task, &p.s_r, black_box(&f)).unwrap());
    });
    sample("tau_null block, workspace (20)", n, || {
        black_box(
            ws.tau_null(&p.s_v_null, &p.s_r, &p.k_n, black_box(&tau0))
                .unwrap(),
        );
    });
    sample("tau_task general (9)", n, || {
        black_box(tau_task_general(
            black_box(&j),
            &mv,
            &mr,
            &p.s_v_task,
            &p.s_r,
            &f,
        ));
    });
    sample("tau_task block, standalone (15)", n, || {
        black_box(tau_task_block(
            black_box(&j),
            &mv,
            &mr,
            &p.s_v_task,
            &p.s_r,
            &f,
        ));
    });
    sample("P_W general (12)", n, || {
        black_box(weighted_projector_general(
            black_box(&j),
            &mv,
            &mr,
            &p.s_v_null,
            &p.s_r,
        ));
    });
    sample("P_W block, standalone (20)", n, || {
        black_box(weighted_projector_block(
            black_box(&j),
            &mv,
            &mr,
            &p.s_v_null,
            &p.s_r,
        ));
    });
    let lam = ws.lambda;
    let k = default_stiffness();
    let xi = Vector6::repeat(0.7);
    sample("damping (double diagonalization)", n, || {
        black_box(double_diagonalization(black_box(&lam), &k, &xi).unwrap());
    });
    // Warm start as on the tick path: Lambda drifts a little between calls.
    let mut v = double_diagonalization(&lam, &k, &xi).unwrap().v;
    let mut i = 0u32;
    sample("damping, warm-started", n, || {
        i = i.wrapping_add(1);
        let l = lam * (1.0 + 1e-4 * ((i % 64) as f64));
        let d = double_diagonalization_warm(black_box(&l), &k, &xi, Some(&v)).unwrap();
        v = d.v;
        black_box(d);
    });
    let gm = GeometricMeanDamping::new(&k, &xi).unwrap();
    sample("damping, geometric mean (cold)", n, || {
        black_box(gm.design(black_box(&lam), None).unwrap());
    });
    let mut v = gm.design(&lam, None).unwrap().v;
    let mut i = 0u32;
    sample("damping, geometric mean, warm", n, || {
        i = i.wrapping_add(1);
        let l = lam * (1.0 + 1e-4 * ((i % 64) as f64));
        let d = gm.design(black_box(&l), Some(&v)).unwrap();
        v = d.v;
        black_box(d);
    });
    let jt = fx.data.arm.jacobian_arm.fixed_rows::<3>(0).into_owned();
    sample("manipulability (closed form)", n, || {
        black_box(manipulability(black_box(&jt)));
    });
    let qr: Vector7 = fx.q.fixed_rows::<7>(3).into_owned();
    let model = &fx.model;
    sample("arm translational Jacobian", n, || {
        black_box(arm_translational_jacobian(model, black_box(&qr)));
    });
    let jr = ws.jr;
    let r = Vector3::new(0.6, 0.1, 0.8);
    sample("base manipulability gradient (33)", n, || {
        black_box(base_manipulability_gradient(
            &qr,
            &jr,
            &r,
            1e-4,
            1e-3,
            |q| arm_translational_jacobian(model, q),
        ));
    });
    sample("base manip. gradient (33), offset Jacobians", n, || {
        let angles = ArmAngles::new(black_box(&qr));
        black_box(base_manipulability_gradient_at_offsets(
            &jr,
            &r,
            1e-4,
            1e-3,
            |d| angles.translational_jacobian_at_offset(model, d),
        ));
    });
    let ja = fx.data.arm.jacobian_arm;
    sample("base manip. gradient (33), analytic", n, || {
        black_box(base_manipulability_gradient_analytic(
            black_box(&ja),
            &jr,
            &r,
            1e-3,
            0.0,
        ));
    });
    for m in Mode::ALL {
        let name = format!("full tick, {}", m.name());
        let mut t = tick_closure(&mut fx, m, None);
        sample(&name, n, &mut t);
    }
    let mut t = tick_closure(&mut fx, Mode::Manipulation, Some(Mode::Locomotion));
    sample("full tick, transition loco->manip", n, &mut t);
}

fn criterion_benches(c: &mut Criterion) {
    let mut fx = fixture();
    {
        let (model, data, q, dq) = (&fx.model, &mut fx.data, fx.q, fx.dq);
        c.bench_function("model_update", |b| {
            b.iter(|| model_update(model, data, black_box(&q), black_box(&dq)))
        });
    }
    let j = fx.data.jacobian;
    let mr = fx.data.arm.mass_arm;
    let mv = Vector3::new(40.0, 40.0, 8.0);
    let p = ModeParams::table2(Mode::Mlm);
    let f = Vector6::new(10.0, -5.0, 3.0, 1.0, 0.5, -0.2);
    let mut g = c.benchmark_group("wbc_forms");
    g.bench_function("tau_task_general_9", |b| {
        b.iter(|| tau_task_general(black_box(&j), &mv, &mr, &p.s_v_task, &p.s_r, &f))
    });
    g.bench_function("tau_task_block_15", |b| {
        b.iter(|| tau_task_block(black_box(&j), &mv, &mr, &p.s_v_task, &p.s_r, &f))
    });
    g.bench_function("projector_general_12", |b| {
        b.iter(|| weighted_projector_general(black_box(&j), &mv, &mr, &p.s_v_null, &p.s_r))
    });
    g.bench_function("projector_block_20", |b| {
        b.iter(|| weighted_projector_block(black_box(&j), &mv, &mr, &p.s_v_null, &p.s_r))
    });
    let mut ws = WbcWorkspace::default();
    let tau0 = Vector10::repeat(0.01);
    g.bench_function("workspace_prepare_task_null", |b| {
        b.iter(|| {
            ws.prepare(black_box(&j), &mv, &mr).unwrap();
            let t = ws.tau_task(&p.s_v_task, &p.s_r, &f).unwrap();
            let n = ws.tau_null(&p.s_v_null, &p.s_r, &p.k_n, &tau0).unwrap();
            t + n
        })
    });
    g.finish();
    let mut g = c.benchmark_group("tick");
    for m in Mode::ALL {
        let mut t = tick_closure(&mut fx, m, None);
        g.bench_function(m.name(), |b| b.iter(&mut t));
    }
    let mut t = tick_closure(&mut fx, Mode::Manipulation, Some(Mode::Locomotion));
    g.bench_function("transition_locomotion_manipulation", |b| b.iter(&mut t));
    g.finish();
}

/// `ticks MODE N` (MODE a mode's name or `transition`): N ticks of one mode and nothing
/// else, for an instruction-count profile (`valgrind --tool=callgrind`).
fn ticks_only(mode: &str, n: usize) {
    let mut fx = fixture();
    let (m, from) = match mode {
        "transition" => (Mode::Manipulation, Some(Mode::Locomotion)),
        s => (
            Mode::from_name(s).expect("a mode's name or 'transition'"),
            None,
        ),
    };
    let mut t = tick_closure(&mut fx, m, from);
    for _ in 0..n {
        t();
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "ticks") {
        let mode = args.get(i + 1).map(String::as_str).unwrap_or("mlm");
        let n = args
            .get(i + 2)
            .and_then(|s| s.parse().ok())
            .unwrap_or(10_000);
        ticks_only(mode, n);
        return;
    }
    let only_percentiles = std::env::args().any(|a| a == "percentiles");
    percentiles();
    if only_percentiles {
        return;
    }
    let mut c = Criterion::default()
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2))
        .configure_from_args();
    criterion_benches(&mut c);
    c.final_summary();
}
