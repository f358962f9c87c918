//! Evaluation of generated costmaps.
//!
//! - [`demo`]: the README's first command: one held-out campus view, a realistic and an
//!   inverted preference context, both costmaps and the A* paths on them (the paper's Fig. 5).
//!
//! The navigation benchmark of the paper's section VI (issue #5) will live here too. This
//! crate sees models only through [`pacer_model::CostmapGenerator`] and costmaps only as
//! [`pacer_core::Costmap`].

pub mod demo;
pub mod error;

pub use error::{EvalError, Result};
