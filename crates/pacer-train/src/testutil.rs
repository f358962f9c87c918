//! Test helpers: a tiny example engine over hand-made BEV frames cut from the shipped
//! textures, so trainer tests run in seconds without rendering worlds.

use std::sync::Arc;

use image::RgbImage;
use pacer_core::terrain::bundled_terrain_dir;
use pacer_core::{TerrainGroup, TerrainLibrary};
use pacer_data::bank::BankConfig;
use pacer_data::dataset::{ExampleConfig, ExampleEngine};
use pacer_data::source::{FrameSource, LabelNames};
use pacer_data::BevView;

/// Frames of 256 x 128 split into vertical bands of three campus terrains, in rotating order.
pub fn frame_engine(pairs: usize, seed: u64) -> Arc<ExampleEngine> {
    let lib = TerrainLibrary::load(&bundled_terrain_dir()).unwrap();
    let names = ["concrete", "grass", "bush", "marble_rock"];
    let tex: Vec<&RgbImage> = names
        .iter()
        .map(|n| &lib.class(TerrainGroup::Campus, n).unwrap().textures[0].image)
        .collect();
    let (w, h) = (256u32, 128u32);
    let mut frames = Vec::new();
    for f in 0..6u32 {
        let mut rgb = RgbImage::new(w, h);
        let mut labels = vec![0u16; (w * h) as usize];
        let mut valid = vec![true; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                let band = ((x + f * 37) / 86 + f) % 4;
                let t = tex[band as usize];
                rgb.put_pixel(x, y, *t.get_pixel((x + 13 * f) % 256, (y + 7 * f) % 256));
                labels[(y * w + x) as usize] = band as u16;
                // A trapezoid-ish mask: bottom corners invalid.
                if y > h - 20 && (x < 20 || x > w - 20) {
                    valid[(y * w + x) as usize] = false;
                }
            }
        }
        let names = LabelNames::new(
            names
                .iter()
                .enumerate()
                .map(|(i, n)| (i as u16, n.to_string())),
        );
        frames.push((BevView { rgb, valid, labels }, names, format!("frame{f}")));
    }
    let source = Arc::new(FrameSource::new(frames).unwrap());
    let synthetic: Vec<_> = ["mud", "snow"]
        .iter()
        .map(|n| lib.class(TerrainGroup::Novel, n).unwrap())
        .collect();
    let config = ExampleConfig {
        pairs,
        ..ExampleConfig::default()
    };
    let bank = BankConfig {
        per_terrain: 16,
        max_views: 64,
        ..BankConfig::default()
    };
    Arc::new(ExampleEngine::build(source, &synthetic, config, &bank, seed).unwrap())
}

/// burn's device seed may be global: tests that seed and build models in parallel would draw
/// from one RNG in racing order and get different initial weights. They take this lock.
pub fn model_lock() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}
