//! The per-cycle transactions against one absolute deadline: the sync
//! read of the joint state, the sync write of the goal velocities (read
//! back when asked), the health reads, and the failure budget that tells a
//! glitch from a dead bus.

use std::time::{Duration, Instant};

use dynamixel2::instructions::{SyncWriteData, instruction_id, packet_id};

use super::DynamixelBus;
use super::errors::{transfer_to_bus_error, write_to_bus_error};
use crate::servo::control_table as ct;
use crate::servo::status::StatusError;
use crate::servo::units;
use crate::servo::{BusError, JointBus, JointState, JointVec, N_JOINTS, ServoHealth, StartupError};

/// Quiet time that proves no reply is still in flight (a 4-servo reply
/// train at 1 Mbps is < 0.1 ms per servo; the port's timer has 1 ms steps).
const RESYNC_QUIET: Duration = Duration::from_millis(1);
/// Bytes of a status packet around its parameters (header 9 + CRC 2).
const STATUS_OVERHEAD: u32 = 11;
/// Health block: Torque Enable (64) … Present Temperature (146).
const HEALTH_START: u16 = ct::TORQUE_ENABLE;
const HEALTH_LEN: u16 = ct::PRESENT_TEMPERATURE - ct::TORQUE_ENABLE + 1;

impl DynamixelBus {
    /// Before a transaction: after a failure, wait for the line to go quiet
    /// (bounded by the cycle deadline) so late replies are not mistaken for
    /// answers to this one.
    pub(super) fn begin_transaction(&mut self) {
        if std::mem::take(&mut self.resync) {
            self.stats.resyncs += 1;
            self.reader
                .drain_until_quiet(RESYNC_QUIET, self.cfg.cycle_deadline());
        }
    }

    /// One sync write of Goal Velocity (raw register values) to all joints.
    fn sync_write_goals(&mut self, goals: &[i32; N_JOINTS]) -> Result<(), BusError> {
        self.begin_transaction();
        let t0 = Instant::now();
        let ids = self.cfg.joint_ids;
        let mut r = self
            .bus
            .sync_write_u32(
                ct::GOAL_VELOCITY,
                ids.iter()
                    .zip(goals.iter())
                    .map(|(&motor_id, &g)| SyncWriteData {
                        motor_id,
                        data: g as u32,
                    }),
            )
            .map_err(write_to_bus_error);
        if r.is_ok() && self.cfg.verify_goals {
            r = self.verify_goals(goals, t0 + self.cfg.cycle_deadline());
        }
        self.stats.last_write = t0.elapsed();
        self.account(r)
    }

    /// Read Goal Velocity back and compare with what was sent.
    fn verify_goals(&mut self, sent: &[i32; N_JOINTS], deadline: Instant) -> Result<(), BusError> {
        let ids = self.cfg.joint_ids;
        let mut back = [0i32; N_JOINTS];
        self.sync_read_deadline(&ids, ct::GOAL_VELOCITY, 4, deadline, false, |i, p| {
            back[i] = i32::from_le_bytes([p[0], p[1], p[2], p[3]]);
        })?;
        match (0..N_JOINTS).find(|&i| back[i] != sent[i]) {
            Some(i) => Err(BusError::GoalRefused {
                id: ids[i],
                sent: sent[i],
                read_back: back[i],
            }),
            None => Ok(()),
        }
    }

    /// Sync read `count` bytes at `address` from `ids` with one absolute
    /// deadline; `on_data(index, params)` per reply.
    fn sync_read_deadline(
        &mut self,
        ids: &[u8],
        address: u16,
        count: u16,
        deadline: Instant,
        accept_alert: bool,
        on_data: impl FnMut(usize, &[u8]),
    ) -> Result<(), BusError> {
        self.begin_transaction();
        self.reader.clear();
        self.bus
            .write_instruction(
                packet_id::BROADCAST,
                instruction_id::SYNC_READ,
                4 + ids.len(),
                |buf| {
                    buf[0..2].copy_from_slice(&address.to_le_bytes());
                    buf[2..4].copy_from_slice(&count.to_le_bytes());
                    buf[4..].copy_from_slice(ids);
                },
            )
            .map_err(write_to_bus_error)?;
        self.collect_replies(ids, count, deadline, accept_alert, on_data)
    }

    /// Collect one reply of `count` data bytes from each of `ids` before
    /// `deadline`. Replies come back in request order (each servo waits for
    /// the previous one on the wire), so a missing reply is blamed on the
    /// first servo not yet heard from; a corrupt frame on the id it claims
    /// (or, if that id is not one we asked, the first one not yet heard).
    /// With `accept_alert`, a status whose only error is the hardware alert
    /// bit is data (health reads report the alert themselves); otherwise it
    /// is a [`BusError::Status`].
    fn collect_replies(
        &mut self,
        ids: &[u8],
        count: u16,
        deadline: Instant,
        accept_alert: bool,
        mut on_data: impl FnMut(usize, &[u8]),
    ) -> Result<(), BusError> {
        let mut got = [false; 256];
        let mut received = 0;
        while received < ids.len() {
            let pending = ids
                .iter()
                .copied()
                .find(|id| !got[usize::from(*id)])
                .unwrap_or(ids[0]);
            let blame = |id: u8| if ids.contains(&id) { id } else { pending };
            let st = match self.reader.next(deadline) {
                Ok(st) => st,
                Err(StatusError::Timeout) => return Err(BusError::Timeout { id: pending }),
                Err(StatusError::Crc { id }) => {
                    return Err(BusError::Protocol {
                        id: blame(id),
                        reason: format!("CRC mismatch (frame claims id {id})"),
                    });
                }
                Err(StatusError::NotStatus { id, instruction }) => {
                    return Err(BusError::Protocol {
                        id: blame(id),
                        reason: format!("instruction {instruction:#04x} where a status was due"),
                    });
                }
                Err(StatusError::Io(e)) => return Err(BusError::Io(e)),
            };
            let id = st.id;
            let Some(idx) = ids.iter().position(|&x| x == id) else {
                return Err(BusError::Protocol {
                    id: pending,
                    reason: format!("reply from unexpected id {id}"),
                });
            };
            if got[usize::from(id)] {
                return Err(BusError::Protocol {
                    id,
                    reason: "duplicate reply".into(),
                });
            }
            let error = if accept_alert {
                st.error & 0x7f
            } else {
                st.error
            };
            if error != 0 {
                return Err(BusError::Status {
                    id,
                    code: st.error,
                    hardware_alert: st.error & 0x80 != 0,
                });
            }
            if st.params.len() != usize::from(count) {
                return Err(BusError::Protocol {
                    id,
                    reason: format!("{} data bytes, expected {count}", st.params.len()),
                });
            }
            on_data(idx, st.params);
            got[usize::from(id)] = true;
            received += 1;
        }
        Ok(())
    }

    /// Deadline for a sync read expecting `reply_bytes` data bytes from each
    /// of `n` servos: the configured cycle deadline, stretched by the wire
    /// time of the replies when they are long (health reads).
    fn deadline_for(&self, n: usize, reply_bytes: u16) -> Instant {
        let bits = u64::from(STATUS_OVERHEAD + u32::from(reply_bytes)) * 10 * n as u64;
        let wire = Duration::from_micros(bits * 1_000_000 / u64::from(self.cfg.baud));
        let base = self.cfg.cycle_deadline();
        Instant::now() + if wire * 2 > base { base + wire } else { base }
    }

    /// Book-keeping for the failure budget.
    pub(super) fn account<T>(&mut self, r: Result<T, BusError>) -> Result<T, BusError> {
        self.stats.transactions += 1;
        match r {
            Ok(v) => {
                self.stats.consecutive_failures = 0;
                Ok(v)
            }
            Err(e) => {
                self.resync = true;
                self.stats.consecutive_failures += 1;
                self.stats.total_failures += 1;
                let n = self.stats.consecutive_failures;
                if n > self.cfg.failure_budget
                    && !matches!(e, BusError::FailureBudgetExhausted { .. })
                {
                    Err(BusError::FailureBudgetExhausted {
                        consecutive: n,
                        last: Box::new(e),
                    })
                } else {
                    Err(e)
                }
            }
        }
    }
}

impl JointBus for DynamixelBus {
    fn read_state(&mut self) -> Result<JointState, BusError> {
        let t0 = Instant::now();
        let deadline = t0 + self.cfg.cycle_deadline();
        let ids = self.cfg.joint_ids;
        let calib = self.calib;
        let mut st = JointState::default();
        let r = self.sync_read_deadline(&ids, ct::PRESENT_VELOCITY, 8, deadline, false, |i, p| {
            let vel = i32::from_le_bytes([p[0], p[1], p[2], p[3]]);
            let pos = i32::from_le_bytes([p[4], p[5], p[6], p[7]]);
            st.qdot[i] = calib[i].joint_rate(vel);
            st.q[i] = calib[i].joint_angle(pos);
        });
        self.stats.last_read = t0.elapsed();
        self.account(r).map(|()| st)
    }

    /// Non-finite input is refused: the joints are sent zero instead (the
    /// safe reading of a corrupt command) and [`BusError::InvalidGoal`]
    /// names the joint's servo.
    fn write_velocities(&mut self, qdot: &JointVec) -> Result<(), BusError> {
        match self.goals_for(qdot) {
            Ok(goals) => self.sync_write_goals(&goals),
            Err(e) => {
                self.sync_write_goals(&[0; N_JOINTS])?;
                Err(e)
            }
        }
    }

    /// The zero is always read back (whatever `verify_goals` says): a stop
    /// that did not land must be an error, not a belief.
    fn stop(&mut self) -> Result<(), BusError> {
        self.sync_write_goals(&[0; N_JOINTS])?;
        if !self.cfg.verify_goals {
            let deadline = Instant::now() + self.cfg.cycle_deadline();
            let r = self.verify_goals(&[0; N_JOINTS], deadline);
            self.account(r)?;
        }
        if self.cfg.torque_off_on_stop {
            for id in self.cfg.joint_ids {
                self.begin_transaction();
                let r = self
                    .bus
                    .write_u8(id, ct::TORQUE_ENABLE, 0)
                    .map(drop)
                    .map_err(|e| transfer_to_bus_error(id, e));
                self.account(r)?;
            }
        }
        Ok(())
    }

    fn health(&mut self) -> Result<[ServoHealth; N_JOINTS], BusError> {
        let ids = self.cfg.joint_ids;
        let deadline = self.deadline_for(ids.len(), HEALTH_LEN);
        let mut out = [ServoHealth::default(); N_JOINTS];
        let at = |p: &[u8], addr: u16| p[usize::from(addr - HEALTH_START)];
        let r = self.sync_read_deadline(&ids, HEALTH_START, HEALTH_LEN, deadline, true, |i, p| {
            let v = u16::from_le_bytes([
                at(p, ct::PRESENT_INPUT_VOLTAGE),
                at(p, ct::PRESENT_INPUT_VOLTAGE + 1),
            ]);
            out[i] = ServoHealth {
                id: ids[i],
                hardware_error: at(p, ct::HARDWARE_ERROR_STATUS),
                bus_watchdog: at(p, ct::BUS_WATCHDOG) as i8,
                torque_enabled: at(p, ct::TORQUE_ENABLE) != 0,
                voltage: f64::from(v) * units::VOLTAGE_UNIT_V,
                temperature: f64::from(at(p, ct::PRESENT_TEMPERATURE)),
            };
        });
        self.account(r.map(|()| out))
    }

    /// Part 0: Torque Enable (64) … Hardware Error Status (70), 7 bytes;
    /// part 1: Bus Watchdog (98), 1 byte. About 0.9 and 0.7 ms on the wire
    /// for four servos, against 4 ms for the whole block.
    fn health_part(
        &mut self,
        part: usize,
        out: &mut [ServoHealth; N_JOINTS],
    ) -> Result<(), BusError> {
        let ids = self.cfg.joint_ids;
        for (h, &id) in out.iter_mut().zip(ids.iter()) {
            h.id = id;
        }
        let r = match part {
            0 => {
                let len = ct::HARDWARE_ERROR_STATUS - ct::TORQUE_ENABLE + 1;
                let deadline = self.deadline_for(ids.len(), len);
                self.sync_read_deadline(&ids, ct::TORQUE_ENABLE, len, deadline, true, |i, p| {
                    out[i].torque_enabled = p[0] != 0;
                    out[i].hardware_error =
                        p[usize::from(ct::HARDWARE_ERROR_STATUS - ct::TORQUE_ENABLE)];
                })
            }
            1 => {
                let deadline = self.deadline_for(ids.len(), 1);
                self.sync_read_deadline(&ids, ct::BUS_WATCHDOG, 1, deadline, true, |i, p| {
                    out[i].bus_watchdog = p[0] as i8;
                })
            }
            _ => Ok(()),
        };
        self.account(r)
    }

    fn recover(&mut self) -> Result<(), StartupError> {
        self.start_up()
    }

    fn arm_watchdog(&mut self) -> Result<(), StartupError> {
        self.arm_joint_watchdogs()
    }
}
