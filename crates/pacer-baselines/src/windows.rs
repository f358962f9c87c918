//! Sliding windows over a BEV and back: both baselines score square windows (a classifier or
//! an encoder sees one patch at a time), so a costmap is made by scoring a grid of windows in
//! one batch and interpolating the window scores back to every pixel.
//!
//! Window `(i, j)` is the `size x size` square centred on the pixel corner
//! `(i * stride + stride / 2, j * stride + stride / 2)`; the grid covers the whole image, so
//! windows near the edges hang over it. Pixels a window does not see (outside the image or
//! outside the BEV's valid area) are mean-filled ([`masked_crop`]); a window seeing less than
//! `min_seen` of its pixels is not scored and takes the score of the nearest scored window.
//! Each pixel then gets the bilinear interpolation of the four window scores around it
//! (clamped at the grid edges), and masked pixels are masked.

use image::RgbImage;

use crate::error::{BaselineError, Result};
use crate::patches::{masked_crop, push_planar};

/// A grid of windows over one image size.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowGrid {
    /// Image width and height.
    pub dims: (u32, u32),
    /// Window side.
    pub size: u32,
    /// Distance between window centres.
    pub stride: u32,
    /// Rows and columns of the grid.
    pub grid: (usize, usize),
}

/// The scored windows of one image, ready for a batched forward pass.
#[derive(Debug, Clone)]
pub struct WindowBatch {
    /// Row-major grid indices of the scored windows.
    pub kept: Vec<usize>,
    /// Their crops as planar `[N, 3, size, size]` floats in `[0, 1]`.
    pub pixels: Vec<f32>,
}

impl WindowGrid {
    /// The grid for a `w x h` image.
    pub fn new(dims: (u32, u32), size: u32, stride: u32) -> Result<Self> {
        if size == 0 || stride == 0 || dims.0 == 0 || dims.1 == 0 {
            return Err(BaselineError::Config(format!(
                "window grid of size {size}, stride {stride} over {dims:?}"
            )));
        }
        let rows = (dims.1 as usize).div_ceil(stride as usize);
        let cols = (dims.0 as usize).div_ceil(stride as usize);
        Ok(WindowGrid {
            dims,
            size,
            stride,
            grid: (rows, cols),
        })
    }

    /// Top-left corner of window `(i, j)` (may be negative).
    pub fn origin(&self, i: usize, j: usize) -> (i64, i64) {
        let half = i64::from(self.size / 2);
        let c = |k: usize| (k as i64) * i64::from(self.stride) + i64::from(self.stride / 2);
        (c(j) - half, c(i) - half)
    }

    /// Crops every window of `rgb` that sees at least `min_seen` of its pixels.
    pub fn extract(&self, rgb: &RgbImage, valid: &[bool], min_seen: f32) -> Result<WindowBatch> {
        let (w, h) = rgb.dimensions();
        if (w, h) != self.dims || valid.len() != (w * h) as usize {
            return Err(BaselineError::Input(format!(
                "a {w} x {h} (width x height) image with {} mask entries on a grid for {:?}",
                valid.len(),
                self.dims
            )));
        }
        let (rows, cols) = self.grid;
        let mut kept = Vec::new();
        let mut pixels = Vec::new();
        for i in 0..rows {
            for j in 0..cols {
                let (x0, y0) = self.origin(i, j);
                let (crop, seen) = masked_crop(rgb, valid, x0, y0, self.size);
                if seen >= min_seen && seen > 0.0 {
                    kept.push(i * cols + j);
                    push_planar(&crop, &mut pixels);
                }
            }
        }
        Ok(WindowBatch { kept, pixels })
    }

    /// Per-pixel values (row-major, `w * h`) from the scores of the `kept` windows: unscored
    /// windows take their nearest scored window's score (ties: the first in grid order),
    /// then each pixel interpolates bilinearly between window centres. `None` if no window
    /// was scored.
    pub fn upsample(&self, kept: &[usize], scores: &[f32]) -> Option<Vec<f32>> {
        if kept.is_empty() || kept.len() != scores.len() {
            return None;
        }
        let (rows, cols) = self.grid;
        let mut grid = vec![f32::NAN; rows * cols];
        for (&k, &s) in kept.iter().zip(scores) {
            grid[k] = s;
        }
        let filled: Vec<f32> = (0..rows * cols)
            .map(|g| {
                if !grid[g].is_nan() {
                    return grid[g];
                }
                let (gi, gj) = ((g / cols) as i64, (g % cols) as i64);
                let nearest = kept
                    .iter()
                    .zip(scores)
                    .min_by_key(|(&k, _)| {
                        let (ki, kj) = ((k / cols) as i64, (k % cols) as i64);
                        (ki - gi).pow(2) + (kj - gj).pow(2)
                    })
                    .map_or(0.0, |(_, &s)| s);
                nearest
            })
            .collect();
        let (w, h) = (self.dims.0 as usize, self.dims.1 as usize);
        let stride = self.stride as f32;
        // Window k's centre is the pixel corner k*stride + stride/2, i.e. pixel-centre
        // coordinate k*stride + stride/2 - 0.5.
        let offset = (self.stride / 2) as f32 - 0.5;
        let axis = |p: usize, n: usize| -> (usize, usize, f32) {
            let f = ((p as f32 - offset) / stride).clamp(0.0, (n - 1) as f32);
            let lo = f.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            (lo, hi, f - lo as f32)
        };
        let xs: Vec<(usize, usize, f32)> = (0..w).map(|x| axis(x, cols)).collect();
        let mut out = Vec::with_capacity(w * h);
        for y in 0..h {
            let (r0, r1, ty) = axis(y, rows);
            for &(c0, c1, tx) in &xs {
                let a = filled[r0 * cols + c0] * (1.0 - tx) + filled[r0 * cols + c1] * tx;
                let b = filled[r1 * cols + c0] * (1.0 - tx) + filled[r1 * cols + c1] * tx;
                out.push(a * (1.0 - ty) + b * ty);
            }
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_covers_the_image_and_upsampling_interpolates() {
        let g = WindowGrid::new((8, 4), 4, 4).unwrap();
        assert_eq!(g.grid, (1, 2));
        assert_eq!(g.origin(0, 1), (4, 0));
        // Constant scores give a constant map.
        let up = g.upsample(&[0, 1], &[0.5, 0.5]).unwrap();
        assert!(up.iter().all(|&v| (v - 0.5).abs() < 1e-7));
        // Centres at pixel-centre x = 1.5 and 5.5: linear in between, clamped outside.
        let up = g.upsample(&[0, 1], &[0.0, 1.0]).unwrap();
        let row: Vec<f32> = up[..8].to_vec();
        assert_eq!(row[0], 0.0);
        assert_eq!(row[1], 0.0);
        assert!((row[2] - 0.125).abs() < 1e-6);
        assert!((row[5] - 0.875).abs() < 1e-6);
        assert_eq!(row[7], 1.0);
        // A missing window takes its nearest neighbour's score.
        let up = g.upsample(&[1], &[0.25]).unwrap();
        assert!(up.iter().all(|&v| (v - 0.25).abs() < 1e-7));
        assert!(g.upsample(&[], &[]).is_none());
    }

    #[test]
    fn extract_skips_windows_that_see_too_little() {
        let rgb = RgbImage::from_pixel(8, 4, image::Rgb([100, 50, 0]));
        let mut valid = vec![true; 32];
        for y in 0..4 {
            for x in 4..8 {
                valid[y * 8 + x] = false;
            }
        }
        let g = WindowGrid::new((8, 4), 4, 4).unwrap();
        let b = g.extract(&rgb, &valid, 0.5).unwrap();
        assert_eq!(b.kept, vec![0]);
        assert_eq!(b.pixels.len(), 3 * 16);
        assert!((b.pixels[0] - 100.0 / 255.0).abs() < 1e-6);
        assert!(g.extract(&rgb, &valid[..31], 0.5).is_err());
    }
}
