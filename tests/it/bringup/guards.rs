//! First-run safety guards (`[safety]` speed_scale, table plane + minimum
//! camera height, workspace box, camera twist and acceleration caps) in
//! lockstep: the whole daemon on the mock chain for the position and speed
//! guards (each compared with the same run unguarded, so the guard is
//! shown to engage), and the guard function in a stepped kinematic loop
//! for the acceleration cap (the daemon's goal quantiser adds ±½ register
//! unit per cycle, which would swamp an acceleration measured on the wire).

use ibvsd::config::Config;
use ibvsd::control::safety::{self, GuardState, Guards};
use ibvsd::control::sink::SharedVecSink;
use ibvsd::daemon::{Daemon, RunOptions};
use ibvsd::kinematics::{Arm, JointLimits};
use ibvsd::telemetry::{State, fault};

fn base() -> Config {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.detector.kind = ibvsd::config::DetectorKind::Truth;
    cfg.ctl.enabled = false;
    cfg.telemetry.enabled = false;
    cfg
}

fn run(cfg: &Config, cycles: usize) -> Vec<State> {
    cfg.validate("test").unwrap();
    let sink = SharedVecSink::new();
    let opts = RunOptions {
        sim: true,
        lockstep: true,
        ..RunOptions::default()
    };
    let mut d = Daemon::build(cfg, &opts, Some(Box::new(sink.clone()))).unwrap();
    for _ in 0..cycles {
        d.control.cycle();
    }
    sink.states()
}

fn camera_positions(cfg: &Config, states: &[State]) -> Vec<[f64; 3]> {
    let arm = cfg.arm().unwrap();
    states
        .iter()
        .map(|s| {
            let p = arm.camera_pose(&s.q).translation.vector;
            [p.x, p.y, p.z]
        })
        .collect()
}

/// One goal register unit, rad/s (the quantiser may round up by half).
const UNIT: f64 = 0.02398;

#[test]
fn speed_scale_scales_every_joint_cap() {
    let mut cfg = base();
    cfg.safety.max_joint_speed = [0.2; 4];
    let free = run(&cfg, 300);
    let peak = |s: &[State]| {
        s.iter()
            .flat_map(|s| s.qdot_command)
            .fold(0.0f64, |m, v| m.max(v.abs()))
    };
    cfg.safety.speed_scale = 0.25;
    let scaled = run(&cfg, 300);
    eprintln!(
        "peak joint rate: {:.3} rad/s unscaled, {:.3} rad/s at scale 0.25",
        peak(&free),
        peak(&scaled)
    );
    assert!(
        peak(&free) > 0.1,
        "the unscaled run reaches past the scaled cap"
    );
    // The goal quantiser carries its rounding residual (≤ 1 unit) into the
    // next cycle, so one cycle may exceed the cap by a unit; a 20-cycle
    // mean does not.
    assert!(peak(&scaled) <= 0.05 + UNIT + 1e-9, "{}", peak(&scaled));
    let mean_peak = (0..4)
        .map(|j| {
            scaled
                .windows(20)
                .map(|w| (w.iter().map(|s| s.qdot_command[j]).sum::<f64>() / 20.0).abs())
                .fold(0.0f64, f64::max)
        })
        .fold(0.0f64, f64::max);
    eprintln!("20-cycle mean peak {mean_peak:.4} rad/s");
    assert!(mean_peak <= 0.05 + 0.003, "20-cycle mean {mean_peak}");
}

#[test]
fn camera_never_leaves_the_workspace_box_nor_goes_below_the_raised_table() {
    let cfg = base();
    let free = camera_positions(&cfg, &run(&cfg, 600));
    let start = free[0];
    let lo_z = free.iter().map(|p| p[2]).fold(f64::INFINITY, f64::min);
    eprintln!("free run: camera z from {:.4} down to {lo_z:.4}", start[2]);
    assert!(lo_z < start[2] - 0.004, "the free run lowers the camera");
    // A limit halfway down the free run's descent, once as the box's floor
    // and once as a raised table (+ the minimum height).
    let floor = start[2] - 0.5 * (start[2] - lo_z);
    // The same goal, given in pixels: a goal in joints below the floor is
    // refused by the config itself (config::hazards), while a goal in
    // pixels (or one set over ctl) is kept out by the runtime guard.
    let desired = run(&cfg, 1)[0].desired;
    let [sx, sy] = cfg.pixel_scale();
    let corners = std::array::from_fn(|i| [desired[2 * i] / sx, desired[2 * i + 1] / sy]);
    let pixel_goal = || {
        let mut c = base();
        c.ibvs.desired = ibvsd::config::DesiredFeatures::Corners(corners);
        c
    };
    let mut boxed = pixel_goal();
    boxed.safety.workspace_box = Some([[-1.0, -1.0, floor], [1.0, 1.0, 1.0]]);
    let mut table = pixel_goal();
    table.safety.table_offset_m = floor - table.safety.min_camera_height_m;
    for (what, cfg) in [("box", boxed), ("table", table)] {
        let states = run(&cfg, 600);
        let min_z = camera_positions(&cfg, &states)
            .iter()
            .map(|p| p[2])
            .fold(f64::INFINITY, f64::min);
        eprintln!("{what}: floor z {floor:.5}, camera min z {min_z:.5}");
        // Resolution: the joints are read in whole encoder ticks (1 tick ≈
        // 0.2 mm at the camera here) and the goals are quantised with a
        // carried residual, so the measured camera wobbles by a few tenths
        // of a millimetre about the face; the guard's own command never
        // points through it.
        assert!(min_z >= floor - 1e-3, "{what}: crossed: {min_z} < {floor}");
        assert!(
            states.iter().any(|s| s.faults & fault::MIN_HEIGHT != 0),
            "{what}: the guard engaged"
        );
    }
}

#[test]
fn camera_speed_caps_scale_the_twist() {
    let cfg = base();
    let lin = |s: &State| {
        (s.camera_twist[0].powi(2) + s.camera_twist[1].powi(2) + s.camera_twist[2].powi(2)).sqrt()
    };
    let ang = |s: &State| {
        (s.camera_twist[3].powi(2) + s.camera_twist[4].powi(2) + s.camera_twist[5].powi(2)).sqrt()
    };
    let free = run(&cfg, 300);
    let peak_v = free.iter().map(lin).fold(0.0, f64::max);
    let peak_w = free.iter().map(ang).fold(0.0, f64::max);
    let mut cfg = base();
    cfg.safety.max_camera_speed_m_s = Some(0.4 * peak_v);
    cfg.safety.max_camera_rate_rad_s = Some(0.6 * peak_w);
    let states = run(&cfg, 300);
    let v = states.iter().map(lin).fold(0.0, f64::max);
    let w = states.iter().map(ang).fold(0.0, f64::max);
    eprintln!(
        "camera speed peak {peak_v:.4} -> {v:.4} m/s (cap {:.4}), rate {peak_w:.4} -> {w:.4} rad/s",
        0.4 * peak_v
    );
    // Slack: the goal quantiser's half unit on each joint (lever < 0.4 m).
    assert!(v <= 0.4 * peak_v + 2.0 * UNIT * 0.4, "{v}");
    assert!(w <= 0.6 * peak_w + 2.0 * UNIT, "{w}");
    assert!(v < 0.7 * peak_v, "the cap engaged");
}

#[test]
fn acceleration_cap_ramps_the_command_and_stopping_is_immediate() {
    let arm = Arm::open_manipulator_x();
    let limits = JointLimits::open_manipulator_x();
    let mut g = Guards::min_height_only(0.05);
    g.max_accel = Some(0.5);
    g.max_angular_accel = Some(3.0);
    let dt = 0.005;
    let mut q = [0.0, 0.0, -0.4, 1.6];
    let mut st = GuardState::default();
    let want = [0.6, -0.4, 0.5, -0.5];
    let mut prev = [0.0; 4];
    let mut reached = None;
    for k in 0..400 {
        let out = safety::guarded(&arm, &limits, 0.05, &g, &st, &q, &want, dt)
            .filtered
            .qdot;
        // Camera acceleration implied by the change of command.
        let (j0, pose) = arm.jacobians(&q);
        let jc = arm.camera_from_base(&j0, &pose);
        let d = nalgebra::SVector::<f64, 4>::from_fn(|i, _| out[i] - prev[i]);
        let tw = jc * d;
        let a_lin = tw.fixed_rows::<3>(0).norm() / dt;
        let a_ang = tw.fixed_rows::<3>(3).norm() / dt;
        assert!(
            a_lin <= 0.5 + 1e-9 && a_ang <= 3.0 + 1e-9,
            "cycle {k}: {a_lin} m/s², {a_ang} rad/s²"
        );
        if reached.is_none() && (0..4).all(|i| (out[i] - want[i]).abs() < 1e-9) {
            reached = Some(k);
        }
        st.sent(&out);
        prev = out;
        q = std::array::from_fn(|i| q[i] + out[i] * dt);
    }
    let k = reached.expect("the ramp reaches the wanted command");
    eprintln!("accel-limited ramp reached the command after {k} cycles");
    assert!(k > 5, "it was a ramp, not a step");
    // Holding (zero) is never delayed by the acceleration cap: the loop
    // writes zero directly; the next command ramps up again from zero.
    st.sent(&[0.0; 4]);
    let out = safety::guarded(&arm, &limits, 0.05, &g, &st, &q, &want, dt)
        .filtered
        .qdot;
    assert!(out.iter().zip(&want).all(|(o, w)| o.abs() < w.abs() * 0.5));
}
