//! Record frames with FrameRecorder and replay them bit-exact with stamps.

use std::path::PathBuf;
use std::time::Duration;

use ibvsd::camera::replay::{FrameRecorder, ReplayCamera, TIMESTAMPS_FILE};
use ibvsd::camera::{Camera, CameraError, Frame};

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ibvsd-replay-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Rendered frames (not flat test patterns): PNG must round-trip real images.
fn frames(n: u64) -> Vec<Frame> {
    use ibvs_sim::render::*;
    let k = Intrinsics::zed_mini_320x180();
    let mut r = Renderer::new(k, Distortion::default()).unwrap();
    let scene = Scene::new(&SceneParams::random(5, &Ranges::default())).unwrap();
    (0..n)
        .map(|i| {
            let mut f = Frame::new(k.width, k.height);
            let pose = look_at_pose([0.27, 0.0, 0.0], 0.2 + 0.01 * i as f64, 0.1, 3.1, 0.0);
            r.render(
                &scene,
                &pose,
                &FrameOptions {
                    frame_index: i,
                    motion: None,
                },
                &mut f.rgb,
            )
            .unwrap();
            f.seq = 100 + i;
            f.stamp = Duration::from_nanos(1_000_000_007 + i * 33_333_333);
            f
        })
        .collect()
}

#[test]
fn replay_is_bit_exact_with_stamps() {
    let dir = tmpdir("exact");
    let recorded = frames(5);
    let mut rec = FrameRecorder::create(&dir).unwrap();
    for f in &recorded {
        rec.record(f).unwrap();
    }
    assert_eq!(rec.len(), 5);
    let csv = std::fs::read_to_string(dir.join(TIMESTAMPS_FILE)).unwrap();
    assert!(
        csv.starts_with("seq,stamp_ns,file\n100,1000000007,00000100.png\n"),
        "{csv}"
    );

    let mut cam = ReplayCamera::open(&dir, false).unwrap();
    assert_eq!(cam.size(), [320, 180]);
    assert_eq!(cam.len(), 5);
    let mut f = Frame::default();
    for want in &recorded {
        cam.grab(&mut f).unwrap();
        assert_eq!(f.seq, want.seq);
        assert_eq!(f.stamp, want.stamp);
        assert_eq!((f.width, f.height), (want.width, want.height));
        assert!(f.rgb == want.rgb, "frame {} pixels differ", want.seq);
    }
    assert!(matches!(
        cam.grab(&mut f),
        Err(CameraError::EndOfStream { .. })
    ));

    // Looping keeps stamps increasing.
    let mut cam = ReplayCamera::open(&dir, true).unwrap();
    let mut last = Duration::ZERO;
    for i in 0..12 {
        cam.grab(&mut f).unwrap();
        assert!(f.stamp > last, "stamp {i} went backwards");
        last = f.stamp;
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn truncated_png_is_a_bad_frame_naming_the_file() {
    let dir = tmpdir("trunc");
    let mut rec = FrameRecorder::create(&dir).unwrap();
    let fs = frames(3);
    let mut paths = Vec::new();
    for f in &fs {
        paths.push(rec.record(f).unwrap());
    }
    let bytes = std::fs::read(&paths[1]).unwrap();
    std::fs::write(&paths[1], &bytes[..bytes.len() / 2]).unwrap();
    let mut cam = ReplayCamera::open(&dir, false).unwrap();
    let mut f = Frame::default();
    cam.grab(&mut f).unwrap();
    match cam.grab(&mut f) {
        Err(CameraError::BadFrame { reason, .. }) => {
            assert!(reason.contains("00000101.png"), "{reason}");
        }
        other => panic!("expected BadFrame, got {other:?}"),
    }
    // The stream goes on after a bad frame.
    cam.grab(&mut f).unwrap();
    assert_eq!(f.seq, 102);

    // A missing file is a bad frame too.
    std::fs::remove_file(&paths[2]).unwrap();
    let mut cam = ReplayCamera::open(&dir, false).unwrap();
    cam.grab(&mut f).unwrap();
    let _ = cam.grab(&mut f);
    let e = cam.grab(&mut f).unwrap_err().to_string();
    assert!(e.contains("00000102.png"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_index_is_an_open_error_with_line() {
    let dir = tmpdir("index");
    std::fs::create_dir_all(&dir).unwrap();
    assert!(matches!(
        ReplayCamera::open(&dir, false),
        Err(CameraError::Open { .. })
    ));
    std::fs::write(
        dir.join(TIMESTAMPS_FILE),
        "seq,stamp_ns,file\n1,abc,x.png\n",
    )
    .unwrap();
    let e = ReplayCamera::open(&dir, false).unwrap_err().to_string();
    assert!(e.contains("line 2") && e.contains("stamp_ns"), "{e}");
    std::fs::write(dir.join(TIMESTAMPS_FILE), "a,b\n").unwrap();
    let e = ReplayCamera::open(&dir, false).unwrap_err().to_string();
    assert!(e.contains("header"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
