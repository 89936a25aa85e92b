//! `ibvsd home` / `ibvsd park` / `ibvsd gripper` against the mock XM430
//! chain on a real pty (real time: the mock's position-mode trapezoid runs
//! on the monotonic clock): the moves end within 0.01 rad of the configured
//! poses, leave the joints in velocity mode with torque on, and a pose
//! whose path would take the camera into the table is refused before
//! anything moves.

use std::sync::Arc;

use ibvs_sim::servos::{ChainConfig, GoalItem, MockChain, ticks_to_rad};
use ibvsd::bringup::motion::{self, MoveSettings};
use ibvsd::clock::MonotonicClock;
use ibvsd::config::Config;

use crate::common::ibvsd_ok;

const IDS: [u8; 4] = [11, 12, 13, 14];

fn chain(q0: [f64; 4]) -> MockChain {
    let cfg = ChainConfig {
        initial_angles: q0.to_vec(),
        ..ChainConfig::default()
    };
    MockChain::spawn(cfg, Arc::new(MonotonicClock)).expect("mock chain spawns")
}

/// Fast profile so the test takes seconds; the real default is 0.3 rad/s.
fn config() -> Config {
    let mut c = Config::default();
    c.robot.homing_speed = 1.5;
    c.robot.homing_acceleration = 4.0;
    c.robot.homing_timeout_s = 20.0;
    c.validate("test").unwrap();
    c
}

fn true_angles(chain: &MockChain) -> [f64; 4] {
    IDS.map(|id| ticks_to_rad(chain.servo_snapshot(id).unwrap().position_ticks))
}

fn assert_velocity_mode(chain: &MockChain) {
    for id in IDS {
        let s = chain.servo_snapshot(id).unwrap();
        assert_eq!(s.operating_mode, 1, "servo {id} back in velocity mode");
        assert!(s.torque_enabled, "servo {id} holds");
        assert_eq!(s.goal_velocity, 0, "servo {id}");
    }
}

#[test]
fn home_then_park_end_within_0_01_rad_of_the_targets() {
    let chain = chain([0.1, 0.2, -0.3, 1.2]);
    let cfg = config();
    let settings = MoveSettings::from_config(&cfg);
    let r = motion::move_to(
        chain.tty_path(),
        &cfg,
        "robot.home",
        &cfg.robot.home,
        &settings,
    )
    .unwrap();
    let q = true_angles(&chain);
    let err: Vec<f64> = (0..4).map(|i| (q[i] - cfg.robot.home[i]).abs()).collect();
    eprintln!(
        "home: true joint errors {err:?} rad, reported {:?}, {:.2} s",
        r.errors,
        r.elapsed.as_secs_f64()
    );
    assert!(err.iter().all(|e| *e < 0.01), "home errors {err:?}");
    assert_velocity_mode(&chain);
    // Slow profile: the goal positions were written once each, in position
    // mode, not as a stream of velocity goals.
    let log = chain.goal_log();
    for id in IDS {
        assert_eq!(
            log.iter()
                .filter(|g| g.id == id && g.item == GoalItem::Position)
                .count(),
            1
        );
    }

    // Park through the binary, on the same pty.
    let dir = std::env::temp_dir().join(format!("ibvsd-bringup-home-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("robot.toml");
    std::fs::write(
        &file,
        "[robot]\nhoming_speed = 1.5\nhoming_acceleration = 4.0\n[servo]\nbackend = \"serial\"\n",
    )
    .unwrap();
    let (config, port) = (file.to_str().unwrap(), chain.tty_path().to_str().unwrap());
    let out = ibvsd_ok(&["park", "--config", config, "--port", port]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("arrived"), "{text}");
    let q = true_angles(&chain);
    let err: Vec<f64> = (0..4).map(|i| (q[i] - cfg.robot.park[i]).abs()).collect();
    eprintln!("park: true joint errors {err:?} rad");
    assert!(err.iter().all(|e| *e < 0.01), "park errors {err:?}");
    assert_velocity_mode(&chain);

    // The gripper opens in current-based position mode.
    ibvsd_ok(&["gripper", "open", "--config", config, "--port", port]);
    let g = chain.servo_snapshot(15).unwrap();
    assert_eq!(
        (g.operating_mode, g.goal_position),
        (5, cfg.servo.gripper_open_ticks)
    );
    assert!(
        (g.position_ticks - f64::from(cfg.servo.gripper_open_ticks)).abs() < 2.0,
        "{}",
        g.position_ticks
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_pose_through_the_table_is_refused_before_anything_moves() {
    let chain = chain([0.0, 0.0, -0.4, 1.6]);
    let cfg = config();
    // Arm stretched forward and pitched down: the camera would hit the table.
    let bad = [0.0, 1.4, 0.3, 1.5];
    let e = motion::move_to(
        chain.tty_path(),
        &cfg,
        "robot.park",
        &bad,
        &MoveSettings::from_config(&cfg),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("robot.park") && e.contains("min_camera_height"),
        "{e}"
    );
    let outside = [0.0, 0.0, 0.0, 2.5];
    let e = motion::move_to(
        chain.tty_path(),
        &cfg,
        "robot.home",
        &outside,
        &MoveSettings::from_config(&cfg),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("robot.home[3]"), "{e}");
    assert!(
        !chain
            .goal_log()
            .iter()
            .any(|g| g.item == GoalItem::Position && g.applied && g.id != 15)
    );
    for id in IDS {
        assert_eq!(
            chain.servo_snapshot(id).unwrap().operating_mode,
            3,
            "untouched (factory mode)"
        );
    }
}
