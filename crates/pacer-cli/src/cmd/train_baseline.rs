//! `pacer train-baseline classifier|sterling`: trains one of the paper's baselines on
//! rendered campus worlds and writes its weights folder (config.json, model.safetensors,
//! train.json).

use std::path::PathBuf;

use anyhow::Context;
use pacer_baselines::train::{
    save_classifier_run, save_sterling_run, train_classifier, train_sterling, ClassifierData,
    ClassifierTrainConfig, SterlingData, SterlingTrainConfig,
};

/// Which baseline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Baseline {
    /// Patch classifier over the campus classes (costs from a label ordering).
    Classifier,
    /// STERLING-style VICReg patch encoder (utility head fitted per preference).
    Sterling,
}

/// Arguments of `pacer train-baseline`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The baseline to train.
    #[arg(value_enum)]
    pub baseline: Baseline,
    /// Output folder for the weights (e.g. models/baselines/classifier).
    #[arg(long)]
    pub out: PathBuf,
    /// Optimiser steps (default: classifier 3000, sterling 2000).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Seed of worlds, weights and batches.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Terrain folder (campus/ + novel/ layout); default: the shipped data/terrain.
    #[arg(long)]
    pub terrain: Option<PathBuf>,
}

/// Runs `pacer train-baseline`.
pub fn run(args: Args) -> anyhow::Result<()> {
    super::check_writable_dir(&args.out, "--out")?;
    if args.steps == Some(0) {
        anyhow::bail!("--steps 0: a baseline needs at least one optimiser step");
    }
    let terrain = args
        .terrain
        .clone()
        .unwrap_or_else(pacer_core::terrain::bundled_terrain_dir);
    let device = burn::prelude::Device::flex();
    let started = std::time::Instant::now();
    match args.baseline {
        Baseline::Classifier => {
            let mut cfg = ClassifierTrainConfig {
                seed: args.seed,
                ..ClassifierTrainConfig::default()
            };
            if let Some(s) = args.steps {
                cfg.steps = s;
            }
            eprintln!("rendering campus worlds and cutting patch banks...");
            let data = ClassifierData::build(&terrain, &cfg)
                .with_context(|| format!("building banks from {}", terrain.display()))?;
            let bar = super::bar::Bar::new("steps");
            let (model, report) = train_classifier(&cfg, &data, &device, &mut |p| bar.report(p))?;
            bar.finish();
            save_classifier_run(&args.out, &model, &report)
                .with_context(|| format!("writing {}", args.out.display()))?;
            say!(
                "classifier: {} classes, held-out accuracy {:.3} on {} patches (chance {:.3}); \
                 training {:.0} s, {:.0} s in all; weights in {}",
                report.classes.len(),
                report.val_accuracy,
                report.val_patches,
                report.chance,
                report.wall_s,
                started.elapsed().as_secs_f64(),
                args.out.display()
            );
        }
        Baseline::Sterling => {
            let mut cfg = SterlingTrainConfig {
                seed: args.seed,
                ..SterlingTrainConfig::default()
            };
            if let Some(s) = args.steps {
                cfg.steps = s;
            }
            eprintln!("rendering campus worlds and cutting view pairs...");
            let data = SterlingData::build(&terrain, &cfg)
                .with_context(|| format!("building view pairs from {}", terrain.display()))?;
            let bar = super::bar::Bar::new("steps");
            let (model, report) = train_sterling(&cfg, &data, &device, &mut |p| bar.report(p))?;
            bar.finish();
            save_sterling_run(&args.out, &model, &report)
                .with_context(|| format!("writing {}", args.out.display()))?;
            say!(
                "sterling: held-out VICReg loss {:.3} -> {:.3} on {} pairs; cluster purity {} \
                 (k = {}); training {:.0} s, {:.0} s in all; weights in {}",
                report.val_before.loss,
                report.val_after.loss,
                data.val.len(),
                report
                    .val_cluster_purity
                    .map_or_else(|| "n/a".to_owned(), |p| format!("{p:.3}")),
                report
                    .val_k
                    .map_or_else(|| "n/a".to_owned(), |k| k.to_string()),
                report.wall_s,
                started.elapsed().as_secs_f64(),
                args.out.display()
            );
        }
    }
    Ok(())
}
