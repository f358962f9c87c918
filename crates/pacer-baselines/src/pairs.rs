//! Training data of the STERLING encoder: two views of the same ground patch from two robot
//! poses.
//!
//! STERLING pairs patches of one location seen from different points of a trajectory. Our
//! BEV renderer gives such pairs exactly: a random pose `A` (the world source's mix of walkway
//! and uniform poses), a second pose `B` a little further along (0.3-2.5 m ahead, up to
//! 0.8 m to the side, heading turned by up to 0.6 rad), both rendered; a ground point seen in
//! the middle of a 64 x 64 window of `A` is projected into `B` and the window around it is
//! cut there too. The two patches cover the same ground, turned by the heading change and
//! blurred differently (the BEV's footprint grows with distance), which is what the encoder
//! must be invariant to. A pair is kept only if both windows are at least 95 % inside the
//! valid area.

use image::RgbImage;
use rand::seq::SliceRandom;
use rand::Rng;
use rayon::prelude::*;

use pacer_data::source::{derive_rng, ViewSource};
use pacer_data::world_source::WorldSource;
use pacer_data::Pose;

use crate::error::Result;
use crate::patches::masked_crop;

const DOMAIN_PAIRS: u64 = 0x57e1_0001;
/// Pairs cut from one pair of views at most (spreads a set over many views).
const PER_VIEW_PAIR: usize = 4;
/// Smallest share of valid pixels in both windows of a pair.
const MIN_VALID: f32 = 0.95;

/// Two views of one ground patch.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewPair {
    /// The patch in the first view.
    pub a: RgbImage,
    /// The same ground in the second view.
    pub b: RgbImage,
}

fn to_world(p: &Pose, fwd: f64, left: f64) -> (f64, f64) {
    let (s, c) = p.yaw.sin_cos();
    (p.x + fwd * c - left * s, p.y + fwd * s + left * c)
}

fn to_robot(p: &Pose, x: f64, y: f64) -> (f64, f64) {
    let (s, c) = p.yaw.sin_cos();
    let (dx, dy) = (x - p.x, y - p.y);
    (dx * c + dy * s, -dx * s + dy * c)
}

/// Up to [`PER_VIEW_PAIR`] pairs from view pair `index` of the set with `seed`.
fn pairs_of_view(source: &WorldSource, size: u32, seed: u64, index: u64) -> Result<Vec<ViewPair>> {
    let mut rng = derive_rng(seed, DOMAIN_PAIRS, index);
    let key = source.sample_key(&mut rng)?;
    let world = &source.worlds()[key.scene];
    let renderer = source.renderer();
    let a = key.pose;
    let mut b = None;
    for _ in 0..8 {
        let (fwd, left) = (rng.random_range(0.3..2.5), rng.random_range(-0.8..0.8));
        let (x, y) = to_world(&a, fwd, left);
        let pose = Pose {
            x,
            y,
            yaw: a.yaw + rng.random_range(-0.6..0.6),
        };
        if renderer.fits(world, &pose) {
            b = Some(pose);
            break;
        }
    }
    let Some(b) = b else {
        return Ok(Vec::new());
    };
    let (va, vb) = (renderer.render(world, &a)?, renderer.render(world, &b)?);
    let cam = renderer.camera();
    let (w, h) = (cam.width as i64, cam.height as i64);
    let half = i64::from(size / 2);
    let mut centres: Vec<(i64, i64)> = (0..)
        .map(|k| half + 8 * k)
        .take_while(|&y| y + half <= h)
        .flat_map(|y| {
            (0..)
                .map(|k| half + 8 * k)
                .take_while(|&x| x + half <= w)
                .map(move |x| (x, y))
        })
        .collect();
    centres.shuffle(&mut rng);
    let mut out = Vec::new();
    for (cx, cy) in centres {
        if out.len() >= PER_VIEW_PAIR {
            break;
        }
        let (pa, sa) = masked_crop(&va.rgb, &va.valid, cx - half, cy - half, size);
        if sa < MIN_VALID {
            continue;
        }
        // The window's centre is the pixel corner (cx, cy): robot-frame ground point from
        // the BEV's cell geometry (row r's centre is near + (H - 1 - r + 0.5) cells ahead).
        let fwd = cam.near_m + (h - cy) as f64 * cam.cell_m;
        let left = (w as f64 / 2.0 - cx as f64) * cam.cell_m;
        let (gx, gy) = to_world(&a, fwd, left);
        let (fb, lb) = to_robot(&b, gx, gy);
        let cyb = (h as f64 - (fb - cam.near_m) / cam.cell_m).round() as i64;
        let cxb = (w as f64 / 2.0 - lb / cam.cell_m).round() as i64;
        let (pb, sb) = masked_crop(&vb.rgb, &vb.valid, cxb - half, cyb - half, size);
        if sb < MIN_VALID {
            continue;
        }
        out.push(ViewPair { a: pa, b: pb });
    }
    Ok(out)
}

/// `count` view pairs of `size x size` patches from `source`, deterministic for `seed` on any
/// number of threads (view pair i uses only `derive_rng(seed, _, i)`).
pub fn viewpoint_pairs(
    source: &WorldSource,
    count: usize,
    size: u32,
    seed: u64,
) -> Result<Vec<ViewPair>> {
    let mut out = Vec::with_capacity(count);
    let mut next = 0u64;
    // Chunks of a fixed size, merged in index order: the result does not depend on threads.
    const CHUNK: u64 = 32;
    while out.len() < count {
        let parts: Vec<Result<Vec<ViewPair>>> = (next..next + CHUNK)
            .into_par_iter()
            .map(|i| pairs_of_view(source, size, seed, i))
            .collect();
        for p in parts {
            out.extend(p?);
        }
        next += CHUNK;
        if next > 64 * count as u64 + 1024 {
            break;
        }
    }
    out.truncate(count);
    Ok(out)
}
