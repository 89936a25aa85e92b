//! A printed checkerboard calibration target, rendered through the same
//! camera model (pinhole + Brown–Conrady distortion) as the scene renderer.
//!
//! Why a renderer of its own rather than a [`super::Scene`] target: a
//! calibration target must be seen from many poses, tilted and off the
//! table plane, and its ground truth is the exact projection of its inner
//! corners. The board is planar (its own frame: z = 0, x along the
//! columns, y along the rows, origin at the first inner corner), so each
//! pixel's ray — taken from [`CameraModel::pixel_ray`], i.e. with the lens
//! distortion inverted exactly as the scene renderer does — is intersected
//! with the board plane analytically. Pixels whose four corners fall into
//! one checker square are flat; the others (edges, X-junctions) are
//! supersampled 8 × 8 with board coordinates interpolated inside the pixel,
//! which makes edges sit where the projection puts them to ~1/64 px. A mild
//! Gaussian defocus and sensor noise make the image realistic for a corner
//! detector without biasing the corner positions (both are symmetric).

use nalgebra::{Isometry3, Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::{CameraModel, RenderError};

/// A checkerboard: `cols × rows` inner corners, squares of `square` metres,
/// a white margin of `margin` metres around the outer squares.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Checkerboard {
    /// Inner corners along x (OpenCV pattern width).
    pub cols: u32,
    /// Inner corners along y (OpenCV pattern height).
    pub rows: u32,
    /// Side of one square, m.
    pub square: f64,
    /// White border around the squares, m.
    pub margin: f64,
}

/// Look of one rendered board image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardLook {
    /// Grey level of the black squares, 0–255.
    pub black: f32,
    /// Grey level of the white squares and margin, 0–255.
    pub white: f32,
    /// Grey level of the background (table) around the board.
    pub background: f32,
    /// Defocus blur, Gaussian σ in pixels (0: none).
    pub blur_sigma: f64,
    /// Sensor noise, Gaussian σ in grey levels (0: none).
    pub noise_sigma: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for BoardLook {
    fn default() -> Self {
        Self {
            black: 25.0,
            white: 225.0,
            background: 110.0,
            blur_sigma: 0.6,
            noise_sigma: 2.0,
            seed: 0,
        }
    }
}

/// One rendered board image with its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardImage {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// 8-bit grey pixels, row-major.
    pub gray: Vec<u8>,
    /// Exact projection of each inner corner (row-major, x fastest), in
    /// continuous pixel coordinates; `None` behind the camera.
    pub corners: Vec<Option<[f64; 2]>>,
}

impl BoardImage {
    /// True when every inner corner projects at least `margin` pixels inside
    /// the image.
    pub fn all_corners_inside(&self, margin: f64) -> bool {
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        self.corners.iter().all(|c| {
            c.is_some_and(|[u, v]| u >= margin && v >= margin && u <= w - margin && v <= h - margin)
        })
    }
}

/// Region a board-plane point falls in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Region {
    /// Checker square (a, b), 0-based from the (−square, −square) corner.
    Square(i64, i64),
    /// The white margin.
    Margin,
    /// Off the board.
    Outside,
    /// The ray does not hit the board plane in front of the camera.
    Miss,
}

impl Checkerboard {
    /// Number of inner corners.
    pub fn len(&self) -> usize {
        (self.cols * self.rows) as usize
    }

    /// True for a board without inner corners.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Inner corners in the board frame, row-major (x fastest): the object
    /// points of OpenCV's calibration.
    pub fn object_points(&self) -> Vec<[f64; 3]> {
        (0..self.rows)
            .flat_map(|r| {
                (0..self.cols)
                    .map(move |c| [f64::from(c) * self.square, f64::from(r) * self.square, 0.0])
            })
            .collect()
    }

    /// The board's outer extent in its frame (x0, y0, x1, y1), margin
    /// included.
    pub fn extent(&self) -> [f64; 4] {
        let s = self.square;
        let m = self.margin;
        [
            -s - m,
            -s - m,
            f64::from(self.cols) * s + m,
            f64::from(self.rows) * s + m,
        ]
    }

    fn region(&self, x: f64, y: f64) -> Region {
        let s = self.square;
        let [x0, y0, x1, y1] = self.extent();
        if !(x.is_finite() && y.is_finite()) {
            return Region::Miss;
        }
        if x < x0 || y < y0 || x >= x1 || y >= y1 {
            return Region::Outside;
        }
        let a = ((x + s) / s).floor() as i64;
        let b = ((y + s) / s).floor() as i64;
        if a < 0 || b < 0 || a > i64::from(self.cols) || b > i64::from(self.rows) {
            Region::Margin
        } else {
            Region::Square(a, b)
        }
    }

    fn shade(&self, r: Region, look: &BoardLook) -> f32 {
        match r {
            // Square (0, 0) is black (OpenCV's convention has either; the
            // detector does not care).
            Region::Square(a, b) if (a + b) % 2 == 0 => look.black,
            Region::Square(..) | Region::Margin => look.white,
            Region::Outside | Region::Miss => look.background,
        }
    }

    /// Render the board seen by `model` with the board at `cam_from_board`
    /// (board frame → camera frame).
    pub fn render(
        &self,
        model: &CameraModel,
        cam_from_board: &Isometry3<f64>,
        look: &BoardLook,
    ) -> Result<BoardImage, RenderError> {
        let k = model.intrinsics;
        if !k.is_valid() {
            return Err(RenderError::InvalidIntrinsics(k));
        }
        if !(self.square > 0.0 && self.square.is_finite()) || self.cols < 2 || self.rows < 2 {
            return Err(RenderError::InvalidScene {
                field: "checkerboard.square",
                value: self.square,
            });
        }
        let (w, h) = (k.width as usize, k.height as usize);
        // Board coordinates of every pixel corner's ray, (W+1) × (H+1).
        let board_from_cam = cam_from_board.inverse();
        let o = board_from_cam.translation.vector;
        let rot = board_from_cam.rotation;
        let mut grid = vec![[f64::NAN; 2]; (w + 1) * (h + 1)];
        for j in 0..=h {
            for i in 0..=w {
                let d = rot * model.pixel_ray(i as f64, j as f64);
                if d.z.abs() > 1e-12 {
                    let t = -o.z / d.z;
                    if t > 0.0 {
                        grid[j * (w + 1) + i] = [o.x + t * d.x, o.y + t * d.y];
                    }
                }
            }
        }
        const SS: usize = 8;
        let mut img = vec![0f32; w * h];
        for j in 0..h {
            for i in 0..w {
                let c = [
                    grid[j * (w + 1) + i],
                    grid[j * (w + 1) + i + 1],
                    grid[(j + 1) * (w + 1) + i],
                    grid[(j + 1) * (w + 1) + i + 1],
                ];
                let regions = c.map(|p| self.region(p[0], p[1]));
                let uniform = regions.iter().all(|r| *r == regions[0]);
                img[j * w + i] = if uniform {
                    self.shade(regions[0], look)
                } else {
                    let mut sum = 0.0f32;
                    for sj in 0..SS {
                        let fy = (sj as f64 + 0.5) / SS as f64;
                        for si in 0..SS {
                            let fx = (si as f64 + 0.5) / SS as f64;
                            let lerp = |k: usize| {
                                let top = c[0][k] * (1.0 - fx) + c[1][k] * fx;
                                let bot = c[2][k] * (1.0 - fx) + c[3][k] * fx;
                                top * (1.0 - fy) + bot * fy
                            };
                            sum += self.shade(self.region(lerp(0), lerp(1)), look);
                        }
                    }
                    sum / (SS * SS) as f32
                };
            }
        }
        if look.blur_sigma > 0.0 {
            img = gaussian_blur(&img, w, h, look.blur_sigma);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(look.seed);
        let gray = img
            .iter()
            .map(|&v| {
                let n = if look.noise_sigma > 0.0 {
                    gaussian(&mut rng) * look.noise_sigma
                } else {
                    0.0
                };
                (f64::from(v) + n).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        let corners = self
            .object_points()
            .iter()
            .map(|p| {
                let pc: Point3<f64> = cam_from_board * Point3::from(Vector3::from(*p));
                model.project(&pc.coords)
            })
            .collect();
        Ok(BoardImage {
            width: k.width,
            height: k.height,
            gray,
            corners,
        })
    }
}

/// Separable Gaussian blur with clamped borders.
fn gaussian_blur(img: &[f32], w: usize, h: usize, sigma: f64) -> Vec<f32> {
    let r = (3.0 * sigma).ceil() as isize;
    let kernel: Vec<f32> = (-r..=r)
        .map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let norm: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / norm).collect();
    let mut tmp = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for (k, kv) in kernel.iter().enumerate() {
                let xx = (x as isize + k as isize - r).clamp(0, w as isize - 1) as usize;
                s += kv * img[y * w + xx];
            }
            tmp[y * w + x] = s;
        }
    }
    let mut out = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0;
            for (k, kv) in kernel.iter().enumerate() {
                let yy = (y as isize + k as isize - r).clamp(0, h as isize - 1) as usize;
                s += kv * tmp[yy * w + x];
            }
            out[y * w + x] = s;
        }
    }
    out
}

/// A standard normal draw (Box–Muller; the crate has no `rand_distr`).
fn gaussian(rng: &mut impl rand::Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::super::{Distortion, Intrinsics};
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn board() -> Checkerboard {
        Checkerboard {
            cols: 9,
            rows: 6,
            square: 0.02,
            margin: 0.01,
        }
    }

    #[test]
    fn corners_project_where_the_checker_edges_meet() {
        // Fronto-parallel board 0.3 m in front: the rendered image around a
        // projected corner has the X-junction's symmetry (opposite quadrants
        // equal, neighbours different).
        let model = CameraModel {
            intrinsics: Intrinsics::zed_mini_720p(),
            distortion: Distortion {
                k1: -0.1,
                k2: 0.02,
                ..Default::default()
            },
        };
        let pose = Isometry3::from_parts(
            Translation3::new(-0.08, -0.05, 0.3),
            UnitQuaternion::identity(),
        );
        let look = BoardLook {
            blur_sigma: 0.0,
            noise_sigma: 0.0,
            ..Default::default()
        };
        let img = board().render(&model, &pose, &look).unwrap();
        assert!(img.all_corners_inside(10.0));
        let at = |u: f64, v: f64| img.gray[v as usize * 1280 + u as usize] as i32;
        for c in img.corners.iter().flatten() {
            let [u, v] = *c;
            let d = 4.0;
            let (tl, tr, bl, br) = (
                at(u - d, v - d),
                at(u + d, v - d),
                at(u - d, v + d),
                at(u + d, v + d),
            );
            assert!((tl - br).abs() < 5 && (tr - bl).abs() < 5, "{c:?}");
            assert!((tl - tr).abs() > 150, "{c:?}: {tl} {tr}");
        }
    }

    #[test]
    fn object_points_are_row_major() {
        let p = board().object_points();
        assert_eq!(p.len(), 54);
        assert_eq!(p[1], [0.02, 0.0, 0.0]);
        assert_eq!(p[9], [0.0, 0.02, 0.0]);
    }
}
