//! What the loop makes of the servos' health and of failed transactions:
//! the periodic health read in small pieces, the diagnosis on entering
//! fault, and the failure budget that tells a glitch from a dead bus.

use super::ControlLoop;
use crate::servo::{BusError, HEALTH_PARTS, N_JOINTS, ServoHealth, StartupError};
use crate::telemetry::{Mode, fault};

impl ControlLoop {
    /// On a bus fault, read the servos' health once to say why (a tripped
    /// watchdog, a latched hardware error). Slow (one long transaction),
    /// so only on entering fault.
    pub(super) fn diagnose(&mut self) -> u32 {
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
    pub(super) fn read_health_part(&mut self, part: usize, faults: &mut u32) {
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
    pub(super) fn on_bus_error(&mut self, e: &BusError, faults: &mut u32) {
        let give_up =
            self.count_failed_cycle(faults) || matches!(e, BusError::FailureBudgetExhausted { .. });
        if e.is_hardware_alert() {
            *faults |= fault::SERVO_HARDWARE;
            self.enter_fault(fault::SERVO_HARDWARE, &e.to_string());
        } else if give_up {
            self.bus_fault(&e.to_string(), faults);
        } else if matches!(e, BusError::GoalRefused { .. }) {
            // A refused goal means the servo is in a state (tripped
            // watchdog, torque off, hardware error) where it will not move,
            // and that state shows in its health block. If the health block
            // shows none, the read-back was a late reply of an earlier
            // transaction (a loaded host): line noise, counted like any
            // other failed cycle until the budget runs out.
            let why = self.diagnose_unless_in_fault();
            if why != 0 {
                *faults |= why;
                self.enter_fault(fault::BUS | why, &e.to_string());
            } else {
                tracing::warn!("bus: {e} (servo health is fine: taken for a stale reply)");
            }
        } else if self.bus_errors == 1 {
            tracing::warn!("bus: {e}");
        }
    }

    /// Re-arming the bus watchdog before the first cycle failed: a failed
    /// cycle like any other, a fault once the budget is spent.
    pub(super) fn on_watchdog_arm_error(&mut self, e: &StartupError, faults: &mut u32) {
        if self.count_failed_cycle(faults) {
            self.bus_fault(&e.to_string(), faults);
        } else if self.bus_errors == 1 {
            tracing::warn!("bus: {e}");
        }
    }

    /// Counts this cycle as failed (once, however many transactions of it
    /// fail); true when `max_bus_errors` cycles in a row have failed.
    fn count_failed_cycle(&mut self, faults: &mut u32) -> bool {
        if *faults & fault::BUS == 0 {
            self.bus_errors += 1;
        }
        *faults |= fault::BUS;
        self.bus_errors >= self.settings.max_bus_errors
    }

    /// The bus is down: fault mode, with the servos' health saying why.
    fn bus_fault(&mut self, message: &str, faults: &mut u32) {
        let why = self.diagnose_unless_in_fault();
        *faults |= why;
        self.enter_fault(fault::BUS | why, message);
    }

    /// [`ControlLoop::diagnose`] when entering fault; nothing (0) when the
    /// loop is in fault already (one slow health read per fault).
    fn diagnose_unless_in_fault(&mut self) -> u32 {
        if self.supervisor.mode() != Mode::Fault {
            self.diagnose()
        } else {
            0
        }
    }
}
