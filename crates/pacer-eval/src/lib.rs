//! Evaluation of generated costmaps.
//!
//! - [`demo`]: the README's first command: one held-out campus view, a realistic and an
//!   inverted preference context, both costmaps and the A* paths on them (the paper's Fig. 5).
//! - The navigation benchmark of the paper's section VI (`pacer eval`, issue #5):
//!   - [`scenario`]: environments (seen campus / unseen novel worlds), hidden orderings,
//!     informative and uninformative contexts, start/goal pairs;
//!   - [`tiers`]: the low / medium / high tier rule, tier shares of a path, ground-truth costs;
//!   - [`method`]: the [`CostmapMethod`] trait every method implements, [`PacerMethod`];
//!   - [`baselines`]: the semantic classifier and STERLING as methods;
//!   - [`sim`]: the receding-horizon simulator (and the whole-map variant) and run scores;
//!   - `mre`: margin ranking error and NC1 per model and held-out dataset;
//!   - [`posterior`]: what a context alone implies about the costs (the context oracle row);
//!   - [`suite`]: suite sizes, the benchmark loop, the JSON rows;
//!   - [`report`]: the Markdown report (the paper's Tables I-V);
//!   - [`figures`]: executed paths over the world, realistic vs inverted.
//!
//! This crate sees models only through [`pacer_model::CostmapGenerator`] (and the network for
//! the ranking errors) and costmaps only as [`pacer_core::Costmap`].

pub mod baselines;
pub mod demo;
pub mod error;
pub mod figures;
pub mod method;
mod mre;
pub mod posterior;
pub mod report;
pub mod scenario;
pub mod sim;
pub mod suite;
pub mod tiers;

pub use error::{EvalError, Result};
pub use method::{CostmapMethod, Inference, PacerMethod, PreferenceSpec};
pub use suite::{run_suite, BenchmarkJson, SimMode, SuiteConfig, SuiteKind, SuiteOutput};
