//! `ibvs-sim servos` as its own process publishes the mock arm's true joint
//! state over iceoryx2; this test process reads it through `RemoteArm`
//! (the `ArmState` the simulated camera uses), while driving a joint with
//! raw Protocol 2.0 bytes over the pty.

use std::io::{BufRead, BufReader, Read, Write};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ibvs_sim::arm_service::{ArmSample, RemoteArm};
use ibvs_sim::servos::protocol::{ParseEvent, Parser, encode_instruction, inst};
use ibvs_sim::servos::table::addr;
use ibvs_sim::servos::{ArmState, VELOCITY_UNIT_RPM};

/// Generous: the VM is shared and loaded.
const WAIT: Duration = Duration::from_secs(10);

struct Sim(Child);

impl Drop for Sim {
    fn drop(&mut self) {
        // SAFETY: kill(2) on our own child.
        unsafe { libc::kill(self.0.id() as libc::pid_t, libc::SIGTERM) };
        let _ = self.0.wait();
    }
}

fn start(service: &str, extra: &[&str]) -> (Sim, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_ibvs-sim"))
        .args(["servos", "--arm-service", service])
        .args(extra)
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn ibvs-sim");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    (Sim(child), line.trim().to_string())
}

/// WRITE `value` (little endian, `size` bytes) to `address` of servo `id`
/// and wait for its status packet; returns the status error byte.
fn write(port: &mut serialport::TTYPort, id: u8, address: u16, value: i32, size: usize) -> u8 {
    let mut params = address.to_le_bytes().to_vec();
    params.extend_from_slice(&value.to_le_bytes()[..size]);
    port.write_all(&encode_instruction(id, inst::WRITE, &params))
        .unwrap();
    let mut parser = Parser::new();
    let mut buf = [0u8; 64];
    let deadline = Instant::now() + WAIT;
    while Instant::now() < deadline {
        if let Ok(n) = port.read(&mut buf) {
            parser.push(&buf[..n]);
            while let Some(ev) = parser.next_event() {
                if let ParseEvent::Packet(p) = ev
                    && p.id == id
                {
                    return p.status_error().expect("a status packet");
                }
            }
        }
    }
    panic!("no status from servo {id} for a write to {address}");
}

/// Poll until `pred` holds for the newest sample.
fn wait_until(arm: &RemoteArm, what: &str, pred: impl Fn(&ArmSample) -> bool) -> ArmSample {
    let deadline = Instant::now() + WAIT;
    loop {
        let s = arm.try_latest().expect("receive");
        if let Some(s) = s
            && pred(&s)
        {
            return s;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}: {s:?}"
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn true_state_is_published_and_follows_a_moving_joint() {
    let service = format!("ibvs-sim-test/{}/arm", std::process::id());
    let initial = [0.1, -0.2, 0.3, -0.4];
    let (_sim, tty) = start(&service, &["--angles", "0.1,-0.2,0.3,-0.4"]);
    let arm = RemoteArm::open(&service).expect("open the arm service");

    // Initial angles, gripper excluded, all still.
    let first = arm.wait_for(0, WAIT).expect("a first sample");
    assert_eq!(first.n_joints, 4);
    for (got, want) in first.joint_angles().iter().zip(initial) {
        assert!((got - want).abs() < 1e-9, "{:?}", first.joint_angles());
    }
    assert!(first.joint_velocities().iter().all(|v| *v == 0.0));
    assert_eq!(arm.joint_angles().len(), 4);

    // Sequence and model time advance while the mock runs.
    let later = wait_until(&arm, "later samples", |s| s.sequence >= first.sequence + 10);
    assert!(later.time_ns > first.time_ns, "{first:?} {later:?}");

    // Drive joint 11 in velocity mode with raw bytes over the pty.
    let mut port = serialport::new(&tty, 1_000_000)
        .timeout(Duration::from_millis(5))
        .open_native()
        .unwrap();
    assert_eq!(write(&mut port, 11, addr::OPERATING_MODE, 1, 1), 0);
    assert_eq!(write(&mut port, 11, addr::TORQUE_ENABLE, 1, 1), 0);
    assert_eq!(write(&mut port, 11, addr::GOAL_VELOCITY, 50, 4), 0);
    let w = 50.0 * VELOCITY_UNIT_RPM * std::f64::consts::TAU / 60.0;
    let moving = wait_until(&arm, "joint 11 moving", |s| {
        (s.velocities[0] - w).abs() < 1e-9 && s.angles[0] > initial[0] + 0.01
    });
    // The other joints did not move.
    assert_eq!(&moving.joint_velocities()[1..], &[0.0; 3]);
    for (got, want) in moving.joint_angles()[1..].iter().zip(&initial[1..]) {
        assert!((got - want).abs() < 1e-9);
    }

    // Stop: velocity back to zero and the angle holds.
    assert_eq!(write(&mut port, 11, addr::GOAL_VELOCITY, 0, 4), 0);
    let stopped = wait_until(&arm, "joint 11 stopped", |s| s.velocities[0] == 0.0);
    let held = wait_until(&arm, "newer samples", |s| s.sequence > stopped.sequence + 5);
    assert_eq!(held.angles[0], stopped.angles[0]);
    assert!(held.angles[0] > initial[0] + 0.01);
    // Through the ArmState trait: the same newest angles.
    let via_trait = arm.joint_angles();
    assert_eq!(via_trait.len(), 4);
    assert_eq!(via_trait[0], held.angles[0]);
    assert_eq!(arm.receive_errors(), 0);
}

#[test]
fn no_arm_service_publishes_nothing() {
    let service = format!("ibvs-sim-test/{}/silent", std::process::id());
    let arm = RemoteArm::open(&service).unwrap();
    let (_sim, tty) = start(&service, &["--no-arm-service"]);
    assert!(std::path::Path::new(&tty).exists());
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(arm.latest(), None);
}
