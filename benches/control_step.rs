//! One full control step of the IBVS controller: FK, base and camera
//! Jacobians, interaction matrix of 4 points, damped pseudo-inverse(s),
//! law, limit check and saturation. Target: ≤ 10 µs median.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ibvsd::experiment::observe;
use ibvsd::ibvs::{Controller, ControllerConfig, DepthPolicy, Goal, Intrinsics, Law, Plane};
use ibvsd::kinematics::{Arm, JointLimits};

fn bench(c: &mut Criterion) {
    let arm = Arm::open_manipulator_x();
    let k = Intrinsics::zed_mini_320x180();
    let q_star = [0.0, 0.0, -0.4, 1.6];
    let q = [0.1, 0.05, -0.45, 1.5];
    let (s_star, z_star) =
        observe(&k, &arm.camera_pose(&q_star), &Default::default()).expect("visible");
    let (s, z) = observe(&k, &arm.camera_pose(&q), &Default::default()).expect("visible");
    let goal = Goal { s_star, z_star };
    for (name, law, depth) in [
        ("task_measured_depth", Law::Task, DepthPolicy::Measured),
        (
            "task_plane_depth",
            Law::Task,
            DepthPolicy::Plane(Plane::horizontal(0.0)),
        ),
        ("paper_measured_depth", Law::Paper, DepthPolicy::Measured),
    ] {
        let mut ctl = Controller::new(
            arm,
            k,
            JointLimits::open_manipulator_x(),
            ControllerConfig {
                law,
                depth,
                ..ControllerConfig::default()
            },
        )
        .expect("controller");
        c.bench_function(&format!("control_step/{name}"), |b| {
            b.iter(|| {
                ctl.step(
                    black_box(&q),
                    black_box(&s),
                    black_box(&goal),
                    Some(black_box(&z)),
                    0.005,
                )
                .expect("step")
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
