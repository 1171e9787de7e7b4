//! `update` and the allocation-free helpers do not touch the heap: a counting
//! global allocator sees zero allocations over 10 000 calls after warm-up.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use controller::dynamics::potential_energy;
use controller::kinematics::{arm_translational_jacobian, tcp_pose_arm, update, Data};
use controller::model::Model;
use nalgebra::SVector;

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Count only on the test's own thread (the test harness's threads allocate on their own).
    static ON: Cell<bool> = const { Cell::new(false) };
}

fn count() {
    if ON.with(|c| c.get()) {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        System.realloc(p, l, n)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn update_does_not_allocate() {
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let mut q = SVector::<f64, 10>::zeros();
    let dq = SVector::<f64, 10>::repeat(0.3);
    update(&model, &mut data, &q, &dq);
    ON.with(|c| c.set(true));
    let before = ALLOCS.load(Ordering::SeqCst);
    let mut acc = 0.0;
    for k in 0..10_000 {
        q[4] = -1.0 + 2e-4 * k as f64;
        q[2] = 1e-3 * k as f64;
        update(&model, &mut data, &q, &dq);
        if k % 10 == 0 {
            let qr = SVector::<f64, 7>::from_column_slice(&q.as_slice()[3..]);
            acc += arm_translational_jacobian(&model, &qr)[(0, 0)];
            acc += tcp_pose_arm(&model, &qr).translation.x;
            acc += potential_energy(&model, &q);
        }
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    ON.with(|c| c.set(false));
    assert!(acc.is_finite() && data.arm.mass_arm[(0, 0)] > 0.0);
    assert_eq!(after - before, 0, "allocations during 10 000 ticks");
}
