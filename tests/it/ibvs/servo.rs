//! Closed-loop kinematic servoing of the simulated OpenMANIPULATOR-X:
//! convergence of both laws, saturation, joint-limit holding, and the
//! paper's experiment.

use ibvsd::experiment::{self, ExperimentConfig, observe};
use ibvsd::ibvs::{
    Controller, ControllerConfig, DepthPolicy, Gain, Goal, InteractionVariant, Intrinsics, Law,
    Plane,
};
use ibvsd::kinematics::{Arm, JointLimits};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const Q_STAR: [f64; 4] = [0.0, 0.0, -0.4, 1.6];

fn offsets() -> [[f64; 4]; 6] {
    [
        [0.10, 0.05, -0.05, -0.10],
        [-0.15, 0.0, 0.05, 0.05],
        [0.0, -0.10, 0.10, 0.0],
        [0.2, 0.1, 0.0, -0.15],
        [-0.1, -0.05, -0.1, 0.1],
        [0.05, 0.15, -0.1, -0.05],
    ]
}

/// 8 s of servoing at 100 Hz (λ = 1: e^-8 of the initial error).
fn run_from(q0: [f64; 4], q_star: [f64; 4], law: Law) -> experiment::ExperimentResult {
    let cfg = ExperimentConfig {
        q0,
        q_star,
        law,
        dt: 0.01,
        iterations: 800,
        ..ExperimentConfig::default()
    };
    experiment::run(&cfg).expect("experiment runs")
}

fn add(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    std::array::from_fn(|i| a[i] + b[i])
}

#[test]
fn task_law_converges_from_several_poses() {
    let goals = [(Q_STAR, 6), ([0.1, -0.1, -0.3, 1.5], 3)];
    for (goal, n) in goals {
        for d in &offsets()[..n] {
            let r = run_from(add(goal, *d), goal, Law::Task);
            let last = *r.error_norms.last().expect("ran");
            assert!(
                last < 0.5,
                "goal {goal:?} offset {d:?}: final error {last} px (start {})",
                r.error_norms[0]
            );
            let dq: f64 = (0..4)
                .map(|i| (r.q_final[i] - goal[i]).abs())
                .fold(0.0, f64::max);
            assert!(dq < 1e-2, "joint error {dq}");
        }
    }
}

#[test]
fn paper_law_converges_from_several_poses() {
    // With 4 joints J⁺V only approximates V (the twist has components
    // the arm cannot produce); from these starts it still converges.
    let mut converged = 0;
    for d in offsets() {
        let r = run_from(add(Q_STAR, d), Q_STAR, Law::Paper);
        let last = *r.error_norms.last().expect("ran");
        if last < 0.5 {
            converged += 1;
        }
        assert!(
            last < r.error_norms[0],
            "offset {d:?}: paper law diverged ({last} px)"
        );
    }
    assert_eq!(
        converged, 6,
        "paper law converged from {converged}/6 starts"
    );
}

#[test]
fn paper_experiment_converges_roughly_exponentially() {
    let cfg = ExperimentConfig::default();
    let r = experiment::run(&cfg).expect("runs");
    assert_eq!(r.error_norms.len(), 1501);
    let e0 = r.error_norms[0];
    assert!(
        (70.0..110.0).contains(&e0),
        "initial error {e0} px (DESIGN says ≈ 88)"
    );
    let last = *r.error_norms.last().expect("ran");
    assert!(last < 0.1, "final error {last} px");
    for (t, want) in [
        (1.0f64, (-1.0f64).exp()),
        (2.0, (-2.0f64).exp()),
        (5.0, (-5.0f64).exp()),
    ] {
        let ratio = r.error_at(t, cfg.dt).expect("sample") / e0;
        assert!(
            ratio > want / 2.0 && ratio < want * 2.0,
            "t = {t}: e/e0 = {ratio}, exp(-t) = {want}"
        );
    }
    // Monotone decrease.
    assert!(r.error_norms.windows(2).all(|w| w[1] <= w[0] + 1e-9));
    assert_eq!(r.held_steps, 0);
}

fn controller(limits: JointLimits<4>, cfg: ControllerConfig) -> Controller {
    Controller::new(
        Arm::open_manipulator_x(),
        Intrinsics::zed_mini_320x180(),
        limits,
        cfg,
    )
    .expect("controller")
}

fn goal_at(q: &[f64; 4]) -> Goal {
    let k = Intrinsics::zed_mini_320x180();
    let (s_star, z_star) = observe(
        &k,
        &Arm::open_manipulator_x().camera_pose(q),
        &Default::default(),
    )
    .expect("visible");
    Goal { s_star, z_star }
}

fn features(q: &[f64; 4]) -> ([f64; 8], [f64; 4]) {
    let k = Intrinsics::zed_mini_320x180();
    observe(
        &k,
        &Arm::open_manipulator_x().camera_pose(q),
        &Default::default(),
    )
    .expect("visible")
}

#[test]
fn saturation_scales_the_whole_vector() {
    let q = add(Q_STAR, [0.1, 0.05, -0.05, -0.1]);
    let goal = goal_at(&Q_STAR);
    let (s, z) = features(&q);
    let lim = JointLimits::open_manipulator_x();
    let free = controller(lim, ControllerConfig::default())
        .step(&q, &s, &goal, Some(&z), 0.005)
        .expect("step");
    assert!(!free.saturated);
    let vmax = free.qdot.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let cap = vmax / 3.0;
    let sat = controller(
        lim,
        ControllerConfig {
            max_joint_speed: Some(cap),
            ..ControllerConfig::default()
        },
    )
    .step(&q, &s, &goal, Some(&z), 0.005)
    .expect("step");
    assert!(sat.saturated);
    let smax = sat.qdot.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!((smax - cap).abs() < 1e-12);
    for i in 0..4 {
        assert!(
            (sat.qdot[i] * 3.0 - free.qdot[i]).abs() < 1e-12,
            "direction kept"
        );
    }
}

#[test]
fn depth_policies_agree_at_the_true_geometry() {
    let q = add(Q_STAR, [0.05, 0.02, -0.03, -0.04]);
    let goal = goal_at(&Q_STAR);
    let (s, z) = features(&q);
    let lim = JointLimits::open_manipulator_x();
    let measured = controller(lim, ControllerConfig::default())
        .step(&q, &s, &goal, Some(&z), 0.005)
        .expect("measured");
    let plane = controller(
        lim,
        ControllerConfig {
            depth: DepthPolicy::Plane(Plane::horizontal(0.0)),
            ..ControllerConfig::default()
        },
    )
    .step(&q, &s, &goal, None, 0.005)
    .expect("plane");
    for (i, zi) in z.iter().enumerate() {
        assert!((measured.qdot[i] - plane.qdot[i]).abs() < 1e-9);
        assert!((plane.depths[i] - zi).abs() < 1e-12);
    }
    // Constant and desired depths still give a descent direction.
    for depth in [DepthPolicy::Constant(0.17), DepthPolicy::Desired] {
        let out = controller(
            lim,
            ControllerConfig {
                depth,
                variant: InteractionVariant::Mean,
                ..ControllerConfig::default()
            },
        )
        .step(&q, &s, &goal, None, 0.005)
        .expect("step");
        let q1: [f64; 4] = std::array::from_fn(|i| q[i] + out.qdot[i] * 0.005);
        let (s1, _) = features(&q1);
        let e1 = (0..8)
            .map(|i| (goal.s_star[i] - s1[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(e1 < out.error_norm, "{depth:?}: {} → {e1}", out.error_norm);
    }
    // Measured policy without depths is an error, not a panic.
    assert!(
        controller(lim, ControllerConfig::default())
            .step(&q, &s, &goal, None, 0.005)
            .is_err()
    );
    let mut bad = s;
    bad[3] = f64::NAN;
    assert!(
        controller(lim, ControllerConfig::default())
            .step(&q, &bad, &goal, Some(&z), 0.005)
            .is_err()
    );
}

/// Tight limits around the working pose, so that random goals hit them often.
fn tight_limits() -> JointLimits<4> {
    JointLimits::new(
        [-0.15, -0.12, -0.55, 1.45],
        [0.15, 0.12, -0.25, 1.75],
        [4.8; 4],
    )
    .expect("limits")
}

#[test]
fn joint_limits_are_never_crossed_in_a_randomized_run() {
    let lim = tight_limits();
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut ctl = controller(
        lim,
        ControllerConfig {
            gain: Gain::Constant(4.0),
            ..ControllerConfig::default()
        },
    );
    let mut q = Q_STAR;
    let mut goal = goal_at(&Q_STAR);
    let mut held_steps = 0;
    for step in 0..10_000 {
        if step % 250 == 0 {
            // Goals up to 0.3 rad beyond the limits.
            let g: [f64; 4] = std::array::from_fn(|i| Q_STAR[i] + rng.random_range(-0.3..0.3));
            goal = goal_at(&g);
        }
        let dt = rng.random_range(0.002..0.01);
        let (s, z) = features(&q);
        let out = ctl.step(&q, &s, &goal, Some(&z), dt).expect("step");
        held_steps += usize::from(out.held.iter().any(|&h| h));
        for (i, qi) in q.iter_mut().enumerate() {
            assert!(!out.held[i] || out.qdot[i] == 0.0);
            *qi += out.qdot[i] * dt;
        }
        assert!(lim.contains(&q), "step {step}: q = {q:?} left the limits");
    }
    assert!(
        held_steps > 500,
        "the run must actually press on the limits ({held_steps} held steps)"
    );
}

#[test]
fn a_joint_at_its_limit_is_held_while_the_others_converge() {
    // Goal q4 = 1.6 is beyond an upper limit of 1.55: joint 4 must stop at
    // its limit and the other three reach the best pose they can — the
    // same one a servo that starts with joint 4 already at the limit finds.
    let nominal = JointLimits::open_manipulator_x();
    let mut upper = *nominal.upper();
    upper[3] = 1.55;
    let limits = JointLimits::new(*nominal.lower(), upper, *nominal.max_speed()).expect("limits");
    let margin = ControllerConfig::default().limit_margin;
    let base = ExperimentConfig {
        limits,
        dt: 0.01,
        iterations: 1000,
        ..ExperimentConfig::default()
    };
    let r = experiment::run(&base).expect("runs");
    let e0 = r.error_norms[0];
    let last = *r.error_norms.last().expect("ran");
    assert!(r.held_steps > 0);
    assert!(
        r.q_final[3] <= 1.55 - margin + 1e-12 && r.q_final[3] > 1.55 - margin - 0.01,
        "q4 = {}",
        r.q_final[3]
    );
    assert!(last < 0.5 * e0, "not frozen: {e0} → {last} px");
    // Converged: the error no longer changes.
    let tail = &r.error_norms[r.error_norms.len() - 100..];
    assert!(
        (tail[0] - tail[99]).abs() < 1e-3,
        "still moving: {} → {}",
        tail[0],
        tail[99]
    );

    let mut q0 = base.q0;
    q0[3] = r.q_final[3];
    let again = experiment::run(&ExperimentConfig { q0, ..base }).expect("runs");
    let last2 = *again.error_norms.last().expect("ran");
    assert!(
        (last - last2).abs() < 0.05 * last.max(0.1),
        "{last} vs {last2}"
    );
    for i in 0..3 {
        assert!((r.q_final[i] - again.q_final[i]).abs() < 1e-3);
    }
}

#[test]
fn a_joint_released_from_its_limit_when_the_goal_pulls_it_back() {
    // Joint 1 starts on its (tight) upper limit; the goal is inside, so the
    // hold must release and the servo converge.
    let lim = tight_limits();
    let mut q = [0.15 - 0.01, 0.0, -0.4, 1.6];
    let goal = goal_at(&[0.05, 0.0, -0.4, 1.6]);
    let mut ctl = controller(lim, ControllerConfig::default());
    let mut last = f64::INFINITY;
    for _ in 0..2000 {
        let (s, z) = features(&q);
        let out = ctl.step(&q, &s, &goal, Some(&z), 0.005).expect("step");
        for (qi, vi) in q.iter_mut().zip(out.qdot) {
            *qi += vi * 0.005;
        }
        last = out.error_norm;
    }
    assert!(last < 0.5, "final {last} px");
    assert!((q[0] - 0.05).abs() < 1e-3);
}
