//! `pacer demo`: the shipped model on a held-out campus view, with a realistic and an
//! inverted preference context, both costmaps and their A* paths side by side.

use std::path::PathBuf;

use anyhow::Context;
use pacer_eval::demo::{self, DemoConfig};
use pacer_model::{bundled_model_dir, load_costmap_model};

use pacer_model::Inference;

/// Arguments of `pacer demo`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Output directory.
    #[arg(long, default_value = "demo_out")]
    pub out: PathBuf,
    /// Scenario seed (another held-out world and view).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Model directory; default: the shipped weights.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Network implementation: `fast` (the CPU inference path) or `burn` (the reference).
    #[arg(long, value_enum, default_value = "fast")]
    pub inference: Inference,
    /// Terrain folder; default: the shipped data/terrain.
    #[arg(long)]
    pub terrain: Option<PathBuf>,
    /// Planner weight of terrain cost against path length.
    #[arg(long, default_value_t = pacer_plan::DEFAULT_LAMBDA,
          value_parser = super::plan::parse_weight, allow_negative_numbers = true)]
    pub lambda: f32,
}

/// Runs `pacer demo`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let model_dir = args.model.clone().unwrap_or_else(bundled_model_dir);
    let gen = load_costmap_model(&model_dir, args.inference, &burn::prelude::Device::flex())
        .with_context(|| format!("{}: cannot load the model", model_dir.display()))?;
    super::check_writable_dir(&args.out, "--out")?;
    let terrain = args
        .terrain
        .clone()
        .unwrap_or_else(pacer_core::terrain::bundled_terrain_dir);
    let cfg = DemoConfig {
        seed: args.seed,
        planner: pacer_plan::PlannerConfig {
            lambda: args.lambda,
            ..Default::default()
        },
        ..DemoConfig::default()
    };
    let result = demo::run(gen.as_ref(), &terrain, &cfg)?;
    let written = demo::write(&result, &args.out)?;
    say!(
        "held-out campus view with terrains: {}",
        result.example.terrains.join(", ")
    );
    for side in &result.sides {
        let pairs: Vec<String> = side
            .pairs
            .iter()
            .map(|(a, b)| format!("{a} > {b}"))
            .collect();
        say!(
            "{:>9} context [{}]: path {:.0} cells, cost {:.1}",
            side.name,
            pairs.join(", "),
            side.plan.length_cells,
            side.plan.cost
        );
    }
    if let Some(rho) = result.spearman {
        say!("per-pixel Spearman correlation, realistic vs inverted: {rho:.3}");
    }
    say!(
        "inference: {:.1} ms for both costmaps (set-up {:.1} s)",
        result.inference_s * 1e3,
        result.setup_s
    );
    for p in written {
        say!("wrote {}", p.display());
    }
    Ok(())
}
