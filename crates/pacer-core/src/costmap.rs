//! The [`Costmap`] grid type.
//!
//! Conventions (used by every crate):
//! - row-major, `row 0` is the *top* row of the image (the far edge of a BEV view), `col 0` the
//!   left column; a [`Cell`] is `(row, col)`;
//! - `cost` is in `[0, 1]`: 0 = most preferred terrain, 1 = least preferred;
//! - `valid[i] == false` marks a cell with no observation (outside the BEV trapezoid, or
//!   unknown); its `cost` value is meaningless and kept at 0;
//! - `resolution` is metres per cell; `origin` is the world position (x, y) in metres of the
//!   *lower-left* corner of the lower-left cell, as in Nav2's `map_server` YAML.

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};

/// A grid cell index `(row, col)`, row 0 at the top.
pub type Cell = (usize, usize);

/// Default resolution of a pacer costmap: 5 cm per cell (the world and BEV resolution).
pub const DEFAULT_RESOLUTION: f32 = 0.05;

/// An H x W terrain costmap with a validity mask.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Costmap {
    height: usize,
    width: usize,
    cost: Vec<f32>,
    valid: Vec<bool>,
    /// Metres per cell.
    pub resolution: f32,
    /// World (x, y) of the lower-left corner, metres.
    pub origin: [f64; 2],
}

impl Costmap {
    /// A map of the given size with every cell valid and cost `fill`.
    pub fn filled(height: usize, width: usize, fill: f32) -> Self {
        Costmap {
            height,
            width,
            cost: vec![fill.clamp(0.0, 1.0); height * width],
            valid: vec![true; height * width],
            resolution: DEFAULT_RESOLUTION,
            origin: [0.0, 0.0],
        }
    }

    /// Builds a costmap from row-major costs and a validity mask.
    ///
    /// Costs are clamped to `[0, 1]`; NaN costs are an error. Invalid cells get cost 0.
    pub fn new(height: usize, width: usize, cost: Vec<f32>, valid: Vec<bool>) -> Result<Self> {
        if height == 0 || width == 0 {
            return Err(CoreError::Invalid(format!(
                "costmap must not be empty (got {width} x {height}, width x height)"
            )));
        }
        if cost.len() != height * width || valid.len() != height * width {
            return Err(CoreError::Invalid(format!(
                "costmap of {width} x {height} (width x height) needs {} costs and mask entries, got {} and {}",
                height * width,
                cost.len(),
                valid.len()
            )));
        }
        if let Some(i) = cost.iter().position(|c| c.is_nan()) {
            return Err(CoreError::Invalid(format!(
                "cost at cell ({}, {}) is NaN",
                i / width,
                i % width
            )));
        }
        let cost = cost
            .into_iter()
            .zip(&valid)
            .map(|(c, &v)| if v { c.clamp(0.0, 1.0) } else { 0.0 })
            .collect();
        Ok(Costmap {
            height,
            width,
            cost,
            valid,
            resolution: DEFAULT_RESOLUTION,
            origin: [0.0, 0.0],
        })
    }

    /// Same map with another resolution and origin.
    pub fn with_geometry(mut self, resolution: f32, origin: [f64; 2]) -> Self {
        self.resolution = resolution;
        self.origin = origin;
        self
    }

    /// Number of rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Number of columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Row-major costs (invalid cells hold 0).
    pub fn costs(&self) -> &[f32] {
        &self.cost
    }

    /// Row-major validity mask.
    pub fn mask(&self) -> &[bool] {
        &self.valid
    }

    /// Linear index of a cell, or `None` if outside the map.
    pub fn index(&self, (row, col): Cell) -> Option<usize> {
        (row < self.height && col < self.width).then_some(row * self.width + col)
    }

    /// Cost of a valid cell, `None` for an invalid or out-of-map cell.
    pub fn get(&self, cell: Cell) -> Option<f32> {
        let i = self.index(cell)?;
        self.valid[i].then_some(self.cost[i])
    }

    /// Whether the cell is inside the map and valid.
    pub fn is_valid(&self, cell: Cell) -> bool {
        self.index(cell).is_some_and(|i| self.valid[i])
    }

    /// Sets a cell's cost (clamped) and marks it valid. Out-of-map cells are ignored.
    pub fn set(&mut self, cell: Cell, cost: f32) {
        if let Some(i) = self.index(cell) {
            self.cost[i] = if cost.is_nan() {
                0.0
            } else {
                cost.clamp(0.0, 1.0)
            };
            self.valid[i] = true;
        }
    }

    /// Marks a cell invalid (unknown).
    pub fn invalidate(&mut self, cell: Cell) {
        if let Some(i) = self.index(cell) {
            self.cost[i] = 0.0;
            self.valid[i] = false;
        }
    }

    /// Number of valid cells.
    pub fn valid_count(&self) -> usize {
        self.valid.iter().filter(|&&v| v).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn new_checks_shape_and_nan_and_clamps() {
        assert!(Costmap::new(2, 2, vec![0.0; 3], vec![true; 4]).is_err());
        assert!(Costmap::new(0, 2, vec![], vec![]).is_err());
        assert!(Costmap::new(1, 2, vec![f32::NAN, 0.0], vec![true; 2]).is_err());
        let m = Costmap::new(1, 3, vec![-1.0, 2.0, 0.5], vec![true, true, false]).unwrap();
        assert_eq!(m.costs(), &[0.0, 1.0, 0.0]);
        assert_eq!(m.get((0, 2)), None);
        assert_eq!(m.get((0, 1)), Some(1.0));
        assert_eq!(m.get((1, 0)), None);
        assert_eq!(m.valid_count(), 2);
    }
}
