//! The checkerboard pattern and its detection in one grey image.

use std::path::Path;

use opencv::core::{Mat, Point2f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::{calib3d, imgproc};

use super::{CalibError, cv};

/// A checkerboard: `cols × rows` *inner* corners (OpenCV's pattern size),
/// squares of `square` metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardSpec {
    /// Inner corners along a row.
    pub cols: u32,
    /// Inner corners along a column.
    pub rows: u32,
    /// Square side, m.
    pub square: f64,
}

impl BoardSpec {
    /// Parse `COLSxROWS` (inner corners, e.g. `9x6`) with a square side in
    /// metres.
    pub fn parse(pattern: &str, square: f64) -> Result<BoardSpec, CalibError> {
        let bad = |reason: String| CalibError::Invalid {
            what: format!("--board {pattern}"),
            reason,
        };
        let (c, r) = pattern
            .split_once(['x', 'X'])
            .ok_or_else(|| bad("expected COLSxROWS inner corners, e.g. 9x6".into()))?;
        let parse = |s: &str| {
            s.trim()
                .parse::<u32>()
                .map_err(|_| bad(format!("`{s}` is not a whole number")))
        };
        let (cols, rows) = (parse(c)?, parse(r)?);
        if !(2..=100).contains(&cols) || !(2..=100).contains(&rows) {
            return Err(bad("each count must be in 2..=100 inner corners".into()));
        }
        if cols == rows {
            // A square pattern is ambiguous under a 90° turn: views could
            // disagree on which way x points.
            return Err(bad(
                "use a non-square pattern (e.g. 9x6): a square one is ambiguous".into(),
            ));
        }
        if !(square.is_finite() && square > 0.0 && square < 1.0) {
            return Err(CalibError::Invalid {
                what: format!("--square {square}"),
                reason: "must be the square side in metres, in (0, 1)".into(),
            });
        }
        Ok(BoardSpec { cols, rows, square })
    }

    /// Number of inner corners.
    pub fn len(&self) -> usize {
        self.sim_board().len()
    }

    /// True for a board without corners (never, once parsed).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Object points in the board frame (z = 0, x along a row), row-major:
    /// the order [`detect_corners`] returns. The simulator's board defines
    /// them, so the renderer and the calibration agree by construction.
    pub fn object_points(&self) -> Vec<[f64; 3]> {
        self.sim_board().object_points()
    }

    /// The simulator's board with the same pattern (white margin of one
    /// square).
    pub fn sim_board(&self) -> ibvs_sim::render::Checkerboard {
        ibvs_sim::render::Checkerboard {
            cols: self.cols,
            rows: self.rows,
            square: self.square,
            margin: self.square,
        }
    }
}

/// An 8-bit grey image.
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Row-major pixels.
    pub data: Vec<u8>,
}

/// Load any image the `image` crate decodes (PNG, JPEG) as grey.
pub fn load_gray(path: &Path) -> Result<GrayImage, CalibError> {
    let img = image::open(path).map_err(|e| CalibError::Image {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    let g = img.to_luma8();
    Ok(GrayImage {
        width: g.width(),
        height: g.height(),
        data: g.into_raw(),
    })
}

/// Find the board's inner corners to sub-pixel accuracy; `Ok(None)` when
/// the whole pattern is not found. Corners are in the daemon's continuous
/// pixel convention (OpenCV's + 0.5), row-major, and in a canonical order:
/// the pattern has a 180° ambiguity, resolved so that the first corner is
/// the one nearer the image's top-left (smaller u + v). Views must then not
/// roll the board more than ~90° against each other, which holds for a
/// wrist camera looking at a board on the table.
pub fn detect_corners(
    img: &GrayImage,
    board: &BoardSpec,
) -> Result<Option<Vec<[f64; 2]>>, CalibError> {
    let n = img.width as usize * img.height as usize;
    if img.data.len() != n || n == 0 {
        return Err(CalibError::Invalid {
            what: "image".into(),
            reason: format!(
                "{} bytes for {}×{} grey pixels",
                img.data.len(),
                img.width,
                img.height
            ),
        });
    }
    let mat = Mat::new_rows_cols_with_data(img.height as i32, img.width as i32, &img.data)
        .map_err(cv("Mat::new_rows_cols_with_data"))?;
    let pattern = Size::new(board.cols as i32, board.rows as i32);
    let mut corners = Vector::<Point2f>::new();
    let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE;
    let found = calib3d::find_chessboard_corners(&mat, pattern, &mut corners, flags)
        .map_err(cv("findChessboardCorners"))?;
    if !found || corners.len() != board.len() {
        return Ok(None);
    }
    let criteria = TermCriteria::new(
        TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
        100,
        1e-4,
    )
    .map_err(cv("TermCriteria"))?;
    imgproc::corner_sub_pix(
        &mat,
        &mut corners,
        Size::new(5, 5),
        Size::new(-1, -1),
        criteria,
    )
    .map_err(cv("cornerSubPix"))?;
    let mut out: Vec<[f64; 2]> = corners
        .iter()
        .map(|p| [f64::from(p.x) + 0.5, f64::from(p.y) + 0.5])
        .collect();
    canonical_order(&mut out);
    Ok(Some(out))
}

/// Resolve the pattern's 180° ambiguity: reverse the list when the last
/// corner is nearer the image's top-left than the first.
pub fn canonical_order(corners: &mut [[f64; 2]]) {
    if let (Some(a), Some(b)) = (corners.first(), corners.last())
        && b[0] + b[1] < a[0] + a[1]
    {
        corners.reverse();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_patterns_and_rejects_bad_ones() {
        let b = BoardSpec::parse("9x6", 0.025).unwrap();
        assert_eq!((b.cols, b.rows, b.len()), (9, 6, 54));
        assert_eq!(b.object_points()[10], [0.025, 0.025, 0.0]);
        for bad in ["9", "9x", "x6", "7x7", "1x6", "9x6x2"] {
            assert!(BoardSpec::parse(bad, 0.02).is_err(), "{bad}");
        }
        assert!(BoardSpec::parse("9x6", -1.0).is_err());
        assert!(BoardSpec::parse("9x6", f64::NAN).is_err());
    }

    #[test]
    fn canonical_order_puts_top_left_first() {
        let mut c = vec![[100.0, 100.0], [10.0, 10.0]];
        canonical_order(&mut c);
        assert_eq!(c[0], [10.0, 10.0]);
    }

    #[test]
    fn blank_image_has_no_board() {
        let img = GrayImage {
            width: 64,
            height: 48,
            data: vec![128; 64 * 48],
        };
        let b = BoardSpec::parse("9x6", 0.02).unwrap();
        assert_eq!(detect_corners(&img, &b).unwrap(), None);
        let bad = GrayImage {
            data: vec![0; 5],
            ..img
        };
        assert!(detect_corners(&bad, &b).is_err());
    }
}
