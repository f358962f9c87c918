//! Import of user-labelled BEV frames (RUGD / RELLIS-style datasets): a folder of images, a
//! folder of same-named label PNGs and a legend YAML mapping label values or colours to class
//! names. The frames become a [`FrameSource`], so patch banks and the example stream are built
//! exactly as from rendered worlds.
//!
//! Legend format:
//!
//! ```yaml
//! classes:
//!   1: grass          # grey value 1 in an 8- or 16-bit grey label PNG
//!   2: concrete
//!   0: ~              # ~ (null) or "ignore": pixels become invalid (void, sky, robot...)
//! ```
//!
//! or with colours (an RGB label PNG, one colour per class):
//!
//! ```yaml
//! classes:
//!   "#00ff00": grass
//!   "128,64,0": mulch
//! ```
//!
//! `classes:` is the only key; any other key is an error naming the file. Grey values and
//! colours cannot be mixed in one legend. Problems are reported per file in
//! an [`ImportReport`]: a frame without label file, of a size different from its label file, or
//! that does not decode is skipped; label values the legend does not know are made invalid and
//! reported with their pixel counts; legend classes that no frame shows are reported too.
//!
//! # Limits
//!
//! Images and label files are decoded with the `image` crate's limits: at most
//! [`MAX_DECODE_SIDE`] pixels per side and [`MAX_DECODE_BYTES`] of decoded pixels, so a small
//! file that claims huge dimensions is skipped with a message naming it instead of being
//! allocated. Frames are resized to at most [`MAX_FRAME_SIDE`] pixels per side
//! ([`ImportOptions::size`]). Peak memory is therefore bounded by the number of decoding
//! threads times [`MAX_DECODE_BYTES`] plus the imported frames at their final size.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use image::{DynamicImage, RgbImage};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::bev::BevView;
use crate::error::{DataError, Result};
use crate::source::{FrameSource, LabelNames};

/// How a label PNG encodes classes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LabelMode {
    /// One grey value (8 or 16 bit) per class.
    Gray,
    /// One RGB colour per class.
    Rgb,
}

/// What a label value stands for.
#[derive(Debug, Clone, PartialEq, Eq)]
enum Target {
    Class(u16),
    Ignore,
}

/// The parsed legend: label value (grey) or colour (packed `0xRRGGBB`) -> class.
#[derive(Debug, Clone)]
pub struct ImportLegend {
    mode: LabelMode,
    map: BTreeMap<u32, Target>,
    classes: Vec<String>,
}

impl ImportLegend {
    /// Loads a legend YAML file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| pacer_core::CoreError::io(path, e))?;
        ImportLegend::parse(&text)
            .map_err(|problem| pacer_core::CoreError::format(path, problem).into())
    }

    /// Parses legend YAML text; the error says what is wrong.
    pub fn parse(text: &str) -> std::result::Result<Self, String> {
        /// The file: `classes:` only (a misspelt key is an error, not ignored).
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct LegendFile {
            classes: Option<serde_yaml::Value>,
        }
        const EXPECTED: &str =
            "expected a `classes:` mapping of label value or colour to class name";
        let doc: LegendFile =
            serde_yaml::from_str(text).map_err(|e| format!("{e} ({EXPECTED})"))?;
        let classes = doc
            .classes
            .as_ref()
            .and_then(|c| c.as_mapping())
            .ok_or(EXPECTED)?;
        let mut entries = Vec::new();
        let mut modes = BTreeSet::new();
        for (k, v) in classes {
            let (mode, key) = parse_key(k)?;
            modes.insert(mode as u8);
            let name = match v {
                serde_yaml::Value::Null => None,
                serde_yaml::Value::String(s) if s == "ignore" => None,
                serde_yaml::Value::String(s) if !s.trim().is_empty() => Some(s.trim().to_owned()),
                other => {
                    return Err(format!(
                        "label {}: class must be a name, `ignore` or ~, not {other:?}",
                        key_text(mode, key)
                    ))
                }
            };
            entries.push((mode, key, name));
        }
        if modes.len() > 1 {
            return Err("legend mixes grey values and RGB colours".into());
        }
        let mode = match entries.first() {
            Some((m, _, _)) => *m,
            None => return Err("`classes:` is empty".into()),
        };
        let names: BTreeSet<String> = entries.iter().filter_map(|(_, _, n)| n.clone()).collect();
        if names.is_empty() {
            return Err("every label is ignored: no class to import".into());
        }
        let classes: Vec<String> = names.into_iter().collect();
        let mut map = BTreeMap::new();
        for (_, key, name) in entries {
            let t = match name {
                Some(n) => Target::Class(classes.iter().position(|c| *c == n).unwrap_or(0) as u16),
                None => Target::Ignore,
            };
            if map.insert(key, t).is_some() {
                return Err(format!("label {} is listed twice", key_text(mode, key)));
            }
        }
        Ok(ImportLegend { mode, map, classes })
    }

    /// Grey or colour labels.
    pub fn mode(&self) -> LabelMode {
        self.mode
    }

    /// Class names, sorted; label id `k` of the imported frames is `classes()[k]`.
    pub fn classes(&self) -> &[String] {
        &self.classes
    }
}

fn parse_key(k: &serde_yaml::Value) -> std::result::Result<(LabelMode, u32), String> {
    let bad = || format!("label key {k:?} is neither a grey value (0..=65535) nor a colour");
    match k {
        serde_yaml::Value::Number(n) => n
            .as_u64()
            .filter(|&v| v <= u64::from(u16::MAX))
            .map(|v| (LabelMode::Gray, v as u32))
            .ok_or_else(bad),
        serde_yaml::Value::String(s) => {
            let s = s.trim();
            if let Some(hex) = s.strip_prefix('#') {
                if hex.len() == 6 {
                    if let Ok(v) = u32::from_str_radix(hex, 16) {
                        return Ok((LabelMode::Rgb, v));
                    }
                }
                return Err(bad());
            }
            let parts: Vec<&str> = s
                .split(|c: char| c == ',' || c.is_whitespace())
                .filter(|p| !p.is_empty())
                .collect();
            match parts.as_slice() {
                [v] => v
                    .parse::<u16>()
                    .map(|v| (LabelMode::Gray, u32::from(v)))
                    .map_err(|_| bad()),
                [r, g, b] => {
                    let c: std::result::Result<Vec<u8>, _> =
                        [r, g, b].iter().map(|p| p.parse::<u8>()).collect();
                    let c = c.map_err(|_| bad())?;
                    Ok((LabelMode::Rgb, pack_rgb([c[0], c[1], c[2]])))
                }
                _ => Err(bad()),
            }
        }
        _ => Err(bad()),
    }
}

fn pack_rgb(c: [u8; 3]) -> u32 {
    (u32::from(c[0]) << 16) | (u32::from(c[1]) << 8) | u32::from(c[2])
}

fn key_text(mode: LabelMode, key: u32) -> String {
    match mode {
        LabelMode::Gray => key.to_string(),
        LabelMode::Rgb => format!("#{key:06x}"),
    }
}

/// Largest side, in pixels, of an image or label file that import decodes; a larger file is
/// skipped (and reported) without decoding its pixels.
pub const MAX_DECODE_SIDE: u32 = 8192;

/// Most bytes the decoder of one image or label file may allocate (512 MiB: an 8192 x 8192
/// 16-bit RGBA image).
pub const MAX_DECODE_BYTES: u64 = 512 << 20;

/// Largest side, in pixels, of the frames an import produces ([`ImportOptions::size`]); the
/// model's own input is 256 x 128.
pub const MAX_FRAME_SIDE: u32 = 4096;

/// Import settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportOptions {
    /// Resize every frame to `(width, height)` (images bilinear, labels nearest) so they match
    /// the model's input; `None` keeps sizes, then all frames must share the first one's size.
    /// Each side must be in `1..=`[`MAX_FRAME_SIDE`].
    pub size: Option<(u32, u32)>,
}

impl ImportOptions {
    /// Checks the requested frame size against [`MAX_FRAME_SIDE`]; the error says what is
    /// allowed.
    pub fn validate(&self) -> Result<()> {
        if let Some((w, h)) = self.size {
            if w == 0 || h == 0 || w > MAX_FRAME_SIDE || h > MAX_FRAME_SIDE {
                return Err(DataError::Invalid(format!(
                    "import frame size {w} x {h}: each side must be 1..={MAX_FRAME_SIDE} px"
                )));
            }
        }
        Ok(())
    }
}

/// Decodes an image file within [`MAX_DECODE_SIDE`] and [`MAX_DECODE_BYTES`]; the error is a
/// sentence (the caller names the file).
pub fn decode_limited(path: &Path) -> std::result::Result<DynamicImage, String> {
    let open = || {
        image::ImageReader::open(path)
            .map_err(|e| e.to_string())?
            .with_guessed_format()
            .map_err(|e| e.to_string())
    };
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(MAX_DECODE_SIDE);
    limits.max_image_height = Some(MAX_DECODE_SIDE);
    limits.max_alloc = Some(MAX_DECODE_BYTES);
    let mut reader = open()?;
    reader.limits(limits);
    match reader.decode() {
        Ok(img) => Ok(img),
        Err(image::ImageError::Limits(e)) => {
            // Say what the file claims, read from its header alone.
            let claimed = open()
                .ok()
                .and_then(|r| r.into_dimensions().ok())
                .map(|(w, h)| format!("it claims {w} x {h} px; "))
                .unwrap_or_default();
            Err(format!(
                "too large to decode ({claimed}at most {MAX_DECODE_SIDE} x {MAX_DECODE_SIDE} px \
                 and {} MiB decoded): {e}",
                MAX_DECODE_BYTES >> 20
            ))
        }
        Err(e) => Err(pacer_core::error::image_error_words(&e)),
    }
}

impl Default for ImportOptions {
    fn default() -> Self {
        ImportOptions {
            size: Some((256, 128)),
        }
    }
}

/// What happened to one image file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileReport {
    /// The image file.
    pub image: PathBuf,
    /// Whether it was imported.
    pub imported: bool,
    /// Errors (the file was skipped) and warnings (it was imported with them), each a sentence.
    pub problems: Vec<String>,
    /// Pixels per class in the imported frame.
    pub class_pixels: BTreeMap<String, u64>,
}

/// Per-file outcome of an import.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ImportReport {
    /// One entry per image file, sorted by name.
    pub files: Vec<FileReport>,
    /// Legend classes that no imported frame shows.
    pub empty_classes: Vec<String>,
    /// Label files with no image of the same name.
    pub orphan_labels: Vec<PathBuf>,
}

impl ImportReport {
    /// Number of frames imported.
    pub fn imported(&self) -> usize {
        self.files.iter().filter(|f| f.imported).count()
    }

    /// One line per problem, each naming its file: what a person should read.
    pub fn messages(&self) -> Vec<String> {
        let mut out = Vec::new();
        for f in &self.files {
            let what = if f.imported { "warning" } else { "skipped" };
            for p in &f.problems {
                out.push(format!("{what}: {}: {p}", f.image.display()));
            }
        }
        for l in &self.orphan_labels {
            out.push(format!(
                "warning: {}: label file without an image",
                l.display()
            ));
        }
        for c in &self.empty_classes {
            out.push(format!(
                "warning: class `{c}` of the legend appears in no imported frame"
            ));
        }
        out
    }
}

const IMAGE_EXTENSIONS: [&str; 3] = ["png", "jpg", "jpeg"];

fn files_with_ext(dir: &Path, exts: &[&str]) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| pacer_core::CoreError::io(dir, e))?;
    let mut v = Vec::new();
    for e in rd {
        let p = e.map_err(|e| pacer_core::CoreError::io(dir, e))?.path();
        let ok = p
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| exts.iter().any(|x| e.eq_ignore_ascii_case(x)));
        if ok && p.is_file() {
            v.push(p);
        }
    }
    v.sort();
    Ok(v)
}

/// Imports every image of `images` that has a label PNG of the same stem in `labels`.
///
/// Fails only if a folder cannot be read or no frame at all could be imported; everything else
/// is in the report.
pub fn import_frames(
    images: &Path,
    labels: &Path,
    legend: &ImportLegend,
    opts: &ImportOptions,
) -> Result<(FrameSource, ImportReport)> {
    opts.validate()?;
    let image_files = files_with_ext(images, &IMAGE_EXTENSIONS)?;
    if image_files.is_empty() {
        return Err(DataError::Invalid(format!(
            "{}: no images in this folder (PNG or JPEG files, named like their label PNGs in {})",
            images.display(),
            labels.display()
        )));
    }
    let label_files = files_with_ext(labels, &["png"])?;
    let stem = |p: &Path| p.file_stem().map(|s| s.to_string_lossy().into_owned());
    let label_by_stem: BTreeMap<String, PathBuf> = label_files
        .iter()
        .filter_map(|p| stem(p).map(|s| (s, p.clone())))
        .collect();
    let image_stems: BTreeSet<String> = image_files.iter().filter_map(|p| stem(p)).collect();
    let orphan_labels = label_by_stem
        .iter()
        .filter(|(s, _)| !image_stems.contains(*s))
        .map(|(_, p)| p.clone())
        .collect();
    let results: Vec<(FileReport, Option<BevView>)> = image_files
        .par_iter()
        .map(|img| {
            let label = stem(img).and_then(|s| label_by_stem.get(&s).cloned());
            import_one(img, label.as_deref(), legend, opts)
        })
        .collect();
    let mut files = Vec::new();
    let mut frames = Vec::new();
    let names = LabelNames::new(
        legend
            .classes
            .iter()
            .enumerate()
            .map(|(i, c)| (i as u16, c.clone())),
    );
    let mut frame_size: Option<(u32, u32)> = None;
    for (mut report, view) in results {
        if let Some(view) = view {
            let dims = view.rgb.dimensions();
            match frame_size {
                Some(s) if s != dims => {
                    report.imported = false;
                    report.class_pixels.clear();
                    report.problems.push(format!(
                        "{} x {} differs from the first frame's {} x {} (pass a size to resize all)",
                        dims.0, dims.1, s.0, s.1
                    ));
                }
                _ => {
                    frame_size = Some(dims);
                    frames.push((view, names.clone(), report.image.display().to_string()));
                }
            }
        }
        files.push(report);
    }
    let shown: BTreeSet<&String> = files.iter().flat_map(|f| f.class_pixels.keys()).collect();
    let empty_classes = legend
        .classes
        .iter()
        .filter(|c| !shown.contains(c))
        .cloned()
        .collect();
    let report = ImportReport {
        files,
        empty_classes,
        orphan_labels,
    };
    if frames.is_empty() {
        let mut msg = format!("no frame imported from {}", images.display());
        for m in report.messages().iter().take(5) {
            msg.push_str("; ");
            msg.push_str(m);
        }
        return Err(DataError::Invalid(msg));
    }
    Ok((FrameSource::new(frames)?, report))
}

/// Most a frame is enlarged, per side, without a warning.
const MAX_QUIET_UPSCALE: u32 = 2;

/// The warning for a frame of `from` pixels resized to `to`, if it is enlarged by more than
/// [`MAX_QUIET_UPSCALE`] on a side: its patches then hold blurred blocks, not the terrain's
/// texture, and teach nothing.
fn upscale_problem(from: (u32, u32), to: (u32, u32)) -> Option<String> {
    let too_far = |a: u32, b: u32| u64::from(b) > u64::from(MAX_QUIET_UPSCALE) * u64::from(a);
    (too_far(from.0, to.0) || too_far(from.1, to.1)).then(|| {
        format!(
            "upscaled from {} x {} to {} x {} (width x height), more than {MAX_QUIET_UPSCALE}x a \
             side: its patches hold no more detail than the {} x {} original (pass --size native \
             or a smaller --size)",
            from.0, from.1, to.0, to.1, from.0, from.1
        )
    })
}

fn import_one(
    img_path: &Path,
    label_path: Option<&Path>,
    legend: &ImportLegend,
    opts: &ImportOptions,
) -> (FileReport, Option<BevView>) {
    let mut report = FileReport {
        image: img_path.to_path_buf(),
        imported: false,
        problems: Vec::new(),
        class_pixels: BTreeMap::new(),
    };
    let Some(label_path) = label_path else {
        report
            .problems
            .push("no label PNG of the same name in the labels folder".into());
        return (report, None);
    };
    let rgb = match decode_limited(img_path) {
        Ok(i) => i.to_rgb8(),
        Err(e) => {
            report
                .problems
                .push(format!("cannot decode the image: {e}"));
            return (report, None);
        }
    };
    let label_img = match decode_limited(label_path) {
        Ok(i) => i,
        Err(e) => {
            report.problems.push(format!(
                "cannot decode label file {}: {e}",
                label_path.display()
            ));
            return (report, None);
        }
    };
    if rgb.dimensions() != (label_img.width(), label_img.height()) {
        report.problems.push(format!(
            "image is {} x {} but label file {} is {} x {}",
            rgb.width(),
            rgb.height(),
            label_path.display(),
            label_img.width(),
            label_img.height()
        ));
        return (report, None);
    }
    let values = match label_values(&label_img, legend.mode) {
        Ok(v) => v,
        Err(p) => {
            report
                .problems
                .push(format!("label file {}: {p}", label_path.display()));
            return (report, None);
        }
    };
    let mut unknown: BTreeMap<u32, u64> = BTreeMap::new();
    let mut labels = Vec::with_capacity(values.len());
    let mut valid = Vec::with_capacity(values.len());
    for v in values {
        match legend.map.get(&v) {
            Some(Target::Class(c)) => {
                labels.push(*c);
                valid.push(true);
            }
            Some(Target::Ignore) => {
                labels.push(0);
                valid.push(false);
            }
            None => {
                *unknown.entry(v).or_default() += 1;
                labels.push(0);
                valid.push(false);
            }
        }
    }
    if !unknown.is_empty() {
        let total: u64 = unknown.values().sum();
        let list: Vec<String> = unknown
            .iter()
            .take(8)
            .map(|(v, n)| format!("{} ({n} px)", key_text(legend.mode, *v)))
            .collect();
        let more = if unknown.len() > 8 { ", ..." } else { "" };
        report.problems.push(format!(
            "label values not in the legend, {total} px made invalid: {}{more}",
            list.join(", ")
        ));
    }
    let mut view = BevView { rgb, valid, labels };
    if let Some((w, h)) = opts.size {
        let (sw, sh) = view.rgb.dimensions();
        if let Some(p) = upscale_problem((sw, sh), (w, h)) {
            report.problems.push(p);
        }
        if (sw, sh) != (w, h) {
            view = resize_view(&view, w, h);
        }
    }
    for (&l, &ok) in view.labels.iter().zip(&view.valid) {
        if ok {
            *report
                .class_pixels
                .entry(legend.classes[l as usize].clone())
                .or_default() += 1;
        }
    }
    if report.class_pixels.is_empty() {
        report
            .problems
            .push("no pixel of a legend class: nothing to import".into());
        return (report, None);
    }
    report.imported = true;
    (report, Some(view))
}

/// Label value per pixel: grey value, or packed RGB colour.
fn label_values(img: &DynamicImage, mode: LabelMode) -> std::result::Result<Vec<u32>, String> {
    match mode {
        LabelMode::Gray => match img {
            DynamicImage::ImageLuma8(g) => Ok(g.as_raw().iter().map(|&v| u32::from(v)).collect()),
            DynamicImage::ImageLuma16(g) => Ok(g.as_raw().iter().map(|&v| u32::from(v)).collect()),
            DynamicImage::ImageLumaA8(_) | DynamicImage::ImageLumaA16(_) => Ok(img
                .to_luma16()
                .as_raw()
                .iter()
                .map(|&v| u32::from(v))
                .collect()),
            _ => Err(
                "is a colour PNG but the legend maps grey values (write colours as \"#rrggbb\")"
                    .into(),
            ),
        },
        LabelMode::Rgb => Ok(img.to_rgb8().pixels().map(|p| pack_rgb(p.0)).collect()),
    }
}

/// Resizes a frame: the image with a triangle filter, labels and validity nearest-neighbour
/// (so no label value is invented at a boundary).
pub fn resize_view(view: &BevView, w: u32, h: u32) -> BevView {
    let rgb: RgbImage =
        image::imageops::resize(&view.rgb, w, h, image::imageops::FilterType::Triangle);
    let (sw, sh) = view.rgb.dimensions();
    let mut labels = Vec::with_capacity((w * h) as usize);
    let mut valid = Vec::with_capacity((w * h) as usize);
    for y in 0..h {
        let sy = ((u64::from(y) * 2 + 1) * u64::from(sh) / (2 * u64::from(h))) as u32;
        for x in 0..w {
            let sx = ((u64::from(x) * 2 + 1) * u64::from(sw) / (2 * u64::from(w))) as u32;
            let i = (sy.min(sh - 1) * sw + sx.min(sw - 1)) as usize;
            labels.push(view.labels[i]);
            valid.push(view.valid[i]);
        }
    }
    BevView { rgb, valid, labels }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::ViewSource;
    use image::{GrayImage, Luma, Rgb};

    fn write_frame(dir: &Path, name: &str, w: u32, h: u32, label_at: impl Fn(u32, u32) -> u8) {
        let mut rgb = RgbImage::new(w, h);
        let mut lab = GrayImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let l = label_at(x, y);
                rgb.put_pixel(
                    x,
                    y,
                    Rgb([l.wrapping_mul(60), 100, ((x + y) % 7) as u8 * 10]),
                );
                lab.put_pixel(x, y, Luma([l]));
            }
        }
        rgb.save(dir.join("images").join(format!("{name}.png")))
            .unwrap();
        lab.save(dir.join("labels").join(format!("{name}.png")))
            .unwrap();
    }

    fn setup() -> tempfile::TempDir {
        let d = tempfile::tempdir().unwrap();
        std::fs::create_dir(d.path().join("images")).unwrap();
        std::fs::create_dir(d.path().join("labels")).unwrap();
        d
    }

    const LEGEND: &str = "classes:\n  1: grass\n  2: concrete\n  3: bush\n  0: ~\n";

    #[test]
    fn legend_parses_grey_and_colour_and_rejects_mixtures() {
        let l = ImportLegend::parse(LEGEND).unwrap();
        assert_eq!(l.mode(), LabelMode::Gray);
        assert_eq!(l.classes(), &["bush", "concrete", "grass"]);
        assert_eq!(l.map.get(&1), Some(&Target::Class(2)));
        assert_eq!(l.map.get(&0), Some(&Target::Ignore));
        let c =
            ImportLegend::parse("classes:\n  '#00ff00': grass\n  '10, 20, 30': bush\n").unwrap();
        assert_eq!(c.mode(), LabelMode::Rgb);
        assert_eq!(c.map.get(&0x00ff00), Some(&Target::Class(1)));
        assert_eq!(c.map.get(&0x0a141e), Some(&Target::Class(0)));
        let err = ImportLegend::parse("classes:\n  1: grass\n  '#00ff00': bush\n").unwrap_err();
        assert!(err.contains("mixes"), "{err}");
        assert!(ImportLegend::parse("classes:\n  '#zz': grass\n").is_err());
        assert!(ImportLegend::parse("classes:\n  0: ~\n").is_err());
        assert!(ImportLegend::parse("nothing: 1\n").is_err());
    }

    /// Issue #13: the legend ignored unknown keys (a misspelt `classes:` read as no legend).
    #[test]
    fn legend_rejects_unknown_keys_naming_the_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("labels.yaml");
        std::fs::write(&p, "classes:\n  1: grass\nignore_value: 0\n").unwrap();
        let err = ImportLegend::load(&p).unwrap_err().to_string();
        assert!(
            err.contains("labels.yaml") && err.contains("unknown field `ignore_value`"),
            "{err}"
        );
        let err = ImportLegend::parse("clases:\n  1: grass\n").unwrap_err();
        assert!(err.contains("unknown field `clases`"), "{err}");
    }

    fn crc32(bytes: &[u8]) -> u32 {
        let mut c = 0xffff_ffffu32;
        for &b in bytes {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 == 1 {
                    (c >> 1) ^ 0xedb8_8320
                } else {
                    c >> 1
                };
            }
        }
        !c
    }

    /// A valid 1 x 1 PNG whose header then claims `w x h` (with a correct CRC).
    fn png_claiming(w: u32, h: u32) -> Vec<u8> {
        let mut bytes = Vec::new();
        RgbImage::new(1, 1)
            .write_to(
                &mut std::io::Cursor::new(&mut bytes),
                image::ImageFormat::Png,
            )
            .unwrap();
        // Signature (8), IHDR length (4), "IHDR" (4), width, height, ..., CRC over type+data.
        bytes[16..20].copy_from_slice(&w.to_be_bytes());
        bytes[20..24].copy_from_slice(&h.to_be_bytes());
        let crc = crc32(&bytes[12..29]);
        bytes[29..33].copy_from_slice(&crc.to_be_bytes());
        bytes
    }

    /// Issue #13: a small PNG claiming huge dimensions was allocated in full (an abort).
    #[test]
    fn png_claiming_huge_dimensions_is_skipped_without_decoding() {
        let d = setup();
        std::fs::write(
            d.path().join("images/big.png"),
            png_claiming(100_000, 100_000),
        )
        .unwrap();
        std::fs::write(
            d.path().join("labels/big.png"),
            png_claiming(100_000, 100_000),
        )
        .unwrap();
        let err = decode_limited(&d.path().join("images/big.png")).unwrap_err();
        assert!(err.contains("100000 x 100000"), "{err}");
        let legend = ImportLegend::parse(LEGEND).unwrap();
        let err = import_frames(
            &d.path().join("images"),
            &d.path().join("labels"),
            &legend,
            &ImportOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("big.png") && err.contains("too large to decode"),
            "{err}"
        );
    }

    /// Issue #13: `--size 100000x100000` aborted on allocation.
    #[test]
    fn import_frame_size_is_capped() {
        let d = setup();
        write_frame(d.path(), "a", 16, 8, |_, _| 1);
        let legend = ImportLegend::parse(LEGEND).unwrap();
        for size in [(100_000, 100_000), (MAX_FRAME_SIDE + 1, 8), (0, 8)] {
            let err = import_frames(
                &d.path().join("images"),
                &d.path().join("labels"),
                &legend,
                &ImportOptions { size: Some(size) },
            )
            .unwrap_err()
            .to_string();
            assert!(err.contains("1..=4096"), "{size:?}: {err}");
        }
        assert!(ImportOptions {
            size: Some((MAX_FRAME_SIDE, 1))
        }
        .validate()
        .is_ok());
    }

    #[test]
    fn imports_tiny_set_and_reports_per_file() {
        let d = setup();
        // a: grass left, concrete right, void top rows.
        write_frame(d.path(), "a", 64, 32, |x, y| {
            if y < 2 {
                0
            } else if x < 32 {
                1
            } else {
                2
            }
        });
        // b: has an unknown value 9 in one column.
        write_frame(d.path(), "b", 64, 32, |x, _| if x == 5 { 9 } else { 1 });
        // c: label file of another size.
        write_frame(d.path(), "c", 64, 32, |_, _| 1);
        GrayImage::new(10, 10)
            .save(d.path().join("labels/c.png"))
            .unwrap();
        // d: no label file; e.png in labels: no image.
        RgbImage::new(64, 32)
            .save(d.path().join("images/d.png"))
            .unwrap();
        GrayImage::new(64, 32)
            .save(d.path().join("labels/e.png"))
            .unwrap();
        let legend = ImportLegend::parse(LEGEND).unwrap();
        let (src, report) = import_frames(
            &d.path().join("images"),
            &d.path().join("labels"),
            &legend,
            &ImportOptions { size: None },
        )
        .unwrap();
        assert_eq!(src.num_scenes(), 2);
        assert_eq!(report.imported(), 2);
        let by = |n: &str| report.files.iter().find(|f| f.image.ends_with(n)).unwrap();
        assert_eq!(by("a.png").class_pixels["grass"], 32 * 30);
        assert_eq!(by("a.png").class_pixels["concrete"], 32 * 30);
        assert!(by("a.png").problems.is_empty());
        assert!(by("b.png").imported);
        assert!(
            by("b.png").problems[0].contains("9 (32 px)"),
            "{:?}",
            by("b.png").problems
        );
        assert!(!by("c.png").imported);
        assert!(
            by("c.png").problems[0].contains("10 x 10"),
            "{:?}",
            by("c.png").problems
        );
        assert!(!by("d.png").imported);
        assert!(report.orphan_labels[0].ends_with("e.png"));
        assert_eq!(report.empty_classes, vec!["bush".to_string()]);
        let msgs = report.messages();
        assert!(msgs
            .iter()
            .any(|m| m.starts_with("skipped: ") && m.contains("c.png")));
        assert!(msgs.iter().any(|m| m.contains("class `bush`")));
        // Frame a: labels are legend ids, void rows invalid.
        let (view, names, _) = &src.frames()[0];
        assert!(!view.valid[0] && view.valid[2 * 64]);
        assert_eq!(names.get(view.labels[2 * 64]), Some("grass"));
        assert_eq!(names.get(view.labels[2 * 64 + 40]), Some("concrete"));
        // Frame b's unknown column is invalid.
        let (vb, _, _) = &src.frames()[1];
        assert!(!vb.valid[5] && vb.valid[6]);
    }

    #[test]
    fn jpeg_frames_and_colour_labels_import() {
        let d = setup();
        let mut rgb = RgbImage::new(32, 16);
        let mut lab = RgbImage::new(32, 16);
        for (x, _, p) in lab.enumerate_pixels_mut() {
            *p = if x < 16 {
                Rgb([0, 255, 0])
            } else {
                Rgb([128, 64, 0])
            };
        }
        for p in rgb.pixels_mut() {
            *p = Rgb([90, 120, 60]);
        }
        rgb.save(d.path().join("images/f.jpg")).unwrap();
        lab.save(d.path().join("labels/f.png")).unwrap();
        let legend =
            ImportLegend::parse("classes:\n  '#00ff00': grass\n  '128,64,0': mulch\n").unwrap();
        let (src, report) = import_frames(
            &d.path().join("images"),
            &d.path().join("labels"),
            &legend,
            &ImportOptions { size: None },
        )
        .unwrap();
        assert_eq!(report.imported(), 1);
        assert_eq!(report.files[0].class_pixels["grass"], 16 * 16);
        assert_eq!(report.files[0].class_pixels["mulch"], 16 * 16);
        let (v, names, _) = &src.frames()[0];
        assert_eq!(names.get(v.labels[0]), Some("grass"));
        assert_eq!(names.get(v.labels[31]), Some("mulch"));
        // A grey label PNG under a colour legend is read as grey colours: all unknown here.
        GrayImage::new(32, 16)
            .save(d.path().join("labels/f.png"))
            .unwrap();
        let err = import_frames(
            &d.path().join("images"),
            &d.path().join("labels"),
            &legend,
            &ImportOptions { size: None },
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("#000000 (512 px)"), "{err}");
    }

    #[test]
    fn resize_keeps_labels_exact_and_nothing_imported_is_an_error() {
        let d = setup();
        write_frame(d.path(), "a", 64, 32, |x, _| if x < 32 { 1 } else { 2 });
        let legend = ImportLegend::parse(LEGEND).unwrap();
        let (src, _) = import_frames(
            &d.path().join("images"),
            &d.path().join("labels"),
            &legend,
            &ImportOptions {
                size: Some((128, 48)),
            },
        )
        .unwrap();
        let (v, _, _) = &src.frames()[0];
        assert_eq!(v.rgb.dimensions(), (128, 48));
        assert_eq!(v.labels[63], 2); // grass (legend id 2), left half
        assert_eq!(v.labels[64], 1); // concrete
        let bad = ImportLegend::parse("classes:\n  7: grass\n").unwrap();
        let err = import_frames(
            &d.path().join("images"),
            &d.path().join("labels"),
            &bad,
            &ImportOptions::default(),
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("a.png") && err.contains("not in the legend"),
            "{err}"
        );
    }
}
