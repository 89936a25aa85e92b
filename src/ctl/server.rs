//! The server side: the socket, its accept thread and the queue of
//! validated commands the control loop drains.
//!
//! One thread accepts and serves connections one at a time. Each connection
//! has a hard deadline for its request (a silent or trickling client is cut
//! off, so it delays the next operator by at most `read_timeout` and can
//! never wedge the thread) and the daemon has `answer_timeout` to reply.
//! Only requests that passed [`Request::parse`] and the access check reach
//! the [`CommandQueue`]; the control loop takes them with
//! [`CommandQueue::try_next`], which never blocks and never allocates when
//! the queue is empty.

use std::fs::File;
use std::io::{self, Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::fs::{FileTypeExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use super::CtlError;
use super::access::{self, AccessPolicy};
use super::protocol::{MAX_REQUEST_BYTES, Reply, Request};
use crate::config::CtlConfig;

/// Timeouts and sizes of the server; [`Default`] is what the daemon uses.
#[derive(Debug, Clone)]
pub struct ServerOptions {
    /// Time a client has, from accept, to send its whole request.
    pub read_timeout: Duration,
    /// Time the daemon has to answer a forwarded command.
    pub answer_timeout: Duration,
    /// Commands that may wait for the control loop at once.
    pub queue_capacity: usize,
}

impl Default for ServerOptions {
    fn default() -> Self {
        ServerOptions {
            read_timeout: Duration::from_secs(2),
            answer_timeout: Duration::from_secs(1),
            queue_capacity: 8,
        }
    }
}

/// The one-shot reply channel of a [`PendingCommand`].
///
/// Dropping it unanswered replies `{ok:false,"daemon did not answer"}`, so
/// a command the loop forgets still gets an answer at once.
#[derive(Debug)]
pub struct ReplySlot {
    tx: Option<SyncSender<Reply>>,
}

impl ReplySlot {
    /// Answers the command. Never blocks; if the server already gave up on
    /// it (timeout), the reply is dropped.
    pub fn send(mut self, reply: Reply) {
        if let Some(tx) = self.tx.take() {
            let _ = tx.try_send(reply);
        }
    }
}

impl Drop for ReplySlot {
    fn drop(&mut self) {
        if let Some(tx) = self.tx.take() {
            let _ = tx.try_send(Reply::refused("daemon did not answer"));
        }
    }
}

/// A validated command from an authorised peer, waiting for the loop.
#[derive(Debug)]
pub struct PendingCommand {
    /// What the operator asked for (already validated).
    pub request: Request,
    /// Where the answer goes.
    pub reply: ReplySlot,
    received: Instant,
}

/// The control loop's end of the command channel.
#[derive(Debug)]
pub struct CommandQueue {
    rx: Receiver<PendingCommand>,
    max_age: Duration,
}

impl CommandQueue {
    /// The next command, if any. Non-blocking; no allocation when empty.
    ///
    /// Commands older than half the server's answer timeout are discarded
    /// unapplied (their client is, or is about to be, told "daemon did not
    /// answer"): after a stall the loop must not execute a command the
    /// operator was told had failed.
    pub fn try_next(&mut self) -> Option<PendingCommand> {
        loop {
            let cmd = self.rx.try_recv().ok()?;
            if cmd.received.elapsed() <= self.max_age {
                return Some(cmd);
            }
            tracing::warn!(
                cmd = cmd.request.verb(),
                "discarding stale operator command"
            );
        }
    }
}

/// The running command socket. Dropping it (or [`CtlServer::shutdown`])
/// stops the accept thread and removes the socket file.
#[derive(Debug)]
pub struct CtlServer {
    path: PathBuf,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    /// (dev, ino) of the socket we bound: we only ever unlink that one.
    identity: (u64, u64),
    /// flock on `<socket>.lock`, held for our lifetime.
    _lock: File,
}

impl CtlServer {
    /// Binds `cfg.socket` with [`ServerOptions::default`]; see
    /// [`CtlServer::spawn_with`].
    pub fn spawn(cfg: &CtlConfig) -> Result<(CtlServer, CommandQueue), CtlError> {
        Self::spawn_with(cfg, ServerOptions::default())
    }

    /// Binds the socket (removing a stale one, refusing if another daemon
    /// holds it), sets mode 0660 and group `cfg.group`, and starts the
    /// accept thread. `cfg.enabled` is the caller's business.
    pub fn spawn_with(
        cfg: &CtlConfig,
        opts: ServerOptions,
    ) -> Result<(CtlServer, CommandQueue), CtlError> {
        let path = cfg.socket.clone();
        let group = match &cfg.group {
            Some(name) => match access::group_gid(name) {
                Ok(Some(gid)) => Some((name.clone(), gid)),
                Ok(None) => {
                    return Err(CtlError::UnknownGroup {
                        group: name.clone(),
                    });
                }
                Err(e) => return Err(CtlError::io(&path, "looking up ctl.group", e)),
            },
            None => None,
        };
        ensure_parent(&path)?;
        let lock = take_lock(&path)?;
        remove_stale(&path)?;
        let listener = UnixListener::bind(&path).map_err(|e| match e.kind() {
            io::ErrorKind::AddrInUse => CtlError::AlreadyRunning { path: path.clone() },
            _ => CtlError::io(&path, "bind", e),
        })?;
        // Mode after bind, so the umask does not matter.
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o660))
            .map_err(|e| CtlError::io(&path, "chmod 0660", e))?;
        if let Some((name, gid)) = &group
            && let Err(e) = std::os::unix::fs::chown(&path, None, Some(*gid))
        {
            tracing::warn!(
                socket = %path.display(), group = %name, error = %e,
                "could not give the socket to ctl.group; group members may be unable to connect"
            );
        }
        let meta = std::fs::symlink_metadata(&path).map_err(|e| CtlError::io(&path, "stat", e))?;
        let identity = (meta.dev(), meta.ino());
        listener
            .set_nonblocking(true)
            .map_err(|e| CtlError::io(&path, "set_nonblocking", e))?;

        let (tx, rx) = mpsc::sync_channel(opts.queue_capacity.max(1));
        let queue = CommandQueue {
            rx,
            max_age: opts.answer_timeout / 2,
        };
        let stop = Arc::new(AtomicBool::new(false));
        let worker = Worker {
            listener,
            tx,
            policy: AccessPolicy {
                own_uid: access::own_euid(),
                group,
            },
            opts,
            stop: stop.clone(),
        };
        let thread = std::thread::Builder::new()
            .name("ibvsd-ctl".into())
            .spawn(move || worker.run())
            .map_err(|e| CtlError::io(&path, "spawn ctl thread", e))?;
        tracing::info!(socket = %path.display(), "operator command socket listening");
        Ok((
            CtlServer {
                path,
                stop,
                thread: Some(thread),
                identity,
                _lock: lock,
            },
            queue,
        ))
    }

    /// The socket's path.
    pub fn socket_path(&self) -> &Path {
        &self.path
    }

    /// Stops the accept thread (at once, or after the connection in
    /// progress: at most `read_timeout + answer_timeout`) and removes the
    /// socket. Drop the [`CommandQueue`] first so that a command in flight
    /// is answered "shutting down" instead of waiting out the timeout.
    pub fn shutdown(self) {
        drop(self);
    }

    fn stop_thread(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        // Wake the accept poll at once; if the socket is gone, the poll
        // timeout notices the flag within 0.2 s anyway.
        let _ = UnixStream::connect(&self.path);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for CtlServer {
    fn drop(&mut self) {
        self.stop_thread();
        if let Ok(meta) = std::fs::symlink_metadata(&self.path)
            && (meta.dev(), meta.ino()) == self.identity
        {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Creates the socket's directory (mode 0750) if it is missing; under
/// systemd, RuntimeDirectory= has made it already.
fn ensure_parent(path: &Path) -> Result<(), CtlError> {
    let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) else {
        return Ok(());
    };
    if dir.exists() {
        return Ok(());
    }
    std::fs::create_dir_all(dir).map_err(|e| CtlError::io(dir, "create socket directory", e))?;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o750))
        .map_err(|e| CtlError::io(dir, "chmod 0750", e))
}

/// `<socket>.lock`, flocked: two daemons racing for one path cannot both
/// decide the socket is stale and remove each other's.
fn take_lock(path: &Path) -> Result<File, CtlError> {
    let mut lock_path = path.as_os_str().to_owned();
    lock_path.push(".lock");
    let lock_path = PathBuf::from(lock_path);
    let file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o600)
        .open(&lock_path)
        .map_err(|e| CtlError::io(&lock_path, "open lock file", e))?;
    // SAFETY: flock on an fd we own; no memory involved.
    let rc = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
    if rc != 0 {
        let e = io::Error::last_os_error();
        return Err(if e.kind() == io::ErrorKind::WouldBlock {
            CtlError::AlreadyRunning {
                path: path.to_path_buf(),
            }
        } else {
            CtlError::io(&lock_path, "flock", e)
        });
    }
    Ok(file)
}

/// A socket left by a killed daemon: remove it if nothing answers on it.
fn remove_stale(path: &Path) -> Result<(), CtlError> {
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(CtlError::io(path, "stat", e)),
    };
    if !meta.file_type().is_socket() {
        return Err(CtlError::NotASocket {
            path: path.to_path_buf(),
        });
    }
    match UnixStream::connect(path) {
        Ok(_) => Err(CtlError::AlreadyRunning {
            path: path.to_path_buf(),
        }),
        Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {
            tracing::warn!(socket = %path.display(), "removing stale socket (nothing listening)");
            std::fs::remove_file(path).map_err(|e| CtlError::io(path, "remove stale socket", e))
        }
        Err(e) => Err(CtlError::io(path, "probe existing socket", e)),
    }
}

/// The accept thread's state.
struct Worker {
    listener: UnixListener,
    tx: SyncSender<PendingCommand>,
    policy: AccessPolicy,
    opts: ServerOptions,
    stop: Arc<AtomicBool>,
}

impl Worker {
    fn run(self) {
        while !self.stop.load(Ordering::Relaxed) {
            if !wait_readable(&self.listener, 200) {
                continue;
            }
            match self.listener.accept() {
                // The wake-up connection from `stop_thread`.
                Ok(_) if self.stop.load(Ordering::Relaxed) => break,
                Ok((stream, _)) => self.serve(stream),
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                Err(e) => {
                    // EMFILE and friends: back off rather than spin.
                    tracing::warn!(error = %e, "ctl accept failed");
                    std::thread::sleep(Duration::from_millis(50));
                }
            }
        }
    }

    fn serve(&self, mut stream: UnixStream) {
        let reply = self.handle(&mut stream);
        let _ = stream.set_write_timeout(Some(self.opts.answer_timeout));
        let _ = stream.write_all(reply.to_line().as_bytes());
        let _ = stream.shutdown(std::net::Shutdown::Write);
    }

    fn handle(&self, stream: &mut UnixStream) -> Reply {
        if let Err(e) = stream.set_nonblocking(false) {
            return Reply::refused(format!("server error: {e}"));
        }
        let peer = match access::peer_cred(stream) {
            Ok(p) => p,
            Err(e) => {
                tracing::warn!(error = %e, "ctl: could not read peer credentials; refusing");
                return Reply::refused("permission denied: peer credentials unavailable");
            }
        };
        // Read the request even from a peer we will refuse: closing a Unix
        // socket with unread data resets the peer, which would lose our
        // reply.
        let line = read_request(stream, self.opts.read_timeout);
        if let Err(why) = self.policy.check(&peer) {
            tracing::warn!(uid = peer.uid, gid = peer.gid, pid = peer.pid, "ctl: {why}");
            return Reply::refused(why);
        }
        let request = match line.and_then(|l| Request::parse(&l).map_err(|e| e.0)) {
            Ok(r) => r,
            Err(why) => {
                tracing::info!(
                    uid = peer.uid,
                    pid = peer.pid,
                    "ctl: refused request: {why}"
                );
                return Reply::refused(why);
            }
        };
        let verb = request.verb();
        let (reply_tx, reply_rx) = mpsc::sync_channel(1);
        let cmd = PendingCommand {
            request,
            reply: ReplySlot { tx: Some(reply_tx) },
            received: Instant::now(),
        };
        match self.tx.try_send(cmd) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                return Reply::refused(format!(
                    "daemon busy: {} commands already waiting",
                    self.opts.queue_capacity
                ));
            }
            Err(TrySendError::Disconnected(_)) => {
                return Reply::refused("daemon is shutting down (command queue closed)");
            }
        }
        tracing::info!(
            uid = peer.uid,
            pid = peer.pid,
            cmd = verb,
            "ctl: command forwarded"
        );
        match reply_rx.recv_timeout(self.opts.answer_timeout) {
            Ok(r) => r,
            Err(RecvTimeoutError::Timeout) => Reply::refused(format!(
                "daemon did not answer within {} ms",
                self.opts.answer_timeout.as_millis()
            )),
            Err(RecvTimeoutError::Disconnected) => Reply::refused("daemon did not answer"),
        }
    }
}

/// One request line, within `timeout` from now and [`MAX_REQUEST_BYTES`].
/// The error is the message for the client.
fn read_request(stream: &mut UnixStream, timeout: Duration) -> Result<Vec<u8>, String> {
    let deadline = Instant::now() + timeout;
    let mut buf: Vec<u8> = Vec::with_capacity(256);
    let mut chunk = [0u8; 512];
    loop {
        if let Some(nl) = buf.iter().position(|&b| b == b'\n') {
            if buf[nl + 1..].iter().any(|b| !b.is_ascii_whitespace()) {
                return Err("one request per connection: data after the first line".into());
            }
            buf.truncate(nl);
            return Ok(buf);
        }
        if buf.len() > MAX_REQUEST_BYTES {
            return Err(format!(
                "request too large: more than {MAX_REQUEST_BYTES} bytes"
            ));
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(timeout_msg(timeout));
        }
        stream
            .set_read_timeout(Some(left))
            .map_err(|e| format!("server error: {e}"))?;
        match stream.read(&mut chunk) {
            Ok(0) => return Ok(buf), // EOF ends the request too
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                return Err(timeout_msg(timeout));
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(format!("error reading the request: {e}")),
        }
    }
}

fn timeout_msg(timeout: Duration) -> String {
    format!(
        "timed out waiting for a complete request line ({} ms)",
        timeout.as_millis()
    )
}

/// poll(2) the listener for up to `ms`, so the thread notices `stop`.
fn wait_readable(listener: &UnixListener, ms: i32) -> bool {
    let mut fd = libc::pollfd {
        fd: listener.as_raw_fd(),
        events: libc::POLLIN,
        revents: 0,
    };
    // SAFETY: one valid pollfd, count 1.
    let rc = unsafe { libc::poll(&mut fd, 1, ms) };
    rc > 0 && fd.revents & libc::POLLIN != 0
}
