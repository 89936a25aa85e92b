//! Fault campaign, camera rows: the sim camera (real rendered frames, a
//! frame every 5th cycle) wrapped in the camera fault injector
//! (`ibvs_sim::camera_fault`), the whole daemon in lockstep. Faults start
//! before cycle N = 100, a vision cycle.

use crate::common::fault::{Lockstep, Row, campaign_config, flag_names, record};
use ibvs_sim::camera_fault::CameraFault;
use ibvsd::config::DetectorKind;
use ibvsd::telemetry::{Mode, fault};

const N: u64 = 100;
const RENDER_EVERY: u32 = 5;

fn warm(kind: DetectorKind) -> Lockstep {
    let mut cfg = campaign_config();
    cfg.ctl.enabled = false;
    cfg.detector.kind = kind;
    cfg.sim.render_every = if kind == DetectorKind::Truth {
        RENDER_EVERY
    } else {
        10
    };
    let mut l = Lockstep::new(&cfg, true);
    l.run(N);
    assert_eq!(l.mode(), Mode::Servoing);
    assert!(l.outcome_between(N - 10, N).nonzero_applied, "moving");
    l
}

/// Hold the fault for `cycles`, then clear it; returns (cycles until the
/// loop servoes again, the held stretch's states).
fn hold_then_clear(l: &mut Lockstep, f: CameraFault, cycles: u64, what: &str) -> u64 {
    l.camera.set(f);
    l.run(cycles);
    let states = l.states();
    for s in &states[N as usize..] {
        assert_eq!(
            s.mode(),
            Mode::Holding,
            "{what}: cycle {} holds ({})",
            s.sequence,
            flag_names(s.faults)
        );
        assert_ne!(s.faults & fault::CAMERA, 0, "{what}: cycle {}", s.sequence);
    }
    l.assert_still_since(N, what);
    l.camera.clear();
    let back = l
        .run_until(1000, |s| s.mode() == Mode::Servoing)
        .unwrap_or_else(|| panic!("{what}: servoing again within 5 s"));
    let from = l.next_cycle();
    l.run(50);
    assert!(l.outcome(from).nonzero_applied, "{what}: moving again");
    back
}

#[test]
fn stalled_camera_holds_is_reopened_and_resumes() {
    let mut l = warm(DetectorKind::Truth);
    let back = hold_then_clear(&mut l, CameraFault::Stall, 400, "stall");
    let v = l.d.vision_flags();
    // 2 s of stall: closed after 2 timeouts, reopened (the device opens,
    // then stalls again) with back-off 100, 200, 400, 800 ms ...
    assert!(
        (2..=6).contains(&v.reopens()),
        "reopened with back-off, not every frame: {}",
        v.reopens()
    );
    let o = l.outcome_between(N, N + 400);
    let mut row = Row::new(
        "camera",
        "camera stalls for 2 s (every grab times out)",
        "hold",
    )
    .with_outcome(&o);
    row.observed = format!(
        "holding from the first failed grab (CAMERA); {} reopens in 2 s (back-off); servoing {back} cycles after it clears",
        v.reopens()
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}

#[test]
fn disconnected_camera_holds_reopen_backs_off_and_resumes() {
    let mut l = warm(DetectorKind::Truth);
    let back = hold_then_clear(&mut l, CameraFault::Disconnect, 400, "disconnect");
    let v = l.d.vision_flags();
    let refused = l.camera.refused_opens();
    assert!(
        (2..=6).contains(&refused),
        "reopen attempts back off (100, 200, 400, 800 ms…): {refused}"
    );
    assert!(v.reopens() >= 1, "reopened once the device was back");
    // Back within the longest back-off (2 s = 400 cycles) plus a frame.
    assert!(back <= 400 + u64::from(RENDER_EVERY), "{back}");
    let o = l.outcome_between(N, N + 400);
    let mut row = Row::new(
        "camera",
        "camera disconnected for 2 s (grabs and opens fail)",
        "hold",
    )
    .with_outcome(&o);
    row.observed = format!(
        "holding (CAMERA); {refused} reopen attempts refused in 2 s (back-off doubling); reopened, servoing {back} cycles after it came back"
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}

#[test]
fn wrong_size_frames_hold() {
    let mut l = warm(DetectorKind::Truth);
    let back = hold_then_clear(&mut l, CameraFault::WrongSize, 200, "wrong size");
    let v = l.d.vision_flags();
    assert!(v.camera_errors() >= 2);
    let o = l.outcome_between(N, N + 200);
    let mut row = Row::new(
        "camera",
        "frames of half the configured size for 1 s",
        "hold",
    )
    .with_outcome(&o);
    row.observed = format!(
        "every such frame rejected (CAMERA, {} camera errors), holding; servoing {back} cycles after it clears",
        v.camera_errors()
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}

#[test]
fn garbage_frames_hold() {
    // A pixel detector (Canny quadrilateral), a frame every 10th cycle: it
    // would find a plausible quad in noise, so the frame must not reach it.
    let mut l = warm(DetectorKind::Quad);
    l.camera.set(CameraFault::Garbage);
    l.run(200);
    let states = l.states();
    for s in &states[N as usize..] {
        assert_eq!(s.mode(), Mode::Holding, "cycle {}", s.sequence);
        assert_ne!(s.faults & fault::CAMERA, 0, "cycle {}", s.sequence);
    }
    l.assert_still_since(N, "garbage");
    let o = l.outcome(N);
    let errors = l.d.vision_flags().camera_errors();
    l.camera.clear();
    let back = l
        .run_until(1000, |s| s.mode() == Mode::Servoing)
        .expect("servoing again on good frames");
    let mut row = Row::new(
        "camera",
        "garbage frames (random bytes) for 1 s, quad detector",
        "hold",
    )
    .with_outcome(&o);
    row.observed = format!(
        "each frame rejected as noise before detection ({errors} camera errors, CAMERA), holding; servoing {back} cycles after good frames return"
    );
    row.notes = "without the noise check a Canny quad found in noise was accepted once the \
                 last good features had timed out, and servoed on"
        .into();
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}
