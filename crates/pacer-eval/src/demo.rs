//! The demo scenario: a held-out campus world, one view with at least three terrains, the
//! realistic preference context (D_real's ordering, patches cut from views of that world) and
//! the same pairs inverted; both costmaps and the A* paths planned on them, side by side.

use std::path::{Path, PathBuf};
use std::time::Instant;

use image::RgbImage;
use pacer_core::colormap::heatmap_image;
use pacer_core::figure::{hstack_captioned, upscale, vstack};
use pacer_core::{Cell, Costmap, PreferenceContext, TerrainLibrary};
use pacer_data::demo::DemoScene;
pub use pacer_data::demo::{bev_endpoints, DEMO_WORLD_SEED};
use pacer_data::Example;
use pacer_model::CostmapModel;
use pacer_plan::{draw_path, PathStyle, Plan, PlannerConfig};

use crate::error::{EvalError, Result};

/// Demo settings.
#[derive(Debug, Clone)]
pub struct DemoConfig {
    /// Scenario seed (world layout and the view).
    pub seed: u64,
    /// Context pairs.
    pub pairs: usize,
    /// World side in pixels.
    pub world_size: usize,
    /// Planner settings.
    pub planner: PlannerConfig,
}

impl Default for DemoConfig {
    fn default() -> Self {
        let scene = DemoScene::default();
        DemoConfig {
            seed: scene.seed,
            pairs: scene.pairs,
            world_size: scene.world_size,
            planner: PlannerConfig::default(),
        }
    }
}

impl DemoConfig {
    /// The view and context part of the settings.
    pub fn scene(&self) -> DemoScene {
        DemoScene {
            seed: self.seed,
            pairs: self.pairs,
            world_size: self.world_size,
        }
    }
}

/// One side of the demo (realistic or inverted).
#[derive(Debug, Clone)]
pub struct DemoSide {
    /// `realistic` or `inverted`.
    pub name: &'static str,
    /// The context given to the network.
    pub context: PreferenceContext,
    /// Terrain names of each pair `(preferred, other)`.
    pub pairs: Vec<(String, String)>,
    /// The network's costmap.
    pub costmap: Costmap,
    /// A* from the robot to the far edge.
    pub plan: Plan,
}

/// Everything the demo made.
#[derive(Debug, Clone)]
pub struct DemoResult {
    /// The example the view came from (BEV, mask, labels, realistic target).
    pub example: Example,
    /// Realistic, then inverted.
    pub sides: Vec<DemoSide>,
    /// Start and goal cells of the plans.
    pub endpoints: (Cell, Cell),
    /// Wall time of one batched inference of both contexts, seconds.
    pub inference_s: f64,
    /// Wall time of scenario set-up (world, banks), seconds.
    pub setup_s: f64,
    /// Per-pixel Spearman correlation of the realistic and the inverted costmap (strongly
    /// negative when the network follows the context; `None` if a costmap is constant).
    pub spearman: Option<f64>,
}

/// Runs the demo scenario with `generator` on textures from `terrain`.
pub fn run(generator: &dyn CostmapModel, terrain: &Path, cfg: &DemoConfig) -> Result<DemoResult> {
    let t0 = Instant::now();
    let lib = TerrainLibrary::load(terrain)?;
    let example = demo_example(&lib, cfg)?;
    let setup_s = t0.elapsed().as_secs_f64();
    let (w, h) = example.dimensions();
    let (w, h) = (w as usize, h as usize);
    let realistic = example.context.clone();
    let inverted = realistic.inverted();
    let t1 = Instant::now();
    let maps = generator.costmaps(&example.bev, &example.valid, &[&realistic, &inverted])?;
    let inference_s = t1.elapsed().as_secs_f64();
    let (start, goal) = bev_endpoints(&example.valid, h, w).ok_or_else(|| {
        EvalError::Scenario("the BEV has no valid cell to start or end at".into())
    })?;
    let mut planner = pacer_plan::Planner::new(cfg.planner)?;
    let mut sides = Vec::new();
    for ((name, ctx), map) in [("realistic", realistic), ("inverted", inverted)]
        .into_iter()
        .zip(maps)
    {
        let plan = planner.plan(&map, start, goal)?;
        let pairs = if name == "realistic" {
            example.pairs.clone()
        } else {
            example
                .pairs
                .iter()
                .map(|(a, b)| (b.clone(), a.clone()))
                .collect()
        };
        sides.push(DemoSide {
            name,
            context: ctx,
            pairs,
            costmap: map,
            plan,
        });
    }
    let spearman = pacer_core::metrics::costmap_spearman(&sides[0].costmap, &sides[1].costmap);
    Ok(DemoResult {
        spearman,
        example,
        sides,
        endpoints: (start, goal),
        inference_s,
        setup_s,
    })
}

/// The demo's view of the held-out world of `cfg.seed` and its realistic context
/// ([`pacer_data::demo::demo_example`]). The studio's "view from a world" is this.
pub fn demo_example(lib: &TerrainLibrary, cfg: &DemoConfig) -> Result<Example> {
    Ok(pacer_data::demo::demo_example(lib, &cfg.scene())?)
}

/// Non-overlapping `side` x `side` blocks of a view that are wholly valid and wholly one
/// terrain, by terrain label, most blocks first (`[x, y]` top-left corners, scanned in steps of
/// 4 px): where a test or a demo can cut a patch of one known terrain.
pub fn pure_blocks(e: &Example, side: u32) -> Vec<(u16, Vec<[u32; 2]>)> {
    let (w, h) = e.dimensions();
    let at = |x: u32, y: u32| (y * w + x) as usize;
    let mut by_label: std::collections::BTreeMap<u16, Vec<[u32; 2]>> = Default::default();
    for y in (0..=h.saturating_sub(side)).step_by(4) {
        for x in (0..=w.saturating_sub(side)).step_by(4) {
            let l = e.labels[at(x, y)];
            let pure = (y..y + side)
                .all(|yy| (x..x + side).all(|xx| e.valid[at(xx, yy)] && e.labels[at(xx, yy)] == l));
            if !pure {
                continue;
            }
            let blocks = by_label.entry(l).or_default();
            if blocks
                .iter()
                .all(|b| b[0].abs_diff(x) >= side || b[1].abs_diff(y) >= side)
            {
                blocks.push([x, y]);
            }
        }
    }
    let mut out: Vec<(u16, Vec<[u32; 2]>)> = by_label.into_iter().collect();
    out.sort_by_key(|(_, b)| std::cmp::Reverse(b.len()));
    out
}

/// The context as an image: pairs side by side, preferred patch on top, scaled up.
pub fn context_image(ctx: &PreferenceContext, scale: u32) -> RgbImage {
    let (pw, ph) = ctx.patch_size();
    let gap = 4;
    let n = ctx.len() as u32;
    let mut out = RgbImage::from_pixel(
        n * (pw + gap) + gap,
        2 * ph + 3 * gap,
        image::Rgb([255, 255, 255]),
    );
    for (k, pair) in ctx.pairs().iter().enumerate() {
        let x = i64::from(gap + k as u32 * (pw + gap));
        image::imageops::overlay(&mut out, &pair.preferred.image, x, i64::from(gap));
        image::imageops::overlay(&mut out, &pair.other.image, x, i64::from(2 * gap + ph));
    }
    upscale(&out, scale)
}

/// The demo figure: one row per side, (context | BEV with path | costmap with path).
pub fn figure(result: &DemoResult) -> RgbImage {
    let ex = &result.example;
    let (w, h) = ex.dimensions();
    let grey = image::Rgb([128, 128, 128]);
    let mut bev = ex.bev.clone();
    for (i, &v) in ex.valid.iter().enumerate() {
        if !v {
            bev.put_pixel(i as u32 % w, i as u32 / w, grey);
        }
    }
    let scale = 2;
    let rows: Vec<RgbImage> = result
        .sides
        .iter()
        .map(|side| {
            let mut cm = upscale(&heatmap_image(&side.costmap), scale);
            let grid = (h as usize, w as usize);
            draw_path(&mut cm, grid, &side.plan.path, &PathStyle::default());
            let mut b = upscale(&bev, scale);
            draw_path(&mut b, grid, &side.plan.path, &PathStyle::default());
            let ctx = context_image(&side.context, 2);
            let pairs: Vec<String> = side
                .pairs
                .iter()
                .map(|(a, b)| format!("{a} > {b}"))
                .collect();
            let panels = hstack_captioned(
                &[
                    (&ctx, "context (top preferred)"),
                    (&b, "BEV and A* path"),
                    (&cm, "costmap (dark = cheap)"),
                ],
                8,
                18,
            );
            let mut title = RgbImage::from_pixel(panels.width(), 26, image::Rgb([255, 255, 255]));
            pacer_core::figure::draw_text(
                &mut title,
                &format!("{}: {}", side.name, pairs.join(", ")),
                8,
                4,
                18.0,
                image::Rgb([0, 0, 0]),
            );
            vstack(&[title, panels], 0)
        })
        .collect();
    vstack(&rows, 4)
}

/// Writes the demo's files into `out` as one set (all replaced, or none if any cannot be
/// written); returns their paths.
pub fn write(result: &DemoResult, out: &Path) -> Result<Vec<PathBuf>> {
    use pacer_core::png_bytes;
    let mut files: Vec<(PathBuf, Vec<u8>)> = vec![
        (out.join("demo.png"), png_bytes(&figure(result))?),
        (out.join("bev.png"), png_bytes(&result.example.bev)?),
    ];
    for side in &result.sides {
        let stem = format!("costmap_{}", side.name);
        let (yaml, pgm) = side.costmap.nav2_bytes(&format!("{stem}.pgm"))?;
        files.push((
            out.join(format!("{stem}.png")),
            png_bytes(&pacer_core::colormap::heatmap_image(&side.costmap))?,
        ));
        files.push((out.join(format!("{stem}.npy")), side.costmap.npy_bytes()?));
        files.push((out.join(format!("{stem}.pgm")), pgm));
        files.push((out.join(format!("{stem}.yaml")), yaml));
        let json =
            serde_json::to_string(&side.plan).map_err(|e| EvalError::Scenario(e.to_string()))?;
        files.push((
            out.join(format!("path_{}.json", side.name)),
            json.into_bytes(),
        ));
    }
    pacer_core::atomic::atomic_write_set(&files)?;
    Ok(files.into_iter().map(|(p, _)| p).collect())
}
