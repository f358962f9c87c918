//! Aerial worlds: an RGB map and an exact per-pixel label map built from terrain textures.
//!
//! [`World::generate`] runs two separate steps: [`layout`](crate::layout) (the label map, pure
//! geometry) then [`texture`](crate::texture) (the RGB image). A world is stored as three
//! files in a folder: `world.png` (RGB), `labels.png` (8-bit grey, the label value of each
//! pixel) and `legend.json` ([`Legend`]). Generation is deterministic: the same library, split,
//! and [`WorldConfig`] give byte-identical files.
//!
//! Label values are indices into the library's classes
//! ([`TerrainLibrary::classes`](pacer_core::TerrainLibrary), sorted by group then name), so one
//! class keeps its label across all worlds of one library; the legend lists only the labels
//! present in the world, and every label it lists covers at least a few square metres.

use std::collections::BTreeMap;
use std::path::Path;

use image::{GrayImage, RgbImage};
use pacer_core::{atomic_write_with, CoreError, TerrainGroup, TerrainLibrary};
use serde::{Deserialize, Serialize};

use crate::error::{Result, WorldError};
use crate::layout::{generate_layout, style_group, Layout, LayoutRequest, WorldStyle};
use crate::splits::{Split, TerrainSplits};
use crate::texture::{render_layout, shade_map, PreparedTexture, ShadeMap};

/// One label value of a world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LegendEntry {
    /// Label value used in [`World::labels`] and `labels.png`.
    pub index: u16,
    /// Terrain class (campus) or kind (novel) name, e.g. `grass`.
    pub name: String,
    /// Which group the class belongs to.
    pub group: TerrainGroup,
    /// Texture file (relative to the terrain root) used for this label.
    pub texture: String,
}

/// How a world was made (recorded in `legend.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldInfo {
    /// Style.
    pub style: WorldStyle,
    /// Seed.
    pub seed: u64,
    /// Split the textures were drawn from.
    pub split: Split,
    /// [`SPLIT_VERSION`](crate::splits::SPLIT_VERSION) of that split.
    pub split_version: String,
    /// Scene kind chosen by the generator (`campus`, `novel/beach`, ...).
    pub scene: String,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
}

/// `legend.json`: label index -> terrain, and the world's resolution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Legend {
    /// Metres per pixel.
    pub resolution_m_per_px: f32,
    /// One entry per label value present in the world, sorted by index.
    pub entries: Vec<LegendEntry>,
    /// Generation record (absent for worlds not made by [`World::generate`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub world: Option<WorldInfo>,
}

/// Resolutions a world may have, metres per pixel: a millimetre to ten metres covers every
/// aerial or BEV source; a value outside is a unit slip or a hostile file (1e30 m/px makes
/// every cell a light year wide).
pub const WORLD_RESOLUTIONS: std::ops::RangeInclusive<f32> = 0.001..=10.0;

impl Legend {
    /// What is wrong with a legend read from a file, if anything: a resolution outside
    /// [`WORLD_RESOLUTIONS`], or a label value listed twice.
    pub fn check(&self) -> std::result::Result<(), String> {
        let r = self.resolution_m_per_px;
        if !WORLD_RESOLUTIONS.contains(&r) {
            return Err(format!(
                "world resolution {r} m/px is outside {}..={} m/px",
                WORLD_RESOLUTIONS.start(),
                WORLD_RESOLUTIONS.end()
            ));
        }
        let mut seen = BTreeMap::new();
        for (k, e) in self.entries.iter().enumerate() {
            if let Some(first) = seen.insert(e.index, k) {
                return Err(format!(
                    "legend entries {} and {} both list label {} (`{}`); each label is listed once",
                    first + 1,
                    k + 1,
                    e.index,
                    e.name
                ));
            }
        }
        Ok(())
    }
}

/// An aerial map with exact labels.
///
/// World frame: pixel `(row, col)` covers x in `[col*res, (col+1)*res)` metres and
/// y in `[(H-1-row)*res, (H-row)*res)`: x to the right, y up, origin at the lower-left
/// corner, as Nav2 maps.
#[derive(Debug, Clone)]
pub struct World {
    /// RGB aerial image, `width x height` pixels.
    pub rgb: RgbImage,
    /// Row-major label per pixel (an index into `legend.entries`' `index` values).
    pub labels: Vec<u16>,
    /// What each label means.
    pub legend: Legend,
    /// The shading (brightness variation, shadows) baked into `rgb`, when known (generated
    /// worlds; not saved). Texture replacement applies it to the new textures too.
    pub shade: Option<ShadeMap>,
    /// Labels of walkway terrain (`walkway: true` in the library's `terrains.yaml`), when
    /// known (generated worlds; not saved, so that `legend.json` keeps its format).
    pub walkways: Vec<u16>,
}

/// Parameters of [`World::generate`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldConfig {
    /// Style.
    pub style: WorldStyle,
    /// Seed.
    pub seed: u64,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Metres per pixel (default 0.05).
    pub resolution: f64,
    /// Soft shadows of hedges and trees (default on).
    pub shadows: bool,
}

impl Default for WorldConfig {
    /// A 2048 x 2048 campus world at 0.05 m/px (102.4 m square), seed 0, with shadows.
    fn default() -> Self {
        WorldConfig {
            style: WorldStyle::Campus,
            seed: 0,
            width: 2048,
            height: 2048,
            resolution: 0.05,
            shadows: true,
        }
    }
}

impl World {
    /// A world from its parts; checks that sizes match and every label is in the legend.
    pub fn new(rgb: RgbImage, labels: Vec<u16>, legend: Legend) -> Result<Self> {
        let n = rgb.width() as usize * rgb.height() as usize;
        if n == 0 || labels.len() != n {
            return Err(WorldError::Invalid(format!(
                "world image is {} x {} (width x height) but there are {} labels",
                rgb.width(),
                rgb.height(),
                labels.len()
            )));
        }
        legend.check().map_err(WorldError::Invalid)?;
        let known: std::collections::BTreeSet<u16> =
            legend.entries.iter().map(|e| e.index).collect();
        if let Some(l) = labels.iter().find(|l| !known.contains(l)) {
            return Err(WorldError::Invalid(format!(
                "label {l} is not in the legend"
            )));
        }
        Ok(World {
            rgb,
            labels,
            legend,
            shade: None,
            walkways: Vec::new(),
        })
    }

    /// Generates a world: layout (label map) then texturing. Campus style uses the campus
    /// classes; novel style the novel kinds that `split` allows (train: synthetic-train,
    /// test: unseen-test, all: every kind).
    pub fn generate(
        lib: &TerrainLibrary,
        splits: &TerrainSplits,
        split: Split,
        cfg: &WorldConfig,
    ) -> Result<World> {
        let layout = Self::layout(lib, splits, split, cfg)?;
        Self::from_layout(lib, splits, split, cfg, &layout)
    }

    /// Step 1 of [`World::generate`]: the label map only.
    pub fn layout(
        lib: &TerrainLibrary,
        splits: &TerrainSplits,
        split: Split,
        cfg: &WorldConfig,
    ) -> Result<Layout> {
        if lib.classes.len() > 256 {
            return Err(WorldError::Invalid(format!(
                "the terrain library has {} classes; labels.png holds at most 256",
                lib.classes.len()
            )));
        }
        let group = style_group(cfg.style);
        let classes: Vec<(u16, &pacer_core::TerrainClass)> = lib
            .classes
            .iter()
            .enumerate()
            .filter(|(_, c)| {
                c.group == group
                    && splits
                        .role(c.group, &c.name)
                        .is_some_and(|r| r.allowed_in(split))
            })
            .map(|(i, c)| (i as u16, c))
            .collect();
        // The resolution stored in legend.json is an f32: lay out with exactly that value so
        // generated and reloaded worlds share one frame.
        let resolution = f64::from(cfg.resolution as f32);
        generate_layout(&LayoutRequest {
            style: cfg.style,
            seed: cfg.seed,
            width: cfg.width,
            height: cfg.height,
            resolution,
            lib,
            classes,
        })
    }

    /// Step 2 of [`World::generate`]: textures a layout.
    pub fn from_layout(
        lib: &TerrainLibrary,
        splits: &TerrainSplits,
        split: Split,
        cfg: &WorldConfig,
        layout: &Layout,
    ) -> Result<World> {
        let counts = layout.label_counts();
        let mut textures: BTreeMap<u16, PreparedTexture> = BTreeMap::new();
        let mut entries = Vec::new();
        let mut walkways = Vec::new();
        for (&label, _) in counts.iter() {
            let class = lib.classes.get(label as usize).ok_or_else(|| {
                WorldError::Invalid(format!("layout label {label} is not a library class"))
            })?;
            let ti = layout.textures.get(&label).copied().unwrap_or(0);
            let tex = class.textures.get(ti).ok_or_else(|| {
                WorldError::Invalid(format!("class {} has no texture {ti}", class.name))
            })?;
            let mut p = PreparedTexture::new(tex);
            p.kind = class.name.clone();
            textures.insert(label, p);
            if lib
                .meta
                .entry(class.group, &class.name)
                .is_some_and(|e| e.walkway)
            {
                walkways.push(label);
            }
            entries.push(LegendEntry {
                index: label,
                name: class.name.clone(),
                group: class.group,
                texture: tex.file.clone(),
            });
        }
        let shade = shade_map(layout, cfg.seed, cfg.shadows);
        let rgb = render_layout(layout, &textures, cfg.seed, &shade);
        Ok(World {
            rgb,
            labels: layout.labels.clone(),
            legend: Legend {
                resolution_m_per_px: layout.resolution as f32,
                entries,
                world: Some(WorldInfo {
                    style: cfg.style,
                    seed: cfg.seed,
                    split,
                    split_version: splits.version.clone(),
                    scene: layout.scene.clone(),
                    width: layout.width,
                    height: layout.height,
                }),
            },
            shade: Some(shade),
            walkways,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.rgb.width() as usize
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.rgb.height() as usize
    }

    /// Metres per pixel.
    pub fn resolution(&self) -> f64 {
        f64::from(self.legend.resolution_m_per_px)
    }

    /// Width in metres.
    pub fn width_m(&self) -> f64 {
        self.width() as f64 * self.resolution()
    }

    /// Height in metres.
    pub fn height_m(&self) -> f64 {
        self.height() as f64 * self.resolution()
    }

    /// Label of the pixel containing world point `(x, y)` metres; None outside the world.
    pub fn label_at(&self, x_m: f64, y_m: f64) -> Option<u16> {
        let res = self.resolution();
        let col = (x_m / res).floor();
        let row = (self.height() as f64 - y_m / res).floor();
        if !(col >= 0.0 && row >= 0.0 && col < self.width() as f64 && row < self.height() as f64) {
            return None;
        }
        Some(self.labels[row as usize * self.width() + col as usize])
    }

    /// Legend entry of a label.
    pub fn entry(&self, label: u16) -> Option<&LegendEntry> {
        self.legend.entries.iter().find(|e| e.index == label)
    }

    /// Label of a class or kind name, if present.
    pub fn label_of(&self, name: &str) -> Option<u16> {
        self.legend
            .entries
            .iter()
            .find(|e| e.name == name)
            .map(|e| e.index)
    }

    /// Labels of walkway terrain present in the world (see [`World::walkways`]), sorted, for
    /// walkway-biased poses; empty for a world loaded from files until
    /// [`World::mark_walkways`].
    pub fn walkway_labels(&self) -> Vec<u16> {
        self.walkways.clone()
    }

    /// Sets [`World::walkways`] from a library's metadata by the legend's names: a world
    /// loaded from files does not record them.
    pub fn mark_walkways(&mut self, meta: &pacer_core::TerrainMeta) {
        self.walkways = self
            .legend
            .entries
            .iter()
            .filter(|e| meta.entry(e.group, &e.name).is_some_and(|m| m.walkway))
            .map(|e| e.index)
            .collect();
    }

    /// Pixel count of each legend label.
    pub fn label_counts(&self) -> BTreeMap<u16, u64> {
        let mut m = BTreeMap::new();
        for &l in &self.labels {
            *m.entry(l).or_insert(0) += 1;
        }
        m
    }

    /// `labels.png` content: one grey value (= label) per pixel.
    pub fn labels_image(&self) -> Result<GrayImage> {
        let mut v = Vec::with_capacity(self.labels.len());
        for &l in &self.labels {
            v.push(u8::try_from(l).map_err(|_| {
                WorldError::Invalid(format!("label {l} does not fit an 8-bit labels.png"))
            })?);
        }
        GrayImage::from_raw(self.width() as u32, self.height() as u32, v)
            .ok_or_else(|| WorldError::Invalid("label buffer size mismatch".into()))
    }

    /// Writes `world.png`, `labels.png` and `legend.json` into `dir` (created if needed),
    /// each atomically.
    pub fn save(&self, dir: &Path) -> Result<()> {
        let labels = self.labels_image()?;
        pacer_core::write_png(&self.rgb, &dir.join("world.png"))?;
        pacer_core::write_png(&labels, &dir.join("labels.png"))?;
        let mut json = serde_json::to_vec_pretty(&self.legend)
            .map_err(|e| WorldError::Invalid(format!("legend: {e}")))?;
        json.push(b'\n');
        let p = dir.join("legend.json");
        atomic_write_with(&p, |w| std::io::Write::write_all(w, &json))?;
        Ok(())
    }

    /// Reads a world written by [`World::save`].
    pub fn load(dir: &Path) -> Result<World> {
        let lp = dir.join("legend.json");
        let text = std::fs::read_to_string(&lp).map_err(|e| CoreError::io(&lp, e))?;
        let legend: Legend = serde_json::from_str(&text)
            .map_err(|e| CoreError::format(&lp, format!("bad legend: {e}")))?;
        // Bounded like every other image pacer reads: dimensions from the header first, then
        // decoding under an allocation limit, so a forged header cannot allocate gigabytes.
        let limits = pacer_core::InputLimits::default();
        let wp = dir.join("world.png");
        let rgb = limits.read_image(&wp, "world image")?.to_rgb8();
        let gp = dir.join("labels.png");
        let gray = limits.read_image(&gp, "label map")?.to_luma8();
        if gray.dimensions() != rgb.dimensions() {
            return Err(CoreError::format(
                &gp,
                format!(
                    "labels are {:?} but world.png is {:?}",
                    gray.dimensions(),
                    rgb.dimensions()
                ),
            )
            .into());
        }
        let labels = gray.as_raw().iter().map(|&v| u16::from(v)).collect();
        World::new(rgb, labels, legend).map_err(|e| match e {
            WorldError::Invalid(m) => CoreError::format(dir, m).into(),
            e => e,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pacer_core::terrain::bundled_terrain_dir;
    use std::sync::OnceLock;

    pub(crate) fn lib() -> &'static TerrainLibrary {
        static LIB: OnceLock<TerrainLibrary> = OnceLock::new();
        LIB.get_or_init(|| TerrainLibrary::load(&bundled_terrain_dir()).unwrap())
    }

    fn cfg(style: WorldStyle, seed: u64, n: usize) -> WorldConfig {
        WorldConfig {
            style,
            seed,
            width: n,
            height: n,
            ..WorldConfig::default()
        }
    }

    #[test]
    fn same_seed_same_bytes_different_seed_different() {
        let lib = lib();
        let s = TerrainSplits::new(lib);
        let c = cfg(WorldStyle::Campus, 7, 512);
        let a = World::generate(lib, &s, Split::Train, &c).unwrap();
        let b = World::generate(lib, &s, Split::Train, &c).unwrap();
        assert_eq!(a.labels, b.labels);
        assert_eq!(a.rgb.as_raw(), b.rgb.as_raw());
        let (da, db) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        a.save(da.path()).unwrap();
        b.save(db.path()).unwrap();
        for f in ["world.png", "labels.png", "legend.json"] {
            let x = std::fs::read(da.path().join(f)).unwrap();
            let y = std::fs::read(db.path().join(f)).unwrap();
            assert!(x == y, "{f} differs between two runs with one seed");
        }
        let d = World::generate(lib, &s, Split::Train, &cfg(WorldStyle::Campus, 8, 512)).unwrap();
        assert_ne!(a.labels, d.labels);
        assert_ne!(a.rgb.as_raw(), d.rgb.as_raw());
    }

    #[test]
    fn legend_lists_exactly_the_labels_present_and_save_load_round_trips() {
        let lib = lib();
        let s = TerrainSplits::new(lib);
        for (style, seed) in [
            (WorldStyle::Campus, 1),
            (WorldStyle::Novel, 2),
            (WorldStyle::Novel, 3),
        ] {
            let w = World::generate(lib, &s, Split::All, &cfg(style, seed, 512)).unwrap();
            let present: Vec<u16> = w.label_counts().keys().copied().collect();
            let listed: Vec<u16> = w.legend.entries.iter().map(|e| e.index).collect();
            assert_eq!(present, listed);
            for e in &w.legend.entries {
                let class = &lib.classes[e.index as usize];
                assert_eq!(class.name, e.name);
                assert!(class.textures.iter().any(|t| t.file == e.texture));
                assert!(w.label_counts()[&e.index] >= 400, "{} too small", e.name);
            }
            let dir = tempfile::tempdir().unwrap();
            w.save(dir.path()).unwrap();
            let back = World::load(dir.path()).unwrap();
            assert_eq!(back.labels, w.labels);
            assert_eq!(back.rgb, w.rgb);
            assert_eq!(back.legend, w.legend);
            let mut back = back;
            assert!(back.walkway_labels().is_empty());
            back.mark_walkways(&lib.meta);
            assert_eq!(back.walkway_labels(), w.walkway_labels());
            if seed == 1 {
                // A labels.png whose header claims 100000 x 100000 px is refused before decoding.
                let mut png = std::fs::read(dir.path().join("labels.png")).unwrap();
                png[16..20].copy_from_slice(&100_000u32.to_be_bytes());
                png[20..24].copy_from_slice(&100_000u32.to_be_bytes());
                let crc = crc32fast::hash(&png[12..29]);
                png[29..33].copy_from_slice(&crc.to_be_bytes());
                std::fs::write(dir.path().join("labels.png"), png).unwrap();
                let e = World::load(dir.path()).unwrap_err().to_string();
                assert!(
                    e.contains("labels.png") && e.contains("100000 x 100000"),
                    "{e}"
                );
            }
        }
    }

    #[test]
    fn campus_world_has_walkways_and_vegetation_of_every_class() {
        let lib = lib();
        let s = TerrainSplits::new(lib);
        let w = World::generate(lib, &s, Split::Test, &cfg(WorldStyle::Campus, 3, 1024)).unwrap();
        let names: Vec<&str> = w.legend.entries.iter().map(|e| e.name.as_str()).collect();
        for n in [
            "asphalt",
            "bush",
            "concrete",
            "grass",
            "marble_rock",
            "mulch",
            "pebble_pavement",
            "red_brick",
            "yellow_brick",
        ] {
            assert!(names.contains(&n), "{n} missing from {names:?}");
        }
        assert!(!w.walkway_labels().is_empty());
    }

    #[test]
    fn novel_worlds_respect_the_split() {
        let lib = lib();
        let s = TerrainSplits::new(lib);
        for seed in 0..4 {
            let te =
                World::generate(lib, &s, Split::Test, &cfg(WorldStyle::Novel, seed, 384)).unwrap();
            assert!(te.legend.entries.len() >= 3);
            for e in &te.legend.entries {
                assert!(
                    s.unseen_test_kinds().contains(&e.name.as_str()),
                    "{}",
                    e.name
                );
            }
            let tr =
                World::generate(lib, &s, Split::Train, &cfg(WorldStyle::Novel, seed, 384)).unwrap();
            for e in &tr.legend.entries {
                assert!(
                    s.synthetic_train_kinds().contains(&e.name.as_str()),
                    "{}",
                    e.name
                );
            }
        }
    }

    #[test]
    fn label_at_follows_the_nav2_frame() {
        let lib = lib();
        let s = TerrainSplits::new(lib);
        let w = World::generate(lib, &s, Split::All, &cfg(WorldStyle::Campus, 5, 256)).unwrap();
        let res = w.resolution();
        // Lower-left pixel is (row H-1, col 0).
        assert_eq!(
            w.label_at(0.5 * res, 0.5 * res),
            Some(w.labels[(w.height() - 1) * w.width()])
        );
        assert_eq!(
            w.label_at(0.5 * res, w.height_m() - 0.5 * res),
            Some(w.labels[0])
        );
        assert_eq!(w.label_at(-0.01, 1.0), None);
        assert_eq!(w.label_at(1.0, w.height_m() + 0.01), None);
    }

    #[test]
    fn too_small_or_empty_inputs_fail() {
        let lib = lib();
        let s = TerrainSplits::new(lib);
        assert!(World::generate(lib, &s, Split::All, &cfg(WorldStyle::Campus, 0, 8)).is_err());
    }
}
