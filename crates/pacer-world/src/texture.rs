//! Texturing: turning a [`Layout`] into an RGB aerial image, and sampling a terrain texture at
//! any world point (which the BEV renderer uses for D_synthetic texture replacement).
//!
//! Each region is textured with its class's texture, with its own random rotation, tile size
//! and colour/brightness/saturation jitter ([`TexParams`]). Textures are minified through a
//! box-filtered mip chain so that no detail finer than a world pixel aliases.
//!
//! Seams and repetition are hidden in one of three ways ([`PreparedTexture::mode`]):
//!
//! - **Tile**: regular patterns (bricks, setts, tiles, planks...) whose image tiles seamlessly
//!   are plainly tiled, rotated and phase-shifted per region, so the pattern stays intact;
//! - **Mirror**: regular patterns whose image does not tile are tiled with every other copy
//!   mirrored, which leaves no seam;
//! - **Blend**: everything else is "tiled and blended" (Heitz & Neyret 2018, Deliot & Heitz
//!   2019): the plane is covered by a triangle lattice whose every vertex shows the texture at
//!   a random offset and rotation, and the three patches of a point are mixed (low
//!   frequencies linearly, detail with variance-preserving weights). The result has neither
//!   seams nor visible repetition and keeps the texture's contrast.
//!
//! A world-wide shading map ([`ShadeMap`]: slow brightness variation, soft shadows beside tall
//! vegetation and soft tree-canopy shadows) multiplies the result.

use image::RgbImage;
use pacer_core::{Texture, TexturePattern};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::layout::Layout;
use crate::noise::{fbm, floor_f32, hash2, mix64, unit, CoarseField};

/// How a texture hides its tile seams.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TexMode {
    /// Plain wrap-around tiling (seamless regular patterns).
    Tile,
    /// Mirrored tiling (regular patterns whose image does not tile: mirroring every other
    /// copy leaves no seam).
    Mirror,
    /// Tiling and blending of randomly offset and rotated patches (unstructured textures).
    Blend,
}

/// How texel indices outside the image are folded back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fold {
    Wrap,
    Mirror,
}

#[derive(Debug, Clone)]
struct Mip {
    w: usize,
    h: usize,
    px: Vec<[f32; 3]>,
}

impl Mip {
    fn downsample(&self) -> Mip {
        let (w, h) = ((self.w / 2).max(1), (self.h / 2).max(1));
        let mut px = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let mut s = [0.0f32; 3];
                for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                    let p = self.px
                        [(2 * y + dy).min(self.h - 1) * self.w + (2 * x + dx).min(self.w - 1)];
                    for c in 0..3 {
                        s[c] += p[c] * 0.25;
                    }
                }
                px.push(s);
            }
        }
        Mip { w, h, px }
    }

    /// Bilinear sample at texel coordinates (texel centres at integer + 0.5).
    #[inline]
    fn bilinear(&self, u: f32, v: f32, fold: Fold) -> [f32; 3] {
        let (x, y) = (u - 0.5, v - 0.5);
        let (fx, fy) = (floor_f32(x), floor_f32(y));
        let (tx, ty) = (x - fx, y - fy);
        let (ix, iy) = (fx as i64, fy as i64);
        let (x0, x1) = (
            fold_index(ix, self.w, fold),
            fold_index(ix + 1, self.w, fold),
        );
        let (y0, y1) = (
            fold_index(iy, self.h, fold) * self.w,
            fold_index(iy + 1, self.h, fold) * self.w,
        );
        let (p00, p10) = (self.px[y0 + x0], self.px[y0 + x1]);
        let (p01, p11) = (self.px[y1 + x0], self.px[y1 + x1]);
        let mut o = [0.0f32; 3];
        for c in 0..3 {
            let a = p00[c] + (p10[c] - p00[c]) * tx;
            let b = p01[c] + (p11[c] - p01[c]) * tx;
            o[c] = a + (b - a) * ty;
        }
        o
    }
}

/// Folds texel index `x` into `0..n` (power-of-two sizes take the fast path).
#[inline]
fn fold_index(x: i64, n: usize, fold: Fold) -> usize {
    let n = n as i64;
    if n & (n - 1) == 0 {
        match fold {
            Fold::Wrap => (x & (n - 1)) as usize,
            Fold::Mirror => {
                let r = x & (2 * n - 1);
                (if r < n { r } else { 2 * n - 1 - r }) as usize
            }
        }
    } else {
        match fold {
            Fold::Wrap => x.rem_euclid(n) as usize,
            Fold::Mirror => {
                let r = x.rem_euclid(2 * n);
                (if r < n { r } else { 2 * n - 1 - r }) as usize
            }
        }
    }
}

/// 64 rotations (cos, sin) for the per-patch rotation of blended textures.
fn rotations() -> &'static [(f32, f32); 64] {
    static R: std::sync::OnceLock<[(f32, f32); 64]> = std::sync::OnceLock::new();
    R.get_or_init(|| {
        let mut t = [(1.0f32, 0.0f32); 64];
        for (i, r) in t.iter_mut().enumerate() {
            let a = i as f64 / 64.0 * std::f64::consts::TAU;
            *r = (a.cos() as f32, a.sin() as f32);
        }
        t
    })
}

/// A texture ready for sampling: mip chain, seam handling mode.
#[derive(Debug, Clone)]
pub struct PreparedTexture {
    /// Texture file (relative to the terrain root).
    pub file: String,
    /// Class or kind name (the folder above the file).
    pub kind: String,
    /// Typical metres of ground one image covers (regions jitter it): the class's `tile_m` in
    /// `terrains.yaml`, else a guess from the kind name ([`nominal_tile_m`]).
    pub tile_m: f32,
    /// Seam handling.
    pub mode: TexMode,
    /// Whether the image wraps around without a visible seam.
    pub tileable: bool,
    /// Whether patches may be rotated independently (isotropic, unstructured texture).
    pub isotropic: bool,
    mips: Vec<Mip>,
}

/// Name fragments of regular, oriented patterns: the guess where `terrains.yaml` gives a
/// class no `pattern`.
const REGULAR: [&str; 12] = [
    "brick",
    "tile",
    "setts",
    "plank",
    "deck",
    "grating",
    "paving",
    "flagstone",
    "mosaic",
    "cobble",
    "slab",
    "plough",
];

impl PreparedTexture {
    /// Prepares `tex` (a fraction of a millisecond for 256 x 256).
    pub fn new(tex: &Texture) -> Self {
        let kind = tex.file.rsplit('/').nth(1).unwrap_or("").to_owned();
        let (w, h) = (tex.image.width() as usize, tex.image.height() as usize);
        let (w, h) = (w.max(1), h.max(1));
        let mut px = Vec::with_capacity(w * h);
        if tex.image.width() == 0 || tex.image.height() == 0 {
            px.push([128.0; 3]);
        } else {
            px.extend(
                tex.image
                    .pixels()
                    .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]),
            );
        }
        let base = Mip { w, h, px };
        let tileable = seam_ratio(&base) < 1.6;
        let regular = match tex.look.pattern {
            Some(p) => p == TexturePattern::Regular,
            None => REGULAR
                .iter()
                .any(|k| tex.file.contains(k) || kind.contains(k)),
        };
        let tile_m = tex.look.tile_m.unwrap_or_else(|| nominal_tile_m(&kind));
        let mode = match (regular, tileable) {
            (true, true) => TexMode::Tile,
            (true, false) => TexMode::Mirror,
            (false, _) => TexMode::Blend,
        };
        let mut mips = vec![base];
        while mips.last().is_some_and(|m| m.w > 4 && m.h > 4) {
            let next = mips.last().map(Mip::downsample);
            mips.extend(next);
        }
        PreparedTexture {
            file: tex.file.clone(),
            kind,
            tile_m,
            mode,
            tileable,
            isotropic: !regular,
            mips,
        }
    }

    fn low_level(&self) -> usize {
        self.mips
            .iter()
            .position(|m| m.w.min(m.h) <= 8)
            .unwrap_or(self.mips.len() - 1)
    }

    /// Texture (width, height) in pixels (level 0).
    pub fn size(&self) -> (usize, usize) {
        (self.mips[0].w, self.mips[0].h)
    }

    /// A sampler for this texture with `params` in a world of `resolution` m/px.
    pub fn sampler(&self, params: &TexParams, resolution: f64) -> TexSampler<'_> {
        let (w, _) = self.size();
        // texels (level 0) per world pixel
        let tpp = w as f64 * resolution / params.tile_m as f64;
        let level = (tpp.max(1.0).log2().round() as usize).min(self.mips.len() - 1);
        TexSampler {
            tex: self,
            mip: &self.mips[level],
            low: &self.mips[self.low_level()],
            rot: rotations(),
            k: 1.0 / params.tile_m,
            cos: params.angle.cos(),
            sin: params.angle.sin(),
            p: *params,
        }
    }
}

/// Ratio of the mean colour jump across the wrap-around seams to that between neighbouring
/// interior pixels (about 1 for a seamless tile).
fn seam_ratio(m: &Mip) -> f32 {
    if m.w < 4 || m.h < 4 {
        return 1.0;
    }
    let d =
        |a: [f32; 3], b: [f32; 3]| (a[0] - b[0]).abs() + (a[1] - b[1]).abs() + (a[2] - b[2]).abs();
    let at = |x: usize, y: usize| m.px[y * m.w + x];
    let (mut seam, mut ns) = (0.0f64, 0usize);
    for x in 0..m.w {
        seam += d(at(x, 0), at(x, m.h - 1)) as f64;
        ns += 1;
    }
    for y in 0..m.h {
        seam += d(at(0, y), at(m.w - 1, y)) as f64;
        ns += 1;
    }
    let (mut inner, mut ni) = (0.0f64, 0usize);
    for y in 0..m.h - 1 {
        for x in 0..m.w - 1 {
            inner += (d(at(x, y), at(x + 1, y)) + d(at(x, y), at(x, y + 1))) as f64 * 0.5;
            ni += 1;
        }
    }
    let inner = inner / ni as f64;
    if inner < 1e-6 {
        return 1.0;
    }
    ((seam / ns as f64) / inner) as f32
}

/// Typical ground size (metres) covered by one texture image of a kind, guessed from its name
/// where `terrains.yaml` gives the class no `tile_m`.
pub fn nominal_tile_m(kind: &str) -> f32 {
    const TABLE: [(&str, f32); 24] = [
        ("grass_field", 9.0),
        ("plough", 10.0),
        ("grass", 6.0),
        ("bush", 5.5),
        ("mulch", 4.5),
        ("marble", 4.0),
        ("pebble", 3.6),
        ("brick", 3.2),
        ("concrete", 6.0),
        ("asphalt", 6.0),
        ("water", 12.0),
        ("snow", 7.0),
        ("ice", 8.0),
        ("sand", 6.0),
        ("wood", 3.6),
        ("setts", 3.4),
        ("cobble", 3.6),
        ("tiles", 3.0),
        ("grating", 2.2),
        ("gravel", 4.0),
        ("mud", 5.5),
        ("moss", 5.0),
        ("rock", 5.0),
        ("field", 8.0),
    ];
    TABLE
        .iter()
        .find(|(k, _)| kind.contains(k))
        .map(|(_, v)| *v)
        .unwrap_or(5.0)
}

/// Per-region texture transform and colour jitter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TexParams {
    /// Ground size (metres) covered by one texture image.
    pub tile_m: f32,
    /// Rotation of the texture (radians).
    pub angle: f32,
    /// Phase offset (texture units, `[0, 1)`).
    pub offset: [f32; 2],
    /// Brightness multiplier.
    pub brightness: f32,
    /// Per-channel gain.
    pub gain: [f32; 3],
    /// Saturation multiplier.
    pub saturation: f32,
    /// Seed of the blend lattice's random patch offsets.
    pub seed: u64,
}

impl TexParams {
    /// Deterministic random parameters for a texture of typical tile size `nominal_tile_m`
    /// ([`PreparedTexture::tile_m`]), drawn from `seed`.
    pub fn random(seed: u64, nominal_tile_m: f32) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(mix64(seed));
        let tile_m = nominal_tile_m * rng.random_range(0.8f32..1.25);
        TexParams {
            tile_m,
            angle: rng.random_range(0.0..std::f32::consts::TAU),
            offset: [rng.random_range(0.0..1.0), rng.random_range(0.0..1.0)],
            brightness: rng.random_range(0.84..1.14),
            gain: [
                rng.random_range(0.95..1.05),
                rng.random_range(0.95..1.05),
                rng.random_range(0.95..1.05),
            ],
            saturation: rng.random_range(0.8..1.15),
            seed: rng.random(),
        }
    }

    /// The parameters of region `region` of a world made with `world_seed`.
    pub fn for_region(world_seed: u64, region: u16, nominal_tile_m: f32) -> Self {
        Self::random(
            mix64(world_seed ^ 0x7e47) ^ (u64::from(region) << 20),
            nominal_tile_m,
        )
    }

    /// The parameters of a replacement texture for `label` in a BEV rendered with `seed`.
    pub fn for_override(seed: u64, label: u16, nominal_tile_m: f32) -> Self {
        Self::random(
            mix64(seed ^ 0x0ee1_0000) ^ (u64::from(label) << 24),
            nominal_tile_m,
        )
    }
}

/// Samples one texture with fixed [`TexParams`] at world points (metres).
#[derive(Debug, Clone)]
pub struct TexSampler<'a> {
    tex: &'a PreparedTexture,
    mip: &'a Mip,
    /// Small mip (about 8 texels across) holding the low frequencies of the texture.
    low: &'a Mip,
    rot: &'static [(f32, f32); 64],
    k: f32,
    cos: f32,
    sin: f32,
    p: TexParams,
}

/// Blend lattice density: lattice points per texture image along an axis (edge ~0.75 image).
const LATTICE: f32 = 1.5;

impl TexSampler<'_> {
    /// Colour (0..255 floats, not clamped) at world point `(x, y)` metres.
    #[inline]
    pub fn at(&self, x: f32, y: f32) -> [f32; 3] {
        // Texture coordinates: 1 unit = one texture image.
        let u = (x * self.cos - y * self.sin) * self.k + self.p.offset[0];
        let v = (x * self.sin + y * self.cos) * self.k + self.p.offset[1];
        let (mw, mh) = (self.mip.w as f32, self.mip.h as f32);
        let raw = match self.tex.mode {
            TexMode::Tile => self.mip.bilinear(u * mw, v * mh, Fold::Wrap),
            TexMode::Mirror => self.mip.bilinear(u * mw, v * mh, Fold::Mirror),
            TexMode::Blend => {
                let fold = if self.tex.tileable {
                    Fold::Wrap
                } else {
                    Fold::Mirror
                };
                let (gu, gv) = (u * LATTICE, v * LATTICE);
                let sx = gu;
                let sy = -0.577_350_3 * gu + 1.154_700_5 * gv;
                let (bx, by) = (floor_f32(sx), floor_f32(sy));
                let (fx, fy) = (sx - bx, sy - by);
                let fz = 1.0 - fx - fy;
                let (bx, by) = (bx as i64, by as i64);
                let (wts, verts) = if fz > 0.0 {
                    ([fz, fy, fx], [(bx, by), (bx, by + 1), (bx + 1, by)])
                } else {
                    (
                        [-fz, 1.0 - fy, 1.0 - fx],
                        [(bx + 1, by + 1), (bx + 1, by), (bx, by + 1)],
                    )
                };
                // Low frequencies (the ~8 x 8 mip) are blended linearly, the rest with
                // variance-preserving weights: this keeps the contrast of the detail without
                // the cell pattern that blending large blotches with those weights shows.
                let mut acc = [0.0f32; 3];
                let mut lowacc = [0.0f32; 3];
                let mut w2 = 0.0f32;
                let (lw, lh) = (self.low.w as f32, self.low.h as f32);
                let wsum: f32 = wts.iter().map(|w| w * w).sum::<f32>().max(1e-6);
                for (wt, (vx, vy)) in wts.iter().zip(verts) {
                    let wn = wt * wt / wsum;
                    if wn < 1e-4 {
                        continue;
                    }
                    // Vertex position in texture units.
                    let qx = vx as f32 / LATTICE;
                    let qy = (vy as f32 + 0.577_350_3 * vx as f32) / 1.154_700_5 / LATTICE;
                    let (mut lx, mut ly) = (u - qx, v - qy);
                    let hsh = hash2(vx, vy, self.p.seed);
                    if self.tex.isotropic {
                        let (c, s) = self.rot[(hsh >> 58) as usize];
                        (lx, ly) = (lx * c - ly * s, lx * s + ly * c);
                    }
                    // Random patch origin; mirrored folding keeps non-tileable images seamless.
                    let (cx, cy) = (
                        unit(hsh) as f32 * 2.0,
                        unit(hsh.rotate_left(32)) as f32 * 2.0,
                    );
                    let (tu, tv) = (cx + lx, cy + ly);
                    let s = self.mip.bilinear(tu * mw, tv * mh, fold);
                    let lo = self.low.bilinear(tu * lw, tv * lh, fold);
                    for c in 0..3 {
                        acc[c] += wn * (s[c] - lo[c]);
                        lowacc[c] += wn * lo[c];
                    }
                    w2 += wn * wn;
                }
                let norm = 1.0 / w2.sqrt().max(1e-3);
                let wsum_n: f32 = wts
                    .iter()
                    .map(|w| w * w / wsum)
                    .filter(|w| *w >= 1e-4)
                    .sum::<f32>()
                    .max(1e-6);
                [
                    lowacc[0] / wsum_n + acc[0] * norm,
                    lowacc[1] / wsum_n + acc[1] * norm,
                    lowacc[2] / wsum_n + acc[2] * norm,
                ]
            }
        };
        let l = 0.299 * raw[0] + 0.587 * raw[1] + 0.114 * raw[2];
        let b = self.p.brightness;
        let s = self.p.saturation;
        [
            (l + (raw[0] - l) * s) * self.p.gain[0] * b,
            (l + (raw[1] - l) * s) * self.p.gain[1] * b,
            (l + (raw[2] - l) * s) * self.p.gain[2] * b,
        ]
    }
}

/// World-wide multiplicative shading: slow brightness variation and soft shadows, stored on a
/// grid every 4 world pixels.
#[derive(Debug, Clone)]
pub struct ShadeMap {
    field: CoarseField,
}

impl ShadeMap {
    /// Shading factor at the centre of pixel `(col, row)`.
    #[inline]
    pub fn at_px(&self, col: usize, row: usize) -> f32 {
        self.field.at(col as f32 + 0.5, row as f32 + 0.5)
    }
}

/// Computes the shading of a layout.
pub fn shade_map(layout: &Layout, seed: u64, shadows: bool) -> ShadeMap {
    let (w, h, res) = (layout.width, layout.height, layout.resolution);
    let step = 4usize;
    let lam = 8.0 / res;
    let s1 = mix64(seed ^ 0x5ade);
    let mut field = CoarseField::new(w, h, step, |c, r| {
        1.0 + 0.09 * fbm(c / lam, r / lam, s1, 4) as f32
    });
    if shadows {
        let (gw, gh) = (field.gw, field.gh);
        let label_at = |c: f64, r: f64| -> Option<u16> {
            if c < 0.0 || r < 0.0 || c >= w as f64 || r >= h as f64 {
                return None;
            }
            Some(layout.labels[r as usize * w + c as usize])
        };
        let mut rng = ChaCha8Rng::seed_from_u64(mix64(seed ^ 0x5afe));
        let sun = rng.random_range(0.0..std::f64::consts::TAU);
        let (sx, sy) = (sun.cos() * 0.7 / res, sun.sin() * 0.7 / res);
        // Shadows next to tall vegetation.
        let mut sh = vec![1.0f32; gw * gh];
        if !layout.tall.is_empty() {
            for gy in 0..gh {
                for gx in 0..gw {
                    let (c, r) = ((gx * step) as f64, (gy * step) as f64);
                    let here = label_at(c, r);
                    let is_tall = |l: Option<u16>| l.is_some_and(|l| layout.tall.contains(&l));
                    if !is_tall(here) && is_tall(label_at(c - sx, r - sy)) {
                        sh[gy * gw + gx] = 0.72;
                    }
                }
            }
        }
        // Soft tree-canopy shadows, cast away from the sun.
        let (ux, uy) = (sun.cos(), sun.sin());
        for t in &layout.trees {
            let rad = t[2];
            let (cx, cy) = (t[0] + ux * rad * 0.6, t[1] + uy * rad * 0.6);
            let dark = rng.random_range(0.58..0.75) as f32;
            let ts: u64 = rng.random();
            let g0x = ((cx - rad * 1.5) / step as f64).max(0.0) as usize;
            let g1x = (((cx + rad * 1.5) / step as f64).max(0.0) as usize).min(gw - 1);
            let g0y = ((cy - rad * 1.5) / step as f64).max(0.0) as usize;
            let g1y = (((cy + rad * 1.5) / step as f64).max(0.0) as usize).min(gh - 1);
            for gy in g0y..=g1y {
                for gx in g0x..=g1x {
                    let (dx, dy) = ((gx * step) as f64 - cx, (gy * step) as f64 - cy);
                    let d = (dx * dx + dy * dy).sqrt() / rad
                        + 0.35 * fbm(dx / rad * 2.0, dy / rad * 2.0, ts, 2);
                    let t = ((1.15 - d) / 0.3).clamp(0.0, 1.0) as f32;
                    let f = 1.0 - (1.0 - dark) * t * t * (3.0 - 2.0 * t);
                    sh[gy * gw + gx] = sh[gy * gw + gx].min(f);
                }
            }
        }
        // Soften (two 3x3 box passes) and apply.
        for _ in 0..2 {
            let src = sh.clone();
            for gy in 0..gh {
                for gx in 0..gw {
                    let mut s = 0.0;
                    let mut n = 0.0;
                    for dy in -1i64..=1 {
                        for dx in -1i64..=1 {
                            let (x, y) = (gx as i64 + dx, gy as i64 + dy);
                            if x >= 0 && y >= 0 && (x as usize) < gw && (y as usize) < gh {
                                s += src[y as usize * gw + x as usize];
                                n += 1.0;
                            }
                        }
                    }
                    sh[gy * gw + gx] = s / n;
                }
            }
        }
        for (f, s) in field.data.iter_mut().zip(&sh) {
            *f *= s;
        }
    }
    ShadeMap { field }
}

/// Renders the RGB image of a layout: `textures[label]` must hold the prepared texture of every
/// label present. Rows are rendered in parallel; the result does not depend on the thread
/// count.
pub fn render_layout(
    layout: &Layout,
    textures: &std::collections::BTreeMap<u16, PreparedTexture>,
    seed: u64,
    shade: &ShadeMap,
) -> RgbImage {
    let (w, h, res) = (layout.width, layout.height, layout.resolution);
    let params: Vec<Option<TexParams>> = layout
        .region_labels
        .iter()
        .enumerate()
        .map(|(r, l)| {
            textures
                .get(l)
                .map(|t| TexParams::for_region(seed, r as u16, t.tile_m))
        })
        .collect();
    let samplers: Vec<Option<TexSampler<'_>>> = layout
        .region_labels
        .iter()
        .zip(&params)
        .map(|(l, p)| match (textures.get(l), p) {
            (Some(t), Some(p)) => Some(t.sampler(p, res)),
            _ => None,
        })
        .collect();
    let mut buf = vec![0u8; w * h * 3];
    buf.par_chunks_mut(w * 3)
        .enumerate()
        .for_each(|(row, out)| {
            let y = ((h - row) as f64 - 0.5) * res;
            for col in 0..w {
                let x = (col as f64 + 0.5) * res;
                let region = layout.regions[row * w + col] as usize;
                let c = match samplers.get(region).and_then(|s| s.as_ref()) {
                    Some(s) => s.at(x as f32, y as f32),
                    None => [255.0, 0.0, 255.0],
                };
                let f = shade.at_px(col, row);
                for k in 0..3 {
                    out[col * 3 + k] = (c[k] * f + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        });
    // Soften region borders: border pixels take the mean of their 3x3 neighbourhood.
    let src = buf.clone();
    buf.par_chunks_mut(w * 3)
        .enumerate()
        .for_each(|(row, out)| {
            for col in 0..w {
                let r0 = layout.regions[row * w + col];
                let mut border = false;
                for (dc, dr) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
                    let (c, r) = (col as i64 + dc, row as i64 + dr);
                    if c >= 0
                        && r >= 0
                        && (c as usize) < w
                        && (r as usize) < h
                        && layout.regions[r as usize * w + c as usize] != r0
                    {
                        border = true;
                    }
                }
                if !border {
                    continue;
                }
                let mut s = [0u32; 3];
                let mut n = 0u32;
                for dr in -1i64..=1 {
                    for dc in -1i64..=1 {
                        let (c, r) = (col as i64 + dc, row as i64 + dr);
                        if c >= 0 && r >= 0 && (c as usize) < w && (r as usize) < h {
                            let i = (r as usize * w + c as usize) * 3;
                            for k in 0..3 {
                                s[k] += u32::from(src[i + k]);
                            }
                            n += 1;
                        }
                    }
                }
                for k in 0..3 {
                    out[col * 3 + k] = ((s[k] + n / 2) / n) as u8;
                }
            }
        });
    RgbImage::from_raw(w as u32, h as u32, buf).unwrap_or_else(|| RgbImage::new(w as u32, h as u32))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tex(file: &str, f: impl Fn(u32, u32) -> [u8; 3]) -> Texture {
        Texture {
            file: file.into(),
            image: RgbImage::from_fn(64, 64, |x, y| image::Rgb(f(x, y))),
            look: Default::default(),
        }
    }

    #[test]
    fn seam_detection() {
        let periodic = tex("campus/red_brick/a.png", |x, y| {
            let v = (((x as f32 / 64.0 * std::f32::consts::TAU).sin()
                + (y as f32 / 16.0 * std::f32::consts::TAU).cos())
                * 50.0
                + 128.0) as u8;
            [v, v, v]
        });
        let ramp = tex("campus/grass/b.png", |x, _| [(x * 4) as u8, 0, 0]);
        let p = PreparedTexture::new(&periodic);
        assert!(p.tileable && p.mode == TexMode::Tile && !p.isotropic);
        let mut q = ramp.clone();
        q.file = "campus/red_brick/c.png".into();
        assert_eq!(PreparedTexture::new(&q).mode, TexMode::Mirror);
        let r = PreparedTexture::new(&ramp);
        assert!(!r.tileable && r.mode == TexMode::Blend && r.isotropic);
        assert_eq!(r.kind, "grass");
        assert_eq!(r.tile_m, 6.0);
    }

    #[test]
    fn terrains_yaml_look_overrides_the_name_guesses() {
        use pacer_core::TextureLook;
        let periodic = |file: &str, look: TextureLook| Texture {
            look,
            ..tex(file, |x, y| {
                let v = (((x as f32 / 64.0 * std::f32::consts::TAU).sin()
                    + (y as f32 / 16.0 * std::f32::consts::TAU).cos())
                    * 50.0
                    + 128.0) as u8;
                [v, v, v]
            })
        };
        // A brick by name, declared irregular: blended and rotated like unstructured ground.
        let brick = PreparedTexture::new(&periodic(
            "campus/red_brick/a.png",
            TextureLook {
                tile_m: Some(1.5),
                pattern: Some(TexturePattern::Irregular),
            },
        ));
        assert!(brick.tileable && brick.mode == TexMode::Blend && brick.isotropic);
        assert_eq!(brick.tile_m, 1.5);
        // A name without a pattern word, declared regular: tiled, one orientation.
        let deck = PreparedTexture::new(&periodic(
            "novel/boardwalk/a.png",
            TextureLook {
                tile_m: None,
                pattern: Some(TexturePattern::Regular),
            },
        ));
        assert!(deck.mode == TexMode::Tile && !deck.isotropic);
        // No tile_m: the name guess (5 m for a name the table does not know).
        assert_eq!(deck.tile_m, 5.0);
        // Regions jitter the class's tile size by 0.8..1.25.
        for seed in 0..50 {
            let t = TexParams::for_region(seed, 3, brick.tile_m).tile_m;
            assert!((1.2..=1.875).contains(&t), "{t}");
        }
    }

    #[test]
    fn blend_sampling_stays_near_the_texture_range_and_is_deterministic() {
        let t = PreparedTexture::new(&tex("novel/moss/a.png", |x, y| {
            let v = ((x * 7 + y * 13) % 50 + 100) as u8;
            [v, v / 2, 30]
        }));
        let p = TexParams::random(4, nominal_tile_m("moss"));
        let s = t.sampler(&p, 0.05);
        for i in 0..500 {
            let (x, y) = (i as f32 * 0.173, i as f32 * 0.091);
            let c = s.at(x, y);
            assert_eq!(c, s.at(x, y));
            assert!(c[0] > 20.0 && c[0] < 250.0, "{c:?}");
        }
    }
}
