//! Bus Watchdog: a driver that goes quiet (killed daemon, hung thread) lets
//! the servos stop themselves once the watchdog period has passed.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::common::servo::*;
use ibvs_sim::TimeSource;
use ibvs_sim::servos::{ChainConfig, GoalSource, MockChain};
use ibvsd::clock::MonotonicClock;
use ibvsd::servo::units::VELOCITY_UNIT_RAD_S;
use ibvsd::servo::{BusError, DynamixelBus, DynamixelConfig, JointBus};

const JOINTS: [u8; 4] = [11, 12, 13, 14];

#[test]
fn lockstep_watchdog_stops_a_silent_driver_and_start_up_rearms() {
    let (clock, chain) = chain();
    let mut bus = DynamixelBus::open(DynamixelConfig {
        bus_watchdog_ms: 100,
        ..driver_cfg(&chain)
    })
    .unwrap();
    let cmd = [20.0 * VELOCITY_UNIT_RAD_S; 4];
    for _ in 0..10 {
        bus.read_state().unwrap();
        bus.write_velocities(&cmd).unwrap();
        clock.advance(DT);
    }
    // The driver now falls silent (it is kept alive: dropping it would send
    // a zero itself). Last packet the servos heard: the read-back at t_last.
    let t_last = clock.now() - DT;
    clock.advance(Duration::from_millis(80) - DT);
    for id in JOINTS {
        let s = chain.servo_snapshot(id).unwrap();
        assert!(!s.watchdog_tripped, "servo {id}: 80 ms < 100 ms");
        assert_eq!(s.goal_velocity, 20, "servo {id} still driving");
    }
    clock.advance(Duration::from_millis(30));
    let log = chain.goal_log();
    for id in JOINTS {
        let s = chain.servo_snapshot(id).unwrap();
        assert!(s.watchdog_tripped, "servo {id}: 110 ms of silence");
        assert_eq!(s.goal_velocity, 0);
        assert_eq!(s.present_velocity, 0, "servo {id} stopped");
        let trip = log
            .iter()
            .find(|r| r.id == id && r.source == GoalSource::Watchdog)
            .expect("watchdog stop logged");
        assert_eq!(trip.value, 0);
        assert_eq!(
            trip.time,
            t_last + Duration::from_millis(100),
            "servo {id} trip instant"
        );
    }

    // The driver sees the trip: health says −1, goals are refused.
    let h = bus.health().unwrap();
    assert!(h.iter().all(|s| s.bus_watchdog == -1), "{h:?}");
    match bus.write_velocities(&cmd) {
        Err(BusError::GoalRefused {
            id: 11,
            sent: 20,
            read_back: 0,
        }) => {}
        other => panic!("expected GoalRefused for 11, got {other:?}"),
    }
    // Re-running start-up clears the trip (watchdog 0 first) and re-arms it.
    bus.start_up().unwrap();
    bus.write_velocities(&cmd).unwrap();
    for id in JOINTS {
        let s = chain.servo_snapshot(id).unwrap();
        assert!(!s.watchdog_tripped);
        assert_eq!((s.watchdog, s.goal_velocity), (5, 20));
    }
    bus.stop().unwrap();
    chain.shutdown();
}

#[test]
fn watchdog_disabled_keeps_driving() {
    let (clock, chain) = chain();
    let mut bus = DynamixelBus::open(DynamixelConfig {
        bus_watchdog_ms: 0,
        ..driver_cfg(&chain)
    })
    .unwrap();
    bus.write_velocities(&[20.0 * VELOCITY_UNIT_RAD_S; 4])
        .unwrap();
    clock.advance(Duration::from_secs(2));
    for id in JOINTS {
        let s = chain.servo_snapshot(id).unwrap();
        assert_eq!(
            (s.watchdog, s.watchdog_tripped, s.goal_velocity),
            (0, false, 20)
        );
    }
    bus.stop().unwrap();
    chain.shutdown();
}

/// Real time: how long after the last packet does the arm stop? Printed,
/// not asserted (the VM's timer lateness is tens of ms).
#[test]
fn realtime_watchdog_trip_is_measured() {
    let time = Arc::new(MonotonicClock);
    let chain = MockChain::spawn(
        ChainConfig {
            realtime_delays: true,
            ..ChainConfig::default()
        },
        time.clone(),
    )
    .unwrap();
    let mut bus = DynamixelBus::open(DynamixelConfig {
        bus_watchdog_ms: 100,
        ..driver_cfg(&chain)
    })
    .unwrap();
    let mut last = Instant::now();
    let mut last_model = time.now();
    for _ in 0..20 {
        std::thread::sleep(Duration::from_millis(5));
        bus.read_state().unwrap();
        bus.write_velocities(&[20.0 * VELOCITY_UNIT_RAD_S; 4])
            .unwrap();
        (last, last_model) = (Instant::now(), time.now());
    }
    let give_up = last + Duration::from_secs(10);
    let tripped_after = loop {
        let s = chain.servo_snapshot(11).unwrap();
        if s.watchdog_tripped && s.present_velocity == 0 {
            break last.elapsed();
        }
        assert!(Instant::now() < give_up, "watchdog never tripped: {s:?}");
        std::thread::sleep(Duration::from_millis(1));
    };
    let trip = chain
        .goal_log()
        .into_iter()
        .find(|r| r.id == 11 && r.source == GoalSource::Watchdog)
        .unwrap();
    println!(
        "real time, 100 ms watchdog: stop observed {:.1} ms after the driver's last write \
         (model trip {:.1} ms after it)",
        tripped_after.as_secs_f64() * 1e3,
        (trip.time.saturating_sub(last_model)).as_secs_f64() * 1e3,
    );
    drop(bus);
    chain.shutdown();
}
