//! `ibvsd render`: one simulated camera frame at given joint angles, and its
//! ground truth (corners in the contract order, depths, visibility).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use ibvs_sim::render::{Distortion, FrameOptions, RENDERER_VERSION, Renderer, Scene};
use ibvsd::config::{Config, to_isometry};

use crate::{Failure, Outcome};

#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Config file (camera, robot, scene); default: the embedded sim config.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Joint angles q1,q2,q3,q4 in rad (ROBOTIS convention); default: `sim.q0`.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    joints: Option<Vec<f64>>,
    /// Scene seed (table, lighting, distractors); default: the plain paper scene.
    #[arg(long)]
    seed: Option<u64>,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Ground-truth JSON output.
    #[arg(long)]
    labels: Option<PathBuf>,
}

impl RenderArgs {
    pub fn run(self) -> Outcome {
        let config = match &self.config {
            Some(p) => Config::load(p)?,
            None => Config::embedded_sim()?,
        };
        let q: [f64; 4] = match &self.joints {
            Some(v) => v.as_slice().try_into().map_err(|_| {
                Failure::Runtime(anyhow::anyhow!(
                    "--joints: expected 4 comma-separated angles, got {}",
                    v.len()
                ))
            })?,
            None => config.sim.q0,
        };
        if q.iter().any(|x| !x.is_finite()) {
            return Err(Failure::Runtime(anyhow::anyhow!(
                "--joints: every angle must be finite, got {q:?}"
            )));
        }
        let runtime = |e: ibvsd::config::ConvertError| Failure::Runtime(e.into());
        let arm = config.arm().map_err(runtime)?;
        config
            .joint_limits()
            .map_err(runtime)?
            .check(&q)
            .map_err(|e| Failure::Runtime(anyhow::anyhow!("--joints: {e}")))?;
        let k = config.detector_intrinsics().map_err(runtime)?;
        let pose = to_isometry(&arm.camera_pose(&q));
        let render_err = |e: ibvs_sim::render::RenderError| Failure::Runtime(e.into());
        let mut renderer = Renderer::new(k, Distortion::default()).map_err(render_err)?;
        let scene = Scene::new(&config.sim_scene(self.seed)).map_err(render_err)?;
        let mut rgb = vec![0u8; 3 * k.width as usize * k.height as usize];
        let gt = renderer
            .render(&scene, &pose, &FrameOptions::default(), &mut rgb)
            .map_err(render_err)?;
        image::save_buffer(&self.out, &rgb, k.width, k.height, image::ColorType::Rgb8)
            .with_context(|| format!("{}: cannot write", self.out.display()))?;
        let labels = serde_json::json!({
            "image": self.out,
            "renderer_version": RENDERER_VERSION,
            "seed": self.seed,
            "joints": q,
            "width": k.width,
            "height": k.height,
            "corner_order": "TL,TR,BR,BL",
            "corners": gt.corners,
            "relative": gt.relative(k.width, k.height),
            "depth": gt.depth,
            "in_image": gt.in_image,
            "visible": gt.visible,
        });
        match &self.labels {
            Some(path) => std::fs::write(path, format!("{labels:#}\n"))
                .with_context(|| format!("{}: cannot write", path.display()))?,
            None => println!("{labels}"),
        }
        Ok(())
    }
}
