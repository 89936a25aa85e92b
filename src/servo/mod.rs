//! The servo bus seen by the control loop: read joint state, command joint
//! velocities, stop safely.
//!
//! Joint quantities at this interface are in the ROBOTIS convention of
//! DESIGN.md (radians, 0 at 2048 ticks, rad/s); sign/offset to DH angles is
//! the kinematics' business, ticks and units are the driver's.

pub mod control_table;
pub mod dry_run;
pub mod dynamixel;
pub mod status;
pub mod units;

pub use dry_run::DryRunBus;
pub use dynamixel::{BusStats, DynamixelBus, DynamixelConfig};

/// Number of arm joints (OpenMANIPULATOR-X: ids 11–14).
pub const N_JOINTS: usize = 4;

/// One value per joint.
pub type JointVec = [f64; N_JOINTS];

/// Measured state of the arm's joints.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointState {
    /// Joint angles, rad.
    pub q: JointVec,
    /// Joint velocities, rad/s.
    pub qdot: JointVec,
}

/// Slow-changing health of one servo, read a few times a second.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ServoHealth {
    /// Dynamixel id.
    pub id: u8,
    /// Hardware Error Status (address 70) bits.
    pub hardware_error: u8,
    /// Bus Watchdog (address 98): 0 off, N × 20 ms armed, −1 tripped.
    pub bus_watchdog: i8,
    /// Torque Enable (address 64).
    pub torque_enabled: bool,
    /// Present Input Voltage, V.
    pub voltage: f64,
    /// Present Temperature, °C.
    pub temperature: f64,
}

/// A driver configuration value is invalid (nothing was sent).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("servo config '{field}': {reason}")]
pub struct ConfigError {
    /// Config field.
    pub field: &'static str,
    /// What is wrong with its value.
    pub reason: String,
}

/// A step of the start-up sequence failed for one servo.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("servo {id}: start-up step '{step}' failed: {reason}")]
pub struct StartupError {
    /// Dynamixel id.
    pub id: u8,
    /// Which step (ping, model check, torque off, …): one of
    /// [`dynamixel::step`].
    pub step: &'static str,
    /// What went wrong.
    pub reason: String,
}

/// Why the servo chain could not be opened: a bad setting, a port that
/// would not open, or a servo that failed its start-up sequence.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// A driver setting is invalid; the port was not touched.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The serial port could not be opened or configured.
    #[error("servo bus {port}: cannot open: {reason}")]
    Port {
        /// Port path.
        port: String,
        /// What went wrong.
        reason: String,
    },
    /// A servo failed the start-up sequence.
    #[error(transparent)]
    Startup(#[from] StartupError),
}

impl OpenError {
    /// The servo to blame, where one is known.
    pub fn servo_id(&self) -> Option<u8> {
        match self {
            Self::Startup(e) => Some(e.id),
            Self::Config(_) | Self::Port { .. } => None,
        }
    }
}

/// Why a gripper move failed.
#[derive(Debug, thiserror::Error)]
pub enum GripperError {
    /// The config names no gripper servo.
    #[error("servo config 'gripper_id': no gripper configured")]
    NotConfigured,
    /// The write failed.
    #[error(transparent)]
    Bus(#[from] BusError),
}

/// Why a transaction of the running bus failed (a cycle's read or write,
/// a health read, a stop). Every variant names the servo where one is to
/// blame, so an operator can find the cable.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// A servo did not answer before the cycle's deadline.
    #[error("servo {id}: no reply before the cycle deadline")]
    Timeout {
        /// Dynamixel id.
        id: u8,
    },
    /// A reply was malformed (CRC, length, wrong id).
    #[error("servo {id}: bad reply: {reason}")]
    Protocol {
        /// Dynamixel id.
        id: u8,
        /// What was wrong.
        reason: String,
    },
    /// The servo reported an error in its status packet.
    #[error("servo {id}: status error {code:#04x}{}", if *.hardware_alert { " (hardware alert)" } else { "" })]
    Status {
        /// Dynamixel id.
        id: u8,
        /// Error field of the status packet.
        code: u8,
        /// Alert bit: a hardware error is latched.
        hardware_alert: bool,
    },
    /// Any other I/O failure.
    #[error("servo bus: {0}")]
    Io(#[from] std::io::Error),
    /// A commanded joint velocity was not a finite number.
    #[error("servo {id}: goal velocity {value} is not finite")]
    InvalidGoal {
        /// Dynamixel id of the joint.
        id: u8,
        /// The value given, rad/s.
        value: f64,
    },
    /// A goal read back after a sync write is not the one sent: the servo
    /// refused it (a sync write gets no status to say so).
    #[error("servo {id}: goal velocity {sent} not applied (reads back {read_back})")]
    GoalRefused {
        /// Dynamixel id.
        id: u8,
        /// Register value sent.
        sent: i32,
        /// Register value read back.
        read_back: i32,
    },
    /// More consecutive failures than the configured budget: the bus is
    /// not glitching, it is down (supervisor: fault mode).
    #[error("servo bus: {consecutive} failed transactions in a row; last: {last}")]
    FailureBudgetExhausted {
        /// Failures in a row.
        consecutive: u32,
        /// The latest failure.
        last: Box<BusError>,
    },
}

impl BusError {
    /// The servo to blame, where one is known.
    pub fn servo_id(&self) -> Option<u8> {
        match self {
            Self::Timeout { id }
            | Self::Protocol { id, .. }
            | Self::Status { id, .. }
            | Self::InvalidGoal { id, .. }
            | Self::GoalRefused { id, .. } => Some(*id),
            Self::FailureBudgetExhausted { last, .. } => last.servo_id(),
            Self::Io(_) => None,
        }
    }

    /// A hardware alert anywhere in the error (also inside an exhausted
    /// budget): a servo has latched a hardware error.
    pub fn is_hardware_alert(&self) -> bool {
        match self {
            Self::Status { hardware_alert, .. } => *hardware_alert,
            Self::FailureBudgetExhausted { last, .. } => last.is_hardware_alert(),
            _ => false,
        }
    }
}

/// The arm's servo chain.
pub trait JointBus: Send {
    /// Read joint positions and velocities (one sync read).
    fn read_state(&mut self) -> Result<JointState, BusError>;

    /// Command joint velocities, rad/s (one sync write). The implementation
    /// clamps to the servos' velocity limit; the caller has already applied
    /// the safety rules.
    fn write_velocities(&mut self, qdot: &JointVec) -> Result<(), BusError>;

    /// Zero velocity on every joint; torque stays on unless configured
    /// otherwise (the arm holds its pose and the camera).
    fn stop(&mut self) -> Result<(), BusError>;

    /// Health of every joint servo.
    fn health(&mut self) -> Result<[ServoHealth; N_JOINTS], BusError>;

    /// One piece (`part` in `0..HEALTH_PARTS`) of the control loop's
    /// periodic health read, filling its fields of `out`. The whole health
    /// block is ~4 ms on the wire at 1 Mbps, which would make that cycle
    /// overrun a 5 ms period; the loop reads the fields it acts on (torque,
    /// hardware error, bus watchdog) in small pieces on consecutive cycles
    /// instead. Voltage and temperature are not part of it. Default: the
    /// whole [`JointBus::health`] at part 0.
    fn health_part(
        &mut self,
        part: usize,
        out: &mut [ServoHealth; N_JOINTS],
    ) -> Result<(), BusError> {
        if part == 0 {
            *out = self.health()?;
        }
        Ok(())
    }

    /// Bring the chain back after a fault (operator `start`): re-run the
    /// start-up sequence, which clears a tripped bus watchdog and fails on
    /// a latched hardware error. Default: nothing to do.
    fn recover(&mut self) -> Result<(), StartupError> {
        Ok(())
    }

    /// Right before the first cycle: (re-)arm the servos' bus watchdog,
    /// whose period may have run out while the daemon was still being
    /// built. Default: nothing to do.
    fn arm_watchdog(&mut self) -> Result<(), StartupError> {
        Ok(())
    }
}

/// Pieces of the periodic health read ([`JointBus::health_part`]).
pub const HEALTH_PARTS: usize = 2;
