//! World layouts: the exact per-pixel label map (and region map) of a world, before texturing.
//!
//! A layout is a stack of shapes painted over a base layer, rasterised at pixel centres:
//!
//! - the base layer is a noise-warped Voronoi partition (lawns of different tone on a campus,
//!   fields and ground patches in novel worlds);
//! - shapes are thick polylines (roads, walkways, trails, hedges; straight and curved),
//!   ellipses (beds, rock gardens, ponds), rounded rectangles (plazas, parking lots, yards,
//!   decks), rings (planters) and half planes (shorelines);
//! - each shape's border is perturbed by a smooth noise displacement field (small for paved
//!   edges, large for vegetation and natural ground), so borders are irregular.
//!
//! Every shape (and every Voronoi cell) is its own *region*: texturing gives each region its own
//! rotation, scale and colour jitter. Labels are indices into
//! [`TerrainLibrary::classes`](pacer_core::TerrainLibrary), so a class has the same label in every
//! world made from one library.
//!
//! The generators guarantee that every class they chose covers a minimum area (a missing one is
//! added as an extra patch), so a legend built from the layout only lists labels that are
//! present and every chosen terrain is.

use std::collections::BTreeMap;
use std::f64::consts::{FRAC_PI_2, PI};

use pacer_core::NovelTheme as Theme;
use pacer_core::{
    CampusRole, NovelRole, TerrainClass, TerrainGroup, TerrainLibrary, TerrainMeta, TerrainRole,
};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Result, WorldError};
use crate::noise::{fbm, CoarseField};

/// What kind of place a world shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum WorldStyle {
    /// Campus classes: walkways, plazas and roads between lawns, beds, hedges and rock gardens.
    #[default]
    Campus,
    /// Novel kinds: trails, beaches, yards, fields, snowy or muddy ground.
    Novel,
}

impl WorldStyle {
    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            WorldStyle::Campus => "campus",
            WorldStyle::Novel => "novel",
        }
    }
}

impl std::str::FromStr for WorldStyle {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "campus" => Ok(WorldStyle::Campus),
            "novel" => Ok(WorldStyle::Novel),
            _ => Err(format!(
                "unknown world style {s:?} (expected campus or novel)"
            )),
        }
    }
}

impl std::fmt::Display for WorldStyle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The label and region maps of a world.
#[derive(Debug, Clone)]
pub struct Layout {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Metres per pixel.
    pub resolution: f64,
    /// Row-major label per pixel (index into the library's classes).
    pub labels: Vec<u16>,
    /// Row-major region per pixel (index into `region_labels`).
    pub regions: Vec<u16>,
    /// Label of each region.
    pub region_labels: Vec<u16>,
    /// For each label used: index of the texture (within its class) that renders it.
    pub textures: BTreeMap<u16, usize>,
    /// Labels of "tall" terrain (hedges, bushes) that cast soft shadows.
    pub tall: Vec<u16>,
    /// Trees (col, row, canopy radius), in pixels: they cast soft canopy shadows.
    pub trees: Vec<[f64; 3]>,
    /// Free-form scene description (e.g. `campus`, `novel/beach`).
    pub scene: String,
}

impl Layout {
    /// Pixel count per label, sorted by label.
    pub fn label_counts(&self) -> BTreeMap<u16, u64> {
        let mut m = BTreeMap::new();
        for &l in &self.labels {
            *m.entry(l).or_insert(0) += 1;
        }
        m
    }
}

/// Displacement field used to perturb a shape's border.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Warp {
    /// Straight edges (roads).
    None,
    /// Slightly ragged paved edges (~0.1 m).
    Fine,
    /// Soft natural borders (~0.7 m).
    Coarse,
}

#[derive(Debug, Clone)]
enum Geom {
    /// Thick polyline with round caps: points and half width (px).
    Poly { pts: Vec<[f64; 2]>, hw: f64 },
    /// Rotated ellipse.
    Ellipse {
        c: [f64; 2],
        rx: f64,
        ry: f64,
        cos: f64,
        sin: f64,
    },
    /// Rotated rectangle with rounded corners (half sizes, corner radius).
    Rect {
        c: [f64; 2],
        hx: f64,
        hy: f64,
        r: f64,
        cos: f64,
        sin: f64,
    },
    /// Annulus: centre, mid radius, half thickness.
    Ring { c: [f64; 2], r: f64, hw: f64 },
    /// Everything on the side `n . p >= d`.
    Half { n: [f64; 2], d: f64 },
}

impl Geom {
    /// An ellipse of half axes `rx`, `ry` turned by `angle` (radians).
    fn ellipse(c: [f64; 2], rx: f64, ry: f64, angle: f64) -> Geom {
        Geom::Ellipse {
            c,
            rx,
            ry,
            cos: angle.cos(),
            sin: angle.sin(),
        }
    }

    /// An ellipse with its axes along x and y.
    fn upright(c: [f64; 2], rx: f64, ry: f64) -> Geom {
        Geom::Ellipse {
            c,
            rx,
            ry,
            cos: 1.0,
            sin: 0.0,
        }
    }

    /// A disc of radius `r`.
    fn circle(c: [f64; 2], r: f64) -> Geom {
        Geom::upright(c, r, r)
    }

    fn contains(&self, p: [f64; 2]) -> bool {
        match self {
            Geom::Poly { pts, hw } => {
                let hw2 = hw * hw;
                pts.windows(2).any(|s| seg_dist2(p, s[0], s[1]) <= hw2)
            }
            Geom::Ellipse {
                c,
                rx,
                ry,
                cos,
                sin,
            } => {
                let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
                let u = (dx * cos + dy * sin) / rx;
                let v = (-dx * sin + dy * cos) / ry;
                u * u + v * v <= 1.0
            }
            Geom::Rect {
                c,
                hx,
                hy,
                r,
                cos,
                sin,
            } => {
                let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
                let u = (dx * cos + dy * sin).abs() - (hx - r);
                let v = (-dx * sin + dy * cos).abs() - (hy - r);
                let (ou, ov) = (u.max(0.0), v.max(0.0));
                (ou * ou + ov * ov).sqrt() + u.max(v).min(0.0) <= *r
            }
            Geom::Ring { c, r, hw } => {
                let d = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt();
                (d - r).abs() <= *hw
            }
            Geom::Half { n, d } => n[0] * p[0] + n[1] * p[1] >= *d,
        }
    }

    /// Bounding box (c0, r0, c1, r1) in pixels; None = unbounded.
    fn bbox(&self) -> Option<[f64; 4]> {
        match self {
            Geom::Poly { pts, hw } => {
                let mut b = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
                for p in pts {
                    b = [
                        b[0].min(p[0]),
                        b[1].min(p[1]),
                        b[2].max(p[0]),
                        b[3].max(p[1]),
                    ];
                }
                Some([b[0] - hw, b[1] - hw, b[2] + hw, b[3] + hw])
            }
            Geom::Ellipse { c, rx, ry, .. } => {
                let r = rx.max(*ry);
                Some([c[0] - r, c[1] - r, c[0] + r, c[1] + r])
            }
            Geom::Rect { c, hx, hy, .. } => {
                let r = (hx * hx + hy * hy).sqrt();
                Some([c[0] - r, c[1] - r, c[0] + r, c[1] + r])
            }
            Geom::Ring { c, r, hw } => {
                let r = r + hw;
                Some([c[0] - r, c[1] - r, c[0] + r, c[1] + r])
            }
            Geom::Half { .. } => None,
        }
    }
}

fn seg_dist2(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (abx, aby) = (b[0] - a[0], b[1] - a[1]);
    let (apx, apy) = (p[0] - a[0], p[1] - a[1]);
    let l2 = abx * abx + aby * aby;
    let t = if l2 > 0.0 {
        ((apx * abx + apy * aby) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (dx, dy) = (apx - t * abx, apy - t * aby);
    dx * dx + dy * dy
}

#[derive(Debug, Clone)]
struct Shape {
    geom: Geom,
    label: u16,
    region: u16,
    warp: Warp,
}

/// Shapes + base layer under construction, in pixel units (col, row).
struct Canvas {
    w: usize,
    h: usize,
    res: f64,
    seed: u64,
    shapes: Vec<Shape>,
    /// Voronoi base: (point, label, region).
    base: Vec<([f64; 2], u16, u16)>,
    region_labels: Vec<u16>,
    /// Trees: (col, row, canopy radius) in pixels.
    trees: Vec<[f64; 3]>,
    /// Shapes to push after the current one (drawn on top of it).
    later: Vec<(Geom, u16, Warp)>,
}

const FINE_AMP_M: f64 = 0.10;
const COARSE_AMP_M: f64 = 0.7;
const BASE_AMP_M: f64 = 4.0;

impl Canvas {
    fn new(w: usize, h: usize, res: f64, seed: u64) -> Self {
        Canvas {
            w,
            h,
            res,
            seed,
            shapes: Vec::new(),
            base: Vec::new(),
            region_labels: Vec::new(),
            trees: Vec::new(),
            later: Vec::new(),
        }
    }

    /// Metres to pixels.
    fn px(&self, m: f64) -> f64 {
        m / self.res
    }

    /// Area of the canvas in (100 m)^2, the unit feature counts are given in.
    fn area(&self) -> f64 {
        self.wm() * self.hm() / 1.0e4
    }

    /// How many of a feature with `base` per (100 m)^2: the expected count with its fraction
    /// rounded up at random, at least one.
    fn count(&self, rng: &mut ChaCha8Rng, base: f64) -> usize {
        let x = base * self.area();
        (x.floor() as usize + usize::from(rng.random_bool(x.fract().clamp(0.0, 1.0)))).max(1)
    }

    fn wm(&self) -> f64 {
        self.w as f64 * self.res
    }

    fn hm(&self) -> f64 {
        self.h as f64 * self.res
    }

    fn new_region(&mut self, label: u16) -> u16 {
        self.region_labels.push(label);
        (self.region_labels.len() - 1) as u16
    }

    fn add(&mut self, geom: Geom, label: u16, warp: Warp) -> u16 {
        let region = self.new_region(label);
        self.add_in(geom, label, region, warp);
        region
    }

    /// Adds a shape to an existing region; long polylines are chunked for binning.
    fn add_in(&mut self, geom: Geom, label: u16, region: u16, warp: Warp) {
        if let Geom::Poly { pts, hw } = &geom {
            if pts.len() > 9 {
                let mut i = 0;
                while i + 1 < pts.len() {
                    let j = (i + 8).min(pts.len() - 1);
                    self.shapes.push(Shape {
                        geom: Geom::Poly {
                            pts: pts[i..=j].to_vec(),
                            hw: *hw,
                        },
                        label,
                        region,
                        warp,
                    });
                    i = j;
                }
                return;
            }
        }
        self.shapes.push(Shape {
            geom,
            label,
            region,
            warp,
        });
    }

    /// Queues a shape to be added by [`Self::flush_later`] (so it lands above shapes added
    /// in between).
    fn add_later(&mut self, geom: Geom, label: u16, warp: Warp) {
        self.later.push((geom, label, warp));
    }

    fn flush_later(&mut self) {
        for (g, l, w) in std::mem::take(&mut self.later) {
            self.add(g, l, w);
        }
    }

    fn add_base(&mut self, p: [f64; 2], label: u16) {
        let region = self.new_region(label);
        self.base.push((p, label, region));
    }

    /// Random point in pixels, `margin_m` from the border.
    fn rand_pt(&self, rng: &mut ChaCha8Rng, margin_m: f64) -> [f64; 2] {
        let m = self
            .px(margin_m)
            .min(self.w as f64 * 0.45)
            .min(self.h as f64 * 0.45);
        [
            rng.random_range(m..=(self.w as f64 - m)),
            rng.random_range(m..=(self.h as f64 - m)),
        ]
    }

    fn rasterize(&self) -> (Vec<u16>, Vec<u16>) {
        let (w, h) = (self.w, self.h);
        let amp_f = self.px(FINE_AMP_M);
        let amp_c = self.px(COARSE_AMP_M);
        let amp_b = self.px(BASE_AMP_M);
        let s = self.seed;
        let (lf, lc, lb) = (self.px(1.6), self.px(5.0), self.px(25.0));
        let field = |seed: u64, lambda: f64, oct: u32| {
            CoarseField::new(w, h, 4, move |c, r| {
                fbm(c / lambda, r / lambda, seed, oct) as f32
            })
        };
        let fine = [field(s ^ 0xf1, lf, 2), field(s ^ 0xf2, lf, 2)];
        let coarse = [field(s ^ 0xc1, lc, 3), field(s ^ 0xc2, lc, 3)];
        let basew = [field(s ^ 0xb1, lb, 5), field(s ^ 0xb2, lb, 5)];

        // Bin shapes into tiles by their bounding boxes (expanded by the warp amplitude).
        const T: usize = 32;
        let (tw, th) = (w.div_ceil(T), h.div_ceil(T));
        let mut bins: Vec<Vec<u32>> = vec![Vec::new(); tw * th];
        for (i, sh) in self.shapes.iter().enumerate() {
            let amp = match sh.warp {
                Warp::None => 0.0,
                Warp::Fine => amp_f * 1.5,
                Warp::Coarse => amp_c * 1.5,
            } + 1.0;
            let b = sh.geom.bbox().unwrap_or([0.0, 0.0, w as f64, h as f64]);
            let c0 = ((b[0] - amp).floor().max(0.0) as usize) / T;
            let r0 = ((b[1] - amp).floor().max(0.0) as usize) / T;
            let c1 = (((b[2] + amp).ceil().max(0.0) as usize) / T).min(tw - 1);
            let r1 = (((b[3] + amp).ceil().max(0.0) as usize) / T).min(th - 1);
            if b[2] + amp < 0.0 || b[3] + amp < 0.0 || c0 >= tw || r0 >= th {
                continue;
            }
            for tr in r0..=r1 {
                for tc in c0..=c1 {
                    bins[tr * tw + tc].push(i as u32);
                }
            }
        }

        let mut labels = vec![0u16; w * h];
        let mut regions = vec![0u16; w * h];
        labels
            .par_chunks_mut(w)
            .zip(regions.par_chunks_mut(w))
            .enumerate()
            .for_each(|(row, (lrow, rrow))| {
                let tr = row / T;
                for col in 0..w {
                    let p = [col as f64 + 0.5, row as f64 + 0.5];
                    let (cf, rf) = (p[0] as f32, p[1] as f32);
                    let mut hit = None;
                    let mut wf: Option<[f64; 2]> = None;
                    let mut wc: Option<[f64; 2]> = None;
                    for &si in bins[tr * tw + col / T].iter().rev() {
                        let sh = &self.shapes[si as usize];
                        let q = match sh.warp {
                            Warp::None => p,
                            Warp::Fine => {
                                let d = *wf.get_or_insert_with(|| {
                                    [
                                        fine[0].at(cf, rf) as f64 * amp_f,
                                        fine[1].at(cf, rf) as f64 * amp_f,
                                    ]
                                });
                                [p[0] + d[0], p[1] + d[1]]
                            }
                            Warp::Coarse => {
                                let d = *wc.get_or_insert_with(|| {
                                    [
                                        coarse[0].at(cf, rf) as f64 * amp_c,
                                        coarse[1].at(cf, rf) as f64 * amp_c,
                                    ]
                                });
                                [p[0] + d[0], p[1] + d[1]]
                            }
                        };
                        if sh.geom.contains(q) {
                            hit = Some((sh.label, sh.region));
                            break;
                        }
                    }
                    let (l, r) = hit.unwrap_or_else(|| {
                        let q = [
                            p[0] + basew[0].at(cf, rf) as f64 * amp_b,
                            p[1] + basew[1].at(cf, rf) as f64 * amp_b,
                        ];
                        let mut best = (f64::MAX, 0u16, 0u16);
                        for &(b, l, r) in &self.base {
                            let d = (q[0] - b[0]).powi(2) + (q[1] - b[1]).powi(2);
                            if d < best.0 {
                                best = (d, l, r);
                            }
                        }
                        (best.1, best.2)
                    });
                    lrow[col] = l;
                    rrow[col] = r;
                }
            });
        (labels, regions)
    }
}

// ---------------------------------------------------------------------------------------------
// Polyline helpers (pixel units).

fn bezier(p: [[f64; 2]; 4], n: usize) -> Vec<[f64; 2]> {
    (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            let u = 1.0 - t;
            let (a, b, c, d) = (u * u * u, 3.0 * u * u * t, 3.0 * u * t * t, t * t * t);
            [
                a * p[0][0] + b * p[1][0] + c * p[2][0] + d * p[3][0],
                a * p[0][1] + b * p[1][1] + c * p[2][1] + d * p[3][1],
            ]
        })
        .collect()
}

/// Polyline offset sideways by `d` (positive = left of the direction of travel in image axes).
fn offset_poly(pts: &[[f64; 2]], d: f64) -> Vec<[f64; 2]> {
    let n = pts.len();
    (0..n)
        .map(|i| {
            let a = pts[i.saturating_sub(1)];
            let b = pts[(i + 1).min(n - 1)];
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let l = (dx * dx + dy * dy).sqrt().max(1e-9);
            [pts[i][0] - dy / l * d, pts[i][1] + dx / l * d]
        })
        .collect()
}

/// Sub-polyline between fractions `t0 < t1` of the point list.
fn sub_poly(pts: &[[f64; 2]], t0: f64, t1: f64) -> Vec<[f64; 2]> {
    let n = pts.len();
    let i0 = ((t0 * (n - 1) as f64) as usize).min(n - 2);
    let i1 = ((t1 * (n - 1) as f64).ceil() as usize).clamp(i0 + 1, n - 1);
    pts[i0..=i1].to_vec()
}

/// A straight line through `c` at angle `a` long enough to cross a `w x h` map, as a polyline.
fn line_across(c: [f64; 2], a: f64, w: f64, h: f64) -> Vec<[f64; 2]> {
    let l = (w * w + h * h).sqrt();
    let (dx, dy) = (a.cos(), a.sin());
    (0..=16)
        .map(|i| {
            let t = (i as f64 / 16.0 - 0.5) * 2.0 * l;
            [c[0] + dx * t, c[1] + dy * t]
        })
        .collect()
}

/// A gently curved line across the map: a cubic Bézier through `c` at angle `a` with the
/// control points pushed sideways by `bend` pixels.
fn curve_across(c: [f64; 2], a: f64, bend: f64, w: f64, h: f64) -> Vec<[f64; 2]> {
    let l = (w * w + h * h).sqrt() * 0.75;
    let (dx, dy) = (a.cos(), a.sin());
    let (nx, ny) = (-dy, dx);
    let p0 = [c[0] - dx * l, c[1] - dy * l];
    let p3 = [c[0] + dx * l, c[1] + dy * l];
    let p1 = [
        c[0] - dx * l / 3.0 + nx * bend,
        c[1] - dy * l / 3.0 + ny * bend,
    ];
    let p2 = [
        c[0] + dx * l / 3.0 - nx * bend * 0.6,
        c[1] + dy * l / 3.0 - ny * bend * 0.6,
    ];
    bezier([p0, p1, p2, p3], 64)
}

/// A smooth random walk from `start` heading `a`, `step` px per point, until it leaves the map
/// (with a margin) or reaches `max_len` px.
fn wander(
    rng: &mut ChaCha8Rng,
    start: [f64; 2],
    a: f64,
    step: f64,
    max_len: f64,
    w: f64,
    h: f64,
) -> Vec<[f64; 2]> {
    let mut pts = vec![start];
    let (mut p, mut a, mut da) = (start, a, 0.0f64);
    let mut len = 0.0;
    let margin = step * 4.0;
    while len < max_len {
        da = 0.85 * da + rng.random_range(-0.06..0.06);
        a += da;
        p = [p[0] + a.cos() * step, p[1] + a.sin() * step];
        pts.push(p);
        len += step;
        if p[0] < -margin || p[1] < -margin || p[0] > w + margin || p[1] > h + margin {
            break;
        }
    }
    pts
}

fn intersect_lines(p: [f64; 2], a: f64, q: [f64; 2], b: f64) -> Option<[f64; 2]> {
    let (d1, d2) = ([a.cos(), a.sin()], [b.cos(), b.sin()]);
    let den = d1[0] * d2[1] - d1[1] * d2[0];
    if den.abs() < 1e-6 {
        return None;
    }
    let t = ((q[0] - p[0]) * d2[1] - (q[1] - p[1]) * d2[0]) / den;
    Some([p[0] + d1[0] * t, p[1] + d1[1] * t])
}

// ---------------------------------------------------------------------------------------------
// Generation.

/// Inputs of [`generate_layout`].
#[derive(Debug, Clone)]
pub struct LayoutRequest<'a> {
    /// World style.
    pub style: WorldStyle,
    /// Seed.
    pub seed: u64,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Metres per pixel.
    pub resolution: f64,
    /// The library (labels are indices into its classes).
    pub lib: &'a TerrainLibrary,
    /// Classes the world may use (already filtered by split), each with its label.
    pub classes: Vec<(u16, &'a TerrainClass)>,
}

/// Largest side of a world in pixels. A world holds about 20 bytes per pixel while it is
/// laid out and textured (labels, regions, RGB, noise fields), so 8192 x 8192 is about 1.3 GB;
/// the training and benchmark worlds are 1024 to 2048 px.
pub const MAX_WORLD_SIDE: usize = 8192;

/// Builds the label map of a world (no texturing).
pub fn generate_layout(req: &LayoutRequest<'_>) -> Result<Layout> {
    if req.classes.is_empty() {
        return Err(WorldError::Invalid(format!(
            "no {} terrain class available for this split",
            req.style
        )));
    }
    if req.width < 16 || req.height < 16 {
        return Err(WorldError::Invalid(format!(
            "world of {} x {} px is too small (at least 16 x 16)",
            req.width, req.height
        )));
    }
    if req.width > MAX_WORLD_SIDE || req.height > MAX_WORLD_SIDE {
        return Err(WorldError::Invalid(format!(
            "world of {} x {} px is too large (at most {MAX_WORLD_SIDE} x {MAX_WORLD_SIDE})",
            req.width, req.height
        )));
    }
    if !(req.resolution > 0.0 && req.resolution.is_finite()) {
        return Err(WorldError::Invalid(format!(
            "resolution {} m/px is not a positive number of metres per pixel (--resolution)",
            req.resolution
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(crate::noise::mix64(
        req.seed ^ (req.style as u64).wrapping_mul(0x5851_f42d_4c95_7f2d),
    ));
    let mut cv = Canvas::new(
        req.width,
        req.height,
        req.resolution,
        crate::noise::mix64(req.seed ^ 0x1a70),
    );
    let (chosen, tall, scene) = match req.style {
        WorldStyle::Campus => campus(&mut cv, &mut rng, &req.lib.meta, &req.classes),
        WorldStyle::Novel => novel(&mut cv, &mut rng, &req.lib.meta, &req.classes),
    };
    // Rasterise; add a patch for every chosen class that is (nearly) absent, then retry.
    let min_px = ((4.0 / (req.resolution * req.resolution)) as u64)
        .min((req.width * req.height) as u64 / 400)
        .max(1);
    let (mut labels, mut regions);
    let mut round = 0;
    loop {
        (labels, regions) = cv.rasterize();
        let mut counts: BTreeMap<u16, u64> = BTreeMap::new();
        for &l in &labels {
            *counts.entry(l).or_insert(0) += 1;
        }
        let missing: Vec<u16> = chosen
            .iter()
            .copied()
            .filter(|l| counts.get(l).copied().unwrap_or(0) < min_px)
            .collect();
        if missing.is_empty() || round >= 6 {
            break;
        }
        round += 1;
        for l in missing {
            let r = cv.px(1.5 + 0.5 * round as f64);
            let c = cv.rand_pt(&mut rng, 3.0);
            let a = rng.random_range(0.0..std::f64::consts::PI);
            cv.add(
                Geom::ellipse(c, r * rng.random_range(1.0..1.6), r, a),
                l,
                Warp::Fine,
            );
        }
    }
    let mut textures = BTreeMap::new();
    for &(l, c) in &req.classes {
        if chosen.contains(&l) {
            textures.insert(l, rng.random_range(0..c.textures.len()));
        }
    }
    // Labels that ended up painted but are not in `chosen` cannot happen: every shape uses a
    // chosen class.
    Ok(Layout {
        width: req.width,
        height: req.height,
        resolution: req.resolution,
        labels,
        regions,
        region_labels: cv.region_labels,
        textures,
        tall,
        trees: cv.trees,
        scene,
    })
}

/// Resolves campus roles (from the library's `terrains.yaml`) to labels among the available
/// classes.
struct Picker<'a> {
    by_name: BTreeMap<&'a str, u16>,
    meta: &'a TerrainMeta,
}

impl<'a> Picker<'a> {
    fn new(meta: &'a TerrainMeta, classes: &[(u16, &'a TerrainClass)]) -> Self {
        Picker {
            by_name: classes.iter().map(|&(l, c)| (c.name.as_str(), l)).collect(),
            meta,
        }
    }
    /// Labels of the available classes in `role`, in file order.
    fn all(&self, role: CampusRole) -> Vec<u16> {
        self.meta
            .group(TerrainGroup::Campus)
            .filter(|e| e.role == TerrainRole::Campus(role))
            .filter_map(|e| self.by_name.get(e.name.as_str()).copied())
            .collect()
    }
    /// The available class of a one-class role.
    fn get(&self, role: CampusRole) -> Option<u16> {
        self.all(role).first().copied()
    }
    /// Whether a class has a role other than `scatter` (classes with no entry, only in
    /// libraries built in memory, are scattered too).
    fn has_part(&self, name: &str) -> bool {
        self.meta
            .entry(TerrainGroup::Campus, name)
            .is_some_and(|e| e.role != TerrainRole::Campus(CampusRole::Scatter))
    }
}

type Generated = (Vec<u16>, Vec<u16>, String);

/// The campus roles of a world's classes (from `terrains.yaml`), fixed for one layout.
struct CampusRoles {
    grass: u16,
    mulch: Option<u16>,
    bush: Option<u16>,
    rock: Option<u16>,
    asphalt: Option<u16>,
    concrete: Option<u16>,
    pavings: Vec<u16>,
    /// Classes with no campus part, scattered as beds (library order, not file order:
    /// scattered beds were placed in label order before the roles became data, and worlds
    /// must not change with them).
    extra: Vec<u16>,
    /// The material of the first walkway.
    walk_main: u16,
}

impl CampusRoles {
    fn pick(meta: &TerrainMeta, classes: &[(u16, &TerrainClass)], rng: &mut ChaCha8Rng) -> Self {
        let pk = Picker::new(meta, classes);
        let all: Vec<u16> = classes.iter().map(|&(l, _)| l).collect();
        let concrete = pk.get(CampusRole::Sidewalk);
        let pavings = pk.all(CampusRole::Paving);
        CampusRoles {
            grass: pk.get(CampusRole::Lawn).unwrap_or(all[0]),
            mulch: pk.get(CampusRole::Bed),
            bush: pk.get(CampusRole::Hedge),
            rock: pk.get(CampusRole::Rock),
            asphalt: pk.get(CampusRole::Road),
            concrete,
            extra: classes
                .iter()
                .filter(|(_, c)| !pk.has_part(&c.name))
                .map(|&(l, _)| l)
                .collect(),
            walk_main: concrete
                .or(pavings.first().copied())
                .unwrap_or_else(|| all[rng.random_range(0..all.len())]),
            pavings,
        }
    }
}

/// A main walkway: a point on it, its angle, half width (px) and centre line.
type Walk = ([f64; 2], f64, f64, Vec<[f64; 2]>);
/// A road: centre line and half width (px).
type Road = (Vec<[f64; 2]>, f64);

/// A campus: lawns, walkways and roads planned first, then beds, trees, rock gardens,
/// scattered classes, shrubs and hedges (bottom of the stack), then the paved surfaces on top.
/// The order of the steps is the order of the random draws, so it is part of every world.
fn campus(
    cv: &mut Canvas,
    rng: &mut ChaCha8Rng,
    meta: &TerrainMeta,
    classes: &[(u16, &TerrainClass)],
) -> Generated {
    let roles = CampusRoles::pick(meta, classes, rng);
    let mut chosen = vec![roles.grass];
    lawns(cv, rng, roles.grass);
    let theta0 = rng.random_range(-PI..PI);
    let walks = plan_walks(cv, rng, theta0);
    let roads = match roles.asphalt {
        Some(asph) => {
            chosen.push(asph);
            plan_roads(cv, rng, theta0)
        }
        None => Vec::new(),
    };
    if let Some(m) = roles.mulch {
        chosen.push(m);
        beds(cv, rng, &walks, m, roles.bush);
    }
    trees(cv, rng, &walks, roles.mulch, roles.bush);
    if let Some(rk) = roles.rock {
        chosen.push(rk);
        rock_gardens(cv, rng, rk, roles.bush);
    }
    for &e in &roles.extra {
        chosen.push(e);
        scattered_beds(cv, rng, e);
    }
    if let Some(b) = roles.bush {
        chosen.push(b);
        shrubs_and_hedges(cv, rng, &walks, &roads, b);
    }
    let mut mats = Materials::new(&roles, rng);
    chosen.push(roles.walk_main);
    chosen.extend(roles.pavings.iter().copied());
    walkways(cv, rng, &walks, &mut mats);
    secondary_paths(cv, rng, &walks, &mut mats);
    plazas(cv, rng, &walks, theta0, &roles, &mut mats);
    if let Some(asph) = roles.asphalt {
        roads_and_parking(cv, rng, &roads, asph, roles.concrete);
    }
    chosen.sort_unstable();
    chosen.dedup();
    let tall: Vec<u16> = roles.bush.into_iter().collect();
    (chosen, tall, "campus".to_owned())
}

/// Lawns: Voronoi cells of grass of different tone.
fn lawns(cv: &mut Canvas, rng: &mut ChaCha8Rng, grass: u16) {
    let (w, h) = (cv.w as f64, cv.h as f64);
    let n_lawn = cv.count(rng, 7.0).clamp(2, 16);
    for _ in 0..n_lawn {
        let p = [rng.random_range(0.0..w), rng.random_range(0.0..h)];
        cv.add_base(p, grass);
    }
}

/// Main walkways, crossing the map on a grid turned by `theta0` (planned first: beds are
/// placed beside them, and they are drawn late, on top).
fn plan_walks(cv: &Canvas, rng: &mut ChaCha8Rng, theta0: f64) -> Vec<Walk> {
    let (w, h) = (cv.w as f64, cv.h as f64);
    let n_walk = cv.count(rng, 3.0).clamp(1, 5);
    let mut walks: Vec<Walk> = Vec::new();
    for i in 0..n_walk {
        let a = theta0 + if i % 2 == 0 { 0.0 } else { FRAC_PI_2 } + rng.random_range(-0.12..0.12);
        let c = cv.rand_pt(rng, 8.0);
        let hw = cv.px(rng.random_range(1.5..2.5));
        let pts = if rng.random_bool(0.3) {
            curve_across(c, a, cv.px(rng.random_range(-25.0..25.0)), w, h)
        } else {
            line_across(c, a, w, h)
        };
        walks.push((c, a, hw, pts));
    }
    walks
}

/// Roads (asphalt, with a sidewalk), off-centre towards an edge.
fn plan_roads(cv: &Canvas, rng: &mut ChaCha8Rng, theta0: f64) -> Vec<Road> {
    let (w, h) = (cv.w as f64, cv.h as f64);
    let area = cv.area();
    let n_road = if cv.wm().min(cv.hm()) >= 40.0 {
        1 + usize::from(area > 0.6 && rng.random_bool(0.4))
    } else {
        1
    };
    let mut roads = Vec::new();
    for i in 0..n_road {
        let a = theta0
            + if i == 0 {
                FRAC_PI_2 * 0.5 * rng.random_range(-0.3..0.3)
            } else {
                FRAC_PI_2
            };
        let side = if rng.random_bool(0.5) { 0.2 } else { 0.8 };
        let c = [
            w * rng.random_range(0.15..0.85),
            h * (side + rng.random_range(-0.08..0.08)),
        ];
        let hw = cv.px(rng.random_range(3.0..4.0));
        let pts = if rng.random_bool(0.5) {
            curve_across(c, a, cv.px(rng.random_range(-20.0..20.0)), w, h)
        } else {
            line_across(c, a, w, h)
        };
        roads.push((pts, hw));
    }
    roads
}

/// Mulch beds on the lawns, and planting beds along walkways: mulch strips with shrubs in
/// them.
fn beds(cv: &mut Canvas, rng: &mut ChaCha8Rng, walks: &[Walk], m: u16, bush: Option<u16>) {
    for _ in 0..cv.count(rng, 5.0) {
        let c = cv.rand_pt(rng, 2.0);
        let a = rng.random_range(0.0..PI);
        let rx = cv.px(rng.random_range(2.0..6.0));
        let ry = rx * rng.random_range(0.35..0.8);
        cv.add(Geom::ellipse(c, rx, ry, a), m, Warp::Coarse);
    }
    for (_, _, hw, pts) in walks {
        for _ in 0..rng.random_range(0..=2) {
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let sw = cv.px(rng.random_range(0.7..1.5));
            let t0: f64 = rng.random_range(0.1..0.8);
            let t1 = (t0 + rng.random_range(0.04..0.12)).min(0.98);
            let gap = cv.px(rng.random_range(0.0..0.6));
            let off = offset_poly(&sub_poly(pts, t0, t1), side * (hw + gap + sw));
            if let Some(b) = bush {
                for k in 0..rng.random_range(1..=4) {
                    let q = off[(k * 7 + 3) % off.len()];
                    let rb = sw * rng.random_range(0.5..0.9);
                    cv.add_later(Geom::upright(q, rb * 1.3, rb), b, Warp::Coarse);
                }
            }
            cv.add(Geom::Poly { pts: off, hw: sw }, m, Warp::Fine);
        }
    }
    cv.flush_later();
}

/// Trees: rows along walkways and scattered on lawns. A tree shows as a round mulch bed
/// (often) and a soft canopy shadow; its canopy itself is not drawn (the ground under it keeps
/// its label).
fn trees(
    cv: &mut Canvas,
    rng: &mut ChaCha8Rng,
    walks: &[Walk],
    mulch: Option<u16>,
    bush: Option<u16>,
) {
    let (w, h) = (cv.w as f64, cv.h as f64);
    let mut tree_spots: Vec<[f64; 2]> = Vec::new();
    for (_, _, hw, pts) in walks {
        if !rng.random_bool(0.6) {
            continue;
        }
        let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let off = offset_poly(pts, side * (hw + cv.px(rng.random_range(2.0..3.5))));
        let spacing = cv.px(rng.random_range(7.0..11.0));
        let mut acc = 0.0;
        for s in off.windows(2) {
            let l = ((s[1][0] - s[0][0]).powi(2) + (s[1][1] - s[0][1]).powi(2)).sqrt();
            let mut t = spacing - acc;
            while t <= l {
                let q = [
                    s[0][0] + (s[1][0] - s[0][0]) * t / l,
                    s[0][1] + (s[1][1] - s[0][1]) * t / l,
                ];
                if q[0] > 0.0 && q[1] > 0.0 && q[0] < w && q[1] < h {
                    tree_spots.push(q);
                }
                t += spacing;
            }
            acc = (acc + l) % spacing;
        }
    }
    for _ in 0..cv.count(rng, 10.0) {
        tree_spots.push(cv.rand_pt(rng, 1.0));
    }
    for c in tree_spots {
        let canopy = cv.px(rng.random_range(2.0..4.5));
        cv.trees.push([c[0], c[1], canopy]);
        if let Some(m) = mulch {
            if rng.random_bool(0.75) {
                let r = cv.px(rng.random_range(0.8..1.6));
                cv.add(Geom::circle(c, r), m, Warp::Fine);
                if let Some(b) = bush {
                    if rng.random_bool(0.2) {
                        let rb = r * rng.random_range(0.35..0.6);
                        cv.add(Geom::circle(c, rb), b, Warp::Coarse);
                    }
                }
            }
        }
    }
}

/// Rock gardens, some with shrubs in them.
fn rock_gardens(cv: &mut Canvas, rng: &mut ChaCha8Rng, rk: u16, bush: Option<u16>) {
    for _ in 0..cv.count(rng, 3.0) {
        let c = cv.rand_pt(rng, 3.0);
        let a = rng.random_range(0.0..PI);
        let rx = cv.px(rng.random_range(2.5..6.5));
        let ry = rx * rng.random_range(0.4..0.9);
        cv.add(Geom::ellipse(c, rx, ry, a), rk, Warp::Coarse);
        if let Some(b) = bush {
            for _ in 0..rng.random_range(0..3) {
                let o = [
                    c[0] + rng.random_range(-0.5..0.5) * rx,
                    c[1] + rng.random_range(-0.5..0.5) * ry,
                ];
                let rb = cv.px(rng.random_range(0.6..1.4));
                cv.add(Geom::ellipse(o, rb, rb * 0.8, a), b, Warp::Coarse);
            }
        }
    }
}

/// Beds of a class with no campus part.
fn scattered_beds(cv: &mut Canvas, rng: &mut ChaCha8Rng, e: u16) {
    for _ in 0..cv.count(rng, 2.0) {
        let c = cv.rand_pt(rng, 3.0);
        let a = rng.random_range(0.0..PI);
        let rx = cv.px(rng.random_range(2.0..5.0));
        cv.add(Geom::ellipse(c, rx, rx * 0.7, a), e, Warp::Coarse);
    }
}

/// Shrubs on the lawns, and hedges along walkways and roads.
fn shrubs_and_hedges(
    cv: &mut Canvas,
    rng: &mut ChaCha8Rng,
    walks: &[Walk],
    roads: &[Road],
    b: u16,
) {
    for _ in 0..cv.count(rng, 5.0) {
        let c = cv.rand_pt(rng, 2.0);
        let a = rng.random_range(0.0..PI);
        let rx = cv.px(rng.random_range(1.2..3.5));
        let ry = rx * rng.random_range(0.5..1.0);
        cv.add(Geom::ellipse(c, rx, ry, a), b, Warp::Coarse);
    }
    let mut hedged = 0;
    for (_, _, hw, pts) in walks {
        if hedged >= 2 || !rng.random_bool(0.7) {
            continue;
        }
        hedged += 1;
        let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let hh = cv.px(rng.random_range(0.45..0.8));
        let gap = cv.px(rng.random_range(0.3..1.2));
        let t0: f64 = rng.random_range(0.25..0.5);
        let t1 = (t0 + rng.random_range(0.1..0.3)).min(0.95);
        let off = offset_poly(&sub_poly(pts, t0, t1), side * (hw + gap + hh));
        cv.add(Geom::Poly { pts: off, hw: hh }, b, Warp::Fine);
    }
    for (pts, hw) in roads {
        if rng.random_bool(0.5) {
            let hh = cv.px(rng.random_range(0.5..0.8));
            let d = hw + cv.px(rng.random_range(5.0..7.0));
            let t0 = rng.random_range(0.3..0.5);
            let off = offset_poly(&sub_poly(pts, t0, t0 + 0.12), d);
            cv.add(Geom::Poly { pts: off, hw: hh }, b, Warp::Fine);
        }
    }
}

/// The paving plan: the first walkway is the main material, then every paving appears once
/// (in a shuffled order), then main or a random paving.
struct Materials<'a> {
    plan: Vec<u16>,
    roles: &'a CampusRoles,
}

impl<'a> Materials<'a> {
    fn new(roles: &'a CampusRoles, rng: &mut ChaCha8Rng) -> Self {
        let mut plan: Vec<u16> = roles.pavings.clone();
        plan.shuffle(rng);
        Materials { plan, roles }
    }

    fn next(&mut self, rng: &mut ChaCha8Rng) -> u16 {
        if let Some(m) = self.plan.pop() {
            return m;
        }
        let pavings = &self.roles.pavings;
        if rng.random_bool(0.5) || pavings.is_empty() {
            self.roles.walk_main
        } else {
            pavings[rng.random_range(0..pavings.len())]
        }
    }
}

/// The main walkways themselves.
fn walkways(cv: &mut Canvas, rng: &mut ChaCha8Rng, walks: &[Walk], mats: &mut Materials<'_>) {
    for (i, (_, _, hw, pts)) in walks.iter().enumerate() {
        let mat = if i == 0 || rng.random_bool(0.5) {
            mats.roles.walk_main
        } else {
            mats.next(rng)
        };
        cv.add(
            Geom::Poly {
                pts: pts.clone(),
                hw: *hw,
            },
            mat,
            Warp::Fine,
        );
    }
}

/// Curved secondary paths between points on walkways or the map.
fn secondary_paths(
    cv: &mut Canvas,
    rng: &mut ChaCha8Rng,
    walks: &[Walk],
    mats: &mut Materials<'_>,
) {
    for _ in 0..cv.count(rng, 3.0).clamp(1, 6) {
        let p0 = if !walks.is_empty() && rng.random_bool(0.7) {
            let wk = &walks[rng.random_range(0..walks.len())].3;
            wk[rng.random_range(0..wk.len())]
        } else {
            cv.rand_pt(rng, 0.0)
        };
        let p3 = cv.rand_pt(rng, 5.0);
        let d = ((p3[0] - p0[0]).powi(2) + (p3[1] - p0[1]).powi(2)).sqrt();
        if d < cv.px(10.0) {
            continue;
        }
        let (nx, ny) = (-(p3[1] - p0[1]) / d, (p3[0] - p0[0]) / d);
        let b1 = rng.random_range(-0.4..0.4) * d;
        let b2 = rng.random_range(-0.4..0.4) * d;
        let p1 = [
            p0[0] + (p3[0] - p0[0]) / 3.0 + nx * b1,
            p0[1] + (p3[1] - p0[1]) / 3.0 + ny * b1,
        ];
        let p2 = [
            p0[0] + (p3[0] - p0[0]) * 2.0 / 3.0 + nx * b2,
            p0[1] + (p3[1] - p0[1]) * 2.0 / 3.0 + ny * b2,
        ];
        let pts = bezier([p0, p1, p2, p3], 48);
        let hw = cv.px(rng.random_range(0.9..1.5));
        let mat = mats.next(rng);
        cv.add(Geom::Poly { pts, hw }, mat, Warp::Fine);
    }
}

/// Plazas at walkway crossings (or anywhere), round or square, each with a planter.
fn plazas(
    cv: &mut Canvas,
    rng: &mut ChaCha8Rng,
    walks: &[Walk],
    theta0: f64,
    roles: &CampusRoles,
    mats: &mut Materials<'_>,
) {
    let (w, h) = (cv.w as f64, cv.h as f64);
    let mut plaza_pts: Vec<[f64; 2]> = Vec::new();
    for i in 0..walks.len() {
        for j in i + 1..walks.len() {
            if let Some(p) = intersect_lines(walks[i].0, walks[i].1, walks[j].0, walks[j].1) {
                if p[0] > 0.1 * w && p[0] < 0.9 * w && p[1] > 0.1 * h && p[1] < 0.9 * h {
                    plaza_pts.push(p);
                }
            }
        }
    }
    plaza_pts.shuffle(rng);
    let n_plaza = cv.count(rng, 2.0).clamp(1, 4);
    while plaza_pts.len() < n_plaza {
        let p = cv.rand_pt(rng, 10.0);
        plaza_pts.push(p);
    }
    for &c in plaza_pts.iter().take(n_plaza) {
        let mat = mats.next(rng);
        let small = cv.wm().min(cv.hm()) < 40.0;
        let scale = if small { 0.5 } else { 1.0 };
        let r = if rng.random_bool(0.4) {
            let r = cv.px(rng.random_range(6.0..11.0) * scale);
            cv.add(Geom::circle(c, r), mat, Warp::Fine);
            r
        } else {
            let (hx, hy) = (
                cv.px(rng.random_range(6.0..12.0) * scale),
                cv.px(rng.random_range(5.0..10.0) * scale),
            );
            cv.add(
                Geom::Rect {
                    c,
                    hx,
                    hy,
                    r: cv.px(0.5),
                    cos: theta0.cos(),
                    sin: theta0.sin(),
                },
                mat,
                Warp::Fine,
            );
            hx.min(hy)
        };
        let rp = r * rng.random_range(0.2..0.4);
        planter(cv, rng, c, rp, roles);
    }
}

/// The planter in the middle of a plaza, of radius `rp`: mulch with a shrub, rock with a
/// hedge ring, or grass with a mulch spot.
fn planter(cv: &mut Canvas, rng: &mut ChaCha8Rng, c: [f64; 2], rp: f64, roles: &CampusRoles) {
    match (rng.random_range(0..3), roles.mulch, roles.bush, roles.rock) {
        (0, Some(m), Some(b), _) => {
            cv.add(Geom::circle(c, rp), m, Warp::None);
            cv.add(Geom::circle(c, rp * 0.55), b, Warp::Coarse);
        }
        (1, _, Some(b), Some(rk)) => {
            cv.add(Geom::circle(c, rp), rk, Warp::None);
            cv.add(
                Geom::Ring {
                    c,
                    r: rp * 0.6,
                    hw: rp * 0.12,
                },
                b,
                Warp::None,
            );
        }
        _ => {
            cv.add(Geom::circle(c, rp), roles.grass, Warp::None);
            if let Some(m) = roles.mulch {
                cv.add(Geom::circle(c, rp * 0.3), m, Warp::None);
            }
        }
    }
}

/// The roads on top, their sidewalks (both sides or one), and a parking lot by the first.
fn roads_and_parking(
    cv: &mut Canvas,
    rng: &mut ChaCha8Rng,
    roads: &[Road],
    asph: u16,
    concrete: Option<u16>,
) {
    for (pts, hw) in roads {
        cv.add(
            Geom::Poly {
                pts: pts.clone(),
                hw: *hw,
            },
            asph,
            Warp::None,
        );
        if let Some(cn) = concrete {
            let sw = cv.px(rng.random_range(0.9..1.3));
            let verge = cv.px(rng.random_range(0.8..2.0));
            for side in [1.0, -1.0] {
                if side < 0.0 && rng.random_bool(0.5) {
                    continue;
                }
                let off = offset_poly(pts, side * (hw + verge + sw));
                cv.add(Geom::Poly { pts: off, hw: sw }, cn, Warp::None);
            }
        }
    }
    if let Some((pts, hw)) = roads.first() {
        if rng.random_bool(0.6) && cv.wm() >= 40.0 {
            let t = rng.random_range(0.3..0.7);
            let i = ((pts.len() - 1) as f64 * t) as usize;
            let (a, b) = (pts[i], pts[(i + 1).min(pts.len() - 1)]);
            let ang = (b[1] - a[1]).atan2(b[0] - a[0]);
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let (hx, hy) = (
                cv.px(rng.random_range(8.0..14.0)),
                cv.px(rng.random_range(6.0..9.0)),
            );
            let n = [-ang.sin() * side, ang.cos() * side];
            let c = [a[0] + n[0] * (hw + hy), a[1] + n[1] * (hw + hy)];
            cv.add(
                Geom::Rect {
                    c,
                    hx,
                    hy,
                    r: cv.px(1.5),
                    cos: ang.cos(),
                    sin: ang.sin(),
                },
                asph,
                Warp::None,
            );
        }
    }
}

/// What a novel kind is good for in a layout, from the library's `terrains.yaml`; a kind with
/// no entry (only in libraries built in memory) is ground.
fn role_of(meta: &TerrainMeta, name: &str) -> NovelRole {
    match meta.entry(TerrainGroup::Novel, name).map(|e| e.role) {
        Some(TerrainRole::Novel(r)) => r,
        _ => NovelRole::Ground,
    }
}

/// Weight of a kind when a novel world of `theme` draws its kinds: kinds that name the theme
/// in `terrains.yaml` are drawn six times as often.
fn affinity(meta: &TerrainMeta, theme: Theme, name: &str) -> f64 {
    if meta
        .entry(TerrainGroup::Novel, name)
        .is_some_and(|e| e.themes.contains(&theme))
    {
        6.0
    } else {
        1.0
    }
}

/// Picks up to `k` distinct labels from `pool` (not in `taken`) weighted by `wt`.
fn pick_weighted(
    rng: &mut ChaCha8Rng,
    pool: &[(u16, &str)],
    taken: &[u16],
    k: usize,
    wt: impl Fn(&str) -> f64,
) -> Vec<u16> {
    let mut out = Vec::new();
    let mut cand: Vec<(u16, f64)> = pool
        .iter()
        .filter(|(l, _)| !taken.contains(l))
        .map(|&(l, n)| (l, wt(n)))
        .collect();
    while out.len() < k && !cand.is_empty() {
        let total: f64 = cand.iter().map(|c| c.1).sum();
        let mut x = rng.random_range(0.0..total);
        let mut idx = cand.len() - 1;
        for (i, c) in cand.iter().enumerate() {
            if x < c.1 {
                idx = i;
                break;
            }
            x -= c.1;
        }
        out.push(cand.remove(idx).0);
    }
    out
}

fn novel(
    cv: &mut Canvas,
    rng: &mut ChaCha8Rng,
    meta: &TerrainMeta,
    classes: &[(u16, &TerrainClass)],
) -> Generated {
    let themes = [
        Theme::Trail,
        Theme::Beach,
        Theme::Yard,
        Theme::Field,
        Theme::Snow,
        Theme::Mud,
    ];
    let theme = themes[rng.random_range(0..themes.len())];
    let named: Vec<(u16, &str)> = classes.iter().map(|&(l, c)| (l, c.name.as_str())).collect();
    let by_role = |r: NovelRole| -> Vec<(u16, &str)> {
        named
            .iter()
            .copied()
            .filter(|(_, n)| role_of(meta, n) == r)
            .collect()
    };
    let (grounds, paths, feats) = (
        by_role(NovelRole::Ground),
        by_role(NovelRole::Path),
        by_role(NovelRole::Feature),
    );
    let aff = |n: &str| affinity(meta, theme, n);
    let mut taken: Vec<u16> = Vec::new();
    let pick = |rng: &mut ChaCha8Rng, pool: &[(u16, &str)], k: usize, taken: &mut Vec<u16>| {
        let mut v = pick_weighted(rng, pool, taken, k, aff);
        taken.extend(v.iter().copied());
        if v.len() < k {
            let more = pick_weighted(rng, &named, taken, k - v.len(), aff);
            taken.extend(more.iter().copied());
            v.extend(more);
        }
        v
    };
    // With few kinds (a small terrain folder), the ground keeps at least one kind back for
    // the paths; with a single kind, that kind is ground and path at once. Libraries of four
    // kinds or more draw exactly as before.
    let n_ground = rng
        .random_range(2..=3)
        .min(named.len().saturating_sub(1).max(1));
    let ground = pick(rng, &grounds, n_ground, &mut taken);
    let n_path = rng.random_range(1..=2);
    let mut path = pick(rng, &paths, n_path, &mut taken);
    if path.is_empty() {
        path = ground.clone();
    }
    let n_feat = usize::from(rng.random_bool(0.8)) + usize::from(rng.random_bool(0.3));
    let feat = pick(rng, &feats, n_feat, &mut taken);
    let name_of = |l: u16| named.iter().find(|x| x.0 == l).map(|x| x.1).unwrap_or("");

    let (w, h) = (cv.w as f64, cv.h as f64);
    // Base: large patches of the ground kinds, the first dominant.
    let n_cells = cv.count(rng, 10.0).clamp(3, 24);
    for i in 0..n_cells {
        let g = if i < ground.len() {
            ground[i]
        } else if rng.random_bool(0.5) {
            ground[0]
        } else {
            ground[rng.random_range(0..ground.len())]
        };
        let p = [rng.random_range(0.0..w), rng.random_range(0.0..h)];
        cv.add_base(p, g);
    }
    let theta0 = rng.random_range(-PI..PI);
    // Theme-specific large structures.
    match theme {
        Theme::Field => field_plots(cv, rng, &ground, theta0),
        Theme::Beach => shoreline(cv, rng, ground[0], feat.first().copied()),
        _ => {}
    }
    // Natural blobs of the other ground kinds.
    for _ in 0..cv.count(rng, 6.0) {
        let g = ground[rng.random_range(0..ground.len())];
        let c = cv.rand_pt(rng, 0.0);
        let a = rng.random_range(0.0..PI);
        let rx = cv.px(rng.random_range(3.0..10.0));
        cv.add(
            Geom::ellipse(c, rx, rx * rng.random_range(0.4..0.9), a),
            g,
            Warp::Coarse,
        );
    }
    // Feature blobs (ponds, ice sheets, puddles, rock outcrops).
    let skip_first_feat = theme == Theme::Beach;
    for (i, &f) in feat.iter().enumerate() {
        let n = if i == 0 && skip_first_feat {
            1
        } else {
            cv.count(rng, 3.0)
        };
        let big = meta
            .entry(TerrainGroup::Novel, name_of(f))
            .is_some_and(|e| e.large);
        for _ in 0..n {
            let c = cv.rand_pt(rng, 4.0);
            let a = rng.random_range(0.0..PI);
            let rx = cv.px(if big {
                rng.random_range(4.0..10.0)
            } else {
                rng.random_range(1.5..5.0)
            });
            cv.add(
                Geom::ellipse(c, rx, rx * rng.random_range(0.5..0.9), a),
                f,
                Warp::Coarse,
            );
        }
    }
    trails_and_yards(cv, rng, &path, theme, theta0);
    if matches!(theme, Theme::Trail | Theme::Yard) {
        let n = cv.count(rng, if theme == Theme::Trail { 30.0 } else { 8.0 });
        for _ in 0..n {
            let c = cv.rand_pt(rng, 0.0);
            let r = cv.px(rng.random_range(2.0..5.0));
            cv.trees.push([c[0], c[1], r]);
        }
    }
    let mut chosen: Vec<u16> = taken;
    chosen.sort_unstable();
    chosen.dedup();
    let tall: Vec<u16> = Vec::new();
    (chosen, tall, format!("novel/{}", theme.name()))
}

/// Trails of the path kinds wandering in from the edges, and yards (rectangles, many in the
/// yard theme) turned near `theta0`.
fn trails_and_yards(
    cv: &mut Canvas,
    rng: &mut ChaCha8Rng,
    path: &[u16],
    theme: Theme,
    theta0: f64,
) {
    let (w, h) = (cv.w as f64, cv.h as f64);
    let n_trails = cv.count(rng, 3.0).clamp(1, 5);
    for i in 0..n_trails {
        let p = path[i % path.len()];
        let start = match rng.random_range(0..4) {
            0 => [0.0, rng.random_range(0.0..h)],
            1 => [w, rng.random_range(0.0..h)],
            2 => [rng.random_range(0.0..w), 0.0],
            _ => [rng.random_range(0.0..w), h],
        };
        let to_c = (h / 2.0 - start[1]).atan2(w / 2.0 - start[0]) + rng.random_range(-0.6..0.6);
        let pts = wander(rng, start, to_c, cv.px(1.0), (w + h) * 1.2, w, h);
        let hw = cv.px(rng.random_range(0.7..1.6));
        cv.add(Geom::Poly { pts, hw }, p, Warp::Coarse);
    }
    let n_yards = if theme == Theme::Yard {
        cv.count(rng, 4.0)
    } else {
        cv.count(rng, 1.0)
    };
    for _ in 0..n_yards {
        let p = path[rng.random_range(0..path.len())];
        let c = cv.rand_pt(rng, 6.0);
        let a = theta0 + rng.random_range(-0.2..0.2);
        let (hx, hy) = (
            cv.px(rng.random_range(3.0..8.0)),
            cv.px(rng.random_range(2.5..6.0)),
        );
        cv.add(
            Geom::Rect {
                c,
                hx,
                hy,
                r: cv.px(0.3),
                cos: a.cos(),
                sin: a.sin(),
            },
            p,
            Warp::Fine,
        );
    }
}

/// Field theme: rows of rectangular plots of the ground kinds (the first last), turned by
/// `theta0`.
fn field_plots(cv: &mut Canvas, rng: &mut ChaCha8Rng, ground: &[u16], theta0: f64) {
    let (w, h) = (cv.w as f64, cv.h as f64);
    // Rows of rectangular plots.
    let plot_kinds: Vec<u16> = ground
        .iter()
        .copied()
        .skip(1)
        .chain(ground.first().copied())
        .collect();
    let (pw, ph) = (
        cv.px(rng.random_range(10.0..18.0)),
        cv.px(rng.random_range(18.0..30.0)),
    );
    let (ca, sa) = (theta0.cos(), theta0.sin());
    let n = ((w.max(h) * 1.5) / pw.min(ph)).ceil() as i64;
    let c0 = [w / 2.0, h / 2.0];
    for i in -n / 2..=n / 2 {
        for j in -n / 2..=n / 2 {
            if rng.random_bool(0.35) {
                continue;
            }
            let (u, v) = (
                i as f64 * (pw * 2.0 + cv.px(2.0)),
                j as f64 * (ph * 2.0 + cv.px(2.0)),
            );
            let c = [c0[0] + u * ca - v * sa, c0[1] + u * sa + v * ca];
            if c[0] < -pw * 2.0 || c[1] < -pw * 2.0 || c[0] > w + pw * 2.0 || c[1] > h + pw * 2.0 {
                continue;
            }
            let k = plot_kinds[rng.random_range(0..plot_kinds.len())];
            cv.add(
                Geom::Rect {
                    c,
                    hx: pw,
                    hy: ph,
                    r: cv.px(1.0),
                    cos: ca,
                    sin: sa,
                },
                k,
                Warp::Fine,
            );
        }
    }
}

/// Beach theme: the sea (a feature, preferably water) beyond a warped line, with a band of the
/// `shore` kind (sand, preferably) along it.
fn shoreline(cv: &mut Canvas, rng: &mut ChaCha8Rng, shore: u16, sea: Option<u16>) {
    let (w, h) = (cv.w as f64, cv.h as f64);
    let a = rng.random_range(-PI..PI);
    let n = [a.cos(), a.sin()];
    let c = [w / 2.0, h / 2.0];
    let d = n[0] * c[0] + n[1] * c[1] + rng.random_range(0.1..0.3) * w.min(h);
    cv.add(
        Geom::Half {
            n,
            d: d - cv.px(rng.random_range(6.0..12.0)),
        },
        shore,
        Warp::Coarse,
    );
    if let Some(sea) = sea {
        cv.add(Geom::Half { n, d }, sea, Warp::Coarse);
    }
}

/// The group a style draws its classes from.
pub fn style_group(style: WorldStyle) -> TerrainGroup {
    match style {
        WorldStyle::Campus => TerrainGroup::Campus,
        WorldStyle::Novel => TerrainGroup::Novel,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geoms_contain_what_they_should() {
        let p = Geom::Poly {
            pts: vec![[0.0, 0.0], [10.0, 0.0]],
            hw: 1.0,
        };
        assert!(p.contains([5.0, 0.9]) && !p.contains([5.0, 1.1]));
        let r = Geom::Rect {
            c: [0.0, 0.0],
            hx: 4.0,
            hy: 2.0,
            r: 0.5,
            cos: 1.0,
            sin: 0.0,
        };
        assert!(r.contains([3.9, 0.0]) && !r.contains([4.1, 0.0]) && !r.contains([3.99, 1.99]));
        let e = Geom::Ellipse {
            c: [0.0, 0.0],
            rx: 4.0,
            ry: 1.0,
            cos: 0.0,
            sin: 1.0,
        };
        assert!(e.contains([0.0, 3.9]) && !e.contains([3.0, 0.0]));
        let g = Geom::Ring {
            c: [0.0, 0.0],
            r: 5.0,
            hw: 1.0,
        };
        assert!(g.contains([5.5, 0.0]) && !g.contains([0.0, 0.0]));
        let hp = Geom::Half {
            n: [1.0, 0.0],
            d: 2.0,
        };
        assert!(hp.contains([3.0, -9.0]) && !hp.contains([1.0, 0.0]));
    }

    fn classes_named(group: TerrainGroup, names: &[&str]) -> Vec<TerrainClass> {
        names
            .iter()
            .map(|n| TerrainClass {
                name: (*n).to_owned(),
                group,
                textures: vec![pacer_core::terrain::Texture {
                    file: format!("{}/{n}/t.png", group.dir_name()),
                    image: image::RgbImage::new(4, 4),
                    look: Default::default(),
                }],
            })
            .collect()
    }

    fn layout_of(style: WorldStyle, classes: &[TerrainClass], seed: u64) -> Result<Layout> {
        let lib = TerrainLibrary {
            root: "mem".into(),
            classes: classes.to_vec(),
            meta: TerrainMeta::shipped().clone(),
        };
        generate_layout(&LayoutRequest {
            style,
            seed,
            width: 160,
            height: 160,
            resolution: 0.1,
            lib: &lib,
            classes: lib
                .classes
                .iter()
                .enumerate()
                .map(|(i, c)| (i as u16, c))
                .collect(),
        })
    }

    /// Issue #13: a novel world of one or two kinds (none a path kind) divided by zero
    /// picking its trail kinds.
    #[test]
    fn novel_world_with_one_two_or_three_kinds_does_not_panic() {
        let sets: [&[&str]; 4] = [
            &["moss"],
            &["moss", "forest_floor"],
            &["moss", "water"],
            &["moss", "forest_floor", "dry_grass"],
        ];
        for names in sets {
            let classes = classes_named(TerrainGroup::Novel, names);
            for seed in 0..12 {
                let l = layout_of(WorldStyle::Novel, &classes, seed)
                    .unwrap_or_else(|e| panic!("{names:?} seed {seed}: {e}"));
                let used = l.label_counts();
                // Every kind is used once there are enough of them for ground and paths.
                assert_eq!(used.len(), names.len(), "{names:?} seed {seed}: {used:?}");
            }
        }
    }

    /// Issue #13: memory is a function of the requested size; a world beyond the cap is
    /// refused before anything is allocated.
    #[test]
    fn world_larger_than_the_cap_is_refused() {
        let classes = classes_named(TerrainGroup::Novel, &["moss"]);
        let lib = TerrainLibrary {
            root: "mem".into(),
            classes,
            meta: TerrainMeta::default(),
        };
        let err = generate_layout(&LayoutRequest {
            style: WorldStyle::Novel,
            seed: 0,
            width: 100_000,
            height: 100_000,
            resolution: 0.05,
            lib: &lib,
            classes: vec![(0, &lib.classes[0])],
        })
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("100000 x 100000") && err.contains("8192"),
            "{err}"
        );
    }

    #[test]
    fn campus_world_with_one_or_two_classes_does_not_panic() {
        for names in [&["grass"][..], &["grass", "concrete"], &["bush", "mulch"]] {
            let classes = classes_named(TerrainGroup::Campus, names);
            for seed in 0..6 {
                layout_of(WorldStyle::Campus, &classes, seed)
                    .unwrap_or_else(|e| panic!("{names:?} seed {seed}: {e}"));
            }
        }
    }

    #[test]
    fn roles_from_the_metadata() {
        let m = TerrainMeta::shipped();
        assert_eq!(role_of(m, "water"), NovelRole::Feature);
        assert_eq!(role_of(m, "wood_deck"), NovelRole::Path);
        assert_eq!(role_of(m, "moss"), NovelRole::Ground);
        assert_eq!(role_of(m, "not_listed"), NovelRole::Ground);
        assert_eq!(affinity(m, Theme::Beach, "water"), 6.0);
        assert_eq!(affinity(m, Theme::Snow, "water"), 1.0);
    }
}
