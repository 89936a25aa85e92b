//! Figures of a recorded run (`ibvs-monitor plot`, `ibvsd run --plot`):
//! PNG and SVG of
//!
//! - `fig3_trajectories`: the paper's Fig. 3, the corners' paths in the
//!   image from the initial quad (black) to the desired one (red), axes the
//!   size of the image, v pointing down as in the image;
//! - `fig4_error`: the paper's Fig. 4, ‖e‖ over time on a log scale with
//!   the convergence threshold marked (and the first converged cycle);
//! - `camera_twist`: the six twist components (linear and angular panels);
//! - `joint_velocities`: commanded and measured velocities of the four joints;
//! - `mode`: the controller mode over time.
//!
//! Input is the one State CSV ([`super::csv`]); text is set with ab_glyph in
//! DejaVu Sans read from the system (Debian's `fonts-dejavu-core`, which
//! `scripts/setup` installs), no font-kit or fontconfig. PNGs are drawn
//! into a buffer and saved with `image`.

use std::error::Error as StdError;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::csv::{CsvError, read_file};
use super::{Mode, State};

/// The font every figure's text is set in: DejaVu Sans from the folder the
/// sim renderer reads its fonts from.
pub fn font_path() -> PathBuf {
    Path::new(ibvs_sim::render::FONT_DIR).join("DejaVuSans.ttf")
}

/// Why the figures could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The CSV could not be read.
    #[error(transparent)]
    Csv(#[from] CsvError),
    /// The CSV has a header but no rows.
    #[error("{0}: no data rows, nothing to plot")]
    NoRows(String),
    /// The output folder is unusable.
    #[error("output folder {path}: {reason}")]
    OutDir { path: PathBuf, reason: String },
    /// The font is missing or unusable.
    #[error(
        "font {}: {reason} (install Debian's fonts-dejavu-core: apt-get install fonts-dejavu-core, or run scripts/setup)",
        path.display()
    )]
    Font { path: PathBuf, reason: String },
    /// Drawing or writing one figure failed.
    #[error("{path}: {reason}")]
    Draw { path: PathBuf, reason: String },
}

/// What the figures need besides the States.
#[derive(Debug, Clone, PartialEq)]
pub struct PlotOptions {
    /// Image size of the corners' pixels (the detector's resolution).
    pub image_size: [u32; 2],
    /// Convergence threshold on ‖e‖, px at `image_size`.
    pub threshold_px: f64,
    /// Where the threshold comes from, for the legend.
    pub threshold_source: String,
}

/// The figures, in the order they are written: base name and PNG size.
pub fn figures(image_size: [u32; 2]) -> Vec<(&'static str, (u32, u32))> {
    vec![
        ("fig3_trajectories", Fig3Layout::new(image_size).size),
        ("fig4_error", (1000, 600)),
        ("camera_twist", (1000, 700)),
        ("joint_velocities", (1000, 700)),
        ("mode", (1000, 400)),
    ]
}

/// Pixel layout of Fig. 3 (fixed, so that tests can find the corners).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fig3Layout {
    /// PNG size.
    pub size: (u32, u32),
    /// Left and top pixel of the plotting area.
    pub origin: (u32, u32),
    /// Plotting area size in pixels.
    pub area: (u32, u32),
    image: [u32; 2],
}

const TITLE_H: u32 = 40;
const MARGIN: u32 = 10;
const Y_LABELS: u32 = 60;
const X_LABELS: u32 = 50;
const LEGEND_W: u32 = 230;
const FIG3_AREA_W: u32 = 960;

impl Fig3Layout {
    /// The layout for images of `image` pixels (area at the image's aspect).
    pub fn new(image: [u32; 2]) -> Self {
        let [w, h] = [image[0].max(1), image[1].max(1)];
        let ah =
            ((f64::from(FIG3_AREA_W) * f64::from(h) / f64::from(w)).round() as u32).clamp(270, 960);
        Self {
            size: (
                MARGIN + Y_LABELS + FIG3_AREA_W + MARGIN + LEGEND_W,
                TITLE_H + MARGIN + ah + X_LABELS + MARGIN,
            ),
            origin: (MARGIN + Y_LABELS, TITLE_H + MARGIN),
            area: (FIG3_AREA_W, ah),
            image: [w, h],
        }
    }

    /// PNG pixel of image point (u, v).
    pub fn pixel(&self, u: f64, v: f64) -> (f64, f64) {
        (
            f64::from(self.origin.0) + u / f64::from(self.image[0]) * f64::from(self.area.0),
            f64::from(self.origin.1) + v / f64::from(self.image[1]) * f64::from(self.area.1),
        )
    }
}

/// Register DejaVu Sans as plotters' "sans-serif" (once per process).
fn font() -> Result<(), PlotError> {
    static DONE: OnceLock<Result<(), String>> = OnceLock::new();
    DONE.get_or_init(|| {
        let bytes = std::fs::read(font_path()).map_err(|e| e.to_string())?;
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| "not a usable TrueType font".to_string())
    })
    .clone()
    .map_err(|reason| PlotError::Font {
        path: font_path(),
        reason,
    })
}

/// Check `dir` is a folder or can be made one (created if missing).
pub fn prepare_out_dir(dir: &Path) -> Result<(), PlotError> {
    let err = |reason: String| PlotError::OutDir {
        path: dir.to_path_buf(),
        reason,
    };
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(_) => Err(err("exists and is not a folder".into())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            std::fs::create_dir_all(dir).map_err(|e| err(format!("cannot create it: {e}")))
        }
        Err(e) => Err(err(e.to_string())),
    }
}

/// Read `csv` and write every figure into `out`; returns the files written.
pub fn plot_csv(csv: &Path, out: &Path, opts: &PlotOptions) -> Result<Vec<PathBuf>, PlotError> {
    let states = read_file(csv)?;
    if states.is_empty() {
        return Err(PlotError::NoRows(csv.display().to_string()));
    }
    plot_states(&states, out, opts)
}

/// Write every figure of `states` into `out` (created if missing).
pub fn plot_states(
    states: &[State],
    out: &Path,
    opts: &PlotOptions,
) -> Result<Vec<PathBuf>, PlotError> {
    if states.is_empty() {
        return Err(PlotError::NoRows("the run".into()));
    }
    font()?;
    prepare_out_dir(out)?;
    let data = Data::new(states);
    let mut written = Vec::new();
    for (name, size) in figures(opts.image_size) {
        let png = out.join(format!("{name}.png"));
        let svg = out.join(format!("{name}.svg"));
        let fail = |path: &Path, e: &dyn std::fmt::Display| PlotError::Draw {
            path: path.to_path_buf(),
            reason: e.to_string(),
        };
        // PNG: into our own RGB buffer, saved with `image`.
        let mut buf = vec![255u8; size.0 as usize * size.1 as usize * 3];
        {
            let root = BitMapBackend::with_buffer(&mut buf, size).into_drawing_area();
            draw(name, &data, opts, &root).map_err(|e| fail(&png, &e))?;
            root.present().map_err(|e| fail(&png, &e))?;
        }
        image::save_buffer(&png, &buf, size.0, size.1, image::ExtendedColorType::Rgb8)
            .map_err(|e| fail(&png, &e))?;
        written.push(png);
        {
            let root = SVGBackend::new(&svg, size).into_drawing_area();
            draw(name, &data, opts, &root).map_err(|e| fail(&svg, &e))?;
            root.present().map_err(|e| fail(&svg, &e))?;
        }
        written.push(svg);
    }
    Ok(written)
}

/// The States as series, time from the first row.
struct Data<'a> {
    states: &'a [State],
    t: Vec<f64>,
}

impl<'a> Data<'a> {
    fn new(states: &'a [State]) -> Self {
        let t0 = states[0].time_ns;
        let t = states
            .iter()
            .map(|s| s.time_ns.saturating_sub(t0) as f64 * 1e-9)
            .collect();
        Self { states, t }
    }

    fn t_end(&self) -> f64 {
        self.t.last().copied().unwrap_or(0.0).max(1e-3)
    }

    /// (t, f(state)) for finite values, at most ~4000 points.
    fn series(&self, f: impl Fn(&State) -> f64) -> Vec<(f64, f64)> {
        let step = self.states.len().div_ceil(4000).max(1);
        self.states
            .iter()
            .zip(&self.t)
            .step_by(step)
            .map(|(s, t)| (*t, f(s)))
            .filter(|(_, y)| y.is_finite())
            .collect()
    }
}

type Draw = Result<(), Box<dyn StdError + Send + Sync>>;

// Noisy, chattering series are drawn 1 px wide: plotters joins wider
// strokes with miters, which spike far off the plot at sharp reversals.

const CORNER_COLORS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
];
const CORNER_NAMES: [&str; 4] = ["1 (TL)", "2 (TR)", "3 (BR)", "4 (BL)"];
const DESIRED: RGBColor = RGBColor(220, 0, 0);
const GREY: RGBColor = RGBColor(170, 170, 170);
const CONVERGED: RGBColor = RGBColor(44, 160, 44);

fn draw<DB>(name: &str, d: &Data, o: &PlotOptions, root: &DrawingArea<DB, Shift>) -> Draw
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    match name {
        "fig3_trajectories" => fig3(d, o, root),
        "fig4_error" => fig4(d, o, root),
        "camera_twist" => twist(d, root),
        "joint_velocities" => joints(d, root),
        _ => mode(d, root),
    }
}

fn title<DB>(
    root: &DrawingArea<DB, Shift>,
    text: &str,
) -> Result<DrawingArea<DB, Shift>, Box<dyn StdError + Send + Sync>>
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let (top, rest) = root.split_vertically(TITLE_H);
    top.draw(&Text::new(
        text.to_string(),
        (MARGIN as i32 + 4, 10),
        ("sans-serif", 20).into_font(),
    ))?;
    Ok(rest)
}

fn corners(c: &[f64; 8]) -> [(f64, f64); 4] {
    [(c[0], c[1]), (c[2], c[3]), (c[4], c[5]), (c[6], c[7])]
}

fn fig3<DB>(d: &Data, o: &PlotOptions, root: &DrawingArea<DB, Shift>) -> Draw
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let layout = Fig3Layout::new(o.image_size);
    let [w, h] = layout.image.map(f64::from);
    let rest = title(
        root,
        &format!(
            "Corner trajectories in the image ({}×{} px), initial (black) to desired (red)",
            o.image_size[0], o.image_size[1]
        ),
    )?;
    let (left, legend) = rest.split_horizontally(layout.size.0 - LEGEND_W);
    // v points down: plot −v and label it as v.
    let mut chart = ChartBuilder::on(&left)
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(0f64..w, -h..0f64)?;
    chart
        .configure_mesh()
        .x_desc("u (px)")
        .y_desc("v (px)")
        .y_label_formatter(&|y| format!("{}", 0.0 - y))
        .label_style(("sans-serif", 14))
        .draw()?;
    let flip = |(u, v): (f64, f64)| (u, -v);
    let finite = |c: &[f64; 8]| c.iter().all(|x| x.is_finite());
    let valid: Vec<&State> = d
        .states
        .iter()
        .filter(|s| s.features_valid != 0 && finite(&s.corners))
        .collect();
    let valid = if valid.is_empty() {
        d.states.iter().collect()
    } else {
        valid
    };
    // At most ~4000 points a path (the last one always kept).
    let step = valid.len().div_ceil(4000).max(1);
    let thinned: Vec<&State> = valid
        .iter()
        .step_by(step)
        .chain(valid.last())
        .copied()
        .collect();
    for (k, color) in CORNER_COLORS.iter().enumerate() {
        let path = thinned
            .iter()
            .map(|s| corners(&s.corners)[k])
            .filter(|(u, v)| u.is_finite() && v.is_finite())
            .map(flip);
        chart.draw_series(LineSeries::new(path, color.stroke_width(1)))?;
    }
    let quad = |c: [(f64, f64); 4]| {
        let mut p: Vec<(f64, f64)> = c.iter().copied().map(flip).collect();
        p.push(p[0]);
        p
    };
    let first = corners(&valid[0].corners);
    let last = valid[valid.len() - 1];
    let desired = corners(&last.desired);
    // A quad with a NaN corner (no valid detection at all) is left out.
    if finite(&valid[0].corners) {
        chart.draw_series(LineSeries::new(quad(first), BLACK.stroke_width(2)))?;
        chart.draw_series(
            first
                .iter()
                .map(|&p| Circle::new(flip(p), 5, BLACK.filled())),
        )?;
    }
    if finite(&last.desired) {
        chart.draw_series(LineSeries::new(quad(desired), DESIRED.stroke_width(2)))?;
        chart.draw_series(
            desired
                .iter()
                .map(|&p| Circle::new(flip(p), 5, DESIRED.filled())),
        )?;
    }
    // The legend beside the plot, so it never hides a corner.
    let font = ("sans-serif", 15).into_font();
    let mut y = 60;
    let mut item = |color: RGBColor, text: String| -> Draw {
        legend.draw(&PathElement::new(
            vec![(10, y), (40, y)],
            color.stroke_width(3),
        ))?;
        legend.draw(&Text::new(text, (48, y - 8), font.clone()))?;
        y += 26;
        Ok(())
    };
    item(BLACK, "initial quad".into())?;
    item(DESIRED, "desired quad".into())?;
    for (k, c) in CORNER_COLORS.iter().enumerate() {
        item(*c, format!("corner {}", CORNER_NAMES[k]))?;
    }
    Ok(())
}

fn fig4<DB>(d: &Data, o: &PlotOptions, root: &DrawingArea<DB, Shift>) -> Draw
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let rest = title(root, "Feature error norm ‖e‖ over time")?;
    let e = d.series(|s| s.error_norm);
    let pos = e.iter().map(|p| p.1).filter(|y| *y > 0.0);
    let lo = pos
        .clone()
        .fold(f64::INFINITY, f64::min)
        .min(o.threshold_px)
        .max(1e-6);
    let hi = pos.fold(0.0, f64::max).max(o.threshold_px).max(lo * 10.0);
    let t1 = d.t_end();
    let mut chart = ChartBuilder::on(&rest)
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS + 10)
        .build_cartesian_2d(0f64..t1, (lo / 2.0..hi * 2.0).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc("‖e‖ (px)")
        .label_style(("sans-serif", 14))
        .draw()?;
    chart
        .draw_series(LineSeries::new(
            e.iter().copied().filter(|p| p.1 > 0.0),
            BLUE.stroke_width(1),
        ))?
        .label("‖e‖")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
    let thr = o.threshold_px;
    chart
        .draw_series(LineSeries::new(
            [(0.0, thr), (t1, thr)],
            DESIRED.stroke_width(2),
        ))?
        .label(format!(
            "convergence threshold {thr:.3} px ({})",
            o.threshold_source
        ))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], DESIRED.stroke_width(2)));
    // When the supervisor first said converged.
    if let Some(i) = d.states.iter().position(|s| s.mode() == Mode::Converged) {
        let tc = d.t[i];
        chart
            .draw_series(LineSeries::new(
                [(tc, lo / 2.0), (tc, hi * 2.0)],
                CONVERGED.stroke_width(2),
            ))?
            .label(format!("first converged, t = {tc:.3} s"))
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], CONVERGED.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()?;
    Ok(())
}

/// Min and max of several series, padded, never empty.
fn y_range(series: &[Vec<(f64, f64)>]) -> std::ops::Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in series.iter().flatten() {
        lo = lo.min(p.1);
        hi = hi.max(p.1);
    }
    if !(lo.is_finite() && hi.is_finite()) {
        return -1.0..1.0;
    }
    let pad = ((hi - lo) * 0.08).max(1e-4);
    lo - pad..hi + pad
}

/// A named series: label, colour, stroke width, points.
type Series = (String, RGBColor, u32, Vec<(f64, f64)>);

/// One time panel with named series, legend upper right.
fn panel<DB>(area: &DrawingArea<DB, Shift>, t1: f64, y_desc: &str, series: &[Series]) -> Draw
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let pts: Vec<Vec<(f64, f64)>> = series.iter().map(|s| s.3.clone()).collect();
    let mut chart = ChartBuilder::on(area)
        .margin(MARGIN)
        .x_label_area_size(X_LABELS - 10)
        .y_label_area_size(Y_LABELS + 10)
        .build_cartesian_2d(0f64..t1, y_range(&pts))?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(y_desc)
        .label_style(("sans-serif", 13))
        .draw()?;
    for (label, color, width, p) in series {
        let style = color.stroke_width(*width);
        chart
            .draw_series(LineSeries::new(p.iter().copied(), style))?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()?;
    Ok(())
}

const SIX: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn twist<DB>(d: &Data, root: &DrawingArea<DB, Shift>) -> Draw
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let rest = title(root, "Camera twist (camera axes)")?;
    let halves = rest.split_evenly((2, 1));
    let names = ["vx", "vy", "vz", "ωx", "ωy", "ωz"];
    for (half, (range, unit)) in halves.iter().zip([(0..3, "m/s"), (3..6, "rad/s")]) {
        let series: Vec<_> = range
            .map(|i| {
                (
                    format!("{} ({unit})", names[i]),
                    SIX[i],
                    1,
                    d.series(|s| s.camera_twist[i]),
                )
            })
            .collect();
        panel(half, d.t_end(), unit, &series)?;
    }
    Ok(())
}

fn joints<DB>(d: &Data, root: &DrawingArea<DB, Shift>) -> Draw
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let rest = title(
        root,
        "Joint velocities (rad/s): commanded (colour), measured (grey)",
    )?;
    for (j, area) in rest.split_evenly((2, 2)).iter().enumerate() {
        let c = CORNER_COLORS[j];
        let series = vec![
            (
                format!("dq{}/dt measured", j + 1),
                GREY,
                1,
                d.series(|s| s.qdot_measured[j]),
            ),
            (
                format!("dq{}/dt commanded", j + 1),
                c,
                1,
                d.series(|s| s.qdot_command[j]),
            ),
        ];
        panel(area, d.t_end(), "rad/s", &series)?;
    }
    Ok(())
}

fn mode<DB>(d: &Data, root: &DrawingArea<DB, Shift>) -> Draw
where
    DB: DrawingBackend,
    DB::ErrorType: 'static,
{
    let rest = title(root, "Controller mode over time")?;
    let mut chart = ChartBuilder::on(&rest)
        .margin(MARGIN)
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS + 30)
        .build_cartesian_2d(0f64..d.t_end(), -0.5f64..4.5f64)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_labels(10)
        .y_label_formatter(&|y| {
            let r = y.round();
            if (y - r).abs() < 1e-6 && (0.0..=4.0).contains(&r) {
                crate::control::supervisor::mode_name(Mode::from_u8(r as u8)).to_string()
            } else {
                String::new()
            }
        })
        .label_style(("sans-serif", 14))
        .draw()?;
    // A step line: the mode holds until the next sample.
    let mut steps = Vec::with_capacity(d.states.len() * 2);
    for (i, (s, t)) in d.states.iter().zip(&d.t).enumerate() {
        let m = f64::from(s.mode() as u8);
        if i > 0 {
            steps.push((*t, f64::from(d.states[i - 1].mode() as u8)));
        }
        steps.push((*t, m));
    }
    chart.draw_series(LineSeries::new(steps, BLUE.stroke_width(3)))?;
    Ok(())
}
