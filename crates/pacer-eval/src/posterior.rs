//! What a preference context alone says about the costs of a world's terrains, and how far a
//! costmap is from it.
//!
//! The posterior mean cost of each terrain under a prior over orderings, given the context's
//! named pairs ([`posterior_costs`], computed in `pacer_data::posterior` and shared with the
//! posterior training target), is the best any costmap model can do with perfect recognition
//! of the terrains and a prior that matches its training data. It separates two causes of a
//! model's regret: the information its context carries (the suite's `context_oracle` row) and
//! how well the network reads the views and the context (the model's own row).
//!
//! [`view_gap`] measures a costmap's distance to that limit per pixel: the *posterior gap*,
//! the mean `|cost - context-oracle cost|` over a view's valid cells, which the suite reports
//! for every method row under the informative context.

pub use pacer_core::implied::linear_extension_costs;
use pacer_core::Costmap;
pub use pacer_data::posterior::{posterior_costs, OrderingPrior, MAX_TERRAINS};

use crate::tiers::TierMap;

/// Sum of per-cell `|cost - posterior cost|` and the number of cells summed.
///
/// Kept as a sum, not a mean, so views and runs pool by cell count: a view that sees
/// little ground weighs little.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GapSum {
    /// Sum of absolute differences.
    pub abs_sum: f64,
    /// Cells counted.
    pub cells: usize,
}

impl GapSum {
    /// Adds another sum.
    pub fn add(&mut self, other: GapSum) {
        self.abs_sum += other.abs_sum;
        self.cells += other.cells;
    }

    /// Mean absolute difference per cell; `None` when no cell was counted.
    pub fn mean(&self) -> Option<f64> {
        (self.cells > 0).then(|| self.abs_sum / self.cells as f64)
    }
}

/// The posterior gap of one view's costmap: `|map - posterior|` summed over the cells valid
/// both in the view and in `map`, where a cell's posterior cost is its true terrain's cost in
/// `posterior` (the context oracle's map, [`crate::suite::context_oracle_tiers`]).
///
/// `labels` and `valid` are the view's row-major labels and mask, of `map`'s size.
pub fn view_gap(map: &Costmap, labels: &[u16], valid: &[bool], posterior: &TierMap) -> GapSum {
    let mut gap = GapSum::default();
    for (((&c, &ok_map), &l), &ok_view) in map.costs().iter().zip(map.mask()).zip(labels).zip(valid)
    {
        if ok_map && ok_view {
            gap.abs_sum += f64::from((c - posterior.cost(l)).abs());
            gap.cells += 1;
        }
    }
    gap
}

#[cfg(test)]
mod tests {
    use super::*;
    use pacer_data::Ordering;

    /// A posterior map of three terrains (labels 1, 2, 3) costing 0, 0.5 and 1.
    fn three_terrains() -> TierMap {
        let ordering = Ordering::strict(["a", "b", "c"]).unwrap();
        let labels = [(1, "a", 0.0), (2, "b", 0.5), (3, "c", 1.0)]
            .into_iter()
            .map(|(l, n, c)| (l, (n.to_owned(), crate::tiers::Tier::Low, c)))
            .collect();
        TierMap { ordering, labels }
    }

    #[test]
    fn view_gap_is_zero_for_the_posterior_itself_and_an_offset_for_an_offset_map() {
        let post = three_terrains();
        // A 2 x 3 view; the last cell is outside the camera, the one before masked by the map.
        let labels = vec![1, 2, 3, 3, 1, 2];
        let valid = vec![true, true, true, true, true, false];
        let perfect: Vec<f32> = labels.iter().map(|&l| post.cost(l)).collect();
        let mut map_valid = vec![true; 6];
        map_valid[4] = false;
        let map = Costmap::new(2, 3, perfect.clone(), map_valid.clone()).unwrap();
        let gap = view_gap(&map, &labels, &valid, &post);
        assert_eq!(gap.cells, 4);
        assert_eq!(gap.mean(), Some(0.0));

        // Every counted cell off by 0.2 in either direction (costs stay in [0, 1]).
        let shifted: Vec<f32> = perfect
            .iter()
            .map(|&c| if c < 0.5 { c + 0.2 } else { c - 0.2 })
            .collect();
        let map = Costmap::new(2, 3, shifted, map_valid).unwrap();
        let gap = view_gap(&map, &labels, &valid, &post);
        assert_eq!(gap.cells, 4);
        assert!((gap.mean().unwrap() - 0.2).abs() < 1e-6, "{gap:?}");

        // A hand-computed mix: costs 0.1, 0.5, 0.6, 1.0 against 0, 0.5, 1, 1.
        let map = Costmap::new(
            2,
            3,
            vec![0.1, 0.5, 0.6, 1.0, 0.0, 0.0],
            vec![true, true, true, true, false, true],
        )
        .unwrap();
        let gap = view_gap(&map, &labels, &valid, &post);
        assert_eq!(gap.cells, 4);
        assert!((gap.mean().unwrap() - 0.5 / 4.0).abs() < 1e-6, "{gap:?}");

        let mut pooled = GapSum::default();
        assert_eq!(pooled.mean(), None);
        pooled.add(gap);
        pooled.add(GapSum {
            abs_sum: 0.5,
            cells: 1,
        });
        assert!((pooled.mean().unwrap() - 1.0 / 5.0).abs() < 1e-6);
    }

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| (*s).to_owned()).collect()
    }

    fn pair(a: &str, b: &str) -> (String, String) {
        (a.to_owned(), b.to_owned())
    }

    #[test]
    fn one_pair_of_three_by_hand() {
        // a before b: abc, acb, cab. a at 0, 0, 1; b at 1, 2, 2; c at 2, 1, 0 (of 2).
        let prior = OrderingPrior {
            families: vec![],
            uniform: 1.0,
        };
        let got = posterior_costs(&names(&["a", "b", "c"]), &[pair("a", "b")], &prior).unwrap();
        let want = [1.0 / 6.0, 5.0 / 6.0, 0.5];
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-12, "{got:?}");
        }
    }

    #[test]
    fn a_family_that_agrees_outweighs_the_uniform_part_by_its_likelihood() {
        // Realistic a > b > c (3 strict pairs), weight 1/2; uniform weight 1/2. Context (a, c):
        // realistic likelihood 1/3; uniform: 3 of 6 orderings agree, likelihood 1/3 each, so
        // its posterior is 1/2 * 1/2 * 1/3. The posterior is 2/3 realistic, 1/3 uniform.
        let realistic = Ordering::strict(["a", "b", "c"]).unwrap();
        let prior = OrderingPrior {
            families: vec![(0.5, realistic.clone()), (0.5, realistic.inverted())],
            uniform: 0.5,
        };
        let got = posterior_costs(&names(&["a", "b", "c"]), &[pair("a", "c")], &prior).unwrap();
        // Uniform extensions of a < c: abc, acb, bac -> a 1/6, b 1/2, c 5/6.
        let uni = [1.0 / 6.0, 0.5, 5.0 / 6.0];
        let real = [0.0, 0.5, 1.0];
        for i in 0..3 {
            let want = (2.0 * real[i] + uni[i]) / 3.0;
            assert!((got[i] - want).abs() < 1e-12, "{got:?}");
        }
    }

    #[test]
    fn a_repeated_pair_counts_once() {
        // Two terrains have one strict pair; a context of three repeats it.
        let realistic = Ordering::strict(["a", "b"]).unwrap();
        let prior = OrderingPrior {
            families: vec![
                (1.0 / 3.0, realistic.clone()),
                (1.0 / 6.0, realistic.inverted()),
            ],
            uniform: 0.5,
        };
        let world = names(&["a", "b"]);
        let once = posterior_costs(&world, &[pair("b", "a")], &prior).unwrap();
        let thrice = posterior_costs(&world, &vec![pair("b", "a"); 3], &prior).unwrap();
        assert_eq!(once, thrice);
        // Inverted (1/6) and the uniform orderings that agree (1/2 x 1/2) share the posterior:
        // b costs 0 under both, so 0 overall.
        assert_eq!(once, vec![1.0, 0.0]);
    }

    #[test]
    fn ties_and_terrains_outside_the_world() {
        // Family [a, (b c), d] restricted to {a, b, d}: a 0, b 0.5, d 1.
        let fam = Ordering::new(vec![names(&["a"]), names(&["b", "c"]), names(&["d"])]).unwrap();
        let prior = OrderingPrior {
            families: vec![(1.0, fam)],
            uniform: 0.0,
        };
        let world = names(&["d", "a", "b"]);
        // (b, x) names a terrain the world lacks and is ignored.
        let got = posterior_costs(&world, &[pair("a", "d"), pair("b", "x")], &prior).unwrap();
        assert_eq!(got, vec![1.0, 0.0, 0.5]);
        // A pair the only family contradicts leaves nothing.
        assert!(posterior_costs(&world, &[pair("d", "a")], &prior).is_err());
        // A cyclic context with a uniform part too: still nothing agrees.
        let prior = OrderingPrior {
            families: vec![],
            uniform: 1.0,
        };
        assert!(posterior_costs(&world, &[pair("a", "b"), pair("b", "a")], &prior).is_err());
        assert!(posterior_costs(&names(&["a", "a"]), &[], &prior).is_err());
    }
}
