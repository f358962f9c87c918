//! What a context's pairs say about the order of its terrains: the terrains it names (its
//! patches grouped by [`Patch::terrain`](crate::context::Patch::terrain)), the strict pairs
//! between them, and each named terrain's mean place in the orderings that agree with the
//! pairs ([`implied_costs`]).
//!
//! This is the context oracle's arithmetic (`pacer_eval::posterior`) without the world: a
//! deployed model does not know which other terrains the world holds, so the orderings range
//! over the named terrains plus a fixed number of unnamed ones, all equally likely a priori.
//! The structured readout of the match network (`pacer_model::readout`) costs a pixel that
//! matches a context patch by its terrain's implied cost, so the pairs, not the network's
//! appearance prior, decide the order of the terrains they name.

use crate::context::PreferenceContext;

/// Most terrains (named plus unnamed) [`implied_costs`] orders: its dynamic programme visits
/// `2^n` subsets.
pub const MAX_ORDERED: usize = 20;

/// The terrains a context names and the order its pairs put them in.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ContextGraph {
    /// Distinct terrains named.
    pub terrains: usize,
    /// The terrain of each patch in token order: pair `k`'s preferred patch at `2k`, its other
    /// patch at `2k + 1`.
    pub patch_terrain: Vec<usize>,
    /// `(preferred, other)` terrain indices, one per distinct strict pair.
    pub pairs: Vec<(usize, usize)>,
}

impl ContextGraph {
    /// Groups the patches of `ctx` by terrain name, in order of first appearance; a patch with
    /// no name is a terrain of its own.
    pub fn of(ctx: &PreferenceContext) -> Self {
        let names: Vec<Option<&str>> = ctx
            .pairs()
            .iter()
            .flat_map(|p| [p.preferred.terrain.as_deref(), p.other.terrain.as_deref()])
            .collect();
        Self::from_names(&names)
    }

    /// [`Self::of`] from the patch names in token order (`None`: unnamed).
    pub fn from_names(names: &[Option<&str>]) -> Self {
        // One entry per terrain: its name, or `None` for an unnamed patch, which no later
        // patch can match.
        let mut terrain_names: Vec<Option<&str>> = Vec::new();
        let mut patch_terrain = Vec::with_capacity(names.len());
        for name in names {
            let known = name.and_then(|n| terrain_names.iter().position(|t| *t == Some(n)));
            patch_terrain.push(known.unwrap_or_else(|| {
                terrain_names.push(*name);
                terrain_names.len() - 1
            }));
        }
        let terrains = terrain_names.len();
        let mut pairs: Vec<(usize, usize)> = patch_terrain
            .chunks_exact(2)
            .map(|p| (p[0], p[1]))
            .filter(|(a, b)| a != b)
            .collect();
        pairs.sort_unstable();
        pairs.dedup();
        ContextGraph {
            terrains,
            patch_terrain,
            pairs,
        }
    }
}

/// Each named terrain's mean cost `position / (N - 1)` over the strict orderings of the
/// `graph.terrains` named terrains and `unnamed` others that agree with every pair, all
/// orderings equally likely (the uniform part of the context oracle's prior). `N` is capped at
/// [`MAX_ORDERED`] by dropping unnamed terrains. A cyclic context (which loading refuses) or a
/// single terrain with no others gives 0.5 each.
pub fn implied_costs(graph: &ContextGraph, unnamed: usize) -> Vec<f32> {
    let named = graph.terrains.min(MAX_ORDERED);
    let n = (named + unnamed).min(MAX_ORDERED);
    if named == 0 {
        return Vec::new();
    }
    if n < 2 {
        return vec![0.5; graph.terrains];
    }
    let (count, mean) = linear_extension_costs(n, &ordered_pairs(graph, named));
    let mut out: Vec<f32> = mean[..named].iter().map(|&m| m as f32).collect();
    if count == 0.0 {
        out.iter_mut().for_each(|c| *c = 0.5);
    }
    out.resize(graph.terrains, 0.5);
    out
}

/// The share of the strict orderings of the named terrains and `unnamed` others (capped as
/// in [`implied_costs`]) that agree with every pair: the likelihood of the context's pairs
/// under equally likely orderings, up to the factor for drawing them.
pub fn agreeing_share(graph: &ContextGraph, unnamed: usize) -> f64 {
    let named = graph.terrains.min(MAX_ORDERED);
    let n = (named + unnamed).min(MAX_ORDERED);
    if n < 2 {
        return 1.0;
    }
    let (count, _) = linear_extension_costs(n, &ordered_pairs(graph, named));
    count / (1..=n).map(|i| i as f64).product::<f64>()
}

/// The pairs between the first `named` terrains (those [`MAX_ORDERED`] leaves in).
fn ordered_pairs(graph: &ContextGraph, named: usize) -> Vec<(usize, usize)> {
    graph
        .pairs
        .iter()
        .copied()
        .filter(|&(a, b)| a < named && b < named)
        .collect()
}

/// Number of strict orderings of `n` items in which each `(a, b)` has `a` before `b`, and each
/// item's mean cost `position / (n - 1)` over them (0.5 each if there is none).
///
/// The orderings that agree with the pairs are the linear extensions of a partial order; they
/// are counted per (item, position) by a dynamic programme over subsets (`2^n n` steps) rather
/// than listed (`n!`).
pub fn linear_extension_costs(n: usize, pairs: &[(usize, usize)]) -> (f64, Vec<f64>) {
    if n == 1 {
        return (1.0, vec![0.0]);
    }
    let full = (1usize << n) - 1;
    let mut preds = vec![0usize; n];
    for &(a, b) in pairs {
        preds[b] |= 1 << a;
    }
    // first[s]: orderings of the items of `s` as a prefix (every predecessor of an item inside
    // `s` comes before it); rest[s]: orderings of the other items after a prefix `s`.
    let mut first = vec![0.0f64; full + 1];
    first[0] = 1.0;
    for s in 0..=full {
        if first[s] == 0.0 {
            continue;
        }
        for (t, &p) in preds.iter().enumerate() {
            if s & (1 << t) == 0 && p & !s == 0 {
                first[s | (1 << t)] += first[s];
            }
        }
    }
    let mut rest = vec![0.0f64; full + 1];
    rest[full] = 1.0;
    for s in (0..full).rev() {
        let mut ways = 0.0;
        for (t, &p) in preds.iter().enumerate() {
            if s & (1 << t) == 0 && p & !s == 0 {
                ways += rest[s | (1 << t)];
            }
        }
        rest[s] = ways;
    }
    let total = first[full];
    if total == 0.0 {
        return (0.0, vec![0.5; n]);
    }
    let mut pos_sum = vec![0.0f64; n];
    for s in 0..full {
        if first[s] == 0.0 {
            continue;
        }
        let position = s.count_ones() as f64;
        for (t, &p) in preds.iter().enumerate() {
            if s & (1 << t) == 0 && p & !s == 0 {
                pos_sum[t] += position * first[s] * rest[s | (1 << t)];
            }
        }
    }
    let top = (n - 1) as f64;
    (total, pos_sum.iter().map(|p| p / total / top).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patches_group_by_name_and_unnamed_ones_stand_alone() {
        // (a > b), (b > c), (a > b) again, (x > None): a, b, c, x and one unnamed terrain.
        let g = ContextGraph::from_names(&[
            Some("a"),
            Some("b"),
            Some("b"),
            Some("c"),
            Some("a"),
            Some("b"),
            Some("x"),
            None,
        ]);
        assert_eq!(g.terrains, 5);
        assert_eq!(g.patch_terrain, vec![0, 1, 1, 2, 0, 1, 3, 4]);
        assert_eq!(g.pairs, vec![(0, 1), (1, 2), (3, 4)]);
        // Two unnamed patches are two terrains, never one.
        let g = ContextGraph::from_names(&[None, None]);
        assert_eq!((g.terrains, g.pairs.clone()), (2, vec![(0, 1)]));
    }

    #[test]
    fn implied_costs_by_hand() {
        // One pair, no other terrain: the preferred first, the other last.
        let g = ContextGraph::from_names(&[Some("a"), Some("b")]);
        assert_eq!(implied_costs(&g, 0), vec![0.0, 1.0]);
        // One pair among three: abc, acb, cab agree; a at 0, 0, 1 and b at 1, 2, 2 (of 2).
        let c = implied_costs(&g, 1);
        assert!((c[0] - 1.0 / 6.0).abs() < 1e-6 && (c[1] - 5.0 / 6.0).abs() < 1e-6);
        // A chain a > b > c alone: positions 0, 1, 2 exactly.
        let g = ContextGraph::from_names(&[Some("a"), Some("b"), Some("b"), Some("c")]);
        assert_eq!(implied_costs(&g, 0), vec![0.0, 0.5, 1.0]);
        // A cycle (refused by the loader) says nothing.
        let g = ContextGraph::from_names(&[Some("a"), Some("b"), Some("b"), Some("a")]);
        assert_eq!(implied_costs(&g, 2), vec![0.5, 0.5]);
    }

    #[test]
    fn agreeing_share_by_hand() {
        // One pair: half the orderings; a chain of three: one in six; a cycle: none.
        let g = ContextGraph::from_names(&[Some("a"), Some("b")]);
        assert!((agreeing_share(&g, 3) - 0.5).abs() < 1e-12);
        let g = ContextGraph::from_names(&[Some("a"), Some("b"), Some("b"), Some("c")]);
        assert!((agreeing_share(&g, 2) - 1.0 / 6.0).abs() < 1e-12);
        let g = ContextGraph::from_names(&[Some("a"), Some("b"), Some("b"), Some("a")]);
        assert_eq!(agreeing_share(&g, 0), 0.0);
    }

    /// Every permutation of `0..n`, by swapping (Heap's algorithm).
    fn permutations(n: usize) -> Vec<Vec<usize>> {
        fn go(k: usize, a: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
            if k <= 1 {
                out.push(a.clone());
                return;
            }
            for i in 0..k {
                go(k - 1, a, out);
                let j = if k.is_multiple_of(2) { i } else { 0 };
                a.swap(j, k - 1);
            }
        }
        let mut out = Vec::new();
        go(n, &mut (0..n).collect(), &mut out);
        out
    }

    #[test]
    fn extensions_match_listing_every_permutation() {
        let cases: Vec<(usize, Vec<(usize, usize)>)> = vec![
            (3, vec![(0, 1)]),
            (4, vec![(0, 1), (2, 1), (3, 0)]),
            (5, vec![(0, 4), (1, 4), (2, 3)]),
            (6, vec![(5, 0), (0, 1), (1, 2), (3, 4)]),
            (4, vec![(0, 1), (1, 0)]),
            (5, vec![]),
        ];
        for (n, pairs) in cases {
            let mut count = 0.0;
            let mut pos = vec![0.0; n];
            for order in permutations(n) {
                // order[p] = item at position p
                let mut at = vec![0; n];
                for (p, &t) in order.iter().enumerate() {
                    at[t] = p;
                }
                if pairs.iter().all(|&(a, b)| at[a] < at[b]) {
                    count += 1.0;
                    for t in 0..n {
                        pos[t] += at[t] as f64 / (n - 1) as f64;
                    }
                }
            }
            let (c, mean) = linear_extension_costs(n, &pairs);
            assert_eq!(c, count, "n {n} pairs {pairs:?}");
            for t in 0..n {
                let want = if count > 0.0 { pos[t] / count } else { 0.5 };
                assert!((mean[t] - want).abs() < 1e-12, "{t}: {} vs {want}", mean[t]);
            }
        }
    }

    #[test]
    fn implied_costs_match_listing_every_ordering() {
        // (names in token order, unnamed others)
        let cases: Vec<(Vec<&str>, usize)> = vec![
            (vec!["a", "b", "c", "d"], 2),
            (vec!["a", "b", "b", "c", "d", "c"], 1),
            (vec!["a", "b", "a", "c", "a", "d"], 3),
            (vec!["b", "a", "c", "a", "d", "e"], 0),
        ];
        for (names, unnamed) in cases {
            let named: Vec<Option<&str>> = names.iter().map(|n| Some(*n)).collect();
            let g = ContextGraph::from_names(&named);
            let n = g.terrains + unnamed;
            let (mut count, mut pos) = (0.0f64, vec![0.0f64; g.terrains]);
            for order in permutations(n) {
                let mut at = vec![0; n];
                for (p, &t) in order.iter().enumerate() {
                    at[t] = p;
                }
                if g.pairs.iter().all(|&(a, b)| at[a] < at[b]) {
                    count += 1.0;
                    for (t, s) in pos.iter_mut().enumerate() {
                        *s += at[t] as f64 / (n - 1) as f64;
                    }
                }
            }
            let got = implied_costs(&g, unnamed);
            for (t, g) in got.iter().enumerate() {
                let want = pos[t] / count;
                assert!(
                    (f64::from(*g) - want).abs() < 1e-6,
                    "{names:?} {t}: {g} vs {want}"
                );
            }
        }
    }
}
