//! `pacer costmap`: one BEV image (or a calibrated camera frame, warped as `pacer bev` does)
//! + a preference context -> costmap files.

use std::path::{Path, PathBuf};

use anyhow::Context;
use pacer_core::{InputLimits, PreferenceContext};
use pacer_model::{bundled_model_dir, fit_bev, load_costmap_model};

use pacer_model::Inference;

/// Arguments of `pacer costmap`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// BEV image (PNG, RGB or RGBA), 256 x 128 (width x height) = 12.8 m x 6.4 m; other 2:1
    /// sizes are resized with a warning and the costmap comes back at the BEV's size.
    #[arg(long, required_unless_present = "image", conflicts_with = "image")]
    pub bev: Option<PathBuf>,
    /// Validity mask of the BEV (PNG, non-zero = valid); default: every pixel valid.
    #[arg(long, conflicts_with = "image")]
    pub mask: Option<PathBuf>,
    /// A camera frame instead of a BEV: warped into the BEV with `--camera` as `pacer bev`
    /// does, its mask marking the cells the camera does not see as unknown.
    #[arg(long, value_name = "FRAME", requires = "camera")]
    pub image: Option<PathBuf>,
    /// Camera file of `--image` (docs/CAMERA.md).
    #[arg(long, value_name = "CAM.yaml", requires = "image")]
    pub camera: Option<PathBuf>,
    /// Preference context YAML (see the README).
    #[arg(long)]
    pub context: PathBuf,
    /// Output directory: costmap.png, costmap.npy, costmap.yaml + costmap.pgm.
    #[arg(long)]
    pub out: PathBuf,
    /// Model directory (config.json + model.safetensors); default: the shipped weights.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Network implementation: `fast` (the CPU inference path) or `burn` (the reference).
    #[arg(long, value_enum, default_value = "fast")]
    pub inference: Inference,
    /// PGM value of cost 1 (1..=99): cost c is written round(MAX c). 98 keeps every cost a
    /// graded cost on every Nav2 (99 is inscribed since Nav2 PR #5781, 100 lethal).
    #[arg(long, default_value_t = pacer_core::costmap_io::NAV2_DEFAULT_MAX_VALUE)]
    pub max_value: u8,
    /// Opt-in: costs above this (in [0, 1)) are written 100, lethal (an obstacle).
    #[arg(long)]
    pub lethal_above: Option<f32>,
}

/// Runs `pacer costmap`.
///
/// Everything is read and checked before anything is written, and the four outputs are
/// written as one set, so a failed run leaves an earlier run's files as they were.
pub fn run(args: Args, limits: &InputLimits) -> anyhow::Result<()> {
    let scale = pacer_core::costmap_io::OccupancyScale::new(args.max_value, args.lethal_above)
        .map_err(|e| anyhow::anyhow!("--max-value / --lethal-above: {e}"))?;
    // A camera frame is checked first: its camera file is the likelier mistake.
    let warped = match (&args.image, &args.camera) {
        (Some(image), Some(camera)) => Some(crate::cmd::bev::frame_to_bev(image, camera, limits)?),
        _ => None,
    };
    let ctx = PreferenceContext::load_yaml_limited(&args.context, limits)?;
    let model_dir = args.model.clone().unwrap_or_else(bundled_model_dir);
    let gen = load_costmap_model(&model_dir, args.inference, &burn::prelude::Device::flex())
        .with_context(|| format!("{}: cannot load the model", model_dir.display()))?;
    gen.check_context(&ctx).map_err(|e| {
        anyhow::anyhow!(
            "{}: the context does not fit the model in {}: {e}",
            args.context.display(),
            model_dir.display()
        )
    })?;
    let (input, bev, valid) = match (warped, &args.image, &args.bev) {
        (Some(b), Some(image), _) => (image.clone(), b.rgb, b.valid),
        (None, _, Some(path)) => {
            let bev = limits.read_rgb(path, "BEV")?;
            let (w, h) = bev.dimensions();
            let valid: Vec<bool> = match &args.mask {
                None => vec![true; (w as usize) * (h as usize)],
                Some(p) => read_mask(p, (w, h), limits)?,
            };
            (path.clone(), bev, valid)
        }
        _ => anyhow::bail!("give --bev, or --image with --camera"),
    };
    let (w, h) = bev.dimensions();
    let fitted = fit_bev(bev, valid).map_err(|e| anyhow::anyhow!("{}: {e}", input.display()))?;
    let t = std::time::Instant::now();
    let map = gen
        .costmap(&fitted.image, &fitted.valid, &ctx)
        .and_then(|m| fitted.restore(m))
        .with_context(|| {
            format!(
                "{} with the model in {}: cannot make a costmap",
                input.display(),
                model_dir.display()
            )
        })?;
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let written = map.write_all_formats_with(&args.out, "costmap", &scale)?;
    say!(
        "costmap of {w} x {h} (width x height, {} m per cell) from {} pairs in {ms:.1} ms",
        pacer_core::costmap_io::f32_shortest(map.resolution),
        ctx.len()
    );
    for p in written {
        say!("wrote {}", p.display());
    }
    Ok(())
}

/// A validity mask of the BEV's size: non-zero pixels are valid.
fn read_mask(path: &Path, bev: (u32, u32), limits: &InputLimits) -> anyhow::Result<Vec<bool>> {
    let m = limits.read_image(path, "mask")?.to_luma8();
    if m.dimensions() != bev {
        anyhow::bail!(
            "{}: the mask is {} x {} but the BEV is {} x {} (width x height); they must match",
            path.display(),
            m.width(),
            m.height(),
            bev.0,
            bev.1
        );
    }
    let valid: Vec<bool> = m.pixels().map(|p| p[0] > 0).collect();
    // Checked here as well as in `fit_bev`, so the error names the mask file, not the BEV.
    if let Some(problem) = pacer_model::fit::mask_problem(&valid) {
        anyhow::bail!("{}: {problem}", path.display());
    }
    Ok(valid)
}
