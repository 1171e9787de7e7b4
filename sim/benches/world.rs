//! Time of one `World::step` (1 ms of sim time) in the door scenario, with the
//! handle grasped (the most expensive case: coupling terms active) and free.
//! The door mission needs 50x real time including the controller, so a step
//! must stay well under 20 us.

use controller::model::Model;
use criterion::{black_box, criterion_group, criterion_main, Criterion};
use sim::scenario::Scenario;
use sim::world::{ArmCommand, World};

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

    let mut free = World::new(model.clone(), &sc.world()).expect("door scenario");
    let cmd = ArmCommand {
        tau: [0.1, -0.1, 0.1, -0.1, 0.05, -0.05, 0.05],
    };
    let wheels = [1.0, 1.0, 1.0, 1.0];
    c.bench_function("world_step_free", |b| {
        b.iter(|| {
            free.step(black_box(&cmd), black_box(&wheels), 1e-3)
                .unwrap()
        })
    });

    let mut held = World::new(model, &sc.world()).expect("door scenario");
    held.grasp().expect("handle at the TCP");
    c.bench_function("world_step_grasped", |b| {
        b.iter(|| {
            held.step(black_box(&cmd), black_box(&[0.0; 4]), 1e-3)
                .unwrap()
        })
    });
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
