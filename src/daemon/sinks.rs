//! Where the loop's output goes: the States (the caller's own sink, the
//! iceoryx2 publisher for monitors, a CSV record) and where its commands
//! come from (the operator socket).

use super::{DaemonError, RunOptions};
use crate::config::Config;
use crate::ctl::{CommandQueue, CtlServer};
use crate::telemetry::csv::CsvWriter;
use crate::telemetry::{BackgroundPublisher, Publisher, StateSink};

/// States queued for the telemetry thread (over a second at 200 Hz).
const TELEMETRY_QUEUE: usize = 256;

/// Every sink of the run: `extra` (tests, tools), telemetry if enabled,
/// the `--record` CSV.
pub(super) fn state_sinks(
    cfg: &Config,
    opts: &RunOptions,
    extra: Option<Box<dyn StateSink>>,
) -> Result<Vec<Box<dyn StateSink>>, DaemonError> {
    let mut sinks: Vec<Box<dyn StateSink>> = Vec::new();
    sinks.extend(extra);
    if cfg.telemetry.enabled {
        let t = &cfg.telemetry;
        // Telemetry is for monitors, not safety: run without it rather than
        // not at all. On its own thread: iceoryx2 allocates per loan, the
        // control thread only copies the State into a bounded queue.
        match Publisher::open(&t.service, t.subscriber_buffer, t.max_subscribers)
            .and_then(|p| BackgroundPublisher::spawn(p, TELEMETRY_QUEUE))
        {
            Ok(p) => sinks.push(Box::new(p)),
            Err(e) => tracing::warn!("telemetry disabled: {e}"),
        }
    }
    if let Some(path) = &opts.record {
        let io_err = |source| DaemonError::Io {
            what: format!("creating {}", path.display()),
            source,
        };
        let file = std::fs::File::create(path).map_err(io_err)?;
        // Buffered: one write(2) per ~64 KiB (a few hundred cycles).
        let out = std::io::BufWriter::with_capacity(64 * 1024, file);
        sinks.push(Box::new(CsvWriter::new(out).map_err(io_err)?));
    }
    Ok(sinks)
}

/// The operator socket, if enabled. In sim a busy socket (another sim
/// running) only costs the operator commands; on a robot it is fatal:
/// nobody could start the loop.
pub(super) fn operator_socket(
    cfg: &Config,
    sim: bool,
) -> Result<(Option<CtlServer>, Option<CommandQueue>), DaemonError> {
    if !cfg.ctl.enabled {
        return Ok((None, None));
    }
    match CtlServer::spawn(&cfg.ctl) {
        Ok((server, queue)) => Ok((Some(server), Some(queue))),
        Err(e) if sim => {
            tracing::warn!("operator socket disabled: {e}");
            Ok((None, None))
        }
        Err(e) => Err(DaemonError::Ctl(e)),
    }
}
