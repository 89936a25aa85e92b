//! Operator commands ([`crate::ctl`]) as the loop carries them out: one
//! method per verb, each answering with a [`Reply`]. Commands are handled
//! between reading the features and choosing the mode, so `teach` sees
//! this cycle's corners and `start` takes effect in this cycle.

use super::ControlLoop;
use super::stats::secs;
use super::supervisor::mode_name;
use crate::ctl::{CommandQueue, PendingCommand, Reply, Request, StatusReport};
use crate::telemetry::{Mode, fault};

impl ControlLoop {
    /// Every queued command, answered in arrival order.
    pub(super) fn handle_commands(&mut self, error_norm: f64) {
        while let Some(cmd) = self.commands.as_mut().and_then(CommandQueue::try_next) {
            self.handle(cmd, error_norm);
        }
    }

    fn handle(&mut self, cmd: PendingCommand, error_norm: f64) {
        let PendingCommand { request, reply, .. } = cmd;
        let r = match request {
            Request::Start => self.start(),
            Request::Stop => self.stop_servoing(),
            Request::Hold => self.hold(),
            Request::Teach => self.teach(),
            Request::SetDesired { corners } => self.set_desired(&corners),
            Request::Status => self.status(error_norm),
        };
        reply.send(r);
    }

    /// Servo. From fault, or after `stop` released the torque, the servos
    /// are started up again first; a failed restart is refused.
    fn start(&mut self) -> Reply {
        if self.supervisor.mode() == Mode::Fault {
            return match self.bus.recover() {
                Ok(()) => {
                    self.bus_errors = 0;
                    self.torque_released = false;
                    self.supervisor.start();
                    Reply::ok("fault cleared (servos restarted); servoing")
                }
                Err(e) => Reply::refused(format!("still in fault: servo restart failed: {e}")),
            };
        }
        if self.torque_released {
            return match self.bus.recover() {
                Ok(()) => {
                    self.torque_released = false;
                    self.supervisor.start();
                    Reply::ok("servos re-initialised (torque on); servoing")
                }
                Err(e) => {
                    self.enter_fault(fault::BUS, &format!("servo restart failed: {e}"));
                    Reply::refused(format!("servo restart failed: {e}"))
                }
            };
        }
        self.supervisor.start();
        Reply::ok("servoing")
    }

    /// Zero velocity through the bus's own stop (torque per config), idle.
    fn stop_servoing(&mut self) -> Reply {
        self.stop_requested = true;
        if self.supervisor.mode() == Mode::Fault {
            return Reply::ok("zero velocity; still in fault (`start` clears it)");
        }
        self.supervisor.idle();
        self.torque_released |= self.settings.torque_off_on_stop;
        Reply::ok("stopped")
    }

    /// Zero velocity, torque on, idle.
    fn hold(&mut self) -> Reply {
        if self.supervisor.mode() == Mode::Fault {
            // In fault the last of `stop` and `hold` in a cycle decides
            // how the zero goes out (the bus's stop or a zero write).
            self.stop_requested = false;
            return Reply::ok("zero velocity; still in fault (`start` clears it)");
        }
        self.supervisor.idle();
        Reply::ok("holding pose (idle)")
    }

    /// The corners seen now become the goal (with their depths).
    fn teach(&mut self) -> Reply {
        if !self.features.valid {
            return Reply::refused("no valid features to teach");
        }
        self.goal.s_star = self.features.s;
        if let Some(z) = self.depths {
            self.goal.z_star = z;
        }
        Reply::ok("goal = current corners")
    }

    /// A new goal in config pixels: every corner must lie in the image.
    fn set_desired(&mut self, corners: &[[f64; 2]; 4]) -> Reply {
        let k = self.controller.intrinsics();
        let [sx, sy] = self.settings.pixel_scale;
        let mut s = [0.0; 8];
        for (i, c) in corners.iter().enumerate() {
            let (u, v) = (c[0] * sx, c[1] * sy);
            let inside = u.is_finite()
                && v.is_finite()
                && (0.0..=f64::from(k.width)).contains(&u)
                && (0.0..=f64::from(k.height)).contains(&v);
            if !inside {
                return Reply::refused(format!(
                    "corner {} ({}, {}) is outside the {}x{} image (config pixels)",
                    i + 1,
                    c[0],
                    c[1],
                    (f64::from(k.width) / sx).round(),
                    (f64::from(k.height) / sy).round()
                ));
            }
            s[2 * i] = u;
            s[2 * i + 1] = v;
        }
        let quad: [[f64; 2]; 4] = std::array::from_fn(|i| [s[2 * i], s[2 * i + 1]]);
        if let Some(why) = crate::keypoints::goal_quad_problem(&quad, k.width) {
            return Reply::refused(format!("goal refused: the quadrilateral {why}"));
        }
        self.goal.s_star = s;
        Reply::ok("new goal set")
    }

    /// Mode, error, faults, joints and feature age; changes nothing.
    fn status(&self, error_norm: f64) -> Reply {
        let mode = mode_name(self.supervisor.mode());
        Reply {
            ok: true,
            message: mode.into(),
            status: Some(StatusReport {
                mode: mode.into(),
                error_norm_px: error_norm,
                sequence: self.sequence,
                faults: self.last_state.faults,
                q: self.joints.q,
                feature_age_s: secs(self.features.age),
            }),
        }
    }
}
