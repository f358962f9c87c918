//! The demo scenario's data: the held-out campus world of a seed, its one view with at least
//! three terrains, the realistic preference context of that view, and the robot's start and
//! goal cells on it. `pacer demo`, the studio's "view from a world", the ROS tests and the
//! Python package's `pacer.demo_view` all take their view from here, so they show the same one.

use std::sync::Arc;

use pacer_core::{Cell, TerrainLibrary};

use crate::bank::BankConfig;
use crate::dataset::{ExampleConfig, ExampleEngine};
use crate::splits::TerrainSplits;
use crate::world_source::WorldSource;
use crate::{BevCamera, DataError, DatasetKind, Example, Ordering, Result};

/// First seed of demo worlds: far from training (0..) and validation (1 000 000..) seeds.
pub const DEMO_WORLD_SEED: u64 = 2_000_000;

/// Which demo view: the world of `seed` (`DEMO_WORLD_SEED + seed`), its side, and the
/// number of context pairs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DemoScene {
    /// Scenario seed (world layout and the view).
    pub seed: u64,
    /// Context pairs.
    pub pairs: usize,
    /// World side in pixels.
    pub world_size: usize,
}

impl Default for DemoScene {
    fn default() -> Self {
        DemoScene {
            seed: 0,
            pairs: 3,
            world_size: 1024,
        }
    }
}

/// The demo's view of the held-out world of `scene.seed` and its realistic context: the
/// D_real view (of the first 300) whose third-largest terrain covers the most pixels, so that
/// both contexts have three visible terrains to reorder.
pub fn demo_example(lib: &TerrainLibrary, scene: &DemoScene) -> Result<Example> {
    let engine = demo_engine(lib, scene)?;
    (0..300u64)
        .filter_map(|i| engine.example(scene.seed, i, &[DatasetKind::Real]).ok())
        .filter(|e| e.terrains.len() >= 3)
        .max_by_key(third_largest_share)
        .ok_or_else(|| DataError::Invalid("no view with three terrains in the demo world".into()))
}

/// The robot's cell (bottom centre, or the valid cell nearest to it) and the goal (the valid
/// cell nearest to the top centre), for a `height` x `width` validity mask; `None` when either
/// band has no valid cell.
pub fn bev_endpoints(valid: &[bool], height: usize, width: usize) -> Option<(Cell, Cell)> {
    let nearest = |target: (f64, f64), rows: std::ops::Range<usize>| -> Option<Cell> {
        rows.flat_map(|r| (0..width).map(move |c| (r, c)))
            .filter(|&(r, c)| valid[r * width + c])
            .min_by(|a, b| {
                let d =
                    |p: &Cell| (p.0 as f64 - target.0).powi(2) + (p.1 as f64 - target.1).powi(2);
                d(a).total_cmp(&d(b))
            })
    };
    let mid = width as f64 / 2.0;
    let start = nearest(((height - 1) as f64, mid), height.saturating_sub(8)..height)?;
    let goal = nearest((0.0, mid), 0..(height / 4).max(1))?;
    Some((start, goal))
}

fn demo_engine(lib: &TerrainLibrary, scene: &DemoScene) -> Result<Arc<ExampleEngine>> {
    let splits = TerrainSplits::new(lib);
    let cam = BevCamera::default();
    let source = WorldSource::generate(
        lib,
        &splits,
        1,
        scene.world_size,
        DEMO_WORLD_SEED + scene.seed,
        &cam,
    )?;
    let bank = BankConfig {
        per_terrain: 24,
        max_views: 600,
        ..BankConfig::default()
    };
    let ex = ExampleConfig {
        pairs: scene.pairs,
        realistic: Ordering::realistic_of(&lib.meta, pacer_core::TerrainGroup::Campus)?,
        ..ExampleConfig::default()
    };
    Ok(Arc::new(ExampleEngine::build(
        Arc::new(source),
        &[],
        ex,
        &bank,
        DEMO_WORLD_SEED + scene.seed,
    )?))
}

/// Pixel count of the third most common terrain of a view (0 with fewer than three).
fn third_largest_share(e: &Example) -> usize {
    let mut counts = vec![0usize; e.terrains.len()];
    for (&l, &v) in e.labels.iter().zip(&e.valid) {
        if v {
            if let Some(c) = counts.get_mut(l as usize) {
                *c += 1;
            }
        }
    }
    counts.sort_unstable_by(|a, b| b.cmp(a));
    counts.get(2).copied().unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_are_valid_bottom_and_top_cells() {
        let (h, w) = (10, 8);
        let mut valid = vec![true; h * w];
        valid[(h - 1) * w + 4] = false; // bottom centre masked
        let (s, g) = bev_endpoints(&valid, h, w).unwrap();
        assert!(valid[s.0 * w + s.1] && valid[g.0 * w + g.1]);
        // The nearest valid cells to the masked bottom centre (9, 4) are one cell away.
        let d2 = (s.0 as i64 - 9).pow(2) + (s.1 as i64 - 4).pow(2);
        assert_eq!(d2, 1, "{s:?}");
        assert_eq!(g, (0, 4));
        assert!(bev_endpoints(&vec![false; h * w], h, w).is_none());
    }
}
