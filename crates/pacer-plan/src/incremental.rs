//! [`IncrementalPlanner`]: D* Lite (Koenig and Likhachev, 2002), a goal-rooted search kept
//! between calls and repaired where the map changed.
//!
//! A receding-horizon robot replans towards one goal over one window at every step, and between
//! two steps only the cells it just looked at change. [`crate::Planner`] (A*) searches from the
//! robot again each time, over most of the window; this planner keeps, for every cell, its cost
//! to the goal (`g`) and one-step lookahead (`rhs`), and after an update re-expands only the
//! cells whose cost to the goal changed and that can matter to the robot's (priority below the
//! robot's own, as in the paper's optimised version, with its `km` key offset for the moving
//! start).
//!
//! Same graph and objective as [`crate::Planner`]: 8-connected, a step of length `d` between
//! cells with half factors `a`, `b` costs `d x (1 + a + b)` (symmetric, so the backward search
//! sees the forward graph), diagonals only between passable corners. The heuristic is the plain
//! octile distance, admissible and consistent whatever the map holds, so it never needs
//! rewriting when costs change.
//!
//! The returned plan has an optimal cost (equal to a fresh A*'s up to the rounding of the two
//! summation orders, about 1e-15 relative), but among paths of equal cost it may pick another
//! one than A* does: the path is read off the cost-to-goal field from the start, each step going
//! to the first neighbour (in the fixed move order) that minimises step cost plus cost to go.
//! Its reported cost is the forward sum along that path, so it equals [`crate::path_cost`].

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use pacer_core::{Cell, Costmap};

use crate::astar::{Plan, Region};
use crate::error::{Endpoint, PlanError};
use crate::objective::{half_factor, step_cost, PlannerConfig, DIAGONAL};

/// The 8 moves as (d_row, d_col), the same order as the A* planner's.
const MOVES: [(i32, i32); 8] = [
    (-1, 0),
    (1, 0),
    (0, -1),
    (0, 1),
    (-1, -1),
    (-1, 1),
    (1, -1),
    (1, 1),
];
const LEN: [f64; 8] = [1.0, 1.0, 1.0, 1.0, DIAGONAL, DIAGONAL, DIAGONAL, DIAGONAL];

/// Priority-queue entry; ordered so that `BinaryHeap` pops the smallest key first (ties by node
/// index, so the order is deterministic).
#[derive(Debug, Clone, Copy)]
struct Entry {
    k1: f64,
    k2: f64,
    node: u32,
}

impl PartialEq for Entry {
    fn eq(&self, o: &Self) -> bool {
        self.cmp(o) == Ordering::Equal
    }
}
impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Entry {
    fn cmp(&self, o: &Self) -> Ordering {
        o.k1.total_cmp(&self.k1)
            .then(o.k2.total_cmp(&self.k2))
            .then(o.node.cmp(&self.node))
    }
}

/// Lexicographic order of D* Lite keys.
fn key_less(a: (f64, f64), b: (f64, f64)) -> bool {
    a.0 < b.0 || (a.0 == b.0 && a.1 < b.1)
}

/// What the search state was built for.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Shape {
    height: usize,
    width: usize,
    goal: usize,
}

/// A D* Lite planner: plans like [`crate::Planner`], and replans towards the same goal on the
/// same region size by repairing its previous search (see the module docs).
///
/// ```
/// use pacer_core::Costmap;
/// use pacer_plan::{IncrementalPlanner, PlannerConfig};
///
/// let mut map = Costmap::filled(16, 16, 0.0);
/// let mut planner = IncrementalPlanner::new(PlannerConfig::default()).unwrap();
/// let first = planner.plan(&map, (0, 0), (15, 15)).unwrap();
/// map.set((8, 8), 1.0);
/// let second = planner.plan(&map, first.path[1], (15, 15)).unwrap();
/// assert_eq!(second.path.last(), Some(&(15, 15)));
/// ```
#[derive(Debug, Clone)]
pub struct IncrementalPlanner {
    cfg: PlannerConfig,
    shape: Option<Shape>,
    /// Padded width (one ring of impassable cells around the region).
    pw: usize,
    /// Half factor per padded cell, `+inf` where impassable.
    half: Vec<f32>,
    g: Vec<f64>,
    rhs: Vec<f64>,
    /// Key of each cell's live queue entry; `in_queue` says whether there is one.
    qkey: Vec<(f64, f64)>,
    in_queue: Vec<bool>,
    heap: BinaryHeap<Entry>,
    km: f64,
    /// Padded index of the start of the previous call.
    last: usize,
    /// Cells to re-evaluate after an update, and their marks.
    dirty: Vec<u32>,
    marked: Vec<bool>,
}

impl IncrementalPlanner {
    /// A planner for `cfg`; fails if the configuration is invalid.
    pub fn new(cfg: PlannerConfig) -> Result<Self, PlanError> {
        cfg.validate()?;
        Ok(IncrementalPlanner {
            cfg,
            shape: None,
            pw: 0,
            half: Vec::new(),
            g: Vec::new(),
            rhs: Vec::new(),
            qkey: Vec::new(),
            in_queue: Vec::new(),
            heap: BinaryHeap::new(),
            km: 0.0,
            last: 0,
            dirty: Vec::new(),
            marked: Vec::new(),
        })
    }

    /// The configuration this planner plans with.
    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// Forgets the kept search: the next call starts from scratch.
    pub fn reset(&mut self) {
        self.shape = None;
    }

    /// An optimal path from `start` to `goal` on the whole of `map`.
    pub fn plan(&mut self, map: &Costmap, start: Cell, goal: Cell) -> Result<Plan, PlanError> {
        self.plan_region(map, Region::whole(map), start, goal)
    }

    /// An optimal path from `start` to `goal` confined to `region` of `map` (cells in map
    /// coordinates), with the errors of [`crate::Planner::plan_region`]. A call with the same
    /// region size and goal as the previous one repairs the previous search.
    pub fn plan_region(
        &mut self,
        map: &Costmap,
        region: Region,
        start: Cell,
        goal: Cell,
    ) -> Result<Plan, PlanError> {
        crate::astar::check_request(map, region, start, goal)?;
        let (h, w) = (region.height, region.width);
        let pw = w + 2;
        let pidx = |c: Cell| (c.0 - region.row0 + 1) * pw + (c.1 - region.col0 + 1);
        let (s, gl) = (pidx(start), pidx(goal));
        let shape = Shape {
            height: h,
            width: w,
            goal: gl,
        };
        if self.shape != Some(shape) {
            self.init(map, region, shape, s);
        } else {
            self.update(map, region, s);
        }
        for (which, cell, i) in [(Endpoint::Start, start, s), (Endpoint::Goal, goal, gl)] {
            if self.half[i] == f32::INFINITY {
                return Err(PlanError::Impassable { which, cell });
            }
        }
        self.compute(s);
        if self.g[s] == f64::INFINITY && self.rhs[s] == f64::INFINITY {
            return Err(PlanError::Unreachable { start, goal });
        }
        let mut plan = self.extract(s, gl, (region.row0, region.col0));
        let sound = |p: &Plan, best: f64| {
            p.path.last() == Some(&goal) && (p.cost - best).abs() <= 1e-9 * best.max(1.0)
        };
        if !sound(&plan, self.rhs[s]) {
            // Not expected (the slack in `compute` is there to prevent it), but a wrong plan
            // would silently bias a benchmark: rebuild the search from scratch and read again.
            tracing::warn!("D* Lite field inconsistent at {start:?}; searching again from scratch");
            self.init(map, region, shape, s);
            self.compute(s);
            plan = self.extract(s, gl, (region.row0, region.col0));
            if !sound(&plan, self.rhs[s]) {
                return Err(PlanError::Unreachable { start, goal });
            }
        }
        plan.path.shrink_to_fit();
        Ok(plan)
    }

    fn h(&self, a: usize, b: usize) -> f64 {
        let pw = self.pw;
        let dr = (a / pw).abs_diff(b / pw) as f64;
        let dc = (a % pw).abs_diff(b % pw) as f64;
        dr.max(dc) + (DIAGONAL - 1.0) * dr.min(dc)
    }

    fn key(&self, u: usize, start: usize) -> (f64, f64) {
        let m = self.g[u].min(self.rhs[u]);
        (m + self.h(start, u) + self.km, m)
    }

    /// Costs of the 8 steps out of `u` (`+inf` where not allowed).
    #[inline]
    fn steps(&self, u: usize) -> [f64; 8] {
        let pw = self.pw as isize;
        let hu = self.half[u];
        let mut out = [f64::INFINITY; 8];
        if hu == f32::INFINITY {
            return out;
        }
        let at =
            |dr: i32, dc: i32| self.half[(u as isize + dr as isize * pw + dc as isize) as usize];
        for (d, &(dr, dc)) in MOVES.iter().enumerate() {
            let hv = at(dr, dc);
            if hv == f32::INFINITY {
                continue;
            }
            if d >= 4 && (at(dr, 0) == f32::INFINITY || at(0, dc) == f32::INFINITY) {
                continue;
            }
            out[d] = step_cost(LEN[d], hu, hv);
        }
        out
    }

    fn offset(&self, u: usize, d: usize) -> usize {
        let (dr, dc) = MOVES[d];
        (u as isize + dr as isize * self.pw as isize + dc as isize) as usize
    }

    /// `min over successors of step + g`, the one-step lookahead.
    fn lookahead(&self, u: usize) -> f64 {
        let c = self.steps(u);
        let mut best = f64::INFINITY;
        for (d, &cd) in c.iter().enumerate() {
            if cd < f64::INFINITY {
                best = best.min(cd + self.g[self.offset(u, d)]);
            }
        }
        best
    }

    fn update_vertex(&mut self, u: usize, start: usize) {
        if self.g[u] != self.rhs[u] {
            let k = self.key(u, start);
            if !self.in_queue[u] || self.qkey[u] != k {
                self.qkey[u] = k;
                self.in_queue[u] = true;
                self.heap.push(Entry {
                    k1: k.0,
                    k2: k.1,
                    node: u as u32,
                });
            }
        } else {
            self.in_queue[u] = false;
        }
    }

    /// Loads the region and starts a fresh search rooted at the goal.
    fn init(&mut self, map: &Costmap, region: Region, shape: Shape, start: usize) {
        let (h, w) = (region.height, region.width);
        let pw = w + 2;
        let n = (h + 2) * pw;
        self.pw = pw;
        self.half.clear();
        self.half.resize(n, f32::INFINITY);
        for r in 0..h {
            let i = (region.row0 + r) * map.width() + region.col0;
            let (costs, mask) = (&map.costs()[i..i + w], &map.mask()[i..i + w]);
            let row = &mut self.half[(r + 1) * pw + 1..(r + 1) * pw + 1 + w];
            for ((x, &c), &v) in row.iter_mut().zip(costs).zip(mask) {
                *x = half_factor(&self.cfg, v, c);
            }
        }
        for v in [&mut self.g, &mut self.rhs] {
            v.clear();
            v.resize(n, f64::INFINITY);
        }
        self.qkey.clear();
        self.qkey.resize(n, (0.0, 0.0));
        self.in_queue.clear();
        self.in_queue.resize(n, false);
        self.marked.clear();
        self.marked.resize(n, false);
        self.heap.clear();
        self.km = 0.0;
        self.last = start;
        self.shape = Some(shape);
        let goal = shape.goal;
        self.rhs[goal] = 0.0;
        self.update_vertex(goal, start);
    }

    /// Brings the half factors up to the map, and re-evaluates every cell whose steps changed.
    fn update(&mut self, map: &Costmap, region: Region, start: usize) {
        self.km += self.h(self.last, start);
        self.last = start;
        let (h, w) = (region.height, region.width);
        let pw = self.pw;
        self.dirty.clear();
        for r in 0..h {
            let i = (region.row0 + r) * map.width() + region.col0;
            let (costs, mask) = (&map.costs()[i..i + w], &map.mask()[i..i + w]);
            let base = (r + 1) * pw + 1;
            for (c, (&cost, &valid)) in costs.iter().zip(mask).enumerate() {
                let x = half_factor(&self.cfg, valid, cost);
                let p = base + c;
                if x.to_bits() != self.half[p].to_bits() {
                    self.half[p] = x;
                    // A cell's change alters its own steps and its neighbours' (including the
                    // diagonals it is a corner of, which join two of its neighbours).
                    for q in [p - pw - 1, p - pw, p - pw + 1, p - 1, p, p + 1, p + pw - 1]
                        .into_iter()
                        .chain([p + pw, p + pw + 1])
                    {
                        if !self.marked[q] {
                            self.marked[q] = true;
                            self.dirty.push(q as u32);
                        }
                    }
                }
            }
        }
        let goal = self.shape.map_or(usize::MAX, |s| s.goal);
        let dirty = std::mem::take(&mut self.dirty);
        for &q in &dirty {
            let q = q as usize;
            self.marked[q] = false;
            if q != goal {
                self.rhs[q] = self.lookahead(q);
            }
            self.update_vertex(q, start);
        }
        self.dirty = dirty;
    }

    /// D* Lite's ComputeShortestPath: expands until the start is consistent and no queued cell
    /// has a smaller key.
    fn compute(&mut self, start: usize) {
        let goal = self.shape.map_or(usize::MAX, |s| s.goal);
        loop {
            let top = loop {
                match self.heap.peek() {
                    None => break None,
                    Some(e) => {
                        let u = e.node as usize;
                        if !self.in_queue[u] || self.qkey[u] != (e.k1, e.k2) {
                            self.heap.pop();
                        } else {
                            break Some(*e);
                        }
                    }
                }
            };
            let Some(top) = top else { break };
            let ks = self.key(start, start);
            // The paper stops at the first key not below the start's. Keys are float sums (g,
            // the heuristic, km), so a cell whose exact key equals the start's can compare a
            // rounding above it and stay stale; the path read off the field could then step
            // onto it. Expanding up to a relative 1e-9 past the start's key (always safe: it
            // only makes more cells consistent) leaves every stale cell clearly worse.
            let slack = 1e-9 * ks.0.abs().max(1.0);
            if !(top.k1 < ks.0 + slack || self.rhs[start] != self.g[start]) {
                break;
            }
            self.heap.pop();
            let u = top.node as usize;
            let k_new = self.key(u, start);
            if key_less((top.k1, top.k2), k_new) {
                self.qkey[u] = k_new;
                self.heap.push(Entry {
                    k1: k_new.0,
                    k2: k_new.1,
                    node: top.node,
                });
                continue;
            }
            self.in_queue[u] = false;
            // Steps are symmetric: u's successors are its predecessors, at the same costs.
            let c = self.steps(u);
            if self.g[u] > self.rhs[u] {
                self.g[u] = self.rhs[u];
                let gu = self.g[u];
                for (d, &cd) in c.iter().enumerate() {
                    if cd < f64::INFINITY {
                        let p = self.offset(u, d);
                        if p != goal && cd + gu < self.rhs[p] {
                            self.rhs[p] = cd + gu;
                            self.update_vertex(p, start);
                        }
                    }
                }
            } else {
                let g_old = self.g[u];
                self.g[u] = f64::INFINITY;
                for (d, &cd) in c.iter().enumerate() {
                    if cd < f64::INFINITY {
                        let p = self.offset(u, d);
                        if p != goal && self.rhs[p] == cd + g_old {
                            self.rhs[p] = self.lookahead(p);
                        }
                        self.update_vertex(p, start);
                    }
                }
                if u != goal {
                    self.rhs[u] = self.lookahead(u);
                }
                self.update_vertex(u, start);
            }
        }
    }

    /// Follows the cost-to-goal field from the start: each step to the first neighbour that
    /// minimises step cost plus cost to go. The cost is summed forward, in path order, as A*
    /// and [`crate::path_cost`] do.
    fn extract(&self, start: usize, goal: usize, origin: Cell) -> Plan {
        let pw = self.pw;
        let cell = |p: usize| (p / pw - 1 + origin.0, p % pw - 1 + origin.1);
        let mut path = vec![cell(start)];
        let (mut cost, mut straight, mut diagonal) = (0.0, 0usize, 0usize);
        let mut u = start;
        // A path never needs more steps than there are cells; the bound only guards against a
        // field broken by a bug looping forever.
        let limit = self.half.len();
        while u != goal && path.len() <= limit {
            let c = self.steps(u);
            let mut best = (f64::INFINITY, usize::MAX);
            for (d, &cd) in c.iter().enumerate() {
                if cd < f64::INFINITY {
                    let v = cd + self.g[self.offset(u, d)];
                    if v < best.0 {
                        best = (v, d);
                    }
                }
            }
            if best.1 == usize::MAX {
                break;
            }
            let d = best.1;
            cost += c[d];
            if d < 4 {
                straight += 1;
            } else {
                diagonal += 1;
            }
            u = self.offset(u, d);
            path.push(cell(u));
        }
        Plan {
            cost,
            length_cells: straight as f64 + DIAGONAL * diagonal as f64,
            path,
        }
    }
}
