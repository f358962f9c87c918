//! `ExampleSet`: a fixed set of examples on disk (PNG + JSON), read back bit-exact.

use super::stream::examples_range;
use super::*;

/// A fixed set of examples (validation or test) that is written to and read from a folder.
///
/// Layout: `index.json` (configuration and per-example metadata, written last, so a folder
/// without it is an interrupted write) and per example `NNNNNN_bev.png` (RGB),
/// `NNNNNN_context.png` (the n pairs side by side, preferred patch on top, `w*n x 2h`) and
/// `NNNNNN_labels.png` (16-bit grey: 0 = invalid, `k + 1` = `terrains[k]`). The target is
/// rebuilt from the labels and the stored per-terrain costs, so it reads back bit-exact.
#[derive(Debug, Clone, PartialEq)]
pub struct ExampleSet {
    /// The examples, by index.
    pub examples: Vec<Example>,
}

#[derive(Debug, Serialize, Deserialize)]
struct SetIndex {
    format: String,
    version: u32,
    examples: Vec<ExampleMeta>,
}

#[derive(Debug, Serialize, Deserialize)]
struct ExampleMeta {
    index: u64,
    dataset: DatasetKind,
    terrains: Vec<String>,
    terrain_costs: Vec<f32>,
    ordering: Ordering,
    pairs: Vec<(String, String)>,
    patch_sources: Vec<(String, String)>,
    inverted: bool,
    replaced: Vec<Replacement>,
    scene: usize,
    pose: Pose,
    bev: String,
    context: String,
    labels: String,
}

const SET_FORMAT: &str = "pacer-example-set";

impl ExampleSet {
    /// Examples `0..count` of the stream with `seed` over `engine`, from `mix`. Use a seed that
    /// no training stream uses.
    pub fn generate(
        engine: &ExampleEngine,
        mix: &[DatasetKind],
        count: usize,
        seed: u64,
    ) -> Result<Self> {
        Ok(ExampleSet {
            examples: examples_range(engine, seed, 0, count, mix)?,
        })
    }

    /// Writes the set into `dir` (created if needed), every file atomically.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let metas: Vec<ExampleMeta> = self
            .examples
            .par_iter()
            .enumerate()
            .map(|(i, ex)| write_example(dir, i, ex))
            .collect::<Result<_>>()?;
        let index = SetIndex {
            format: SET_FORMAT.into(),
            version: 1,
            examples: metas,
        };
        let json = serde_json::to_vec_pretty(&index)
            .map_err(|e| DataError::Invalid(format!("cannot encode index.json: {e}")))?;
        pacer_core::atomic_write(&dir.join("index.json"), &json)?;
        Ok(())
    }

    /// Reads a set written by [`Self::write`].
    pub fn read(dir: &Path) -> Result<Self> {
        let index_path = dir.join("index.json");
        let text =
            std::fs::read(&index_path).map_err(|e| pacer_core::CoreError::io(&index_path, e))?;
        let index: SetIndex = serde_json::from_slice(&text).map_err(|e| {
            pacer_core::CoreError::format(&index_path, format!("not an example set index: {e}"))
        })?;
        if index.format != SET_FORMAT || index.version != 1 {
            return Err(pacer_core::CoreError::format(
                &index_path,
                format!(
                    "format {} v{} is not {SET_FORMAT} v1",
                    index.format, index.version
                ),
            )
            .into());
        }
        let examples = index
            .examples
            .into_par_iter()
            .map(|m| read_example(dir, m))
            .collect::<Result<_>>()?;
        Ok(ExampleSet { examples })
    }
}

fn write_example(dir: &Path, i: usize, ex: &Example) -> Result<ExampleMeta> {
    let (w, h) = ex.dimensions();
    let names = [
        format!("{i:06}_bev.png"),
        format!("{i:06}_context.png"),
        format!("{i:06}_labels.png"),
    ];
    let p = |k: usize| dir.join(&names[k]);
    pacer_core::write_png(&ex.bev, &p(0))?;
    pacer_core::write_png(&context_strip(&ex.context), &p(1))?;
    let labels = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
        w,
        h,
        ex.labels
            .iter()
            .map(|&l| if l == NO_LABEL { 0 } else { l + 1 })
            .collect(),
    )
    .ok_or_else(|| DataError::Invalid(format!("example {}: label buffer size", ex.index)))?;
    pacer_core::write_png(&labels, &p(2))?;
    let [bev, context, labels] = names;
    Ok(ExampleMeta {
        index: ex.index,
        dataset: ex.dataset,
        terrains: ex.terrains.clone(),
        terrain_costs: ex.terrain_costs.clone(),
        ordering: ex.ordering.clone(),
        pairs: ex.pairs.clone(),
        patch_sources: ex
            .context
            .pairs()
            .iter()
            .map(|p| (p.preferred.source.clone(), p.other.source.clone()))
            .collect(),
        inverted: ex.inverted,
        replaced: ex.replaced.clone(),
        scene: ex.scene,
        pose: ex.pose,
        bev,
        context,
        labels,
    })
}

/// The context as one image: pair k in columns `k*w..(k+1)*w`, preferred patch on top.
pub fn context_strip(ctx: &PreferenceContext) -> RgbImage {
    let (w, h) = ctx.patch_size();
    let mut img = RgbImage::new(w * ctx.len() as u32, 2 * h);
    for (k, pair) in ctx.pairs().iter().enumerate() {
        let x = k as u32 * w;
        image::imageops::replace(&mut img, &pair.preferred.image, x as i64, 0);
        image::imageops::replace(&mut img, &pair.other.image, x as i64, h as i64);
    }
    img
}

fn open_png(dir: &Path, name: &str) -> Result<image::DynamicImage> {
    let path = dir.join(name);
    Ok(image::open(&path).map_err(|source| pacer_core::CoreError::Image { path, source })?)
}

fn read_example(dir: &Path, m: ExampleMeta) -> Result<Example> {
    let bad = |file: &str, problem: String| -> DataError {
        pacer_core::CoreError::format(dir.join(file), problem).into()
    };
    let bev = open_png(dir, &m.bev)?.to_rgb8();
    let labels_img = open_png(dir, &m.labels)?.to_luma16();
    if labels_img.dimensions() != bev.dimensions() {
        return Err(bad(&m.labels, "size differs from the BEV image".into()));
    }
    let n_pairs = m.pairs.len();
    if n_pairs == 0 || m.patch_sources.len() != n_pairs || m.terrain_costs.len() != m.terrains.len()
    {
        return Err(bad(
            "index.json",
            format!("example {}: inconsistent entry", m.index),
        ));
    }
    let strip = open_png(dir, &m.context)?.to_rgb8();
    let (sw, sh) = strip.dimensions();
    if sw % n_pairs as u32 != 0 || sh % 2 != 0 {
        return Err(bad(
            &m.context,
            format!("{sw}x{sh} is not {n_pairs} stacked pairs"),
        ));
    }
    let (pw, ph) = (sw / n_pairs as u32, sh / 2);
    let pairs = m
        .patch_sources
        .iter()
        .enumerate()
        .map(|(k, (sa, sb))| {
            let x = k as u32 * pw;
            PreferencePair {
                preferred: pacer_core::Patch::new(
                    image::imageops::crop_imm(&strip, x, 0, pw, ph).to_image(),
                    sa.clone(),
                ),
                other: pacer_core::Patch::new(
                    image::imageops::crop_imm(&strip, x, ph, pw, ph).to_image(),
                    sb.clone(),
                ),
            }
        })
        .collect();
    let mut labels = Vec::with_capacity(labels_img.len());
    let mut valid = Vec::with_capacity(labels_img.len());
    let mut target = Vec::with_capacity(labels_img.len());
    for &v in labels_img.as_raw() {
        if v == 0 {
            labels.push(NO_LABEL);
            valid.push(false);
            target.push(0.0);
        } else {
            let k = v - 1;
            let cost = *m.terrain_costs.get(k as usize).ok_or_else(|| {
                bad(
                    &m.labels,
                    format!("label {v} but only {} terrains", m.terrains.len()),
                )
            })?;
            labels.push(k);
            valid.push(true);
            target.push(cost);
        }
    }
    Ok(Example {
        bev,
        valid,
        target,
        context: PreferenceContext::new(pairs)?,
        dataset: m.dataset,
        index: m.index,
        terrains: m.terrains,
        terrain_costs: m.terrain_costs,
        labels,
        ordering: m.ordering,
        pairs: m.pairs,
        inverted: m.inverted,
        replaced: m.replaced,
        scene: m.scene,
        pose: m.pose,
    })
}
