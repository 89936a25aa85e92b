//! `ibvs-monitor`: watch, record and check the daemon's telemetry (the
//! iceoryx2 service `ibvsd/state`, one `State` per control cycle).
//!
//! - `watch [--service S] [--rate HZ]`: one line per ~0.1 s with the newest
//!   sample (mode, ‖e‖, q, feature age, overruns, faults, samples lost).
//! - `record --out FILE.csv [--service S] [--duration S] [--count N]`:
//!   every sample to CSV (`ibvsd::telemetry::csv`, the format the daemon's
//!   `--record` writes); exits 0 after `--duration` seconds or `--count`
//!   samples or on SIGINT/SIGTERM, with a summary on stderr.
//! - `check FILE.csv`: reports breaks in the sequence numbers; exit 1 if any.
//! - `plot FILE.csv --out DIR [--threshold PX] [--image WxH]`: PNG and SVG
//!   of the paper's Figs 3 and 4 (corner trajectories, ‖e‖ on a log scale),
//!   the camera twist, the joint velocities and the mode
//!   (`ibvsd::telemetry::plot`).
//!
//! `watch` and `record` wait for the service if the daemon is not up yet
//! (`--wait S` bounds that). Exit codes: 0 ok, 1 failure or gaps found,
//! 2 usage (clap).

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use ibvsd::telemetry::csv::{CsvReader, CsvWriter, SequenceCheck};
use ibvsd::telemetry::{DEFAULT_SERVICE, Mode, State, Subscriber, TelemetryError};

/// Poll interval while the subscriber's buffer is empty. The buffer holds
/// seconds of samples, so this only bounds latency, not loss.
const POLL: Duration = Duration::from_millis(1);
/// How often `record` flushes the CSV (so a killed recorder loses little).
const FLUSH_EVERY: Duration = Duration::from_secs(1);

#[derive(Debug, Parser)]
#[command(
    name = "ibvs-monitor",
    version,
    about = "Watch, record and check ibvsd telemetry"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Print the newest sample about ten times a second.
    Watch {
        /// iceoryx2 service name.
        #[arg(long, default_value = DEFAULT_SERVICE)]
        service: String,
        /// Lines per second.
        #[arg(long, default_value_t = 10.0)]
        rate: f64,
        /// Give up if the service does not appear within S seconds.
        #[arg(long, value_name = "S")]
        wait: Option<f64>,
    },
    /// Record every sample to a CSV file.
    Record {
        /// Output file (truncated).
        #[arg(long)]
        out: PathBuf,
        /// iceoryx2 service name.
        #[arg(long, default_value = DEFAULT_SERVICE)]
        service: String,
        /// Stop after S seconds (counted from subscribing).
        #[arg(long, value_name = "S")]
        duration: Option<f64>,
        /// Stop after N samples.
        #[arg(long, value_name = "N")]
        count: Option<u64>,
        /// Give up if the service does not appear within S seconds.
        #[arg(long, value_name = "S")]
        wait: Option<f64>,
    },
    /// Check a recorded CSV for gaps in the sequence numbers.
    Check {
        /// The CSV file.
        file: PathBuf,
    },
    /// Plot a recorded CSV (PNG and SVG): the paper's Fig. 3 (corner
    /// trajectories) and Fig. 4 (error norm), camera twist, joint
    /// velocities, mode.
    Plot {
        /// The CSV file.
        file: PathBuf,
        /// Output folder (created if missing).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
        /// Convergence threshold to mark, px at the CSV's resolution
        /// (default: the embedded sim config's ibvs.convergence_px scaled
        /// to the detector's resolution).
        #[arg(long, value_name = "PX", allow_negative_numbers = true)]
        threshold: Option<f64>,
        /// Image size of the corners (default: the embedded sim config's
        /// detector resolution, 320x180).
        #[arg(long, value_name = "WxH")]
        image: Option<String>,
    },
}

fn seconds(what: &str, s: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(s)
        .ok()
        .with_context(|| format!("{what} {s} is not a non-negative number of seconds"))
}

fn main() -> ExitCode {
    // iceoryx2 logs to stderr itself; errors only unless IOX2_LOG_LEVEL says otherwise.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    let cli = Cli::parse();
    let r = match cli.cmd {
        Cmd::Watch {
            service,
            rate,
            wait,
        } => watch(&service, rate, wait),
        Cmd::Record {
            out,
            service,
            duration,
            count,
            wait,
        } => record(&out, &service, duration, count, wait),
        Cmd::Check { file } => check(&file),
        Cmd::Plot {
            file,
            out,
            threshold,
            image,
        } => plot(&file, &out, threshold, image.as_deref()),
    };
    match r {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// SIGINT/SIGTERM set the returned flag.
fn stop_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    ctrlc::set_handler(move || s.store(true, Ordering::Release))
        .context("installing the SIGINT/SIGTERM handler")?;
    Ok(stop)
}

/// Subscribe, waiting for the publisher to create the service.
fn subscribe(
    service: &str,
    wait: Option<f64>,
    stop: &AtomicBool,
) -> anyhow::Result<Option<Subscriber>> {
    let deadline = wait
        .map(|w| seconds("--wait", w))
        .transpose()?
        .map(|d| Instant::now() + d);
    let mut told = false;
    loop {
        match Subscriber::open(service) {
            Ok(s) => return Ok(Some(s)),
            Err(TelemetryError::NoService { .. }) => {
                if !told {
                    eprintln!("ibvs-monitor: waiting for service {service:?} ...");
                    told = true;
                }
                if deadline.is_some_and(|d| Instant::now() >= d) {
                    bail!("service {service:?} did not appear within --wait");
                }
                if stop.load(Ordering::Acquire) {
                    return Ok(None);
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => return Err(e.into()),
        }
    }
}

fn watch(service: &str, rate: f64, wait: Option<f64>) -> anyhow::Result<ExitCode> {
    if !(rate > 0.0 && rate.is_finite()) {
        bail!("--rate {rate} must be a positive number of lines per second");
    }
    let interval = seconds("--rate", 1.0 / rate)?;
    let stop = stop_flag()?;
    let Some(mut sub) = subscribe(service, wait, &stop)? else {
        return Ok(ExitCode::SUCCESS);
    };
    eprintln!("ibvs-monitor: watching {service:?}");
    let mut seq = SequenceCheck::new();
    let mut latest: Option<State> = None;
    let mut last_new = Instant::now();
    let mut next_line = Instant::now() + interval;
    while !stop.load(Ordering::Acquire) {
        let mut got = false;
        while let Some(s) = sub.receive()? {
            seq.push(s.sequence);
            latest = Some(s);
            got = true;
        }
        if got {
            last_new = Instant::now();
        }
        if Instant::now() >= next_line {
            next_line += interval;
            match &latest {
                Some(s) if last_new.elapsed() < interval * 2 => {
                    println!("{}", watch_line(s, seq.missing));
                }
                Some(s) => println!(
                    "no new samples for {:.1} s (last sequence {})",
                    last_new.elapsed().as_secs_f64(),
                    s.sequence
                ),
                None => println!("no samples yet"),
            }
        } else {
            std::thread::sleep(POLL.min(next_line.saturating_duration_since(Instant::now())));
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn watch_line(s: &State, lost: u64) -> String {
    let mode = match s.mode() {
        Mode::Idle => "idle",
        Mode::Servoing => "servoing",
        Mode::Converged => "converged",
        Mode::Holding => "holding",
        Mode::Fault => "FAULT",
    };
    let q = s.q.map(|x| format!("{x:+.3}")).join(" ");
    format!(
        "seq {:>9}  {:<9}  |e| {:>8.2} px  q [{q}]  age {:>6.3} s{}  overruns {}  faults {:#06x}  lost {lost}",
        s.sequence,
        mode,
        s.error_norm,
        s.feature_age,
        if s.features_valid != 0 {
            ""
        } else {
            " (invalid)"
        },
        s.overruns,
        s.faults,
    )
}

fn record(
    out: &Path,
    service: &str,
    duration: Option<f64>,
    count: Option<u64>,
    wait: Option<f64>,
) -> anyhow::Result<ExitCode> {
    let duration = duration.map(|d| seconds("--duration", d)).transpose()?;
    let stop = stop_flag()?;
    let mut csv = CsvWriter::create(out).with_context(|| format!("creating {}", out.display()))?;
    let Some(mut sub) = subscribe(service, wait, &stop)? else {
        csv.flush()?;
        return Ok(ExitCode::SUCCESS);
    };
    eprintln!(
        "ibvs-monitor: recording {service:?} to {} (buffer {} samples)",
        out.display(),
        sub.buffer_size()
    );
    let start = Instant::now();
    let mut last_flush = start;
    let mut seq = SequenceCheck::new();
    let write_err = |e| anyhow::Error::from(e).context(format!("writing {}", out.display()));
    'run: while !stop.load(Ordering::Acquire) {
        if duration.is_some_and(|d| start.elapsed() >= d) {
            break;
        }
        let mut got = false;
        while let Some(s) = sub.receive()? {
            csv.write_state(&s).map_err(write_err)?;
            seq.push(s.sequence);
            got = true;
            if count.is_some_and(|n| seq.rows >= n) {
                break 'run;
            }
        }
        if last_flush.elapsed() >= FLUSH_EVERY {
            csv.flush().map_err(write_err)?;
            last_flush = Instant::now();
        }
        if !got {
            std::thread::sleep(POLL);
        }
    }
    csv.flush().map_err(write_err)?;
    eprintln!(
        "ibvs-monitor: recorded {} samples to {} ({})",
        seq.rows,
        out.display(),
        describe(&seq)
    );
    Ok(ExitCode::SUCCESS)
}

fn describe(c: &SequenceCheck) -> String {
    match (c.first, c.last) {
        (Some(a), Some(b)) if c.is_contiguous() => format!("sequence {a}..={b}, no gaps"),
        (Some(a), Some(b)) => format!(
            "sequence {a}..{b}, {} breaks, {} samples missing",
            c.breaks, c.missing
        ),
        _ => "no samples".into(),
    }
}

fn check(file: &Path) -> anyhow::Result<ExitCode> {
    let mut c = SequenceCheck::new();
    for s in CsvReader::open(file)? {
        c.push(s?.sequence);
    }
    for g in &c.gaps {
        if g.is_backwards() {
            println!(
                "row {}: sequence {} after {} (repeat or step back)",
                g.row + 1,
                g.next,
                g.after
            );
        } else {
            println!(
                "row {}: gap after sequence {}: next {} ({} missing)",
                g.row + 1,
                g.after,
                g.next,
                g.missing()
            );
        }
    }
    if c.breaks as usize > c.gaps.len() {
        println!("... {} more breaks", c.breaks as usize - c.gaps.len());
    }
    println!("{}: {} samples, {}", file.display(), c.rows, describe(&c));
    Ok(if c.is_contiguous() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn image_size(s: &str) -> anyhow::Result<[u32; 2]> {
    let bad = || anyhow::anyhow!("--image {s:?}: expected WxH in pixels, e.g. 320x180");
    let (w, h) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let w: u32 = w.trim().parse().map_err(|_| bad())?;
    let h: u32 = h.trim().parse().map_err(|_| bad())?;
    if w == 0 || h == 0 {
        return Err(bad());
    }
    Ok([w, h])
}

fn plot(
    file: &Path,
    out: &Path,
    threshold: Option<f64>,
    image: Option<&str>,
) -> anyhow::Result<ExitCode> {
    use ibvsd::telemetry::plot::{PlotOptions, plot_csv};
    let sim = ibvsd::config::Config::embedded_sim().context("the embedded sim config")?;
    let image_size = match image {
        Some(s) => image_size(s)?,
        None => sim.camera.image_size(),
    };
    let (threshold_px, threshold_source) = match threshold {
        Some(t) if t.is_finite() && t > 0.0 => (t, "--threshold".to_string()),
        Some(t) => bail!("--threshold {t}: must be a positive number of pixels"),
        None => {
            let [sx, sy] = sim.pixel_scale();
            let scale = (sx * sy).sqrt();
            (
                sim.ibvs.convergence_px * scale,
                format!(
                    "embedded sim config: ibvs.convergence_px {} × pixel scale {scale}",
                    sim.ibvs.convergence_px
                ),
            )
        }
    };
    let opts = PlotOptions {
        image_size,
        threshold_px,
        threshold_source,
    };
    let start = Instant::now();
    let files = plot_csv(file, out, &opts)?;
    for f in &files {
        println!("{}", f.display());
    }
    eprintln!(
        "ibvs-monitor: wrote {} files to {} in {:.2} s",
        files.len(),
        out.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}
