//! The versioned split of the terrain textures into seen, synthetic-train and unseen-test.
//!
//! # Rules (version [`SPLIT_VERSION`] = `v1`)
//!
//! The split is a pure function of the library's file list (class names and file names), so it
//! is the same on every machine and every run:
//!
//! - Every **campus** class is [`SplitRole::Seen`]: all of its source textures may be read in
//!   training (the paper's real data); validation and test worlds of seen terrains differ from
//!   training worlds by layout, seed and texture transform, not by texture.
//! - The **novel** kinds are split *by kind* (a kind is wholly in one split, so an unseen terrain
//!   is a truly unseen kind): kinds are ranked by the 64-bit FNV-1a hash of
//!   `"pacer-split-v1/" + kind_name` (ties broken by name); the first
//!   `round(0.6 * n)` kinds of that ranking are [`SplitRole::SyntheticTrain`] (textures used to
//!   build D_synthetic), the rest [`SplitRole::UnseenTest`] (never to be read by training).
//! - Splits are disjoint by *source photograph*, [`Texture::source_id`]: an extra crop
//!   (`__v512crop`) shares its main file's source. If two novel kinds share a source they are
//!   merged into one unit (ranked by the unit's smallest kind name), and a novel kind that shares
//!   a source with a campus class is forced into synthetic-train (that source is read in training
//!   anyway). Neither happens in the bundled `data/terrain`.
//!
//! Changing any rule changes [`SPLIT_VERSION`].

use std::collections::{BTreeMap, BTreeSet};

use pacer_core::{TerrainClass, TerrainGroup, TerrainLibrary, Texture};
use serde::{Deserialize, Serialize};

/// Version of the split rules; written into every world legend and `pacer data splits`.
pub const SPLIT_VERSION: &str = "v1";

/// Fraction of the novel kinds (by count) that go to synthetic-train.
pub const SYNTHETIC_TRAIN_FRACTION: f64 = 0.6;

/// 64-bit FNV-1a hash of `bytes` (offset basis 0xcbf29ce484222325, prime 0x100000001b3).
///
/// Written out so that it never depends on the platform or the standard library's randomized
/// hasher.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Which textures a world (or a data set) may draw from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Split {
    /// Training: campus classes + synthetic-train novel kinds.
    Train,
    /// Testing: campus classes + unseen-test novel kinds.
    Test,
    /// Everything.
    #[default]
    All,
}

impl Split {
    /// Lower-case name (`train`, `test`, `all`).
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
            Split::All => "all",
        }
    }
}

impl std::str::FromStr for Split {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "train" => Ok(Split::Train),
            "test" => Ok(Split::Test),
            "all" => Ok(Split::All),
            _ => Err(format!("unknown split {s:?} (expected train, test or all)")),
        }
    }
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The role of one class or kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SplitRole {
    /// A campus class: used in training; test worlds differ by layout/seed/transform.
    Seen,
    /// A novel kind whose textures D_synthetic may use.
    SyntheticTrain,
    /// A novel kind that training must never read.
    UnseenTest,
}

impl SplitRole {
    /// Kebab-case name (`seen`, `synthetic-train`, `unseen-test`).
    pub fn name(self) -> &'static str {
        match self {
            SplitRole::Seen => "seen",
            SplitRole::SyntheticTrain => "synthetic-train",
            SplitRole::UnseenTest => "unseen-test",
        }
    }

    /// Whether a world or data set of `split` may use a class of this role.
    pub fn allowed_in(self, split: Split) -> bool {
        matches!(
            (self, split),
            (SplitRole::Seen, _)
                | (_, Split::All)
                | (SplitRole::SyntheticTrain, Split::Train)
                | (SplitRole::UnseenTest, Split::Test)
        )
    }
}

/// One class or kind and where it went.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitEntry {
    /// Class (campus) or kind (novel) name.
    pub name: String,
    /// Its group.
    pub group: TerrainGroup,
    /// Its split role.
    pub role: SplitRole,
    /// Its texture files (relative to the terrain root), sorted.
    pub files: Vec<String>,
    /// Distinct source ids of those files, sorted.
    pub sources: Vec<String>,
}

/// The split of a [`TerrainLibrary`]; build it with [`TerrainSplits::new`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TerrainSplits {
    /// [`SPLIT_VERSION`] of the rules that made it.
    pub version: String,
    /// One entry per class of the library, in the library's order (group, name).
    pub entries: Vec<SplitEntry>,
}

impl TerrainSplits {
    /// Splits `lib` by the rules of the module documentation.
    pub fn new(lib: &TerrainLibrary) -> Self {
        let sources_of = |c: &TerrainClass| -> BTreeSet<String> {
            c.textures.iter().map(Texture::source_id).collect()
        };
        let campus_sources: BTreeSet<String> = lib
            .group(TerrainGroup::Campus)
            .flat_map(sources_of)
            .collect();

        // Union novel kinds that share a source (union-find over kind indices).
        let novel: Vec<&TerrainClass> = lib.group(TerrainGroup::Novel).collect();
        let mut parent: Vec<usize> = (0..novel.len()).collect();
        fn find(p: &mut [usize], i: usize) -> usize {
            let mut r = i;
            while p[r] != r {
                r = p[r];
            }
            let mut j = i;
            while p[j] != r {
                let n = p[j];
                p[j] = r;
                j = n;
            }
            r
        }
        let mut owner: BTreeMap<String, usize> = BTreeMap::new();
        for (i, c) in novel.iter().enumerate() {
            for s in sources_of(c) {
                if let Some(&j) = owner.get(&s) {
                    let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                    parent[a.max(b)] = a.min(b);
                } else {
                    owner.insert(s, i);
                }
            }
        }
        // Units: root -> members. Forced-train units touch a campus source.
        let mut units: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for i in 0..novel.len() {
            let r = find(&mut parent, i);
            units.entry(r).or_default().push(i);
        }
        struct Unit {
            key: String,
            hash: u64,
            members: Vec<usize>,
            forced_train: bool,
        }
        let mut ranked: Vec<Unit> = units
            .into_values()
            .map(|members| {
                let key = members
                    .iter()
                    .map(|&i| novel[i].name.clone())
                    .min()
                    .unwrap_or_default();
                let forced_train = members.iter().any(|&i| {
                    sources_of(novel[i])
                        .iter()
                        .any(|s| campus_sources.contains(s))
                });
                let hash = fnv1a64(format!("pacer-split-{SPLIT_VERSION}/{key}").as_bytes());
                Unit {
                    key,
                    hash,
                    members,
                    forced_train,
                }
            })
            .collect();
        ranked.sort_by(|a, b| (a.hash, &a.key).cmp(&(b.hash, &b.key)));
        let n_kinds = novel.len();
        let target_train = (SYNTHETIC_TRAIN_FRACTION * n_kinds as f64).round() as usize;
        let mut role_of = vec![SplitRole::UnseenTest; n_kinds];
        let mut n_train: usize = ranked
            .iter()
            .filter(|u| u.forced_train)
            .map(|u| u.members.len())
            .sum();
        for u in &ranked {
            let train = u.forced_train || n_train < target_train;
            if train && !u.forced_train {
                n_train += u.members.len();
            }
            if train {
                for &i in &u.members {
                    role_of[i] = SplitRole::SyntheticTrain;
                }
            }
        }

        let mut novel_idx = 0usize;
        let entries = lib
            .classes
            .iter()
            .map(|c| {
                let role = match c.group {
                    TerrainGroup::Campus => SplitRole::Seen,
                    TerrainGroup::Novel => {
                        let r = role_of[novel_idx];
                        novel_idx += 1;
                        r
                    }
                };
                let mut files: Vec<String> = c.textures.iter().map(|t| t.file.clone()).collect();
                files.sort();
                SplitEntry {
                    name: c.name.clone(),
                    group: c.group,
                    role,
                    files,
                    sources: sources_of(c).into_iter().collect(),
                }
            })
            .collect();
        TerrainSplits {
            version: SPLIT_VERSION.to_owned(),
            entries,
        }
    }

    fn names(&self, role: SplitRole) -> Vec<&str> {
        self.entries
            .iter()
            .filter(|e| e.role == role)
            .map(|e| e.name.as_str())
            .collect()
    }

    /// Campus class names (all seen), sorted.
    pub fn seen_classes(&self) -> Vec<&str> {
        self.names(SplitRole::Seen)
    }

    /// Novel kinds whose textures D_synthetic may use, sorted.
    pub fn synthetic_train_kinds(&self) -> Vec<&str> {
        self.names(SplitRole::SyntheticTrain)
    }

    /// Novel kinds reserved for unseen-terrain tests, sorted.
    pub fn unseen_test_kinds(&self) -> Vec<&str> {
        self.names(SplitRole::UnseenTest)
    }

    /// The entry of a class, if the library has it.
    pub fn entry(&self, group: TerrainGroup, name: &str) -> Option<&SplitEntry> {
        self.entries
            .iter()
            .find(|e| e.group == group && e.name == name)
    }

    /// Role of a class (None if unknown).
    pub fn role(&self, group: TerrainGroup, name: &str) -> Option<SplitRole> {
        self.entry(group, name).map(|e| e.role)
    }

    /// Classes of `group` in `lib` that `split` may use, in library order.
    pub fn classes<'a>(
        &self,
        lib: &'a TerrainLibrary,
        group: TerrainGroup,
        split: Split,
    ) -> Vec<&'a TerrainClass> {
        lib.group(group)
            .filter(|c| {
                self.role(c.group, &c.name)
                    .is_some_and(|r| r.allowed_in(split))
            })
            .collect()
    }

    /// The synthetic-train novel kinds of `lib` (what D_synthetic replaces terrains with).
    pub fn synthetic_train_classes<'a>(&self, lib: &'a TerrainLibrary) -> Vec<&'a TerrainClass> {
        self.classes(lib, TerrainGroup::Novel, Split::Train)
    }

    /// Every texture of `lib` that `split` may use (campus and novel), in library order.
    pub fn textures<'a>(&self, lib: &'a TerrainLibrary, split: Split) -> Vec<&'a Texture> {
        lib.classes
            .iter()
            .filter(|c| {
                self.role(c.group, &c.name)
                    .is_some_and(|r| r.allowed_in(split))
            })
            .flat_map(|c| c.textures.iter())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::RgbImage;
    use pacer_core::terrain::bundled_terrain_dir;

    fn lib() -> TerrainLibrary {
        TerrainLibrary::load(&bundled_terrain_dir()).unwrap()
    }

    fn fake_class(group: TerrainGroup, name: &str, files: &[&str]) -> TerrainClass {
        TerrainClass {
            name: name.into(),
            group,
            textures: files
                .iter()
                .map(|f| Texture {
                    file: format!("{}/{name}/{f}.png", group.dir_name()),
                    image: RgbImage::new(1, 1),
                    look: Default::default(),
                })
                .collect(),
        }
    }

    #[test]
    fn fnv1a_reference_values() {
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn bundled_split_is_versioned_deterministic_and_disjoint_by_source() {
        let lib = lib();
        let s = TerrainSplits::new(&lib);
        assert_eq!(s.version, "v1");
        assert_eq!(s, TerrainSplits::new(&lib));
        assert_eq!(s.seen_classes().len(), 9);
        let (tr, te) = (s.synthetic_train_kinds(), s.unseen_test_kinds());
        assert_eq!(tr.len() + te.len(), 38);
        assert_eq!(tr.len(), 23); // round(0.6 * 38)
                                  // Pin v1 so an accidental change of the rules shows up here.
        let expected_test = [
            "cobblestone_dark",
            "cobblestone_grey",
            "dry_grass_field",
            "dry_mud_cracked",
            "granite_rock",
            "granite_setts",
            "gravel_brown",
            "gravel_dark",
            "ice_dark",
            "lakebed_dry",
            "metal_grating",
            "mud_dark",
            "ploughed_field",
            "volcanic_rock",
            "wood_planks",
        ];
        assert_eq!(te, expected_test, "split v1 changed");
        // Disjoint by source between train-readable and test-only textures.
        let train_src: BTreeSet<String> = s
            .entries
            .iter()
            .filter(|e| e.role != SplitRole::UnseenTest)
            .flat_map(|e| e.sources.clone())
            .collect();
        for e in s.entries.iter().filter(|e| e.role == SplitRole::UnseenTest) {
            for src in &e.sources {
                assert!(!train_src.contains(src), "{src} in both splits");
            }
        }
        // Extra crops live with their main file.
        let mud = s.entry(TerrainGroup::Novel, "mud").unwrap();
        assert_eq!(mud.files.len(), 2);
        assert_eq!(mud.sources.len(), 1);
    }

    #[test]
    fn split_filters_classes() {
        let lib = lib();
        let s = TerrainSplits::new(&lib);
        let test = s.classes(&lib, TerrainGroup::Novel, Split::Test);
        assert_eq!(test.len(), s.unseen_test_kinds().len());
        assert!(test
            .iter()
            .all(|c| s.role(c.group, &c.name) == Some(SplitRole::UnseenTest)));
        assert_eq!(s.classes(&lib, TerrainGroup::Novel, Split::All).len(), 38);
        assert_eq!(s.classes(&lib, TerrainGroup::Campus, Split::Test).len(), 9);
        assert_eq!(s.synthetic_train_classes(&lib).len(), 23);
        let train_tex = s.textures(&lib, Split::Train);
        assert!(train_tex.iter().all(|t| {
            let kind = t.file.split('/').nth(1).unwrap();
            !t.file.starts_with("novel/") || !s.unseen_test_kinds().contains(&kind)
        }));
    }

    #[test]
    fn shared_sources_stay_together() {
        let lib = TerrainLibrary {
            root: "x".into(),
            classes: vec![
                fake_class(TerrainGroup::Campus, "grass", &["p__g1"]),
                fake_class(TerrainGroup::Novel, "a", &["p__s1"]),
                fake_class(TerrainGroup::Novel, "b", &["p__s1__v512crop", "p__s2"]),
                fake_class(TerrainGroup::Novel, "c", &["p__g1"]),
                fake_class(TerrainGroup::Novel, "d", &["p__d"]),
                fake_class(TerrainGroup::Novel, "e", &["p__e"]),
            ],
            meta: pacer_core::TerrainMeta::default(),
        };
        let s = TerrainSplits::new(&lib);
        let ra = s.role(TerrainGroup::Novel, "a").unwrap();
        assert_eq!(s.role(TerrainGroup::Novel, "b"), Some(ra));
        assert_eq!(
            s.role(TerrainGroup::Novel, "c"),
            Some(SplitRole::SyntheticTrain)
        );
        assert_eq!(s.role(TerrainGroup::Campus, "grass"), Some(SplitRole::Seen));
    }
}
