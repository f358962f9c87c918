//! The posterior mean cost of each of a world's terrains under a prior over orderings, given
//! a context's named pairs: what a context alone says about the costs.
//!
//! The prior mixes *families* (fixed orderings with a weight each: the realistic ordering and
//! its inversion, as D_real and D_shuffled draw them) with a *uniform* weight spread over every
//! strict ordering of the terrains (the random permutations of D_shuffled and D_synthetic).
//! Costs are `H = (l-1)/(L-1)` over the terrains, as the ground truth's are. The context's `k`
//! distinct pairs are taken as drawn uniformly without replacement from the strict pairs of
//! the true ordering, so an ordering with `P` strict pairs that agrees with all of them has
//! likelihood `1 / C(P, k)` and any other has 0.
//!
//! The uniform part is exact without listing the `n!` orderings: the orderings that agree with
//! the pairs are the linear extensions of a partial order, counted per (terrain, position) by
//! [`pacer_core::implied::linear_extension_costs`] (`2^n n` steps; [`MAX_TERRAINS`] bounds
//! `n`). The benchmark's context oracle (`pacer_eval::suite`) and the posterior training
//! target ([`crate::dataset::TargetRule::Posterior`]) both compute it here.

use pacer_core::implied::linear_extension_costs;

use crate::error::{DataError, Result};
use crate::Ordering;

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
        return Err(DataError::Invalid(format!(
            "{n} terrains: the context posterior handles at most {MAX_TERRAINS}"
        )));
    }
    if (1..n).any(|i| terrains[..i].contains(&terrains[i])) {
        return Err(DataError::Invalid("a terrain listed twice".into()));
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
        return Err(DataError::Invalid(
            "no ordering of the prior agrees with the context's pairs".into(),
        ));
    }
    Ok(cost_sum.into_iter().map(|s| s / weight_sum).collect())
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
