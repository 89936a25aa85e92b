//! `Camera` conformance: a named source of a fixed, non-zero size whose
//! grabs fill the caller's frame at that size (a pixel-less source, the
//! truth detector's stamp camera, leaves it 0×0), with capture stamps that
//! never go back and sequence numbers that always go up — the two things
//! the feature tracker relies on to age features and drop repeats.
//!
//! The fake V4L2 device's tests run this suite on the V4L2 source too.

use std::sync::Arc;
use std::time::Duration;

use ibvs_sim::camera_fault::CameraFaultHandle;
use ibvs_sim::render::look_at_pose;
use ibvsd::camera::replay::{FrameRecorder, ReplayCamera};
use ibvsd::camera::sim::{SimCamera, SimCameraConfig};
use ibvsd::camera::{Camera, FaultyCamera, Frame, StampCamera};
use ibvsd::clock::{Clock, StepClock};

use crate::common::scratch_dir;

/// Grab `n` frames, stepping `clock` 5 ms before each.
pub fn suite(cam: &mut dyn Camera, clock: &StepClock, pixels: bool, n: usize) -> Vec<Frame> {
    assert!(!cam.name().is_empty());
    let [w, h] = cam.size();
    assert!(w > 0 && h > 0, "{}: size {w}x{h}", cam.name());
    let mut frames: Vec<Frame> = Vec::new();
    let mut f = Frame::default();
    for i in 0..n {
        clock.advance(Duration::from_millis(5));
        cam.grab(&mut f)
            .unwrap_or_else(|e| panic!("{}: grab {i}: {e}", cam.name()));
        let want = if pixels { [w, h] } else { [0, 0] };
        assert_eq!([f.width, f.height], want, "{}: grab {i}", cam.name());
        assert_eq!(f.rgb.len(), 3 * f.width as usize * f.height as usize);
        if let Some(prev) = frames.last() {
            assert!(f.stamp >= prev.stamp, "{}: stamp went back", cam.name());
            assert!(
                f.seq > prev.seq,
                "{}: seq {} after {}",
                cam.name(),
                f.seq,
                prev.seq
            );
        }
        frames.push(f.clone());
    }
    frames
}

fn sim_camera(clock: &StepClock) -> SimCamera {
    let pose = look_at_pose([0.27, 0.0, 0.0], 0.2, 0.1, std::f64::consts::PI, 0.0);
    let clock: Arc<dyn Clock> = Arc::new(clock.clone());
    SimCamera::new(
        SimCameraConfig::default(),
        Box::new(move || Some(pose)),
        clock,
    )
    .unwrap()
}

#[test]
fn sim_camera_conforms() {
    let clock = StepClock::new();
    let frames = suite(&mut sim_camera(&clock), &clock, true, 4);
    assert_eq!(
        frames[1].stamp,
        Duration::from_millis(10),
        "stamped on the shared clock"
    );
}

#[test]
fn replay_camera_conforms_and_replays_what_was_recorded() {
    let clock = StepClock::new();
    let recorded = suite(&mut sim_camera(&clock), &clock, true, 3);
    let dir = scratch_dir("conformance-replay");
    let mut rec = FrameRecorder::create(&dir.join("frames")).unwrap();
    for f in &recorded {
        rec.record(f).unwrap();
    }
    let mut replay = ReplayCamera::open(&dir.join("frames"), true).unwrap();
    // Looping past the end keeps stamps and sequence numbers going up.
    let replayed = suite(&mut replay, &clock, true, 7);
    assert_eq!(replayed[0].rgb, recorded[0].rgb);
    assert_eq!(replayed[3].rgb, recorded[0].rgb, "looped");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn stamp_camera_conforms() {
    let clock = StepClock::new();
    let mut cam = StampCamera::new(Arc::new(clock.clone()), [320, 180], None);
    suite(&mut cam, &clock, false, 4);
}

#[test]
fn fault_injector_without_a_fault_conforms() {
    let clock = StepClock::new();
    let mut cam = FaultyCamera::new(
        Box::new(sim_camera(&clock)),
        CameraFaultHandle::new(),
        Arc::new(clock.clone()),
        Duration::from_millis(500),
        1,
    );
    suite(&mut cam, &clock, true, 3);
}
