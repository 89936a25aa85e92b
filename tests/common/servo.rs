//! Shared set-up for the driver ↔ mock-chain tests: a mock chain on a real
//! pty reading a stepped clock, and a driver config pointing at it.
#![allow(dead_code)]

use std::sync::Arc;
use std::time::Duration;

use ibvs_sim::servos::{ChainConfig, GoalItem, GoalRecord, GoalSource, MockChain};
use ibvsd::clock::StepClock;
use ibvsd::servo::DynamixelConfig;

/// One control period of the paper's experiment.
pub const DT: Duration = Duration::from_millis(5);

/// A mock chain (default: ids 11..=15, 15 gripper, 1 Mbps) on a stepped clock.
pub fn chain_with(cfg: ChainConfig) -> (StepClock, MockChain) {
    let clock = StepClock::new();
    let chain = MockChain::spawn(cfg, Arc::new(clock.clone())).expect("mock chain spawns");
    (clock, chain)
}

/// The default chain.
pub fn chain() -> (StepClock, MockChain) {
    chain_with(ChainConfig::default())
}

/// Driver config for the chain's pty. The deadline is generous for a busy
/// 2-core VM (a real bus would use ~3 ms); fault tests shrink it.
pub fn driver_cfg(chain: &MockChain) -> DynamixelConfig {
    DynamixelConfig {
        port: chain.tty_path().to_path_buf(),
        cycle_deadline_us: 500_000,
        verify_goals: true,
        ..DynamixelConfig::default()
    }
}

/// The last Goal Velocity record the mock logged for `id`.
pub fn last_velocity_goal(log: &[GoalRecord], id: u8) -> Option<GoalRecord> {
    log.iter()
        .rev()
        .find(|r| r.id == id && r.item == GoalItem::Velocity)
        .copied()
}

/// Velocity goals that came over the wire for `id`, in order.
pub fn wire_velocity_goals(log: &[GoalRecord], id: u8) -> Vec<GoalRecord> {
    log.iter()
        .filter(|r| r.id == id && r.item == GoalItem::Velocity && r.source == GoalSource::Wire)
        .copied()
        .collect()
}
