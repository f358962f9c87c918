//! A perspective frame of a [`World`] seen through a [`Camera`] on a robot at a [`Pose`]:
//! the data engine's camera image, with the world label under each pixel. The world is flat
//! ground; rays that miss it see a plain sky.
//!
//! Each pixel averages the world over its own footprint on the ground (as a sensor
//! integrates its pixel's area): a grid of up to [`MAX_PIXEL_SAMPLES`]² rays through the
//! pixel, one where the pixel covers less than half a world pixel, each ray a bilinear world
//! lookup. Rays come from inverting the lens model at the pixel corners (Newton's method),
//! interpolated inside the pixel; the warp goes the other way (forward projection), so a round
//! trip through both checks one against the other.

use image::RgbImage;
use rayon::prelude::*;

use super::Camera;
use crate::bev::Pose;
use crate::error::{Result, WorldError};
use crate::world::World;

/// Label of a pixel that sees no ground of the world (sky, or ground outside the world).
pub const NO_GROUND: u16 = u16::MAX;

/// Most rays per side of a pixel.
pub const MAX_PIXEL_SAMPLES: usize = 6;

/// Colour of rays above the horizon.
const SKY: [f32; 3] = [170.0, 190.0, 215.0];
/// Colour of ground outside the world.
const OUTSIDE: [f32; 3] = [0.0, 0.0, 0.0];

/// A rendered camera frame.
#[derive(Debug, Clone)]
pub struct CameraFrame {
    /// RGB at the camera's calibrated size.
    pub rgb: RgbImage,
    /// Row-major world label under each pixel's centre; [`NO_GROUND`] for sky or outside.
    pub labels: Vec<u16>,
}

/// Renders what `cam`, on a robot at `pose` in `world`, sees.
pub fn render_camera(world: &World, pose: &Pose, cam: &Camera) -> Result<CameraFrame> {
    if !(pose.x.is_finite() && pose.y.is_finite() && pose.yaw.is_finite()) {
        return Err(WorldError::Invalid(format!("pose {pose:?} is not finite")));
    }
    let (w, h) = cam.image_size();
    let (w, h) = (w as usize, h as usize);
    // Undistorted normalised coordinates of every pixel corner: (w + 1) x (h + 1).
    let corners: Vec<Option<(f64, f64)>> = (0..=h)
        .into_par_iter()
        .flat_map_iter(|j| (0..=w).map(move |i| cam.normalized(i as f64 - 0.5, j as f64 - 0.5)))
        .collect();
    let look = WorldLook::new(world, pose);
    let mut rgb = vec![0u8; w * h * 3];
    let mut labels = vec![NO_GROUND; w * h];
    rgb.par_chunks_mut(w * 3)
        .zip(labels.par_chunks_mut(w))
        .enumerate()
        .for_each(|(j, (row, lab))| {
            for i in 0..w {
                let c = |di: usize, dj: usize| corners[(j + dj) * (w + 1) + i + di];
                let quad = match (c(0, 0), c(1, 0), c(0, 1), c(1, 1)) {
                    (Some(a), Some(b), Some(cc), Some(d)) => Some([a, b, cc, d]),
                    _ => None,
                };
                let (col, label) = match quad {
                    Some(q) => pixel(cam, &look, &q),
                    // The lens model does not reach this pixel's corners: the centre alone.
                    None => match cam.normalized(i as f64, j as f64) {
                        Some(p) => pixel(cam, &look, &[p; 4]),
                        None => (OUTSIDE, NO_GROUND),
                    },
                };
                for (o, v) in row[i * 3..i * 3 + 3].iter_mut().zip(col) {
                    *o = (v + 0.5) as u8;
                }
                lab[i] = label;
            }
        });
    let rgb = RgbImage::from_raw(w as u32, h as u32, rgb)
        .ok_or_else(|| WorldError::Invalid("camera frame buffer size mismatch".into()))?;
    Ok(CameraFrame { rgb, labels })
}

/// One pixel from its corners' normalised coordinates (top-left, top-right, bottom-left,
/// bottom-right): mean colour of its rays and the label under its centre.
fn pixel(cam: &Camera, look: &WorldLook<'_>, q: &[(f64, f64); 4]) -> ([f32; 3], u16) {
    let at = |s: f64, t: f64| {
        let a =
            (q[0].0 * (1.0 - s) + q[1].0 * s) * (1.0 - t) + (q[2].0 * (1.0 - s) + q[3].0 * s) * t;
        let b =
            (q[0].1 * (1.0 - s) + q[1].1 * s) * (1.0 - t) + (q[2].1 * (1.0 - s) + q[3].1 * s) * t;
        cam.ground_of_normalized(a, b)
    };
    let g: Vec<Option<(f64, f64)>> = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
        .iter()
        .map(|&(s, t)| at(s, t))
        .collect();
    let res = look.world.resolution();
    let n = |d: f64| ((2.0 * d / res).ceil() as usize).clamp(1, MAX_PIXEL_SAMPLES);
    let dist = |a: Option<(f64, f64)>, b: Option<(f64, f64)>| match (a, b) {
        (Some(a), Some(b)) => Some((a.0 - b.0).hypot(a.1 - b.1)),
        _ => None,
    };
    // Rays per side: enough to see every half world pixel of the footprint; the full grid
    // where a corner is above the horizon (the pixel mixes sky and ground).
    let (nu, nv) = match (
        dist(g[0], g[1]).zip(dist(g[2], g[3])),
        dist(g[0], g[2]).zip(dist(g[1], g[3])),
    ) {
        (Some((a, b)), Some((c, d))) => (n(a.max(b)), n(c.max(d))),
        _ => (MAX_PIXEL_SAMPLES, MAX_PIXEL_SAMPLES),
    };
    let mut acc = [0.0f32; 3];
    for a in 0..nu {
        for b in 0..nv {
            let (s, t) = ((a as f64 + 0.5) / nu as f64, (b as f64 + 0.5) / nv as f64);
            let c = match at(s, t) {
                Some((f, l)) => look.colour(f, l),
                None => SKY,
            };
            for (a, v) in acc.iter_mut().zip(c) {
                *a += v;
            }
        }
    }
    let k = 1.0 / (nu * nv) as f32;
    let label = at(0.5, 0.5)
        .and_then(|(f, l)| look.label(f, l))
        .unwrap_or(NO_GROUND);
    (acc.map(|v| v * k), label)
}

/// World lookups in the robot frame of one pose.
struct WorldLook<'a> {
    world: &'a World,
    pose: &'a Pose,
    sin_cos: (f64, f64),
}

impl<'a> WorldLook<'a> {
    fn new(world: &'a World, pose: &'a Pose) -> Self {
        WorldLook {
            world,
            pose,
            sin_cos: pose.yaw.sin_cos(),
        }
    }

    fn to_world(&self, f: f64, l: f64) -> (f64, f64) {
        let (s, c) = self.sin_cos;
        (self.pose.x + f * c - l * s, self.pose.y + f * s + l * c)
    }

    fn label(&self, f: f64, l: f64) -> Option<u16> {
        let (x, y) = self.to_world(f, l);
        self.world.label_at(x, y)
    }

    /// Bilinear world colour at robot-frame ground point (f, l), with the conventions of the
    /// BEV renderer (pixel centres at (i + 0.5) x resolution, clamped at the border).
    fn colour(&self, f: f64, l: f64) -> [f32; 3] {
        let (x, y) = self.to_world(f, l);
        let w = self.world;
        let (wm, hm) = (w.width_m(), w.height_m());
        if !(x >= 0.0 && y >= 0.0 && x < wm && y < hm) {
            return OUTSIDE;
        }
        let (ww, wh) = (w.width(), w.height());
        let inv = 1.0 / w.resolution();
        let u = (x * inv - 0.5).clamp(0.0, ww as f64 - 1.001);
        let v = (wh as f64 - y * inv - 0.5).clamp(0.0, wh as f64 - 1.001);
        let (iu, iv) = (u as usize, v as usize);
        let (tu, tv) = ((u - iu as f64) as f32, (v - iv as f64) as f32);
        let src = w.rgb.as_raw();
        let px = |i: usize| {
            [
                f32::from(src[i * 3]),
                f32::from(src[i * 3 + 1]),
                f32::from(src[i * 3 + 2]),
            ]
        };
        let i00 = iv * ww + iu;
        let (p00, p10, p01, p11) = (px(i00), px(i00 + 1), px(i00 + ww), px(i00 + ww + 1));
        let mut out = [0.0f32; 3];
        for ch in 0..3 {
            let a = p00[ch] + (p10[ch] - p00[ch]) * tu;
            let b = p01[ch] + (p11[ch] - p01[ch]) * tu;
            out[ch] = a + (b - a) * tv;
        }
        out
    }
}
