//! systemd's notify protocol (`Type=notify`, `WatchdogSec=`), spoken
//! directly: one datagram per message on a Unix socket connected once to
//! `$NOTIFY_SOCKET` (a path, or `@name` in the abstract namespace).
//!
//! - `READY=1` once the servos are started (and homed) and the loop is
//!   about to run; `EXTEND_TIMEOUT_USEC=` before a long homing move;
//! - `STATUS=` on every mode change, from the control loop;
//! - `WATCHDOG=1` from the control loop itself, four times per
//!   `$WATCHDOG_USEC`, so that a stuck loop (not just a live process) is
//!   what systemd restarts;
//! - `STOPPING=1` on SIGTERM/SIGINT and at the end of a run.
//!
//! The socket is non-blocking: a send never waits (a full queue drops the
//! message), and [`LoopNotifier::on_cycle`] allocates nothing: its
//! messages are static byte strings and the watchdog clock is `Instant`.
//! Without `$NOTIFY_SOCKET` (not under systemd) everything here is a no-op.

use std::io::Write;
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::time::{Duration, Instant};

use crate::telemetry::Mode;

/// A socket connected to systemd's notify socket.
#[derive(Debug)]
pub struct Notifier {
    sock: UnixDatagram,
}

impl Notifier {
    /// Connect to `$NOTIFY_SOCKET`; `None` when it is unset or empty, or
    /// (with a warning) when it cannot be reached.
    pub fn from_env() -> Option<Notifier> {
        let addr = std::env::var_os("NOTIFY_SOCKET").filter(|s| !s.is_empty())?;
        match Self::connect(Path::new(&addr)) {
            Ok(n) => Some(n),
            Err(e) => {
                tracing::warn!(
                    "NOTIFY_SOCKET={}: cannot connect ({e}); not notifying systemd",
                    addr.to_string_lossy()
                );
                None
            }
        }
    }

    /// Connect to `addr`: a socket path, or `@name` for the abstract
    /// namespace. Non-blocking from here on.
    pub fn connect(addr: &Path) -> std::io::Result<Notifier> {
        use std::os::unix::ffi::OsStrExt;
        let bytes = addr.as_os_str().as_bytes();
        let sock = UnixDatagram::unbound()?;
        if let Some(name) = bytes.strip_prefix(b"@") {
            use std::os::linux::net::SocketAddrExt;
            let a = std::os::unix::net::SocketAddr::from_abstract_name(name)?;
            sock.connect_addr(&a)?;
        } else {
            sock.connect(addr)?;
        }
        sock.set_nonblocking(true)?;
        Ok(Notifier { sock })
    }

    /// Send one message (`KEY=VALUE` lines); never blocks, allocates
    /// nothing. `false` if it was not sent (queue full, systemd gone).
    pub fn send(&self, msg: &[u8]) -> bool {
        self.sock.send(msg).is_ok()
    }

    /// `READY=1` with a status line.
    pub fn ready(&self, status: &str) -> bool {
        self.send_fmt(format_args!("READY=1\nSTATUS={status}"))
    }

    /// `STOPPING=1`.
    pub fn stopping(&self) -> bool {
        self.send(b"STOPPING=1\nSTATUS=stopping")
    }

    /// `EXTEND_TIMEOUT_USEC=`: the start-up (or stop) may take `d` longer.
    pub fn extend_timeout(&self, d: Duration, status: &str) -> bool {
        self.send_fmt(format_args!(
            "EXTEND_TIMEOUT_USEC={}\nSTATUS={status}",
            d.as_micros()
        ))
    }

    /// A formatted message, through a stack buffer (longer ones are cut).
    fn send_fmt(&self, args: std::fmt::Arguments<'_>) -> bool {
        let mut buf = [0u8; 512];
        let mut w = &mut buf[..];
        let _ = w.write_fmt(args);
        let n = 512 - w.len();
        self.send(&buf[..n])
    }
}

/// `$WATCHDOG_USEC` when the watchdog is meant for this process
/// (`$WATCHDOG_PID` unset or ours); `None` when disabled.
pub fn watchdog_period() -> Option<Duration> {
    let usec: u64 = std::env::var("WATCHDOG_USEC").ok()?.trim().parse().ok()?;
    if usec == 0 {
        return None;
    }
    if let Ok(pid) = std::env::var("WATCHDOG_PID")
        && pid.trim().parse::<u32>().ok() != Some(std::process::id())
    {
        return None;
    }
    Some(Duration::from_micros(usec))
}

/// Watchdog pings per `WATCHDOG_USEC` (systemd asks for at least two).
pub const PINGS_PER_WATCHDOG_PERIOD: u32 = 4;

/// The control loop's side: `STATUS=` on mode changes and `WATCHDOG=1`
/// pings, both from [`LoopNotifier::on_cycle`], which allocates nothing.
#[derive(Debug)]
pub struct LoopNotifier {
    notifier: Notifier,
    ping_every: Option<Duration>,
    next_ping: Option<Instant>,
    mode: Option<Mode>,
}

impl LoopNotifier {
    /// From `$NOTIFY_SOCKET` and `$WATCHDOG_USEC`; `None` outside systemd.
    pub fn from_env() -> Option<LoopNotifier> {
        Some(Self::new(Notifier::from_env()?, watchdog_period()))
    }

    /// Notify on `notifier`; ping [`PINGS_PER_WATCHDOG_PERIOD`] times per
    /// `watchdog` (none without one).
    pub fn new(notifier: Notifier, watchdog: Option<Duration>) -> LoopNotifier {
        LoopNotifier {
            notifier,
            ping_every: watchdog.map(|w| w / PINGS_PER_WATCHDOG_PERIOD),
            next_ping: None,
            mode: None,
        }
    }

    /// Once per cycle, after the State is published: the mode's status
    /// when it changed, a watchdog ping when one is due (wall time, also
    /// in lockstep).
    pub fn on_cycle(&mut self, mode: Mode) {
        if self.mode != Some(mode) {
            self.mode = Some(mode);
            self.notifier.send(status_message(mode));
        }
        if let Some(every) = self.ping_every {
            let now = Instant::now();
            if self.next_ping.is_none_or(|t| now >= t) {
                self.notifier.send(b"WATCHDOG=1");
                self.next_ping = Some(now + every);
            }
        }
    }
}

/// The `STATUS=` message of a mode (static: sending it allocates nothing).
pub fn status_message(mode: Mode) -> &'static [u8] {
    match mode {
        Mode::Idle => b"STATUS=idle: waiting for `ibvsd ctl start`",
        Mode::Servoing => b"STATUS=servoing",
        Mode::Converged => b"STATUS=converged",
        Mode::Holding => b"STATUS=holding: features lost or stale, velocity zero",
        Mode::Fault => b"STATUS=fault: velocity zero, see the log; `ibvsd ctl start` to retry",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(name: &str) -> (UnixDatagram, Notifier) {
        let dir =
            std::env::temp_dir().join(format!("ibvsd-sdnotify-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("notify.sock");
        let rx = UnixDatagram::bind(&path).unwrap();
        rx.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        (rx, Notifier::connect(&path).unwrap())
    }

    fn recv(rx: &UnixDatagram) -> String {
        let mut buf = [0u8; 1024];
        let n = rx.recv(&mut buf).unwrap();
        String::from_utf8_lossy(&buf[..n]).into_owned()
    }

    #[test]
    fn messages_arrive_as_datagrams() {
        let (rx, n) = pair("msgs");
        assert!(n.ready("servoing"));
        assert_eq!(recv(&rx), "READY=1\nSTATUS=servoing");
        assert!(n.extend_timeout(Duration::from_secs(40), "homing"));
        assert_eq!(recv(&rx), "EXTEND_TIMEOUT_USEC=40000000\nSTATUS=homing");
        assert!(n.stopping());
        assert_eq!(recv(&rx), "STOPPING=1\nSTATUS=stopping");
    }

    #[test]
    fn abstract_names_connect() {
        let name = format!("ibvsd-sdnotify-test-{}", std::process::id());
        use std::os::linux::net::SocketAddrExt;
        let a = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let rx = UnixDatagram::bind_addr(&a).unwrap();
        rx.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let n = Notifier::connect(Path::new(&format!("@{name}"))).unwrap();
        assert!(n.send(b"WATCHDOG=1"));
        assert_eq!(recv(&rx), "WATCHDOG=1");
    }

    #[test]
    fn the_loop_side_sends_status_on_change_and_pings_when_due() {
        let (rx, n) = pair("loop");
        rx.set_nonblocking(true).unwrap();
        let mut l = LoopNotifier::new(n, Some(Duration::from_millis(400)));
        l.on_cycle(Mode::Servoing);
        l.on_cycle(Mode::Servoing);
        let mut got = Vec::new();
        let mut buf = [0u8; 256];
        while let Ok(k) = rx.recv(&mut buf) {
            got.push(String::from_utf8_lossy(&buf[..k]).into_owned());
        }
        // One status (no repeat while the mode stays), one ping (the next
        // is due 100 ms later).
        assert_eq!(got, ["STATUS=servoing", "WATCHDOG=1"]);
        std::thread::sleep(Duration::from_millis(110));
        l.on_cycle(Mode::Converged);
        got.clear();
        while let Ok(k) = rx.recv(&mut buf) {
            got.push(String::from_utf8_lossy(&buf[..k]).into_owned());
        }
        assert_eq!(got, ["STATUS=converged", "WATCHDOG=1"]);
    }

    #[test]
    fn a_full_queue_drops_instead_of_blocking() {
        // Nobody reads: a blocking send would hang here once the queue is
        // full; the non-blocking one reports the drop and goes on.
        let (_rx, n) = pair("full");
        let sent = (0..100_000).filter(|_| n.send(b"WATCHDOG=1")).count();
        assert!(sent > 0 && sent < 100_000, "{sent} sent");
    }
}
