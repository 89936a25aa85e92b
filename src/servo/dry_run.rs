//! The servo bus of a dry run (`ibvsd run --dry-run`): it reads, it never
//! writes.

use super::control_table as ct;
use super::dynamixel::step;
use super::units;
use super::{
    BusError, DynamixelConfig, JointBus, JointState, JointVec, N_JOINTS, OpenError, ServoHealth,
    StartupError,
};

/// `ibvsd run --dry-run`: a [`JointBus`] that reads the servos but
/// never writes to them. Everything else runs (vision, the law, safety,
/// telemetry, operator commands) and the commanded rates are published as
/// usual, so a first run on a real arm shows what the daemon *would* do.
///
/// Nothing at all is written: no start-up sequence (torque, operating
/// mode, watchdog stay as they are), no goal velocity, no stop. Reads are
/// one sync read per cycle (Present Velocity + Present Position) through
/// `dynamixel2`'s `sync_read_cb`, which waits its own ~34 ms for a missing
/// reply: fine for a dry run, which commands nothing.
pub struct DryRunBus {
    bus: dynamixel2::Bus<Vec<u8>, Vec<u8>>,
    ids: [u8; N_JOINTS],
    calib: [units::JointCalibration; N_JOINTS],
    suppressed: u64,
}

impl std::fmt::Debug for DryRunBus {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DryRunBus")
            .field("ids", &self.ids)
            .field("suppressed", &self.suppressed)
            .finish_non_exhaustive()
    }
}

impl DryRunBus {
    /// Open the port of `cfg` and ping every joint (model check); writes
    /// nothing.
    pub fn open(cfg: &DynamixelConfig) -> Result<Self, OpenError> {
        cfg.validate()?;
        let mut bus = dynamixel2::Bus::open(&cfg.port, cfg.baud).map_err(|e| OpenError::Port {
            port: cfg.port.display().to_string(),
            reason: e.to_string(),
        })?;
        for &id in &cfg.joint_ids {
            let mut last = String::new();
            let mut ok = None;
            for _ in 0..3 {
                match bus.ping(id) {
                    Ok(p) => {
                        ok = Some(p.data.model);
                        break;
                    }
                    Err(e) => last = e.to_string(),
                }
            }
            match ok {
                None => {
                    return Err(StartupError {
                        id,
                        step: step::PING,
                        reason: last,
                    }
                    .into());
                }
                Some(m) if m != ct::MODEL_XM430_W350 => {
                    return Err(StartupError {
                        id,
                        step: step::MODEL,
                        reason: format!("model number {m} (expected {})", ct::MODEL_XM430_W350),
                    }
                    .into());
                }
                Some(_) => {}
            }
        }
        Ok(Self {
            bus,
            ids: cfg.joint_ids,
            calib: cfg.calibration(),
            suppressed: 0,
        })
    }

    /// Velocity commands dropped so far.
    pub fn suppressed(&self) -> u64 {
        self.suppressed
    }
}

impl JointBus for DryRunBus {
    fn read_state(&mut self) -> Result<JointState, BusError> {
        let mut st = JointState::default();
        let mut first_err = None;
        let ids = self.ids;
        let calib = self.calib;
        let mut k = 0;
        self.bus
            .sync_read_cb(&ids, ct::PRESENT_VELOCITY, 8, |r| {
                let i = k;
                k += 1;
                match r {
                    Ok(resp) if resp.data.len() == 8 => {
                        let p = resp.data;
                        let vel = i32::from_le_bytes([p[0], p[1], p[2], p[3]]);
                        let pos = i32::from_le_bytes([p[4], p[5], p[6], p[7]]);
                        st.qdot[i] = calib[i].joint_rate(vel);
                        st.q[i] = calib[i].joint_angle(pos);
                    }
                    Ok(_) => {
                        first_err.get_or_insert(BusError::Protocol {
                            id: ids[i],
                            reason: "short reply".into(),
                        });
                    }
                    Err(e) => {
                        first_err.get_or_insert(BusError::Protocol {
                            id: ids[i],
                            reason: e.to_string(),
                        });
                    }
                }
            })
            .map_err(|e| BusError::Io(std::io::Error::other(e.to_string())))?;
        first_err.map_or(Ok(st), Err)
    }

    fn write_velocities(&mut self, _qdot: &JointVec) -> Result<(), BusError> {
        self.suppressed += 1;
        Ok(())
    }

    fn stop(&mut self) -> Result<(), BusError> {
        Ok(())
    }

    fn health(&mut self) -> Result<[ServoHealth; N_JOINTS], BusError> {
        let mut out = [ServoHealth::default(); N_JOINTS];
        for (i, &id) in self.ids.iter().enumerate() {
            let err = |e: dynamixel2::TransferError| BusError::Protocol {
                id,
                reason: e.to_string(),
            };
            out[i] = ServoHealth {
                id,
                hardware_error: self
                    .bus
                    .read_u8(id, ct::HARDWARE_ERROR_STATUS)
                    .map_err(err)?
                    .data,
                bus_watchdog: self.bus.read_u8(id, ct::BUS_WATCHDOG).map_err(err)?.data as i8,
                torque_enabled: self.bus.read_u8(id, ct::TORQUE_ENABLE).map_err(err)?.data != 0,
                voltage: f64::from(
                    self.bus
                        .read_u16(id, ct::PRESENT_INPUT_VOLTAGE)
                        .map_err(err)?
                        .data,
                ) * units::VOLTAGE_UNIT_V,
                temperature: f64::from(
                    self.bus
                        .read_u8(id, ct::PRESENT_TEMPERATURE)
                        .map_err(err)?
                        .data,
                ),
            };
        }
        Ok(out)
    }
}
