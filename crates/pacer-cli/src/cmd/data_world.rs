//! `pacer data splits`, `pacer data world` and `pacer data init-terrain`.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context as _;
use pacer_core::terrain::bundled_terrain_dir;
use pacer_core::{TerrainLibrary, TerrainMeta, TERRAIN_META_FILE};
use pacer_data::layout::MAX_WORLD_SIDE;
use pacer_data::{Split, TerrainSplits, World, WorldConfig, WorldStyle};

/// Arguments of `pacer data splits`.
#[derive(Debug, clap::Args)]
pub struct SplitsArgs {
    /// Terrain folder (campus/CLASS/*.png + novel/KIND/*.png); default: the bundled data/terrain.
    #[arg(long, value_name = "DIR")]
    pub terrain: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// What `pacer data world` writes into its folder, one set (the views only with --bev-samples;
/// an old `bev/` goes with the old world).
const WORLD_SET: [&str; 4] = ["world.png", "labels.png", "legend.json", "bev"];

/// Arguments of `pacer data world`.
#[derive(Debug, clap::Args)]
pub struct WorldArgs {
    /// World style.
    #[arg(long, value_enum, default_value = "campus")]
    pub style: WorldStyle,
    /// Seed (same seed and inputs give byte-identical files).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output folder (world.png, labels.png, legend.json).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Size in pixels, WIDTHxHEIGHT (each side 16..=8192).
    #[arg(long, default_value = "2048x2048", value_parser = parse_size)]
    pub size: (usize, usize),
    /// Metres per pixel.
    // A negative value is a value to refuse by name, not a flag.
    #[arg(long, default_value_t = 0.05, allow_hyphen_values = true)]
    pub resolution: f64,
    /// Terrain folder; default: the bundled data/terrain.
    #[arg(long, value_name = "DIR")]
    pub terrain: Option<PathBuf>,
    /// Texture split to draw from: train (campus + synthetic-train kinds), test (campus +
    /// unseen-test kinds) or all.
    #[arg(long, value_enum, default_value = "all")]
    pub split: Split,
    /// No soft shadows.
    #[arg(long)]
    pub no_shadows: bool,
    /// Also write this many sample BEV views (default camera) under OUT/bev/.
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub bev_samples: usize,
    /// Also write this many perspective camera frames under OUT/camera/, each with its exact
    /// labels and the engine's BEV + mask of the same pose (the answer `pacer bev` should give).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub camera_frames: usize,
    /// Camera file of --camera-frames (docs/CAMERA.md); default: the data engine's camera
    /// (examples/camera/pacer_training_camera.yaml).
    #[arg(long, value_name = "CAM.yaml")]
    pub camera: Option<PathBuf>,
}

/// Arguments of `pacer data init-terrain`.
#[derive(Debug, clap::Args)]
pub struct InitTerrainArgs {
    /// Terrain folder (campus/CLASS/*.png + novel/KIND/*.png) to write DIR/terrains.yaml into.
    #[arg(value_name = "DIR")]
    pub dir: PathBuf,
    /// Replace an existing terrains.yaml.
    #[arg(long)]
    pub force: bool,
}

/// Runs `pacer data init-terrain`.
pub fn run_init_terrain(a: InitTerrainArgs) -> anyhow::Result<()> {
    let path = a.dir.join(TERRAIN_META_FILE);
    if path.exists() && !a.force {
        anyhow::bail!(
            "{}: already exists; edit it, or pass --force to replace it with a fresh template",
            path.display()
        );
    }
    let found = TerrainLibrary::class_names(&a.dir)?;
    let classes: Vec<_> = found.iter().map(|(g, n)| (*g, n.as_str())).collect();
    pacer_core::atomic_write(&path, TerrainMeta::template(&classes).as_bytes())?;
    say!(
        "wrote {} ({} classes); set each class's role, walkway and tier, then check it with \
         `pacer data world --terrain {}`",
        path.display(),
        classes.len(),
        a.dir.display()
    );
    Ok(())
}

fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected WIDTHxHEIGHT, got {s:?}"))?;
    let p = |v: &str| {
        let n = v
            .trim()
            .parse::<usize>()
            .map_err(|e| format!("bad size {s:?}: {e}"))?;
        if !(16..=MAX_WORLD_SIDE).contains(&n) {
            return Err(format!("{s:?}: each side must be 16..={MAX_WORLD_SIDE} px"));
        }
        Ok(n)
    };
    Ok((p(w)?, p(h)?))
}

fn load_lib(terrain: &Option<PathBuf>) -> anyhow::Result<TerrainLibrary> {
    let dir = terrain.clone().unwrap_or_else(bundled_terrain_dir);
    TerrainLibrary::load(&dir).with_context(|| format!("loading terrain from {}", dir.display()))
}

fn root_display(lib: &TerrainLibrary) -> String {
    std::fs::canonicalize(&lib.root)
        .unwrap_or_else(|_| lib.root.clone())
        .display()
        .to_string()
}

/// Runs `pacer data splits`.
pub fn run_splits(a: SplitsArgs) -> anyhow::Result<()> {
    let lib = load_lib(&a.terrain)?;
    let s = TerrainSplits::new(&lib);
    if a.json {
        #[derive(serde::Serialize)]
        struct Out<'a> {
            version: &'a str,
            terrain: String,
            seen: Vec<&'a str>,
            synthetic_train: Vec<&'a str>,
            unseen_test: Vec<&'a str>,
            entries: &'a [pacer_data::splits::SplitEntry],
        }
        let out = Out {
            version: &s.version,
            terrain: root_display(&lib),
            seen: s.seen_classes(),
            synthetic_train: s.synthetic_train_kinds(),
            unseen_test: s.unseen_test_kinds(),
            entries: &s.entries,
        };
        say!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    say!("terrain split {} of {}", s.version, root_display(&lib));
    say!(
        "seen (campus): {} classes; synthetic-train (novel): {} kinds; unseen-test (novel): {} kinds",
        s.seen_classes().len(),
        s.synthetic_train_kinds().len(),
        s.unseen_test_kinds().len()
    );
    for e in &s.entries {
        say!(
            "{:<7} {:<22} {:<16} {}",
            e.group.dir_name(),
            e.name,
            e.role.name(),
            e.files
                .iter()
                .map(|f| f.rsplit('/').next().unwrap_or(f))
                .collect::<Vec<_>>()
                .join(" ")
        );
    }
    Ok(())
}

/// Runs `pacer data world`.
pub fn run_world(a: WorldArgs) -> anyhow::Result<()> {
    let lib = load_lib(&a.terrain)?;
    let splits = TerrainSplits::new(&lib);
    let (style, split) = (a.style, a.split);
    let cfg = WorldConfig {
        style,
        seed: a.seed,
        width: a.size.0,
        height: a.size.1,
        resolution: a.resolution,
        shadows: !a.no_shadows,
    };
    let camera = match &a.camera {
        Some(p) => pacer_data::camera::Camera::load_yaml(p)?,
        None => pacer_data::camera::Camera::training(),
    };
    let t0 = Instant::now();
    let layout = World::layout(&lib, &splits, split, &cfg).with_context(|| {
        format!(
            "laying out a {style} world from terrain folder {}",
            lib.root.display()
        )
    })?;
    let t_layout = t0.elapsed();
    let world = World::from_layout(&lib, &splits, split, &cfg, &layout)?;
    let t_total = t0.elapsed();
    // The world's files and its BEV views are one set: all of them appear in one rename, or
    // (on any error, or a kill) none changes.
    let bev_dir = a.out.join("bev");
    let mut report = None;
    pacer_core::set_dir::write_set_dir(&a.out, &WORLD_SET, |staging| -> anyhow::Result<()> {
        world.save(staging)?;
        if a.bev_samples > 0 {
            let r = pacer_data::samples::write_bev_samples(
                &lib,
                &splits,
                &world,
                &staging.join("bev"),
                a.bev_samples,
                a.seed,
            )
            .with_context(|| format!("writing BEV samples to {}", bev_dir.display()))?;
            report = Some(r);
        }
        Ok(())
    })
    .with_context(|| format!("writing world to {}", a.out.display()))?;
    let counts = world.label_counts();
    let n = (world.width() * world.height()) as f64;
    say!(
        "{} world {}x{} px ({:.1} x {:.1} m, {:.3} m/px), seed {}, split {} ({}), scene {}",
        style,
        world.width(),
        world.height(),
        world.width_m(),
        world.height_m(),
        world.resolution(),
        a.seed,
        split,
        splits.version,
        layout.scene
    );
    say!(
        "rendered in {:.2} s (layout {:.2} s, texturing {:.2} s) -> {}",
        t_total.as_secs_f64(),
        t_layout.as_secs_f64(),
        (t_total - t_layout).as_secs_f64(),
        a.out.display()
    );
    for e in &world.legend.entries {
        let c = counts.get(&e.index).copied().unwrap_or(0);
        say!(
            "  {:>3} {:<22} {:>5.1}%  {}",
            e.index,
            e.name,
            100.0 * c as f64 / n,
            e.texture
        );
    }
    if let Some(report) = report {
        let dir = bev_dir;
        for (i, pose) in report.poses.iter().enumerate() {
            say!(
                "  bev {i:03}: x {:.2} y {:.2} yaw {:.2}",
                pose.x,
                pose.y,
                pose.yaw
            );
        }
        say!(
            "{} BEV views in {}/ ({:.2} ms per view to render)",
            a.bev_samples,
            dir.display(),
            report.per_view.as_secs_f64() * 1e3
        );
        if let Some((names, n, per_view)) = &report.retextured {
            say!(
                "{n} views with the 2 most common labels re-textured ({}): {:.2} ms per view",
                names.join(", "),
                per_view.as_secs_f64() * 1e3
            );
        }
    }
    if a.camera_frames > 0 {
        let dir = a.out.join("camera");
        let report = pacer_data::samples::write_camera_frames(
            &world,
            &camera,
            &dir,
            a.camera_frames,
            a.seed,
        )
        .with_context(|| format!("writing camera frames to {}", dir.display()))?;
        for (i, pose) in report.poses.iter().enumerate() {
            say!(
                "  frame {i:03}: x {:.2} y {:.2} yaw {:.2}",
                pose.x,
                pose.y,
                pose.yaw
            );
        }
        let (w, h) = camera.image_size();
        say!(
            "{} camera frames of {w} x {h} in {}/ ({:.0} ms per frame to render)",
            a.camera_frames,
            dir.display(),
            report.per_frame.as_secs_f64() * 1e3
        );
    }
    Ok(())
}
