//! Path planning on pacer costmaps.
//!
//! This crate owns:
//! - the planning objective ([`PlannerConfig`], [`Unknown`], [`path_cost`]): path length plus
//!   `lambda` x accumulated terrain cost, the paper's `||x_S - G|| + lambda J(Gamma)` for a path
//!   that reaches the goal;
//! - an A* planner on the 8-connected grid of a [`pacer_core::Costmap`] ([`Planner`], [`plan`]),
//!   written for speed on large maps and repeated replanning, and a D* Lite planner
//!   ([`IncrementalPlanner`]) that repairs its previous search when a receding-horizon caller
//!   replans towards the same goal;
//! - path overlays on costmap images ([`draw_path`]).
//!
//! It only sees costmaps: it never knows about burn, neural networks or how costs were
//! predicted, so it plans equally on predicted, ground-truth or hand-made maps.

mod astar;
mod coarse;
mod draw;
pub mod error;
mod incremental;
mod objective;
mod queue;

pub use astar::{plan, Plan, Planner, Region, SearchStats};
pub use draw::{draw_path, PathStyle};
pub use error::{Endpoint, PlanError};
pub use incremental::IncrementalPlanner;
pub use objective::{path_cost, path_length, PlannerConfig, Unknown, DEFAULT_LAMBDA, MAX_WEIGHT};
