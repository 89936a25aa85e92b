//! Where the loop's per-cycle [`State`] goes.
//!
//! Stand-in seam until the `arm` branch's `ibvsd::telemetry::StateSink`
//! (iceoryx2 publisher, CSV writer) lands: same trait shape
//! (`fn publish(&mut self, s: &State)`), so switching is an import change.
//! A sink must never block the control thread for long: the CSV sink
//! buffers in memory and flushes in 64 KiB writes.

use std::io::Write;
use std::path::Path;
use std::sync::{Arc, Mutex};

use crate::telemetry::State;

/// Receives one [`State`] per control cycle.
pub trait StateSink: Send {
    /// Publish one cycle's state. Must not fail the loop: a sink that cannot
    /// deliver drops the sample (and may log once).
    fn publish(&mut self, s: &State);
}

/// Keeps every state in memory (tests, in-process runs). Clones share the
/// same buffer, so a test can keep one and give the other to the loop.
#[derive(Debug, Clone, Default)]
pub struct VecSink {
    states: Arc<Mutex<Vec<State>>>,
}

impl VecSink {
    /// An empty sink.
    pub fn new() -> Self {
        Self::default()
    }

    /// A copy of everything published so far.
    pub fn states(&self) -> Vec<State> {
        self.states.lock().map(|v| v.clone()).unwrap_or_default()
    }
}

impl StateSink for VecSink {
    fn publish(&mut self, s: &State) {
        if let Ok(mut v) = self.states.lock() {
            v.push(*s);
        }
    }
}

/// Several sinks in turn.
#[derive(Default)]
pub struct FanOut {
    sinks: Vec<Box<dyn StateSink>>,
}

impl std::fmt::Debug for FanOut {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FanOut")
            .field("sinks", &self.sinks.len())
            .finish()
    }
}

impl FanOut {
    /// Add a sink.
    pub fn push(&mut self, sink: Box<dyn StateSink>) {
        self.sinks.push(sink);
    }
}

impl StateSink for FanOut {
    fn publish(&mut self, s: &State) {
        for sink in &mut self.sinks {
            sink.publish(s);
        }
    }
}

/// Column names of [`CsvSink`], in order.
pub const CSV_HEADER: &str = "sequence,time_s,mode,faults,features_valid,\
q1,q2,q3,q4,qd1,qd2,qd3,qd4,qc1,qc2,qc3,qc4,vx,vy,vz,wx,wy,wz,\
u1,v1,u2,v2,u3,v3,u4,v4,du1,dv1,du2,dv2,du3,dv3,du4,dv4,\
feature_age_s,error_norm_px,period_s,jitter_s,bus_time_s,inference_time_s,overruns";

/// One CSV line per state (`--record FILE.csv`).
pub struct CsvSink {
    out: std::io::BufWriter<std::fs::File>,
    failed: bool,
}

impl std::fmt::Debug for CsvSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CsvSink").finish_non_exhaustive()
    }
}

impl CsvSink {
    /// Create (truncate) `path` and write the header.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let file = std::fs::File::create(path)?;
        let mut out = std::io::BufWriter::with_capacity(64 * 1024, file);
        writeln!(out, "{CSV_HEADER}")?;
        Ok(Self { out, failed: false })
    }

    fn write(&mut self, s: &State) -> std::io::Result<()> {
        let o = &mut self.out;
        write!(
            o,
            "{},{:.9},{},{},{}",
            s.sequence,
            s.time_ns as f64 * 1e-9,
            s.mode,
            s.faults,
            s.features_valid
        )?;
        let groups: [&[f64]; 6] = [
            &s.q,
            &s.qdot_measured,
            &s.qdot_command,
            &s.camera_twist,
            &s.corners,
            &s.desired,
        ];
        for g in groups {
            for v in g {
                write!(o, ",{v}")?;
            }
        }
        writeln!(
            o,
            ",{},{},{},{},{},{},{}",
            s.feature_age,
            s.error_norm,
            s.period,
            s.jitter,
            s.bus_time,
            s.inference_time,
            s.overruns
        )
    }

    /// Flush buffered lines to the file.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

impl StateSink for CsvSink {
    fn publish(&mut self, s: &State) {
        if self.failed {
            return;
        }
        if let Err(e) = self.write(s) {
            tracing::warn!("recording stopped: {e}");
            self.failed = true;
        }
    }
}

impl Drop for CsvSink {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}
