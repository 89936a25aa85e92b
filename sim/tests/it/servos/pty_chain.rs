//! The mock chain over a real pseudo-terminal, driven by a small raw-bytes
//! client: e-Manual vectors on the wire, broadcast/sync/bulk rules, the
//! XM430 access and limit rules, the motion model, the Bus Watchdog and
//! every fault of the injection API — in stepped time, so the timed
//! behaviour is asserted exactly (never against the wall clock).

use std::io::{Read, Write};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ibvs_sim::fault::{DropMode, Fault};
use ibvs_sim::servos::protocol::{
    BROADCAST_ID, Packet, ParseEvent, Parser, encode_instruction, encode_status, inst,
    status_error as se,
};
use ibvs_sim::servos::{
    ChainConfig, GoalItem, GoalSource, MockChain, TICKS_PER_RAD, VELOCITY_UNIT_RPM, hw_error,
    rad_to_ticks,
};
use ibvs_sim::{StepClock, TimeSource};
use serialport::TTYPort;

/// How long to wait for a reply that should come (generous: shared VM).
const REPLY_WAIT: Duration = Duration::from_secs(2);
/// How long to listen for a reply that should not come.
const SILENCE_WAIT: Duration = Duration::from_millis(80);

struct Client {
    port: TTYPort,
    parser: Parser,
}

impl Client {
    fn open(chain: &MockChain) -> Client {
        let port = serialport::new(chain.tty_path().to_string_lossy(), 1_000_000)
            .timeout(Duration::from_millis(5))
            .open_native()
            .expect("open pty slave");
        Client {
            port,
            parser: Parser::new(),
        }
    }

    fn send(&mut self, bytes: &[u8]) {
        self.port.write_all(bytes).unwrap();
        self.port.flush().unwrap();
    }

    /// Collect `n` events (or fewer after `wait`), also returning raw bytes.
    fn events(&mut self, n: usize, wait: Duration) -> (Vec<ParseEvent>, Vec<u8>) {
        let deadline = Instant::now() + wait;
        let mut out = Vec::new();
        let mut raw = Vec::new();
        let mut buf = [0u8; 512];
        while out.len() < n && Instant::now() < deadline {
            match self.port.read(&mut buf) {
                Ok(k) => {
                    raw.extend_from_slice(&buf[..k]);
                    self.parser.push(&buf[..k]);
                    while let Some(ev) = self.parser.next_event() {
                        out.push(ev);
                    }
                }
                Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {}
                Err(e) => panic!("read: {e}"),
            }
        }
        (out, raw)
    }

    fn packets(&mut self, n: usize) -> Vec<Packet> {
        let (evs, _) = self.events(n, REPLY_WAIT);
        evs.into_iter()
            .map(|e| match e {
                ParseEvent::Packet(p) => p,
                other => panic!("expected a valid status, got {other:?}"),
            })
            .collect()
    }

    /// Send an instruction and return its one status.
    fn txrx(&mut self, id: u8, ins: u8, params: &[u8]) -> Packet {
        self.send(&encode_instruction(id, ins, params));
        let mut p = self.packets(1);
        assert_eq!(
            p.len(),
            1,
            "no status from id {id} for instruction {ins:#04x}"
        );
        let p = p.remove(0);
        assert_eq!(p.id, id);
        p
    }

    fn silent(&mut self) -> bool {
        self.events(1, SILENCE_WAIT).0.is_empty()
    }

    fn write(&mut self, id: u8, addr: u16, data: &[u8]) -> u8 {
        let mut params = addr.to_le_bytes().to_vec();
        params.extend_from_slice(data);
        self.txrx(id, inst::WRITE, &params).status_error().unwrap()
    }

    fn read(&mut self, id: u8, addr: u16, len: u16) -> (u8, Vec<u8>) {
        let mut params = addr.to_le_bytes().to_vec();
        params.extend_from_slice(&len.to_le_bytes());
        let p = self.txrx(id, inst::READ, &params);
        (p.status_error().unwrap(), p.status_data().to_vec())
    }

    fn read_i32(&mut self, id: u8, addr: u16) -> i32 {
        let (e, d) = self.read(id, addr, 4);
        assert_eq!(e & 0x7F, 0, "read {addr} of {id}: error {e:#04x}");
        i32::from_le_bytes(d.try_into().unwrap())
    }

    fn read_u8(&mut self, id: u8, addr: u16) -> (u8, u8) {
        let (e, d) = self.read(id, addr, 1);
        (e, d[0])
    }

    fn sync_write_i32(&mut self, addr: u16, values: &[(u8, i32)]) {
        let mut params = addr.to_le_bytes().to_vec();
        params.extend_from_slice(&4u16.to_le_bytes());
        for (id, v) in values {
            params.push(*id);
            params.extend_from_slice(&v.to_le_bytes());
        }
        self.send(&encode_instruction(BROADCAST_ID, inst::SYNC_WRITE, &params));
    }

    /// Velocity mode, torque on, for `id`.
    fn velocity_mode(&mut self, id: u8) {
        assert_eq!(self.write(id, 11, &[1]), 0);
        assert_eq!(self.write(id, 64, &[1]), 0);
    }
}

fn stepped(cfg: ChainConfig) -> (Arc<StepClock>, MockChain, Client) {
    let t = Arc::new(StepClock::new());
    let chain = MockChain::spawn(cfg, t.clone()).unwrap();
    let client = Client::open(&chain);
    (t, chain, client)
}

fn ticks_per_s(units: f64) -> f64 {
    units * VELOCITY_UNIT_RPM / 60.0 * 4096.0
}

#[test]
fn emanual_vectors_on_the_wire() {
    let (_t, chain, mut c) = stepped(ChainConfig::default());
    // Ping id 11: model 1020 (0x03FC), firmware 46.
    c.send(&encode_instruction(11, inst::PING, &[]));
    let (evs, raw) = c.events(1, REPLY_WAIT);
    assert_eq!(evs.len(), 1);
    assert_eq!(raw, encode_status(11, 0, &[0xFC, 0x03, 46]));
    // Read Present Position (132, 4 bytes), the e-Manual's read packet shape.
    assert_eq!(c.read_i32(11, 132), 2048);
    // Byte stuffing both ways: Homing Offset 0xFFFDFFFF has FF FF FD.
    let val = [0xFF, 0xFF, 0xFD, 0xFF];
    assert_eq!(c.write(12, 20, &val), 0);
    c.send(&encode_instruction(12, inst::READ, &[20, 0, 4, 0]));
    let (evs, raw) = c.events(1, REPLY_WAIT);
    assert!(
        raw.windows(4).any(|w| w == [0xFF, 0xFF, 0xFD, 0xFD]),
        "{raw:02X?}"
    );
    match &evs[..] {
        [ParseEvent::Packet(p)] => assert_eq!(p.status_data(), val),
        other => panic!("{other:?}"),
    }
    // Absent id: silence.
    c.send(&encode_instruction(1, inst::PING, &[]));
    assert!(c.silent());
    drop(chain);
}

#[test]
fn broadcast_sync_and_bulk_rules() {
    let (_t, _chain, mut c) = stepped(ChainConfig::default());
    c.send(&encode_instruction(BROADCAST_ID, inst::PING, &[]));
    let ids: Vec<u8> = c.packets(5).iter().map(|p| p.id).collect();
    assert_eq!(ids, [11, 12, 13, 14, 15]);
    // Broadcast write: no status, applied everywhere.
    c.send(&encode_instruction(BROADCAST_ID, inst::WRITE, &[65, 0, 1]));
    assert!(c.silent());
    assert_eq!(c.read_u8(15, 65), (0, 1));
    // Sync read answers in the order listed.
    c.send(&encode_instruction(
        BROADCAST_ID,
        inst::SYNC_READ,
        &[132, 0, 4, 0, 14, 11, 13],
    ));
    let ids: Vec<u8> = c.packets(3).iter().map(|p| p.id).collect();
    assert_eq!(ids, [14, 11, 13]);
    // Bulk read, mixed items, listed order.
    c.send(&encode_instruction(
        BROADCAST_ID,
        inst::BULK_READ,
        &[13, 0, 0, 2, 0, 12, 65, 0, 1, 0],
    ));
    let p = c.packets(2);
    assert_eq!((p[0].id, p[0].status_data()), (13, &[0xFC, 0x03][..]));
    assert_eq!((p[1].id, p[1].status_data()), (12, &[1][..]));
    // Bulk write: silent, applied.
    c.send(&encode_instruction(
        BROADCAST_ID,
        inst::BULK_WRITE,
        &[11, 65, 0, 1, 0, 0, 14, 9, 0, 1, 0, 7],
    ));
    assert!(c.silent());
    assert_eq!(c.read_u8(11, 65), (0, 0));
    assert_eq!(c.read_u8(14, 9), (0, 7));
    // Reg write + broadcast action.
    let st = c.txrx(13, inst::REG_WRITE, &[65, 0, 0]);
    assert_eq!(st.status_error(), Some(0));
    assert_eq!(c.read_u8(13, 69), (0, 1));
    assert_eq!(c.read_u8(13, 65), (0, 1));
    c.send(&encode_instruction(BROADCAST_ID, inst::ACTION, &[]));
    assert!(c.silent());
    assert_eq!(c.read_u8(13, 65), (0, 0));
    // A packet with a bad CRC gets a CRC error status.
    let mut bad = encode_instruction(12, inst::PING, &[]);
    let n = bad.len();
    bad[n - 2] ^= 0xFF;
    c.send(&bad);
    assert_eq!(c.packets(1)[0].status_error(), Some(se::CRC));
    // Status Return Level 1: writes are no longer answered, reads are.
    // (the write setting it is already not answered).
    c.send(&encode_instruction(12, inst::WRITE, &[68, 0, 1]));
    assert!(c.silent());
    c.send(&encode_instruction(12, inst::WRITE, &[65, 0, 1]));
    assert!(c.silent());
    assert_eq!(c.read_u8(12, 65), (0, 1));
}

#[test]
fn velocity_limit_refusal_and_eeprom_access() {
    let (_t, chain, mut c) = stepped(ChainConfig::default());
    c.velocity_mode(11);
    assert_eq!(c.read_i32(11, 44), 200);
    assert_eq!(c.write(11, 104, &201i32.to_le_bytes()), se::DATA_LIMIT);
    assert_eq!(c.read_i32(11, 104), 0, "refused goal must not be applied");
    assert_eq!(c.write(11, 104, &(-200i32).to_le_bytes()), 0);
    assert_eq!(c.read_i32(11, 104), -200);
    // Sync write over the limit: nobody hears about it, nothing applied.
    c.sync_write_i32(104, &[(11, 250), (12, 30)]);
    assert!(c.silent());
    assert_eq!(c.read_i32(11, 104), -200);
    assert_eq!(c.read_i32(12, 104), 30);
    let log = chain.goal_log();
    let wire: Vec<_> = log
        .iter()
        .filter(|r| r.source == GoalSource::Wire && r.item == GoalItem::Velocity)
        .map(|r| (r.id, r.value, r.applied))
        .collect();
    assert_eq!(
        wire,
        [
            (11, 201, false),
            (11, -200, true),
            (11, 250, false),
            (12, 30, true)
        ]
    );
    // EEPROM with torque on: Access Error, value kept.
    assert_eq!(c.write(11, 11, &[3]), se::ACCESS);
    assert_eq!(c.write(11, 44, &300u32.to_le_bytes()), se::ACCESS);
    assert_eq!(c.read_u8(11, 11), (0, 1));
    // Read-only item, out-of-range value.
    assert_eq!(c.write(11, 132, &[0, 0, 0, 0]), se::ACCESS);
    assert_eq!(c.write(11, 65, &[2]), se::DATA_RANGE);
    // Torque off: EEPROM writable again.
    assert_eq!(c.write(11, 64, &[0]), 0);
    assert_eq!(c.write(11, 44, &300u32.to_le_bytes()), 0);
    assert_eq!(c.read_i32(11, 44), 300);
}

#[test]
fn motion_is_integrated_exactly_in_stepped_time() {
    let (t, chain, mut c) = stepped(ChainConfig::default());
    c.velocity_mode(13);
    // Profile Acceleration 10 → 10·214.577 rev/min² ramp to 100 units.
    assert_eq!(c.write(13, 108, &10u32.to_le_bytes()), 0);
    assert_eq!(c.write(13, 104, &30i32.to_le_bytes()), 0);
    let a = 10.0 * 214.577 / 60.0 / 0.229; // units/s
    let t_ramp = 30.0 / a;
    t.advance(Duration::from_secs_f64(t_ramp / 2.0));
    let s = chain.servo_snapshot(13).unwrap();
    assert!((s.velocity_units - 15.0).abs() < 1e-6, "{s:?}");
    t.advance(Duration::from_secs(1));
    let s = chain.servo_snapshot(13).unwrap();
    assert_eq!(s.present_velocity, 30);
    let total = t_ramp / 2.0 + 1.0;
    let expected = 2048.0 + ticks_per_s(30.0) * (total - t_ramp / 2.0);
    assert!(
        (s.position_ticks - expected).abs() < 1e-3,
        "{s:?} vs {expected}"
    );
    assert_eq!(c.read_i32(13, 128), 30);
    assert_eq!(c.read_u8(13, 122), (0, 1), "Moving");
    // The arm handle sees the same angle.
    let q = chain.arm().joint_angles();
    assert_eq!(q.len(), 4);
    assert!((q[2] - (expected - 2048.0) / TICKS_PER_RAD).abs() < 1e-6);
}

#[test]
fn watchdog_trips_after_exactly_its_period() {
    let (t, chain, mut c) = stepped(ChainConfig::default());
    c.velocity_mode(14);
    assert_eq!(c.write(14, 98, &[5]), 0); // 5 × 20 ms
    assert_eq!(c.write(14, 104, &100i32.to_le_bytes()), 0);
    // Another servo's traffic does not feed 14's watchdog.
    t.advance(Duration::from_millis(60));
    assert_eq!(c.read_u8(11, 65), (0, 0));
    t.advance(Duration::from_millis(39));
    let s = chain.servo_snapshot(14).unwrap();
    assert!(!s.watchdog_tripped);
    assert_eq!(s.present_velocity, 100);
    t.advance(Duration::from_millis(1));
    let s = chain.servo_snapshot(14).unwrap();
    assert!(s.watchdog_tripped, "tripped at exactly 100 ms: {s:?}");
    assert_eq!(s.goal_velocity, 0);
    assert_eq!(s.present_velocity, 0);
    let at_trip = 2048.0 + ticks_per_s(100.0) * 0.1;
    assert!((s.position_ticks - at_trip).abs() < 1e-6, "{s:?}");
    t.advance(Duration::from_millis(500));
    assert!((chain.servo_snapshot(14).unwrap().position_ticks - at_trip).abs() < 1e-6);
    // Reads back as 0xFF (−1); goals refused with Data Range until cleared.
    assert_eq!(c.read_u8(14, 98), (0, 0xFF));
    assert_eq!(c.write(14, 104, &10i32.to_le_bytes()), se::DATA_RANGE);
    assert_eq!(c.write(14, 98, &[0]), 0);
    assert_eq!(c.write(14, 104, &10i32.to_le_bytes()), 0);
    let log = chain.goal_log();
    let wd = log
        .iter()
        .find(|r| r.source == GoalSource::Watchdog)
        .unwrap();
    assert_eq!(
        (wd.id, wd.value, wd.time),
        (14, 0, Duration::from_millis(100))
    );
    assert!(
        log.iter()
            .any(|r| r.id == 14 && r.value == 10 && !r.applied)
    );
    // Instructions keep an armed watchdog fed; sync write counts.
    assert_eq!(c.write(14, 98, &[5]), 0);
    for _ in 0..10 {
        t.advance(Duration::from_millis(90));
        c.sync_write_i32(104, &[(14, 20)]);
        assert!(c.silent());
    }
    assert!(!chain.servo_snapshot(14).unwrap().watchdog_tripped);
}

#[test]
fn mechanical_stop_then_overload() {
    let cfg = ChainConfig {
        initial_angles: vec![0.0, 1.4, 0.0, 0.0],
        ..ChainConfig::default()
    };
    let (t, chain, mut c) = stepped(cfg);
    c.velocity_mode(12);
    assert_eq!(c.write(12, 104, &100i32.to_le_bytes()), 0);
    let stop = rad_to_ticks(1.5);
    let t_hit = (stop - rad_to_ticks(1.4)) / ticks_per_s(100.0);
    t.advance(Duration::from_millis(500));
    let s = chain.servo_snapshot(12).unwrap();
    assert_eq!(s.position_ticks, stop);
    assert_eq!(s.present_velocity, 0);
    assert_eq!(s.hardware_error, 0);
    t.advance(Duration::from_secs_f64(t_hit + 1.0 - 0.5 - 0.001));
    assert_eq!(chain.servo_snapshot(12).unwrap().hardware_error, 0);
    t.advance(Duration::from_millis(2));
    let s = chain.servo_snapshot(12).unwrap();
    assert_eq!(s.hardware_error, hw_error::OVERLOAD);
    assert!(
        !s.torque_enabled,
        "overload turns torque off (Shutdown 0x34)"
    );
    // On the wire: alert bit on every status, error at 70, no torque-on.
    let (e, v) = c.read_u8(12, 70);
    assert_eq!((e, v), (se::ALERT, hw_error::OVERLOAD));
    assert_eq!(c.write(12, 64, &[1]), se::ALERT | se::RESULT_FAIL);
    // Reboot clears it.
    assert_eq!(c.txrx(12, inst::REBOOT, &[]).status_error(), Some(0));
    assert_eq!(c.read_u8(12, 70), (0, 0));
}

#[test]
fn faults_are_observable_on_the_wire() {
    let (t, chain, mut c) = stepped(ChainConfig::default());
    let f = chain.faults();
    let ping = encode_instruction(12, inst::PING, &[]);
    // Drop once.
    f.drop_replies(12, DropMode::Once);
    c.send(&ping);
    assert!(c.silent());
    c.txrx(12, inst::PING, &[]);
    // Drop N times, then always; other ids unaffected.
    f.drop_replies(12, DropMode::Times(2));
    for _ in 0..2 {
        c.send(&ping);
        assert!(c.silent());
    }
    c.txrx(12, inst::PING, &[]);
    f.drop_replies(12, DropMode::Always);
    for _ in 0..3 {
        c.send(&ping);
        assert!(c.silent());
    }
    c.txrx(11, inst::PING, &[]);
    // The dropped servo still executed the write.
    c.send(&encode_instruction(12, inst::WRITE, &[65, 0, 1]));
    assert!(c.silent());
    f.clear_wire();
    assert_eq!(c.read_u8(12, 65), (0, 1));
    assert_eq!(f.stats().dropped, 7);
    // Corrupt every 2nd reply.
    f.corrupt_crc(None, 2);
    let mut kinds = Vec::new();
    for _ in 0..4 {
        c.send(&ping);
        let (evs, _) = c.events(1, REPLY_WAIT);
        kinds.push(matches!(evs[..], [ParseEvent::CrcError { id: 12, .. }]));
    }
    assert_eq!(kinds, [false, true, false, true]);
    f.corrupt_crc(None, 0);
    // Hardware error: alert bit, status 70, torque off.
    c.velocity_mode(13);
    f.inject_hardware_error(13, hw_error::OVERHEATING);
    let st = c.txrx(13, inst::PING, &[]);
    assert_eq!(st.status_error(), Some(se::ALERT));
    assert_eq!(c.read_u8(13, 70), (se::ALERT, hw_error::OVERHEATING));
    assert_eq!(c.read_u8(13, 64), (se::ALERT, 0));
    // Unplug: no replies, writes ignored.
    f.unplug(14);
    c.send(&encode_instruction(14, inst::WRITE, &[65, 0, 1]));
    assert!(c.silent());
    c.send(&encode_instruction(BROADCAST_ID, inst::PING, &[]));
    let ids: Vec<u8> = c.packets(4).iter().map(|p| p.id).collect();
    assert_eq!(ids, [11, 12, 13, 15]);
    assert!(c.silent());
    f.replug(14);
    assert_eq!(c.read_u8(14, 65), (0, 0));
    // Latency: the reply still comes, no earlier than the latency.
    f.set_latency(Some(11), Duration::from_millis(30));
    let t0 = Instant::now();
    c.txrx(11, inst::PING, &[]);
    assert!(t0.elapsed() >= Duration::from_millis(30));
    f.set_latency(Some(11), Duration::ZERO);
    // Reboot mid-run: RAM back to defaults (torque off, goal 0).
    c.velocity_mode(11);
    assert_eq!(c.write(11, 104, &50i32.to_le_bytes()), 0);
    t.advance(Duration::from_millis(100));
    f.reboot(11);
    assert_eq!(c.read_u8(11, 64), (0, 0));
    assert_eq!(c.read_i32(11, 104), 0);
    assert_eq!(c.read_u8(11, 11), (0, 1), "EEPROM survives a reboot");
    // A scheduled fault applies at its exact instant.
    c.velocity_mode(12);
    assert_eq!(c.write(12, 104, &100i32.to_le_bytes()), 0);
    let t_start = t.now();
    f.schedule(
        t_start + Duration::from_millis(250),
        Fault::HardwareError {
            id: 12,
            bits: hw_error::ELECTRICAL_SHOCK,
        },
    );
    t.advance(Duration::from_secs(1));
    let s = chain.servo_snapshot(12).unwrap();
    assert_eq!(s.hardware_error, hw_error::ELECTRICAL_SHOCK);
    let moved = s.position_ticks - 2048.0;
    assert!((moved - ticks_per_s(100.0) * 0.25).abs() < 1e-6, "{moved}");
}

#[test]
fn position_mode_homes_and_respects_position_limits() {
    let cfg = ChainConfig {
        initial_angles: vec![0.3, 0.0, 0.0, 0.0],
        ..ChainConfig::default()
    };
    let (t, chain, mut c) = stepped(cfg);
    assert_eq!(
        c.read_u8(11, 11),
        (0, 3),
        "factory operating mode is position"
    );
    assert_eq!(c.write(11, 112, &60u32.to_le_bytes()), 0);
    assert_eq!(c.write(11, 108, &20u32.to_le_bytes()), 0);
    assert_eq!(c.write(11, 64, &[1]), 0);
    // Torque on: goal follows present, nothing moves.
    let start = c.read_i32(11, 132);
    assert_eq!(c.read_i32(11, 116), start);
    assert_eq!(c.write(11, 116, &4096i32.to_le_bytes()), se::DATA_LIMIT);
    assert_eq!(c.write(11, 116, &2048i32.to_le_bytes()), 0);
    t.advance(Duration::from_millis(300));
    let mid = c.read_i32(11, 132);
    assert!(mid < start && mid > 2048, "moving toward the goal: {mid}");
    let v = c.read_i32(11, 128);
    assert!(
        (-60..0).contains(&v),
        "cruise at most Profile Velocity: {v}"
    );
    for _ in 0..10 {
        t.advance(Duration::from_millis(500));
    }
    let s = chain.servo_snapshot(11).unwrap();
    assert_eq!(s.present_position, 2048, "{s:?}");
    assert_eq!(s.present_velocity, 0);
}

#[test]
fn factory_reset_and_id_change() {
    let (_t, _chain, mut c) = stepped(ChainConfig::default());
    // Broadcast Reset All is refused by the e-Manual rule: nothing changes.
    c.send(&encode_instruction(
        BROADCAST_ID,
        inst::FACTORY_RESET,
        &[0xFF],
    ));
    assert!(c.silent());
    c.txrx(11, inst::PING, &[]);
    // Reset all but ID: Return Delay back to the factory 250.
    assert_eq!(c.read_u8(12, 9), (0, 0));
    let st = c.txrx(12, inst::FACTORY_RESET, &[0x01]);
    assert_eq!(st.status_error(), Some(0));
    assert_eq!(c.read_u8(12, 9), (0, 250));
    // Reset All: the servo answers at id 1 afterwards.
    c.txrx(13, inst::FACTORY_RESET, &[0xFF]);
    c.send(&encode_instruction(13, inst::PING, &[]));
    assert!(c.silent());
    c.txrx(1, inst::PING, &[]);
    // Writing the ID moves it back.
    assert_eq!(c.write(1, 7, &[13]), 0);
    c.txrx(13, inst::PING, &[]);
}

#[test]
fn return_delay_and_wire_pacing_take_at_least_their_time() {
    // Only lower bounds: sleeping can overrun on a loaded machine, never
    // undershoot.
    let cfg = ChainConfig {
        realtime_delays: true,
        return_delay: 250, // 500 µs each
        ..ChainConfig::default()
    };
    let (_t, _chain, mut c) = stepped(cfg);
    let t0 = Instant::now();
    c.send(&encode_instruction(BROADCAST_ID, inst::PING, &[]));
    assert_eq!(c.packets(5).len(), 5);
    assert!(t0.elapsed() >= Duration::from_micros(5 * 500));

    let cfg = ChainConfig {
        pace_wire: true,
        baud: 9600,
        ..ChainConfig::default()
    };
    let (_t, _chain, mut c) = stepped(cfg);
    let t0 = Instant::now();
    c.txrx(11, inst::PING, &[]);
    // 14 bytes × 10 bits at 9600 baud.
    assert!(t0.elapsed() >= Duration::from_secs_f64(140.0 / 9600.0));
}
