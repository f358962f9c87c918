//! [`PreferenceContext`]: n ordered pairs of terrain patches, the user's preferences.
//!
//! The paper (section IV-A) packs n pairs into one `(n*3) x 2h x w` tensor, each pair's patches
//! stacked vertically with the *preferred* patch on top, values in `[0, 1]`;
//! [`PreferenceContext::pack`] produces exactly that layout (channel-major, row-major).

use image::RgbImage;

use crate::error::{CoreError, Result};
use crate::limits::{InputLimits, MAX_PATCH_SIZE};

/// Default patch side in pixels (the paper's 32 x 32 patches).
pub const DEFAULT_PATCH_SIZE: u32 = 32;

/// Most pairs a context may hold. The networks are trained on contexts of 1..=8 pairs (the
/// paper's range, `pacer_data::dataset::MAX_PAIRS`); a longer context runs, but on inputs the
/// network never saw, so it is refused rather than answered silently.
pub const MAX_PAIRS: usize = 8;

/// Largest context YAML read (a context of 8 pairs is well under 4 KiB).
const MAX_CONTEXT_FILE_BYTES: u64 = 1 << 20;

/// One RGB terrain patch.
#[derive(Debug, Clone, PartialEq)]
pub struct Patch {
    /// Pixels.
    pub image: RgbImage,
    /// Where it came from (a file, a crop of a file, a terrain bank), for messages.
    pub source: String,
    /// Which terrain it shows, where known (a context file's `terrain`, else its file; a
    /// bank's terrain name). Patches with the same name are one terrain to the context's
    /// implied order ([`crate::implied`]); a patch without one is a terrain of its own.
    pub terrain: Option<String>,
}

impl Patch {
    /// Wraps an image (terrain unknown).
    pub fn new(image: RgbImage, source: impl Into<String>) -> Self {
        Patch {
            image,
            source: source.into(),
            terrain: None,
        }
    }

    /// The same patch, naming its terrain.
    pub fn with_terrain(mut self, terrain: impl Into<String>) -> Self {
        self.terrain = Some(terrain.into());
        self
    }

    /// `(width, height)`.
    pub fn dimensions(&self) -> (u32, u32) {
        self.image.dimensions()
    }
}

/// "The terrain of `preferred` is preferred to the terrain of `other`."
#[derive(Debug, Clone, PartialEq)]
pub struct PreferencePair {
    /// The more preferred (cheaper) terrain.
    pub preferred: Patch,
    /// The less preferred (costlier) terrain.
    pub other: Patch,
}

/// An ordered list of n >= 1 preference pairs, all patches of one size.
#[derive(Debug, Clone, PartialEq)]
pub struct PreferenceContext {
    pairs: Vec<PreferencePair>,
    patch_w: u32,
    patch_h: u32,
}

impl PreferenceContext {
    /// Builds a context; fails on n = 0, n > [`MAX_PAIRS`] or patches of different sizes.
    pub fn new(pairs: Vec<PreferencePair>) -> Result<Self> {
        let first = pairs.first().ok_or_else(|| CoreError::Context {
            path: "<memory>".into(),
            problem: "a context needs at least one pair (n = 0)".into(),
        })?;
        if pairs.len() > MAX_PAIRS {
            return Err(CoreError::Context {
                path: "<memory>".into(),
                problem: too_many_pairs(pairs.len()),
            });
        }
        let (patch_w, patch_h) = first.preferred.dimensions();
        for (i, p) in pairs.iter().enumerate() {
            for patch in [&p.preferred, &p.other] {
                if patch.dimensions() != (patch_w, patch_h) {
                    return Err(CoreError::Context {
                        path: "<memory>".into(),
                        problem: format!(
                            "pair {i}: patch {} is {} x {}, expected {patch_w} x {patch_h} (width x height) like the first",
                            patch.source,
                            patch.dimensions().0,
                            patch.dimensions().1
                        ),
                    });
                }
            }
        }
        Ok(PreferenceContext {
            pairs,
            patch_w,
            patch_h,
        })
    }

    /// The pairs, in order.
    pub fn pairs(&self) -> &[PreferencePair] {
        &self.pairs
    }

    /// The same pairs with every preference reversed (the preferred patch becomes the other):
    /// the inverted context of the demo and the benchmark.
    pub fn inverted(&self) -> PreferenceContext {
        let pairs = self
            .pairs
            .iter()
            .map(|p| PreferencePair {
                preferred: p.other.clone(),
                other: p.preferred.clone(),
            })
            .collect();
        // Same patches, same count: still a valid context.
        PreferenceContext { pairs, ..*self }
    }

    /// Number of pairs n.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Always false: a context has at least one pair.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Patch `(width, height)`.
    pub fn patch_size(&self) -> (u32, u32) {
        (self.patch_w, self.patch_h)
    }

    /// Shape of [`Self::pack`]: `(channels = n*3, height = 2h, width = w)`.
    pub fn packed_shape(&self) -> (usize, usize, usize) {
        (
            self.pairs.len() * 3,
            2 * self.patch_h as usize,
            self.patch_w as usize,
        )
    }

    /// The paper's tensor layout `(n*3) x 2h x w`, values in `[0, 1]`: pair k occupies channels
    /// `3k..3k+3` (R, G, B); rows `0..h` hold the preferred patch, rows `h..2h` the other.
    pub fn pack(&self) -> Vec<f32> {
        let (c, h2, w) = self.packed_shape();
        let h = h2 / 2;
        let mut out = vec![0.0f32; c * h2 * w];
        for (k, pair) in self.pairs.iter().enumerate() {
            for (half, patch) in [&pair.preferred, &pair.other].into_iter().enumerate() {
                for (x, y, px) in patch.image.enumerate_pixels() {
                    for ch in 0..3 {
                        let row = half * h + y as usize;
                        out[((3 * k + ch) * h2 + row) * w + x as usize] = px[ch] as f32 / 255.0;
                    }
                }
            }
        }
        out
    }
}

/// YAML schema of a context file.
///
/// ```yaml
/// patch_size: 32            # optional, default 32
/// pairs:
///   - preferred: { file: patches/concrete.png, terrain: concrete }
///     other:     { image: frames/0001.png, crop: [40, 200, 32, 32], terrain: grass }
/// ```
///
/// Paths are relative to the YAML file. `crop` is `[x, y, w, h]` in pixels. `terrain` is an
/// optional name; patches with the same name (or, without one, the same file and crop) are the
/// same terrain for the cycle check.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContextFile {
    /// Patch side in pixels.
    #[serde(default = "default_patch_size")]
    pub patch_size: u32,
    /// The pairs, in order.
    #[serde(default)]
    pub pairs: Vec<PairEntry>,
}

fn default_patch_size() -> u32 {
    DEFAULT_PATCH_SIZE
}

/// One `pairs:` entry.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairEntry {
    /// The preferred patch.
    pub preferred: PatchEntry,
    /// The less preferred patch.
    pub other: PatchEntry,
}

/// Where a patch comes from: a whole patch image file, or a crop box in a larger image.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatchEntry {
    /// A patch image file (used whole).
    #[serde(default)]
    pub file: Option<std::path::PathBuf>,
    /// A larger image (e.g. a BEV frame) to crop from.
    #[serde(default)]
    pub image: Option<std::path::PathBuf>,
    /// `[x, y, w, h]` crop box in `image`.
    #[serde(default)]
    pub crop: Option<[u32; 4]>,
    /// Optional terrain name.
    #[serde(default)]
    pub terrain: Option<String>,
}

fn too_many_pairs(n: usize) -> String {
    format!(
        "{n} pairs, but contexts hold 1..={MAX_PAIRS} pairs (the range the networks are trained on)"
    )
}

impl PatchEntry {
    /// The terrain this entry names for the cycle check: its `terrain`, or else its file (and
    /// crop) with the path resolved against `base`, so `../p/grass.png` and `./../p/grass.png`
    /// are one terrain.
    fn identity(&self, base: &std::path::Path) -> String {
        let resolved = |p: &std::path::Path| same_file_key(&base.join(p));
        let (source, crop) = match (&self.file, &self.image, &self.crop) {
            (Some(f), _, _) => (resolved(f), None),
            (None, Some(i), c) => (resolved(i), *c),
            _ => ("<empty>".into(), None),
        };
        patch_identity(self.terrain.as_deref(), &source, crop)
    }
}

/// The terrain a patch stands for in the cycle check, one rule for context files and the
/// studio: its terrain name when it has one (surrounding spaces ignored, so `" grass"` is
/// `grass`), else its source image and crop box, so two patches of one image and box are one
/// terrain whatever they are called (`a > b, b > a'` with `a'` a copy of `a` is a cycle).
pub fn patch_identity(terrain: Option<&str>, source: &str, crop: Option<[u32; 4]>) -> String {
    match (terrain.map(str::trim), crop) {
        (Some(t), _) if !t.is_empty() => format!("terrain `{t}`"),
        (_, Some([x, y, w, h])) => format!("{source}[{x},{y},{w},{h}]"),
        (_, None) => source.to_string(),
    }
}

/// One spelling per file: the canonical path where the file exists (symlinks and `..`
/// resolved), else the path with `.` and `..` removed lexically.
fn same_file_key(p: &std::path::Path) -> String {
    if let Ok(c) = std::fs::canonicalize(p) {
        return c.display().to_string();
    }
    let mut out = std::path::PathBuf::new();
    for comp in p.components() {
        match comp {
            std::path::Component::CurDir => {}
            std::path::Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            other => out.push(other),
        }
    }
    out.display().to_string()
}

impl PreferenceContext {
    /// Loads a context from a YAML file (see [`ContextFile`]) under the default
    /// [`InputLimits`].
    pub fn load_yaml(path: &std::path::Path) -> Result<Self> {
        Self::load_yaml_limited(path, &InputLimits::default())
    }

    /// Loads a context from a YAML file (see [`ContextFile`]).
    ///
    /// Patches whose size differs from `patch_size` are resized (bilinear) with a warning that
    /// names the entry: a crop box drawn by hand on a BEV frame rarely has the exact size, and
    /// refusing it would only make the user redo it. Errors name the file and the entry:
    /// missing files, crops outside their image, grayscale patches, n = 0 or n > [`MAX_PAIRS`],
    /// `patch_size` outside `1..=`[`MAX_PATCH_SIZE`], images over `limits`, and pairs forming a
    /// cycle.
    pub fn load_yaml_limited(path: &std::path::Path, limits: &InputLimits) -> Result<Self> {
        let ctx_err = |problem: String| CoreError::Context {
            path: path.to_path_buf(),
            problem,
        };
        let file = crate::limits::open_regular_file(path)?;
        let len = file.metadata().map_err(|e| CoreError::io(path, e))?.len();
        if len > MAX_CONTEXT_FILE_BYTES {
            return Err(ctx_err(format!(
                "the file is {len} bytes; a context YAML is a few KiB (limit {MAX_CONTEXT_FILE_BYTES})"
            )));
        }
        let mut text = String::new();
        std::io::Read::read_to_string(
            &mut std::io::Read::take(file, MAX_CONTEXT_FILE_BYTES + 1),
            &mut text,
        )
        .map_err(|e| CoreError::io(path, e))?;
        let base = path.parent().unwrap_or(std::path::Path::new("."));
        Self::from_yaml_text(&text, base, path, limits)
    }

    /// A context from YAML text (a file's, or a message's) whose patch paths are relative to
    /// `base`; `path` is what errors call it. The same rules as [`Self::load_yaml_limited`].
    pub fn from_yaml_text(
        text: &str,
        base: &std::path::Path,
        path: &std::path::Path,
        limits: &InputLimits,
    ) -> Result<Self> {
        Self::from_yaml_text_resolved(text, base, path, limits, &|p| Ok(base.join(p)))
    }

    /// [`Self::from_yaml_text`] whose patch files are found by `resolve` (a path as the YAML
    /// writes it to the file to open, or why it may not be opened): how a server confines the
    /// files a message may name to one folder.
    pub fn from_yaml_text_resolved(
        text: &str,
        base: &std::path::Path,
        path: &std::path::Path,
        limits: &InputLimits,
        resolve: &PatchResolver<'_>,
    ) -> Result<Self> {
        let ctx_err = |problem: String| CoreError::Context {
            path: path.to_path_buf(),
            problem,
        };
        if text.len() as u64 > MAX_CONTEXT_FILE_BYTES {
            return Err(ctx_err(format!(
                "the text is {} bytes; a context YAML is a few KiB (limit {MAX_CONTEXT_FILE_BYTES})",
                text.len()
            )));
        }
        let file: ContextFile =
            serde_yaml::from_str(text).map_err(|e| ctx_err(format!("bad YAML: {e}")))?;
        file.check(base).map_err(ctx_err)?;
        let mut pairs = Vec::with_capacity(file.pairs.len());
        for (i, entry) in file.pairs.iter().enumerate() {
            // The identity the cycle check uses also groups the patches into terrains.
            let load = |side: &str, e: &PatchEntry| {
                load_patch(resolve, e, file.patch_size, limits)
                    .map(|p| p.with_terrain(e.identity(base)))
                    .map_err(|p| ctx_err(format!("pair {i} {side}: {p}")))
            };
            pairs.push(PreferencePair {
                preferred: load("preferred", &entry.preferred)?,
                other: load("other", &entry.other)?,
            });
        }
        PreferenceContext::new(pairs).map_err(|e| match e {
            CoreError::Context { problem, .. } => ctx_err(problem),
            other => ctx_err(other.to_string()),
        })
    }
}

impl ContextFile {
    /// The checks that need no image: pair count, patch size, cycles (paths resolved against
    /// `base`, the YAML's folder). Returns the problem.
    pub fn check(&self, base: &std::path::Path) -> std::result::Result<(), String> {
        if self.pairs.is_empty() {
            return Err("no pairs (n = 0); a context needs at least one".into());
        }
        if self.pairs.len() > MAX_PAIRS {
            return Err(too_many_pairs(self.pairs.len()));
        }
        if !(1..=MAX_PATCH_SIZE).contains(&self.patch_size) {
            return Err(format!(
                "patch_size {} is outside 1..={MAX_PATCH_SIZE} px (the paper's patches are {DEFAULT_PATCH_SIZE})",
                self.patch_size
            ));
        }
        for (i, pair) in self.pairs.iter().enumerate() {
            for (side, e) in [("preferred", &pair.preferred), ("other", &pair.other)] {
                if e.terrain.as_deref().is_some_and(|t| t.trim().is_empty()) {
                    return Err(format!(
                        "pair {i} {side}: `terrain` is empty; give the terrain's name or leave \
                         the key out"
                    ));
                }
                for (key, p) in [("file", &e.file), ("image", &e.image)] {
                    if p.as_ref().is_some_and(|p| p.as_os_str().is_empty()) {
                        return Err(format!("pair {i} {side}: `{key}` is an empty path"));
                    }
                }
            }
        }
        check_acyclic(&self.pairs, base)
    }
}

/// Finds the file a patch entry names: the path as written to the path to open, or the reason
/// it may not be opened.
pub type PatchResolver<'a> =
    dyn Fn(&std::path::Path) -> std::result::Result<std::path::PathBuf, String> + 'a;

fn load_patch(
    resolve: &PatchResolver<'_>,
    e: &PatchEntry,
    size: u32,
    limits: &InputLimits,
) -> std::result::Result<Patch, String> {
    let (named, crop) = match (&e.file, &e.image, e.crop) {
        (Some(f), None, None) => (f, None),
        (None, Some(i), Some(c)) => (i, Some(c)),
        (None, Some(i), None) => (i, None),
        _ => return Err("give either `file`, or `image` with an optional `crop`".into()),
    };
    let img_path = resolve(named)?;
    let full = limits
        .read_rgb(&img_path, "patch image")
        .map_err(|err| err.to_string())?;
    let source = img_path.display().to_string();
    crop_patch(&full, crop, size, &source)
}

/// The patch of `full` inside `crop` (`[x, y, w, h]`; `None`: all of it) at `size` x `size`
/// pixels: a crop of another size is resized (bilinear) with a warning, as a box drawn by hand
/// rarely has the exact size. `source` names the image in the patch and in errors. Shared by
/// context files and the studio, so both make the same patch of the same box.
pub fn crop_patch(
    full: &RgbImage,
    crop: Option<[u32; 4]>,
    size: u32,
    source: &str,
) -> std::result::Result<Patch, String> {
    let (mut img, source) = match crop {
        None => (full.clone(), source.to_string()),
        Some([x, y, w, h]) => {
            if w == 0 || h == 0 {
                return Err(format!(
                    "crop [{x}, {y}, {w}, {h}] is empty: its width and height ([x, y, w, h]) \
                     must be at least 1 px"
                ));
            }
            if x.saturating_add(w) > full.width() || y.saturating_add(h) > full.height() {
                return Err(format!(
                    "crop [{x}, {y}, {w}, {h}] is outside {source} ({} x {}, width x height)",
                    full.width(),
                    full.height()
                ));
            }
            let sub = image::imageops::crop_imm(full, x, y, w, h).to_image();
            (sub, format!("{source}[{x},{y},{w},{h}]"))
        }
    };
    if img.dimensions() != (size, size) {
        tracing::warn!(
            "{source}: patch is {} x {}, resized to {size} x {size}",
            img.width(),
            img.height()
        );
        img = image::imageops::resize(&img, size, size, image::imageops::FilterType::Triangle);
    }
    Ok(Patch::new(img, source))
}

/// Fails if the pairs' "preferred to" relation has a cycle (including a > a), naming the pairs.
fn check_acyclic(pairs: &[PairEntry], base: &std::path::Path) -> std::result::Result<(), String> {
    let named: Vec<(String, String)> = pairs
        .iter()
        .map(|p| (p.preferred.identity(base), p.other.identity(base)))
        .collect();
    match find_cycle(&named) {
        Some(problem) => Err(problem),
        None => Ok(()),
    }
}

/// The first cycle (including a > a) of the "preferred to" relation of `pairs`, each pair given
/// as `(preferred terrain, other terrain)` names, described with its pairs' indices, as
/// "contradictory pairs form a cycle: pair 0 (a > b), pair 1 (b > a)"; `None` if it has none.
/// Context files and the studio both report contradictions through it.
pub fn find_cycle<'p>(pairs: &'p [(String, String)]) -> Option<String> {
    let mut names: Vec<&str> = Vec::new();
    let mut id = |s: &'p str| -> usize {
        if let Some(i) = names.iter().position(|n| *n == s) {
            i
        } else {
            names.push(s);
            names.len() - 1
        }
    };
    let edges: Vec<(usize, usize)> = pairs.iter().map(|(a, b)| (id(a), id(b))).collect();
    // Depth-first search for a back edge; the graph has at most 2n nodes, so simplicity wins.
    let n = names.len();
    let mut state = vec![0u8; n]; // 0 new, 1 on stack, 2 done
    let mut stack_edges: Vec<usize> = Vec::new();
    fn dfs(
        v: usize,
        edges: &[(usize, usize)],
        state: &mut [u8],
        stack_edges: &mut Vec<usize>,
    ) -> Option<Vec<usize>> {
        state[v] = 1;
        for (k, &(a, b)) in edges.iter().enumerate() {
            if a != v {
                continue;
            }
            stack_edges.push(k);
            if state[b] == 1 {
                // The cycle is the suffix of stack edges starting at the edge leaving b.
                let start = stack_edges
                    .iter()
                    .position(|&e| edges[e].0 == b)
                    .unwrap_or(0);
                return Some(stack_edges[start..].to_vec());
            }
            if state[b] == 0 {
                if let Some(c) = dfs(b, edges, state, stack_edges) {
                    return Some(c);
                }
            }
            stack_edges.pop();
        }
        state[v] = 2;
        None
    }
    for v in 0..n {
        if state[v] == 0 {
            if let Some(cycle) = dfs(v, &edges, &mut state, &mut stack_edges) {
                let desc: Vec<String> = cycle
                    .iter()
                    .map(|&k| format!("pair {k} ({} > {})", pairs[k].0, pairs[k].1))
                    .collect();
                return Some(format!(
                    "contradictory pairs form a cycle: {}",
                    desc.join(", ")
                ));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    fn solid(c: [u8; 3], w: u32, h: u32) -> RgbImage {
        RgbImage::from_pixel(w, h, Rgb(c))
    }

    #[test]
    fn pack_puts_preferred_on_top_channel_major() {
        let ctx = PreferenceContext::new(vec![
            PreferencePair {
                preferred: Patch::new(solid([255, 0, 0], 2, 2), "a"),
                other: Patch::new(solid([0, 255, 0], 2, 2), "b"),
            },
            PreferencePair {
                preferred: Patch::new(solid([0, 0, 255], 2, 2), "c"),
                other: Patch::new(solid([51, 51, 51], 2, 2), "d"),
            },
        ])
        .unwrap();
        assert_eq!(ctx.packed_shape(), (6, 4, 2));
        let t = ctx.pack();
        let at = |c: usize, r: usize, x: usize| t[(c * 4 + r) * 2 + x];
        assert_eq!(at(0, 0, 0), 1.0); // pair 0 R, preferred (top)
        assert_eq!(at(0, 2, 1), 0.0); // pair 0 R, other (bottom)
        assert_eq!(at(1, 3, 0), 1.0); // pair 0 G, other
        assert_eq!(at(5, 0, 0), 1.0); // pair 1 B, preferred
        assert!((at(3, 3, 1) - 0.2).abs() < 1e-6); // pair 1 R, other
    }

    #[test]
    fn inverted_swaps_every_pair_and_twice_is_the_original() {
        let ctx = PreferenceContext::new(vec![
            PreferencePair {
                preferred: Patch::new(solid([255, 0, 0], 2, 3), "a").with_terrain("grass"),
                other: Patch::new(solid([0, 255, 0], 2, 3), "b"),
            },
            PreferencePair {
                preferred: Patch::new(solid([0, 0, 255], 2, 3), "c"),
                other: Patch::new(solid([9, 9, 9], 2, 3), "d").with_terrain("mud"),
            },
        ])
        .unwrap();
        let inv = ctx.inverted();
        assert_eq!((inv.len(), inv.patch_size()), (2, (2, 3)));
        let sources: Vec<(&str, &str)> = inv
            .pairs()
            .iter()
            .map(|p| (p.preferred.source.as_str(), p.other.source.as_str()))
            .collect();
        assert_eq!(sources, [("b", "a"), ("d", "c")]);
        assert_eq!(inv.pairs()[0].other.terrain.as_deref(), Some("grass"));
        assert_eq!(inv.pairs()[1].preferred.terrain.as_deref(), Some("mud"));
        assert_eq!(inv.inverted(), ctx);
    }

    #[test]
    fn empty_and_mismatched_sizes_are_rejected() {
        assert!(PreferenceContext::new(vec![]).is_err());
        let e = PreferenceContext::new(vec![PreferencePair {
            preferred: Patch::new(solid([0, 0, 0], 2, 2), "a"),
            other: Patch::new(solid([0, 0, 0], 3, 2), "b"),
        }])
        .unwrap_err();
        assert!(e.to_string().contains("pair 0"), "{e}");
    }

    fn write_ctx(dir: &std::path::Path, yaml: &str) -> std::path::PathBuf {
        solid([10, 20, 30], 32, 32).save(dir.join("a.png")).unwrap();
        solid([200, 20, 30], 32, 32)
            .save(dir.join("b.png"))
            .unwrap();
        solid([0, 90, 0], 100, 60)
            .save(dir.join("frame.png"))
            .unwrap();
        let p = dir.join("ctx.yaml");
        std::fs::write(&p, yaml).unwrap();
        p
    }

    #[test]
    fn loads_files_and_crops_and_resizes() {
        let dir = tempfile::tempdir().unwrap();
        let p = write_ctx(
            dir.path(),
            "pairs:\n  - preferred: {file: a.png}\n    other: {image: frame.png, crop: [10, 5, 32, 32]}\n  - preferred: {image: frame.png, crop: [0, 0, 50, 40]}\n    other: {file: b.png}\n",
        );
        let ctx = PreferenceContext::load_yaml(&p).unwrap();
        assert_eq!(ctx.len(), 2);
        assert_eq!(ctx.patch_size(), (32, 32));
        assert_eq!(ctx.pairs()[0].other.image.get_pixel(0, 0), &Rgb([0, 90, 0]));
        assert_eq!(
            ctx.pairs()[1].other.image.get_pixel(5, 5),
            &Rgb([200, 20, 30])
        );
    }

    #[test]
    fn errors_name_file_and_entry() {
        let dir = tempfile::tempdir().unwrap();
        let cases = [
            ("pairs: []\n", "n = 0"),
            ("pairs:\n  - preferred: {file: nope.png}\n    other: {file: a.png}\n", "nope.png"),
            (
                "pairs:\n  - preferred: {file: a.png}\n    other: {image: frame.png, crop: [90, 0, 32, 32]}\n",
                "outside",
            ),
            (
                "pairs:\n  - preferred: {file: a.png, terrain: x}\n    other: {file: b.png, terrain: y}\n  - preferred: {file: b.png, terrain: y}\n    other: {file: a.png, terrain: x}\n",
                "cycle",
            ),
            ("pairs:\n  - preferred: {file: a.png}\n    other: {file: a.png}\n", "cycle"),
            // One rule with the studio's: a terrain's name is compared without its spaces.
            (
                "pairs:\n  - preferred: {file: a.png, terrain: x}\n    other: {file: b.png, terrain: y}\n  - preferred: {file: b.png, terrain: 'y '}\n    other: {file: a.png, terrain: ' x'}\n",
                "cycle",
            ),
            ("pairs:\n  - preferred: {}\n    other: {file: a.png}\n", "either"),
            ("nonsense: 1\n", "bad YAML"),
            (
                "pairs:\n  - preferred: {file: a.png}\n    other: {image: frame.png, crop: [0, 0, 0, 0]}\n",
                "crop [0, 0, 0, 0] is empty",
            ),
            (
                "pairs:\n  - preferred: {file: a.png, terrain: ''}\n    other: {file: b.png}\n",
                "pair 0 preferred: `terrain` is empty",
            ),
            (
                "pairs:\n  - preferred: {file: ''}\n    other: {file: b.png}\n",
                "pair 0 preferred: `file` is an empty path",
            ),
        ];
        for (yaml, needle) in cases {
            let p = write_ctx(dir.path(), yaml);
            let e = PreferenceContext::load_yaml(&p).unwrap_err().to_string();
            assert!(
                e.contains("ctx.yaml") && e.contains(needle),
                "{yaml} -> {e}"
            );
        }
    }

    #[test]
    fn three_cycle_names_all_its_pairs() {
        let dir = tempfile::tempdir().unwrap();
        let yaml = "pairs:\n  - preferred: {file: a.png, terrain: a}\n    other: {file: b.png, terrain: b}\n  - preferred: {file: b.png, terrain: b}\n    other: {file: a.png, terrain: c}\n  - preferred: {file: a.png, terrain: c}\n    other: {file: a.png, terrain: a}\n";
        let p = write_ctx(dir.path(), yaml);
        let e = PreferenceContext::load_yaml(&p).unwrap_err().to_string();
        assert!(
            e.contains("pair 0") && e.contains("pair 1") && e.contains("pair 2"),
            "{e}"
        );
        // A consistent chain is fine.
        let ok = "pairs:\n  - preferred: {file: a.png, terrain: a}\n    other: {file: b.png, terrain: b}\n  - preferred: {file: b.png, terrain: b}\n    other: {file: a.png, terrain: c}\n";
        let p = write_ctx(dir.path(), ok);
        assert_eq!(PreferenceContext::load_yaml(&p).unwrap().len(), 2);
    }
}
