//! The ground-plane warp (inverse perspective mapping, the paper's static ground-plane
//! homography, lens distortion included) of a camera frame into the BEV [`Footprint`].
//!
//! [`GroundWarp::new`] precomputes, once per camera, each valid cell's taps: image byte offsets
//! with weights. A cell samples its own square of ground: where the camera's pixels are
//! smaller than the cell, a grid of up to [`GroundWarp::MAX_SUPERSAMPLE`]² points spaced about
//! one image pixel apart (the anti-aliasing: the cell averages what the camera saw of it);
//! where they are larger, one point at the cell centre. Each point is a bilinear lookup of
//! the image at the point's exact (distorted) projection. A cell is valid when its centre
//! projects onto the image, as in the data engine's renderer, so the two masks agree.
//! Warping a frame then costs one multiply-add per tap and channel.

use image::{GrayImage, RgbImage};

use super::{Camera, CameraError, Result};
use crate::footprint::Footprint;

/// Channel order of raw 8-bit frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChannelOrder {
    /// `rgb8`.
    Rgb,
    /// `bgr8` (OpenCV's and many ROS drivers' default).
    Bgr,
}

/// A BEV made by the warp: the image (black where invalid) and its validity mask.
#[derive(Debug, Clone, PartialEq)]
pub struct WarpedBev {
    /// RGB, footprint columns x rows.
    pub rgb: RgbImage,
    /// Row-major: the cells the camera sees.
    pub valid: Vec<bool>,
}

impl WarpedBev {
    /// The mask as an image: 255 where valid, 0 elsewhere (what `pacer costmap --mask` reads).
    pub fn mask_image(&self) -> GrayImage {
        let (w, h) = self.rgb.dimensions();
        let px = self
            .valid
            .iter()
            .map(|v| if *v { 255 } else { 0 })
            .collect();
        GrayImage::from_raw(w, h, px).expect("mask size is the BEV's")
    }
}

/// A camera's precomputed warp into a footprint.
#[derive(Debug, Clone)]
pub struct GroundWarp {
    footprint: Footprint,
    size: (u32, u32),
    valid: Vec<bool>,
    /// Valid cell indices.
    cells: Vec<u32>,
    /// `taps[start[i]..start[i + 1]]`: the taps of valid cell i.
    start: Vec<u32>,
    /// (byte offset of the pixel in an 8-bit 3-channel frame, weight); a cell's weights sum
    /// to 1.
    taps: Vec<(u32, f32)>,
}

impl GroundWarp {
    /// Most supersampling points per side of a cell (a near cell of a 1280 x 720 camera at
    /// the training pose spans about 40 x 30 pixels; 6 x 6 points, each bilinear, average it
    /// without aliasing its texture at the networks' 5 cm scale).
    pub const MAX_SUPERSAMPLE: usize = 6;

    /// The warp of `cam` (at its calibrated image size) into `fp`;
    /// [`CameraError::NoGround`] when the camera sees no cell of it.
    pub fn new(cam: &Camera, fp: &Footprint) -> Result<GroundWarp> {
        if !fp.is_sane() {
            return Err(CameraError::Invalid(format!("bad BEV footprint {fp:?}")));
        }
        let (w, h) = cam.image_size();
        let mut valid = vec![false; fp.len()];
        let mut cells = Vec::new();
        let mut start = vec![0u32];
        let mut taps: Vec<(u32, f32)> = Vec::new();
        let mut cell_taps: Vec<(u32, f32)> = Vec::new();
        let cell = fp.cell_m;
        let proj = |f: f64, l: f64| cam.project([f, l, 0.0]);
        for r in 0..fp.rows {
            for c in 0..fp.cols {
                let (f, l) = fp.cell_center(r, c);
                let Some((u, v)) = proj(f, l).filter(|&(u, v)| cam.in_image(u, v)) else {
                    continue;
                };
                let i = r * fp.cols + c;
                valid[i] = true;
                cells.push(i as u32);
                // Pixels spanned by the cell along forward and left (central differences).
                let e = cell / 8.0;
                let span = |a: Option<(f64, f64)>, b: Option<(f64, f64)>| match (a, b) {
                    (Some(a), Some(b)) => {
                        ((a.0 - b.0).hypot(a.1 - b.1) * cell / (2.0 * e)).max(0.0)
                    }
                    _ => 0.0,
                };
                let sf = span(proj(f + e, l), proj(f - e, l));
                let sl = span(proj(f, l + e), proj(f, l - e));
                let n = |s: f64| (s.ceil() as usize).clamp(1, Self::MAX_SUPERSAMPLE);
                let (nf, nl) = (n(sf), n(sl));
                cell_taps.clear();
                let mut points = 0usize;
                for a in 0..nf {
                    for b in 0..nl {
                        let p = if nf == 1 && nl == 1 {
                            Some((u, v))
                        } else {
                            let df = ((a as f64 + 0.5) / nf as f64 - 0.5) * cell;
                            let dl = ((b as f64 + 0.5) / nl as f64 - 0.5) * cell;
                            proj(f + df, l + dl).filter(|&(u, v)| cam.in_image(u, v))
                        };
                        if let Some((pu, pv)) = p {
                            points += 1;
                            bilinear_taps(pu, pv, w, h, &mut cell_taps);
                        }
                    }
                }
                if points == 0 {
                    // The cell's centre is on the image but none of its grid points are.
                    points = 1;
                    bilinear_taps(u, v, w, h, &mut cell_taps);
                }
                cell_taps.sort_unstable_by_key(|t| t.0);
                let inv = 1.0 / points as f32;
                let first = taps.len();
                for &(off, wt) in &cell_taps {
                    let merge = taps.len() > first && taps[taps.len() - 1].0 == off;
                    if merge {
                        let n = taps.len();
                        taps[n - 1].1 += wt * inv;
                    } else {
                        taps.push((off, wt * inv));
                    }
                }
                start.push(taps.len() as u32);
            }
        }
        if cells.is_empty() {
            return Err(CameraError::NoGround(no_ground_reason(cam, fp)));
        }
        Ok(GroundWarp {
            footprint: *fp,
            size: (w, h),
            valid,
            cells,
            start,
            taps,
        })
    }

    /// The footprint.
    pub fn footprint(&self) -> &Footprint {
        &self.footprint
    }

    /// The image size (width, height) the warp reads.
    pub fn image_size(&self) -> (u32, u32) {
        self.size
    }

    /// Row-major validity mask: the cells whose centre the camera sees.
    pub fn valid(&self) -> &[bool] {
        &self.valid
    }

    /// Share of the footprint's cells the camera sees (0..=1).
    pub fn coverage(&self) -> f64 {
        self.cells.len() as f64 / self.valid.len() as f64
    }

    /// Number of (pixel, weight) taps of the table.
    pub fn tap_count(&self) -> usize {
        self.taps.len()
    }

    /// The taps of cell `(row, col)` as (pixel x, pixel y, weight), if the cell is valid.
    pub fn cell_taps(&self, row: usize, col: usize) -> Option<Vec<(u32, u32, f32)>> {
        let i = (row * self.footprint.cols + col) as u32;
        let k = self.cells.binary_search(&i).ok()?;
        let w = self.size.0;
        let taps = &self.taps[self.start[k] as usize..self.start[k + 1] as usize];
        Some(
            taps.iter()
                .map(|&(off, wt)| ((off / 3) % w, (off / 3) / w, wt))
                .collect(),
        )
    }

    /// Warps an RGB frame of the camera's size.
    pub fn warp(&self, frame: &RgbImage) -> Result<WarpedBev> {
        let (w, h) = frame.dimensions();
        self.warp_raw(frame.as_raw(), w, h, ChannelOrder::Rgb)
    }

    /// Warps a raw 8-bit 3-channel frame (rows packed, no padding) of `width x height`.
    pub fn warp_raw(
        &self,
        data: &[u8],
        width: u32,
        height: u32,
        order: ChannelOrder,
    ) -> Result<WarpedBev> {
        if (width, height) != self.size {
            return Err(CameraError::ImageSize {
                got_w: width,
                got_h: height,
                cal_w: self.size.0,
                cal_h: self.size.1,
                hint: "",
            });
        }
        let need = width as usize * height as usize * 3;
        if data.len() != need {
            return Err(CameraError::Invalid(format!(
                "a {width} x {height} frame has {need} bytes, not {}",
                data.len()
            )));
        }
        let fp = &self.footprint;
        let mut out = vec![0u8; fp.len() * 3];
        self.warp_into(data, &mut out);
        if order == ChannelOrder::Bgr {
            for px in out.chunks_exact_mut(3) {
                px.swap(0, 2);
            }
        }
        let rgb = RgbImage::from_raw(fp.cols as u32, fp.rows as u32, out)
            .ok_or_else(|| CameraError::Invalid("BEV buffer size mismatch".into()))?;
        Ok(WarpedBev {
            rgb,
            valid: self.valid.clone(),
        })
    }

    /// The inner loop: fills the valid cells of `out` (3 bytes a cell) from `data`, whose
    /// size the caller has checked.
    fn warp_into(&self, data: &[u8], out: &mut [u8]) {
        for (k, &cell) in self.cells.iter().enumerate() {
            let taps = &self.taps[self.start[k] as usize..self.start[k + 1] as usize];
            let px = cell_pixel(data, taps);
            out[cell as usize * 3..cell as usize * 3 + 3].copy_from_slice(&px);
        }
    }
}

/// A cell's pixel: the weighted sum of its taps per channel, rounded (+0.5, truncated; the
/// sums are in 0..=255 by construction).
#[cfg(target_arch = "x86_64")]
fn cell_pixel(data: &[u8], taps: &[(u32, f32)]) -> [u8; 3] {
    // SAFETY: SSE2 is part of the x86-64 baseline: every x86-64 CPU has it.
    unsafe { cell_pixel_sse2(data, taps) }
}

// SSE2 by hand, because the compiler keeps the scalar loop's one running sum per channel,
// and a tap then waits for the previous tap's add. Four running sums of all three channels
// (a 4-lane vector each, taps dealt round-robin) take a 1280 x 720 frame from 1.3 to 0.9 ms
// (`pacer bench --only warp`, same machine, alternating runs). The order of the additions
// differs from the scalar loop's, so a channel can round one step apart from it where the
// sum is within a float's rounding of .5; a test bounds that against the scalar reference.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "sse2")]
fn cell_pixel_sse2(data: &[u8], taps: &[(u32, f32)]) -> [u8; 3] {
    use std::arch::x86_64::{
        __m128, __m128i, _mm_add_ps, _mm_cvtepi32_ps, _mm_cvtsi128_si32, _mm_cvtsi32_si128,
        _mm_cvttps_epi32, _mm_mul_ps, _mm_packs_epi32, _mm_packus_epi16, _mm_set1_ps,
        _mm_setzero_ps, _mm_setzero_si128, _mm_unpacklo_epi16, _mm_unpacklo_epi8,
    };
    let zero = _mm_setzero_si128();
    // A tap reads its pixel as four bytes (one load); the frame's last pixel has no fourth.
    let tap = |&(off, wt): &(u32, f32)| -> __m128 {
        let off = off as usize;
        let word = match data.get(off..off + 4) {
            Some(p) => i32::from_le_bytes([p[0], p[1], p[2], p[3]]),
            None => i32::from_le_bytes([data[off], data[off + 1], data[off + 2], 0]),
        };
        let v: __m128i = _mm_cvtsi32_si128(word);
        let v = _mm_unpacklo_epi16(_mm_unpacklo_epi8(v, zero), zero);
        _mm_mul_ps(_mm_cvtepi32_ps(v), _mm_set1_ps(wt))
    };
    let mut acc = [_mm_setzero_ps(); 4];
    let mut quads = taps.chunks_exact(4);
    for q in &mut quads {
        for (a, t) in acc.iter_mut().zip(q) {
            *a = _mm_add_ps(*a, tap(t));
        }
    }
    for t in quads.remainder() {
        acc[0] = _mm_add_ps(acc[0], tap(t));
    }
    let sum = _mm_add_ps(_mm_add_ps(acc[0], acc[1]), _mm_add_ps(acc[2], acc[3]));
    let r = _mm_cvttps_epi32(_mm_add_ps(sum, _mm_set1_ps(0.5)));
    let b = _mm_cvtsi128_si32(_mm_packus_epi16(_mm_packs_epi32(r, zero), zero)).to_le_bytes();
    [b[0], b[1], b[2]]
}

#[cfg(not(target_arch = "x86_64"))]
fn cell_pixel(data: &[u8], taps: &[(u32, f32)]) -> [u8; 3] {
    cell_pixel_scalar(data, taps)
}

/// [`cell_pixel`] one channel at a time, in tap order: the path of other architectures, and
/// the reference the vector version is tested against.
#[cfg(any(test, not(target_arch = "x86_64")))]
fn cell_pixel_scalar(data: &[u8], taps: &[(u32, f32)]) -> [u8; 3] {
    let mut acc = [0.0f32; 3];
    for &(off, wt) in taps {
        let p = &data[off as usize..off as usize + 3];
        acc[0] += f32::from(p[0]) * wt;
        acc[1] += f32::from(p[1]) * wt;
        acc[2] += f32::from(p[2]) * wt;
    }
    // (+0.5, truncate) rounds; `as` saturates to 0..=255.
    [
        (acc[0] + 0.5) as u8,
        (acc[1] + 0.5) as u8,
        (acc[2] + 0.5) as u8,
    ]
}

/// Appends the bilinear taps (byte offset, weight) of image point (u, v); the point is on
/// the image, and lookups past the outer pixel centres clamp to the edge.
fn bilinear_taps(u: f64, v: f64, w: u32, h: u32, out: &mut Vec<(u32, f32)>) {
    let (wf, hf) = (w as f64, h as f64);
    let u = u.clamp(0.0, wf - 1.0);
    let v = v.clamp(0.0, hf - 1.0);
    let x0 = (u.floor() as u32).min(w - 2);
    let y0 = (v.floor() as u32).min(h - 2);
    let (tx, ty) = ((u - x0 as f64) as f32, (v - y0 as f64) as f32);
    for (dx, dy, wt) in [
        (0, 0, (1.0 - tx) * (1.0 - ty)),
        (1, 0, tx * (1.0 - ty)),
        (0, 1, (1.0 - tx) * ty),
        (1, 1, tx * ty),
    ] {
        if wt > 0.0 {
            out.push((((y0 + dy) * w + x0 + dx) * 3, wt));
        }
    }
}

/// Why a camera sees nothing of the footprint, in words a user can act on.
fn no_ground_reason(cam: &Camera, fp: &Footprint) -> String {
    let m = cam.mount();
    let axis = cam.ray_in_base(0.0, 0.0);
    let pitch = m.rpy()[1].to_degrees();
    let where_ = format!("{:.2}-{:.2} m ahead", fp.near_m, fp.far_m());
    if m.height_m() <= 0.0 {
        format!(
            "it is {:.2} m above the ground; base_link's origin is on the ground, so the camera's z must be above 0",
            m.height_m()
        )
    } else if axis[0] <= 0.0 {
        format!("it faces backwards or sideways (optical axis {axis:.2?} in base_link); the footprint is {where_}")
    } else if axis[2] >= 0.0 {
        format!(
            "it looks level or up (pitch {pitch:.1} deg); it must look down at the ground {where_}"
        )
    } else {
        format!(
            "at {:.2} m high, pitched {pitch:.1} deg down, its image misses the ground {where_}",
            m.height_m()
        )
    }
}

#[cfg(test)]
mod vector_tests {
    use super::*;

    /// A frame of `w x h` pseudo-random bytes (a multiplicative hash, no RNG needed).
    fn noise(w: u32, h: u32) -> Vec<u8> {
        (0..w as usize * h as usize * 3)
            .map(|i| ((i as u64).wrapping_mul(2_654_435_761) >> 13) as u8)
            .collect()
    }

    /// The exact weighted sum (f64) rounded: what every channel approximates.
    fn exact(data: &[u8], taps: &[(u32, f32)]) -> [f64; 3] {
        let mut acc = [0.0f64; 3];
        for &(off, wt) in taps {
            for (ch, a) in acc.iter_mut().enumerate() {
                *a += f64::from(data[off as usize + ch]) * f64::from(wt);
            }
        }
        acc
    }

    #[test]
    fn vector_sums_match_the_scalar_and_exact_references() {
        // The bench's camera: near cells of up to 144 taps, far cells of 4, and every count
        // between, so all remainders of the four running sums occur.
        let cam = Camera::from_yaml(
            "image_width: 1280\nimage_height: 720\n\
             camera_matrix: {data: [640.0, 0.0, 639.5, 0.0, 640.0, 359.5, 0.0, 0.0, 1.0]}\n\
             distortion_model: plumb_bob\n\
             distortion_coefficients: {data: [-0.05, 0.01, 0.0, 0.0, 0.0]}\n\
             camera_pose: {height: 0.75, rpy_deg: [0.0, 30.0, 0.0]}\n",
        )
        .unwrap();
        let warp = GroundWarp::new(&cam, &Footprint::PACER).unwrap();
        let data = noise(1280, 720);
        let (mut channels, mut off_by_one, mut counts) = (0usize, 0usize, [0usize; 4]);
        for k in 0..warp.cells.len() {
            let taps = &warp.taps[warp.start[k] as usize..warp.start[k + 1] as usize];
            counts[taps.len() % 4] += 1;
            let (v, s, e) = (
                cell_pixel(&data, taps),
                cell_pixel_scalar(&data, taps),
                exact(&data, taps),
            );
            for ch in 0..3 {
                channels += 1;
                // Both round the same sum to within a float's error of it.
                assert!(
                    (f64::from(v[ch]) - e[ch]).abs() <= 0.5 + 1e-3,
                    "cell {k}: {v:?} {e:?}"
                );
                assert!(v[ch].abs_diff(s[ch]) <= 1, "cell {k}: {v:?} {s:?}");
                off_by_one += usize::from(v[ch] != s[ch]);
            }
        }
        assert!(
            counts.iter().all(|&n| n > 0),
            "tap counts mod 4: {counts:?}"
        );
        // A channel differs only where its sum is within rounding of .5: a handful.
        assert!(
            off_by_one * 1000 <= channels,
            "{off_by_one} of {channels} differ"
        );
        // The warp writes what the cells compute, where the mask says.
        let bev = warp.warp_raw(&data, 1280, 720, ChannelOrder::Rgb).unwrap();
        for (k, &cell) in warp.cells.iter().enumerate() {
            let taps = &warp.taps[warp.start[k] as usize..warp.start[k + 1] as usize];
            let i = cell as usize * 3;
            assert_eq!(bev.rgb.as_raw()[i..i + 3], cell_pixel(&data, taps));
        }
    }

    #[test]
    fn the_last_pixel_of_the_frame_is_read_as_three_bytes() {
        // 2 x 2 pixels: the last one starts 3 bytes before the end, so it has no fourth byte.
        let data: Vec<u8> = (10..22).collect();
        assert_eq!(cell_pixel(&data, &[(9, 1.0)]), [19, 20, 21]);
        assert_eq!(cell_pixel(&data, &[(0, 1.0)]), [10, 11, 12]);
        // Five taps: one round of the four sums and a remainder; hand-computed.
        let taps = [(0, 0.2), (3, 0.2), (6, 0.2), (9, 0.2), (9, 0.2)];
        // R: 0.2 * (10 + 13 + 16 + 19 + 19) = 15.4 -> 15.
        assert_eq!(cell_pixel(&data, &taps), [15, 16, 17]);
        assert_eq!(cell_pixel(&data, &taps), cell_pixel_scalar(&data, &taps));
    }
}
