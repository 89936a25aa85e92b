//! `ibvsd run --dry-run` on the simulator in lockstep: the loop reads the
//! mock chain over the pty, runs the law and publishes every State with
//! its commanded rates, and the mock's goal record (`MockChain::goal_log`)
//! shows that no goal velocity — indeed no goal and no start-up write —
//! ever reached a servo. The same run without `--dry-run` does write them
//! (so the check can fail).

use ibvs_sim::servos::GoalItem;
use ibvsd::config::Config;
use ibvsd::control::sink::SharedVecSink;
use ibvsd::daemon::{Daemon, RunOptions};
use ibvsd::telemetry::Mode;

fn run(dry_run: bool, cycles: usize) -> (Daemon, SharedVecSink) {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.detector.kind = ibvsd::config::DetectorKind::Truth;
    cfg.ctl.enabled = false;
    cfg.telemetry.enabled = false;
    let sink = SharedVecSink::new();
    let opts = RunOptions {
        sim: true,
        lockstep: true,
        dry_run,
        ..RunOptions::default()
    };
    let mut d = Daemon::build(&cfg, &opts, Some(Box::new(sink.clone()))).expect("daemon builds");
    for _ in 0..cycles {
        d.control.cycle();
    }
    d.control.shutdown().unwrap();
    (d, sink)
}

#[test]
fn dry_run_publishes_commands_but_writes_no_goal_velocity() {
    let (d, sink) = run(true, 200);
    let states = sink.states();
    assert_eq!(states.len(), 200, "one State per cycle");
    assert!(
        states
            .iter()
            .any(|s| Mode::from_u8(s.mode) == Mode::Servoing)
    );
    let moving = states
        .iter()
        .filter(|s| s.qdot_command.iter().any(|v| v.abs() > 1e-3))
        .count();
    assert!(
        moving > 150,
        "the law ran and its rates were published ({moving} cycles)"
    );
    let chain = d.chain().unwrap();
    let log = chain.goal_log();
    let velocity = log.iter().filter(|g| g.item == GoalItem::Velocity).count();
    assert_eq!(velocity, 0, "goal velocity records in a dry run: {log:?}");
    assert!(log.is_empty(), "no goal of any kind: {log:?}");
    for id in [11, 12, 13, 14] {
        let s = chain.servo_snapshot(id).unwrap();
        // Factory state: nothing was written (not even torque or mode).
        assert!(
            !s.torque_enabled && s.operating_mode == 3,
            "servo {id}: {s:?}"
        );
    }
    // The arm did not move: the commanded rates stayed on paper.
    let q0 = states[0].q;
    assert!(states.iter().all(|s| s.q == q0));
}

#[test]
fn without_dry_run_the_same_run_writes_goal_velocities() {
    let (d, _) = run(false, 50);
    let log = d.chain().unwrap().goal_log();
    let n = log
        .iter()
        .filter(|g| g.item == GoalItem::Velocity && g.applied)
        .count();
    assert!(n >= 4 * 50, "{n} goal velocities");
}
