//! Classical quadrilateral detectors for the tea bag.
//!
//! Two methods behind one [`KeypointDetector`]:
//!
//! * [`QuadMethod::ExtremeLines`] — the paper's auto-labeller: Canny edges,
//!   then for families of parallel lines the edge pixels with the smallest
//!   and largest line offset are the extreme points, and the corners are the
//!   extremes of the four diagonal directions (u+v min → TL, u−v max → TR,
//!   u+v max → BR, v−u max → BL). Rotated copies of the families are tried
//!   and the largest quadrilateral kept, so a rotated bag (whose side would
//!   tie with a diagonal family) still gives four distinct corners. It
//!   assumes the bag's edges are the only edges in view.
//! * [`QuadMethod::Robust`] — region candidates (Otsu threshold of both
//!   polarities, and the insides of closed Canny edge loops) → contours →
//!   the best convex, rectangular candidate → four corners from its hull →
//!   sub-pixel refinement: each side's edge is located along its normal at
//!   the maximum of the image gradient, a gradient-weighted total least
//!   squares line is fitted to those points, and adjacent lines intersect
//!   in the corners.
//!
//! Corners are in pixels of the given frame, continuous convention (the
//! centre of pixel (i, j) is (i + 0.5, j + 0.5)), ordered by
//! [`order_corners`].

use image::GrayImage;
use imageproc::contours::BorderType;
use imageproc::point::Point;

use super::{DetectError, Detection, KeypointDetector};
use crate::camera::Frame;
use crate::keypoints::{N_CORNERS, Pixel, order_corners};

/// Which quadrilateral method to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum QuadMethod {
    /// The paper's auto-labeller (extreme edge points of line families).
    ExtremeLines,
    /// Contours, polygon fit and sub-pixel line refinement.
    Robust,
}

/// Parameters of [`QuadDetector`].
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct QuadConfig {
    /// Method to run.
    pub method: QuadMethod,
    /// Canny hysteresis thresholds (gradient magnitude, 0..~1140).
    pub canny_low: f32,
    /// Upper Canny threshold.
    pub canny_high: f32,
    /// Smallest accepted quadrilateral area in pixels².
    pub min_area: f64,
    /// Largest accepted area as a fraction of the image area.
    pub max_area_frac: f64,
    /// ExtremeLines: number of rotated copies of the line families tried
    /// over 90° (1 = the paper's axis-diagonal families only).
    pub rotations: u32,
    /// Robust: smallest region area / convex hull area.
    pub min_solidity: f64,
    /// Robust: smallest region area / fitted quadrilateral area (and its inverse).
    pub min_fill: f64,
    /// Robust: half-width in px of the edge search along each side's normal.
    pub search_px: f64,
}

impl Default for QuadConfig {
    fn default() -> Self {
        Self {
            method: QuadMethod::Robust,
            canny_low: 20.0,
            canny_high: 50.0,
            min_area: 150.0,
            max_area_frac: 0.8,
            rotations: 6,
            min_solidity: 0.9,
            min_fill: 0.88,
            search_px: 4.0,
        }
    }
}

impl QuadConfig {
    /// Default parameters for the given method.
    pub fn with_method(method: QuadMethod) -> Self {
        Self {
            method,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<(), String> {
        let finite = [
            self.canny_low as f64,
            self.canny_high as f64,
            self.min_area,
            self.max_area_frac,
            self.min_solidity,
            self.min_fill,
            self.search_px,
        ]
        .iter()
        .all(|x| x.is_finite());
        if !finite {
            return Err("all parameters must be finite".into());
        }
        if !(self.canny_low >= 0.0 && self.canny_low <= self.canny_high) {
            return Err(format!(
                "need 0 <= canny_low ({}) <= canny_high ({})",
                self.canny_low, self.canny_high
            ));
        }
        if self.rotations == 0 {
            return Err("rotations must be >= 1".into());
        }
        if !(self.max_area_frac > 0.0 && self.max_area_frac <= 1.0) {
            return Err(format!(
                "max_area_frac {} not in (0, 1]",
                self.max_area_frac
            ));
        }
        if !(0.5..=20.0).contains(&self.search_px) {
            return Err(format!("search_px {} not in [0.5, 20]", self.search_px));
        }
        Ok(())
    }
}

/// The quadrilateral detector; keeps its scratch buffers between frames.
#[derive(Debug)]
pub struct QuadDetector {
    cfg: QuadConfig,
    name: &'static str,
    gray: Vec<u8>,
}

impl QuadDetector {
    /// A detector with the given parameters; refuses nonsensical ones with
    /// [`DetectError::Load`].
    pub fn new(cfg: QuadConfig) -> Result<Self, DetectError> {
        let name = match cfg.method {
            QuadMethod::ExtremeLines => "quad-extreme",
            QuadMethod::Robust => "quad-robust",
        };
        cfg.validate().map_err(|reason| DetectError::Load {
            detector: name.into(),
            reason,
        })?;
        Ok(Self {
            cfg,
            name,
            gray: Vec::new(),
        })
    }

    /// The parameters in use.
    pub fn config(&self) -> &QuadConfig {
        &self.cfg
    }
}

impl KeypointDetector for QuadDetector {
    fn detect(&mut self, frame: &Frame) -> Result<Option<Detection>, DetectError> {
        let gray = to_gray(frame, self.name, std::mem::take(&mut self.gray))?;
        let found = match self.cfg.method {
            QuadMethod::ExtremeLines => extreme_lines(&gray, &self.cfg),
            QuadMethod::Robust => robust(&gray, &warmth(frame), &self.cfg),
        };
        self.gray = gray.into_raw();
        Ok(found.map(|(corners, scores)| Detection { corners, scores }))
    }

    fn name(&self) -> &str {
        self.name
    }
}

/// Check the frame and convert it to 8-bit luma (BT.601 weights) in `buf`.
pub(crate) fn to_gray(
    frame: &Frame,
    detector: &str,
    mut buf: Vec<u8>,
) -> Result<GrayImage, DetectError> {
    let bad = |reason: String| DetectError::Input {
        detector: detector.into(),
        reason,
    };
    let (w, h) = (frame.width as usize, frame.height as usize);
    if w < 8 || h < 8 {
        return Err(bad(format!("frame {}x{} is too small (min 8x8)", w, h)));
    }
    let need = w.checked_mul(h).and_then(|n| n.checked_mul(3));
    if need != Some(frame.rgb.len()) {
        return Err(bad(format!(
            "frame {}x{} needs {} RGB bytes, has {}",
            w,
            h,
            3 * w * h,
            frame.rgb.len()
        )));
    }
    buf.clear();
    buf.extend(frame.rgb.chunks_exact(3).map(|p| {
        ((77 * u32::from(p[0]) + 150 * u32::from(p[1]) + 29 * u32::from(p[2]) + 128) >> 8) as u8
    }));
    GrayImage::from_raw(frame.width, frame.height, buf)
        .ok_or_else(|| bad("gray buffer size mismatch".into()))
}

type Found = ([Pixel; N_CORNERS], [f32; N_CORNERS]);

fn quad_area(q: &[Pixel; 4]) -> f64 {
    let mut a = 0.0;
    for i in 0..4 {
        let (p, r) = (q[i], q[(i + 1) % 4]);
        a += p[0] * r[1] - r[0] * p[1];
    }
    0.5 * a.abs()
}

fn area_ok(q: &[Pixel; 4], gray: &GrayImage, cfg: &QuadConfig) -> bool {
    let a = quad_area(q);
    let img = f64::from(gray.width()) * f64::from(gray.height());
    a >= cfg.min_area && a <= cfg.max_area_frac * img
}

// ---------------------------------------------------------------------------
// (a) The paper's auto-labeller.

fn extreme_lines(gray: &GrayImage, cfg: &QuadConfig) -> Option<Found> {
    let edges = imageproc::edges::canny(gray, cfg.canny_low, cfg.canny_high);
    let pts: Vec<Pixel> = edges
        .enumerate_pixels()
        .filter(|(_, _, p)| p[0] > 0)
        .map(|(x, y, _)| [f64::from(x) + 0.5, f64::from(y) + 0.5])
        .collect();
    if pts.len() < 4 {
        return None;
    }
    let mut best: Option<([Pixel; 4], f64)> = None;
    for k in 0..cfg.rotations {
        let theta = std::f64::consts::FRAC_PI_2 * f64::from(k) / f64::from(cfg.rotations);
        // Directions 45°, 135°, 225°, 315° (+θ): at θ = 0 their maxima are
        // u+v max (BR), v−u max (BL), u+v min (TL), u−v max (TR).
        let dirs: [Pixel; 4] = std::array::from_fn(|j| {
            let a = theta + std::f64::consts::FRAC_PI_4 + std::f64::consts::FRAC_PI_2 * j as f64;
            [a.cos(), a.sin()]
        });
        let mut ext = [pts[0]; 4];
        let mut val = [f64::NEG_INFINITY; 4];
        for p in &pts {
            for j in 0..4 {
                let d = dirs[j][0] * p[0] + dirs[j][1] * p[1];
                if d > val[j] {
                    val[j] = d;
                    ext[j] = *p;
                }
            }
        }
        let distinct = (0..4).all(|i| (i + 1..4).all(|j| ext[i] != ext[j]));
        if !distinct {
            continue;
        }
        let a = quad_area(&ext);
        if best.is_none_or(|(_, ba)| a > ba) {
            best = Some((ext, a));
        }
    }
    let (q, _) = best?;
    if !area_ok(&q, gray, cfg) {
        return None;
    }
    Some((order_corners(q), [1.0; 4]))
}

// ---------------------------------------------------------------------------
// (b) Robust: candidates, polygon fit, sub-pixel refinement.

struct Candidate {
    quad: [Pixel; 4],
    score: f64,
}

/// A colour channel for candidates: how much warmer (red over blue) a pixel
/// is than neutral, amplified. Tea-bag paper is beige; on a grey table of
/// nearly the same brightness it stands out here and not in luma.
fn warmth(frame: &Frame) -> GrayImage {
    let raw = frame
        .rgb
        .chunks_exact(3)
        .map(|p| (128 + 2 * (i32::from(p[0]) - i32::from(p[2]))).clamp(0, 255) as u8)
        .collect();
    GrayImage::from_raw(frame.width, frame.height, raw).unwrap_or_default()
}

fn robust(gray: &GrayImage, warm: &GrayImage, cfg: &QuadConfig) -> Option<Found> {
    let (w, h) = (gray.width() as i32, gray.height() as i32);
    let mut cands: Vec<Candidate> = Vec::new();
    candidates(gray, w, h, cfg, &[1.0, 2.0, 3.5], &mut cands);
    // Again on a smoothed copy: on speckled tables (terrazzo, cloth) the
    // speckles' edges link into one net with the bag's, and the bag's
    // region leaks into the table's bright speckles; blurred, the bag stays
    // a uniform blob while the speckles average out.
    let smooth = imageproc::filter::gaussian_blur_f32(gray, 2.0);
    candidates(&smooth, w, h, cfg, &[1.0], &mut cands);
    if warm.dimensions() == gray.dimensions() {
        let warm = imageproc::filter::gaussian_blur_f32(warm, 1.5);
        candidates(&warm, w, h, cfg, &[1.0], &mut cands);
    }
    // Local thresholds (brighter / darker than the surrounding mean) on the
    // smoothed copy: immune to the lighting gradient and vignetting that
    // let a global level join the bag to a bright patch of table.
    let mut inverted = smooth.clone();
    image::imageops::invert(&mut inverted);
    for img in [&smooth, &inverted] {
        for radius in [12, 24] {
            let bin = imageproc::contrast::adaptive_threshold(img, radius, -4);
            let bin =
                imageproc::morphology::open(&bin, imageproc::distance_transform::Norm::LInf, 1);
            collect(&bin, BorderType::Outer, w, h, cfg, &mut cands);
        }
    }

    // Refine the candidates (best shapes first, duplicates skipped) and
    // keep the one whose sides are best supported by image edges.
    cands.sort_by(|a, b| b.score.total_cmp(&a.score));
    let mut tried: Vec<[Pixel; 4]> = Vec::new();
    let mut best: Option<([Pixel; 4], [f32; 4], f64)> = None;
    for c in cands.iter().take(16) {
        let dup = tried.iter().any(|t| {
            let mut t = *t;
            // Same quad up to the cyclic order of its corners.
            (0..4).any(|_| {
                t.rotate_left(1);
                (0..4).all(|i| (t[i][0] - c.quad[i][0]).hypot(t[i][1] - c.quad[i][1]) < 3.0)
            })
        });
        if dup {
            continue;
        }
        tried.push(c.quad);
        let Some((quad, scores)) = refine(gray, c.quad, cfg) else {
            continue;
        };
        if !area_ok(&quad, gray, cfg) || !is_convex(&quad) {
            continue;
        }
        let support = scores.iter().map(|&s| f64::from(s)).sum::<f64>() / 4.0;
        let score = c.score * support * support;
        if best.as_ref().is_none_or(|b| score > b.2) {
            best = Some((quad, scores, score));
        }
    }
    let (quad, scores, _) = best?;
    let ordered = order_corners(quad);
    // Carry the scores along with their corners through the reordering.
    let scores = std::array::from_fn(|i| {
        let k = quad.iter().position(|c| *c == ordered[i]).unwrap_or(i);
        scores[k]
    });
    Some((ordered, scores))
}

/// Region and edge-loop candidates of one image (see [`robust`]).
fn candidates(
    gray: &GrayImage,
    w: i32,
    h: i32,
    cfg: &QuadConfig,
    canny_scales: &[f32],
    cands: &mut Vec<Candidate>,
) {
    use imageproc::contrast::{ThresholdType, threshold};
    use imageproc::distance_transform::Norm;

    // Regions by global thresholds, both polarities (bag lighter or darker
    // than the table): Otsu, and levels that cut off the brightest or
    // darkest few percent, for a small bag on a large table whose own
    // shading dominates Otsu's histogram split.
    let mut hist = [0usize; 256];
    for &v in gray.as_raw() {
        hist[usize::from(v)] += 1;
    }
    let total = gray.as_raw().len();
    let percentile = |p: f64| -> u8 {
        let target = (p * total as f64) as usize;
        let mut acc = 0;
        for (v, &n) in hist.iter().enumerate() {
            acc += n;
            if acc > target {
                return v as u8;
            }
        }
        255
    };
    let otsu = imageproc::contrast::otsu_level(gray);
    let mut levels: Vec<(u8, ThresholdType)> = vec![
        (otsu, ThresholdType::Binary),
        (otsu, ThresholdType::BinaryInverted),
    ];
    for p in [0.90, 0.95, 0.98] {
        levels.push((percentile(p), ThresholdType::Binary));
    }
    for p in [0.02, 0.05, 0.10] {
        levels.push((percentile(p), ThresholdType::BinaryInverted));
    }
    levels.dedup_by_key(|(l, t)| (*l, matches!(t, ThresholdType::Binary)));
    for (level, ty) in levels {
        let bin = threshold(gray, level, ty);
        // Opening cuts speckle bridges (radius 1) and the bag's string,
        // which would join the bag to its tag (radius 2).
        let mut bin = imageproc::morphology::open(&bin, Norm::LInf, 1);
        collect(&bin, BorderType::Outer, w, h, cfg, cands);
        imageproc::morphology::open_mut(&mut bin, Norm::LInf, 2);
        collect(&bin, BorderType::Outer, w, h, cfg, cands);
    }
    // Edges at the given sensitivities: the outline of each edge blob (a
    // textured bag is one blob of edges whose outer border is its outline)
    // and the insides of closed edge loops (survive shadows and low
    // contrast where a global threshold splits the bag).
    for &k in canny_scales {
        let edges = imageproc::edges::canny(gray, k * cfg.canny_low, k * cfg.canny_high);
        let edges = imageproc::morphology::dilate(&edges, Norm::LInf, 1);
        collect(&edges, BorderType::Outer, w, h, cfg, cands);
        let inside = threshold(&edges, 0, ThresholdType::BinaryInverted);
        collect(&inside, BorderType::Outer, w, h, cfg, cands);
    }
}

/// Turn the contours of a binary image into quadrilateral candidates.
fn collect(
    bin: &GrayImage,
    want: BorderType,
    w: i32,
    h: i32,
    cfg: &QuadConfig,
    out: &mut Vec<Candidate>,
) {
    let img_area = f64::from(w) * f64::from(h);
    for c in imageproc::contours::find_contours::<i32>(bin) {
        if c.border_type != want || c.points.len() < 8 {
            continue;
        }
        // A region cut by the image border is not the whole bag.
        if c.points
            .iter()
            .any(|p| p.x <= 0 || p.y <= 0 || p.x >= w - 1 || p.y >= h - 1)
        {
            continue;
        }
        let area = imageproc::geometry::contour_area(&c.points);
        if area < cfg.min_area || area > cfg.max_area_frac * img_area {
            continue;
        }
        let hull = imageproc::geometry::convex_hull(c.points.as_slice());
        if hull.len() < 4 {
            continue;
        }
        let hull_area = imageproc::geometry::contour_area(&hull);
        if hull_area <= 0.0 || area / hull_area < cfg.min_solidity {
            continue;
        }
        let Some(quad) = max_area_quad(&hull) else {
            continue;
        };
        let qa = quad_area(&quad);
        let fill = if qa > 0.0 {
            (hull_area / qa).min(qa / hull_area)
        } else {
            0.0
        };
        if fill < cfg.min_fill {
            continue;
        }
        // Corners from contour pixel indices to pixel centres.
        let quad = quad.map(|p| [p[0] + 0.5, p[1] + 0.5]);
        out.push(Candidate {
            quad,
            score: area * fill * (area / hull_area),
        });
    }
}

/// The largest-area quadrilateral with vertices on the convex hull: start
/// from the diameter as a diagonal and the farthest points on either side,
/// then move one vertex at a time to the hull point that maximises the area
/// until nothing improves.
fn max_area_quad(hull: &[Point<i32>]) -> Option<[Pixel; 4]> {
    let p: Vec<Pixel> = hull
        .iter()
        .map(|q| [f64::from(q.x), f64::from(q.y)])
        .collect();
    let n = p.len();
    if n < 4 {
        return None;
    }
    let d2 = |a: Pixel, b: Pixel| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    let (mut ia, mut ic, mut best) = (0, 0, -1.0);
    for i in 0..n {
        for j in i + 1..n {
            let d = d2(p[i], p[j]);
            if d > best {
                (ia, ic, best) = (i, j, d);
            }
        }
    }
    let cross = |a: Pixel, b: Pixel, c: Pixel| {
        (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    };
    // Hull points strictly between ia and ic on each side (indices wrap).
    let far = |from: usize, to: usize| -> Option<usize> {
        let mut k = (from + 1) % n;
        let mut best: Option<(usize, f64)> = None;
        while k != to {
            let d = cross(p[ia], p[ic], p[k]).abs();
            if best.is_none_or(|(_, bd)| d > bd) {
                best = Some((k, d));
            }
            k = (k + 1) % n;
        }
        best.map(|(k, _)| k)
    };
    let ib = far(ia, ic)?;
    let id = far(ic, ia)?;
    let mut idx = [ia, ib, ic, id];
    let area_of = |idx: &[usize; 4]| quad_area(&idx.map(|i| p[i]));
    let mut area = area_of(&idx);
    for _ in 0..8 {
        let mut improved = false;
        for v in 0..4 {
            // Vertex v may move anywhere on the hull arc between its neighbours.
            let (prev, next) = (idx[(v + 3) % 4], idx[(v + 1) % 4]);
            let mut k = (prev + 1) % n;
            while k != next {
                let mut t = idx;
                t[v] = k;
                let a = area_of(&t);
                if a > area + 1e-9 {
                    idx = t;
                    area = a;
                    improved = true;
                }
                k = (k + 1) % n;
            }
        }
        if !improved {
            break;
        }
    }
    Some(idx.map(|i| p[i]))
}

fn is_convex(q: &[Pixel; 4]) -> bool {
    let mut sign = 0.0;
    for i in 0..4 {
        let (a, b, c) = (q[i], q[(i + 1) % 4], q[(i + 2) % 4]);
        let z = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
        if z.abs() < 1e-9 {
            return false;
        }
        if sign == 0.0 {
            sign = z.signum();
        } else if z.signum() != sign {
            return false;
        }
    }
    true
}

/// Bilinear sample of the gray image at a continuous position (pixel
/// centres at i + 0.5), clamped at the borders.
fn sample(g: &GrayImage, x: f64, y: f64) -> f64 {
    let (w, h) = (g.width() as usize, g.height() as usize);
    let fx = (x - 0.5).clamp(0.0, (w - 1) as f64);
    let fy = (y - 0.5).clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (ax, ay) = (fx - x0 as f64, fy - y0 as f64);
    let raw = g.as_raw();
    let at = |x: usize, y: usize| f64::from(raw[y * w + x]);
    let top = at(x0, y0) * (1.0 - ax) + at(x1, y0) * ax;
    let bot = at(x0, y1) * (1.0 - ax) + at(x1, y1) * ax;
    top * (1.0 - ay) + bot * ay
}

/// A line n·p = c with |n| = 1.
#[derive(Debug, Clone, Copy)]
struct Line {
    n: Pixel,
    c: f64,
}

impl Line {
    fn through(a: Pixel, b: Pixel) -> Option<Self> {
        let d = [b[0] - a[0], b[1] - a[1]];
        let len = d[0].hypot(d[1]);
        if len < 1e-9 {
            return None;
        }
        let n = [-d[1] / len, d[0] / len];
        Some(Self {
            n,
            c: n[0] * a[0] + n[1] * a[1],
        })
    }

    fn intersect(&self, o: &Line) -> Option<Pixel> {
        let det = self.n[0] * o.n[1] - self.n[1] * o.n[0];
        if det.abs() < 1e-6 {
            return None;
        }
        Some([
            (self.c * o.n[1] - self.n[1] * o.c) / det,
            (self.n[0] * o.c - self.c * o.n[0]) / det,
        ])
    }
}

/// Weighted total least squares line through points (x, y, weight).
fn fit_line(pts: &[(Pixel, f64)]) -> Option<Line> {
    let wsum: f64 = pts.iter().map(|(_, w)| w).sum();
    if pts.len() < 3 || wsum <= 0.0 {
        return None;
    }
    let mx = pts.iter().map(|(p, w)| w * p[0]).sum::<f64>() / wsum;
    let my = pts.iter().map(|(p, w)| w * p[1]).sum::<f64>() / wsum;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for (p, w) in pts {
        let (dx, dy) = (p[0] - mx, p[1] - my);
        sxx += w * dx * dx;
        sxy += w * dx * dy;
        syy += w * dy * dy;
    }
    // Direction of largest spread = principal eigenvector.
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let n = [-theta.sin(), theta.cos()];
    Some(Line {
        n,
        c: n[0] * mx + n[1] * my,
    })
}

/// Edge points of one side. For samples along the side, the derivative of
/// the image along the outward normal is scanned from `inner` px inside to
/// `outer` px outside the current line; the *outermost* significant peak
/// (at least 35 % of the profile's strongest and above a noise floor) is
/// taken, because the bag's outline is its outermost edge: the paper seal
/// between the tea and the table is often fainter than the tea's own edge.
/// The position is the centroid of the same-signed derivative around the
/// peak (unbiased for a symmetric blur, unlike a parabola on the
/// piecewise-linear profile of a sharp edge).
fn edge_points(
    g: &GrayImage,
    a: Pixel,
    b: Pixel,
    line: &Line,
    out_n: Pixel,
    [inner, outer]: [f64; 2],
) -> [Vec<(Pixel, f64)>; 2] {
    const FLOOR: f64 = 6.0; // gray levels per px
    let d = [b[0] - a[0], b[1] - a[1]];
    let len = d[0].hypot(d[1]);
    let n = out_n;
    let step = 0.25;
    let (n_in, n_out) = ((inner / step).round() as i32, (outer / step).round() as i32);
    let mut strong: Vec<(Pixel, f64)> = Vec::new();
    let mut outer_pts: Vec<(Pixel, f64)> = Vec::new();
    let samples = (len.floor() as usize).max(6);
    for k in 0..=samples {
        let t = 0.12 + 0.76 * k as f64 / samples as f64;
        let p0 = [a[0] + t * d[0], a[1] + t * d[1]];
        // Project onto the current line so the search is centred on it.
        let off = line.n[0] * p0[0] + line.n[1] * p0[1] - line.c;
        let p0 = [p0[0] - off * line.n[0], p0[1] - off * line.n[1]];
        let prof: Vec<f64> = (-n_in - 2..=n_out + 2)
            .map(|i| {
                let s = f64::from(i) * step;
                sample(g, p0[0] + s * n[0], p0[1] + s * n[1])
            })
            .collect();
        // Derivative over ±0.5 px (two steps each way); der[i] is at
        // s = (i - n_in) * step.
        let der: Vec<f64> = (2..prof.len() - 2)
            .map(|i| (prof[i + 2] - prof[i - 2]) / (4.0 * step))
            .collect();
        let gmax = der.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let thr = (0.5 * gmax).max(FLOOR);
        let Some(mut ipk) = (0..der.len()).rev().find(|&i| der[i].abs() >= thr) else {
            continue;
        };
        // Climb to the top of that outermost edge.
        while ipk > 0 && der[ipk - 1] * der[ipk] > 0.0 && der[ipk - 1].abs() > der[ipk].abs() {
            ipk -= 1;
        }
        let istrong = (0..der.len())
            .max_by(|&x, &y| der[x].abs().total_cmp(&der[y].abs()))
            .unwrap_or(ipk);
        for (ip, out) in [(istrong, &mut strong), (ipk, &mut outer_pts)] {
            if let Some(s) = peak_centroid(&der, ip, step) {
                let s = s - f64::from(n_in) * step;
                out.push(([p0[0] + s * n[0], p0[1] + s * n[1]], der[ip].abs()));
            }
        }
    }
    [strong, outer_pts]
}

/// Centroid (in profile units × `step`) of the run of same-signed
/// derivative around peak `ip` that stays above a fifth of the peak: one
/// blurred edge is one run (its centre is the edge, however wide the blur),
/// while two edges a few pixels apart (seal and tea) are two runs.
fn peak_centroid(der: &[f64], ip: usize, step: f64) -> Option<f64> {
    let sign = der[ip].signum();
    let floor = 0.2 * der[ip].abs();
    let keep = |i: usize| der[i] * sign > floor;
    let mut lo = ip;
    while lo > 0 && keep(lo - 1) {
        lo -= 1;
    }
    let mut hi = ip;
    while hi + 1 < der.len() && keep(hi + 1) {
        hi += 1;
    }
    let (mut sw, mut sws) = (0.0, 0.0);
    for (i, &dv) in der.iter().enumerate().take(hi + 1).skip(lo) {
        let v = dv * sign - floor;
        sw += v;
        sws += v * i as f64;
    }
    (sw > 0.0).then(|| sws / sw * step)
}

/// Line fit with iterative outlier rejection (texture, the bag's string,
/// shadow borders): refit on points within max(0.6 px, 2.5 MAD) of the last
/// line, a few rounds. Returns the line and how many points lie within
/// 0.75 px of it.
fn robust_fit(pts: &[(Pixel, f64)]) -> Option<(Line, usize)> {
    let mut line = fit_line(pts)?;
    let dist = |l: &Line, p: &Pixel| (l.n[0] * p[0] + l.n[1] * p[1] - l.c).abs();
    for _ in 0..4 {
        let mut r: Vec<f64> = pts.iter().map(|(p, _)| dist(&line, p)).collect();
        r.sort_by(f64::total_cmp);
        let tol = (2.5 * 1.4826 * r[r.len() / 2]).max(0.6);
        let inl: Vec<(Pixel, f64)> = pts
            .iter()
            .copied()
            .filter(|(p, _)| dist(&line, p) < tol)
            .collect();
        match fit_line(&inl) {
            Some(l) => line = l,
            None => break,
        }
    }
    let n = pts.iter().filter(|(p, _)| dist(&line, p) < 0.75).count();
    Some((line, n))
}

/// Refine a rough quadrilateral to sub-pixel corners; scores are the
/// fraction of each corner's two sides that gave consistent edge points.
fn refine(g: &GrayImage, quad: [Pixel; 4], cfg: &QuadConfig) -> Option<([Pixel; 4], [f32; 4])> {
    let mut lines: [Line; 4] = [
        Line::through(quad[0], quad[1])?,
        Line::through(quad[1], quad[2])?,
        Line::through(quad[2], quad[3])?,
        Line::through(quad[3], quad[0])?,
    ];
    let mut support = [0.0f64; 4];
    let mut corners = quad;
    let centre = [
        quad.iter().map(|p| p[0]).sum::<f64>() / 4.0,
        quad.iter().map(|p| p[1]).sum::<f64>() / 4.0,
    ];
    // First a wide search, mostly outwards (a candidate from a threshold or
    // an inner region lies inside the outline), then a narrow polish.
    for (pass, radius) in [[cfg.search_px, 2.0 * cfg.search_px], [1.5, 1.5]]
        .into_iter()
        .enumerate()
    {
        for s in 0..4 {
            let (a, b) = (corners[s], corners[(s + 1) % 4]);
            let l = &lines[s];
            // Outward normal: pointing away from the quad's centre.
            let inward = l.n[0] * centre[0] + l.n[1] * centre[1] - l.c > 0.0;
            let out_n = if inward { [-l.n[0], -l.n[1]] } else { l.n };
            let [strong, outermost] = edge_points(g, a, b, l, out_n, radius);
            let expected = (a[0] - b[0]).hypot(a[1] - b[1]).floor().max(6.0) + 1.0;
            // Two hypotheses: the strongest edge, and the outermost one (the
            // paper seal's faint outline beyond the tea's edge). The outer
            // one wins when it is about as consistent a line; texture
            // outside the bag gives scattered outermost peaks and loses.
            let fa = robust_fit(&strong);
            // Only the wide first pass looks for an outer outline; the
            // polishing pass stays on the strongest edge next to the line
            // (else it would creep out onto the contact shadow).
            let fb = if pass == 0 {
                robust_fit(&outermost)
            } else {
                None
            };
            let pick = match (fa, fb) {
                (Some(a), Some(b))
                    if b.1 as f64 >= 0.85 * a.1 as f64 && b.1 as f64 >= 0.6 * expected =>
                {
                    Some(b)
                }
                (Some(a), _) => Some(a),
                (None, b) => b,
            };
            if let Some((line, n)) = pick
                && n >= 3
            {
                lines[s] = line;
                support[s] = n as f64 / expected;
            }
        }
        let mut next = corners;
        for i in 0..4 {
            // Corner i is where side i-1 (from corner i-1) meets side i.
            let p = lines[(i + 3) % 4].intersect(&lines[i])?;
            // A refined corner far from the rough one means a side locked
            // onto some other edge.
            if (p[0] - quad[i][0]).hypot(p[1] - quad[i][1]) > 3.0 * cfg.search_px + 2.0 {
                return None;
            }
            next[i] = p;
        }
        corners = next;
    }
    let scores =
        std::array::from_fn(|i| support[(i + 3) % 4].min(support[i]).clamp(0.0, 1.0) as f32);
    Some((corners, scores))
}
