//! `ibvsd bench-loop`: how much of the control loop's timing error is the
//! loop's own, and how much the machine's.
//!
//! Runs the real-time sim (mock chain on a pty; a vision thread that renders
//! every frame with the sim camera, runs the truth detector, then burns
//! `vision_load` of extra CPU per frame, standing in for inference) and, in the same
//! process at the same time, a bare `clock_nanosleep(TIMER_ABSTIME)` loop at
//! the same period on another thread doing nothing else. Both use the same
//! skip-don't-burst rule and the same scheduling (`loop.rt_priority`,
//! `loop.cpu_affinity`, or `--rt-priority`), so their lateness
//! distributions compare directly: the bare timer is the floor the OS gives
//! any thread. With a real-time priority the mock servos get it too: on the
//! robot they are hardware, and at normal priority on two cores they wait
//! behind the vision thread, answer late, and the loop overruns for them.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use super::{Daemon, DaemonError, RunOptions, RunSummary};
use crate::clock::{Clock, MonotonicClock};
use crate::config::Config;
use crate::control::StopAfter;
use crate::control::stats::{Samples, Summary};
use ibvs_sim::TimeSource;

/// The bare timer loop's measurements.
#[derive(Debug, Clone)]
pub struct TimerStats {
    /// Lateness of each wake-up against its deadline.
    pub lateness: Samples,
    /// Wake-ups more than one period late (deadlines skipped).
    pub overruns: u64,
    /// Wake-ups.
    pub cycles: u64,
}

/// Both halves of the benchmark.
#[derive(Debug, Clone)]
pub struct BenchResult {
    /// The daemon's control loop.
    pub control: RunSummary,
    /// The bare timer thread.
    pub timer: TimerStats,
    /// Period both ran at.
    pub period: Duration,
}

/// A bare absolute-deadline timer at `period` for `duration`.
pub fn timer_loop(period: Duration, duration: Duration, stop: &AtomicBool) -> TimerStats {
    let clock = MonotonicClock;
    let n = (duration.as_secs_f64() / period.as_secs_f64()) as usize + 16;
    let mut st = TimerStats {
        lateness: Samples::with_capacity(n),
        overruns: 0,
        cycles: 0,
    };
    let t0 = clock.now();
    let mut deadline = t0;
    while !stop.load(Ordering::Relaxed) && clock.now().saturating_sub(t0) < duration {
        clock.sleep_until(deadline);
        let now = clock.now();
        let late = now.saturating_sub(deadline);
        if late > period {
            let skip = (late.as_nanos() / period.as_nanos()) as u32;
            deadline += period * skip;
            st.overruns += 1;
        }
        st.lateness.push(late.as_secs_f64());
        st.cycles += 1;
        deadline += period;
    }
    st
}

/// Run both for `duration`. The detector is pinned to the truth detector
/// on rendered frames, whatever `cfg` names (the embedded sim config runs
/// the ONNX model): the vision load is then the renderer plus
/// `vision_load`, the same on every run and machine.
pub fn run(
    cfg: &Config,
    duration: Duration,
    vision_load: Duration,
) -> Result<BenchResult, DaemonError> {
    let mut cfg = cfg.clone();
    cfg.detector.kind = crate::config::DetectorKind::Truth;
    cfg.camera.source = crate::config::CameraSource::Sim;
    let cfg = &cfg;
    let opts = RunOptions {
        sim: true,
        lockstep: false,
        vision_load,
        render: true,
        ..RunOptions::default()
    };
    let period = cfg.control_loop.period();
    let daemon = Daemon::build(cfg, &opts, None)?;
    let stop = Arc::new(AtomicBool::new(false));
    let s2 = stop.clone();
    // The bare timer gets the control thread's scheduling (priority,
    // affinity), so the two compare like for like.
    let loop_cfg = cfg.control_loop.clone();
    let timer = std::thread::Builder::new()
        .name("bare-timer".into())
        .spawn(move || {
            for w in crate::control::rt::apply_to_current_thread(&loop_cfg) {
                tracing::warn!("bare timer: {w}");
            }
            timer_loop(period, duration, &s2)
        })
        .map_err(|source| DaemonError::Io {
            what: "spawning the timer thread".into(),
            source,
        })?;
    let control = daemon.run(StopAfter::Duration(duration), &stop);
    stop.store(true, Ordering::Relaxed);
    let timer = timer
        .join()
        .map_err(|_| DaemonError::ThreadPanicked("timer"))?;
    Ok(BenchResult {
        control: control?,
        timer,
        period,
    })
}

impl BenchResult {
    /// The comparison table.
    pub fn table(&self) -> String {
        let c = self.control.stats.lateness.summary();
        let t = self.timer.lateness.summary();
        let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
        let row = |name: &str, s: &Summary, overruns: u64| {
            format!(
                "{name:<14} {:>10.3} {:>10.3} {:>10.3} {:>9} {:>8}\n",
                s.p50 * 1e3,
                s.p99 * 1e3,
                s.max * 1e3,
                overruns,
                s.count
            )
        };
        let cpu = self.control.stats.cpu.summary();
        let mut out = format!(
            "period {:.3} ms; lateness (ms)\n{:<14} {:>10} {:>10} {:>10} {:>9} {:>8}\n",
            self.period.as_secs_f64() * 1e3,
            "",
            "p50",
            "p99",
            "max",
            "overruns",
            "cycles"
        );
        out += &row("control loop", &c, self.control.stats.overruns);
        out += &row("bare timer", &t, self.timer.overruns);
        out += &format!(
            "{:<14} {:>10.2} {:>10.2} {:>10.2}\n",
            "ratio",
            ratio(c.p50, t.p50),
            ratio(c.p99, t.p99),
            ratio(c.max, t.max)
        );
        out += &format!(
            "control thread CPU per cycle: p50 {:.3} ms  p99 {:.3} ms  max {:.3} ms\n",
            cpu.p50 * 1e3,
            cpu.p99 * 1e3,
            cpu.max * 1e3
        );
        out += &format!(
            "bus time per cycle: {}\nvision frames: {}\ncycles idle/servoing/converged/holding/fault: {:?}\n",
            self.control.stats.bus.summary(),
            self.control.frames,
            self.control.stats.mode_cycles
        );
        out
    }
}
