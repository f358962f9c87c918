//! [`CoarseBound`]: a map-aware A* heuristic from a shortest-path search on a coarse lattice.
//!
//! The octile distance times the map's cheapest step factor is admissible, but on a map whose
//! cheapest cell costs about 0 it is the plain path length, while the optimal path pays its
//! terrain cost too, often several times its length: A* then expands nearly every cell whose
//! plain distance is below the optimal cost, i.e. most of the map. This bound sees the costs.
//!
//! # Construction
//!
//! Lattice points lie on cell borders every `block` cells (region-local `(i block - 1/2,
//! j block - 1/2)` in cell-centre coordinates, up to just beyond the region's last row and
//! column); the squares between four of them are the blocks, and each holds the `block x block`
//! cells inside it (fewer at the region's far edges). `F_S` is `1 + 2 x` the least half factor
//! of a passable cell in square `S`. A step from cell `a` to cell `b` costs
//! `len x (1 + half_a + half_b) = len / 2 x (1 + 2 half_a) + len / 2 x (1 + 2 half_b)`, at least
//! `len / 2 x F` of `a`'s square plus `len / 2 x F` of `b`'s, and its first half lies in `a`'s
//! square, its second half in `b`'s (a square reaches half a cell beyond its outer cells).
//!
//! The lattice points first lay on cells, and the closed squares between them held their
//! border cells too, `(block + 1)^2` cells each: a square's least factor came from more cells,
//! so it was lower. On the benchmark's 1024 x 1024 value-noise map with 4-cell blocks, h(start)
//! was 92.5 % of the optimal cost and A* reached 32 % of the cells; on cell borders, 94.3 % and
//! 26 % (2-cell blocks: 98 % and 12.5 %; 8-cell blocks: 88 % and 57 %).
//!
//! `phi` is the shortest-path distance on the 8-connected lattice from the goal's square's four
//! corners: a lattice edge along a square's side costs `block x F` with `F` the smaller factor
//! of the (one or two) squares beside it, one along a square's diagonal `sqrt 2 x block x F_S`.
//! The bound `H` is piecewise linear on the four triangles between each square's sides and its
//! centre: `phi` at the corners, and at the centre the largest value that keeps `H` consistent
//! (below; 0 on the goal's own square).
//!
//! # Why it is consistent (and so admissible and usable with the bucket queue)
//!
//! A linear function with gradient `g` changes along a step by at most the step's length times
//! `max(|gx|, |gy|, (|gx| + |gy|) / sqrt 2)` (the straight and the diagonal steps), so `H` is
//! consistent where, on every triangle of square `S`, `|gx|, |gy| <= F_S` and
//! `|gx| + |gy| <= sqrt 2 F_S`: each half of a step lies in one square and is charged at least
//! its length times that square's `F_S`, and `H` is continuous, so a half step that crosses
//! triangles splits into pieces with the same bound. On the triangle over a side, `g` has the
//! component `s = (phi(b) - phi(a)) / block` along the side, at most `F_S` because a shortest-path
//! distance changes along an edge by at most the edge's cost, and one across the side set by
//! the centre value `m`: `(2 m - phi(a) - phi(b)) / block`. So `m` must lie within
//! `block x min(F_S, sqrt 2 F_S - |s|) / 2` of the side's mean, for all four sides at once;
//! the lattice's diagonal edges (`|phi(c) - phi(a)| <= sqrt 2 block F_S` across the square)
//! keep the four intervals overlapping, and the largest common value is the tightest bound
//! (`centre_value`). `H` is 0 on the goal's square, so `H(goal) = 0`, and a consistent
//! heuristic that is 0 at the goal is admissible.
//!
//! The 4-connected lattice this replaced could not let `H` rise at `F_S` per cell along an axis
//! and at `sqrt 2 F_S` along a diagonal at the same time, so its edges cost `block x F / sqrt 2`:
//! 71 % of the cost of a straight run. On the benchmark's 1024 x 1024 value-noise map,
//! h(start) rose from 70 % to 86 % of the optimal cost with 8-cell blocks (93 % with 4).
//!
//! A cell whose `phi` corners are unreachable on the lattice cannot reach the goal on the grid
//! (every grid path maps onto lattice edges of finite cost), so `H` is `+inf` there.

use crate::objective::DIAGONAL;
use crate::queue::{DialQueue, Entry};

/// Log2 of the cells per lattice step of a [`crate::Planner`] unless it is told otherwise (4):
/// on a fully known terrain-like map a block's least cost is then close to its typical one
/// (the benchmark's 1024 x 1024 value-noise map: h(start) 94 % of the optimal cost, against
/// 88 % with 8-cell blocks, and a quarter of the cells reached instead of more than half), and
/// the lattice search (a sixteenth of the cells) still costs less than it saves. 2-cell blocks
/// reach half as many cells again, but their lattice search (a quarter of the cells) costs as
/// much as that saves: 34 ms for either on that map.
pub(crate) const BLOCK_SHIFT: u32 = 2;

/// The largest accepted log2 of the cells per lattice step (64 cells).
pub(crate) const MAX_BLOCK_SHIFT: u32 = 6;

/// The coarse lower bound of one region and goal, kept between calls: only the squares around
/// cells whose half factor changed are recomputed.
#[derive(Debug, Clone, Default)]
pub(crate) struct CoarseBound {
    shift: u32,
    /// Squares per column and per row.
    sq_rows: usize,
    sq_cols: usize,
    /// Least and largest finite half factor per square, row-major (`+inf` and `0` for a square
    /// with no passable cell).
    least: Vec<f32>,
    most: Vec<f32>,
    /// Per region column, the least and largest half factor over one square row's rows
    /// (scratch of `all_extremes`).
    row_least: Vec<f32>,
    row_most: Vec<f32>,
    /// Whether each square must be recomputed, and the list of those that must.
    dirty: Vec<bool>,
    dirty_list: Vec<u32>,
    /// Distances at the `(sq_rows + 1) x (sq_cols + 1)` lattice points, row-major, padded by a
    /// ring of unreachable points ([`CoarseBound::search`]).
    phi: Vec<f64>,
    /// `F = 1 + 2 x` least half factor per square, padded by a ring of `+inf` (scratch of the
    /// lattice search).
    factors: Vec<f64>,
    /// The square that holds the goal (its corners are the search's sources).
    goal_square: usize,
    /// The lattice search's open list (every lattice edge costs at least one block's side, so
    /// its buckets need no order).
    queue: DialQueue,
    /// The bucket the lattice search works on (scratch).
    bucket: Vec<Entry>,
}

impl CoarseBound {
    /// Sizes the bound for a `height x width` region with `2^shift` cells per lattice step and
    /// marks every square for recomputation.
    pub fn reset(&mut self, shift: u32, height: usize, width: usize) {
        self.shift = shift;
        self.sq_rows = ((height - 1) >> shift) + 1;
        self.sq_cols = ((width - 1) >> shift) + 1;
        let n = self.sq_rows * self.sq_cols;
        self.least.clear();
        self.least.resize(n, f32::INFINITY);
        self.most.clear();
        self.most.resize(n, 0.0);
        self.dirty.clear();
        self.dirty.resize(n, true);
        self.dirty_list.clear();
        self.dirty_list.extend(0..n as u32);
    }

    /// Marks the square that holds region cell `(r, c)`.
    #[inline]
    pub fn mark(&mut self, r: usize, c: usize) {
        let s = self.square_of(r, c) as usize;
        if !std::mem::replace(&mut self.dirty[s], true) {
            self.dirty_list.push(s as u32);
        }
    }

    /// Recomputes the marked squares from `halves` (the region's half factors, row-major,
    /// `+inf` where impassable) and the lattice distances towards `goal` (region cells).
    /// Returns the least and largest finite half factor of the region (`+inf`, `0` if none).
    pub fn update(&mut self, halves: &[f32], width: usize, goal: (usize, usize)) -> (f32, f32) {
        let b = 1usize << self.shift;
        let height = halves.len() / width;
        if self.dirty_list.len() == self.least.len() {
            self.all_extremes(halves, width);
        }
        for &s in &self.dirty_list {
            let s = s as usize;
            if !self.dirty[s] {
                // Done by `all_extremes`.
                continue;
            }
            let (i, j) = (s / self.sq_cols, s % self.sq_cols);
            let (r1, c1) = (((i + 1) * b).min(height), ((j + 1) * b).min(width));
            let (mut lo, mut hi) = (f32::INFINITY, 0.0f32);
            for r in i * b..r1 {
                for &x in &halves[r * width + j * b..r * width + c1] {
                    // Selects, not f32::min/max: halves are never NaN, and this vectorises.
                    let finite = x != f32::INFINITY;
                    lo = if x < lo { x } else { lo };
                    hi = if finite && x > hi { x } else { hi };
                }
            }
            self.least[s] = lo;
            self.most[s] = hi;
            self.dirty[s] = false;
        }
        self.dirty_list.clear();
        self.search(goal);
        let lo = self.least.iter().copied().fold(f32::INFINITY, f32::min);
        let hi = self.most.iter().copied().fold(0.0, f32::max);
        (lo, hi)
    }

    /// The least and largest finite half factor of every square: what the loop over marked
    /// squares in [`CoarseBound::update`] computes for all of them, in two passes. That loop
    /// runs over `block` cells per row of a square, too short to vectorise, and was a third
    /// of a fresh bound's time. Here the first pass takes each column's extremes over a square
    /// row's `block` rows (long rows, which vectorise), the second the extremes of those over
    /// each square's `block` columns. Min and max are exact, so the order of
    /// the cells makes no difference.
    fn all_extremes(&mut self, halves: &[f32], width: usize) {
        let (shift, sc) = (self.shift, self.sq_cols);
        let b = 1usize << shift;
        let height = halves.len() / width;
        let mut lo = std::mem::take(&mut self.row_least);
        let mut hi = std::mem::take(&mut self.row_most);
        for i in 0..self.sq_rows {
            lo.clear();
            lo.resize(width, f32::INFINITY);
            hi.clear();
            hi.resize(width, 0.0);
            for row in halves[i * b * width..((i + 1) * b).min(height) * width].chunks_exact(width)
            {
                for ((l, h), &x) in lo.iter_mut().zip(&mut hi).zip(row) {
                    // Selects, not f32::min/max: halves are never NaN, and this vectorises.
                    let finite = x != f32::INFINITY;
                    *l = if x < *l { x } else { *l };
                    *h = if finite && x > *h { x } else { *h };
                }
            }
            let (least, most) = (
                &mut self.least[i * sc..(i + 1) * sc],
                &mut self.most[i * sc..(i + 1) * sc],
            );
            for (j, (l, h)) in least.iter_mut().zip(most).enumerate() {
                let cols = j * b..((j + 1) * b).min(width);
                *l = lo[cols.clone()]
                    .iter()
                    .fold(f32::INFINITY, |a, &x| if x < a { x } else { a });
                *h = hi[cols].iter().fold(0.0, |a, &x| if x > a { x } else { a });
            }
        }
        self.dirty.fill(false);
        self.row_least = lo;
        self.row_most = hi;
    }

    /// Multi-source Dijkstra on the lattice from the goal square's corners, with Dial's
    /// unordered buckets ([`DialQueue`]).
    ///
    /// Both grids are padded so that an edge needs no bounds check: the factors by a ring of
    /// `+inf` squares, the distances by a ring of points that only such squares touch (so no
    /// edge into the ring has a finite cost and none is ever pushed).
    fn search(&mut self, goal: (usize, usize)) {
        let (sr, sc) = (self.sq_rows, self.sq_cols);
        // The factors' rows are as long as the distances' (one more `+inf` column than the
        // ring needs), so a point's north-west square is at a fixed offset from it.
        let pl = self.phi_width();
        let mut factors = std::mem::take(&mut self.factors);
        factors.clear();
        factors.resize((sr + 2) * pl, f64::INFINITY);
        // The largest finite factor bounds the longest edge, the least one the shortest (below).
        let (mut cheapest, mut most) = (f64::INFINITY, 1.0f64);
        for (row, least) in self.least.chunks_exact(sc).enumerate() {
            let out = &mut factors[(row + 1) * pl + 1..(row + 1) * pl + 1 + sc];
            for (f, &x) in out.iter_mut().zip(least) {
                *f = 1.0 + 2.0 * f64::from(x);
                if f.is_finite() {
                    cheapest = cheapest.min(*f);
                    most = most.max(*f);
                }
            }
        }
        let mut phi = std::mem::take(&mut self.phi);
        let mut queue = std::mem::take(&mut self.queue);
        let mut bucket = std::mem::take(&mut self.bucket);
        phi.clear();
        phi.resize((sr + 3) * pl, f64::INFINITY);
        let straight = (1usize << self.shift) as f64;
        let diagonal = straight * DIAGONAL;
        // The longest edge is a diagonal through the costliest square: no push is further than
        // that above the bucket worked on. The shortest is a side of the cheapest square (every
        // factor is at least 1; `cheapest` is infinite only when no square is passable, and then
        // no edge is ever taken).
        let cheapest = if cheapest.is_finite() { cheapest } else { 1.0 };
        queue.reset(diagonal * most * (1.0 + 1e-9) + 1e-9, straight * cheapest);
        let (gi, gj) = (goal.0 >> self.shift, goal.1 >> self.shift);
        self.goal_square = gi * sc + gj;
        for (i, j) in [(gi, gj), (gi, gj + 1), (gi + 1, gj), (gi + 1, gj + 1)] {
            let p = (i + 1) * pl + j + 1;
            phi[p] = 0.0;
            queue.push(0.0, p as u32);
        }
        // Point (i, j) at padded index p = (i + 1) pl + j + 1 has the squares (i - 1 .. i,
        // j - 1 .. j) around it, at padded factor index i pl + j = p - pl - 1 (north-west),
        // the one after it and the two a row below. A horizontal edge borders the squares
        // above and below it, a vertical one those left and right of it; a diagonal one lies
        // in one square.
        let steps: [(isize, [usize; 2], f64); 8] = [
            (1, [1, pl + 1], straight),
            (-1, [0, pl], straight),
            (pl as isize, [pl, pl + 1], straight),
            (-(pl as isize), [0, 1], straight),
            (pl as isize + 1, [pl + 1; 2], diagonal),
            (pl as isize - 1, [pl; 2], diagonal),
            (1 - pl as isize, [1; 2], diagonal),
            (-1 - pl as isize, [0; 2], diagonal),
        ];
        while queue.take_bucket(&mut bucket) {
            for &Entry { key, node } in &bucket {
                let p = node as usize;
                // Stale: the point was queued again at a smaller distance.
                if key != phi[p].to_bits() {
                    continue;
                }
                let d = f64::from_bits(key);
                let nw = p - pl - 1;
                for &(offset, [a, b], len) in &steps {
                    let q = p.wrapping_add_signed(offset);
                    let nd = d + len * factors[nw + a].min(factors[nw + b]);
                    if nd < phi[q] {
                        phi[q] = nd;
                        queue.push(nd, q as u32);
                    }
                }
            }
        }
        self.factors = factors;
        self.phi = phi;
        self.queue = queue;
        self.bucket = bucket;
    }

    /// Row length of the padded lattice distances.
    fn phi_width(&self) -> usize {
        self.sq_cols + 3
    }

    /// The number of the square that holds region cell `(r, c)`.
    #[inline]
    pub fn square_of(&self, r: usize, c: usize) -> u32 {
        ((r >> self.shift) * self.sq_cols + (c >> self.shift)) as u32
    }

    /// The region cells of square `s`: rows and columns.
    pub fn square_cells(
        &self,
        s: u32,
        height: usize,
        width: usize,
    ) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
        let s = s as usize;
        let (i, j) = (s / self.sq_cols, s % self.sq_cols);
        let (r0, c0) = (i << self.shift, j << self.shift);
        let b = 1usize << self.shift;
        (r0..(r0 + b).min(height), c0..(c0 + b).min(width))
    }

    /// The bound at region cell `(r, c)`; `+inf` where the goal is out of reach.
    #[cfg(test)]
    pub fn at(&self, r: usize, c: usize) -> f32 {
        let mut out = f32::NAN;
        let (rows, cols) = (r..r + 1, c..c + 1);
        self.fill(self.square_of(r, c), rows, cols, |_, _, h| out = h);
        out
    }

    /// Calls `write(r, c, bound)` for the region cells `rows x cols` of square `s` (a subset of
    /// [`CoarseBound::square_cells`]). One square's four corners serve all its cells, so this
    /// is the loop that writes the heuristic.
    #[inline]
    pub fn fill(
        &self,
        s: u32,
        rows: std::ops::Range<usize>,
        cols: std::ops::Range<usize>,
        mut write: impl FnMut(usize, usize, f32),
    ) {
        let s = s as usize;
        let (i, j) = (s / self.sq_cols, s % self.sq_cols);
        let pl = self.phi_width();
        let p = (i + 1) * pl + j + 1;
        let (p00, p01, p10, p11) = (
            self.phi[p],
            self.phi[p + 1],
            self.phi[p + pl],
            self.phi[p + pl + 1],
        );
        if !(p00.is_finite() && p01.is_finite() && p10.is_finite() && p11.is_finite()) {
            // A corner off the lattice's goal component: no cell here reaches the goal (the
            // square's passable cells would join all four corners to it).
            for r in rows {
                for c in cols.clone() {
                    write(r, c, f32::INFINITY);
                }
            }
            return;
        }
        let b = (1usize << self.shift) as f64;
        let centre = if s == self.goal_square {
            // The goal's square is 0 at its corners; 0 at the centre too makes it 0 at the goal.
            0.0
        } else {
            centre_value(
                1.0 + 2.0 * f64::from(self.least[s]),
                b,
                [p00, p01, p11, p10],
            )
        };
        let inv = 1.0 / b;
        let (r0, c0) = (i << self.shift, j << self.shift);
        for r in rows {
            let u = ((r - r0) as f64 + 0.5) * inv;
            for c in cols.clone() {
                let v = ((c - c0) as f64 + 0.5) * inv;
                // The four triangles between the square's sides and its centre.
                let h = if u <= v && u <= 1.0 - v {
                    p00 + (p01 - p00) * v + (2.0 * centre - p00 - p01) * u
                } else if u >= v && u >= 1.0 - v {
                    p10 + (p11 - p10) * v + (2.0 * centre - p10 - p11) * (1.0 - u)
                } else if v <= u {
                    p00 + (p10 - p00) * u + (2.0 * centre - p00 - p10) * v
                } else {
                    p01 + (p11 - p01) * u + (2.0 * centre - p01 - p11) * (1.0 - v)
                };
                write(r, c, h as f32);
            }
        }
    }
}

/// The largest value at a square's centre that keeps the bound consistent on the four
/// triangles between the centre and the square's sides (module doc), for a square of side `b`
/// cells and least step factor `f` with lattice values `corners` in cyclic order.
///
/// On the triangle over a side whose values are `x` and `y`, the bound's gradient has the
/// component `s = (y - x) / b` along the side and `(2 m - x - y) / b` across it, with `m` the
/// centre value. A step of the grid changes the bound by at most its cost when both components
/// are at most `f` and their sum at most `sqrt 2 f`, i.e. the one across at most
/// `l = min(f, sqrt 2 f - |s|)`: `m` within `b l / 2` of the side's mean. Lattice distances
/// change by at most `b f` along a side and `sqrt 2 b f` along a diagonal of the square, which
/// keeps the four intervals overlapping; the largest common value is the tightest bound.
fn centre_value(f: f64, b: f64, corners: [f64; 4]) -> f64 {
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for k in 0..4 {
        let (x, y) = (corners[k], corners[(k + 1) % 4]);
        let along = (y - x).abs() / b;
        let across = f.min(DIAGONAL * f - along).max(0.0);
        let mean = 0.5 * (x + y);
        lo = lo.max(mean - 0.5 * b * across);
        hi = hi.min(mean + 0.5 * b * across);
    }
    // The intervals always overlap in exact arithmetic; where rounding leaves `hi` a few ulps
    // below `lo`, `hi` is as good as any (the consistency test allows for rounding).
    debug_assert!(
        hi >= lo - 1e-9 * (1.0 + lo.abs()),
        "centre interval [{lo}, {hi}]"
    );
    hi
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The bound at every cell of a map.
    fn bound(shift: u32, halves: &[f32], h: usize, w: usize, goal: (usize, usize)) -> Vec<f32> {
        let mut cb = CoarseBound::default();
        cb.reset(shift, h, w);
        cb.update(halves, w, goal);
        (0..h * w).map(|p| cb.at(p / w, p % w)).collect()
    }

    /// Brute-force Dijkstra from the goal on the 8-connected grid with the planner's step
    /// costs (`len x (1 + half_a + half_b)`, no corner cutting past impassable cells).
    fn cost_to_goal(halves: &[f32], h: usize, w: usize, goal: (usize, usize)) -> Vec<f64> {
        let idx = |r: usize, c: usize| r * w + c;
        let pass = |r: i64, c: i64| {
            r >= 0
                && c >= 0
                && (r as usize) < h
                && (c as usize) < w
                && halves[idx(r as usize, c as usize)].is_finite()
        };
        let mut dist = vec![f64::INFINITY; h * w];
        let mut done = vec![false; h * w];
        dist[idx(goal.0, goal.1)] = 0.0;
        let next = |done: &[bool], dist: &[f64]| {
            (0..h * w)
                .filter(|&p| !done[p] && dist[p].is_finite())
                .min_by(|&a, &b| dist[a].total_cmp(&dist[b]))
        };
        while let Some(p) = next(&done, &dist) {
            done[p] = true;
            let (r, c) = ((p / w) as i64, (p % w) as i64);
            for dr in -1..=1i64 {
                for dc in -1..=1i64 {
                    let (nr, nc) = (r + dr, c + dc);
                    if (dr, dc) == (0, 0) || !pass(nr, nc) {
                        continue;
                    }
                    if dr != 0 && dc != 0 && !(pass(r + dr, c) && pass(r, c + dc)) {
                        continue;
                    }
                    let len = if dr != 0 && dc != 0 { DIAGONAL } else { 1.0 };
                    let q = idx(nr as usize, nc as usize);
                    let nd = dist[p] + len * (1.0 + f64::from(halves[p]) + f64::from(halves[q]));
                    if nd < dist[q] {
                        dist[q] = nd;
                    }
                }
            }
        }
        dist
    }

    fn map() -> impl Strategy<Value = (u32, usize, usize, Vec<f32>, (usize, usize))> {
        (0u32..=3, 1usize..=19, 1usize..=19, 1u32..30).prop_flat_map(|(b, h, w, p)| {
            (
                Just(b),
                Just(h),
                Just(w),
                prop::collection::vec(
                    prop_oneof![
                        (100 - p) => 0.0f32..6.0,
                        p => Just(f32::INFINITY),
                    ],
                    h * w,
                ),
                (0..h, 0..w),
            )
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(400))]
        /// Consistent on every step of the grid (so admissible, with 0 at the goal), checked
        /// against the exact cost to the goal as well; `+inf` exactly where the goal is out
        /// of reach is allowed but never at a cell that reaches it.
        #[test]
        fn is_consistent_and_below_the_exact_cost_to_the_goal((b, h, w, halves, goal) in map()) {
            let hv = bound(b, &halves, h, w, goal);
            let exact = cost_to_goal(&halves, h, w, goal);
            prop_assert_eq!(hv[goal.0 * w + goal.1], 0.0);
            let tol = |x: f64| 1e-6 * (1.0 + x.abs());
            for r in 0..h {
                for c in 0..w {
                    let p = r * w + c;
                    if !halves[p].is_finite() {
                        continue;
                    }
                    let hp = f64::from(hv[p]);
                    if exact[p].is_finite() {
                        prop_assert!(hp.is_finite() && hp <= exact[p] + tol(exact[p]),
                            "cell {:?}: bound {} above exact {}", (r, c), hp, exact[p]);
                    }
                    for (dr, dc) in [(0i64, 1i64), (1, 0), (1, 1), (1, -1)] {
                        let (nr, nc) = (r as i64 + dr, c as i64 + dc);
                        if nr < 0 || nc < 0 || nr as usize >= h || nc as usize >= w {
                            continue;
                        }
                        let q = nr as usize * w + nc as usize;
                        if !(halves[q].is_finite() && hp.is_finite() && hv[q].is_finite()) {
                            continue;
                        }
                        let len = if dr != 0 && dc != 0 { DIAGONAL } else { 1.0 };
                        let step = len * (1.0 + f64::from(halves[p]) + f64::from(halves[q]));
                        let diff = (hp - f64::from(hv[q])).abs();
                        prop_assert!(diff <= step + tol(step + hp),
                            "step {:?}->{:?}: bound changes by {} > step cost {}",
                            (r, c), (nr, nc), diff, step);
                    }
                }
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]
        /// Marking the changed cells and updating gives the bound a fresh build gives.
        #[test]
        fn marked_updates_match_a_fresh_build(
            (b, h, w, mut halves, goal) in map(),
            edits in prop::collection::vec((0usize..400, 0.0f32..6.0, any::<bool>()), 0..20),
        ) {
            let mut kept = CoarseBound::default();
            kept.reset(b, h, w);
            kept.update(&halves, w, goal);
            for (at, v, wall) in edits {
                let p = at % (h * w);
                halves[p] = if wall { f32::INFINITY } else { v };
                kept.mark(p / w, p % w);
            }
            let extremes = kept.update(&halves, w, goal);
            let mut fresh = CoarseBound::default();
            fresh.reset(b, h, w);
            prop_assert_eq!(fresh.update(&halves, w, goal), extremes);
            prop_assert_eq!(&fresh.least, &kept.least);
            prop_assert_eq!(&fresh.most, &kept.most);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            prop_assert_eq!(bits(&fresh.phi), bits(&kept.phi));
        }
    }

    /// Each square's extremes by brute force over its cells, and the lattice
    /// distances by a Dijkstra that selects the least open distance by scanning: the
    /// definitions of the module doc, without the padding, the two-pass extremes or Dial's
    /// buckets.
    fn reference(
        shift: u32,
        halves: &[f32],
        h: usize,
        w: usize,
        goal: (usize, usize),
    ) -> (Vec<f32>, Vec<f32>, Vec<f64>) {
        let b = 1usize << shift;
        let (sr, sc) = ((h - 1) / b + 1, (w - 1) / b + 1);
        let (mut least, mut most) = (vec![f32::INFINITY; sr * sc], vec![0.0f32; sr * sc]);
        for i in 0..sr {
            for j in 0..sc {
                for r in i * b..((i + 1) * b).min(h) {
                    for c in j * b..((j + 1) * b).min(w) {
                        let x = halves[r * w + c];
                        least[i * sc + j] = least[i * sc + j].min(x);
                        if x.is_finite() {
                            most[i * sc + j] = most[i * sc + j].max(x);
                        }
                    }
                }
            }
        }
        let factor = |i: isize, j: isize| {
            if i < 0 || j < 0 || i as usize >= sr || j as usize >= sc {
                f64::INFINITY
            } else {
                1.0 + 2.0 * f64::from(least[i as usize * sc + j as usize])
            }
        };
        let (pr, pc) = (sr + 1, sc + 1);
        let straight = b as f64;
        let diagonal = straight * DIAGONAL;
        let mut phi = vec![f64::INFINITY; pr * pc];
        let mut done = vec![false; pr * pc];
        let (gi, gj) = (goal.0 / b, goal.1 / b);
        for (i, j) in [(gi, gj), (gi, gj + 1), (gi + 1, gj), (gi + 1, gj + 1)] {
            phi[i * pc + j] = 0.0;
        }
        while let Some(p) = (0..pr * pc)
            .filter(|&p| !done[p] && phi[p].is_finite())
            .min_by(|&a, &b| phi[a].total_cmp(&phi[b]))
        {
            done[p] = true;
            let (i, j) = ((p / pc) as isize, (p % pc) as isize);
            // (d_row, d_col, the squares beside or under the edge, its length)
            let edges = [
                (0, 1, [(i - 1, j), (i, j)], straight),
                (0, -1, [(i - 1, j - 1), (i, j - 1)], straight),
                (1, 0, [(i, j - 1), (i, j)], straight),
                (-1, 0, [(i - 1, j - 1), (i - 1, j)], straight),
                (1, 1, [(i, j); 2], diagonal),
                (1, -1, [(i, j - 1); 2], diagonal),
                (-1, 1, [(i - 1, j); 2], diagonal),
                (-1, -1, [(i - 1, j - 1); 2], diagonal),
            ];
            for (di, dj, [a, s], len) in edges {
                let (qi, qj) = (i + di, j + dj);
                if qi < 0 || qj < 0 || qi as usize >= pr || qj as usize >= pc {
                    continue;
                }
                let q = qi as usize * pc + qj as usize;
                let nd = phi[p] + len * factor(a.0, a.1).min(factor(s.0, s.1));
                if nd < phi[q] {
                    phi[q] = nd;
                }
            }
        }
        (least, most, phi)
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(300))]
        /// A fresh build's square extremes (the two-pass `all_extremes`) and lattice distances
        /// (Dial's buckets) are the brute-force ones, bit for bit.
        #[test]
        fn fresh_build_matches_the_definitions((b, h, w, halves, goal) in map()) {
            let mut cb = CoarseBound::default();
            cb.reset(b, h, w);
            cb.update(&halves, w, goal);
            let (least, most, phi) = reference(b, &halves, h, w, goal);
            prop_assert_eq!(&cb.least, &least);
            prop_assert_eq!(&cb.most, &most);
            let pl = cb.phi_width();
            let pc = cb.sq_cols + 1;
            for (p, &want) in phi.iter().enumerate() {
                let got = cb.phi[(p / pc + 1) * pl + p % pc + 1];
                prop_assert_eq!(got.to_bits(), want.to_bits(), "point {:?}", (p / pc, p % pc));
            }
        }
    }

    #[test]
    fn sees_the_cost_that_the_octile_bound_misses() {
        // A uniform map of step factor 5 (half 2), with one free cell far from the path: the
        // octile distance times the least factor (1) would be 1/5 of the exact cost. On a
        // uniform map the 8-connected lattice is exact along straight and diagonal runs alike
        // (the 4-connected one with `1 / sqrt 2` edges gave 71 % along straight ones), but for
        // the goal's own square.
        let (h, w) = (64, 64);
        let mut halves = vec![2.0f32; h * w];
        halves[63] = 0.0;
        let goal = (60, 60);
        for shift in [BLOCK_SHIFT, 3] {
            let hv = bound(shift, &halves, h, w, goal);
            let exact = cost_to_goal(&halves, h, w, goal);
            // The bound is 0 on the whole of the goal's square, so it may miss the cost of
            // crossing one square diagonally, and no more.
            let slack = DIAGONAL * f64::from(1u32 << shift) * 5.0 + 1e-3;
            for (r, c) in [(4, 4), (60, 4), (4, 60), (33, 9)] {
                let (got, want) = (f64::from(hv[r * w + c]), exact[r * w + c]);
                assert!(
                    got >= want - slack,
                    "shift {shift}, {:?}: {got} vs {want}",
                    (r, c)
                );
            }
        }
    }
}
