//! Patch banks: 32 x 32 terrain patches per terrain, cut from rendered BEV views so that context
//! patches carry the same blur and warp artefacts as the images the model sees (section V-A:
//! "patches of that type extracted from images collected during robot deployment").
//!
//! A patch is kept only if at most 5 % of its pixels are invalid and all its valid pixels carry
//! one label ([`check_patch`]). Banks are built from a seeded stream of views, in parallel, in
//! fixed-size chunks merged in view order, so the result is the same on any number of threads;
//! each terrain keeps at most [`BankConfig::per_terrain`] patches.
//!
//! Keys are terrain names for the campus classes; D_synthetic banks are keyed by the replacing
//! texture's file (see [`PatchBank::build_textures`]), so that a context patch shows the very
//! texture pasted into the image.

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};

use pacer_core::{Patch, Texture, DEFAULT_PATCH_SIZE};
use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::bev::BevView;
use crate::error::{DataError, Result};
use crate::source::{derive_rng, LabelNames, ViewKey, ViewSource};

const DOMAIN_TERRAIN_BANK: u64 = 0xba4c_0001;
const DOMAIN_TEXTURE_BANK: u64 = 0xba4c_0002;

/// Views rendered per parallel chunk; fixed so the merge order does not depend on threads.
const CHUNK_VIEWS: usize = 8;

/// How banks are cut.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BankConfig {
    /// Patch side in pixels (the paper: 32).
    pub patch_size: u32,
    /// Largest share of invalid pixels a patch may have (the paper's implementation: 5 %).
    pub max_invalid_fraction: f32,
    /// At most this many patches per key (the paper's banks hold about 800).
    pub per_terrain: usize,
    /// At most this many patches of one key from one view, so a bank is spread over many views
    /// rather than filled from the first few.
    pub per_view: usize,
    /// Candidate positions are on a grid of this step (pixels), with a random offset per view.
    pub stride: u32,
    /// Patches per view for texture banks ([`PatchBank::build_textures`]), where the whole
    /// view shows the one texture.
    pub texture_per_view: usize,
    /// Stop after this many views even if some bank is not full (rare terrains).
    pub max_views: usize,
}

impl Default for BankConfig {
    fn default() -> Self {
        BankConfig {
            patch_size: DEFAULT_PATCH_SIZE,
            max_invalid_fraction: 0.05,
            per_terrain: 256,
            per_view: 4,
            stride: 16,
            texture_per_view: 32,
            max_views: 2000,
        }
    }
}

/// Why a patch position is rejected, or the label it shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PatchCheck {
    /// Usable: all valid pixels carry this label.
    Label(u16),
    /// More invalid pixels than allowed (or the patch leaves the image).
    TooInvalid,
    /// Valid pixels of two or more labels: the patch straddles a terrain boundary.
    Mixed,
}

/// Checks the `size x size` patch at top-left `(x, y)` of `view` against the bank rule.
pub fn check_patch(
    view: &BevView,
    x: u32,
    y: u32,
    size: u32,
    max_invalid_fraction: f32,
) -> PatchCheck {
    let (w, h) = view.rgb.dimensions();
    check_labels(
        &view.labels,
        &view.valid,
        (w, h),
        (x, y),
        size,
        max_invalid_fraction,
    )
}

/// [`check_patch`] on bare row-major label and validity buffers of a `dims` image.
fn check_labels(
    labels: &[u16],
    valid: &[bool],
    (w, h): (u32, u32),
    (x, y): (u32, u32),
    size: u32,
    max_invalid_fraction: f32,
) -> PatchCheck {
    if size == 0 || x + size > w || y + size > h {
        return PatchCheck::TooInvalid;
    }
    let max_invalid = (max_invalid_fraction * (size * size) as f32).floor() as u32;
    let mut invalid = 0u32;
    let mut label: Option<u16> = None;
    for row in y..y + size {
        let start = (row * w + x) as usize;
        let end = start + size as usize;
        for (&ok, &l) in valid[start..end].iter().zip(&labels[start..end]) {
            if !ok {
                invalid += 1;
                if invalid > max_invalid {
                    return PatchCheck::TooInvalid;
                }
            } else {
                match label {
                    None => label = Some(l),
                    Some(prev) if prev != l => return PatchCheck::Mixed,
                    Some(_) => {}
                }
            }
        }
    }
    label.map_or(PatchCheck::TooInvalid, PatchCheck::Label)
}

/// Usable patch positions of a view from its labels alone: grid candidates with a random
/// offset, in random order, at most `cfg.per_view` per terrain name, only for names `wanted`.
/// Returns `(terrain name, x, y)` in cut order.
fn patch_positions(
    labels: &[u16],
    valid: &[bool],
    dims: (u32, u32),
    names: &LabelNames,
    cfg: &BankConfig,
    rng: &mut ChaCha8Rng,
    wanted: impl Fn(&str) -> bool,
) -> Vec<(String, u32, u32)> {
    let (w, h) = dims;
    let s = cfg.patch_size;
    if s == 0 || w < s || h < s || labels.len() != (w * h) as usize || valid.len() != labels.len() {
        return Vec::new();
    }
    let stride = cfg.stride.max(1);
    let (ox, oy) = (rng.random_range(0..stride), rng.random_range(0..stride));
    let mut candidates: Vec<(u32, u32)> = (0..)
        .map(|j| oy + j * stride)
        .take_while(|&y| y + s <= h)
        .flat_map(|y| {
            (0..)
                .map(move |i| ox + i * stride)
                .take_while(|&x| x + s <= w)
                .map(move |x| (x, y))
        })
        .collect();
    candidates.shuffle(rng);
    let mut taken: HashMap<&str, usize> = HashMap::new();
    let mut out = Vec::new();
    for (x, y) in candidates {
        let PatchCheck::Label(label) =
            check_labels(labels, valid, dims, (x, y), s, cfg.max_invalid_fraction)
        else {
            continue;
        };
        let Some(name) = names.get(label) else {
            continue;
        };
        if !wanted(name) {
            continue;
        }
        let n = taken.entry(name).or_default();
        if *n >= cfg.per_view {
            continue;
        }
        *n += 1;
        out.push((name.to_owned(), x, y));
    }
    out
}

/// Crops the patches at `positions` out of `rgb`; sources read `NAME: SOURCE @(x,y)`.
fn crop_patches(
    rgb: &image::RgbImage,
    positions: Vec<(String, u32, u32)>,
    size: u32,
    source: &str,
) -> Vec<(String, Patch)> {
    positions
        .into_iter()
        .map(|(name, x, y)| {
            let img = image::imageops::crop_imm(rgb, x, y, size, size).to_image();
            let src = format!("{name}: {source} @({x},{y})");
            (name, Patch::new(img, src))
        })
        .collect()
}

/// Cuts the usable patches of one view: grid candidates with a random offset, in random order,
/// at most `cfg.per_view` per terrain name. Returns `(terrain name, patch)` in cut order; a
/// patch's source reads `NAME: SOURCE @(x,y)`.
pub fn cut_patches(
    view: &BevView,
    names: &LabelNames,
    cfg: &BankConfig,
    source: &str,
    rng: &mut ChaCha8Rng,
) -> Vec<(String, Patch)> {
    let dims = view.rgb.dimensions();
    let pos = patch_positions(&view.labels, &view.valid, dims, names, cfg, rng, |_| true);
    crop_patches(&view.rgb, pos, cfg.patch_size, source)
}

/// Terrain patches by key, all of one size.
#[derive(Debug, Clone, Default)]
pub struct PatchBank {
    banks: BTreeMap<String, Vec<Patch>>,
}

impl PatchBank {
    /// An empty bank.
    pub fn new() -> Self {
        PatchBank::default()
    }

    /// Adds a patch under `key`.
    pub fn insert(&mut self, key: impl Into<String>, patch: Patch) {
        self.banks.entry(key.into()).or_default().push(patch);
    }

    /// Adds every patch of `other` (keys merged).
    pub fn extend(&mut self, other: PatchBank) {
        for (k, v) in other.banks {
            self.banks.entry(k).or_default().extend(v);
        }
    }

    /// Keys with at least one patch, sorted.
    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.banks
            .iter()
            .filter(|(_, v)| !v.is_empty())
            .map(|(k, _)| k.as_str())
    }

    /// Patches of a key (empty if none).
    pub fn patches(&self, key: &str) -> &[Patch] {
        self.banks.get(key).map_or(&[], Vec::as_slice)
    }

    /// Number of patches of a key.
    pub fn len_of(&self, key: &str) -> usize {
        self.patches(key).len()
    }

    /// Whether `key` has a patch to sample.
    pub fn has(&self, key: &str) -> bool {
        self.len_of(key) > 0
    }

    /// Total number of patches.
    pub fn total(&self) -> usize {
        self.banks.values().map(Vec::len).sum()
    }

    /// A patch of `key` drawn uniformly at random, `None` if the key has none.
    pub fn sample<R: Rng + ?Sized>(&self, key: &str, rng: &mut R) -> Option<&Patch> {
        let v = self.patches(key);
        (!v.is_empty()).then(|| &v[rng.random_range(0..v.len())])
    }

    /// Builds banks keyed by terrain name from views of `source` drawn with `seed`, until every
    /// terrain of the source has `cfg.per_terrain` patches or `cfg.max_views` views are used.
    /// Terrains left with no patch are logged as warnings (they cannot appear in contexts).
    pub fn build(source: &dyn ViewSource, cfg: &BankConfig, seed: u64) -> Result<PatchBank> {
        let wanted = source.terrain_names();
        let bank = build_chunked(&wanted, cfg, |i, needed| {
            let mut rng = derive_rng(seed, DOMAIN_TERRAIN_BANK, i as u64);
            let key = source.sample_key(&mut rng)?;
            // Positions from the labels first: a view with nothing left to cut (common once
            // the frequent terrains are full) is never rendered.
            let (labels, valid) = source.view_labels(&key)?;
            let names = LabelNames::new(source.scene_labels(key.scene));
            let dims = view_dims(source, &labels)?;
            let pos = patch_positions(&labels, &valid, dims, &names, cfg, &mut rng, |n| {
                needed.contains(n)
            });
            if pos.is_empty() {
                return Ok(Vec::new());
            }
            let view = source.render(&key)?;
            let tag = view_tag(source, &key);
            Ok(crop_patches(&view.rgb, pos, cfg.patch_size, &tag))
        })?;
        for name in &wanted {
            if !bank.has(name) {
                tracing::warn!(
                    "patch bank: no usable patch of `{name}` in {} views",
                    cfg.max_views
                );
            }
        }
        Ok(bank)
    }

    /// Builds D_synthetic banks: for each `(key, texture)` views of `source` are rendered with
    /// their largest region re-textured by it, and patches are cut from that region as for
    /// [`Self::build`] (so they carry the BEV blur and warp of a replaced terrain).
    pub fn build_textures(
        source: &dyn ViewSource,
        textures: &[(String, &Texture)],
        cfg: &BankConfig,
        seed: u64,
    ) -> Result<PatchBank> {
        let parts: Vec<Result<PatchBank>> = textures
            .par_iter()
            .enumerate()
            .map(|(t, (key, tex))| {
                let wanted = vec![key.clone()];
                let tcfg = BankConfig {
                    per_view: cfg.texture_per_view,
                    ..cfg.clone()
                };
                build_chunked(&wanted, &tcfg, |i, _| {
                    let mut rng =
                        derive_rng(seed, DOMAIN_TEXTURE_BANK ^ ((t as u64) << 32), i as u64);
                    let vkey = source.sample_key(&mut rng)?;
                    // Re-texturing costs per overridden pixel, so only one region of the view
                    // is replaced and cut, the one with the most clean positions; the
                    // one-label rule keeps patches inside it.
                    let (labels, valid) = source.view_labels(&vkey)?;
                    let dims = view_dims(source, &labels)?;
                    let own = LabelNames::new(
                        source
                            .scene_labels(vkey.scene)
                            .into_iter()
                            .map(|(l, _)| (l, l.to_string())),
                    );
                    let pos =
                        patch_positions(&labels, &valid, dims, &own, &tcfg, &mut rng, |_| true);
                    let Some(best) = most_common(pos.iter().map(|(n, _, _)| n.as_str())) else {
                        return Ok(Vec::new());
                    };
                    let Ok(label) = best.parse::<u16>() else {
                        return Ok(Vec::new());
                    };
                    let pos: Vec<(String, u32, u32)> = pos
                        .into_iter()
                        .filter(|(n, _, _)| *n == best)
                        .map(|(_, x, y)| (key.clone(), x, y))
                        .collect();
                    let view = source.render_overridden(&vkey, &[(label, *tex)], rng.random())?;
                    let tag = view_tag(source, &vkey);
                    Ok(crop_patches(&view.rgb, pos, tcfg.patch_size, &tag))
                })
            })
            .collect();
        let mut bank = PatchBank::new();
        for part in parts {
            bank.extend(part?);
        }
        for (key, _) in textures {
            if !bank.has(key) {
                return Err(DataError::Invalid(format!(
                    "patch bank: no usable patch of texture `{key}` in {} views",
                    cfg.max_views
                )));
            }
        }
        Ok(bank)
    }
}

#[derive(serde::Serialize, serde::Deserialize)]
struct BankIndex {
    format: String,
    version: u32,
    keys: Vec<BankIndexKey>,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct BankIndexKey {
    key: String,
    dir: String,
    patches: Vec<BankIndexPatch>,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct BankIndexPatch {
    file: String,
    source: String,
}

const BANK_FORMAT: &str = "pacer-patch-bank";

impl PatchBank {
    /// Writes the bank into `dir`: one folder of PNGs per key (`NNN_key`, the key made
    /// file-name safe) and `index.json` (keys, files, patch sources), written last. Every file
    /// is written atomically.
    pub fn write(&self, dir: &std::path::Path) -> Result<()> {
        let mut keys = Vec::new();
        for (k, (key, patches)) in self.banks.iter().enumerate() {
            let safe: String = key
                .chars()
                .map(|c| {
                    if c.is_ascii_alphanumeric() || c == '-' {
                        c
                    } else {
                        '_'
                    }
                })
                .collect();
            let sub = format!("{k:03}_{safe}");
            let files = patches
                .par_iter()
                .enumerate()
                .map(|(i, p)| {
                    let file = format!("{i:04}.png");
                    let path = dir.join(&sub).join(&file);
                    pacer_core::write_png(&p.image, &path)?;
                    Ok(BankIndexPatch {
                        file,
                        source: p.source.clone(),
                    })
                })
                .collect::<Result<Vec<_>>>()?;
            keys.push(BankIndexKey {
                key: key.clone(),
                dir: sub,
                patches: files,
            });
        }
        let index = BankIndex {
            format: BANK_FORMAT.into(),
            version: 1,
            keys,
        };
        let json = serde_json::to_vec_pretty(&index)
            .map_err(|e| DataError::Invalid(format!("cannot encode bank index: {e}")))?;
        pacer_core::atomic_write(&dir.join("index.json"), &json)?;
        Ok(())
    }

    /// Reads a bank written by [`Self::write`].
    pub fn read(dir: &std::path::Path) -> Result<PatchBank> {
        let path = dir.join("index.json");
        let text = std::fs::read(&path).map_err(|e| pacer_core::CoreError::io(&path, e))?;
        let index: BankIndex = serde_json::from_slice(&text).map_err(|e| {
            pacer_core::CoreError::format(&path, format!("not a patch bank index: {e}"))
        })?;
        if index.format != BANK_FORMAT || index.version != 1 {
            return Err(pacer_core::CoreError::format(
                &path,
                format!(
                    "format {} v{} is not {BANK_FORMAT} v1",
                    index.format, index.version
                ),
            )
            .into());
        }
        let mut bank = PatchBank::new();
        for k in index.keys {
            let patches = k
                .patches
                .par_iter()
                .map(|p| {
                    let file = dir.join(&k.dir).join(&p.file);
                    let img = image::open(&file)
                        .map_err(|source| pacer_core::CoreError::Image { path: file, source })?
                        .to_rgb8();
                    Ok(Patch::new(img, p.source.clone()))
                })
                .collect::<Result<Vec<_>>>()?;
            bank.banks.insert(k.key, patches);
        }
        Ok(bank)
    }
}

/// The most frequent item (the smallest on ties), owned.
fn most_common<'a>(items: impl Iterator<Item = &'a str>) -> Option<String> {
    let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
    for it in items {
        *counts.entry(it).or_default() += 1;
    }
    counts
        .into_iter()
        .max_by_key(|&(k, n)| (n, std::cmp::Reverse(k)))
        .map(|(k, _)| k.to_owned())
}

/// Names a view in patch sources: its scene and pose, so equal sources mean equal crops.
fn view_tag(source: &dyn ViewSource, key: &ViewKey) -> String {
    format!(
        "{} pose ({:.3}, {:.3}, {:.4})",
        source.scene_name(key.scene),
        key.pose.x,
        key.pose.y,
        key.pose.yaw
    )
}

/// Size of a source's views, from a label buffer of one of them.
fn view_dims(source: &dyn ViewSource, labels: &[u16]) -> Result<(u32, u32)> {
    let (w, h) = source.view_size();
    if (w * h) as usize != labels.len() {
        return Err(DataError::Invalid(format!(
            "view of {} labels is not {w} x {h}",
            labels.len()
        )));
    }
    Ok((w, h))
}

/// Runs `cut(view_index, needed)` over chunks of views in parallel, merging in view order,
/// until every wanted key holds `cfg.per_terrain` patches or `cfg.max_views` views were cut.
/// `needed` holds the wanted keys not yet full at the start of the chunk.
fn build_chunked<F>(wanted: &[String], cfg: &BankConfig, cut: F) -> Result<PatchBank>
where
    F: Fn(usize, &BTreeSet<String>) -> Result<Vec<(String, Patch)>> + Sync,
{
    if cfg.per_terrain == 0 {
        return Ok(PatchBank::new());
    }
    let mut bank = PatchBank::new();
    let mut seen: HashSet<String> = HashSet::new();
    let mut start = 0;
    while start < cfg.max_views {
        let end = (start + CHUNK_VIEWS).min(cfg.max_views);
        let needed: BTreeSet<String> = wanted
            .iter()
            .filter(|n| bank.len_of(n) < cfg.per_terrain)
            .cloned()
            .collect();
        let chunk: Vec<Result<Vec<(String, Patch)>>> = (start..end)
            .into_par_iter()
            .map(|i| cut(i, &needed))
            .collect();
        for cut in chunk {
            for (name, patch) in cut? {
                // The same crop of the same view (a fixed frame drawn twice) is kept once.
                if bank.len_of(&name) < cfg.per_terrain && seen.insert(patch.source.clone()) {
                    bank.insert(name, patch);
                }
            }
        }
        start = end;
        if wanted.iter().all(|n| bank.len_of(n) >= cfg.per_terrain) {
            break;
        }
    }
    Ok(bank)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::{painted_view, FrameSource};

    fn two_label_view() -> BevView {
        // 64 x 64: label 1 left of x = 40, label 2 right of it; invalid top-left 8 x 8 block.
        painted_view(64, 64, |x, y| {
            if x < 8 && y < 8 {
                None
            } else if x < 40 {
                Some(1)
            } else {
                Some(2)
            }
        })
    }

    #[test]
    fn rejection_rule_invalid_share_and_two_labels() {
        let v = two_label_view();
        // Clean patch of label 1.
        assert_eq!(check_patch(&v, 8, 8, 32, 0.05), PatchCheck::Label(1));
        // Straddles x = 40.
        assert_eq!(check_patch(&v, 20, 20, 32, 0.05), PatchCheck::Mixed);
        // Contains the whole 8x8 invalid block: 64 / 1024 = 6.25 % > 5 %.
        assert_eq!(check_patch(&v, 0, 0, 32, 0.05), PatchCheck::TooInvalid);
        // Overlaps it by 6 x 8 = 48 px = 4.7 %: allowed.
        assert_eq!(check_patch(&v, 2, 0, 32, 0.05), PatchCheck::Label(1));
        // Overlap of 7 x 8 = 56 px = 5.5 %: rejected.
        assert_eq!(check_patch(&v, 1, 0, 32, 0.05), PatchCheck::TooInvalid);
        // Leaves the image.
        assert_eq!(check_patch(&v, 40, 40, 32, 0.05), PatchCheck::TooInvalid);
    }

    #[test]
    fn cut_patches_are_clean_and_bounded_per_view() {
        let v = two_label_view();
        let names = LabelNames::new([(1, "grass".to_string()), (2, "bush".to_string())]);
        let cfg = BankConfig {
            per_view: 3,
            stride: 4,
            ..BankConfig::default()
        };
        let mut rng = derive_rng(0, 0, 0);
        let cut = cut_patches(&v, &names, &cfg, "t", &mut rng);
        let grass = cut.iter().filter(|(n, _)| n == "grass").count();
        let bush = cut.iter().filter(|(n, _)| n == "bush").count();
        assert_eq!((grass, bush), (3, 0), "bush is only 24 px wide");
        for (_, p) in &cut {
            assert_eq!(p.dimensions(), (32, 32));
        }
    }

    fn frames() -> FrameSource {
        let names = LabelNames::new([(1, "grass".to_string()), (2, "bush".to_string())]);
        let a = painted_view(96, 64, |x, _| Some(if x < 48 { 1 } else { 2 }));
        let b = painted_view(96, 64, |_, y| Some(if y < 32 { 2 } else { 1 }));
        FrameSource::new(vec![(a, names.clone(), "a".into()), (b, names, "b".into())]).unwrap()
    }

    #[test]
    fn build_is_bounded_deterministic_and_samples() {
        let src = frames();
        let cfg = BankConfig {
            per_terrain: 10,
            max_views: 64,
            ..BankConfig::default()
        };
        let b1 = PatchBank::build(&src, &cfg, 5).unwrap();
        let b2 = PatchBank::build(&src, &cfg, 5).unwrap();
        assert_eq!(b1.keys().collect::<Vec<_>>(), vec!["bush", "grass"]);
        assert_eq!(b1.len_of("grass"), 10);
        assert_eq!(b1.len_of("bush"), 10);
        for k in ["grass", "bush"] {
            assert_eq!(b1.patches(k), b2.patches(k));
        }
        let mut rng = derive_rng(1, 1, 1);
        assert!(b1.sample("grass", &mut rng).is_some());
        assert!(b1.sample("mulch", &mut rng).is_none());
    }

    #[test]
    fn a_fixed_frame_gives_each_crop_once() {
        let names = LabelNames::new([(1, "grass".to_string())]);
        let v = painted_view(40, 40, |_, _| Some(1));
        let src = FrameSource::new(vec![(v, names, "f.png".into())]).unwrap();
        let cfg = BankConfig {
            per_terrain: 500,
            max_views: 400,
            ..BankConfig::default()
        };
        let bank = PatchBank::build(&src, &cfg, 0).unwrap();
        // Top-left corners 0..=8 x 0..=8: at most 81 distinct crops, though ~130 of the 400
        // views hit one.
        let n = bank.len_of("grass");
        assert!((30..=81).contains(&n), "{n}");
        let sources: HashSet<&str> = bank
            .patches("grass")
            .iter()
            .map(|p| p.source.as_str())
            .collect();
        assert_eq!(sources.len(), n);
        assert!(bank.patches("grass")[0]
            .source
            .starts_with("grass: f.png pose"));
    }

    #[test]
    fn bank_round_trips_through_a_folder() {
        let src = frames();
        let cfg = BankConfig {
            per_terrain: 3,
            max_views: 16,
            ..BankConfig::default()
        };
        let mut bank = PatchBank::build(&src, &cfg, 2).unwrap();
        bank.insert(
            "novel/mud/m.png",
            Patch::new(image::RgbImage::new(32, 32), "tex"),
        );
        let dir = tempfile::tempdir().unwrap();
        bank.write(dir.path()).unwrap();
        let back = PatchBank::read(dir.path()).unwrap();
        assert_eq!(
            back.keys().collect::<Vec<_>>(),
            bank.keys().collect::<Vec<_>>()
        );
        for k in bank.keys() {
            assert_eq!(back.patches(k), bank.patches(k));
        }
        assert!(dir.path().join("002_novel_mud_m_png/0000.png").is_file());
    }

    #[test]
    fn texture_banks_show_the_texture() {
        let src = frames();
        let tex = Texture {
            file: "novel/mud/m.png".into(),
            image: image::RgbImage::from_pixel(8, 8, image::Rgb([9, 8, 7])),
            look: Default::default(),
        };
        let cfg = BankConfig {
            per_terrain: 5,
            max_views: 32,
            ..BankConfig::default()
        };
        let bank =
            PatchBank::build_textures(&src, &[("novel/mud/m.png".into(), &tex)], &cfg, 1).unwrap();
        assert_eq!(bank.len_of("novel/mud/m.png"), 5);
        for p in bank.patches("novel/mud/m.png") {
            assert!(p.image.pixels().all(|c| *c == image::Rgb([9, 8, 7])));
        }
    }
}
