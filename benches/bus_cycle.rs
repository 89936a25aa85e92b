//! One control-cycle bus transaction — sync write of 4 Goal Velocities +
//! sync read of 4 × (Present Velocity, Present Position) — between the real
//! driver and the mock chain over a pty, in real time, with the mock pacing
//! its replies at wire speed (1 Mbps, Return Delay 0).
//!
//! Physical floor at 1 Mbps: 34 B write + 18 B read instruction + 4 × 19 B
//! status = 128 B = 1.28 ms. The mock paces only its own replies (76 B =
//! 0.76 ms); the instruction bytes cross the pty instantly, so against the
//! mock the floor is 0.76 ms plus scheduling.
//!
//! Custom harness (prints a table): `cargo bench --bench bus_cycle`.

use std::sync::Arc;
use std::time::{Duration, Instant};

use ibvs_sim::servos::{ChainConfig, MockChain};
use ibvsd::clock::MonotonicClock;
use ibvsd::servo::units::VELOCITY_UNIT_RAD_S;
use ibvsd::servo::{DynamixelBus, DynamixelConfig, JointBus};

const WARMUP: usize = 200;
const CYCLES: usize = 3000;

struct Row {
    name: &'static str,
    samples: Vec<Duration>,
    failures: usize,
}

fn run(name: &'static str, pace_wire: bool, verify_goals: bool, deadline_us: u32) -> Row {
    let chain = MockChain::spawn(
        ChainConfig {
            pace_wire,
            return_delay: 0,
            ..ChainConfig::default()
        },
        Arc::new(MonotonicClock),
    )
    .expect("mock chain");
    let mut bus = DynamixelBus::open(DynamixelConfig {
        port: chain.tty_path().to_path_buf(),
        cycle_deadline_us: deadline_us,
        verify_goals,
        bus_watchdog_ms: 0,
        failure_budget: u32::MAX,
        ..DynamixelConfig::default()
    })
    .expect("driver start-up");
    let mut samples = Vec::with_capacity(CYCLES);
    let mut failures = 0;
    let mut errors = std::collections::BTreeMap::new();
    for k in 0..WARMUP + CYCLES {
        // Small alternating velocities: the joints stay near home.
        let v = if (k / 50) % 2 == 0 { 5.0 } else { -5.0 } * VELOCITY_UNIT_RAD_S;
        let t0 = Instant::now();
        let r = bus
            .write_velocities(&[v, -v, v, -v])
            .and_then(|()| bus.read_state());
        let dt = t0.elapsed();
        let ok = r.is_ok();
        if let Err(e) = r {
            let key = format!("{e}");
            let key = key.split(':').take(2).collect::<Vec<_>>().join(":");
            *errors.entry(key).or_insert(0usize) += 1;
        }
        if k >= WARMUP {
            if ok {
                samples.push(dt);
            } else {
                failures += 1;
            }
        }
    }
    let _ = bus.stop();
    drop(bus);
    chain.shutdown();
    samples.sort();
    for (e, n) in &errors {
        eprintln!("  {name}: {n} × {e}");
    }
    Row {
        name,
        samples,
        failures,
    }
}

fn pct(s: &[Duration], p: f64) -> f64 {
    if s.is_empty() {
        return f64::NAN;
    }
    let i = ((s.len() - 1) as f64 * p).round() as usize;
    s[i].as_secs_f64() * 1e3
}

fn main() {
    // `cargo bench` passes `--bench`; a filter argument is not supported.
    let rows = [
        run("write+read, wire-paced, deadline 3 ms", true, false, 3_000),
        run("write+read+verify, wire-paced, 3 ms", true, true, 3_000),
        run("write+read, unpaced (software only)", false, false, 3_000),
    ];
    println!();
    println!(
        "bus_cycle: {CYCLES} cycles each after {WARMUP} warm-up; times in ms (floor at 1 Mbps: 1.28 ms on a real bus, 0.76 ms against the mock)"
    );
    println!(
        "{:<42} {:>7} {:>7} {:>7} {:>7} {:>7} {:>6}",
        "case", "min", "median", "p90", "p99", "max", "fail"
    );
    for r in &rows {
        println!(
            "{:<42} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>7.3} {:>6}",
            r.name,
            pct(&r.samples, 0.0),
            pct(&r.samples, 0.5),
            pct(&r.samples, 0.9),
            pct(&r.samples, 0.99),
            pct(&r.samples, 1.0),
            r.failures
        );
    }
}
