//! The STERLING-style baseline (Karnan et al., "STERLING: Self-Supervised Terrain
//! Representation Learning from Unconstrained Robot Experience", CoRL 2023).
//!
//! - [`SterlingEncoder`]: a small residual CNN on 64 x 64 BEV patches whose output is a 64-d
//!   L2-normalised representation. It is trained without labels ([`crate::train`]) with
//!   VICReg ([`crate::vicreg`]: invariance 25, variance 25, covariance 1) between two views
//!   of the same ground patch seen from two robot poses, through a projector used only in
//!   training. STERLING also pairs each visual patch with the robot's proprioceptive and
//!   inertial readings while driving over it (a second VICReg term across the two
//!   modalities); our simulator has no robot dynamics, so **that term is absent** and the
//!   representation is purely visual.
//! - [`Sterling::fit_preference`]: the per-preference step. Labelled patches are encoded, the
//!   representations are clustered by k-means with k chosen by silhouette score, each cluster
//!   is named by the majority terrain of its members and ranked by the user's ordering
//!   (STERLING asks the user to rank the clusters), and a utility head 64 -> 32 -> 1
//!   ([`crate::utility`]) is regressed on the frozen encoder to each member's cluster cost.
//!   This has to be redone for every new preference: the method's limitation.
//! - [`SterlingUtility::costmap`]: sliding 64 x 64 windows over the BEV (see
//!   [`crate::windows`]), each window's cost is the head's output, interpolated bilinearly
//!   between window centres.
//!
//! Costs are `(l - 1) / (L - 1)` of the cluster's terrain tier in the ordering (0 = most
//! preferred); clusters whose majority terrain the ordering does not name are left out of the
//! regression.

use std::collections::BTreeMap;
use std::path::Path;

use burn::nn::{Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::activation::relu;
use image::RgbImage;
use pacer_core::Costmap;
use pacer_data::source::ViewSource;
use pacer_data::Ordering;
use rand::seq::SliceRandom;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{BaselineError, Result};
use crate::kmeans::choose_k;
use crate::net::{PatchTrunk, TrunkConfig};
use crate::patches::{fit_square, push_planar};
use crate::store::{load_weights, read_json, save_module, CONFIG_FILE};
use crate::utility::{UtilityFit, UtilityHead};
use crate::windows::WindowGrid;

/// `kind` of a STERLING encoder's `config.json`.
pub const STERLING_KIND: &str = "sterling";

/// Windows per forward pass at inference.
const INFER_CHUNK: usize = 128;

/// Architecture and inference settings of a STERLING encoder (its `config.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SterlingConfig {
    /// Always [`STERLING_KIND`].
    pub kind: String,
    /// Side of the square patches (STERLING: 64).
    pub patch_size: usize,
    /// The CNN.
    pub trunk: TrunkConfig,
    /// Dimension of the L2-normalised representation (STERLING: 64 here; the utility head
    /// is 64 -> 32 -> 1).
    pub embed_dim: usize,
    /// Width of the training-only projector (VICReg's expander).
    pub projector_dim: usize,
    /// Distance between sliding-window centres in costmaps (pixels).
    pub stride: u32,
    /// Windows seeing less than this share of valid pixels are not scored.
    pub min_seen: f32,
}

impl Default for SterlingConfig {
    /// 64 px patches, stem 8 (stride 2), residual blocks 16 / 32 / 64 (about 6 MFLOP per
    /// patch), 64-d output, a 256-d projector, windows every 16 px.
    fn default() -> Self {
        SterlingConfig {
            kind: STERLING_KIND.into(),
            patch_size: 64,
            trunk: TrunkConfig {
                stem_width: 8,
                stem_stride: 2,
                widths: vec![16, 32, 64],
            },
            embed_dim: 64,
            projector_dim: 256,
            stride: 16,
            min_seen: 0.25,
        }
    }
}

impl SterlingConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<()> {
        if self.kind != STERLING_KIND {
            return Err(BaselineError::Config(format!(
                "kind `{}` is not `{STERLING_KIND}`",
                self.kind
            )));
        }
        if self.embed_dim == 0 || self.projector_dim == 0 || self.stride == 0 {
            return Err(BaselineError::Config(
                "embed_dim, projector_dim and stride must be positive".into(),
            ));
        }
        if !(0.0..=1.0).contains(&self.min_seen) {
            return Err(BaselineError::Config(format!("min_seen {}", self.min_seen)));
        }
        self.trunk.validate(self.patch_size)
    }

    /// Builds the encoder with fresh weights on `dev`.
    pub fn init(&self, dev: &Device) -> Result<SterlingEncoder> {
        self.validate()?;
        Ok(SterlingEncoder {
            trunk: self.trunk.init(dev),
            out: LinearConfig::new(self.trunk.out_dim(), self.embed_dim).init(dev),
        })
    }

    /// Builds the training-only projector with fresh weights on `dev`.
    pub fn init_projector(&self, dev: &Device) -> Result<Projector> {
        self.validate()?;
        Ok(Projector {
            fc1: LinearConfig::new(self.embed_dim, self.projector_dim).init(dev),
            fc2: LinearConfig::new(self.projector_dim, self.projector_dim).init(dev),
        })
    }
}

/// Trunk + linear layer + L2 normalisation.
#[derive(Module, Debug)]
pub struct SterlingEncoder {
    trunk: PatchTrunk,
    out: Linear,
}

impl SterlingEncoder {
    /// # Shapes
    /// - `x`: `[B, 3, s, s]`, RGB in `[0, 1]`
    /// - output: `[B, embed_dim]`, each row of unit L2 norm
    pub fn forward(&self, x: Tensor<4>) -> Tensor<2> {
        let h = self.out.forward(self.trunk.forward(x));
        let norm = h.clone().square().sum_dim(1).add_scalar(1e-12).sqrt();
        h / norm
    }
}

/// VICReg's expander, `Linear -> ReLU -> Linear`, used only while training the encoder.
#[derive(Module, Debug)]
pub struct Projector {
    fc1: Linear,
    fc2: Linear,
}

impl Projector {
    /// # Shapes
    /// - `z`: `[B, embed_dim]`
    /// - output: `[B, projector_dim]`
    pub fn forward(&self, z: Tensor<2>) -> Tensor<2> {
        self.fc2.forward(relu(self.fc1.forward(z)))
    }
}

/// A trained STERLING encoder ready to fit preferences.
#[derive(Debug, Clone)]
pub struct Sterling {
    encoder: SterlingEncoder,
    config: SterlingConfig,
    device: Device,
}

/// How [`Sterling::fit_preference`] clusters and fits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PreferenceFit {
    /// Smallest k tried.
    pub k_min: usize,
    /// Largest k tried (clamped to the number of patches minus one).
    pub k_max: usize,
    /// k-means restarts per k.
    pub restarts: usize,
    /// The utility head's fit.
    pub utility: UtilityFit,
}

impl Default for PreferenceFit {
    /// k in 2..=10, 8 restarts.
    fn default() -> Self {
        PreferenceFit {
            k_min: 2,
            k_max: 10,
            restarts: 8,
            utility: UtilityFit::default(),
        }
    }
}

/// One cluster of a fitted preference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClusterInfo {
    /// Member patches.
    pub size: usize,
    /// Majority terrain of the members (ties: the name first in sort order).
    pub terrain: String,
    /// Share of members with that terrain.
    pub purity: f32,
    /// Cost of that terrain in the ordering; `None` if the ordering leaves it out.
    pub cost: Option<f32>,
}

/// What [`Sterling::fit_preference`] found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitReport {
    /// The chosen k.
    pub k: usize,
    /// `(k, silhouette)` for every k tried.
    pub silhouettes: Vec<(usize, f64)>,
    /// The clusters.
    pub clusters: Vec<ClusterInfo>,
    /// Share of patches whose cluster's majority terrain is their own (cluster purity).
    pub purity: f32,
    /// Training MSE of the utility head.
    pub utility_mse: f64,
}

impl Sterling {
    /// Wraps an encoder (use a non-autodiff device).
    pub fn new(encoder: SterlingEncoder, config: SterlingConfig, device: Device) -> Result<Self> {
        config.validate()?;
        Ok(Sterling {
            encoder,
            config,
            device,
        })
    }

    /// Loads `dir/config.json` and `dir/model.safetensors` onto `device`.
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        let config: SterlingConfig = read_json(&dir.join(CONFIG_FILE))?;
        let mut encoder = config.init(device)?;
        load_weights(dir, &mut encoder)?;
        Sterling::new(encoder, config, device.clone())
    }

    /// Writes `dir/config.json` and `dir/model.safetensors` (the encoder only).
    pub fn save(&self, dir: &Path) -> Result<()> {
        save_module(dir, &self.encoder, &self.config)
    }

    /// The config.
    pub fn config(&self) -> &SterlingConfig {
        &self.config
    }

    /// Sets the sliding-window stride of costmaps (pixels).
    pub fn with_stride(mut self, stride: u32) -> Result<Self> {
        self.config.stride = stride;
        self.config.validate()?;
        Ok(self)
    }

    fn embed_planar(&self, pixels: &[f32], n: usize) -> Result<Vec<Vec<f32>>> {
        let s = self.config.patch_size;
        let d = self.config.embed_dim;
        let per = 3 * s * s;
        let mut out = Vec::with_capacity(n);
        for start in (0..n).step_by(INFER_CHUNK) {
            let m = INFER_CHUNK.min(n - start);
            let chunk = pixels[start * per..(start + m) * per].to_vec();
            let x = Tensor::<4>::from_data(TensorData::new(chunk, [m, 3, s, s]), &self.device);
            let v: Vec<f32> = self
                .encoder
                .forward(x)
                .into_data()
                .try_to_vec::<f32>()
                .map_err(|e| BaselineError::Input(format!("reading embeddings back: {e:?}")))?;
            out.extend(v.chunks(d).map(<[f32]>::to_vec));
        }
        Ok(out)
    }

    /// The representation of each patch (unit vectors of `embed_dim`); patches of another
    /// size are centre-cropped or mirror-tiled to the trained side (never resampled, so the
    /// ground scale stays 5 cm per pixel).
    pub fn embed(&self, patches: &[RgbImage]) -> Result<Vec<Vec<f32>>> {
        let s = self.config.patch_size as u32;
        let mut pixels = Vec::with_capacity(patches.len() * 3 * (s * s) as usize);
        for p in patches {
            push_planar(&fit_square(p, s), &mut pixels);
        }
        self.embed_planar(&pixels, patches.len())
    }

    /// Fits a preference with the default [`PreferenceFit`]; see
    /// [`Self::fit_preference_with`].
    pub fn fit_preference(
        &self,
        patches: &[(RgbImage, String)],
        ordering: &Ordering,
        seed: u64,
    ) -> Result<SterlingUtility> {
        self.fit_preference_with(patches, ordering, seed, &PreferenceFit::default())
    }

    /// Encodes labelled patches, clusters them, ranks clusters by `ordering` through their
    /// majority terrain and regresses a utility head to the cluster costs (module docs).
    /// Deterministic for a seed.
    pub fn fit_preference_with(
        &self,
        patches: &[(RgbImage, String)],
        ordering: &Ordering,
        seed: u64,
        fit: &PreferenceFit,
    ) -> Result<SterlingUtility> {
        let images: Vec<RgbImage> = patches.iter().map(|(p, _)| p.clone()).collect();
        let labels: Vec<&str> = patches.iter().map(|(_, l)| l.as_str()).collect();
        let z = self.embed(&images)?;
        let (head, report) = fit_utility(&z, &labels, ordering, seed, fit)?;
        Ok(SterlingUtility {
            sterling: self.clone(),
            head,
            report,
        })
    }
}

/// Smallest share of a labelled patch's valid pixels that carry its label.
pub const LABEL_SHARE: f32 = 0.85;
/// Views [`labelled_patches`] renders at most.
const LABEL_MAX_VIEWS: u64 = 600;

/// Labelled patches for [`Sterling::fit_preference`]: up to `per_terrain` `size x size`
/// patches of each terrain of `source`, cut from its BEV views (so they carry the BEV's warp
/// and blur), each with at most 5 % invalid pixels and at least [`LABEL_SHARE`] of its valid
/// pixels on its terrain. The share is below 1 because 64 x 64 patches (3.2 m) of one
/// terrain alone are rare for hedges, flower beds and narrow paths; the label is what the
/// patch mostly shows, as a person labelling it would say. At most 2 patches of a terrain per
/// view, from at most 600 views; deterministic for `seed`.
pub fn labelled_patches(
    source: &dyn ViewSource,
    size: u32,
    per_terrain: usize,
    seed: u64,
) -> Result<Vec<(RgbImage, String)>> {
    let mut out: BTreeMap<String, Vec<RgbImage>> = BTreeMap::new();
    let wanted = source.terrain_names();
    if per_terrain == 0 || size == 0 {
        return Ok(Vec::new());
    }
    let (w, h) = source.view_size();
    for v in 0..LABEL_MAX_VIEWS {
        if wanted
            .iter()
            .all(|n| out.get(n).is_some_and(|p| p.len() >= per_terrain))
        {
            break;
        }
        let mut rng = pacer_data::source::derive_rng(seed, 0x5e71_0002, v);
        let key = source.sample_key(&mut rng)?;
        let names = source.scene_labels(key.scene);
        let (labels, valid) = source.view_labels(&key)?;
        let mut found: Vec<(String, u32, u32)> = Vec::new();
        let mut per_view: BTreeMap<String, usize> = BTreeMap::new();
        let (ox, oy) = (rng.random_range(0..16u32), rng.random_range(0..16u32));
        let mut cands: Vec<(u32, u32)> = (0..)
            .map(|j| oy + 16 * j)
            .take_while(|&y| y + size <= h)
            .flat_map(|y| {
                (0..)
                    .map(|i| ox + 16 * i)
                    .take_while(|&x| x + size <= w)
                    .map(move |x| (x, y))
            })
            .collect();
        cands.shuffle(&mut rng);
        for (x0, y0) in cands {
            let mut counts: BTreeMap<u16, u32> = BTreeMap::new();
            let mut invalid = 0u32;
            for y in y0..y0 + size {
                for x in x0..x0 + size {
                    let i = (y * w + x) as usize;
                    if valid[i] {
                        *counts.entry(labels[i]).or_default() += 1;
                    } else {
                        invalid += 1;
                    }
                }
            }
            if invalid as f32 > 0.05 * (size * size) as f32 {
                continue;
            }
            let seen = size * size - invalid;
            let Some((&label, &n)) = counts
                .iter()
                .max_by_key(|&(l, n)| (*n, std::cmp::Reverse(*l)))
            else {
                continue;
            };
            if (n as f32) < LABEL_SHARE * seen as f32 {
                continue;
            }
            let Some((_, name)) = names.iter().find(|(l, _)| *l == label) else {
                continue;
            };
            let have = out.get(name).map_or(0, Vec::len) + per_view.get(name).copied().unwrap_or(0);
            if have >= per_terrain || per_view.get(name).copied().unwrap_or(0) >= 2 {
                continue;
            }
            *per_view.entry(name.clone()).or_default() += 1;
            found.push((name.clone(), x0, y0));
        }
        if found.is_empty() {
            continue;
        }
        let view = source.render(&key)?;
        for (name, x0, y0) in found {
            let crop = image::imageops::crop_imm(&view.rgb, x0, y0, size, size).to_image();
            out.entry(name).or_default().push(crop);
        }
    }
    Ok(out
        .into_iter()
        .flat_map(|(name, v)| v.into_iter().map(move |p| (p, name.clone())))
        .collect())
}

/// The per-preference step on given representations: k-means with k by silhouette, clusters
/// named by majority terrain and costed by `ordering`, utility head regressed to the cluster
/// costs. Exposed so it can be checked on hand-made representations.
pub fn fit_utility(
    z: &[Vec<f32>],
    labels: &[&str],
    ordering: &Ordering,
    seed: u64,
    fit: &PreferenceFit,
) -> Result<(UtilityHead, FitReport)> {
    if z.is_empty() || z.len() != labels.len() {
        return Err(BaselineError::Input(format!(
            "{} representations for {} labels",
            z.len(),
            labels.len()
        )));
    }
    let (km, silhouettes) = choose_k(z, fit.k_min, fit.k_max, fit.restarts, seed)?;
    let k = km.centroids.len();
    let mut clusters = Vec::with_capacity(k);
    let mut agree = 0usize;
    for c in 0..k {
        let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
        for (l, &a) in labels.iter().zip(&km.assignment) {
            if a == c {
                *counts.entry(l).or_default() += 1;
            }
        }
        let size: usize = counts.values().sum();
        let (terrain, n) = counts
            .iter()
            .max_by_key(|&(name, n)| (*n, std::cmp::Reverse(*name)))
            .map_or(("", 0), |(name, n)| (*name, *n));
        agree += n;
        clusters.push(ClusterInfo {
            size,
            terrain: terrain.to_owned(),
            purity: if size == 0 {
                0.0
            } else {
                n as f32 / size as f32
            },
            cost: ordering.cost(terrain),
        });
    }
    let (inputs, targets): (Vec<Vec<f32>>, Vec<f32>) = z
        .iter()
        .zip(&km.assignment)
        .filter_map(|(v, &a)| clusters[a].cost.map(|c| (v.clone(), c)))
        .unzip();
    if inputs.is_empty() {
        return Err(BaselineError::Unsupported(format!(
            "no cluster's majority terrain is in the ordering (clusters: {})",
            clusters
                .iter()
                .map(|c| c.terrain.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let mut rng = pacer_data::source::derive_rng(seed, 0x5e71_0001, 0);
    let (head, utility_mse) = UtilityHead::fit(&inputs, &targets, &fit.utility, &mut rng)?;
    Ok((
        head,
        FitReport {
            k,
            silhouettes,
            clusters,
            purity: agree as f32 / z.len() as f32,
            utility_mse,
        },
    ))
}

/// A STERLING encoder with a utility head fitted to one preference.
#[derive(Debug, Clone)]
pub struct SterlingUtility {
    sterling: Sterling,
    head: UtilityHead,
    report: FitReport,
}

impl SterlingUtility {
    /// What the fit found (k, clusters, purity).
    pub fn report(&self) -> &FitReport {
        &self.report
    }

    /// The utility head.
    pub fn head(&self) -> &UtilityHead {
        &self.head
    }

    /// The costmap of a BEV: sliding 64 x 64 windows, the head's cost per window,
    /// interpolated between window centres. `valid` is the BEV's row-major validity mask;
    /// masked pixels come back masked. Costs are in `[0, 1]`.
    pub fn costmap(&self, bev: &RgbImage, valid: &[bool]) -> Result<Costmap> {
        let cfg = &self.sterling.config;
        let (w, h) = bev.dimensions();
        let grid = WindowGrid::new((w, h), cfg.patch_size as u32, cfg.stride)?;
        let batch = grid.extract(bev, valid, cfg.min_seen)?;
        let z = self
            .sterling
            .embed_planar(&batch.pixels, batch.kept.len())?;
        let scores: Vec<f32> = z.iter().map(|v| self.head.cost(v)).collect();
        let cost = grid
            .upsample(&batch.kept, &scores)
            .unwrap_or_else(|| vec![0.0; (w * h) as usize]);
        Ok(Costmap::new(h as usize, w as usize, cost, valid.to_vec())?)
    }
}
