//! `World::step` allocates nothing: a counting global allocator watches a
//! thousand steps of the door scenario, free and with the handle grasped.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use controller::model::Model;
use sim::scenario::Scenario;
use sim::world::{ArmCommand, World};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only this test's thread counts (the test harness allocates on its own threads).
    static WATCHED: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if WATCHED.with(|w| w.get()) {
            ALLOCS.fetch_add(1, Ordering::SeqCst);
        }
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn step_does_not_allocate() {
    let mut sc = Scenario::door();
    let w0 = World::new(Model::moca_default(), &sc.world()).unwrap();
    let p = w0.ground_truth().ee_pose.translation.vector;
    let h = w0.door().handle_position();
    sc.door.hinge[0] += p[0] - h[0];
    sc.door.hinge[1] += p[1] - h[1];
    sc.door.handle_height = p[2];
    sc.arm.substeps = 2;
    let mut w = World::new(Model::moca_default(), &sc.world()).unwrap();
    let cmd = ArmCommand { tau: [0.2; 7] };
    WATCHED.with(|w| w.set(true));
    let before = ALLOCS.load(Ordering::SeqCst);
    w.grasp().unwrap();
    for _ in 0..500 {
        w.step(&cmd, &[0.0; 4], 1e-3).unwrap();
        w.step_missed(&[0.0; 4], 1e-3).unwrap();
    }
    w.release().unwrap();
    for _ in 0..500 {
        w.step(&cmd, &[2.0, 1.0, 2.0, 1.0], 1e-3).unwrap();
        std::hint::black_box(w.arm_status());
        std::hint::black_box(w.ground_truth());
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    assert_eq!(after - before, 0, "allocations during stepping");
    // The counter is live: an allocation shows.
    let v = std::hint::black_box(vec![1u8; 16]);
    assert!(ALLOCS.load(Ordering::SeqCst) > after && v.len() == 16);
}
