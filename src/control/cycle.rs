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

use nalgebra::SVector;

use super::features::{FeatureTracker, Features};
use super::rt::thread_cpu_time;
use super::safety::{self, Dither};
use super::stats::{LoopStats, secs};
use super::supervisor::{Supervisor, mode_name};
use super::vision::{VisionFlags, VisionPipeline};
use crate::clock::Clock;
use crate::config::Config;
use crate::ctl::{CommandQueue, PendingCommand, Reply, Request, StatusReport};
use crate::ibvs::{Controller, Goal, IbvsError};
use crate::servo::{BusError, HEALTH_PARTS, JointBus, JointState, N_JOINTS, ServoHealth};
use crate::telemetry::{Mode, State, StateSink, fault};

/// The servo chain as the loop needs it: [`JointBus`] plus recovery.
pub trait LoopBus: JointBus {
    /// Bring the chain back after a fault (operator `start`): re-run the
    /// start-up sequence, which clears a tripped bus watchdog and fails on
    /// a latched hardware error. Default: nothing to do.
    fn recover(&mut self) -> Result<(), BusError> {
        Ok(())
    }

    /// Right before the first cycle: (re-)arm the servos' bus watchdog,
    /// whose period may have run out while the daemon was still being
    /// built. Default: nothing to do.
    fn arm_watchdog(&mut self) -> Result<(), BusError> {
        Ok(())
    }
}

impl LoopBus for crate::servo::DynamixelBus {
    fn recover(&mut self) -> Result<(), BusError> {
        self.start_up()
    }

    fn arm_watchdog(&mut self) -> Result<(), BusError> {
        crate::servo::DynamixelBus::arm_watchdog(self)
    }
}

/// Loop settings, in the controller's units (detector pixels, seconds).
#[derive(Debug, Clone, PartialEq)]
pub struct LoopSettings {
    /// Control period.
    pub period: Duration,
    /// Converged below this ‖e‖, px (detector resolution).
    pub convergence_px: f64,
    /// ... for this long.
    pub dwell: Duration,
    /// Features older than this are not used.
    pub feature_timeout: Duration,
    /// Propagate features over their age with ṡ = L·V.
    pub propagate: bool,
    /// Reject detections that move a corner more than this, px.
    pub max_jump_px: f64,
    /// Minimum camera height above the table, m.
    pub min_camera_height: f64,
    /// Joint limit margin, rad.
    pub limit_margin: f64,
    /// Consecutive failed bus cycles before fault mode.
    pub max_bus_errors: u32,
    /// Servo from the first cycle (sim) instead of waiting for `start`.
    pub autostart: bool,
    /// Lockstep: run vision every this many cycles.
    pub render_every: u32,
    /// Goal velocity register step, rad/s (error-diffusion dithering); None
    /// sends the rates as computed.
    pub velocity_quantum: Option<f64>,
    /// Scale from config pixels (intrinsics resolution) to detector pixels.
    pub pixel_scale: [f64; 2],
    /// First-run guards of `[safety]` (speed scale, table plane, box,
    /// camera twist and acceleration caps).
    pub guards: safety::Guards,
    /// Read the servos' health every this many cycles (0: never): the only
    /// way to see a servo that rebooted (torque off, watchdog disarmed)
    /// while it answers the per-cycle traffic normally.
    pub health_every: u32,
    /// The start-up sequence arms the bus watchdog: a servo found with it
    /// disarmed has lost its configuration.
    pub watchdog_armed: bool,
    /// `stop` switches torque off: torque off while idle is then expected,
    /// and the next `start` re-initialises the servos.
    pub torque_off_on_stop: bool,
    /// The start-up sequence configured the servos (torque on, watchdog
    /// armed). False in a dry run, which writes nothing: torque off and a
    /// disarmed watchdog are then the servos' own state, not a reboot.
    pub servos_configured: bool,
}

impl LoopSettings {
    /// From a validated config; pixel quantities scaled to detector pixels.
    pub fn from_config(cfg: &Config) -> Self {
        let [sx, sy] = cfg.pixel_scale();
        let scale = (sx * sy).sqrt();
        let i = &cfg.ibvs;
        Self {
            period: cfg.control_loop.period(),
            convergence_px: i.convergence_px * scale,
            dwell: Duration::from_secs_f64(i.convergence_dwell_s),
            feature_timeout: Duration::from_secs_f64(i.feature_timeout_s),
            propagate: i.propagate_features,
            max_jump_px: cfg.safety.max_corner_jump_px * scale,
            min_camera_height: cfg.safety.min_camera_height_m,
            limit_margin: cfg.safety.joint_limit_margin_rad,
            max_bus_errors: cfg.safety.max_bus_errors,
            autostart: false,
            render_every: cfg.sim.render_every.max(1),
            velocity_quantum: Some(crate::servo::units::VELOCITY_UNIT_RAD_S),
            pixel_scale: [sx, sy],
            guards: safety::Guards::from_config(&cfg.safety),
            health_every: health_every(cfg.servo.health_period_ms, cfg.control_loop.period()),
            watchdog_armed: cfg.servo.bus_watchdog_ms > 0,
            torque_off_on_stop: cfg.safety.torque_off_on_stop,
            servos_configured: true,
        }
    }
}

/// Cycles between health reads for a period in ms (0: off; at least 1).
fn health_every(period_ms: u32, cycle: Duration) -> u32 {
    if period_ms == 0 {
        return 0;
    }
    let n = (f64::from(period_ms) / 1e3 / cycle.as_secs_f64()).round();
    n.clamp(1.0, f64::from(u32::MAX)) as u32
}

/// When [`ControlLoop::run`] ends (besides the stop flag).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StopAfter {
    /// After this many cycles.
    Iterations(u64),
    /// After this much loop time (on the loop's clock).
    Duration(Duration),
    /// Only on the stop flag.
    Never,
}

impl StopAfter {
    /// Cycles to size the statistics buffers for (capped at ~87 min).
    fn capacity(&self, period: Duration) -> usize {
        const MAX: usize = 1 << 20;
        match *self {
            StopAfter::Iterations(n) => (n as usize).min(MAX),
            StopAfter::Duration(d) => {
                ((d.as_secs_f64() / period.as_secs_f64()) as usize + 16).min(MAX)
            }
            StopAfter::Never => MAX,
        }
    }
}

/// Everything the loop is built from.
#[allow(missing_debug_implementations)]
pub struct LoopParts {
    /// The shared clock (stepped in lockstep).
    pub clock: Arc<dyn Clock>,
    /// The servo chain.
    pub bus: Box<dyn LoopBus>,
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

/// The control loop.
pub struct ControlLoop {
    clock: Arc<dyn Clock>,
    bus: Box<dyn LoopBus>,
    tracker: FeatureTracker,
    vision: Option<VisionPipeline>,
    vision_flags: VisionFlags,
    controller: Controller,
    goal: Goal,
    supervisor: Supervisor,
    sink: Box<dyn StateSink>,
    commands: Option<CommandQueue>,
    settings: LoopSettings,
    dither: Dither,
    guard: safety::GuardState,
    stats: LoopStats,
    sequence: u64,
    next_deadline: Option<Duration>,
    last_start: Option<Duration>,
    joints: JointState,
    depths: Option<[f64; 4]>,
    bus_errors: u32,
    stop_requested: bool,
    /// Torque went off by `stop` (torque_off_on_stop): `start` re-inits.
    torque_released: bool,
    /// The first cycle has (re-)armed the bus watchdog.
    watchdog_fed: bool,
    /// The periodic health read, assembled over HEALTH_PARTS cycles.
    health: [ServoHealth; N_JOINTS],
    /// No piece of this period's health read failed.
    health_complete: bool,
    features: Features,
    last_state: State,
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
        let mut supervisor = Supervisor::new(s.convergence_px, s.dwell);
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

    /// Zero velocity on every joint (torque per config), retried a few
    /// times: this is the last thing the daemon does to the arm.
    pub fn shutdown(&mut self) -> Result<(), BusError> {
        let mut last = None;
        for _ in 0..3 {
            match self.bus.stop() {
                Ok(()) => return Ok(()),
                Err(e) => last = Some(e),
            }
        }
        Err(last.unwrap_or(BusError::Config {
            field: "stop",
            reason: "unreachable".into(),
        }))
    }

    /// One control cycle (waits for its deadline first).
    pub fn cycle(&mut self) {
        let period = self.settings.period;
        let mut deadline = *self.next_deadline.get_or_insert_with(|| self.clock.now());
        self.clock.sleep_until(deadline);
        let cpu0 = thread_cpu_time();
        let now = self.clock.now();
        // Lateness against the deadline this cycle was due at (reported
        // as is, however late), then skip to the latest deadline already
        // passed: no burst of catch-up cycles.
        let late = now.saturating_sub(deadline);
        if late > period {
            let skip = (late.as_nanos() / period.as_nanos()) as u32;
            deadline += period * skip;
            self.stats.overruns += 1;
        }
        self.next_deadline = Some(deadline + period);
        let dt = self.last_start.map_or(period, |t| now.saturating_sub(t));
        self.last_start = Some(now);
        let mut faults = 0u32;
        if !std::mem::replace(&mut self.watchdog_fed, true)
            && let Err(e) = self.bus.arm_watchdog()
        {
            self.on_bus_error(&e, &mut faults);
        }

        if let Some(v) = &mut self.vision
            && self
                .sequence
                .is_multiple_of(u64::from(self.settings.render_every))
        {
            v.run_once();
        }

        // Read the servos.
        let t_read = Instant::now();
        let read_ok = match self.bus.read_state() {
            Ok(js) => {
                self.joints = js;
                true
            }
            Err(e) => {
                self.on_bus_error(&e, &mut faults);
                false
            }
        };
        if read_ok && self.settings.health_every > 0 && self.supervisor.mode() != Mode::Fault {
            // One piece of the health read per cycle on the first
            // HEALTH_PARTS cycles of each health period; judged after the last.
            let every = u64::from(self.settings.health_every).max(HEALTH_PARTS as u64);
            let phase = (self.sequence % every) as usize;
            if phase < HEALTH_PARTS {
                self.read_health_part(phase, &mut faults);
            }
        }
        let read_time = t_read.elapsed();
        let q = self.joints.q;
        if !safety::all_finite(&q) || !safety::all_finite(&self.joints.qdot) {
            self.enter_fault(fault::NUMERIC, "non-finite joint state");
        }

        // Features (propagated with the measured camera twist).
        let arm = *self.controller.arm();
        let jc = arm.jacobian_camera(&q);
        let v_meas = jc * SVector::<f64, N_JOINTS>::from_column_slice(&self.joints.qdot);
        let v_meas: [f64; 6] = std::array::from_fn(|i| v_meas[i]);
        let motion = self.depths.as_ref().map(|z| (&v_meas, z));
        let f = self.tracker.update(now, motion);
        self.features = f;
        if f.rejected {
            faults |= fault::CORNER_JUMP;
        }
        faults |= self.vision_flags.get();
        let have_features = self.tracker.last_measurement().is_some();
        if have_features && !f.valid {
            faults |= fault::STALE_FEATURES;
        }
        let error_norm = if have_features {
            error_norm(&self.goal.s_star, &f.s)
        } else {
            f64::NAN
        };

        // Operator commands (after the features: `teach` needs them).
        while let Some(cmd) = self.commands.as_mut().and_then(CommandQueue::try_next) {
            self.handle(cmd, error_norm);
        }

        // A camera or detector error holds at once: features propagated
        // from before it are not trusted to keep servoing on.
        let vision_ok = faults & (fault::CAMERA | fault::DETECTOR) == 0;
        let mode = self
            .supervisor
            .update(now, f.valid && vision_ok, error_norm);
        let mut cmd = [0.0; N_JOINTS];
        if mode == Mode::Servoing && read_ok {
            match self
                .controller
                .step(&q, &f.s, &self.goal, None, dt.as_secs_f64().max(1e-6))
            {
                Ok(out) if safety::all_finite(&out.qdot) => {
                    self.depths = Some(out.depths);
                    if out.held.iter().any(|&h| h) {
                        faults |= fault::JOINT_LIMIT;
                    }
                    let guarded = safety::guarded(
                        &arm,
                        self.controller.limits(),
                        self.settings.limit_margin,
                        &self.settings.guards,
                        &self.guard,
                        &q,
                        &out.qdot,
                        period.as_secs_f64(),
                    );
                    // The box shares the minimum-height flag (camera
                    // position guard); speed/acceleration caps share
                    // SATURATED.
                    if guarded.workspace {
                        faults |= fault::MIN_HEIGHT;
                    }
                    if guarded.twist_limited || guarded.accel_limited {
                        faults |= fault::SATURATED;
                    }
                    let filt = guarded.filtered;
                    if out.saturated || filt.saturated {
                        faults |= fault::SATURATED;
                    }
                    if filt.min_height {
                        faults |= fault::MIN_HEIGHT;
                    }
                    if filt.limit_hold {
                        faults |= fault::JOINT_LIMIT;
                    }
                    cmd = match self.settings.velocity_quantum {
                        Some(_) => self.dither.quantise(&filt.qdot),
                        None => filt.qdot,
                    };
                }
                Ok(_) => self.enter_fault(fault::NUMERIC, "controller produced a non-finite rate"),
                Err(e @ IbvsError::NonFinite { .. }) => {
                    self.enter_fault(fault::NUMERIC, &e.to_string());
                }
                Err(e) => self.enter_fault(fault::NUMERIC, &format!("controller: {e}")),
            }
        }
        let mode = self.supervisor.mode();
        if mode != Mode::Servoing {
            cmd = [0.0; N_JOINTS];
            self.dither.reset();
        }
        self.guard.sent(&cmd);

        // Write.
        let t_write = Instant::now();
        let wr = if self.stop_requested {
            self.stop_requested = false;
            self.bus.stop()
        } else {
            self.bus.write_velocities(&cmd)
        };
        if let Err(e) = wr {
            self.on_bus_error(&e, &mut faults);
        }
        let bus_time = read_time + t_write.elapsed();
        if faults & fault::BUS == 0 {
            self.bus_errors = 0;
        }

        // Publish.
        let mode = self.supervisor.mode();
        faults |= self.supervisor.latched_faults();
        let twist = jc * SVector::<f64, N_JOINTS>::from_column_slice(&cmd);
        let state = State {
            version: State::VERSION,
            mode: mode as u8,
            features_valid: u8::from(f.valid),
            _pad: [0; 2],
            sequence: self.sequence,
            time_ns: now.as_nanos() as u64,
            faults,
            overruns: self.stats.overruns as u32,
            q,
            qdot_measured: self.joints.qdot,
            qdot_command: cmd,
            camera_twist: std::array::from_fn(|i| twist[i]),
            corners: f.s,
            desired: self.goal.s_star,
            feature_age: secs(f.age),
            error_norm,
            period: secs(dt),
            jitter: secs(late),
            bus_time: secs(bus_time),
            inference_time: secs(f.inference),
        };
        self.sink.publish(&state);
        self.last_state = state;

        let st = &mut self.stats;
        st.cycles += 1;
        st.mode_cycles[usize::from(state.mode).min(4)] += 1;
        if self.sequence > 0 {
            st.period.push(secs(dt));
        }
        st.lateness.push(secs(late));
        st.bus.push(secs(bus_time));
        if f.fresh && !f.rejected {
            st.inference.push(secs(f.inference));
        }
        if f.valid {
            st.feature_age.push(secs(f.age));
        }
        st.cpu.push(secs(thread_cpu_time().saturating_sub(cpu0)));
        self.sequence += 1;
    }

    fn enter_fault(&mut self, flags: u32, why: &str) {
        if self.supervisor.mode() != Mode::Fault {
            tracing::error!("fault: {why}; zero velocity until `ctl start`");
        }
        self.supervisor.fault(flags);
    }

    /// On a bus fault, read the servos' health once to say why (a tripped
    /// watchdog, a latched hardware error). Slow (one long transaction),
    /// so only on entering fault.
    fn diagnose(&mut self) -> u32 {
        let mut flags = 0;
        match self.bus.health() {
            Ok(h) => {
                for s in h {
                    if s.bus_watchdog < 0 {
                        flags |= fault::WATCHDOG;
                        tracing::error!("servo {}: bus watchdog tripped", s.id);
                    }
                    if s.hardware_error != 0 {
                        flags |= fault::SERVO_HARDWARE;
                        tracing::error!("servo {}: hardware error {:#04x}", s.id, s.hardware_error);
                    }
                    if !s.torque_enabled && !self.torque_released && self.settings.servos_configured
                    {
                        flags |= fault::SERVO_RESET;
                        tracing::error!("servo {}: torque off (rebooted or power glitch?)", s.id);
                    }
                }
            }
            Err(e) => tracing::error!("servo health unreadable: {e}"),
        }
        flags
    }

    /// The periodic health read: a latched hardware error, a tripped or
    /// disarmed watchdog, or torque off that the daemon did not ask for
    /// (a reboot or power glitch resets a servo's RAM) is a fault. A
    /// failed read counts as a failed bus cycle.
    fn read_health_part(&mut self, part: usize, faults: &mut u32) {
        if part == 0 {
            self.health_complete = true;
        }
        let mut h = self.health;
        let r = self.bus.health_part(part, &mut h);
        self.health = h;
        match r {
            Err(e) => {
                // This period's picture is incomplete: judge nothing.
                self.health_complete = false;
                self.on_bus_error(&e, faults);
            }
            Ok(()) if part + 1 == HEALTH_PARTS && self.health_complete => {
                // Judged once; a period whose part 0 is skipped (failed
                // state read, fault mode) judges nothing.
                self.health_complete = false;
                self.check_health(h, faults);
            }
            Ok(()) => {}
        }
    }

    fn check_health(&mut self, health: [ServoHealth; N_JOINTS], faults: &mut u32) {
        let torque_may_be_off = self.torque_released || !self.settings.servos_configured;
        let mut flags = 0;
        let mut why = Vec::new();
        for s in health {
            if s.hardware_error != 0 {
                flags |= fault::SERVO_HARDWARE;
                why.push(format!(
                    "servo {}: hardware error {:#04x}",
                    s.id, s.hardware_error
                ));
            }
            if s.bus_watchdog < 0 {
                flags |= fault::WATCHDOG;
                why.push(format!("servo {}: bus watchdog tripped", s.id));
            } else if self.settings.watchdog_armed
                && self.settings.servos_configured
                && s.bus_watchdog == 0
            {
                flags |= fault::SERVO_RESET;
                why.push(format!(
                    "servo {}: bus watchdog disarmed (rebooted or power glitch?)",
                    s.id
                ));
            }
            if !s.torque_enabled && !torque_may_be_off && s.hardware_error == 0 {
                flags |= fault::SERVO_RESET;
                why.push(format!(
                    "servo {}: torque off (rebooted or power glitch?)",
                    s.id
                ));
            }
        }
        if flags != 0 {
            *faults |= flags;
            self.enter_fault(flags, &why.join("; "));
        }
    }

    /// A failed transaction. Cycles with any failure count towards
    /// `max_bus_errors` in a row (a read that works while every write is
    /// refused is still a failing bus).
    fn on_bus_error(&mut self, e: &BusError, faults: &mut u32) {
        if *faults & fault::BUS == 0 {
            self.bus_errors += 1;
        }
        *faults |= fault::BUS;
        let give_up = self.bus_errors >= self.settings.max_bus_errors
            || matches!(e, BusError::FailureBudgetExhausted { .. });
        if is_hardware_alert(e) {
            *faults |= fault::SERVO_HARDWARE;
            self.enter_fault(fault::SERVO_HARDWARE, &e.to_string());
        } else if give_up || matches!(e, BusError::GoalRefused { .. }) {
            // A refused goal means the servo is in a state (tripped
            // watchdog, torque off, hardware error) where it will not move,
            // and that state shows in its health block. If the health block
            // shows none, the read-back was a late reply of an earlier
            // transaction (a loaded host): line noise, counted like any
            // other failed cycle until the budget runs out.
            let why = if self.supervisor.mode() != Mode::Fault {
                self.diagnose()
            } else {
                0
            };
            if give_up || why != 0 {
                *faults |= why;
                self.enter_fault(fault::BUS | why, &e.to_string());
            } else {
                tracing::warn!("bus: {e} (servo health is fine: taken for a stale reply)");
            }
        } else if self.bus_errors == 1 {
            tracing::warn!("bus: {e}");
        }
    }

    fn handle(&mut self, cmd: PendingCommand, error_norm: f64) {
        let PendingCommand { request, reply, .. } = cmd;
        let r = match request {
            Request::Start if self.supervisor.mode() == Mode::Fault => match self.bus.recover() {
                Ok(()) => {
                    self.bus_errors = 0;
                    self.torque_released = false;
                    self.supervisor.start();
                    Reply::ok("fault cleared (servos restarted); servoing")
                }
                Err(e) => Reply::refused(format!("still in fault: servo restart failed: {e}")),
            },
            Request::Start if self.torque_released => match self.bus.recover() {
                Ok(()) => {
                    self.torque_released = false;
                    self.supervisor.start();
                    Reply::ok("servos re-initialised (torque on); servoing")
                }
                Err(e) => {
                    self.enter_fault(fault::BUS, &format!("servo restart failed: {e}"));
                    Reply::refused(format!("servo restart failed: {e}"))
                }
            },
            Request::Start => {
                self.supervisor.start();
                Reply::ok("servoing")
            }
            Request::Stop | Request::Hold if self.supervisor.mode() == Mode::Fault => {
                self.stop_requested = matches!(request, Request::Stop);
                Reply::ok("zero velocity; still in fault (`start` clears it)")
            }
            Request::Stop => {
                self.supervisor.idle();
                self.stop_requested = true;
                self.torque_released |= self.settings.torque_off_on_stop;
                Reply::ok("stopped")
            }
            Request::Hold => {
                self.supervisor.idle();
                Reply::ok("holding pose (idle)")
            }
            Request::Teach => {
                if self.features.valid {
                    self.goal.s_star = self.features.s;
                    if let Some(z) = self.depths {
                        self.goal.z_star = z;
                    }
                    Reply::ok("goal = current corners")
                } else {
                    Reply::refused("no valid features to teach")
                }
            }
            Request::SetDesired { corners } => {
                let k = self.controller.intrinsics();
                let [sx, sy] = self.settings.pixel_scale;
                let mut s = [0.0; 8];
                let mut bad = None;
                for (i, c) in corners.iter().enumerate() {
                    let (u, v) = (c[0] * sx, c[1] * sy);
                    let inside = u.is_finite()
                        && v.is_finite()
                        && (0.0..=f64::from(k.width)).contains(&u)
                        && (0.0..=f64::from(k.height)).contains(&v);
                    if !inside && bad.is_none() {
                        bad = Some(i);
                    }
                    s[2 * i] = u;
                    s[2 * i + 1] = v;
                }
                match bad {
                    Some(i) => Reply::refused(format!(
                        "corner {} ({}, {}) is outside the {}x{} image (config pixels)",
                        i + 1,
                        corners[i][0],
                        corners[i][1],
                        (f64::from(k.width) / sx).round(),
                        (f64::from(k.height) / sy).round()
                    )),
                    None => {
                        self.goal.s_star = s;
                        Reply::ok("new goal set")
                    }
                }
            }
            Request::Status => Reply {
                ok: true,
                message: mode_name(self.supervisor.mode()).into(),
                status: Some(StatusReport {
                    mode: mode_name(self.supervisor.mode()).into(),
                    error_norm_px: error_norm,
                    sequence: self.sequence,
                    faults: self.last_state.faults,
                    q: self.joints.q,
                    feature_age_s: secs(self.features.age),
                }),
            },
        };
        reply.send(r);
    }
}

/// A hardware alert anywhere in the error (also inside an exhausted budget).
fn is_hardware_alert(e: &BusError) -> bool {
    match e {
        BusError::Status { hardware_alert, .. } => *hardware_alert,
        BusError::FailureBudgetExhausted { last, .. } => is_hardware_alert(last),
        _ => false,
    }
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
    impl LoopBus for FakeBus {}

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
