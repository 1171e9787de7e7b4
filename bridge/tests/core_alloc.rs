//! `Core::tick` allocates nothing: a counting global allocator over 10 000
//! ticks against the sim's world (door mission, base every 10th tick, live
//! commands, a stop and a resume on the way).
#![allow(clippy::manual_is_multiple_of)] // is_multiple_of needs Rust 1.87; the MSRV is 1.80
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use moca_config::Mode;
use moca_core::command::LiveCommand;
mod core_common;

use moca_tools::demo::arm_state;
use sim::world::ArmCommand;

struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        System.realloc(p, l, n)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn ten_thousand_ticks_allocate_nothing() {
    let (mut core, mut world, mut input) = core_common::door_core();
    let mut wheels = [0.0; 4];
    let mut ticks_run = 0u64;
    let mut active = 0u64;
    let mut stopped = 0u64;
    for k in 0..10_000u64 {
        // The test's own bookkeeping happens outside the counted window.
        input.arm = Some(arm_state(&world, (k * 1000) as i64, (k * 1000) as i64));
        input.base.wheel_velocities = (k % 10 == 0).then(|| world.wheel_velocities());
        input.commands.clear();
        if k == 9_000 {
            let _ = input.commands.push(LiveCommand::Mode {
                mode: Mode::Clm,
                transition_s: 0.5,
            });
        }
        input.stop = (k == 9_500).then_some("test");
        input.resume = (k == 9_600).then_some(moca_core::safety::ACK_ALL);
        COUNTING.store(true, Ordering::SeqCst);
        let out = core.tick(&input, k * 1000);
        COUNTING.store(false, Ordering::SeqCst);
        ticks_run += 1;
        if out.arm_active {
            active += 1;
        }
        if out.quick_stop {
            stopped += 1;
        }
        if out.base_due {
            wheels = out.wheel_targets;
        }
        world
            .step(&ArmCommand { tau: out.tau }, &wheels, 1e-3)
            .expect("step");
    }
    assert_eq!(ticks_run, 10_000);
    // The stop really stopped the robot for the 100 ticks until the resume, and the arm got a
    // command on every status throughout (the stop is commanded, never silence).
    assert_eq!(stopped, 100, "active {active}");
    assert_eq!(active, 10_000);
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst),
        0,
        "allocations in Core::tick"
    );
}
