//! `terrains.yaml`: what each class of a terrain folder means to pacer.
//!
//! A terrain folder's photos say what a terrain looks like; this file says the rest, so that a
//! user who brings a folder edits data, not code: the part a class plays in generated world
//! layouts (`role`), whether robots walk on it (`walkway`: poses are biased onto walkways), and
//! its tier in the realistic preference ordering (`tier`, 1 = most preferred; equal tiers are
//! ties). Novel kinds also name the scene `themes` they belong in and whether, as a feature,
//! they are drawn `large` (lakes, ice sheets). Two optional keys say how the class's photos
//! are laid on the ground ([`TextureLook`]): `tile_m`, the metres of ground one photo covers,
//! and `pattern`, `regular` for oriented patterns (bricks, planks, setts: tiled or mirrored,
//! never rotated patch by patch) or `irregular` (blended patches at random rotations). Where
//! they are left out, world texturing falls back to its guess from the class and file names.
//!
//! ```yaml
//! campus:
//!   concrete: { role: sidewalk, walkway: true, tier: 1 }
//!   grass:    { role: lawn, tier: 2 }
//! novel:
//!   water:    { role: feature, tier: 3, themes: [beach, mud], large: true }
//! ```
//!
//! Order matters where the layouts or the orderings need one: tied terrains keep their file
//! order within a tier, and campus `paving` classes are used in file order.
//!
//! Every problem (syntax, unknown key or value, a class listed twice, a class with no folder,
//! a folder with no entry, two classes for a one-class role) is an error naming the file and,
//! where there is one, the line.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::de::{MapAccess, Visitor};
use serde::{Deserialize, Deserializer};

use crate::error::{CoreError, Result};
use crate::terrain::TerrainGroup;

/// File name of the metadata file inside a terrain folder.
pub const TERRAIN_META_FILE: &str = "terrains.yaml";

const SHIPPED: &str = include_str!("../../../data/terrain/terrains.yaml");

/// The part a campus class plays in campus world layouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CampusRole {
    /// The lawns every campus world is based on (one class).
    Lawn,
    /// Planting beds along walkways and under trees (one class).
    Bed,
    /// Hedges and shrubs, the only tall terrain (casts shadows; one class).
    Hedge,
    /// Rock gardens (one class).
    Rock,
    /// Roads (one class).
    Road,
    /// The main walkways and road sidewalks (one class).
    Sidewalk,
    /// Plazas and further walkways (any number, used in file order).
    Paving,
    /// Scattered beds of their own (any number): for classes the layout has no part for.
    Scatter,
}

impl CampusRole {
    /// Every role, in the order the template lists them.
    pub const ALL: [CampusRole; 8] = [
        CampusRole::Lawn,
        CampusRole::Bed,
        CampusRole::Hedge,
        CampusRole::Rock,
        CampusRole::Road,
        CampusRole::Sidewalk,
        CampusRole::Paving,
        CampusRole::Scatter,
    ];

    /// Name as written in the file.
    pub fn name(self) -> &'static str {
        match self {
            CampusRole::Lawn => "lawn",
            CampusRole::Bed => "bed",
            CampusRole::Hedge => "hedge",
            CampusRole::Rock => "rock",
            CampusRole::Road => "road",
            CampusRole::Sidewalk => "sidewalk",
            CampusRole::Paving => "paving",
            CampusRole::Scatter => "scatter",
        }
    }

    /// Whether a layout has room for only one class in this role.
    pub fn is_single(self) -> bool {
        !matches!(self, CampusRole::Paving | CampusRole::Scatter)
    }
}

/// The part a novel kind plays in novel world layouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NovelRole {
    /// Large base patches.
    Ground,
    /// Trails and paths across the ground.
    Path,
    /// Blobs on the ground: ponds, puddles, outcrops.
    Feature,
}

impl NovelRole {
    /// Name as written in the file.
    pub fn name(self) -> &'static str {
        match self {
            NovelRole::Ground => "ground",
            NovelRole::Path => "path",
            NovelRole::Feature => "feature",
        }
    }
}

/// Scene themes of novel worlds; a kind is drawn more often in the themes it names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NovelTheme {
    /// Forest trail.
    Trail,
    /// Shore.
    Beach,
    /// Garden or yard.
    Yard,
    /// Farm fields.
    Field,
    /// Snow and ice.
    Snow,
    /// Mud flats.
    Mud,
}

impl NovelTheme {
    /// Name as written in the file (and in a world's scene, `novel/NAME`).
    pub fn name(self) -> &'static str {
        match self {
            NovelTheme::Trail => "trail",
            NovelTheme::Beach => "beach",
            NovelTheme::Yard => "yard",
            NovelTheme::Field => "field",
            NovelTheme::Snow => "snow",
            NovelTheme::Mud => "mud",
        }
    }
}

/// A class's role, by group.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TerrainRole {
    /// A campus class.
    Campus(CampusRole),
    /// A novel kind.
    Novel(NovelRole),
}

/// How the photos of a class are laid on the ground: a pattern's seams and orientation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TexturePattern {
    /// Oriented, regular patterns (bricks, planks, setts): tiled (mirrored if the photo has
    /// seams), one orientation per region.
    Regular,
    /// Unstructured ground (grass, gravel, mud): blended patches at random rotations.
    Irregular,
}

/// The optional texturing keys of a class (`tile_m`, `pattern`); `None` leaves the choice to
/// world texturing's guess from names.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TextureLook {
    /// Metres of ground one photo covers.
    pub tile_m: Option<f32>,
    /// Seams and orientation.
    pub pattern: Option<TexturePattern>,
}

/// Accepted range of `tile_m`, metres: from a tile of a few centimetres to a field.
pub const TILE_M_RANGE: std::ops::RangeInclusive<f32> = 0.05..=100.0;

/// One class's line in the file.
#[derive(Debug, Clone, PartialEq)]
pub struct TerrainEntry {
    /// Group (the section it is listed under).
    pub group: TerrainGroup,
    /// Class or kind name (its folder name).
    pub name: String,
    /// Role in layouts.
    pub role: TerrainRole,
    /// Robots walk or drive on it.
    pub walkway: bool,
    /// Realistic tier, 1 = most preferred.
    pub tier: u32,
    /// Novel themes (empty for campus classes).
    pub themes: Vec<NovelTheme>,
    /// Novel features drawn large.
    pub large: bool,
    /// How its photos are laid on the ground.
    pub look: TextureLook,
    /// 1-based line of the entry in the file, when known.
    pub line: Option<usize>,
}

/// The parsed `terrains.yaml` of a terrain folder, entries in file order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TerrainMeta {
    /// Entries, campus section first, each section in file order.
    pub entries: Vec<TerrainEntry>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileSpec {
    #[serde(default)]
    campus: Section<CampusSpec>,
    #[serde(default)]
    novel: Section<NovelSpec>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CampusSpec {
    role: CampusRole,
    #[serde(default)]
    walkway: bool,
    tier: u32,
    #[serde(default)]
    tile_m: Option<f32>,
    #[serde(default)]
    pattern: Option<TexturePattern>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NovelSpec {
    role: NovelRole,
    #[serde(default)]
    walkway: bool,
    tier: u32,
    #[serde(default)]
    themes: Vec<NovelTheme>,
    #[serde(default)]
    large: bool,
    #[serde(default)]
    tile_m: Option<f32>,
    #[serde(default)]
    pattern: Option<TexturePattern>,
}

/// A YAML mapping kept as a list: file order matters (ties, pavings) and a name listed twice
/// must be reported, where a map type would silently keep one of the two.
struct Section<T>(Vec<(String, T)>);

impl<T> Default for Section<T> {
    fn default() -> Self {
        Section(Vec::new())
    }
}

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Section<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V<T>(std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for V<T> {
            type Value = Section<T>;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a mapping from class name to its entry")
            }
            fn visit_unit<E>(self) -> std::result::Result<Self::Value, E> {
                Ok(Section(Vec::new()))
            }
            fn visit_map<A: MapAccess<'de>>(
                self,
                mut m: A,
            ) -> std::result::Result<Self::Value, A::Error> {
                let mut v = Vec::new();
                while let Some(kv) = m.next_entry::<String, T>()? {
                    v.push(kv);
                }
                Ok(Section(v))
            }
        }
        d.deserialize_any(V(std::marker::PhantomData))
    }
}

impl TerrainMeta {
    /// The `terrains.yaml` of the shipped `data/terrain`, embedded at compile time: the source
    /// of the default realistic orderings where no library is at hand.
    pub fn shipped() -> &'static TerrainMeta {
        static META: std::sync::OnceLock<TerrainMeta> = std::sync::OnceLock::new();
        META.get_or_init(|| {
            TerrainMeta::parse(SHIPPED, Path::new("data/terrain/terrains.yaml")).unwrap_or_else(
                |e| unreachable!("the shipped terrains.yaml is checked by tests: {e}"),
            )
        })
    }

    /// Reads `DIR/terrains.yaml`; a missing file is an error that says how to make one.
    pub fn load_dir(dir: &Path) -> Result<Self> {
        let path = dir.join(TERRAIN_META_FILE);
        if !path.is_file() {
            return Err(CoreError::format(
                &path,
                format!(
                    "missing: a terrain folder needs this file to say each class's layout role, \
                     walkway flag and realistic tier; write a commented template with \
                     `pacer data init-terrain {}` and edit it",
                    dir.display()
                ),
            ));
        }
        let text = std::fs::read_to_string(&path).map_err(|e| CoreError::io(&path, e))?;
        Self::parse(&text, &path)
    }

    /// Parses the file's text (`path` names it in errors) and checks what one file can: no
    /// class twice, tiers from 1, at most one campus class in each one-class role.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        // A file of comments only (a template emptied by hand) is an empty set, which the
        // folder check then reports class by class; serde_yaml would call it a bad document.
        let blank = text
            .lines()
            .all(|l| l.trim().is_empty() || l.trim_start().starts_with('#'));
        let spec: FileSpec = if blank {
            FileSpec {
                campus: Section::default(),
                novel: Section::default(),
            }
        } else {
            serde_yaml::from_str(text)
                .map_err(|e| CoreError::format(path, format!("bad terrain metadata: {e}")))?
        };
        let lines = EntryLines::new(text);
        let mut entries = Vec::new();
        for (name, s) in spec.campus.0 {
            entries.push(TerrainEntry {
                line: None,
                group: TerrainGroup::Campus,
                name,
                role: TerrainRole::Campus(s.role),
                walkway: s.walkway,
                tier: s.tier,
                themes: Vec::new(),
                large: false,
                look: TextureLook {
                    tile_m: s.tile_m,
                    pattern: s.pattern,
                },
            });
        }
        for (name, s) in spec.novel.0 {
            entries.push(TerrainEntry {
                line: None,
                group: TerrainGroup::Novel,
                name,
                role: TerrainRole::Novel(s.role),
                walkway: s.walkway,
                tier: s.tier,
                themes: s.themes,
                large: s.large,
                look: TextureLook {
                    tile_m: s.tile_m,
                    pattern: s.pattern,
                },
            });
        }
        let mut seen: BTreeMap<(TerrainGroup, String), Option<usize>> = BTreeMap::new();
        let mut single: BTreeMap<CampusRole, (String, Option<usize>)> = BTreeMap::new();
        for e in &mut entries {
            let nth = seen
                .keys()
                .filter(|(g, n)| *g == e.group && *n == e.name)
                .count();
            e.line = lines.find(e.group, &e.name, nth);
            let at = |line: Option<usize>| line.map(|l| format!("line {l}: ")).unwrap_or_default();
            let key = (e.group, e.name.clone());
            if let Some(prev) = seen.get(&key) {
                return Err(CoreError::format(
                    path,
                    format!(
                        "{}{} `{}` is listed twice (first{})",
                        at(e.line),
                        e.group.dir_name(),
                        e.name,
                        prev.map(|l| format!(" at line {l}")).unwrap_or_default()
                    ),
                ));
            }
            seen.insert(key, e.line);
            if e.tier == 0 {
                return Err(CoreError::format(
                    path,
                    format!(
                        "{}`{}`: tier 0; tiers start at 1 (most preferred)",
                        at(e.line),
                        e.name
                    ),
                ));
            }
            if let Some(t) = e.look.tile_m {
                if !TILE_M_RANGE.contains(&t) {
                    return Err(CoreError::format(
                        path,
                        format!(
                            "{}`{}`: tile_m {t} is outside {}..={} (metres of ground one photo \
                             covers)",
                            at(e.line),
                            e.name,
                            TILE_M_RANGE.start(),
                            TILE_M_RANGE.end()
                        ),
                    ));
                }
            }
            if let TerrainRole::Campus(r) = e.role {
                if r.is_single() {
                    if let Some((other, l)) = single.get(&r) {
                        return Err(CoreError::format(
                            path,
                            format!(
                                "{}`{}`: role `{}` is already given to `{other}`{}; campus \
                                 layouts have one {} class (give the others `paving` or \
                                 `scatter`)",
                                at(e.line),
                                e.name,
                                r.name(),
                                l.map(|l| format!(" (line {l})")).unwrap_or_default(),
                                r.name()
                            ),
                        ));
                    }
                    single.insert(r, (e.name.clone(), e.line));
                }
            }
        }
        Ok(TerrainMeta { entries })
    }

    /// Checks the entries against the class folders found (`classes`: group and name): an
    /// entry with no folder (a typo would otherwise silently drop a class) and a folder with no
    /// entry are errors.
    pub fn check_classes(&self, path: &Path, classes: &[(TerrainGroup, &str)]) -> Result<()> {
        for e in &self.entries {
            if !classes.iter().any(|&(g, n)| g == e.group && n == e.name) {
                return Err(CoreError::format(
                    path,
                    format!(
                        "{}unknown {} class `{}`: there is no folder {}/{}/ with PNG files",
                        e.line.map(|l| format!("line {l}: ")).unwrap_or_default(),
                        e.group.dir_name(),
                        e.name,
                        e.group.dir_name(),
                        e.name
                    ),
                ));
            }
        }
        for &(g, n) in classes {
            if self.entry(g, n).is_none() {
                return Err(CoreError::format(
                    path,
                    format!(
                        "{}/{n}/ has no entry; add one under `{}:` (role, walkway, tier)",
                        g.dir_name(),
                        g.dir_name()
                    ),
                ));
            }
        }
        Ok(())
    }

    /// The entry of a class.
    pub fn entry(&self, group: TerrainGroup, name: &str) -> Option<&TerrainEntry> {
        self.entries
            .iter()
            .find(|e| e.group == group && e.name == name)
    }

    /// Entries of one group, in file order.
    pub fn group(&self, group: TerrainGroup) -> impl Iterator<Item = &TerrainEntry> {
        self.entries.iter().filter(move |e| e.group == group)
    }

    /// Names of the walkway classes of a group, in file order.
    pub fn walkways(&self, group: TerrainGroup) -> Vec<&str> {
        self.group(group)
            .filter(|e| e.walkway)
            .map(|e| e.name.as_str())
            .collect()
    }

    /// Realistic tiers of a group, most preferred first, each tier's names in file order;
    /// tier numbers need not be consecutive (the ranks close up). Empty for an empty group.
    pub fn realistic_tiers(&self, group: TerrainGroup) -> Vec<Vec<String>> {
        let mut by_tier: BTreeMap<u32, Vec<String>> = BTreeMap::new();
        for e in self.group(group) {
            by_tier.entry(e.tier).or_default().push(e.name.clone());
        }
        by_tier.into_values().collect()
    }

    /// A commented `terrains.yaml` listing `classes` (group and name), every campus class as
    /// `scatter` and every novel kind as `ground`, all in tier 1 and not walkways: it loads as
    /// it is, and the comments say what to change.
    pub fn template(classes: &[(TerrainGroup, &str)]) -> String {
        let mut s = String::from(TEMPLATE_HEADER);
        for group in [TerrainGroup::Campus, TerrainGroup::Novel] {
            let names: Vec<&str> = classes
                .iter()
                .filter(|(g, _)| *g == group)
                .map(|(_, n)| *n)
                .collect();
            if names.is_empty() {
                continue;
            }
            let _ = writeln!(s, "{}:", group.dir_name());
            for n in names {
                let line = match group {
                    TerrainGroup::Campus => "{ role: scatter, walkway: false, tier: 1 }",
                    TerrainGroup::Novel => {
                        "{ role: ground, walkway: false, tier: 1, themes: [], large: false }"
                    }
                };
                let _ = writeln!(s, "  {}: {line}", yaml_key(n));
            }
        }
        s
    }
}

const TEMPLATE_HEADER: &str = "\
# terrains.yaml: what each terrain class of this folder means to pacer.
# Written by `pacer data init-terrain`; edit it, then check it with `pacer data world`.
# One entry per class folder (campus/CLASS/, novel/KIND/), keyed by the folder name.
# Unknown keys, unknown classes and folders without an entry are errors.
#
#   role:    the part the class plays in generated worlds.
#            campus: lawn, bed, hedge, rock, road, sidewalk (one class each),
#                    paving (any number, used in file order), scatter (any number: beds
#                    of their own, for classes with no other part)
#            novel:  ground (base patches), path (trails), feature (ponds, outcrops)
#   walkway: true if robots walk or drive on it (views are biased onto walkways); default false
#   tier:    realistic preference tier, 1 = most preferred; equal tiers are ties (kept in
#            file order); campus classes and novel kinds are ranked separately
#   themes:  novel only: scenes the kind is drawn more often in:
#            trail, beach, yard, field, snow, mud; default []
#   large:   novel only: as a feature, drawn large (lakes, ice sheets); default false
#   tile_m:  optional: metres of ground one photo covers (0.05..100); default: a guess from
#            the names (e.g. 3.2 for *brick*, 6 for *grass*, else 5)
#   pattern: optional: regular (bricks, planks, setts: tiled, never rotated patch by patch)
#            or irregular (blended patches at random rotations); default: regular if the
#            class or file name has a pattern word (brick, tile, setts, plank, ...)
";

/// A class name as a YAML key, quoted when plain YAML would read it as something else.
fn yaml_key(name: &str) -> String {
    let plain = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        && !name.starts_with('-')
        && serde_yaml::from_str::<String>(name).is_ok_and(|s| s == name);
    if plain {
        name.to_owned()
    } else {
        format!("'{}'", name.replace('\'', "''"))
    }
}

/// Where each entry sits in the text, for messages: serde_yaml gives no positions for values
/// that parsed, so entries are found again as indented `name:` lines under their section.
struct EntryLines<'a> {
    lines: Vec<(usize, Option<TerrainGroup>, &'a str)>,
}

impl<'a> EntryLines<'a> {
    fn new(text: &'a str) -> Self {
        let mut section = None;
        let mut lines = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let t = raw.trim_start();
            if t.is_empty() || t.starts_with('#') {
                continue;
            }
            if t.len() == raw.len() {
                section = match t.split(':').next().map(str::trim) {
                    Some("campus") => Some(TerrainGroup::Campus),
                    Some("novel") => Some(TerrainGroup::Novel),
                    _ => None,
                };
                continue;
            }
            lines.push((i + 1, section, t));
        }
        EntryLines { lines }
    }

    /// Line of the `nth` (0-based) entry `name` of `group`.
    fn find(&self, group: TerrainGroup, name: &str, nth: usize) -> Option<usize> {
        let keys = [
            format!("{name}:"),
            format!("'{name}':"),
            format!("\"{name}\":"),
        ];
        self.lines
            .iter()
            .filter(|(_, g, t)| *g == Some(group) && keys.iter().any(|k| t.starts_with(k)))
            .nth(nth)
            .map(|(l, _, _)| *l)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: &str = "/x/terrains.yaml";

    fn parse(s: &str) -> Result<TerrainMeta> {
        TerrainMeta::parse(s, Path::new(P))
    }

    #[test]
    fn parses_roles_tiers_and_order() {
        let m = parse(
            "campus:\n  concrete: { role: sidewalk, walkway: true, tier: 1 }\n  \
             red_brick: { role: paving, walkway: true, tier: 2 }\n  \
             asphalt: { role: road, walkway: true, tier: 2 }\n  grass: { role: lawn, tier: 3 }\n\
             novel:\n  water: { role: feature, tier: 1, themes: [beach], large: true }\n",
        )
        .unwrap();
        assert_eq!(
            m.realistic_tiers(TerrainGroup::Campus),
            vec![
                vec!["concrete".to_owned()],
                vec!["red_brick".to_owned(), "asphalt".to_owned()],
                vec!["grass".to_owned()]
            ]
        );
        assert_eq!(
            m.walkways(TerrainGroup::Campus),
            ["concrete", "red_brick", "asphalt"]
        );
        let w = m.entry(TerrainGroup::Novel, "water").unwrap();
        assert_eq!(w.role, TerrainRole::Novel(NovelRole::Feature));
        assert_eq!(w.themes, [NovelTheme::Beach]);
        assert!(w.large && !w.walkway);
        assert_eq!(w.line, Some(7));
        assert_eq!(
            m.entry(TerrainGroup::Campus, "grass").unwrap().line,
            Some(5)
        );
    }

    #[test]
    fn unknown_key_names_the_line() {
        let err =
            parse("campus:\n  grass: { role: lawn, tier: 1 }\n  mulch: { role: bed, teir: 2 }\n")
                .unwrap_err()
                .to_string();
        assert!(
            err.contains(P) && err.contains("teir") && err.contains("line 3"),
            "{err}"
        );
        let err = parse("campus:\n  grass: { role: lawn, tier: 1 }\nnovle:\n  mud: {}\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("novle") && err.contains("line 3"), "{err}");
        // A role of the other group is an unknown value.
        let err = parse("campus:\n  grass: { role: ground, tier: 1 }\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("ground") && err.contains("line 2"), "{err}");
        let err = parse("campus:\n  grass: { role: lawn, tier: 1, themes: [yard] }\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("themes") && err.contains("line 2"), "{err}");
    }

    #[test]
    fn texture_look_keys_parse_and_are_checked() {
        let m = parse(
            "campus:\n  grass: { role: lawn, tier: 1 }\n  \
             red_brick: { role: paving, tier: 2, tile_m: 2.5, pattern: irregular }\n\
             novel:\n  boardwalk: { role: path, tier: 1, pattern: regular }\n",
        )
        .unwrap();
        let look = |g, n| m.entry(g, n).unwrap().look;
        assert_eq!(look(TerrainGroup::Campus, "grass"), TextureLook::default());
        assert_eq!(
            look(TerrainGroup::Campus, "red_brick"),
            TextureLook {
                tile_m: Some(2.5),
                pattern: Some(TexturePattern::Irregular)
            }
        );
        assert_eq!(
            look(TerrainGroup::Novel, "boardwalk").pattern,
            Some(TexturePattern::Regular)
        );
        for bad in ["0", "-3", "250", ".nan"] {
            let err = parse(&format!(
                "campus:\n  grass: {{ role: lawn, tier: 1 }}\n  mulch: {{ role: bed, tier: 2, tile_m: {bad} }}\n"
            ))
            .unwrap_err()
            .to_string();
            assert!(
                err.contains(P) && err.contains("line 3") && err.contains("tile_m"),
                "{bad}: {err}"
            );
        }
        let err = parse("campus:\n  grass: { role: lawn, tier: 1, pattern: stripes }\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("stripes") && err.contains("line 2"), "{err}");
    }

    #[test]
    fn unknown_class_and_missing_entry_are_errors() {
        let m =
            parse("campus:\n  grass: { role: lawn, tier: 1 }\n  gras: { role: bed, tier: 2 }\n")
                .unwrap();
        let err = m
            .check_classes(Path::new(P), &[(TerrainGroup::Campus, "grass")])
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("line 3") && err.contains("unknown campus class `gras`"),
            "{err}"
        );
        let err = m
            .check_classes(
                Path::new(P),
                &[
                    (TerrainGroup::Campus, "grass"),
                    (TerrainGroup::Campus, "gras"),
                    (TerrainGroup::Novel, "mud"),
                ],
            )
            .unwrap_err()
            .to_string();
        assert!(err.contains("novel/mud/ has no entry"), "{err}");
        // The same name in the other group is another class.
        let err = m
            .check_classes(
                Path::new(P),
                &[
                    (TerrainGroup::Campus, "grass"),
                    (TerrainGroup::Novel, "gras"),
                ],
            )
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown campus class `gras`"), "{err}");
    }

    #[test]
    fn duplicates_are_errors_naming_both_lines() {
        let err = parse(
            "campus:\n  grass: { role: lawn, tier: 1 }\n  mulch: { role: bed, tier: 2 }\n  \
             grass: { role: scatter, tier: 3 }\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("line 4") && err.contains("listed twice") && err.contains("line 2"),
            "{err}"
        );
        let err =
            parse("campus:\n  grass: { role: lawn, tier: 1 }\n  moss: { role: lawn, tier: 2 }\n")
                .unwrap_err()
                .to_string();
        assert!(
            err.contains("line 3") && err.contains("already given to `grass`"),
            "{err}"
        );
        // Many pavings and a name in both groups are fine.
        parse(
            "campus:\n  a: { role: paving, tier: 1 }\n  b: { role: paving, tier: 1 }\n\
             novel:\n  a: { role: path, tier: 1 }\n",
        )
        .unwrap();
    }

    #[test]
    fn tier_zero_and_bad_syntax_are_errors() {
        let err = parse("campus:\n  grass: { role: lawn, tier: 0 }\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("line 2") && err.contains("tier 0"), "{err}");
        let err = parse("campus:\n  grass: { role: lawn, tier: -1 }\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains(P) && err.contains("line 2"), "{err}");
        let err = parse("campus: [grass]\n").unwrap_err().to_string();
        assert!(err.contains(P), "{err}");
        // An empty file is an empty set (the folder check then names every class).
        assert!(parse("").unwrap().entries.is_empty());
    }

    #[test]
    fn missing_file_says_how_to_make_one() {
        let dir = tempfile::tempdir().unwrap();
        let err = TerrainMeta::load_dir(dir.path()).unwrap_err().to_string();
        assert!(
            err.contains(TERRAIN_META_FILE)
                && err.contains("missing")
                && err.contains("pacer data init-terrain"),
            "{err}"
        );
    }

    proptest::proptest! {
        /// Whatever the text, parsing returns (no panic), and an error names the file.
        #[test]
        fn arbitrary_text_never_panics(text in "(campus:|novel:|\n|  |[a-z_]{1,6}|: |\\{|\\}|, |role|tier|[0-9]|#|'|\\[|\\])*") {
            if let Err(e) = parse(&text) {
                proptest::prop_assert!(e.to_string().contains(P));
            }
        }
    }

    #[test]
    fn shipped_file_parses() {
        let m = TerrainMeta::shipped();
        assert_eq!(m.group(TerrainGroup::Campus).count(), 9);
        assert_eq!(m.group(TerrainGroup::Novel).count(), 38);
        assert_eq!(m.realistic_tiers(TerrainGroup::Campus).len(), 7);
        assert_eq!(m.realistic_tiers(TerrainGroup::Novel).len(), 9);
    }

    #[test]
    fn template_round_trips() {
        let classes = [
            (TerrainGroup::Campus, "grass"),
            (TerrainGroup::Campus, "yes"),
            (TerrainGroup::Novel, "mud"),
            (TerrainGroup::Novel, "1e3"),
        ];
        let t = TerrainMeta::template(&classes);
        let m = parse(&t).unwrap();
        m.check_classes(Path::new(P), &classes).unwrap();
        assert_eq!(m.entries.len(), 4);
        assert!(m
            .entries
            .iter()
            .all(|e| e.tier == 1 && !e.walkway && e.line.is_some()));
        assert_eq!(
            m.entry(TerrainGroup::Novel, "1e3").unwrap().role,
            TerrainRole::Novel(NovelRole::Ground)
        );
        assert_eq!(
            m.entry(TerrainGroup::Campus, "grass").unwrap().role,
            TerrainRole::Campus(CampusRole::Scatter)
        );
    }
}
