//! `pacer costmap`: one BEV image + a preference context -> costmap files.

use std::path::PathBuf;

use anyhow::Context;
use pacer_core::PreferenceContext;
use pacer_model::{bundled_model_dir, load_costmap_model};

use super::InferenceArg;

/// Arguments of `pacer costmap`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// BEV image (PNG), 256 x 128 for the shipped model.
    #[arg(long)]
    pub bev: PathBuf,
    /// Validity mask of the BEV (PNG, non-zero = valid); default: every pixel valid.
    #[arg(long)]
    pub mask: Option<PathBuf>,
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
    pub inference: InferenceArg,
}

/// Runs `pacer costmap`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let bev = image::open(&args.bev)
        .with_context(|| format!("{}: cannot read the BEV image", args.bev.display()))?
        .to_rgb8();
    let (w, h) = bev.dimensions();
    let valid: Vec<bool> = match &args.mask {
        None => vec![true; (w * h) as usize],
        Some(p) => {
            let m = image::open(p)
                .with_context(|| format!("{}: cannot read the mask", p.display()))?
                .to_luma8();
            if m.dimensions() != (w, h) {
                anyhow::bail!(
                    "{}: mask is {}x{} but the BEV is {w}x{h}",
                    p.display(),
                    m.width(),
                    m.height()
                );
            }
            m.pixels().map(|p| p[0] > 0).collect()
        }
    };
    let ctx = PreferenceContext::load_yaml(&args.context)?;
    let model_dir = args.model.clone().unwrap_or_else(bundled_model_dir);
    let gen = load_costmap_model(&model_dir, args.inference.into())
        .with_context(|| format!("{}: cannot load the model", model_dir.display()))?;
    let t = std::time::Instant::now();
    let map = gen
        .costmap(&bev, &valid, &ctx)
        .with_context(|| format!("{}: cannot make a costmap", args.bev.display()))?;
    let ms = t.elapsed().as_secs_f64() * 1e3;
    let png = args.out.join("costmap.png");
    let npy = args.out.join("costmap.npy");
    let yaml = args.out.join("costmap.yaml");
    map.write_png(&png)?;
    map.write_npy(&npy)?;
    map.write_nav2(&yaml)?;
    println!("costmap of {w}x{h} from {} pairs in {ms:.1} ms", ctx.len());
    for p in [png, npy, yaml.clone(), yaml.with_extension("pgm")] {
        println!("wrote {}", p.display());
    }
    Ok(())
}
