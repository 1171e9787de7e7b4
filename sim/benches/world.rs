//! Time of one `World::step` (1 ms of sim time) in the door scenario, with the
//! handle grasped (the most expensive case: coupling terms active) and free.
//! The door mission needs 50x real time including the controller, so a step
//! must stay well under 20 us.
//!
//! Each sample steps fresh copies of the world in runs of [`RUN`] steps (the copy is not
//! timed) and checks that the arm is still under torque at the end of every run: the
//! constant test torque drives the arm into a joint stop within seconds, and a world in
//! kReflex holds its arm without integrating it, which is not the step to measure (before
//! this, the bench ran millions of steps on one world and measured mostly that held arm).

use std::time::{Duration, Instant};

use controller::model::Model;
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use sim::scenario::Scenario;
use sim::world::arm::RobotMode;
use sim::world::{ArmCommand, World};

/// Steps per fresh world (1 s of sim time).
const RUN: u64 = 1000;

/// `iters` steps of copies of `w0` under `cmd` and `wheels`, timed without the copies.
fn timed_steps(w0: &World, cmd: &ArmCommand, wheels: &[f64; 4], iters: u64) -> Duration {
    let mut total = Duration::ZERO;
    let mut done = 0;
    while done < iters {
        let mut w = w0.clone();
        let n = (iters - done).min(RUN);
        let t = Instant::now();
        for _ in 0..n {
            w.step(black_box(cmd), black_box(wheels), 1e-3).unwrap();
        }
        total += t.elapsed();
        assert_eq!(
            w.arm().mode(),
            RobotMode::Move,
            "the arm left torque control"
        );
        done += n;
    }
    total
}

fn bench_step(c: &mut Criterion) {
    let mut sc = Scenario::door();
    // Put the handle at the TCP so that the grasp succeeds.
    let model = Model::moca_default();
    let w0 = World::new(model.clone(), &sc.world()).expect("door scenario");
    let p = w0.ground_truth().ee_pose.translation.vector;
    let h = w0.door().handle_position();
    sc.door.hinge[0] += p[0] - h[0];
    sc.door.hinge[1] += p[1] - h[1];
    sc.door.handle_height = p[2];

    let free = World::new(model.clone(), &sc.world()).expect("door scenario");
    let cmd = ArmCommand {
        tau: [0.1, -0.1, 0.1, -0.1, 0.05, -0.05, 0.05],
    };
    let wheels = [1.0, 1.0, 1.0, 1.0];
    c.bench_function("world_step_free", |b| {
        b.iter_custom(|iters| timed_steps(&free, &cmd, &wheels, iters))
    });

    let mut held = World::new(model, &sc.world()).expect("door scenario");
    held.grasp().expect("handle at the TCP");
    c.bench_function("world_step_grasped", |b| {
        b.iter_custom(|iters| timed_steps(&held, &cmd, &[0.0; 4], iters))
    });
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
