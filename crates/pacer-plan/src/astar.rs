//! The A* search: [`Planner`] (reusable buffers) and the one-shot [`plan`].
//!
//! Graph: the 8-connected grid of a [`Costmap`]. A straight step has length 1, a diagonal step
//! sqrt 2, and a step costs `length x (1 + lambda x mean cost of its two cells)` (see
//! [`crate::objective`]). A diagonal step is only allowed when both cells it passes between
//! (the two orthogonal neighbours it shares with its end cells) are passable: a robot moving
//! diagonally sweeps over those corners, so squeezing between two impassable cells, or clipping
//! the corner of one, would drive it over terrain the planner was told to avoid.
//!
//! Heuristic: octile distance x `(1 + 2 x min half factor)`, where the minimum runs over the
//! passable cells of the map. Every step costs at least its length times that factor, so the
//! heuristic is admissible and consistent; on a map whose costs are all above 0 it is tighter
//! than the plain octile distance and prunes more. It is stored as `f32`, whose rounding can
//! overestimate by a relative 6e-8, so the returned cost is optimal to within about 1e-7
//! relative: far below the `f32` precision of the costs themselves.
//!
//! Implementation choices, for speed on maps of a million cells replanned hundreds of times:
//! - the map is copied into a padded grid (one ring of impassable cells around it), so a node's
//!   8 neighbours are fixed index offsets and need no bounds checks;
//! - per-cell state is one 16-byte struct (g, half factor, heuristic), so relaxing an edge
//!   touches one cache line instead of several arrays; the heuristic is computed for every cell
//!   in the sequential loading pass rather than per push from coordinates;
//! - parents are stored as a direction (0..8) in a byte array that is only written on
//!   improvement and only read along the final path, so it is never reset;
//! - the 8 neighbours are relaxed without branches into a bit mask of the moves that improve
//!   a neighbour (usually one or two bits), which is then walked: the comparisons are
//!   unpredictable, so eight branches would mostly be mispredictions;
//! - the open list (`crate::queue::BucketQueue`) holds `(f as u64 bits, u32 index)` with lazy
//!   deletion: an entry is stale when its key no longer equals `g + h` of its cell, which makes
//!   a separate closed set unnecessary (every push carries a strictly smaller g than the
//!   previous one for that cell, so only the newest entry can match);
//! - no hashing at all: a generic planner like `pathfinding`'s pays for a hash map lookup per
//!   edge, which dominates on grids.
//!
//! The buffers are reset by the same sequential pass that copies the map's costs in. The costs
//! must be re-read on every call anyway (a receding-horizon caller changes the map between
//! calls), so generation stamps would save nothing.

use pacer_core::{Cell, Costmap};
use serde::{Deserialize, Serialize};

use crate::error::{Endpoint, PlanError};
use crate::objective::{half_factor, step_cost, PlannerConfig, DIAGONAL};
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

/// Per-cell search state, kept together so one edge relaxation reads one cache line.
#[derive(Debug, Clone, Copy)]
struct Node {
    /// Best known cost from the start; `+inf` when not reached.
    g: f64,
    /// `lambda x cost / 2`, `+inf` if impassable (including the padding ring).
    half: f32,
    /// Heuristic (lower bound of the cost to the goal).
    h: f32,
}

const UNREACHED: Node = Node {
    g: f64::INFINITY,
    half: f32::INFINITY,
    h: 0.0,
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
        })
    }

    /// The configuration this planner plans with.
    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// Finds a path from `start` to `goal` minimising the objective of the planner's
    /// configuration.
    ///
    /// Errors if an endpoint is outside the map or impassable, or if the goal is unreachable.
    /// `start == goal` gives a one-cell path of cost 0.
    pub fn plan(&mut self, map: &Costmap, start: Cell, goal: Cell) -> Result<Plan, PlanError> {
        let (h, w) = (map.height(), map.width());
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
            if cell.0 >= h || cell.1 >= w {
                return Err(PlanError::OutOfMap {
                    which,
                    cell,
                    height: h,
                    width: w,
                });
            }
        }
        let pw = w + 2;
        let pidx = |(r, c): Cell| (r + 1) * pw + (c + 1);
        let (s, g) = (pidx(start), pidx(goal));
        let span = self.load(map, goal);
        for (which, cell, i) in [(Endpoint::Start, start, s), (Endpoint::Goal, goal, g)] {
            if self.nodes[i].half == f32::INFINITY {
                return Err(PlanError::Impassable { which, cell });
            }
        }
        if !self.search(pw, s, g, span) {
            return Err(PlanError::Unreachable { start, goal });
        }
        Ok(self.reconstruct(pw, start, goal))
    }

    /// Copies the map into the padded node grid, resets the search state and fills in the
    /// heuristic towards `goal`. Returns the largest amount by which a step can raise `f`
    /// (the open list's span).
    fn load(&mut self, map: &Costmap, goal: Cell) -> f64 {
        let (h, w) = (map.height(), map.width());
        let pw = w + 2;
        let cfg = self.cfg;
        // The heuristic scale and the open list's span need the extreme half factors before
        // any node is written. half_factor is monotone in the cost (lambda >= 0), so they follow
        // from the extreme valid costs, found with a vectorisable reduction.
        let (min_cost, max_cost, any_invalid) = valid_cost_range(map.costs(), map.mask());
        let valid = (min_cost <= max_cost).then(|| {
            (
                half_factor(&cfg, true, min_cost),
                half_factor(&cfg, true, max_cost),
            )
        });
        let unknown = any_invalid
            .then(|| half_factor(&cfg, false, 0.0))
            .filter(|x| x.is_finite());
        let candidates = [valid.map(|v| v.0), valid.map(|v| v.1), unknown];
        let min_half = candidates
            .iter()
            .flatten()
            .fold(f32::INFINITY, |a, &b| a.min(b));
        let max_half = candidates.iter().flatten().fold(0.0f32, |a, &b| a.max(b));
        // Every step costs at least its length x (1 + 2 min_half), so octile distance times
        // that is admissible and consistent.
        let h_scale = 1.0 + 2.0 * f64::from(if min_half.is_finite() { min_half } else { 0.0 });
        let (straight, diagonal) = (h_scale as f32, (h_scale * (DIAGONAL - 1.0)) as f32);

        // One sequential pass writes every node exactly once (no fill-then-overwrite).
        self.nodes.clear();
        self.nodes.reserve((h + 2) * pw);
        self.nodes.extend(std::iter::repeat_n(UNREACHED, pw));
        for (r, (costs, mask)) in map
            .costs()
            .chunks_exact(w)
            .zip(map.mask().chunks_exact(w))
            .enumerate()
        {
            let dr = r.abs_diff(goal.0) as f32;
            self.nodes.push(UNREACHED);
            self.nodes.extend(
                costs
                    .iter()
                    .zip(mask)
                    .enumerate()
                    .map(|(c, (&cost, &valid))| {
                        let dc = c.abs_diff(goal.1) as f32;
                        Node {
                            g: f64::INFINITY,
                            half: half_factor(&cfg, valid, cost),
                            // Octile distance: hi straight steps, lo of them turned diagonal.
                            h: straight * dr.max(dc) + diagonal * dr.min(dc),
                        }
                    }),
            );
            self.nodes.push(UNREACHED);
        }
        self.nodes.extend(std::iter::repeat_n(UNREACHED, pw));
        self.parents.resize((h + 2) * pw, NO_PARENT);
        // f rises along a step by at most the step cost plus the heuristic's drop, each at most
        // sqrt 2 x their factor; the small relative slack covers f32 rounding of h.
        DIAGONAL * (1.0 + 2.0 * f64::from(max_half) + h_scale) * (1.0 + 1e-5) + 1e-3
    }

    /// Runs A* on the loaded grid between padded indices; `true` if the goal was reached.
    fn search(&mut self, pw: usize, start: usize, goal: usize, span: f64) -> bool {
        let nodes = &mut self.nodes[..];
        let parents = &mut self.parents[..];
        let queue = &mut self.queue;
        // Neighbour offsets as wrapping usize additions, in MOVES order.
        let offsets: [usize; 8] =
            MOVES.map(|(dr, dc)| (dr as isize * pw as isize + dc as isize) as usize);
        const LEN: [f64; 8] = [1.0, 1.0, 1.0, 1.0, DIAGONAL, DIAGONAL, DIAGONAL, DIAGONAL];

        nodes[start].g = 0.0;
        parents[start] = NO_PARENT;
        let f0 = f64::from(nodes[start].h);
        queue.reset(f0, span);
        queue.push(f0, start as u32);

        while let Some(entry) = queue.pop() {
            let p = entry.node as usize;
            let Node { g, half: hp, h } = nodes[p];
            if (g + f64::from(h)).to_bits() != entry.key {
                continue;
            }
            if p == goal {
                return true;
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

/// `(min, max, any invalid)` of the valid costs; `min > max` when no cell is valid.
fn valid_cost_range(costs: &[f32], mask: &[bool]) -> (f32, f32, bool) {
    const LANES: usize = 16;
    let (mut lo, mut hi) = ([f32::INFINITY; LANES], [f32::NEG_INFINITY; LANES]);
    let mut valid = [true; LANES];
    let mut fold = |c: &[f32], m: &[bool]| {
        for i in 0..c.len() {
            // Selects rather than f32::min/max: no NaN handling (costs are never NaN), so the
            // loop vectorises.
            let (l, h) = if m[i] {
                (c[i], c[i])
            } else {
                (f32::INFINITY, f32::NEG_INFINITY)
            };
            lo[i] = if l < lo[i] { l } else { lo[i] };
            hi[i] = if h > hi[i] { h } else { hi[i] };
            valid[i] &= m[i];
        }
    };
    let (cs, ms) = (costs.chunks_exact(LANES), mask.chunks_exact(LANES));
    let (c_rest, m_rest) = (cs.remainder(), ms.remainder());
    for (c, m) in cs.zip(ms) {
        fold(c, m);
    }
    fold(c_rest, m_rest);
    let min = lo.iter().copied().fold(f32::INFINITY, f32::min);
    let max = hi.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    (min, max, valid.contains(&false))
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
