//! The pty transport of the mock servo chain: a pseudo-terminal pair, the
//! serving thread that reads instruction packets from its master side,
//! hands them to the chain's dispatch ([`Shared`], in chain.rs) and writes
//! the replies back with the bus's byte timing.
//!
//! Kept apart from the dispatch so that the dispatch can be tested packet
//! by packet without a terminal, and the transport without servo state.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serialport::{SerialPort, TTYPort};

use super::chain::{ChainArm, ChainConfig, OutReply, Shared};
use super::protocol::Parser;
use super::servo::{GoalRecord, ServoSnapshot};
use super::{ArmState, SimError};
use crate::TimeSource;
use crate::fault::FaultHandle;

/// The mock servo chain serving on a pseudo-terminal.
#[derive(Debug)]
pub struct MockChain {
    shared: Arc<Shared>,
    tty_path: PathBuf,
    link: Option<PathBuf>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    /// Held open so the master never sees EIO/hang-up between clients.
    _slave: TTYPort,
}

/// SCHED_FIFO `priority` for the calling thread, or a warning.
fn set_fifo_priority(priority: u8) {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: pthread_self() is the calling thread; param is valid.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc != 0 {
        tracing::warn!(
            "mock servos: SCHED_FIFO priority {priority} not applied ({}); normal scheduling",
            std::io::Error::from_raw_os_error(rc)
        );
    }
}

impl MockChain {
    /// Open a pty pair and start serving on its master side.
    pub fn spawn(cfg: ChainConfig, time: Arc<dyn TimeSource>) -> Result<MockChain, SimError> {
        let shared = Arc::new(Shared::new(&cfg, time)?);
        let (mut master, slave) = TTYPort::pair().map_err(SimError::Pty)?;
        let tty_path = PathBuf::from(
            slave
                .name()
                .ok_or_else(|| SimError::Config("pty slave has no name".into()))?,
        );
        master
            .set_timeout(Duration::from_millis(10))
            .map_err(SimError::Pty)?;
        if let Some(link) = &cfg.link {
            if std::fs::symlink_metadata(link).is_ok() {
                std::fs::remove_file(link).map_err(|source| SimError::Link {
                    path: link.clone(),
                    source,
                })?;
            }
            std::os::unix::fs::symlink(&tty_path, link).map_err(|source| SimError::Link {
                path: link.clone(),
                source,
            })?;
        }
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let shared = shared.clone();
            let stop = stop.clone();
            let pacing = cfg.pace_wire.then_some(cfg.baud);
            let realtime = cfg.realtime_delays;
            let priority = cfg.rt_priority;
            std::thread::Builder::new()
                .name("mock-servos".into())
                .spawn(move || {
                    if let Some(p) = priority {
                        set_fifo_priority(p);
                    }
                    serve(&mut master, &shared, &stop, pacing, realtime)
                })
                .map_err(SimError::Io)?
        };
        Ok(MockChain {
            shared,
            tty_path,
            link: cfg.link,
            stop,
            thread: Some(thread),
            _slave: slave,
        })
    }

    /// The slave side of the pty: what a Dynamixel client opens.
    pub fn tty_path(&self) -> &Path {
        &self.tty_path
    }

    /// The symlink to the tty, if configured.
    pub fn link_path(&self) -> Option<&Path> {
        self.link.as_deref()
    }

    /// Runtime fault control.
    pub fn faults(&self) -> FaultHandle {
        FaultHandle {
            shared: self.shared.clone(),
        }
    }

    /// True joint state (for the simulated camera).
    pub fn arm(&self) -> Arc<dyn ArmState> {
        Arc::new(self.arm_handle())
    }

    /// The concrete arm handle (Clone).
    pub fn arm_handle(&self) -> ChainArm {
        ChainArm {
            shared: self.shared.clone(),
        }
    }

    /// Every goal applied or refused so far, in order.
    pub fn goal_log(&self) -> Vec<GoalRecord> {
        let (st, _) = self.shared.at_now();
        st.goal_log.clone()
    }

    /// One servo's state, advanced to `now`.
    pub fn servo_snapshot(&self, id: u8) -> Option<ServoSnapshot> {
        let (st, _) = self.shared.at_now();
        st.servos
            .iter()
            .find(|s| s.id() == id)
            .map(|s| s.snapshot())
    }

    /// Stop serving, close the pty, remove the link.
    pub fn shutdown(mut self) {
        self.stop_now();
    }

    fn stop_now(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(link) = self.link.take() {
            // Only remove the link if it still points at our tty.
            if std::fs::read_link(&link).is_ok_and(|p| p == self.tty_path) {
                let _ = std::fs::remove_file(&link);
            }
        }
    }
}

impl Drop for MockChain {
    fn drop(&mut self) {
        self.stop_now();
    }
}

/// Bytes idle on the line after which a half-received packet is abandoned.
const INTER_PACKET_TIMEOUT: Duration = Duration::from_millis(20);

fn serve(
    master: &mut TTYPort,
    shared: &Shared,
    stop: &AtomicBool,
    pacing: Option<u32>,
    realtime: bool,
) {
    let mut parser = Parser::new();
    let mut buf = [0u8; 4096];
    let mut last_rx = Instant::now();
    while !stop.load(Ordering::Acquire) {
        match master.read(&mut buf) {
            Ok(0) => std::thread::sleep(Duration::from_millis(1)),
            Ok(n) => {
                last_rx = Instant::now();
                parser.push(&buf[..n]);
                while let Some(ev) = parser.next_event() {
                    let replies = shared.process(ev);
                    send(master, replies, pacing, realtime);
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => {
                if parser.pending() > 0 && last_rx.elapsed() >= INTER_PACKET_TIMEOUT {
                    parser.timeout();
                    while let Some(ev) = parser.next_event() {
                        let replies = shared.process(ev);
                        send(master, replies, pacing, realtime);
                    }
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                tracing::debug!("mock servo pty read: {e}");
                std::thread::sleep(Duration::from_millis(5));
            }
        }
    }
}

fn send(master: &mut TTYPort, replies: Vec<OutReply>, pacing: Option<u32>, realtime: bool) {
    for r in replies {
        let mut wait = r.fate.latency;
        if realtime {
            wait += r.return_delay;
        }
        if let Some(baud) = pacing {
            wait += Duration::from_secs_f64(r.bytes.len() as f64 * 10.0 / baud as f64);
        }
        if !wait.is_zero() {
            std::thread::sleep(wait);
        }
        if r.fate.drop {
            continue;
        }
        let mut bytes = r.bytes;
        if r.fate.corrupt {
            let n = bytes.len();
            bytes[n - 1] ^= 0x5A;
        }
        if let Err(e) = master.write_all(&bytes) {
            tracing::debug!("mock servo pty write: {e}");
        }
    }
    let _ = master.flush();
}
