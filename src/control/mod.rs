//! The control side of the daemon: the fixed-rate loop, its supervisor
//! and safety rules, the feature mailbox's consumer, and the vision thread
//! that feeds it (DESIGN.md, data flow).
//!
//! - [`cycle`]: [`ControlLoop`], one `cycle()` per period (absolute
//!   deadlines, no catch-up bursts), as a sequence of named phases.
//! - `commands`: operator commands ([`crate::ctl::CommandQueue`]) as the
//!   loop carries them out, one method per verb.
//! - `bus_health`: the periodic health read, diagnosis, and the failure
//!   budget of the servo bus.
//! - [`settings`]: [`LoopSettings`] from the config, [`StopAfter`].
//! - [`supervisor`]: idle / servoing / converged / holding / fault.
//! - [`safety`]: minimum camera height, limit re-check, goal dithering.
//! - [`features`]: mailbox consumer: ageing, jump rejection, propagation.
//! - [`vision`]: camera → detector → correspondence → mailbox.
//! - [`rt`]: SCHED_FIFO / affinity / mlockall for the control thread.
//! - [`stats`]: percentiles for the exit report.
//! - [`sink`]: a shared in-memory [`crate::telemetry::StateSink`] for tests.
//!   States go to [`crate::telemetry`] sinks.

mod bus_health;
mod commands;
pub mod cycle;
pub mod features;
pub mod rt;
pub mod safety;
pub mod settings;
pub mod sink;
pub mod stats;
pub mod supervisor;
pub mod vision;

pub use cycle::{ControlLoop, LoopParts};
pub use settings::{LoopSettings, StopAfter};
