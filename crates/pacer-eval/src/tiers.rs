//! Cost tiers of the benchmark (paper section VI: "a low, medium and high cost ... based on a
//! hidden total ordering of all the terrains which appear in the environment") and the path
//! metrics built on them: tier shares of a path's length and the ground-truth costmap.
//!
//! # The tier rule
//!
//! The hidden ordering is first restricted to the terrains present in the world
//! ([`Ordering::restrict`]), which leaves `L` levels (a level is a group of tied terrains).
//! Level `l` (0 = most preferred) goes to the third of the ordering that contains its centre:
//!
//! `tier(l) = floor(3 (l + 1/2) / L)`: 0 = low, 1 = medium, 2 = high.
//!
//! Ties are never split (a level is wholly in one tier). Uneven counts put the extra levels in
//! the middle first, then symmetrically at both ends: L = 2 gives low/high, L = 4 gives
//! 1/2/1 levels, L = 5 gives 2/1/2, L = 7 gives 2/3/2 (the campus realistic ordering: low =
//! concrete and {asphalt, red_brick, yellow_brick}; medium = pebble_pavement, grass, mulch;
//! high = marble_rock, bush). `3 (l + 1/2) / L` is never an integer, so reversing the ordering
//! maps every low terrain to high and back exactly: inverted preferences swap the low and high
//! tiers and keep the medium one. A world whose terrains are all tied (L = 1) is all medium.
//!
//! The ground-truth cost of a terrain is its training target, `H = l / (L - 1)` of the same
//! restricted ordering ([`Ordering::cost`]).

use std::collections::BTreeMap;

use pacer_core::{Cell, Costmap};
use pacer_data::{Ordering, World};
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};

/// A cost tier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Tier {
    /// The cheapest third of the ordering.
    Low,
    /// The middle third.
    Medium,
    /// The costliest third.
    High,
}

impl Tier {
    /// The three tiers, cheapest first.
    pub const ALL: [Tier; 3] = [Tier::Low, Tier::Medium, Tier::High];

    /// 0, 1, 2.
    pub fn index(self) -> usize {
        self as usize
    }

    /// `low`, `medium`, `high`.
    pub fn name(self) -> &'static str {
        match self {
            Tier::Low => "low",
            Tier::Medium => "medium",
            Tier::High => "high",
        }
    }
}

/// Tier of 0-based level `level` of `levels`, see the module docs.
pub fn tier_of_level(level: usize, levels: usize) -> Tier {
    let levels = levels.max(1);
    // floor(3 (l + 1/2) / L) in integers: floor((6 l + 3) / (2 L)).
    match (6 * level + 3) / (2 * levels) {
        0 => Tier::Low,
        1 => Tier::Medium,
        _ => Tier::High,
    }
}

/// Tier and ground-truth cost of every label of one world under one hidden ordering.
#[derive(Debug, Clone, PartialEq)]
pub struct TierMap {
    /// The hidden ordering restricted to the world's terrains.
    pub ordering: Ordering,
    /// Label -> (terrain name, tier, cost).
    pub labels: BTreeMap<u16, (String, Tier, f32)>,
}

impl TierMap {
    /// Tiers of the `(label, name)` terrains of a world under `ordering`; fails if a terrain
    /// of the world is not ordered.
    pub fn new(terrains: &[(u16, String)], ordering: &Ordering) -> Result<Self> {
        if let Some((_, missing)) = terrains.iter().find(|(_, n)| !ordering.contains(n)) {
            return Err(EvalError::Scenario(format!(
                "terrain `{missing}` of the world is not in the hidden ordering {ordering} \
                 (pass an ordering that covers it: `pacer eval --seen-ordering` or `--unseen-ordering`)"
            )));
        }
        let restricted = ordering
            .restrict(|n| terrains.iter().any(|(_, t)| t == n))
            .ok_or_else(|| EvalError::Scenario("a world without terrains".into()))?;
        let levels = restricted.num_tiers();
        let mut labels = BTreeMap::new();
        for (label, name) in terrains {
            let level = restricted.tier_of(name).unwrap_or(0);
            let cost = restricted.cost(name).unwrap_or(0.0);
            labels.insert(*label, (name.clone(), tier_of_level(level, levels), cost));
        }
        Ok(TierMap {
            ordering: restricted,
            labels,
        })
    }

    /// Tiers of a world's legend under `ordering`.
    pub fn for_world(world: &World, ordering: &Ordering) -> Result<Self> {
        let terrains: Vec<(u16, String)> = world
            .legend
            .entries
            .iter()
            .map(|e| (e.index, e.name.clone()))
            .collect();
        TierMap::new(&terrains, ordering)
    }

    /// Tier of a label (`Medium` for a label the map does not know, which `World::new`
    /// rules out for the labels of a world).
    pub fn tier(&self, label: u16) -> Tier {
        self.labels.get(&label).map_or(Tier::Medium, |t| t.1)
    }

    /// Ground-truth cost of a label.
    pub fn cost(&self, label: u16) -> f32 {
        self.labels.get(&label).map_or(0.5, |t| t.2)
    }

    /// Terrain names of each tier, cheapest tier first.
    pub fn names_by_tier(&self) -> [Vec<String>; 3] {
        let mut out: [Vec<String>; 3] = Default::default();
        for (name, tier, _) in self.labels.values() {
            if !out[tier.index()].contains(name) {
                out[tier.index()].push(name.clone());
            }
        }
        out
    }
}

/// The ground-truth costmap of a row-major label grid: every cell valid, cost from `tiers`.
pub fn ground_truth_costmap(
    labels: &[u16],
    height: usize,
    width: usize,
    tiers: &TierMap,
    resolution: f32,
) -> Result<Costmap> {
    let cost = labels.iter().map(|&l| tiers.cost(l)).collect();
    Ok(Costmap::new(height, width, cost, vec![true; labels.len()])?
        .with_geometry(resolution, [0.0, 0.0]))
}

/// Share of a path's length on each tier, `[low, medium, high]`, summing to 1.
///
/// Each step's length (1 straight, sqrt 2 diagonal, Euclidean otherwise) is split half to the
/// tier of each of its two cells. A path of zero length counts wholly on its first cell's
/// tier; an empty path gives all zeros.
pub fn tier_shares(path: &[Cell], tier_of: impl Fn(Cell) -> Tier) -> [f64; 3] {
    let mut acc = [0.0f64; 3];
    for w in path.windows(2) {
        let len = pacer_plan::path_length(w);
        acc[tier_of(w[0]).index()] += 0.5 * len;
        acc[tier_of(w[1]).index()] += 0.5 * len;
    }
    let total: f64 = acc.iter().sum();
    if total > 0.0 {
        acc.map(|a| a / total)
    } else if let Some(&c) = path.first() {
        let mut one = [0.0; 3];
        one[tier_of(c).index()] = 1.0;
        one
    } else {
        acc
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tier_rule_is_thirds_with_symmetric_rounding() {
        let tiers =
            |l: usize| -> Vec<usize> { (0..l).map(|i| tier_of_level(i, l).index()).collect() };
        assert_eq!(tiers(1), vec![1]);
        assert_eq!(tiers(2), vec![0, 2]);
        assert_eq!(tiers(3), vec![0, 1, 2]);
        assert_eq!(tiers(4), vec![0, 1, 1, 2]);
        assert_eq!(tiers(5), vec![0, 0, 1, 2, 2]);
        assert_eq!(tiers(7), vec![0, 0, 1, 1, 1, 2, 2]);
        assert_eq!(tiers(9), vec![0, 0, 0, 1, 1, 1, 2, 2, 2]);
        // Inversion swaps low and high exactly, for every L.
        for l in 1..40 {
            for i in 0..l {
                assert_eq!(
                    tier_of_level(i, l).index(),
                    2 - tier_of_level(l - 1 - i, l).index(),
                    "L = {l}, level {i}"
                );
            }
        }
    }

    #[test]
    fn realistic_campus_tiers_and_ties() {
        let names = [
            "asphalt",
            "bush",
            "concrete",
            "grass",
            "marble_rock",
            "mulch",
            "pebble_pavement",
            "red_brick",
            "yellow_brick",
        ];
        let terrains: Vec<(u16, String)> = names
            .iter()
            .enumerate()
            .map(|(i, n)| (i as u16, n.to_string()))
            .collect();
        let t = TierMap::new(&terrains, &Ordering::realistic()).unwrap();
        let by = t.names_by_tier();
        let sorted = |v: &Vec<String>| {
            let mut v = v.clone();
            v.sort();
            v
        };
        assert_eq!(
            sorted(&by[0]),
            vec!["asphalt", "concrete", "red_brick", "yellow_brick"]
        );
        assert_eq!(sorted(&by[1]), vec!["grass", "mulch", "pebble_pavement"]);
        assert_eq!(sorted(&by[2]), vec!["bush", "marble_rock"]);
        let inv = TierMap::new(&terrains, &Ordering::realistic().inverted()).unwrap();
        assert_eq!(sorted(&inv.names_by_tier()[2]), sorted(&by[0]));
        assert_eq!(t.cost(2), 0.0);
        assert_eq!(t.cost(1), 1.0);
        // Restriction: a world of concrete, grass and bush has three levels.
        let small = vec![
            (0, "concrete".to_string()),
            (1, "grass".into()),
            (2, "bush".into()),
        ];
        let s = TierMap::new(&small, &Ordering::realistic()).unwrap();
        assert_eq!(
            [s.tier(0), s.tier(1), s.tier(2)],
            [Tier::Low, Tier::Medium, Tier::High]
        );
        assert_eq!(s.cost(1), 0.5);
        assert!(TierMap::new(&[(0, "lava".into())], &Ordering::realistic()).is_err());
    }

    #[test]
    fn shares_split_each_step_between_its_cells() {
        // Cells in column < 2 are low, column 2 medium, column > 2 high.
        let tier = |c: Cell| match c.1 {
            0 | 1 => Tier::Low,
            2 => Tier::Medium,
            _ => Tier::High,
        };
        let path: Vec<Cell> = (0..5).map(|c| (0, c)).collect();
        // Steps 0-1 (low), 1-2 (half low, half medium), 2-3 (half medium, half high), 3-4 high.
        let s = tier_shares(&path, tier);
        assert!((s[0] - 1.5 / 4.0).abs() < 1e-12);
        assert!((s[1] - 1.0 / 4.0).abs() < 1e-12);
        assert!((s[2] - 1.5 / 4.0).abs() < 1e-12);
        assert!((s.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert_eq!(tier_shares(&[(0, 3)], tier), [0.0, 0.0, 1.0]);
        assert_eq!(tier_shares(&[], tier), [0.0, 0.0, 0.0]);
    }
}
