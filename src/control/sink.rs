//! A [`StateSink`] whose states can be read while the loop owns it.
//!
//! The loop owns its sinks (`Box<dyn StateSink>`), so tests and in-process
//! runs that want every State back use this shared buffer; the publisher
//! and the CSV recorder are [`crate::telemetry::Publisher`] and
//! [`crate::telemetry::csv::CsvWriter`].

use std::sync::{Arc, Mutex};

use crate::telemetry::{State, StateSink};

/// Keeps every state in memory; clones share the buffer, so a test keeps
/// one and gives the other to the loop.
#[derive(Debug, Clone, Default)]
pub struct SharedVecSink {
    states: Arc<Mutex<Vec<State>>>,
}

impl SharedVecSink {
    /// An empty sink.
    pub fn new() -> Self {
        Self::default()
    }

    /// A copy of everything published so far.
    pub fn states(&self) -> Vec<State> {
        self.states.lock().map(|v| v.clone()).unwrap_or_default()
    }
}

impl StateSink for SharedVecSink {
    fn publish(&mut self, s: &State) {
        if let Ok(mut v) = self.states.lock() {
            v.push(*s);
        }
    }
}
