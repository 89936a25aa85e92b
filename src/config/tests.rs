//! Unit tests of parsing and validation.

use super::*;

fn parse(text: &str) -> Result<Config, ConfigError> {
    Config::from_str(text, "test.toml")
}

/// Parse `text` expecting an `Invalid` error at `path` whose reason
/// contains `reason`.
#[track_caller]
fn invalid(text: &str, path: &str, reason: &str) {
    match parse(text) {
        Err(ConfigError::Invalid {
            file,
            path: p,
            reason: r,
            ..
        }) => {
            assert_eq!(file, "test.toml");
            assert_eq!(p, path, "reason: {r}");
            assert!(r.contains(reason), "reason {r:?} lacks {reason:?}");
        }
        other => panic!("expected Invalid at {path}, got {other:?}"),
    }
}

#[test]
fn empty_file_is_the_default_config_and_valid() {
    let c = parse("").unwrap();
    assert_eq!(c, Config::default());
    assert_eq!(c.control_loop.rate_hz, 200.0);
    assert_eq!(c.servo.ids, [11, 12, 13, 14]);
    assert_eq!(c.control_loop.period(), std::time::Duration::from_millis(5));
}

#[test]
fn embedded_sim_config_has_the_papers_numbers() {
    let c = Config::embedded_sim().unwrap();
    let k = &c.camera.intrinsics;
    assert_eq!(
        (k.fx, k.fy, k.u0, k.v0),
        (686.015, 681.838, 617.930, 366.566)
    );
    assert_eq!((k.width, k.height), (1280, 720));
    assert_eq!(
        c.ibvs.desired,
        DesiredFeatures::Joints([0.0, 0.0, -0.4, 1.6])
    );
    assert_eq!(c.ibvs.gain, Gain::Constant(1.0));
    assert_eq!(c.control_loop.rate_hz, 200.0);
    // Table I as written in the file equals the computed defaults.
    assert_eq!(c.robot.dh, RobotConfig::default().dh);
    assert_eq!(c.robot.joint_limits, RobotConfig::default().joint_limits);
    // The network's 320×180 sees the intrinsics scaled by 1/4 (the
    // reference vectors' values).
    let [w, h] = c.camera.image_size();
    let s = k.scaled_to(w, h);
    assert_eq!(
        (s.fx, s.fy, s.u0, s.v0),
        (171.50375, 170.4595, 154.4825, 91.6415)
    );
}

#[test]
fn left_half_crop_halves_the_width() {
    let c = parse(
        "[camera]\nsource = \"v4l2\"\nwidth = 2560\nheight = 720\ncrop = \"left-half\"\n\
         [detector]\nkind = \"quad\"\n[servo]\nbackend = \"serial\"\n",
    )
    .unwrap();
    assert_eq!(c.camera.image_size(), [1280, 720]);
}

#[test]
fn forgotten_crop_of_a_stereo_frame_is_caught() {
    invalid(
        "[camera]\nsource = \"v4l2\"\nwidth = 2560\nheight = 720\n[detector]\nkind = \"quad\"\n\
         [servo]\nbackend = \"serial\"\n",
        "camera.intrinsics",
        "2560×720",
    );
}

#[test]
fn rate_range() {
    invalid("[loop]\nrate_hz = 0\n", "loop.rate_hz", "(0, 1000]");
    invalid("[loop]\nrate_hz = 1000.5\n", "loop.rate_hz", "(0, 1000]");
    // 1 kHz needs a bus that carries a cycle in 500 µs: not 1 Mbps (1.28 ms).
    invalid(
        "[loop]\nrate_hz = 1000\n[servo]\ncycle_deadline_us = 500\n",
        "servo.baud",
        "faster baud",
    );
    assert!(
        parse("[loop]\nrate_hz = 1000\n[servo]\nbaud = 4000000\ncycle_deadline_us = 500\n").is_ok()
    );
    invalid("[loop]\nrt_priority = 100\n", "loop.rt_priority", "[0, 99]");
    invalid(
        "[loop]\ncpu_affinity = []\n",
        "loop.cpu_affinity",
        "at least one",
    );
    invalid(
        "[loop]\ncpu_affinity = [1, 1]\n",
        "loop.cpu_affinity[1]",
        "twice",
    );
}

#[test]
fn non_finite_values_anywhere_are_rejected() {
    invalid("[ibvs]\ngain = nan\n", "ibvs.gain", "finite");
    invalid("[sim]\nq0 = [0.1, inf, 0, 1]\n", "sim.q0[1]", "finite");
    invalid(
        "[camera.intrinsics]\nfx = 1\nfy = 1\nu0 = 1\nv0 = -nan\nwidth = 2\nheight = 2\n",
        "camera.intrinsics.v0",
        "finite",
    );
    invalid(
        "[[robot.dh]]\na=0\nalpha=0\nd=0\ntheta_offset=0\n[[robot.dh]]\na=0\nalpha=0\nd=0\n\
         theta_offset=0\n[[robot.dh]]\na=0\nalpha=0\nd=0\ntheta_offset=0\n[[robot.dh]]\n\
         a=0\nalpha=0\nd=nan\ntheta_offset=0\n",
        "robot.dh[3].d",
        "finite",
    );
}

#[test]
fn validation_errors_point_at_the_line_or_say_default() {
    let e = parse("[servo]\nids = [11,\n  12, 12, 14]\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::Invalid { location: Some(l), defaulted: false, .. }
        if l.line == 3 && l.column == 7),
        "{e}"
    );
    assert!(
        e.to_string()
            .starts_with("test.toml:3:7: servo.ids[2]: invalid value"),
        "{e}"
    );
    // rate_hz = 500 makes the default cycle deadline (3000 µs) too long.
    let e = parse("[loop]\nrate_hz = 500\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::Invalid { location: None, defaulted: true, path, .. }
        if path == "servo.cycle_deadline_us"),
        "{e}"
    );
    assert!(e.to_string().contains("this is its default"), "{e}");
}

#[test]
fn gains() {
    invalid("[ibvs]\ngain = 0\n", "ibvs.gain", "> 0");
    invalid("[ibvs]\ngain = -1.0\n", "ibvs.gain", "> 0");
    let c = parse("[ibvs]\ngain = 2\n").unwrap();
    assert_eq!(c.ibvs.gain, Gain::Constant(2.0));
    let c = parse("[ibvs]\ngain = { lambda_0 = 4, lambda_inf = 0.4, slope_0 = 30 }\n").unwrap();
    let Gain::Adaptive(a) = c.ibvs.gain else {
        panic!("not adaptive")
    };
    assert_eq!(c.ibvs.gain.value(0.0), a.lambda_0);
    assert!((c.ibvs.gain.value(1e6) - a.lambda_inf).abs() < 1e-12);
    // The slope at zero error is -slope_0.
    let d = (c.ibvs.gain.value(1e-6) - c.ibvs.gain.value(0.0)) / 1e-6;
    assert!((d + 30.0).abs() < 1e-3, "slope {d}");
    invalid(
        "[ibvs]\ngain = { lambda_0 = 0.1, lambda_inf = 0.4, slope_0 = 30 }\n",
        "ibvs.gain.lambda_0",
        "> lambda_inf",
    );
    let e = parse("[ibvs]\ngain = { lambda_0 = 4, lambda_inf = 0.4 }\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::WrongType { path, message, .. }
        if path == "ibvs.gain" && message.contains("slope_0")),
        "{e}"
    );
    let e = parse("[ibvs]\ngain = { lambda_0 = 4, lambda_inf = 0.4, slope_0 = 1, x = 1 }\n")
        .unwrap_err();
    assert!(
        matches!(&e, ConfigError::UnknownKey { path, .. } if path == "ibvs.gain.x"),
        "{e}"
    );
    let e = parse("[ibvs]\ngain = \"fast\"\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::WrongType { path, .. } if path == "ibvs.gain"),
        "{e}"
    );
}

const CORNERS: &str = "[ibvs]\ndepth = { constant = { z = 0.3 } }\n[ibvs.desired]\ncorners = ";

#[test]
fn desired_corners() {
    let ok = format!("{CORNERS}[[500, 300], [780, 302], [778, 500], [502, 498]]\n");
    let c = parse(&ok).unwrap();
    assert!(matches!(c.ibvs.desired, DesiredFeatures::Corners(k) if k[2] == [778.0, 500.0]));
    invalid(
        &format!("{CORNERS}[[500, 300], [1290, 302], [778, 500], [502, 498]]\n"),
        "ibvs.desired.corners[1]",
        "outside the 1280×720 image",
    );
    invalid(
        &format!("{CORNERS}[[500, 300], [502, 498], [778, 500], [780, 302]]\n"),
        "ibvs.desired.corners",
        "clockwise",
    );
    invalid(
        &format!("{CORNERS}[[780, 302], [778, 500], [502, 498], [500, 300]]\n"),
        "ibvs.desired.corners",
        "TL, TR, BR, BL",
    );
    let e = parse(&format!("{CORNERS}[[500, 300], [780, 302], [778, 500]]\n")).unwrap_err();
    assert!(
        matches!(&e, ConfigError::WrongType { path, message, .. }
        if path == "ibvs.desired.corners" && message.contains("exactly 4") && message.contains("got 3")),
        "{e}"
    );
    let e = parse(&format!(
        "{CORNERS}[[500, 300], [780, 302], [778, 500, 1], [1, 2]]\n"
    ))
    .unwrap_err();
    assert!(
        matches!(&e, ConfigError::WrongType { path, .. } if path == "ibvs.desired.corners[2]"),
        "{e}"
    );
    let e =
        parse("[ibvs.desired]\njoints = [0, 0, -0.4, 1.6]\ncorners = [[1,1],[2,1],[2,2],[1,2]]\n")
            .unwrap_err();
    assert!(
        matches!(&e, ConfigError::WrongType { path, message, .. }
        if path == "ibvs.desired" && message.contains("not both")),
        "{e}"
    );
    let e = parse("[ibvs.desired]\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::WrongType { path, .. } if path == "ibvs.desired"),
        "{e}"
    );
}

#[test]
fn desired_depth_needs_desired_joints() {
    let text = "[ibvs]\ndepth = \"desired\"\n[ibvs.desired]\ncorners = \
         [[500, 300], [780, 302], [778, 500], [502, 498]]\n";
    invalid(text, "ibvs.depth", "desired joints");
    assert!(parse("[ibvs]\ndepth = \"desired\"\n").is_ok());
    invalid(
        "[ibvs]\ndepth = { constant = { z = 0 } }\n",
        "ibvs.depth.constant.z",
        "> 0",
    );
    invalid(
        "[ibvs]\ndepth = { plane = { normal = [0, 0, 2], offset = 0 } }\n",
        "ibvs.depth.plane.normal",
        "unit",
    );
    let e = parse("[ibvs]\ndepth = { constant = { z = 0.3, w = 1 } }\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::UnknownKey { path, .. } if path == "ibvs.depth.constant.w"),
        "{e}"
    );
}

#[test]
fn fixed_size_arrays_reject_extra_entries() {
    for (text, path) in [
        ("[sim]\nq0 = [0, 0, -0.4, 1.6, 0]\n", "sim.q0"),
        (
            "[sim]\ntea_bag_size = [0.1, 0.1, 0.1]\n",
            "sim.tea_bag_size",
        ),
        (
            "[robot.camera_mount]\ntranslation = [0, 0, 0, 0]\n",
            "robot.camera_mount.translation",
        ),
        (
            "[robot]\njoint_limits = [[-3, 3], [-1, 1, 2], [-1, 1], [-1, 1]]\n",
            "robot.joint_limits[1]",
        ),
        (
            "[robot.camera_mount]\nrotation = { matrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1, 0]] }\n",
            "robot.camera_mount.rotation.matrix[2]",
        ),
        (
            "[ibvs.depth.plane]\nnormal = [0, 1]\noffset = 0\n",
            "ibvs.depth.plane.normal",
        ),
    ] {
        let e = parse(text).unwrap_err();
        assert!(
            matches!(&e, ConfigError::WrongType { path: p, message, .. }
                if p == path && message.contains("expected exactly")),
            "{text}: {e}"
        );
    }
}

#[test]
fn desired_joints_within_limits() {
    invalid(
        "[ibvs.desired]\njoints = [0, 0, -1.6, 1.6]\n",
        "ibvs.desired.joints[2]",
        "joint 3 limits",
    );
    invalid("[sim]\nq0 = [0, 2, 0, 0]\n", "sim.q0[1]", "joint 2 limits");
}

#[test]
fn robot_tables() {
    let e = parse("[robot]\njoint_signs = [1, -1, -1]\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::WrongType { path, message, .. }
        if path == "robot.joint_signs" && message.contains("got 3")),
        "{e}"
    );
    invalid(
        "[robot]\njoint_signs = [1, -1, -1, 0.5]\n",
        "robot.joint_signs[3]",
        "1 or -1",
    );
    invalid(
        "[robot]\njoint_limits = [[-3, 3], [1.5, -1.5], [-1.5, 1.4], [-1.7, 1.97]]\n",
        "robot.joint_limits[1]",
        "min must be < max",
    );
    invalid(
        "[robot]\nvelocity_limit = 30\n",
        "robot.velocity_limit",
        "<= 24.5",
    );
    let e = parse("[[robot.dh]]\na = 0\nalpha = 0\nd = 0\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::WrongType { path, message, .. }
        if path == "robot.dh[0]" && message.contains("theta_offset")),
        "{e}"
    );
}

#[test]
fn camera_mount_rotation() {
    invalid(
        "[robot.camera_mount]\nrotation = { matrix = [[1, 0, 0], [0, 1, 0], [0, 0, -1]] }\n",
        "robot.camera_mount.rotation.matrix",
        "reflection",
    );
    invalid(
        "[robot.camera_mount]\nrotation = { matrix = [[1, 0, 0], [0, 1, 0], [0, 1, 1]] }\n",
        "robot.camera_mount.rotation.matrix",
        "orthonormal",
    );
    // The default mount written as rpy: R = Rz(0)·Ry(-π/2)·Rx(π)... any
    // rpy is a rotation; check the formula against the matrix form.
    let c = parse(
        "[robot.camera_mount]\nrotation = { rpy = [3.141592653589793, -1.5707963267948966, 0] }\n",
    )
    .unwrap();
    let m = c.robot.camera_mount.rotation.matrix();
    let want = CameraMount::default().rotation.matrix();
    for i in 0..3 {
        for j in 0..3 {
            assert!((m[i][j] - want[i][j]).abs() < 1e-12, "{m:?} vs {want:?}");
        }
    }
}

#[test]
fn servo_bus() {
    invalid(
        "[servo]\nbaud = 1000001\n",
        "servo.baud",
        "not a Dynamixel baud rate",
    );
    invalid(
        "[servo]\nids = [11, 12, 12, 14]\n",
        "servo.ids[2]",
        "used twice",
    );
    invalid(
        "[servo]\nids = [11, 12, 253, 14]\n",
        "servo.ids[2]",
        "[0, 252]",
    );
    invalid("[servo]\ngripper_id = 14\n", "servo.gripper_id", "joint id");
    invalid("[servo]\nprotocol = 1\n", "servo.protocol", "Protocol 2.0");
    invalid(
        "[servo]\nreturn_delay_us = 3\n",
        "servo.return_delay_us",
        "even",
    );
    invalid(
        "[servo]\nbus_watchdog_ms = 50\n",
        "servo.bus_watchdog_ms",
        "multiple of 20",
    );
    invalid(
        "[servo]\nbus_watchdog_ms = 2560\n",
        "servo.bus_watchdog_ms",
        "2540",
    );
    assert!(parse("[servo]\nbus_watchdog_ms = 2540\n").is_ok());
    invalid(
        "[servo]\nbus_watchdog_ms = 0\n",
        "servo.bus_watchdog_ms",
        "allow_no_watchdog",
    );
    assert!(parse("[servo]\nbus_watchdog_ms = 0\nallow_no_watchdog = true\n").is_ok());
    invalid(
        "[loop]\nrate_hz = 10\n[servo]\nbus_watchdog_ms = 80\n",
        "servo.bus_watchdog_ms",
        "trip",
    );
    invalid(
        "[servo]\ncycle_deadline_us = 5000\n",
        "servo.cycle_deadline_us",
        "below the control period",
    );
    let e = parse("[servo]\nids = [11, 12, 13, 300]\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::WrongType { path, .. } if path == "servo.ids[3]"),
        "{e}"
    );
}

#[test]
fn detector_rules() {
    invalid(
        "[camera]\nsource = \"v4l2\"\n[servo]\nbackend = \"serial\"\n[detector]\nkind = \"onnx\"\nmodel = \"\"\n",
        "detector.model",
        "must be a path",
    );
    // Unset: the lookup order finds the installed or the shipped model.
    parse(
        "[camera]\nsource = \"v4l2\"\n[servo]\nbackend = \"serial\"\n[detector]\nkind = \"onnx\"\n",
    )
    .unwrap();
    invalid(
        "[camera]\nsource = \"v4l2\"\n[servo]\nbackend = \"serial\"\n",
        "detector.kind",
        "simulator",
    );
    invalid(
        "[servo]\nbackend = \"serial\"\n[detector]\nkind = \"quad\"\n",
        "camera.source",
        "servo.backend",
    );
    // The truth detector against an external mock (`ibvs-sim servos`): the
    // true pose comes over sim.arm_service, no in-process chain needed.
    let toml = "[servo]\nbackend = \"serial\"\n[detector]\nkind = \"truth\"\n";
    Config::from_str(toml, "external-mock.toml").unwrap();
    invalid(
        "[camera]\nsource = \"replay\"\n",
        "camera.replay_path",
        "needs replay_path",
    );
}

#[test]
fn safety_rules() {
    invalid(
        "[safety]\nmax_joint_speed = [1, 1, 5, 1]\n",
        "safety.max_joint_speed[2]",
        "robot.velocity_limit",
    );
    invalid(
        "[safety]\nmax_corner_jump_px = 0\n",
        "safety.max_corner_jump_px",
        "> 0",
    );
    invalid(
        "[safety]\njoint_limit_margin_rad = 1.5\n",
        "safety.joint_limit_margin_rad",
        "no room",
    );
    invalid("[ctl]\nsocket = \"\"\n", "ctl.socket", "1..=107");
    invalid(
        "[telemetry]\nmax_subscribers = 0\n",
        "telemetry.max_subscribers",
        "[1, 1024]",
    );
}

#[test]
fn unknown_keys_name_the_key() {
    let e = parse("[loop]\nrate_hzz = 200\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::UnknownKey { path, location: Some(l), .. }
        if path == "loop.rate_hzz" && l.line == 2),
        "{e}"
    );
    let e = parse("colour = 1\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::UnknownKey { path, .. } if path == "colour"),
        "{e}"
    );
    let e =
        parse("[[robot.dh]]\na = 0\nalpha = 0\nd = 0\ntheta_offset = 0\ntheta = 1\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::UnknownKey { path, .. } if path == "robot.dh[0].theta"),
        "{e}"
    );
}

#[test]
fn wrong_types_name_the_key_and_line() {
    let e = parse("[loop]\n\nrate_hz = \"fast\"\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::WrongType { path, location: Some(l), .. }
        if path == "loop.rate_hz" && l.line == 3),
        "{e}"
    );
    let e = parse("[camera]\nsource = \"usb\"\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::WrongType { path, message, .. }
        if path == "camera.source" && message.contains("usb")),
        "{e}"
    );
    let e = parse("[loop]\nrt_priority = -1\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::WrongType { path, .. } if path == "loop.rt_priority"),
        "{e}"
    );
}

#[test]
fn syntax_errors_give_line_and_column() {
    let e = parse("[loop]\nrate_hz = 200\n[servo]\nbaud = = 3\n").unwrap_err();
    match &e {
        ConfigError::Syntax {
            location, table, ..
        } => {
            assert_eq!(location.line, 4, "{e}");
            assert_eq!(table, "servo");
        }
        other => panic!("{other:?}"),
    }
    let s = e.to_string();
    assert!(s.starts_with("test.toml:4:"), "{s}");
    // A duplicated key is a TOML error too.
    let e = parse("[loop]\nrate_hz = 200\nrate_hz = 100\n").unwrap_err();
    assert!(
        matches!(&e, ConfigError::Syntax { location, .. } if location.line == 3),
        "{e}"
    );
}

#[test]
fn missing_file_names_the_file() {
    let e = Config::load("/nonexistent/ibvsd.toml").unwrap_err();
    assert!(matches!(e, ConfigError::Read { .. }));
    assert!(e.to_string().contains("/nonexistent/ibvsd.toml"));
}

#[test]
fn resolved_toml_round_trips() {
    for c in [
        Config::default(),
        Config::embedded_sim().unwrap(),
        parse(&format!(
            "{CORNERS}[[500, 300], [780, 302], [778, 500], [502, 498]]\n\
             [loop]\ncpu_affinity = [0, 1]\n[robot.camera_mount]\nrotation = {{ rpy = [0.1, 0.2, 0.3] }}\n\
             [camera.intrinsics]\nfx = 700\nfy = 700\nu0 = 640\nv0 = 360\nwidth = 1280\nheight = 720\ndistortion = [0.1, 0, 0, 0, 0]\n\
             [ctl]\ngroup = \"ibvsd\"\n"
        ))
        .unwrap(),
        parse("[ibvs]\ngain = { lambda_0 = 4, lambda_inf = 0.4, slope_0 = 30 }\ndepth = \"desired\"\n")
            .unwrap(),
    ] {
        let text = c.to_toml_string().unwrap();
        let back = Config::from_str(&text, "resolved").unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(back, c, "{text}");
    }
}

#[test]
fn unset_optionals_are_listed() {
    let c = Config::default();
    assert_eq!(c.unset_optional_keys().len(), 13);
    let c = parse("[ctl]\ngroup = \"ibvsd\"\n[loop]\ncpu_affinity = [1]\n").unwrap();
    let unset = c.unset_optional_keys();
    assert!(!unset.contains(&"ctl.group") && !unset.contains(&"loop.cpu_affinity"));
    assert!(unset.contains(&"detector.model") && unset.contains(&"target"));
}

#[test]
fn target_needs_every_key_and_plausible_values() {
    let t = "[target]\nsize = [0.065, 0.05]\ncentre = [0.27, 0.0, 0.0]\nyaw = 0.3\n";
    let c = parse(t).unwrap();
    assert_eq!(c.target.as_ref().unwrap().yaw, 0.3);
    // Round trip through the resolved TOML.
    let back = Config::from_str(&c.to_toml_string().unwrap(), "resolved").unwrap();
    assert_eq!(back, c);
    let e = parse("[target]\nsize = [0.065, 0.05]\nyaw = 0.0\n").unwrap_err();
    assert!(e.to_string().contains("centre"), "{e}");
    let e = parse(&t.replace("0.065", "-0.065")).unwrap_err();
    assert!(e.to_string().contains("target.size[0]"), "{e}");
    let e = parse(&t.replace("0.27", "3.0")).unwrap_err();
    assert!(e.to_string().contains("target.centre[0]"), "{e}");
}
