//! From a validated [`Config`] to the runtime objects of the kinematics and
//! IBVS modules.
//!
//! The config types mirror the TOML file (what an operator writes); the
//! kinematics and IBVS types are what the control loop computes with. This
//! is the one place that translates between them, so a unit or convention
//! (pixel resolution, joint speed limits, depth policy) is decided once.

use nalgebra::{Matrix3, Vector3};

use super::{Config, Depth, DesiredFeatures, Gain, Interaction, Law, SimTarget};
use crate::experiment::{ExperimentConfig, Target};
use crate::ibvs::{
    self, ControllerConfig, Damping, DepthPolicy, FeatureSpace, InteractionVariant, Plane,
};
use crate::kinematics::{self, Arm, CameraMount, Chain, DhRow, JointLimits, OMX_JOINTS, Pose};
use ibvs_sim::render::{Ranges, SceneParams};

/// A config value the kinematics or IBVS modules refused (validation should
/// have caught it; this names the section so the message stays useful).
#[derive(Debug, thiserror::Error)]
pub enum ConvertError {
    /// The `[robot]` section does not make a valid arm.
    #[error("[robot]: {0}")]
    Robot(#[from] kinematics::KinematicsError),
    /// The `[camera]` or `[ibvs]` section does not make a valid controller.
    #[error("[camera]/[ibvs]: {0}")]
    Ibvs(#[from] ibvs::IbvsError),
}

impl Config {
    /// The arm: DH chain with joint signs, and the camera mount.
    pub fn arm(&self) -> Result<Arm<OMX_JOINTS>, ConvertError> {
        let r = &self.robot;
        let rows = r.dh.map(|row| DhRow {
            a: row.a,
            alpha: row.alpha,
            d: row.d,
            theta_offset: row.theta_offset,
        });
        let chain = Chain::new(rows, r.joint_signs)?;
        let m = r.camera_mount.rotation.matrix();
        let rotation = Matrix3::from_fn(|i, j| m[i][j]);
        let t = r.camera_mount.translation;
        let mount = CameraMount::new(rotation, Vector3::new(t[0], t[1], t[2]))?;
        Ok(Arm { chain, mount })
    }

    /// Position limits and the per-joint speed limit the controller
    /// saturates to: the lower of the hardware limit (`robot.velocity_limit`)
    /// and the safety limit (`safety.max_joint_speed`).
    pub fn joint_limits(&self) -> Result<JointLimits<OMX_JOINTS>, ConvertError> {
        let lim = &self.robot.joint_limits;
        let speed = std::array::from_fn(|i| {
            self.robot
                .velocity_limit
                .min(self.safety.max_joint_speed[i])
        });
        Ok(JointLimits::new(
            lim.map(|l| l[0]),
            lim.map(|l| l[1]),
            speed,
        )?)
    }

    /// Intrinsics at the resolution the camera delivers to the detector
    /// (after any crop): the control loop works in those pixels.
    pub fn detector_intrinsics(&self) -> Result<ibvs::Intrinsics, ConvertError> {
        let [w, h] = self.camera.image_size();
        let k = self.camera.intrinsics.scaled_to(w, h);
        ibvs::Intrinsics::new(k.fx, k.fy, k.u0, k.v0, w, h)
            .map_err(|e| ibvs::IbvsError::from(e).into())
    }

    /// Pixel scale from the intrinsics' resolution (where every pixel number
    /// in the file lives) to the detector's resolution.
    pub fn pixel_scale(&self) -> [f64; 2] {
        let [w, h] = self.camera.image_size();
        let k = &self.camera.intrinsics;
        [
            f64::from(w) / f64::from(k.width),
            f64::from(h) / f64::from(k.height),
        ]
    }

    /// The controller settings of `[ibvs]` and `[safety]`.
    pub fn controller_config(&self) -> Result<ControllerConfig, ConvertError> {
        let i = &self.ibvs;
        let depth = match &i.depth {
            Depth::Constant { z } => DepthPolicy::Constant(*z),
            Depth::Desired => DepthPolicy::Desired,
            Depth::Plane { normal, offset } => DepthPolicy::Plane(Plane::new(
                Vector3::new(normal[0], normal[1], normal[2]),
                *offset,
            )?),
        };
        let gain = match i.gain {
            Gain::Constant(l) => ibvs::Gain::Constant(l),
            Gain::Adaptive(a) => ibvs::Gain::Adaptive {
                lambda_0: a.lambda_0,
                lambda_inf: a.lambda_inf,
                slope_0: a.slope_0,
            },
        };
        Ok(ControllerConfig {
            law: match i.law {
                Law::Task => ibvs::Law::Task,
                Law::Paper => ibvs::Law::Paper,
            },
            variant: match i.interaction {
                Interaction::Current => InteractionVariant::Current,
                Interaction::Desired => InteractionVariant::Desired,
                Interaction::Mean => InteractionVariant::Mean,
            },
            features: FeatureSpace::Pixel,
            depth,
            gain,
            damping: Damping {
                max_condition: i.pinv_max_condition,
            },
            limit_margin: self.safety.joint_limit_margin_rad,
            max_joint_speed: None,
        })
    }

    /// The paper's experiment as this config describes it: arm, limits,
    /// detector-resolution intrinsics, the sim scene's tea bag, q* from
    /// `ibvs.desired.joints` (or the paper's q* when corners are given), q0
    /// from `sim.q0`, λ at zero error, the loop period.
    pub fn experiment(&self, iterations: usize) -> Result<ExperimentConfig, ConvertError> {
        let controller = self.controller_config()?;
        let q_star = match self.ibvs.desired {
            DesiredFeatures::Joints(q) => q,
            DesiredFeatures::Corners(_) => ExperimentConfig::default().q_star,
        };
        Ok(ExperimentConfig {
            arm: self.arm()?,
            limits: self.joint_limits()?,
            intrinsics: self.detector_intrinsics()?,
            target: Target {
                centre: self.sim.tea_bag_centre,
                length_x: self.sim.tea_bag_size[0],
                width_y: self.sim.tea_bag_size[1],
            },
            q_star,
            q0: self.sim.q0,
            lambda: self.ibvs.gain.value(0.0),
            dt: self.control_loop.period().as_secs_f64(),
            iterations,
            law: controller.law,
            variant: controller.variant,
        })
    }
}

impl Config {
    /// The simulated scene: the default (paper) scene, or the scene drawn
    /// from `seed` (textures, lighting, distractors, …), with the tea bag
    /// where `[sim]` puts it so the arm's configured poses look at it, or
    /// (`sim.target = "apriltags"`) the four tags centred there instead.
    pub fn sim_scene(&self, seed: Option<u64>) -> SceneParams {
        let mut scene = match seed {
            Some(seed) => SceneParams::random(seed, &Ranges::default()),
            None => SceneParams::default_scene(),
        };
        if let Some(split) = self.sim.look {
            let ranges = ibvs_sim::render::LookRanges::default();
            scene.apply_look(self.sim.look_seed, split, &ranges);
        }
        if let Some(bag) = scene.bag_mut() {
            bag.center = [self.sim.tea_bag_centre[0], self.sim.tea_bag_centre[1]];
            bag.length = self.sim.tea_bag_size[0];
            bag.width = self.sim.tea_bag_size[1];
            bag.yaw = self.sim.tea_bag_yaw;
        }
        match self.sim.target {
            SimTarget::TeaBag => scene,
            // Centred and turned where the bag is (with_apriltags keeps them).
            SimTarget::Apriltags => scene.with_apriltags(self.sim.tag_spacing, self.sim.tag_size),
        }
    }
}

/// A kinematics pose (rotation matrix form) as the renderer's isometry.
pub fn to_isometry(pose: &Pose) -> nalgebra::Isometry3<f64> {
    let rotation = nalgebra::UnitQuaternion::from_rotation_matrix(&pose.rotation);
    nalgebra::Isometry3::from_parts(pose.translation, rotation)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_sim_config_is_the_papers_setup() {
        let c = Config::embedded_sim().expect("embedded config");
        let arm = c.arm().unwrap();
        let reference = Arm::<OMX_JOINTS>::open_manipulator_x();
        let q = [0.1, -0.2, 0.3, 0.4];
        let (a, b) = (arm.forward(&q), reference.forward(&q));
        assert!((a.camera.to_homogeneous() - b.camera.to_homogeneous()).norm() < 1e-12);
        let k = c.detector_intrinsics().unwrap();
        assert_eq!(k, ibvs::Intrinsics::zed_mini_320x180());
        assert_eq!(c.pixel_scale(), [0.25, 0.25]);
        let e = c.experiment(1500).unwrap();
        assert_eq!(e.q_star, [0.0, 0.0, -0.4, 1.6]);
        assert!((e.dt - 0.005).abs() < 1e-15);
        assert_eq!(e.lambda, 1.0);
    }

    #[test]
    fn renderer_sees_the_corners_the_controller_projects() {
        let c = Config::embedded_sim().unwrap();
        let q = [0.0, 0.0, -0.4, 1.6];
        let pose = c.arm().unwrap().camera_pose(&q);
        let r = ibvs_sim::render::Renderer::new(
            c.detector_intrinsics().unwrap(),
            ibvs_sim::render::Distortion::default(),
        )
        .unwrap();
        let scene = ibvs_sim::render::Scene::new(&c.sim_scene(None)).unwrap();
        let gt = r.ground_truth(&scene, &to_isometry(&pose));
        let exp = c.experiment(1).unwrap();
        let (s, _) = crate::experiment::observe(&exp.intrinsics, &pose, &exp.target).unwrap();
        for (i, a) in gt.corners.iter().enumerate() {
            let b = [s[2 * i], s[2 * i + 1]];
            assert!(
                (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9,
                "{a:?} vs {b:?}"
            );
        }
    }

    #[test]
    fn speed_limit_is_the_lower_of_hardware_and_safety() {
        let mut c = Config::embedded_sim().unwrap();
        c.robot.velocity_limit = 2.0;
        c.safety.max_joint_speed = [3.0, 1.0, 2.5, 0.5];
        assert_eq!(c.joint_limits().unwrap().max_speed(), &[2.0, 1.0, 2.0, 0.5]);
    }
}
