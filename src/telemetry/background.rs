//! [`BackgroundPublisher`]: a [`StateSink`] that hands each `State` to a
//! publishing thread through a bounded, preallocated queue.
//!
//! Why: iceoryx2 0.10 allocates one small reference-counted handle per
//! sample loan (`ChunkMutSharedState` in `SampleMutUninit::new`, for both
//! `ipc` and `ipc_threadsafe` services), so [`Publisher::publish`] makes one
//! heap allocation per call. The control thread must not allocate; through
//! this sink it only copies 352 bytes into the queue (`try_send` on a
//! bounded `sync_channel`, which never allocates and never blocks). If the
//! publishing thread falls a whole queue behind, the newest sample is
//! dropped and counted — a gap in the sequence numbers monitors can see.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;

use super::sink::{ErrorLog, StateSink};
use super::{Publisher, State, TelemetryError};

#[derive(Debug, Default)]
struct Counters {
    published: AtomicU64,
    errors: AtomicU64,
}

/// Publishes on its own thread; see the module docs.
#[derive(Debug)]
pub struct BackgroundPublisher {
    tx: Option<SyncSender<State>>,
    thread: Option<JoinHandle<Publisher>>,
    counters: Arc<Counters>,
    dropped: u64,
    drop_log: ErrorLog,
}

impl BackgroundPublisher {
    /// Move `publisher` to a new thread named `telemetry` behind a queue of
    /// `queue` samples (e.g. 64: a third of a second at 200 Hz).
    pub fn spawn(publisher: Publisher, queue: usize) -> Result<Self, TelemetryError> {
        if queue == 0 {
            return Err(TelemetryError::Setting {
                service: publisher.service().into(),
                what: "queue",
                value: 0,
                reason: "must be at least 1",
            });
        }
        let service = publisher.service().to_string();
        let (tx, rx) = std::sync::mpsc::sync_channel(queue);
        let counters = Arc::new(Counters::default());
        let c = counters.clone();
        let thread = std::thread::Builder::new()
            .name("telemetry".into())
            .spawn(move || run(publisher, rx, &c))
            .map_err(|e| TelemetryError::Port {
                service,
                port: "background publisher thread",
                reason: e.to_string(),
            })?;
        Ok(Self {
            tx: Some(tx),
            thread: Some(thread),
            counters,
            dropped: 0,
            drop_log: ErrorLog::new("telemetry queue"),
        })
    }

    /// Samples dropped because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Samples the thread has published so far.
    pub fn published(&self) -> u64 {
        self.counters.published.load(Ordering::Relaxed)
    }

    /// Publish failures on the thread so far.
    pub fn error_count(&self) -> u64 {
        self.counters.errors.load(Ordering::Relaxed)
    }

    /// Publish what is queued, stop the thread and return the publisher.
    pub fn finish(mut self) -> Option<Publisher> {
        self.stop()
    }

    fn stop(&mut self) -> Option<Publisher> {
        self.tx = None;
        self.thread.take().and_then(|t| t.join().ok())
    }
}

fn run(mut publisher: Publisher, rx: Receiver<State>, counters: &Counters) -> Publisher {
    for s in rx {
        match publisher.publish(&s) {
            Ok(()) => counters.published.fetch_add(1, Ordering::Relaxed),
            Err(e) => {
                publisher.errors.record(&e);
                counters.errors.fetch_add(1, Ordering::Relaxed)
            }
        };
    }
    publisher
}

impl StateSink for BackgroundPublisher {
    fn publish(&mut self, s: &State) {
        let Some(tx) = &self.tx else { return };
        match tx.try_send(*s) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                self.dropped += 1;
                self.drop_log.record(&"queue full, sample dropped");
            }
            Err(TrySendError::Disconnected(_)) => {
                self.dropped += 1;
                self.drop_log
                    .record(&"publishing thread gone, sample dropped");
            }
        }
    }
}

impl Drop for BackgroundPublisher {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}
