//! Fusing local BEV costmaps into one map of fixed cells: the rule the benchmark's simulator
//! (`pacer_eval::sim`) and the ROS node's rolling map (`pacer_ros::fused`) share, so the
//! node's memory is the benchmark's, cell for cell.
//!
//! A [`FusedMap`] is a [`Costmap`] of `h x w` cells (row 0 at the top, as every pacer map)
//! whose lower-left cell is cell `corner` of the grid of the poses' frame (cell `(i, j)` spans
//! `[i res, (i + 1) res) x [j res, (j + 1) res)`). Cell centres are computed from those whole
//! indices, so two maps with different corners place a view on the same cells, bit for bit. Each observation is the
//! costmap of one BEV seen from a [`Pose`] ([`FusedMap::observe`]): every map cell whose centre
//! falls in a valid BEV cell takes that cell's cost under the [`Fusion`] rule. A map can
//! [`FusedMap::scroll`] by whole cells, which is what a rolling window centred on a robot does.

use pacer_core::{Cell, Costmap};
use serde::{Deserialize, Serialize};

use crate::bev::{BevCamera, Pose};
use crate::error::Result;

/// How successive local costmaps are combined ([`FusedMap::observe`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Fusion {
    /// Each cell keeps its newest observation (the default).
    #[default]
    Latest,
    /// Each cell keeps the mean of all its observations. Meaningful only when a terrain gets
    /// one cost in every view (the consistent target); under per-view targets it mixes costs
    /// of different scales.
    Mean,
    /// No memory: the robot plans on the current view alone, everything else at the prior.
    /// The baseline that shows what fusion brings (the caller clears the map per view).
    None,
}

impl Fusion {
    /// `latest`, `mean`, `none`.
    pub fn name(self) -> &'static str {
        match self {
            Fusion::Latest => "latest",
            Fusion::Mean => "mean",
            Fusion::None => "none",
        }
    }
}

/// A rectangle in the robot frame: `(fwd_min, fwd_max, left_min, left_max)`, metres.
pub type RobotRect = (f64, f64, f64, f64);

/// A map filled from local observations (see the module doc).
#[derive(Debug, Clone)]
pub struct FusedMap {
    /// The map (unobserved cells invalid); its `origin` is the lower-left corner.
    pub map: Costmap,
    /// Observations per cell since the last [`FusedMap::clear`] (for [`Fusion::Mean`]).
    counts: Vec<u32>,
    /// How observations combine.
    fusion: Fusion,
    /// Rows and columns `[row0, row1) x [col0, col1)` written since the last
    /// [`FusedMap::take_changed`]; `None` if none.
    changed: Option<[usize; 4]>,
    /// Frame cell (x, y) of the lower-left map cell.
    corner: [i64; 2],
}

impl FusedMap {
    /// `height x width` unobserved cells of `resolution` metres, the lower-left one frame cell
    /// `corner` (the map's `origin` is then `corner x resolution`).
    pub fn new(height: usize, width: usize, resolution: f32, corner: [i64; 2]) -> Result<Self> {
        let n = height * width;
        let res = f64::from(resolution);
        let map = Costmap::new(height, width, vec![0.0; n], vec![false; n])?
            .with_geometry(resolution, [corner[0] as f64 * res, corner[1] as f64 * res]);
        Ok(FusedMap {
            map,
            counts: vec![0; n],
            fusion: Fusion::Latest,
            changed: None,
            corner,
        })
    }

    /// Frame cell (x, y) of the lower-left map cell.
    pub fn corner(&self) -> [i64; 2] {
        self.corner
    }

    /// The same map fusing with `fusion`.
    pub fn with_fusion(mut self, fusion: Fusion) -> Self {
        self.fusion = fusion;
        self
    }

    /// The rule in force.
    pub fn fusion(&self) -> Fusion {
        self.fusion
    }

    /// Observations of `cell` since the last clear.
    pub fn count(&self, cell: Cell) -> u32 {
        self.counts[cell.0 * self.map.width() + cell.1]
    }

    /// `[row0, row1, col0, col1]` of the cells that `observe`, `clear` or `scroll` wrote since
    /// the last call (`None` if none); changes made through the public `map` are not tracked.
    pub fn take_changed(&mut self) -> Option<[usize; 4]> {
        self.changed.take()
    }

    /// Grows the changed rectangle by `rows x cols` (non-empty).
    fn mark_changed(&mut self, rows: std::ops::Range<usize>, cols: std::ops::Range<usize>) {
        let [r0, r1, c0, c1] = self.changed.unwrap_or([usize::MAX, 0, usize::MAX, 0]);
        self.changed = Some([
            r0.min(rows.start),
            r1.max(rows.end),
            c0.min(cols.start),
            c1.max(cols.end),
        ]);
    }

    /// Forgets every observation.
    pub fn clear(&mut self) {
        let (h, w) = (self.map.height(), self.map.width());
        self.mark_changed(0..h, 0..w);
        for (i, n) in self.counts.iter_mut().enumerate() {
            if *n > 0 {
                self.map.invalidate((i / w, i % w));
                *n = 0;
            }
        }
    }

    /// Moves the window `dx` cells along +x and `dy` cells along +y of the poses' frame: what
    /// stays in view keeps its cost and count, the rest of the map is unobserved. The whole
    /// map counts as changed.
    pub fn scroll(&mut self, dx: i64, dy: i64) -> Result<()> {
        let (h, w) = (self.map.height(), self.map.width());
        let corner = [self.corner[0] + dx, self.corner[1] + dy];
        let mut next = FusedMap::new(h, w, self.map.resolution, corner)?.with_fusion(self.fusion);
        // Row index grows downwards (-y): the new row r shows the old row r - dy.
        for r in 0..h {
            let Some(old_r) = (r as i64 - dy).try_into().ok().filter(|&o: &usize| o < h) else {
                continue;
            };
            for c in 0..w {
                let Some(old_c) = (c as i64 + dx).try_into().ok().filter(|&o: &usize| o < w) else {
                    continue;
                };
                let i = old_r * w + old_c;
                if self.counts[i] > 0 {
                    let cost = self.map.costs()[i];
                    next.map.set((r, c), cost);
                    next.counts[r * w + c] = self.counts[i];
                }
            }
        }
        next.changed = self.changed;
        *self = next;
        self.mark_changed(0..h, 0..w);
        Ok(())
    }

    /// Writes one observation `v` of `cell` under the fusion rule.
    fn write(&mut self, cell: Cell, v: f32) {
        let i = cell.0 * self.map.width() + cell.1;
        let n = self.counts[i];
        let fused = match (self.fusion, self.map.get(cell)) {
            (Fusion::Mean, Some(old)) if n > 0 => (old * n as f32 + v) / (n + 1) as f32,
            _ => v,
        };
        self.map.set(cell, fused);
        self.counts[i] = n.saturating_add(1);
    }

    /// Writes `local` (the costmap of the BEV that `cam` sees from `pose`) into the map: each
    /// cell whose centre lies in a valid local cell (and inside `clip`, if given) takes its
    /// cost. Returns the number of cells written; a costmap of another size than the camera's
    /// writes nothing.
    pub fn observe(
        &mut self,
        cam: &BevCamera,
        pose: &Pose,
        local: &Costmap,
        clip: Option<RobotRect>,
    ) -> usize {
        let (bh, bw) = (cam.height, cam.width);
        if local.height() != bh || local.width() != bw {
            return 0;
        }
        let res = f64::from(self.map.resolution);
        let wh = self.map.height();
        // Centres from whole frame-cell indices: with corner 0 (the simulator's world) these are
        // the expressions the simulator always used.
        let [cx, cy] = self.corner;
        let (s, c) = pose.yaw.sin_cos();
        let [row0, row1, col0, col1] = self.view_cell_box(cam, pose);
        let far = cam.near_m + bh as f64 * cam.cell_m;
        let half = bw as f64 * 0.5 * cam.cell_m;
        let mut written = 0;
        let (lcost, lmask) = (local.costs(), local.mask());
        // BEV cell (row-major index) of each cell of a row; OUTSIDE where the cell's centre
        // is outside the view (or the clip).
        const OUTSIDE: u32 = u32::MAX;
        let mut cells: Vec<u32> = Vec::new();
        // Per row, the BEV rectangle covers one interval of columns: fwd and left are affine in
        // x there. Only that interval, grown by a cell and a BEV cell of slack, is visited; the
        // per-cell test below is the exact one, so the slack only costs a few cells. (The
        // whole bounding box of a view at 45 degrees is twice the rectangle's area.)
        let (lo_f, hi_f) = (cam.near_m - cam.cell_m, far + cam.cell_m);
        let (lo_l, hi_l) = (-half - cam.cell_m, half + cam.cell_m);
        let span = |k: f64, a: f64, b: f64| -> (f64, f64) {
            // {dx : a <= k dx <= b}; unbounded when k is (nearly) zero.
            if k.abs() < 1e-9 {
                (f64::NEG_INFINITY, f64::INFINITY)
            } else if k > 0.0 {
                (a / k, b / k)
            } else {
                (b / k, a / k)
            }
        };
        for row in row0..row1 {
            let y = (cy + (wh - row) as i64) as f64 * res - 0.5 * res;
            let dy = y - pose.y;
            // fwd = dx c + dy s, left = dy c - dx s.
            let (f0, f1) = span(c, lo_f - dy * s, hi_f - dy * s);
            let (l0, l1) = span(-s, lo_l - dy * c, hi_l - dy * c);
            let (dx0, dx1) = (f0.max(l0), f1.min(l1));
            if dx0 > dx1 {
                continue;
            }
            let first = (((dx0 + pose.x) / res - 1.5).floor() - cx as f64).max(col0 as f64);
            let last = (((dx1 + pose.x) / res + 0.5).ceil() - cx as f64).min(col1 as f64);
            if first >= last {
                continue;
            }
            // Two passes: the projection of the row's cells into BEV cells (arithmetic only),
            // then the writes. Interleaved, the loop's codegen spilled its vector registers and
            // ran 2-3x slower.
            cells.clear();
            cells.extend((first as usize..last as usize).map(|col| {
                let x = ((cx + col as i64) as f64 + 0.5) * res;
                let (dx, dy) = (x - pose.x, y - pose.y);
                let fwd = dx * c + dy * s;
                let left = -dx * s + dy * c;
                if let Some((f0, f1, l0, l1)) = clip {
                    if fwd < f0 || fwd >= f1 || left < l0 || left >= l1 {
                        return OUTSIDE;
                    }
                }
                // floor(t) < 0 iff t < 0, floor(t) >= n iff t >= n for whole n, and for t >= 0
                // truncation is floor: the same cells as flooring first, without a libm call
                // per cell (no SSE4.1 rounding in the baseline target).
                let bc = bw as f64 * 0.5 - left / cam.cell_m;
                let up = (fwd - cam.near_m) / cam.cell_m;
                if !(bc >= 0.0 && up >= 0.0 && bc < bw as f64 && up < bh as f64) {
                    return OUTSIDE;
                }
                ((bh - 1 - up as usize) * bw + bc as usize) as u32
            }));
            let (mut lo, mut hi) = (usize::MAX, 0);
            for (col, &at) in (first as usize..).zip(&cells) {
                let at = at as usize;
                if at != OUTSIDE as usize && lmask[at] {
                    self.write((row, col), lcost[at]);
                    written += 1;
                    (lo, hi) = (lo.min(col), col + 1);
                }
            }
            if lo < hi {
                self.mark_changed(row..row + 1, lo..hi);
            }
        }
        written
    }

    /// `[row0, row1, col0, col1]` of the cells the view from `pose` can touch, clipped to the
    /// map.
    fn view_cell_box(&self, cam: &BevCamera, pose: &Pose) -> [usize; 4] {
        let res = f64::from(self.map.resolution);
        let (wh, ww) = (self.map.height(), self.map.width());
        let (s, c) = pose.yaw.sin_cos();
        let far = cam.near_m + cam.height as f64 * cam.cell_m;
        let half = cam.width as f64 * 0.5 * cam.cell_m;
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for (f, l) in [
            (cam.near_m, -half),
            (cam.near_m, half),
            (far, -half),
            (far, half),
        ] {
            let (x, y) = (pose.x + f * c - l * s, pose.y + f * s + l * c);
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        let [cx, cy] = self.corner;
        let top = (wh as i64 + cy) as f64;
        [
            ((top - y1 / res).floor().max(0.0) as usize).min(wh),
            ((top - y0 / res).ceil().max(0.0) as usize).min(wh),
            (((x0 / res).floor() - cx as f64).max(0.0) as usize).min(ww),
            (((x1 / res).ceil() - cx as f64).max(0.0) as usize).min(ww),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bev::BevRenderer;
    use crate::world::{Legend, LegendEntry, World};
    use std::f64::consts::{FRAC_PI_2, PI};

    fn cam() -> BevCamera {
        BevCamera {
            height: 4,
            width: 4,
            cell_m: 1.0,
            near_m: 1.0,
            ..BevCamera::default()
        }
    }

    /// The observation loop as first written (in the benchmark's simulator): every pixel of
    /// the view's bounding box, cells found by flooring. The reference for
    /// [`FusedMap::observe`]'s row intervals.
    fn observe_reference(
        g: &mut FusedMap,
        world: &World,
        renderer: &BevRenderer,
        pose: &Pose,
        local: &Costmap,
        clip: Option<RobotRect>,
    ) -> usize {
        let cam = renderer.camera();
        let (bh, bw) = (cam.height, cam.width);
        let res = world.resolution();
        let wh = world.height();
        let (s, c) = pose.yaw.sin_cos();
        let [row0, row1, col0, col1] = g.view_cell_box(cam, pose);
        let mut written = 0;
        for row in row0..row1 {
            let y = (wh - row) as f64 * res - 0.5 * res;
            for col in col0..col1 {
                let x = (col as f64 + 0.5) * res;
                let (dx, dy) = (x - pose.x, y - pose.y);
                let fwd = dx * c + dy * s;
                let left = -dx * s + dy * c;
                if let Some((f0, f1, l0, l1)) = clip {
                    if fwd < f0 || fwd >= f1 || left < l0 || left >= l1 {
                        continue;
                    }
                }
                let bc = (bw as f64 * 0.5 - left / cam.cell_m).floor();
                let up = ((fwd - cam.near_m) / cam.cell_m).floor();
                if bc < 0.0 || up < 0.0 || bc >= bw as f64 || up >= bh as f64 {
                    continue;
                }
                if let Some(v) = local.get((bh - 1 - up as usize, bc as usize)) {
                    g.write((row, col), v);
                    written += 1;
                }
            }
        }
        written
    }

    #[test]
    fn observe_writes_what_the_whole_bounding_box_loop_writes() {
        let renderer = BevRenderer::new(&BevCamera::default()).unwrap();
        let cam = renderer.camera();
        let (bh, bw) = (cam.height, cam.width);
        // A local costmap where every cell has its own cost and a patterned mask, so a cell
        // read from the wrong place shows.
        let n = bh * bw;
        let local = Costmap::new(
            bh,
            bw,
            (0..n).map(|i| i as f32 / n as f32).collect(),
            (0..n).map(|i| i % 7 != 3).collect(),
        )
        .unwrap();
        // World resolutions at, below and above the BEV's 5 cm, views from inside the world and
        // hanging over its edges, headings on and between the axes.
        for res in [0.05f32, 0.03, 0.08] {
            let side = 400usize;
            let legend = Legend {
                resolution_m_per_px: res,
                entries: vec![LegendEntry {
                    index: 0,
                    name: "grass".into(),
                    group: pacer_core::TerrainGroup::Campus,
                    texture: "campus/grass/x.png".into(),
                }],
                world: None,
            };
            let rgb = image::RgbImage::new(side as u32, side as u32);
            let world = World::new(rgb, vec![0; side * side], legend).unwrap();
            let yaws = [
                0.0, FRAC_PI_2, PI, -FRAC_PI_2, 0.3, 1.0, 2.5, -2.2, 0.79, 3.0,
            ];
            for (k, &yaw) in yaws.iter().enumerate() {
                for cell in [(200, 200), (10, 390), (390, 5), (120 + 7 * k, 260 - 9 * k)] {
                    for clip in [None, Some((2.6, 6.6, -2.0, 2.0))] {
                        // The simulator's pose at the centre of world pixel `cell`.
                        let r = world.resolution();
                        let pose = Pose {
                            x: (cell.1 as f64 + 0.5) * r,
                            y: (world.height() - cell.0) as f64 * r - 0.5 * r,
                            yaw,
                        };
                        let new = || FusedMap::new(side, side, res, [0, 0]).unwrap();
                        let (mut a, mut b) = (new(), new());
                        let na = a.observe(cam, &pose, &local, clip);
                        let nb = observe_reference(&mut b, &world, &renderer, &pose, &local, clip);
                        assert_eq!(na, nb, "res {res} yaw {yaw} at {cell:?}");
                        assert_eq!(a.map.costs(), b.map.costs());
                        assert_eq!(a.map.mask(), b.map.mask());
                        assert_eq!(a.counts, b.counts);
                        // The changed rectangle is the bounding box of the written cells.
                        let written: Vec<Cell> = (0..side * side)
                            .filter(|&i| b.map.mask()[i])
                            .map(|i| (i / side, i % side))
                            .collect();
                        let bbox = (!written.is_empty()).then(|| {
                            let r0 = written.iter().map(|c| c.0).min().unwrap();
                            let r1 = written.iter().map(|c| c.0).max().unwrap() + 1;
                            let c0 = written.iter().map(|c| c.1).min().unwrap();
                            let c1 = written.iter().map(|c| c.1).max().unwrap() + 1;
                            [r0, r1, c0, c1]
                        });
                        assert_eq!(a.take_changed(), bbox, "res {res} yaw {yaw} at {cell:?}");
                        assert_eq!(a.take_changed(), None);
                        a.clear();
                        assert_eq!(a.take_changed(), Some([0, side, 0, side]));
                    }
                }
            }
        }
    }

    /// A hand-checked view: a robot at the centre of a 10 x 10 map of 1 m cells facing +x sees
    /// the 4 x 4 cells 1..5 m ahead, 2 m either side; the mean of two views is their mean.
    #[test]
    fn a_view_lands_where_the_pose_says_and_means_fuse() {
        let mut m = FusedMap::new(10, 10, 1.0, [-5, -5])
            .unwrap()
            .with_fusion(Fusion::Mean);
        // BEV row 0 is the far row; cost = row / 10 + col / 100.
        let cost: Vec<f32> = (0..16)
            .map(|i| (i / 4) as f32 / 10.0 + (i % 4) as f32 / 100.0)
            .collect();
        let local = Costmap::new(4, 4, cost, vec![true; 16]).unwrap();
        let pose = Pose {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        assert_eq!(m.observe(&cam(), &pose, &local, None), 16);
        // x in 1..5 is columns 6..10; y in -2..2 is rows 3..7 (row 0 is y 4..5). The far BEV
        // row (0) is x 4..5 (column 9); BEV column 0 is the left (+y, row 3).
        assert_eq!(m.map.get((3, 9)), Some(0.0));
        let near = |a: Option<f32>, b: f32| a.is_some_and(|a| (a - b).abs() < 1e-6);
        assert!(near(m.map.get((6, 6)), 0.33));
        assert_eq!(m.map.get((3, 5)), None);
        assert_eq!(m.take_changed(), Some([3, 7, 6, 10]));
        let zeros = Costmap::new(4, 4, vec![0.0; 16], vec![true; 16]).unwrap();
        m.observe(&cam(), &pose, &zeros, None);
        assert!(near(m.map.get((6, 6)), 0.165));
        assert_eq!(m.count((6, 6)), 2);
        // One cell right (+x), two up (+y): the cell at x 1.5, y 1.5 moves from (3, 6) to
        // (3 + 2, 6 - 1).
        let before = m.map.get((3, 6));
        m.scroll(1, 2).unwrap();
        assert_eq!(m.map.get((5, 5)), before);
        assert_eq!(m.count((5, 5)), 2);
        assert_eq!(m.map.origin, [-4.0, -3.0]);
        assert_eq!(m.map.get((0, 0)), None);
        m.clear();
        assert!(m.map.mask().iter().all(|&v| !v));
    }
}
