//! The fixed-rate control loop: one [`ControlLoop::cycle`] per period.
//!
//! Per cycle: wait for the absolute deadline; (lockstep: run vision
//! synchronously); sync-read the servos; take the newest features; handle
//! operator commands; let the supervisor pick the mode; in `servoing` run the
//! IBVS step and the safety filter; sync-write the goal velocities; publish
//! one [`State`]. Every other mode writes zero velocity (which also feeds
//! the servos' bus watchdog).
//!
//! Timing: deadlines are absolute (`start + k·period`, no drift). A cycle
//! that starts more than one period late does not burst to catch up: it
//! skips to the latest deadline already passed, counts an overrun and uses
//! the measured dt. The loop never waits for vision.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use nalgebra::{Matrix6x4, SVector};

use super::features::{FeatureTracker, Features};
use super::rt::thread_cpu_time;
use super::safety::{self, Dither};
use super::settings::{LoopSettings, StopAfter};
use super::stats::{LoopStats, secs};
use super::supervisor::Supervisor;
use super::vision::{VisionFlags, VisionPipeline};
use crate::clock::Clock;
use crate::ctl::CommandQueue;
use crate::ibvs::{Controller, Goal, IbvsError};
use crate::sdnotify::LoopNotifier;
use crate::servo::{BusError, HEALTH_PARTS, JointBus, JointState, JointVec, N_JOINTS, ServoHealth};
use crate::telemetry::{Mode, State, StateSink, fault};

/// Everything the loop is built from.
#[allow(missing_debug_implementations)]
pub struct LoopParts {
    /// The shared clock (stepped in lockstep).
    pub clock: Arc<dyn Clock>,
    /// The servo chain.
    pub bus: Box<dyn JointBus>,
    /// Features from the vision side.
    pub tracker: FeatureTracker,
    /// Lockstep only: the vision pipeline, run synchronously.
    pub vision: Option<VisionPipeline>,
    /// Vision fault flags.
    pub vision_flags: VisionFlags,
    /// IBVS controller (detector-resolution intrinsics).
    pub controller: Controller,
    /// Initial goal.
    pub goal: Goal,
    /// Where States go.
    pub sink: Box<dyn StateSink>,
    /// Operator commands (None: no socket).
    pub commands: Option<CommandQueue>,
    /// Settings.
    pub settings: LoopSettings,
}

/// The supervisor's error filter: time constant = dwell / this (0.1 s at
/// the default 0.5 s dwell), so a dwell spans five time constants.
pub const CONVERGENCE_FILTER_DIV: u32 = 5;

/// The control loop.
pub struct ControlLoop {
    pub(super) clock: Arc<dyn Clock>,
    pub(super) bus: Box<dyn JointBus>,
    pub(super) tracker: FeatureTracker,
    pub(super) vision: Option<VisionPipeline>,
    pub(super) vision_flags: VisionFlags,
    pub(super) controller: Controller,
    pub(super) goal: Goal,
    pub(super) supervisor: Supervisor,
    pub(super) sink: Box<dyn StateSink>,
    pub(super) commands: Option<CommandQueue>,
    pub(super) settings: LoopSettings,
    pub(super) dither: Dither,
    pub(super) guard: safety::GuardState,
    pub(super) stats: LoopStats,
    pub(super) sequence: u64,
    pub(super) next_deadline: Option<Duration>,
    pub(super) last_start: Option<Duration>,
    pub(super) joints: JointState,
    pub(super) depths: Option<[f64; 4]>,
    pub(super) bus_errors: u32,
    pub(super) stop_requested: bool,
    /// Torque went off by `stop` (torque_off_on_stop): `start` re-inits.
    pub(super) torque_released: bool,
    /// The first cycle has (re-)armed the bus watchdog.
    pub(super) watchdog_fed: bool,
    /// The periodic health read, assembled over HEALTH_PARTS cycles.
    pub(super) health: [ServoHealth; N_JOINTS],
    /// No piece of this period's health read failed.
    pub(super) health_complete: bool,
    pub(super) features: Features,
    pub(super) last_state: State,
    /// systemd: STATUS= on mode changes, WATCHDOG=1 pings (none outside
    /// systemd).
    pub(super) notifier: Option<LoopNotifier>,
}

impl std::fmt::Debug for ControlLoop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ControlLoop")
            .field("mode", &self.supervisor.mode())
            .field("sequence", &self.sequence)
            .field("settings", &self.settings)
            .finish_non_exhaustive()
    }
}

impl ControlLoop {
    /// Assemble the loop (nothing runs yet).
    pub fn new(parts: LoopParts) -> Self {
        let s = &parts.settings;
        let mut supervisor = Supervisor::new(s.convergence_px, s.dwell)
            .with_smoothing(s.dwell / CONVERGENCE_FILTER_DIV);
        if s.autostart {
            supervisor.start();
        }
        Self {
            dither: Dither::new(s.velocity_quantum.unwrap_or(0.0)),
            guard: safety::GuardState::default(),
            supervisor,
            stats: LoopStats::with_capacity(0),
            clock: parts.clock,
            bus: parts.bus,
            tracker: parts.tracker,
            vision: parts.vision,
            vision_flags: parts.vision_flags,
            controller: parts.controller,
            goal: parts.goal,
            sink: parts.sink,
            commands: parts.commands,
            settings: parts.settings,
            sequence: 0,
            next_deadline: None,
            last_start: None,
            joints: JointState::default(),
            depths: None,
            bus_errors: 0,
            stop_requested: false,
            torque_released: false,
            watchdog_fed: false,
            health: [ServoHealth::default(); N_JOINTS],
            health_complete: false,
            features: Features::default(),
            last_state: State::default(),
            notifier: None,
        }
    }

    /// The State published by the last cycle.
    pub fn last_state(&self) -> &State {
        &self.last_state
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.supervisor.mode()
    }

    /// The goal in use.
    pub fn goal(&self) -> &Goal {
        &self.goal
    }

    /// The statistics so far.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// Notify systemd from the loop itself: the mode as STATUS= when it
    /// changes, and WATCHDOG=1 pings, so that a stuck loop is what the
    /// watchdog restarts (see [`crate::sdnotify`]).
    pub fn set_notifier(&mut self, notifier: Option<LoopNotifier>) {
        self.notifier = notifier;
    }

    /// Size the statistics buffers (before running; allocates).
    pub fn reserve_stats(&mut self, cycles: usize) {
        self.stats = LoopStats::with_capacity(cycles);
    }

    /// Run cycles until `until` or the `stop` flag, then stop the arm
    /// ([`ControlLoop::shutdown`]).
    pub fn run(&mut self, until: StopAfter, stop: &AtomicBool) -> Result<(), BusError> {
        self.reserve_stats(until.capacity(self.settings.period));
        let t0 = self.clock.now();
        let first = self.sequence;
        loop {
            if stop.load(Ordering::Acquire) {
                break;
            }
            match until {
                StopAfter::Iterations(n) if self.sequence - first >= n => break,
                StopAfter::Duration(d) if self.clock.now().saturating_sub(t0) >= d => break,
                _ => {}
            }
            self.cycle();
        }
        self.shutdown()
    }

    /// Zero velocity on every joint (torque per config), tried up to three
    /// times: this is the last thing the daemon does to the arm.
    pub fn shutdown(&mut self) -> Result<(), BusError> {
        let mut result = self.bus.stop();
        for _ in 1..3 {
            if result.is_ok() {
                break;
            }
            result = self.bus.stop();
        }
        result
    }

    /// One control cycle (waits for its deadline first): the phases below,
    /// in order. Every mode but `servoing` writes zero velocity, which also
    /// feeds the servos' bus watchdog.
    pub fn cycle(&mut self) {
        let tick = self.wait_for_deadline();
        let mut faults = 0u32;
        self.arm_watchdog_once(&mut faults);
        self.run_lockstep_vision();
        let t_read = Instant::now();
        let read_ok = self.read_servos(&mut faults);
        let read_time = t_read.elapsed();
        let q = self.joints.q;
        if !safety::all_finite(&q) || !safety::all_finite(&self.joints.qdot) {
            self.enter_fault(fault::NUMERIC, "non-finite joint state");
        }
        let jc = self.controller.arm().jacobian_camera(&q);
        let error_norm = self.update_features(tick.now, &jc, &mut faults);
        // After the features: `teach` needs them.
        self.handle_commands(error_norm);
        let cmd = self.command(&tick, read_ok, error_norm, &mut faults);
        let t_write = Instant::now();
        self.write_servos(&cmd, &mut faults);
        let bus_time = read_time + t_write.elapsed();
        if faults & fault::BUS == 0 {
            self.bus_errors = 0;
        }
        self.publish(&tick, &jc, &cmd, error_norm, bus_time, faults);
    }

    /// Wait for this cycle's absolute deadline. Lateness is measured
    /// against the deadline the cycle was due at (reported as is, however
    /// late); then the schedule skips to the latest deadline already
    /// passed: no burst of catch-up cycles.
    fn wait_for_deadline(&mut self) -> Tick {
        let period = self.settings.period;
        let mut deadline = *self.next_deadline.get_or_insert_with(|| self.clock.now());
        self.clock.sleep_until(deadline);
        let cpu0 = thread_cpu_time();
        let now = self.clock.now();
        let late = now.saturating_sub(deadline);
        if late > period {
            let skip = (late.as_nanos() / period.as_nanos()) as u32;
            deadline += period * skip;
            self.stats.overruns += 1;
        }
        self.next_deadline = Some(deadline + period);
        let dt = self.last_start.map_or(period, |t| now.saturating_sub(t));
        self.last_start = Some(now);
        Tick {
            now,
            dt,
            late,
            cpu0,
        }
    }

    /// First cycle only: (re-)arm the servos' bus watchdog, whose period
    /// may have run out while the daemon was being built.
    fn arm_watchdog_once(&mut self, faults: &mut u32) {
        if !std::mem::replace(&mut self.watchdog_fed, true)
            && let Err(e) = self.bus.arm_watchdog()
        {
            self.on_watchdog_arm_error(&e, faults);
        }
    }

    /// Lockstep: the vision pipeline runs in the loop, every
    /// `render_every` cycles.
    fn run_lockstep_vision(&mut self) {
        if let Some(v) = &mut self.vision
            && self
                .sequence
                .is_multiple_of(u64::from(self.settings.render_every))
        {
            v.run_once();
        }
    }

    /// Sync-read the joint state, and one piece of the periodic health
    /// read on the first HEALTH_PARTS cycles of each health period (judged
    /// after the last). False when the state read failed.
    fn read_servos(&mut self, faults: &mut u32) -> bool {
        match self.bus.read_state() {
            Ok(js) => self.joints = js,
            Err(e) => {
                self.on_bus_error(&e, faults);
                return false;
            }
        }
        if self.settings.health_every > 0 && self.supervisor.mode() != Mode::Fault {
            let every = u64::from(self.settings.health_every).max(HEALTH_PARTS as u64);
            let phase = (self.sequence % every) as usize;
            if phase < HEALTH_PARTS {
                self.read_health_part(phase, faults);
            }
        }
        true
    }

    /// The newest features, propagated with the measured camera twist;
    /// flags for a rejected jump, stale features and vision faults.
    /// Returns ‖s* − s‖ (NaN before the first measurement).
    fn update_features(&mut self, now: Duration, jc: &Matrix6x4<f64>, faults: &mut u32) -> f64 {
        let v_meas = jc * SVector::<f64, N_JOINTS>::from_column_slice(&self.joints.qdot);
        let v_meas: [f64; 6] = std::array::from_fn(|i| v_meas[i]);
        let motion = self.depths.as_ref().map(|z| (&v_meas, z));
        let f = self.tracker.update(now, motion);
        self.features = f;
        if f.rejected {
            *faults |= fault::CORNER_JUMP;
        }
        *faults |= self.vision_flags.get();
        let have_features = self.tracker.last_measurement().is_some();
        if have_features && !f.valid {
            *faults |= fault::STALE_FEATURES;
        }
        if have_features {
            error_norm(&self.goal.s_star, &f.s)
        } else {
            f64::NAN
        }
    }

    /// The mode for this cycle and its joint-rate command: the IBVS step
    /// through the safety filter while servoing, zero in every other mode.
    fn command(
        &mut self,
        tick: &Tick,
        read_ok: bool,
        error_norm: f64,
        faults: &mut u32,
    ) -> JointVec {
        // A camera or detector error holds at once: features propagated
        // from before it are not trusted to keep servoing on.
        let vision_ok = *faults & (fault::CAMERA | fault::DETECTOR) == 0;
        let f = self.features;
        let mode = self
            .supervisor
            .update(tick.now, f.valid && vision_ok, error_norm);
        let mut cmd = [0.0; N_JOINTS];
        if mode == Mode::Servoing && read_ok {
            cmd = self.servo_step(tick.dt, faults);
        }
        if self.supervisor.mode() != Mode::Servoing {
            cmd = [0.0; N_JOINTS];
            self.dither.reset();
        }
        self.guard.sent(&cmd);
        cmd
    }

    /// One IBVS step and the safety filter; a non-finite result or a
    /// controller error is a fault (and a zero command).
    fn servo_step(&mut self, dt: Duration, faults: &mut u32) -> JointVec {
        let q = self.joints.q;
        let out = match self.controller.step(
            &q,
            &self.features.s,
            &self.goal,
            None,
            dt.as_secs_f64().max(1e-6),
        ) {
            Ok(out) if safety::all_finite(&out.qdot) => out,
            Ok(_) => {
                self.enter_fault(fault::NUMERIC, "controller produced a non-finite rate");
                return [0.0; N_JOINTS];
            }
            Err(e @ IbvsError::NonFinite { .. }) => {
                self.enter_fault(fault::NUMERIC, &e.to_string());
                return [0.0; N_JOINTS];
            }
            Err(e) => {
                self.enter_fault(fault::NUMERIC, &format!("controller: {e}"));
                return [0.0; N_JOINTS];
            }
        };
        self.depths = Some(out.depths);
        if out.held.iter().any(|&h| h) {
            *faults |= fault::JOINT_LIMIT;
        }
        let guarded = safety::guarded(
            self.controller.arm(),
            self.controller.limits(),
            self.settings.limit_margin,
            &self.settings.guards,
            &self.guard,
            &q,
            &out.qdot,
            self.settings.period.as_secs_f64(),
        );
        // The box shares the minimum-height flag (camera position guard);
        // speed/acceleration caps share SATURATED.
        if guarded.workspace {
            *faults |= fault::MIN_HEIGHT;
        }
        if guarded.twist_limited || guarded.accel_limited {
            *faults |= fault::SATURATED;
        }
        let filt = guarded.filtered;
        if out.saturated || filt.saturated {
            *faults |= fault::SATURATED;
        }
        if filt.min_height {
            *faults |= fault::MIN_HEIGHT;
        }
        if filt.limit_hold {
            *faults |= fault::JOINT_LIMIT;
        }
        match self.settings.velocity_quantum {
            Some(_) => self.dither.quantise(&filt.qdot),
            None => filt.qdot,
        }
    }

    /// Sync-write the goal velocities (or the bus's own stop, when `stop`
    /// asked for it).
    fn write_servos(&mut self, cmd: &JointVec, faults: &mut u32) {
        let wr = if std::mem::take(&mut self.stop_requested) {
            self.bus.stop()
        } else {
            self.bus.write_velocities(cmd)
        };
        if let Err(e) = wr {
            self.on_bus_error(&e, faults);
        }
    }

    /// Publish this cycle's [`State`] and add it to the statistics.
    fn publish(
        &mut self,
        tick: &Tick,
        jc: &Matrix6x4<f64>,
        cmd: &JointVec,
        error_norm: f64,
        bus_time: Duration,
        faults: u32,
    ) {
        let mode = self.supervisor.mode();
        let faults = faults | self.supervisor.latched_faults();
        let twist = jc * SVector::<f64, N_JOINTS>::from_column_slice(cmd);
        let f = self.features;
        let state = State {
            version: State::VERSION,
            mode: mode as u8,
            features_valid: u8::from(f.valid),
            _pad: [0; 2],
            sequence: self.sequence,
            time_ns: tick.now.as_nanos() as u64,
            faults,
            overruns: self.stats.overruns as u32,
            q: self.joints.q,
            qdot_measured: self.joints.qdot,
            qdot_command: *cmd,
            camera_twist: std::array::from_fn(|i| twist[i]),
            corners: f.s,
            desired: self.goal.s_star,
            feature_age: secs(f.age),
            error_norm,
            period: secs(tick.dt),
            jitter: secs(tick.late),
            bus_time: secs(bus_time),
            inference_time: secs(f.inference),
        };
        self.sink.publish(&state);
        self.last_state = state;
        if let Some(n) = &mut self.notifier {
            n.on_cycle(mode);
        }

        let st = &mut self.stats;
        st.cycles += 1;
        st.mode_cycles[usize::from(state.mode).min(4)] += 1;
        st.last_mode = state.mode;
        let start = *st.first_cycle_at.get_or_insert(tick.now);
        if state.mode == Mode::Converged as u8 && st.first_converged.is_none() {
            st.first_converged = Some((self.sequence, tick.now.saturating_sub(start)));
        }
        if self.sequence > 0 {
            st.period.push(secs(tick.dt));
        }
        st.lateness.push(secs(tick.late));
        st.bus.push(secs(bus_time));
        if f.fresh && !f.rejected {
            st.inference.push(secs(f.inference));
        }
        if f.valid {
            st.feature_age.push(secs(f.age));
        }
        st.cpu
            .push(secs(thread_cpu_time().saturating_sub(tick.cpu0)));
        self.sequence += 1;
    }

    pub(super) fn enter_fault(&mut self, flags: u32, why: &str) {
        if self.supervisor.mode() != Mode::Fault {
            tracing::error!("fault: {why}; zero velocity until `ctl start`");
        }
        self.supervisor.fault(flags);
    }
}

/// When a cycle started and how late.
#[derive(Debug, Clone, Copy)]
struct Tick {
    /// The clock at the start of the cycle (after the wait).
    now: Duration,
    /// Since the previous cycle's start (one period for the first).
    dt: Duration,
    /// Behind the deadline the cycle was due at.
    late: Duration,
    /// The thread's CPU time at the start.
    cpu0: Duration,
}

/// ‖s* − s‖.
pub fn error_norm(s_star: &[f64; 8], s: &[f64; 8]) -> f64 {
    s_star
        .iter()
        .zip(s)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt()
}

#[cfg(test)]
mod tests {
    //! How the loop reads a refused goal: a fault when the servos' health
    //! explains it, a failed cycle (counted against `max_bus_errors`) when
    //! it does not.
    use std::sync::Mutex;

    use super::*;
    use crate::clock::StepClock;
    use crate::config::Config;
    use crate::control::sink::SharedVecSink;
    use crate::mailbox::mailbox;

    /// A chain whose first `refuse` goal writes are "refused" and whose
    /// health is scripted.
    struct FakeBus {
        refuse: Arc<Mutex<u32>>,
        watchdog: i8,
    }

    impl JointBus for FakeBus {
        fn read_state(&mut self) -> Result<JointState, BusError> {
            Ok(JointState {
                q: [0.0, 0.0, -0.4, 1.6],
                qdot: [0.0; N_JOINTS],
            })
        }
        fn write_velocities(&mut self, _: &crate::servo::JointVec) -> Result<(), BusError> {
            let mut n = self.refuse.lock().unwrap();
            if *n > 0 {
                *n -= 1;
                return Err(BusError::GoalRefused {
                    id: 12,
                    sent: 3,
                    read_back: 0,
                });
            }
            Ok(())
        }
        fn stop(&mut self) -> Result<(), BusError> {
            Ok(())
        }
        fn health(&mut self) -> Result<[ServoHealth; N_JOINTS], BusError> {
            Ok(std::array::from_fn(|i| ServoHealth {
                id: 11 + i as u8,
                hardware_error: 0,
                bus_watchdog: self.watchdog,
                torque_enabled: true,
                voltage: 12.0,
                temperature: 30.0,
            }))
        }
    }

    fn control_loop(refuse: u32, watchdog: i8) -> ControlLoop {
        let cfg = Config::embedded_sim().unwrap();
        let k = cfg.detector_intrinsics().unwrap();
        let controller = Controller::new(
            cfg.arm().unwrap(),
            k,
            cfg.joint_limits().unwrap(),
            cfg.controller_config().unwrap(),
        )
        .unwrap();
        let settings = LoopSettings {
            autostart: true,
            ..LoopSettings::from_config(&cfg)
        };
        let (_writer, reader) = mailbox(None);
        let tracker = FeatureTracker::new(
            reader,
            k,
            settings.feature_timeout,
            settings.propagate,
            settings.max_jump_px,
        );
        ControlLoop::new(LoopParts {
            clock: Arc::new(StepClock::new()),
            bus: Box::new(FakeBus {
                refuse: Arc::new(Mutex::new(refuse)),
                watchdog,
            }),
            tracker,
            vision: None,
            vision_flags: VisionFlags::default(),
            controller,
            goal: Goal {
                s_star: [100.0, 60.0, 220.0, 60.0, 220.0, 120.0, 100.0, 120.0],
                z_star: [0.3; 4],
            },
            sink: Box::new(SharedVecSink::new()),
            commands: None,
            settings,
        })
    }

    #[test]
    fn a_refused_goal_with_healthy_servos_is_a_failed_cycle_not_a_fault() {
        let mut l = control_loop(2, 5);
        for _ in 0..10 {
            l.cycle();
        }
        assert_ne!(l.mode(), Mode::Fault, "{:?}", l.last_state());
        assert_eq!(
            l.last_state().faults & fault::BUS,
            0,
            "cleared after good cycles"
        );
    }

    #[test]
    fn refused_goals_beyond_the_budget_are_a_bus_fault() {
        let max = LoopSettings::from_config(&Config::embedded_sim().unwrap()).max_bus_errors;
        let mut l = control_loop(max + 5, 5);
        for _ in 0..(max + 2) {
            l.cycle();
        }
        assert_eq!(l.mode(), Mode::Fault);
        assert_ne!(l.last_state().faults & fault::BUS, 0);
    }

    #[test]
    fn a_refused_goal_explained_by_a_tripped_watchdog_is_a_fault_at_once() {
        let mut l = control_loop(1, -1);
        l.cycle();
        l.cycle();
        assert_eq!(l.mode(), Mode::Fault);
        assert_ne!(l.last_state().faults & fault::WATCHDOG, 0);
    }
}
