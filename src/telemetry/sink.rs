//! [`StateSink`]: where the control loop hands each cycle's [`State`].
//!
//! Publishing telemetry must never stop or slow the loop, so a sink cannot
//! fail: implementations count their errors and log them at most once per
//! second ([`ErrorLog`]), and the loop goes on.

use std::time::{Duration, Instant};

use super::{Publisher, State};

/// Receives one [`State`] per control cycle. Infallible by design: errors
/// are the sink's business (counted, rate-limited logging), never the
/// loop's.
pub trait StateSink {
    /// Take one cycle's state.
    fn publish(&mut self, s: &State);
}

impl StateSink for Publisher {
    fn publish(&mut self, s: &State) {
        if let Err(e) = Publisher::publish(self, s) {
            self.errors.record(&e);
        }
    }
}

impl<S: StateSink + ?Sized> StateSink for Box<S> {
    fn publish(&mut self, s: &State) {
        (**self).publish(s)
    }
}

impl<S: StateSink + ?Sized> StateSink for &mut S {
    fn publish(&mut self, s: &State) {
        (**self).publish(s)
    }
}

/// Every sink of the list, in order (publisher and recorder, say).
impl<S: StateSink> StateSink for [S] {
    fn publish(&mut self, s: &State) {
        for sink in self {
            sink.publish(s);
        }
    }
}

impl<S: StateSink> StateSink for Vec<S> {
    fn publish(&mut self, s: &State) {
        self.as_mut_slice().publish(s)
    }
}

/// Collects every state in memory (tests, lockstep experiments).
#[derive(Debug, Clone, Default)]
pub struct VecSink {
    /// The states received, in order.
    pub states: Vec<State>,
}

impl VecSink {
    /// An empty sink.
    pub fn new() -> Self {
        Self::default()
    }
}

impl StateSink for VecSink {
    fn publish(&mut self, s: &State) {
        self.states.push(*s);
    }
}

/// Counts a sink's errors and logs them (tracing `warn`) at most once per
/// [`ErrorLog::INTERVAL`], with the count so far.
#[derive(Debug)]
pub(crate) struct ErrorLog {
    what: &'static str,
    count: u64,
    last_logged: Option<Instant>,
}

impl ErrorLog {
    /// Minimum time between two log lines.
    pub(crate) const INTERVAL: Duration = Duration::from_secs(1);

    pub(crate) fn new(what: &'static str) -> Self {
        Self {
            what,
            count: 0,
            last_logged: None,
        }
    }

    pub(crate) fn count(&self) -> u64 {
        self.count
    }

    pub(crate) fn record(&mut self, e: &dyn std::fmt::Display) {
        self.count += 1;
        let now = Instant::now();
        if self
            .last_logged
            .is_none_or(|t| now.duration_since(t) >= Self::INTERVAL)
        {
            self.last_logged = Some(now);
            tracing::warn!(errors = self.count, "{} failed: {e}", self.what);
        }
    }

    /// Whether the next error would be logged (tests).
    #[cfg(test)]
    fn would_log(&self) -> bool {
        self.last_logged
            .is_none_or(|t| t.elapsed() >= Self::INTERVAL)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vec_sink_and_lists_forward_everything_in_order() {
        let mut sinks = vec![VecSink::new(), VecSink::new()];
        for k in 0..3 {
            let s = State {
                sequence: k,
                ..State::default()
            };
            let dynamic: &mut dyn StateSink = &mut sinks;
            dynamic.publish(&s);
        }
        for sink in &sinks {
            let seq: Vec<u64> = sink.states.iter().map(|s| s.sequence).collect();
            assert_eq!(seq, [0, 1, 2]);
        }
    }

    #[test]
    fn errors_are_counted_and_logging_is_throttled() {
        let mut log = ErrorLog::new("test");
        assert!(log.would_log());
        log.record(&"first");
        assert!(!log.would_log(), "a second error right away is not logged");
        log.record(&"second");
        assert_eq!(log.count(), 2);
    }
}
