//! The whole daemon in lockstep: the real Dynamixel driver talks to the
//! mock chain over a pty, the truth detector reads the mock arm's true
//! joints, and the stepped clock advances exactly one period per cycle.
//! Assertions are on simulated time and cycle counts only.

use std::time::Duration;

use ibvs_sim::TimeSource;
use ibvs_sim::servos::{GoalItem, GoalSource, hw_error};
use ibvsd::config::Config;
use ibvsd::control::sink::SharedVecSink;
use ibvsd::ctl::{self, Reply, Request};
use ibvsd::daemon::{Daemon, RunOptions};
use ibvsd::telemetry::{Mode, State, fault};

const DT_NS: u64 = 5_000_000;

fn lockstep(cfg: &Config) -> (Daemon, SharedVecSink) {
    let sink = SharedVecSink::new();
    let opts = RunOptions {
        sim: true,
        lockstep: true,
        ..RunOptions::default()
    };
    let d = Daemon::build(cfg, &opts, Some(Box::new(sink.clone()))).expect("daemon builds");
    (d, sink)
}

/// The embedded config with a convergence threshold below the paper's
/// final error: with the embedded 4 px (1 px at 320×180) the supervisor
/// rightly stops at ≈ 0.65 px, and the paper's run goes on for 1500 steps.
fn paper_config() -> Config {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.detector.kind = ibvsd::config::DetectorKind::Truth;
    cfg.ibvs.convergence_px = 0.2;
    cfg.ctl.enabled = false;
    cfg
}

/// Send `req` over the daemon's real operator socket from another thread
/// while this one steps the (lockstep) loop until the reply is back.
fn ask(d: &mut Daemon, req: Request) -> Reply {
    let socket = d.ctl_socket().expect("ctl socket open").to_path_buf();
    let client =
        std::thread::spawn(move || ctl::request(&socket, &req, Duration::from_secs(5)).unwrap());
    while !client.is_finished() {
        d.control.cycle();
    }
    client.join().unwrap()
}

fn run(d: &mut Daemon, cycles: usize) {
    for _ in 0..cycles {
        d.control.cycle();
    }
}

fn mode(s: &State) -> Mode {
    Mode::from_u8(s.mode)
}

#[test]
fn papers_experiment_converges_monotonically() {
    let cfg = paper_config();
    assert_eq!(cfg.ibvs.gain.value(0.0), 1.0);
    assert_eq!(cfg.control_loop.period(), Duration::from_millis(5));
    let (mut d, sink) = lockstep(&cfg);
    run(&mut d, 1500);
    let states = sink.states();
    assert_eq!(states.len(), 1500);
    for (i, s) in states.iter().enumerate() {
        assert_eq!(s.sequence, i as u64, "no gaps");
        assert_eq!(s.time_ns, i as u64 * DT_NS, "one period per cycle");
        assert_eq!(mode(s), Mode::Servoing, "cycle {i}");
        assert_eq!(s.features_valid, 1);
        assert_eq!(s.overruns, 0);
    }
    let e0 = states[0].error_norm;
    assert!((80.0..95.0).contains(&e0), "starts ≈ 88 px: {e0}");
    let last = states.last().unwrap().error_norm;
    assert!(last < 0.1, "final ‖e‖ = {last} px");
    // Monotone after the first 50 iterations. The goal-velocity register
    // has 0.024 rad/s steps (dithered, see control::safety::Dither), which
    // leaves a ripple of a few hundredths of a pixel per step; beyond it
    // the error must never grow, and no 50-cycle block's worst error may
    // exceed the previous block's. (Near the goal the dithered rate is one
    // register step every few dozen cycles, so the error is a staircase:
    // equal blocks are possible, rising ones are not.)
    for w in states[50..].windows(2) {
        let rise = w[1].error_norm - w[0].error_norm;
        assert!(
            rise < 0.05,
            "cycle {}: ‖e‖ rose by {rise} px",
            w[1].sequence
        );
    }
    let blocks: Vec<f64> = states[50..]
        .chunks(50)
        .map(|c| c.iter().map(|s| s.error_norm).fold(0.0, f64::max))
        .collect();
    for (i, w) in blocks.windows(2).enumerate() {
        assert!(w[1] <= w[0], "block {}: {} > {}", i + 1, w[1], w[0]);
    }
    assert!(blocks.last().unwrap() * 100.0 < blocks[0], "{blocks:?}");
    // Roughly e^(−λt): at t = 2.5 s within a factor 2 of e0·e^(−2.5).
    let e_mid = states[500].error_norm;
    let model = e0 * (-2.5f64).exp();
    assert!(
        e_mid > model / 2.0 && e_mid < model * 2.0,
        "{e_mid} vs {model}"
    );
    d.control.shutdown().unwrap();
    for s in d.servo_snapshots() {
        assert_eq!(s.goal_velocity, 0, "servo {} stopped", s.id);
        assert!(s.torque_enabled, "torque stays on");
    }
}

#[test]
fn feature_loss_holds_at_the_timeout_and_resumes() {
    let cfg = paper_config();
    let timeout = Duration::from_secs_f64(cfg.ibvs.feature_timeout_s);
    assert_eq!(timeout, Duration::from_millis(500));
    let (mut d, sink) = lockstep(&cfg);
    run(&mut d, 100);
    d.truth_faults().unwrap().set_blind(true);
    run(&mut d, 200);
    d.truth_faults().unwrap().set_blind(false);
    run(&mut d, 1700);
    let states = sink.states();
    // Last detection at cycle 99; features valid while age ≤ 0.5 s, i.e.
    // through cycle 199; holding from cycle 200, exactly one cycle after.
    for s in &states[100..200] {
        assert_eq!(
            mode(s),
            Mode::Servoing,
            "cycle {}: propagated features",
            s.sequence
        );
    }
    let hold_from = 200;
    for s in &states[hold_from..300] {
        assert_eq!(mode(s), Mode::Holding, "cycle {}", s.sequence);
        assert_eq!(s.features_valid, 0);
        assert_ne!(s.faults & fault::STALE_FEATURES, 0);
        assert_eq!(s.qdot_command, [0.0; 4]);
    }
    // On the wire: every velocity goal from the first holding cycle until
    // sight returns is zero, for every joint.
    let t_hold = Duration::from_nanos(hold_from as u64 * DT_NS);
    let t_back = Duration::from_nanos(300 * DT_NS);
    let log = d.chain().unwrap().goal_log();
    let held: Vec<_> = log
        .iter()
        .filter(|r| {
            r.item == GoalItem::Velocity
                && r.source == GoalSource::Wire
                && r.time >= t_hold
                && r.time < t_back
        })
        .collect();
    assert_eq!(
        held.len(),
        100 * 4,
        "one zero goal per joint per holding cycle"
    );
    assert!(held.iter().all(|r| r.value == 0 && r.applied), "{held:?}");
    // Sight returns at cycle 300: servoing again at once, and converging.
    assert_eq!(mode(&states[300]), Mode::Servoing);
    let last = states.last().unwrap();
    assert!(matches!(mode(last), Mode::Servoing | Mode::Converged));
    assert!(last.error_norm < 0.1, "final ‖e‖ = {}", last.error_norm);
}

#[test]
fn servo_hardware_error_is_a_fault_with_zero_velocity() {
    let mut cfg = paper_config();
    cfg.ctl.enabled = true;
    cfg.ctl.socket =
        std::env::temp_dir().join(format!("ibvsd-t-fault-{}.sock", std::process::id()));
    let (mut d, sink) = lockstep(&cfg);
    run(&mut d, 100);
    let moving = d.servo_snapshots().iter().any(|s| s.goal_velocity != 0);
    assert!(moving, "servoing before the fault");
    d.chain()
        .unwrap()
        .faults()
        .inject_hardware_error(12, hw_error::OVERLOAD);
    run(&mut d, 50);
    let states = sink.states();
    let s = &states[100];
    assert_eq!(mode(s), Mode::Fault, "fault on the next cycle");
    assert_ne!(s.faults & fault::SERVO_HARDWARE, 0);
    for s in &states[100..] {
        assert_eq!(mode(s), Mode::Fault);
        assert_eq!(s.qdot_command, [0.0; 4]);
    }
    for s in d.servo_snapshots() {
        if s.id != 12 {
            assert_eq!(s.goal_velocity, 0, "servo {} stopped", s.id);
            assert_eq!(s.present_velocity, 0, "servo {} at rest", s.id);
        }
    }
    // Start cannot clear a latched hardware error: restart fails, still fault.
    let r = ask(&mut d, Request::Start);
    assert!(!r.ok, "{r:?}");
    assert!(r.message.contains("12"), "names the servo: {}", r.message);
    d.control.cycle();
    assert_eq!(d.control.mode(), Mode::Fault);
}

#[test]
fn operator_commands_change_mode_and_goal() {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.detector.kind = ibvsd::config::DetectorKind::Truth;
    cfg.ctl.socket = std::env::temp_dir().join(format!("ibvsd-t-ops-{}.sock", std::process::id()));
    let (mut d, sink) = lockstep(&cfg);
    run(&mut d, 20);
    let r = ask(&mut d, Request::Status);
    assert!(r.ok);
    assert_eq!(r.status.as_ref().unwrap().mode, "servoing");

    // A goal corner outside the 1280×720 config image is refused, goal unchanged.
    let before = *d.control.goal();
    let r = ask(
        &mut d,
        Request::SetDesired {
            corners: [
                [100.0, 100.0],
                [2000.0, 100.0],
                [200.0, 200.0],
                [100.0, 200.0],
            ],
        },
    );
    assert!(!r.ok && r.message.contains("corner 2"), "{r:?}");
    assert_eq!(d.control.goal().s_star, before.s_star);
    // Goals the arm cannot sensibly servo to (issue 19): all corners on
    // one pixel, flipped vertically, crammed into the image's corner.
    for (corners, why) in [
        ([[1.0, 1.0]; 4], "convex"),
        (
            [
                [400.0, 500.0],
                [800.0, 500.0],
                [800.0, 200.0],
                [400.0, 200.0],
            ],
            "convex",
        ),
        (
            [[0.0, 0.0], [30.0, 0.0], [30.0, 20.0], [0.0, 20.0]],
            "shorter than",
        ),
    ] {
        let r = ask(&mut d, Request::SetDesired { corners });
        assert!(!r.ok && r.message.contains(why), "{corners:?}: {r:?}");
        assert_eq!(d.control.goal().s_star, before.s_star);
    }

    // Hold: idle, zero velocity.
    assert!(ask(&mut d, Request::Hold).ok);
    d.control.cycle();
    assert_eq!(d.control.mode(), Mode::Idle);
    assert_eq!(d.control.last_state().qdot_command, [0.0; 4]);
    for s in d.servo_snapshots() {
        assert_eq!(s.goal_velocity, 0);
    }
    // Teach the current view, start: already at the goal, so it converges
    // after the dwell without moving.
    assert!(ask(&mut d, Request::Teach).ok);
    assert!(ask(&mut d, Request::Start).ok);
    run(&mut d, 110);
    assert_eq!(d.control.mode(), Mode::Converged);
    // SetDesired in config pixels (×1/4 to the 320×180 detector).
    let c = [
        [400.0, 200.0],
        [800.0, 200.0],
        [800.0, 500.0],
        [400.0, 500.0],
    ];
    assert!(ask(&mut d, Request::SetDesired { corners: c }).ok);
    assert_eq!(d.control.goal().s_star[2], 200.0);
    assert_eq!(d.control.goal().s_star[5], 125.0);
    // Far from the new goal: back to servoing.
    d.control.cycle();
    assert_eq!(d.control.mode(), Mode::Servoing);
    let states = sink.states();
    for w in states.windows(2) {
        assert_eq!(w[1].sequence, w[0].sequence + 1);
    }
}

#[test]
fn slower_vision_is_propagated_between_rendered_frames() {
    // Real rendered frames every 5th cycle (40 Hz); between them the loop
    // propagates the corners with ṡ = L·V over their age.
    let mut cfg = paper_config();
    cfg.sim.render_every = 5;
    let sink = SharedVecSink::new();
    let opts = RunOptions {
        sim: true,
        lockstep: true,
        render: true,
        ..RunOptions::default()
    };
    let mut d = Daemon::build(&cfg, &opts, Some(Box::new(sink.clone()))).unwrap();
    run(&mut d, 100);
    let states = sink.states();
    for (i, s) in states.iter().enumerate() {
        let age_ms = (i % 5) as f64 * 5.0;
        assert!(
            (s.feature_age * 1e3 - age_ms).abs() < 1e-6,
            "cycle {i}: {}",
            s.feature_age
        );
        assert_eq!(mode(s), Mode::Servoing);
    }
    let (e0, e1) = (states[0].error_norm, states[99].error_norm);
    // 0.5 s at λ = 1: e^(−0.5) ≈ 0.61.
    assert!(e1 < 0.7 * e0 && e1 > 0.5 * e0, "{e0} → {e1}");
    // Propagation moves the corners between frames (not a staircase).
    assert_ne!(states[11].corners, states[10].corners);
}

#[test]
fn camera_never_goes_below_the_minimum_height() {
    let mut cfg = paper_config();
    let arm = cfg.arm().unwrap();
    let z = |q: &[f64; 4]| arm.camera_pose(q).translation.vector.z;
    let q_star = [0.0, 0.0, -0.4, 1.6];
    let (z0, z_star) = (z(&cfg.sim.q0), z(&q_star));
    assert!(
        z_star < z0,
        "the paper's servo lowers the camera: {z0} → {z_star}"
    );
    let floor = 0.5 * (z0 + z_star);
    cfg.safety.min_camera_height_m = floor;
    let (mut d, sink) = lockstep(&cfg);
    run(&mut d, 600);
    let states = sink.states();
    let lowest = states.iter().map(|s| z(&s.q)).fold(f64::INFINITY, f64::min);
    // Measured q is quantised to encoder ticks (1.5 mrad): allow 1 mm.
    assert!(
        lowest > floor - 1e-3,
        "camera at {lowest} m, floor {floor} m"
    );
    assert!(states.iter().any(|s| s.faults & fault::MIN_HEIGHT != 0));
    assert!(states.iter().all(|s| mode(s) != Mode::Fault));
}

#[test]
fn a_killed_daemon_is_stopped_by_the_bus_watchdog() {
    let cfg = paper_config();
    assert_eq!(cfg.servo.bus_watchdog_ms, 100);
    let (mut d, _sink) = lockstep(&cfg);
    run(&mut d, 50);
    let arm = d.chain().unwrap().arm();
    let clock = d.clock().clone();
    let t_kill = clock.now();
    // "kill -9": no stop, no Drop (whose best-effort zero would hide this).
    std::mem::forget(d);
    let at = |dt_ms: u64| {
        clock.sleep_until(t_kill + Duration::from_millis(dt_ms));
        arm.joint_angles()
    };
    let (a0, a50) = (at(0), at(50));
    assert_ne!(a0, a50, "still moving 50 ms after the last packet");
    let (a200, a1200) = (at(200), at(1200));
    assert_eq!(a200, a1200, "stopped by the watchdog (100 ms)");
}
