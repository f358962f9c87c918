//! `pacer train`: three-phase training with checkpoints and resume.

use std::path::PathBuf;

use anyhow::Context;
use pacer_train::{Preset, RunOptions, TrainConfig};

/// Arguments of `pacer train`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Run directory: config, checkpoints, metrics.csv, curves.png, per-phase weights.
    #[arg(long, default_value = "runs/default")]
    pub run: PathBuf,
    /// Start from a preset. Default: `default`.
    #[arg(long, value_enum, conflicts_with = "config")]
    pub preset: Option<Preset>,
    /// Start from a TOML config file instead of a preset.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override a config value, e.g. `--set batch_size=8 --set phases.0.steps=100`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Continue the run in `--run` from its newest checkpoint, with the run's own config
    /// (`RUN/train.toml`; so not with --preset, --config or --set).
    #[arg(long, conflicts_with_all = ["preset", "config", "overrides"])]
    pub resume: bool,
    /// Stop after this many steps in this invocation (resume later with --resume).
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// Terrain folder (campus/ + novel/ layout); default: the shipped data/terrain.
    #[arg(long)]
    pub terrain: Option<PathBuf>,
    /// Print the effective config as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Instead of training, score these weights (a model directory) on the run's held-out
    /// validation set, per dataset, and print JSON.
    #[arg(long, value_name = "MODEL_DIR")]
    pub validate: Vec<PathBuf>,
}

/// Runs `pacer train`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let stored = args.run.join("train.toml");
    let cfg = if args.resume {
        if !stored.is_file() {
            anyhow::bail!(
                "no run to resume: {} has no train.toml (start the run without --resume)",
                args.run.display()
            );
        }
        TrainConfig::load(&stored)?
    } else {
        let base = match &args.config {
            Some(p) => TrainConfig::load(p)?,
            None => args.preset.unwrap_or(Preset::Default).config(),
        };
        base.with_overrides(&args.overrides)?
    };
    if args.print_config {
        say_inline!("{}", cfg.to_toml()?);
        return Ok(());
    }
    // Models to score are loaded before the (seconds-long) data build, so a broken one is
    // reported at once.
    let device = burn::prelude::Device::flex();
    let to_validate = args
        .validate
        .iter()
        .map(|dir| {
            pacer_model::load_model(dir, &device)
                .map(|(m, _)| (dir.clone(), m))
                .with_context(|| format!("{}: cannot load the model", dir.display()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let terrain = args
        .terrain
        .clone()
        .unwrap_or_else(pacer_core::terrain::bundled_terrain_dir);
    let data = pacer_train::data_setup::TrainingData::build(&cfg, &terrain)
        .with_context(|| format!("building training data from {}", terrain.display()))?;
    if !to_validate.is_empty() {
        return validate(&to_validate, &cfg, &data, &device);
    }
    if args.resume {
        let total = cfg.total_steps();
        match pacer_train::checkpoint::resume_point(&args.run)? {
            Some(meta) => say!(
                "resumed from step {} of {total} ({})",
                meta.step,
                args.run.display()
            ),
            None => say!(
                "resumed from step 0 of {total}: {} has no checkpoint yet",
                args.run.display()
            ),
        }
    }
    let opts = RunOptions {
        run_dir: args.run.clone(),
        resume: args.resume,
        device: burn::prelude::Device::flex(),
        stop_after: args.max_steps,
        keep_checkpoints: 2,
        split_version: data.split_version.clone(),
    };
    let bar = super::bar::Bar::new("steps");
    let summary = pacer_train::train(
        &cfg,
        data.engine.clone(),
        &data.validation,
        &opts,
        &mut |p| bar.report(p),
    )?;
    bar.finish();
    say!(
        "{} at step {}/{} ({:.0} s in total); run directory {}",
        if summary.finished {
            "finished"
        } else {
            "stopped"
        },
        summary.steps,
        cfg.total_steps(),
        summary.wall_s,
        args.run.display()
    );
    if let Some(v) = summary.last_val {
        say!(
            "last validation: BCE {:.4}, margin ranking error {:.4}, NC1 {:.4}",
            v.overall.bce,
            v.overall.ranking.mre,
            v.overall.ranking.nc1
        );
    }
    Ok(())
}

/// Scores model directories on the validation set and prints one JSON object per model.
fn validate(
    models: &[(PathBuf, pacer_model::PacerModel)],
    cfg: &TrainConfig,
    data: &pacer_train::data_setup::TrainingData,
    device: &burn::prelude::Device,
) -> anyhow::Result<()> {
    for (dir, model) in models {
        let lg = pacer_train::validate::logits(model, &data.validation, cfg.batch_size, device)?;
        let report = pacer_train::validate::score(&data.validation, &lg, cfg.data.val_points);
        let json = serde_json::json!({"model": dir.display().to_string(), "report": report});
        say!("{json}");
    }
    Ok(())
}
