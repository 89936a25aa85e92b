//! Fault campaign, process rows: the real `ibvsd run --sim` process (the
//! mock chain in-process, on a pty) under SIGTERM and SIGINT mid-servo,
//! under a CPU hog on both cores, and checked for network sockets; SIGKILL
//! in lockstep (the servos' bus watchdog stops the arm). Wall-clock times
//! are reported, never asserted; bounds are only "it finishes".
//!
//! Rows also covered elsewhere, referenced in docs/reliability.md:
//! SIGKILL of a real process against an external mock
//! (`daemon::process`), a monitor killed mid-stream and 8 monitors at once
//! (`telemetry::ipc`, `daemon::process`).

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use crate::common::fault::{DT, Lockstep, Row, campaign_config, mode_trace, record, unique};
use ibvsd::config::Config;
use ibvsd::ctl::Request;
use ibvsd::telemetry::Mode;

/// Real-time processes starve each other on 2 cores: one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

struct Dir(PathBuf);

impl Dir {
    fn new() -> Dir {
        let d = std::env::temp_dir().join(unique("ibvsd-fault-proc"));
        std::fs::create_dir_all(&d).unwrap();
        Dir(d)
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A child killed if the test ends first.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The embedded sim config with this test's socket and telemetry names,
/// tolerant of the noisy VM (the faults here are signals, not the bus).
fn config(dir: &Path) -> (PathBuf, Config) {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.detector.kind = ibvsd::config::DetectorKind::Truth;
    cfg.ctl.socket = dir.join("ctl.sock");
    cfg.telemetry.service = format!("ibvsd-fault/{}/state", unique("proc"));
    cfg.safety.max_bus_errors = 50;
    cfg.servo.bus_watchdog_ms = 1000;
    let p = dir.join("ibvsd.toml");
    std::fs::write(&p, cfg.to_toml_string().unwrap()).unwrap();
    (p, cfg)
}

fn spawn(config: &Path, extra: &[&str]) -> Proc {
    Proc(
        Command::new(env!("CARGO_BIN_EXE_ibvsd"))
            .args(["run", "--sim", "--config"])
            .arg(config)
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn ibvsd run --sim"),
    )
}

/// Poll `status` until the daemon answers in `mode`.
fn wait_mode(socket: &Path, mode: &str, timeout: Duration) {
    let end = Instant::now() + timeout;
    loop {
        if let Ok(r) = ibvsd::ctl::request(socket, &Request::Status, Duration::from_secs(5))
            && r.status.as_ref().is_some_and(|s| s.mode == mode)
        {
            return;
        }
        assert!(Instant::now() < end, "daemon never reported {mode}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn wait_exit(p: &mut Proc, timeout: Duration) -> std::process::ExitStatus {
    let end = Instant::now() + timeout;
    loop {
        if let Some(s) = p.0.try_wait().unwrap() {
            return s;
        }
        assert!(
            Instant::now() < end,
            "daemon did not exit within {timeout:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The mock's goal registers the daemon prints after its stop
/// ("sim: final goal velocity (register units) 11=0 12=0 …").
fn final_goals(stdout: &str) -> Vec<(u8, i32)> {
    let line = stdout
        .lines()
        .find(|l| l.starts_with("sim: final goal velocity"))
        .unwrap_or_else(|| panic!("no final goal line in {stdout}"));
    line.split_whitespace()
        .filter_map(|w| w.split_once('='))
        .map(|(id, v)| (id.parse().unwrap(), v.parse().unwrap()))
        .collect()
}

fn signal_row(sig: i32, name: &str) {
    let _serial = serial();
    let dir = Dir::new();
    let (path, cfg) = config(&dir.0);
    let mut d = spawn(&path, &["--duration", "120"]);
    wait_mode(&cfg.ctl.socket, "servoing", Duration::from_secs(60));
    let t0 = Instant::now();
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(d.0.id() as i32, sig) }, 0);
    let status = wait_exit(&mut d, Duration::from_secs(30));
    let wall = t0.elapsed();
    let mut stdout = String::new();
    std::io::Read::read_to_string(d.0.stdout.as_mut().unwrap(), &mut stdout).unwrap();
    assert!(status.success(), "{name}: exit {status}");
    let goals = final_goals(&stdout);
    assert_eq!(goals.len(), 4, "{stdout}");
    assert!(
        goals.iter().all(|(_, v)| *v == 0),
        "{name}: the mock's goal registers after exit: {goals:?}"
    );
    let mut row = Row::new("process", &format!("{name} mid-servo"), "stop");
    row.nonzero_allowed = "n/a (the mock's final goal registers are read instead)";
    row.observed = format!(
        "exit 0; the mock's goal velocity registers all 0 after exit ({}); torque stays on",
        goals
            .iter()
            .map(|(id, v)| format!("{id}={v}"))
            .collect::<Vec<_>>()
            .join(" ")
    );
    row.wall_ms = Some(wall.as_secs_f64() * 1e3);
    row.notes = "wall: signal to process exit".into();
    record(&row);
}

#[test]
fn sigterm_mid_servo_stops_the_arm_and_exits_zero() {
    signal_row(libc::SIGTERM, "SIGTERM");
}

#[test]
fn sigint_mid_servo_stops_the_arm_and_exits_zero() {
    signal_row(libc::SIGINT, "SIGINT");
}

#[test]
fn sigkilled_daemon_is_stopped_by_the_bus_watchdog_in_lockstep() {
    let mut cfg = campaign_config();
    cfg.ctl.enabled = false;
    let watchdog = Duration::from_millis(u64::from(cfg.servo.bus_watchdog_ms));
    let mut l = Lockstep::new(&cfg, false);
    l.run(100);
    let kill_cycle = l.next_cycle();
    let arm = l.d.chain().unwrap().arm();
    let clock = l.d.clock().clone();
    let t_kill = {
        // Keep the chain alive past the "kill": forget the daemon only.
        let t_kill = clock.now();
        let Lockstep { d, .. } = l;
        std::mem::forget(d);
        t_kill
    };
    // Step simulated time one period at a time and watch the true joints.
    let mut prev = arm.joint_angles();
    let mut stopped_at = None;
    for k in 1..=200u64 {
        clock.sleep_until(t_kill + DT * k as u32);
        let now = arm.joint_angles();
        if now == prev && stopped_at.is_none() {
            stopped_at = Some(k);
        } else if now != prev {
            stopped_at = None;
        }
        prev = now;
    }
    let cycles = stopped_at.expect("the arm stopped");
    let bound = (watchdog.as_nanos() / DT.as_nanos()) as u64 + 1;
    assert!(
        cycles <= bound,
        "stopped {cycles} periods after the kill (watchdog {watchdog:?})"
    );
    assert!(cycles > 1, "still moving right after the kill");
    let mut row = Row::new(
        "process",
        "SIGKILL (lockstep: the daemon vanishes mid-servo)",
        "stop (watchdog)",
    );
    row.nonzero_written_after = Some(false);
    row.cycles_to_safe = Some(cycles);
    row.nonzero_allowed =
        "nothing is written after a kill; the last goal runs until the servos' watchdog (100 ms)";
    row.observed = format!(
        "killed before cycle {kill_cycle}; every joint at rest {cycles} periods later ({} ms of sim time)",
        cycles * 5
    );
    row.notes = "real process against an external mock: daemon::process::\
                 sigkilled_daemon_is_stopped_by_the_external_mocks_bus_watchdog"
        .into();
    record(&row);
}

#[test]
fn cpu_hog_on_both_cores_is_ridden_through_safely() {
    let _serial = serial();
    let dir = Dir::new();
    let (_, mut cfg) = config(&dir.0);
    // As on the robot (config/omx.toml): the control thread alone at
    // SCHED_FIFO, so the hogs compete with everything but the loop. Needs
    // root (CI); otherwise the daemon warns and runs at normal priority.
    cfg.control_loop.rt_priority = 50;
    let path = dir.0.join("hog.toml");
    std::fs::write(&path, cfg.to_toml_string().unwrap()).unwrap();
    let csv = dir.0.join("run.csv");
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let hogs: Vec<_> = (0..2)
        .map(|_| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                let mut x = 0u64;
                while !stop.load(Ordering::Relaxed) {
                    x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
                }
            })
        })
        .collect();
    let t0 = Instant::now();
    let mut d = spawn(
        &path,
        &["--duration", "8", "--record", csv.to_str().unwrap()],
    );
    let status = wait_exit(&mut d, Duration::from_secs(120));
    stop.store(true, Ordering::Relaxed);
    for h in hogs {
        h.join().unwrap();
    }
    let wall = t0.elapsed();
    let mut stdout = String::new();
    std::io::Read::read_to_string(d.0.stdout.as_mut().unwrap(), &mut stdout).unwrap();
    assert!(status.success(), "exit {status}: {stdout}");
    assert!(final_goals(&stdout).iter().all(|(_, v)| *v == 0));
    let states = ibvsd::telemetry::csv::read_file(&csv).unwrap();
    assert!(states.len() > 100, "{} cycles", states.len());
    for w in states.windows(2) {
        assert_eq!(w[1].sequence, w[0].sequence + 1, "no gaps");
    }
    for s in &states {
        let moving = s.qdot_command.iter().any(|v| *v != 0.0);
        assert!(
            !moving || s.mode() == Mode::Servoing,
            "cycle {}: command {:?} in {:?}",
            s.sequence,
            s.qdot_command,
            s.mode()
        );
        assert_eq!(s.faults & ibvsd::telemetry::fault::NUMERIC, 0);
    }
    let last = states.last().unwrap();
    let lateness_max = states.iter().map(|s| s.jitter).fold(0.0, f64::max);
    let faults = states.iter().filter(|s| s.mode() == Mode::Fault).count();
    let mut row = Row::new(
        "process",
        "CPU hog: 2 busy threads (normal priority) on both cores, 8 s real-time run, control thread SCHED_FIFO 50",
        "ride through (or fault, never an unsafe command)",
    );
    row.nonzero_allowed = "yes, while servoing; none outside servoing (checked in the record)";
    row.observed = format!(
        "exit 0; {} cycles, {} overruns, max lateness {:.1} ms, {} cycles in fault; {}",
        states.len(),
        last.overruns,
        lateness_max * 1e3,
        faults,
        mode_trace(&states)
    );
    row.wall_ms = Some(wall.as_secs_f64() * 1e3);
    row.notes = format!(
        "the in-process mock and the vision thread stay at normal priority and share the \
         cores with the hogs{}",
        if crate::common::users::is_root() {
            ""
        } else {
            "; not root: no SCHED_FIFO"
        }
    );
    record(&row);
}

/// Socket inodes of process `pid` ("socket:[N]" fd links).
fn socket_inodes(pid: u32) -> HashSet<u64> {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .filter_map(|e| std::fs::read_link(e.ok()?.path()).ok())
        .filter_map(|l| {
            let s = l.to_string_lossy().into_owned();
            s.strip_prefix("socket:[")?.strip_suffix(']')?.parse().ok()
        })
        .collect()
}

/// Inodes in one of /proc/<pid>/net/{tcp,udp,raw,unix,netlink,...}.
fn table_inodes(pid: u32, table: &str) -> HashSet<u64> {
    let Ok(text) = std::fs::read_to_string(format!("/proc/{pid}/net/{table}")) else {
        return HashSet::new();
    };
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split_whitespace().collect();
    // tcp/udp/raw (v4, v6): "tx_queue rx_queue" and "tr tm->when" are one
    // data column each, so the inode is data column 9; unix and netlink
    // data line up with their headers.
    let col = match table {
        "unix" | "netlink" => header.iter().position(|h| *h == "Inode").unwrap_or(6),
        _ => 9,
    };
    lines
        .filter_map(|l| l.split_whitespace().nth(col)?.parse().ok())
        .collect()
}

#[test]
fn the_daemon_opens_no_network_socket() {
    let _serial = serial();
    let dir = Dir::new();
    let (path, cfg) = config(&dir.0);
    let mut d = spawn(&path, &["--duration", "60"]);
    wait_mode(&cfg.ctl.socket, "servoing", Duration::from_secs(60));
    let pid = d.0.id();
    let mine = socket_inodes(pid);
    let unix = table_inodes(pid, "unix");
    let netlink = table_inodes(pid, "netlink");
    assert!(!mine.is_empty(), "the daemon holds its ctl socket at least");
    assert!(
        mine.iter().any(|i| unix.contains(i)),
        "parsing check: the ctl socket's inode is in /proc/net/unix"
    );
    let mut network = Vec::new();
    for t in [
        "tcp", "tcp6", "udp", "udp6", "udplite", "udplite6", "raw", "raw6",
    ] {
        let inodes = table_inodes(pid, t);
        for i in mine.intersection(&inodes) {
            network.push(format!("{t}:{i}"));
        }
    }
    assert!(network.is_empty(), "network sockets: {network:?}");
    let other: Vec<_> = mine
        .iter()
        .filter(|i| !unix.contains(i) && !netlink.contains(i))
        .collect();
    assert!(
        other.is_empty(),
        "sockets neither unix nor netlink: {other:?}"
    );
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(pid as i32, libc::SIGTERM) }, 0);
    assert!(wait_exit(&mut d, Duration::from_secs(30)).success());
    let mut row = Row::new(
        "process",
        "network exposure: sockets of a running daemon",
        "none",
    );
    row.nonzero_allowed = "n/a";
    row.observed = format!(
        "{} sockets, all AF_UNIX ({} in /proc/net/unix) or netlink; none in tcp/udp/raw (v4, v6)",
        mine.len(),
        mine.iter().filter(|i| unix.contains(i)).count()
    );
    record(&row);
}
