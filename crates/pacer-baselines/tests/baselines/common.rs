//! Shared helpers: the lock for burn's process-wide device seed, hand-made data and a small
//! rendered world.

use std::sync::{Mutex, MutexGuard};

use image::RgbImage;
use pacer_core::Patch;
use pacer_data::bank::PatchBank;
use rand::{Rng, SeedableRng};

static MODEL_LOCK: Mutex<()> = Mutex::new(());

/// Held by every test that seeds burn's device (the seed is process-wide).
pub fn model_lock() -> MutexGuard<'static, ()> {
    MODEL_LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

/// Base colours of the hand-made classes.
pub const COLOURS: [(&str, [u8; 3]); 3] = [
    ("blue", [40, 60, 200]),
    ("green", [50, 170, 60]),
    ("grey", [128, 128, 128]),
];

/// A `w x h` image of a class colour with per-pixel noise of +-20.
pub fn noisy(base: [u8; 3], w: u32, h: u32, seed: u64) -> RgbImage {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    RgbImage::from_fn(w, h, |_, _| {
        let n: i16 = rng.random_range(-20..=20);
        image::Rgb(base.map(|c| (i16::from(c) + n).clamp(0, 255) as u8))
    })
}

/// A bank of `per` noisy 32 x 32 patches of each hand-made class.
pub fn colour_bank(per: usize, seed: u64) -> PatchBank {
    let mut bank = PatchBank::new();
    for (k, (name, base)) in COLOURS.iter().enumerate() {
        for i in 0..per {
            let s = seed * 1000 + (k * per + i) as u64;
            bank.insert(
                *name,
                Patch::new(noisy(*base, 32, 32, s), format!("{name} {i}")),
            );
        }
    }
    bank
}

/// The BEV camera's validity mask.
pub fn bev_mask() -> Vec<bool> {
    pacer_data::BevCamera::default().valid_mask()
}

/// One 512 x 512 campus world of the bundled terrain (seed `seed`), ready to render views.
pub fn bundled_world_source(seed: u64) -> pacer_data::world_source::WorldSource {
    let lib =
        pacer_core::TerrainLibrary::load(&pacer_core::terrain::bundled_terrain_dir()).unwrap();
    let splits = pacer_data::TerrainSplits::new(&lib);
    pacer_data::world_source::WorldSource::generate(
        &lib,
        &splits,
        1,
        512,
        seed,
        &pacer_data::BevCamera::default(),
    )
    .unwrap()
}
