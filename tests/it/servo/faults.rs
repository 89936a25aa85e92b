//! Every fault the mock can inject reaches the driver as a typed error
//! naming the servo, within one cycle's deadline (the driver returns with
//! the deadline's error variant instead of dynamixel2's 34 ms-per-reply
//! wait). Wall times are printed, not asserted (noisy VM).

use std::time::{Duration, Instant};

use crate::common::servo::*;
use ibvs_sim::fault::DropMode;
use ibvs_sim::servos::{MockChain, hw_error};
use ibvsd::clock::StepClock;
use ibvsd::servo::{BusError, DynamixelBus, DynamixelConfig, JointBus};

/// Deadline used here: short next to the injected latency, long next to a
/// VM scheduling hiccup so a healthy servo is never blamed.
const DEADLINE_US: u32 = 400_000;

fn setup() -> (StepClock, MockChain, DynamixelBus) {
    let (clock, chain) = chain();
    let bus = DynamixelBus::open(DynamixelConfig {
        cycle_deadline_us: DEADLINE_US,
        failure_budget: 3,
        ..driver_cfg(&chain)
    })
    .expect("start-up");
    (clock, chain, bus)
}

/// One healthy cycle: command, then read.
fn cycle(bus: &mut DynamixelBus, clock: &StepClock) -> Result<(), BusError> {
    bus.write_velocities(&[0.05, -0.05, 0.05, -0.05])?;
    clock.advance(DT);
    bus.read_state().map(drop)
}

/// Time a read and print it.
fn timed_read(bus: &mut DynamixelBus, what: &str) -> BusError {
    let t0 = Instant::now();
    let r = bus.read_state();
    let dt = t0.elapsed();
    let e = r.expect_err("fault must surface as an error");
    println!(
        "{what}: {e} after {:.1} ms (deadline {} ms)",
        dt.as_secs_f64() * 1e3,
        DEADLINE_US / 1000
    );
    e
}

#[test]
fn dropped_reply_is_a_timeout_naming_the_servo_then_recovers() {
    let (clock, chain, mut bus) = setup();
    cycle(&mut bus, &clock).unwrap();
    chain.faults().drop_replies(12, DropMode::Once);
    match timed_read(&mut bus, "dropped reply") {
        BusError::Timeout { id: 12 } => {}
        e => panic!("expected Timeout {{ id: 12 }}, got {e:?}"),
    }
    cycle(&mut bus, &clock).expect("next cycle is clean again");
    assert_eq!(bus.stats().consecutive_failures, 0);
    chain.shutdown();
}

#[test]
fn corrupted_crc_is_a_protocol_error_naming_the_servo() {
    let (clock, chain, mut bus) = setup();
    cycle(&mut bus, &clock).unwrap();
    chain.faults().corrupt_crc(Some(13), 1);
    match timed_read(&mut bus, "corrupt CRC") {
        BusError::Protocol { id: 13, reason } => assert!(reason.contains("CRC"), "{reason}"),
        e => panic!("expected Protocol {{ id: 13 }}, got {e:?}"),
    }
    // Every reply of any servo corrupt: the first one is blamed.
    chain.faults().corrupt_crc(None, 1);
    match timed_read(&mut bus, "corrupt CRC (all)") {
        BusError::Protocol { id: 11, .. } => {}
        e => panic!("expected Protocol {{ id: 11 }}, got {e:?}"),
    }
    chain.faults().corrupt_crc(None, 0);
    cycle(&mut bus, &clock).unwrap();
    chain.shutdown();
}

#[test]
fn unplugged_servo_is_a_timeout_and_the_budget_runs_out() {
    let (clock, chain, mut bus) = setup();
    cycle(&mut bus, &clock).unwrap();
    chain.faults().unplug(14);
    // A sync write has no status: it cannot tell. The read can.
    bus.write_velocities(&[0.0; 4])
        .expect_err("verify_goals reads the goals back and misses 14");
    for n in 2..=3 {
        match timed_read(&mut bus, "unplugged") {
            BusError::Timeout { id: 14 } => {}
            e => panic!("failure {n}: expected Timeout {{ id: 14 }}, got {e:?}"),
        }
    }
    // Fourth failure in a row with a budget of 3: the bus is down.
    match timed_read(&mut bus, "unplugged, budget") {
        BusError::FailureBudgetExhausted {
            consecutive: 4,
            last,
        } => {
            assert!(matches!(*last, BusError::Timeout { id: 14 }));
        }
        e => panic!("expected FailureBudgetExhausted, got {e:?}"),
    }
    chain.faults().replug(14);
    cycle(&mut bus, &clock).expect("replugged");
    chain.shutdown();
}

#[test]
fn hardware_error_is_a_status_error_and_shows_in_health() {
    let (clock, chain, mut bus) = setup();
    cycle(&mut bus, &clock).unwrap();
    chain.faults().inject_hardware_error(12, hw_error::OVERLOAD);
    match timed_read(&mut bus, "hardware error") {
        BusError::Status {
            id: 12,
            hardware_alert: true,
            ..
        } => {}
        e => panic!("expected Status {{ id: 12, hardware_alert }}, got {e:?}"),
    }
    // Health reads through the alert and reports the bits.
    let h = bus.health().expect("health reads despite the alert");
    assert_eq!(h[1].id, 12);
    assert_eq!(h[1].hardware_error, hw_error::OVERLOAD);
    assert!(
        !h[1].torque_enabled,
        "overload shuts the torque off (Shutdown item)"
    );
    assert!(
        h.iter()
            .filter(|s| s.id != 12)
            .all(|s| s.hardware_error == 0 && s.torque_enabled)
    );
    chain.shutdown();
}

#[test]
fn latency_beyond_the_deadline_is_a_timeout_naming_the_servo() {
    let (clock, chain, mut bus) = setup();
    cycle(&mut bus, &clock).unwrap();
    let late = Duration::from_micros(u64::from(DEADLINE_US) * 5);
    chain.faults().set_latency(Some(11), late);
    match timed_read(&mut bus, "latency") {
        BusError::Timeout { id: 11 } => {}
        e => panic!("expected Timeout {{ id: 11 }}, got {e:?}"),
    }
    chain.faults().set_latency(Some(11), Duration::ZERO);
    // Let the late replies drain, then the bus is usable again.
    std::thread::sleep(late + Duration::from_millis(200));
    cycle(&mut bus, &clock).expect("after the latency is gone");
    chain.shutdown();
}

#[test]
fn non_finite_command_names_the_joint_and_sends_zero() {
    let (clock, chain, mut bus) = setup();
    cycle(&mut bus, &clock).unwrap();
    match bus.write_velocities(&[0.1, f64::INFINITY, 0.1, 0.1]) {
        Err(BusError::InvalidGoal { id: 12, .. }) => {}
        other => panic!("expected InvalidGoal {{ id: 12 }}, got {other:?}"),
    }
    let log = chain.goal_log();
    for id in [11, 12, 13, 14] {
        assert_eq!(last_velocity_goal(&log, id).unwrap().value, 0);
    }
    chain.shutdown();
}
