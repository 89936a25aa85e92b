//! `Controller::step` must not touch the heap (it runs in the 200 Hz
//! control thread). A counting global allocator proves it, counting the
//! calling thread only: the step is single-threaded, and a process-wide
//! count also saw the test harness's own thread (4 allocations in one run
//! of the whole suite on a loaded machine, none when run alone).

#[path = "common/alloc.rs"]
mod counting;

use counting::allocations_here;
use ibvsd::experiment::{ExperimentConfig, StartView};
use ibvsd::ibvs::{Controller, ControllerConfig, DepthPolicy, Law, Plane};
use ibvsd::kinematics::JointLimits;

#[test]
fn control_step_does_not_allocate() {
    let paper = ExperimentConfig::default();
    let StartView { goal, q, s, z } = paper.start_view().expect("visible");
    let (arm, k) = (paper.arm, paper.intrinsics);
    // Joint 1 sits just above its (tight) lower limit and the goal pulls it
    // down, so the hold/re-solve path runs too.
    let mut lower = *JointLimits::open_manipulator_x().lower();
    lower[0] = 0.095;
    let lim = JointLimits::new(lower, *JointLimits::open_manipulator_x().upper(), [4.8; 4])
        .expect("limits");
    for law in [Law::Task, Law::Paper] {
        for depth in [
            DepthPolicy::Measured,
            DepthPolicy::Plane(Plane::horizontal(0.0)),
        ] {
            let mut ctl = Controller::new(
                arm,
                k,
                lim,
                ControllerConfig {
                    law,
                    depth,
                    max_joint_speed: Some(0.01),
                    ..ControllerConfig::default()
                },
            )
            .expect("controller");
            let (n, out) = allocations_here(|| ctl.step(&q, &s, &goal, Some(&z), 0.005));
            let out = out.expect("step");
            assert_eq!(n, 0, "{law:?} {depth:?} allocated");
            assert!(out.saturated);
            assert!(out.held[0], "{law:?}: joint 1 held");
        }
    }
}
