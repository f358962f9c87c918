//! Sample BEV views of a world, written as PNGs for a person to look at (`pacer data world
//! --bev-samples N`): what the default camera sees from poses on and off the walkways, with
//! their labels, and the render times of the plain and the D_synthetic (re-textured) path; and
//! perspective camera frames with their exact labels and BEVs (`--camera-frames N`).

use std::path::Path;
use std::time::{Duration, Instant};

use image::{GrayImage, Rgb};
use pacer_core::TerrainLibrary;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::bev::{BevCamera, BevRenderer, Pose};
use crate::error::{Result, WorldError};
use crate::splits::TerrainSplits;
use crate::texture::PreparedTexture;
use crate::world::World;

/// Colour of the pixels outside the camera's footprint in a written view.
const OUTSIDE: Rgb<u8> = Rgb([40, 40, 48]);

/// What [`write_bev_samples`] did.
#[derive(Debug, Clone)]
pub struct SampleReport {
    /// Pose of each written view `NNN.png`.
    pub poses: Vec<Pose>,
    /// Mean render time of those views.
    pub per_view: Duration,
    /// The D_synthetic timing: the synthetic-train kinds that re-textured the two most common
    /// labels, the views rendered so, and their mean render time (`None` with fewer than two
    /// synthetic-train kinds).
    pub retextured: Option<(Vec<String>, usize, Duration)>,
}

/// Writes `n` views of `world` into `dir` as `NNN.png` (outside the footprint grey) and
/// `NNN_labels.png` (label values, 255 outside), even views from walkway poses and odd ones
/// from anywhere, then renders `max(n, 20)` views with the two most common labels re-textured
/// by synthetic-train kinds (the first as `override_000.png`). Seeded by `seed`: the same
/// files for the same world and seed.
pub fn write_bev_samples(
    lib: &TerrainLibrary,
    splits: &TerrainSplits,
    world: &World,
    dir: &Path,
    n: usize,
    seed: u64,
) -> Result<SampleReport> {
    let cam = BevCamera::default();
    let rdr = BevRenderer::new(&cam)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xbe5);
    let walk = world.walkway_labels();
    let mut poses = Vec::with_capacity(n);
    let mut total = Duration::ZERO;
    for i in 0..n {
        let pose = if i % 2 == 0 {
            rdr.random_pose_on(world, &mut rng, &walk)?
        } else {
            rdr.random_pose(world, &mut rng)?
        };
        let t = Instant::now();
        let v = rdr.render(world, &pose)?;
        total += t.elapsed();
        let mut img = v.rgb.clone();
        for (k, ok) in v.valid.iter().enumerate() {
            if !ok {
                img.put_pixel((k % cam.width) as u32, (k / cam.width) as u32, OUTSIDE);
            }
        }
        let labels: Vec<u8> = v
            .labels
            .iter()
            .zip(&v.valid)
            .map(|(&l, &ok)| if ok { l as u8 } else { 255 })
            .collect();
        let gray = GrayImage::from_raw(cam.width as u32, cam.height as u32, labels)
            .ok_or_else(|| WorldError::Invalid("label buffer size mismatch".into()))?;
        pacer_core::write_png(&img, &dir.join(format!("{i:03}.png")))?;
        pacer_core::write_png(&gray, &dir.join(format!("{i:03}_labels.png")))?;
        poses.push(pose);
    }
    let per_view = total / n.max(1) as u32;

    let train = splits.synthetic_train_classes(lib);
    let mut common: Vec<(u64, u16)> = world.label_counts().iter().map(|(&l, &c)| (c, l)).collect();
    common.sort_unstable_by(|x, y| y.cmp(x));
    let retextured = if train.len() >= 2 && !common.is_empty() {
        let prepared: Vec<PreparedTexture> = train
            .iter()
            .take(2)
            .map(|c| PreparedTexture::new(&c.textures[0]))
            .collect();
        let ov: Vec<(u16, &PreparedTexture)> = common
            .iter()
            .take(2)
            .zip(&prepared)
            .map(|(&(_, l), t)| (l, t))
            .collect();
        let m = n.max(20);
        let mut total = Duration::ZERO;
        for i in 0..m {
            let pose = rdr.random_pose(world, &mut rng)?;
            let t = Instant::now();
            let v = rdr.render_with_prepared(world, &pose, &ov, i as u64)?;
            total += t.elapsed();
            if i == 0 {
                pacer_core::write_png(&v.rgb, &dir.join("override_000.png"))?;
            }
        }
        let names = train.iter().take(2).map(|c| c.name.clone()).collect();
        Some((names, m, total / m as u32))
    } else {
        None
    };
    Ok(SampleReport {
        poses,
        per_view,
        retextured,
    })
}

/// What [`write_camera_frames`] did.
#[derive(Debug, Clone)]
pub struct CameraFramesReport {
    /// Pose of each written frame `frame_NNN.png`.
    pub poses: Vec<Pose>,
    /// Mean render time of a frame.
    pub per_frame: Duration,
}

/// Writes `n` perspective frames of `world` seen by `cam` into `dir`, each with the exact
/// answer of the same pose: `frame_NNN.png` (the camera image), `frame_NNN_labels.png`
/// (16-bit world labels under each pixel, 65535 where no ground of the world is seen),
/// `bev_NNN.png` + `bev_NNN_mask.png` (the data engine's BEV of the pose and its mask, what
/// `pacer bev` should make of the frame), plus `camera.yaml` (the camera) and `poses.json`.
/// Poses are those of [`write_bev_samples`] (walkways and anywhere, in turn), seeded by `seed`.
pub fn write_camera_frames(
    world: &World,
    cam: &crate::camera::Camera,
    dir: &Path,
    n: usize,
    seed: u64,
) -> Result<CameraFramesReport> {
    let rdr = BevRenderer::new(&BevCamera::default())?;
    let fp = rdr.camera().footprint();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xca3e);
    let walk = world.walkway_labels();
    let mut poses = Vec::with_capacity(n);
    let mut total = Duration::ZERO;
    pacer_core::atomic_write(&dir.join("camera.yaml"), cam.to_yaml().as_bytes())?;
    for i in 0..n {
        let pose = if i % 2 == 0 {
            rdr.random_pose_on(world, &mut rng, &walk)?
        } else {
            rdr.random_pose(world, &mut rng)?
        };
        let t = Instant::now();
        let frame = crate::camera::render_camera(world, &pose, cam)?;
        total += t.elapsed();
        let (w, h) = frame.rgb.dimensions();
        let labels = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w, h, frame.labels)
            .ok_or_else(|| WorldError::Invalid("label buffer size mismatch".into()))?;
        let bev = rdr.render(world, &pose)?;
        let mask: Vec<u8> = bev.valid.iter().map(|v| if *v { 255 } else { 0 }).collect();
        let mask = GrayImage::from_raw(fp.cols as u32, fp.rows as u32, mask)
            .ok_or_else(|| WorldError::Invalid("mask buffer size mismatch".into()))?;
        pacer_core::write_png(&frame.rgb, &dir.join(format!("frame_{i:03}.png")))?;
        pacer_core::write_png(&labels, &dir.join(format!("frame_{i:03}_labels.png")))?;
        pacer_core::write_png(&bev.rgb, &dir.join(format!("bev_{i:03}.png")))?;
        pacer_core::write_png(&mask, &dir.join(format!("bev_{i:03}_mask.png")))?;
        poses.push(pose);
    }
    let json = serde_json::to_vec_pretty(&poses)
        .map_err(|e| WorldError::Invalid(format!("poses.json: {e}")))?;
    pacer_core::atomic_write(&dir.join("poses.json"), &json)?;
    Ok(CameraFramesReport {
        poses,
        per_frame: total / n.max(1) as u32,
    })
}
