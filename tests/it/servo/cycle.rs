//! Driver ↔ mock chain over a real pty, in lockstep: start-up, 1000 control
//! cycles with positions integrating as commanded, clamping, health, stop.

use crate::common::servo::*;
use ibvs_sim::servos::{ChainConfig, GoalSource};
use ibvsd::servo::units::{RAD_PER_TICK, VELOCITY_UNIT_RAD_S};
use ibvsd::servo::{BusError, DynamixelBus, DynamixelConfig, JointBus};

const JOINTS: [u8; 4] = [11, 12, 13, 14];

#[test]
fn start_up_configures_every_servo() {
    let (_clock, chain) = chain_with(ChainConfig {
        return_delay: 250, // factory value: the driver must set 0
        ..ChainConfig::default()
    });
    let bus = DynamixelBus::open(driver_cfg(&chain)).expect("start-up succeeds");
    assert_eq!(bus.velocity_limits(), [200; 4], "read back from the mock");
    assert_eq!(bus.goal_ceilings(), [199; 4], "strictly below the limit");
    for id in JOINTS {
        let s = chain.servo_snapshot(id).unwrap();
        assert!(s.torque_enabled, "servo {id} torque on");
        assert_eq!(s.operating_mode, 1, "servo {id} velocity mode");
        assert_eq!(s.return_delay, 0, "servo {id} return delay");
        assert_eq!(s.watchdog, 5, "servo {id}: 100 ms watchdog = 5 × 20 ms");
        assert_eq!(s.goal_velocity, 0);
    }
    let g = chain.servo_snapshot(15).unwrap();
    assert_eq!(
        g.operating_mode, 5,
        "gripper in current-based position mode"
    );
    assert!(g.torque_enabled);
    assert_eq!(
        g.watchdog, 0,
        "gripper not in per-cycle traffic: no watchdog"
    );
    drop(bus);
    chain.shutdown();
}

/// Joint rates on the velocity grid (integer register units), so the
/// expected integral is exact up to the mock's tick rounding.
fn units_at(k: usize, j: usize) -> i32 {
    let t = k as f64 * DT.as_secs_f64();
    let amp = [40.0, 25.0, -30.0, 50.0][j];
    let freq = [0.5, 0.8, 0.3, 1.1][j];
    (amp * (std::f64::consts::TAU * freq * t + j as f64).sin()).round() as i32
}

#[test]
fn thousand_lockstep_cycles_integrate_as_commanded() {
    let init = [0.3, -0.2, 0.4, 0.1];
    let (clock, chain) = chain_with(ChainConfig {
        initial_angles: init.to_vec(),
        ..ChainConfig::default()
    });
    // Non-trivial calibration: the driver must apply it both ways.
    let sign = [1.0, -1.0, -1.0, 1.0];
    let offset = [0.0, 0.25, -0.1, 0.05];
    let cfg = DynamixelConfig {
        joint_sign: sign,
        joint_offset: offset,
        ..driver_cfg(&chain)
    };
    let mut bus = DynamixelBus::open(cfg).unwrap();

    // Expected joint angles: sign·servo + offset, integrating the commands.
    let mut expected: [f64; 4] = std::array::from_fn(|j| sign[j] * init[j] + offset[j]);
    let tol = 1.01 * RAD_PER_TICK; // Present Position is whole ticks
    let mut worst = 0.0f64;
    for k in 0..1000 {
        let st = bus
            .read_state()
            .unwrap_or_else(|e| panic!("cycle {k}: {e}"));
        for (j, want_q) in expected.iter().enumerate() {
            let err = (st.q[j] - want_q).abs();
            worst = worst.max(err);
            assert!(
                err <= tol,
                "cycle {k} joint {}: q {} vs ∫q̇dt {want_q}",
                j + 1,
                st.q[j],
            );
            if k > 0 {
                // Present Velocity is the previous command (infinite accel).
                let want = f64::from(units_at(k - 1, j)) * VELOCITY_UNIT_RAD_S;
                assert!(
                    (st.qdot[j] - want).abs() < 1e-9,
                    "cycle {k} joint {} q̇",
                    j + 1
                );
            }
        }
        let qdot: [f64; 4] =
            std::array::from_fn(|j| f64::from(units_at(k, j)) * VELOCITY_UNIT_RAD_S);
        bus.write_velocities(&qdot)
            .unwrap_or_else(|e| panic!("cycle {k} write: {e}"));
        // The servo sees sign-flipped register values for flipped joints.
        if k % 97 == 0 {
            for (j, id) in JOINTS.iter().enumerate() {
                let s = chain.servo_snapshot(*id).unwrap();
                assert_eq!(
                    s.goal_velocity,
                    sign[j] as i32 * units_at(k, j),
                    "cycle {k} id {id}"
                );
            }
        }
        clock.advance(DT);
        for j in 0..4 {
            expected[j] += qdot[j] * DT.as_secs_f64();
        }
    }
    println!("1000 cycles: worst |q − ∫q̇dt| = {worst:.2e} rad (1 tick = {RAD_PER_TICK:.2e})");
    assert_eq!(bus.stats().total_failures, 0);

    // The mock's own model agrees with ∫q̇dt (not just the driver's reading).
    for (j, id) in JOINTS.iter().enumerate() {
        let s = chain.servo_snapshot(*id).unwrap();
        let servo_rad = (s.position_ticks - 2048.0) * RAD_PER_TICK;
        let joint = sign[j] * servo_rad + offset[j];
        assert!(
            (joint - expected[j]).abs() < 1e-6,
            "id {id}: model {joint} vs {}",
            expected[j]
        );
    }

    bus.stop().unwrap();
    clock.advance(DT);
    let log = chain.goal_log();
    for id in JOINTS {
        let s = chain.servo_snapshot(id).unwrap();
        assert_eq!(s.goal_velocity, 0, "servo {id} goal after stop");
        assert_eq!(s.present_velocity, 0, "servo {id} stopped");
        assert!(s.torque_enabled, "torque stays on by default");
        let last = last_velocity_goal(&log, id).unwrap();
        assert_eq!(
            (last.value, last.applied, last.source),
            (0, true, GoalSource::Wire)
        );
        assert_eq!(
            wire_velocity_goals(&log, id).len(),
            1 + 1000 + 1,
            "start-up zero + cycles + stop"
        );
        assert!(
            log.iter().filter(|r| r.id == id).all(|r| r.applied),
            "no goal of {id} refused"
        );
    }
    chain.shutdown();
}

#[test]
fn goals_are_clamped_below_the_velocity_limit() {
    let (_clock, chain) = chain();
    let mut bus = DynamixelBus::open(DynamixelConfig {
        velocity_margin: 0.1,
        ..driver_cfg(&chain)
    })
    .unwrap();
    assert_eq!(bus.goal_ceilings(), [180; 4]);
    // Joint 2 asks for 4× its ceiling: the whole vector scales by 1/4.
    let u = VELOCITY_UNIT_RAD_S;
    bus.write_velocities(&[40.0 * u, -720.0 * u, 100.0 * u, 0.0])
        .unwrap();
    let log = chain.goal_log();
    let got: Vec<(i32, bool)> = JOINTS
        .iter()
        .map(|id| {
            last_velocity_goal(&log, *id)
                .map(|r| (r.value, r.applied))
                .unwrap()
        })
        .collect();
    assert_eq!(got, [(10, true), (-180, true), (25, true), (0, true)]);
    // A non-finite goal is refused by the driver and zero is sent instead.
    match bus.write_velocities(&[0.1, 0.1, f64::NAN, 0.1]) {
        Err(BusError::InvalidGoal { id: 13, .. }) => {}
        other => panic!("expected InvalidGoal for servo 13, got {other:?}"),
    }
    for id in JOINTS {
        assert_eq!(chain.servo_snapshot(id).unwrap().goal_velocity, 0);
    }
    chain.shutdown();
}

#[test]
fn health_gripper_and_torque_off_on_stop() {
    let (_clock, chain) = chain();
    let cfg = DynamixelConfig {
        torque_off_on_stop: true,
        ..driver_cfg(&chain)
    };
    let (open, closed) = (cfg.gripper_open_ticks, cfg.gripper_closed_ticks);
    let mut bus = DynamixelBus::open(cfg).unwrap();
    let h = bus.health().unwrap();
    for (i, id) in JOINTS.iter().enumerate() {
        assert_eq!(h[i].id, *id);
        assert_eq!(h[i].hardware_error, 0);
        assert_eq!(h[i].bus_watchdog, 5);
        assert!(h[i].torque_enabled);
        assert!((h[i].voltage - 12.0).abs() < 1e-9, "mock reports 12.0 V");
        assert_eq!(h[i].temperature, 32.0);
    }
    bus.gripper(true).unwrap();
    assert_eq!(chain.servo_snapshot(15).unwrap().goal_position, open);
    bus.gripper(false).unwrap();
    assert_eq!(chain.servo_snapshot(15).unwrap().goal_position, closed);
    bus.stop().unwrap();
    for id in JOINTS {
        let s = chain.servo_snapshot(id).unwrap();
        assert_eq!(s.goal_velocity, 0);
        assert!(!s.torque_enabled, "torque_off_on_stop");
    }
    let h = bus.health().unwrap();
    assert!(h.iter().all(|s| !s.torque_enabled));
    chain.shutdown();
}

/// Present Velocity −1 (`FF FF FF FF`) followed by a Present Position whose
/// low byte is `FD` is byte-stuffed on the wire (`FF FF FD FD`).
/// dynamixel2 0.9.1's unstuffer misses it after a run of three `FF`; the
/// driver's own status reader must not.
#[test]
fn stuffed_reply_after_ff_run_is_decoded() {
    let ticks = 0x08FD; // 2301: low byte FD
    let angle = f64::from(ticks - 2048) * RAD_PER_TICK;
    let (clock, chain) = chain_with(ChainConfig {
        initial_angles: vec![angle, 0.0, 0.0, 0.0],
        ..ChainConfig::default()
    });
    let mut bus = DynamixelBus::open(driver_cfg(&chain)).unwrap();
    bus.write_velocities(&[-VELOCITY_UNIT_RAD_S, 0.0, 0.0, 0.0])
        .unwrap();
    clock.advance(DT); // moves 0.08 tick: Present Position stays 2301
    let st = bus.read_state().expect("stuffed reply decodes");
    assert!((st.q[0] - angle).abs() < 1e-12);
    assert!((st.qdot[0] + VELOCITY_UNIT_RAD_S).abs() < 1e-12);
    drop(bus);

    // The upstream parser on the same bytes (documents why the driver has
    // its own reader): the reply comes out one byte too long.
    let mut raw = dynamixel2::Bus::open(chain.tty_path(), 1_000_000).unwrap();
    let mut lens = Vec::new();
    raw.sync_read_cb(&[11], 128, 8, |r| {
        lens.push(r.map(|r| r.data.len()).map_err(|e| e.to_string()))
    })
    .unwrap();
    println!("dynamixel2 0.9.1 sync_read_cb on the stuffed reply: {lens:?}");
    chain.shutdown();
}

/// Without `verify_goals` (the real-bus default), `stop` still reads the
/// zero back, so it is confirmed in the servo, not assumed.
#[test]
fn stop_is_confirmed_even_without_verify_goals() {
    let (_clock, chain) = chain();
    let mut bus = DynamixelBus::open(DynamixelConfig {
        verify_goals: false,
        ..driver_cfg(&chain)
    })
    .unwrap();
    bus.write_velocities(&[0.3, -0.3, 0.3, -0.3]).unwrap();
    bus.stop().unwrap();
    for id in JOINTS {
        assert_eq!(
            chain.servo_snapshot(id).unwrap().goal_velocity,
            0,
            "servo {id}"
        );
    }
    // With servo 13 gone the confirmation fails and names it.
    chain.faults().unplug(13);
    match bus.stop() {
        Err(BusError::Timeout { id: 13 }) => {}
        other => panic!("expected Timeout for 13, got {other:?}"),
    }
    chain.shutdown();
}
