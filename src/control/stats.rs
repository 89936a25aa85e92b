//! Loop statistics for the exit report: exact percentiles from samples
//! stored in buffers allocated before the loop starts (no allocation per
//! cycle; samples beyond the capacity are counted, not stored).

use std::time::Duration;

/// A fixed-capacity sample buffer (seconds, as f32: µs resolution is plenty).
#[derive(Debug, Clone, Default)]
pub struct Samples {
    values: Vec<f32>,
    dropped: u64,
}

impl Samples {
    /// Room for `capacity` samples.
    pub fn with_capacity(capacity: usize) -> Self {
        let mut values = Vec::with_capacity(capacity);
        // Touch every page now: a buffer that only becomes resident as it
        // fills would look like a leak (RSS growing for an hour) in a soak.
        values.resize(capacity, 0.0);
        values.clear();
        Self { values, dropped: 0 }
    }

    /// Add one sample (seconds); beyond capacity it is only counted.
    pub fn push(&mut self, seconds: f64) {
        if self.values.len() < self.values.capacity() {
            self.values.push(seconds as f32);
        } else {
            self.dropped += 1;
        }
    }

    /// Number of samples stored.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// No samples.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// p50 / p99 / max of the stored samples.
    pub fn summary(&self) -> Summary {
        let mut v = self.values.clone();
        v.sort_by(f32::total_cmp);
        let pick = |p: f64| -> f64 {
            if v.is_empty() {
                return f64::NAN;
            }
            let i = ((p * (v.len() - 1) as f64).round() as usize).min(v.len() - 1);
            f64::from(v[i])
        };
        Summary {
            count: v.len() as u64 + self.dropped,
            p50: pick(0.5),
            p99: pick(0.99),
            max: v.last().map_or(f64::NAN, |x| f64::from(*x)),
        }
    }
}

/// Percentiles of one quantity, seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Samples seen (stored or not).
    pub count: u64,
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// Maximum.
    pub max: f64,
}

impl std::fmt::Display for Summary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "p50 {:>9.3} ms  p99 {:>9.3} ms  max {:>9.3} ms  (n = {})",
            self.p50 * 1e3,
            self.p99 * 1e3,
            self.max * 1e3,
            self.count
        )
    }
}

/// Everything the loop measured, for the exit report.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    /// Measured period (start to start).
    pub period: Samples,
    /// Lateness of each cycle's start against its deadline.
    pub lateness: Samples,
    /// Bus time per cycle (read + write).
    pub bus: Samples,
    /// Detector latency of each new detection.
    pub inference: Samples,
    /// Feature age used per cycle (valid features only).
    pub feature_age: Samples,
    /// CPU time of the control thread per cycle (CLOCK_THREAD_CPUTIME_ID).
    pub cpu: Samples,
    /// Cycles run.
    pub cycles: u64,
    /// Cycles that started more than one period late (deadlines skipped).
    pub overruns: u64,
    /// Cycles spent in each mode (index: `Mode as u8`).
    pub mode_cycles: [u64; 5],
    /// Clock time of the first cycle.
    pub first_cycle_at: Option<Duration>,
    /// The first cycle in `converged` mode: (its sequence number, its
    /// clock time since the first cycle).
    pub first_converged: Option<(u64, Duration)>,
    /// The mode of the last cycle (`Mode as u8`).
    pub last_mode: u8,
}

impl LoopStats {
    /// Buffers for `capacity` cycles each.
    pub fn with_capacity(capacity: usize) -> Self {
        let s = || Samples::with_capacity(capacity);
        Self {
            period: s(),
            lateness: s(),
            bus: s(),
            inference: s(),
            feature_age: s(),
            cpu: s(),
            cycles: 0,
            overruns: 0,
            mode_cycles: [0; 5],
            first_cycle_at: None,
            first_converged: None,
            last_mode: 0,
        }
    }

    /// The human-readable exit report.
    pub fn report(&self) -> String {
        format!(
            "control loop: {} cycles, {} overruns (idle/servoing/converged/holding/fault: {:?})\n  period      {}\n  lateness    {}\n  bus         {}\n  detector    {}\n  feature age {}\n  cycle CPU   {}",
            self.cycles,
            self.overruns,
            self.mode_cycles,
            self.period.summary(),
            self.lateness.summary(),
            self.bus.summary(),
            self.inference.summary(),
            self.feature_age.summary(),
            self.cpu.summary(),
        )
    }
}

/// Seconds of a duration, as f64.
pub fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_and_capacity() {
        let mut s = Samples::with_capacity(100);
        for i in 0..150 {
            s.push(f64::from(i % 100) * 1e-3);
        }
        let m = s.summary();
        assert_eq!(m.count, 150);
        assert!((m.p50 - 0.050).abs() < 1.5e-3, "{m:?}");
        assert!((m.max - 0.099).abs() < 1e-6);
        assert!(Samples::default().summary().p50.is_nan());
    }
}
