//! The measured items of `pacer bench`, one function each, returning [`Figure`]s (medians).
//!
//! Timings are wall-clock medians after a warm-up; nothing here asserts a speed. Thread
//! counts: the fast path runs on its own rayon pool of N threads; burn's flex backend runs its
//! kernels on the *current* rayon pool (`rayon::current_num_threads()`, and gemm's
//! `Parallelism::Rayon(0)`), so burn on N threads is burn called inside
//! `ThreadPool::install` of an N-thread pool.
//!
//! [`report`] owns the JSON a run writes (and the figures of other commands the docs quote);
//! [`docs`] generates the docs' result and performance tables from the committed JSON files.

pub mod docs;
mod flops;
pub mod report;

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::optim::AdamWConfig;
use burn::prelude::*;
use image::{Rgb, RgbImage};
use pacer_core::{Costmap, Patch, PreferenceContext, PreferencePair, TerrainLibrary};
use pacer_model::fast::FastGenerator;
use pacer_model::fastgrad::{gradients, GradPath};
use pacer_model::{
    save_model, soft_bce_with_logits, CostmapGenerator, MatchConfig, ModelConfig, ModelInput,
    RawInput, UnetConfig, BEV_HEIGHT, BEV_WIDTH, PATCH_SIZE,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Errors of the benchmark setup (a measured call that fails is an error too).
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// From the model crate.
    #[error(transparent)]
    Model(#[from] pacer_model::ModelError),
    /// From the data crate.
    #[error(transparent)]
    Data(#[from] pacer_data::DataError),
    /// From the planner.
    #[error(transparent)]
    Plan(#[from] pacer_plan::PlanError),
    /// From the core crate.
    #[error(transparent)]
    Core(#[from] pacer_core::CoreError),
    /// From the evaluation crate (the simulator).
    #[error(transparent)]
    Eval(#[from] pacer_eval::EvalError),
    /// Anything else (thread pools, files).
    #[error("{0}")]
    Other(String),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, BenchError>;

/// One measured item.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Figure {
    /// Item name, e.g. `infer/fast/2t/cached`.
    pub name: String,
    /// Median wall time of one call, milliseconds.
    pub median_ms: f64,
    /// Fastest call, milliseconds.
    pub min_ms: f64,
    /// Calls timed (after warm-up).
    pub samples: usize,
    /// Items per second at the median (costmaps/s, examples/s, ...), with its unit.
    pub rate: Option<f64>,
    /// Unit of `rate`.
    pub rate_unit: Option<String>,
    /// Extra facts (peak RSS, parameters, GFLOP/s).
    pub note: Option<String>,
}

impl Figure {
    /// The median and minimum of `times_ms`.
    pub fn new(name: impl Into<String>, times_ms: &[f64]) -> Self {
        let mut v = times_ms.to_vec();
        v.sort_by(f64::total_cmp);
        Figure {
            name: name.into(),
            median_ms: v.get(v.len() / 2).copied().unwrap_or(f64::NAN),
            min_ms: v.first().copied().unwrap_or(f64::NAN),
            samples: v.len(),
            rate: None,
            rate_unit: None,
            note: None,
        }
    }

    /// Adds a rate of `items` per call.
    pub fn per_call(mut self, items: f64, unit: &str) -> Self {
        self.rate = Some(items * 1e3 / self.median_ms);
        self.rate_unit = Some(unit.into());
        self
    }

    /// Adds a note.
    pub fn with_note(mut self, note: impl Into<String>) -> Self {
        self.note = Some(note.into());
        self
    }
}

/// Times `f` `samples` times after `warmup` calls; milliseconds per call.
pub fn time_ms<F: FnMut() -> Result<()>>(
    warmup: usize,
    samples: usize,
    mut f: F,
) -> Result<Vec<f64>> {
    for _ in 0..warmup {
        f()?;
    }
    let mut out = Vec::with_capacity(samples);
    for _ in 0..samples {
        let t0 = Instant::now();
        f()?;
        out.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    Ok(out)
}

/// The 1-, 5- and 15-minute load averages (Linux; zeros elsewhere).
pub fn load_average() -> [f64; 3] {
    let text = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let mut it = text.split_whitespace().map(|v| v.parse().unwrap_or(0.0));
    [
        it.next().unwrap_or(0.0),
        it.next().unwrap_or(0.0),
        it.next().unwrap_or(0.0),
    ]
}

/// Peak resident set size of this process in KiB (`VmHWM`, Linux).
pub fn peak_rss_kib() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = text.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// An N-thread rayon pool.
pub fn pool(threads: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| BenchError::Other(format!("thread pool: {e}")))
}

/// A paper-sized frame: a 128 x 256 BEV of terrain-like blobs, its camera-trapezoid-like
/// validity mask, and a context of `pairs` pairs of 32 x 32 patches. Deterministic.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The BEV image.
    pub bev: RgbImage,
    /// Row-major validity mask.
    pub valid: Vec<bool>,
    /// The preference context.
    pub context: PreferenceContext,
}

fn blob_image(rng: &mut ChaCha8Rng, w: u32, h: u32, regions: usize) -> RgbImage {
    let centres: Vec<(f32, f32, [u8; 3])> = (0..regions)
        .map(|_| {
            (
                rng.random_range(0.0..w as f32),
                rng.random_range(0.0..h as f32),
                [rng.random(), rng.random(), rng.random()],
            )
        })
        .collect();
    let mut img = RgbImage::new(w, h);
    for (x, y, px) in img.enumerate_pixels_mut() {
        let c = centres
            .iter()
            .min_by(|a, b| {
                let da = (a.0 - x as f32).powi(2) + (a.1 - y as f32).powi(2);
                let db = (b.0 - x as f32).powi(2) + (b.1 - y as f32).powi(2);
                da.total_cmp(&db)
            })
            .map_or([0; 3], |c| c.2);
        let n: u8 = rng.random_range(0..32);
        *px = Rgb(c.map(|v| v.saturating_add(n)));
    }
    img
}

impl Frame {
    /// The benchmark frame with `pairs` pairs, from `seed`.
    pub fn new(pairs: usize, seed: u64) -> Result<Self> {
        Self::sized(pairs, seed, BEV_HEIGHT, BEV_WIDTH)
    }

    /// [`Frame::new`] with a `height x width` BEV (multiples of 8); the mask's trapezoid is
    /// scaled with it, so a larger frame has the same share of valid pixels.
    pub fn sized(pairs: usize, seed: u64, height: usize, width: usize) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let bev = blob_image(&mut rng, width as u32, height as u32, 12);
        let (sy, sx) = (
            BEV_HEIGHT as f32 / height as f32,
            width as f32 / BEV_WIDTH as f32,
        );
        // Valid where a forward camera sees: a trapezoid widening towards the far (top) edge.
        let valid = (0..height * width)
            .map(|q| {
                let (r, c) = ((q / width) as f32, (q % width) as f32);
                let half = (40.0 + (height as f32 - r) * sy * 0.7) * sx;
                (c - width as f32 / 2.0).abs() <= half
            })
            .collect();
        let p = PATCH_SIZE as u32;
        let context = PreferenceContext::new(
            (0..pairs)
                .map(|_| PreferencePair {
                    preferred: Patch::new(blob_image(&mut rng, p, p, 1), "bench"),
                    other: Patch::new(blob_image(&mut rng, p, p, 1), "bench"),
                })
                .collect(),
        )?;
        Ok(Frame {
            bev,
            valid,
            context,
        })
    }

    /// The frame as model buffers (batch 1).
    pub fn raw(&self) -> Result<RawInput> {
        Ok(RawInput::from_samples(&[pacer_model::input::Sample {
            bev: &self.bev,
            valid: &self.valid,
            context: &self.context,
            keep: self.context.len(),
        }])?)
    }
}

/// Writes a model of `cfg` with seeded random (burn-initialised on `dev`) weights into `dir`.
pub fn write_random_model(
    cfg: &ModelConfig,
    dir: &Path,
    seed: u64,
    dev: &Device,
) -> Result<PathBuf> {
    dev.seed(seed);
    let model = cfg.init(dev)?;
    Ok(save_model(dir, &model, cfg)?)
}

/// The default model to time: the shipped weights if present, else random weights of the
/// default `match` config written into `scratch`.
pub fn default_model(scratch: &Path, dev: &Device) -> Result<(PathBuf, bool)> {
    let bundled = pacer_model::bundled_model_dir();
    if bundled.join("config.json").is_file() {
        return Ok((bundled, true));
    }
    let cfg = ModelConfig::Match(MatchConfig::default());
    write_random_model(&cfg, scratch, 0, dev)?;
    Ok((scratch.to_path_buf(), false))
}

/// Throughput of `macs` multiply-adds done in `ms` milliseconds.
fn gflops(ms: f64, macs: f64) -> f64 {
    2.0 * macs / (ms * 1e-3) / 1e9
}

/// Costmap inference of the model in `dir` on `frame`, batch 1: burn (context encoded every
/// call, as `CostmapGenerator` does, on `dev`) and the fast path, cached and not, on each
/// thread count.
pub fn inference(
    dir: &Path,
    frame: &Frame,
    threads: &[usize],
    samples: usize,
    dev: &Device,
) -> Result<Vec<Figure>> {
    let mut out = Vec::new();
    let cfg = pacer_model::load_config(dir)?;
    let (h, w) = (frame.bev.height() as usize, frame.bev.width() as usize);
    let macs = flops::macs(&cfg, h, w, frame.context.len(), [PATCH_SIZE, PATCH_SIZE]);
    for &n in threads {
        let p = pool(n)?;
        let burn = CostmapGenerator::load(dir, dev)?;
        let times = p.install(|| {
            time_ms(3, samples, || {
                burn.costmap(&frame.bev, &frame.valid, &frame.context)?;
                Ok(())
            })
        })?;
        let f =
            Figure::new(format!("infer/burn/{n}t/uncached"), &times).per_call(1.0, "costmaps/s");
        let note = format!("{:.1} GFLOP/s", gflops(f.median_ms, macs.total()));
        out.push(f.with_note(note));

        let fast = FastGenerator::load_with_threads(dir, n)?;
        let times = time_ms(3, samples, || {
            fast.costmaps(&frame.bev, &frame.valid, &[&frame.context])?;
            Ok(())
        })?;
        let f =
            Figure::new(format!("infer/fast/{n}t/uncached"), &times).per_call(1.0, "costmaps/s");
        let note = format!("{:.1} GFLOP/s", gflops(f.median_ms, macs.total()));
        out.push(f.with_note(note));

        let enc = fast.encode_context(&frame.context)?;
        let times = time_ms(3, samples, || {
            fast.costmap(&frame.bev, &frame.valid, &enc)?;
            Ok(())
        })?;
        let f = Figure::new(format!("infer/fast/{n}t/cached"), &times).per_call(1.0, "costmaps/s");
        let note = format!("{:.1} GFLOP/s", gflops(f.median_ms, macs.bev));
        out.push(f.with_note(note));
    }
    Ok(out)
}

/// The fast path, context encoded each call, on a frame of `scale x scale` times the pixels of
/// the paper-sized one (same context): whether the cost grows linearly with the pixels.
pub fn inference_scaled(
    dir: &Path,
    scale: usize,
    threads: &[usize],
    samples: usize,
) -> Result<Vec<Figure>> {
    let (h, w) = (BEV_HEIGHT * scale, BEV_WIDTH * scale);
    let frame = Frame::sized(3, 1, h, w)?;
    let cfg = pacer_model::load_config(dir)?;
    let macs = flops::macs(&cfg, h, w, frame.context.len(), [PATCH_SIZE, PATCH_SIZE]);
    let mut out = Vec::new();
    for &n in threads {
        let fast = FastGenerator::load_with_threads(dir, n)?;
        let times = time_ms(3, samples, || {
            fast.costmaps(&frame.bev, &frame.valid, &[&frame.context])?;
            Ok(())
        })?;
        let f = Figure::new(format!("infer/fast/{n}t/uncached/{h}x{w}"), &times)
            .per_call(1.0, "costmaps/s");
        let note = format!("{:.1} GFLOP/s", gflops(f.median_ms, macs.total()));
        out.push(f.with_note(note));
    }
    Ok(out)
}

/// A training step of `cfg` (forward, backward, AdamW) on a batch of `batch` paper-sized
/// examples with 3 pairs, its gradients by `path`, on `base` wrapped with autodiff, on all
/// threads of the current rayon pool.
pub fn training_step(
    cfg: &ModelConfig,
    batch: usize,
    samples: usize,
    base: &Device,
    path: GradPath,
) -> Result<Figure> {
    let dev = base.clone().autodiff();
    dev.seed(0);
    let frame = Frame::new(3, 1)?;
    let one = frame.raw()?;
    let mut raw = one.clone();
    raw.batch = batch;
    raw.bev = one.bev.repeat(batch);
    raw.mask = one.mask.repeat(batch);
    raw.context = one.context.repeat(batch);
    raw.pair_mask = one.pair_mask.as_ref().map(|m| m.repeat(batch));
    let input = ModelInput::from_raw(raw, &dev)?;
    let target = input.bev.clone().narrow(1, 0, 1);
    let mut model = Some(cfg.init(&dev)?);
    let mut optim = AdamWConfig::new().init();
    let times = time_ms(2, samples, || {
        let m = model
            .take()
            .ok_or_else(|| BenchError::Other("model lost".into()))?;
        let (loss, grads) = gradients(&m, &input, path, |out| {
            soft_bce_with_logits(out, target.clone(), input.mask.clone())
        })?;
        let m = optim.step(1e-3, m, grads);
        let v: f32 = loss.into_scalar();
        if !v.is_finite() {
            return Err(BenchError::Other(format!("training loss {v}")));
        }
        model = Some(m);
        Ok(())
    })?;
    Ok(Figure::new(
        format!("train/{}/b{batch}/{}", cfg.kind(), path.name()),
        &times,
    )
    .per_call(batch as f64, "examples/s"))
}

/// A terrain-like costmap: three octaves of bilinear value noise, stretched to [0, 1].
pub fn terrain(size: usize, seed: u64) -> Result<Costmap> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut cost = vec![0.0f32; size * size];
    for (cell, weight) in [(size / 8, 0.5f32), (size / 32, 0.3), (size / 128, 0.2)] {
        let cell = cell.max(2);
        let n = size / cell + 2;
        let lattice: Vec<f32> = (0..n * n).map(|_| rng.random::<f32>()).collect();
        for r in 0..size {
            let (lr, fr) = (r / cell, (r % cell) as f32 / cell as f32);
            for c in 0..size {
                let (lc, fc) = (c / cell, (c % cell) as f32 / cell as f32);
                let v = |i: usize, j: usize| lattice[(lr + i) * n + lc + j];
                let top = v(0, 0) * (1.0 - fc) + v(0, 1) * fc;
                let bottom = v(1, 0) * (1.0 - fc) + v(1, 1) * fc;
                cost[r * size + c] += weight * (top * (1.0 - fr) + bottom * fr);
            }
        }
    }
    let (lo, hi) = cost
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &c| {
            (l.min(c), h.max(c))
        });
    cost.iter_mut()
        .for_each(|c| *c = (*c - lo) / (hi - lo).max(1e-9));
    Ok(Costmap::new(size, size, cost, vec![true; size * size])?)
}

/// A* corner to corner on a `size` x `size` terrain costmap (default planner config), from
/// scratch: a new planner per call, so buffers are allocated and the whole map loaded each time.
pub fn astar(size: usize, samples: usize) -> Result<Figure> {
    let map = terrain(size, 42)?;
    let (start, goal) = ((8, 8), (size - 9, size - 9));
    let mut last = None;
    let times = time_ms(1, samples, || {
        let mut planner = pacer_plan::Planner::new(pacer_plan::PlannerConfig::default())?;
        let plan = planner.plan(&map, start, goal)?;
        last = Some((planner.stats(), plan.cost));
        Ok(())
    })?;
    let fig = Figure::new(format!("astar/{size}"), &times);
    Ok(match last {
        Some((stats, cost)) => fig.with_note(search_note(&stats, cost, size * size)),
        None => fig,
    })
}

/// How much of the grid a search reached and how tight its bound was at the start.
fn search_note(stats: &pacer_plan::SearchStats, cost: f64, cells: usize) -> String {
    format!(
        "reached {:.0} % of cells, h(start) {:.0} % of cost",
        100.0 * stats.reached as f64 / cells as f64,
        100.0 * stats.start_bound / cost.max(f64::MIN_POSITIVE)
    )
}

/// [`astar`] replanned by one kept planner on the unchanged map: what a receding-horizon caller
/// pays when little changed (the grid is compared, not reloaded).
pub fn astar_replan(size: usize, samples: usize) -> Result<Figure> {
    let map = terrain(size, 42)?;
    let mut planner = pacer_plan::Planner::new(pacer_plan::PlannerConfig::default())?;
    let (start, goal) = ((8, 8), (size - 9, size - 9));
    let times = time_ms(1, samples, || {
        planner.plan(&map, start, goal)?;
        Ok(())
    })?;
    Ok(Figure::new(format!("astar/{size}-replan"), &times))
}

/// What the 1024 x 1024 campus world (seed 3) of the render and eval-step items is made from.
fn bench_world_inputs() -> Result<(
    TerrainLibrary,
    pacer_data::TerrainSplits,
    pacer_data::WorldConfig,
)> {
    let lib = TerrainLibrary::load(&pacer_core::terrain::bundled_terrain_dir())?;
    let splits = pacer_data::TerrainSplits::new(&lib);
    let cfg = pacer_data::WorldConfig {
        width: 1024,
        height: 1024,
        seed: 3,
        ..pacer_data::WorldConfig::default()
    };
    Ok((lib, splits, cfg))
}

/// The 1024 x 1024 campus world (seed 3) the render and eval-step items run on.
fn bench_world() -> Result<pacer_data::World> {
    let (lib, splits, cfg) = bench_world_inputs()?;
    Ok(pacer_data::World::generate(
        &lib,
        &splits,
        pacer_data::Split::Train,
        &cfg,
    )?)
}

/// Generating (layout + texturing) one 1024 x 1024 campus world from the bundled terrain.
pub fn world_render(samples: usize) -> Result<Figure> {
    let (lib, splits, cfg) = bench_world_inputs()?;
    let times = time_ms(1, samples, || {
        pacer_data::World::generate(&lib, &splits, pacer_data::Split::Train, &cfg)?;
        Ok(())
    })?;
    Ok(Figure::new("world/1024", &times))
}

/// One step of the benchmark's receding-horizon simulation (render the BEV at the pose, the
/// model's costmap through the fast path with the context cached, write it into the global
/// map, A* to the goal over the start/goal window): a whole simulated run on a 1024 x 1024
/// campus world, timed and divided by its steps.
///
/// `replanning` picks the robot's planner; the D* Lite figure is named
/// `eval/receding-step-incremental`.
pub fn eval_step(
    model_dir: &Path,
    frame: &Frame,
    samples: usize,
    replanning: pacer_eval::sim::Replanning,
) -> Result<Figure> {
    use pacer_data::{BevCamera, BevRenderer};
    use pacer_eval::sim::{receding_horizon_with, Replanning, SimConfig};
    let world = bench_world()?;
    let renderer = BevRenderer::new(&BevCamera::default())?;
    let generator = FastGenerator::load(model_dir)?;
    let ctx = generator.encode_context(&frame.context)?;
    let sim = SimConfig {
        replanning,
        ..SimConfig::default()
    };
    let mut planner = sim.robot()?;
    // About 35 m corner to corner, the full suite's longest start/goal distance.
    let (start, goal) = ((200, 200), (700, 700));
    let mut steps = 0usize;
    let times = time_ms(0, samples, || {
        let mut local = |v: &pacer_data::BevView| -> pacer_eval::Result<Costmap> {
            Ok(generator.costmap(&v.rgb, &v.valid, &ctx)?)
        };
        let run = receding_horizon_with(
            &world,
            &renderer,
            &mut local,
            start,
            goal,
            &sim,
            &mut planner,
        )?;
        steps = run.steps.max(1);
        Ok(())
    })?;
    let per_step: Vec<f64> = times.iter().map(|t| t / steps as f64).collect();
    let name = match replanning {
        Replanning::Astar => "eval/receding-step",
        Replanning::Incremental => "eval/receding-step-incremental",
    };
    Ok(Figure::new(name, &per_step)
        .per_call(1.0, "steps/s")
        .with_note(format!("{steps} steps per run")))
}

/// Where an [`eval_step`] goes: the same runs, each phase of each step timed on its own
/// (`eval/step-render`, `-costmap`, `-observe`, `-plan`: medians over the steps of `runs` runs).
pub fn eval_breakdown(model_dir: &Path, frame: &Frame, runs: usize) -> Result<Vec<Figure>> {
    use pacer_data::{BevCamera, BevRenderer};
    use pacer_eval::sim::{advance_index, heading, pose_of, GlobalMap, SimConfig};
    let world = bench_world()?;
    let renderer = BevRenderer::new(&BevCamera::default())?;
    let generator = FastGenerator::load(model_dir)?;
    let ctx = generator.encode_context(&frame.context)?;
    let sim = SimConfig::default();
    let mut planner = sim.robot()?;
    let (start, goal) = ((200, 200), (700, 700));
    let window = sim.window(&world, start, goal);
    let res = world.resolution();
    let mut t: [Vec<f64>; 4] = Default::default();
    let mut searches = Vec::new();
    let ms = |t0: Instant| t0.elapsed().as_secs_f64() * 1e3;
    for _ in 0..runs {
        let mut global = GlobalMap::new(&world)?.with_fusion(sim.fusion);
        let (mut cell, mut yaw, mut steps) = (start, heading(start, goal), 0);
        while cell != goal && steps < sim.max_steps {
            steps += 1;
            let pose = pose_of(&world, cell, yaw);
            if renderer.fits(&world, &pose) {
                let t0 = Instant::now();
                let view = renderer.render(&world, &pose)?;
                t[0].push(ms(t0));
                let t0 = Instant::now();
                let local = generator.costmap(&view.rgb, &view.valid, &ctx)?;
                t[1].push(ms(t0));
                let t0 = Instant::now();
                global.observe(&world, &renderer, &pose, &local, None);
                t[2].push(ms(t0));
            }
            let t0 = Instant::now();
            let plan = window.plan_observed(&mut planner, &mut global, cell, goal, steps == 1)?;
            t[3].push(ms(t0));
            searches.push((planner.stats(), plan.cost));
            let stop = advance_index(&plan.path, 0, sim.advance_m / res);
            cell = plan.path[stop];
            let look = advance_index(&plan.path, stop, sim.lookahead_m / res);
            if look > stop {
                yaw = heading(cell, plan.path[look]);
            }
        }
    }
    let mut figures: Vec<Figure> = ["render", "costmap", "observe", "plan"]
        .iter()
        .zip(&t)
        .map(|(name, times)| Figure::new(format!("eval/step-{name}"), times))
        .collect();
    // The first replan of a run searches the emptiest map: the one the bound helps least.
    if let (Some(plan), Some((stats, cost))) = (figures.last_mut(), searches.first()) {
        let note = search_note(stats, *cost, window.height * window.width);
        *plan = plan.clone().with_note(format!("first replan {note}"));
    }
    Ok(figures)
}

/// Rendering one BEV view (camera homography, footprint blur) from a 1024 x 1024 world.
pub fn bev_render(samples: usize) -> Result<Figure> {
    use pacer_data::{BevCamera, BevRenderer};
    let world = bench_world()?;
    let renderer = BevRenderer::new(&BevCamera::default())?;
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let poses = (0..16)
        .map(|_| renderer.random_pose(&world, &mut rng))
        .collect::<std::result::Result<Vec<_>, _>>()?;
    let mut i = 0;
    let times = time_ms(2, samples, || {
        renderer.render(&world, &poses[i % poses.len()])?;
        i += 1;
        Ok(())
    })?;
    Ok(Figure::new("bev/128x256", &times).per_call(1.0, "views/s"))
}

/// The ground-plane warp of one 1280 x 720 camera frame into the 256 x 128 BEV, one thread
/// (the lookup table built once beforehand, not timed): a 90-degree, lightly distorted camera
/// at the training camera's height and pitch.
pub fn camera_warp(samples: usize) -> Result<Figure> {
    use pacer_data::camera::{Camera, GroundWarp};
    let cam = Camera::from_yaml(
        "image_width: 1280\nimage_height: 720\n\
         camera_matrix: {data: [640.0, 0.0, 639.5, 0.0, 640.0, 359.5, 0.0, 0.0, 1.0]}\n\
         distortion_model: plumb_bob\n\
         distortion_coefficients: {data: [-0.05, 0.01, 0.0, 0.0, 0.0]}\n\
         camera_pose: {height: 0.75, rpy_deg: [0.0, 30.0, 0.0]}\n",
    )
    .map_err(pacer_data::DataError::from)?;
    let t0 = Instant::now();
    let warp = GroundWarp::new(&cam, &pacer_data::footprint::Footprint::PACER)
        .map_err(pacer_data::DataError::from)?;
    let build_ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let frame = RgbImage::from_fn(1280, 720, |_, _| {
        Rgb([rng.random(), rng.random(), rng.random()])
    });
    let times = time_ms(3, samples, || {
        warp.warp(&frame).map_err(pacer_data::DataError::from)?;
        Ok(())
    })?;
    Ok(Figure::new("camera/warp-1280x720", &times)
        .per_call(1.0, "frames/s")
        .with_note(format!(
            "{:.1} % of the footprint seen, {} taps, table built in {build_ms:.0} ms",
            100.0 * warp.coverage(),
            warp.tap_count()
        )))
}

/// One frame of a U-Net config through the fast path with random weights: (load seconds,
/// latency figure). Run it in a child process to read its peak RSS alone.
pub fn unet_fast_frame(cfg: &UnetConfig, threads: usize, samples: usize) -> Result<Figure> {
    let model = ModelConfig::Unet(cfg.clone());
    let t0 = Instant::now();
    let fast = FastGenerator::random(&model, 7, threads)?;
    let load_s = t0.elapsed().as_secs_f64();
    let frame = Frame::new(cfg.n_pairs, 2)?;
    let enc = fast.encode_context(&frame.context)?;
    let times = time_ms(1, samples, || {
        fast.costmap(&frame.bev, &frame.valid, &enc)?;
        Ok(())
    })?;
    let macs = flops::macs(
        &model,
        BEV_HEIGHT,
        BEV_WIDTH,
        cfg.n_pairs,
        [PATCH_SIZE, PATCH_SIZE],
    );
    let f = Figure::new(format!("unet-paper/fast/{threads}t/cached"), &times);
    let note = format!(
        "{} params, {:.1} GMAC/frame, {:.1} GFLOP/s, built in {load_s:.1} s",
        cfg.param_count(),
        macs.bev / 1e9,
        2.0 * macs.bev / (f.median_ms * 1e-3) / 1e9
    );
    Ok(f.with_note(note))
}

/// One frame of a U-Net config through burn on `dev` with its own random initialisation.
pub fn unet_burn_frame(cfg: &UnetConfig, samples: usize, dev: &Device) -> Result<Figure> {
    let model = ModelConfig::Unet(cfg.clone());
    let net = model.init(dev)?;
    let gen = CostmapGenerator::new(net, model, dev.clone());
    let frame = Frame::new(cfg.n_pairs, 2)?;
    let times = time_ms(1, samples, || {
        gen.costmap(&frame.bev, &frame.valid, &frame.context)?;
        Ok(())
    })?;
    Ok(Figure::new("unet-paper/burn/uncached", &times))
}

/// `frames` cached-context frames of the default model's fast path: for the peak RSS of a
/// child process, and as a profiling target (`pacer bench --child loop-fast-1`).
pub fn fast_rss(dir: &Path, threads: usize, frames: usize) -> Result<Figure> {
    let fast = FastGenerator::load_with_threads(dir, threads)?;
    let frame = Frame::new(3, 1)?;
    let enc = fast.encode_context(&frame.context)?;
    let times = time_ms(2, frames, || {
        fast.costmap(&frame.bev, &frame.valid, &enc)?;
        Ok(())
    })?;
    Ok(Figure::new(format!("rss/fast/{threads}t"), &times))
}

/// `frames` context encodings of the default model's fast path on 1 thread, the part an
/// uncached frame adds: a profiling target (`pacer bench --child loop-encode-1`).
pub fn fast_encode_loop(dir: &Path, frames: usize) -> Result<Figure> {
    let fast = FastGenerator::load_with_threads(dir, 1)?;
    let frame = Frame::new(3, 1)?;
    let times = time_ms(2, frames, || {
        fast.encode_context(&frame.context)?;
        Ok(())
    })?;
    Ok(Figure::new("encode/fast/1t", &times))
}

/// Peak RSS of the default model's burn path on `dev` after a few frames (for a child
/// process).
pub fn burn_rss(dir: &Path, dev: &Device) -> Result<Figure> {
    let burn = CostmapGenerator::load(dir, dev)?;
    let frame = Frame::new(3, 1)?;
    let times = time_ms(2, 10, || {
        burn.costmap(&frame.bev, &frame.valid, &frame.context)?;
        Ok(())
    })?;
    Ok(Figure::new("rss/burn", &times))
}

/// Writes what the PyTorch reference needs into `dir`: the model (`config.json`,
/// `model.safetensors`), `io.safetensors` (the frame's `bev` `[1,3,H,W]`, `mask`, `context`
/// `[1,P,2,3,h,w]`, `pair_mask`, and the logits of both paths, `logits_burn` and
/// `logits_fast`, `[1,1,H,W]`), and the training batch shape.
pub fn dump(model_dir: &Path, frame: &Frame, dir: &Path, dev: &Device) -> Result<()> {
    let io = |e: std::io::Error| BenchError::Other(format!("{}: {e}", dir.display()));
    std::fs::create_dir_all(dir).map_err(io)?;
    let (w_src, c_src) = pacer_model::model_paths(model_dir);
    std::fs::copy(&w_src, dir.join("model.safetensors")).map_err(io)?;
    std::fs::copy(&c_src, dir.join("config.json")).map_err(io)?;
    let raw = frame.raw()?;
    let (model, _) = pacer_model::load_model(model_dir, dev)?;
    let input = ModelInput::from_raw(raw.clone(), dev)?;
    let burn: Vec<f32> = model
        .forward(&input)
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| BenchError::Other(format!("{e:?}")))?;
    let fast = FastGenerator::load(model_dir)?.logits(&raw)?;
    let [h, w] = raw.bev_size;
    let [ph, pw] = raw.patch_size;
    let p = raw.n_pairs;
    let pm = raw.pair_mask.clone().unwrap_or_else(|| vec![1.0; p]);
    let tensors: Vec<(&str, Vec<usize>, &[f32])> = vec![
        ("bev", vec![1, 3, h, w], &raw.bev),
        ("mask", vec![1, 1, h, w], &raw.mask),
        ("context", vec![1, p, 2, 3, ph, pw], &raw.context),
        ("pair_mask", vec![1, p], &pm),
        ("logits_burn", vec![1, 1, h, w], &burn),
        ("logits_fast", vec![1, 1, h, w], &fast),
    ];
    let bytes: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .into_iter()
        .map(|(n, s, v)| {
            (
                n.to_string(),
                s,
                v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            )
        })
        .collect();
    let views = bytes
        .iter()
        .map(|(n, s, b)| {
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b)
                .map(|v| (n.clone(), v))
                .map_err(|e| BenchError::Other(e.to_string()))
        })
        .collect::<Result<Vec<_>>>()?;
    let data =
        safetensors::serialize(views, &None).map_err(|e| BenchError::Other(e.to_string()))?;
    std::fs::write(dir.join("io.safetensors"), data).map_err(io)?;
    Ok(())
}
