//! `pacer data preview` (rows of context | BEV | target, like the paper's Fig. 3) and
//! `pacer data import` (your own labelled BEV frames as patch banks, a preview and a fixed
//! example set). The work is `pacer_data`'s; this module parses arguments and does the I/O.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context as _;
use pacer_core::terrain::bundled_terrain_dir;
use pacer_core::TerrainLibrary;
use pacer_data::import::{import_frames, ImportLegend, ImportOptions, MAX_FRAME_SIDE};
use pacer_data::layout::MAX_WORLD_SIDE;
use pacer_data::preview::{describe, preview_grid};
use pacer_data::world_source::{world_engine, WorldSource};
use pacer_data::{
    BankConfig, BevCamera, DatasetKind, ExampleConfig, ExampleEngine, ExampleSet, ExampleStream,
    Ordering, TerrainSplits, World,
};

/// Arguments of `pacer data preview`.
#[derive(Debug, clap::Args)]
pub struct PreviewArgs {
    /// Dataset to draw from; several, comma-separated (`real,shuffled,synthetic`), are mixed
    /// uniformly, as in training phase 3.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "real")]
    pub dataset: Vec<DatasetKind>,
    /// Number of rows (examples), at most 256.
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
    /// Side of each generated world in pixels (5 cm each), 16..=8192.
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
    /// Output folder: report.json, banks/, preview.png, examples/. It is built beside itself
    /// and moved into place only when the whole import succeeded; an existing folder that is
    /// not empty is refused unless --force.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Replace an existing, non-empty --out folder as a whole (nothing of it survives).
    #[arg(long)]
    pub force: bool,
    /// Ordering YAML (`[best, [tied, tied], ..., worst]`); default: the campus tiers of the
    /// --terrain folder's terrains.yaml (the shipped folder's without --terrain).
    #[arg(long, value_name = "FILE.yaml")]
    pub ordering: Option<PathBuf>,
    /// Resize frames to WIDTHxHEIGHT (each side at most 4096), or `native` to keep their size
    /// (all must then match).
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
    /// Terrain folder for --synthetic and the default ordering; default: the bundled
    /// data/terrain.
    #[arg(long, value_name = "DIR")]
    pub terrain: Option<PathBuf>,
    /// Seed of banks and examples.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// Most rows of a preview picture (each row is about 1 MB of pixels).
const MAX_PREVIEW_ROWS: usize = 256;

fn load_lib(terrain: &Option<PathBuf>) -> anyhow::Result<TerrainLibrary> {
    let dir = terrain.clone().unwrap_or_else(bundled_terrain_dir);
    TerrainLibrary::load(&dir).with_context(|| format!("loading terrain from {}", dir.display()))
}

fn write_preview(out: &Path, examples: &[pacer_data::Example]) -> anyhow::Result<PathBuf> {
    let grid = preview_grid(examples);
    pacer_core::write_png(&grid, out)?;
    let caption = out.with_extension("txt");
    pacer_core::atomic_write(&caption, describe(examples).as_bytes())?;
    Ok(caption)
}

/// Runs `pacer data preview`.
pub fn run_preview(a: PreviewArgs) -> anyhow::Result<()> {
    if a.n == 0 || a.n > MAX_PREVIEW_ROWS {
        anyhow::bail!("--n {}: expected 1..={MAX_PREVIEW_ROWS} rows", a.n);
    }
    if !(16..=MAX_WORLD_SIDE).contains(&a.world_size) {
        anyhow::bail!(
            "--world-size {}: expected 16..={MAX_WORLD_SIDE} px",
            a.world_size
        );
    }
    let mut mix = a.dataset.clone();
    mix.sort();
    mix.dedup();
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
            .map(|d| {
                let mut w =
                    World::load(d).with_context(|| format!("loading world {}", d.display()))?;
                w.mark_walkways(&lib.meta);
                Ok(w)
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        WorldSource::new(worlds, &cam)?
    };
    tracing::info!("worlds ready in {:.1} s", t0.elapsed().as_secs_f64());
    let config = ExampleConfig {
        pairs: a.pairs,
        realistic: Ordering::realistic_of(&lib.meta, pacer_core::TerrainGroup::Campus)?,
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
    say!(
        "wrote {} ({} rows of {}) and {}",
        a.out.display(),
        examples.len(),
        mix.iter().map(|d| d.name()).collect::<Vec<_>>().join(" + "),
        caption.display()
    );
    say_inline!("{}", describe(&examples));
    Ok(())
}

fn parse_size(s: &str) -> anyhow::Result<Option<(u32, u32)>> {
    if s == "native" {
        return Ok(None);
    }
    let (w, h) = s
        .split_once(['x', 'X'])
        .with_context(|| format!("--size: expected WIDTHxHEIGHT or native, got {s:?}"))?;
    let side = |v: &str| -> anyhow::Result<u32> {
        let n: u64 = v
            .trim()
            .parse()
            .with_context(|| format!("--size {s:?}: expected WIDTHxHEIGHT in pixels or native"))?;
        if n == 0 || n > u64::from(MAX_FRAME_SIDE) {
            anyhow::bail!(
                "--size {s:?}: each side must be 1..={MAX_FRAME_SIDE} px (the model's input is \
                 256 x 128)"
            );
        }
        Ok(n as u32)
    };
    Ok(Some((side(w)?, side(h)?)))
}

/// Where an import into `out` is built: a hidden folder beside it (same parent, so the final
/// rename stays on one file system), named after it and this process.
fn staging_dir(out: &Path, what: &str) -> PathBuf {
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "import".to_owned());
    out.with_file_name(format!(".{name}.{what}-{}", std::process::id()))
}

/// Refuses an `--out` that is a file, or a folder that is not empty (unless `force`).
fn check_out(out: &Path, force: bool) -> anyhow::Result<()> {
    if out.file_name().is_none() {
        anyhow::bail!(
            "--out {}: name a folder (not `.`, `..` or `/`)",
            out.display()
        );
    }
    match std::fs::metadata(out) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(anyhow::anyhow!("--out {}: {e}", out.display())),
        Ok(m) if !m.is_dir() => anyhow::bail!(
            "--out {} exists and is not a folder (choose a folder for the import)",
            out.display()
        ),
        Ok(_) => {
            let used = std::fs::read_dir(out)
                .with_context(|| format!("--out {}: cannot read it", out.display()))?
                .next()
                .is_some();
            if used && !force {
                anyhow::bail!(
                    "--out {} is not empty: pass --force to replace it as a whole, or choose \
                     another folder",
                    out.display()
                );
            }
            Ok(())
        }
    }
}

/// Moves a finished import from `staging` to `out`, replacing what was there.
fn publish(staging: &Path, out: &Path) -> anyhow::Result<()> {
    if !out.exists() {
        return std::fs::rename(staging, out)
            .with_context(|| format!("moving the import into {}", out.display()));
    }
    let old = staging_dir(out, "old");
    std::fs::rename(out, &old)
        .with_context(|| format!("moving the previous {} aside", out.display()))?;
    if let Err(e) = std::fs::rename(staging, out) {
        // Put the previous import back; the new one stays in `staging` for removal.
        let _ = std::fs::rename(&old, out);
        return Err(e).with_context(|| format!("moving the import into {}", out.display()));
    }
    std::fs::remove_dir_all(&old)
        .with_context(|| format!("removing the previous import {}", old.display()))
}

/// Runs `pacer data import`: the output is built in a staging folder beside `--out` and
/// renamed into place only when everything succeeded, so a failed import leaves no partial
/// output and a re-import (`--force`) no stale file of the previous one.
pub fn run_import(a: ImportArgs) -> anyhow::Result<()> {
    // Zero would empty every bank and be reported as frames that show no classes.
    anyhow::ensure!(
        a.per_class > 0,
        "--per-class 0: banks keep at least 1 patch per class (default 256)"
    );
    check_out(&a.out, a.force)?;
    let staging = staging_dir(&a.out, "import");
    if staging.exists() {
        std::fs::remove_dir_all(&staging)
            .with_context(|| format!("removing {}", staging.display()))?;
    }
    std::fs::create_dir_all(&staging)
        .with_context(|| format!("creating {} (beside --out)", staging.display()))?;
    let result = import_into(&a, &staging).and_then(|()| publish(&staging, &a.out));
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&staging);
    }
    result
}

/// The import itself, writing into `dir` (the staging folder) and naming `a.out` in messages.
fn import_into(a: &ImportArgs, dir: &Path) -> anyhow::Result<()> {
    let legend = ImportLegend::load(&a.legend)?;
    let opts = ImportOptions {
        size: parse_size(&a.size)?,
    };
    // Inputs that cannot fail late are read before the frames.
    let lib = if a.synthetic || a.terrain.is_some() {
        Some(load_lib(&a.terrain)?)
    } else {
        None
    };
    // Without --ordering: the campus tiers of the terrain folder's terrains.yaml (the
    // shipped file's when no --terrain is given).
    let ordering = match (&a.ordering, &lib) {
        (Some(p), _) => Ordering::load(p)?,
        (None, Some(lib)) => Ordering::realistic_of(&lib.meta, pacer_core::TerrainGroup::Campus)?,
        (None, None) => Ordering::realistic(),
    };
    let (frames, report) = import_frames(&a.images, &a.labels, &legend, &opts)?;
    for m in report.messages() {
        eprintln!("{m}");
    }
    pacer_core::atomic_write(
        &dir.join("report.json"),
        &serde_json::to_vec_pretty(&report)?,
    )?;
    say!(
        "imported {} of {} frames from {} (report: {})",
        report.imported(),
        report.files.len(),
        a.images.display(),
        a.out.join("report.json").display()
    );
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
    let synthetic = match &lib {
        Some(lib) if a.synthetic => TerrainSplits::new(lib).synthetic_train_classes(lib),
        _ => Vec::new(),
    };
    let engine = ExampleEngine::build(source, &synthetic, config, &bank_cfg, a.seed)
        .context("building patch banks and the example engine from the imported frames")?;
    for class in legend.classes() {
        let n = engine.terrain_bank().len_of(class);
        if n == 0 && !report.empty_classes.contains(class) {
            eprintln!(
                "warning: class `{class}`: no clean {0} x {0} patch (too small regions or too near \
                 invalid pixels): it cannot appear in contexts",
                bank_cfg.patch_size
            );
        }
        say!("bank {class}: {n} patches");
    }
    let banked: Vec<&str> = legend
        .classes()
        .iter()
        .filter(|c| engine.terrain_bank().len_of(c) > 0)
        .map(String::as_str)
        .collect();
    if banked.len() < 2 {
        anyhow::bail!(
            "{}: the frames of {} give patches of {} class{} ({}); a preference pair needs \
             two, so the frames must show at least 2 legend classes",
            a.legend.display(),
            a.images.display(),
            banked.len(),
            if banked.len() == 1 { "" } else { "es" },
            if banked.is_empty() {
                "none".to_owned()
            } else {
                banked.join(", ")
            }
        );
    }
    let mut bank = engine.terrain_bank().clone();
    bank.extend(engine.texture_bank().clone());
    bank.write(&dir.join("banks"))?;
    let mut mix = vec![DatasetKind::Real, DatasetKind::Shuffled];
    if engine.has_synthetic() {
        mix.push(DatasetKind::Synthetic);
    }
    let engine = Arc::new(engine);
    let mut stream = ExampleStream::new(engine.clone(), a.seed);
    let preview = stream.batch(&mix, 8)?;
    write_preview(&dir.join("preview.png"), &preview)?;
    say!(
        "wrote {} and {}",
        a.out.join("banks").display(),
        a.out.join("preview.png").display()
    );
    if a.count > 0 {
        // A seed apart from the preview's so the set is not the preview's rows.
        let set = ExampleSet::generate(&engine, &mix, a.count, a.seed ^ 0x5e7)?;
        set.write(&dir.join("examples"))?;
        say!(
            "wrote {} examples to {}",
            set.examples.len(),
            a.out.join("examples").display()
        );
    }
    Ok(())
}
