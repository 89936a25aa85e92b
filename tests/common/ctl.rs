//! Shared by the `ctl_*` tests: temp dirs, a raw socket client and a fake
//! control loop that serves the [`CommandQueue`] from a real thread.
#![allow(dead_code)]

use std::io::{Read, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use ibvsd::config::CtlConfig;
use ibvsd::ctl::{CommandQueue, CtlServer, Reply, Request, ServerOptions, StatusReport};

/// A fresh directory (mode 0755, so other users can reach the socket),
/// removed on drop.
#[derive(Debug)]
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> TempDir {
        static N: AtomicU64 = AtomicU64::new(0);
        let n = N.fetch_add(1, Ordering::Relaxed);
        let p = std::env::temp_dir().join(format!("ibvsd-{tag}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
        TempDir(p)
    }

    pub fn join(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn ctl_config(socket: &Path, group: Option<&str>) -> CtlConfig {
    CtlConfig {
        enabled: true,
        socket: socket.to_path_buf(),
        group: group.map(str::to_string),
    }
}

/// Options with timeouts generous enough for a loaded 2-core VM.
pub fn opts() -> ServerOptions {
    ServerOptions {
        read_timeout: Duration::from_secs(5),
        answer_timeout: Duration::from_secs(5),
        queue_capacity: 8,
    }
}

/// Writes `bytes` as-is, half-closes, reads the reply (a reset after the
/// reply counts as its end) and parses it.
pub fn raw(socket: &Path, bytes: &[u8]) -> Reply {
    let mut s = UnixStream::connect(socket).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    // An oversized request may be cut off by the server: ignore EPIPE.
    let _ = s.write_all(bytes);
    let _ = s.shutdown(std::net::Shutdown::Write);
    let mut buf = Vec::new();
    let mut chunk = [0u8; 4096];
    loop {
        match s.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset && !buf.is_empty() => break,
            Err(e) => panic!("reading reply: {e}"),
        }
    }
    assert_eq!(
        buf.last(),
        Some(&b'\n'),
        "reply must end with a newline: {buf:?}"
    );
    serde_json::from_slice(&buf)
        .unwrap_or_else(|e| panic!("reply is not JSON ({e}): {}", String::from_utf8_lossy(&buf)))
}

pub fn status_report(sequence: u64) -> StatusReport {
    StatusReport {
        mode: "idle".into(),
        error_norm_px: 1.5,
        sequence,
        faults: 0,
        q: [0.1, -0.2, 0.3, -0.4],
        feature_age_s: 0.02,
    }
}

/// A stand-in control loop: drains the queue from its own thread like the
/// real loop does (try_next, never blocking), records every request it
/// receives, and answers `ok` with a status for `status`.
pub struct FakeLoop {
    pub seen: Arc<Mutex<Vec<Request>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl FakeLoop {
    pub fn spawn(mut queue: CommandQueue) -> FakeLoop {
        let seen = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (s2, st2) = (seen.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let mut seq = 0u64;
            while !st2.load(Ordering::Relaxed) {
                while let Some(cmd) = queue.try_next() {
                    seq += 1;
                    s2.lock().unwrap().push(cmd.request.clone());
                    let reply = match &cmd.request {
                        Request::Status => Reply {
                            ok: true,
                            message: "status".into(),
                            status: Some(status_report(seq)),
                        },
                        r => Reply::ok(format!("did {}", r.verb())),
                    };
                    cmd.reply.send(reply);
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        FakeLoop {
            seen,
            stop,
            thread: Some(thread),
        }
    }

    pub fn seen(&self) -> Vec<Request> {
        self.seen.lock().unwrap().clone()
    }
}

impl Drop for FakeLoop {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// A server on `<dir>/ctl.sock` served by a [`FakeLoop`].
pub fn serve(dir: &TempDir, group: Option<&str>) -> (CtlServer, FakeLoop) {
    let (server, queue) =
        CtlServer::spawn_with(&ctl_config(&dir.join("ctl.sock"), group), opts()).expect("spawn");
    (server, FakeLoop::spawn(queue))
}
