//! A control cycle must not touch the heap on the control thread (between
//! vision frames, with the bus, mailbox, tracker, controller, safety filter,
//! operator queue and telemetry queue all in play). A counting allocator
//! that counts only while this thread has switched it on proves it; the
//! mock servo chain's own thread is not counted.

#[path = "common/alloc.rs"]
mod counting;

use counting::allocations_here;
use ibvsd::config::Config;
use ibvsd::daemon::{Daemon, RunOptions};
use ibvsd::telemetry::Mode;

#[test]
fn servoing_cycles_do_not_allocate() {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.detector.kind = ibvsd::config::DetectorKind::Truth;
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
    // systemd's notify socket, faked: the loop's WATCHDOG=1 sends are in
    // the counted cycles (a 4 µs watchdog: a ping due every cycle; the
    // queue fills after a few and the rest are dropped, not waited for).
    let notify_path =
        std::env::temp_dir().join(format!("ibvsd-alloc-{}.notify", std::process::id()));
    let _ = std::fs::remove_file(&notify_path);
    let notify_rx = std::os::unix::net::UnixDatagram::bind(&notify_path).unwrap();
    notify_rx.set_nonblocking(true).unwrap();
    d.control
        .set_notifier(Some(ibvsd::sdnotify::LoopNotifier::new(
            ibvsd::sdnotify::Notifier::connect(&notify_path).unwrap(),
            Some(std::time::Duration::from_micros(4)),
        )));
    d.control.reserve_stats(1000);
    for _ in 0..5 {
        d.control.cycle(); // warm-up: first frame, lazily sized buffers
    }
    let mut buf = [0u8; 256];
    while notify_rx.recv(&mut buf).is_ok() {} // the warm-up's messages
    let (n, ()) = allocations_here(|| {
        for _ in 0..80 {
            d.control.cycle();
        }
    });
    assert_eq!(d.control.mode(), Mode::Servoing);
    assert!(
        d.control
            .last_state()
            .qdot_command
            .iter()
            .any(|v| *v != 0.0)
    );
    assert_eq!(n, 0, "allocations in 80 control cycles");
    let mut pings = 0;
    while let Ok(k) = notify_rx.recv(&mut buf) {
        pings += usize::from(&buf[..k] == b"WATCHDOG=1");
    }
    assert!(
        pings > 0,
        "the loop never pinged the watchdog in the counted cycles"
    );
    // The counter itself works.
    let (n, _) = allocations_here(|| std::hint::black_box(vec![0u8; 16]));
    assert_eq!(n, 1);
}
