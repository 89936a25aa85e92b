//! V4L2 camera source (the ZED mini, or any UVC camera) through the `v4l`
//! crate: an MMAP stream of YUYV or MJPEG buffers, converted to RGB, the
//! left image cropped from side-by-side stereo, and resized to the size the
//! detector wants.
//!
//! The pixel work is in [`super::convert`]; this module only talks to the
//! device. `MmapStream::next()` hands back the whole mapped buffer, so every
//! buffer is sliced to `bytesused` before it is decoded (an MJPEG frame is
//! much shorter than the buffer; trailing garbage would confuse a decoder).

use std::io;
use std::path::PathBuf;
use std::time::Duration;

use v4l::buffer::{Flags, Type};
use v4l::io::mmap::Stream;
use v4l::io::traits::CaptureStream;
use v4l::video::Capture;
use v4l::{Device, FourCC};

use super::convert::{self, ConvertError};
use super::{Camera, CameraError, Frame};

/// Pixel format requested from the device.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelFormat {
    /// Packed 4:2:2 Y0 U Y1 V, BT.601 limited range.
    Yuyv,
    /// Motion JPEG (one baseline JPEG per buffer).
    Mjpeg,
}

impl PixelFormat {
    fn fourcc(self) -> FourCC {
        match self {
            Self::Yuyv => FourCC::new(b"YUYV"),
            Self::Mjpeg => FourCC::new(b"MJPG"),
        }
    }
}

/// How to open and read a V4L2 device.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct V4l2Config {
    /// Device node, e.g. `/dev/video0`.
    pub device: PathBuf,
    /// Requested capture width (the full side-by-side width for stereo).
    pub width: u32,
    /// Requested capture height.
    pub height: u32,
    /// Requested pixel format.
    pub format: PixelFormat,
    /// Requested frame rate (frames per second); 0 leaves the driver's.
    pub fps: u32,
    /// Keep only the left half (side-by-side stereo such as the ZED mini).
    pub left_half: bool,
    /// Size delivered to the caller (area-average resize); `None` keeps the
    /// (cropped) capture size.
    pub output_size: Option<[u32; 2]>,
    /// How long `grab` waits for a frame before [`CameraError::Timeout`].
    pub timeout: Duration,
    /// Number of MMAP buffers.
    pub buffers: u32,
}

impl Default for V4l2Config {
    /// The paper's ZED mini: 2560×720 side by side, left half 1280×720,
    /// scaled to the network's 320×180.
    fn default() -> Self {
        Self {
            device: PathBuf::from("/dev/video0"),
            width: 2560,
            height: 720,
            format: PixelFormat::Yuyv,
            fps: 30,
            left_half: true,
            output_size: Some([320, 180]),
            timeout: Duration::from_millis(500),
            buffers: 4,
        }
    }
}

/// A streaming V4L2 capture device.
pub struct V4l2Camera {
    // Field order matters: the stream (which unmaps its buffers and stops
    // streaming on drop) goes before the device handle it was made from.
    stream: Stream<'static>,
    _device: Device,
    name: String,
    format: PixelFormat,
    /// Negotiated capture size and bytes per line.
    capture: [u32; 2],
    stride: usize,
    left_half: bool,
    out_size: [u32; 2],
    timeout: Duration,
    /// Scratch: full decoded frame, and the cropped one.
    rgb_full: Vec<u8>,
    rgb_crop: Vec<u8>,
}

impl std::fmt::Debug for V4l2Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("V4l2Camera")
            .field("name", &self.name)
            .field("format", &self.format)
            .field("capture", &self.capture)
            .field("left_half", &self.left_half)
            .field("out_size", &self.out_size)
            .finish_non_exhaustive()
    }
}

impl V4l2Camera {
    /// Open the device, negotiate the format and start an MMAP stream.
    /// A missing or unusable device gives [`CameraError::Open`] naming the
    /// path; a driver that substitutes another pixel format is refused
    /// rather than misdecoded.
    pub fn open(cfg: &V4l2Config) -> Result<Self, CameraError> {
        let name = cfg.device.display().to_string();
        let open_err = |what: &str, e: io::Error| CameraError::Open {
            source_name: name.clone(),
            reason: format!("{what}: {e}"),
        };
        if cfg.buffers == 0 || cfg.timeout.is_zero() {
            return Err(CameraError::Open {
                source_name: name.clone(),
                reason: "buffers and timeout must be positive".into(),
            });
        }
        let device = Device::with_path(&cfg.device).map_err(|e| open_err("open", e))?;
        let mut fmt = device.format().map_err(|e| open_err("VIDIOC_G_FMT", e))?;
        fmt.width = cfg.width;
        fmt.height = cfg.height;
        fmt.fourcc = cfg.format.fourcc();
        let fmt = device
            .set_format(&fmt)
            .map_err(|e| open_err("VIDIOC_S_FMT", e))?;
        if fmt.fourcc != cfg.format.fourcc() {
            return Err(CameraError::Open {
                source_name: name,
                reason: format!(
                    "asked for {} but the driver gave {}",
                    cfg.format.fourcc(),
                    fmt.fourcc
                ),
            });
        }
        if cfg.fps > 0 {
            // A driver that cannot set the rate still streams: not fatal.
            if let Err(e) = device.set_params(&v4l::video::capture::Parameters::with_fps(cfg.fps)) {
                tracing::warn!(device = %name, error = %e, "cannot set frame rate");
            }
        }
        let capture = [fmt.width, fmt.height];
        let cropped = if cfg.left_half {
            [capture[0] / 2, capture[1]]
        } else {
            capture
        };
        if cropped[0] == 0 || cropped[1] == 0 {
            return Err(CameraError::Open {
                source_name: name,
                reason: format!("driver gave an unusable size {}x{}", capture[0], capture[1]),
            });
        }
        let out_size = cfg.output_size.unwrap_or(cropped);
        let mut stream = Stream::with_buffers(&device, Type::VideoCapture, cfg.buffers)
            .map_err(|e| open_err("VIDIOC_REQBUFS/mmap", e))?;
        stream.set_timeout(cfg.timeout);
        let stride = if fmt.stride > 0 {
            fmt.stride as usize
        } else {
            2 * capture[0] as usize
        };
        tracing::info!(device = %name, width = capture[0], height = capture[1],
            fourcc = %fmt.fourcc, "V4L2 stream ready");
        Ok(Self {
            stream,
            _device: device,
            name,
            format: cfg.format,
            capture,
            stride,
            left_half: cfg.left_half,
            out_size,
            timeout: cfg.timeout,
            rgb_full: Vec::new(),
            rgb_crop: Vec::new(),
        })
    }

    fn bad(&self, e: ConvertError) -> CameraError {
        CameraError::BadFrame {
            source_name: self.name.clone(),
            reason: e.to_string(),
        }
    }
}

/// The capture time of a buffer on `CLOCK_MONOTONIC` (the daemon's shared
/// clock) when the driver stamps buffers with it, else the dequeue time.
fn buffer_stamp(meta: &v4l::buffer::Metadata) -> Duration {
    let kind = meta.flags & Flags::TIMESTAMP_MASK;
    let (s, us) = (meta.timestamp.sec, meta.timestamp.usec);
    if kind == Flags::TIMESTAMP_MONOTONIC && s >= 0 && us >= 0 && (s, us) != (0, 0) {
        Duration::from_secs(s as u64) + Duration::from_micros(us as u64)
    } else {
        ibvs_sim::TimeSource::now(&crate::clock::MonotonicClock)
    }
}

impl Camera for V4l2Camera {
    fn grab(&mut self, frame: &mut Frame) -> Result<(), CameraError> {
        let (buf, meta) = match CaptureStream::next(&mut self.stream) {
            Ok(x) => x,
            Err(e) if e.kind() == io::ErrorKind::TimedOut => {
                return Err(CameraError::Timeout {
                    source_name: self.name.clone(),
                    timeout: self.timeout,
                });
            }
            Err(e) => {
                return Err(CameraError::BadFrame {
                    source_name: self.name.clone(),
                    reason: format!("VIDIOC_DQBUF: {e}"),
                });
            }
        };
        let used = (meta.bytesused as usize).min(buf.len());
        let data = &buf[..used];
        let stamp = buffer_stamp(meta);
        let seq = u64::from(meta.sequence);
        if meta.flags.contains(Flags::ERROR) {
            return Err(CameraError::BadFrame {
                source_name: self.name.clone(),
                reason: format!("driver flagged buffer {seq} as corrupt"),
            });
        }
        // Decode (and crop) into `rgb_crop`, of size `size`.
        let [cw, ch] = self.capture;
        let size = match self.format {
            PixelFormat::Yuyv => {
                // Crop by converting only the left columns of each line.
                let w = if self.left_half { (cw / 2) & !1 } else { cw };
                self.rgb_crop.resize(3 * w as usize * ch as usize, 0);
                convert::yuyv_to_rgb(data, w, ch, self.stride, &mut self.rgb_crop).map_err(
                    |e| CameraError::BadFrame {
                        source_name: self.name.clone(),
                        reason: e.to_string(),
                    },
                )?;
                [w, ch]
            }
            PixelFormat::Mjpeg => {
                let [w, h] =
                    convert::mjpeg_to_rgb(data, &mut self.rgb_full).map_err(|e| self.bad(e))?;
                if self.left_half {
                    self.rgb_crop.resize(3 * (w / 2) as usize * h as usize, 0);
                    let hw = convert::crop_left_half(&self.rgb_full, w, h, &mut self.rgb_crop)
                        .map_err(|e| self.bad(e))?;
                    [hw, h]
                } else {
                    std::mem::swap(&mut self.rgb_full, &mut self.rgb_crop);
                    [w, h]
                }
            }
        };
        frame.reshape(self.out_size[0], self.out_size[1]);
        convert::resize_area(&self.rgb_crop, size, &mut frame.rgb, self.out_size)
            .map_err(|e| self.bad(e))?;
        frame.stamp = stamp;
        frame.seq = seq;
        Ok(())
    }

    fn size(&self) -> [u32; 2] {
        self.out_size
    }

    fn name(&self) -> &str {
        &self.name
    }
}
