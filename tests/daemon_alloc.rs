//! A control cycle must not touch the heap on the control thread (between
//! vision frames, with the bus, mailbox, tracker, controller, safety filter,
//! operator queue and telemetry queue all in play). A counting allocator
//! that counts only while this thread has switched it on proves it; the
//! mock servo chain's own thread is not counted.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use ibvsd::config::Config;
use ibvsd::daemon::{Daemon, RunOptions};
use ibvsd::telemetry::Mode;

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCS.with(|a| a.set(a.get() + 1));
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn servoing_cycles_do_not_allocate() {
    let mut cfg = Config::embedded_sim().unwrap();
    // Vision only on cycle 0 (in real time it is another thread); the loop
    // then servoes on propagated features until the 0.5 s timeout.
    cfg.sim.render_every = 100_000;
    cfg.ctl.socket = std::env::temp_dir().join(format!("ibvsd-alloc-{}.sock", std::process::id()));
    let opts = RunOptions {
        sim: true,
        lockstep: true,
        ..RunOptions::default()
    };
    let mut d = Daemon::build(&cfg, &opts, None).unwrap();
    d.control.reserve_stats(1000);
    for _ in 0..5 {
        d.control.cycle(); // warm-up: first frame, lazily sized buffers
    }
    COUNTING.with(|c| c.set(true));
    for _ in 0..80 {
        d.control.cycle();
    }
    COUNTING.with(|c| c.set(false));
    assert_eq!(d.control.mode(), Mode::Servoing);
    assert!(
        d.control
            .last_state()
            .qdot_command
            .iter()
            .any(|v| *v != 0.0)
    );
    assert_eq!(
        ALLOCS.with(Cell::get),
        0,
        "allocations in 80 control cycles"
    );
    // The counter itself works.
    COUNTING.with(|c| c.set(true));
    std::hint::black_box(vec![0u8; 16]);
    COUNTING.with(|c| c.set(false));
    assert_eq!(ALLOCS.with(Cell::get), 1);
}
