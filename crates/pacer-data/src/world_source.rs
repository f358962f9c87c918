//! [`WorldSource`]: labelled BEV views rendered from aerial [`World`]s, the view source of
//! D_real / D_shuffled / D_synthetic on generated (or loaded) worlds.
//!
//! Poses are a mix of uniformly random ones and walkway poses (standing on a path and heading
//! along it, as a robot driving around campus would), see [`WorldSource::walkway_fraction`].
//! D_synthetic overrides go through [`BevRenderer::render_with_prepared`], so replaced terrains
//! are laid on the ground and blurred like the world's own.

use std::collections::BTreeMap;

use pacer_core::{TerrainLibrary, Texture};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::bev::{BevCamera, BevRenderer, BevView};
use crate::error::{DataError, Result};
use crate::source::{ViewKey, ViewSource};
use crate::splits::{Split, TerrainSplits};
use crate::texture::PreparedTexture;
use crate::world::{World, WorldConfig};

/// Views of a set of worlds through one camera.
#[derive(Debug, Clone)]
pub struct WorldSource {
    worlds: Vec<World>,
    walkways: Vec<Vec<u16>>,
    renderer: BevRenderer,
    walkway_fraction: f64,
    prepared: BTreeMap<String, PreparedTexture>,
}

impl WorldSource {
    /// Views of `worlds` through `camera`; half of the poses on walkways.
    pub fn new(worlds: Vec<World>, camera: &BevCamera) -> Result<Self> {
        if worlds.is_empty() {
            return Err(DataError::Invalid(
                "a world source needs at least one world".into(),
            ));
        }
        let walkways = worlds.iter().map(World::walkway_labels).collect();
        Ok(WorldSource {
            worlds,
            walkways,
            renderer: BevRenderer::new(camera)?,
            walkway_fraction: 0.5,
            prepared: BTreeMap::new(),
        })
    }

    /// Generates `count` training worlds (campus style, [`Split::Train`]) with seeds `seed`,
    /// `seed + 1`, ... in parallel, each of `size x size` pixels (other settings default).
    pub fn generate(
        lib: &TerrainLibrary,
        splits: &TerrainSplits,
        count: usize,
        size: usize,
        seed: u64,
        camera: &BevCamera,
    ) -> Result<Self> {
        let worlds = (0..count as u64)
            .into_par_iter()
            .map(|i| {
                let cfg = WorldConfig {
                    seed: seed.wrapping_add(i),
                    width: size,
                    height: size,
                    ..WorldConfig::default()
                };
                World::generate(lib, splits, Split::Train, &cfg)
            })
            .collect::<Result<Vec<_>>>()?;
        WorldSource::new(worlds, camera)
    }

    /// Share of walkway poses.
    pub fn walkway_fraction(&self) -> f64 {
        self.walkway_fraction
    }

    /// Prepares override textures once (D_synthetic), instead of per rendered view.
    pub fn prepare<'a>(&mut self, textures: impl IntoIterator<Item = &'a Texture>) {
        for t in textures {
            self.prepared
                .entry(t.file.clone())
                .or_insert_with(|| PreparedTexture::new(t));
        }
    }

    /// The worlds.
    pub fn worlds(&self) -> &[World] {
        &self.worlds
    }

    /// The renderer (camera and sampling pattern).
    pub fn renderer(&self) -> &BevRenderer {
        &self.renderer
    }

    fn world(&self, scene: usize) -> Result<&World> {
        self.worlds
            .get(scene)
            .ok_or_else(|| DataError::Invalid(format!("no world {scene}")))
    }
}

impl ViewSource for WorldSource {
    fn num_scenes(&self) -> usize {
        self.worlds.len()
    }

    fn scene_labels(&self, scene: usize) -> Vec<(u16, String)> {
        self.worlds
            .get(scene)
            .map(|w| {
                w.legend
                    .entries
                    .iter()
                    .map(|e| (e.index, e.name.clone()))
                    .collect()
            })
            .unwrap_or_default()
    }

    fn sample_key(&self, rng: &mut ChaCha8Rng) -> Result<ViewKey> {
        let scene = rng.random_range(0..self.worlds.len());
        let world = &self.worlds[scene];
        let mut last = None;
        // The pose samplers may accept a pose whose view grazes the world edge by less than a
        // pixel; such a pose would fail to render, so draw again.
        for _ in 0..16 {
            let pose = if rng.random_bool(self.walkway_fraction) {
                self.renderer
                    .random_pose_on(world, rng, &self.walkways[scene])?
            } else {
                self.renderer.random_pose(world, rng)?
            };
            if self.renderer.fits(world, &pose) {
                return Ok(ViewKey { scene, pose });
            }
            last = Some(pose);
        }
        Err(DataError::Invalid(format!(
            "world {scene}: no pose whose view fits in 16 draws (last {last:?})"
        )))
    }

    fn scene_name(&self, scene: usize) -> String {
        format!("world {scene}")
    }

    fn view_size(&self) -> (u32, u32) {
        let cam = self.renderer.camera();
        (cam.width as u32, cam.height as u32)
    }

    fn render(&self, key: &ViewKey) -> Result<BevView> {
        self.renderer.render(self.world(key.scene)?, &key.pose)
    }

    fn view_labels(&self, key: &ViewKey) -> Result<(Vec<u16>, Vec<bool>)> {
        // The renderer labels a cell by the world label under its centre; looking those up
        // directly skips the (much costlier) colour sampling.
        let world = self.world(key.scene)?;
        let width = self.renderer.camera().width;
        let mut valid = self.renderer.valid().to_vec();
        let mut labels = vec![0u16; valid.len()];
        for (i, ok) in valid.iter_mut().enumerate() {
            if *ok {
                let (x, y) = self.renderer.ground_point(&key.pose, i / width, i % width);
                match world.label_at(x, y) {
                    Some(l) => labels[i] = l,
                    None => *ok = false,
                }
            }
        }
        Ok((labels, valid))
    }

    fn render_overridden(
        &self,
        key: &ViewKey,
        overrides: &[(u16, &Texture)],
        seed: u64,
    ) -> Result<BevView> {
        let fresh: Vec<(u16, PreparedTexture)> = overrides
            .iter()
            .filter(|(_, t)| !self.prepared.contains_key(&t.file))
            .map(|(l, t)| (*l, PreparedTexture::new(t)))
            .collect();
        let refs: Vec<(u16, &PreparedTexture)> = overrides
            .iter()
            .filter_map(|(l, t)| {
                self.prepared
                    .get(&t.file)
                    .map(|p| (*l, p))
                    .or_else(|| fresh.iter().find(|(fl, _)| fl == l).map(|(fl, p)| (*fl, p)))
            })
            .collect();
        self.renderer
            .render_with_prepared(self.world(key.scene)?, &key.pose, &refs, seed)
    }
}

/// The example engine on rendered worlds: terrain banks from `source`'s views, texture banks
/// for every texture of the synthetic-train kinds of `splits` (prepared once for rendering).
pub fn world_engine(
    lib: &TerrainLibrary,
    splits: &TerrainSplits,
    mut source: WorldSource,
    config: crate::dataset::ExampleConfig,
    bank_config: &crate::bank::BankConfig,
    seed: u64,
) -> Result<crate::dataset::ExampleEngine> {
    let synthetic = splits.synthetic_train_classes(lib);
    source.prepare(synthetic.iter().flat_map(|c| c.textures.iter()));
    crate::dataset::ExampleEngine::build(
        std::sync::Arc::new(source),
        &synthetic,
        config,
        bank_config,
        seed,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bank::BankConfig;
    use crate::dataset::{DatasetKind, ExampleConfig, ExampleStream, NO_LABEL};
    use pacer_core::terrain::bundled_terrain_dir;
    use std::sync::{Arc, OnceLock};

    fn engine() -> &'static Arc<crate::dataset::ExampleEngine> {
        static E: OnceLock<Arc<crate::dataset::ExampleEngine>> = OnceLock::new();
        E.get_or_init(|| {
            let lib = TerrainLibrary::load(&bundled_terrain_dir()).unwrap();
            let splits = TerrainSplits::new(&lib);
            let src =
                WorldSource::generate(&lib, &splits, 1, 640, 3, &BevCamera::default()).unwrap();
            let bank_cfg = BankConfig {
                per_terrain: 24,
                max_views: 96,
                ..BankConfig::default()
            };
            Arc::new(
                world_engine(&lib, &splits, src, ExampleConfig::default(), &bank_cfg, 1).unwrap(),
            )
        })
    }

    #[test]
    fn label_pass_matches_the_render() {
        let e = engine();
        let src = e.source();
        let mut rng = crate::source::derive_rng(4, 4, 4);
        for _ in 0..5 {
            let key = src.sample_key(&mut rng).unwrap();
            let view = src.render(&key).unwrap();
            let (labels, valid) = src.view_labels(&key).unwrap();
            assert_eq!(valid, view.valid);
            let n = valid.iter().filter(|&&v| v).count();
            let same = (0..valid.len())
                .filter(|&i| valid[i] && labels[i] == view.labels[i])
                .count();
            // Equal up to float rounding of a centre exactly on a pixel edge.
            assert!(same * 1000 >= n * 999, "{same} of {n}");
        }
    }

    #[test]
    fn rendered_examples_of_all_datasets_are_consistent() {
        let e = engine();
        assert!(e.has_synthetic());
        // Most campus classes of a world get a bank; texture banks exist for every novel kind.
        assert!(
            e.terrain_bank().keys().count() >= 5,
            "{:?}",
            e.terrain_bank().keys().collect::<Vec<_>>()
        );
        let mut s = ExampleStream::new(e.clone(), 9);
        let batch = s.batch(&DatasetKind::ALL, 24).unwrap();
        for ex in &batch {
            assert_eq!(ex.dimensions(), (256, 128));
            assert_eq!(ex.context.patch_size(), (32, 32));
            for (a, b) in &ex.pairs {
                assert_eq!(ex.ordering.compare(a, b), Some(std::cmp::Ordering::Less));
            }
            let valid = ex.valid.iter().filter(|&&v| v).count();
            assert!(valid > 15_000, "{valid}");
            for ((&t, &l), &v) in ex.target.iter().zip(&ex.labels).zip(&ex.valid) {
                assert!((0.0..=1.0).contains(&t));
                assert_eq!(v, l != NO_LABEL);
            }
        }
        // D_synthetic: replaced pixels differ from the plain render of the same pose.
        let syn = batch
            .iter()
            .find(|ex| ex.dataset == DatasetKind::Synthetic)
            .expect("a synthetic example among 24");
        let plain = e
            .source()
            .render(&crate::source::ViewKey {
                scene: syn.scene,
                pose: syn.pose,
            })
            .unwrap();
        let k = syn
            .terrains
            .iter()
            .position(|t| *t == syn.replaced[0].name)
            .unwrap() as u16;
        let (mut same, mut total) = (0, 0);
        for (i, &l) in syn.labels.iter().enumerate() {
            if l == k {
                total += 1;
                let (x, y) = ((i % 256) as u32, (i / 256) as u32);
                same += usize::from(plain.rgb.get_pixel(x, y) == syn.bev.get_pixel(x, y));
            }
        }
        assert!(
            total > 0 && same * 10 < total,
            "{same} of {total} unchanged"
        );
    }
}
