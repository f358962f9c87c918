//! [`CoarseBound`]: a map-aware A* heuristic from a shortest-path search on a coarse lattice.
//!
//! The octile distance times the map's cheapest step factor is admissible, but on a map whose
//! cheapest cell costs about 0 it is the plain path length, while the optimal path pays its
//! terrain cost too, often several times its length: A* then expands nearly every cell whose
//! plain distance is below the optimal cost, i.e. most of the map. This bound sees the costs.
//!
//! # Construction
//!
//! Lattice points lie every `block` cells (region-local `(i block, j block)`, also just beyond
//! the region's last row and column); the closed squares between four of them are the blocks
//! (a cell on a lattice line belongs to both squares it borders). `F_S = 1 + 2 x` the least
//! half factor of a passable cell in square `S` is the least cost per unit of length of any
//! step inside it (a step costs `len x (1 + half_a + half_b)`), and every step of the grid lies
//! inside one closed square.
//!
//! `phi` is the shortest-path distance on the 4-connected lattice from the goal's square's four
//! corners, where the lattice edge between two points costs `block x F / sqrt 2` with `F` the
//! smaller factor of the (one or two) squares beside it. The bound `H` at a cell interpolates
//! `phi` linearly on the two triangles of its square (split along the main diagonal).
//!
//! # Why it is consistent (and so admissible and usable with the bucket queue)
//!
//! On a triangle, `H` is linear with gradient `(gx, gy)`, and `gx`, `gy` are differences of
//! `phi` along the triangle's two axis-aligned legs divided by `block`. A shortest-path distance
//! changes along an edge by at most the edge's cost, so `|gx|, |gy| <= F_S / sqrt 2`. A straight
//! step then changes `H` by at most `F_S / sqrt 2 <= F_S`, a diagonal one by at most
//! `|gx| + |gy| <= sqrt 2 F_S`: never more than the step's cost (`H` is continuous, so a step
//! crossing the diagonal splits into two pieces with the same bounds). `H` is 0 on the goal's
//! square, so `H(goal) = 0`, and a consistent heuristic that is 0 at the goal is admissible.
//! The `1 / sqrt 2` is the price of the diagonal steps; along the lattice's diagonal the 4-way
//! distance is twice the leg, so a diagonal run still gets its full `sqrt 2 F` per cell.
//!
//! A cell whose `phi` corners are unreachable on the lattice cannot reach the goal on the grid
//! (every grid path maps onto lattice edges of finite cost), so `H` is `+inf` there.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use crate::objective::DIAGONAL;

/// Log2 of the cells per lattice step (8). Small enough that a block's least cost is close to
/// its typical one on terrain-like maps; large enough that the lattice search stays a small part
/// of a plan (at 4 cells it cost more in the eval step than the tighter bound saved).
pub(crate) const BLOCK_SHIFT: u32 = 3;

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
    /// Whether each square must be recomputed, and the list of those that must.
    dirty: Vec<bool>,
    dirty_list: Vec<u32>,
    /// Distances at the `(sq_rows + 1) x (sq_cols + 1)` lattice points, row-major.
    phi: Vec<f64>,
    heap: BinaryHeap<Reverse<(u64, u32)>>,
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

    /// Marks the (one to four) closed squares that hold region cell `(r, c)`.
    #[inline]
    pub fn mark(&mut self, r: usize, c: usize) {
        let (i, j) = (r >> self.shift, c >> self.shift);
        let mask = (1 << self.shift) - 1;
        // A cell on a lattice line also lies in the square above (left of) it.
        let rows = [Some(i), (r & mask == 0 && i > 0).then(|| i - 1)];
        let cols = [Some(j), (c & mask == 0 && j > 0).then(|| j - 1)];
        for y in rows.into_iter().flatten() {
            for x in cols.into_iter().flatten() {
                let s = y * self.sq_cols + x;
                if !std::mem::replace(&mut self.dirty[s], true) {
                    self.dirty_list.push(s as u32);
                }
            }
        }
    }

    /// Recomputes the marked squares from `halves` (the region's half factors, row-major,
    /// `+inf` where impassable) and the lattice distances towards `goal` (region cells).
    /// Returns the least and largest finite half factor of the region (`+inf`, `0` if none).
    pub fn update(&mut self, halves: &[f32], width: usize, goal: (usize, usize)) -> (f32, f32) {
        let b = 1usize << self.shift;
        let height = halves.len() / width;
        for &s in &self.dirty_list {
            let s = s as usize;
            let (i, j) = (s / self.sq_cols, s % self.sq_cols);
            let (r1, c1) = (((i + 1) * b + 1).min(height), ((j + 1) * b + 1).min(width));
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

    /// `F = 1 + 2 x` least half factor of square `(i, j)`; `+inf` outside the squares.
    fn factor(&self, i: Option<usize>, j: Option<usize>) -> f64 {
        match (i, j) {
            (Some(i), Some(j)) if i < self.sq_rows && j < self.sq_cols => {
                1.0 + 2.0 * f64::from(self.least[i * self.sq_cols + j])
            }
            _ => f64::INFINITY,
        }
    }

    /// Multi-source Dijkstra on the lattice from the goal square's corners.
    fn search(&mut self, goal: (usize, usize)) {
        let (sr, lc) = (self.sq_rows, self.sq_cols + 1);
        let mut phi = std::mem::take(&mut self.phi);
        let mut heap = std::mem::take(&mut self.heap);
        phi.clear();
        phi.resize((sr + 1) * lc, f64::INFINITY);
        heap.clear();
        let (gi, gj) = (goal.0 >> self.shift, goal.1 >> self.shift);
        for (i, j) in [(gi, gj), (gi, gj + 1), (gi + 1, gj), (gi + 1, gj + 1)] {
            phi[i * lc + j] = 0.0;
            heap.push(Reverse((0, (i * lc + j) as u32)));
        }
        let scale = (1usize << self.shift) as f64 / DIAGONAL;
        while let Some(Reverse((key, p))) = heap.pop() {
            let p = p as usize;
            if key != phi[p].to_bits() {
                continue;
            }
            let d = f64::from_bits(key);
            let (i, j) = (p / lc, p % lc);
            let (up, left) = (i.checked_sub(1), j.checked_sub(1));
            // A horizontal edge (i, j)-(i, j+1) borders squares (i-1, j) and (i, j); a vertical
            // one (i, j)-(i+1, j) borders (i, j-1) and (i, j).
            let side = |a: (Option<usize>, Option<usize>), b: (Option<usize>, Option<usize>)| {
                self.factor(a.0, a.1).min(self.factor(b.0, b.1))
            };
            let next = [
                (j + 1 < lc).then(|| (p + 1, side((up, Some(j)), (Some(i), Some(j))))),
                left.map(|l| (p - 1, side((up, Some(l)), (Some(i), Some(l))))),
                (i < sr).then(|| (p + lc, side((Some(i), left), (Some(i), Some(j))))),
                up.map(|u| (p - lc, side((Some(u), left), (Some(u), Some(j))))),
            ];
            for (q, f) in next.into_iter().flatten() {
                let nd = d + scale * f;
                if nd < phi[q] {
                    phi[q] = nd;
                    heap.push(Reverse((nd.to_bits(), q as u32)));
                }
            }
        }
        self.phi = phi;
        self.heap = heap;
    }

    /// The number of the square that region cell `(r, c)` is assigned to (for writing the
    /// bound a square at a time: each cell is assigned to one, the one below and right of it
    /// when it lies on a lattice line).
    #[inline]
    pub fn square_of(&self, r: usize, c: usize) -> u32 {
        ((r >> self.shift) * self.sq_cols + (c >> self.shift)) as u32
    }

    /// The region cells assigned to square `s` ([`CoarseBound::square_of`]): rows and columns.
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
        let lc = self.sq_cols + 1;
        let p = i * lc + j;
        let (p00, p01, p10, p11) = (
            self.phi[p],
            self.phi[p + 1],
            self.phi[p + lc],
            self.phi[p + lc + 1],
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
        let inv = 1.0 / (1usize << self.shift) as f64;
        let (r0, c0) = (i << self.shift, j << self.shift);
        for r in rows {
            let u = (r - r0) as f64 * inv;
            for c in cols.clone() {
                let v = (c - c0) as f64 * inv;
                // Upper triangle (v >= u): corners 00, 01, 11; lower: 00, 10, 11.
                let h = if v >= u {
                    p00 + (p01 - p00) * v + (p11 - p01) * u
                } else {
                    p00 + (p10 - p00) * u + (p11 - p10) * v
                };
                write(r, c, h as f32);
            }
        }
    }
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

    #[test]
    fn sees_the_cost_that_the_octile_bound_misses() {
        // A uniform map of step factor 5 (half 2), with one free cell far from the path: the
        // octile distance times the least factor (1) would be 1/5 of the exact cost.
        let (h, w) = (64, 64);
        let mut halves = vec![2.0f32; h * w];
        halves[63] = 0.0;
        let goal = (60, 60);
        let hv = bound(BLOCK_SHIFT, &halves, h, w, goal);
        let exact = cost_to_goal(&halves, h, w, goal);
        let at = |r: usize, c: usize| (f64::from(hv[r * w + c]), exact[r * w + c]);
        let (diag, diag_exact) = at(4, 4);
        assert!(diag > 0.8 * diag_exact, "diagonal: {diag} vs {diag_exact}");
        let (straight, straight_exact) = at(60, 4);
        assert!(
            straight > 0.6 * straight_exact,
            "straight: {straight} vs {straight_exact}"
        );
    }
}
