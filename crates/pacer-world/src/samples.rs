//! Sample BEV views of a world, written as PNGs for a person to look at (`pacer data world
//! --bev-samples N`): what the default camera sees from poses on and off the walkways, with
//! their labels, and the render times of the plain and the D_synthetic (re-textured) path.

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
