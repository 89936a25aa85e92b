//! `JointBus` conformance: the servo chain as the control loop uses it.
//! Joint states are finite; a commanded rate goes out (or, in a dry run,
//! nothing is written at all); a non-finite rate is refused naming the
//! joint's servo and zero goes out instead; `stop` leaves zero goals;
//! health names the joint servos in joint order, and its pieces agree with
//! the whole; re-arming the watchdog and recovering succeed on a healthy
//! chain.
//!
//! Implementations: the Dynamixel driver and the dry-run bus on the mock
//! chain (a real pty, the mock's own record as the oracle). With the
//! `hardware-tests` feature and `IBVSD_SERIAL_PATH` set (a U2D2 with the
//! arm's XM430s at ids 11–14, 1 Mbps), the Dynamixel suite runs on real
//! servos too, commanding at most 0.05 rad/s for 0.2 s (~0.6°, well inside
//! the joint limits from any pose the arm can rest in):
//! `IBVSD_SERIAL_PATH=/dev/ttyUSB0 cargo test --features hardware-tests
//! --test it conformance::joint_bus -- --test-threads=1`.

use std::time::Duration;

use ibvs_sim::servos::{GoalItem, GoalSource, MockChain};
use ibvsd::servo::{
    BusError, DryRunBus, DynamixelBus, HEALTH_PARTS, JointBus, N_JOINTS, ServoHealth,
};

use crate::common::servo::{chain, driver_cfg, last_velocity_goal};

const IDS: [u8; N_JOINTS] = [11, 12, 13, 14];
/// The gentlest rate of the suite, rad/s (about 2 register units).
const SLOW: f64 = 0.05;

/// What the suite can check beyond the trait's own answers.
enum Oracle<'a> {
    /// The mock's record: every goal the servos received.
    Mock {
        chain: &'a MockChain,
        /// The bus writes goals (false: the dry run, which writes nothing).
        writes: bool,
    },
    /// Real servos: only what they answer.
    #[allow(dead_code)]
    Hardware,
}

impl Oracle<'_> {
    /// The Goal Velocity register of each joint, as the mock holds it.
    fn goals(&self) -> Option<[i32; N_JOINTS]> {
        match self {
            Oracle::Mock { chain, .. } => {
                Some(IDS.map(|id| chain.servo_snapshot(id).expect("joint servo").goal_velocity))
            }
            Oracle::Hardware => None,
        }
    }
}

/// Control cycles the slow rate is held for (0.2 s at 5 ms).
const CYCLES: usize = 40;

/// `tick` waits one 5 ms period (steps the mock's clock, or sleeps).
fn suite(bus: &mut dyn JointBus, oracle: &Oracle<'_>, tick: &dyn Fn(Duration)) {
    let js = bus.read_state().expect("read_state");
    assert!(js.q.iter().chain(&js.qdot).all(|v| v.is_finite()), "{js:?}");

    let rate = [SLOW, -SLOW, SLOW, -SLOW];
    // Written every period, as the loop does (it also feeds the servos'
    // bus watchdog).
    for _ in 0..CYCLES {
        bus.write_velocities(&rate).expect("write");
        tick(Duration::from_millis(5));
    }
    if let Oracle::Mock { chain, writes } = oracle {
        let sent = IDS.map(|id| last_velocity_goal(&chain.goal_log(), id).map(|r| r.value));
        if *writes {
            for (id, g) in IDS.iter().zip(sent) {
                assert!(g.is_some_and(|g| g != 0), "servo {id}: goal {g:?}");
            }
        } else {
            let wire = chain
                .goal_log()
                .iter()
                .filter(|r| r.source == GoalSource::Wire)
                .count();
            assert_eq!(wire, 0, "a dry run writes nothing");
        }
    }

    // A corrupt command: refused, naming the first bad joint's servo.
    match bus.write_velocities(&[0.0, f64::NAN, 0.0, 0.0]) {
        Err(BusError::InvalidGoal { id, .. }) => assert_eq!(id, 12),
        Ok(()) if matches!(oracle, Oracle::Mock { writes: false, .. }) => {}
        other => panic!("a NaN rate was not refused: {other:?}"),
    }
    if let (Some(goals), Oracle::Mock { writes: true, .. }) = (oracle.goals(), oracle) {
        assert_eq!(goals, [0; N_JOINTS], "zero went out instead");
    }

    bus.stop().expect("stop");
    if let (Some(goals), Oracle::Mock { writes: true, .. }) = (oracle.goals(), oracle) {
        assert_eq!(goals, [0; N_JOINTS]);
    }

    let health = bus.health().expect("health");
    assert_eq!(health.map(|h| h.id), IDS, "joint order");
    assert!(health.iter().all(|h| h.hardware_error == 0), "{health:?}");
    let mut parts = [ServoHealth::default(); N_JOINTS];
    for part in 0..HEALTH_PARTS {
        bus.health_part(part, &mut parts).expect("health part");
    }
    for (p, h) in parts.iter().zip(&health) {
        assert_eq!(
            (p.id, p.torque_enabled, p.hardware_error, p.bus_watchdog),
            (h.id, h.torque_enabled, h.hardware_error, h.bus_watchdog),
            "the pieces agree with the whole"
        );
    }

    bus.arm_watchdog().expect("arm_watchdog");
    bus.recover().expect("recover");
    bus.stop().expect("stop after recover");
}

#[test]
fn dynamixel_bus_on_the_mock_conforms() {
    let (clock, chain) = chain();
    let mut bus = DynamixelBus::open(driver_cfg(&chain)).expect("start-up");
    let tick = |d: Duration| clock.advance(d);
    suite(
        &mut bus,
        &Oracle::Mock {
            chain: &chain,
            writes: true,
        },
        &tick,
    );
    assert!(
        chain
            .goal_log()
            .iter()
            .any(|r| r.item == GoalItem::Velocity && r.value != 0),
        "the slow rate reached the servos"
    );
    drop(bus);
    chain.shutdown();
}

#[test]
fn dry_run_bus_on_the_mock_conforms() {
    let (clock, chain) = chain();
    let mut bus = DryRunBus::open(&driver_cfg(&chain)).expect("open");
    let tick = |d: Duration| clock.advance(d);
    suite(
        &mut bus,
        &Oracle::Mock {
            chain: &chain,
            writes: false,
        },
        &tick,
    );
    assert_eq!(
        bus.suppressed() as usize,
        CYCLES + 1,
        "every write was dropped"
    );
    drop(bus);
    chain.shutdown();
}

#[cfg(feature = "hardware-tests")]
#[test]
fn dynamixel_bus_on_real_servos_conforms() {
    let Some(port) = std::env::var_os("IBVSD_SERIAL_PATH") else {
        eprintln!("SKIPPED: set IBVSD_SERIAL_PATH to the U2D2's serial device");
        return;
    };
    let cfg = ibvsd::servo::DynamixelConfig {
        port: port.into(),
        verify_goals: true,
        ..ibvsd::servo::DynamixelConfig::default()
    };
    let mut bus = DynamixelBus::open(cfg).expect("start-up on the real chain");
    suite(&mut bus, &Oracle::Hardware, &std::thread::sleep);
}
