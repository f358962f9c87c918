//! Map mode: an aerial world (generated from a seed, one of the server's `--worlds` folders,
//! or an uploaded `world.png` + `labels.png` + `legend.json` zip), through which the robot is
//! driven by the benchmark's receding-horizon simulator with the page's context, and scored
//! against the Ground Truth of a hidden preference (the library's realistic ordering of the
//! world's terrains, or its inverse), as `pacer eval` scores it.

use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering as AtomicOrdering};
use std::sync::{Arc, Mutex};

use pacer_core::{Cell, InputLimits, TerrainLibrary};
use pacer_data::world::Legend;
use pacer_data::{BevCamera, BevRenderer, Split, TerrainSplits, World, WorldConfig, WorldStyle};
use pacer_eval::scenario::{Env, Orderings, PreferenceKind};
use pacer_eval::sim::{receding_horizon_with, score_run, SimConfig, Truth};
use pacer_eval::tiers::{ground_truth_costmap, tier_shares, TierMap};
use pacer_model::fast::{EncodedContext, FastGenerator};
use pacer_plan::Planner;
use serde_json::{json, Value};

use crate::error::{ApiError, ApiResult};

/// Sides a generated world may have, pixels (at 5 cm: 12.8 m .. 102.4 m).
pub const WORLD_SIDES: std::ops::RangeInclusive<usize> = 256..=2048;

/// A world loaded into a session, with the ordering its Ground Truth is drawn from.
pub struct MapEntry {
    /// The world.
    pub world: Arc<World>,
    /// Which realistic ordering covers its terrains.
    pub env: Env,
    /// Where it came from, for the page.
    pub name: String,
}

impl MapEntry {
    /// A world, with the environment whose realistic ordering names all its terrains (campus
    /// first); fails, naming a terrain, when neither does.
    pub fn new(world: World, name: String, orderings: &Orderings) -> ApiResult<Self> {
        let env = Env::ALL
            .into_iter()
            .find(|&env| TierMap::for_world(&world, orderings.of(env)).is_ok())
            .ok_or_else(|| {
                let e = TierMap::for_world(&world, orderings.of(Env::Unseen))
                    .err()
                    .map(|e| e.to_string())
                    .unwrap_or_default();
                ApiError::Unprocessable(format!("{name}: no Ground Truth for this world: {e}"))
            })?;
        Ok(MapEntry {
            world: Arc::new(world),
            env,
            name,
        })
    }

    /// What the page shows of it.
    pub fn describe(&self, id: u32) -> Value {
        let w = &self.world;
        json!({"map": id, "name": self.name, "width": w.width(), "height": w.height(),
               "resolution": crate::as_written(w.resolution()), "env": self.env.name(),
               "terrains": w.legend.entries.iter().map(|e| e.name.clone()).collect::<Vec<_>>()})
    }
}

/// A generated world of `style` and `side` pixels: campus worlds draw the test split's
/// textures, novel worlds the unseen kinds, as the benchmark's worlds.
pub fn generate(lib: &TerrainLibrary, style: &str, seed: u64, side: usize) -> ApiResult<World> {
    let (style, split) = match style {
        "campus" => (WorldStyle::Campus, Split::Test),
        "novel" => (WorldStyle::Novel, Split::Test),
        other => {
            return Err(ApiError::BadRequest(format!(
                "style `{other}`: campus or novel"
            )))
        }
    };
    if !WORLD_SIDES.contains(&side) {
        return Err(ApiError::BadRequest(format!(
            "size {side}: worlds are {}..={} px a side",
            WORLD_SIDES.start(),
            WORLD_SIDES.end()
        )));
    }
    let cfg = WorldConfig {
        style,
        seed,
        width: side,
        height: side,
        ..WorldConfig::default()
    };
    let mut world = World::generate(lib, &TerrainSplits::new(lib), split, &cfg)
        .map_err(|e| ApiError::Internal(format!("world generation: {e}")))?;
    world.mark_walkways(&lib.meta);
    Ok(world)
}

/// A world from a zip of `world.png`, `labels.png` (8-bit, one label per pixel) and
/// `legend.json`, as `pacer data world` writes them; images are bounded by `limits`.
pub fn from_zip(bytes: &[u8], limits: &InputLimits) -> ApiResult<World> {
    let bad = |m: String| ApiError::Unprocessable(format!("world zip: {m}"));
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| bad(format!("not a zip file ({e})")))?;
    let mut read = |name: &str, max: u64| -> ApiResult<Vec<u8>> {
        let mut f = zip.by_name(name).map_err(|_| {
            bad(format!(
                "no {name} at the top of the zip (world.png, labels.png, legend.json)"
            ))
        })?;
        crate::spec::read_entry(&mut f, name, max).map_err(bad)
    };
    let max_png = 8 * limits.max_cells() + (1 << 20);
    let legend: Legend = serde_json::from_slice(&read("legend.json", 1 << 20)?)
        .map_err(|e| bad(format!("legend.json: {e}")))?;
    legend
        .check()
        .map_err(|e| bad(format!("legend.json: {e}")))?;
    let world = limits
        .decode_bytes(&read("world.png", max_png)?, "world image")
        .map_err(|e| bad(format!("world.png: {e}")))?;
    // A gray aerial image replicated to three channels gives the networks a world they were
    // never shown, and labels.png mistaken for world.png is gray too.
    if !world.color().has_color() {
        return Err(bad(format!(
            "world.png is a grayscale image ({:?}); a world is an RGB image, as `pacer data \
             world` writes it",
            world.color()
        )));
    }
    let rgb = world.to_rgb8();
    let labels = limits
        .decode_bytes(&read("labels.png", max_png)?, "label map")
        .map_err(|e| bad(format!("labels.png: {e}")))?
        .to_luma8();
    if labels.dimensions() != rgb.dimensions() {
        return Err(bad(format!(
            "labels.png is {:?} but world.png is {:?} (width, height)",
            labels.dimensions(),
            rgb.dimensions()
        )));
    }
    let labels = labels.as_raw().iter().map(|&v| u16::from(v)).collect();
    World::new(rgb, labels, legend).map_err(|e| bad(e.to_string()))
}

/// The world folders (holding a `legend.json`) directly under `dir`, by name.
pub fn folder_worlds(dir: &std::path::Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().join("legend.json").is_file())
        .filter_map(|e| e.file_name().to_str().map(String::from))
        .collect();
    names.sort();
    names
}

/// State of a running simulation, polled by the page.
#[derive(Default)]
pub struct Job {
    /// Planning steps done.
    pub steps: AtomicUsize,
    /// Step limit.
    pub max_steps: usize,
    /// `None` while running; the result or the error once done.
    pub done: Mutex<Option<Result<Value, String>>>,
}

impl Job {
    /// What `GET .../jobs/{id}` answers.
    pub fn status(&self) -> Value {
        let done = self.done.lock().unwrap_or_else(|p| p.into_inner());
        let steps = self.steps.load(AtomicOrdering::Relaxed);
        match &*done {
            None => json!({"state": "running", "steps": steps, "max_steps": self.max_steps}),
            Some(Ok(v)) => {
                json!({"state": "done", "steps": steps, "max_steps": self.max_steps, "result": v})
            }
            Some(Err(e)) => {
                json!({"state": "failed", "steps": steps, "max_steps": self.max_steps, "error": e})
            }
        }
    }
}

/// Jobs of one session, by id.
pub type Jobs = HashMap<u32, Arc<Job>>;

/// Everything a run needs.
pub struct RunInput {
    /// The world and its environment.
    pub world: Arc<World>,
    /// Ordering the Ground Truth uses.
    pub env: Env,
    /// Realistic or inverted.
    pub preference: PreferenceKind,
    /// The context, encoded.
    pub context: Arc<EncodedContext>,
    /// `(row, col)` cells.
    pub start: Cell,
    /// Goal cell.
    pub goal: Cell,
    /// Planner weight.
    pub lambda: f32,
}

fn check_cell(world: &World, what: &str, c: Cell) -> ApiResult<()> {
    if c.0 >= world.height() || c.1 >= world.width() {
        return Err(ApiError::Unprocessable(format!(
            "the {what} [{}, {}] (row, col) is outside the {} x {} (width x height) world",
            c.0,
            c.1,
            world.width(),
            world.height()
        )));
    }
    Ok(())
}

/// Checks the run's cells before a job starts.
pub fn check_run(input: &RunInput) -> ApiResult<()> {
    check_cell(&input.world, "start", input.start)?;
    check_cell(&input.world, "goal", input.goal)?;
    if input.start == input.goal {
        return Err(ApiError::Unprocessable(
            "the start and the goal are the same cell".into(),
        ));
    }
    Ok(())
}

/// Drives the robot from start to goal with the model's costmaps of what it sees, then scores
/// the executed path and plans the Ground Truth path, as the benchmark does; `job.steps`
/// counts the steps as they go.
pub fn run(
    model: &FastGenerator,
    orderings: &Orderings,
    input: &RunInput,
    job: &Job,
) -> ApiResult<Value> {
    let internal = |e: pacer_eval::EvalError| ApiError::Internal(e.to_string());
    let world = &*input.world;
    let cfg = SimConfig {
        lambda: input.lambda,
        ..SimConfig::default()
    };
    let ordering = input.preference.apply(orderings.of(input.env));
    let tiers = TierMap::for_world(world, &ordering).map_err(internal)?;
    let gt_map = ground_truth_costmap(
        &world.labels,
        world.height(),
        world.width(),
        &tiers,
        world.resolution() as f32,
    )
    .map_err(internal)?;
    let renderer =
        BevRenderer::new(&BevCamera::default()).map_err(|e| ApiError::Internal(e.to_string()))?;
    let mut planner = cfg.robot().map_err(|e| ApiError::Internal(e.to_string()))?;
    let mut local = |v: &pacer_data::BevView| {
        job.steps.fetch_add(1, AtomicOrdering::Relaxed);
        model
            .costmap(&v.rgb, &v.valid, &input.context)
            .map_err(|e| pacer_eval::EvalError::Scenario(e.to_string()))
    };
    let executed = receding_horizon_with(
        world,
        &renderer,
        &mut local,
        input.start,
        input.goal,
        &cfg,
        &mut planner,
    )
    .map_err(internal)?;
    let mut truth =
        Planner::new(cfg.truth_planner()).map_err(|e| ApiError::Internal(e.to_string()))?;
    let window = cfg.window(world, input.start, input.goal);
    let gt = window
        .plan(&mut truth, &gt_map, input.start, input.goal)
        .map_err(|e| ApiError::Unprocessable(format!("no Ground Truth path: {e}")))?;
    let t = Truth {
        world,
        tiers: &tiers,
        map: &gt_map,
        cfg: &cfg,
    };
    let score = score_run(&executed, input.goal, &t, gt.cost, &mut truth).map_err(internal)?;
    let w = world.width();
    let gt_shares = tier_shares(&gt.path, |c| tiers.tier(world.labels[c.0 * w + c.1]));
    let cells = |p: &[Cell]| p.iter().map(|&(r, c)| [r, c]).collect::<Vec<_>>();
    let [low, medium, high] = tiers.names_by_tier();
    Ok(json!({
        "preference": input.preference.name(),
        "tiers": {"low": low, "medium": medium, "high": high},
        "executed": {"path": cells(&executed.path), "reached": executed.reached, "steps": executed.steps,
                     "shares": score.shares, "regret": score.regret},
        "ground_truth": {"path": cells(&gt.path), "shares": gt_shares, "cost": gt.cost},
    }))
}
