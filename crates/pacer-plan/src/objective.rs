//! The planning objective: configuration ([`PlannerConfig`], [`Unknown`]), the cost of one
//! grid step, and [`path_cost`], which evaluates any path under that objective.
//!
//! The planner and [`path_cost`] share [`half_factor`] and [`step_cost`] so that the cost the
//! planner reports for a path is bit-for-bit the cost [`path_cost`] gives it: the benchmark crate
//! compares paths planned on predicted costmaps by evaluating them on the true costmap, and any
//! drift between the two formulas would show up as fake regret.

use pacer_core::{Cell, Costmap};
use serde::{Deserialize, Serialize};

use crate::error::PlanError;

/// Default weight of terrain cost against path length.
///
/// Costs live in `[0, 1]`, so with `lambda = 10` crossing a cell of the least preferred terrain
/// costs 11 cell lengths and crossing the most preferred one costs 1: the planner walks around a
/// strip of bad terrain unless the detour is more than ~10 times longer than the crossing. That
/// matches what an operator means by "avoid this terrain" while still letting the robot cross a
/// thin strip rather than make a huge detour. With `lambda ~ 1` the planner is nearly a shortest
/// path planner (costs of 0.3 vs 0.7 barely matter); with `lambda >> 10` the path length stops
/// mattering and paths wander to shave tiny cost differences.
pub const DEFAULT_LAMBDA: f32 = 10.0;

/// What the planner does with cells that are not valid in the costmap (unobserved, outside the
/// BEV trapezoid).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub enum Unknown {
    /// Unknown cells may not be entered (conservative: the robot stays on observed terrain).
    #[default]
    Impassable,
    /// Unknown cells are passable with this prior cost (same scale as costmap costs, usually in
    /// `[0, 1]`; values above 1 make unknown terrain worse than any observed terrain).
    Cost(f32),
}

/// Parameters of the objective: `sum over steps of step length x (1 + lambda x mean cost of the
/// two cells)`, i.e. path length (in cells) plus `lambda` x accumulated terrain cost.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlannerConfig {
    /// Weight of terrain cost relative to path length, in `[0, MAX_WEIGHT]`. See
    /// [`DEFAULT_LAMBDA`].
    pub lambda: f32,
    /// Treatment of invalid (unknown) cells.
    pub unknown: Unknown,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            lambda: DEFAULT_LAMBDA,
            unknown: Unknown::Impassable,
        }
    }
}

/// Largest accepted `lambda` and unknown-cell prior cost.
///
/// A million times the path length is already far past any useful weighting; the cap keeps
/// per-cell factors and heuristic values far inside `f32` range, where an overflow to infinity
/// would silently turn passable cells impassable.
pub const MAX_WEIGHT: f32 = 1e6;

impl PlannerConfig {
    /// Checks that lambda and the unknown prior cost are in `[0, MAX_WEIGHT]` (not NaN).
    ///
    /// Negative weights would make step costs smaller than step lengths, which breaks the A*
    /// heuristic (and, below -1, makes "shortest" paths meaningless), so they are rejected
    /// rather than silently planned on.
    pub fn validate(&self) -> Result<(), PlanError> {
        if !(0.0..=MAX_WEIGHT).contains(&self.lambda) {
            return Err(PlanError::InvalidConfig(format!(
                "lambda must be in [0, {MAX_WEIGHT:e}], got {}",
                self.lambda
            )));
        }
        if let Unknown::Cost(c) = self.unknown {
            if !(0.0..=MAX_WEIGHT).contains(&c) {
                return Err(PlanError::InvalidConfig(format!(
                    "unknown-cell cost must be in [0, {MAX_WEIGHT:e}], got {c}"
                )));
            }
        }
        Ok(())
    }
}

/// `lambda x cost / 2` of a cell, or `+inf` if the cell may not be entered.
///
/// A step between cells `a` and `b` then costs `len x (1 + half(a) + half(b))`; storing the half
/// factor per cell saves a multiply per relaxed edge and lets "impassable" propagate through the
/// arithmetic as an infinite step cost.
#[inline]
pub(crate) fn half_factor(cfg: &PlannerConfig, valid: bool, cost: f32) -> f32 {
    HalfFactors::new(cfg).of(valid, cost)
}

/// [`half_factor`] with the configuration's part worked out once, for loops over many cells
/// (its select vectorises where `half_factor`'s match on the unknown rule does not).
#[derive(Debug, Clone, Copy)]
pub(crate) struct HalfFactors {
    /// `lambda / 2`.
    scale: f64,
    /// The half factor of an unknown cell.
    unknown: f32,
}

impl HalfFactors {
    pub fn new(cfg: &PlannerConfig) -> Self {
        let scale = 0.5 * f64::from(cfg.lambda);
        let unknown = match cfg.unknown {
            Unknown::Impassable => f32::INFINITY,
            Unknown::Cost(c) => (scale * f64::from(c)) as f32,
        };
        HalfFactors { scale, unknown }
    }

    /// The half factor of a cell of `cost`, or of an unknown cell when not `valid`.
    #[inline(always)]
    pub fn of(&self, valid: bool, cost: f32) -> f32 {
        let known = (self.scale * f64::from(cost)) as f32;
        if valid {
            known
        } else {
            self.unknown
        }
    }
}

/// Length of a diagonal step, in cells.
pub(crate) const DIAGONAL: f64 = std::f64::consts::SQRT_2;

/// Cost of one step of length `len` (1 or [`DIAGONAL`]) between cells with half factors `ha`,
/// `hb`. The planner accumulates exactly this expression, in path order, so [`path_cost`]
/// reproduces its totals exactly.
#[inline(always)]
pub(crate) fn step_cost(len: f64, ha: f32, hb: f32) -> f64 {
    len * (1.0 + (f64::from(ha) + f64::from(hb)))
}

/// Cost of `path` under the objective of `cfg` on `map`.
///
/// Consecutive cells must be 8-neighbours (a repeated cell is allowed and costs nothing, so
/// concatenated receding-horizon segments can be evaluated as they are). Returns `f64::INFINITY`
/// when the path is empty, leaves the map, enters an impassable cell, or moves diagonally past an
/// impassable cell (the planner never cuts such corners, see [`crate::Planner`]). A single-cell
/// path costs 0. The configuration is used as given, not validated.
pub fn path_cost(map: &Costmap, path: &[Cell], cfg: &PlannerConfig) -> f64 {
    let half = |cell: Cell| -> f32 {
        match map.index(cell) {
            Some(i) => half_factor(cfg, map.mask()[i], map.costs()[i]),
            None => f32::INFINITY,
        }
    };
    let Some(&first) = path.first() else {
        return f64::INFINITY;
    };
    let mut prev_half = half(first);
    if prev_half == f32::INFINITY {
        return f64::INFINITY;
    }
    let mut total = 0.0;
    for w in path.windows(2) {
        let (a, b) = (w[0], w[1]);
        let hb = half(b);
        if hb == f32::INFINITY {
            return f64::INFINITY;
        }
        let dr = a.0.abs_diff(b.0);
        let dc = a.1.abs_diff(b.1);
        let len = match (dr, dc) {
            (0, 0) => {
                prev_half = hb;
                continue;
            }
            (0, 1) | (1, 0) => 1.0,
            (1, 1) => {
                // Both orthogonal corners are inside the map because a and b are.
                if half((a.0, b.1)) == f32::INFINITY || half((b.0, a.1)) == f32::INFINITY {
                    return f64::INFINITY;
                }
                DIAGONAL
            }
            _ => return f64::INFINITY,
        };
        total += step_cost(len, prev_half, hb);
        prev_half = hb;
    }
    total
}

/// Length of a path in cells (1 per straight step, sqrt 2 per diagonal step, Euclidean for any
/// other jump).
pub fn path_length(path: &[Cell]) -> f64 {
    path.windows(2)
        .map(
            |w| match (w[0].0.abs_diff(w[1].0), w[0].1.abs_diff(w[1].1)) {
                (1, 1) => DIAGONAL,
                (dr, dc) => (dr as f64).hypot(dc as f64),
            },
        )
        .sum()
}
