//! The aerial-map simulator (paper section VI-A: "given the robot's pose on the aerial map, the
//! robot's projected BEV is used to generate the local costmap").
//!
//! # Receding horizon ([`receding_horizon`])
//!
//! The robot starts at the start cell facing the goal. Each step:
//! 1. render the BEV at the robot's pose ([`BevRenderer::render`]);
//! 2. the method makes the local costmap of that BEV;
//! 3. the local costmap is written into a world-sized global costmap ([`GlobalMap::observe`]):
//!    every world pixel whose centre falls in a valid BEV cell takes that cell's cost, newest
//!    observation wins ([`Fusion::Latest`]; [`Fusion::Mean`] keeps the mean of every
//!    observation, [`Fusion::None`] forgets all but the current view);
//! 4. A* ([`pacer_plan::Planner`], or D* Lite under [`Replanning::Incremental`]) from the
//!    robot's cell to the goal on the global costmap,
//!    where unobserved cells are passable at the prior cost [`SimConfig::prior_cost`] (0.5 by
//!    default: the middle of the cost range, so the planner neither rushes through unseen
//!    ground, as a prior of 0 would make it, nor refuses to leave what it has seen, as a prior
//!    of 1 would);
//! 5. the robot advances [`SimConfig::advance_m`] along the plan (ending exactly on a plan
//!    cell) and turns towards the plan point [`SimConfig::lookahead_m`] further on.
//!
//! It stops at the goal or after [`SimConfig::max_steps`] steps. The executed path is the
//! concatenation of the advanced plan prefixes (consecutive cells are 8-neighbours).
//!
//! A pose whose view would read ground outside the world observes nothing that step (the
//! renderer cannot see past the map): the robot plans on what it saw before. Start and goal
//! keep a margin from the edge so this stays rare; [`RunResult::blind_steps`] counts it.
//!
//! # Full map ([`tiled_map`])
//!
//! The world is cut into square tiles; each tile is seen once from a pose that puts it in the
//! sharp, fully valid band of the BEV (2.6 m to 6.6 m ahead, +-2 m sideways, for 4 m tiles),
//! facing +x, +y, -x or -y, whichever keeps the view inside the world. Tiles that no heading
//! can see stay at the prior cost. One A* per start/goal pair on that map. Faster (one
//! costmap per tile shared by every pair of a world), for ablations.
//!
//! # Scores ([`score_run`])
//!
//! Tier shares of the executed path by ground-truth label ([`crate::tiers::tier_shares`]), and
//! regret: `(C(executed) - C(GT)) / C(GT)` where `C` is the planning objective
//! ([`pacer_plan::path_cost`]: length + lambda x terrain cost) on the ground-truth costmap and
//! GT is the A* path on that costmap. A run that did not reach the goal is completed by the
//! ground-truth A* path from where it stopped, for the regret only.

use std::f64::consts::{FRAC_PI_2, PI};

use pacer_core::{Cell, Costmap};
use pacer_data::{BevRenderer, BevView, Pose, World};
use pacer_plan::{path_cost, IncrementalPlanner, Plan, Planner, PlannerConfig, Region, Unknown};
use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::method::CostmapMethod;
use crate::tiers::{tier_shares, TierMap};

/// How successive local costmaps are combined into the global one ([`GlobalMap::observe`]);
/// the rule lives in `pacer_world::fusion`, shared with the ROS node's rolling map.
pub use pacer_data::{FusedMap, Fusion, RobotRect};

/// Which planner the simulated robot replans with at every step ([`receding_horizon`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Replanning {
    /// A new A* search from the robot every step ([`pacer_plan::Planner`]; its grid is updated
    /// in place, the plan is a fresh search's). The reference, and what the published figures
    /// were made with.
    #[default]
    #[cfg_attr(
        feature = "clap",
        value(help = "A fresh A* search per step (the reference the published figures use)")
    )]
    Astar,
    /// D* Lite ([`pacer_plan::IncrementalPlanner`]): one search rooted at the goal per run,
    /// repaired where the map changed. Plans of the same optimal cost, but among paths of
    /// equal cost it may take another one than A*, so runs (and figures) can differ slightly;
    /// on the benchmark's views it is not faster yet (docs/PERFORMANCE.md).
    #[cfg_attr(
        feature = "clap",
        value(
            help = "D* Lite, its search repaired each step: same optimal costs; equal-cost \
                      paths may differ from A*'s"
        )
    )]
    Incremental,
}

impl Replanning {
    /// `astar`, `incremental`.
    pub fn name(self) -> &'static str {
        match self {
            Replanning::Astar => "astar",
            Replanning::Incremental => "incremental",
        }
    }
}

/// Simulator settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SimConfig {
    /// Distance advanced along the plan per step, metres.
    pub advance_m: f64,
    /// The robot turns towards the plan point this far beyond where it stops, metres.
    pub lookahead_m: f64,
    /// Step limit.
    pub max_steps: usize,
    /// Cost of unobserved cells.
    pub prior_cost: f32,
    /// Planner weight of terrain cost against length.
    pub lambda: f32,
    /// Tile side of [`tiled_map`], metres.
    pub tile_m: f64,
    /// Plans (the robot's and Ground Truth's) are confined to the bounding box of start and
    /// goal grown by this margin, metres, clipped to the world; `None` plans over the whole
    /// world. A* cost grows with the area it may explore, so this keeps replanning cheap; the
    /// same window binds every method and the Ground Truth, so regrets stay comparable.
    pub window_margin_m: Option<f64>,
    /// How views are fused into the global costmap.
    #[serde(default)]
    pub fusion: Fusion,
    /// How the robot replans each step.
    #[serde(default)]
    pub replanning: Replanning,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            advance_m: 2.0,
            lookahead_m: 1.0,
            max_steps: 80,
            prior_cost: 0.5,
            lambda: pacer_plan::DEFAULT_LAMBDA,
            tile_m: 4.0,
            window_margin_m: Some(10.0),
            fusion: Fusion::Latest,
            replanning: Replanning::Astar,
        }
    }
}

/// Cells per lattice step of the robot's A* bound ([`Planner::with_bound_block`]). The receding
/// horizon replans over a window that is mostly unknown (one prior cost), where 8-cell blocks
/// are as tight as 4-cell ones (h(start) 98 % of the optimal cost at the first replan of the
/// benchmark's eval step), and the lattice search, redone at every step, has a quarter of the
/// points.
pub const ROBOT_BOUND_BLOCK: usize = 8;

impl SimConfig {
    /// The simulated robot's planner: [`SimConfig::robot_planner`]'s objective with the bound
    /// sized for replanning ([`ROBOT_BOUND_BLOCK`]).
    pub fn robot(&self) -> Result<Planner> {
        Ok(Planner::new(self.robot_planner())?.with_bound_block(ROBOT_BOUND_BLOCK)?)
    }

    /// Planner of the simulated robot (unobserved cells at the prior cost).
    pub fn robot_planner(&self) -> PlannerConfig {
        PlannerConfig {
            lambda: self.lambda,
            unknown: Unknown::Cost(self.prior_cost),
        }
    }

    /// The planning window of a start/goal pair on `world` (the whole world without a margin).
    pub fn window(&self, world: &World, a: Cell, b: Cell) -> Window {
        let (h, w) = (world.height(), world.width());
        match self.window_margin_m {
            None => Window {
                row0: 0,
                col0: 0,
                height: h,
                width: w,
            },
            Some(m) => {
                let m = (m / world.resolution()).ceil() as usize;
                let (r0, r1) = (
                    a.0.min(b.0).saturating_sub(m),
                    (a.0.max(b.0) + m + 1).min(h),
                );
                let (c0, c1) = (
                    a.1.min(b.1).saturating_sub(m),
                    (a.1.max(b.1) + m + 1).min(w),
                );
                Window {
                    row0: r0,
                    col0: c0,
                    height: r1 - r0,
                    width: c1 - c0,
                }
            }
        }
    }

    /// Planner of the ground truth and of the regret (every cell is known).
    pub fn truth_planner(&self) -> PlannerConfig {
        PlannerConfig {
            lambda: self.lambda,
            unknown: Unknown::Impassable,
        }
    }
}

/// A rectangle of cells of a world-sized map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Window {
    /// First row.
    pub row0: usize,
    /// First column.
    pub col0: usize,
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
}

impl Window {
    /// The part of `map` inside the window.
    pub fn crop(&self, map: &Costmap) -> Result<Costmap> {
        let n = self.height * self.width;
        let (mut cost, mut valid) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for r in self.row0..self.row0 + self.height {
            let i = r * map.width() + self.col0;
            cost.extend_from_slice(&map.costs()[i..i + self.width]);
            valid.extend_from_slice(&map.mask()[i..i + self.width]);
        }
        Ok(Costmap::new(self.height, self.width, cost, valid)?)
    }

    /// The window as a planner region.
    pub fn region(&self) -> Region {
        Region {
            row0: self.row0,
            col0: self.col0,
            height: self.height,
            width: self.width,
        }
    }

    /// A* from `start` to `goal` (world cells, both inside the window) on the window of `map`;
    /// the plan's path in world cells.
    pub fn plan(
        &self,
        planner: &mut Planner,
        map: &Costmap,
        start: Cell,
        goal: Cell,
    ) -> Result<Plan> {
        // The same plan as on `self.crop(map)`, without copying the window out; replanning
        // towards one goal over one window only reloads the cells that changed.
        Ok(planner.plan_region(map, self.region(), start, goal)?)
    }

    /// The robot's plan on `global` in a receding-horizon run: [`Window::plan`], where after
    /// the run's first plan (`first_of_run`: the planner, reused across runs, may hold another
    /// run's map) only the cells `global` wrote since the last plan are compared with the
    /// planner's grid ([`GlobalMap::take_changed`], [`Planner::replan_region`]); the same plan.
    pub fn plan_observed(
        &self,
        planner: &mut Planner,
        global: &mut GlobalMap,
        start: Cell,
        goal: Cell,
        first_of_run: bool,
    ) -> Result<Plan> {
        let changed = global.take_changed();
        if first_of_run {
            self.plan(planner, &global.map, start, goal)
        } else {
            Ok(planner.replan_region(&global.map, self.region(), start, goal, changed)?)
        }
    }
}

/// A world-sized costmap filled from local observations: a [`FusedMap`] of the world's
/// pixels (lower-left corner at the world's origin), which it dereferences to.
#[derive(Debug, Clone)]
pub struct GlobalMap {
    fused: FusedMap,
}

impl std::ops::Deref for GlobalMap {
    type Target = FusedMap;
    fn deref(&self) -> &FusedMap {
        &self.fused
    }
}

impl std::ops::DerefMut for GlobalMap {
    fn deref_mut(&mut self) -> &mut FusedMap {
        &mut self.fused
    }
}

impl GlobalMap {
    /// Nothing observed yet.
    pub fn new(world: &World) -> Result<Self> {
        let fused = FusedMap::new(
            world.height(),
            world.width(),
            world.legend.resolution_m_per_px,
            [0, 0],
        )?;
        Ok(GlobalMap { fused })
    }

    /// The same map fusing with `fusion`.
    pub fn with_fusion(mut self, fusion: Fusion) -> Self {
        self.fused = self.fused.with_fusion(fusion);
        self
    }

    /// The costmap alone.
    pub fn into_map(self) -> Costmap {
        self.fused.map
    }

    /// The rectangle of cells that [`GlobalMap::observe`] and [`FusedMap::clear`] wrote since
    /// the last call (`None` if none), for [`Window::plan_observed`]; changes made through the
    /// public `map` field are not tracked.
    pub fn take_changed(&mut self) -> Option<Region> {
        self.fused
            .take_changed()
            .map(|[row0, row1, col0, col1]| Region {
                row0,
                col0,
                height: row1 - row0,
                width: col1 - col0,
            })
    }

    /// Writes `local` (the costmap of the BEV seen from `pose`) into the map: each world pixel
    /// whose centre lies in a valid local cell (and inside `clip`, if given) takes its cost
    /// ([`FusedMap::observe`]). Returns the number of pixels written.
    pub fn observe(
        &mut self,
        _world: &World,
        renderer: &BevRenderer,
        pose: &Pose,
        local: &Costmap,
        clip: Option<RobotRect>,
    ) -> usize {
        self.fused.observe(renderer.camera(), pose, local, clip)
    }
}

/// Pose at the centre of world pixel `cell` with heading `yaw`.
pub fn pose_of(world: &World, cell: Cell, yaw: f64) -> Pose {
    let res = world.resolution();
    Pose {
        x: (cell.1 as f64 + 0.5) * res,
        y: (world.height() - cell.0) as f64 * res - 0.5 * res,
        yaw,
    }
}

/// Heading (world frame) from cell `a` towards cell `b`.
pub fn heading(a: Cell, b: Cell) -> f64 {
    let dx = b.1 as f64 - a.1 as f64;
    let dy = a.0 as f64 - b.0 as f64;
    dy.atan2(dx)
}

/// One simulated deployment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// Executed path, start first.
    pub path: Vec<Cell>,
    /// Whether it ended on the goal.
    pub reached: bool,
    /// Planning steps taken.
    pub steps: usize,
    /// Steps whose view left the world (nothing observed).
    pub blind_steps: usize,
}

impl RunResult {
    /// A deployment that executed one whole plan, start to goal.
    pub fn planned(path: Vec<Cell>) -> Self {
        RunResult {
            path,
            reached: true,
            steps: 1,
            blind_steps: 0,
        }
    }
}

/// Index of the path cell `dist` cells of length after `from` (or the last cell).
pub fn advance_index(path: &[Cell], from: usize, dist: f64) -> usize {
    let mut acc = 0.0;
    let mut i = from;
    while i + 1 < path.len() && acc < dist {
        acc += pacer_plan::path_length(&path[i..i + 2]);
        i += 1;
    }
    i
}

/// Runs the receding-horizon simulation of `method` (already prepared) from `start` to `goal`.
pub fn receding_horizon(
    world: &World,
    renderer: &BevRenderer,
    method: &dyn CostmapMethod,
    start: Cell,
    goal: Cell,
    cfg: &SimConfig,
    planner: &mut Planner,
) -> Result<RunResult> {
    let mut local = |v: &BevView| method.costmap(&v.rgb, &v.valid);
    receding_horizon_with(world, renderer, &mut local, start, goal, cfg, planner)
}

/// The local costmap of a view under perfect perception: every valid cell costs its true
/// terrain's ground-truth cost (the world's costs, not stretched per view). Run through the
/// simulator it measures what the receding horizon alone (seeing 6.8 m ahead, planning over
/// unobserved ground at the prior) costs against the all-knowing Ground Truth.
pub fn oracle_costmap(view: &BevView, tiers: &TierMap, renderer: &BevRenderer) -> Result<Costmap> {
    let cam = renderer.camera();
    let cost = view.labels.iter().map(|&l| tiers.cost(l)).collect();
    Ok(Costmap::new(
        cam.height,
        cam.width,
        cost,
        view.valid.clone(),
    )?)
}

/// [`oracle_costmap`] re-scaled the way training targets are made
/// ([`pacer_data::dataset::TargetRule::InView`]): each terrain in the view costs its rank among the
/// distinct true costs of the view's terrains, spread over `[0, 1]` (cheapest 0, costliest 1;
/// a single cost level gives 0). This is the best a network can do that has learnt those
/// targets perfectly; its gap to [`oracle_costmap`] is what the per-view target costs
/// the receding horizon, which pastes views of different terrain mixes into one map.
pub fn oracle_costmap_in_view(
    view: &BevView,
    tiers: &TierMap,
    renderer: &BevRenderer,
) -> Result<Costmap> {
    let cam = renderer.camera();
    let truth: Vec<f32> = view.labels.iter().map(|&l| tiers.cost(l)).collect();
    Ok(Costmap::new(
        cam.height,
        cam.width,
        rank_in_view(&truth, &view.valid),
        view.valid.clone(),
    )?)
}

/// Each cost replaced by its rank among the distinct costs of the valid cells, over `[0, 1]`.
fn rank_in_view(costs: &[f32], valid: &[bool]) -> Vec<f32> {
    let mut levels: Vec<f32> = costs
        .iter()
        .zip(valid)
        .filter(|(_, &ok)| ok)
        .map(|(&c, _)| c)
        .collect();
    levels.sort_by(f32::total_cmp);
    levels.dedup();
    let top = levels.len().saturating_sub(1).max(1) as f32;
    costs
        .iter()
        .map(|c| levels.partition_point(|l| l < c) as f32 / top)
        .collect()
}

/// [`receding_horizon`] with any source of local costmaps (a method, the oracle).
pub fn receding_horizon_with(
    world: &World,
    renderer: &BevRenderer,
    local: &mut dyn FnMut(&BevView) -> Result<Costmap>,
    start: Cell,
    goal: Cell,
    cfg: &SimConfig,
    planner: &mut Planner,
) -> Result<RunResult> {
    let res = world.resolution();
    let window = cfg.window(world, start, goal);
    let mut global = GlobalMap::new(world)?.with_fusion(cfg.fusion);
    // One D* Lite search per run: the goal and window stay, the map only gains observations.
    let mut incremental = match cfg.replanning {
        Replanning::Astar => None,
        Replanning::Incremental => Some(IncrementalPlanner::new(*planner.config())?),
    };
    let mut cell = start;
    let mut yaw = heading(start, goal);
    let mut path = vec![start];
    let (mut steps, mut blind) = (0, 0);
    while cell != goal && steps < cfg.max_steps {
        steps += 1;
        let pose = pose_of(world, cell, yaw);
        if renderer.fits(world, &pose) {
            let view = renderer.render(world, &pose)?;
            let map = local(&view)?;
            if cfg.fusion == Fusion::None {
                global.clear();
            }
            global.observe(world, renderer, &pose, &map, None);
        } else {
            blind += 1;
        }
        let plan = match &mut incremental {
            Some(p) => p.plan_region(&global.map, window.region(), cell, goal)?,
            None => window.plan_observed(planner, &mut global, cell, goal, steps == 1)?,
        };
        let stop = advance_index(&plan.path, 0, cfg.advance_m / res);
        path.extend_from_slice(&plan.path[1..=stop]);
        cell = plan.path[stop];
        let look = advance_index(&plan.path, stop, cfg.lookahead_m / res);
        if look > stop {
            yaw = heading(cell, plan.path[look]);
        }
    }
    Ok(RunResult {
        reached: cell == goal,
        path,
        steps,
        blind_steps: blind,
    })
}

/// The whole world seen tile by tile through `method` (already prepared), see the module
/// docs. Returns the map and the number of tiles no heading could see.
pub fn tiled_map(
    world: &World,
    renderer: &BevRenderer,
    method: &dyn CostmapMethod,
    cfg: &SimConfig,
) -> Result<(GlobalMap, usize)> {
    let mut global = GlobalMap::new(world)?;
    let tile = cfg.tile_m;
    // The band 2.6 m .. 2.6 m + tile ahead: fully inside the BEV's valid trapezoid for tiles up
    // to 4 m (half-width there is about 2.5 m) and sharper than the far rows.
    let f0 = 2.6;
    let clip = (f0, f0 + tile, -0.5 * tile, 0.5 * tile);
    let (wm, hm) = (world.width_m(), world.height_m());
    let (nx, ny) = ((wm / tile).ceil() as usize, (hm / tile).ceil() as usize);
    let mut unseen = 0;
    for j in 0..ny {
        for i in 0..nx {
            let (cx, cy) = ((i as f64 + 0.5) * tile, (j as f64 + 0.5) * tile);
            let back = f0 + 0.5 * tile;
            let pose = [0.0, FRAC_PI_2, PI, -FRAC_PI_2]
                .into_iter()
                .map(|yaw: f64| Pose {
                    x: cx - back * yaw.cos(),
                    y: cy - back * yaw.sin(),
                    yaw,
                })
                .find(|p| renderer.fits(world, p));
            let Some(pose) = pose else {
                unseen += 1;
                continue;
            };
            let view = renderer.render(world, &pose)?;
            let local = method.costmap(&view.rgb, &view.valid)?;
            global.observe(world, renderer, &pose, &local, Some(clip));
        }
    }
    Ok((global, unseen))
}

/// Scores of one run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RunScore {
    /// Share of the executed path's length on `[low, medium, high]` terrain.
    pub shares: [f64; 3],
    /// `(C(executed) - C(GT)) / C(GT)`.
    pub regret: f64,
    /// Whether the goal was reached.
    pub reached: bool,
}

/// What runs are scored against: the world, its tiers and ground-truth costmap under the
/// hidden preference, and the objective.
#[derive(Debug, Clone, Copy)]
pub struct Truth<'a> {
    /// The world (labels).
    pub world: &'a World,
    /// Tiers of its labels.
    pub tiers: &'a TierMap,
    /// Ground-truth costmap.
    pub map: &'a Costmap,
    /// Simulator settings (lambda).
    pub cfg: &'a SimConfig,
}

/// Scores an executed path against the ground truth, see the module docs. `gt_cost` is the
/// objective of the ground-truth A* path from `run.path[0]` to `goal`; `truth` plans the
/// completion of runs that stopped short (a planner of [`SimConfig::truth_planner`]).
pub fn score_run(
    run: &RunResult,
    goal: Cell,
    t: &Truth<'_>,
    gt_cost: f64,
    truth: &mut Planner,
) -> Result<RunScore> {
    let w = t.world.width();
    let labels = &t.world.labels;
    let shares = tier_shares(&run.path, |c| t.tiers.tier(labels[c.0 * w + c.1]));
    let mut cost = path_cost(t.map, &run.path, &t.cfg.truth_planner());
    if let (false, Some(&last)) = (run.reached, run.path.last()) {
        let window = t.cfg.window(t.world, run.path[0], goal);
        cost += window.plan(truth, t.map, last, goal)?.cost;
    }
    let regret = if gt_cost > 0.0 {
        (cost - gt_cost) / gt_cost
    } else {
        0.0
    };
    Ok(RunScore {
        shares,
        regret,
        reached: run.reached,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn advance_index_walks_path_length() {
        let path: Vec<Cell> = (0..10).map(|c| (0, c)).collect();
        assert_eq!(advance_index(&path, 0, 3.0), 3);
        assert_eq!(advance_index(&path, 0, 2.5), 3);
        assert_eq!(advance_index(&path, 8, 5.0), 9);
        assert_eq!(advance_index(&path, 9, 5.0), 9);
    }

    #[test]
    fn rank_in_view_spreads_the_distinct_valid_costs() {
        // Valid costs {0.1, 0.5, 0.9} -> 0, 0.5, 1; the invalid 0.7 is not a level.
        let costs = [0.5, 0.1, 0.9, 0.5, 0.7];
        let valid = [true, true, true, true, false];
        let got = rank_in_view(&costs, &valid);
        assert_eq!(&got[..4], &[0.5, 0.0, 1.0, 0.5]);
        // Two levels -> 0 and 1, whatever their gap; one level -> 0.
        assert_eq!(rank_in_view(&[0.4, 0.45], &[true, true]), vec![0.0, 1.0]);
        assert_eq!(rank_in_view(&[0.3, 0.3], &[true, true]), vec![0.0, 0.0]);
    }

    #[test]
    fn heading_follows_the_world_frame() {
        // Column + is +x (yaw 0); row - is +y (yaw pi/2).
        assert!((heading((5, 5), (5, 9)) - 0.0).abs() < 1e-12);
        assert!((heading((5, 5), (1, 5)) - FRAC_PI_2).abs() < 1e-12);
        assert!((heading((5, 5), (5, 1)).abs() - PI).abs() < 1e-12);
    }
}
