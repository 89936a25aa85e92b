//! Fault campaign, servo bus rows: the mock chain's fault injection
//! (`ibvs_sim::fault`) against the whole daemon in lockstep. Each fault is
//! injected before cycle N = 100 (the arm is servoing, goals non-zero);
//! what was written afterwards is read from the mock's goal log.

use crate::common::fault::{Lockstep, Row, campaign_config, flag_names, mode_trace, record};
use ibvs_sim::fault::DropMode;
use ibvs_sim::servos::hw_error;
use ibvsd::ctl::Request;
use ibvsd::telemetry::{Mode, fault};

const N: u64 = 100;

/// Servoing for N cycles with the arm moving.
fn warm() -> Lockstep {
    warm_with(None)
}

/// For rows where a servo stays silent: every cycle waits out the reply
/// deadline in wall time, so use 50 ms instead of lockstep's 500 ms.
fn warm_silent() -> Lockstep {
    warm_with(Some(std::time::Duration::from_millis(50)))
}

fn warm_with(deadline: Option<std::time::Duration>) -> Lockstep {
    let cfg = campaign_config();
    let mut l = match deadline {
        Some(d) => Lockstep::with_reply_deadline(&cfg, d),
        None => Lockstep::new(&cfg, false),
    };
    l.run(N);
    assert_eq!(l.mode(), Mode::Servoing);
    let o = l.outcome_between(N - 10, N);
    assert!(o.nonzero_applied, "moving before the fault: {o:?}");
    assert_eq!(l.next_cycle(), N);
    l
}

/// After a fault row: fault mode, and the mock saw nothing but zeros from
/// `safe` on, for `hold` more cycles.
fn assert_held_in_fault(l: &mut Lockstep, hold: u64, what: &str) -> u64 {
    let safe = l.next_cycle();
    l.run(hold);
    assert_eq!(l.mode(), Mode::Fault, "{what}: still in fault");
    l.assert_still_since(safe, what);
    safe
}

/// Clear the wire fault, `start`, and see the arm servo again.
fn assert_recovers(l: &mut Lockstep, what: &str) -> String {
    let r = l.ask(Request::Start);
    assert!(r.ok, "{what}: start after the fault cleared: {r:?}");
    let from = l.next_cycle();
    l.run(50);
    assert!(
        matches!(l.mode(), Mode::Servoing | Mode::Converged),
        "{what}: servoing again, not {:?}",
        l.mode()
    );
    assert!(
        l.outcome(from).nonzero_applied,
        "{what}: the arm moves again"
    );
    r.message
}

#[test]
fn reply_dropped_once_rides_through() {
    let mut l = warm();
    l.servo_faults().drop_replies(12, DropMode::Once);
    l.run(100);
    let states = l.states();
    let after = &states[N as usize..];
    assert!(
        after.iter().all(|s| s.mode() == Mode::Servoing),
        "{}",
        mode_trace(after)
    );
    let bus_cycles = after.iter().filter(|s| s.faults & fault::BUS != 0).count();
    assert_eq!(bus_cycles, 1, "exactly one failed cycle");
    let o = l.outcome(N);
    assert!(o.nonzero_applied, "keeps servoing");
    let mut row =
        Row::new("servo", "reply of servo 12 dropped once", "ride through").with_outcome(&o);
    row.cycles_to_safe = None;
    row.nonzero_allowed = "yes: not a fault, the loop keeps servoing";
    row.observed = format!(
        "{}; 1 cycle flagged BUS, no fault",
        mode_trace(&states[N as usize - 1..])
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}

#[test]
fn reply_dropped_repeatedly_is_a_fault_then_recovers() {
    let mut l = warm_silent();
    l.servo_faults().drop_replies(12, DropMode::Always);
    let n = l
        .run_until(20, |s| s.mode() == Mode::Fault)
        .expect("fault mode");
    let max = u64::from(campaign_config().safety.max_bus_errors);
    assert!(n <= max, "fault after {n} cycles, budget {max}");
    assert_ne!(l.faults() & fault::BUS, 0);
    assert_held_in_fault(&mut l, 100, "dropped replies");
    let o = l.outcome(N);
    assert!(
        o.cycles_to_safe <= max,
        "zero goals within the budget: {o:?}"
    );
    // Start while the servo is still silent: refused, still in fault.
    let r = l.ask(Request::Start);
    assert!(!r.ok && r.message.contains("12"), "{r:?}");
    l.servo_faults().clear_wire();
    let msg = assert_recovers(&mut l, "dropped replies");
    let mut row = Row::new("servo", "every reply of servo 12 dropped", "fault").with_outcome(&o);
    row.nonzero_allowed = "until fault mode (≤ safety.max_bus_errors cycles)";
    row.observed = format!(
        "fault after {n} cycles (flags {}); start refused while silent; after the wire cleared: start → \"{msg}\"",
        flag_names(l.states()[(N + n) as usize - 1].faults)
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}

#[test]
fn crc_corrupted_once_rides_through() {
    let mut l = warm();
    l.servo_faults().corrupt_crc(Some(13), 1);
    l.run(1);
    l.servo_faults().corrupt_crc(None, 0);
    l.run(99);
    let states = l.states();
    let after = &states[N as usize..];
    assert!(after.iter().all(|s| s.mode() == Mode::Servoing));
    let o = l.outcome(N);
    assert!(o.nonzero_applied);
    let mut row = Row::new(
        "servo",
        "CRC of servo 13's replies corrupted for one cycle",
        "ride through",
    )
    .with_outcome(&o);
    row.cycles_to_safe = None;
    row.nonzero_allowed = "yes: not a fault";
    row.observed = format!(
        "{}; {} cycle(s) flagged BUS",
        mode_trace(after),
        after.iter().filter(|s| s.faults & fault::BUS != 0).count()
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}

#[test]
fn crc_corrupted_repeatedly_is_a_fault_then_recovers() {
    let mut l = warm();
    l.servo_faults().corrupt_crc(None, 2);
    let n = l
        .run_until(20, |s| s.mode() == Mode::Fault)
        .expect("fault mode");
    assert_held_in_fault(&mut l, 100, "CRC errors");
    let o = l.outcome(N);
    let max = u64::from(campaign_config().safety.max_bus_errors);
    assert!(o.cycles_to_safe <= max, "{o:?}");
    l.servo_faults().clear_wire();
    let msg = assert_recovers(&mut l, "CRC errors");
    let mut row = Row::new("servo", "CRC of every 2nd reply corrupted", "fault").with_outcome(&o);
    row.nonzero_allowed = "until fault mode (≤ safety.max_bus_errors cycles)";
    row.observed = format!("fault after {n} cycles; wire cleared, start → \"{msg}\"");
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}

#[test]
fn unplugged_servo_is_a_fault_and_start_waits_for_it() {
    let mut l = warm_silent();
    l.servo_faults().unplug(14);
    let n = l
        .run_until(20, |s| s.mode() == Mode::Fault)
        .expect("fault mode");
    assert_held_in_fault(&mut l, 100, "unplugged");
    let o = l.outcome(N);
    let r = l.ask(Request::Start);
    assert!(!r.ok, "{r:?}");
    assert!(r.message.contains("servo 14"), "names the servo: {r:?}");
    l.run(20);
    assert_eq!(l.mode(), Mode::Fault);
    l.servo_faults().replug(14);
    let msg = assert_recovers(&mut l, "replugged");
    let mut row =
        Row::new("servo", "servo 14 unplugged, later replugged", "fault").with_outcome(&o);
    row.nonzero_allowed = "until fault mode (≤ safety.max_bus_errors cycles)";
    row.observed = format!(
        "fault after {n} cycles; start refused: \"{}\"; replugged, start → \"{msg}\"",
        r.message
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}

fn hardware_error_row(id: u8, bits: u8, name: &str) {
    let mut l = warm();
    l.servo_faults().inject_hardware_error(id, bits);
    let n = l
        .run_until(20, |s| s.mode() == Mode::Fault)
        .expect("fault mode");
    assert_eq!(n, 1, "fault on the next cycle");
    assert_ne!(l.faults() & fault::SERVO_HARDWARE, 0);
    assert_held_in_fault(&mut l, 100, name);
    let o = l.outcome(N);
    assert_eq!(
        o.cycles_to_safe, 0,
        "no non-zero goal after the fault: {o:?}"
    );
    // Latched: start refuses until the servo is rebooted.
    let r = l.ask(Request::Start);
    assert!(!r.ok && r.message.contains(&id.to_string()), "{r:?}");
    l.servo_faults().reboot(id);
    let msg = assert_recovers(&mut l, name);
    let mut row = Row::new(
        "servo",
        &format!("hardware error: {name} on servo {id}"),
        "fault",
    )
    .with_outcome(&o);
    row.observed = format!(
        "fault on the next cycle (SERVO_HARDWARE); start refused: \"{}\"; after a servo reboot, start → \"{msg}\"",
        r.message
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}

#[test]
fn overload_is_a_fault_until_the_servo_is_rebooted() {
    hardware_error_row(12, hw_error::OVERLOAD, "overload");
}

#[test]
fn overheating_is_a_fault_until_the_servo_is_rebooted() {
    hardware_error_row(13, hw_error::OVERHEATING, "overheating");
}

#[test]
fn tripped_bus_watchdog_is_a_fault() {
    let mut l = warm();
    // The daemon stalls (a VM freeze, a blocked thread) for 300 ms: the
    // servos hear nothing for three watchdog periods and stop themselves.
    let clock = l.d.clock().clone();
    let now = clock.now();
    clock.sleep_until(now + std::time::Duration::from_millis(300));
    for s in l.d.servo_snapshots() {
        assert!(s.watchdog_tripped, "servo {} tripped", s.id);
        assert_eq!(s.present_velocity, 0, "servo {} stopped itself", s.id);
    }
    // Cycle numbers are times / DT: the stall skipped 60 of them.
    let fault_cycle = (clock.now().as_nanos() / crate::common::fault::DT.as_nanos()) as u64;
    let n = l
        .run_until(20, |s| s.mode() == Mode::Fault)
        .expect("fault mode");
    let flags = l.faults();
    assert_ne!(flags & fault::WATCHDOG, 0, "{}", flag_names(flags));
    l.run(50);
    assert_eq!(l.mode(), Mode::Fault);
    let o = l.outcome(fault_cycle);
    assert!(!o.nonzero_applied, "a tripped servo applies nothing: {o:?}");
    let msg = assert_recovers(&mut l, "watchdog");
    let mut row = Row::new(
        "servo",
        "bus watchdog tripped (daemon stalled 300 ms)",
        "fault",
    )
    .with_outcome(&o);
    row.nonzero_allowed = "written once, refused by the tripped servos (nothing applied)";
    row.observed = format!(
        "servos stopped by their watchdog during the stall; fault {n} cycle(s) after (flags {}); start re-arms → \"{msg}\"",
        flag_names(flags)
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}

#[test]
fn rebooted_servo_is_detected_and_only_start_reinitialises_it() {
    let cfg = campaign_config();
    let every = ibvsd::control::LoopSettings::from_config(&cfg).health_every;
    assert_eq!(every, 40, "health read every 200 ms");
    let mut l = warm();
    // Power glitch: servo 13's RAM back to defaults (torque off, watchdog
    // off, goal 0); it keeps answering every packet normally.
    l.servo_faults().reboot(13);
    let n = l
        .run_until(2 * u64::from(every), |s| s.mode() == Mode::Fault)
        .expect("detected by the health read");
    assert!(n <= u64::from(every), "within one health period: {n}");
    assert_ne!(
        l.faults() & fault::SERVO_RESET,
        0,
        "{}",
        flag_names(l.faults())
    );
    let o = l.outcome(N);
    // Never automatically back into motion: 2 s of zeros, torque still off.
    assert_held_in_fault(&mut l, 400, "rebooted");
    let s13 = l.d.servo_snapshots()[2];
    assert_eq!(s13.id, 13);
    assert!(!s13.torque_enabled, "nobody switched torque back on");
    let msg = assert_recovers(&mut l, "rebooted");
    let s13 = l.d.servo_snapshots()[2];
    assert!(s13.torque_enabled, "start re-initialised servo 13");
    let mut row = Row::new(
        "servo",
        "servo 13 rebooted mid-run (power glitch: torque off, watchdog off)",
        "fault",
    )
    .with_outcome(&o);
    row.nonzero_allowed = "until the next health read (servo.health_period_ms = 200: ≤ 40 cycles)";
    row.observed = format!(
        "fault after {n} cycles (SERVO_RESET); 400 cycles of zeros, torque stays off; start → \"{msg}\""
    );
    row.wall_ms = Some(l.wall_ms());
    record(&row);
}
