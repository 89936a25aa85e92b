//! `ibvs-monitor plot` and `ibvsd run --plot` on a real run: the real
//! `ibvsd` binary records 300 lockstep cycles (truth detector) to CSV, the
//! real `ibvs-monitor` draws it. Every figure's PNG decodes at its size and
//! is not blank, Fig. 3 has red at the desired corners and black at the
//! initial ones, every SVG is an SVG; bad inputs are clear errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::OnceLock;

use ibvsd::config::Config;
use ibvsd::telemetry::csv::{header, read_file};
use ibvsd::telemetry::plot::{Fig3Layout, figures};

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ibvsd-plot-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A config of the embedded sim with this test's own socket and service.
fn config(d: &Path, tag: &str) -> PathBuf {
    let mut cfg = Config::embedded_sim().unwrap();
    cfg.ctl.socket = d.join(format!("{tag}.sock"));
    cfg.telemetry.service = format!("ibvsd-plot/{}/{tag}/state", std::process::id());
    let p = d.join(format!("{tag}.toml"));
    std::fs::write(&p, cfg.to_toml_string().unwrap()).unwrap();
    p
}

fn ibvsd_run(d: &Path, tag: &str, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ibvsd"))
        .args(["run", "--sim", "--lockstep", "--iterations", "300"])
        .args(["--detector", "truth", "--config"])
        .arg(config(d, tag))
        .args(extra)
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "rc {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status.code(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// The recorded CSV of one 300-cycle run, shared by the tests here.
fn recorded() -> &'static Path {
    static CSV: OnceLock<PathBuf> = OnceLock::new();
    CSV.get_or_init(|| {
        let d = dir("rec");
        let csv = d.join("run.csv");
        let o = ibvsd_run(&d, "rec", &["--record", csv.to_str().unwrap()]);
        assert!(o.status.success(), "{}", text(&o));
        csv
    })
}

fn plot(csv: &Path, out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ibvs-monitor"))
        .arg("plot")
        .arg(csv)
        .arg("--out")
        .arg(out)
        .args(extra)
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

fn is_red(p: &image::Rgb<u8>) -> bool {
    p[0] > 170 && p[1] < 70 && p[2] < 70
}

fn is_black(p: &image::Rgb<u8>) -> bool {
    p[0] < 60 && p[1] < 60 && p[2] < 60
}

/// Pixels matching `pred` within `r` px of (x, y).
fn near(
    img: &image::RgbImage,
    (x, y): (f64, f64),
    r: i64,
    pred: fn(&image::Rgb<u8>) -> bool,
) -> usize {
    let (cx, cy) = (x.round() as i64, y.round() as i64);
    let mut n = 0;
    for py in cy - r..=cy + r {
        for px in cx - r..=cx + r {
            if px >= 0
                && py >= 0
                && (px as u32) < img.width()
                && (py as u32) < img.height()
                && pred(img.get_pixel(px as u32, py as u32))
            {
                n += 1;
            }
        }
    }
    n
}

/// Every figure of `out` is there, decodes at its size and is not blank;
/// every SVG is an SVG. Returns Fig. 3's PNG and Fig. 4's SVG.
fn check_figures(out: &Path) -> (image::RgbImage, String) {
    let mut fig3 = None;
    let mut fig4 = None;
    for (name, (w, h)) in figures([320, 180]) {
        let png = out.join(format!("{name}.png"));
        let img = image::open(&png)
            .unwrap_or_else(|e| panic!("{}: {e}", png.display()))
            .to_rgb8();
        assert_eq!(img.dimensions(), (w, h), "{name}");
        let bg = *img.get_pixel(0, 0);
        let differ = img.pixels().filter(|p| **p != bg).count();
        assert!(
            differ > (w * h / 100) as usize,
            "{name}: only {differ} pixels differ from the background"
        );
        let svg_path = out.join(format!("{name}.svg"));
        let svg = std::fs::read_to_string(&svg_path).unwrap();
        assert!(
            svg.contains("<svg") && svg.trim_end().ends_with("</svg>"),
            "{}",
            svg_path.display()
        );
        assert!(
            svg.matches("<polyline").count() + svg.matches("<path").count() > 0,
            "{name}"
        );
        match name {
            "fig3_trajectories" => fig3 = Some(img),
            "fig4_error" => fig4 = Some(svg),
            _ => {}
        }
    }
    (fig3.unwrap(), fig4.unwrap())
}

#[test]
fn monitor_plots_every_figure_of_a_lockstep_run() {
    let csv = recorded();
    let states = read_file(csv).unwrap();
    assert_eq!(states.len(), 300);
    let out = dir("monitor").join("figs");
    let o = plot(csv, &out, &[]);
    assert!(o.status.success(), "{}", text(&o));
    // One line per file written: a PNG and an SVG per figure.
    let listed = String::from_utf8_lossy(&o.stdout).lines().count();
    assert_eq!(listed, 2 * figures([320, 180]).len(), "{}", text(&o));
    let (fig3, fig4) = check_figures(&out);

    // Fig. 3: red at the desired corners, black at the initial ones.
    let layout = Fig3Layout::new([320, 180]);
    let last = states.last().unwrap();
    let first = states.iter().find(|s| s.features_valid != 0).unwrap();
    for k in 0..4 {
        let d = layout.pixel(last.desired[2 * k], last.desired[2 * k + 1]);
        assert!(
            near(&fig3, d, 6, is_red) > 5,
            "no red near desired corner {k} at {d:?}"
        );
        let i = layout.pixel(first.corners[2 * k], first.corners[2 * k + 1]);
        assert!(
            near(&fig3, i, 6, is_black) > 5,
            "no black near initial corner {k} at {i:?}"
        );
    }
    // Red is the desired quad only, not the whole figure.
    let red = fig3.pixels().filter(|p| is_red(p)).count();
    assert!(
        red < (fig3.width() * fig3.height() / 10) as usize,
        "{red} red pixels"
    );

    // Fig. 4 says where its threshold came from: the embedded sim config.
    let sim = Config::embedded_sim().unwrap();
    let [sx, sy] = sim.pixel_scale();
    let thr = sim.ibvs.convergence_px * (sx * sy).sqrt();
    assert!(
        fig4.contains("embedded sim config") && fig4.contains(&format!("{thr:.3} px")),
        "Fig. 4's legend does not name the threshold {thr:.3} px and its source"
    );

    // The first converged cycle is marked exactly when there is one.
    let converged = states
        .iter()
        .any(|s| s.mode() == ibvsd::telemetry::Mode::Converged);
    assert_eq!(fig4.contains("first converged"), converged);

    // --threshold overrides it and the legend says so.
    let out2 = dir("monitor-thr");
    let o = plot(csv, &out2, &["--threshold", "0.5"]);
    assert!(o.status.success(), "{}", text(&o));
    let svg = std::fs::read_to_string(out2.join("fig4_error.svg")).unwrap();
    assert!(
        svg.contains("0.500 px (--threshold)"),
        "--threshold not in the legend"
    );
}

#[test]
fn bad_inputs_are_clear_errors() {
    let d = dir("bad");
    let out = d.join("out");
    let check = |o: &Output, what: &str, needles: &[&str]| {
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(!o.status.success(), "{what}: succeeded\n{}", text(o));
        assert!(!err.contains("panicked"), "{what}: {err}");
        for n in needles {
            assert!(err.contains(n), "{what}: {n:?} not in {err:?}");
        }
    };
    let missing = d.join("missing.csv");
    check(
        &plot(&missing, &out, &[]),
        "missing CSV",
        &["missing.csv", "No such file"],
    );

    let wrong = d.join("wrong.csv");
    std::fs::write(&wrong, "a,b,c\n1,2,3\n").unwrap();
    check(
        &plot(&wrong, &out, &[]),
        "wrong header",
        &["wrong.csv", "header"],
    );

    let empty = d.join("empty.csv");
    std::fs::write(&empty, "").unwrap();
    check(
        &plot(&empty, &out, &[]),
        "empty CSV",
        &["empty.csv", "empty"],
    );

    let rowless = d.join("rowless.csv");
    std::fs::write(&rowless, format!("{}\n", header())).unwrap();
    check(
        &plot(&rowless, &out, &[]),
        "header only",
        &["rowless.csv", "no data rows"],
    );
    assert!(!out.exists(), "a failed plot created its output folder");

    let file = d.join("a-file");
    std::fs::write(&file, "x").unwrap();
    check(
        &plot(recorded(), &file, &[]),
        "--out a regular file",
        &["a-file", "not a folder"],
    );
    check(
        &plot(recorded(), &out, &["--threshold", "-1"]),
        "negative threshold",
        &["--threshold -1", "positive"],
    );
}

#[test]
fn run_plot_writes_the_figures_at_the_end_of_a_run() {
    let d = dir("run");
    let figs = d.join("figs");
    let o = ibvsd_run(&d, "run", &["--plot", figs.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("plots: 10 files in"), "{}", text(&o));
    // No --record: the CSV goes beside the figures.
    assert_eq!(read_file(&figs.join("run.csv")).unwrap().len(), 300);
    let (_, fig4) = check_figures(&figs);
    assert!(
        fig4.contains("config of this run"),
        "Fig. 4 does not name its threshold's source"
    );

    // A --plot that cannot be a folder is refused before the run.
    let file = d.join("a-file");
    std::fs::write(&file, "x").unwrap();
    let o = ibvsd_run(&d, "run-bad", &["--plot", file.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("not a folder"),
        "{}",
        text(&o)
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        !String::from_utf8_lossy(&o.stdout).contains("mode at the end"),
        "it ran first"
    );
}
