//! One frame's work: bands of rows, motion blur, the thread pool.

use nalgebra::Isometry3;

use super::compile::Scene;
use super::pass::{Rays, render_pass};
use super::view::Finish;

/// Rows per work chunk in the threaded path. A multiple of 8 so the JPEG
/// stage's 8 × 8 blocks (and its 2 × 2 chroma cells) never straddle two
/// chunks, which keeps the threaded image bit-identical; small enough that
/// the threads finish together although some rows (edges, the tag) cost
/// much more than others.
pub(super) const CHUNK_ROWS: usize = 8;

/// Everything one frame's rows need, shared read-only by the threads.
pub(super) struct FrameJob<'a> {
    pub(super) fin: Finish<'a>,
    pub(super) simd: bool,
    pub(super) rays: Rays<'a>,
    pub(super) r2: &'a [f32],
    pub(super) scene: &'a Scene,
    pub(super) pose: &'a Isometry3<f64>,
    /// The sub-exposure poses when the frame has motion blur.
    pub(super) blur: Option<&'a [Isometry3<f64>; 8]>,
    pub(super) jpeg: Option<u8>,
}

impl FrameJob<'_> {
    /// Render image rows `rows` into `out` (those rows' RGB8 only) using
    /// `acc` (those rows' accumulator) and the one-row scratch `row`.
    /// Every pixel depends only on its own position, so any split of the
    /// rows gives the same bytes.
    pub(super) fn band(
        &self,
        rows: std::ops::Range<usize>,
        row: &mut [f32],
        acc: &mut [f32],
        out: &mut [u8],
    ) {
        let w = self.rays.k.width as usize;
        let j0 = rows.start;
        let nrows = rows.len();
        match self.blur {
            None => {
                render_pass(
                    self.simd,
                    &self.rays,
                    self.scene,
                    self.pose,
                    rows,
                    row,
                    |j, rgb| {
                        let base = j * w;
                        let o = (j - j0) * w;
                        self.fin.row(
                            base,
                            rgb,
                            &self.r2[base..base + w],
                            &mut out[3 * o..3 * (o + w)],
                        );
                    },
                );
            }
            Some(poses) => {
                let acc = &mut acc[..3 * nrows * w];
                acc.iter_mut().for_each(|a| *a = 0.0);
                let wt = 1.0 / poses.len() as f32;
                for p in poses {
                    render_pass(
                        self.simd,
                        &self.rays,
                        self.scene,
                        p,
                        rows.clone(),
                        row,
                        |j, rgb| {
                            let o = 3 * (j - j0) * w;
                            for (a, c) in acc[o..o + 3 * w].iter_mut().zip(rgb) {
                                *a += c * wt;
                            }
                        },
                    );
                }
                for r in 0..nrows {
                    let (base, o) = ((j0 + r) * w, r * w);
                    self.fin.row(
                        base,
                        &acc[3 * o..3 * (o + w)],
                        &self.r2[base..base + w],
                        &mut out[3 * o..3 * (o + w)],
                    );
                }
            }
        }
        if let Some(q) = self.jpeg {
            super::jpeg::quantise(&mut out[..3 * nrows * w], w, nrows, q);
        }
    }

    /// All rows, in chunks of [`CHUNK_ROWS`] handed out from one shared
    /// iterator to the calling thread (scratch `row`) and one spawned
    /// thread per entry of `spare_rows`. Each chunk is a disjoint
    /// `chunks_mut` slice of `out` and `acc`, so no two threads ever touch
    /// the same bytes.
    pub(super) fn threaded(
        &self,
        row: &mut [f32],
        spare_rows: &mut [Vec<f32>],
        acc: &mut [f32],
        out: &mut [u8],
    ) {
        let w = self.rays.k.width as usize;
        let work = std::sync::Mutex::new(
            out.chunks_mut(3 * w * CHUNK_ROWS)
                .zip(acc.chunks_mut(3 * w * CHUNK_ROWS))
                .enumerate(),
        );
        let worker = |row: &mut [f32]| {
            loop {
                // A poisoned lock means another worker panicked; the scope
                // re-raises that panic, so just keep the iterator going.
                let next = work
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .next();
                let Some((c, (o, a))) = next else { break };
                let j0 = c * CHUNK_ROWS;
                self.band(j0..j0 + o.len() / (3 * w), row, a, o);
            }
        };
        let worker = &worker;
        std::thread::scope(|s| {
            for r in spare_rows.iter_mut() {
                s.spawn(move || worker(r));
            }
            worker(row);
        });
    }
}
