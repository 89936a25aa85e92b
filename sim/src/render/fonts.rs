//! Fonts of renderer v4's text prints: Debian's `fonts-dejavu-core`
//! (Bitstream Vera licence, free to use and redistribute), read from the
//! system and pinned by SHA-1 so a frozen test set renders the same glyphs
//! everywhere. A missing or different file is a clear error naming the
//! file and the package that ships it.

use std::path::PathBuf;
use std::sync::OnceLock;

use ab_glyph::{Font as _, FontVec, PxScale, ScaleFont as _, point};

use super::look::Font;

/// Where Debian installs the fonts.
pub const FONT_DIR: &str = "/usr/share/fonts/truetype/dejavu";

/// Why a font could not be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FontError {
    /// The file is not there.
    #[error(
        "font {path}: {reason} (install Debian's fonts-dejavu-core: apt-get install fonts-dejavu-core)"
    )]
    Missing {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        reason: String,
    },
    /// The file is not the pinned one.
    #[error(
        "font {path} has SHA-1 {got}, the renderer pins {want} (fonts-dejavu-core 2.37): a different font would change the test sets' pixels"
    )]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// Its SHA-1.
        got: String,
        /// The pinned SHA-1.
        want: &'static str,
    },
    /// The file does not parse as a TrueType font.
    #[error("font {path}: not a usable TrueType font")]
    Invalid {
        /// The file.
        path: PathBuf,
    },
}

/// File name and SHA-1 of each font.
fn file(font: Font) -> (&'static str, &'static str) {
    match font {
        Font::Sans => ("DejaVuSans.ttf", "f5a7e08c9bcae20246bbe86ad3e767c9de62feb0"),
        Font::SansBold => (
            "DejaVuSans-Bold.ttf",
            "1fb1f0002099b22abb2e79e6c64a6a72640cb750",
        ),
        Font::SansMono => (
            "DejaVuSansMono.ttf",
            "6da00f9c99451def11071f62b1a4b58b7741606f",
        ),
        Font::Serif => (
            "DejaVuSerif.ttf",
            "f10e7deba03460b8cdb699b637f4a8275d2de181",
        ),
        Font::SerifBold => (
            "DejaVuSerif-Bold.ttf",
            "291b520576f8acbc600ed4f5fcf81a9a3776af52",
        ),
    }
}

const ALL: [Font; 5] = [
    Font::Sans,
    Font::SansBold,
    Font::SansMono,
    Font::Serif,
    Font::SerifBold,
];

fn load(font: Font) -> Result<FontVec, FontError> {
    let (name, want) = file(font);
    let path = PathBuf::from(FONT_DIR).join(name);
    let bytes = std::fs::read(&path).map_err(|e| FontError::Missing {
        path: path.clone(),
        reason: e.to_string(),
    })?;
    let got = sha1_smol::Sha1::from(&bytes).digest().to_string();
    if got != want {
        return Err(FontError::Mismatch { path, got, want });
    }
    FontVec::try_from_vec(bytes).map_err(|_| FontError::Invalid { path })
}

/// The font, loaded and checked once per process.
pub fn get(font: Font) -> Result<&'static FontVec, FontError> {
    static FONTS: OnceLock<Vec<Result<FontVec, FontError>>> = OnceLock::new();
    let all = FONTS.get_or_init(|| ALL.iter().map(|f| load(*f)).collect());
    let i = ALL.iter().position(|f| *f == font).unwrap_or(0);
    all[i].as_ref().map_err(Clone::clone)
}

/// Coverage (0–1) of `text` set in `font` with cap height `cap_px`
/// pixels: a `w × h` mask, row-major, with a margin of `cap_px / 4`.
pub fn rasterise(font: &FontVec, text: &str, cap_px: f32) -> (usize, usize, Vec<f32>) {
    // The em is about 1.4 cap heights in DejaVu.
    let scale = PxScale::from(cap_px * 1.4);
    let sf = font.as_scaled(scale);
    let margin = (cap_px / 4.0).ceil();
    let mut x = margin;
    let mut glyphs = Vec::new();
    let mut prev = None;
    for c in text.chars() {
        let id = sf.glyph_id(c);
        if let Some(p) = prev {
            x += sf.kern(p, id);
        }
        glyphs.push(id.with_scale_and_position(scale, point(x, margin + sf.ascent())));
        x += sf.h_advance(id);
        prev = Some(id);
    }
    let w = (x + margin).ceil().max(1.0) as usize;
    let h = (sf.ascent() - sf.descent() + 2.0 * margin).ceil().max(1.0) as usize;
    let mut mask = vec![0.0f32; w * h];
    for g in glyphs {
        if let Some(o) = font.outline_glyph(g) {
            let b = o.px_bounds();
            o.draw(|gx, gy, c| {
                let (px, py) = (
                    b.min.x as i64 + i64::from(gx),
                    b.min.y as i64 + i64::from(gy),
                );
                if px >= 0 && py >= 0 && (px as usize) < w && (py as usize) < h {
                    let m = &mut mask[py as usize * w + px as usize];
                    *m = (*m + c).min(1.0);
                }
            });
        }
    }
    (w, h, mask)
}
