//! Corner errors of a detector (or labeller) against ground truth, in the
//! paper's terms (Fig. 7: mean absolute error of each keypoint coordinate
//! in relative units) and in pixels.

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
}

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
        for j in 0..4 {
            let mut d2 = 0.0;
            for a in 0..2 {
                let e = (pred[j][a] - truth[j][a]).abs();
                self.abs_rel[2 * j + a] += e;
                self.abs_px[2 * j + a] += e * scale[a];
                d2 += (e * scale[a]).powi(2);
            }
            self.dist_px.push(d2.sqrt());
            self.dist_sum[j] += d2.sqrt();
        }
        self.n += 1;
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
        }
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
        })
    }
}

impl ErrorStats {
    /// A small text table: one line per coordinate, then the summary.
    pub fn table(&self) -> String {
        let mut s = String::from("coord   MAE (rel)   MAE (px)\n");
        for k in 0..8 {
            s.push_str(&format!(
                "{:<5} {:>11.5} {:>10.3}\n",
                COORDS[k], self.mae_rel[k], self.mae_px[k]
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
    }
}
