//! Fault injection for the mock servo chain: the one place every test (and
//! the `ibvs-sim servos --faults FILE` binary) uses to make the bus misbehave.
//!
//! Faults act at two levels, as on a real bus:
//! - the *wire* (a reply dropped, its CRC corrupted, delayed; a servo
//!   unplugged so it neither hears nor answers), decided per reply;
//! - the *servo* (a latched hardware error, a reboot), applied to the
//!   servo model at an exact time-source instant.
//!
//! A [`FaultHandle`] is cheap to clone and may be used from any thread while
//! the chain serves. A [`FaultPlan`] (TOML or JSON) schedules faults at
//! chain times; they are applied lazily at their exact instants.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::servos::Shared;

/// How many replies of one id to drop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DropMode {
    Once,
    Times(u32),
    Always,
}

/// One fault. Serialised with a `kind` tag, e.g.
/// `{ "kind": "drop_replies", "id": 12, "mode": { "times": 3 } }`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Fault {
    /// The servo executes instructions but its replies are lost.
    DropReplies { id: u8, mode: DropMode },
    /// Corrupt the CRC of every `every`-th reply (of `id`, or of any servo).
    CorruptCrc {
        #[serde(default)]
        id: Option<u8>,
        every: u32,
    },
    /// Latch Hardware Error Status bits (bit 2 overheating, 4 electrical
    /// shock, 5 overload, …): alert flag on every status, torque off when
    /// the Shutdown item (default 0x34) selects the bit.
    HardwareError { id: u8, bits: u8 },
    /// The servo is gone: it hears nothing and answers nothing.
    Unplug { id: u8 },
    /// Undo [`Fault::Unplug`].
    Replug { id: u8 },
    /// Extra wall-clock delay before each reply (of `id`, or of any servo).
    Latency {
        #[serde(default)]
        id: Option<u8>,
        ms: f64,
    },
    /// Power-cycle: RAM back to defaults (torque off, goals 0), errors cleared.
    Reboot { id: u8 },
    /// Remove every wire-level fault (drops, CRC corruption, latency, unplugs).
    ClearWire,
}

/// A fault at a chain time (seconds of the chain's time source).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScheduledFault {
    #[serde(default)]
    pub at_s: f64,
    #[serde(flatten)]
    pub fault: Fault,
}

/// A fault plan file: `[[faults]]` entries (TOML) or `{"faults": [...]}` (JSON).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultPlan {
    #[serde(default)]
    pub faults: Vec<ScheduledFault>,
}

/// A fault plan that could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum FaultPlanError {
    #[error("reading fault plan {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("fault plan {path} (TOML): {message}")]
    Toml { path: String, message: String },
    #[error("fault plan {path} (JSON): {source}")]
    Json {
        path: String,
        source: serde_json::Error,
    },
    #[error("fault plan {path}: entry {index}: {message}")]
    Invalid {
        path: String,
        index: usize,
        message: String,
    },
}

impl FaultPlan {
    /// Parse TOML (`.toml`) or JSON (anything else) text.
    pub fn parse(text: &str, path: &str) -> Result<Self, FaultPlanError> {
        let plan: FaultPlan = if path.ends_with(".toml") {
            toml::from_str(text).map_err(|e| FaultPlanError::Toml {
                path: path.to_string(),
                message: e.to_string(),
            })?
        } else {
            serde_json::from_str(text).map_err(|source| FaultPlanError::Json {
                path: path.to_string(),
                source,
            })?
        };
        plan.validate(path)?;
        Ok(plan)
    }

    /// Read and parse a plan file.
    pub fn load(path: &Path) -> Result<Self, FaultPlanError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| FaultPlanError::Io {
            path: name.clone(),
            source,
        })?;
        Self::parse(&text, &name)
    }

    fn validate(&self, path: &str) -> Result<(), FaultPlanError> {
        for (index, f) in self.faults.iter().enumerate() {
            let bad = |message: String| FaultPlanError::Invalid {
                path: path.to_string(),
                index,
                message,
            };
            if !f.at_s.is_finite() || f.at_s < 0.0 {
                return Err(bad(format!("at_s = {} must be ≥ 0", f.at_s)));
            }
            match &f.fault {
                Fault::CorruptCrc { every: 0, .. } => {
                    return Err(bad("corrupt_crc.every must be ≥ 1".into()));
                }
                Fault::Latency { ms, .. } if !ms.is_finite() || *ms < 0.0 => {
                    return Err(bad(format!("latency.ms = {ms} must be ≥ 0")));
                }
                Fault::DropReplies {
                    mode: DropMode::Times(0),
                    ..
                } => return Err(bad("drop_replies times must be ≥ 1".into())),
                _ => {}
            }
        }
        Ok(())
    }
}

/// What happens to one outgoing reply.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct ReplyFate {
    pub drop: bool,
    pub corrupt: bool,
    pub latency: Duration,
}

/// Counters of what the injector did, for tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FaultStats {
    pub dropped: u64,
    pub corrupted: u64,
    pub delayed: u64,
    /// Packets addressed to an unplugged servo that it therefore ignored.
    pub ignored_unplugged: u64,
}

/// Wire-level fault state, kept inside the chain's lock.
#[derive(Debug, Default)]
pub(crate) struct WireFaults {
    drops: BTreeMap<u8, DropMode>,
    corrupt: Option<(Option<u8>, u32)>,
    corrupt_count: u64,
    latency: BTreeMap<Option<u8>, Duration>,
    unplugged: BTreeSet<u8>,
    pub stats: FaultStats,
}

impl WireFaults {
    pub fn is_unplugged(&self, id: u8) -> bool {
        self.unplugged.contains(&id)
    }

    pub fn note_ignored(&mut self) {
        self.stats.ignored_unplugged += 1;
    }

    /// Decide the fate of the next reply from `id`.
    pub fn reply_fate(&mut self, id: u8) -> ReplyFate {
        let mut fate = ReplyFate::default();
        if let Some(mode) = self.drops.get_mut(&id) {
            fate.drop = true;
            match mode {
                DropMode::Always => {}
                DropMode::Once | DropMode::Times(1) => {
                    self.drops.remove(&id);
                }
                DropMode::Times(n) => *n -= 1,
            }
            self.stats.dropped += 1;
            return fate;
        }
        if let Some((target, every)) = self.corrupt
            && target.is_none_or(|t| t == id)
        {
            self.corrupt_count += 1;
            if self.corrupt_count.is_multiple_of(every as u64) {
                fate.corrupt = true;
                self.stats.corrupted += 1;
            }
        }
        fate.latency = self
            .latency
            .get(&Some(id))
            .or_else(|| self.latency.get(&None))
            .copied()
            .unwrap_or_default();
        if !fate.latency.is_zero() {
            self.stats.delayed += 1;
        }
        fate
    }

    /// Apply a wire-level fault; returns false for servo-level ones.
    pub fn apply(&mut self, fault: &Fault) -> bool {
        match fault {
            Fault::DropReplies { id, mode } => {
                self.drops.insert(*id, *mode);
            }
            Fault::CorruptCrc { id, every } => {
                self.corrupt = (*every > 0).then_some((*id, *every));
                self.corrupt_count = 0;
            }
            Fault::Latency { id, ms } => {
                let d = Duration::from_secs_f64(ms.max(0.0) / 1000.0);
                if d.is_zero() {
                    self.latency.remove(id);
                } else {
                    self.latency.insert(*id, d);
                }
            }
            Fault::Unplug { id } => {
                self.unplugged.insert(*id);
            }
            Fault::Replug { id } => {
                self.unplugged.remove(id);
            }
            Fault::ClearWire => {
                let stats = self.stats;
                *self = WireFaults::default();
                self.stats = stats;
            }
            Fault::HardwareError { .. } | Fault::Reboot { .. } => return false,
        }
        true
    }
}

/// Runtime control of a running chain's faults. Clone + Send + Sync.
#[derive(Clone)]
pub struct FaultHandle {
    pub(crate) shared: Arc<Shared>,
}

impl std::fmt::Debug for FaultHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FaultHandle").finish_non_exhaustive()
    }
}

impl FaultHandle {
    /// Apply a fault now (at the time source's `now()`).
    pub fn apply(&self, fault: Fault) {
        self.shared.apply_fault_now(fault);
    }

    /// Apply a fault at chain time `at` (lazily, at that exact instant; a
    /// time already past applies at the next packet or query).
    pub fn schedule(&self, at: Duration, fault: Fault) {
        self.shared.schedule_fault(at, fault);
    }

    /// Schedule every entry of a plan.
    pub fn load_plan(&self, plan: &FaultPlan) {
        for f in &plan.faults {
            self.schedule(Duration::from_secs_f64(f.at_s), f.fault.clone());
        }
    }

    pub fn drop_replies(&self, id: u8, mode: DropMode) {
        self.apply(Fault::DropReplies { id, mode });
    }
    /// Corrupt the CRC of every `every`-th reply (`every` 0 stops it).
    pub fn corrupt_crc(&self, id: Option<u8>, every: u32) {
        self.apply(Fault::CorruptCrc { id, every });
    }
    pub fn inject_hardware_error(&self, id: u8, bits: u8) {
        self.apply(Fault::HardwareError { id, bits });
    }
    pub fn unplug(&self, id: u8) {
        self.apply(Fault::Unplug { id });
    }
    pub fn replug(&self, id: u8) {
        self.apply(Fault::Replug { id });
    }
    /// Extra delay before replies (`Duration::ZERO` removes it).
    pub fn set_latency(&self, id: Option<u8>, latency: Duration) {
        self.apply(Fault::Latency {
            id,
            ms: latency.as_secs_f64() * 1000.0,
        });
    }
    pub fn reboot(&self, id: u8) {
        self.apply(Fault::Reboot { id });
    }
    /// Remove every wire-level fault (not latched servo errors).
    pub fn clear_wire(&self) {
        self.apply(Fault::ClearWire);
    }
    /// What the injector has done so far.
    pub fn stats(&self) -> FaultStats {
        self.shared.fault_stats()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_plan_parses() {
        let plan = FaultPlan::parse(
            r#"
[[faults]]
at_s = 1.5
kind = "drop_replies"
id = 12
mode = { times = 3 }

[[faults]]
kind = "hardware_error"
id = 13
bits = 4

[[faults]]
kind = "corrupt_crc"
every = 5
"#,
            "plan.toml",
        )
        .unwrap();
        assert_eq!(plan.faults.len(), 3);
        assert_eq!(
            plan.faults[0].fault,
            Fault::DropReplies {
                id: 12,
                mode: DropMode::Times(3)
            }
        );
        assert_eq!(plan.faults[1].at_s, 0.0);
    }

    #[test]
    fn json_plan_parses_and_validates() {
        let plan = FaultPlan::parse(
            r#"{"faults":[{"at_s":0.2,"kind":"unplug","id":14},{"kind":"drop_replies","id":11,"mode":"always"}]}"#,
            "p.json",
        )
        .unwrap();
        assert_eq!(plan.faults[0].fault, Fault::Unplug { id: 14 });
        let err = FaultPlan::parse(r#"{"faults":[{"kind":"corrupt_crc","every":0}]}"#, "p.json")
            .unwrap_err();
        assert!(err.to_string().contains("entry 0"), "{err}");
        let err =
            FaultPlan::parse(r#"{"faults":[{"kind":"explode","id":1}]}"#, "p.json").unwrap_err();
        assert!(err.to_string().contains("p.json"), "{err}");
    }

    #[test]
    fn drop_modes_count_down() {
        let mut w = WireFaults::default();
        w.apply(&Fault::DropReplies {
            id: 3,
            mode: DropMode::Times(2),
        });
        assert!(w.reply_fate(3).drop);
        assert!(!w.reply_fate(4).drop);
        assert!(w.reply_fate(3).drop);
        assert!(!w.reply_fate(3).drop);
        w.apply(&Fault::CorruptCrc { id: None, every: 2 });
        let c: Vec<bool> = (0..4).map(|_| w.reply_fate(1).corrupt).collect();
        assert_eq!(c, [false, true, false, true]);
    }
}
