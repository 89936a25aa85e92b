//! Telemetry over iceoryx2 between processes: this test process publishes
//! `State`s with `telemetry::Publisher`, the real `ibvs-monitor` binary
//! subscribes and records them to CSV, and `ibvs-monitor check` audits the
//! sequence numbers. Every test uses its own service name (pid + test), so
//! tests run in parallel without meeting.
//!
//! Lossless cases publish fewer samples than the subscriber buffer holds,
//! so they cannot depend on scheduling; nothing here asserts timing.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::time::{Duration, Instant};

use ibvsd::telemetry::csv::read_file;
use ibvsd::telemetry::{Publisher, State, StateSink, Subscriber};

/// Generous: the VM is shared and loaded.
const WAIT: Duration = Duration::from_secs(60);

fn service(test: &str) -> String {
    format!("ibvsd-test/{}/{test}", std::process::id())
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ibvsd-telemetry-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A deterministic, distinctive sample for sequence `k`.
fn sample(k: u64) -> State {
    let f = k as f64;
    State {
        version: State::VERSION,
        mode: 1,
        features_valid: 1,
        sequence: k,
        time_ns: 5_000_000 * k,
        overruns: (k / 100) as u32,
        q: [0.001 * f, -0.5, 0.25, f.sin()],
        corners: [f; 8],
        error_norm: 1000.0 / (1.0 + f),
        period: 0.005,
        ..State::default()
    }
}

fn monitor() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ibvs-monitor"))
}

/// `ibvs-monitor record` on `service` into `out`, plus extra arguments.
fn spawn_record(service: &str, out: &Path, extra: &[&str]) -> Child {
    monitor()
        .args(["record", "--service", service, "--wait", "60", "--out"])
        .arg(out)
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn ibvs-monitor")
}

fn wait_subscribers(p: &Publisher, n: usize) {
    let deadline = Instant::now() + WAIT;
    while p.subscriber_count() < n {
        assert!(
            Instant::now() < deadline,
            "only {} of {n} subscribers appeared",
            p.subscriber_count()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn wait_exit(child: &mut Child) -> ExitStatus {
    let deadline = Instant::now() + WAIT;
    loop {
        if let Some(st) = child.try_wait().unwrap() {
            return st;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("ibvs-monitor did not exit");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn publish_paced(p: &mut Publisher, range: std::ops::Range<u64>) {
    for k in range {
        p.publish(&sample(k)).expect("publish");
        std::thread::sleep(Duration::from_micros(500));
    }
}

fn check(file: &Path) -> Output {
    monitor().arg("check").arg(file).output().unwrap()
}

#[test]
fn monitor_records_2000_samples_in_order_and_check_finds_no_gap() {
    let s = service("record2000");
    let out = tmp("record2000.csv");
    let mut p = Publisher::open(&s, 2500, 16).unwrap();
    let mut child = spawn_record(&s, &out, &["--count", "2000"]);
    wait_subscribers(&p, 1);
    publish_paced(&mut p, 0..2000);
    let status = wait_exit(&mut child);
    assert!(status.success(), "record exit: {status:?}");
    let got = read_file(&out).unwrap();
    assert_eq!(got.len(), 2000);
    for (k, st) in got.iter().enumerate() {
        assert_eq!(*st, sample(k as u64), "row {k}");
    }
    let c = check(&out);
    assert!(c.status.success(), "{c:?}");
    let stdout = String::from_utf8_lossy(&c.stdout);
    assert!(
        stdout.contains("2000 samples") && stdout.contains("no gaps"),
        "{stdout}"
    );

    // The same file with rows 100..=102 cut out: check reports and fails.
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let mut cut: Vec<&str> = lines[..101].to_vec(); // header + rows 0..=99
    cut.extend_from_slice(&lines[104..]);
    let gap_file = tmp("gap.csv");
    std::fs::write(&gap_file, cut.join("\n") + "\n").unwrap();
    let c = check(&gap_file);
    assert_eq!(c.status.code(), Some(1), "{c:?}");
    let stdout = String::from_utf8_lossy(&c.stdout);
    assert!(
        stdout.contains("gap after sequence 99: next 103 (3 missing)"),
        "{stdout}"
    );
}

#[test]
fn check_rejects_a_file_that_is_not_a_state_csv() {
    let f = tmp("not-state.csv");
    std::fs::write(&f, "a,b,c\n1,2,3\n").unwrap();
    let c = check(&f);
    assert_eq!(c.status.code(), Some(1));
    let err = String::from_utf8_lossy(&c.stderr);
    assert!(
        err.contains("not-state.csv") && err.contains("line 1"),
        "{err}"
    );
    let c = check(&tmp("missing.csv"));
    assert_eq!(c.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&c.stderr).contains("missing.csv"));
}

#[test]
fn killing_the_monitor_mid_stream_costs_the_publisher_nothing() {
    let s = service("sigkill");
    let out = tmp("sigkill.csv");
    let mut p = Publisher::open(&s, 200, 16).unwrap();
    let mut child = spawn_record(&s, &out, &[]);
    wait_subscribers(&p, 1);
    publish_paced(&mut p, 0..300);
    child.kill().unwrap(); // SIGKILL
    let status = child.wait().unwrap();
    assert!(!status.success());
    // The dead subscriber's buffer fills and overflows: 10× its size, all fine.
    for k in 300..2300 {
        p.publish(&sample(k))
            .expect("publish after the monitor died");
    }
    // As a sink too: no error counted.
    for k in 2300..2400 {
        StateSink::publish(&mut p, &sample(k));
    }
    assert_eq!(p.error_count(), 0);
    // A new subscriber still gets everything from now on (opening also
    // cleans up the dead monitor's node).
    let mut sub = Subscriber::open(&s).unwrap();
    for k in 2400..2450 {
        p.publish(&sample(k)).unwrap();
    }
    for k in 2400..2450 {
        assert_eq!(sub.receive().unwrap().map(|s| s.sequence), Some(k));
    }
    assert_eq!(sub.receive().unwrap(), None);
    let deadline = Instant::now() + WAIT;
    while p.subscriber_count() != 1 {
        assert!(
            Instant::now() < deadline,
            "dead subscriber never cleaned up"
        );
        std::thread::sleep(Duration::from_millis(10));
        let _ = Subscriber::open(&s).unwrap();
    }
}

#[test]
fn eight_monitors_at_once_each_get_every_sample() {
    let s = service("eight");
    let mut p = Publisher::open(&s, 1000, 16).unwrap();
    let outs: Vec<PathBuf> = (0..8).map(|i| tmp(&format!("eight-{i}.csv"))).collect();
    let mut children: Vec<Child> = outs
        .iter()
        .map(|o| spawn_record(&s, o, &["--count", "500"]))
        .collect();
    wait_subscribers(&p, 8);
    publish_paced(&mut p, 0..500);
    for (child, out) in children.iter_mut().zip(&outs) {
        let status = wait_exit(child);
        assert!(status.success(), "{}: {status:?}", out.display());
        let got = read_file(out).unwrap();
        let seq: Vec<u64> = got.iter().map(|s| s.sequence).collect();
        assert_eq!(seq, (0..500).collect::<Vec<_>>(), "{}", out.display());
        assert_eq!(got[499], sample(499));
    }
}

#[test]
fn a_subscriber_that_never_reads_does_not_block_the_publisher() {
    let s = service("neverreads");
    let mut p = Publisher::open(&s, 100, 16).unwrap();
    let mut idle = Subscriber::open(&s).unwrap();
    assert_eq!(idle.buffer_size(), 100);
    // 10× its buffer, back to back.
    for k in 0..1000 {
        p.publish(&sample(k))
            .expect("publish with a full subscriber");
    }
    // It kept the newest 100: the oldest were overwritten.
    let mut seq = Vec::new();
    while let Some(st) = idle.receive().unwrap() {
        seq.push(st.sequence);
    }
    assert_eq!(seq, (900..1000).collect::<Vec<_>>());
}

#[test]
fn a_stopped_monitor_process_does_not_block_the_publisher() {
    let s = service("sigstop");
    let out = tmp("sigstop.csv");
    let mut p = Publisher::open(&s, 100, 16).unwrap();
    let mut child = spawn_record(&s, &out, &["--count", "100"]);
    wait_subscribers(&p, 1);
    let pid = child.id() as libc::pid_t;
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    for k in 0..1000 {
        p.publish(&sample(k))
            .expect("publish while the monitor is stopped");
    }
    // SAFETY: as above.
    unsafe { libc::kill(pid, libc::SIGCONT) };
    // Its buffer kept the newest 100, which complete its count.
    let status = wait_exit(&mut child);
    assert!(status.success(), "{status:?}");
    let seq: Vec<u64> = read_file(&out)
        .unwrap()
        .iter()
        .map(|s| s.sequence)
        .collect();
    assert_eq!(seq, (900..1000).collect::<Vec<_>>());
}

#[test]
fn record_stops_on_sigterm_and_after_duration() {
    let s = service("sigterm");
    let mut p = Publisher::open(&s, 1000, 16).unwrap();
    let out = tmp("sigterm.csv");
    let mut child = spawn_record(&s, &out, &[]);
    wait_subscribers(&p, 1);
    publish_paced(&mut p, 0..100);
    std::thread::sleep(Duration::from_millis(300));
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let status = wait_exit(&mut child);
    assert!(status.success(), "exit 0 on SIGTERM: {status:?}");
    // Whatever it had read is flushed, in order, from the start.
    let got = read_file(&out).unwrap();
    assert!(got.len() <= 100);
    assert!(got.iter().enumerate().all(|(i, s)| *s == sample(i as u64)));

    let out2 = tmp("duration.csv");
    let mut child = spawn_record(&s, &out2, &["--duration", "0.3"]);
    let status = wait_exit(&mut child);
    assert!(status.success(), "{status:?}");
    // Nothing published meanwhile: header only, still a valid file.
    assert_eq!(read_file(&out2).unwrap().len(), 0);
}

#[test]
fn record_refuses_a_missing_service_after_wait() {
    let out = monitor()
        .args([
            "record",
            "--service",
            &service("nobody"),
            "--wait",
            "0.2",
            "--out",
        ])
        .arg(tmp("nobody.csv"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("nobody") && err.contains("did not appear"),
        "{err}"
    );
}

#[test]
fn watch_prints_the_newest_sample_and_exits_on_sigint() {
    let s = service("watch");
    let mut p = Publisher::open(&s, 1000, 16).unwrap();
    let mut child = monitor()
        .args(["watch", "--service", &s, "--rate", "20", "--wait", "60"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_subscribers(&p, 1);
    let (tx, rx) = std::sync::mpsc::channel();
    let stdout = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    // Publish until a line showing a published sample arrives.
    let deadline = Instant::now() + WAIT;
    let mut k = 0;
    let line = loop {
        assert!(Instant::now() < deadline, "no watch line");
        p.publish(&sample(k)).unwrap();
        k += 1;
        if let Ok(l) = rx.recv_timeout(Duration::from_millis(2))
            && l.starts_with("seq")
        {
            break l;
        }
    };
    assert!(
        line.contains("servoing") && line.contains("|e|") && line.contains("overruns"),
        "{line}"
    );
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    let status = wait_exit(&mut child);
    assert!(status.success(), "{status:?}");
}
