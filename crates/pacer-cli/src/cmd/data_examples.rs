//! `pacer data preview` (rows of context | BEV | target, like the paper's Fig. 3) and
//! `pacer data import` (your own labelled BEV frames as patch banks, a preview and a fixed
//! example set). The work is `pacer_data`'s; this module parses arguments and does the I/O.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context as _;
use pacer_core::terrain::bundled_terrain_dir;
use pacer_core::TerrainLibrary;
use pacer_data::import::{import_frames, ImportLegend, ImportOptions};
use pacer_data::preview::{describe, preview_grid};
use pacer_data::world_source::{world_engine, WorldSource};
use pacer_data::{
    BankConfig, BevCamera, DatasetKind, ExampleConfig, ExampleEngine, ExampleSet, ExampleStream,
    Ordering, TerrainSplits, World,
};

/// Arguments of `pacer data preview`.
#[derive(Debug, clap::Args)]
pub struct PreviewArgs {
    /// Dataset to draw from (`all`: the three mixed uniformly, as in training phase 3).
    #[arg(long, default_value = "real", value_parser = ["real", "shuffled", "synthetic", "all"])]
    pub dataset: String,
    /// Number of rows (examples).
    #[arg(long, default_value_t = 8)]
    pub n: usize,
    /// Context pairs per example (the paper: 3).
    #[arg(long, default_value_t = 3)]
    pub pairs: usize,
    /// Seed of worlds, banks and examples (same seed, same picture).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output PNG; a caption file with the same stem and `.txt` is written beside it.
    #[arg(long, value_name = "FILE.png")]
    pub out: PathBuf,
    /// Number of campus training worlds to generate.
    #[arg(long, default_value_t = 1)]
    pub worlds: usize,
    /// Side of each generated world in pixels (5 cm each).
    #[arg(long, default_value_t = 1024)]
    pub world_size: usize,
    /// Use saved worlds (folders written by `pacer data world`) instead of generating; repeat.
    #[arg(long, value_name = "DIR")]
    pub world: Vec<PathBuf>,
    /// Terrain folder; default: the bundled data/terrain.
    #[arg(long, value_name = "DIR")]
    pub terrain: Option<PathBuf>,
}

/// Arguments of `pacer data import`.
#[derive(Debug, clap::Args)]
pub struct ImportArgs {
    /// Folder of BEV images (PNG or JPEG).
    #[arg(long, value_name = "DIR")]
    pub images: PathBuf,
    /// Folder of label PNGs named like the images (grey class values or RGB class colours).
    #[arg(long, value_name = "DIR")]
    pub labels: PathBuf,
    /// Legend YAML: `classes: {VALUE or "#rrggbb": class name, ...}`; `~` ignores a value.
    #[arg(long, value_name = "FILE.yaml")]
    pub legend: PathBuf,
    /// Output folder: report.json, banks/, preview.png, examples/.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Ordering YAML (`[best, [tied, tied], ..., worst]`); default: the realistic campus one.
    #[arg(long, value_name = "FILE.yaml")]
    pub ordering: Option<PathBuf>,
    /// Resize frames to WIDTHxHEIGHT, or `native` to keep their size (all must then match).
    #[arg(long, default_value = "256x128")]
    pub size: String,
    /// Context pairs per example.
    #[arg(long, default_value_t = 3)]
    pub pairs: usize,
    /// Patches kept per class.
    #[arg(long, default_value_t = 256)]
    pub per_class: usize,
    /// Examples in the fixed example set written to OUT/examples (0: none).
    #[arg(long, default_value_t = 64)]
    pub count: usize,
    /// Also make D_synthetic examples, with the synthetic-train textures of the terrain folder.
    #[arg(long)]
    pub synthetic: bool,
    /// Terrain folder for --synthetic; default: the bundled data/terrain.
    #[arg(long, value_name = "DIR")]
    pub terrain: Option<PathBuf>,
    /// Seed of banks and examples.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

fn load_lib(terrain: &Option<PathBuf>) -> anyhow::Result<TerrainLibrary> {
    let dir = terrain.clone().unwrap_or_else(bundled_terrain_dir);
    TerrainLibrary::load(&dir).with_context(|| format!("loading terrain from {}", dir.display()))
}

fn mix_of(dataset: &str) -> anyhow::Result<Vec<DatasetKind>> {
    if dataset == "all" {
        return Ok(DatasetKind::ALL.to_vec());
    }
    Ok(vec![dataset.parse::<DatasetKind>()?])
}

fn write_preview(out: &Path, examples: &[pacer_data::Example]) -> anyhow::Result<PathBuf> {
    let grid = preview_grid(examples);
    let mut bytes = Vec::new();
    grid.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .with_context(|| format!("encoding {}", out.display()))?;
    pacer_core::atomic_write(out, &bytes)?;
    let caption = out.with_extension("txt");
    pacer_core::atomic_write(&caption, describe(examples).as_bytes())?;
    Ok(caption)
}

/// Runs `pacer data preview`.
pub fn run_preview(a: PreviewArgs) -> anyhow::Result<()> {
    if a.n == 0 {
        anyhow::bail!("--n must be at least 1");
    }
    let mix = mix_of(&a.dataset)?;
    let lib = load_lib(&a.terrain)?;
    let splits = TerrainSplits::new(&lib);
    let cam = BevCamera::default();
    let t0 = Instant::now();
    let source = if a.world.is_empty() {
        WorldSource::generate(&lib, &splits, a.worlds.max(1), a.world_size, a.seed, &cam)?
    } else {
        let worlds = a
            .world
            .iter()
            .map(|d| World::load(d).with_context(|| format!("loading world {}", d.display())))
            .collect::<anyhow::Result<Vec<_>>>()?;
        WorldSource::new(worlds, &cam)?
    };
    tracing::info!("worlds ready in {:.1} s", t0.elapsed().as_secs_f64());
    let config = ExampleConfig {
        pairs: a.pairs,
        ..ExampleConfig::default()
    };
    let t1 = Instant::now();
    let engine = world_engine(
        &lib,
        &splits,
        source,
        config,
        &BankConfig::default(),
        a.seed,
    )?;
    tracing::info!("patch banks built in {:.1} s", t1.elapsed().as_secs_f64());
    let mut stream = ExampleStream::new(Arc::new(engine), a.seed);
    let examples = stream.batch(&mix, a.n)?;
    let caption = write_preview(&a.out, &examples)?;
    println!(
        "wrote {} ({} rows of {}) and {}",
        a.out.display(),
        examples.len(),
        a.dataset,
        caption.display()
    );
    print!("{}", describe(&examples));
    Ok(())
}

fn parse_size(s: &str) -> anyhow::Result<Option<(u32, u32)>> {
    if s == "native" {
        return Ok(None);
    }
    let (w, h) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--size: expected WIDTHxHEIGHT or native, got {s:?}"))?;
    let w: u32 = w.trim().parse().with_context(|| format!("--size {s:?}"))?;
    let h: u32 = h.trim().parse().with_context(|| format!("--size {s:?}"))?;
    if w == 0 || h == 0 {
        anyhow::bail!("--size {s:?} is empty");
    }
    Ok(Some((w, h)))
}

/// Runs `pacer data import`.
pub fn run_import(a: ImportArgs) -> anyhow::Result<()> {
    let legend = ImportLegend::load(&a.legend)?;
    let opts = ImportOptions {
        size: parse_size(&a.size)?,
    };
    let (frames, report) = import_frames(&a.images, &a.labels, &legend, &opts)?;
    for m in report.messages() {
        eprintln!("{m}");
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let report_path = a.out.join("report.json");
    pacer_core::atomic_write(&report_path, &serde_json::to_vec_pretty(&report)?)?;
    println!(
        "imported {} of {} frames from {} (report: {})",
        report.imported(),
        report.files.len(),
        a.images.display(),
        report_path.display()
    );
    let ordering = match &a.ordering {
        Some(p) => Ordering::load(p)?,
        None => Ordering::realistic(),
    };
    let bank_cfg = BankConfig {
        per_terrain: a.per_class,
        max_views: 64 * frames.frames().len().max(1),
        ..BankConfig::default()
    };
    let source: Arc<dyn pacer_data::ViewSource> = Arc::new(frames);
    let config = ExampleConfig {
        pairs: a.pairs,
        realistic: ordering,
        ..ExampleConfig::default()
    };
    let lib;
    let synthetic = if a.synthetic {
        lib = load_lib(&a.terrain)?;
        TerrainSplits::new(&lib).synthetic_train_classes(&lib)
    } else {
        Vec::new()
    };
    let engine = ExampleEngine::build(source, &synthetic, config, &bank_cfg, a.seed)
        .context("building patch banks and the example engine from the imported frames")?;
    for class in legend.classes() {
        let n = engine.terrain_bank().len_of(class);
        if n == 0 && !report.empty_classes.contains(class) {
            eprintln!(
                "warning: class `{class}`: no clean {0}x{0} patch (too small regions or too near \
                 invalid pixels): it cannot appear in contexts",
                bank_cfg.patch_size
            );
        }
        println!("bank {class}: {n} patches");
    }
    let mut bank = engine.terrain_bank().clone();
    bank.extend(engine.texture_bank().clone());
    let banks_dir = a.out.join("banks");
    bank.write(&banks_dir)?;
    let mut mix = vec![DatasetKind::Real, DatasetKind::Shuffled];
    if engine.has_synthetic() {
        mix.push(DatasetKind::Synthetic);
    }
    let engine = Arc::new(engine);
    let mut stream = ExampleStream::new(engine.clone(), a.seed);
    let preview = stream.batch(&mix, 8)?;
    let preview_path = a.out.join("preview.png");
    write_preview(&preview_path, &preview)?;
    println!(
        "wrote {} and {}",
        banks_dir.display(),
        preview_path.display()
    );
    if a.count > 0 {
        // A seed apart from the preview's so the set is not the preview's rows.
        let set = ExampleSet::generate(&engine, &mix, a.count, a.seed ^ 0x5e7)?;
        let dir = a.out.join("examples");
        set.write(&dir)?;
        println!("wrote {} examples to {}", set.examples.len(), dir.display());
    }
    Ok(())
}
