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
//! - **implied target** ([`TargetRule::Implied`]): each terrain the context names costs its
//!   level in the order the context's own pairs imply ([`implied_costs`]); a terrain it does
//!   not name is placed by the hidden ordering between its nearest named neighbours. Consistent
//!   across views like the consistent target, but the named terrains' costs follow from the
//!   context alone, where under the consistent target a named terrain's place in a random
//!   ordering is not readable from a few pairs.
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
use crate::posterior::{posterior_costs, OrderingPrior};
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
    /// Levels of the order the context's own pairs imply (`target = "implied"`), see
    /// [`implied_costs`]: consistent across views like [`TargetRule::Context`], and inferable
    /// from the context for every terrain it names (under `Context` a named terrain's place in
    /// a random ordering of nine terrains is not, from a few pairs). Computed from the pairs the
    /// example was made with, so training must not drop pairs (`min_pairs = pairs`).
    Implied,
    /// The posterior mean of each terrain's consistent cost given the context's pairs, under
    /// the prior the batch's dataset mix draws orderings from (`target = "posterior"`):
    /// realistic with the mix's D_real share, inverted and uniformly random with D_shuffled's
    /// two parts, uniformly random with D_synthetic's ([`crate::posterior::posterior_costs`]
    /// over the example's ordered terrains). It is what the benchmark's context oracle costs a
    /// terrain by, and what a network trained on [`TargetRule::Context`] can at best learn in
    /// expectation; as a target it takes the draw of the hidden ordering out of the loss's
    /// noise. Like [`TargetRule::Implied`] it needs the example's pairs (`min_pairs = pairs`).
    Posterior,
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

mod engine;
mod set;
mod stream;
#[cfg(test)]
mod tests;

pub use engine::{choose_pairs, implied_costs, terrain_targets, ExampleEngine};
pub use set::{context_strip, ExampleSet};
pub use stream::{held_out_set, ExampleStream};
