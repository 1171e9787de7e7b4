//! No allocation on the control path: a counting global allocator shows zero allocations
//! (and reallocations) over 10 000 `Controller::update` ticks after warm-up, through mode
//! transitions, refused inputs and changing states.
use controller::controller::{Controller, ControllerConfig, ControllerInput, Status};
use controller::kinematics::{update as model_update, Data};
use controller::model::Model;
use controller::modes::Mode;
use controller::wbc::Vector10;
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn counting() -> bool {
    COUNTING.try_with(|c| c.get()).unwrap_or(false)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if counting() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        if counting() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        System.alloc_zeroed(l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if counting() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        System.realloc(p, l, n)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn ten_thousand_ticks_allocate_nothing() {
    let model = Model::moca_default();
    let mut data = Data::new(&model);
    let mut c = Controller::new(&model, ControllerConfig::default()).unwrap();
    let q0 =
        Vector10::from_column_slice(&[0.0, 0.0, 0.1, 0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]);
    model_update(&model, &mut data, &q0, &Vector10::zeros());
    let target = Isometry3::from_parts(
        Translation3::from(data.ee_pose.translation.vector + Vector3::new(0.1, 0.05, -0.05)),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.1, 0.2)) * data.ee_pose.rotation,
    );
    let modes = [Mode::Locomotion, Mode::Manipulation, Mode::Mlm, Mode::Clm];
    let run = |c: &mut Controller, data: &mut Data, k: usize| {
        let mut q = q0;
        let t = k as f64 * 1e-3;
        for i in 3..10 {
            q[i] += 0.2 * (t + i as f64).sin();
        }
        q[0] += 0.1 * t;
        let mut input = ControllerInput::new(q, target, modes[(k / 1500) % 4]);
        input.transition_time = 0.5;
        input.dq[4] = 0.1 * t.cos();
        if k % 997 == 3 {
            input.q[1] = f64::NAN;
        }
        c.update(&model, data, &input, 1e-3)
    };
    for k in 0..100 {
        run(&mut c, &mut data, k);
    }
    let mut ok = 0;
    let mut transitions = 0;
    COUNTING.with(|f| f.set(true));
    for k in 100..10_100 {
        let out = run(&mut c, &mut data, k);
        if out.status == Status::Ok {
            ok += 1;
        }
        if out.telemetry.mode_from != out.telemetry.mode_to {
            transitions += 1;
        }
    }
    COUNTING.with(|f| f.set(false));
    let n = ALLOCS.load(Ordering::Relaxed);
    println!("allocations over 10000 ticks: {n} ({ok} ok, {transitions} in transition)");
    assert!(ok > 9900 && transitions > 1000);
    assert_eq!(n, 0, "Controller::update allocated {n} times");
    // The counter works: an allocation on this thread is counted.
    COUNTING.with(|f| f.set(true));
    let v: Vec<u8> = Vec::with_capacity(16);
    COUNTING.with(|f| f.set(false));
    drop(v);
    assert_eq!(ALLOCS.load(Ordering::Relaxed), 1);
}
