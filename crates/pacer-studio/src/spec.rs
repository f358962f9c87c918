//! What the page sends: patches cut from session images and the pairs made of them
//! ([`ContextSpec`]); how a spec becomes a [`PreferenceContext`], and the context's
//! `context.yaml` + patch PNGs bundle (export and import).

use std::collections::HashMap;
use std::io::{Read, Write};

use image::RgbImage;
use pacer_core::context::{PairEntry, PatchEntry, MAX_PAIRS};
use pacer_core::{
    crop_patch, find_cycle, patch_identity, ContextFile, InputLimits, Patch, PreferenceContext,
    PreferencePair,
};
use serde::{Deserialize, Serialize};

use crate::error::{ApiError, ApiResult};

/// One patch: a crop box on a session image.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PatchSpec {
    /// The page's name for the patch; pairs refer to it.
    pub id: String,
    /// Session image it is cut from.
    pub image: u32,
    /// `[x, y, w, h]` in that image's pixels; a box that is not patch-sized is resized, as in
    /// a context YAML.
    pub crop: [u32; 4],
    /// Optional terrain name: patches of one name are one terrain for the cycle check.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub terrain: Option<String>,
}

/// A context as the page holds it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContextSpec {
    /// The patches cut so far (also those in no pair).
    pub patches: Vec<PatchSpec>,
    /// `[preferred, other]` patch ids, in order.
    pub pairs: Vec<[String; 2]>,
}

impl ContextSpec {
    /// The spec's patches by id; an id used twice is refused.
    fn by_id(&self) -> ApiResult<HashMap<&str, &PatchSpec>> {
        let mut m = HashMap::new();
        for p in &self.patches {
            if m.insert(p.id.as_str(), p).is_some() {
                return Err(ApiError::BadRequest(format!(
                    "patch id `{}` is used twice",
                    p.id
                )));
            }
        }
        Ok(m)
    }

    /// The checks that need no pixels: pair count, known ids, cycles. Errors are what the
    /// page shows, in its words: pairs counted from 1, patches by their labels
    /// ("pair 1: p1 (grass) > p2").
    pub fn check(&self) -> ApiResult<()> {
        if self.pairs.is_empty() {
            return Err(ApiError::Unprocessable(
                "no pairs yet: a context needs at least one (preferred, other) pair".into(),
            ));
        }
        if self.pairs.len() > MAX_PAIRS {
            return Err(ApiError::Unprocessable(format!(
                "{} pairs, but contexts hold 1..={MAX_PAIRS} pairs (the range the networks are trained on)",
                self.pairs.len()
            )));
        }
        let by_id = self.by_id()?;
        let mut sides = Vec::with_capacity(self.pairs.len());
        for (k, [a, b]) in self.pairs.iter().enumerate() {
            let get = |id: &String| -> ApiResult<&PatchSpec> {
                by_id.get(id.as_str()).copied().ok_or_else(|| {
                    ApiError::BadRequest(format!(
                        "pair {} names patch `{id}`, which is not in `patches`",
                        k + 1
                    ))
                })
            };
            sides.push((get(a)?, get(b)?));
        }
        // find_cycle names pairs by 0-based index and nodes by whatever strings it is given;
        // handing it bare node numbers makes its message unambiguous to read back, so the
        // page's wording can be rebuilt from the pairs it lists.
        let mut nodes: Vec<String> = Vec::new();
        let mut node = |p: &PatchSpec| {
            let id = identity(p);
            let i = nodes.iter().position(|n| *n == id).unwrap_or_else(|| {
                nodes.push(id);
                nodes.len() - 1
            });
            format!("n{i}")
        };
        let numbered: Vec<(String, String)> =
            sides.iter().map(|&(a, b)| (node(a), node(b))).collect();
        let Some(problem) = find_cycle(&numbered) else {
            return Ok(());
        };
        let listed = cycle_pairs(&problem);
        if listed.is_empty() || listed.iter().any(|&k| k >= sides.len()) {
            return Err(ApiError::Unprocessable(problem));
        }
        let desc: Vec<String> = listed
            .iter()
            .map(|&k| {
                let (a, b) = sides[k];
                format!("pair {}: {} > {}", k + 1, page_name(a), page_name(b))
            })
            .collect();
        Err(ApiError::Unprocessable(format!(
            "contradictory pairs form a cycle: {}",
            desc.join("; ")
        )))
    }

    /// A canonical text of the parts that decide the context's tensor (pairs resolved to
    /// images and boxes), the key of the session's encoded-context cache.
    pub fn key(&self, patch_size: u32) -> ApiResult<String> {
        let by_id = self.by_id()?;
        let mut key = format!("{patch_size}");
        for [a, b] in &self.pairs {
            for id in [a, b] {
                let p = by_id
                    .get(id.as_str())
                    .ok_or_else(|| ApiError::BadRequest(format!("no patch `{id}`")))?;
                let [x, y, w, h] = p.crop;
                key.push_str(&format!("|{}:{x},{y},{w},{h}", p.image));
            }
        }
        Ok(key)
    }

    /// The context: each pair's patches cut from `images` (by session image id) at
    /// `patch_size`. Call [`Self::check`] first.
    pub fn context(
        &self,
        patch_size: u32,
        image: &dyn Fn(u32) -> ApiResult<std::sync::Arc<RgbImage>>,
    ) -> ApiResult<PreferenceContext> {
        let by_id = self.by_id()?;
        let mut pairs = Vec::with_capacity(self.pairs.len());
        for (k, [a, b]) in self.pairs.iter().enumerate() {
            let cut = |id: &String, side: &str| -> ApiResult<Patch> {
                let p = by_id.get(id.as_str()).ok_or_else(|| {
                    ApiError::BadRequest(format!("pair {}: no patch `{id}`", k + 1))
                })?;
                let img = image(p.image)?;
                crop_patch(
                    &img,
                    Some(p.crop),
                    patch_size,
                    &format!("image {}", p.image),
                )
                .map_err(|e| {
                    ApiError::Unprocessable(format!("pair {} {side} (patch `{id}`): {e}", k + 1))
                })
            };
            pairs.push(PreferencePair {
                preferred: cut(a, "preferred")?,
                other: cut(b, "other")?,
            });
        }
        PreferenceContext::new(pairs).map_err(|e| ApiError::Unprocessable(e.to_string()))
    }
}

/// A patch as the page labels it: its id, and its terrain name when it has one.
fn page_name(p: &PatchSpec) -> String {
    match &p.terrain {
        Some(t) if !t.trim().is_empty() => format!("{} ({})", p.id, t.trim()),
        _ => p.id.clone(),
    }
}

/// The 0-based pair indices `find_cycle`'s message lists ("pair 3 (n0 > n1), ...").
fn cycle_pairs(problem: &str) -> Vec<usize> {
    problem
        .match_indices("pair ")
        .filter_map(|(at, m)| {
            let rest = &problem[at + m.len()..];
            let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
            rest[digits..]
                .starts_with(" (")
                .then(|| rest[..digits].parse().ok())
                .flatten()
        })
        .collect()
}

/// The terrain a patch stands for in the cycle check: the CLI's rule for context files
/// ([`patch_identity`]), on the session image and box.
fn identity(p: &PatchSpec) -> String {
    patch_identity(
        p.terrain.as_deref(),
        &format!("image {}", p.image),
        Some(p.crop),
    )
}

/// Largest entry read from an imported bundle (a 256 px RGBA PNG is well under 1 MiB).
const MAX_ENTRY_BYTES: u64 = 4 << 20;
/// Most entries in an imported bundle: a YAML and 16 patches, and room for a few frames.
const MAX_ENTRIES: usize = 64;

/// The context as the `pacer costmap --context` bundle: `context.yaml` with `file:` entries
/// and one PNG per patch under `patches/`, as a zip.
pub fn export_bundle(ctx: &PreferenceContext, spec: &ContextSpec) -> ApiResult<Vec<u8>> {
    let (size, _) = ctx.patch_size();
    let by_id = spec.by_id()?;
    let mut yaml = format!(
        "# Exported by pacer studio; use with `pacer costmap --context context.yaml`.\npatch_size: {size}\npairs:\n"
    );
    let mut files: Vec<(String, Vec<u8>)> = Vec::new();
    for (k, (pair, [a, b])) in ctx.pairs().iter().zip(&spec.pairs).enumerate() {
        let mut line = |side: &str, patch: &Patch, id: &String| -> ApiResult<String> {
            let name = format!("patches/pair{k}_{side}.png");
            let png = pacer_core::png_bytes(&patch.image)
                .map_err(|e| ApiError::Internal(e.to_string()))?;
            files.push((name.clone(), png));
            let terrain = by_id
                .get(id.as_str())
                .and_then(|p| p.terrain.as_deref())
                .map(|t| format!(", terrain: {}", serde_json::Value::from(t.trim())))
                .unwrap_or_default();
            Ok(format!("{{ file: {name}{terrain} }}"))
        };
        let pref = line("preferred", &pair.preferred, a)?;
        let other = line("other", &pair.other, b)?;
        yaml.push_str(&format!("  - preferred: {pref}\n    other:     {other}\n"));
    }
    let mut entries: Vec<(&str, &[u8])> = vec![("context.yaml", yaml.as_bytes())];
    entries.extend(files.iter().map(|(n, b)| (n.as_str(), b.as_slice())));
    zip_files(&entries)
}

/// A zip of `(name, bytes)` files, stored uncompressed.
pub fn zip_files(files: &[(&str, &[u8])]) -> ApiResult<Vec<u8>> {
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        // A fixed time keeps the bundle of one context byte-identical between exports.
        .last_modified_time(zip::DateTime::default());
    let zerr = |e: zip::result::ZipError| ApiError::Internal(format!("zip: {e}"));
    for (name, bytes) in files {
        zip.start_file(*name, opts).map_err(zerr)?;
        zip.write_all(bytes)
            .map_err(|e| ApiError::Internal(e.to_string()))?;
    }
    Ok(zip.finish().map_err(zerr)?.into_inner())
}

/// The bytes of one zip entry, at most `max` of them: `take` bounds what a lying size field
/// could make us inflate.
pub fn read_entry(f: &mut impl Read, name: &str, max: u64) -> Result<Vec<u8>, String> {
    let mut buf = Vec::new();
    f.take(max + 1)
        .read_to_end(&mut buf)
        .map_err(|e| format!("{name}: {e}"))?;
    if buf.len() as u64 > max {
        return Err(format!("{name} inflates past {max} bytes"));
    }
    Ok(buf)
}

/// An imported context: its pairs' patches as images, in pair order (preferred, other), and
/// their terrain names.
#[derive(Debug)]
pub struct Imported {
    /// `(patch image, terrain name)` per side of each pair.
    pub pairs: Vec<[(RgbImage, Option<String>); 2]>,
}

/// Reads a bundle made by [`export_bundle`] (or by hand: a zip with `context.yaml` whose
/// entries are `file:` or `image:` + `crop:` paths inside the zip). Nothing outside the zip
/// is ever opened: a path that is not one of its entries is an error.
pub fn import_bundle(bytes: &[u8], limits: &InputLimits) -> ApiResult<Imported> {
    let bad = |m: String| ApiError::Unprocessable(format!("context bundle: {m}"));
    let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes))
        .map_err(|e| bad(format!("not a zip file ({e}); export one from the studio")))?;
    if zip.len() > MAX_ENTRIES {
        return Err(bad(format!("{} entries; at most {MAX_ENTRIES}", zip.len())));
    }
    let mut entries: HashMap<String, Vec<u8>> = HashMap::new();
    for i in 0..zip.len() {
        let mut f = zip.by_index(i).map_err(|e| bad(e.to_string()))?;
        if f.is_dir() {
            continue;
        }
        let name = f.name().trim_start_matches("./").to_string();
        if f.size() > MAX_ENTRY_BYTES {
            return Err(bad(format!(
                "{name} is {} bytes; at most {MAX_ENTRY_BYTES}",
                f.size()
            )));
        }
        let buf = read_entry(&mut f, &name, MAX_ENTRY_BYTES).map_err(bad)?;
        entries.insert(name, buf);
    }
    let yaml = entries
        .get("context.yaml")
        .ok_or_else(|| bad("no context.yaml at the top of the zip".into()))?;
    let text = std::str::from_utf8(yaml).map_err(|_| bad("context.yaml is not UTF-8".into()))?;
    let file: ContextFile =
        serde_yaml::from_str(text).map_err(|e| bad(format!("context.yaml: bad YAML: {e}")))?;
    file.check(std::path::Path::new(""))
        .map_err(|e| bad(format!("context.yaml: {e}")))?;
    let mut pairs = Vec::with_capacity(file.pairs.len());
    for (k, PairEntry { preferred, other }) in file.pairs.iter().enumerate() {
        let load = |side: &str, e: &PatchEntry| -> ApiResult<(RgbImage, Option<String>)> {
            let at = |m: String| bad(format!("context.yaml pair {k} {side}: {m}"));
            let (path, crop) = match (&e.file, &e.image, e.crop) {
                (Some(f), None, None) => (f, None),
                (None, Some(i), c) => (i, c),
                _ => {
                    return Err(at(
                        "give either `file`, or `image` with an optional `crop`".into()
                    ))
                }
            };
            let name = path.to_string_lossy().trim_start_matches("./").to_string();
            let data = entries
                .get(&name)
                .ok_or_else(|| at(format!("{name} is not in the zip")))?;
            let img = limits
                .decode_bytes(data, "patch image")
                .map_err(|m| at(format!("{name}: {m}")))?;
            if !img.color().has_color() {
                return Err(at(format!("{name} is grayscale; patches are colour")));
            }
            let patch = crop_patch(&img.to_rgb8(), crop, file.patch_size, &name).map_err(at)?;
            Ok((patch.image, e.terrain.clone()))
        };
        pairs.push([load("preferred", preferred)?, load("other", other)?]);
    }
    Ok(Imported { pairs })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn patch(id: &str, image: u32, x: u32, terrain: Option<&str>) -> PatchSpec {
        PatchSpec {
            id: id.into(),
            image,
            crop: [x, 0, 32, 32],
            terrain: terrain.map(String::from),
        }
    }

    #[test]
    fn cycles_name_their_pairs_and_unknown_ids_are_refused() {
        let mut spec = ContextSpec {
            patches: vec![
                patch("a", 1, 0, None),
                patch("b", 1, 32, None),
                patch("c", 1, 64, None),
            ],
            pairs: vec![["a".into(), "b".into()], ["b".into(), "c".into()]],
        };
        spec.check().unwrap();
        spec.pairs.push(["c".into(), "a".into()]);
        let e = spec.check().unwrap_err();
        assert!(matches!(e, ApiError::Unprocessable(_)), "{e:?}");
        let m = e.to_string();
        assert_eq!(
            m,
            "contradictory pairs form a cycle: pair 1: a > b; pair 2: b > c; pair 3: c > a"
        );
        spec.pairs = vec![["a".into(), "zz".into()]];
        assert!(spec.check().unwrap_err().to_string().contains("`zz`"));
        // Two boxes named one terrain are one node: a > b and b' > a' with a, a' alike is a cycle.
        let spec = ContextSpec {
            patches: vec![
                patch("a", 1, 0, Some("grass")),
                patch("b", 1, 32, Some("mud")),
                patch("a2", 2, 0, Some("grass")),
                patch("b2", 2, 32, Some("mud")),
            ],
            pairs: vec![["a".into(), "b".into()], ["b2".into(), "a2".into()]],
        };
        assert_eq!(
            spec.check().unwrap_err().to_string(),
            "contradictory pairs form a cycle: pair 1: a (grass) > b (mud); pair 2: b2 (mud) > a2 (grass)"
        );
        // Names that look like find_cycle's own words do not confuse the read-back.
        let spec = ContextSpec {
            patches: vec![
                patch("pair 7 (x", 1, 0, Some("pair 9 (y")),
                patch("q", 1, 32, None),
            ],
            pairs: vec![
                ["pair 7 (x".into(), "q".into()],
                ["q".into(), "pair 7 (x".into()],
            ],
        };
        assert_eq!(
            spec.check().unwrap_err().to_string(),
            "contradictory pairs form a cycle: pair 1: pair 7 (x (pair 9 (y) > q; pair 2: q > pair 7 (x (pair 9 (y)"
        );
    }

    /// The CLI's rule: `a > a`, and `a > b, b > a2` where `a2` is `a`'s image and box under
    /// another id, are cycles (the exported bundle would hold one terrain twice).
    #[test]
    fn a_self_pair_and_a_copy_of_a_patch_are_cycles() {
        let spec = ContextSpec {
            patches: vec![patch("a", 1, 0, None)],
            pairs: vec![["a".into(), "a".into()]],
        };
        let e = spec.check().unwrap_err().to_string();
        assert!(e.contains("cycle") && e.contains("pair 1: a > a"), "{e}");
        let spec = ContextSpec {
            patches: vec![
                patch("a", 1, 0, None),
                patch("b", 1, 32, None),
                patch("a2", 1, 0, None),
            ],
            pairs: vec![["a".into(), "b".into()], ["b".into(), "a2".into()]],
        };
        let e = spec.check().unwrap_err().to_string();
        assert_eq!(
            e,
            "contradictory pairs form a cycle: pair 1: a > b; pair 2: b > a2"
        );
        // The same box of another image is another patch.
        let spec = ContextSpec {
            patches: vec![
                patch("a", 1, 0, None),
                patch("b", 1, 32, None),
                patch("a2", 2, 0, None),
            ],
            pairs: vec![["a".into(), "b".into()], ["b".into(), "a2".into()]],
        };
        spec.check().unwrap();
    }

    #[test]
    fn a_bundle_round_trips_and_paths_stay_inside_the_zip() {
        let img = std::sync::Arc::new(RgbImage::from_fn(96, 32, |x, _| {
            image::Rgb([x as u8, 0, 200])
        }));
        let spec = ContextSpec {
            patches: vec![patch("a", 7, 0, Some("concrete")), patch("b", 7, 64, None)],
            pairs: vec![["a".into(), "b".into()]],
        };
        let ctx = spec.context(32, &|_| Ok(img.clone())).unwrap();
        let zip = export_bundle(&ctx, &spec).unwrap();
        assert_eq!(
            zip,
            export_bundle(&ctx, &spec).unwrap(),
            "exports are deterministic"
        );
        let back = import_bundle(&zip, &InputLimits::default()).unwrap();
        assert_eq!(back.pairs.len(), 1);
        assert_eq!(back.pairs[0][0].0, ctx.pairs()[0].preferred.image);
        assert_eq!(back.pairs[0][1].0, ctx.pairs()[0].other.image);
        assert_eq!(back.pairs[0][0].1.as_deref(), Some("concrete"));
        // A YAML naming a file outside the zip is refused without touching the disk.
        let evil = zip_files(&[(
            "context.yaml",
            b"pairs:\n  - preferred: {file: /etc/passwd}\n    other: {file: ../x.png}\n",
        )])
        .unwrap();
        let e = import_bundle(&evil, &InputLimits::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("not in the zip"), "{e}");
        let e = import_bundle(b"PK-not-really", &InputLimits::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a zip"), "{e}");
    }
}
