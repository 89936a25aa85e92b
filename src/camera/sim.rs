//! The simulator's camera: renders the table and tea bag from the arm's
//! true pose (`ibvs_sim::render`), stamped on the shared clock.
//!
//! The pose comes from a provider closure — in `ibvsd run --sim` it runs
//! forward kinematics on the mock servos' true joint angles plus the camera
//! mount — so this module does not depend on the robot model. On a real
//! clock `grab` waits for the next frame time (fixed frame rate, frames
//! skipped rather than bunched when late); on a stepped clock it renders at
//! once at the current simulated time (the lockstep loop owns time).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use ibvs_sim::render::{
    Distortion, FrameOptions, GroundTruth, Intrinsics, Motion, Renderer, Scene, SceneParams,
};
use nalgebra::Isometry3;

use super::{Camera, CameraError, Frame};
use crate::clock::Clock;

/// Camera pose in the world (base) frame, camera z forward, x right, y
/// down; `None` when it cannot be computed (e.g. servos not read yet).
pub type PoseProvider = Box<dyn FnMut() -> Option<Isometry3<f64>> + Send>;

/// Settings of the simulated camera.
#[derive(Debug, Clone, PartialEq)]
pub struct SimCameraConfig {
    /// Intrinsics and image size.
    pub intrinsics: Intrinsics,
    /// Lens distortion (zero: pinhole).
    pub distortion: Distortion,
    /// Frame rate (Hz).
    pub fps: f64,
    /// Exposure (s) for motion blur; 0 disables blur.
    pub exposure_s: f64,
    /// The scene.
    pub scene: SceneParams,
}

impl Default for SimCameraConfig {
    /// The paper's camera at the network's 320 × 180, 30 fps, 8 ms
    /// exposure, the default scene.
    fn default() -> Self {
        Self {
            intrinsics: Intrinsics::zed_mini_320x180(),
            distortion: Distortion::default(),
            fps: 30.0,
            exposure_s: 0.008,
            scene: SceneParams::default_scene(),
        }
    }
}

/// Ground truth of the latest frame, shared with a `truth` detector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameTruth {
    /// Frame sequence number.
    pub seq: u64,
    /// Exposure stamp.
    pub stamp: Duration,
    /// Corners etc.
    pub truth: GroundTruth,
}

/// Handle on the latest frame's ground truth.
pub type TruthHandle = Arc<Mutex<Option<FrameTruth>>>;

/// The simulated camera source.
pub struct SimCamera {
    name: String,
    renderer: Renderer,
    scene: Scene,
    pose: PoseProvider,
    clock: Arc<dyn Clock>,
    period: Duration,
    exposure_s: f64,
    next_frame: Option<Duration>,
    seq: u64,
    last_pose: Option<(Duration, Isometry3<f64>)>,
    truth: TruthHandle,
}

impl std::fmt::Debug for SimCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimCamera")
            .field("name", &self.name)
            .field("intrinsics", self.renderer.intrinsics())
            .field("period", &self.period)
            .field("seq", &self.seq)
            .finish_non_exhaustive()
    }
}

impl SimCamera {
    /// Build the renderer and the scene (textures: tens of ms).
    pub fn new(
        config: SimCameraConfig,
        pose: PoseProvider,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, CameraError> {
        let name = "sim".to_string();
        let open = |reason: String| CameraError::Open {
            source_name: "sim".into(),
            reason,
        };
        if !(config.fps.is_finite() && config.fps > 0.0 && config.fps <= 1000.0) {
            return Err(open(format!("fps = {} (must be in (0, 1000])", config.fps)));
        }
        if !(config.exposure_s.is_finite() && (0.0..=0.1).contains(&config.exposure_s)) {
            return Err(open(format!(
                "exposure_s = {} (must be in [0, 0.1])",
                config.exposure_s
            )));
        }
        let renderer =
            Renderer::new(config.intrinsics, config.distortion).map_err(|e| open(e.to_string()))?;
        let scene = Scene::new(&config.scene).map_err(|e| open(e.to_string()))?;
        Ok(Self {
            name,
            renderer,
            scene,
            pose,
            clock,
            period: Duration::from_secs_f64(1.0 / config.fps),
            exposure_s: config.exposure_s,
            next_frame: None,
            seq: 0,
            last_pose: None,
            truth: Arc::new(Mutex::new(None)),
        })
    }

    /// Ground truth of the latest frame (shared; a `truth` detector reads it).
    pub fn truth_handle(&self) -> TruthHandle {
        Arc::clone(&self.truth)
    }

    /// Ground truth of the latest frame.
    pub fn last_truth(&self) -> Option<FrameTruth> {
        *self.truth.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Replace the scene (e.g. move the bag between runs).
    pub fn set_scene(&mut self, scene: &SceneParams) -> Result<(), CameraError> {
        self.scene = Scene::new(scene).map_err(|e| CameraError::Open {
            source_name: self.name.clone(),
            reason: e.to_string(),
        })?;
        Ok(())
    }

    /// Camera twist (camera frame) from the previous frame's pose, for blur.
    fn motion(&self, stamp: Duration, pose: &Isometry3<f64>) -> Option<Motion> {
        let (t0, p0) = self.last_pose?;
        let dt = stamp.checked_sub(t0)?.as_secs_f64();
        if self.exposure_s <= 0.0 || !(1e-4..0.5).contains(&dt) {
            return None;
        }
        let d = p0.inverse() * pose;
        let v = d.translation.vector / dt;
        let w = d.rotation.scaled_axis() / dt;
        // Express in the current camera frame (rotate by the inverse of d).
        let (v, w) = (d.rotation.inverse() * v, d.rotation.inverse() * w);
        Some(Motion {
            twist: [v.x, v.y, v.z, w.x, w.y, w.z],
            exposure_s: self.exposure_s,
        })
    }
}

impl Camera for SimCamera {
    fn grab(&mut self, frame: &mut Frame) -> Result<(), CameraError> {
        if !self.clock.is_stepped() {
            let now = self.clock.now();
            let mut next = self.next_frame.unwrap_or(now);
            // Late: skip to the next frame time rather than bunch frames.
            while next + self.period <= now {
                next += self.period;
            }
            self.clock.sleep_until(next);
            self.next_frame = Some(next + self.period);
        }
        let stamp = self.clock.now();
        let pose = (self.pose)().ok_or_else(|| CameraError::BadFrame {
            source_name: self.name.clone(),
            reason: "no camera pose available (joint angles not known yet)".into(),
        })?;
        let k = *self.renderer.intrinsics();
        frame.reshape(k.width, k.height);
        let opts = FrameOptions {
            frame_index: self.seq,
            motion: self.motion(stamp, &pose),
        };
        let truth = self
            .renderer
            .render(&self.scene, &pose, &opts, &mut frame.rgb)
            .map_err(|e| CameraError::BadFrame {
                source_name: self.name.clone(),
                reason: e.to_string(),
            })?;
        frame.stamp = stamp;
        frame.seq = self.seq;
        *self.truth.lock().unwrap_or_else(|p| p.into_inner()) = Some(FrameTruth {
            seq: self.seq,
            stamp,
            truth,
        });
        self.last_pose = Some((stamp, pose));
        self.seq += 1;
        Ok(())
    }

    fn size(&self) -> [u32; 2] {
        let k = self.renderer.intrinsics();
        [k.width, k.height]
    }

    fn name(&self) -> &str {
        &self.name
    }
}
