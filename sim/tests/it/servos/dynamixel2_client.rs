//! The daemon's client library (`dynamixel2` 0.9.1) against the mock over
//! the pty: the calls the driver makes, including per-motor errors in the
//! `_cb` sync read and the alert bit.

use std::sync::Arc;
use std::time::Duration;

use dynamixel2::instructions::SyncWriteData;
use dynamixel2::{Bus, ReadError, TransferError};
use ibvs_sim::StepClock;
use ibvs_sim::servos::{ChainConfig, MockChain, hw_error};

#[test]
fn dynamixel2_bus_against_the_mock() {
    let t = Arc::new(StepClock::new());
    let chain = MockChain::spawn(ChainConfig::default(), t.clone()).unwrap();
    let mut bus = Bus::open(chain.tty_path(), 1_000_000).expect("open pty with dynamixel2");

    let ping = bus.ping(11).unwrap();
    assert_eq!((ping.data.model, ping.data.firmware), (1020, 46));
    assert_eq!(bus.read_u16(14, 0).unwrap().data, 1020);
    let joints = [11u8, 12, 13, 14];
    for id in joints {
        bus.write_u8(id, 11, 1).unwrap();
        bus.write_u8(id, 64, 1).unwrap();
    }
    let err = bus.write_u32(11, 104, 201).unwrap_err();
    match err {
        TransferError::ReadError(ReadError::MotorError(e)) => {
            assert_eq!(e.error_number(), 0x06, "Data Limit Error")
        }
        other => panic!("expected a motor error, got {other:?}"),
    }

    let goals = [50i32, -50, 20, -20];
    let data: Vec<SyncWriteData<u32>> = joints
        .iter()
        .zip(goals)
        .map(|(&motor_id, g)| SyncWriteData {
            motor_id,
            data: g as u32,
        })
        .collect();
    bus.sync_write_u32(104, &data).unwrap();
    t.advance(Duration::from_millis(500));

    let mut vel = Vec::new();
    bus.sync_read_u32_cb(&joints, 128, |r| {
        let r = r.expect("sync read reply");
        vel.push((r.motor_id, r.data as i32, r.alert));
    })
    .unwrap();
    assert_eq!(
        vel,
        [
            (11, 50, false),
            (12, -50, false),
            (13, 20, false),
            (14, -20, false)
        ]
    );

    // A latched hardware error shows as the alert bit in sync reads.
    chain.faults().inject_hardware_error(13, hw_error::OVERLOAD);
    let mut alerts = Vec::new();
    bus.sync_read_u32_cb(&joints, 132, |r| alerts.push(r.unwrap().alert))
        .unwrap();
    assert_eq!(alerts, [false, false, true, false]);
    assert_eq!(bus.read_u8(13, 70).unwrap().data, hw_error::OVERLOAD);

    // An unplugged servo: its slot in the `_cb` sync read is an error.
    chain.faults().unplug(12);
    let mut ok = Vec::new();
    bus.sync_read_u32_cb(&[12], 132, |r| ok.push(r.is_ok()))
        .unwrap();
    assert_eq!(ok, [false]);
}
