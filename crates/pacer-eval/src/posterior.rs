//! What a preference context alone says about the costs of a world's terrains: the posterior
//! mean cost of each terrain under a prior over orderings, given the context's named pairs.
//!
//! This is the best any costmap model can do with perfect recognition of the terrains and a
//! prior that matches its training data, so it separates two causes of a model's regret: the
//! information its context carries (this module, the suite's `context_oracle` row) and how
//! well the network reads the views and the context (the model's own row).
//!
//! The prior mixes *families* (fixed orderings with a weight each: the realistic ordering and
//! its inversion, as D_real and D_shuffled draw them) with a *uniform* weight spread over every
//! strict ordering of the terrains (the random permutations of D_shuffled and D_synthetic).
//! Costs are `H = (l-1)/(L-1)` over the world's terrains, as the ground truth's are. The
//! context's `k` distinct pairs are taken as drawn uniformly without replacement from the strict
//! pairs of the true ordering, so an ordering with `P` strict pairs that agrees with all of them
//! has likelihood `1 / C(P, k)` and any other has 0.
//!
//! The uniform part is exact without listing the `n!` orderings: the orderings that agree with
//! the pairs are the linear extensions of a partial order, counted per (terrain, position) by a
//! dynamic programme over subsets (`2^n n` steps; [`MAX_TERRAINS`] bounds `n`).

use pacer_data::Ordering;

use crate::error::{EvalError, Result};

/// Most terrains the exact uniform part handles (2^20 subsets).
pub const MAX_TERRAINS: usize = 20;

/// A prior over the orderings of a world's terrains.
#[derive(Debug, Clone, PartialEq)]
pub struct OrderingPrior {
    /// Fixed orderings and their prior weights (need not cover every terrain; each is
    /// restricted to the world's terrains, a terrain it lacks makes it impossible).
    pub families: Vec<(f64, Ordering)>,
    /// Prior weight of the uniform distribution over strict orderings.
    pub uniform: f64,
}

/// Posterior mean cost of each of `terrains` given the context `pairs` (preferred, other).
///
/// Pairs that name a terrain outside `terrains` are ignored (they constrain nothing here).
/// Fails on more than [`MAX_TERRAINS`] terrains, on a repeated terrain, and when no part of the
/// prior agrees with the pairs (e.g. a cyclic context with no uniform weight).
pub fn posterior_costs(
    terrains: &[String],
    pairs: &[(String, String)],
    prior: &OrderingPrior,
) -> Result<Vec<f64>> {
    let n = terrains.len();
    if n > MAX_TERRAINS {
        return Err(EvalError::Scenario(format!(
            "{n} terrains: the context posterior handles at most {MAX_TERRAINS}"
        )));
    }
    if (1..n).any(|i| terrains[..i].contains(&terrains[i])) {
        return Err(EvalError::Scenario("a terrain listed twice".into()));
    }
    let index = |t: &str| terrains.iter().position(|x| x == t);
    // A pair named twice says nothing new (a world of two terrains has one pair, which a
    // context of three repeats); counted twice it would make every ordering impossible.
    let mut pairs: Vec<(usize, usize)> = pairs
        .iter()
        .filter_map(|(a, b)| Some((index(a)?, index(b)?)))
        .collect();
    pairs.sort_unstable();
    pairs.dedup();
    let k = pairs.len();
    let mut weight_sum = 0.0;
    let mut cost_sum = vec![0.0; n];
    for (w, family) in &prior.families {
        let Some(o) = family.restrict(|t| terrains.iter().any(|x| x == t)) else {
            continue;
        };
        if *w <= 0.0 || o.num_terrains() != n {
            continue;
        }
        let agrees = pairs
            .iter()
            .all(|&(a, b)| o.compare(&terrains[a], &terrains[b]) == Some(std::cmp::Ordering::Less));
        if !agrees {
            continue;
        }
        let post = w / binomial(o.num_pairs(), k);
        weight_sum += post;
        for (sum, t) in cost_sum.iter_mut().zip(terrains) {
            *sum += post * f64::from(o.cost(t).unwrap_or(0.5));
        }
    }
    if prior.uniform > 0.0 && n > 0 {
        let (extensions, mean) = linear_extension_costs(n, &pairs);
        if extensions > 0.0 {
            let post = prior.uniform * extensions / factorial(n) / binomial(n * (n - 1) / 2, k);
            weight_sum += post;
            for (sum, m) in cost_sum.iter_mut().zip(&mean) {
                *sum += post * m;
            }
        }
    }
    if weight_sum <= 0.0 {
        return Err(EvalError::Scenario(
            "no ordering of the prior agrees with the context's pairs".into(),
        ));
    }
    Ok(cost_sum.into_iter().map(|s| s / weight_sum).collect())
}

/// Number of strict orderings of `n` items in which each `(a, b)` has `a` before `b`, and each
/// item's mean cost `position / (n - 1)` over them (0.5 each if there is none).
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

fn factorial(n: usize) -> f64 {
    (1..=n).map(|i| i as f64).product()
}

fn binomial(n: usize, k: usize) -> f64 {
    if k > n {
        return f64::INFINITY;
    }
    (0..k).map(|i| (n - i) as f64 / (i + 1) as f64).product()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| (*s).to_owned()).collect()
    }

    fn pair(a: &str, b: &str) -> (String, String) {
        (a.to_owned(), b.to_owned())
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
