//! systemd's notify protocol through the real binary, against a fake
//! `NOTIFY_SOCKET` (a datagram socket this test binds): `READY=1` before
//! the loop runs, `STATUS=` on the mode change, `WATCHDOG=1` from the loop
//! while it runs (`WATCHDOG_USEC` set), `STOPPING=1` on SIGTERM and at the
//! end of a run; a path and an abstract (`@name`) socket alike.

use std::os::unix::net::UnixDatagram;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ibvsd::config::{Config, DetectorKind};

fn config(dir: &std::path::Path, tag: &str) -> std::path::PathBuf {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.detector.kind = DetectorKind::Truth;
    cfg.ctl.socket = dir.join("ctl.sock");
    cfg.telemetry.service = format!("ibvsd-notify/{}/{tag}/state", std::process::id());
    let p = dir.join("ibvsd.toml");
    std::fs::write(&p, cfg.to_toml_string().unwrap()).unwrap();
    p
}

fn spawn(config: &std::path::Path, notify_socket: &str, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .args(["run", "--sim", "--lockstep", "--config"])
        .arg(config)
        .args(extra)
        .env("NOTIFY_SOCKET", notify_socket)
        // 0.2 s: the loop pings every 50 ms of wall time.
        .env("WATCHDOG_USEC", "200000")
        .env_remove("WATCHDOG_PID")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn ibvsd run")
}

/// Next datagram, or `None` after the socket's read timeout.
fn recv(rx: &UnixDatagram) -> Option<String> {
    let mut buf = [0u8; 4096];
    let n = rx.recv(&mut buf).ok()?;
    Some(String::from_utf8_lossy(&buf[..n]).into_owned())
}

/// Messages until one satisfies `done` (that one included); fails after
/// `within` with what came.
fn until(rx: &UnixDatagram, within: Duration, done: impl Fn(&str) -> bool) -> Vec<String> {
    let end = Instant::now() + within;
    let mut got = Vec::new();
    while Instant::now() < end {
        if let Some(m) = recv(rx) {
            let stop = done(&m);
            got.push(m);
            if stop {
                return got;
            }
        }
    }
    panic!("no such message within {within:?}; got {got:?}");
}

fn has(msgs: &[String], line: &str) -> bool {
    msgs.iter().any(|m| m.lines().any(|l| l == line))
}

#[test]
fn ready_status_watchdog_and_stopping_on_sigterm() {
    let dir = crate::common::scratch_dir("notify-sigterm");
    let path = dir.join("notify.sock");
    let rx = UnixDatagram::bind(&path).unwrap();
    rx.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    // No --iterations: the lockstep run goes on until the signal.
    let child = spawn(&config(&dir, "sigterm"), path.to_str().unwrap(), &[]);
    let mut msgs = until(&rx, Duration::from_secs(120), |m| m.contains("READY=1"));
    assert!(
        !has(&msgs[..msgs.len() - 1], "WATCHDOG=1"),
        "pings before READY: {msgs:?}"
    );
    // The loop's own pings, several of them, and its first mode.
    for _ in 0..3 {
        msgs.extend(until(&rx, Duration::from_secs(30), |m| m == "WATCHDOG=1"));
    }
    assert!(has(&msgs, "STATUS=servoing"), "{msgs:?}");
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    msgs.extend(until(&rx, Duration::from_secs(30), |m| {
        m.lines().any(|l| l == "STOPPING=1")
    }));
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}\n{msgs:?}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn an_abstract_notify_socket_hears_a_whole_run() {
    let dir = crate::common::scratch_dir("notify-abstract");
    let name = format!("ibvsd-test-notify-{}", std::process::id());
    let addr = {
        use std::os::linux::net::SocketAddrExt;
        std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()).unwrap()
    };
    let rx = UnixDatagram::bind_addr(&addr).unwrap();
    rx.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let mut child = spawn(
        &config(&dir, "abstract"),
        &format!("@{name}"),
        &["--iterations", "300"],
    );
    // Read while it runs (as systemd does: the queue holds only a few
    // datagrams, and a full one drops the newest), then what is left.
    let mut msgs = Vec::new();
    let status = loop {
        if let Some(m) = recv(&rx) {
            msgs.push(m);
        }
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
    };
    while let Some(m) = recv(&rx) {
        msgs.push(m);
    }
    assert!(status.success(), "{status}");
    let pos = |line: &str| {
        msgs.iter()
            .position(|m| m.lines().any(|l| l == line))
            .unwrap_or_else(|| panic!("no {line}: {msgs:?}"))
    };
    assert!(pos("READY=1") < pos("STATUS=servoing"), "{msgs:?}");
    assert!(pos("READY=1") < pos("STOPPING=1"), "{msgs:?}");
    // The loop pings at once on its first cycle.
    assert!(has(&msgs, "WATCHDOG=1"), "{msgs:?}");
}
