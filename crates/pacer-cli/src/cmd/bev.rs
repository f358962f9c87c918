//! `pacer bev`: a calibrated camera frame -> the BEV and its mask in the networks' footprint
//! (the ground-plane warp of `pacer_data::camera`). `pacer costmap --image --camera` goes
//! through [`frame_to_bev`] too.

use std::path::{Path, PathBuf};

use pacer_core::InputLimits;
use pacer_data::camera::{Camera, GroundWarp, WarpedBev};
use pacer_data::footprint::Footprint;

/// Arguments of `pacer bev`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Camera frame (PNG, RGB or RGBA) at the camera file's image size, or a size of the same
    /// aspect ratio (the calibration is scaled, with a warning).
    #[arg(long, value_name = "FRAME")]
    pub image: PathBuf,
    /// Camera file: ROS camera_calibration YAML plus camera_pose (docs/CAMERA.md), e.g.
    /// examples/camera/pacer_training_camera.yaml.
    #[arg(long, value_name = "CAM.yaml")]
    pub camera: PathBuf,
    /// Output directory: bev.png (256 x 128, black where unseen) and mask.png (255 = seen).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
}

/// Share of the footprint below which a camera is worth a warning.
const LOW_COVERAGE: f64 = 0.10;

/// Reads `camera` and `image` and warps the frame into [`Footprint::PACER`]; every error
/// names the file and the value, warnings (scaled calibration, low coverage) go to the log.
pub fn frame_to_bev(
    image: &Path,
    camera: &Path,
    limits: &InputLimits,
) -> anyhow::Result<WarpedBev> {
    let cam = Camera::load_yaml(camera)?;
    let frame = limits.read_rgb(image, "camera frame")?;
    let (w, h) = frame.dimensions();
    let (cam, scale) = cam.for_image(w, h).map_err(|e| {
        anyhow::anyhow!(
            "{}: {e} (camera file {})",
            image.display(),
            camera.display()
        )
    })?;
    if let Some(s) = scale {
        let (cw, ch) = (w as f64 / s, h as f64 / s);
        tracing::warn!(
            "{}: the frame is {w} x {h}, the camera file {} is calibrated at {cw:.0} x {ch:.0}; \
             the calibration is scaled by {s:.4} (same aspect ratio)",
            image.display(),
            camera.display()
        );
    }
    let warp = GroundWarp::new(&cam, &Footprint::PACER)
        .map_err(|e| anyhow::anyhow!("{}: {e}", camera.display()))?;
    if warp.coverage() < LOW_COVERAGE {
        tracing::warn!(
            "{}: the camera sees {:.1} % of the BEV footprint (less than {:.0} %); most of the \
             costmap will be unknown",
            camera.display(),
            100.0 * warp.coverage(),
            100.0 * LOW_COVERAGE
        );
    }
    Ok(warp.warp(&frame)?)
}

/// Runs `pacer bev`: everything is checked before anything is written, and the two files
/// are written as one set.
pub fn run(args: Args, limits: &InputLimits) -> anyhow::Result<()> {
    let bev = frame_to_bev(&args.image, &args.camera, limits)?;
    let files: Vec<(PathBuf, Vec<u8>)> = vec![
        (args.out.join("bev.png"), pacer_core::png_bytes(&bev.rgb)?),
        (
            args.out.join("mask.png"),
            pacer_core::png_bytes(&bev.mask_image())?,
        ),
    ];
    pacer_core::atomic::atomic_write_set(&files)?;
    let seen = bev.valid.iter().filter(|v| **v).count();
    say!(
        "BEV of {} x {} cells of 5 cm, {:.1} % seen by the camera",
        bev.rgb.width(),
        bev.rgb.height(),
        100.0 * seen as f64 / bev.valid.len() as f64
    );
    for (p, _) in &files {
        say!("wrote {}", p.display());
    }
    Ok(())
}
