//! Loader for a terrain texture folder in the `campus/CLASS/*.png` + `novel/KIND/*.png` layout.
//!
//! `data/terrain` (a copy of the project's real photographic ground textures, see its README)
//! has this layout, and so can any user folder. Classes and files are sorted by name so that
//! everything built on top (splits, worlds, datasets) is deterministic. What the classes mean
//! (layout roles, walkways, realistic tiers) is read from the folder's `terrains.yaml`
//! ([`crate::terrain_meta`]).

use std::path::{Path, PathBuf};

use image::RgbImage;

use crate::error::{CoreError, Result};
use crate::terrain_meta::{TerrainMeta, TextureLook, TERRAIN_META_FILE};

/// Which top-level folder a class came from.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum TerrainGroup {
    /// `campus/`: the terrains of the paper's campus data set, "seen" in training.
    Campus,
    /// `novel/`: other terrain kinds, for synthetic augmentation and unseen tests.
    Novel,
}

impl TerrainGroup {
    /// Folder name of the group.
    pub fn dir_name(self) -> &'static str {
        match self {
            TerrainGroup::Campus => "campus",
            TerrainGroup::Novel => "novel",
        }
    }
}

/// One texture image.
#[derive(Debug, Clone)]
pub struct Texture {
    /// Path relative to the library root, e.g. `campus/grass/0ad-data__grass1.png`.
    pub file: String,
    /// The decoded RGB image.
    pub image: RgbImage,
    /// How it is laid on the ground: its class's `tile_m` and `pattern` in `terrains.yaml`.
    pub look: TextureLook,
}

impl Texture {
    /// Identifier of the source photograph: the file stem without a `__v512crop` suffix, so an
    /// extra crop and its main file share one source (and therefore one split).
    pub fn source_id(&self) -> String {
        let stem = Path::new(&self.file)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        stem.strip_suffix("__v512crop").unwrap_or(&stem).to_owned()
    }
}

/// A terrain class (campus) or kind (novel) with its textures.
#[derive(Debug, Clone)]
pub struct TerrainClass {
    /// Folder name, e.g. `grass`.
    pub name: String,
    /// Group it belongs to.
    pub group: TerrainGroup,
    /// Textures, sorted by file name.
    pub textures: Vec<Texture>,
}

/// All classes of a terrain folder.
#[derive(Debug, Clone)]
pub struct TerrainLibrary {
    /// Root folder it was loaded from.
    pub root: PathBuf,
    /// Classes sorted by (group, name).
    pub classes: Vec<TerrainClass>,
    /// What the classes mean (`terrains.yaml`), checked against `classes` by [`Self::load`].
    pub meta: TerrainMeta,
}

impl TerrainLibrary {
    /// Loads every `GROUP/CLASS/*.png` under `root` and its `terrains.yaml`. A missing group
    /// folder is allowed (it gives no classes) but a library with no texture at all is an
    /// error, as are an image that does not decode, a missing or bad metadata file, and one
    /// that does not list exactly the class folders found.
    pub fn load(root: &Path) -> Result<Self> {
        let found = Self::scan(root)?;
        // The metadata is read before any image: it is the likelier mistake and the cheaper
        // check.
        let meta = TerrainMeta::load_dir(root)?;
        let names: Vec<(TerrainGroup, &str)> =
            found.iter().map(|(g, n, _)| (*g, n.as_str())).collect();
        meta.check_classes(&root.join(TERRAIN_META_FILE), &names)?;
        let mut classes = Vec::new();
        for (group, name, files) in found {
            let look = meta.entry(group, &name).map(|e| e.look).unwrap_or_default();
            let mut textures = Vec::new();
            for f in files {
                let image = image::open(&f)
                    .map_err(|source| CoreError::Image {
                        path: f.clone(),
                        source,
                    })?
                    .to_rgb8();
                let file = f
                    .strip_prefix(root)
                    .unwrap_or(&f)
                    .to_string_lossy()
                    .replace('\\', "/");
                textures.push(Texture { file, image, look });
            }
            classes.push(TerrainClass {
                name,
                group,
                textures,
            });
        }
        Ok(TerrainLibrary {
            root: root.to_path_buf(),
            classes,
            meta,
        })
    }

    /// The class folders of `root` (group, name) without decoding any image: what
    /// `terrains.yaml` must list. Errors as [`Self::load`] for a missing folder or one with no
    /// PNG at all.
    pub fn class_names(root: &Path) -> Result<Vec<(TerrainGroup, String)>> {
        Ok(Self::scan(root)?
            .into_iter()
            .map(|(g, n, _)| (g, n))
            .collect())
    }

    /// Class folders with their PNG files, sorted by (group, name) and file name.
    fn scan(root: &Path) -> Result<Vec<(TerrainGroup, String, Vec<PathBuf>)>> {
        if root.is_file() {
            return Err(CoreError::format(
                root,
                "is a file, not a folder; a terrain library is a folder of campus/CLASS/*.png \
                 and novel/KIND/*.png",
            ));
        }
        if !root.is_dir() {
            return Err(CoreError::format(root, "terrain folder does not exist"));
        }
        let mut found = Vec::new();
        for group in [TerrainGroup::Campus, TerrainGroup::Novel] {
            let gdir = root.join(group.dir_name());
            if !gdir.is_dir() {
                continue;
            }
            for cdir in sorted_entries(&gdir)? {
                if !cdir.is_dir() {
                    continue;
                }
                let name = cdir
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default();
                let files: Vec<PathBuf> = sorted_entries(&cdir)?
                    .into_iter()
                    .filter(|f| f.extension().is_some_and(|e| e.eq_ignore_ascii_case("png")))
                    .collect();
                if files.is_empty() {
                    tracing::warn!("{}: class folder holds no PNG, skipped", cdir.display());
                    continue;
                }
                found.push((group, name, files));
            }
        }
        if found.is_empty() {
            return Err(CoreError::format(
                root,
                "no textures found (expected campus/CLASS/*.png or novel/KIND/*.png)",
            ));
        }
        Ok(found)
    }

    /// Classes of one group.
    pub fn group(&self, group: TerrainGroup) -> impl Iterator<Item = &TerrainClass> {
        self.classes.iter().filter(move |c| c.group == group)
    }

    /// Looks a class up by group and name.
    pub fn class(&self, group: TerrainGroup, name: &str) -> Option<&TerrainClass> {
        self.classes
            .iter()
            .find(|c| c.group == group && c.name == name)
    }
}

fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| CoreError::io(dir, e))?;
    let mut v = Vec::new();
    for e in rd {
        v.push(e.map_err(|e| CoreError::io(dir, e))?.path());
    }
    v.sort();
    Ok(v)
}

/// Path of the terrain folder shipped in this repository (`data/terrain`).
///
/// Resolved at compile time from this crate's location, so `cargo run` from a clone finds it
/// without any download or configuration.
pub fn bundled_terrain_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/terrain")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loads_bundled_library_sorted_with_both_groups() {
        let lib = TerrainLibrary::load(&bundled_terrain_dir()).unwrap();
        assert_eq!(lib.group(TerrainGroup::Campus).count(), 9);
        assert_eq!(lib.group(TerrainGroup::Novel).count(), 38);
        let grass = lib.class(TerrainGroup::Campus, "grass").unwrap();
        assert_eq!(grass.textures.len(), 9);
        assert!(grass.textures.windows(2).all(|w| w[0].file < w[1].file));
        assert_eq!(grass.textures[0].image.dimensions(), (256, 256));
    }

    #[test]
    fn bundled_metadata_lists_every_class_and_matches_the_embedded_copy() {
        let lib = TerrainLibrary::load(&bundled_terrain_dir()).unwrap();
        assert_eq!(lib.meta.entries.len(), lib.classes.len());
        assert_eq!(
            lib.meta
                .entries
                .iter()
                .map(|e| (e.group, e.name.clone(), e.tier))
                .collect::<Vec<_>>(),
            TerrainMeta::shipped()
                .entries
                .iter()
                .map(|e| (e.group, e.name.clone(), e.tier))
                .collect::<Vec<_>>()
        );
    }

    #[test]
    fn folder_without_metadata_is_refused_with_the_fix() {
        let dir = tempfile::tempdir().unwrap();
        let class = dir.path().join("novel/mud");
        std::fs::create_dir_all(&class).unwrap();
        RgbImage::new(4, 4).save(class.join("a.png")).unwrap();
        let err = TerrainLibrary::load(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains("terrains.yaml") && err.contains("init-terrain"),
            "{err}"
        );
        assert_eq!(
            TerrainLibrary::class_names(dir.path()).unwrap(),
            [(TerrainGroup::Novel, "mud".to_owned())]
        );
        std::fs::write(
            dir.path().join(TERRAIN_META_FILE),
            TerrainMeta::template(&[(TerrainGroup::Novel, "mud")]),
        )
        .unwrap();
        let lib = TerrainLibrary::load(dir.path()).unwrap();
        assert_eq!(lib.meta.entries.len(), 1);
        assert_eq!(lib.classes[0].textures[0].look, TextureLook::default());

        // The optional texturing keys reach every texture of the class.
        std::fs::write(
            dir.path().join(TERRAIN_META_FILE),
            "novel:\n  mud: { role: ground, tier: 1, tile_m: 3.5, pattern: regular }\n",
        )
        .unwrap();
        let lib = TerrainLibrary::load(dir.path()).unwrap();
        assert_eq!(
            lib.classes[0].textures[0].look,
            TextureLook {
                tile_m: Some(3.5),
                pattern: Some(crate::terrain_meta::TexturePattern::Regular)
            }
        );
    }

    #[test]
    fn extra_crop_shares_source_id() {
        let t = Texture {
            file: "novel/mud/0ad-data__mud__v512crop.png".into(),
            image: RgbImage::new(1, 1),
            look: Default::default(),
        };
        assert_eq!(t.source_id(), "0ad-data__mud");
    }

    #[test]
    fn missing_or_empty_folder_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let err = TerrainLibrary::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains(&dir.path().display().to_string()), "{err}");
        let err = TerrainLibrary::load(&dir.path().join("nope")).unwrap_err();
        assert!(err.to_string().contains("does not exist"));
    }
}
