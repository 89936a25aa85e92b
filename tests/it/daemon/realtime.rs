//! The daemon in real time against the mock chain. Wall-clock timing is
//! never asserted (the VM is noisy): only outcomes (convergence, a clean
//! stop, the exit code).

use std::io::Read;
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use ibvsd::config::Config;
use ibvsd::control::StopAfter;
use ibvsd::control::sink::SharedVecSink;
use ibvsd::daemon::{Daemon, RunOptions};
use ibvsd::telemetry::Mode;

use crate::common::ibvsd_ok;

/// The embedded config with a 1 s bus watchdog and a larger bus-failure
/// budget: on a 2-core VM shared with compilers a thread can stall past the
/// real 100 ms (or miss five 20 ms reply deadlines in a row), which
/// correctly trips the servos / faults the run; that is not what these
/// tests test (the lockstep tests cover faults exactly).
fn tolerant_config() -> Config {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.detector.kind = ibvsd::config::DetectorKind::Truth;
    cfg.servo.bus_watchdog_ms = 1000;
    cfg.safety.max_bus_errors = 50;
    cfg.ctl.socket = std::env::temp_dir().join(format!("ibvsd-rt-{}.sock", std::process::id()));
    cfg
}

/// The real-time tests run one at a time: concurrently on 2 cores they
/// starve each other's 5 ms loops, which tests the VM, not the daemon.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn real_time_sim_converges() {
    let _serial = serial();
    let mut cfg = tolerant_config();
    cfg.ctl.enabled = false;
    // "Converged" here is the supervisor's own verdict at 1 px (320×180),
    // not the lockstep paper run's 0.1 px: real time on a shared VM adds
    // feature age and stalls, and convergence is what this test is about.
    cfg.ibvs.convergence_px = 4.0;
    let sink = SharedVecSink::new();
    let opts = RunOptions {
        sim: true,
        ..RunOptions::default()
    };
    let d = Daemon::build(&cfg, &opts, Some(Box::new(sink.clone()))).unwrap();
    let summary = d
        .run(
            StopAfter::Duration(Duration::from_secs(10)),
            &AtomicBool::new(false),
        )
        .unwrap();
    let states = sink.states();
    let last = states.last().unwrap();
    eprintln!("{}", summary.stats.report());
    let threshold = cfg.ibvs.convergence_px * cfg.pixel_scale()[0];
    assert!(
        last.error_norm < threshold * 2.0,
        "final ‖e‖ = {} px, mode {:?}, faults {:#x}\n{}",
        last.error_norm,
        Mode::from_u8(last.mode),
        last.faults,
        summary.stats.report()
    );
    assert!(summary.frames > 0);
    for s in &summary.final_servos {
        assert_eq!(s.goal_velocity, 0, "servo {} stopped at exit", s.id);
    }
}

#[test]
fn sigint_mid_servo_stops_the_arm_and_exits_zero() {
    let _serial = serial();
    let dir = std::env::temp_dir().join(format!("ibvsd-sigint-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("run.csv");
    let cfg_path = dir.join("sim.toml");
    std::fs::write(&cfg_path, tolerant_config().to_toml_string().unwrap()).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .args(["run", "--sim", "--duration", "60", "--config"])
        .arg(&cfg_path)
        .arg("--record")
        .arg(&csv)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the loop is recording, then well into the servo (the
    // error takes ~5 s to fall below 1 px).
    let t0 = Instant::now();
    while std::fs::metadata(&csv).map_or(0, |m| m.len()) == 0 {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "daemon never started"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: plain kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let status = child.wait().unwrap();
    let mut out = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    assert_eq!(status.code(), Some(0), "stdout:\n{out}\nstderr:\n{err}");
    // The loop was servoing (moving) right up to the signal.
    let states = ibvsd::telemetry::csv::read_file(&csv).unwrap();
    let last = states.last().unwrap();
    assert_eq!(Mode::from_u8(last.mode), Mode::Servoing, "{last:?}");
    assert!(
        last.error_norm > 2.0,
        "still far from the goal: {} px",
        last.error_norm
    );
    for w in states.windows(2) {
        assert_eq!(w[1].sequence, w[0].sequence + 1, "no gaps in the record");
    }
    // After the stop the mock reads back zero goal velocity on every joint.
    let line = out
        .lines()
        .find(|l| l.starts_with("sim: final goal velocity"))
        .unwrap_or_else(|| panic!("no final snapshot in:\n{out}"));
    for id in [11, 12, 13, 14] {
        assert!(line.contains(&format!("{id}=0")), "{line}");
    }
    assert!(out.contains("control loop:"), "exit report printed:\n{out}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn lockstep_run_through_the_binary_records_the_papers_experiment() {
    let dir = std::env::temp_dir().join(format!("ibvsd-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("paper.csv");
    let cfg_path = dir.join("sim.toml");
    // The embedded config, but converged only below 0.05 px at 320×180
    // (0.2 at the config's 1280×720), so the run goes the full 1500 steps.
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.detector.kind = ibvsd::config::DetectorKind::Truth;
    cfg.ibvs.convergence_px = 0.2;
    cfg.ctl.enabled = false;
    std::fs::write(&cfg_path, cfg.to_toml_string().unwrap()).unwrap();
    let (cfg_path, csv_path) = (cfg_path.to_str().unwrap(), csv.to_str().unwrap());
    let out = ibvsd_ok(&[
        "run",
        "--sim",
        "--lockstep",
        "--iterations",
        "1500",
        "--config",
        cfg_path,
        "--record",
        csv_path,
    ]);
    let states = ibvsd::telemetry::csv::read_file(&csv).unwrap();
    assert_eq!(states.len(), 1500);
    let e = states.last().unwrap().error_norm;
    assert!(e < 0.1, "final ‖e‖ = {e} px");
    assert!(states[0].error_norm > 80.0);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("1500 cycles, 0 overruns"), "{stdout}");
    let _ = std::fs::remove_dir_all(&dir);
}
