//! [`PlanError`]: the one error type of `pacer-plan`.
//!
//! Every way a planning request can fail is a variant here, so callers (the CLI, the receding
//! horizon simulator) can report it on one line or react to it (e.g. an unreachable goal is an
//! expected outcome in a simulator, a bad configuration is a bug).

use pacer_core::Cell;

/// Which end of a planning request a problem is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endpoint {
    /// The start cell.
    Start,
    /// The goal cell.
    Goal,
}

impl std::fmt::Display for Endpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Endpoint::Start => "start",
            Endpoint::Goal => "goal",
        })
    }
}

/// Everything that can go wrong when planning.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// The start or goal is not inside the map.
    #[error("{which} (row {}, col {}) is outside the costmap of {width} x {height} (width x height): rows 0..{height}, cols 0..{width}", cell.0, cell.1)]
    OutOfMap {
        /// Start or goal.
        which: Endpoint,
        /// The offending cell.
        cell: Cell,
        /// Map rows.
        height: usize,
        /// Map columns.
        width: usize,
    },
    /// The start or goal is on a cell the robot may not enter (unknown, with
    /// [`Unknown::Impassable`](crate::Unknown::Impassable)).
    #[error("{which} ({}, {}) is on an impassable (unknown) cell", cell.0, cell.1)]
    Impassable {
        /// Start or goal.
        which: Endpoint,
        /// The offending cell.
        cell: Cell,
    },
    /// No 8-connected path of passable cells links start and goal.
    #[error("goal ({}, {}) is unreachable from start ({}, {})", goal.0, goal.1, start.0, start.1)]
    Unreachable {
        /// Start cell.
        start: Cell,
        /// Goal cell.
        goal: Cell,
    },
    /// The planner configuration is unusable (negative or non-finite lambda or prior cost).
    #[error("invalid planner configuration: {0}")]
    InvalidConfig(String),
    /// The start or goal is inside the map but outside the region the plan is confined to.
    #[error("{which} (row {}, col {}) is outside the planning region of {} x {} (width x height) at row {}, col {}", cell.0, cell.1, region.width, region.height, region.row0, region.col0)]
    OutOfRegion {
        /// Start or goal.
        which: Endpoint,
        /// The offending cell (map coordinates).
        cell: Cell,
        /// The region.
        region: crate::Region,
    },
    /// The planning region is empty or reaches past the map.
    #[error("planning region of {} x {} (width x height) at row {}, col {} is empty or leaves the costmap of {width} x {height}", region.width, region.height, region.row0, region.col0)]
    InvalidRegion {
        /// The region.
        region: crate::Region,
        /// Map rows.
        height: usize,
        /// Map columns.
        width: usize,
    },
    /// The map is too large for the planner's 32-bit cell coordinates.
    #[error("costmap of {width} x {height} (width x height) is too large to plan on")]
    TooLarge {
        /// Map rows.
        height: usize,
        /// Map columns.
        width: usize,
    },
}
