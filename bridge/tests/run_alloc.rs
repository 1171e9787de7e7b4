//! `RunLoop::step` allocates nothing after start-up: a counting global allocator counts this
//! thread's allocations (not the fakes' own, see `run_common::IN_FAKE`) over 20 000 ticks of
//! the door mission against the fakes (drives on the in-memory bus, base every 10th tick,
//! events, telemetry into the SPSC queue), including a MOCA_STOP, a resume, and the
//! controlled stop at the end.

mod run_common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use moca_runtime::run::RunOptions;
use run_common::*;

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn counted() -> bool {
    // try_with: the thread-locals may be gone while a thread exits.
    COUNTING.try_with(|c| c.get()).unwrap_or(false)
        && !IN_FAKE.try_with(|c| c.get()).unwrap_or(true)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if counted() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        System.alloc(l)
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        System.dealloc(p, l)
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if counted() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        System.realloc(p, l, n)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn twenty_thousand_ticks_allocate_nothing() {
    let (mut lp, mut ev, mut tel) = make_loop(true, RunOptions::default());
    until_running(&mut lp, &mut tel);
    lp.arm_mut().record = false;
    lp.base_mut().unwrap().0.record = false;
    // Warm up (first phase start, first events).
    for _ in 0..200 {
        lp.step();
    }
    while tel.pop().is_some() {}
    let _ = events(&mut ev);
    let sent0 = lp.arm().commands_sent;
    COUNTING.with(|c| c.set(true));
    let mut exit = None;
    for i in 0..20_000u32 {
        match i {
            8_000 => lp.arm_mut().pending.stop = true,
            9_000 => lp.arm_mut().pending.resume = Some(moca_core::safety::ACK_ALL),
            19_000 => lp.request_stop("SIGTERM"),
            _ => {}
        }
        if let Some(e) = lp.step() {
            exit = Some(e);
            break;
        }
        // The consumers run on other threads in `moca run`; here they run uncounted.
        if i % 100 == 0 {
            COUNTING.with(|c| c.set(false));
            while tel.pop().is_some() {}
            let _ = events(&mut ev);
            COUNTING.with(|c| c.set(true));
        }
    }
    COUNTING.with(|c| c.set(false));
    let n = ALLOCS.load(Ordering::Relaxed);
    let sent = lp.arm().commands_sent - sent0;
    assert!(sent > 15_000, "only {sent} commands: the loop did not run");
    assert!(exit.is_some(), "the controlled stop did not finish");
    assert_eq!(n, 0, "{n} allocations in {sent} commanded ticks");
}
