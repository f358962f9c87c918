//! The A* search: [`Planner`] (reusable buffers) and the one-shot [`plan`].
//!
//! Graph: the 8-connected grid of a [`Costmap`]. A straight step has length 1, a diagonal step
//! sqrt 2, and a step costs `length x (1 + lambda x mean cost of its two cells)` (see
//! [`crate::objective`]). A diagonal step is only allowed when both cells it passes between
//! (the two orthogonal neighbours it shares with its end cells) are passable: a robot moving
//! diagonally sweeps over those corners, so squeezing between two impassable cells, or clipping
//! the corner of one, would drive it over terrain the planner was told to avoid.
//!
//! Heuristic: the larger of two consistent lower bounds of the cost to the goal (their maximum
//! is consistent too): the octile distance x `(1 + 2 x min half factor)`, where the minimum
//! runs over the passable cells of the map (every step costs at least its length times that
//! factor), and the map-aware [`crate::coarse::CoarseBound`], a shortest path over the least
//! costs of 4 x 4 blocks ([`Planner::with_bound_block`] picks another size). The first is the
//! plain path length wherever some cell costs 0; the second sees the terrain cost a path
//! cannot avoid: on the benchmark's 1024 x 1024 value-noise map it is 94 % of the optimal cost
//! at the start (the octile bound: 19 %) and the search reaches a quarter of the cells, and in
//! the receding-horizon step (8 x 8 blocks) 98 %, with 2 % of the window reached. It is stored
//! as `f32`, whose rounding can overestimate by a relative 6e-8, so the returned cost is
//! optimal to within about 1e-7 relative: far below the `f32` precision of the costs themselves.
//!
//! Implementation choices, for speed on maps of a million cells replanned hundreds of times:
//! - the map is copied into a padded grid (one ring of impassable cells around it), so a node's
//!   8 neighbours are fixed index offsets and need no bounds checks;
//! - per-cell state is one 16-byte struct (g, half factor, heuristic), so relaxing an edge
//!   touches one cache line instead of several arrays; the heuristic is written one block of
//!   the coarse lattice at a time when the search first reaches a cell of it (`NaN` marks the
//!   rest), so a search that reaches a small part of the window never pays for the others and
//!   a node costs no coordinate arithmetic;
//! - the next node to pop is prefetched while the current one is relaxed: nodes are popped in
//!   key order, which jumps around the grid, and each popped node's load was the search's
//!   largest stall;
//! - parents are stored as a direction (0..8) in a byte array that is only written on
//!   improvement and only read along the final path, so it is never reset;
//! - the 8 neighbours are relaxed without branches into a bit mask of the moves that improve
//!   a neighbour (usually one or two bits), which is then walked: the comparisons are
//!   unpredictable, so eight branches would mostly be mispredictions;
//! - the open list (`crate::queue::BucketQueue`) holds `(f as u64 bits, u32 index)` with lazy
//!   deletion: an entry is stale when its key no longer equals `g + h` of its cell, which makes
//!   a separate closed set unnecessary (every push carries a strictly smaller g than the
//!   previous one for that cell, so only the newest entry can match); a bucket's stale entries
//!   are dropped in one pass when it becomes current, and ties are ordered by cell, so which
//!   of several equal-cost paths is returned depends on the map alone;
//! - no hashing at all: a generic planner like `pathfinding`'s pays for a hash map lookup per
//!   edge, which dominates on grids.
//!
//! A first call (or one with another region size) loads the grid in one sequential pass.
//! A receding-horizon caller replans over one window whose costs change only where the robot
//! just looked, so a later call with the same region size compares the new half factors with a
//! compact copy of the old ones and rewrites only the changed cells (and the coarse bound's
//! blocks around them), and resets only the nodes and heuristic blocks the last search reached
//! (lists kept while searching). The grid it leaves is exactly the one a full load makes, so
//! the plan is too ([`Planner::plan_region`] also plans on a window of a larger map without
//! copying it out).

use pacer_core::{Cell, Costmap};
use serde::{Deserialize, Serialize};

use crate::coarse::{CoarseBound, BLOCK_SHIFT, MAX_BLOCK_SHIFT};
use crate::error::{Endpoint, PlanError};
use crate::objective::{step_cost, HalfFactors, PlannerConfig, DIAGONAL};
use crate::queue::BucketQueue;

/// An optimal path and its cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Objective value of `path` (equal to [`crate::path_cost`] of it).
    pub cost: f64,
    /// Length of `path` in cells (straight steps count 1, diagonal steps sqrt 2).
    pub length_cells: f64,
    /// Cells from start to goal, both included; consecutive cells are 8-neighbours.
    pub path: Vec<Cell>,
}

/// What the last search of a [`Planner`] did: how much of the grid it reached and how tight
/// its heuristic was at the start (for benchmarks and profiling).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct SearchStats {
    /// Cells whose cost from the start the search set (pushed at least once).
    pub reached: usize,
    /// The heuristic at the start: divided by the plan's cost, how tight the bound was.
    pub start_bound: f64,
}

/// Per-cell search state, kept together so one edge relaxation reads one cache line.
#[derive(Debug, Clone, Copy)]
struct Node {
    /// Best known cost from the start; `+inf` when not reached.
    g: f64,
    /// `lambda x cost / 2`, `+inf` if impassable (including the padding ring).
    half: f32,
    /// Heuristic (lower bound of the cost to the goal); `NaN` until the search writes it.
    h: f32,
}

const UNREACHED: Node = Node {
    g: f64::INFINITY,
    half: f32::INFINITY,
    h: f32::NAN,
};

/// Parent marker of the start cell.
const NO_PARENT: u8 = u8::MAX;

/// The 8 moves as (d_row, d_col); indices 0..4 are straight, 4..8 diagonal.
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

/// An A* planner that keeps its buffers between calls.
///
/// Planning many times on maps of the same size reuses the buffers: after the first call the
/// only allocation is the returned path.
///
/// ```
/// use pacer_core::Costmap;
/// use pacer_plan::{Planner, PlannerConfig};
///
/// let map = Costmap::filled(8, 8, 0.0);
/// let mut planner = Planner::new(PlannerConfig::default()).unwrap();
/// let plan = planner.plan(&map, (0, 0), (7, 7)).unwrap();
/// assert_eq!(plan.path.len(), 8);
/// assert!((plan.cost - 7.0 * std::f64::consts::SQRT_2).abs() < 1e-9);
/// ```
#[derive(Debug, Clone)]
pub struct Planner {
    cfg: PlannerConfig,
    nodes: Vec<Node>,
    parents: Vec<u8>,
    queue: BucketQueue,
    /// Half factors of the loaded grid (region layout, no padding): a compact copy to find the
    /// cells that changed since the last call without reading the 16-byte nodes.
    halves: Vec<f32>,
    /// Padded indices of the nodes whose `g` the last search set: the only ones to reset.
    touched: Vec<u32>,
    /// Squares of the coarse lattice whose cells' heuristic the last search wrote (`NaN`
    /// elsewhere): the only ones to reset.
    filled: Vec<u32>,
    /// What the node grid was loaded for; `None` when it must be rebuilt.
    loaded: Option<Loaded>,
    /// The map-aware part of the heuristic.
    bound: CoarseBound,
    /// One row of half factors (scratch of `load`).
    row: Vec<f32>,
    /// The heuristic at the start of the last search.
    start_bound: f64,
    /// Log2 of the cells per step of the coarse bound's lattice.
    block_shift: u32,
}

/// The shape of a loaded node grid: a call with the same shape only rewrites changed cells.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Loaded {
    height: usize,
    width: usize,
    /// Where the region lay in the map: a change hint is only about the same cells.
    row0: usize,
    col0: usize,
}

/// The heuristic of one search: the larger of the octile distance times the cheapest step
/// factor and the coarse bound. It is written a square of the coarse lattice at a time, when
/// the search first reaches a cell of the square: most of a receding horizon's window is never
/// reached, so no pass over the grid writes it, and a cell's bound costs no division per node.
#[derive(Debug, Clone, Copy)]
struct Heuristic {
    /// Region size.
    height: usize,
    width: usize,
    /// Goal, region cells.
    goal: Cell,
    /// Octile coefficients ([`octile`]).
    straight: f32,
    diagonal: f32,
}

impl Heuristic {
    /// Padded row length.
    fn pw(&self) -> usize {
        self.width + 2
    }

    /// Writes the heuristic of every cell of the square that holds padded index `q` and
    /// returns the square's number ([`CoarseBound::square_cells`]).
    fn fill(&self, bound: &CoarseBound, nodes: &mut [Node], q: usize) -> u32 {
        let pw = self.pw();
        let s = bound.square_of(q / pw - 1, q % pw - 1);
        let (rows, cols) = bound.square_cells(s, self.height, self.width);
        let (goal, straight, diagonal) = (self.goal, self.straight, self.diagonal);
        bound.fill(s, rows, cols, |r, c, coarse| {
            let (dr, dc) = (r.abs_diff(goal.0) as f32, c.abs_diff(goal.1) as f32);
            nodes[(r + 1) * pw + c + 1].h = octile(straight, diagonal, dr, dc).max(coarse);
        });
        s
    }
}

/// A rectangle of a map's cells that a plan may use ([`Planner::plan_region`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Region {
    /// First row.
    pub row0: usize,
    /// First column.
    pub col0: usize,
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
}

impl Region {
    /// The whole of `map`.
    pub fn whole(map: &Costmap) -> Self {
        Region {
            row0: 0,
            col0: 0,
            height: map.height(),
            width: map.width(),
        }
    }

    /// Whether `cell` (map coordinates) lies in the region.
    pub fn contains(&self, cell: Cell) -> bool {
        cell.0 >= self.row0
            && cell.1 >= self.col0
            && cell.0 - self.row0 < self.height
            && cell.1 - self.col0 < self.width
    }
}

impl Planner {
    /// A planner for `cfg`; fails if the configuration is invalid (see
    /// [`PlannerConfig::validate`]).
    pub fn new(cfg: PlannerConfig) -> Result<Self, PlanError> {
        cfg.validate()?;
        Ok(Planner {
            cfg,
            nodes: Vec::new(),
            parents: Vec::new(),
            queue: BucketQueue::default(),
            halves: Vec::new(),
            touched: Vec::new(),
            filled: Vec::new(),
            loaded: None,
            bound: CoarseBound::default(),
            row: Vec::new(),
            start_bound: 0.0,
            block_shift: BLOCK_SHIFT,
        })
    }

    /// The same planner with `cells` cells per step of the coarse bound's lattice (a power of
    /// two from 2 to 64; the default is 4).
    ///
    /// Smaller blocks make the bound tighter where costs vary from cell to cell, so the search
    /// reaches fewer cells, but the lattice search grows with the number of blocks and is
    /// redone at every call. A caller that replans over a window that is mostly unknown (one
    /// prior cost, where 8-cell blocks lose nothing) is faster with 8; a plan on a fully known
    /// map is faster with 4. The plans' costs are the same either way (both bounds are
    /// consistent); among several optimal paths the one returned may differ.
    pub fn with_bound_block(mut self, cells: usize) -> Result<Self, PlanError> {
        let shift = cells.trailing_zeros();
        if !cells.is_power_of_two() || shift == 0 || shift > MAX_BLOCK_SHIFT {
            return Err(PlanError::InvalidConfig(format!(
                "bound block must be a power of two from 2 to {}, got {cells}",
                1usize << MAX_BLOCK_SHIFT
            )));
        }
        self.block_shift = shift;
        self.loaded = None;
        Ok(self)
    }

    /// The configuration this planner plans with.
    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// What the last search did (zeros before the first).
    pub fn stats(&self) -> SearchStats {
        SearchStats {
            reached: self.touched.len(),
            start_bound: self.start_bound,
        }
    }

    /// Finds a path from `start` to `goal` minimising the objective of the planner's
    /// configuration.
    ///
    /// Errors if an endpoint is outside the map or impassable, or if the goal is unreachable.
    /// `start == goal` gives a one-cell path of cost 0.
    pub fn plan(&mut self, map: &Costmap, start: Cell, goal: Cell) -> Result<Plan, PlanError> {
        self.plan_region(map, Region::whole(map), start, goal)
    }

    /// [`Planner::plan`] confined to `region` of `map`: the same plan as on a copy of that
    /// rectangle, without making the copy. `start`, `goal` and the returned path are in `map`'s
    /// cells.
    ///
    /// Replanning on a region of the same size (a receding-horizon loop) only rewrites the
    /// cells whose cost changed since the last call; the plan is the same as a fresh planner's,
    /// bit for bit.
    pub fn plan_region(
        &mut self,
        map: &Costmap,
        region: Region,
        start: Cell,
        goal: Cell,
    ) -> Result<Plan, PlanError> {
        self.plan_changed(map, region, start, goal, Changes::Anywhere)
    }

    /// [`Planner::plan_region`] for a caller that knows where the map changed since its last
    /// call on this planner: only the cells of `changed` (map cells; `None` when nothing
    /// changed) are compared with the grid that call loaded, instead of the whole region.
    ///
    /// The plan is `plan_region`'s, bit for bit, provided that no cell of `region` outside
    /// `changed` changed since the last call. A receding-horizon loop that writes one view
    /// into its map per step knows the rectangle it wrote; comparing a 900 x 900 window cell by
    /// cell was a third of its planning time. A first call, or one whose region differs in
    /// size or position from the last one, loads the region as `plan_region` does.
    pub fn replan_region(
        &mut self,
        map: &Costmap,
        region: Region,
        start: Cell,
        goal: Cell,
        changed: Option<Region>,
    ) -> Result<Plan, PlanError> {
        self.plan_changed(map, region, start, goal, Changes::Within(changed))
    }

    fn plan_changed(
        &mut self,
        map: &Costmap,
        region: Region,
        start: Cell,
        goal: Cell,
        changes: Changes,
    ) -> Result<Plan, PlanError> {
        check_request(map, region, start, goal)?;
        let w = region.width;
        let local = |c: Cell| (c.0 - region.row0, c.1 - region.col0);
        let (lstart, lgoal) = (local(start), local(goal));
        let pw = w + 2;
        let pidx = |(r, c): Cell| (r + 1) * pw + (c + 1);
        let (s, g) = (pidx(lstart), pidx(lgoal));
        let (heuristic, span) = self.load(map, region, lgoal, changes);
        for (which, cell, i) in [(Endpoint::Start, start, s), (Endpoint::Goal, goal, g)] {
            if self.nodes[i].half == f32::INFINITY {
                return Err(PlanError::Impassable { which, cell });
            }
        }
        if !self.search(&heuristic, s, g, span) {
            return Err(PlanError::Unreachable { start, goal });
        }
        let mut plan = self.reconstruct(pw, lstart, lgoal);
        for c in &mut plan.path {
            *c = (c.0 + region.row0, c.1 + region.col0);
        }
        Ok(plan)
    }

    /// Brings the padded node grid up to `region` of `map` with every `g` unreached, and the
    /// heuristic up to `goal` (region cells). Returns the heuristic and the largest amount by
    /// which a step can raise `f` (the open list's span).
    ///
    /// When the grid already holds a region of this size, only the cells whose half factor
    /// changed are rewritten (and the coarse bound's squares around them recomputed), and only
    /// the nodes the last search reached are reset. The result is the same grid a full load
    /// makes: a receding-horizon caller changes a few thousand cells of a window of most of a
    /// million between calls, and the full load was a third of its planning time.
    fn load(
        &mut self,
        map: &Costmap,
        region: Region,
        goal: Cell,
        changes: Changes,
    ) -> (Heuristic, f64) {
        let (h, w) = (region.height, region.width);
        let pw = w + 2;
        let mw = map.width();
        let reuse = matches!(self.loaded, Some(old)
            if old.height == h && old.width == w && self.nodes.len() == (h + 2) * pw);
        if reuse {
            for &i in &self.touched {
                self.nodes[i as usize].g = f64::INFINITY;
            }
            for &s in &self.filled {
                let (rows, cols) = self.bound.square_cells(s, h, w);
                for r in rows {
                    let base = (r + 1) * pw + 1;
                    for node in &mut self.nodes[base + cols.start..base + cols.end] {
                        node.h = f32::NAN;
                    }
                }
            }
        } else {
            // Written below in one sequential pass (padding rows and columns included), not
            // filled first and overwritten: on a million cells the second pass over 16 MB shows.
            self.nodes.clear();
            self.nodes.reserve((h + 2) * pw);
            self.nodes.extend(std::iter::repeat_n(UNREACHED, pw));
            self.parents.resize((h + 2) * pw, NO_PARENT);
            self.halves.resize(h * w, 0.0);
            self.bound.reset(self.block_shift, h, w);
        }
        self.touched.clear();
        self.filled.clear();
        let halves_of = HalfFactors::new(&self.cfg);
        let mut row = std::mem::take(&mut self.row);
        row.resize(w, 0.0);
        // The region-local rows and columns that may differ from the loaded grid.
        let (rows, cols) = match (changes, self.loaded) {
            (Changes::Within(hint), Some(old))
                if reuse && (old.row0, old.col0) == (region.row0, region.col0) =>
            {
                local_part(hint, region)
            }
            _ => (0..h, 0..w),
        };
        for r in rows {
            let i = (region.row0 + r) * mw + region.col0;
            let (costs, mask) = (&map.costs()[i..i + w], &map.mask()[i..i + w]);
            let part = cols.clone();
            for ((x, &cost), &valid) in row[part.clone()]
                .iter_mut()
                .zip(&costs[part.clone()])
                .zip(&mask[part.clone()])
            {
                *x = halves_of.of(valid, cost);
            }
            let halves = &mut self.halves[r * w..(r + 1) * w];
            let base = (r + 1) * pw + 1;
            if reuse {
                // Most chunks are unchanged: an or of xors over a chunk vectorises, and only a
                // chunk where it is non-zero is walked cell by cell.
                const CHUNK: usize = 32;
                let (olds, news) = (&mut halves[part.clone()], &row[part.clone()]);
                for (k, (olds, news)) in olds.chunks_mut(CHUNK).zip(news.chunks(CHUNK)).enumerate()
                {
                    let differs = olds
                        .iter()
                        .zip(news)
                        .fold(0u32, |acc, (a, b)| acc | (a.to_bits() ^ b.to_bits()));
                    if differs == 0 {
                        continue;
                    }
                    for (i, (old, &new)) in olds.iter_mut().zip(news).enumerate() {
                        if old.to_bits() != new.to_bits() {
                            let c = part.start + k * CHUNK + i;
                            *old = new;
                            self.nodes[base + c].half = new;
                            self.bound.mark(r, c);
                        }
                    }
                }
            } else {
                // Every square is marked already.
                halves.copy_from_slice(&row);
                self.nodes.push(UNREACHED);
                self.nodes
                    .extend(row.iter().map(|&half| Node { half, ..UNREACHED }));
                self.nodes.push(UNREACHED);
            }
        }
        if !reuse {
            self.nodes.extend(std::iter::repeat_n(UNREACHED, pw));
        }
        self.row = row;
        let (min_half, max_half) = self.bound.update(&self.halves, w, goal);
        self.loaded = Some(Loaded {
            height: h,
            width: w,
            row0: region.row0,
            col0: region.col0,
        });
        // Every step costs at least its length x (1 + 2 min_half), so octile distance times
        // that is admissible and consistent; the coarse bound is too, and so is their maximum.
        let h_scale = 1.0 + 2.0 * f64::from(if min_half.is_finite() { min_half } else { 0.0 });
        let heuristic = Heuristic {
            height: h,
            width: w,
            goal,
            straight: h_scale as f32,
            diagonal: (h_scale * (DIAGONAL - 1.0)) as f32,
        };
        // A consistent heuristic drops along a step by at most the step's cost, so f rises by
        // at most twice the largest step cost; the small relative slack covers f32 rounding.
        let span = 2.0 * DIAGONAL * (1.0 + 2.0 * f64::from(max_half)) * (1.0 + 1e-5) + 1e-3;
        (heuristic, span)
    }

    /// Runs A* on the loaded grid between padded indices; `true` if the goal was reached.
    fn search(&mut self, heuristic: &Heuristic, start: usize, goal: usize, span: f64) -> bool {
        let pw = heuristic.pw();
        let bound = &self.bound;
        let filled = &mut self.filled;
        let nodes = &mut self.nodes[..];
        let parents = &mut self.parents[..];
        let queue = &mut self.queue;
        let touched = &mut self.touched;
        // Neighbour offsets as wrapping usize additions, in MOVES order.
        let offsets: [usize; 8] =
            MOVES.map(|(dr, dc)| (dr as isize * pw as isize + dc as isize) as usize);
        const LEN: [f64; 8] = [1.0, 1.0, 1.0, 1.0, DIAGONAL, DIAGONAL, DIAGONAL, DIAGONAL];

        filled.push(heuristic.fill(bound, nodes, start));
        let h0 = nodes[start].h;
        self.start_bound = f64::from(h0);
        // An infinite bound means that no lattice path, hence no grid path, joins them.
        if h0 == f32::INFINITY {
            return false;
        }
        nodes[start].g = 0.0;
        touched.push(start as u32);
        parents[start] = NO_PARENT;
        let f0 = f64::from(h0);
        queue.reset(f0, span);
        queue.push(f0, start as u32);

        let live = |nodes: &[Node], e: &crate::queue::Entry| {
            let n = &nodes[e.node as usize];
            (n.g + f64::from(n.h)).to_bits() == e.key
        };
        while let Some(entry) = queue.pop(|e| live(nodes, e)) {
            // The queue drops what was stale when the bucket came up, not what went stale since.
            if !live(nodes, &entry) {
                continue;
            }
            let p = entry.node as usize;
            let Node { g, half: hp, .. } = nodes[p];
            if p == goal {
                return true;
            }
            if let Some(next) = queue.peek() {
                prefetch_around(nodes, next.node as usize, pw);
            }
            // Popped nodes are passable, hence interior: the three rows around p exist. Three
            // bounds checks (one per row) instead of eight.
            let (above, here, below) = (
                &nodes[p - pw - 1..p - pw + 2],
                &nodes[p - 1..p + 2],
                &nodes[p + pw - 1..p + pw + 2],
            );
            let around: [&Node; 8] = [
                &above[1], &below[1], &here[0], &here[2], &above[0], &above[2], &below[0],
                &below[2],
            ];
            // Impassable neighbours have half = inf, so their step cost is inf and they never
            // improve; only the corner rule needs passability bits explicitly.
            let mut pass = 0u32;
            let mut better = 0u32;
            let mut ng = [0.0f64; 8];
            for d in 0..8 {
                let n = around[d];
                pass |= u32::from(n.half != f32::INFINITY) << d;
                ng[d] = g + step_cost(LEN[d], hp, n.half);
                better |= u32::from(ng[d] < n.g) << d;
            }
            // Diagonal d (4..8) needs its two straight neighbours: N/S is bit 0/1, W/E 2/3.
            let (n, s, west, east) = (pass & 1, (pass >> 1) & 1, (pass >> 2) & 1, (pass >> 3) & 1);
            let corners =
                ((n & west) << 4) | ((n & east) << 5) | ((s & west) << 6) | ((s & east) << 7);
            better &= 0x0f | corners;
            // Usually one or two bits: iterate them instead of branching on all eight.
            while better != 0 {
                let d = better.trailing_zeros() as usize;
                better &= better - 1;
                let q = p.wrapping_add(offsets[d]);
                if nodes[q].g == f64::INFINITY {
                    touched.push(q as u32);
                    if nodes[q].h.is_nan() {
                        // The first cell of its square that this search reaches.
                        filled.push(heuristic.fill(bound, nodes, q));
                    }
                }
                let node = &mut nodes[q];
                node.g = ng[d];
                parents[q] = d as u8;
                queue.push(ng[d] + f64::from(node.h), q as u32);
            }
        }
        false
    }

    /// Walks parent directions back from the goal.
    fn reconstruct(&self, pw: usize, start: Cell, goal: Cell) -> Plan {
        let mut path = vec![goal];
        let (mut straight, mut diagonal) = (0usize, 0usize);
        let mut cell = goal;
        let mut p = (goal.0 + 1) * pw + goal.1 + 1;
        while cell != start {
            let d = usize::from(self.parents[p]);
            let Some(&(dr, dc)) = MOVES.get(d) else {
                // Only the start has no parent, and we stop there.
                break;
            };
            if d < 4 {
                straight += 1;
            } else {
                diagonal += 1;
            }
            cell = (
                cell.0.wrapping_add_signed(-dr as isize),
                cell.1.wrapping_add_signed(-dc as isize),
            );
            p = (cell.0 + 1) * pw + cell.1 + 1;
            path.push(cell);
        }
        path.reverse();
        Plan {
            cost: self.nodes[(goal.0 + 1) * pw + goal.1 + 1].g,
            length_cells: straight as f64 + DIAGONAL * diagonal as f64,
            path,
        }
    }
}

/// Where the map may have changed since a planner's last call.
#[derive(Debug, Clone, Copy)]
enum Changes {
    /// Anywhere: compare every cell of the region.
    Anywhere,
    /// Only inside this rectangle of map cells (`None`: nowhere).
    Within(Option<Region>),
}

/// The region-local rows and columns of `region` that `hint` (map cells) covers; empty ranges
/// when it covers none.
fn local_part(
    hint: Option<Region>,
    region: Region,
) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
    let Some(hint) = hint else {
        return (0..0, 0..0);
    };
    let clip = |a0: usize, alen: usize, b0: usize, blen: usize| {
        let lo = a0.max(b0);
        let hi = a0.saturating_add(alen).min(b0 + blen);
        if lo < hi {
            lo - b0..hi - b0
        } else {
            0..0
        }
    };
    let rows = clip(hint.row0, hint.height, region.row0, region.height);
    let cols = clip(hint.col0, hint.width, region.col0, region.width);
    if rows.is_empty() || cols.is_empty() {
        (0..0, 0..0)
    } else {
        (rows, cols)
    }
}

/// Asks the cache for the three rows of nodes around padded index `p` (which the search
/// relaxes next): the search pops nodes in key order, which jumps around a grid of 16 MB per
/// million cells, and the load of each popped node's rows was its largest stall. A hint only:
/// it changes no result.
#[inline(always)]
fn prefetch_around(nodes: &[Node], p: usize, pw: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        for q in [p.wrapping_sub(pw), p, p + pw] {
            if let Some(node) = nodes.get(q) {
                // SAFETY: SSE is part of the x86-64 baseline, and a prefetch only hints the
                // cache: it reads nothing and cannot fault (the address is a live node anyway).
                unsafe { _mm_prefetch::<_MM_HINT_T0>(std::ptr::from_ref(node).cast::<i8>()) };
            }
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (nodes, p, pw);
}

/// The checks every planning request passes before any search: the region inside the map and
/// small enough for 32-bit padded indices, both endpoints inside it.
pub(crate) fn check_request(
    map: &Costmap,
    region: Region,
    start: Cell,
    goal: Cell,
) -> Result<(), PlanError> {
    let inside = region
        .row0
        .checked_add(region.height)
        .is_some_and(|r| r <= map.height())
        && region
            .col0
            .checked_add(region.width)
            .is_some_and(|c| c <= map.width());
    if region.height == 0 || region.width == 0 || !inside {
        return Err(PlanError::InvalidRegion {
            region,
            height: map.height(),
            width: map.width(),
        });
    }
    let (h, w) = (region.height, region.width);
    // Padded indices travel through the open list as u32.
    let padded = (h.checked_add(2), w.checked_add(2));
    let fits = match padded {
        (Some(ph), Some(pw)) => ph.checked_mul(pw).is_some_and(|n| n <= u32::MAX as usize),
        _ => false,
    };
    if !fits {
        return Err(PlanError::TooLarge {
            height: h,
            width: w,
        });
    }
    for (which, cell) in [(Endpoint::Start, start), (Endpoint::Goal, goal)] {
        if cell.0 >= map.height() || cell.1 >= map.width() {
            return Err(PlanError::OutOfMap {
                which,
                cell,
                height: map.height(),
                width: map.width(),
            });
        }
        if !region.contains(cell) {
            return Err(PlanError::OutOfRegion {
                which,
                cell,
                region,
            });
        }
    }
    Ok(())
}

/// Octile distance over `dr` x `dc` cells with coefficients `straight` (per cell of the larger
/// side) and `diagonal` (extra per cell of the smaller side, turned diagonal). One expression
/// for both load paths, so an updated heuristic is bit-for-bit a freshly loaded one.
#[inline(always)]
fn octile(straight: f32, diagonal: f32, dr: f32, dc: f32) -> f32 {
    straight * dr.max(dc) + diagonal * dr.min(dc)
}

/// Plans once with a fresh [`Planner`]; prefer a kept [`Planner`] when planning repeatedly.
pub fn plan(
    map: &Costmap,
    start: Cell,
    goal: Cell,
    cfg: &PlannerConfig,
) -> Result<Plan, PlanError> {
    Planner::new(*cfg)?.plan(map, start, goal)
}
