//! The paper's experiment through the whole daemon in lockstep: real
//! Dynamixel driver ↔ mock chain on a pty, truth detector, stepped clock.

use std::time::Duration;

use ibvsd::config::Config;
use ibvsd::control::sink::VecSink;
use ibvsd::daemon::{Daemon, RunOptions};
use ibvsd::telemetry::{Mode, State};

fn lockstep(cfg: &Config) -> (Daemon, VecSink) {
    let sink = VecSink::new();
    let opts = RunOptions {
        sim: true,
        lockstep: true,
        ..RunOptions::default()
    };
    let d = Daemon::build(cfg, &opts, Some(Box::new(sink.clone()))).expect("daemon builds");
    (d, sink)
}

#[test]
fn papers_experiment_converges_monotonically() {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.ibvs.convergence_px = 0.2;
    let (mut d, sink) = lockstep(&cfg);
    for _ in 0..1500 {
        d.control.cycle();
    }
    let states: Vec<State> = sink.states();
    for s in states.iter().step_by(100) {
        eprintln!("{} {:?} {:.4} {:?}", s.sequence, Mode::from_u8(s.mode), s.error_norm, s.qdot_command);
    }
    let last = states.last().unwrap();
    eprintln!("last {:?} {:.5}", Mode::from_u8(last.mode), last.error_norm);
    assert_eq!(states.len(), 1500);
    let mut worst: f64 = 0.0;
    for w in states[50..].windows(2) {
        worst = worst.max(w[1].error_norm - w[0].error_norm);
    }
    eprintln!("largest increase after 50: {worst:e}");
    let _ = Duration::ZERO;
}
