//! Path overlays: [`draw_path`] draws a path, with start and goal markers, onto an image of a
//! costmap (typically `pacer_core`'s heatmap, one pixel per cell, but any size works: cells are
//! scaled to the image).
//!
//! Lines get a dark outline so they stay readable over every colour of the *inferno* heatmap,
//! from its black to its pale yellow; the line width grows with the image so a path is visible
//! on a 1024 px map without hiding a 64 px one.

use image::{Rgb, RgbImage};
use pacer_core::Cell;

/// Colours of a path overlay.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PathStyle {
    /// The path line.
    pub line: Rgb<u8>,
    /// Outline around the line and markers.
    pub outline: Rgb<u8>,
    /// Start marker fill.
    pub start: Rgb<u8>,
    /// Goal marker fill.
    pub goal: Rgb<u8>,
}

impl Default for PathStyle {
    /// Cyan line, green start, blue goal, black outline: none of these hues occur in *inferno*.
    fn default() -> Self {
        PathStyle {
            line: Rgb([0, 255, 255]),
            outline: Rgb([0, 0, 0]),
            start: Rgb([0, 220, 0]),
            goal: Rgb([40, 110, 255]),
        }
    }
}

/// Line half-width in pixels for an image: 4 px on 1024 px (a 9 px line with its outline
/// about 17 px, visible when the image is shown shrunk to a page), at least 0.75 px.
fn line_radius(img: &RgbImage) -> f32 {
    (img.width().min(img.height()) as f32 / 256.0).max(0.75)
}

/// Fills the pixels whose centres lie within `radius` of `(cx, cy)`.
fn disc(img: &mut RgbImage, cx: f32, cy: f32, radius: f32, color: Rgb<u8>) {
    let (w, h) = (img.width() as f32, img.height() as f32);
    let x0 = (cx - radius).floor().clamp(0.0, w) as u32;
    let x1 = (cx + radius).ceil().clamp(0.0, w) as u32;
    let y0 = (cy - radius).floor().clamp(0.0, h) as u32;
    let y1 = (cy + radius).ceil().clamp(0.0, h) as u32;
    let r2 = radius * radius;
    for y in y0..y1 {
        let dy = y as f32 + 0.5 - cy;
        for x in x0..x1 {
            let dx = x as f32 + 0.5 - cx;
            if dx * dx + dy * dy <= r2 {
                img.put_pixel(x, y, color);
            }
        }
    }
}

/// Stamps discs along the polyline through `points`, at most half a pixel apart.
fn polyline(img: &mut RgbImage, points: &[(f32, f32)], radius: f32, color: Rgb<u8>) {
    if let [only] = points {
        disc(img, only.0, only.1, radius, color);
    }
    for seg in points.windows(2) {
        let ((ax, ay), (bx, by)) = (seg[0], seg[1]);
        let n = ((bx - ax).hypot(by - ay) * 2.0).ceil().max(1.0) as u32;
        for k in 0..=n {
            let t = k as f32 / n as f32;
            disc(img, ax + t * (bx - ax), ay + t * (by - ay), radius, color);
        }
    }
}

/// Draws `path` (cells of a `grid = (height, width)` costmap) onto `img`, in place, with a
/// start marker at its first cell and a goal marker at its last. Cells are mapped to the image
/// by scaling, so `img` may be larger or smaller than the grid. Parts outside the image are
/// clipped; an empty path or grid draws nothing.
pub fn draw_path(img: &mut RgbImage, grid: (usize, usize), path: &[Cell], style: &PathStyle) {
    let (gh, gw) = grid;
    if path.is_empty() || gh == 0 || gw == 0 || img.width() == 0 || img.height() == 0 {
        return;
    }
    let sx = img.width() as f32 / gw as f32;
    let sy = img.height() as f32 / gh as f32;
    let points: Vec<(f32, f32)> = path
        .iter()
        .map(|&(r, c)| ((c as f32 + 0.5) * sx, (r as f32 + 0.5) * sy))
        .collect();
    let radius = line_radius(img);
    let outline = radius + radius.max(1.0);
    polyline(img, &points, outline, style.outline);
    polyline(img, &points, radius, style.line);
    let marker = 2.5 * radius + 1.5;
    for (&(x, y), fill) in [
        (&points[0], style.start),
        (&points[points.len() - 1], style.goal),
    ] {
        disc(img, x, y, marker + radius.max(1.0), style.outline);
        disc(img, x, y, marker, fill);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_line_and_markers_and_leaves_the_rest() {
        let bg = Rgb([10, 10, 10]);
        let mut img = RgbImage::from_pixel(64, 64, bg);
        let style = PathStyle::default();
        // Horizontal path along row 32 of a 64 x 64 grid, from col 4 to col 59.
        let path: Vec<Cell> = (4..60).map(|c| (32, c)).collect();
        draw_path(&mut img, (64, 64), &path, &style);
        assert_eq!(*img.get_pixel(32, 32), style.line);
        assert_eq!(*img.get_pixel(4, 32), style.start);
        assert_eq!(*img.get_pixel(59, 32), style.goal);
        assert_eq!(*img.get_pixel(32, 5), bg);
        assert_eq!(*img.get_pixel(32, 60), bg);
    }

    #[test]
    fn scales_cells_to_a_larger_image() {
        let mut img = RgbImage::new(1024, 1024);
        let style = PathStyle::default();
        let path: Vec<Cell> = (0..16).map(|i| (i, i)).collect();
        draw_path(&mut img, (16, 16), &path, &style);
        // Cell (8, 8) is centred on pixel (544, 544) at 64 px per cell.
        assert_eq!(*img.get_pixel(544, 544), style.line);
        // The line is several pixels wide and outlined.
        assert_eq!(*img.get_pixel(545, 543), style.line);
        let across: Vec<_> = (530..560).map(|x| *img.get_pixel(x, 544)).collect();
        assert!(across.contains(&style.outline));
        assert_eq!(*img.get_pixel(544, 100), Rgb([0, 0, 0]));
        assert_eq!(*img.get_pixel(100, 544), Rgb([0, 0, 0]));
    }

    #[test]
    fn empty_or_degenerate_inputs_draw_nothing() {
        let mut img = RgbImage::new(8, 8);
        draw_path(&mut img, (8, 8), &[], &PathStyle::default());
        draw_path(&mut img, (0, 8), &[(1, 1)], &PathStyle::default());
        assert!(img.pixels().all(|p| *p == Rgb([0, 0, 0])));
        // Cells beyond the image are clipped, not a panic.
        draw_path(&mut img, (8, 8), &[(0, 0), (20, 20)], &PathStyle::default());
    }
}
