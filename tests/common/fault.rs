//! The fault campaign's shared harness (`tests/it/fault/`).
//!
//! [`Lockstep`] runs the whole daemon in-process in lockstep (real
//! Dynamixel driver over a pty to the mock chain, stepped clock) with the
//! camera and detector wrapped in their fault injectors. A row injects its
//! fault before cycle N, keeps cycling, and [`Lockstep::outcome`] reads the
//! *mock's own record* of the goal velocities written on the wire
//! (`MockChain::goal_log`), not the daemon's belief, to say whether any goal
//! other than zero was written or applied after the fault and how many
//! cycles it took until the last one (cycles to safe state).
//!
//! Every row ends with [`record`]: one JSON line on stdout (`FAULT-ROW {…}`)
//! and, when `IBVSD_FAULT_JSON` names a file, appended there for
//! `scripts/fault-campaign`, which renders docs/reliability.md.
#![allow(dead_code)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use ibvs_sim::camera_fault::CameraFaultHandle;
use ibvs_sim::servos::{GoalItem, GoalSource};
use ibvsd::config::Config;
use ibvsd::control::sink::SharedVecSink;
use ibvsd::ctl::{self, Reply, Request};
use ibvsd::daemon::{Daemon, RunOptions};
use ibvsd::detect::DetectorFaults;
use ibvsd::telemetry::{Mode, State};

/// Control period of the embedded sim config.
pub const DT: Duration = Duration::from_millis(5);

/// One row of the campaign table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Row {
    /// servo, camera, model, process, commands, input.
    pub group: &'static str,
    /// What was injected.
    pub fault: String,
    /// The test's path in the `it` crate (`fault::servo::name`), taken
    /// from the test thread's name: never typed, so it cannot go stale.
    pub test: String,
    /// ride-through, hold, fault, reject, stop.
    pub expected: &'static str,
    /// What the daemon did (modes, flags, replies).
    pub observed: String,
    /// A goal velocity other than zero was written on the wire after the
    /// fault (mock's record); None where there is no mock to ask.
    pub nonzero_written_after: Option<bool>,
    /// ... and applied by a servo (a tripped watchdog refuses goals).
    pub nonzero_applied_after: Option<bool>,
    /// Whether non-zero goals after the fault are acceptable here, and why.
    pub nonzero_allowed: &'static str,
    /// Cycles from the fault to the last non-zero goal + 1 (0: none after
    /// the fault), lockstep only.
    pub cycles_to_safe: Option<u64>,
    /// Wall-clock time to safe state or of the whole row, ms (reported,
    /// never asserted).
    pub wall_ms: Option<f64>,
    /// Anything else worth a line.
    pub notes: String,
}

impl Row {
    /// A row with the fields every row has; the rest empty.
    /// Call it on the test's own thread: the row is named after the test.
    pub fn new(group: &'static str, fault: &str, expected: &'static str) -> Row {
        Row {
            group,
            fault: fault.to_owned(),
            test: current_test(),
            expected,
            observed: String::new(),
            nonzero_written_after: None,
            nonzero_applied_after: None,
            nonzero_allowed: "no",
            cycles_to_safe: None,
            wall_ms: None,
            notes: String::new(),
        }
    }

    /// Fill the goal-log columns from an [`Outcome`].
    pub fn with_outcome(mut self, o: &Outcome) -> Row {
        self.nonzero_written_after = Some(o.nonzero_written);
        self.nonzero_applied_after = Some(o.nonzero_applied);
        self.cycles_to_safe = Some(o.cycles_to_safe);
        self
    }
}

/// The running test's path in this crate, e.g. `fault::servo::name`:
/// libtest names each test's thread after the test.
fn current_test() -> String {
    let name = std::thread::current().name().map(str::to_owned);
    match name {
        Some(n) if n.contains("::") => n,
        other => panic!("Row::new must run on a libtest test thread, not {other:?}"),
    }
}

/// Print the row and append it to `$IBVSD_FAULT_JSON`.
pub fn record(row: &Row) {
    let line = serde_json::to_string(row).expect("row serialises");
    println!("FAULT-ROW {line}");
    if let Some(path) = std::env::var_os("IBVSD_FAULT_JSON").filter(|p| !p.is_empty()) {
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .unwrap_or_else(|e| panic!("IBVSD_FAULT_JSON {}: {e}", PathBuf::from(&path).display()));
        // One write(2) per line: rows from parallel tests do not interleave.
        f.write_all(format!("{line}\n").as_bytes()).unwrap();
    }
}

/// What the mock's goal log says happened from the fault on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Outcome {
    /// A non-zero velocity goal was written (applied or refused).
    pub nonzero_written: bool,
    /// A non-zero velocity goal was applied.
    pub nonzero_applied: bool,
    /// Last cycle with a non-zero goal written, + 1, − the fault cycle.
    pub cycles_to_safe: u64,
    /// Velocity goals written from the fault to `until`.
    pub goals_written: usize,
}

/// Unique per test process and call: socket paths, service names.
pub fn unique(tag: &str) -> String {
    static N: AtomicU64 = AtomicU64::new(0);
    format!(
        "{tag}-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// The embedded sim config for the campaign: the paper's experiment with a
/// convergence threshold low enough that the arm is still moving when
/// the faults come, and the operator socket on a private path.
pub fn campaign_config() -> Config {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.detector.kind = ibvsd::config::DetectorKind::Truth;
    cfg.ibvs.convergence_px = 0.2;
    cfg.ctl.socket = std::env::temp_dir().join(format!("{}.sock", unique("ibvsd-fault")));
    cfg
}

/// The daemon in lockstep with its fault hooks.
pub struct Lockstep {
    pub d: Daemon,
    pub sink: SharedVecSink,
    pub camera: CameraFaultHandle,
    pub detector: DetectorFaults,
    started: Instant,
}

impl Lockstep {
    /// Build in lockstep (`render`: the sim camera renders real frames).
    pub fn new(cfg: &Config, render: bool) -> Lockstep {
        Self::try_new(cfg, render).unwrap_or_else(|e| panic!("daemon builds: {e}"))
    }

    /// As [`Lockstep::new`], returning the build error.
    pub fn try_new(cfg: &Config, render: bool) -> Result<Lockstep, ibvsd::daemon::DaemonError> {
        Self::build(cfg, render, None)
    }

    /// As [`Lockstep::new`] with a shorter wall-clock reply deadline, for
    /// rows where a servo stays silent (each cycle waits it out).
    pub fn with_reply_deadline(cfg: &Config, deadline: Duration) -> Lockstep {
        Self::build(cfg, false, Some(deadline)).unwrap_or_else(|e| panic!("daemon builds: {e}"))
    }

    fn build(
        cfg: &Config,
        render: bool,
        reply_deadline: Option<Duration>,
    ) -> Result<Lockstep, ibvsd::daemon::DaemonError> {
        let sink = SharedVecSink::new();
        let camera = CameraFaultHandle::new();
        let detector = DetectorFaults::new();
        let opts = RunOptions {
            sim: true,
            lockstep: true,
            render,
            camera_faults: Some(camera.clone()),
            detector_faults: Some(detector.clone()),
            sim_reply_deadline: reply_deadline,
            ..RunOptions::default()
        };
        let d = Daemon::build(cfg, &opts, Some(Box::new(sink.clone())))?;
        Ok(Lockstep {
            d,
            sink,
            camera,
            detector,
            started: Instant::now(),
        })
    }

    /// Run `n` cycles.
    pub fn run(&mut self, n: u64) {
        for _ in 0..n {
            self.d.control.cycle();
        }
    }

    /// Run until `pred` holds for the last State, at most `max` cycles;
    /// returns the cycles run.
    pub fn run_until(&mut self, max: u64, pred: impl Fn(&State) -> bool) -> Option<u64> {
        for i in 1..=max {
            self.d.control.cycle();
            if pred(self.d.control.last_state()) {
                return Some(i);
            }
        }
        None
    }

    /// The sequence number the next cycle will have.
    pub fn next_cycle(&self) -> u64 {
        self.sink.states().len() as u64
    }

    /// Every State so far.
    pub fn states(&self) -> Vec<State> {
        self.sink.states()
    }

    /// The mode of the last cycle.
    pub fn mode(&self) -> Mode {
        self.d.control.mode()
    }

    /// The mock's fault handle.
    pub fn servo_faults(&self) -> ibvs_sim::fault::FaultHandle {
        self.d.chain().expect("sim chain").faults()
    }

    /// Send `req` over the daemon's real operator socket from another
    /// thread while this one keeps cycling until the reply is back.
    pub fn ask(&mut self, req: Request) -> Reply {
        let socket = self.d.ctl_socket().expect("ctl socket open").to_path_buf();
        ask_socket(&mut self.d, &socket, req)
    }

    /// Goal-log analysis from cycle `fault` to now.
    pub fn outcome(&self, fault: u64) -> Outcome {
        self.outcome_between(fault, u64::MAX)
    }

    /// Goal-log analysis of cycles `fault..until`.
    pub fn outcome_between(&self, fault: u64, until: u64) -> Outcome {
        let log = self.d.chain().expect("sim chain").goal_log();
        let t0 = DT * fault as u32;
        let mut out = Outcome {
            nonzero_written: false,
            nonzero_applied: false,
            cycles_to_safe: 0,
            goals_written: 0,
        };
        for r in log.iter().filter(|r| {
            r.item == GoalItem::Velocity && r.source == GoalSource::Wire && r.time >= t0
        }) {
            let cycle = (r.time.as_nanos() / DT.as_nanos()) as u64;
            if cycle >= until {
                continue;
            }
            out.goals_written += 1;
            if r.value != 0 {
                out.nonzero_written = true;
                out.nonzero_applied |= r.applied;
                out.cycles_to_safe = out.cycles_to_safe.max(cycle + 1 - fault);
            }
        }
        out
    }

    /// Every joint's velocity goal is zero and no non-zero goal was
    /// written in cycles `from..` (checked on the mock's record).
    pub fn assert_still_since(&self, from: u64, what: &str) {
        let o = self.outcome(from);
        assert!(
            !o.nonzero_written,
            "{what}: a non-zero goal was written at or after cycle {from}: {o:?}"
        );
        assert!(o.goals_written > 0, "{what}: no goals written at all");
    }

    /// Wall time since the build, ms.
    pub fn wall_ms(&self) -> f64 {
        self.started.elapsed().as_secs_f64() * 1e3
    }

    /// The latched fault flags of the last State.
    pub fn faults(&self) -> u32 {
        self.d.control.last_state().faults
    }
}

/// Ask over `socket` while cycling `d`.
pub fn ask_socket(d: &mut Daemon, socket: &Path, req: Request) -> Reply {
    let socket = socket.to_path_buf();
    let client =
        std::thread::spawn(move || ctl::request(&socket, &req, Duration::from_secs(20)).unwrap());
    while !client.is_finished() {
        d.control.cycle();
    }
    client.join().unwrap()
}

/// Modes seen in `states`, in order, without repeats ("servoing → fault").
pub fn mode_trace(states: &[State]) -> String {
    let mut out: Vec<&'static str> = Vec::new();
    for s in states {
        let m = ibvsd::control::supervisor::mode_name(Mode::from_u8(s.mode));
        if out.last() != Some(&m) {
            out.push(m);
        }
    }
    out.join(" → ")
}

/// Names of the fault flags set in `flags`.
pub fn flag_names(flags: u32) -> String {
    use ibvsd::telemetry::fault as f;
    let names = [
        (f::SERVO_HARDWARE, "SERVO_HARDWARE"),
        (f::BUS, "BUS"),
        (f::NUMERIC, "NUMERIC"),
        (f::JOINT_LIMIT, "JOINT_LIMIT"),
        (f::SATURATED, "SATURATED"),
        (f::MIN_HEIGHT, "MIN_HEIGHT"),
        (f::CORNER_JUMP, "CORNER_JUMP"),
        (f::STALE_FEATURES, "STALE_FEATURES"),
        (f::CAMERA, "CAMERA"),
        (f::DETECTOR, "DETECTOR"),
        (f::WATCHDOG, "WATCHDOG"),
        (f::SERVO_RESET, "SERVO_RESET"),
    ];
    let v: Vec<&str> = names
        .iter()
        .filter(|(b, _)| flags & b != 0)
        .map(|(_, n)| *n)
        .collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join("|")
    }
}
