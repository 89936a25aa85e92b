//! One full control step of the IBVS controller: FK, base and camera
//! Jacobians, interaction matrix of 4 points, damped pseudo-inverse(s),
//! law, limit check and saturation. Target: ≤ 10 µs median.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use ibvsd::experiment::{ExperimentConfig, StartView};
use ibvsd::ibvs::{Controller, ControllerConfig, DepthPolicy, Law, Plane};
use ibvsd::kinematics::JointLimits;

fn bench(c: &mut Criterion) {
    let paper = ExperimentConfig::default();
    let StartView { goal, q, s, z } = paper.start_view().expect("visible");
    let (arm, k) = (paper.arm, paper.intrinsics);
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
