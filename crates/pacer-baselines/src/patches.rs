//! Patch helpers shared by training and inference: RGB to `[0, 1]` planar floats, the eight
//! square symmetries (training augmentation), fitting a patch to the network's side, and
//! mean-filling pixels a window does not see.

use image::RgbImage;
use rand::Rng;

/// Appends `img` as planar `[3, h, w]` floats in `[0, 1]` to `out`.
pub fn push_planar(img: &RgbImage, out: &mut Vec<f32>) {
    let (w, h) = img.dimensions();
    let plane = (w * h) as usize;
    let start = out.len();
    out.resize(start + 3 * plane, 0.0);
    for (i, px) in img.pixels().enumerate() {
        for c in 0..3 {
            out[start + c * plane + i] = f32::from(px[c]) / 255.0;
        }
    }
}

/// One of the 8 symmetries of the square (`t` in `0..8`: rotations by `t % 4` quarter turns,
/// mirrored first when `t >= 4`). BEV terrain has no preferred orientation (it turns with the
/// robot's yaw), so training sees every one.
pub fn dihedral(img: &RgbImage, t: u8) -> RgbImage {
    let (w, h) = img.dimensions();
    debug_assert_eq!(w, h, "dihedral needs a square patch");
    let n = w;
    let mut out = RgbImage::new(n, n);
    for y in 0..n {
        for x in 0..n {
            let (mut sx, mut sy) = (x, y);
            if t >= 4 {
                sx = n - 1 - sx;
            }
            for _ in 0..(t % 4) {
                // Quarter turn: output (x, y) reads input (y, n-1-x).
                let (a, b) = (sy, n - 1 - sx);
                sx = a;
                sy = b;
            }
            out.put_pixel(x, y, *img.get_pixel(sx, sy));
        }
    }
    out
}

/// `img` made `size x size`: a larger image is centre-cropped, a smaller one is mirror-tiled
/// around its centre. Neither resamples, so the ground scale (5 cm per pixel) the networks
/// were trained on is kept, which a resize would break.
pub fn fit_square(img: &RgbImage, size: u32) -> RgbImage {
    let (w, h) = img.dimensions();
    if (w, h) == (size, size) {
        return img.clone();
    }
    // Mirror index: ..., 1, 0, 0, 1, ..., n-1, n-1, n-2, ... (period 2n).
    let reflect = |i: i64, n: i64| -> u32 {
        let p = i.rem_euclid(2 * n);
        (if p < n { p } else { 2 * n - 1 - p }) as u32
    };
    let ox = (i64::from(w) - i64::from(size)) / 2;
    let oy = (i64::from(h) - i64::from(size)) / 2;
    RgbImage::from_fn(size, size, |x, y| {
        let sx = reflect(i64::from(x) + ox, i64::from(w));
        let sy = reflect(i64::from(y) + oy, i64::from(h));
        *img.get_pixel(sx, sy)
    })
}

/// The `size x size` crop of `rgb` with top-left `(x0, y0)` (may leave the image); pixels
/// outside the image or not `valid` take the mean colour of the seen ones. Returns the crop
/// and the share of seen pixels (0 when none: the crop is then black).
///
/// Mean-filling makes a border window look like a flat patch of its own terrain rather than
/// half black, which neither network has seen as a terrain.
pub fn masked_crop(rgb: &RgbImage, valid: &[bool], x0: i64, y0: i64, size: u32) -> (RgbImage, f32) {
    let (w, h) = rgb.dimensions();
    let seen = |x: i64, y: i64| -> bool {
        x >= 0
            && y >= 0
            && x < i64::from(w)
            && y < i64::from(h)
            && valid[(y as usize) * w as usize + x as usize]
    };
    let mut sum = [0u64; 3];
    let mut n = 0u64;
    for y in y0..y0 + i64::from(size) {
        for x in x0..x0 + i64::from(size) {
            if seen(x, y) {
                let p = rgb.get_pixel(x as u32, y as u32);
                for c in 0..3 {
                    sum[c] += u64::from(p[c]);
                }
                n += 1;
            }
        }
    }
    // Rounded mean; black when nothing is seen (such a window is never scored).
    let fill = image::Rgb(sum.map(|s| (s + n / 2).checked_div(n).unwrap_or(0) as u8));
    let crop = RgbImage::from_fn(size, size, |x, y| {
        let (sx, sy) = (x0 + i64::from(x), y0 + i64::from(y));
        if seen(sx, sy) {
            *rgb.get_pixel(sx as u32, sy as u32)
        } else {
            fill
        }
    });
    (crop, n as f32 / (size * size) as f32)
}

/// Replaces the pixels of `img` on one side of a random line through it by the mean colour
/// of the others, covering up to about half the patch: training sees what border windows look
/// like at inference ([`masked_crop`]).
pub fn random_mean_fill<R: Rng + ?Sized>(img: &mut RgbImage, rng: &mut R) {
    let (w, h) = img.dimensions();
    let angle: f32 = rng.random_range(0.0..std::f32::consts::TAU);
    let (s, c) = angle.sin_cos();
    // Offset of the line from the centre: 0 hides half the patch, larger offsets less.
    let r = 0.5 * w.max(h) as f32 * rng.random_range(0.0f32..0.9);
    let hidden = |x: u32, y: u32| {
        let dx = x as f32 + 0.5 - w as f32 / 2.0;
        let dy = y as f32 + 0.5 - h as f32 / 2.0;
        dx * c + dy * s > r
    };
    let mut sum = [0u64; 3];
    let mut n = 0u64;
    for (x, y, p) in img.enumerate_pixels() {
        if !hidden(x, y) {
            for ch in 0..3 {
                sum[ch] += u64::from(p[ch]);
            }
            n += 1;
        }
    }
    if n == 0 {
        return;
    }
    let fill = image::Rgb([(sum[0] / n) as u8, (sum[1] / n) as u8, (sum[2] / n) as u8]);
    for (x, y, p) in img.enumerate_pixels_mut() {
        if hidden(x, y) {
            *p = fill;
        }
    }
}

/// Scales the brightness of `img` by a factor in `[0.85, 1.15]` and each channel by another
/// in `[0.95, 1.05]`: photos of one terrain class differ this much in exposure and white
/// balance, and the classifier must name the class, not the photo.
pub fn colour_jitter<R: Rng + ?Sized>(img: &mut RgbImage, rng: &mut R) {
    let b: f32 = rng.random_range(0.85..1.15);
    let f: [f32; 3] = std::array::from_fn(|_| b * rng.random_range(0.95f32..1.05));
    for p in img.pixels_mut() {
        for c in 0..3 {
            p[c] = (f32::from(p[c]) * f[c] + 0.5).clamp(0.0, 255.0) as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numbered(n: u32) -> RgbImage {
        RgbImage::from_fn(n, n, |x, y| image::Rgb([x as u8, y as u8, 0]))
    }

    #[test]
    fn dihedral_gives_eight_distinct_symmetries() {
        let img = numbered(4);
        let all: Vec<RgbImage> = (0..8).map(|t| dihedral(&img, t)).collect();
        for i in 0..8 {
            for j in 0..i {
                assert_ne!(all[i], all[j], "{i} and {j}");
            }
        }
        assert_eq!(all[0], img);
        // Four quarter turns are the identity.
        let mut r = img.clone();
        for _ in 0..4 {
            r = dihedral(&r, 1);
        }
        assert_eq!(r, img);
    }

    #[test]
    fn fit_square_crops_and_mirrors_without_resampling() {
        let img = numbered(8);
        let c = fit_square(&img, 4);
        assert_eq!(*c.get_pixel(0, 0), image::Rgb([2, 2, 0]));
        let m = fit_square(&img, 12);
        // Offset -2: columns read 1, 0, 0, 1, ..., 7, 7, 6.
        let row: Vec<u8> = (0..12).map(|x| m.get_pixel(x, 5)[0]).collect();
        assert_eq!(row, vec![1, 0, 0, 1, 2, 3, 4, 5, 6, 7, 7, 6]);
    }

    #[test]
    fn masked_crop_fills_unseen_pixels_with_the_mean() {
        let rgb = RgbImage::from_fn(4, 2, |x, _| image::Rgb([if x < 2 { 10 } else { 30 }, 0, 0]));
        let valid = vec![true, true, true, false, true, true, true, false];
        let (crop, share) = masked_crop(&rgb, &valid, 1, -1, 4);
        // Seen: (1,0),(2,0),(1,1),(2,1) -> 10,30,10,30 -> mean 20.
        assert!((share - 4.0 / 16.0).abs() < 1e-6);
        assert_eq!(crop.get_pixel(0, 1)[0], 10);
        assert_eq!(crop.get_pixel(1, 1)[0], 30);
        assert_eq!(crop.get_pixel(2, 1)[0], 20);
        assert_eq!(crop.get_pixel(0, 0)[0], 20);
    }
}
