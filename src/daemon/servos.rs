//! The servo back-end of the daemon: in sim, the mock XM430 chain on a
//! pseudo-terminal (reading the daemon's clock, with the config's fault
//! plan); homing at start when asked; then the bus the loop drives — the
//! real [`DynamixelBus`] (over the pty in sim), or the read-only
//! [`DryRunBus`].

use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

use ibvs_sim::servos::{ChainConfig, MockChain};

use super::{DaemonError, RunOptions};
use crate::bringup::motion::{MoveSettings, move_to};
use crate::clock::Clock;
use crate::config::Config;
use crate::servo::{DryRunBus, DynamixelBus, DynamixelConfig, JointBus, JointState};

/// Transaction deadline used against the mock: the mock is a thread on a
/// possibly loaded machine, not a servo, so a late reply should cost an
/// overrun rather than a bus fault. Lockstep does not care about wall time.
const SIM_DEADLINE_LOCKSTEP_US: u32 = 500_000;
const SIM_DEADLINE_REALTIME_US: u32 = 20_000;
/// Goal records the in-process mock keeps in real time (5 s at 200 Hz).
const SIM_REALTIME_GOAL_LOG: usize = 4_000;

/// The servo side, open and started.
pub(super) struct Servos {
    /// The mock chain (sim only).
    pub chain: Option<MockChain>,
    /// The bus the loop drives.
    pub bus: Box<dyn JointBus>,
    /// The joints as first read.
    pub joints_now: JointState,
}

/// Open the servo side: the mock chain first in sim, homing if configured,
/// then the bus (read once, so a dead chain fails here, not in the loop).
pub(super) fn open(
    cfg: &Config,
    opts: &RunOptions,
    sim: bool,
    clock: &Arc<dyn Clock>,
) -> Result<Servos, DaemonError> {
    if cfg.servo.bus_watchdog_ms == 0 {
        // Allowed only with servo.allow_no_watchdog (config::hazards).
        tracing::warn!(
            "servo.bus_watchdog_ms = 0: the Bus Watchdog is off, so if this daemon is killed \
             the servos keep their last goal velocity"
        );
    }
    let mut dcfg = cfg.dynamixel_config();
    let chain = if sim {
        let chain = spawn_mock(cfg, opts, clock)?;
        point_at_mock(&mut dcfg, &chain, opts);
        Some(chain)
    } else {
        None
    };
    if cfg.robot.home_at_start {
        home_at_start(cfg, opts, &dcfg.port)?;
    }
    let mut bus: Box<dyn JointBus> = if opts.dry_run {
        tracing::warn!("dry run: the servos are read, nothing is written to them");
        Box::new(DryRunBus::open(&dcfg)?)
    } else {
        Box::new(DynamixelBus::open(dcfg)?)
    };
    let joints_now = bus.read_state()?;
    Ok(Servos {
        chain,
        bus,
        joints_now,
    })
}

/// The in-process mock chain (the joints and the gripper), at `[sim]`'s
/// start pose, with `sim.fault_plan`'s faults scheduled.
fn spawn_mock(
    cfg: &Config,
    opts: &RunOptions,
    clock: &Arc<dyn Clock>,
) -> Result<MockChain, DaemonError> {
    let mut ids = cfg.servo.ids.to_vec();
    ids.push(cfg.servo.gripper_id);
    let chain_cfg = ChainConfig {
        ids,
        gripper_id: Some(cfg.servo.gripper_id),
        baud: cfg.servo.baud,
        initial_angles: (0..4)
            .map(|i| cfg.sim.q0[i] - cfg.robot.joint_offsets[i])
            .collect(),
        joint_limits: cfg
            .robot
            .joint_limits
            .iter()
            .map(|l| (l[0], l[1]))
            .collect(),
        // Real time: nobody audits the goal log of a long run, so keep
        // only the last seconds (memory stays flat in a soak).
        goal_log_capacity: if opts.lockstep {
            ChainConfig::default().goal_log_capacity
        } else {
            SIM_REALTIME_GOAL_LOG
        },
        // A real-time control thread gets simulated servos that are not
        // starved either (on the robot they are hardware).
        rt_priority: (!opts.lockstep && cfg.control_loop.rt_priority > 0)
            .then_some(cfg.control_loop.rt_priority),
        ..ChainConfig::default()
    };
    let time: Arc<dyn ibvs_sim::TimeSource> = clock.clone();
    let chain = MockChain::spawn(chain_cfg, time)?;
    if let Some(path) = &cfg.sim.fault_plan {
        let plan =
            ibvs_sim::fault::FaultPlan::load(path).map_err(|source| DaemonError::FaultPlan {
                path: path.clone(),
                source,
            })?;
        // Plan times are seconds after start; the chain's are the clock's.
        let t0 = clock.now();
        let handle = chain.faults();
        for f in &plan.faults {
            handle.schedule(t0 + Duration::from_secs_f64(f.at_s), f.fault.clone());
        }
        tracing::info!(
            "sim.fault_plan {}: {} faults scheduled",
            path.display(),
            plan.faults.len()
        );
    }
    Ok(chain)
}

/// The driver talks to the mock's pty, with a deadline fit for a mock on
/// a loaded machine. `verify_goals` stays on: in lockstep it is the barrier
/// that makes the mock apply a goal before stepped time moves on.
fn point_at_mock(dcfg: &mut DynamixelConfig, chain: &MockChain, opts: &RunOptions) {
    dcfg.port = chain.tty_path().to_path_buf();
    dcfg.cycle_deadline_us = match opts.sim_reply_deadline {
        Some(d) => u32::try_from(d.as_micros()).unwrap_or(u32::MAX).max(1),
        None if opts.lockstep => SIM_DEADLINE_LOCKSTEP_US,
        None => dcfg.cycle_deadline_us.max(SIM_DEADLINE_REALTIME_US),
    };
}

/// What `EXTEND_TIMEOUT_USEC` adds to the homing move's own timeout.
const HOMING_TIMEOUT_MARGIN: Duration = Duration::from_secs(30);

/// `robot.home_at_start`: move to `robot.home` in position mode before the
/// loop takes the servos (real time only; skipped in a dry run).
fn home_at_start(cfg: &Config, opts: &RunOptions, port: &Path) -> Result<(), DaemonError> {
    if opts.dry_run {
        tracing::warn!("robot.home_at_start: skipped in a dry run (it would move the arm)");
        return Ok(());
    }
    if opts.lockstep {
        return Err(DaemonError::HomingNeedsRealTime);
    }
    let s = MoveSettings::from_config(cfg);
    // Homing can outlast systemd's start timeout: ask for the move's own
    // limit plus a margin (the servos' start-up and the rest of the build
    // come after it).
    if let Some(n) = crate::sdnotify::Notifier::from_env() {
        n.extend_timeout(s.timeout + HOMING_TIMEOUT_MARGIN, "homing to robot.home");
    }
    let r = move_to(port, cfg, "robot.home", &cfg.robot.home, &s).map_err(DaemonError::Homing)?;
    tracing::info!("homed in {:.1} s: q = {:?}", r.elapsed.as_secs_f64(), r.end);
    Ok(())
}
