//! `Controller::step` must not touch the heap (it runs in the 200 Hz
//! control thread). A counting global allocator proves it.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use ibvsd::experiment::observe;
use ibvsd::ibvs::{Controller, ControllerConfig, DepthPolicy, Goal, Intrinsics, Law, Plane};
use ibvsd::kinematics::{Arm, JointLimits};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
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
fn control_step_does_not_allocate() {
    let arm = Arm::open_manipulator_x();
    let k = Intrinsics::zed_mini_320x180();
    let q_star = [0.0, 0.0, -0.4, 1.6];
    let q = [0.1, 0.05, -0.45, 1.5];
    let (s_star, z_star) =
        observe(&k, &arm.camera_pose(&q_star), &Default::default()).expect("visible");
    let (s, z) = observe(&k, &arm.camera_pose(&q), &Default::default()).expect("visible");
    let goal = Goal { s_star, z_star };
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
            let before = ALLOCS.load(Ordering::SeqCst);
            let out = ctl.step(&q, &s, &goal, Some(&z), 0.005).expect("step");
            let after = ALLOCS.load(Ordering::SeqCst);
            assert_eq!(after - before, 0, "{law:?} {depth:?} allocated");
            assert!(out.saturated);
            assert!(out.held[0], "{law:?}: joint 1 held");
        }
    }
}
