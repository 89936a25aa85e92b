//! `ibvsd calibrate ...`: intrinsics from checkerboard images, the camera
//! mount by hand-eye calibration, the table plane, and simulated data sets
//! (known truth) for each.

use std::path::{Path, PathBuf};

use anyhow::{Context, anyhow};
use clap::{Args, Subcommand};
use ibvsd::calib::board::{BoardSpec, detect_corners, load_gray};
use ibvsd::calib::pose::{CameraParams, board_pose, hand_eye, table_plane};
use ibvsd::calib::write::{self, floats, inline, rotation_matrix};
use ibvsd::calib::{HandEyeMethod, calibrate_intrinsics, sim};
use ibvsd::config::Config;
use ibvsd::kinematics::Pose;
use serde_json::json;

use crate::Outcome;

#[derive(Debug, Args)]
pub struct CalibrateArgs {
    #[command(subcommand)]
    what: What,
}

#[derive(Debug, Subcommand)]
enum What {
    /// Camera intrinsics (fx, fy, u0, v0, k1 k2 p1 p2 k3) from a folder of
    /// checkerboard images (PNG/JPEG, one camera, one resolution).
    Intrinsics(IntrinsicsArgs),
    /// Camera mount (robot.camera_mount) from joint poses + images of a
    /// board that stayed put (AX = XB); also prints the table plane.
    HandEye(HandEyeArgs),
    /// Table plane from one image of a board lying on the table at known
    /// joint angles (solvePnP + forward kinematics).
    TablePlane(TablePlaneArgs),
    /// Read the arm's joint angles (read-only: nothing is written to the
    /// servos, so the arm can be posed by hand with torque off) and append
    /// them with an image name to a hand-eye recording (poses.json).
    RecordPose(RecordPoseArgs),
    /// Write simulated checkerboard views with known intrinsics and
    /// distortion (truth.json) for `calibrate intrinsics`.
    SimulateImages(SimulateImagesArgs),
    /// Write a simulated hand-eye recording (poses.json + images) of the
    /// arm viewing a board on the table, with the true mount in truth.json.
    SimulateHandEye(SimulateHandEyeArgs),
}

impl CalibrateArgs {
    pub fn run(self) -> Outcome {
        match self.what {
            What::Intrinsics(a) => a.run(),
            What::HandEye(a) => a.run(),
            What::TablePlane(a) => a.run(),
            What::RecordPose(a) => a.run(),
            What::SimulateImages(a) => a.run(),
            What::SimulateHandEye(a) => a.run(),
        }
    }
}

/// The pattern: `--board 9x6 --square 0.025`.
#[derive(Debug, Args, Clone)]
struct BoardArgs {
    /// Inner corners COLSxROWS (not squares), e.g. 9x6.
    #[arg(long, default_value = "9x6")]
    board: String,
    /// Side of one square, metres (measure the print).
    #[arg(long, default_value_t = 0.025)]
    square: f64,
}

impl BoardArgs {
    fn spec(&self) -> anyhow::Result<BoardSpec> {
        Ok(BoardSpec::parse(&self.board, self.square)?)
    }
}

/// Image size and detected corners of each file, detected on all cores.
type Detected = ((u32, u32), Option<Vec<[f64; 2]>>);

fn detect_all(files: &[PathBuf], board: &BoardSpec) -> anyhow::Result<Vec<Detected>> {
    // One per core, at most eight, as the tool has always run it.
    let threads = ibvsd::parallel::thread_count(0, files.len()).min(8);
    ibvsd::parallel::map_indexed(
        files.len(),
        threads,
        || Ok(()),
        |_, i| {
            let img = load_gray(&files[i])?;
            let c = detect_corners(&img, board)?;
            Ok(((img.width, img.height), c))
        },
    )
}

/// Images of a folder, sorted by name.
fn list_images(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut out: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("--images {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|e| e.to_str())
                .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        })
        .collect();
    out.sort();
    if out.is_empty() {
        return Err(anyhow!("--images {}: no .png/.jpg images", dir.display()));
    }
    Ok(out)
}

fn save_gray(path: &Path, img: &ibvs_sim::render::BoardImage) -> anyhow::Result<()> {
    image::save_buffer(path, &img.gray, img.width, img.height, image::ColorType::L8)
        .with_context(|| format!("{}: cannot write", path.display()))
}

fn write_json(path: &Path, v: &serde_json::Value) -> anyhow::Result<()> {
    std::fs::write(path, format!("{v:#}\n"))
        .with_context(|| format!("{}: cannot write", path.display()))
}

fn rows(m: &nalgebra::Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]])
}

fn pose_json(p: &Pose) -> serde_json::Value {
    let t = p.translation.vector;
    json!({ "translation": [t.x, t.y, t.z], "rotation": rows(p.rotation.matrix()) })
}

/// Round for the config file (µm, 1e-9 rotation) so it stays readable.
fn round(x: f64, digits: i32) -> f64 {
    let s = 10f64.powi(digits);
    (x * s).round() / s
}

#[derive(Debug, Args)]
struct IntrinsicsArgs {
    /// Folder of checkerboard images.
    #[arg(long)]
    images: PathBuf,
    #[command(flatten)]
    board: BoardArgs,
    /// Write camera.intrinsics (fx, fy, u0, v0, width, height, distortion)
    /// into this config file (created if missing; other keys and comments
    /// are kept; refused if the result does not validate).
    #[arg(long, value_name = "FILE")]
    write_config: Option<PathBuf>,
    /// Print the result as one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

impl IntrinsicsArgs {
    fn run(self) -> Outcome {
        let board = self.board.spec()?;
        let files = list_images(&self.images)?;
        // Load and detect on every core: findChessboardCorners takes about
        // a second per 720p image.
        let detected = detect_all(&files, &board)?;
        let mut views = Vec::new();
        let mut used = Vec::new();
        let mut size: Option<(u32, u32)> = None;
        let mut skipped = Vec::new();
        for (f, (wh, corners)) in files.iter().zip(detected) {
            match size {
                None => size = Some(wh),
                Some(s) if s != wh => {
                    return Err(anyhow!(
                        "{}: {}×{} but the first image is {}×{}: one resolution per calibration",
                        f.display(),
                        wh.0,
                        wh.1,
                        s.0,
                        s.1
                    )
                    .into());
                }
                Some(_) => {}
            }
            match corners {
                Some(c) => {
                    views.push(c);
                    used.push(f.clone());
                }
                None => skipped.push(f.clone()),
            }
        }
        let (w, h) = size.unwrap_or((0, 0));
        let fit = calibrate_intrinsics(&views, &board, w, h)?;
        if self.json {
            let per: Vec<_> = used
                .iter()
                .zip(&fit.per_view_rms_px)
                .map(|(f, e)| json!({ "image": f, "rms_px": e }))
                .collect();
            println!(
                "{}",
                json!({ "fit": fit, "per_image": per, "skipped": skipped })
            );
        } else {
            println!(
                "board {}x{} inner corners, square {} m; {}×{} px",
                board.cols, board.rows, board.square, w, h
            );
            for (f, e) in used.iter().zip(&fit.per_view_rms_px) {
                println!("  {:<40} rms {e:.3} px", f.display().to_string());
            }
            for f in &skipped {
                println!(
                    "  {:<40} board not found (skipped)",
                    f.display().to_string()
                );
            }
            println!(
                "fx = {:.3}  fy = {:.3}  u0 = {:.3}  v0 = {:.3}  (±{:.2} {:.2} {:.2} {:.2} px)",
                fit.camera.fx,
                fit.camera.fy,
                fit.camera.u0,
                fit.camera.v0,
                fit.std_dev_px[0],
                fit.std_dev_px[1],
                fit.std_dev_px[2],
                fit.std_dev_px[3]
            );
            println!(
                "distortion k1 k2 p1 p2 k3 = {:?}",
                fit.distortion.map(|d| round(d, 6))
            );
            println!(
                "overall RMS reprojection error {:.3} px over {} views",
                fit.rms_px,
                views.len()
            );
        }
        if views.len() < 15 {
            eprintln!(
                "warning: {} views; 15–25 varied views (tilted, near the image corners) give a stable fit",
                views.len()
            );
        }
        if let Some(path) = &self.write_config {
            let d: Vec<f64> = fit.distortion.iter().map(|d| round(*d, 8)).collect();
            write::update_config_file(
                path,
                &[
                    ("camera.intrinsics.fx", round(fit.camera.fx, 4).into()),
                    ("camera.intrinsics.fy", round(fit.camera.fy, 4).into()),
                    ("camera.intrinsics.u0", round(fit.camera.u0, 4).into()),
                    ("camera.intrinsics.v0", round(fit.camera.v0, 4).into()),
                    ("camera.intrinsics.width", i64::from(w).into()),
                    ("camera.intrinsics.height", i64::from(h).into()),
                    ("camera.intrinsics.distortion", floats(&d)),
                ],
            )?;
            eprintln!("wrote camera.intrinsics to {}", path.display());
        }
        Ok(())
    }
}

#[derive(Debug, Args)]
struct SimulateImagesArgs {
    /// Output folder (created).
    #[arg(long)]
    out: PathBuf,
    /// Number of views.
    #[arg(long, default_value_t = 20)]
    count: usize,
    #[command(flatten)]
    board: BoardArgs,
    /// Seed of poses and noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

impl SimulateImagesArgs {
    fn run(self) -> Outcome {
        let board = self.board.spec()?;
        std::fs::create_dir_all(&self.out)
            .with_context(|| format!("--out {}", self.out.display()))?;
        let model = sim::sim_lens();
        let poses = sim::intrinsic_views(&board, &model, self.count, self.seed);
        let mut views = Vec::new();
        for (i, p) in poses.iter().enumerate() {
            let img = sim::render_view(&board, &model, p, self.seed.wrapping_mul(1000) + i as u64)?;
            let name = format!("view_{i:03}.png");
            save_gray(&self.out.join(&name), &img)?;
            views.push(json!({ "image": name, "corners": img.corners }));
        }
        let k = model.intrinsics;
        let d = model.distortion;
        write_json(
            &self.out.join("truth.json"),
            &json!({
                "fx": k.fx, "fy": k.fy, "u0": k.u0, "v0": k.v0,
                "width": k.width, "height": k.height,
                "distortion": [d.k1, d.k2, d.p1, d.p2, d.k3],
                "board": self.board.board, "square": board.square,
                "views": views,
            }),
        )?;
        println!(
            "wrote {} views and truth.json to {}",
            poses.len(),
            self.out.display()
        );
        Ok(())
    }
}

/// `poses.json`: the recording `calibrate hand-eye` reads.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct Recording {
    /// Pattern, e.g. "9x6".
    board: String,
    /// Square side, m.
    square: f64,
    /// One entry per pose.
    samples: Vec<RecordedPose>,
}

#[derive(Debug, serde::Serialize, serde::Deserialize)]
struct RecordedPose {
    /// Image file, relative to the recording's folder.
    image: PathBuf,
    /// Joint angles read from the servos, rad (ROBOTIS convention).
    joints: [f64; 4],
}

#[derive(Debug, Args)]
struct SimulateHandEyeArgs {
    /// Output folder (created): poses.json, pose_NNN.png, truth.json.
    #[arg(long)]
    out: PathBuf,
    /// Number of poses.
    #[arg(long, default_value_t = 15)]
    count: usize,
    #[command(flatten)]
    board: BoardArgs,
    /// Seed of poses and noise.
    #[arg(long, default_value_t = 7)]
    seed: u64,
}

impl SimulateHandEyeArgs {
    fn run(self) -> Outcome {
        let board = self.board.spec()?;
        std::fs::create_dir_all(&self.out)
            .with_context(|| format!("--out {}", self.out.display()))?;
        let model = sim::sim_lens();
        let mount = sim::true_mount();
        let mut arm = ibvsd::kinematics::Arm::open_manipulator_x();
        arm.mount =
            ibvsd::kinematics::CameraMount::new(*mount.rotation.matrix(), mount.translation.vector)
                .map_err(|e| anyhow!("true mount: {e}"))?;
        let base_from_board = sim::table_board(&board, [0.25, 0.0]);
        let samples = sim::hand_eye_samples(
            &arm,
            &base_from_board,
            &board,
            &model,
            self.count,
            self.seed,
        )?;
        let mut rec = Recording {
            board: self.board.board.clone(),
            square: board.square,
            samples: Vec::new(),
        };
        for (i, s) in samples.iter().enumerate() {
            let name = PathBuf::from(format!("pose_{i:03}.png"));
            save_gray(&self.out.join(&name), &s.image)?;
            rec.samples.push(RecordedPose {
                image: name,
                joints: s.q,
            });
        }
        write_json(
            &self.out.join("poses.json"),
            &serde_json::to_value(&rec).map_err(anyhow::Error::from)?,
        )?;
        let k = model.intrinsics;
        let d = model.distortion;
        write_json(
            &self.out.join("truth.json"),
            &json!({
                "camera_mount": pose_json(&mount),
                "base_from_board": pose_json(&base_from_board),
                "table_plane": { "normal": [0.0, 0.0, 1.0], "offset": 0.0 },
                "intrinsics": { "fx": k.fx, "fy": k.fy, "u0": k.u0, "v0": k.v0, "width": k.width, "height": k.height,
                                "distortion": [d.k1, d.k2, d.p1, d.p2, d.k3] },
            }),
        )?;
        println!(
            "wrote {} poses, poses.json and truth.json to {}",
            samples.len(),
            self.out.display()
        );
        Ok(())
    }
}

fn load_config(path: &Option<PathBuf>) -> Result<Config, crate::Failure> {
    Ok(match path {
        Some(p) => Config::load(p)?,
        None => Config::embedded_sim()?,
    })
}

#[derive(Debug, Args)]
struct HandEyeArgs {
    /// The recording: poses.json (board, square, samples[{image, joints}]).
    #[arg(long)]
    poses: PathBuf,
    /// Config with the calibrated camera.intrinsics (and the robot's DH
    /// table); default: the embedded sim config.
    #[arg(long)]
    config: Option<PathBuf>,
    /// tsai, park or daniilidis.
    #[arg(long, default_value = "park")]
    method: String,
    /// Thickness of the board (its face above the table), m, for the plane.
    #[arg(long, default_value_t = 0.0)]
    board_thickness: f64,
    /// Write robot.camera_mount (and the table plane to ibvs.depth's plane
    /// and safety.table_plane) into this config file.
    #[arg(long, value_name = "FILE")]
    write_config: Option<PathBuf>,
}

impl HandEyeArgs {
    fn run(self) -> Outcome {
        let config = load_config(&self.config)?;
        let method = HandEyeMethod::parse(&self.method)?;
        let text = std::fs::read_to_string(&self.poses)
            .with_context(|| format!("--poses {}", self.poses.display()))?;
        let rec: Recording = serde_json::from_str(&text)
            .with_context(|| format!("--poses {}", self.poses.display()))?;
        let board = BoardSpec::parse(&rec.board, rec.square)?;
        let dir = self.poses.parent().unwrap_or(Path::new("."));
        let arm = config.arm().map_err(|e| anyhow!("{e}"))?;
        let camera = CameraParams::from_config(&config.camera.intrinsics);
        let mut tools = Vec::new();
        let mut boards = Vec::new();
        println!("{:<24} {:>10}", "image", "PnP rms px");
        for s in &rec.samples {
            if s.joints.iter().any(|v| !v.is_finite()) {
                return Err(
                    anyhow!("{}: joints {:?} not finite", s.image.display(), s.joints).into(),
                );
            }
        }
        let files: Vec<PathBuf> = rec.samples.iter().map(|s| dir.join(&s.image)).collect();
        let detected = detect_all(&files, &board)?;
        for (s, (_, corners)) in rec.samples.iter().zip(detected) {
            let Some(c) = corners else {
                println!(
                    "{:<24} board not found (skipped)",
                    s.image.display().to_string()
                );
                continue;
            };
            let (p, rms) = board_pose(&c, &board, &camera)?;
            println!("{:<24} {rms:>10.3}", s.image.display().to_string());
            tools.push(arm.forward(&s.joints).tool);
            boards.push(p);
        }
        let fit = hand_eye(&tools, &boards, method)?;
        let (rt, ra) = fit.rms();
        let x = &fit.tool_from_cam;
        let t = x.translation.vector;
        println!("{} poses used, method {:?}", tools.len(), method);
        println!(
            "robot.camera_mount.translation = [{:.5}, {:.5}, {:.5}] m",
            t.x, t.y, t.z
        );
        println!(
            "robot.camera_mount.rotation.matrix = {:?}",
            rows(x.rotation.matrix()).map(|r| r.map(|v| round(v, 6)))
        );
        println!("consistency (board pose spread over the views): RMS {rt:.2} mm, {ra:.3} deg");
        let plane = table_plane(&fit.base_from_board, self.board_thickness);
        println!(
            "table plane: normal [{:.5}, {:.5}, {:.5}], offset {:.4} m (tilt {:.2} deg)",
            plane.normal[0], plane.normal[1], plane.normal[2], plane.offset, plane.tilt_deg
        );
        if let Some(path) = &self.write_config {
            let r = rows(x.rotation.matrix()).map(|r| r.map(|v| round(v, 9)));
            let n: Vec<f64> = plane.normal.iter().map(|v| round(*v, 6)).collect();
            write::update_config_file(
                path,
                &[
                    (
                        "robot.camera_mount.translation",
                        floats(&[round(t.x, 6), round(t.y, 6), round(t.z, 6)]),
                    ),
                    ("robot.camera_mount.rotation", rotation_matrix(&r)),
                    ("safety.table_normal", floats(&n)),
                    ("safety.table_offset_m", round(plane.offset, 6).into()),
                ],
            )?;
            eprintln!(
                "wrote robot.camera_mount, safety.table_normal/table_offset_m to {}",
                path.display()
            );
        }
        Ok(())
    }
}

#[derive(Debug, Args)]
struct TablePlaneArgs {
    /// Image of the board lying on the table.
    #[arg(long)]
    image: PathBuf,
    /// Joint angles q1,q2,q3,q4 (rad) when the image was taken.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    joints: Vec<f64>,
    #[command(flatten)]
    board: BoardArgs,
    /// Config with the calibrated intrinsics and camera mount.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Board thickness, m.
    #[arg(long, default_value_t = 0.0)]
    board_thickness: f64,
    /// Write safety.table_normal / table_offset_m and the plane depth
    /// policy (ibvs.depth) into this config file.
    #[arg(long, value_name = "FILE")]
    write_config: Option<PathBuf>,
}

impl TablePlaneArgs {
    fn run(self) -> Outcome {
        let config = load_config(&self.config)?;
        let board = self.board.spec()?;
        let q: [f64; 4] = self
            .joints
            .as_slice()
            .try_into()
            .map_err(|_| anyhow!("--joints: expected 4 angles, got {}", self.joints.len()))?;
        let arm = config.arm().map_err(|e| anyhow!("{e}"))?;
        let img = load_gray(&self.image)?;
        let c = detect_corners(&img, &board)?.ok_or_else(|| {
            anyhow!(
                "{}: board {} not found",
                self.image.display(),
                self.board.board
            )
        })?;
        let camera = CameraParams::from_config(&config.camera.intrinsics);
        let (cam_from_board, rms) = board_pose(&c, &board, &camera)?;
        let base_from_board = arm.camera_pose(&q) * cam_from_board;
        let plane = table_plane(&base_from_board, self.board_thickness);
        println!("board pose reprojection RMS {rms:.3} px");
        println!(
            "table plane: normal [{:.5}, {:.5}, {:.5}], offset {:.4} m (tilt {:.2} deg)",
            plane.normal[0], plane.normal[1], plane.normal[2], plane.offset, plane.tilt_deg
        );
        if let Some(path) = &self.write_config {
            let n: Vec<f64> = plane.normal.iter().map(|v| round(*v, 6)).collect();
            let off = round(plane.offset, 6);
            write::update_config_file(
                path,
                &[
                    ("safety.table_normal", floats(&n)),
                    ("safety.table_offset_m", off.into()),
                    (
                        "ibvs.depth",
                        inline(&[(
                            "plane",
                            inline(&[("normal", floats(&n)), ("offset", off.into())]),
                        )]),
                    ),
                ],
            )?;
            eprintln!(
                "wrote safety.table_normal, safety.table_offset_m, ibvs.depth to {}",
                path.display()
            );
        }
        Ok(())
    }
}

#[derive(Debug, Args)]
struct RecordPoseArgs {
    /// The recording to append to (created with --board/--square).
    #[arg(long)]
    poses: PathBuf,
    /// The image taken at this pose, relative to the recording's folder.
    #[arg(long)]
    image: PathBuf,
    #[command(flatten)]
    board: BoardArgs,
    /// Config file (servo ids, baud, joint offsets); default
    /// /etc/ibvsd/ibvsd.toml.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Serial device (overrides servo.port).
    #[arg(long)]
    port: Option<PathBuf>,
}

impl RecordPoseArgs {
    fn run(self) -> Outcome {
        let cfg = Config::load(
            self.config
                .clone()
                .unwrap_or_else(|| PathBuf::from(crate::DEFAULT_CONFIG)),
        )?;
        let port = self.port.clone().unwrap_or_else(|| cfg.servo.port.clone());
        let board = self.board.spec()?;
        let mut bus =
            ibvsd::bringup::motion::open_bus(&port, cfg.servo.baud).map_err(anyhow::Error::from)?;
        let q = ibvsd::bringup::motion::read_joints(&mut bus, &cfg).map_err(anyhow::Error::from)?;
        let mut rec = match std::fs::read_to_string(&self.poses) {
            Ok(t) => serde_json::from_str::<Recording>(&t)
                .with_context(|| format!("--poses {}", self.poses.display()))?,
            Err(_) => Recording {
                board: self.board.board.clone(),
                square: board.square,
                samples: Vec::new(),
            },
        };
        if rec.board != self.board.board || (rec.square - board.square).abs() > 1e-12 {
            return Err(anyhow!(
                "--poses {} is for board {} square {}, not {} {}",
                self.poses.display(),
                rec.board,
                rec.square,
                self.board.board,
                board.square
            )
            .into());
        }
        rec.samples.push(RecordedPose {
            image: self.image.clone(),
            joints: q,
        });
        write_json(
            &self.poses,
            &serde_json::to_value(&rec).map_err(anyhow::Error::from)?,
        )?;
        println!(
            "pose {}: joints {q:?} rad, image {}",
            rec.samples.len(),
            self.image.display()
        );
        Ok(())
    }
}
