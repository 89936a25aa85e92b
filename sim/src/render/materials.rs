//! Procedural textures of a scene: table materials, fine grain, the tea
//! bag's paper, and the light's white balance.

use super::RenderError;
use super::fonts;
use super::geom::{mix, scale3, sd_round_rect, smoothstep};
use super::look::{Look, Print};
use super::scene::{BagParams, SceneParams, TableKind};
use super::texture::{Texture, fbm, fbm_p, hash64, value_noise, value_noise_p};

pub(super) fn white_balance(k: f32) -> [f32; 3] {
    // Light colour by temperature, relative to the camera's fixed 5500 K
    // white point; half the tint survives (the camera's auto white balance
    // removes the rest), luminance kept.
    const T: [(f32, [f32; 3]); 6] = [
        (2700.0, [1.0, 0.66, 0.34]),
        (3500.0, [1.0, 0.76, 0.52]),
        (4500.0, [1.0, 0.87, 0.73]),
        (5500.0, [1.0, 0.94, 0.86]),
        (6500.0, [1.0, 0.98, 0.98]),
        (7500.0, [0.93, 0.95, 1.0]),
    ];
    let k = k.clamp(2700.0, 7500.0);
    let i = T.iter().position(|e| e.0 >= k).unwrap_or(5).max(1);
    let (k0, c0) = T[i - 1];
    let (k1, c1) = T[i];
    let c = mix(c0, c1, (k - k0) / (k1 - k0));
    let w = T[3].1;
    let ratio = [c[0] / w[0], c[1] / w[1], c[2] / w[2]];
    let tint = ratio.map(|r| 1.0 + (r - 1.0) * 0.5);
    let lum = 0.3 * tint[0] + 0.59 * tint[1] + 0.11 * tint[2];
    tint.map(|t| t / lum)
}

pub(super) fn table_texture(p: &SceneParams) -> (Texture, f32) {
    // A power of two (wrapping by mask): 0.78 mm texels over a 0.4 m tile.
    // Every pattern is periodic over the tile (integer cell counts), so the
    // texture repeats without a seam; the grain angle is applied at lookup.
    const N: usize = 512;
    const TILE: f32 = 0.40;
    let t = &p.table;
    let k = N as f32 / TILE;
    let cells = |scale: f64| ((f64::from(TILE) / scale.max(1e-4)).round() as i32).max(1);
    let n = cells(t.feature_scale);
    let seed = hash64(p.seed ^ 0x7AB1E);
    let (a, b) = (t.color_a, t.color_b);
    let tau = std::f32::consts::TAU;
    let tex = Texture::generate(N, N, |tx, ty| {
        // Tile coordinates in [0, 1); grain runs along X.
        let (x, y) = (tx / N as f32, ty / N as f32);
        let low = fbm_p(x, y, 5, 5, 3, seed ^ 1);
        let rgb = match t.kind {
            TableKind::Wood => {
                // Growth rings: long, gently wandering lines along the grain,
                // with fine dark pore streaks.
                let warp = fbm_p(x, y, 1, 6, 3, seed ^ 2);
                let g = y * n as f32 + 1.5 * warp + 0.3 * (x * tau).sin();
                let ring = (0.5 + 0.5 * (g * tau).sin()).powi(4);
                let pores = value_noise_p(x * 40.0, y * 900.0, seed ^ 3, 40, 900);
                let streak = smoothstep(0.6, 0.95, pores);
                let base = mix(a, b, (0.55 * ring + 0.5 * streak).min(1.0));
                scale3(base, 0.88 + 0.24 * low)
            }
            TableKind::Laminate => {
                let sp = value_noise_p(x * n as f32, y * n as f32, seed ^ 4, n, n);
                let n2 = (n as f32 / 0.6) as i32;
                let sp2 = value_noise_p(x * n2 as f32, y * n2 as f32, seed ^ 5, n2, n2);
                let m = smoothstep(0.74, 0.86, sp) * 0.45 + smoothstep(0.8, 0.9, sp2) * 0.3;
                scale3(mix(a, b, m.min(1.0)), 0.95 + 0.1 * low)
            }
            TableKind::Cloth => {
                let (fu, fv) = (x * n as f32, y * n as f32);
                let (iu, iv) = (fu.floor(), fv.floor());
                let over = ((iu + iv) as i64).rem_euclid(2) == 0;
                let (tu, tv) = (fu - iu, fv - iv);
                let prof = if over {
                    (tv * std::f32::consts::PI).sin()
                } else {
                    (tu * std::f32::consts::PI).sin()
                };
                let thread = if over {
                    value_noise_p(iu, 0.5, seed ^ 6, n, 1)
                } else {
                    value_noise_p(iv, 0.5, seed ^ 8, n, 1)
                };
                let col = mix(a, b, if over { 0.25 } else { 0.6 } + 0.2 * thread);
                scale3(col, (0.55 + 0.45 * prof.sqrt()) * (0.9 + 0.2 * low))
            }
            TableKind::Plain => {
                let blot = fbm_p(x, y, n, n, 4, seed ^ 7);
                scale3(mix(a, b, blot), 0.93 + 0.14 * low)
            }
            kind => v4_table(kind, x, y, n, seed, a, b, low),
        };
        [rgb[0], rgb[1], rgb[2], 0.0]
    });
    (tex, k)
}

/// The renderer-v4 table materials at tile point (x, y) in [0, 1)², `n`
/// features across the tile (each periodic over it, so the tile repeats
/// without a seam).
#[allow(clippy::too_many_arguments)]
fn v4_table(
    kind: TableKind,
    x: f32,
    y: f32,
    n: i32,
    seed: u64,
    a: [f32; 3],
    b: [f32; 3],
    low: f32,
) -> [f32; 3] {
    let tau = std::f32::consts::TAU;
    let nf = n as f32;
    match kind {
        TableKind::Planks => {
            // Planks across y, each with its own tone and ring phase, a
            // dark seam between neighbours.
            let fy = y * nf;
            let iy = fy.floor();
            let ty = fy - iy;
            let pr = value_noise_p(iy + 0.5, 0.5, seed ^ 21, n, 1);
            let warp = fbm_p(x, y, 1, 6, 3, seed ^ 22);
            let g = fy * 7.0 + 1.5 * warp + 10.0 * pr;
            let ring = (0.5 + 0.5 * (g * tau).sin()).powi(4);
            let pores = value_noise_p(x * 40.0, y * 900.0, seed ^ 3, 40, 900);
            let streak = smoothstep(0.6, 0.95, pores);
            let base = mix(a, b, (0.5 * ring + 0.4 * streak).min(1.0));
            let seam = 1.0 - 0.75 * (1.0 - smoothstep(0.0, 0.04, ty.min(1.0 - ty)));
            scale3(base, (0.8 + 0.4 * pr) * seam * (0.9 + 0.2 * low))
        }
        TableKind::Stripes | TableKind::Check => {
            // Half of each period is the stripe: a triangle wave, softened.
            let band = |t: f32| {
                let tri = 2.0 * (t - t.floor() - 0.5).abs();
                smoothstep(0.45, 0.55, tri)
            };
            let by = band(y * nf);
            let t = if kind == TableKind::Check {
                0.5 * (band(x * nf) + by)
            } else {
                by
            };
            // Threads: fine cross-hatched noise.
            let m = 8 * n;
            let th = value_noise_p(x * m as f32, y * m as f32, seed ^ 23, m, m);
            scale3(
                mix(b, a, t.clamp(0.0, 1.0)),
                (0.88 + 0.18 * th) * (0.95 + 0.1 * low),
            )
        }
        _ => {
            // Stone: veins where a noise field crosses its median, speckles.
            let v = fbm_p(x, y, n, n, 5, seed ^ 24);
            let vein = 1.0 - smoothstep(0.0, 0.035, (v - 0.5).abs());
            let sp = value_noise_p(x * 300.0, y * 300.0, seed ^ 25, 300, 300);
            let speck = smoothstep(0.72, 0.9, sp);
            let m = (0.6 * vein + 0.35 * speck + 0.3 * low).min(1.0);
            scale3(mix(a, b, m), 0.9 + 0.2 * fbm_p(x, y, 3, 3, 3, seed ^ 26))
        }
    }
}

pub(super) fn detail_texture(seed: u64) -> Texture {
    // Fine grain at 0.125 mm: keeps close-up, high-resolution views from
    // looking like a blurred photo of a texture.
    Texture::generate(128, 128, |x, y| {
        let n = 0.6 * value_noise(x * 0.5, y * 0.5, seed) + 0.4 * value_noise(x, y, seed ^ 9);
        [n, 0.0, 0.0, 0.0]
    })
}

pub(super) fn bag_texture(
    p: &BagParams,
    seed: u64,
    look: Option<&Look>,
) -> Result<(Texture, f32), RenderError> {
    const K: f32 = 4000.0; // texels per metre: 0.25 mm
    let (hl, hw) = (p.length as f32 / 2.0, p.width as f32 / 2.0);
    let (w, h) = (
        ((2.0 * hl) * K).ceil() as usize,
        ((2.0 * hw) * K).ceil() as usize,
    );
    let seal = p.seal_width as f32;
    let (paper, tea) = (p.paper, p.tea);
    let mut rng = hash64(seed ^ 0xBA6);
    let mut next = || {
        rng = hash64(rng);
        (rng >> 40) as f32 / (1u64 << 24) as f32
    };
    let a1 = next() * std::f32::consts::PI;
    let a2 = a1 + 1.0 + next();
    let label = p.label.map(|ink| {
        let lw = (hl - seal) * (0.5 + 0.3 * next());
        let lh = (hw - seal) * (0.35 + 0.3 * next());
        let cx = (next() - 0.5) * (2.0 * (hl - seal) - 2.0 * lw).max(0.0);
        let cy = (next() - 0.5) * (2.0 * (hw - seal) - 2.0 * lh).max(0.0);
        (ink, [cx, cy], [lw, lh])
    });
    let print = match look {
        Some(l) => PrintCover::new(&l.print)?,
        None => PrintCover::None,
    };
    let fibre = look.map(|l| l.fibre);
    let tex = Texture::generate(w, h, |tx, ty| {
        let mx = tx / K - hl;
        let my = hw - ty / K;
        let e = (hl - mx.abs()).min(hw - my.abs());
        // Fibres: two families of stretched noise at different angles.
        let (c1, s1) = (a1.cos(), a1.sin());
        let (c2, s2) = (a2.cos(), a2.sin());
        let f1 = value_noise(
            (c1 * mx + s1 * my) * 900.0,
            (-s1 * mx + c1 * my) * 9000.0,
            seed ^ 11,
        );
        let f2 = value_noise(
            (c2 * mx + s2 * my) * 700.0,
            (-s2 * mx + c2 * my) * 7000.0,
            seed ^ 12,
        );
        let cloud = fbm(mx * 250.0, my * 250.0, 3, seed ^ 13);
        let mut col = match fibre {
            None => scale3(paper, 0.9 + 0.07 * f1 + 0.05 * f2 + 0.06 * cloud),
            Some(k) => scale3(paper, 0.9 + k * (0.07 * f1 + 0.05 * f2) + 0.06 * cloud),
        };
        let trans;
        if e < seal {
            // Crimped seal: fine ridges across the border, single thin layer.
            let along = if hl - mx.abs() < hw - my.abs() {
                my
            } else {
                mx
            };
            let ridge = 0.5 + 0.5 * (along * std::f32::consts::TAU / 0.0009).sin();
            col = scale3(col, 0.93 + 0.08 * ridge);
            trans = 0.14;
        } else {
            let inner = e - seal;
            // Tea leaves showing through: mottled and granular.
            // Tea leaves showing through: clumps (low frequency) made of
            // granules (high frequency), densest towards the middle where
            // the leaves settle.
            let m = fbm(mx * 180.0, my * 180.0, 4, seed ^ 14);
            let g = value_noise(mx * 2600.0, my * 2600.0, seed ^ 15);
            let g2 = value_noise(mx * 1100.0, my * 1100.0, seed ^ 17);
            let fill = smoothstep(0.0, 0.006, inner);
            let dens = p.tea_amount * fill * (0.55 + 0.45 * smoothstep(0.25, 0.7, m));
            let grain = smoothstep(0.35, 0.8, 0.5 * g + 0.5 * g2);
            let vis = (dens * (0.45 + 0.75 * grain)).min(0.9);
            let leaf = mix(tea, scale3(tea, 0.55), g2);
            col = mix(col, leaf, vis);
            // Pillow: brighter in the middle, a groove along the seal line.
            let (nx, ny) = (mx / hl, my / hw);
            let bulge = 0.93 + 0.1 * (1.0 - (nx * nx * nx * nx + ny * ny * ny * ny).min(1.0));
            let groove = 1.0 - 0.12 * (-(inner / 0.0008) * (inner / 0.0008)).exp();
            col = scale3(col, bulge * groove);
            if let Some((ink, c, hsz)) = label {
                let d = sd_round_rect(mx - c[0], my - c[1], hsz[0], hsz[1], 0.001);
                if d < 0.0 {
                    let row = ((my - c[1]) / 0.0025).floor();
                    let fr = (my - c[1]) / 0.0025 - row;
                    let word = value_noise((mx - c[0]) / 0.003, row * 2.7, seed ^ 16);
                    let text = (fr > 0.35 && fr < 0.75 && word > 0.5 && d < -0.002) as u8 as f32;
                    let inked = mix(ink, paper, text * 0.8);
                    col = mix(
                        col,
                        [
                            col[0] * inked[0] * 1.2,
                            col[1] * inked[1] * 1.2,
                            col[2] * inked[2] * 1.2,
                        ],
                        0.85,
                    );
                }
            }
            if let Some((cov, ink)) = print.at(mx, my) {
                let inked = [
                    col[0] * ink[0] * 1.2,
                    col[1] * ink[1] * 1.2,
                    col[2] * ink[2] * 1.2,
                ];
                col = mix(col, inked, 0.85 * cov);
            }
            trans = 0.04;
        }
        [col[0], col[1], col[2], trans]
    });
    Ok((tex, K))
}

/// Texels per metre of a text print's glyph mask (0.125 mm).
const TEXT_K: f32 = 8000.0;

/// Where a renderer-v4 print covers the bag (bag frame, metres).
enum PrintCover {
    None,
    Blocks(Vec<([f32; 2], [f32; 2], [f32; 3])>),
    Text {
        mask: Vec<f32>,
        w: usize,
        h: usize,
        center: [f32; 2],
        cos: f32,
        sin: f32,
        ink: [f32; 3],
    },
}

impl PrintCover {
    fn new(print: &Print) -> Result<Self, RenderError> {
        Ok(match print {
            Print::None => PrintCover::None,
            Print::Blocks(b) => PrintCover::Blocks(
                b.iter()
                    .map(|b| {
                        (
                            [b.center[0] as f32, b.center[1] as f32],
                            [b.half[0] as f32, b.half[1] as f32],
                            b.ink,
                        )
                    })
                    .collect(),
            ),
            Print::Text(t) => {
                let font = fonts::get(t.font).map_err(|source| RenderError::Font {
                    field: "look.print",
                    source,
                })?;
                let (w, h, mask) = fonts::rasterise(font, &t.text, t.height_m as f32 * TEXT_K);
                PrintCover::Text {
                    mask,
                    w,
                    h,
                    center: [t.center[0] as f32, t.center[1] as f32],
                    cos: t.angle.cos() as f32,
                    sin: t.angle.sin() as f32,
                    ink: t.ink,
                }
            }
        })
    }

    /// Coverage (0–1] and ink at bag-frame point (mx, my), if any.
    fn at(&self, mx: f32, my: f32) -> Option<(f32, [f32; 3])> {
        match self {
            PrintCover::None => None,
            PrintCover::Blocks(b) => b.iter().rev().find_map(|(c, half, ink)| {
                let d = sd_round_rect(mx - c[0], my - c[1], half[0], half[1], 0.0);
                // Anti-aliased over a quarter millimetre (one bag texel).
                let cov = smoothstep(0.000125, -0.000125, d);
                (cov > 0.0).then_some((cov, *ink))
            }),
            PrintCover::Text {
                mask,
                w,
                h,
                center,
                cos,
                sin,
                ink,
            } => {
                let (dx, dy) = (mx - center[0], my - center[1]);
                let (ux, uy) = (cos * dx + sin * dy, -sin * dx + cos * dy);
                let px = ux * TEXT_K + *w as f32 / 2.0 - 0.5;
                let py = -uy * TEXT_K + *h as f32 / 2.0 - 0.5;
                if px < 0.0 || py < 0.0 || px >= (*w - 1) as f32 || py >= (*h - 1) as f32 {
                    return None;
                }
                let (ix, iy) = (px as usize, py as usize);
                let (fx, fy) = (px - ix as f32, py - iy as f32);
                let m = |x: usize, y: usize| mask[y * w + x];
                let top = m(ix, iy) * (1.0 - fx) + m(ix + 1, iy) * fx;
                let bot = m(ix, iy + 1) * (1.0 - fx) + m(ix + 1, iy + 1) * fx;
                let cov = top * (1.0 - fy) + bot * fy;
                (cov > 0.0).then_some((cov, *ink))
            }
        }
    }
}
