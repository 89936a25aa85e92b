//! Hand-eye calibration on the simulator: the arm (with a camera mount a
//! little off the design default) views a board lying on the table from 15
//! poses; images are rendered with the lens distortion and sensor noise,
//! corners detected by OpenCV, joint readings quantised to servo ticks.
//! `ibvsd calibrate hand-eye` must recover the mount within 2 mm and 0.3°
//! and the table plane, and write them to the config.

use std::process::Command;

use crate::common::{ibvsd_ok, scratch_dir};

use nalgebra::{Matrix3, Rotation3, Vector3};

/// `ibvsd ARGS`, which must succeed; its stdout.
fn ibvsd(args: &[&str]) -> String {
    String::from_utf8_lossy(&ibvsd_ok(args).stdout).into_owned()
}

/// `ibvsd calibrate simulate-hand-eye` into `dir`.
fn simulate_hand_eye(dir: &str, count: &str, seed: &str) {
    ibvsd(&[
        "calibrate",
        "simulate-hand-eye",
        "--out",
        dir,
        "--count",
        count,
        "--seed",
        seed,
    ]);
}

fn matrix(v: &serde_json::Value) -> Matrix3<f64> {
    Matrix3::from_fn(|i, j| v[i][j].as_f64().unwrap())
}

#[test]
fn mount_and_table_plane_recovered_from_15_simulated_poses() {
    let dir = scratch_dir("calib-hand-eye");
    let d = dir.to_str().unwrap();
    simulate_hand_eye(d, "15", "7");
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    // The intrinsics as an earlier `calibrate intrinsics` would have
    // written them (the simulated lens).
    let k = &truth["intrinsics"];
    let cfg = dir.join("robot.toml");
    let dist: Vec<String> = k["distortion"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.to_string())
        .collect();
    std::fs::write(
        &cfg,
        format!(
            "[camera.intrinsics]\nfx = {}\nfy = {}\nu0 = {}\nv0 = {}\nwidth = 1280\nheight = 720\ndistortion = [{}]\n",
            k["fx"], k["fy"], k["u0"], k["v0"], dist.join(", ")
        ),
    )
    .unwrap();
    let poses = dir.join("poses.json");
    let t_true = Vector3::from_fn(|i, _| truth["camera_mount"]["translation"][i].as_f64().unwrap());
    let r_true = Rotation3::from_matrix_unchecked(matrix(&truth["camera_mount"]["rotation"]));
    for method in ["park", "daniilidis", "tsai"] {
        let target = dir.join(format!("{method}.toml"));
        std::fs::copy(&cfg, &target).unwrap();
        let report = ibvsd(&[
            "calibrate",
            "hand-eye",
            "--poses",
            poses.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--method",
            method,
            "--write-config",
            target.to_str().unwrap(),
        ]);
        assert!(report.contains("15 poses used"), "{report}");
        let c = ibvsd::config::Config::load(&target).unwrap();
        let arm = c.arm().unwrap();
        let m = arm.mount.pose();
        let dt = (m.translation.vector - t_true).norm() * 1e3;
        let da = (m.rotation.inverse() * r_true).angle().to_degrees();
        eprintln!("{method}: mount error {dt:.3} mm, {da:.3} deg");
        // Tsai's rotation-first solution is the least accurate of the three
        // on a 4-DOF arm's narrow rotations; it is reported, not required.
        if method != "tsai" {
            assert!(dt < 2.0, "{method}: translation error {dt} mm");
            assert!(da < 0.3, "{method}: rotation error {da} deg");
        }
        let n = c.safety.table_normal;
        let tilt = n[2].acos().to_degrees();
        eprintln!(
            "{method}: table tilt {tilt:.3} deg, offset {:.2} mm",
            c.safety.table_offset_m * 1e3
        );
        assert!(tilt < 0.5 && c.safety.table_offset_m.abs() < 0.002);
    }
    // Table plane from one view at known joints, with the calibrated mount
    // (solvePnP + forward kinematics), written for the plane depth policy.
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&poses).unwrap()).unwrap();
    let q: Vec<String> = rec["samples"][4]["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.to_string())
        .collect();
    let park = dir.join("park.toml");
    let image = dir.join(rec["samples"][4]["image"].as_str().unwrap());
    let report = ibvsd(&[
        "calibrate",
        "table-plane",
        "--image",
        image.to_str().unwrap(),
        "--joints",
        &q.join(","),
        "--config",
        park.to_str().unwrap(),
        "--write-config",
        park.to_str().unwrap(),
    ]);
    assert!(report.contains("table plane: normal"), "{report}");
    let c = ibvsd::config::Config::load(&park).unwrap();
    let ibvsd::config::Depth::Plane { normal, offset } = c.ibvs.depth else {
        panic!("ibvs.depth is not the plane policy: {:?}", c.ibvs.depth);
    };
    assert!(
        normal[2].acos().to_degrees() < 0.5 && offset.abs() < 0.002,
        "{normal:?} {offset}"
    );
    assert_eq!(normal, c.safety.table_normal);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_recording_with_too_few_poses_is_refused() {
    let dir = scratch_dir("calib-hand-eye-few");
    let d = dir.to_str().unwrap();
    simulate_hand_eye(d, "2", "1");
    let out = Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .args([
            "calibrate",
            "hand-eye",
            "--poses",
            dir.join("poses.json").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("2 usable views, need at least 3"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn record_pose_reads_the_joints_without_writing_to_the_servos() {
    use std::sync::Arc;
    let q0 = [0.1, -0.2, 0.3, 1.2];
    let chain = ibvs_sim::servos::MockChain::spawn(
        ibvs_sim::servos::ChainConfig {
            initial_angles: q0.to_vec(),
            ..Default::default()
        },
        Arc::new(ibvsd::clock::StepClock::new()),
    )
    .unwrap();
    let dir = scratch_dir("calib-record");
    let cfg = dir.join("robot.toml");
    std::fs::write(&cfg, "[servo]\nbackend = \"serial\"\n").unwrap();
    let poses = dir.join("poses.json");
    for image in ["a.png", "b.png"] {
        ibvsd(&[
            "calibrate",
            "record-pose",
            "--poses",
            poses.to_str().unwrap(),
            "--image",
            image,
            "--config",
            cfg.to_str().unwrap(),
            "--port",
            chain.tty_path().to_str().unwrap(),
        ]);
    }
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&poses).unwrap()).unwrap();
    let samples = rec["samples"].as_array().unwrap();
    assert_eq!(samples.len(), 2);
    assert_eq!(samples[1]["image"], "b.png");
    for (i, q) in q0.iter().enumerate() {
        let got = samples[0]["joints"][i].as_f64().unwrap();
        assert!((got - q).abs() < 0.002, "joint {i}: {got} vs {q}");
    }
    assert!(chain.goal_log().is_empty(), "nothing written");
    let _ = std::fs::remove_dir_all(&dir);
}
