//! The BEV footprint: which patch of ground a BEV shows, cell by cell. The one definition the
//! data engine's renderer ([`crate::BevRenderer`]) and the camera warp
//! ([`crate::camera::GroundWarp`]) share.
//!
//! The networks were trained at this scale (5 cm cells, 0.40-6.80 m ahead), so a BEV for them
//! must use exactly this footprint whatever camera made it.

/// A metric grid of ground cells ahead of the robot, in `base_link` (REP 103: x forward,
/// y left). Row 0 is the far edge, the last row starts `near_m` ahead; column 0 is the robot's
/// left and the centre line between the two middle columns is straight ahead.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Footprint {
    /// Rows (the paper: 128).
    pub rows: usize,
    /// Columns (the paper: 256).
    pub cols: usize,
    /// Side of a square cell, metres.
    pub cell_m: f64,
    /// Distance ahead of the robot of the bottom edge of the last row, metres.
    pub near_m: f64,
}

impl Footprint {
    /// The footprint of the paper and of every shipped network: 256 x 128 cells of 5 cm,
    /// 0.40-6.80 m ahead, 12.8 m wide.
    pub const PACER: Footprint = Footprint {
        rows: 128,
        cols: 256,
        cell_m: 0.05,
        near_m: 0.40,
    };

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.rows * self.cols
    }

    /// Whether the footprint has no cell.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Distance ahead of the robot of the far edge (top of row 0), metres.
    pub fn far_m(&self) -> f64 {
        self.near_m + self.rows as f64 * self.cell_m
    }

    /// Ground point (forward, left), metres, of the cell coordinate `(row, col)`; integer
    /// coordinates are cell corners, `+0.5` the centres (row grows towards the robot, column
    /// towards the right).
    pub fn ground_at(&self, row: f64, col: f64) -> (f64, f64) {
        let fwd = self.near_m + (self.rows as f64 - row) * self.cell_m;
        let left = (self.cols as f64 * 0.5 - col) * self.cell_m;
        (fwd, left)
    }

    /// Ground point (forward, left), metres, of the centre of cell `(row, col)`.
    pub fn cell_center(&self, row: usize, col: usize) -> (f64, f64) {
        // Written as the renderer always computed it, so its samples stay bit-identical.
        let fwd = self.near_m + ((self.rows - 1 - row) as f64 + 0.5) * self.cell_m;
        let left = (self.cols as f64 * 0.5 - col as f64 - 0.5) * self.cell_m;
        (fwd, left)
    }

    /// The cell `(row, col)` holding ground point (forward, left), if inside.
    pub fn cell_of(&self, fwd: f64, left: f64) -> Option<(usize, usize)> {
        let row = self.rows as f64 - (fwd - self.near_m) / self.cell_m;
        let col = self.cols as f64 * 0.5 - left / self.cell_m;
        let inside = row >= 0.0 && col >= 0.0 && row < self.rows as f64 && col < self.cols as f64;
        inside.then_some((row as usize, col as usize))
    }

    pub(crate) fn is_sane(&self) -> bool {
        self.rows > 0
            && self.cols > 0
            && self.cell_m.is_finite()
            && self.cell_m > 0.0
            && self.near_m.is_finite()
            && self.near_m >= 0.0
    }
}

impl Default for Footprint {
    fn default() -> Self {
        Footprint::PACER
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pacer_footprint_spans_the_papers_ground() {
        let f = Footprint::PACER;
        assert_eq!((f.rows, f.cols), (128, 256));
        assert!((f.far_m() - 6.80).abs() < 1e-12);
        // Bottom-left cell centre: 0.425 m ahead, 6.375 m to the left.
        let (fw, l) = f.cell_center(127, 0);
        assert!((fw - 0.425).abs() < 1e-12 && (l - 6.375).abs() < 1e-12);
        let (fw, l) = f.cell_center(0, 255);
        assert!((fw - 6.775).abs() < 1e-12 && (l + 6.375).abs() < 1e-12);
        for (r, c) in [(0, 0), (5, 200), (127, 128), (64, 127)] {
            let (fw, l) = f.cell_center(r, c);
            let (g0, g1) = f.ground_at(r as f64 + 0.5, c as f64 + 0.5);
            assert!((fw - g0).abs() < 1e-12 && (l - g1).abs() < 1e-12);
            assert_eq!(f.cell_of(fw, l), Some((r, c)));
        }
        assert_eq!(f.cell_of(0.39, 0.0), None);
        assert_eq!(f.cell_of(6.81, 0.0), None);
        assert_eq!(f.cell_of(3.0, 6.41), None);
    }
}
