//! `pacer eval`: the navigation benchmark of the paper's section VI (issue #5): simulated
//! deployments on held-out aerial worlds, tier shares and regret per method, margin ranking
//! error per model; JSON, a Markdown report with the paper's tables, path figures.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use pacer_core::{TerrainGroup, TerrainLibrary};
use pacer_data::{Ordering, Split, TerrainSplits};
use pacer_eval::baselines::{ClassifierMethod, SterlingMethod};
use pacer_eval::scenario::Orderings;
use pacer_eval::suite::{run_suite, SimMode, SuiteConfig, SuiteKind};
use pacer_eval::{figures, report, CostmapMethod, Inference, PacerMethod};
use pacer_model::{bundled_model_dir, Readout};

use pacer_eval::sim::Replanning;

/// Arguments of `pacer eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Suite size.
    #[arg(long, value_enum, default_value = "quick")]
    pub suite: SuiteKind,
    /// Terrain folder (`campus/` + `novel/` layout); default: the shipped data/terrain.
    #[arg(long)]
    pub terrain: Option<PathBuf>,
    /// Textures of the unseen worlds: `test` (the unseen-test kinds) or `all` (every novel
    /// kind of the folder).
    #[arg(long, default_value = "test")]
    pub split: Split,
    /// Model directory; repeat for several (the first is the headline model, every one gets
    /// ablation rows). Default: the shipped weights.
    #[arg(long)]
    pub model: Vec<PathBuf>,
    /// Write the JSON results here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the Markdown report here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Write path figures into this folder.
    #[arg(long)]
    pub figures: Option<PathBuf>,
    /// Suite seed (other worlds, pairs and contexts).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Simulation mode.
    #[arg(long, value_enum, default_value = "receding")]
    pub mode: SimMode,
    /// Realistic ordering of the campus (seen) terrains, YAML; default: the tiers of the
    /// terrain folder's terrains.yaml.
    #[arg(long)]
    pub seen_ordering: Option<PathBuf>,
    /// Realistic ordering of the novel (unseen) terrains, YAML; default: the tiers of the
    /// terrain folder's terrains.yaml.
    #[arg(long)]
    pub unseen_ordering: Option<PathBuf>,
    /// Network implementation: `fast` (the CPU inference path) or `burn` (the reference).
    #[arg(long, value_enum, default_value = "fast")]
    pub inference: Inference,
    /// How costs are read out of each model: `network` (as trained) or `pairs` (named
    /// terrains cost what the context's pairs imply; fast path only). Repeat for rows of
    /// both, named `pacer:NAME` and `pacer:NAME+pairs`.
    #[arg(long, value_enum, default_values_t = [Readout::Network])]
    pub readout: Vec<Readout>,
    /// Planner weight of terrain cost against path length.
    #[arg(long, default_value_t = pacer_plan::DEFAULT_LAMBDA)]
    pub lambda: f32,
    /// How the robot replans each step (receding mode).
    #[arg(long, value_enum, default_value = "astar")]
    pub replanning: Replanning,
    /// Semantic-classifier baseline weights; default: the shipped ones, when present.
    #[arg(long)]
    pub classifier: Option<PathBuf>,
    /// STERLING baseline weights; default: the shipped ones, when present.
    #[arg(long)]
    pub sterling: Option<PathBuf>,
    /// Leave the baselines out (PACER and Ground Truth only).
    #[arg(long)]
    pub no_baselines: bool,
}

/// The baselines to run: given folders (which must exist), else the shipped ones if present.
fn baselines(
    args: &Args,
    device: &burn::prelude::Device,
) -> anyhow::Result<Vec<Box<dyn CostmapMethod>>> {
    let mut out: Vec<Box<dyn CostmapMethod>> = Vec::new();
    if args.no_baselines {
        return Ok(out);
    }
    let pick = |given: &Option<PathBuf>, name: &str| -> anyhow::Result<Option<PathBuf>> {
        match given {
            Some(p) if !p.exists() => {
                anyhow::bail!("{name} baseline {} does not exist", p.display())
            }
            Some(p) => Ok(Some(p.clone())),
            None => {
                let d = pacer_baselines::bundled_dir(name);
                Ok(d.join("model.safetensors").exists().then_some(d))
            }
        }
    };
    if let Some(d) = pick(&args.classifier, "classifier")? {
        let m = ClassifierMethod::load(&d, device)
            .with_context(|| format!("{}: cannot load the classifier", d.display()))?;
        out.push(Box::new(m));
    }
    if let Some(d) = pick(&args.sterling, "sterling")? {
        let m = SterlingMethod::load(&d, device, args.seed)
            .with_context(|| format!("{}: cannot load STERLING", d.display()))?;
        out.push(Box::new(m));
    }
    Ok(out)
}

/// Checks, before the minutes of the suite, that every output path can be written: the
/// parent folders of `--json` and `--report` are created and take a file, the path is not a
/// folder, and the `--figures` folder is created and takes a file.
fn preflight_outputs(args: &Args) -> anyhow::Result<()> {
    for (flag, path) in [("--json", &args.json), ("--report", &args.report)] {
        let Some(p) = path else { continue };
        if p.is_dir() {
            anyhow::bail!("{flag} {} is a folder; expected a file path", p.display());
        }
        let parent = match p.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        super::writable_dir(parent)
            .with_context(|| format!("{flag} {}: cannot write there", p.display()))?;
    }
    if let Some(dir) = &args.figures {
        super::writable_dir(dir)
            .with_context(|| format!("--figures {}: cannot write there", dir.display()))?;
    }
    Ok(())
}

/// Checks up front that the terrain folder can make the suite's worlds: each environment
/// needs two terrains of different cost under its ordering, or no start/goal pair can cross
/// two cost tiers.
fn check_terrain(
    terrain: &Path,
    lib: &TerrainLibrary,
    split: Split,
    orderings: &Orderings,
) -> anyhow::Result<()> {
    let splits = TerrainSplits::new(lib);
    let envs = [
        (
            "seen",
            TerrainGroup::Campus,
            Split::Test,
            &orderings.seen,
            "classes",
        ),
        (
            "unseen",
            TerrainGroup::Novel,
            split,
            &orderings.unseen,
            "kinds",
        ),
    ];
    for (env, group, split, ordering, what) in envs {
        let names: Vec<&str> = splits
            .classes(lib, group, split)
            .iter()
            .map(|c| c.name.as_str())
            .collect();
        let dir = terrain.join(group.dir_name());
        let which = match group {
            TerrainGroup::Campus => String::new(),
            TerrainGroup::Novel => format!(" of the `{split}` split"),
        };
        if names.len() < 2 {
            anyhow::bail!(
                "terrain folder {}: the {env} worlds need at least 2 {} {what}{which} (start/goal \
                 pairs must cross two cost tiers), found {}{}; add textures under {}",
                terrain.display(),
                group.dir_name(),
                names.len(),
                if names.is_empty() {
                    String::new()
                } else {
                    format!(": {}", names.join(", "))
                },
                dir.display()
            );
        }
        // Terrains missing from the ordering are reported, with the flag, when a world uses
        // them; here only whether the ordered ones differ at all.
        if names.iter().all(|n| ordering.contains(n)) {
            let levels = ordering
                .restrict(|n| names.contains(&n))
                .map_or(0, |o| o.num_tiers());
            if levels < 2 {
                anyhow::bail!(
                    "terrain folder {}: its {} {what}{which} ({}) are all tied in the {env} \
                     ordering, so no start/goal pair crosses two cost tiers; add a terrain of \
                     another cost under {}, give them different tiers in {}, or pass \
                     --{env}-ordering",
                    terrain.display(),
                    group.dir_name(),
                    names.join(", "),
                    dir.display(),
                    terrain.join(pacer_core::TERRAIN_META_FILE).display()
                );
            }
        }
    }
    Ok(())
}

/// Runs `pacer eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let t0 = Instant::now();
    preflight_outputs(&args)?;
    let mut cfg = SuiteConfig::preset(args.suite, args.seed);
    cfg.scenario.split = args.split;
    cfg.mode = args.mode;
    cfg.sim.lambda = args.lambda;
    cfg.sim.replanning = args.replanning;
    let terrain = args
        .terrain
        .clone()
        .unwrap_or_else(pacer_core::terrain::bundled_terrain_dir);
    let lib = TerrainLibrary::load(&terrain)?;
    // A group with no class has no tiers; check_terrain below names what is missing.
    let mut orderings = Orderings::default();
    if let Ok(o) = Ordering::realistic_of(&lib.meta, TerrainGroup::Campus) {
        orderings.seen = o;
    }
    if let Ok(o) = Ordering::realistic_of(&lib.meta, TerrainGroup::Novel) {
        orderings.unseen = o;
    }
    if let Some(p) = &args.seen_ordering {
        orderings.seen = Ordering::load(p)?;
    }
    if let Some(p) = &args.unseen_ordering {
        orderings.unseen = Ordering::load(p)?;
    }
    check_terrain(&terrain, &lib, args.split, &orderings)?;
    let device = burn::prelude::Device::flex();
    let paths = if args.model.is_empty() {
        vec![bundled_model_dir()]
    } else {
        args.model.clone()
    };
    let mut models = Vec::new();
    for p in &paths {
        for &readout in &args.readout {
            models.push(
                PacerMethod::load(p, &device, args.inference)
                    .and_then(|m| m.with_readout(readout))
                    .with_context(|| format!("{}: cannot load the model", p.display()))?,
            );
        }
    }
    let mut others = baselines(&args, &device)?;

    let bar = super::bar::Bar::new("runs");
    let mut progress = |p: &pacer_core::Progress<'_>| bar.report(p);
    let out = run_suite(
        &cfg,
        &lib,
        orderings,
        &mut models,
        &mut others,
        &device,
        &mut progress,
    )?;
    bar.finish();

    let md = report::markdown(&out);
    let json = serde_json::to_string_pretty(&out.json)? + "\n";
    if let Some(p) = &args.json {
        pacer_core::atomic_write(p, json.as_bytes())?;
        say!("wrote {}", p.display());
    }
    if let Some(p) = &args.report {
        pacer_core::atomic_write(p, md.as_bytes())?;
        say!("wrote {}", p.display());
    }
    if let Some(dir) = &args.figures {
        for p in figures::write_figures(&out, dir)? {
            say!("wrote {}", p.display());
        }
    }
    if args.report.is_none() {
        say!("{md}");
    }
    say!(
        "wall time {:.1} s (set-up {:.1} s, simulation {:.1} s, ranking errors {:.1} s)",
        t0.elapsed().as_secs_f64(),
        out.timings.setup_s,
        out.timings.sim_s,
        out.timings.mre_s
    );
    Ok(())
}
