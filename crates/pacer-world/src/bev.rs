//! Bird's-eye views rendered from a robot pose in a [`World`](crate::World).
//!
//! # Geometry ([`BevCamera::default`])
//!
//! A forward pinhole camera at the robot's origin, 0.75 m above flat ground, pitched 30° down,
//! 90° horizontal field of view, a 960 x 720 image (square pixels, so 73.7° vertical). The BEV
//! is the inverse-perspective (ground-plane homography) warp of that image onto a metric grid:
//!
//! - 128 rows x 256 columns of 5 cm x 5 cm cells: **6.4 m deep x 12.8 m wide**;
//! - the last row (bottom) starts 0.40 m ahead of the robot, the first row (top) ends 6.80 m
//!   ahead; column 0 is the robot's left, the centre line between columns 127 and 128 is
//!   straight ahead;
//! - a cell is valid when its centre projects into the camera image. The valid area is a
//!   trapezoid: about 30 cells wide at the bottom row, 250 of 256 at the top row;
//! - each cell averages the world over the ground footprint of 1.5 camera pixels around its
//!   centre (supersampled, bilinear world lookups). The footprint grows with distance, mostly
//!   along the viewing direction (about 0.2 m long at the far edge), which gives the blur that
//!   grows towards the top of real IPM BEV images.
//!
//! [`BevRenderer::new`] precomputes, once per camera, each cell's ground offsets in the robot
//! frame; rendering a view then costs one rotation + bilinear lookup per sample.

use image::RgbImage;
use pacer_core::Texture;
use rand::Rng;

use crate::error::{Result, WorldError};
use crate::footprint::Footprint;
use crate::texture::{PreparedTexture, TexParams, TexSampler};
use crate::world::World;

/// A robot pose in the world frame (metres, radians; yaw 0 = facing +x, counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    /// x in metres.
    pub x: f64,
    /// y in metres.
    pub y: f64,
    /// Heading in radians.
    pub yaw: f64,
}

/// Geometry of the forward camera whose ground-plane homography produces the BEV. Its
/// footprint fields default to [`Footprint::PACER`] ([`BevCamera::footprint`]); as a
/// calibrated camera it is [`BevCamera::camera_model`] (shipped as
/// `examples/camera/pacer_training_camera.yaml`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BevCamera {
    /// BEV height in pixels (the paper: 128).
    pub height: usize,
    /// BEV width in pixels (the paper: 256).
    pub width: usize,
    /// Ground size of one BEV cell (metres, square cells).
    pub cell_m: f64,
    /// Distance ahead of the robot of the BEV's bottom edge (metres).
    pub near_m: f64,
    /// Camera height above the ground (metres).
    pub cam_height_m: f64,
    /// Camera pitch below the horizon (radians).
    pub pitch_rad: f64,
    /// Horizontal field of view (radians).
    pub hfov_rad: f64,
    /// Camera image width (pixels); with `image_height_px` it sets the vertical field of view
    /// (square pixels) and the resolution that limits BEV sharpness far away.
    pub image_width_px: usize,
    /// Camera image height (pixels).
    pub image_height_px: usize,
    /// Size of the resampling footprint in camera pixels (1.5 = the image pixel plus the
    /// bilinear interpolation of the warp).
    pub footprint_px: f64,
}

impl Default for BevCamera {
    fn default() -> Self {
        let fp = Footprint::PACER;
        BevCamera {
            height: fp.rows,
            width: fp.cols,
            cell_m: fp.cell_m,
            near_m: fp.near_m,
            cam_height_m: 0.75,
            pitch_rad: 30f64.to_radians(),
            hfov_rad: 90f64.to_radians(),
            image_width_px: 960,
            image_height_px: 720,
            footprint_px: 1.5,
        }
    }
}

impl BevCamera {
    fn focal(&self) -> f64 {
        self.image_width_px as f64 * 0.5 / (self.hfov_rad * 0.5).tan()
    }

    /// Robot-frame ground point (forward, left) metres of the centre of BEV cell `(row, col)`.
    pub fn cell_center(&self, row: usize, col: usize) -> (f64, f64) {
        self.footprint().cell_center(row, col)
    }

    /// Camera image coordinates (u right, v down, pixels) of a robot-frame ground point, if it
    /// is in front of the camera.
    pub fn project(&self, fwd: f64, left: f64) -> Option<(f64, f64)> {
        let (s, c) = self.pitch_rad.sin_cos();
        let h = self.cam_height_m;
        let xc = -left;
        let yc = -fwd * s + h * c;
        let zc = fwd * c + h * s;
        if zc <= 1e-6 {
            return None;
        }
        let f = self.focal();
        Some((
            self.image_width_px as f64 * 0.5 + f * xc / zc,
            self.image_height_px as f64 * 0.5 + f * yc / zc,
        ))
    }

    /// Robot-frame ground point (forward, left) seen at camera image point `(u, v)`, if that
    /// ray hits the ground.
    pub fn ground_from_image(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let (s, c) = self.pitch_rad.sin_cos();
        let f = self.focal();
        let dx = (u - self.image_width_px as f64 * 0.5) / f;
        let dy = (v - self.image_height_px as f64 * 0.5) / f;
        // Ray direction in (forward, left, up).
        let fwd = -s * dy + c;
        let left = -dx;
        let up = -c * dy - s;
        if up >= -1e-9 {
            return None;
        }
        let t = self.cam_height_m / -up;
        Some((t * fwd, t * left))
    }

    /// Whether the centre of a BEV cell is seen by the camera.
    pub fn is_valid(&self, row: usize, col: usize) -> bool {
        let (f, l) = self.cell_center(row, col);
        self.project(f, l).is_some_and(|(u, v)| {
            u >= 0.0
                && v >= 0.0
                && u < self.image_width_px as f64
                && v < self.image_height_px as f64
        })
    }

    /// Row-major validity mask of the BEV (the camera's trapezoid).
    pub fn valid_mask(&self) -> Vec<bool> {
        (0..self.height)
            .flat_map(|r| (0..self.width).map(move |c| (r, c)))
            .map(|(r, c)| self.is_valid(r, c))
            .collect()
    }

    fn check(&self) -> Result<()> {
        let ok = self.height > 0
            && self.width > 0
            && self.cell_m > 0.0
            && self.near_m >= 0.0
            && self.cam_height_m > 0.0
            && self.hfov_rad > 0.0
            && self.hfov_rad < std::f64::consts::PI
            && self.image_width_px > 0
            && self.image_height_px > 0
            && self.footprint_px >= 0.0;
        if ok {
            Ok(())
        } else {
            Err(WorldError::Invalid(format!("bad BEV camera {self:?}")))
        }
    }
}

/// What the robot sees: BEV image, validity mask and the labels under the same warp.
///
/// Row 0 is the far edge, the last row is just in front of the robot; columns run left to right
/// across the robot's view.
#[derive(Debug, Clone)]
pub struct BevView {
    /// RGB image, `width x height`.
    pub rgb: RgbImage,
    /// Row-major validity mask (inside the camera's trapezoid).
    pub valid: Vec<bool>,
    /// Row-major world label per pixel; meaningless where `valid` is false.
    pub labels: Vec<u16>,
}

/// A camera with its per-cell sampling pattern precomputed; renders BEV views fast.
#[derive(Debug, Clone)]
pub struct BevRenderer {
    cam: BevCamera,
    valid: Vec<bool>,
    /// Valid cell indices.
    cells: Vec<u32>,
    /// Robot-frame centre (fwd, left) of each valid cell.
    centers: Vec<[f64; 2]>,
    /// `samples[start[i]..start[i+1]]`: robot-frame sample points of valid cell i.
    start: Vec<u32>,
    samples: Vec<[f32; 2]>,
    /// Points whose inclusion in the world guarantees every sample is inside.
    hull: Vec<[f64; 2]>,
}

impl BevRenderer {
    /// Precomputes the sampling pattern of `cam`.
    #[allow(clippy::needless_range_loop)]
    pub fn new(cam: &BevCamera) -> Result<Self> {
        cam.check()?;
        let (h, w) = (cam.height, cam.width);
        let mut valid = vec![false; h * w];
        let mut cells = Vec::new();
        let mut centers = Vec::new();
        let mut start = vec![0u32];
        let mut samples = Vec::new();
        let b = cam.footprint_px;
        for r in 0..h {
            for c in 0..w {
                if !cam.is_valid(r, c) {
                    continue;
                }
                let i = r * w + c;
                valid[i] = true;
                cells.push(i as u32);
                let (f, l) = cam.cell_center(r, c);
                centers.push([f, l]);
                let (u, v) = cam.project(f, l).unwrap_or((0.0, 0.0));
                let g = |du: f64, dv: f64| cam.ground_from_image(u + du, v + dv);
                // Jacobian of image -> ground at the cell centre (central differences).
                let jac = match (g(0.5, 0.0), g(-0.5, 0.0), g(0.0, 0.5), g(0.0, -0.5)) {
                    (Some(a), Some(b2), Some(c2), Some(d)) => {
                        Some([[a.0 - b2.0, a.1 - b2.1], [c2.0 - d.0, c2.1 - d.1]])
                    }
                    _ => None,
                };
                let before = samples.len();
                if let Some(j) = jac {
                    let len = |v: [f64; 2]| (v[0] * v[0] + v[1] * v[1]).sqrt();
                    let nu = ((len(j[0]) * b / cam.cell_m).ceil() as usize).clamp(1, 5);
                    let nv = ((len(j[1]) * b / cam.cell_m).ceil() as usize).clamp(1, 6);
                    for a in 0..nu {
                        for bb in 0..nv {
                            let (su, sv) = if nu == 1 && nv == 1 {
                                (0.0, 0.0)
                            } else {
                                (
                                    ((a as f64 + 0.5) / nu as f64 - 0.5) * b,
                                    ((bb as f64 + 0.5) / nv as f64 - 0.5) * b,
                                )
                            };
                            let p = [
                                f + j[0][0] * su + j[1][0] * sv,
                                l + j[0][1] * su + j[1][1] * sv,
                            ];
                            samples.push([p[0] as f32, p[1] as f32]);
                        }
                    }
                } else {
                    samples.push([f as f32, l as f32]);
                }
                debug_assert!(samples.len() > before);
                start.push(samples.len() as u32);
            }
        }
        if cells.is_empty() {
            return Err(WorldError::Invalid(
                "BEV camera sees no ground cell (check pitch, field of view and near_m)".into(),
            ));
        }
        // The convex hull of every sample point: the world (a rectangle) contains all samples
        // iff it contains the hull's vertices.
        let pts: Vec<[f64; 2]> = samples
            .iter()
            .map(|p| [f64::from(p[0]), f64::from(p[1])])
            .collect();
        let hull = convex_hull(pts);
        Ok(BevRenderer {
            cam: cam.clone(),
            valid,
            cells,
            centers,
            start,
            samples,
            hull,
        })
    }

    /// The camera.
    pub fn camera(&self) -> &BevCamera {
        &self.cam
    }

    /// Row-major validity mask.
    pub fn valid(&self) -> &[bool] {
        &self.valid
    }

    /// Largest distance (metres) from the robot of any ground point the view reads.
    pub fn reach_m(&self) -> f64 {
        self.hull
            .iter()
            .map(|p| (p[0] * p[0] + p[1] * p[1]).sqrt())
            .fold(0.0, f64::max)
    }

    /// World point (metres) of the centre of BEV cell `(row, col)` seen from `pose`.
    pub fn ground_point(&self, pose: &Pose, row: usize, col: usize) -> (f64, f64) {
        let (f, l) = self.cam.cell_center(row, col);
        to_world(pose, f, l)
    }

    /// Whether every ground point the view of `pose` reads lies inside `world`.
    pub fn fits(&self, world: &World, pose: &Pose) -> bool {
        let (wm, hm) = (world.width_m(), world.height_m());
        let margin = world.resolution();
        let (s, c) = pose.yaw.sin_cos();
        self.hull.iter().all(|p| {
            let (x, y) = (pose.x + p[0] * c - p[1] * s, pose.y + p[0] * s + p[1] * c);
            x >= margin && y >= margin && x <= wm - margin && y <= hm - margin
        })
    }

    fn check_pose(&self, world: &World, pose: &Pose) -> Result<()> {
        if pose.x.is_finite()
            && pose.y.is_finite()
            && pose.yaw.is_finite()
            && self.fits(world, pose)
        {
            Ok(())
        } else {
            Err(WorldError::PoseOutsideWorld {
                x: pose.x,
                y: pose.y,
                yaw: pose.yaw,
                width_m: world.width_m(),
                height_m: world.height_m(),
            })
        }
    }

    /// Renders the view from `pose`; [`WorldError::PoseOutsideWorld`] if it leaves the world.
    pub fn render(&self, world: &World, pose: &Pose) -> Result<BevView> {
        self.render_with_prepared(world, pose, &[], 0)
    }

    /// Renders the view from `pose` with the terrain of each overridden label re-textured with
    /// its replacement texture (D_synthetic). Every world pixel of an overridden label that the
    /// view reads is re-textured as the world render textures a pixel (random rotation, tile
    /// size and colour jitter drawn from `seed` and the label, the world's shading when known),
    /// once per call and only inside the view; the BEV then resamples those pixels with the
    /// same footprint blur as the rest. Labels and validity are those of [`Self::render`];
    /// cells whose footprint reads no overridden pixel are identical to [`Self::render`]'s.
    /// Cost: about 0.3 us per re-textured world pixel on top of [`Self::render`] (a few ms
    /// when most of the view is replaced).
    pub fn render_with(
        &self,
        world: &World,
        pose: &Pose,
        overrides: &[(u16, &Texture)],
        seed: u64,
    ) -> Result<BevView> {
        let prepared: Vec<(u16, PreparedTexture)> = overrides
            .iter()
            .map(|(l, t)| (*l, PreparedTexture::new(t)))
            .collect();
        let refs: Vec<(u16, &PreparedTexture)> = prepared.iter().map(|(l, t)| (*l, t)).collect();
        self.render_with_prepared(world, pose, &refs, seed)
    }

    /// [`Self::render_with`] with textures prepared once by the caller (saves ~0.3 ms per
    /// override).
    pub fn render_with_prepared(
        &self,
        world: &World,
        pose: &Pose,
        overrides: &[(u16, &PreparedTexture)],
        seed: u64,
    ) -> Result<BevView> {
        self.check_pose(world, pose)?;
        let (bw, bh) = (self.cam.width, self.cam.height);
        let (ww, wh) = (world.width(), world.height());
        let res = world.resolution();
        let inv = 1.0 / res;
        let src = world.rgb.as_raw();
        let labels_w = &world.labels;
        let (sy, cy) = pose.yaw.sin_cos();
        // World pixel coords of a robot-frame point: col = (x + f c - l s)/res,
        // row = H - (y + f s + l c)/res.
        let (c0, cf, cl) = ((pose.x * inv) as f32, (cy * inv) as f32, (-sy * inv) as f32);
        let (r0, rf, rl) = (
            (wh as f64 - pose.y * inv) as f32,
            (-sy * inv) as f32,
            (-cy * inv) as f32,
        );
        let samplers: Vec<(u16, TexSampler<'_>)> = overrides
            .iter()
            .map(|(l, t)| {
                (
                    *l,
                    t.sampler(&TexParams::for_override(seed, *l, t.tile_m), res),
                )
            })
            .collect();
        let mut out = vec![0u8; bw * bh * 3];
        let mut labels = vec![0u16; bw * bh];
        let geo = Geo {
            pose,
            inv,
            ww,
            wh,
            lin: [c0, cf, cl, r0, rf, rl],
        };
        if samplers.is_empty() {
            self.fill(&geo, labels_w, &mut out, &mut labels, |i| {
                [
                    f32::from(src[i * 3]),
                    f32::from(src[i * 3 + 1]),
                    f32::from(src[i * 3 + 2]),
                ]
            });
        } else {
            // Overridden world pixels are re-textured lazily, once each, exactly as the world
            // render textures a pixel (texture at the pixel centre x shading, rounded to
            // 8 bits); the BEV then resamples them like any other world pixel.
            let (mut b0, mut b1) = ([f32::MAX; 2], [f32::MIN; 2]);
            for p in &self.hull {
                let (fw, lf) = (p[0] as f32, p[1] as f32);
                let (pc, pr) = (c0 + cf * fw + cl * lf, r0 + rf * fw + rl * lf);
                b0 = [b0[0].min(pc), b0[1].min(pr)];
                b1 = [b1[0].max(pc), b1[1].max(pr)];
            }
            let bc0 = (b0[0] - 2.0).max(0.0) as usize;
            let br0 = (b0[1] - 2.0).max(0.0) as usize;
            let bc1 = ((b1[0] + 2.0).max(0.0) as usize).min(ww - 1);
            let br1 = ((b1[1] + 2.0).max(0.0) as usize).min(wh - 1);
            let bw_ = bc1.saturating_sub(bc0) + 1;
            let bh_ = br1.saturating_sub(br0) + 1;
            // 0 = not computed yet, else 0x0100_0000 | rgb.
            let mut cache = vec![0u32; bw_ * bh_];
            let shade = world.shade.as_ref();
            self.fill(&geo, labels_w, &mut out, &mut labels, |i| {
                let lab = labels_w[i];
                let Some(smp) = samplers.iter().find(|(ol, _)| *ol == lab).map(|(_, s)| s) else {
                    return [
                        f32::from(src[i * 3]),
                        f32::from(src[i * 3 + 1]),
                        f32::from(src[i * 3 + 2]),
                    ];
                };
                let (col, row) = (i % ww, i / ww);
                let k = if (bc0..=bc1).contains(&col) && (br0..=br1).contains(&row) {
                    Some((row - br0) * bw_ + (col - bc0))
                } else {
                    None
                };
                if let Some(v) = k.map(|k| cache[k]).filter(|v| *v != 0) {
                    return [
                        ((v >> 16) & 255) as f32,
                        ((v >> 8) & 255) as f32,
                        (v & 255) as f32,
                    ];
                }
                let x = (col as f64 + 0.5) * res;
                let y = ((wh - row) as f64 - 0.5) * res;
                let c = smp.at(x as f32, y as f32);
                let f = shade.map_or(1.0, |sh| sh.at_px(col, row));
                let q = |v: f32| (v * f + 0.5).clamp(0.0, 255.0) as u8;
                let (r, g, b) = (q(c[0]), q(c[1]), q(c[2]));
                if let Some(k) = k {
                    cache[k] =
                        0x0100_0000 | (u32::from(r) << 16) | (u32::from(g) << 8) | u32::from(b);
                }
                [f32::from(r), f32::from(g), f32::from(b)]
            });
        }
        let rgb = RgbImage::from_raw(bw as u32, bh as u32, out)
            .ok_or_else(|| WorldError::Invalid("BEV buffer size mismatch".into()))?;
        Ok(BevView {
            rgb,
            valid: self.valid.clone(),
            labels,
        })
    }

    /// Fills every valid cell: its label (nearest, at the cell centre) and its colour (mean of
    /// bilinear lookups of `texel(world pixel index)` at the cell's samples).
    fn fill(
        &self,
        g: &Geo<'_>,
        labels_w: &[u16],
        out: &mut [u8],
        labels: &mut [u16],
        mut texel: impl FnMut(usize) -> [f32; 3],
    ) {
        let (ww, wh) = (g.ww, g.wh);
        let [c0, cf, cl, r0, rf, rl] = g.lin;
        let (sy, cy) = g.pose.yaw.sin_cos();
        let hpx = wh as f64;
        let (wwf, whf) = (ww as f32, wh as f32);
        for (k, &cell) in self.cells.iter().enumerate() {
            let cell = cell as usize;
            let [f, l] = self.centers[k];
            let (x, y) = (g.pose.x + f * cy - l * sy, g.pose.y + f * sy + l * cy);
            // Both are positive (the pose fits), so truncation is `floor`, as in
            // `World::label_at`.
            let col = (x * g.inv).max(0.0) as usize;
            let row = (hpx - y * g.inv).max(0.0) as usize;
            labels[cell] = labels_w[row.min(wh - 1) * ww + col.min(ww - 1)];
            let ss = &self.samples[self.start[k] as usize..self.start[k + 1] as usize];
            let mut acc = [0.0f32; 3];
            for s in ss {
                let pc = c0 + cf * s[0] + cl * s[1];
                let pr = r0 + rf * s[0] + rl * s[1];
                let u = (pc - 0.5).clamp(0.0, wwf - 1.001);
                let v = (pr - 0.5).clamp(0.0, whf - 1.001);
                let (iu, iv) = (u as usize, v as usize);
                let (tu, tv) = (u - iu as f32, v - iv as f32);
                let i00 = iv * ww + iu;
                let (p00, p10) = (texel(i00), texel(i00 + 1));
                let (p01, p11) = (texel(i00 + ww), texel(i00 + ww + 1));
                for ch in 0..3 {
                    let a = p00[ch] + (p10[ch] - p00[ch]) * tu;
                    let b = p01[ch] + (p11[ch] - p01[ch]) * tu;
                    acc[ch] += a + (b - a) * tv;
                }
            }
            let n = 1.0 / ss.len() as f32;
            for ch in 0..3 {
                // (+0.5, truncate) rounds without a libm call; `as` saturates to 0..=255.
                out[cell * 3 + ch] = (acc[ch] * n + 0.5) as u8;
            }
        }
    }

    /// A uniformly random pose (position and heading) whose whole view is inside `world`.
    pub fn random_pose(&self, world: &World, rng: &mut impl Rng) -> Result<Pose> {
        let reach = self.reach_m();
        let (wm, hm) = (world.width_m(), world.height_m());
        if wm < 2.0 * self.hull_min_extent() || hm < 2.0 * self.hull_min_extent() {
            return Err(self.too_small(world));
        }
        for _ in 0..20_000 {
            let pose = Pose {
                x: rng.random_range(0.0..wm),
                y: rng.random_range(0.0..hm),
                yaw: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            };
            // Quick accept when the whole reach disk fits (with the margin `fits` keeps).
            let r = reach + world.resolution() * 1.01;
            if (pose.x >= r && pose.y >= r && pose.x <= wm - r && pose.y <= hm - r)
                || self.fits(world, &pose)
            {
                return Ok(pose);
            }
        }
        Err(self.too_small(world))
    }

    /// A random pose standing on one of `labels` (e.g. [`World::walkway_labels`]) and heading
    /// along it: of 16 headings, one of those that stay longest on those labels over the next
    /// 4 m, jittered by up to ±10°. Falls back to [`Self::random_pose`] when no such pose is
    /// found (or `labels` is empty).
    pub fn random_pose_on(
        &self,
        world: &World,
        rng: &mut impl Rng,
        labels: &[u16],
    ) -> Result<Pose> {
        if labels.is_empty() {
            return self.random_pose(world, rng);
        }
        let (wm, hm) = (world.width_m(), world.height_m());
        for _ in 0..400 {
            let (x, y) = (rng.random_range(0.0..wm), rng.random_range(0.0..hm));
            if !world.label_at(x, y).is_some_and(|l| labels.contains(&l)) {
                continue;
            }
            let mut best: Vec<(usize, f64)> = Vec::new();
            let phase = rng.random_range(0.0..std::f64::consts::TAU / 16.0);
            for k in 0..16 {
                let yaw = phase + k as f64 * std::f64::consts::TAU / 16.0;
                let (s, c) = yaw.sin_cos();
                let run = (1..=16)
                    .take_while(|i| {
                        let d = *i as f64 * 0.25;
                        world
                            .label_at(x + c * d, y + s * d)
                            .is_some_and(|l| labels.contains(&l))
                    })
                    .count();
                best.push((run, yaw));
            }
            let top = best.iter().map(|b| b.0).max().unwrap_or(0);
            let cands: Vec<f64> = best.iter().filter(|b| b.0 == top).map(|b| b.1).collect();
            let yaw = cands[rng.random_range(0..cands.len())] + rng.random_range(-0.17..0.17);
            let yaw = (yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            let pose = Pose { x, y, yaw };
            if self.fits(world, &pose) {
                return Ok(pose);
            }
        }
        self.random_pose(world, rng)
    }

    fn hull_min_extent(&self) -> f64 {
        // Half of the smallest square side that can hold the view in some heading.
        let (mut fmin, mut fmax, mut lmin, mut lmax) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for p in &self.hull {
            fmin = fmin.min(p[0]);
            fmax = fmax.max(p[0]);
            lmin = lmin.min(p[1]);
            lmax = lmax.max(p[1]);
        }
        (fmax - fmin).min(lmax - lmin) * 0.5
    }

    fn too_small(&self, world: &World) -> WorldError {
        WorldError::Invalid(format!(
            "world of {:.1} x {:.1} m is too small to hold a {:.1} m BEV view",
            world.width_m(),
            world.height_m(),
            self.reach_m()
        ))
    }
}

/// Convex hull (Andrew's monotone chain), counter-clockwise, without collinear points.
fn convex_hull(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// Per-view world geometry: world pixel coordinates of robot-frame points are
/// `col = lin[0] + lin[1] f + lin[2] l`, `row = lin[3] + lin[4] f + lin[5] l`.
struct Geo<'a> {
    pose: &'a Pose,
    inv: f64,
    ww: usize,
    wh: usize,
    lin: [f32; 6],
}

#[inline]
fn to_world(pose: &Pose, f: f64, l: f64) -> (f64, f64) {
    let (s, c) = pose.yaw.sin_cos();
    (pose.x + f * c - l * s, pose.y + f * s + l * c)
}

/// Renders one view with a renderer built for the call (prefer a reused [`BevRenderer`]).
pub fn render_bev(world: &World, pose: &Pose, cam: &BevCamera) -> Result<BevView> {
    BevRenderer::new(cam)?.render(world, pose)
}

/// [`BevRenderer::render_with`] with a renderer built for the call.
pub fn render_bev_with(
    world: &World,
    pose: &Pose,
    cam: &BevCamera,
    overrides: &[(u16, &Texture)],
    seed: u64,
) -> Result<BevView> {
    BevRenderer::new(cam)?.render_with(world, pose, overrides, seed)
}

impl World {
    /// A random pose whose whole view (camera `cam`) is inside the world. Builds the camera's
    /// sampling pattern each call; in loops use [`BevRenderer::random_pose`].
    pub fn random_pose(&self, cam: &BevCamera, rng: &mut impl Rng) -> Result<Pose> {
        BevRenderer::new(cam)?.random_pose(self, rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::WorldStyle;
    use crate::splits::{Split, TerrainSplits};
    use crate::world::WorldConfig;
    use pacer_core::terrain::bundled_terrain_dir;
    use pacer_core::TerrainLibrary;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use std::sync::OnceLock;

    fn lib() -> &'static TerrainLibrary {
        static LIB: OnceLock<TerrainLibrary> = OnceLock::new();
        LIB.get_or_init(|| TerrainLibrary::load(&bundled_terrain_dir()).unwrap())
    }

    fn world() -> &'static World {
        static W: OnceLock<World> = OnceLock::new();
        W.get_or_init(|| {
            let lib = lib();
            let cfg = WorldConfig {
                style: WorldStyle::Campus,
                seed: 11,
                width: 640,
                height: 640,
                ..WorldConfig::default()
            };
            World::generate(lib, &TerrainSplits::new(lib), Split::All, &cfg).unwrap()
        })
    }

    #[test]
    fn mask_is_a_trapezoid_widening_to_the_far_edge() {
        let cam = BevCamera::default();
        let m = cam.valid_mask();
        let (h, w) = (cam.height, cam.width);
        let count = |r: usize| (0..w).filter(|&c| m[r * w + c]).count();
        for r in 1..h {
            assert!(count(r) <= count(r - 1), "row {r} wider than row {}", r - 1);
        }
        assert!(count(h - 1) > 10 && count(h - 1) < 60, "{}", count(h - 1));
        assert!(count(0) > 240);
        assert!(m[(h - 1) * w + w / 2] && m[(h - 1) * w + w / 2 - 1]);
        assert!(!m[(h - 1) * w] && !m[h * w - 1]);
        // Symmetric left/right.
        for r in 0..h {
            for c in 0..w {
                assert_eq!(m[r * w + c], m[r * w + (w - 1 - c)]);
            }
        }
        let rdr = BevRenderer::new(&cam).unwrap();
        assert_eq!(rdr.valid(), &m[..]);
        // The hull is small and holds every sample.
        assert!(rdr.hull.len() < 64, "{}", rdr.hull.len());
        let hull = &rdr.hull;
        for s in &rdr.samples {
            let p = [f64::from(s[0]), f64::from(s[1])];
            for i in 0..hull.len() {
                let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
                let cr = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
                assert!(cr >= -1e-9, "sample {p:?} outside the hull");
            }
        }
    }

    #[test]
    fn projection_round_trips_and_blur_grows_with_distance() {
        let cam = BevCamera::default();
        let (u, v) = cam.project(3.0, -1.0).unwrap();
        let (f, l) = cam.ground_from_image(u, v).unwrap();
        assert!((f - 3.0).abs() < 1e-9 && (l + 1.0).abs() < 1e-9);
        let rdr = BevRenderer::new(&cam).unwrap();
        let n_near = rdr.start[rdr.start.len() - 1] - rdr.start[rdr.start.len() - 2];
        let n_far = rdr.start[1] - rdr.start[0];
        assert!(n_far > n_near, "far {n_far} near {n_near}");
    }

    #[test]
    fn labels_under_the_warp_match_label_at() {
        let w = world();
        let rdr = BevRenderer::new(&BevCamera::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..5 {
            let pose = rdr.random_pose(w, &mut rng).unwrap();
            let v = rdr.render(w, &pose).unwrap();
            let cam = rdr.camera();
            for r in (0..cam.height).step_by(7) {
                for c in (0..cam.width).step_by(5) {
                    let i = r * cam.width + c;
                    if !v.valid[i] {
                        assert_eq!(v.rgb.as_raw()[i * 3..i * 3 + 3], [0, 0, 0]);
                        continue;
                    }
                    let (x, y) = rdr.ground_point(&pose, r, c);
                    assert_eq!(Some(v.labels[i]), w.label_at(x, y));
                }
            }
        }
    }

    #[test]
    fn pose_outside_is_an_error() {
        let w = world();
        let rdr = BevRenderer::new(&BevCamera::default()).unwrap();
        for pose in [
            Pose {
                x: 1.0,
                y: 16.0,
                yaw: std::f64::consts::PI,
            },
            Pose {
                x: 16.0,
                y: 30.0,
                yaw: std::f64::consts::FRAC_PI_2,
            },
            Pose {
                x: -5.0,
                y: -5.0,
                yaw: 0.0,
            },
            Pose {
                x: f64::NAN,
                y: 5.0,
                yaw: 0.0,
            },
        ] {
            match rdr.render(w, &pose) {
                Err(WorldError::PoseOutsideWorld { .. }) => {}
                other => panic!("{pose:?}: {:?}", other.map(|_| ())),
            }
        }
        assert!(rdr
            .render(
                w,
                &Pose {
                    x: 16.0,
                    y: 16.0,
                    yaw: 0.3
                }
            )
            .is_ok());
    }

    #[test]
    fn random_poses_fit_and_walkway_poses_stand_on_walkways() {
        let w = world();
        let cam = BevCamera::default();
        let rdr = BevRenderer::new(&cam).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let walk = w.walkway_labels();
        let mut on = 0;
        for _ in 0..30 {
            let p = rdr.random_pose(w, &mut rng).unwrap();
            assert!(rdr.fits(w, &p));
            let q = rdr.random_pose_on(w, &mut rng, &walk).unwrap();
            assert!(rdr.fits(w, &q));
            if walk.contains(&w.label_at(q.x, q.y).unwrap()) {
                on += 1;
            }
        }
        assert!(on >= 25, "{on}");
        // The quick-accept disk of `random_pose` lies inside what `fits` accepts.
        let r = rdr.reach_m() + w.resolution() * 1.01;
        for k in 0..64 {
            let yaw = k as f64 * 0.1;
            for (x, y) in [(r, r), (w.width_m() - r, w.height_m() - r)] {
                assert!(rdr.fits(w, &Pose { x, y, yaw }), "{x} {y} {yaw}");
            }
        }
        // Same RNG seed, same poses.
        let a = w
            .random_pose(&cam, &mut ChaCha8Rng::seed_from_u64(9))
            .unwrap();
        let b = w
            .random_pose(&cam, &mut ChaCha8Rng::seed_from_u64(9))
            .unwrap();
        assert_eq!(a, b);
        let tiny = World::new(
            RgbImage::new(50, 50),
            vec![0; 2500],
            crate::world::Legend {
                resolution_m_per_px: 0.05,
                entries: vec![crate::world::LegendEntry {
                    index: 0,
                    name: "grass".into(),
                    group: pacer_core::TerrainGroup::Campus,
                    texture: "x".into(),
                }],
                world: None,
            },
        )
        .unwrap();
        assert!(tiny.random_pose(&cam, &mut rng).is_err());
    }

    #[test]
    fn overrides_change_only_pixels_near_overridden_labels() {
        let w = world();
        let lib = lib();
        let rdr = BevRenderer::new(&BevCamera::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let tex = &lib
            .class(pacer_core::TerrainGroup::Novel, "snow")
            .unwrap()
            .textures[0];
        let grass = w.label_of("grass").unwrap();
        let mut tested = 0;
        for _ in 0..20 {
            let pose = rdr.random_pose(w, &mut rng).unwrap();
            let base = rdr.render(w, &pose).unwrap();
            let n_grass = base
                .labels
                .iter()
                .zip(&base.valid)
                .filter(|(l, v)| **v && **l == grass)
                .count();
            if n_grass < 500 {
                continue;
            }
            tested += 1;
            let ov = rdr.render_with(w, &pose, &[(grass, tex)], 5).unwrap();
            assert_eq!(ov.labels, base.labels);
            assert_eq!(ov.valid, base.valid);
            let cam = rdr.camera();
            let (hh, ww) = (cam.height as i64, cam.width as i64);
            let mut changed = 0;
            for r in 0..hh {
                for c in 0..ww {
                    let i = (r * ww + c) as usize;
                    if !base.valid[i] {
                        assert_eq!(ov.rgb.as_raw()[i * 3..i * 3 + 3], [0, 0, 0]);
                        continue;
                    }
                    let differs =
                        ov.rgb.as_raw()[i * 3..i * 3 + 3] != base.rgb.as_raw()[i * 3..i * 3 + 3];
                    if base.labels[i] == grass {
                        changed += usize::from(differs);
                        continue;
                    }
                    // Pixels with no grass within the footprint reach must be unchanged.
                    let near_grass = (-4..=4).any(|dr| {
                        (-2..=2).any(|dc| {
                            let (rr, cc) = (r + dr, c + dc);
                            rr >= 0
                                && cc >= 0
                                && rr < hh
                                && cc < ww
                                && base.labels[(rr * ww + cc) as usize] == grass
                        })
                    });
                    if !near_grass {
                        assert!(!differs, "pixel ({r},{c}) changed but is far from grass");
                    }
                }
            }
            assert!(
                changed * 10 > n_grass * 8,
                "only {changed} of {n_grass} grass pixels changed"
            );
            // Deterministic in the seed.
            let again = rdr.render_with(w, &pose, &[(grass, tex)], 5).unwrap();
            assert_eq!(again.rgb, ov.rgb);
            if tested >= 3 {
                break;
            }
        }
        assert!(tested > 0);
    }
}
