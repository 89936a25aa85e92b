//! Recorded frames: the daemon's frame recorder writes a folder of PNGs
//! plus `timestamps.csv`, and the replay source plays such a folder back
//! bit-exact with its original stamps.
//!
//! Format (one folder per recording):
//! - `timestamps.csv`: header `seq,stamp_ns,file`, then one line per frame:
//!   the source's sequence number, the capture stamp in nanoseconds on the
//!   daemon's monotonic clock, and the PNG's file name relative to the
//!   folder (e.g. `00000042.png`);
//! - the PNGs: 8-bit RGB, all of one size.
//!
//! Replay returns frames as fast as they are asked for (no pacing): the
//! stamps carry the timing. When looping, each pass adds the recording's
//! span plus one frame interval to the stamps so they keep increasing.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

use super::{Camera, CameraError, Frame};

/// Name of the index file in a recording folder.
pub const TIMESTAMPS_FILE: &str = "timestamps.csv";
const HEADER: &str = "seq,stamp_ns,file";

/// Why a frame could not be recorded.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file or folder could not be written.
    #[error("frame recorder: {path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The PNG encoder failed or the frame is inconsistent.
    #[error("frame recorder: {path}: {reason}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
}

/// Writes frames as a replayable recording.
#[derive(Debug)]
pub struct FrameRecorder {
    dir: PathBuf,
    csv: BufWriter<File>,
    count: u64,
}

impl FrameRecorder {
    /// Create `dir` (and parents) and start `timestamps.csv` in it.
    pub fn create(dir: &Path) -> Result<Self, RecordError> {
        let io = |path: &Path| {
            let path = path.to_owned();
            move |source| RecordError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let csv_path = dir.join(TIMESTAMPS_FILE);
        let mut csv = BufWriter::new(File::create(&csv_path).map_err(io(&csv_path))?);
        writeln!(csv, "{HEADER}").map_err(io(&csv_path))?;
        csv.flush().map_err(io(&csv_path))?;
        Ok(Self {
            dir: dir.to_owned(),
            csv,
            count: 0,
        })
    }

    /// Write `frame` as `<seq:08>.png` and append its index line (flushed,
    /// so a crash loses at most the frame being written). Returns the path.
    pub fn record(&mut self, frame: &Frame) -> Result<PathBuf, RecordError> {
        let file = format!("{:08}.png", frame.seq);
        let path = self.dir.join(&file);
        let expected = 3 * frame.width as usize * frame.height as usize;
        if frame.rgb.len() != expected || frame.width == 0 || frame.height == 0 {
            return Err(RecordError::Encode {
                path,
                reason: format!(
                    "frame {}×{} holds {} bytes, expected {expected}",
                    frame.width,
                    frame.height,
                    frame.rgb.len()
                ),
            });
        }
        image::save_buffer(
            &path,
            &frame.rgb,
            frame.width,
            frame.height,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| RecordError::Encode {
            path: path.clone(),
            reason: e.to_string(),
        })?;
        let csv_path = self.dir.join(TIMESTAMPS_FILE);
        let io = |source| RecordError::Io {
            path: csv_path.clone(),
            source,
        };
        writeln!(
            self.csv,
            "{},{},{}",
            frame.seq,
            frame.stamp.as_nanos(),
            file
        )
        .map_err(io)?;
        self.csv.flush().map_err(io)?;
        self.count += 1;
        Ok(path)
    }

    /// Frames written so far.
    pub fn len(&self) -> u64 {
        self.count
    }

    /// True before the first frame.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }
}

#[derive(Debug, Clone)]
struct Entry {
    seq: u64,
    stamp: Duration,
    file: String,
}

/// Plays back a recording folder.
#[derive(Debug)]
pub struct ReplayCamera {
    name: String,
    dir: PathBuf,
    entries: Vec<Entry>,
    pos: usize,
    looping: bool,
    size: [u32; 2],
    loop_offset: Duration,
    passes: u64,
}

impl ReplayCamera {
    /// Open a recording folder; `looping` restarts at the end instead of
    /// returning `EndOfStream`.
    pub fn open(dir: &Path, looping: bool) -> Result<Self, CameraError> {
        let name = format!("replay:{}", dir.display());
        let open = |reason: String| CameraError::Open {
            source_name: name.clone(),
            reason,
        };
        let csv_path = dir.join(TIMESTAMPS_FILE);
        let text = std::fs::read_to_string(&csv_path)
            .map_err(|e| open(format!("{}: {e}", csv_path.display())))?;
        let mut lines = text.lines().enumerate();
        match lines.next() {
            Some((_, h)) if h.trim() == HEADER => {}
            other => {
                return Err(open(format!(
                    "{}: line 1 is {:?}, expected header {HEADER:?}",
                    csv_path.display(),
                    other.map(|(_, l)| l).unwrap_or("")
                )));
            }
        }
        let mut entries = Vec::new();
        for (n, line) in lines {
            if line.trim().is_empty() {
                continue;
            }
            let bad = |what: &str| {
                open(format!(
                    "{}: line {}: {what}: {line:?}",
                    csv_path.display(),
                    n + 1
                ))
            };
            let mut f = line.splitn(3, ',');
            let seq = f
                .next()
                .and_then(|s| s.trim().parse().ok())
                .ok_or_else(|| bad("bad seq"))?;
            let ns: u64 = f
                .next()
                .and_then(|s| s.trim().parse().ok())
                .ok_or_else(|| bad("bad stamp_ns"))?;
            let file = f
                .next()
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty())
                .ok_or_else(|| bad("missing file"))?;
            if file.contains('/') || file.contains("..") {
                return Err(bad("file must be a plain name inside the folder"));
            }
            entries.push(Entry {
                seq,
                stamp: Duration::from_nanos(ns),
                file,
            });
        }
        let first = entries
            .first()
            .ok_or_else(|| open(format!("{}: no frames", csv_path.display())))?;
        let first_path = dir.join(&first.file);
        let (w, h) = image::image_dimensions(&first_path).map_err(|e| CameraError::BadFrame {
            source_name: name.clone(),
            reason: format!("{}: {e}", first_path.display()),
        })?;
        Ok(Self {
            name,
            dir: dir.to_owned(),
            entries,
            pos: 0,
            looping,
            size: [w, h],
            loop_offset: Duration::ZERO,
            passes: 0,
        })
    }

    /// Number of frames in the recording.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// True for an empty recording (never: `open` refuses those).
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

impl Camera for ReplayCamera {
    fn grab(&mut self, frame: &mut Frame) -> Result<(), CameraError> {
        if self.pos >= self.entries.len() {
            if !self.looping {
                return Err(CameraError::EndOfStream {
                    source_name: self.name.clone(),
                });
            }
            let (first, last) = (
                self.entries[0].stamp,
                self.entries[self.entries.len() - 1].stamp,
            );
            let step = if self.entries.len() > 1 {
                (last - first) / (self.entries.len() as u32 - 1)
            } else {
                Duration::from_millis(33)
            };
            self.loop_offset += (last - first) + step;
            self.passes += 1;
            self.pos = 0;
        }
        let e = &self.entries[self.pos];
        self.pos += 1;
        let path = self.dir.join(&e.file);
        let bad = |reason: String| CameraError::BadFrame {
            source_name: self.name.clone(),
            reason: format!("{}: {reason}", path.display()),
        };
        let img = image::open(&path)
            .map_err(|err| bad(err.to_string()))?
            .into_rgb8();
        if [img.width(), img.height()] != self.size {
            return Err(bad(format!(
                "size {}×{} differs from the recording's {}×{}",
                img.width(),
                img.height(),
                self.size[0],
                self.size[1]
            )));
        }
        frame.reshape(self.size[0], self.size[1]);
        frame.rgb.copy_from_slice(img.as_raw());
        frame.stamp = e.stamp + self.loop_offset;
        frame.seq = e.seq + self.passes * self.entries.len() as u64;
        Ok(())
    }

    fn size(&self) -> [u32; 2] {
        self.size
    }

    fn name(&self) -> &str {
        &self.name
    }
}
