//! Corner errors of a detector (or labeller) against ground truth, in the
//! paper's terms (Fig. 7: mean absolute error of each keypoint coordinate
//! in relative units) and in pixels.
//!
//! It also separates *order swaps* from localisation error. The corner
//! order is a rule on positions (DESIGN.md: corner 1 has the smallest
//! u + v), so a quad turned about 45° has two candidates for corner 1 with
//! almost equal u + v. A detector that finds all four corners but numbers
//! them from the other candidate is off by a whole side on every corner.
//! One such image in a few hundred moves the max MAE more than all the
//! sub-pixel error, so the summary counts the swaps and the near-ties, and
//! it gives the max MAE of the images that are in order.

use serde::Serialize;

/// Names of the eight coordinates, in label order.
pub const COORDS: [&str; 8] = ["x1", "y1", "x2", "y2", "x3", "y3", "x4", "y4"];

/// Accumulates per-image corner errors.
#[derive(Debug, Clone, Default)]
pub struct ErrorAccumulator {
    abs_rel: [f64; 8],
    abs_px: [f64; 8],
    /// Euclidean error of every corner (px), for max / median / within-1-px.
    dist_px: Vec<f64>,
    dist_sum: [f64; 4],
    n: usize,
    /// `abs_rel` and the count of the images that are not order swaps.
    in_order_abs_rel: [f64; 8],
    in_order_n: usize,
    swaps: usize,
    near_ties: usize,
}

/// The truth is a near-tie of the order rule when its two smallest u + v
/// (pixels) are closer than this. At 2 px, a detector with the ~0.5 px
/// error of a good model already orders some of them wrongly.
pub const NEAR_TIE_PX: f64 = 2.0;

/// Summary of the errors of `n` images.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Images compared.
    pub n: usize,
    /// Mean absolute error per coordinate x1, y1, …, y4 (relative units).
    pub mae_rel: [f64; 8],
    /// The same in pixels.
    pub mae_px: [f64; 8],
    /// Largest of `mae_rel` (the paper's worst keypoint coordinate).
    pub max_mae_rel: f64,
    /// Largest of `mae_px`.
    pub max_mae_px: f64,
    /// Mean Euclidean error per corner (px).
    pub corner_mean_px: [f64; 4],
    /// Mean Euclidean error over all corners (px).
    pub mean_px: f64,
    /// Median Euclidean corner error (px).
    pub median_px: f64,
    /// 95th percentile Euclidean corner error (px).
    pub p95_px: f64,
    /// Largest Euclidean corner error (px).
    pub max_px: f64,
    /// Fraction of corners within 1 px (Euclidean).
    pub within_1px: f64,
    /// Images whose predicted corners match the truth better (summed
    /// pixel distance) when the labels are shifted cyclically: the quad
    /// was found, but numbered from another corner.
    pub order_swaps: usize,
    /// Images whose true corners are a near-tie of the order rule (the two
    /// smallest u + v within [`NEAR_TIE_PX`]).
    pub near_ties: usize,
    /// `max_mae_rel` over the images that are not order swaps (equal to
    /// `max_mae_rel` when there are none; NaN when every image is one).
    pub max_mae_rel_in_order: f64,
}

/// Sum over the four corners of the pixel distance between `pred` with its
/// labels shifted by `shift` and `truth`.
fn shifted_distance(
    pred: &[[f64; 2]; 4],
    truth: &[[f64; 2]; 4],
    shift: usize,
    scale: [f64; 2],
) -> f64 {
    (0..4)
        .map(|j| {
            let p = pred[(j + shift) % 4];
            let dx = (p[0] - truth[j][0]) * scale[0];
            let dy = (p[1] - truth[j][1]) * scale[1];
            (dx * dx + dy * dy).sqrt()
        })
        .sum()
}

/// True when another cyclic numbering of `pred` is strictly closer to
/// `truth` than its own.
pub fn is_order_swap(pred: &[[f64; 2]; 4], truth: &[[f64; 2]; 4], width: u32, height: u32) -> bool {
    let scale = [f64::from(width), f64::from(height)];
    let own = shifted_distance(pred, truth, 0, scale);
    (1..4).any(|k| shifted_distance(pred, truth, k, scale) < own)
}

/// Gap (pixels) between the two smallest u + v of `corners`: how far the
/// order rule is from choosing another corner 1.
pub fn order_margin_px(corners: &[[f64; 2]; 4], width: u32, height: u32) -> f64 {
    let mut s = corners.map(|c| c[0] * f64::from(width) + c[1] * f64::from(height));
    s.sort_by(f64::total_cmp);
    s[1] - s[0]
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * q).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

impl ErrorAccumulator {
    /// Add one image: predicted and true corners in relative units, image
    /// size in pixels.
    pub fn add(&mut self, pred: &[[f64; 2]; 4], truth: &[[f64; 2]; 4], width: u32, height: u32) {
        let scale = [f64::from(width), f64::from(height)];
        let mut abs_rel = [0.0; 8];
        for j in 0..4 {
            let mut d2 = 0.0;
            for a in 0..2 {
                let e = (pred[j][a] - truth[j][a]).abs();
                abs_rel[2 * j + a] = e;
                self.abs_rel[2 * j + a] += e;
                self.abs_px[2 * j + a] += e * scale[a];
                d2 += (e * scale[a]).powi(2);
            }
            self.dist_px.push(d2.sqrt());
            self.dist_sum[j] += d2.sqrt();
        }
        self.n += 1;
        if order_margin_px(truth, width, height) < NEAR_TIE_PX {
            self.near_ties += 1;
        }
        if is_order_swap(pred, truth, width, height) {
            self.swaps += 1;
        } else {
            for (sum, e) in self.in_order_abs_rel.iter_mut().zip(abs_rel) {
                *sum += e;
            }
            self.in_order_n += 1;
        }
    }

    /// Images added so far.
    pub fn len(&self) -> usize {
        self.n
    }

    /// True when nothing was added.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Merge another accumulator (e.g. a subset's into the total).
    pub fn merge(&mut self, other: &ErrorAccumulator) {
        for k in 0..8 {
            self.abs_rel[k] += other.abs_rel[k];
            self.abs_px[k] += other.abs_px[k];
            self.in_order_abs_rel[k] += other.in_order_abs_rel[k];
        }
        self.in_order_n += other.in_order_n;
        self.swaps += other.swaps;
        self.near_ties += other.near_ties;
        for j in 0..4 {
            self.dist_sum[j] += other.dist_sum[j];
        }
        self.dist_px.extend_from_slice(&other.dist_px);
        self.n += other.n;
    }

    /// The summary; `None` when nothing was added.
    pub fn stats(&self) -> Option<ErrorStats> {
        if self.n == 0 {
            return None;
        }
        let n = self.n as f64;
        let mae_rel = self.abs_rel.map(|s| s / n);
        let mae_px = self.abs_px.map(|s| s / n);
        let mut d = self.dist_px.clone();
        d.sort_by(f64::total_cmp);
        let in_order_n = self.in_order_n as f64;
        let max_mae_rel_in_order = if self.in_order_n == 0 {
            f64::NAN
        } else {
            self.in_order_abs_rel
                .iter()
                .map(|s| s / in_order_n)
                .fold(0.0, f64::max)
        };
        Some(ErrorStats {
            n: self.n,
            mae_rel,
            mae_px,
            max_mae_rel: mae_rel.iter().copied().fold(0.0, f64::max),
            max_mae_px: mae_px.iter().copied().fold(0.0, f64::max),
            corner_mean_px: self.dist_sum.map(|s| s / n),
            mean_px: d.iter().sum::<f64>() / d.len() as f64,
            median_px: quantile(&d, 0.5),
            p95_px: quantile(&d, 0.95),
            max_px: d.last().copied().unwrap_or(f64::NAN),
            within_1px: d.iter().filter(|&&e| e <= 1.0).count() as f64 / d.len() as f64,
            order_swaps: self.swaps,
            near_ties: self.near_ties,
            max_mae_rel_in_order,
        })
    }
}

impl ErrorStats {
    /// A small text table: one line per coordinate, then the summary.
    pub fn table(&self) -> String {
        let mut s = String::from("coord   MAE (rel)   MAE (px)\n");
        for (k, name) in COORDS.iter().enumerate() {
            s.push_str(&format!(
                "{:<5} {:>11.5} {:>10.3}\n",
                name, self.mae_rel[k], self.mae_px[k]
            ));
        }
        s.push_str(&format!(
            "max   {:>11.5} {:>10.3}\n",
            self.max_mae_rel, self.max_mae_px
        ));
        s.push_str(&format!(
            "corner error (px): mean {:.3} [{:.3} {:.3} {:.3} {:.3}], median {:.3}, p95 {:.3}, max {:.3}; within 1 px {:.1} %  (n = {})\n",
            self.mean_px,
            self.corner_mean_px[0],
            self.corner_mean_px[1],
            self.corner_mean_px[2],
            self.corner_mean_px[3],
            self.median_px,
            self.p95_px,
            self.max_px,
            100.0 * self.within_1px,
            self.n
        ));
        s.push_str(&format!(
            "corner order: {} image(s) numbered from another corner, {} near-tie(s) in the truth (two smallest u+v within {NEAR_TIE_PX} px); max MAE without the swapped images {:.5}\n",
            self.order_swaps, self.near_ties, self.max_mae_rel_in_order
        ));
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_errors() {
        let truth = [[0.1, 0.1], [0.5, 0.1], [0.5, 0.5], [0.1, 0.5]];
        let mut pred = truth;
        pred[0][0] += 2.0 / 100.0; // 2 px at W = 100
        pred[2][1] += 0.5 / 50.0; // 0.5 px at H = 50
        let mut acc = ErrorAccumulator::default();
        acc.add(&pred, &truth, 100, 50);
        acc.add(&truth, &truth, 100, 50);
        let s = acc.stats().unwrap();
        assert_eq!(s.n, 2);
        assert!((s.mae_px[0] - 1.0).abs() < 1e-9);
        assert!((s.mae_px[5] - 0.25).abs() < 1e-9);
        assert!((s.mae_rel[0] - 0.01).abs() < 1e-12);
        assert!((s.max_px - 2.0).abs() < 1e-9);
        assert!((s.within_1px - 7.0 / 8.0).abs() < 1e-12);
        assert!(ErrorAccumulator::default().stats().is_none());
        assert_eq!(s.order_swaps, 0);
        assert_eq!(s.near_ties, 0);
        assert_eq!(s.max_mae_rel_in_order, s.max_mae_rel);
    }

    /// A quad numbered from its second corner is one swap, and the max MAE
    /// of the in-order images is that of the other image alone.
    #[test]
    fn order_swap_is_counted_and_set_apart() {
        let truth = [[0.1, 0.1], [0.5, 0.1], [0.5, 0.5], [0.1, 0.5]];
        let rotated = [truth[1], truth[2], truth[3], truth[0]];
        let mut off = truth;
        off[1][0] += 0.01;
        let mut acc = ErrorAccumulator::default();
        acc.add(&rotated, &truth, 100, 100);
        acc.add(&off, &truth, 100, 100);
        let s = acc.stats().unwrap();
        assert_eq!(s.order_swaps, 1);
        assert!((s.max_mae_rel_in_order - 0.01).abs() < 1e-12);
        assert!(s.max_mae_rel > 0.19);
        // Merging keeps the counts.
        let mut total = ErrorAccumulator::default();
        total.merge(&acc);
        total.merge(&acc);
        let t = total.stats().unwrap();
        assert_eq!(t.order_swaps, 2);
        assert!((t.max_mae_rel_in_order - 0.01).abs() < 1e-12);
    }

    /// A diamond (a square turned 45°) has its top and left corners at
    /// u + v within 1 px: a near-tie; an axis-aligned square is not.
    #[test]
    fn near_tie_margin() {
        let diamond = [[0.5, 0.2], [0.8, 0.5], [0.5, 0.8], [0.2, 0.503]];
        assert!(order_margin_px(&diamond, 100, 100) < 1.0);
        let square = [[0.1, 0.1], [0.5, 0.1], [0.5, 0.5], [0.1, 0.5]];
        assert!((order_margin_px(&square, 100, 100) - 40.0).abs() < 1e-9);
        let mut acc = ErrorAccumulator::default();
        acc.add(&diamond, &diamond, 100, 100);
        acc.add(&square, &square, 100, 100);
        let s = acc.stats().unwrap();
        assert_eq!((s.near_ties, s.order_swaps), (1, 0));
    }
}
