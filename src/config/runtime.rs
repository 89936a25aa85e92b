//! Process-level sections: the control loop's timing and scheduling
//! (`[loop]`), telemetry publishing (`[telemetry]`) and the operator socket
//! (`[ctl]`).

use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::check::{Check, ensure, in_range};

/// `[loop]`: the fixed-rate control thread.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopConfig {
    /// Control rate in Hz. Default 200 (the paper's dt = 0.005 s). Range
    /// (0, 1000]: above 1 kHz the Dynamixel bus floor (~1.3 ms per cycle at
    /// 1 Mbps) no longer fits in a period.
    pub rate_hz: f64,
    /// SCHED_FIFO priority of the control thread only, 1..=99; 0 (default)
    /// keeps normal scheduling (needs no privileges, fine for the sim).
    pub rt_priority: u8,
    /// CPUs the control thread is pinned to (indices as in
    /// `sched_setaffinity`). Absent (default): no pinning.
    pub cpu_affinity: Option<Vec<usize>>,
    /// Call `mlockall(MCL_CURRENT | MCL_FUTURE)` at start so page faults do
    /// not stall the loop. Default false (needs LimitMEMLOCK).
    pub mlockall: bool,
}

impl Default for LoopConfig {
    fn default() -> Self {
        LoopConfig {
            rate_hz: 200.0,
            rt_priority: 0,
            cpu_affinity: None,
            mlockall: false,
        }
    }
}

impl LoopConfig {
    /// The control period, 1 / rate_hz.
    pub fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.rate_hz)
    }

    pub(crate) fn validate(&self) -> Check {
        ensure(
            self.rate_hz > 0.0 && self.rate_hz <= 1000.0,
            "loop.rate_hz",
            || format!("must be in (0, 1000] Hz, got {}", self.rate_hz),
        )?;
        in_range("loop.rt_priority", self.rt_priority, 0, 99)?;
        if let Some(cpus) = &self.cpu_affinity {
            ensure(!cpus.is_empty(), "loop.cpu_affinity", || {
                "must list at least one CPU (omit the key for no pinning)".into()
            })?;
            for (i, &c) in cpus.iter().enumerate() {
                let path = format!("loop.cpu_affinity[{i}]");
                ensure(c < 1024, &path, || {
                    format!("CPU index must be < 1024 (CPU_SETSIZE), got {c}")
                })?;
                ensure(!cpus[..i].contains(&c), &path, || {
                    format!("CPU {c} is listed twice")
                })?;
            }
        }
        Ok(())
    }
}

/// `[telemetry]`: the per-cycle `State` publisher (iceoryx2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TelemetryConfig {
    /// Publish `State` at all. Default true.
    pub enabled: bool,
    /// iceoryx2 service name. Default "ibvsd/state" (what monitors open).
    pub service: String,
    /// Samples each subscriber may hold unread. Default 1000 (5 s at
    /// 200 Hz): iceoryx2's default is far too small, a 40 ms VM stall is
    /// already 8 samples.
    pub subscriber_buffer: usize,
    /// Most simultaneous subscribers. Default 16.
    pub max_subscribers: usize,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        TelemetryConfig {
            enabled: true,
            service: "ibvsd/state".into(),
            subscriber_buffer: 1000,
            max_subscribers: 16,
        }
    }
}

impl TelemetryConfig {
    pub(crate) fn validate(&self) -> Check {
        ensure(
            !self.service.is_empty() && self.service.len() <= 255,
            "telemetry.service",
            || "must be a non-empty name of at most 255 bytes".into(),
        )?;
        in_range(
            "telemetry.subscriber_buffer",
            self.subscriber_buffer,
            1,
            1_000_000,
        )?;
        in_range("telemetry.max_subscribers", self.max_subscribers, 1, 1024)
    }
}

/// `[ctl]`: the operator command socket (`ibvsd ctl ...`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CtlConfig {
    /// Listen for operator commands. Default true.
    pub enabled: bool,
    /// Unix socket path. Default "/run/ibvsd/ctl.sock" (systemd
    /// RuntimeDirectory). At most 107 bytes (sun_path).
    pub socket: PathBuf,
    /// Group whose members may send commands (socket mode 0660, checked
    /// again with SO_PEERCRED). Absent (default): only the daemon's own user
    /// (and root).
    pub group: Option<String>,
}

impl Default for CtlConfig {
    fn default() -> Self {
        CtlConfig {
            enabled: true,
            socket: PathBuf::from("/run/ibvsd/ctl.sock"),
            group: None,
        }
    }
}

impl CtlConfig {
    pub(crate) fn validate(&self) -> Check {
        let len = self.socket.as_os_str().len();
        ensure(len > 0 && len <= 107, "ctl.socket", || {
            format!("socket path must be 1..=107 bytes (sun_path), got {len}")
        })?;
        if let Some(g) = &self.group {
            ensure(!g.is_empty(), "ctl.group", || {
                "must be a group name (omit the key for same-user only)".into()
            })?;
        }
        Ok(())
    }
}
