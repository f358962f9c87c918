//! Perceptual colormap for cost heatmaps: dark = cheap, bright = costly, masked cells grey.
//!
//! Uses d3's *inferno* (via `colorous`): perceptually uniform and monotonic in lightness, so a
//! person reads cost from brightness alone, also in greyscale print.

use image::{Rgb, RgbImage};

use crate::costmap::Costmap;

/// Colour of masked (invalid / unknown) cells: a mid grey that inferno never produces.
pub const MASKED_GREY: Rgb<u8> = Rgb([128, 128, 128]);

/// Colour of one cost in `[0, 1]`.
pub fn cost_color(cost: f32) -> Rgb<u8> {
    let c = colorous::INFERNO.eval_continuous(f64::from(cost.clamp(0.0, 1.0)));
    Rgb([c.r, c.g, c.b])
}

/// The costmap as an RGB heatmap, one pixel per cell.
pub fn heatmap_image(map: &Costmap) -> RgbImage {
    let (h, w) = (map.height(), map.width());
    let mut img = RgbImage::new(w as u32, h as u32);
    for (i, (&c, &v)) in map.costs().iter().zip(map.mask()).enumerate() {
        let px = if v { cost_color(c) } else { MASKED_GREY };
        img.put_pixel((i % w) as u32, (i / w) as u32, px);
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    fn luminance(c: Rgb<u8>) -> f32 {
        0.2126 * c[0] as f32 + 0.7152 * c[1] as f32 + 0.0722 * c[2] as f32
    }

    #[test]
    fn brightness_increases_with_cost() {
        let l: Vec<f32> = (0..=10)
            .map(|i| luminance(cost_color(i as f32 / 10.0)))
            .collect();
        assert!(l.windows(2).all(|w| w[1] > w[0]), "{l:?}");
    }

    #[test]
    fn masked_cells_are_grey() {
        let m = Costmap::new(1, 2, vec![0.0, 1.0], vec![false, true]).unwrap();
        let img = heatmap_image(&m);
        assert_eq!(*img.get_pixel(0, 0), MASKED_GREY);
        assert_ne!(*img.get_pixel(1, 0), MASKED_GREY);
    }
}
