//! tag36h11 patterns for the AprilTag scene variant.
//!
//! Layout (AprilTag 3, `tag36h11.c`): 10 × 10 cells; the outer ring is
//! white, the next ring black ("width at border" 8 cells), and the inner
//! 6 × 6 cells carry the 36 code bits. Bit i of the layout (i = 0 is the
//! code's most significant bit) sits at cell (BIT_X[i], BIT_Y[i]) counted
//! from the black border's top-left, plus one for the white ring; a set bit
//! is white. "Top-left" is as the printed tag is seen from above.

/// Codes of tag36h11 ids 0–3 (AprilRobotics apriltag, tag36h11.c).
pub const TAG36H11_CODES: [u64; 4] = [0xd7e00984b, 0xdda664ca7, 0xdc4a1c821, 0xe17b470e9];

const BIT_X: [u8; 36] = [
    1, 2, 3, 4, 5, 2, 3, 4, 3, 6, 6, 6, 6, 6, 5, 5, 5, 4, 6, 5, 4, 3, 2, 5, 4, 3, 4, 1, 1, 1, 1, 1,
    2, 2, 2, 3,
];
const BIT_Y: [u8; 36] = [
    1, 1, 1, 1, 1, 2, 2, 2, 3, 1, 2, 3, 4, 5, 2, 3, 4, 3, 6, 6, 6, 6, 6, 5, 5, 5, 4, 6, 5, 4, 3, 2,
    5, 4, 3, 4,
];

/// The 10 × 10 cell pattern of tag36h11 `id` (true = white), indexed
/// `[row][col]` with row 0 at the top. `None` for ids this crate lacks.
pub fn tag36h11_pattern(id: u32) -> Option<[[bool; 10]; 10]> {
    let code = *TAG36H11_CODES.get(id as usize)?;
    let mut cells = [[false; 10]; 10];
    for (r, row) in cells.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = r == 0 || r == 9 || c == 0 || c == 9;
        }
    }
    for i in 0..36 {
        if code & (1u64 << (35 - i)) != 0 {
            cells[usize::from(BIT_Y[i]) + 1][usize::from(BIT_X[i]) + 1] = true;
        }
    }
    Some(cells)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_covers_every_data_cell_once() {
        let mut seen = [[false; 6]; 6];
        for i in 0..36 {
            let (x, y) = (BIT_X[i] as usize - 1, BIT_Y[i] as usize - 1);
            assert!(!seen[y][x], "bit {i} reuses a cell");
            seen[y][x] = true;
        }
    }

    #[test]
    fn border_rings_and_bit_count() {
        for id in 0..4 {
            let p = tag36h11_pattern(id).unwrap();
            let black_ring = (1..9).all(|i| !p[1][i] && !p[8][i] && !p[i][1] && !p[i][8]);
            assert!(black_ring, "black ring");
            let white: u32 = (2..8)
                .map(|r| (2..8).filter(|&c| p[r][c]).count() as u32)
                .sum();
            assert_eq!(white, TAG36H11_CODES[id as usize].count_ones());
        }
        assert!(tag36h11_pattern(4).is_none());
    }
}
