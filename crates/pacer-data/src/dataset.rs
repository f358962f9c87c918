//! Training examples `(context, BEV, target)` exactly as section V-A of the paper builds them,
//! for the three datasets D_real, D_shuffled and D_synthetic, and a seeded parallel stream of
//! them.
//!
//! For one view with labels and an ordering:
//! - **target**: each valid pixel gets the cost of its terrain under the ordering *restricted to
//!   the terrains in the view* ([`TargetRule::InView`], the default), so the view's cheapest
//!   terrain costs 0 and its costliest 1; invalid pixels are 0. This equals the full ordering's
//!   `H` min-max stretched over the valid area whenever the view's terrains fill consecutive
//!   tiers; [`TargetRule::FullStretched`] (the full ordering's `H`, then stretched) is there
//!   for comparison.
//! - **consistent target** ([`TargetRule::Context`]): each valid pixel gets its terrain's `H`
//!   under the example's *whole* ordering, neither restricted to the view nor stretched. The
//!   per-view rule makes grass cheap in a view of grass and bush and costly in a view of grass
//!   and concrete, so the costmaps of successive views of one deployment disagree and cannot be
//!   fused; under this rule a terrain has one cost per (ordering, context). A terrain that the
//!   context does not name still has its place in the ordering: the network must infer it from
//!   what the context does say and from the prior it learnt (the realistic ordering dominates
//!   the data). Its answer for such a terrain is a learnt prior, not a reading of the context;
//!   `docs/MODEL.md` says how far to trust it.
//! - **context**: n ordered pairs drawn without replacement from the ordering's pairs, first
//!   among pairs of two terrains in the view, then pairs with one terrain in the view, then any
//!   other pair of ordered terrains that have a bank (the *fill* rule): the paper's context
//!   always has n pairs, and a view rarely shows more than two or three terrains. A share of
//!   examples ([`ExampleConfig::uniform_context_share`], default 0) instead draws the n pairs
//!   uniformly from all eligible pairs, as a deployed context is drawn. Only if the
//!   whole ordering implies fewer than n usable pairs are pairs drawn again (with new patches),
//!   so the context keeps its fixed size. The chosen pairs are presented in random order; each
//!   patch is drawn uniformly from its bank.
//! - **views with one terrain** are skipped by default ([`ExampleConfig::min_terrains`] = 2) and
//!   another view is drawn: their target would be constant 0 and every context pair a fill pair,
//!   which teaches nothing about the ordering. With `min_terrains = 1` they are kept. A terrain
//!   counts only if it covers [`ExampleConfig::min_terrain_share`] (2 %) of the valid area, so a
//!   view of grass with a sliver of concrete at its edge is skipped too. A view whose terrains
//!   all tie under the drawn ordering (rare: 3 terrains all in the tied tier) is kept, with a
//!   constant target 0: it is a correct equivalence (NC1) example.
//!
//! Datasets:
//! - D_real: the fixed realistic ordering ([`Ordering::realistic`] by default).
//! - D_shuffled: with probability [`ExampleConfig::inverted_probability`] (default 0.5) the
//!   inverted realistic ordering (target `1 - C`, every pair swapped), otherwise a uniformly
//!   random strict ordering of its terrains ([`Ordering::permuted`], the paper's "randomly
//!   permuted total ordering"; no ties, since a context cannot state a tie between two
//!   terrains). The inverted half makes sure the model sees the realistic prior contradicted
//!   head-on, the strongest case of "operator preferences over learned priors".
//! - D_synthetic: 1..=3 (at most) of the view's terrains (among those covering 2 % of it) are
//!   re-textured with textures of distinct synthetic-train novel kinds, each replaced terrain
//!   takes the novel kind's name in the ordering, the ordering is randomly permuted, and context
//!   patches of replaced terrains come from banks of the replacing textures (cut from renders
//!   of them, so they carry the same artefacts).
//!
//! Determinism: example `i` of a stream with seed `s` uses only `derive_rng(s, _, i)`, so a
//! batch is the same bytes on any number of threads.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;
use std::sync::Arc;

use image::RgbImage;
use pacer_core::{PreferenceContext, PreferencePair, TerrainClass, Texture};
use rand::seq::{IndexedRandom, SliceRandom};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::augment::Augment;
use crate::bank::{BankConfig, PatchBank};
use crate::bev::Pose;
use crate::error::{DataError, Result};
use crate::ordering::{contrast_stretch, Ordering};
use crate::source::{derive_rng, LabelNames, ViewSource};

const DOMAIN_EXAMPLE: u64 = 0xe8a3_0001;
const DOMAIN_AUGMENT: u64 = 0xe8a3_0002;

/// Label value of [`Example::labels`] where the pixel is invalid.
pub const NO_LABEL: u16 = u16::MAX;

/// Largest supported number of context pairs.
pub const MAX_PAIRS: usize = pacer_core::context::MAX_PAIRS;

/// Which of the paper's three datasets an example belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum DatasetKind {
    /// Real views, the realistic ordering.
    Real,
    /// Real views, a random or the inverted ordering.
    Shuffled,
    /// Views with terrains re-textured by novel textures, a random ordering.
    Synthetic,
}

impl DatasetKind {
    /// All three, in the paper's order.
    pub const ALL: [DatasetKind; 3] = [
        DatasetKind::Real,
        DatasetKind::Shuffled,
        DatasetKind::Synthetic,
    ];

    /// Lower-case name (`real`, `shuffled`, `synthetic`).
    pub fn name(self) -> &'static str {
        match self {
            DatasetKind::Real => "real",
            DatasetKind::Shuffled => "shuffled",
            DatasetKind::Synthetic => "synthetic",
        }
    }
}

impl std::fmt::Display for DatasetKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for DatasetKind {
    type Err = DataError;

    fn from_str(s: &str) -> Result<Self> {
        DatasetKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                DataError::Invalid(format!(
                    "unknown dataset `{s}` (expected real, shuffled or synthetic)"
                ))
            })
    }
}

/// The paper's training phases and the datasets each mixes uniformly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Phase {
    /// Phase 1: D_real.
    One,
    /// Phase 2: D_real + D_shuffled.
    Two,
    /// Phase 3: D_real + D_shuffled + D_synthetic.
    Three,
}

impl Phase {
    /// Datasets of the phase; examples are drawn uniformly among them.
    pub fn kinds(self) -> &'static [DatasetKind] {
        match self {
            Phase::One => &DatasetKind::ALL[..1],
            Phase::Two => &DatasetKind::ALL[..2],
            Phase::Three => &DatasetKind::ALL,
        }
    }

    /// Phase from its number 1, 2 or 3.
    pub fn from_number(n: u32) -> Result<Self> {
        match n {
            1 => Ok(Phase::One),
            2 => Ok(Phase::Two),
            3 => Ok(Phase::Three),
            _ => Err(DataError::Invalid(format!(
                "training phase {n} does not exist (1, 2 or 3)"
            ))),
        }
    }
}

/// How target costs are computed from an ordering, see the module docs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetRule {
    /// `H` under the ordering restricted to the view's terrains (default; the paper's rule,
    /// `target = "view"` in a training config).
    #[default]
    #[serde(rename = "view", alias = "in_view")]
    InView,
    /// `H` under the full ordering, then min-max stretched over the valid pixels.
    FullStretched,
    /// `H` under the example's whole ordering, not restricted to the view and not stretched
    /// (`target = "context"` in a training config): a terrain costs the same in every view of
    /// one deployment, so costmaps of successive views can be fused. See the module docs.
    Context,
}

/// Parameters of example generation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExampleConfig {
    /// Context pairs n (the paper: 3), 1..=8.
    pub pairs: usize,
    /// The realistic ordering (D_real), also the base of the shuffled and synthetic ones.
    pub realistic: Ordering,
    /// Share of D_shuffled examples that use the inverted realistic ordering.
    pub inverted_probability: f64,
    /// At most this many terrains of a view are replaced in D_synthetic.
    pub max_replaced: usize,
    /// Views with fewer distinct terrains are skipped; a terrain counts when it covers at
    /// least `min_terrain_share` of the valid pixels.
    pub min_terrains: usize,
    /// Share of the valid area a terrain must cover to count for `min_terrains` and to be
    /// replaced in D_synthetic (default 0.02, about 350 pixels of the paper's BEV). Smaller
    /// terrains still get their cost in the target.
    pub min_terrain_share: f32,
    /// Target cost rule.
    pub target_rule: TargetRule,
    /// Share of examples whose context pairs are drawn uniformly from the ordering's pairs
    /// (the paper's rule, section V-A) instead of view-first (module docs). A deployed context
    /// is fixed while the views change, so it often says nothing about the terrains in view;
    /// view-first contexts almost never train that case. 0 (the default) draws nothing from
    /// the random stream, so existing seeds give the same examples.
    #[serde(default)]
    pub uniform_context_share: f64,
    /// Random orderings (D_shuffled's non-inverted half, D_synthetic) keep the realistic
    /// ordering's tie sizes ([`Ordering::shuffled`]) instead of being strict permutations
    /// ([`Ordering::permuted`], the default and the paper's choice).
    pub random_ties: bool,
    /// Views tried per example before giving up (views with too few terrains).
    pub max_tries: usize,
    /// Appearance augmentation of the BEV and the patches ([`crate::augment`]); `None` (the
    /// default) leaves examples as rendered.
    #[serde(default)]
    pub augment: Option<Augment>,
}

impl Default for ExampleConfig {
    fn default() -> Self {
        ExampleConfig {
            pairs: 3,
            realistic: Ordering::realistic(),
            inverted_probability: 0.5,
            max_replaced: 3,
            min_terrains: 2,
            min_terrain_share: 0.02,
            target_rule: TargetRule::InView,
            uniform_context_share: 0.0,
            random_ties: false,
            max_tries: 64,
            augment: None,
        }
    }
}

/// A terrain of a view re-textured for D_synthetic.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Replacement {
    /// The terrain that was covered (e.g. `grass`).
    pub original: String,
    /// The novel kind that covers it and takes its place in the ordering (e.g. `mud`).
    pub name: String,
    /// Texture file of the novel kind used, also the key of its patch bank.
    pub texture: String,
}

/// One training example `(context, BEV, target)` with what evaluation needs to interpret it.
#[derive(Debug, Clone, PartialEq)]
pub struct Example {
    /// BEV image (256 x 128 for the paper's camera).
    pub bev: RgbImage,
    /// Row-major validity mask.
    pub valid: Vec<bool>,
    /// Row-major target costs in `[0, 1]`, 0 where invalid.
    pub target: Vec<f32>,
    /// The preference context (n pairs, preferred patch first).
    pub context: PreferenceContext,
    /// Which dataset made it.
    pub dataset: DatasetKind,
    /// Index in its stream.
    pub index: u64,
    /// Terrain names of the view (after replacement), sorted; `labels` index into it.
    pub terrains: Vec<String>,
    /// Target cost of each of `terrains`.
    pub terrain_costs: Vec<f32>,
    /// Row-major index into `terrains` per pixel, [`NO_LABEL`] where invalid.
    pub labels: Vec<u16>,
    /// The full ordering the example follows (before restriction to the view).
    pub ordering: Ordering,
    /// Terrain names of each context pair `(preferred, other)`, in context order.
    pub pairs: Vec<(String, String)>,
    /// D_shuffled with the inverted realistic ordering.
    pub inverted: bool,
    /// D_synthetic replacements (empty otherwise).
    pub replaced: Vec<Replacement>,
    /// Scene the view comes from.
    pub scene: usize,
    /// Pose of the view in its scene.
    pub pose: Pose,
}

impl Example {
    /// `(width, height)` of the BEV.
    pub fn dimensions(&self) -> (u32, u32) {
        self.bev.dimensions()
    }
}

/// A novel terrain kind available to D_synthetic.
#[derive(Debug, Clone)]
struct SyntheticKind {
    name: String,
    textures: Vec<Texture>,
}

/// Everything examples are made from: a view source, patch banks, novel textures and the
/// configuration. Shared (`Arc`) by any number of [`ExampleStream`]s.
pub struct ExampleEngine {
    source: Arc<dyn ViewSource>,
    terrain_bank: PatchBank,
    synthetic: Vec<SyntheticKind>,
    texture_bank: PatchBank,
    config: ExampleConfig,
}

impl std::fmt::Debug for ExampleEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExampleEngine")
            .field("scenes", &self.source.num_scenes())
            .field("terrain_patches", &self.terrain_bank.total())
            .field("synthetic_kinds", &self.synthetic.len())
            .field("texture_patches", &self.texture_bank.total())
            .field("config", &self.config)
            .finish()
    }
}

impl ExampleEngine {
    /// Builds the banks (terrain banks from `source`, texture banks for every texture of the
    /// `synthetic` kinds) with `seed` and checks the configuration.
    ///
    /// `synthetic` are the synthetic-train novel kinds; pass none to use only D_real and
    /// D_shuffled.
    pub fn build(
        source: Arc<dyn ViewSource>,
        synthetic: &[&TerrainClass],
        config: ExampleConfig,
        bank_config: &BankConfig,
        seed: u64,
    ) -> Result<Self> {
        // Fail on a bad configuration before the (seconds-long) bank building.
        check_config(source.as_ref(), synthetic, &config)?;
        let terrain_bank = PatchBank::build(source.as_ref(), bank_config, seed)?;
        let textures: Vec<(String, &Texture)> = synthetic
            .iter()
            .flat_map(|c| c.textures.iter().map(|t| (t.file.clone(), t)))
            .collect();
        let texture_bank =
            PatchBank::build_textures(source.as_ref(), &textures, bank_config, seed)?;
        ExampleEngine::from_parts(source, terrain_bank, synthetic, texture_bank, config)
    }

    /// Assembles an engine from banks built elsewhere (imported, or loaded).
    ///
    /// Fails if n is outside 1..=8, if the realistic ordering implies no pair, if a terrain of
    /// the source is not ordered, or if a novel kind's name is also an ordered terrain.
    pub fn from_parts(
        source: Arc<dyn ViewSource>,
        terrain_bank: PatchBank,
        synthetic: &[&TerrainClass],
        texture_bank: PatchBank,
        config: ExampleConfig,
    ) -> Result<Self> {
        check_config(source.as_ref(), synthetic, &config)?;
        let mut kinds = Vec::new();
        for c in synthetic {
            let textures: Vec<Texture> = c
                .textures
                .iter()
                .filter(|t| texture_bank.has(&t.file))
                .cloned()
                .collect();
            if !textures.is_empty() {
                kinds.push(SyntheticKind {
                    name: c.name.clone(),
                    textures,
                });
            }
        }
        if config.realistic.num_pairs() < config.pairs {
            tracing::warn!(
                "the ordering implies {} pairs, fewer than n = {}: contexts repeat pairs",
                config.realistic.num_pairs(),
                config.pairs
            );
        }
        Ok(ExampleEngine {
            source,
            terrain_bank,
            synthetic: kinds,
            texture_bank,
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ExampleConfig {
        &self.config
    }

    /// The view source.
    pub fn source(&self) -> &dyn ViewSource {
        self.source.as_ref()
    }

    /// Banks of the seen terrains, keyed by name.
    pub fn terrain_bank(&self) -> &PatchBank {
        &self.terrain_bank
    }

    /// Banks of the synthetic textures, keyed by texture file.
    pub fn texture_bank(&self) -> &PatchBank {
        &self.texture_bank
    }

    /// Whether D_synthetic examples can be made (some novel texture has a bank).
    pub fn has_synthetic(&self) -> bool {
        !self.synthetic.is_empty()
    }

    /// Example `index` of the stream with `seed`, of a dataset drawn uniformly from `mix`.
    pub fn example(&self, seed: u64, index: u64, mix: &[DatasetKind]) -> Result<Example> {
        let mut rng = derive_rng(seed, DOMAIN_EXAMPLE, index);
        let kind = *mix
            .choose(&mut rng)
            .ok_or_else(|| DataError::Invalid("empty dataset mix".into()))?;
        if kind == DatasetKind::Synthetic && self.synthetic.is_empty() {
            return Err(DataError::Invalid(
                "D_synthetic needs novel textures (synthetic-train kinds with a patch bank)".into(),
            ));
        }
        for _ in 0..self.config.max_tries.max(1) {
            if let Some(mut ex) = self.try_example(kind, index, &mut rng)? {
                if let Some(aug) = &self.config.augment {
                    let mut rng = derive_rng(seed, DOMAIN_AUGMENT, index);
                    aug.apply(&mut ex.bev, &mut ex.context, &mut rng)?;
                }
                return Ok(ex);
            }
        }
        Err(DataError::Invalid(format!(
            "example {index}: no view with at least {} terrains in {} tries",
            self.config.min_terrains, self.config.max_tries
        )))
    }

    /// A random ordering of `base`'s terrains, see [`ExampleConfig::random_ties`].
    fn random_ordering(&self, base: &Ordering, rng: &mut ChaCha8Rng) -> Ordering {
        if self.config.random_ties {
            base.shuffled(rng)
        } else {
            base.permuted(rng)
        }
    }

    /// One attempt on a freshly drawn view; `None` if the view is unusable.
    fn try_example(
        &self,
        kind: DatasetKind,
        index: u64,
        rng: &mut ChaCha8Rng,
    ) -> Result<Option<Example>> {
        let key = self.source.sample_key(rng)?;
        // Decide on the labels alone, render (the costly part) only a view that is kept.
        let (pre_labels, pre_valid) = self.source.view_labels(&key)?;
        let names = LabelNames::new(self.source.scene_labels(key.scene));
        let counts = terrain_pixels(&pre_labels, &pre_valid, &names, key.scene)?;
        let total: usize = counts.values().sum();
        // Terrains large enough to see: a sliver of a few pixels does not make a view
        // "two-terrain", nor is it worth replacing.
        let min_px = (f64::from(self.config.min_terrain_share) * total as f64).ceil() as usize;
        let significant: Vec<&String> = counts
            .iter()
            .filter(|(_, &n)| n >= min_px.max(1))
            .map(|(t, _)| t)
            .collect();
        if significant.len() < self.config.min_terrains.max(1) {
            return Ok(None);
        }
        let mut ordering = self.config.realistic.clone();
        let mut inverted = false;
        let mut replaced = Vec::new();
        let view = match kind {
            DatasetKind::Real => self.source.render(&key)?,
            DatasetKind::Shuffled => {
                if rng.random_bool(self.config.inverted_probability.clamp(0.0, 1.0)) {
                    ordering = ordering.inverted();
                    inverted = true;
                } else {
                    ordering = self.random_ordering(&ordering, rng);
                }
                self.source.render(&key)?
            }
            DatasetKind::Synthetic => {
                let max_k = self
                    .config
                    .max_replaced
                    .min(significant.len())
                    .min(self.synthetic.len())
                    .max(1);
                let k = rng.random_range(1..=max_k);
                let present_v = &significant;
                let terrains = rand::seq::index::sample(rng, present_v.len(), k).into_vec();
                let kinds = rand::seq::index::sample(rng, self.synthetic.len(), k).into_vec();
                let mut overrides: Vec<(u16, &Texture)> = Vec::new();
                for (&t, &s) in terrains.iter().zip(&kinds) {
                    let original = (*present_v[t]).clone();
                    let novel = &self.synthetic[s];
                    let tex = novel
                        .textures
                        .choose(rng)
                        .ok_or_else(|| DataError::Invalid("novel kind without texture".into()))?;
                    overrides.extend(names.labels_of(&original).map(|l| (l, tex)));
                    ordering = ordering.substitute(&original, &novel.name)?;
                    replaced.push(Replacement {
                        original,
                        name: novel.name.clone(),
                        texture: tex.file.clone(),
                    });
                }
                let view = self
                    .source
                    .render_overridden(&key, &overrides, rng.random())?;
                ordering = self.random_ordering(&ordering, rng);
                view
            }
        };
        let present = terrain_pixels(&view.labels, &view.valid, &names, key.scene)?;
        // Scene labels -> view terrain names (after replacement).
        let renamed = |n: &str| -> String {
            replaced
                .iter()
                .find(|r| r.original == n)
                .map_or_else(|| n.to_owned(), |r| r.name.clone())
        };
        let terrains: Vec<String> = {
            let mut v: Vec<String> = present.keys().map(|n| renamed(n)).collect();
            v.sort();
            v
        };
        let in_view: BTreeSet<&str> = terrains.iter().map(String::as_str).collect();
        let local: HashMap<u16, u16> = names
            .iter()
            .filter_map(|(l, n)| {
                let n = renamed(n);
                terrains.iter().position(|t| *t == n).map(|i| (l, i as u16))
            })
            .collect();
        let terrain_costs = terrain_targets(self.config.target_rule, &ordering, &terrains)?;
        let mut labels = Vec::with_capacity(view.labels.len());
        let mut target = Vec::with_capacity(view.labels.len());
        for (&l, &ok) in view.labels.iter().zip(&view.valid) {
            match (ok, local.get(&l)) {
                (true, Some(&i)) => {
                    labels.push(i);
                    target.push(terrain_costs[i as usize]);
                }
                _ => {
                    labels.push(NO_LABEL);
                    target.push(0.0);
                }
            }
        }
        let bank_key = |t: &str| -> (bool, String) {
            match replaced.iter().find(|r| r.name == t) {
                Some(r) => (true, r.texture.clone()),
                None => (false, t.to_owned()),
            }
        };
        let has_bank = |t: &str| {
            let (tex, k) = bank_key(t);
            if tex {
                self.texture_bank.has(&k)
            } else {
                self.terrain_bank.has(&k)
            }
        };
        let share = self.config.uniform_context_share;
        let uniform = share > 0.0 && rng.random_bool(share.min(1.0));
        let pairs = choose_pairs(
            &ordering,
            |t| !uniform && in_view.contains(t),
            has_bank,
            self.config.pairs,
            rng,
        );
        if pairs.is_empty() {
            return Err(DataError::Invalid(format!(
                "no pair of `{ordering}` has patches in both banks"
            )));
        }
        let mut draw = |t: &str| -> Result<pacer_core::Patch> {
            let (tex, k) = bank_key(t);
            let bank = if tex {
                &self.texture_bank
            } else {
                &self.terrain_bank
            };
            bank.sample(&k, rng)
                .cloned()
                .ok_or_else(|| DataError::Invalid(format!("no patch of `{k}`")))
        };
        let mut context_pairs = Vec::with_capacity(pairs.len());
        for (a, b) in &pairs {
            let preferred = draw(a)?;
            let other = draw(b)?;
            context_pairs.push(PreferencePair { preferred, other });
        }
        let context = PreferenceContext::new(context_pairs)?;
        Ok(Some(Example {
            bev: view.rgb,
            valid: view.valid,
            target,
            context,
            dataset: kind,
            index,
            terrains,
            terrain_costs,
            labels,
            ordering,
            pairs,
            inverted,
            replaced,
            scene: key.scene,
            pose: key.pose,
        }))
    }
}

/// Target cost of each of a view's `terrains` (distinct names) under `rule` and the example's
/// `ordering`, see the module docs. Under [`TargetRule::Context`] a terrain's cost depends on
/// the ordering only, never on the other terrains of the view. A terrain the ordering does
/// not hold costs 0 (the engine checks beforehand that the ordering holds every terrain).
pub fn terrain_targets(
    rule: TargetRule,
    ordering: &Ordering,
    terrains: &[String],
) -> Result<Vec<f32>> {
    let mut costs: Vec<f32> = match rule {
        TargetRule::InView => {
            let restricted = ordering
                .restrict(|n| terrains.iter().any(|t| t == n))
                .ok_or_else(|| DataError::Ordering("no terrain of the view is ordered".into()))?;
            terrains
                .iter()
                .map(|t| restricted.cost(t).unwrap_or(0.0))
                .collect()
        }
        TargetRule::FullStretched | TargetRule::Context => terrains
            .iter()
            .map(|t| ordering.cost(t).unwrap_or(0.0))
            .collect(),
    };
    if rule != TargetRule::Context {
        // Every listed terrain has a valid pixel, so stretching the per-terrain costs is the
        // stretch over the valid area.
        let all = vec![true; costs.len()];
        contrast_stretch(&mut costs, &all);
    }
    Ok(costs)
}

/// The checks of [`ExampleEngine::from_parts`] that need no bank.
fn check_config(
    source: &dyn ViewSource,
    synthetic: &[&TerrainClass],
    config: &ExampleConfig,
) -> Result<()> {
    if !(1..=MAX_PAIRS).contains(&config.pairs) {
        return Err(DataError::Invalid(format!(
            "context pairs n = {} is outside 1..={MAX_PAIRS}",
            config.pairs
        )));
    }
    if config.realistic.num_pairs() == 0 {
        return Err(DataError::Ordering(format!(
            "`{}` has a single tier: it implies no preference pair",
            config.realistic
        )));
    }
    let unordered: Vec<String> = source
        .terrain_names()
        .into_iter()
        .filter(|n| !config.realistic.contains(n))
        .collect();
    if !unordered.is_empty() {
        return Err(DataError::Ordering(format!(
            "terrains {} of the views are not in the ordering `{}`",
            unordered.join(", "),
            config.realistic
        )));
    }
    if let Some(c) = synthetic
        .iter()
        .find(|c| config.realistic.contains(&c.name))
    {
        return Err(DataError::Ordering(format!(
            "novel kind `{}` is also a terrain of the ordering",
            c.name
        )));
    }
    Ok(())
}

/// Valid pixels per terrain name in the view (names with none are absent); fails on a label
/// the scene does not name.
fn terrain_pixels(
    labels: &[u16],
    valid: &[bool],
    names: &LabelNames,
    scene: usize,
) -> Result<BTreeMap<String, usize>> {
    let mut by_label: BTreeMap<u16, usize> = BTreeMap::new();
    let mut run: Option<(u16, usize)> = None;
    // Labels come in long runs: count runs, not pixels, in the map.
    for (&l, &ok) in labels.iter().zip(valid) {
        if !ok {
            continue;
        }
        match &mut run {
            Some((cur, n)) if *cur == l => *n += 1,
            _ => {
                if let Some((cur, n)) = run {
                    *by_label.entry(cur).or_default() += n;
                }
                run = Some((l, 1));
            }
        }
    }
    if let Some((cur, n)) = run {
        *by_label.entry(cur).or_default() += n;
    }
    let mut out = BTreeMap::new();
    for (l, n) in by_label {
        let name = names.get(l).ok_or_else(|| {
            DataError::Invalid(format!("scene {scene}: label {l} has no terrain name"))
        })?;
        *out.entry(name.to_owned()).or_default() += n;
    }
    Ok(out)
}

/// Draws the `n` context pairs of an example (see the module docs for the rule): eligible pairs
/// are those of `ordering` whose two terrains are `available`; they are taken without
/// replacement, pairs with both terrains `in_view` first, then with one, then the rest, each
/// group in random order; only if fewer than `n` are eligible are they drawn again. The result
/// is shuffled. Empty if no pair is eligible.
pub fn choose_pairs<R: Rng + ?Sized>(
    ordering: &Ordering,
    in_view: impl Fn(&str) -> bool,
    available: impl Fn(&str) -> bool,
    n: usize,
    rng: &mut R,
) -> Vec<(String, String)> {
    let mut groups: [Vec<(String, String)>; 3] = Default::default();
    for (a, b) in ordering.pairs() {
        if !(available(&a) && available(&b)) {
            continue;
        }
        let seen = usize::from(in_view(&a)) + usize::from(in_view(&b));
        groups[2 - seen].push((a, b));
    }
    let eligible: usize = groups.iter().map(Vec::len).sum();
    if eligible == 0 {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        for g in &groups {
            let mut g = g.clone();
            g.shuffle(rng);
            let room = n - out.len();
            out.extend(g.into_iter().take(room));
        }
    }
    out.shuffle(rng);
    out
}

/// A seeded stream of examples over an engine: example `i` is a pure function of
/// `(engine, seed, i, mix)`.
#[derive(Debug, Clone)]
pub struct ExampleStream {
    engine: Arc<ExampleEngine>,
    seed: u64,
    next: u64,
}

impl ExampleStream {
    /// A stream starting at example 0.
    pub fn new(engine: Arc<ExampleEngine>, seed: u64) -> Self {
        ExampleStream {
            engine,
            seed,
            next: 0,
        }
    }

    /// The engine.
    pub fn engine(&self) -> &ExampleEngine {
        &self.engine
    }

    /// Index of the next example.
    pub fn position(&self) -> u64 {
        self.next
    }

    /// Moves to example `index` (to resume training).
    pub fn seek(&mut self, index: u64) {
        self.next = index;
    }

    /// The next `size` examples, each from a dataset drawn uniformly from `mix`, made in
    /// parallel; the same bytes for a seed whatever the number of threads.
    pub fn batch(&mut self, mix: &[DatasetKind], size: usize) -> Result<Vec<Example>> {
        let start = self.next;
        let out = examples_range(&self.engine, self.seed, start, size, mix)?;
        self.next = start + size as u64;
        Ok(out)
    }

    /// The next `size` examples of a training phase.
    pub fn phase_batch(&mut self, phase: Phase, size: usize) -> Result<Vec<Example>> {
        self.batch(phase.kinds(), size)
    }
}

/// Seed offset of [`held_out_set`]'s stream, so its examples are not those of a training
/// stream with the same seed.
const HELD_OUT_STREAM_SEED: u64 = 77_777;

/// A fixed held-out set: `per_dataset` examples of each of the three datasets (D_synthetic only
/// if the engine has novel kinds), in dataset order, from a stream seeded apart from
/// training's. Training's validation and the benchmark's ranking-error examples are made by
/// it (from engines over held-out worlds).
pub fn held_out_set(
    engine: &Arc<ExampleEngine>,
    per_dataset: usize,
    seed: u64,
) -> Result<Vec<Example>> {
    let mut stream = ExampleStream::new(engine.clone(), seed.wrapping_add(HELD_OUT_STREAM_SEED));
    let mut out = Vec::new();
    for kind in DatasetKind::ALL {
        if kind == DatasetKind::Synthetic && !engine.has_synthetic() {
            continue;
        }
        out.extend(stream.batch(&[kind], per_dataset)?);
    }
    Ok(out)
}

fn examples_range(
    engine: &ExampleEngine,
    seed: u64,
    start: u64,
    size: usize,
    mix: &[DatasetKind],
) -> Result<Vec<Example>> {
    (start..start + size as u64)
        .into_par_iter()
        .map(|i| engine.example(seed, i, mix))
        .collect()
}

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::{painted_view, FrameSource};
    use pacer_core::TerrainGroup;
    use std::cmp::Ordering::Less;

    /// 128 x 80 frame: top half label 0, bottom-left label 1, bottom-right label 2, a 16 x 16
    /// invalid block in the bottom-left corner.
    fn three_way(names: [&str; 3]) -> (crate::bev::BevView, LabelNames, String) {
        let v = painted_view(128, 80, |x, y| {
            if x < 16 && y >= 64 {
                None
            } else if y < 40 {
                Some(0)
            } else if x < 64 {
                Some(1)
            } else {
                Some(2)
            }
        });
        let names = LabelNames::new(
            names
                .iter()
                .enumerate()
                .map(|(i, n)| (i as u16, n.to_string())),
        );
        (v, names, "three".into())
    }

    fn single(name: &str) -> (crate::bev::BevView, LabelNames, String) {
        let v = painted_view(128, 80, |_, _| Some(5));
        (
            v,
            LabelNames::new([(5, name.to_string())]),
            format!("single {name}"),
        )
    }

    fn mud() -> TerrainClass {
        let mut img = RgbImage::new(16, 16);
        for (x, y, p) in img.enumerate_pixels_mut() {
            *p = image::Rgb([200, (x * 8) as u8, (y * 8) as u8]);
        }
        TerrainClass {
            name: "mud".into(),
            group: TerrainGroup::Novel,
            textures: vec![Texture {
                file: "novel/mud/m.png".into(),
                image: img,
            }],
        }
    }

    fn snow() -> TerrainClass {
        TerrainClass {
            name: "snow".into(),
            group: TerrainGroup::Novel,
            textures: vec![Texture {
                file: "novel/snow/s.png".into(),
                image: RgbImage::from_pixel(8, 8, image::Rgb([250, 250, 251])),
            }],
        }
    }

    fn engine_with(
        frames: Vec<(crate::bev::BevView, LabelNames, String)>,
        config: ExampleConfig,
    ) -> Result<ExampleEngine> {
        let src = Arc::new(FrameSource::new(frames)?);
        let bank_cfg = BankConfig {
            per_terrain: 12,
            max_views: 48,
            ..BankConfig::default()
        };
        ExampleEngine::build(src, &[&mud(), &snow()], config, &bank_cfg, 11)
    }

    /// Three frames that between them show all nine campus classes.
    fn campus_frames() -> Vec<(crate::bev::BevView, LabelNames, String)> {
        vec![
            three_way(["concrete", "grass", "bush"]),
            three_way(["asphalt", "red_brick", "marble_rock"]),
            three_way(["pebble_pavement", "mulch", "yellow_brick"]),
        ]
    }

    fn engine() -> ExampleEngine {
        engine_with(campus_frames(), ExampleConfig::default()).unwrap()
    }

    fn strs(v: &[(&str, &str)]) -> Vec<(String, String)> {
        v.iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect()
    }

    #[test]
    fn pairs_drawn_without_replacement_in_view_first() {
        let ord = Ordering::strict(["a", "b", "c", "d"]).unwrap();
        let in_view = |t: &str| t != "d";
        let mut rng = derive_rng(0, 0, 0);
        for _ in 0..20 {
            let mut p = choose_pairs(&ord, in_view, |_| true, 3, &mut rng);
            p.sort();
            assert_eq!(p, strs(&[("a", "b"), ("a", "c"), ("b", "c")]));
            let mut p = choose_pairs(&ord, in_view, |_| true, 5, &mut rng);
            assert_eq!(p.len(), 5);
            p.sort();
            p.dedup();
            assert_eq!(p.len(), 5, "no pair twice while enough are left");
            assert!(p.contains(&("b".into(), "c".into())));
        }
        // Only 6 pairs exist: n = 8 takes all 6, then 2 again.
        let mut p = choose_pairs(&ord, in_view, |_| true, 8, &mut rng);
        assert_eq!(p.len(), 8);
        p.sort();
        p.dedup();
        assert_eq!(p.len(), 6);
        // Terrains without a bank never appear.
        let p = choose_pairs(&ord, in_view, |t| t != "a", 3, &mut rng);
        assert!(p.iter().all(|(x, y)| x != "a" && y != "a"), "{p:?}");
        assert!(choose_pairs(&ord, in_view, |t| t == "a", 3, &mut rng).is_empty());
    }

    #[test]
    fn presentation_order_varies() {
        let ord = Ordering::strict(["a", "b", "c"]).unwrap();
        let mut rng = derive_rng(3, 0, 0);
        let firsts: BTreeSet<_> = (0..30)
            .map(|_| choose_pairs(&ord, |_| true, |_| true, 3, &mut rng)[0].clone())
            .collect();
        assert_eq!(firsts.len(), 3);
    }

    #[test]
    fn real_target_hand_computed_with_in_view_ranks() {
        // concrete (H 0) > pebble_pavement (2/6) > bush (1) in the realistic ordering.
        let e = engine_with(
            vec![three_way(["concrete", "pebble_pavement", "bush"])],
            ExampleConfig::default(),
        )
        .unwrap();
        let ex = e.example(1, 0, &[DatasetKind::Real]).unwrap();
        assert_eq!(ex.terrains, vec!["bush", "concrete", "pebble_pavement"]);
        assert_eq!(ex.terrain_costs, vec![1.0, 0.0, 0.5]);
        let w = 128;
        assert_eq!(ex.target[5 * w + 5], 0.0); // concrete
        assert_eq!(ex.target[50 * w + 30], 0.5); // pebble
        assert_eq!(ex.target[50 * w + 100], 1.0); // bush
        assert!(!ex.valid[70 * w + 3]);
        assert_eq!(ex.target[70 * w + 3], 0.0);
        assert_eq!(ex.labels[70 * w + 3], NO_LABEL);
        // The full ordering's H stretched: pebble keeps 2/6 of the way.
        let e = engine_with(
            vec![three_way(["concrete", "pebble_pavement", "bush"])],
            ExampleConfig {
                target_rule: TargetRule::FullStretched,
                ..ExampleConfig::default()
            },
        )
        .unwrap();
        let ex = e.example(1, 0, &[DatasetKind::Real]).unwrap();
        assert!((ex.target[50 * w + 30] - 1.0 / 3.0).abs() < 1e-6);
    }

    #[test]
    fn context_target_hand_computed_ties_and_terrains_out_of_view() {
        let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        // a > {b, c} > d > e: H = 0, 1/3, 1/3, 2/3, 1 over the whole ordering.
        let ord = Ordering::new(vec![
            vec!["a".into()],
            vec!["b".into(), "c".into()],
            vec!["d".into()],
            vec!["e".into()],
        ])
        .unwrap();
        let t = |v: &[&str]| terrain_targets(TargetRule::Context, &ord, &names(v)).unwrap();
        let third = 1.0 / 3.0;
        assert_eq!(t(&["b", "c"]), vec![third, third], "a tie keeps one cost");
        assert_eq!(t(&["d", "b"]), vec![2.0 * third, third]);
        // d costs the same whatever shares its view; per view it would be 1 then 0.
        assert_eq!(t(&["a", "d"])[1], t(&["d", "e"])[0]);
        let view = |v: &[&str]| terrain_targets(TargetRule::InView, &ord, &names(v)).unwrap();
        assert_eq!(view(&["a", "d"]), vec![0.0, 1.0]);
        assert_eq!(view(&["d", "e"]), vec![0.0, 1.0]);
        assert_eq!(view(&["b", "c"]), vec![0.0, 0.0]);
        // Unknown to the ordering: 0, as documented (the engine refuses such views earlier).
        assert_eq!(t(&["zz"]), vec![0.0]);
    }

    #[test]
    fn context_target_agrees_across_views_and_contexts() {
        // grass is in two of the three scenes; its cost must not depend on the view nor on
        // whether the context names it (once, twice or not at all).
        let e = engine_with(
            vec![
                three_way(["concrete", "grass", "bush"]),
                three_way(["grass", "mulch", "marble_rock"]),
                three_way(["asphalt", "red_brick", "pebble_pavement"]),
            ],
            ExampleConfig {
                target_rule: TargetRule::Context,
                // Half the contexts uniform over the ordering, so some leave grass out.
                uniform_context_share: 0.5,
                ..ExampleConfig::default()
            },
        )
        .unwrap();
        let (mut named, mut unnamed, mut twice) = (0, 0, 0);
        for i in 0..60 {
            let ex = e.example(4, i, &[DatasetKind::Real]).unwrap();
            for (t, &c) in ex.terrains.iter().zip(&ex.terrain_costs) {
                let expect = Ordering::realistic().cost(t).unwrap();
                assert_eq!(c, expect, "{t} in example {i}");
            }
            if ex.terrains.iter().any(|t| t == "grass") {
                let n = ex
                    .pairs
                    .iter()
                    .filter(|(a, b)| a == "grass" || b == "grass")
                    .count();
                match n {
                    0 => unnamed += 1,
                    1 => named += 1,
                    _ => twice += 1,
                }
            }
        }
        assert!(
            named > 0 && unnamed > 0 && twice > 0,
            "{named} {unnamed} {twice}"
        );
        // Inverted orderings flip the costs, still view-independent.
        let ex = (0..40)
            .map(|i| e.example(5, i, &[DatasetKind::Shuffled]).unwrap())
            .find(|ex| ex.inverted && ex.terrains.iter().any(|t| t == "bush"))
            .expect("an inverted example with bush");
        let bush = ex.terrains.iter().position(|t| t == "bush").unwrap();
        assert_eq!(ex.terrain_costs[bush], 0.0);
    }

    #[test]
    fn augmentation_changes_only_appearance_and_is_seeded() {
        let plain = engine();
        let cfg = ExampleConfig {
            augment: Some(crate::augment::Augment::default()),
            ..ExampleConfig::default()
        };
        let aug = engine_with(campus_frames(), cfg).unwrap();
        for i in 0..6 {
            let mix = [
                DatasetKind::Real,
                DatasetKind::Shuffled,
                DatasetKind::Synthetic,
            ];
            let a = plain.example(9, i, &mix).unwrap();
            let b = aug.example(9, i, &mix).unwrap();
            assert_eq!(b, aug.example(9, i, &mix).unwrap(), "seeded");
            assert_eq!(
                (&a.target, &a.labels, &a.valid, &a.pairs),
                (&b.target, &b.labels, &b.valid, &b.pairs)
            );
            assert_eq!((a.scene, a.pose, a.dataset), (b.scene, b.pose, b.dataset));
            assert_ne!(a.bev, b.bev, "example {i} not augmented");
            assert_eq!(a.context.len(), b.context.len());
        }
    }

    #[test]
    fn tied_terrains_share_a_cost_and_give_no_pair() {
        let e = engine_with(
            vec![
                three_way(["asphalt", "red_brick", "grass"]),
                three_way(["concrete", "mulch", "bush"]),
            ],
            ExampleConfig::default(),
        )
        .unwrap();
        let examples = (0..40).map(|i| e.example(2, i, &[DatasetKind::Real]).unwrap());
        let from_first: Vec<Example> = examples.filter(|ex| ex.scene == 0).collect();
        assert!(from_first.len() >= 10, "{}", from_first.len());
        for ex in from_first {
            assert_eq!(ex.terrain_costs, vec![0.0, 1.0, 0.0]); // asphalt, grass, red_brick
            assert!(!ex.pairs.iter().any(|(a, b)| {
                (a == "asphalt" && b == "red_brick") || (a == "red_brick" && b == "asphalt")
            }));
            // Two in-view pairs exist (asphalt>grass, red_brick>grass); the third is a fill
            // pair with one terrain in view, drawn from the other frame's banks.
            assert!(ex
                .pairs
                .iter()
                .any(|(a, b)| ex.terrains.contains(a) != ex.terrains.contains(b)));
            let in_view = ex
                .pairs
                .iter()
                .filter(|(a, b)| ex.terrains.contains(a) && ex.terrains.contains(b))
                .count();
            assert_eq!(in_view, 2, "{:?}", ex.pairs);
        }
    }

    #[test]
    fn uniform_contexts_leave_the_view() {
        // (pairs not both in view, of the example's in-view strict pairs the most that fit)
        let count = |share: f64| {
            let e = engine_with(
                vec![
                    three_way(["concrete", "grass", "bush"]),
                    three_way(["asphalt", "red_brick", "marble_rock"]),
                ],
                ExampleConfig {
                    uniform_context_share: share,
                    ..ExampleConfig::default()
                },
            )
            .unwrap();
            let ord = Ordering::realistic();
            let (mut outside, mut avoidable) = (0, 0);
            for i in 0..30 {
                let ex = e.example(4, i, &[DatasetKind::Real]).unwrap();
                let t = &ex.terrains;
                let in_view_pairs = t
                    .iter()
                    .enumerate()
                    .flat_map(|(i, a)| t[i + 1..].iter().map(move |b| (a, b)))
                    .filter(|(a, b)| ord.compare(a, b) != Some(std::cmp::Ordering::Equal))
                    .count();
                let out = ex
                    .pairs
                    .iter()
                    .filter(|(a, b)| !(t.contains(a) && t.contains(b)))
                    .count();
                outside += out;
                // Out-of-view pairs beyond what the view's own pairs could not fill.
                avoidable += out.saturating_sub(ex.pairs.len().saturating_sub(in_view_pairs));
            }
            (outside, avoidable)
        };
        // View-first: out-of-view pairs only fill up what the view's pairs cannot.
        assert_eq!(count(0.0).1, 0);
        // Uniform over the six terrains' pairs: most leave the view, needed or not.
        let (outside, avoidable) = count(1.0);
        assert!(outside > 30 && avoidable > 10, "{outside} {avoidable}");
    }

    #[test]
    fn every_pair_and_pixel_agrees_with_the_ordering() {
        let e = engine();
        let mut stream = ExampleStream::new(Arc::new(e), 5);
        let batch = stream.batch(&DatasetKind::ALL, 60).unwrap();
        let kinds: BTreeSet<_> = batch.iter().map(|e| e.dataset).collect();
        assert_eq!(kinds.len(), 3);
        for ex in &batch {
            assert_eq!(ex.context.len(), 3);
            assert_eq!(ex.pairs.len(), 3);
            match (ex.dataset, ex.inverted) {
                (DatasetKind::Real, _) => assert_eq!(ex.ordering, Ordering::realistic()),
                (DatasetKind::Shuffled, true) => {
                    assert_eq!(ex.ordering, Ordering::realistic().inverted())
                }
                // Random orderings are strict permutations.
                _ => assert_eq!(ex.ordering.num_tiers(), 9, "{}", ex.ordering),
            }
            for ((a, b), pair) in ex.pairs.iter().zip(ex.context.pairs()) {
                assert_eq!(
                    ex.ordering.compare(a, b),
                    Some(Less),
                    "{a} {b} {}",
                    ex.ordering
                );
                // Patches come from the bank of the named terrain (or of its texture).
                for (t, patch) in [(a, &pair.preferred), (b, &pair.other)] {
                    let key = ex
                        .replaced
                        .iter()
                        .find(|r| &r.name == t)
                        .map_or(t.clone(), |r| r.texture.clone());
                    assert!(
                        patch.source.starts_with(&format!("{key}: ")),
                        "{}",
                        patch.source
                    );
                }
            }
            for (i, ta) in ex.terrains.iter().enumerate() {
                for (j, tb) in ex.terrains.iter().enumerate() {
                    let ord = ex.ordering.compare(ta, tb).unwrap();
                    let cost = ex.terrain_costs[i]
                        .partial_cmp(&ex.terrain_costs[j])
                        .unwrap();
                    assert_eq!(ord, cost, "{ta} vs {tb} under {}", ex.ordering);
                }
            }
            let lo = ex.terrain_costs.iter().cloned().fold(f32::MAX, f32::min);
            let hi = ex.terrain_costs.iter().cloned().fold(f32::MIN, f32::max);
            assert_eq!(lo, 0.0);
            // 1 unless every terrain of the view is in one tier (a tie: constant 0).
            let tiers: BTreeSet<_> = ex.terrains.iter().map(|t| ex.ordering.tier_of(t)).collect();
            assert_eq!(hi, if tiers.len() > 1 { 1.0 } else { 0.0 });
            for ((&t, &l), &v) in ex.target.iter().zip(&ex.labels).zip(&ex.valid) {
                if v {
                    assert_eq!(t, ex.terrain_costs[l as usize]);
                } else {
                    assert_eq!((t, l), (0.0, NO_LABEL));
                }
            }
        }
    }

    #[test]
    fn inversion_swaps_pairs_and_flips_targets() {
        let frames = vec![three_way(["concrete", "grass", "bush"])];
        let e = engine_with(
            frames,
            ExampleConfig {
                inverted_probability: 1.0,
                ..ExampleConfig::default()
            },
        )
        .unwrap();
        let real = e.example(9, 0, &[DatasetKind::Real]).unwrap();
        let realistic = Ordering::realistic();
        for i in 0..8 {
            let inv = e.example(9, i, &[DatasetKind::Shuffled]).unwrap();
            assert!(inv.inverted);
            assert_eq!(inv.ordering, realistic.inverted());
            for (a, b) in &inv.pairs {
                assert_eq!(realistic.compare(b, a), Some(Less), "{a} {b} not swapped");
            }
            for ((t, r), v) in inv.target.iter().zip(&real.target).zip(&real.valid) {
                if *v {
                    assert_eq!(*t, 1.0 - r);
                }
            }
        }
        // With probability 0 they are all relabellings (one of them may equal the inversion by
        // chance, so count).
        let e = engine_with(
            vec![three_way(["concrete", "grass", "bush"])],
            ExampleConfig {
                inverted_probability: 0.0,
                ..ExampleConfig::default()
            },
        )
        .unwrap();
        let n_inv = (0..20)
            .filter(|&i| e.example(9, i, &[DatasetKind::Shuffled]).unwrap().inverted)
            .count();
        assert_eq!(n_inv, 0);
    }

    #[test]
    fn synthetic_replaces_terrains_with_novel_ones() {
        let e = engine();
        let mut seen_k = BTreeSet::new();
        for i in 0..30 {
            let ex = e.example(4, i, &[DatasetKind::Synthetic]).unwrap();
            assert!(!ex.replaced.is_empty() && ex.replaced.len() <= 2);
            seen_k.insert(ex.replaced.len());
            for r in &ex.replaced {
                assert!(ex.terrains.contains(&r.name));
                assert!(!ex.terrains.contains(&r.original));
                assert!(ex.ordering.contains(&r.name) && !ex.ordering.contains(&r.original));
                // The pixels of the replaced terrain show the novel texture.
                let k = ex.terrains.iter().position(|t| *t == r.name).unwrap() as u16;
                let w = ex.bev.width() as usize;
                let i = ex.labels.iter().position(|&l| l == k).unwrap();
                let px = ex.bev.get_pixel((i % w) as u32, (i / w) as u32);
                if r.name == "snow" {
                    assert_eq!(px.0, [250, 250, 251]);
                } else {
                    assert_eq!(px.0[0], 200);
                }
            }
        }
        assert_eq!(
            seen_k,
            BTreeSet::from([1, 2]),
            "two novel kinds: k in 1..=2"
        );
    }

    #[test]
    fn determinism_across_thread_counts() {
        let e = Arc::new(engine());
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut s = ExampleStream::new(e.clone(), 77);
                let a = s.batch(Phase::Three.kinds(), 12).unwrap();
                let b = s.batch(Phase::Three.kinds(), 5).unwrap();
                (a, b)
            })
        };
        let (a1, b1) = run(1);
        let (a2, b2) = run(3);
        assert_eq!(a1, a2);
        assert_eq!(b1, b2);
        assert_eq!(b1[0].index, 12);
        assert_ne!(a1[0].context.pack(), b1[0].context.pack());
        let mut other = ExampleStream::new(e, 78);
        assert_ne!(other.batch(Phase::Three.kinds(), 12).unwrap(), a1);
    }

    #[test]
    fn single_terrain_views_are_skipped() {
        let e = engine_with(
            vec![
                single("grass"),
                three_way(["concrete", "grass", "bush"]),
                single("bush"),
            ],
            ExampleConfig::default(),
        )
        .unwrap();
        for i in 0..20 {
            assert_eq!(e.example(0, i, &[DatasetKind::Real]).unwrap().scene, 1);
        }
        let e = engine_with(
            vec![single("grass"), single("bush")],
            ExampleConfig::default(),
        )
        .unwrap();
        let err = e.example(0, 0, &[DatasetKind::Real]).unwrap_err();
        assert!(err.to_string().contains("at least 2 terrains"), "{err}");
        // Kept on request: constant target 0, all pairs fill pairs.
        let e = engine_with(
            vec![single("grass"), single("bush")],
            ExampleConfig {
                min_terrains: 1,
                ..ExampleConfig::default()
            },
        )
        .unwrap();
        let ex = e.example(0, 0, &[DatasetKind::Real]).unwrap();
        assert!(ex.target.iter().all(|&t| t == 0.0));
        assert_eq!(ex.pairs.len(), 3);
    }

    #[test]
    fn context_size_follows_n_and_is_checked() {
        for n in 1..=MAX_PAIRS {
            let e = engine_with(
                vec![
                    three_way(["concrete", "grass", "bush"]),
                    three_way(["pebble_pavement", "mulch", "marble_rock"]),
                ],
                ExampleConfig {
                    pairs: n,
                    ..ExampleConfig::default()
                },
            )
            .unwrap();
            let ex = e.example(0, 0, &[DatasetKind::Real]).unwrap();
            assert_eq!(ex.context.len(), n);
            assert_eq!(ex.context.packed_shape(), (3 * n, 64, 32));
            let mut p = ex.pairs.clone();
            p.sort();
            p.dedup();
            assert_eq!(p.len(), n);
        }
        for n in [0, MAX_PAIRS + 1] {
            let err = engine_with(
                vec![three_way(["concrete", "grass", "bush"])],
                ExampleConfig {
                    pairs: n,
                    ..ExampleConfig::default()
                },
            )
            .unwrap_err();
            assert!(err.to_string().contains("outside 1..=8"), "{err}");
        }
    }

    #[test]
    fn unordered_terrain_is_rejected_by_name() {
        let err = engine_with(
            vec![three_way(["concrete", "lava", "bush"])],
            ExampleConfig::default(),
        )
        .unwrap_err();
        assert!(err.to_string().contains("lava"), "{err}");
    }

    #[test]
    fn example_set_round_trips_bit_exact() {
        let e = engine();
        let set = ExampleSet::generate(&e, Phase::Three.kinds(), 9, 123).unwrap();
        let dir = tempfile::tempdir().unwrap();
        set.write(dir.path()).unwrap();
        let back = ExampleSet::read(dir.path()).unwrap();
        assert_eq!(back, set);
        // Same seed, same files.
        let dir2 = tempfile::tempdir().unwrap();
        ExampleSet::generate(&e, Phase::Three.kinds(), 9, 123)
            .unwrap()
            .write(dir2.path())
            .unwrap();
        for f in [
            "index.json",
            "000004_bev.png",
            "000004_context.png",
            "000004_labels.png",
        ] {
            assert_eq!(
                std::fs::read(dir.path().join(f)).unwrap(),
                std::fs::read(dir2.path().join(f)).unwrap(),
                "{f}"
            );
        }
        std::fs::remove_file(dir.path().join("000002_labels.png")).unwrap();
        let err = ExampleSet::read(dir.path()).unwrap_err();
        assert!(err.to_string().contains("000002_labels.png"), "{err}");
    }

    #[test]
    fn kinds_and_phases_parse() {
        assert_eq!(
            "synthetic".parse::<DatasetKind>().unwrap(),
            DatasetKind::Synthetic
        );
        assert!("fake".parse::<DatasetKind>().is_err());
        assert_eq!(
            Phase::from_number(2).unwrap().kinds(),
            &[DatasetKind::Real, DatasetKind::Shuffled]
        );
        assert!(Phase::from_number(4).is_err());
    }
}
