//! The navigation benchmark: suites (sizes), the loop over environments x preferences x
//! contexts x methods x start/goal pairs, aggregation into the JSON rows, and the
//! margin ranking error table.
//!
//! Order of work (and of rows) is fixed: environments seen then unseen, worlds in index
//! order, realistic then inverted, informative then uninformative, methods as given (PACER
//! models first, then other methods), Ground Truth last. The runs of one world, preference and
//! context (every method and pair, with the oracles) are simulated side by side on one thread
//! per core, then recorded in that order. With every random choice seeded (see
//! [`crate::scenario`]) and inference on the CPU, a seed gives the same JSON every run, on
//! any number of cores.
//!
//! Ground Truth (`ground_truth`) is A* on the ground-truth costmap of the world (true labels,
//! hidden ordering; no BEV). It is the reference of every row's regret, so it is reported
//! under both contexts. In receding mode a perfect-perception row (`local_oracle`, informative
//! context) runs the simulator on the true local costs: the part of every method's regret that
//! comes from seeing only 6.8 m ahead rather than from its costmaps. Two more oracle rows
//! (informative context, receding mode) take the same true terrains with other costs: the
//! per-view ranks training targets once were (`local_oracle_in_view`), and what the context's
//! pairs imply under the training prior (`context_oracle`, [`crate::posterior`]). Methods that
//! do not read the context ([`CostmapMethod::uses_context`]) are reported under the
//! informative context only.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering as AtomicOrdering};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Instant;

use burn::prelude::Device;
use pacer_core::{Cell, Costmap, Progress, ProgressFn, TerrainLibrary};
use pacer_data::{BevCamera, DatasetKind, Split};
use pacer_plan::Planner;
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};
use crate::method::{CostmapMethod, PacerMethod, PreferenceSpec};
use crate::mre::{held_out_examples, ranking_errors, MreConfig};
use crate::posterior::{posterior_costs, view_gap, GapSum, OrderingPrior};
use crate::scenario::{
    ContextKind, Env, EvalWorld, NamedPairs, Orderings, PreferenceKind, ScenarioConfig, Scenarios,
};
use crate::sim::{
    oracle_costmap, oracle_costmap_in_view, receding_horizon_with, score_run, tiled_map, Fusion,
    RunResult, RunScore, SimConfig, Truth,
};
use crate::tiers::{ground_truth_costmap, TierMap};

/// Name of the Ground Truth row.
pub const GROUND_TRUTH: &str = "ground_truth";

/// Name of the perfect-perception row (receding mode only): the true local costs through the
/// same simulator, see [`crate::sim::oracle_costmap`].
pub const ORACLE: &str = "local_oracle";

/// A local costmap source of perfect perception (see [`crate::sim`]).
type OracleFn = fn(
    &pacer_data::BevView,
    &crate::tiers::TierMap,
    &pacer_data::BevRenderer,
) -> Result<pacer_core::Costmap>;

/// Row name of the local oracle whose costs are re-ranked per view like training targets, see
/// [`crate::sim::oracle_costmap_in_view`].
pub const ORACLE_IN_VIEW: &str = "local_oracle_in_view";

/// Row name of the context oracle (receding mode, informative context): perfect recognition of
/// the terrains, each costing what the context implies under the training data's prior over
/// orderings, see [`context_oracle_tiers`].
pub const CONTEXT_ORACLE: &str = "context_oracle";

/// The fusion rules the headline PACER model is run with besides the suite's own (receding
/// mode, informative context), in row order.
pub const EXTRA_FUSIONS: [Fusion; 2] = [Fusion::Mean, Fusion::None];

/// Row name of the headline PACER model run with another fusion rule than the suite's.
pub fn fusion_row_name(model: &str, fusion: Fusion) -> String {
    format!("{model}+fusion_{}", fusion.name())
}

/// Suite sizes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum SuiteKind {
    /// Seconds: for tests.
    #[cfg_attr(feature = "clap", value(hide = true))]
    Tiny,
    /// About 1.5 minutes on 2 cores with one model and both baselines.
    Quick,
    /// About 4 minutes on 2 cores with one model and both baselines.
    Full,
}

/// Receding horizon or whole map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum SimMode {
    /// [`crate::sim::receding_horizon`].
    #[cfg_attr(
        feature = "clap",
        value(help = "Re-render the BEV and replan at every step")
    )]
    Receding,
    /// [`crate::sim::tiled_map`], one plan per pair.
    #[cfg_attr(
        feature = "clap",
        value(help = "Tile the world into BEV windows, plan once per pair")
    )]
    Full,
}

/// Everything a suite run depends on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SuiteConfig {
    /// Size preset it came from.
    pub kind: SuiteKind,
    /// Worlds and pairs.
    pub scenario: ScenarioConfig,
    /// Simulator.
    pub sim: SimConfig,
    /// Simulation mode.
    pub mode: SimMode,
    /// Margin ranking error sets.
    pub mre: MreConfig,
}

impl SuiteConfig {
    /// The preset of a suite size with `seed`.
    pub fn preset(kind: SuiteKind, seed: u64) -> Self {
        let (worlds, size, k, dmin, dmax, margin, bank, views) = match kind {
            SuiteKind::Tiny => (1, 448, 1, 6.0, 9.0, 7.0, 6, 40),
            SuiteKind::Quick => (3, 1024, 4, 15.0, 28.0, 7.5, 16, 200),
            SuiteKind::Full => (6, 1024, 6, 20.0, 35.0, 7.5, 24, 300),
        };
        let (per_dataset, mre_size) = match kind {
            SuiteKind::Tiny => (2, 448),
            SuiteKind::Quick => (16, 1024),
            SuiteKind::Full => (32, 1024),
        };
        SuiteConfig {
            kind,
            scenario: ScenarioConfig {
                seed,
                worlds,
                world_size: size,
                runs_per_world: k,
                min_distance_m: dmin,
                max_distance_m: dmax,
                margin_m: margin,
                pairs: 3,
                bank_per_terrain: bank,
                bank_views: views,
                split: Split::Test,
            },
            sim: SimConfig {
                max_steps: match kind {
                    SuiteKind::Tiny => 20,
                    SuiteKind::Quick => 40,
                    SuiteKind::Full => 60,
                },
                ..SimConfig::default()
            },
            mode: SimMode::Receding,
            mre: MreConfig {
                per_dataset,
                points: 500,
                worlds: 1,
                world_size: mre_size,
                bank_per_terrain: bank,
                pairs: 3,
                batch: 8,
            },
        }
    }
}

/// One row of the JSON `scenarios` list (the shape; shares are fractions).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioRow {
    /// `seen` or `unseen`.
    pub env: Env,
    /// `realistic` or `inverted`.
    pub preference: PreferenceKind,
    /// `informative` or `uninformative`.
    pub context: ContextKind,
    /// Method name.
    pub method: String,
    /// Mean share of path length on low-tier terrain.
    pub low: f64,
    /// Medium tier.
    pub medium: f64,
    /// High tier.
    pub high: f64,
    /// Mean regret.
    pub regret: f64,
    /// Runs averaged.
    pub runs: usize,
    /// Posterior gap: mean `|cost - context-oracle cost|` over the cells of every view the
    /// row's drives costed ([`crate::posterior::view_gap`]); methods that cost views, receding
    /// mode, informative context only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub posterior_gap: Option<f64>,
}

/// One row of the JSON `margin_ranking_error` list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MreRow {
    /// Model name.
    pub model: String,
    /// `real`, `shuffled` or `synthetic`.
    pub dataset: DatasetKind,
    /// Margin ranking error.
    pub mre: f64,
    /// NC1 equivalence error.
    pub nc1: f64,
}

/// The JSON file, exactly the shape.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BenchmarkJson {
    /// Navigation rows.
    pub scenarios: Vec<ScenarioRow>,
    /// Ranking error rows.
    pub margin_ranking_error: Vec<MreRow>,
}

/// What a row averages, beyond the JSON (for the report).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RowDetail {
    /// 90th percentile of regret.
    pub regret_p90: f64,
    /// Runs that reached the goal.
    pub reached: usize,
    /// Planning steps over all runs.
    pub steps: usize,
    /// Steps that observed nothing (view outside the world).
    pub blind_steps: usize,
}

/// An executed path kept for the figures.
#[derive(Debug, Clone, PartialEq)]
pub struct FigureRun {
    /// Environment.
    pub env: Env,
    /// Preference.
    pub preference: PreferenceKind,
    /// Context.
    pub context: ContextKind,
    /// Method.
    pub method: String,
    /// Executed path.
    pub path: Vec<Cell>,
}

impl FigureRun {
    fn of(
        env: Env,
        preference: PreferenceKind,
        context: ContextKind,
        method: &str,
        run: &RunResult,
    ) -> Self {
        FigureRun {
            env,
            preference,
            context,
            method: method.into(),
            path: run.path.clone(),
        }
    }
}

/// What each world was.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldSummary {
    /// Environment.
    pub env: Env,
    /// World seed.
    pub seed: u64,
    /// Scene kind.
    pub scene: String,
    /// Terrain names per realistic tier `[low, medium, high]`.
    pub tiers: [Vec<String>; 3],
}

/// Wall times, seconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Timings {
    /// Worlds, banks, pairs.
    pub setup_s: f64,
    /// Simulations.
    pub sim_s: f64,
    /// Held-out sets and ranking errors.
    pub mre_s: f64,
    /// Everything.
    pub total_s: f64,
}

/// Everything a suite run made.
#[derive(Debug, Clone)]
pub struct SuiteOutput {
    /// The JSON.
    pub json: BenchmarkJson,
    /// Per JSON scenario row, in the same order.
    pub details: Vec<RowDetail>,
    /// First world of each environment, first pair: every method's path.
    pub figure_runs: Vec<FigureRun>,
    /// The world of those paths per environment (RGB), with its start and goal.
    pub figure_worlds: Vec<(Env, image::RgbImage, Cell, Cell)>,
    /// The worlds.
    pub worlds: Vec<WorldSummary>,
    /// Context pairs of the first world of each env: `(env, preference, context, pairs)`.
    pub contexts: Vec<(Env, PreferenceKind, ContextKind, NamedPairs)>,
    /// PACER models: `(name, path)`.
    pub models: Vec<(String, PathBuf)>,
    /// Other methods' names.
    pub other_methods: Vec<String>,
    /// The configuration.
    pub config: SuiteConfig,
    /// Wall times.
    pub timings: Timings,
}

/// Reports `done` of `total` simulated runs (stage `eval`) with what is being done.
fn report_runs(progress: &mut ProgressFn<'_>, done: usize, total: usize, what: &str) {
    progress(&Progress::new("eval", done as u64, total as u64).with_note(what));
}

#[derive(Default)]
struct Acc {
    scores: Vec<RunScore>,
    steps: usize,
    blind: usize,
    gap: GapSum,
}

impl Acc {
    fn push(&mut self, run: &RunResult, score: RunScore, gap: GapSum) {
        self.scores.push(score);
        self.steps += run.steps;
        self.blind += run.blind_steps;
        self.gap.add(gap);
    }
}

/// 90th percentile (nearest rank) of `v`.
pub fn percentile90(v: &[f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let rank = (0.9 * s.len() as f64).ceil() as usize;
    s[rank.clamp(1, s.len()) - 1]
}

type Key = (Env, PreferenceKind, ContextKind, String);

/// The two planners a run needs: the robot's (its costmaps) and the ground truth's (scoring).
struct Planners {
    robot: Planner,
    truth: Planner,
}

impl Planners {
    fn new(sim: &SimConfig) -> Result<Self> {
        Ok(Planners {
            robot: sim.robot()?,
            truth: Planner::new(sim.truth_planner())?,
        })
    }
}

/// `f` over `jobs` on `threads` scoped threads, each with its own state from `init` (its
/// planners, whose buffers are then reused across its jobs); results in job order.
///
/// Not rayon: a rayon worker that waits inside another pool (the fast network's
/// `ThreadPool::install`) picks up further jobs of its own pool onto its stack and cannot
/// return to the first until they finish, so the runs stacked up one behind the other (job
/// times grew by one run each, measured on the quick suite). Plain threads block while the
/// network's pool works.
fn par_map<J: Sync, S, T: Send>(
    jobs: &[J],
    threads: usize,
    init: impl Fn() -> Result<S> + Sync,
    f: impl Fn(&J, &mut S) -> Result<T> + Sync,
) -> Result<Vec<T>> {
    let next = AtomicUsize::new(0);
    let slots: Vec<Mutex<Option<Result<T>>>> = jobs.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..threads.clamp(1, jobs.len().max(1)) {
            scope.spawn(|| {
                let mut state = None;
                loop {
                    let i = next.fetch_add(1, AtomicOrdering::Relaxed);
                    let Some(job) = jobs.get(i) else { break };
                    let result = match &mut state {
                        Some(s) => f(job, s),
                        None => init().and_then(|s| f(job, state.insert(s))),
                    };
                    *slots[i].lock().unwrap_or_else(PoisonError::into_inner) = Some(result);
                }
            });
        }
    });
    slots
        .into_iter()
        .map(|slot| {
            slot.into_inner()
                .unwrap_or_else(PoisonError::into_inner)
                .unwrap_or_else(|| Err(EvalError::Scenario("a suite run did not finish".into())))
        })
        .collect()
}

/// Where a run's local costmaps come from.
#[derive(Clone)]
enum Perception<'a> {
    /// The method's costmap of each view (receding mode).
    Method(&'a dyn CostmapMethod),
    /// One plan per pair on the method's tiled map of the world (full mode), shared by the
    /// method's runs of the world.
    Tiled(Arc<Costmap>),
    /// Perfect perception (the oracle rows, receding mode): the true costs, or with `tiers`
    /// each terrain costing what that map gives it (the context oracle).
    Oracle {
        costs: OracleFn,
        tiers: Option<Arc<TierMap>>,
    },
}

/// One simulated run: pair `pair` of a world through `perception`, recorded under `key`.
struct Job<'a> {
    key: Key,
    pair: usize,
    sim: SimConfig,
    perception: Perception<'a>,
    /// The context oracle's map, where the run's views' posterior gap is measured.
    gap: Option<Arc<TierMap>>,
}

/// Runs `job` on world `w` and scores it against the ground truth; with [`Job::gap`], also
/// the posterior gap of every view a method costs.
fn simulate(
    job: &Job<'_>,
    w: &EvalWorld,
    truth: &Truth<'_>,
    gt_costs: &[f64],
    planners: &mut Planners,
) -> Result<(RunResult, RunScore, GapSum)> {
    let (world, renderer) = (w.world(), w.source.renderer());
    let (s, g) = w.pairs[job.pair];
    let mut gap = GapSum::default();
    // Every receding run goes through one local-costmap closure: a method's costmap (its
    // posterior gap measured on the way) or an oracle's.
    let mut drive = |local: &mut dyn FnMut(&pacer_data::BevView) -> Result<Costmap>| {
        receding_horizon_with(world, renderer, local, s, g, &job.sim, &mut planners.robot)
    };
    let run = match &job.perception {
        Perception::Method(m) => drive(&mut |v| {
            let map = m.costmap(&v.rgb, &v.valid)?;
            if let Some(post) = &job.gap {
                gap.add(view_gap(&map, &v.labels, &v.valid, post));
            }
            Ok(map)
        })?,
        Perception::Tiled(map) => {
            let plan = job
                .sim
                .window(world, s, g)
                .plan(&mut planners.robot, map, s, g)?;
            RunResult::planned(plan.path)
        }
        Perception::Oracle { costs, tiers } => {
            let tiers = tiers.as_deref().unwrap_or(truth.tiers);
            drive(&mut |v| costs(v, tiers, renderer))?
        }
    };
    let score = score_run(&run, g, truth, gt_costs[job.pair], &mut planners.truth)?;
    Ok((run, score, gap))
}

/// Where the runs of a suite go: per-row accumulators (in order of first use), the path
/// figures' runs, the planners the runs share, and the progress count.
struct Recorder<'p, 'q> {
    acc: Vec<(Key, Acc)>,
    figure_runs: Vec<FigureRun>,
    sim: SimConfig,
    threads: usize,
    done: usize,
    total: usize,
    progress: &'p mut ProgressFn<'q>,
}

impl Recorder<'_, '_> {
    fn slot(&mut self, key: Key) -> usize {
        if let Some(i) = self.acc.iter().position(|(k, _)| *k == key) {
            i
        } else {
            self.acc.push((key, Acc::default()));
            self.acc.len() - 1
        }
    }

    /// Adds `run` and its score to the row `key`; `figure` also keeps it for the path figures.
    fn add(&mut self, key: Key, run: &RunResult, score: RunScore, gap: GapSum, figure: bool) {
        if figure {
            self.figure_runs
                .push(FigureRun::of(key.0, key.1, key.2, &key.3, run));
        }
        let i = self.slot(key);
        self.acc[i].1.push(run, score, gap);
    }

    /// Counts one simulated run done, with what it was.
    fn tick(&mut self, what: &str) {
        self.done += 1;
        report_runs(self.progress, self.done, self.total, what);
    }

    /// Runs `jobs` of world `w` side by side ([`par_map`]: the runs are independent and most
    /// of a suite's time), then records them in job order: rows, figures and progress come out
    /// as a sequential loop makes them, so the JSON does not depend on the threads.
    fn run(
        &mut self,
        w: &EvalWorld,
        truth: &Truth<'_>,
        gt_costs: &[f64],
        jobs: Vec<Job<'_>>,
    ) -> Result<()> {
        let sim = self.sim;
        let results = par_map(
            &jobs,
            self.threads,
            || Planners::new(&sim),
            |job, p| simulate(job, w, truth, gt_costs, p),
        )?;
        for (job, (run, score, gap)) in jobs.into_iter().zip(results) {
            let (env, pref, ctx, name) = &job.key;
            let what = match job.perception {
                Perception::Oracle { .. } => format!("{} world {} {name}", env.name(), w.index),
                _ => format!(
                    "{} world {} {} {} {name}",
                    env.name(),
                    w.index,
                    pref.name(),
                    ctx.name()
                ),
            };
            self.add(job.key, &run, score, gap, w.index == 0 && job.pair == 0);
            self.tick(&what);
        }
        Ok(())
    }
}

/// Progress total of a suite: every (method, context, pair), the ground truth's pairs, the
/// fusion rows and, in receding mode, the two oracles.
fn run_count(
    cfg: &SuiteConfig,
    scen: &Scenarios,
    methods: &[&mut dyn CostmapMethod],
    fusions: usize,
) -> usize {
    let k = cfg.scenario.runs_per_world;
    let mut total = 0;
    for w in &scen.worlds {
        for m in methods {
            if m.supports(w.env) {
                let ctxs = if m.uses_context() { 2 } else { 1 };
                total += 2 * ctxs * k;
            }
        }
        total += 2 * k;
        if fusions > 0 && methods[0].supports(w.env) {
            total += 2 * fusions * k;
        }
        if cfg.mode == SimMode::Receding {
            total += 6 * k;
        }
    }
    total
}

/// The A* path on the ground-truth costmap of each pair (a row of both context kinds), and
/// its costs: every other run's reference.
fn ground_truth_runs(
    rec: &mut Recorder<'_, '_>,
    cfg: &SuiteConfig,
    w: &EvalWorld,
    pref: PreferenceKind,
    truth: &Truth<'_>,
) -> Result<Vec<f64>> {
    let world = w.world();
    let runs = par_map(
        &w.pairs,
        rec.threads,
        || Planners::new(&cfg.sim),
        |&(s, g), p| {
            let plan = cfg
                .sim
                .window(world, s, g)
                .plan(&mut p.truth, truth.map, s, g)?;
            let run = RunResult::planned(plan.path);
            let score = score_run(&run, g, truth, plan.cost, &mut p.truth)?;
            Ok((run, score, plan.cost))
        },
    )?;
    let mut gt_costs = Vec::with_capacity(w.pairs.len());
    for (j, (run, score, cost)) in runs.into_iter().enumerate() {
        gt_costs.push(cost);
        // Both context kinds share the ground truth; the progress counts it once.
        for ctx in ContextKind::ALL {
            let key = (w.env, pref, ctx, GROUND_TRUTH.to_owned());
            rec.add(key, &run, score, GapSum::default(), w.index == 0 && j == 0);
        }
        rec.tick(&format!("{} world {} ground truth", w.env.name(), w.index));
    }
    Ok(gt_costs)
}

/// The runs of the two oracles of receding mode: true local costs, and the same re-ranked
/// per view.
fn oracle_jobs(cfg: &SuiteConfig, w: &EvalWorld, pref: PreferenceKind) -> Vec<Job<'static>> {
    let mut jobs = Vec::new();
    for (name, oracle) in [
        (ORACLE, oracle_costmap as OracleFn),
        (ORACLE_IN_VIEW, oracle_costmap_in_view as OracleFn),
    ] {
        for pair in 0..w.pairs.len() {
            jobs.push(Job {
                key: (w.env, pref, ContextKind::Informative, name.to_owned()),
                pair,
                sim: cfg.sim,
                perception: Perception::Oracle {
                    costs: oracle,
                    tiers: None,
                },
                gap: None,
            });
        }
    }
    jobs
}

/// The world's terrains costed by what the informative context's `pairs` imply
/// ([`crate::posterior`]), with the prior of phase-3 training data: on seen worlds the
/// realistic ordering (D_real, a third of the examples), its inversion (half of D_shuffled, a
/// sixth) and uniformly random strict orderings (the rest of D_shuffled and all of
/// D_synthetic, half); on unseen worlds only the random ones, since training never ranks the
/// novel kinds by their realistic order. Tiers stay the truth's (they score the runs).
pub fn context_oracle_tiers(
    w: &EvalWorld,
    truth: &TierMap,
    pairs: &[(String, String)],
) -> Result<TierMap> {
    let mut terrains: Vec<String> = truth.labels.values().map(|(n, _, _)| n.clone()).collect();
    terrains.sort();
    terrains.dedup();
    let realistic = &w.realistic.ordering;
    let prior = match w.env {
        Env::Seen => OrderingPrior {
            families: vec![
                (1.0 / 3.0, realistic.clone()),
                (1.0 / 6.0, realistic.inverted()),
            ],
            uniform: 0.5,
        },
        Env::Unseen => OrderingPrior {
            families: Vec::new(),
            uniform: 1.0,
        },
    };
    let costs = posterior_costs(&terrains, pairs, &prior)?;
    let mut map = truth.clone();
    for (name, _, cost) in map.labels.values_mut() {
        if let Some(i) = terrains.iter().position(|t| t == name) {
            *cost = costs[i] as f32;
        }
    }
    Ok(map)
}

/// The context oracle's runs on every pair of a world (receding mode, informative context),
/// on its map ([`context_oracle_tiers`]).
fn context_oracle_jobs(
    cfg: &SuiteConfig,
    w: &EvalWorld,
    pref: PreferenceKind,
    map: &Arc<TierMap>,
) -> Vec<Job<'static>> {
    (0..w.pairs.len())
        .map(|pair| Job {
            key: (
                w.env,
                pref,
                ContextKind::Informative,
                CONTEXT_ORACLE.to_owned(),
            ),
            pair,
            sim: cfg.sim,
            perception: Perception::Oracle {
                costs: oracle_costmap,
                tiers: Some(Arc::clone(map)),
            },
            gap: None,
        })
        .collect()
}

/// One method's runs on every pair of a world: receding horizon through the method, or in
/// full mode one plan per pair on the method's tiled map of the world (made here, once).
/// `gap` is the context oracle's map where the runs' posterior gap is measured (receding
/// mode only: a tiled map has no views).
fn method_jobs<'a>(
    cfg: &SuiteConfig,
    sim: &SimConfig,
    w: &EvalWorld,
    key: &Key,
    m: &'a dyn CostmapMethod,
    gap: Option<&Arc<TierMap>>,
) -> Result<Vec<Job<'a>>> {
    let perception = match cfg.mode {
        SimMode::Full => {
            let tiled = tiled_map(w.world(), w.source.renderer(), m, sim)?
                .0
                .into_map();
            Perception::Tiled(Arc::new(tiled))
        }
        SimMode::Receding => Perception::Method(m),
    };
    Ok((0..w.pairs.len())
        .map(|pair| Job {
            key: key.clone(),
            pair,
            sim: *sim,
            perception: perception.clone(),
            gap: gap.filter(|_| cfg.mode == SimMode::Receding).cloned(),
        })
        .collect())
}

/// The table rows of the accumulated runs: environment, preference, context, then methods in
/// `order`; rows without runs are left out.
fn rows(acc: &mut [(Key, Acc)], order: &[String]) -> (Vec<ScenarioRow>, Vec<RowDetail>) {
    acc.sort_by_key(|((e, p, c, m), _)| (*e, *p, *c, order.iter().position(|o| o == m)));
    let mut scenarios = Vec::new();
    let mut details = Vec::new();
    for ((env, pref, ctx, method), a) in acc.iter() {
        let n = a.scores.len();
        if n == 0 {
            continue;
        }
        let mean = |f: &dyn Fn(&RunScore) -> f64| a.scores.iter().map(f).sum::<f64>() / n as f64;
        let regrets: Vec<f64> = a.scores.iter().map(|s| s.regret).collect();
        scenarios.push(ScenarioRow {
            env: *env,
            preference: *pref,
            context: *ctx,
            method: method.clone(),
            low: mean(&|s| s.shares[0]),
            medium: mean(&|s| s.shares[1]),
            high: mean(&|s| s.shares[2]),
            regret: mean(&|s| s.regret),
            runs: n,
            posterior_gap: a.gap.mean(),
        });
        details.push(RowDetail {
            regret_p90: percentile90(&regrets),
            reached: a.scores.iter().filter(|s| s.reached).count(),
            steps: a.steps,
            blind_steps: a.blind,
        });
    }
    (scenarios, details)
}

/// The margin ranking error rows of one model on the held-out examples, per dataset.
fn mre_rows(
    p: &PacerMethod,
    examples: &[pacer_data::Example],
    cfg: &MreConfig,
    device: &Device,
) -> Result<Vec<MreRow>> {
    Ok(ranking_errors(p.model(), examples, cfg, device)?
        .into_iter()
        .map(|(dataset, r)| MreRow {
            model: p.name(),
            dataset,
            mre: r.mre,
            nc1: r.nc1,
        })
        .collect())
}

impl WorldSummary {
    fn of(w: &EvalWorld) -> Self {
        let info = w.world().legend.world.as_ref();
        WorldSummary {
            env: w.env,
            seed: info.map_or(0, |i| i.seed),
            scene: info.map_or_else(String::new, |i| i.scene.clone()),
            tiers: w.realistic.names_by_tier(),
        }
    }
}

/// Runs the suite over the textures of `terrain`.
///
/// `pacer` are the PACER models (the first is the headline one of Tables I-II; all of them
/// appear in Tables III-IV and V); `others` are further methods (baselines).
// About 200 lines: the loop nest (worlds x preferences x contexts x methods) is the suite's
// definition and stays in one place, in the order its runs are made; each run kind has its own
// function ([`ground_truth_runs`], [`oracle_jobs`], [`method_jobs`], [`simulate`]).
pub fn run_suite(
    cfg: &SuiteConfig,
    lib: &TerrainLibrary,
    orderings: Orderings,
    pacer: &mut [PacerMethod],
    others: &mut [Box<dyn CostmapMethod>],
    device: &Device,
    progress: &mut ProgressFn<'_>,
) -> Result<SuiteOutput> {
    let t0 = Instant::now();
    report_runs(progress, 0, 0, "building worlds");
    let camera = BevCamera::default();
    let scen = Scenarios::build(lib, &cfg.scenario, orderings, &camera)?;
    let banks = [scen.env_bank(Env::Seen), scen.env_bank(Env::Unseen)];
    let setup_s = t0.elapsed().as_secs_f64();

    // Fusion rows need a PACER model as the first method and the receding horizon.
    let fusion_rows = !pacer.is_empty() && cfg.mode == SimMode::Receding;
    let mut methods: Vec<&mut dyn CostmapMethod> = Vec::new();
    for p in pacer.iter_mut() {
        methods.push(p);
    }
    for o in others.iter_mut() {
        methods.push(o.as_mut());
    }
    let names: Vec<String> = methods.iter().map(|m| m.name()).collect();
    for (i, n) in names.iter().enumerate() {
        if names[..i].contains(n)
            || [GROUND_TRUTH, ORACLE, ORACLE_IN_VIEW, CONTEXT_ORACLE].contains(&n.as_str())
        {
            return Err(EvalError::Scenario(format!("two methods are named `{n}`")));
        }
    }
    let fusion_names: Vec<(Fusion, String)> = if fusion_rows {
        EXTRA_FUSIONS
            .iter()
            .map(|&f| (f, fusion_row_name(&names[0], f)))
            .collect()
    } else {
        Vec::new()
    };

    let t1 = Instant::now();
    let mut rec = Recorder {
        acc: Vec::new(),
        figure_runs: Vec::new(),
        sim: cfg.sim,
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        done: 0,
        total: run_count(cfg, &scen, &methods, fusion_names.len()),
        progress,
    };
    let mut figure_worlds = Vec::new();
    let mut contexts = Vec::new();
    for w in &scen.worlds {
        let world = w.world();
        let other_bank = &banks[w.env.other() as usize];
        if w.index == 0 {
            let (s, g) = w.pairs[0];
            figure_worlds.push((w.env, world.rgb.clone(), s, g));
        }
        for pref in PreferenceKind::ALL {
            let tiers = w.tiers(pref);
            let gt_map = ground_truth_costmap(
                &world.labels,
                world.height(),
                world.width(),
                tiers,
                world.legend.resolution_m_per_px,
            )?;
            let truth = Truth {
                world,
                tiers,
                map: &gt_map,
                cfg: &cfg.sim,
            };
            let gt_costs = ground_truth_runs(&mut rec, cfg, w, pref, &truth)?;
            // Runs go to the recorder in batches, one per context: the methods hold one
            // prepared preference at a time. The oracles join the first batch.
            let mut oracles = match cfg.mode {
                SimMode::Receding => oracle_jobs(cfg, w, pref),
                SimMode::Full => Vec::new(),
            };
            for ctx in ContextKind::ALL {
                let Some(sc) = scen.context(w, pref, ctx, other_bank)? else {
                    tracing::warn!(
                        "{} world {}: no {} context can be made; its runs are skipped",
                        w.env.name(),
                        w.index,
                        ctx.name()
                    );
                    continue;
                };
                if w.index == 0 {
                    contexts.push((w.env, pref, ctx, sc.pairs.clone()));
                }
                let spec = PreferenceSpec {
                    env: w.env,
                    preference: pref,
                    context_kind: ctx,
                    ordering: &tiers.ordering,
                    context: &sc.context,
                    context_pairs: &sc.pairs,
                    patches: &w.bank,
                };
                let mut jobs = std::mem::take(&mut oracles);
                let posterior = if cfg.mode == SimMode::Receding && ctx == ContextKind::Informative
                {
                    let map = Arc::new(context_oracle_tiers(w, tiers, &sc.pairs)?);
                    jobs.extend(context_oracle_jobs(cfg, w, pref, &map));
                    Some(map)
                } else {
                    None
                };
                let runs = |m: &dyn CostmapMethod| {
                    m.supports(w.env) && (m.uses_context() || ctx == ContextKind::Informative)
                };
                for m in methods.iter_mut() {
                    if runs(&**m) {
                        m.prepare(&spec)?;
                    }
                }
                for m in methods.iter().filter(|m| runs(&***m)) {
                    let key = (w.env, pref, ctx, m.name());
                    jobs.extend(method_jobs(
                        cfg,
                        &cfg.sim,
                        w,
                        &key,
                        &**m,
                        posterior.as_ref(),
                    )?);
                }
                // The headline model again with the other fusion rules (informative context,
                // receding mode): what fusing views brings, see [`Fusion`].
                if fusion_rows && ctx == ContextKind::Informative && methods[0].supports(w.env) {
                    let m: &dyn CostmapMethod = &*methods[0];
                    for (fusion, name) in &fusion_names {
                        let sim = SimConfig {
                            fusion: *fusion,
                            ..cfg.sim
                        };
                        let key = (w.env, pref, ctx, name.clone());
                        jobs.extend(method_jobs(cfg, &sim, w, &key, m, posterior.as_ref())?);
                    }
                }
                rec.run(w, &truth, &gt_costs, jobs)?;
            }
            // Both contexts skipped: the oracles still run.
            rec.run(w, &truth, &gt_costs, oracles)?;
        }
    }
    let sim_s = t1.elapsed().as_secs_f64();

    // Rows: environment, preference, context, then methods in the given order, GT last.
    let mut order: Vec<String> = names.clone();
    order.splice(1..1, fusion_names.iter().map(|(_, n)| n.clone()));
    order.push(ORACLE.into());
    order.push(ORACLE_IN_VIEW.into());
    order.push(CONTEXT_ORACLE.into());
    order.push(GROUND_TRUTH.into());
    let Recorder {
        mut acc,
        figure_runs,
        done,
        total,
        ..
    } = rec;
    let (scenarios, details) = rows(&mut acc, &order);
    let mut json = BenchmarkJson {
        scenarios,
        ..BenchmarkJson::default()
    };

    let t2 = Instant::now();
    if !pacer.is_empty() {
        report_runs(
            progress,
            done,
            total,
            "margin ranking error: held-out examples",
        );
        let examples = held_out_examples(lib, &cfg.mre, cfg.scenario.seed)?;
        // The ranking errors are the network's: a readout changes costmaps, not the logits
        // the training-time validation scores, so its rows would repeat the model's.
        for p in pacer
            .iter()
            .filter(|p| p.readout() == pacer_model::Readout::Network)
        {
            report_runs(
                progress,
                done,
                total,
                &format!("margin ranking error: {}", p.name()),
            );
            json.margin_ranking_error
                .extend(mre_rows(p, &examples, &cfg.mre, device)?);
        }
    }
    let mre_s = t2.elapsed().as_secs_f64();

    let worlds = scen.worlds.iter().map(WorldSummary::of).collect();
    Ok(SuiteOutput {
        json,
        details,
        figure_runs,
        figure_worlds,
        worlds,
        contexts,
        models: pacer
            .iter()
            .map(|p| (p.name(), p.path().to_owned()))
            .collect(),
        other_methods: others.iter().map(|o| o.name()).collect(),
        config: cfg.clone(),
        timings: Timings {
            setup_s,
            sim_s,
            mre_s,
            total_s: t0.elapsed().as_secs_f64(),
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn p90_is_nearest_rank() {
        let v: Vec<f64> = (1..=10).map(f64::from).collect();
        assert_eq!(percentile90(&v), 9.0);
        assert_eq!(percentile90(&[3.0]), 3.0);
        assert_eq!(percentile90(&[]), 0.0);
    }

    #[test]
    fn par_map_keeps_job_order_reuses_state_and_reports_errors() {
        use std::sync::atomic::AtomicUsize;
        let jobs: Vec<u64> = (0..50).collect();
        let inits = AtomicUsize::new(0);
        let init = || {
            inits.fetch_add(1, AtomicOrdering::Relaxed);
            Ok(0usize)
        };
        // Uneven job lengths, so the threads take jobs out of order.
        let square = |&j: &u64, seen: &mut usize| {
            std::thread::sleep(std::time::Duration::from_micros((j * 37) % 400));
            *seen += 1;
            Ok(j * j)
        };
        let got = par_map(&jobs, 3, init, square).unwrap();
        assert_eq!(got, jobs.iter().map(|j| j * j).collect::<Vec<_>>());
        assert!((1..=3).contains(&inits.load(AtomicOrdering::Relaxed)));

        // The first failing job's error comes back, whatever order the threads finish in.
        let fail = |&j: &u64, _: &mut usize| {
            if j % 20 == 7 {
                Err(EvalError::Scenario(format!("job {j}")))
            } else {
                Ok(j)
            }
        };
        let err = par_map(&jobs, 2, || Ok(0usize), fail).unwrap_err();
        assert!(err.to_string().contains("job 7"), "{err}");
        assert!(par_map(&[] as &[u64], 2, || Ok(0usize), fail)
            .unwrap()
            .is_empty());
    }
}
