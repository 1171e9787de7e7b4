//! Kinematics and dynamics per call: FK, Jacobian, CRBA, RNEA (Coriolis and
//! gravity) and the whole `update`. Run: `cargo bench -p controller --bench kin_dyn`.
//! Criterion prints the median estimate ("time: [low median high]"); after the
//! criterion groups, a plain loop prints median and p99 of per-call times of `update`.

use std::hint::black_box;
use std::time::Instant;

use controller::dynamics::{crba, rnea_coriolis, rnea_gravity};
use controller::kinematics::{
    arm_translational_jacobian, compute_jacobian, forward_kinematics, update, Data,
};
use controller::model::Model;
use criterion::{criterion_group, Criterion};
use nalgebra::SVector;

fn sample() -> (SVector<f64, 10>, SVector<f64, 10>) {
    let q = SVector::<f64, 10>::from_column_slice(&[
        0.3, -0.2, 0.4, 0.1, -0.5, 0.2, -1.8, 0.3, 1.6, 0.7,
    ]);
    let dq = SVector::<f64, 10>::from_column_slice(&[
        0.1, 0.05, -0.2, 0.4, -0.3, 0.2, 0.5, -0.6, 0.3, 0.8,
    ]);
    (q, dq)
}

fn benches(c: &mut Criterion) {
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let (q, dq) = sample();
    update(&model, &mut data, &q, &dq);
    let mut g = c.benchmark_group("kin_dyn");
    g.bench_function("forward_kinematics", |b| {
        b.iter(|| forward_kinematics(&model, &mut data, black_box(&q)))
    });
    g.bench_function("compute_jacobian", |b| {
        b.iter(|| compute_jacobian(&model, black_box(&mut data)))
    });
    g.bench_function("crba", |b| b.iter(|| crba(&model, black_box(&mut data))));
    g.bench_function("rnea_coriolis", |b| {
        b.iter(|| rnea_coriolis(&model, &mut data, black_box(&dq)))
    });
    g.bench_function("rnea_gravity", |b| {
        b.iter(|| rnea_gravity(&model, black_box(&mut data)))
    });
    let qr = SVector::<f64, 7>::from_column_slice(&q.as_slice()[3..]);
    g.bench_function("arm_translational_jacobian", |b| {
        b.iter(|| arm_translational_jacobian(&model, black_box(&qr)))
    });
    g.bench_function("update", |b| {
        b.iter(|| update(&model, &mut data, black_box(&q), black_box(&dq)))
    });
    g.finish();
}

/// Median and p99 per call of `update`, timing batches of 100 calls (Instant's resolution is ~20-30 ns).
fn percentiles() {
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let (mut q, dq) = sample();
    let batch = 100;
    let mut t = Vec::with_capacity(5000);
    for k in 0..5000 {
        q[3] = 0.1 + 1e-4 * (k % 100) as f64;
        let s = Instant::now();
        for _ in 0..batch {
            update(&model, &mut data, black_box(&q), black_box(&dq));
        }
        t.push(s.elapsed().as_nanos() as f64 / batch as f64);
    }
    t.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let pct = |p: f64| t[((t.len() - 1) as f64 * p) as usize];
    println!(
        "update (per call, batches of {batch}): median {:.0} ns, p99 {:.0} ns, max {:.0} ns",
        pct(0.5),
        pct(0.99),
        pct(1.0)
    );
}

criterion_group!(kin_dyn, benches);

fn main() {
    kin_dyn();
    Criterion::default().configure_from_args().final_summary();
    percentiles();
}
