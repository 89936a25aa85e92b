//! The simulated camera: stamps from the shared clock, frame rate, pose
//! provider, ground truth.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use ibvs_sim::TimeSource;
use ibvs_sim::render::look_at_pose;
use ibvsd::camera::sim::{SimCamera, SimCameraConfig};
use ibvsd::camera::{Camera, CameraError, Frame};
use ibvsd::clock::{MonotonicClock, StepClock};

#[test]
fn stepped_clock_stamps_and_ground_truth() {
    let clock = StepClock::new();
    let pose = look_at_pose([0.27, 0.0, 0.0], 0.2, 0.1, std::f64::consts::PI, 0.0);
    let mut cam = SimCamera::new(
        SimCameraConfig::default(),
        Box::new(move || Some(pose)),
        Arc::new(clock.clone()),
    )
    .unwrap();
    assert_eq!(cam.size(), [320, 180]);
    let truth = cam.truth_handle();
    let mut f = Frame::default();
    for i in 0..3u64 {
        clock.advance(Duration::from_millis(5));
        cam.grab(&mut f).unwrap();
        assert_eq!(f.seq, i);
        assert_eq!(
            f.stamp,
            clock.now(),
            "exposure stamp = clock time at render"
        );
        assert_eq!((f.width, f.height, f.rgb.len()), (320, 180, 320 * 180 * 3));
        let t = truth.lock().unwrap().unwrap();
        assert_eq!(t.seq, i);
        assert!(t.truth.all_in_image());
    }
    // The bag (bright paper) is where the ground truth says.
    let t = cam.last_truth().unwrap().truth;
    let cu = t.corners.iter().map(|c| c[0]).sum::<f64>() / 4.0;
    let cv = t.corners.iter().map(|c| c[1]).sum::<f64>() / 4.0;
    let g = f.rgb[3 * (cv as usize * 320 + cu as usize) + 1];
    let far = f.rgb[3 * (5 * 320 + 5) + 1];
    assert!(g > far + 40, "bag {g} vs table {far}");
}

#[test]
fn missing_pose_is_a_bad_frame() {
    let ok = Arc::new(AtomicBool::new(false));
    let ok2 = Arc::clone(&ok);
    let pose = look_at_pose([0.27, 0.0, 0.0], 0.2, 0.0, 0.0, 0.0);
    let mut cam = SimCamera::new(
        SimCameraConfig::default(),
        Box::new(move || ok2.load(Ordering::Relaxed).then_some(pose)),
        Arc::new(StepClock::new()),
    )
    .unwrap();
    let mut f = Frame::default();
    assert!(matches!(
        cam.grab(&mut f),
        Err(CameraError::BadFrame { .. })
    ));
    ok.store(true, Ordering::Relaxed);
    cam.grab(&mut f).unwrap();
}

#[test]
fn real_clock_paces_frames_at_the_frame_rate() {
    let pose = look_at_pose([0.27, 0.0, 0.0], 0.2, 0.0, 0.0, 0.0);
    let cfg = SimCameraConfig {
        fps: 50.0,
        ..SimCameraConfig::default()
    };
    let mut cam =
        SimCamera::new(cfg, Box::new(move || Some(pose)), Arc::new(MonotonicClock)).unwrap();
    let mut f = Frame::default();
    let mut stamps = Vec::new();
    for _ in 0..4 {
        cam.grab(&mut f).unwrap();
        stamps.push(f.stamp);
    }
    // Frames never bunch (each stamp later than the last) and the source is
    // never faster than its rate: 3 frame periods after the first frame
    // the last one cannot have come earlier than 2 periods later (the first
    // frame itself may have been late by up to a period). Only lower bounds:
    // a VM stall can make any gap longer.
    for w in stamps.windows(2) {
        assert!(w[1] > w[0], "stamps {stamps:?} not increasing");
    }
    let span = stamps[3] - stamps[0];
    assert!(
        span >= Duration::from_millis(40),
        "4 frames within {span:?} at 50 fps"
    );
}

#[test]
fn invalid_config_is_an_open_error() {
    let cfg = SimCameraConfig {
        fps: 0.0,
        ..SimCameraConfig::default()
    };
    let e = SimCamera::new(cfg, Box::new(|| None), Arc::new(StepClock::new())).unwrap_err();
    assert!(e.to_string().contains("fps"), "{e}");
}

#[test]
fn moving_camera_blurs() {
    let clock = StepClock::new();
    let t = Arc::new(std::sync::Mutex::new(0.0f64));
    let t2 = Arc::clone(&t);
    let cfg = SimCameraConfig {
        exposure_s: 0.03,
        ..SimCameraConfig::default()
    };
    let mut cam = SimCamera::new(
        cfg,
        Box::new(move || {
            let s = *t2.lock().unwrap();
            Some(look_at_pose(
                [0.27 + s, 0.0, 0.0],
                0.2,
                0.0,
                std::f64::consts::PI,
                0.0,
            ))
        }),
        Arc::new(clock.clone()),
    )
    .unwrap();
    let mut still = Frame::default();
    cam.grab(&mut still).unwrap();
    clock.advance(Duration::from_millis(33));
    cam.grab(&mut still).unwrap();
    // Move 1 cm in 33 ms (0.3 m/s).
    *t.lock().unwrap() = 0.01;
    clock.advance(Duration::from_millis(33));
    let mut moving = Frame::default();
    cam.grab(&mut moving).unwrap();
    // Sharpness: sum of absolute horizontal+vertical gradients.
    let sharp = |f: &Frame| -> u64 {
        let mut s = 0u64;
        for y in 1..180 {
            for x in 1..320 {
                let g = |xx: usize, yy: usize| i64::from(f.rgb[3 * (yy * 320 + xx) + 1]);
                s +=
                    (g(x, y) - g(x - 1, y)).unsigned_abs() + (g(x, y) - g(x, y - 1)).unsigned_abs();
            }
        }
        s
    };
    assert!(
        sharp(&moving) < sharp(&still),
        "moving frame is not blurrier"
    );
}
