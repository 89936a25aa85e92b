//! Start-up failures name the servo and the step: a missing id, a latched
//! hardware error and an unusable Velocity Limit against the mock chain;
//! a wrong model number and a refused EEPROM write against a scripted
//! servo on a pty (the mock models a correct XM430 only, so it can neither
//! report another model nor refuse an EEPROM write after torque off).

use std::io::{Read, Write};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::common::servo::*;
use ibvs_sim::servos::protocol::{self, Packet, ParseEvent, Parser, inst};
use ibvs_sim::servos::{ChainConfig, hw_error};
use ibvsd::servo::dynamixel::step;
use ibvsd::servo::{DynamixelBus, DynamixelConfig, OpenError, StartupError};
use serialport::{SerialPort, TTYPort};

fn startup_err(cfg: DynamixelConfig) -> (u8, &'static str, String) {
    match DynamixelBus::open(cfg) {
        Err(OpenError::Startup(StartupError { id, step, reason })) => (id, step, reason),
        other => panic!("expected a start-up error, got {other:?}"),
    }
}

#[test]
fn missing_servo_fails_at_ping() {
    let (_clock, chain) = chain_with(ChainConfig {
        ids: vec![11, 12, 14, 15],
        ..ChainConfig::default()
    });
    let (id, step, reason) = startup_err(driver_cfg(&chain));
    assert_eq!((id, step), (13, step::PING), "{reason}");
    assert!(reason.contains("no reply"), "{reason}");
    chain.shutdown();
}

#[test]
fn latched_hardware_error_fails_before_torque() {
    let (_clock, chain) = chain();
    chain
        .faults()
        .inject_hardware_error(14, hw_error::OVERHEATING);
    let (id, step, reason) = startup_err(driver_cfg(&chain));
    assert_eq!((id, step), (14, step::HARDWARE_ERROR));
    assert!(reason.contains("overheating"), "{reason}");
    chain.shutdown();
}

#[test]
fn zero_velocity_limit_fails_at_velocity_limit() {
    let (_clock, chain) = chain();
    {
        // Misconfigure servo 12's EEPROM through a plain dynamixel2 bus.
        let mut raw = dynamixel2::Bus::open(chain.tty_path(), 1_000_000).unwrap();
        raw.write_u32(12, 44, 0).unwrap();
    }
    let (id, step, _) = startup_err(driver_cfg(&chain));
    assert_eq!((id, step), (12, step::VELOCITY_LIMIT));
    chain.shutdown();
}

#[test]
fn gripper_missing_is_named() {
    let (_clock, chain) = chain_with(ChainConfig {
        ids: vec![11, 12, 13, 14],
        gripper_id: None,
        ..ChainConfig::default()
    });
    let (id, step, _) = startup_err(driver_cfg(&chain));
    assert_eq!((id, step), (15, step::PING));
    // Without a gripper configured the same chain starts.
    DynamixelBus::open(DynamixelConfig {
        gripper_id: None,
        ..driver_cfg(&chain)
    })
    .expect("no gripper, no gripper start-up");
    chain.shutdown();
}

/// A scripted servo: answers each instruction packet with `reply(&packet)`.
struct ScriptedServo {
    path: std::path::PathBuf,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    _slave: TTYPort,
}

impl ScriptedServo {
    fn spawn(reply: impl Fn(&Packet) -> Option<Vec<u8>> + Send + 'static) -> Self {
        let (mut master, slave) = TTYPort::pair().unwrap();
        master.set_timeout(Duration::from_millis(5)).unwrap();
        let path = slave.name().unwrap().into();
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::spawn(move || {
            let mut parser = Parser::new();
            let mut buf = [0u8; 1024];
            while !s.load(Ordering::Acquire) {
                match master.read(&mut buf) {
                    Ok(n) if n > 0 => parser.push(&buf[..n]),
                    _ => continue,
                }
                while let Some(ev) = parser.next_event() {
                    if let ParseEvent::Packet(p) = ev
                        && let Some(bytes) = reply(&p)
                    {
                        let _ = master.write_all(&bytes);
                    }
                }
            }
        });
        Self {
            path,
            stop,
            thread: Some(thread),
            _slave: slave,
        }
    }
}

impl Drop for ScriptedServo {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A single servo 11 of model `model` that refuses writes to `refuse_addr`.
fn scripted(model: u16, refuse_addr: Option<u16>) -> ScriptedServo {
    ScriptedServo::spawn(move |p| {
        if p.id != 11 {
            return None;
        }
        let addr = || u16::from_le_bytes([p.params[0], p.params[1]]);
        Some(match p.instruction {
            inst::PING => {
                let m = model.to_le_bytes();
                protocol::encode_status(11, 0, &[m[0], m[1], 46])
            }
            inst::READ => {
                let len = u16::from_le_bytes([p.params[2], p.params[3]]);
                protocol::encode_status(11, 0, &vec![0; len as usize])
            }
            inst::WRITE if Some(addr()) == refuse_addr => {
                protocol::encode_status(11, protocol::status_error::ACCESS, &[])
            }
            inst::WRITE => protocol::encode_status(11, 0, &[]),
            _ => return None,
        })
    })
}

fn scripted_cfg(s: &ScriptedServo) -> DynamixelConfig {
    DynamixelConfig {
        port: s.path.clone(),
        ..DynamixelConfig::default()
    }
}

#[test]
fn wrong_model_fails_at_model_check() {
    let s = scripted(1060, None); // XL430-W250
    let (id, step, reason) = startup_err(scripted_cfg(&s));
    assert_eq!((id, step), (11, step::MODEL));
    assert!(reason.contains("1060"), "{reason}");
}

#[test]
fn refused_eeprom_write_fails_at_its_step() {
    let s = scripted(1020, Some(9));
    let (id, step, reason) = startup_err(scripted_cfg(&s));
    assert_eq!((id, step), (11, step::RETURN_DELAY));
    assert!(reason.contains("access error"), "{reason}");
    drop(s);
    let s = scripted(1020, Some(11));
    let (id, step, _) = startup_err(scripted_cfg(&s));
    assert_eq!((id, step), (11, step::OPERATING_MODE));
}
