//! Typed configuration of `ibvsd`: one TOML file, parsed strictly and
//! validated before anything touches hardware.
//!
//! Every section and key has a default (the paper's simulated setup, with
//! the real robot's bus settings), so an empty file is a valid config; every
//! struct denies unknown keys, so a typo is an error rather than a silently
//! ignored setting. After parsing, [`Config::validate`] checks ranges and
//! cross-section consistency (no NaN anywhere, four in-image corners, joint
//! limits, Dynamixel ids and bauds, watchdog units ...). Failures are a
//! [`ConfigError`] naming the file, the key path and the reason.
//!
//! Pixel quantities (`ibvs.desired`, `ibvs.convergence_px`,
//! `safety.max_corner_jump_px`) are at the intrinsics' calibration
//! resolution, `camera.intrinsics.width × height`.

mod camera;
mod check;
mod convert;
mod detector;
mod error;
mod hazards;
mod ibvs;
mod robot;
mod runtime;
mod servo;
mod servo_convert;
mod sim;
mod target;

use std::path::Path;

use serde::{Deserialize, Serialize};

pub use camera::{CameraConfig, CameraSource, Crop, Intrinsics, PixelFormat};
pub use convert::{ConvertError, to_isometry};
pub use detector::{DetectorConfig, DetectorKind, QuadMethod};
pub use error::{ConfigError, Invalid, Location};
pub use ibvs::{AdaptiveGain, Depth, DesiredFeatures, Gain, IbvsConfig, Interaction, Law};
pub use robot::{CameraMount, DhRow, MAX_VELOCITY_LIMIT, RobotConfig, Rotation};
pub use runtime::{CtlConfig, LoopConfig, TelemetryConfig};
pub use servo::{DYNAMIXEL_BAUDS, MAX_SERVO_ID, SafetyConfig, ServoBackend, ServoConfig};
pub use sim::{SimConfig, SimTarget};
pub use target::TargetConfig;

/// The simulator config, embedded in the binary (`ibvsd run --sim`).
pub const EMBEDDED_SIM_TOML: &str = include_str!("../../config/sim.toml");

/// Origin name used in errors about [`EMBEDDED_SIM_TOML`].
pub const EMBEDDED_SIM_NAME: &str = "<embedded config/sim.toml>";

/// The whole daemon configuration.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// `[loop]`: control rate and scheduling.
    #[serde(rename = "loop")]
    pub control_loop: LoopConfig,
    /// `[camera]`: frame source and intrinsics.
    pub camera: CameraConfig,
    /// `[detector]`: keypoint detector.
    pub detector: DetectorConfig,
    /// `[ibvs]`: control law and goal.
    pub ibvs: IbvsConfig,
    /// `[robot]`: kinematics, limits, camera mount.
    pub robot: RobotConfig,
    /// `[safety]`: supervisor limits.
    pub safety: SafetyConfig,
    /// `[servo]`: Dynamixel bus.
    pub servo: ServoConfig,
    /// `[telemetry]`: State publisher.
    pub telemetry: TelemetryConfig,
    /// `[ctl]`: operator socket.
    pub ctl: CtlConfig,
    /// `[sim]`: simulated world.
    pub sim: SimConfig,
    /// `[target]`: the tea bag on the real robot's table (absent: a goal
    /// from `ibvs.desired.joints` is refused on the real robot).
    pub target: Option<TargetConfig>,
}

impl Config {
    /// Read, parse and validate the file at `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Config, ConfigError> {
        let path = path.as_ref();
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: file.clone(),
            source,
        })?;
        Config::from_str(&text, &file)
    }

    /// Parse and validate `text`; `origin` names it in errors (a path, or
    /// something like `<stdin>`).
    pub fn from_str(text: &str, origin: &str) -> Result<Config, ConfigError> {
        let de =
            toml::Deserializer::parse(text).map_err(|e| error::from_syntax(origin, text, &e))?;
        let config: Config =
            serde_path_to_error::deserialize(de).map_err(|e| error::from_serde(origin, text, e))?;
        config.check().map_err(|e| e.in_text(origin, text))?;
        Ok(config)
    }

    /// The embedded simulator config (config/sim.toml at build time).
    pub fn embedded_sim() -> Result<Config, ConfigError> {
        Config::from_str(EMBEDDED_SIM_TOML, EMBEDDED_SIM_NAME)
    }

    /// The resolved config as TOML, every default written out. Parsing it
    /// gives back an equal `Config`.
    pub fn to_toml_string(&self) -> Result<String, ConfigError> {
        toml::to_string(self).map_err(|e| ConfigError::Serialize {
            file: String::new(),
            message: e.to_string(),
        })
    }

    /// Optional keys that are unset (TOML has no null, so the resolved
    /// output cannot show them): for a comment in `check-config`.
    pub fn unset_optional_keys(&self) -> Vec<&'static str> {
        [
            (
                "loop.cpu_affinity",
                self.control_loop.cpu_affinity.is_none(),
            ),
            ("camera.replay_path", self.camera.replay_path.is_none()),
            (
                "camera.intrinsics.distortion",
                self.camera.intrinsics.distortion.is_none(),
            ),
            ("detector.model", self.detector.model.is_none()),
            ("target", self.target.is_none()),
            ("detector.ort_library", self.detector.ort_library.is_none()),
            ("ctl.group", self.ctl.group.is_none()),
            ("safety.workspace_box", self.safety.workspace_box.is_none()),
            (
                "safety.max_camera_speed_m_s",
                self.safety.max_camera_speed_m_s.is_none(),
            ),
            (
                "safety.max_camera_rate_rad_s",
                self.safety.max_camera_rate_rad_s.is_none(),
            ),
            (
                "safety.max_camera_accel_m_s2",
                self.safety.max_camera_accel_m_s2.is_none(),
            ),
            (
                "safety.max_camera_angular_accel_rad_s2",
                self.safety.max_camera_angular_accel_rad_s2.is_none(),
            ),
            ("sim.fault_plan", self.sim.fault_plan.is_none()),
        ]
        .into_iter()
        .filter_map(|(k, unset)| unset.then_some(k))
        .collect()
    }

    /// Check ranges and consistency; `origin` names the config in the error.
    /// [`Config::from_str`] already calls this; call it again after changing
    /// a config in code (e.g. from command-line overrides).
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        self.check().map_err(|e| e.in_file(origin))
    }

    fn check(&self) -> check::Check {
        let doc = toml::Value::try_from(self)
            .map_err(|e| Invalid::new("", format!("cannot inspect config: {e}")))?;
        check::all_finite(&doc)?;
        self.control_loop.validate()?;
        let period_s = 1.0 / self.control_loop.rate_hz;
        self.camera.validate()?;
        self.detector.validate(self.camera.source)?;
        self.robot.validate()?;
        let limits = &self.robot.joint_limits;
        let k = &self.camera.intrinsics;
        self.ibvs.validate([k.width, k.height], limits, period_s)?;
        self.safety.validate(self.robot.velocity_limit, limits)?;
        self.servo.validate(period_s)?;
        self.telemetry.validate()?;
        self.ctl.validate()?;
        self.sim.validate(limits)?;
        if let Some(t) = &self.target {
            t.validate()?;
        }
        hazards::validate(self)?;
        check::ensure(
            // With the truth detector and an external mock (`ibvs-sim
            // servos`), the true pose comes over `sim.arm_service` and the
            // frames are only time stamps: no in-process chain is needed.
            self.camera.source != CameraSource::Sim
                || self.servo.backend == ServoBackend::Sim
                || self.detector.kind == DetectorKind::Truth,
            "camera.source",
            || {
                "\"sim\" renders from the mock arm's true pose: it needs servo.backend = \"sim\" \
                 (or detector.kind = \"truth\" with an external mock on sim.arm_service)"
                    .into()
            },
        )
    }
}

#[cfg(test)]
mod tests;
