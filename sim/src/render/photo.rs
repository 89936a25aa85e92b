//! Real photographs as table and distractor surfaces.
//!
//! The procedural tables and objects of [`super::scene`] are one renderer's
//! idea of the world; a detector trained only on them learns that renderer.
//! A [`PhotoBank`] is a folder of ordinary photographs (wallpapers, the
//! sample images that ship with scikit-image, the user's own shots of the
//! real bench) that a scene can use as its table top or print on its
//! distractors (magazines, photo prints, phone screens), so training images
//! carry real-world texture statistics.
//!
//! Scenes name photos by file name ([`super::scene::PhotoRef`]), so a scene
//! stored with a dataset is reproduced by any bank holding the same files.
//! A bank is loaded once (every photo is resampled to
//! [`PHOTO_SIDE`]² texels and converted to linear RGB) and shared by every
//! scene built from it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::texture::Texture;

/// Side of a bank photo in texels (a power of two: the table wraps by mask).
pub const PHOTO_SIDE: usize = 512;

/// Why a photo bank could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum PhotoError {
    /// The folder could not be listed.
    #[error("photo bank {}: {source}", dir.display())]
    Dir {
        /// The folder.
        dir: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A file could not be decoded as an image.
    #[error("photo {}: {source}", file.display())]
    Decode {
        /// The file.
        file: PathBuf,
        /// Why.
        source: image::ImageError,
    },
    /// The folder holds no PNG or JPEG file.
    #[error("photo bank {} holds no .png/.jpg/.jpeg file", dir.display())]
    Empty {
        /// The folder.
        dir: PathBuf,
    },
    /// A photo smaller than 16 × 16 pixels (nothing to texture with).
    #[error("photo {} is {w}×{h} pixels, smaller than 16×16", file.display())]
    TooSmall {
        /// The file.
        file: PathBuf,
        /// Width.
        w: u32,
        /// Height.
        h: u32,
    },
}

/// Photos by file name, each a [`PHOTO_SIDE`]² linear-RGB texture.
#[derive(Debug, Clone, Default)]
pub struct PhotoBank {
    photos: BTreeMap<String, Arc<Texture>>,
}

impl PhotoBank {
    /// Load every `.png`, `.jpg` and `.jpeg` file of `dir` (not recursive).
    /// Each photo is centre-cropped to a square and resampled to
    /// [`PHOTO_SIDE`]²; a file that does not decode is an error naming it.
    pub fn load(dir: &Path) -> Result<Self, PhotoError> {
        let rd = std::fs::read_dir(dir).map_err(|source| PhotoError::Dir {
            dir: dir.to_owned(),
            source,
        })?;
        let mut files = Vec::new();
        for e in rd {
            let e = e.map_err(|source| PhotoError::Dir {
                dir: dir.to_owned(),
                source,
            })?;
            let p = e.path();
            let ext = p
                .extension()
                .and_then(|x| x.to_str())
                .map(str::to_ascii_lowercase);
            if matches!(ext.as_deref(), Some("png" | "jpg" | "jpeg")) && p.is_file() {
                files.push(p);
            }
        }
        if files.is_empty() {
            return Err(PhotoError::Empty {
                dir: dir.to_owned(),
            });
        }
        files.sort();
        let mut bank = Self::default();
        for f in files {
            let img = image::open(&f)
                .map_err(|source| PhotoError::Decode {
                    file: f.clone(),
                    source,
                })?
                .into_rgb8();
            let name = f
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or_default()
                .to_owned();
            bank.insert(name, &img)
                .map_err(|(w, h)| PhotoError::TooSmall {
                    file: f.clone(),
                    w,
                    h,
                })?;
        }
        Ok(bank)
    }

    /// Add (or replace) a photo under `name`; `Err((w, h))` if it is
    /// smaller than 16 × 16.
    pub fn insert(&mut self, name: String, img: &image::RgbImage) -> Result<(), (u32, u32)> {
        let (w, h) = img.dimensions();
        if w < 16 || h < 16 {
            return Err((w, h));
        }
        let s = w.min(h);
        let crop = image::imageops::crop_imm(img, (w - s) / 2, (h - s) / 2, s, s).to_image();
        let side = PHOTO_SIDE as u32;
        let sq = image::imageops::resize(&crop, side, side, image::imageops::FilterType::Triangle);
        let lut: [f32; 256] = std::array::from_fn(|v| srgb_to_linear(v as f32 / 255.0));
        let tex = Texture::generate(PHOTO_SIDE, PHOTO_SIDE, |x, y| {
            let p = sq.get_pixel(x as u32, y as u32).0;
            [
                lut[p[0] as usize],
                lut[p[1] as usize],
                lut[p[2] as usize],
                0.0,
            ]
        });
        self.photos.insert(name, Arc::new(tex));
        Ok(())
    }

    /// File names, sorted (the order random scene draws index into).
    pub fn names(&self) -> Vec<&str> {
        self.photos.keys().map(String::as_str).collect()
    }

    /// Number of photos.
    pub fn len(&self) -> usize {
        self.photos.len()
    }

    /// Whether the bank holds no photo.
    pub fn is_empty(&self) -> bool {
        self.photos.is_empty()
    }

    pub(crate) fn get(&self, name: &str) -> Option<&Arc<Texture>> {
        self.photos.get(name)
    }
}

/// The sRGB transfer function, inverted (photos are sRGB-encoded; the
/// renderer works in linear light).
fn srgb_to_linear(c: f32) -> f32 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// A table texture from a photo: mirrored into a 2 × 2 tile, so that it
/// wraps without a seam (a seam would be a long straight edge, a false
/// corner cue), with the photo's colours scaled by `tint` (per channel).
pub(crate) fn table_texture(photo: &Texture, tint: [f32; 3]) -> Texture {
    let (w, h) = (photo.w, photo.h);
    Texture::generate(2 * w, 2 * h, |x, y| {
        let (x, y) = (x as usize, y as usize);
        let mx = if x < w { x } else { 2 * w - 1 - x };
        let my = if y < h { y } else { 2 * h - 1 - y };
        let t = photo.texel(mx, my);
        [t[0] * tint[0], t[1] * tint[1], t[2] * tint[2], 0.0]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gradient(w: u32, h: u32) -> image::RgbImage {
        image::RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([(x * 255 / (w - 1)) as u8, (y * 255 / (h - 1)) as u8, 128])
        })
    }

    #[test]
    fn insert_crops_to_a_square_and_linearises() {
        let mut b = PhotoBank::default();
        b.insert("g.png".into(), &gradient(300, 200)).unwrap();
        let t = b.get("g.png").unwrap();
        assert_eq!((t.w, t.h), (PHOTO_SIDE, PHOTO_SIDE));
        // Blue is sRGB 128 everywhere: linear ≈ 0.216 (8-bit sqrt code error < 1 %).
        let v = t.texel(100, 300)[2];
        assert!((v - 0.2158).abs() < 0.004, "{v}");
        // Red grows left to right, green top to bottom.
        assert!(t.texel(500, 10)[0] > t.texel(10, 10)[0] + 0.3);
        assert!(t.texel(10, 500)[1] > t.texel(10, 10)[1] + 0.3);
        assert_eq!(b.insert("tiny".into(), &gradient(8, 40)), Err((8, 40)));
    }

    #[test]
    fn mirrored_table_texture_has_no_seam() {
        let mut b = PhotoBank::default();
        b.insert("g.png".into(), &gradient(64, 64)).unwrap();
        let t = table_texture(b.get("g.png").unwrap(), [1.0, 0.5, 1.0]);
        let s = PHOTO_SIDE;
        assert_eq!((t.w, t.h), (2 * s, 2 * s));
        // Across the wrap (last column → first) and the mirror line the
        // neighbours are equal texels.
        for y in [0, 77, 2 * s - 1] {
            assert_eq!(t.texel(2 * s - 1, y), t.texel(0, y));
            assert_eq!(t.texel(s - 1, y), t.texel(s, y));
        }
        let g = b.get("g.png").unwrap().texel(3, 200)[1] * 0.5;
        assert!((t.texel(3, 200)[1] - g).abs() < 0.01);
    }

    #[test]
    fn load_names_bad_files() {
        let dir = std::env::temp_dir().join(format!("ibvs-photo-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = PhotoBank::load(&dir).unwrap_err();
        assert!(matches!(e, PhotoError::Empty { .. }), "{e}");
        gradient(40, 30).save(dir.join("a.png")).unwrap();
        std::fs::write(dir.join("b.jpg"), b"not a jpeg").unwrap();
        let e = PhotoBank::load(&dir).unwrap_err().to_string();
        assert!(e.contains("b.jpg"), "{e}");
        std::fs::remove_file(dir.join("b.jpg")).unwrap();
        std::fs::write(dir.join("notes.txt"), b"ignored").unwrap();
        let b = PhotoBank::load(&dir).unwrap();
        assert_eq!(b.names(), vec!["a.png"]);
        std::fs::remove_dir_all(&dir).unwrap();
        let e = PhotoBank::load(&dir).unwrap_err().to_string();
        assert!(e.contains("ibvs-photo-"), "{e}");
    }
}
