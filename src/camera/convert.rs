//! Pure pixel conversions for the V4L2 source: YUYV and MJPEG to RGB, the
//! left-half crop of a side-by-side stereo frame, and an area-average
//! resize to the detector's input size.
//!
//! They are kept apart from the device code so that they can be tested on
//! fixed byte buffers on a machine without a camera. Every function writes
//! into a caller-owned buffer so the camera thread allocates once.

/// Why a conversion could not be done (sizes that do not fit, bad JPEG).
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum ConvertError {
    /// A buffer is shorter than the stated image size needs.
    #[error("{what}: need {need} bytes, got {got}")]
    BufferSize {
        /// Which buffer (source, destination).
        what: &'static str,
        /// Bytes needed.
        need: usize,
        /// Bytes given.
        got: usize,
    },
    /// An image size that cannot be handled (zero, odd YUYV width, stride too small).
    #[error("bad size: {0}")]
    Size(String),
    /// The JPEG decoder rejected the data.
    #[error("MJPEG decode failed: {0}")]
    Jpeg(String),
}

fn check_len(what: &'static str, need: usize, got: usize) -> Result<(), ConvertError> {
    if got < need {
        Err(ConvertError::BufferSize { what, need, got })
    } else {
        Ok(())
    }
}

#[inline]
fn clamp_u8(x: i32) -> u8 {
    x.clamp(0, 255) as u8
}

/// BT.601 limited-range ("studio swing", Y in 16..235, Cb/Cr in 16..240)
/// YCbCr to RGB, in the 8-bit fixed-point form of ITU-R BT.601 / the V4L2
/// documentation: R = 1.164 (Y−16) + 1.596 (Cr−128), etc. UVC webcams
/// (the ZED mini included) send limited range.
#[inline]
pub fn ycbcr601_to_rgb(y: u8, cb: u8, cr: u8) -> [u8; 3] {
    let c = 298 * (i32::from(y) - 16);
    let d = i32::from(cb) - 128;
    let e = i32::from(cr) - 128;
    [
        clamp_u8((c + 409 * e + 128) >> 8),
        clamp_u8((c - 100 * d - 208 * e + 128) >> 8),
        clamp_u8((c + 516 * d + 128) >> 8),
    ]
}

/// Convert the first `width` columns of a packed YUYV (Y0 U Y1 V) image to
/// tightly packed RGB.
///
/// `stride` is the source's bytes per line (V4L2 `bytesperline`, at least
/// `2 × width`); converting fewer columns than the source has is how the
/// left half of a side-by-side stereo frame is taken without converting the
/// right half. `width` must be even (YUYV shares chroma between pixel pairs).
pub fn yuyv_to_rgb(
    src: &[u8],
    width: u32,
    height: u32,
    stride: usize,
    dst: &mut [u8],
) -> Result<(), ConvertError> {
    let (w, h) = (width as usize, height as usize);
    if w == 0 || h == 0 {
        return Err(ConvertError::Size(format!(
            "YUYV {width}x{height} is empty"
        )));
    }
    if w % 2 != 0 {
        return Err(ConvertError::Size(format!("YUYV width {width} is odd")));
    }
    if stride < 2 * w {
        return Err(ConvertError::Size(format!(
            "YUYV stride {stride} < 2 x width {width}"
        )));
    }
    check_len("YUYV source", stride * (h - 1) + 2 * w, src.len())?;
    check_len("RGB destination", 3 * w * h, dst.len())?;
    for row in 0..h {
        let s = &src[row * stride..row * stride + 2 * w];
        let d = &mut dst[row * 3 * w..(row + 1) * 3 * w];
        for (quad, out) in s.chunks_exact(4).zip(d.chunks_exact_mut(6)) {
            let (y0, u, y1, v) = (quad[0], quad[1], quad[2], quad[3]);
            out[..3].copy_from_slice(&ycbcr601_to_rgb(y0, u, v));
            out[3..].copy_from_slice(&ycbcr601_to_rgb(y1, u, v));
        }
    }
    Ok(())
}

/// Copy the left half (`width / 2` columns) of a packed RGB image into
/// `dst`; returns the new width. The ZED mini sends left and right images
/// side by side; the left one is the calibrated camera.
pub fn crop_left_half(
    src: &[u8],
    width: u32,
    height: u32,
    dst: &mut [u8],
) -> Result<u32, ConvertError> {
    let (w, h) = (width as usize, height as usize);
    let half = w / 2;
    if half == 0 || h == 0 {
        return Err(ConvertError::Size(format!(
            "cannot take the left half of {width}x{height}"
        )));
    }
    check_len("RGB source", 3 * w * h, src.len())?;
    check_len("RGB destination", 3 * half * h, dst.len())?;
    for row in 0..h {
        dst[row * 3 * half..(row + 1) * 3 * half]
            .copy_from_slice(&src[row * 3 * w..row * 3 * w + 3 * half]);
    }
    Ok(half as u32)
}

/// Area-average (box filter with fractional pixel coverage) resize of a
/// packed RGB image. Each output pixel is the mean of the source area it
/// covers, which is what a camera with bigger pixels would have seen, so
/// downscaling does not alias fine texture into false edges.
pub fn resize_area(
    src: &[u8],
    src_size: [u32; 2],
    dst: &mut [u8],
    dst_size: [u32; 2],
) -> Result<(), ConvertError> {
    let [sw, sh] = src_size.map(|x| x as usize);
    let [dw, dh] = dst_size.map(|x| x as usize);
    if sw == 0 || sh == 0 || dw == 0 || dh == 0 {
        return Err(ConvertError::Size(format!(
            "resize {}x{} -> {}x{} has an empty side",
            sw, sh, dw, dh
        )));
    }
    check_len("RGB source", 3 * sw * sh, src.len())?;
    check_len("RGB destination", 3 * dw * dh, dst.len())?;
    if sw == dw && sh == dh {
        dst[..3 * sw * sh].copy_from_slice(&src[..3 * sw * sh]);
        return Ok(());
    }
    let sx = sw as f64 / dw as f64;
    let sy = sh as f64 / dh as f64;
    // Coverage of source index `i` by the interval [a, b).
    let cover = |i: usize, a: f64, b: f64| -> f64 {
        let lo = a.max(i as f64);
        let hi = b.min(i as f64 + 1.0);
        (hi - lo).max(0.0)
    };
    for oy in 0..dh {
        let (y0, y1) = (oy as f64 * sy, (oy + 1) as f64 * sy);
        let (ry0, ry1) = (y0.floor() as usize, (y1.ceil() as usize).min(sh));
        for ox in 0..dw {
            let (x0, x1) = (ox as f64 * sx, (ox + 1) as f64 * sx);
            let (rx0, rx1) = (x0.floor() as usize, (x1.ceil() as usize).min(sw));
            let mut acc = [0.0f64; 3];
            let mut wsum = 0.0;
            for y in ry0..ry1 {
                let wy = cover(y, y0, y1);
                if wy <= 0.0 {
                    continue;
                }
                let row = &src[y * 3 * sw..(y + 1) * 3 * sw];
                for x in rx0..rx1 {
                    let wgt = wy * cover(x, x0, x1);
                    let p = &row[3 * x..3 * x + 3];
                    acc[0] += wgt * f64::from(p[0]);
                    acc[1] += wgt * f64::from(p[1]);
                    acc[2] += wgt * f64::from(p[2]);
                    wsum += wgt;
                }
            }
            let o = &mut dst[3 * (oy * dw + ox)..3 * (oy * dw + ox) + 3];
            for c in 0..3 {
                o[c] = (acc[c] / wsum).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    Ok(())
}

/// Decode one MJPEG frame (a baseline JPEG, possibly without Huffman
/// tables, as UVC cameras send it: the decoder then uses the standard
/// tables) into RGB. `dst` is resized to fit; returns `[width, height]`.
pub fn mjpeg_to_rgb(jpeg: &[u8], dst: &mut Vec<u8>) -> Result<[u32; 2], ConvertError> {
    use image::ImageDecoder;
    // zune-jpeg (behind `image`) supplies the standard tables only for
    // frames that carry the AVI1 APP0 marker; not every camera writes it.
    // Mark table-less frames ourselves (a 9-byte APP0 after SOI).
    let patched;
    let jpeg = if needs_avi1_marker(jpeg) {
        let mut v = Vec::with_capacity(jpeg.len() + 9);
        v.extend_from_slice(&jpeg[..2]);
        v.extend_from_slice(&[0xff, 0xe0, 0x00, 0x07, b'A', b'V', b'I', b'1', 0]);
        v.extend_from_slice(&jpeg[2..]);
        patched = v;
        &patched[..]
    } else {
        jpeg
    };
    let dec = image::codecs::jpeg::JpegDecoder::new(std::io::Cursor::new(jpeg))
        .map_err(|e| ConvertError::Jpeg(e.to_string()))?;
    let (w, h) = dec.dimensions();
    if w == 0 || h == 0 {
        return Err(ConvertError::Size(format!("MJPEG frame is {w}x{h}")));
    }
    let color = dec.color_type();
    let n = w as usize * h as usize;
    match color {
        image::ColorType::Rgb8 => {
            dst.resize(3 * n, 0);
            dec.read_image(dst)
                .map_err(|e| ConvertError::Jpeg(e.to_string()))?;
        }
        image::ColorType::L8 => {
            // Decode in place at the front of the buffer, then expand
            // grey to RGB from the back so nothing is overwritten early.
            dst.resize(3 * n, 0);
            dec.read_image(&mut dst[..n])
                .map_err(|e| ConvertError::Jpeg(e.to_string()))?;
            for i in (0..n).rev() {
                let g = dst[i];
                dst[3 * i..3 * i + 3].fill(g);
            }
        }
        other => {
            return Err(ConvertError::Jpeg(format!(
                "unsupported JPEG colour type {other:?}"
            )));
        }
    }
    Ok([w, h])
}

/// True for a JPEG with no Huffman table (DHT) before its first scan and no
/// AVI1 marker, i.e. one that only decodes with the standard tables.
fn needs_avi1_marker(jpeg: &[u8]) -> bool {
    if jpeg.len() < 4 || jpeg[0] != 0xff || jpeg[1] != 0xd8 {
        return false; // not a JPEG: let the decoder say so
    }
    let mut i = 2;
    while i + 4 <= jpeg.len() && jpeg[i] == 0xff {
        let marker = jpeg[i + 1];
        let len = usize::from(jpeg[i + 2]) << 8 | usize::from(jpeg[i + 3]);
        match marker {
            0xc4 => return false,
            0xda => return true,
            0xe0 if jpeg.get(i + 4..i + 9) == Some(b"AVI1\0") => return false,
            _ => {}
        }
        i += 2 + len;
    }
    false
}
