//! The daemon as one process among several: the mock servo chain as its own
//! process (`ibvs-sim servos`, true arm state over iceoryx2), telemetry
//! monitors (`ibvs-monitor`) and the operator CLI (`ibvsd ctl`), all real
//! binaries. Wall-clock time is only bounded generously ("it finishes");
//! the watchdog stop time is measured and printed, not asserted.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use ibvs_sim::arm_service::{ArmSample, RemoteArm};
use ibvsd::config::{CameraSource, Config, DetectorKind, ServoBackend};
use ibvsd::telemetry::{Mode, State, Subscriber};

/// The `ibvs-sim` binary, next to `ibvsd` in the same target folder. Cargo
/// builds only this package's binaries for its integration tests, so build
/// it here, in the same profile, when it is missing.
fn ibvs_sim_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        let dir = Path::new(env!("CARGO_BIN_EXE_ibvsd")).parent().unwrap();
        let profile = match dir.file_name().and_then(|n| n.to_str()) {
            Some("debug") | None => "dev".to_owned(),
            Some(other) => other.to_owned(),
        };
        let bin = dir.join("ibvs-sim");
        if bin.exists() {
            // A nested cargo would wait on the build lock `cargo test`
            // may still hold: build it with the tests
            // (`cargo build -p ibvs-sim --bin ibvs-sim`) to refresh it.
            return bin;
        }
        let status = Command::new(env!("CARGO"))
            .args([
                "build",
                "-q",
                "-p",
                "ibvs-sim",
                "--bin",
                "ibvs-sim",
                "--profile",
            ])
            .arg(&profile)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .status()
            .expect("run cargo to build ibvs-sim");
        assert!(status.success(), "cargo build -p ibvs-sim failed");
        let bin = dir.join("ibvs-sim");
        assert!(bin.exists(), "{} missing after the build", bin.display());
        bin
    })
}

/// A per-test folder, removed at the end.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let d = std::env::temp_dir().join(format!("ibvsd-proc-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Unique iceoryx2 service names per test and test process.
fn service(tag: &str) -> String {
    format!("ibvsd-proc-test/{}/{tag}", std::process::id())
}

/// A child killed (SIGKILL) if the test ends before it does.
struct Proc(Child);

impl Proc {
    fn pid(&self) -> i32 {
        self.0.id() as i32
    }

    fn signal(&self, sig: i32) {
        // SAFETY: kill(2) on our own child's pid.
        assert_eq!(unsafe { libc::kill(self.pid(), sig) }, 0);
    }

    /// Wait for the exit, at most `timeout`.
    fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let end = Instant::now() + timeout;
        loop {
            if let Some(s) = self.0.try_wait().unwrap() {
                return s;
            }
            assert!(Instant::now() < end, "pid {} did not exit", self.pid());
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The mock chain as its own process and a reader of its true state.
struct Mock {
    _proc: Proc,
    link: PathBuf,
    arm: RemoteArm,
}

fn spawn_mock(dir: &Path, arm_service: &str, q0: &[f64; 4]) -> Mock {
    let link = dir.join("tty");
    let angles: Vec<String> = q0.iter().map(|a| a.to_string()).collect();
    let mut child = Command::new(ibvs_sim_bin())
        .args(["servos", "--link"])
        .arg(&link)
        .arg(format!("--angles={}", angles.join(",")))
        .args(["--arm-service", arm_service])
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn ibvs-sim servos");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let proc = Proc(child);
    assert!(line.starts_with("/dev/"), "ibvs-sim printed {line:?}");
    assert!(link.exists(), "ibvs-sim did not link {}", link.display());
    let arm = RemoteArm::open(arm_service).unwrap();
    arm.wait_for(0, Duration::from_secs(10)).unwrap();
    Mock {
        _proc: proc,
        link,
        arm,
    }
}

/// The embedded sim config made tolerant of the noisy VM (1 s watchdog,
/// 50 bus errors, reply deadline just under the 5 ms period), with this test's names.
fn base_config(dir: &Path, tag: &str) -> Config {
    let mut cfg = Config::embedded_sim().unwrap();
    // Exact corners, and the paper's threshold (0.05 px at 320×180) that
    // only exact corners reach: the embedded 3 px fits the ONNX model.
    cfg.detector.kind = ibvsd::config::DetectorKind::Truth;
    cfg.ibvs.convergence_px = 0.2;
    cfg.servo.bus_watchdog_ms = 1000;
    cfg.servo.cycle_deadline_us = 4_500;
    cfg.safety.max_bus_errors = 50;
    cfg.telemetry.enabled = true;
    cfg.telemetry.service = service(&format!("{tag}/state"));
    cfg.ctl.socket = dir.join("ctl.sock");
    cfg
}

/// Config for the daemon against an external mock on `mock.link`.
fn external_config(dir: &Path, tag: &str, mock: &Mock) -> Config {
    let mut cfg = base_config(dir, tag);
    cfg.servo.backend = ServoBackend::Serial;
    cfg.servo.port = mock.link.clone();
    cfg.detector.kind = DetectorKind::Truth;
    cfg.camera.source = CameraSource::Sim;
    cfg.sim.arm_service = mock.arm.service().to_owned();
    cfg
}

fn write_config(dir: &Path, cfg: &Config) -> PathBuf {
    let p = dir.join("ibvsd.toml");
    std::fs::write(&p, cfg.to_toml_string().unwrap()).unwrap();
    p
}

fn spawn_daemon(config: &Path, args: &[&str]) -> Proc {
    Proc(
        Command::new(env!("CARGO_BIN_EXE_ibvsd"))
            .args(["run", "--config"])
            .arg(config)
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("spawn ibvsd run"),
    )
}

/// The daemon's telemetry seen from the test.
struct Telemetry {
    sub: Subscriber,
    last: Option<State>,
}

impl Telemetry {
    fn open(service: &str) -> Telemetry {
        let end = Instant::now() + Duration::from_secs(30);
        loop {
            match Subscriber::open(service) {
                Ok(sub) => return Telemetry { sub, last: None },
                Err(e) => assert!(Instant::now() < end, "telemetry {service}: {e}"),
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The newest State, waiting for one if none came yet.
    fn newest(&mut self) -> State {
        self.wait(|_| true, Duration::from_secs(10), "any State")
    }

    /// Wait for a State with `pred`, at most `timeout`.
    fn wait(&mut self, pred: impl Fn(&State) -> bool, timeout: Duration, what: &str) -> State {
        let end = Instant::now() + timeout;
        loop {
            while let Some(s) = self.sub.receive().unwrap() {
                self.last = Some(s);
            }
            if let Some(s) = self.last
                && pred(&s)
            {
                return s;
            }
            assert!(
                Instant::now() < end,
                "no State with {what} within {timeout:?}; last: {:?}",
                self.last
                    .map(|s| (Mode::from_u8(s.mode), s.error_norm, s.faults))
            );
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// A State of a cycle that began after now (so it reflects every
    /// command already answered).
    fn fresh(&mut self) -> State {
        let seq = self.newest().sequence;
        self.wait(
            |s| s.sequence > seq + 1,
            Duration::from_secs(10),
            "a new cycle",
        )
    }
}

fn ctl(socket: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .args(["ctl", "--timeout", "20", "--socket"])
        .arg(socket)
        .args(args)
        .output()
        .expect("run ibvsd ctl")
}

/// `ibvsd ctl` that must be accepted; returns the reply JSON.
fn ctl_ok(socket: &Path, args: &[&str]) -> serde_json::Value {
    let o = ctl(socket, args);
    assert!(
        o.status.success(),
        "ctl {args:?} refused: {} {}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

fn status_mode(socket: &Path) -> String {
    let v = ctl_ok(socket, &["status"]);
    v["status"]["mode"].as_str().unwrap().to_owned()
}

/// Corners (detector px) as a `set-desired` argument (config px).
fn corners_arg(s: &[f64; 8], scale: [f64; 2]) -> String {
    let v: Vec<String> = s
        .iter()
        .enumerate()
        .map(|(i, x)| format!("{:.6}", x / scale[i % 2]))
        .collect();
    v.join(",")
}

fn max_diff(a: &[f64; 8], b: &[f64; 8]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn moving(s: &ArmSample) -> bool {
    s.joint_velocities().iter().any(|v| v.abs() > 1e-3)
}

/// These tests each run a real-time daemon plus a mock and monitors as
/// separate processes. Run concurrently on a 2-core machine they starve each
/// other (and the daemon's 5 ms loop) of CPU, which tests the VM, not the
/// daemon: one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

#[test]
fn external_mock_truth_detector_converges() {
    let _serial = serial();
    let dir = TempDir::new("ext");
    let q0 = Config::embedded_sim().unwrap().sim.q0;
    let mock = spawn_mock(&dir.0, &service("ext/arm"), &q0);
    let cfg = external_config(&dir.0, "ext", &mock);
    let scale = cfg.pixel_scale();
    let mut daemon = spawn_daemon(
        &write_config(&dir.0, &cfg),
        &["--autostart", "--duration", "60"],
    );
    let mut tele = Telemetry::open(&cfg.telemetry.service);
    let s = tele.wait(
        |s| s.error_norm / scale[0] < 1.0 && Mode::from_u8(s.mode) != Mode::Fault,
        Duration::from_secs(40),
        "‖e‖ < 1 px",
    );
    // The truth the detector saw is the mock's: the arm really moved, and
    // what the daemon reads over the bus is where the mock says it is.
    let truth = mock.arm.latest().unwrap();
    let moved = (0..4)
        .map(|i| (truth.angles[i] - q0[i]).abs())
        .fold(0.0, f64::max);
    assert!(moved > 0.01, "the mock arm moved only {moved} rad");
    for i in 0..4 {
        assert!(
            (s.q[i] - truth.angles[i]).abs() < 0.01,
            "joint {i}: bus {} vs true {}",
            s.q[i],
            truth.angles[i]
        );
    }
    daemon.signal(libc::SIGINT);
    assert!(daemon.wait(Duration::from_secs(20)).success());
    let v = mock
        .arm
        .wait_for(truth.sequence + 50, Duration::from_secs(5))
        .unwrap();
    assert!(
        !moving(&v),
        "mock still moving after exit: {:?}",
        v.joint_velocities()
    );
}

#[test]
fn sigkilled_daemon_is_stopped_by_the_external_mocks_bus_watchdog() {
    let _serial = serial();
    let dir = TempDir::new("kill");
    let q0 = Config::embedded_sim().unwrap().sim.q0;
    let mock = spawn_mock(&dir.0, &service("kill/arm"), &q0);
    let mut cfg = external_config(&dir.0, "kill", &mock);
    cfg.servo.bus_watchdog_ms = 100;
    let mut daemon = spawn_daemon(
        &write_config(&dir.0, &cfg),
        &["--autostart", "--duration", "60"],
    );
    let end = Instant::now() + Duration::from_secs(30);
    while !mock.arm.latest().is_some_and(|s| moving(&s)) {
        assert!(Instant::now() < end, "the daemon never moved the arm");
        std::thread::sleep(Duration::from_millis(1));
    }
    let t0 = Instant::now();
    daemon.signal(libc::SIGKILL);
    let stopped = loop {
        let s = mock.arm.latest().unwrap();
        if !moving(&s) && s.joint_velocities().iter().all(|v| *v == 0.0) {
            break t0.elapsed();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "joints still moving 5 s after SIGKILL: {:?}",
            s.joint_velocities()
        );
        std::thread::sleep(Duration::from_millis(1));
    };
    eprintln!(
        "SIGKILL -> all joints stopped by the mock's {} ms bus watchdog: {:.1} ms",
        cfg.servo.bus_watchdog_ms,
        stopped.as_secs_f64() * 1e3
    );
    assert!(!daemon.wait(Duration::from_secs(5)).success());
    // Stopped means stopped: the true pose no longer changes.
    let a = mock.arm.latest().unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let b = mock.arm.latest().unwrap();
    assert!(b.sequence > a.sequence + 10, "the mock stopped publishing");
    assert_eq!(a.joint_angles(), b.joint_angles(), "the arm drifted");
}

/// Sequence numbers of a telemetry CSV (header names the column).
fn sequences(csv: &Path) -> Vec<u64> {
    let text = std::fs::read_to_string(csv).unwrap();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header = lines.next().unwrap();
    let col = header.split(',').position(|h| h == "sequence").unwrap();
    lines
        .map(|l| l.split(',').nth(col).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn monitors_see_every_sample_and_a_killed_one_changes_nothing() {
    let _serial = serial();
    let dir = TempDir::new("mon");
    let mut cfg = base_config(&dir.0, "mon");
    cfg.ctl.enabled = false;
    let config = write_config(&dir.0, &cfg);
    let monitor = |out: &Path| {
        Proc(
            Command::new(env!("CARGO_BIN_EXE_ibvs-monitor"))
                .args([
                    "record",
                    "--wait",
                    "60",
                    "--service",
                    &cfg.telemetry.service,
                ])
                .arg("--out")
                .arg(out)
                .stdout(Stdio::null())
                .stderr(Stdio::inherit())
                .spawn()
                .expect("spawn ibvs-monitor"),
        )
    };
    let (a_csv, b_csv, d_csv) = (
        dir.0.join("a.csv"),
        dir.0.join("b.csv"),
        dir.0.join("d.csv"),
    );
    let mut a = monitor(&a_csv);
    let mut b = monitor(&b_csv);
    std::thread::sleep(Duration::from_millis(300));
    let mut daemon = spawn_daemon(
        &config,
        &[
            "--sim",
            "--duration",
            "30",
            "--record",
            d_csv.to_str().unwrap(),
        ],
    );
    // Kill the second monitor mid-run, once it is receiving.
    let mut tele = Telemetry::open(&cfg.telemetry.service);
    tele.wait(
        |s| s.sequence > 2000,
        Duration::from_secs(60),
        "10 s of cycles",
    );
    b.signal(libc::SIGKILL);
    assert!(!b.wait(Duration::from_secs(5)).success());
    let status = daemon.wait(Duration::from_secs(90));
    assert!(status.success(), "daemon: {status}");
    // Let the recorder drain, then stop it.
    std::thread::sleep(Duration::from_millis(500));
    a.signal(libc::SIGINT);
    assert!(a.wait(Duration::from_secs(10)).success());
    let check = Command::new(env!("CARGO_BIN_EXE_ibvs-monitor"))
        .arg("check")
        .arg(&a_csv)
        .output()
        .unwrap();
    assert!(
        check.status.success(),
        "ibvs-monitor check: {}{}",
        String::from_utf8_lossy(&check.stdout),
        String::from_utf8_lossy(&check.stderr)
    );
    let got = sequences(&a_csv);
    let all = sequences(&d_csv);
    let first = *got.first().unwrap();
    eprintln!(
        "monitor: {} samples from sequence {first}; daemon recorded {} (sequence {}..={})",
        got.len(),
        all.len(),
        all[0],
        all.last().unwrap()
    );
    // Every State the daemon published from the monitor's first one on.
    let expected: Vec<u64> = all.iter().copied().filter(|s| *s >= first).collect();
    assert_eq!(got, expected);
    assert!(
        got.len() > all.len() / 2,
        "the monitor subscribed very late"
    );
}

#[test]
fn ctl_commands_against_a_running_daemon() {
    let _serial = serial();
    let dir = TempDir::new("ctl");
    let q0 = Config::embedded_sim().unwrap().sim.q0;
    // External mock: no autostart (unlike --sim), so the daemon starts idle.
    let mock = spawn_mock(&dir.0, &service("ctl/arm"), &q0);
    let cfg = external_config(&dir.0, "ctl", &mock);
    let scale = cfg.pixel_scale();
    let sock = cfg.ctl.socket.clone();
    let mut daemon = spawn_daemon(&write_config(&dir.0, &cfg), &["--duration", "80"]);
    let mut tele = Telemetry::open(&cfg.telemetry.service);
    let end = Instant::now() + Duration::from_secs(20);
    while ctl(&sock, &["status"]).status.code() != Some(0) {
        assert!(Instant::now() < end, "ctl socket never answered");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(status_mode(&sock), "idle");
    let before = tele.fresh();
    assert!(before.features_valid != 0);
    let goal_b = before.desired; // the configured goal (view at q*)
    let view_a = before.corners; // the view at the start pose

    // Invalid commands are refused and change nothing.
    let three = "10,10,20,10,20,20";
    let nan = "10,10,20,10,20,20,NaN,20";
    let outside = "10,10,20,10,20,20,1e6,20";
    for args in [
        vec!["set-desired", three],
        vec!["set-desired", nan],
        vec!["set-desired", outside],
        vec!["launch"],
    ] {
        let o = ctl(&sock, &args);
        assert!(!o.status.success(), "ctl {args:?} was accepted");
    }
    let after = tele.fresh();
    assert_eq!(status_mode(&sock), "idle");
    assert_eq!(after.mode, before.mode);
    assert_eq!(after.desired, before.desired);

    // Teach the view at A: the goal becomes the current corners.
    ctl_ok(&sock, &["teach"]);
    let taught = tele.fresh().desired;
    assert!(
        max_diff(&taught, &view_a) < 1e-3,
        "taught {taught:?} vs {view_a:?}"
    );

    // Servo to B (the configured goal's view).
    ctl_ok(&sock, &["set-desired", &corners_arg(&goal_b, scale)]);
    assert!(max_diff(&tele.fresh().desired, &goal_b) < 1e-3);
    ctl_ok(&sock, &["start"]);
    let at_b = tele.wait(
        |s| s.error_norm / scale[0] < 1.0,
        Duration::from_secs(30),
        "‖e‖ < 1 px at B",
    );
    ctl_ok(&sock, &["hold"]);
    assert_eq!(status_mode(&sock), "idle");
    assert!(
        max_diff(&at_b.corners, &view_a) > 5.0,
        "B is not away from A"
    );

    // Back to the taught view from the displaced pose.
    ctl_ok(&sock, &["set-desired", &corners_arg(&taught, scale)]);
    ctl_ok(&sock, &["start"]);
    let mode = status_mode(&sock);
    assert!(mode == "servoing" || mode == "converged", "mode {mode}");
    let back = tele.wait(
        |s| s.error_norm / scale[0] < 1.0 && max_diff(&s.desired, &taught) < 1e-3,
        Duration::from_secs(30),
        "‖e‖ < 1 px back at A",
    );
    let off = max_diff(&back.corners, &view_a) / scale[0].min(scale[1]);
    assert!(off < 1.0, "back at A's view within {off} px");
    ctl_ok(&sock, &["stop"]);
    assert_eq!(status_mode(&sock), "idle");
    daemon.signal(libc::SIGINT);
    assert!(daemon.wait(Duration::from_secs(20)).success());
}
