//! The one rule for BEV sizes, shared by every front end that takes a user's BEV
//! (`pacer costmap`, the studio, the ROS node; `pacer eval` and the demo render theirs at the
//! native size, where the rule changes nothing).
//!
//! The networks were trained on `256 x 128` (width x height) BEVs of a fixed ground footprint,
//! 12.8 m x 6.4 m at 5 cm per pixel. They are fully convolutional, so they *run* on any size
//! that is a multiple of 8, but the answer is wrong: a 2x upscaled view shows every texture at
//! twice its trained scale. So:
//!
//! - a BEV of `256 x 128` is used as it is;
//! - a BEV of another size with the same 2:1 shape (within 2 %) is taken to show the same
//!   footprint at another pixel density: it is resized to `256 x 128` for the network, with a
//!   logged warning, and the costmap is brought back to the BEV's own size (nearest neighbour,
//!   so no cost is blended with a masked one) with the resolution corrected to
//!   `12.8 m / width`;
//! - any other shape, or a BEV under `64 x 32` (upscaling more than 4x invents texture), is
//!   refused, naming the size and what is expected.
//!
//! A mask must mark at least one pixel valid.

use image::imageops::FilterType;
use image::RgbImage;
use pacer_core::costmap::DEFAULT_RESOLUTION;
use pacer_core::Costmap;

use crate::error::{ModelError, Result};
use crate::input::{BEV_HEIGHT, BEV_WIDTH};

/// Largest relative difference between a BEV's width and twice its height that still counts as
/// the native 2:1 shape.
pub const ASPECT_TOLERANCE: f64 = 0.02;

/// Smallest BEV height accepted (pixels): a quarter of the native 128.
pub const MIN_BEV_HEIGHT: u32 = 32;

/// A BEV brought to the network's size, remembering the size it came in at.
#[derive(Debug, Clone)]
pub struct FittedBev {
    /// The BEV at `256 x 128`.
    pub image: RgbImage,
    /// Its row-major validity mask.
    pub valid: Vec<bool>,
    original: (u32, u32),
    original_valid: Vec<bool>,
}

/// What a BEV of `width x height` needs, or why it is refused: `Ok(false)` native, `Ok(true)`
/// resize.
pub fn size_rule(width: u32, height: u32) -> std::result::Result<bool, String> {
    let (nw, nh) = (BEV_WIDTH as u32, BEV_HEIGHT as u32);
    if (width, height) == (nw, nh) {
        return Ok(false);
    }
    let expected = format!(
        "the network reads {nw} x {nh} BEVs (12.8 m x 6.4 m at 5 cm per pixel) and resizes \
         others of the same 2:1 shape, at least {} x {MIN_BEV_HEIGHT}",
        2 * MIN_BEV_HEIGHT
    );
    let off = (f64::from(width) - 2.0 * f64::from(height)).abs() / f64::from(width.max(1));
    if off > ASPECT_TOLERANCE {
        return Err(format!(
            "the BEV is {width} x {height} (width x height), not 2:1; {expected}"
        ));
    }
    if height < MIN_BEV_HEIGHT {
        return Err(format!(
            "the BEV is {width} x {height} (width x height), too small; {expected}"
        ));
    }
    Ok(true)
}

/// Why a validity mask cannot be used, if it cannot: it marks no pixel valid.
pub fn mask_problem(valid: &[bool]) -> Option<String> {
    (!valid.iter().any(|&v| v)).then(|| {
        "the mask marks no pixel valid (all zero); non-zero mask pixels are the valid ones".into()
    })
}

/// Applies the size rule (module doc) to a BEV and its mask; `valid` is row-major, one entry
/// per BEV pixel.
pub fn fit_bev(bev: RgbImage, valid: Vec<bool>) -> Result<FittedBev> {
    let (w, h) = bev.dimensions();
    if valid.len() != (w as usize) * (h as usize) {
        return Err(ModelError::Input(format!(
            "the mask has {} entries, the BEV {w} x {h} (width x height) pixels",
            valid.len()
        )));
    }
    if let Some(problem) = mask_problem(&valid) {
        return Err(ModelError::Input(problem));
    }
    let resize = size_rule(w, h).map_err(ModelError::Input)?;
    if !resize {
        return Ok(FittedBev {
            image: bev,
            valid: valid.clone(),
            original: (w, h),
            original_valid: valid,
        });
    }
    let (nw, nh) = (BEV_WIDTH as u32, BEV_HEIGHT as u32);
    tracing::warn!(
        "the BEV is {w} x {h} (width x height): resized to {nw} x {nh} for the network, taking it \
         to show the native 12.8 m x 6.4 m; the costmap comes back at {w} x {h}, {:.4} m per cell",
        resolution_for(w)
    );
    let image = image::imageops::resize(&bev, nw, nh, FilterType::Triangle);
    let fitted_valid = nearest(&valid, (w, h), (nw, nh));
    Ok(FittedBev {
        image,
        valid: fitted_valid,
        original: (w, h),
        original_valid: valid,
    })
}

/// Metres per cell of a costmap `width` cells wide over the native footprint.
fn resolution_for(width: u32) -> f32 {
    DEFAULT_RESOLUTION * BEV_WIDTH as f32 / width as f32
}

/// Nearest-neighbour resampling of a row-major grid from `from` to `to` (width, height).
fn nearest<T: Copy>(src: &[T], from: (u32, u32), to: (u32, u32)) -> Vec<T> {
    let (fw, fh) = (from.0 as usize, from.1 as usize);
    let (tw, th) = (to.0 as usize, to.1 as usize);
    let mut out = Vec::with_capacity(tw * th);
    for r in 0..th {
        let sr = ((2 * r + 1) * fh / (2 * th)).min(fh - 1);
        for c in 0..tw {
            let sc = ((2 * c + 1) * fw / (2 * tw)).min(fw - 1);
            out.push(src[sr * fw + sc]);
        }
    }
    out
}

impl FittedBev {
    /// Whether the BEV was resized for the network.
    pub fn was_resized(&self) -> bool {
        self.original != self.image.dimensions()
    }

    /// The network's costmap (of [`Self::image`]) at the BEV's own size: nearest neighbour,
    /// masked where the BEV's mask is, resolution corrected.
    pub fn restore(&self, map: Costmap) -> Result<Costmap> {
        if !self.was_resized() {
            return Ok(map);
        }
        let fitted = (map.width() as u32, map.height() as u32);
        let cost = nearest(map.costs(), fitted, self.original);
        let fitted_valid = nearest(map.mask(), fitted, self.original);
        let valid = self
            .original_valid
            .iter()
            .zip(&fitted_valid)
            .map(|(&a, &b)| a && b)
            .collect();
        let (w, h) = self.original;
        Ok(Costmap::new(h as usize, w as usize, cost, valid)?
            .with_geometry(resolution_for(w), map.origin))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn size_rule_accepts_native_resizes_two_to_one_refuses_the_rest() {
        assert_eq!(size_rule(256, 128), Ok(false));
        assert_eq!(size_rule(512, 256), Ok(true));
        assert_eq!(size_rule(64, 32), Ok(true));
        assert_eq!(size_rule(641, 320), Ok(true)); // 0.2 % off 2:1
        for (w, h) in [
            (8, 8),
            (4000, 4000),
            (256, 256),
            (300, 128),
            (32, 16),
            (0, 0),
        ] {
            let e = size_rule(w, h).unwrap_err();
            assert!(
                e.contains(&format!("{w} x {h}")) && e.contains("256 x 128"),
                "{e}"
            );
        }
    }

    #[test]
    fn all_zero_mask_and_wrong_mask_length_are_refused() {
        let bev = RgbImage::new(256, 128);
        let e = fit_bev(bev.clone(), vec![false; 256 * 128]).unwrap_err();
        assert!(e.to_string().contains("no pixel valid"), "{e}");
        assert!(fit_bev(bev, vec![true; 10]).is_err());
    }

    #[test]
    fn a_2x_bev_is_resized_and_its_costmap_restored_with_the_true_resolution() {
        // A 2x nearest upscale of a native BEV: resizing it back must give (almost) the
        // native image, and restoring a native-size map must give each 2x2 block its cell.
        let native = RgbImage::from_fn(256, 128, |x, y| image::Rgb([x as u8, y as u8, 7]));
        let big = image::imageops::resize(&native, 512, 256, FilterType::Nearest);
        let mut valid = vec![true; 512 * 256];
        valid[0] = false;
        let fitted = fit_bev(big, valid).unwrap();
        assert!(fitted.was_resized());
        assert_eq!(fitted.image.dimensions(), (256, 128));
        let max_diff = fitted
            .image
            .pixels()
            .zip(native.pixels())
            .flat_map(|(a, b)| (0..3).map(move |c| (i32::from(a[c]) - i32::from(b[c])).abs()))
            .max()
            .unwrap();
        assert!(max_diff <= 1, "resized differs from native by {max_diff}");
        let cost: Vec<f32> = (0..256 * 128).map(|i| (i % 256) as f32 / 255.0).collect();
        let map = Costmap::new(128, 256, cost, fitted.valid.clone()).unwrap();
        let back = fitted.restore(map.clone()).unwrap();
        assert_eq!((back.width(), back.height()), (512, 256));
        assert!(
            (back.resolution - 0.025).abs() < 1e-7,
            "{}",
            back.resolution
        );
        for (r, c) in [(0, 3), (10, 100), (255, 511), (128, 257)] {
            assert_eq!(back.get((r, c)), map.get((r / 2, c / 2)), "cell ({r}, {c})");
        }
        assert!(!back.mask()[0], "the BEV's own mask is kept");
    }

    #[test]
    fn native_bev_passes_through_untouched() {
        let bev = RgbImage::from_pixel(256, 128, image::Rgb([1, 2, 3]));
        let fitted = fit_bev(bev.clone(), vec![true; 256 * 128]).unwrap();
        assert!(!fitted.was_resized());
        assert_eq!(fitted.image, bev);
        let map = Costmap::filled(128, 256, 0.3);
        assert_eq!(fitted.restore(map.clone()).unwrap(), map);
    }
}
