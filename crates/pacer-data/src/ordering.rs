//! Total orderings with ties over terrain names, and what they imply (paper section V-A):
//! the cost `H(tau_l) = (l-1)/(L-1)` of each terrain, the ordered pairs a preference context is
//! drawn from, random permutations (D_shuffled) and inversion.
//!
//! An [`Ordering`] is a list of tiers `tau_1 > tau_2 > ... > tau_L`; `tau_1` is the most
//! preferred (cheapest) tier and every terrain of a tier has the same cost. Ties are what make
//! the equivalence condition (NC1) trainable: two tied terrains get the same target cost and no
//! context pair between them.
//!
//! On disk (YAML or JSON) an ordering is a list whose items are a name (a tier of one) or a list
//! of names (a tie), most preferred first, e.g. `[concrete, [asphalt, red_brick], grass]`.

use std::collections::HashMap;

use rand::seq::SliceRandom;
use rand::Rng;
use serde::{Deserialize, Serialize};

use pacer_core::{TerrainGroup, TerrainMeta};

use crate::error::{DataError, Result};

/// A total ordering with ties over terrain names, most preferred tier first.
///
/// Invariants: at least one tier, no empty tier, no name twice.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "Vec<TierSpec>", into = "Vec<TierSpec>")]
pub struct Ordering {
    tiers: Vec<Vec<String>>,
}

/// One tier as written in a file: a bare name or a list of tied names.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(untagged)]
enum TierSpec {
    One(String),
    Many(Vec<String>),
}

impl TryFrom<Vec<TierSpec>> for Ordering {
    type Error = DataError;

    fn try_from(v: Vec<TierSpec>) -> Result<Self> {
        Ordering::new(
            v.into_iter()
                .map(|t| match t {
                    TierSpec::One(s) => vec![s],
                    TierSpec::Many(v) => v,
                })
                .collect(),
        )
    }
}

impl From<Ordering> for Vec<TierSpec> {
    fn from(o: Ordering) -> Self {
        o.tiers
            .into_iter()
            .map(|mut t| {
                if t.len() == 1 {
                    TierSpec::One(t.remove(0))
                } else {
                    TierSpec::Many(t)
                }
            })
            .collect()
    }
}

impl Ordering {
    /// Builds an ordering from tiers, most preferred first; fails on no tier, an empty tier or a
    /// name that appears twice.
    pub fn new(tiers: Vec<Vec<String>>) -> Result<Self> {
        if tiers.is_empty() {
            return Err(DataError::Ordering(
                "an ordering needs at least one tier".into(),
            ));
        }
        let mut seen = HashMap::new();
        for (l, tier) in tiers.iter().enumerate() {
            if tier.is_empty() {
                return Err(DataError::Ordering(format!("tier {} is empty", l + 1)));
            }
            for name in tier {
                if let Some(prev) = seen.insert(name.as_str(), l) {
                    return Err(DataError::Ordering(format!(
                        "terrain `{name}` appears twice (tiers {} and {})",
                        prev + 1,
                        l + 1
                    )));
                }
            }
        }
        Ok(Ordering { tiers })
    }

    /// A strict ordering (no ties): one tier per name, most preferred first.
    pub fn strict<S: Into<String>>(names: impl IntoIterator<Item = S>) -> Result<Self> {
        Ordering::new(names.into_iter().map(|n| vec![n.into()]).collect())
    }

    /// The realistic ordering of a group's classes from a `terrains.yaml` (its `tier`s; tied
    /// terrains in file order); an error if the group has no entry.
    pub fn realistic_of(meta: &TerrainMeta, group: TerrainGroup) -> Result<Self> {
        Ordering::new(meta.realistic_tiers(group)).map_err(|_| {
            DataError::Ordering(format!(
                "the terrain metadata ranks no {} class, so there is no realistic ordering of them",
                group.dir_name()
            ))
        })
    }

    /// The realistic ordering of the nine campus classes of the shipped `data/terrain`, used
    /// for D_real (its `terrains.yaml` says why):
    ///
    /// `concrete > {asphalt, red_brick, yellow_brick} > pebble_pavement > grass > mulch >
    /// marble_rock > bush` (7 tiers, 9 terrains, 33 ordered pairs).
    ///
    /// It extends the paper's example `concrete > pebble > grass > marble > bush`. For another
    /// terrain folder use [`Ordering::realistic_of`] with its library's metadata.
    pub fn realistic() -> Self {
        Ordering::realistic_of(TerrainMeta::shipped(), TerrainGroup::Campus)
            .unwrap_or_else(|e| unreachable!("the shipped terrains.yaml ranks campus classes: {e}"))
    }

    /// The tiers, most preferred first.
    pub fn tiers(&self) -> &[Vec<String>] {
        &self.tiers
    }

    /// Number of tiers L.
    pub fn num_tiers(&self) -> usize {
        self.tiers.len()
    }

    /// Every terrain, most preferred tier first (tier members in their stored order).
    pub fn terrains(&self) -> impl Iterator<Item = &str> {
        self.tiers.iter().flatten().map(String::as_str)
    }

    /// Number of terrains (over all tiers).
    pub fn num_terrains(&self) -> usize {
        self.tiers.iter().map(Vec::len).sum()
    }

    /// Whether `name` is ordered.
    pub fn contains(&self, name: &str) -> bool {
        self.tier_of(name).is_some()
    }

    /// 0-based tier of `name` (the paper's `l - 1`), `None` if not ordered.
    pub fn tier_of(&self, name: &str) -> Option<usize> {
        self.tiers.iter().position(|t| t.iter().any(|n| n == name))
    }

    /// `H(tau_l) = (l-1)/(L-1)` for the tier of `name`; `None` if not ordered.
    ///
    /// With a single tier (L = 1) every terrain costs 0: all terrains are equally preferred, and
    /// 0 is what the contrast stretch gives a constant map too.
    pub fn cost(&self, name: &str) -> Option<f32> {
        self.tier_of(name).map(|l| tier_cost(l, self.tiers.len()))
    }

    /// Compares two terrains: `Less` means `a` is preferred (cheaper), `Equal` a tie; `None` if
    /// either is not ordered.
    pub fn compare(&self, a: &str, b: &str) -> Option<std::cmp::Ordering> {
        Some(self.tier_of(a)?.cmp(&self.tier_of(b)?))
    }

    /// The ordering restricted to the terrains for which `keep` holds: absent terrains are
    /// dropped, then empty tiers, so the ranks close up. `None` if nothing is kept.
    ///
    /// This is the ordering a view's target is computed with: the view's terrains ranked among
    /// themselves.
    pub fn restrict(&self, mut keep: impl FnMut(&str) -> bool) -> Option<Ordering> {
        let tiers: Vec<Vec<String>> = self
            .tiers
            .iter()
            .map(|t| t.iter().filter(|n| keep(n)).cloned().collect::<Vec<_>>())
            .filter(|t| !t.is_empty())
            .collect();
        (!tiers.is_empty()).then_some(Ordering { tiers })
    }

    /// The reversed ordering: least preferred first. Its costs are `1 - H` and its pairs are
    /// this ordering's pairs swapped.
    pub fn inverted(&self) -> Ordering {
        let mut tiers = self.tiers.clone();
        tiers.reverse();
        Ordering { tiers }
    }

    /// Every ordered pair `(preferred, other)` with `tier(preferred) < tier(other)`: the pairs a
    /// preference context is drawn from. Tied terrains give no pair. Deterministic order: by the
    /// preferred terrain's position, then the other's.
    pub fn pairs(&self) -> Vec<(String, String)> {
        let mut out = Vec::with_capacity(self.num_pairs());
        for (l, tier) in self.tiers.iter().enumerate() {
            for a in tier {
                for b in self.tiers[l + 1..].iter().flatten() {
                    out.push((a.clone(), b.clone()));
                }
            }
        }
        out
    }

    /// Number of ordered pairs, `C(N, 2) - sum_l C(|tau_l|, 2)` for N terrains.
    pub fn num_pairs(&self) -> usize {
        let n = self.num_terrains();
        let ties: usize = self.tiers.iter().map(|t| t.len() * (t.len() - 1) / 2).sum();
        n * (n - 1) / 2 - ties
    }

    /// A uniformly random relabelling with the same tier sizes: the terrain names are shuffled
    /// and dealt into tiers of this ordering's sizes, so ties survive but which terrains tie
    /// changes. Used for D_shuffled and D_synthetic.
    pub fn shuffled<R: Rng + ?Sized>(&self, rng: &mut R) -> Ordering {
        let mut names: Vec<String> = self.terrains().map(str::to_owned).collect();
        names.shuffle(rng);
        let mut it = names.into_iter();
        let tiers = self
            .tiers
            .iter()
            .map(|t| it.by_ref().take(t.len()).collect())
            .collect();
        Ordering { tiers }
    }

    /// A uniformly random strict ordering (one terrain per tier) of this ordering's terrains:
    /// the paper's "randomly-permuted total ordering" for D_shuffled and D_synthetic. Unlike
    /// [`Self::shuffled`] it has no ties, so every relation between two terrains is one a
    /// context pair can state.
    pub fn permuted<R: Rng + ?Sized>(&self, rng: &mut R) -> Ordering {
        let mut names: Vec<String> = self.terrains().map(str::to_owned).collect();
        names.shuffle(rng);
        Ordering {
            tiers: names.into_iter().map(|n| vec![n]).collect(),
        }
    }

    /// The same ordering with terrain `from` renamed to `to` (D_synthetic: a replaced terrain
    /// takes the place of the one it covers). Fails if `from` is absent or `to` already present.
    pub fn substitute(&self, from: &str, to: &str) -> Result<Ordering> {
        if self.contains(to) {
            return Err(DataError::Ordering(format!(
                "cannot rename `{from}` to `{to}`: `{to}` is already ordered"
            )));
        }
        let mut found = false;
        let tiers = self
            .tiers
            .iter()
            .map(|t| {
                t.iter()
                    .map(|n| {
                        if n == from {
                            found = true;
                            to.to_owned()
                        } else {
                            n.clone()
                        }
                    })
                    .collect()
            })
            .collect();
        if !found {
            return Err(DataError::Ordering(format!(
                "cannot rename `{from}`: it is not ordered"
            )));
        }
        Ok(Ordering { tiers })
    }

    /// Loads an ordering from a YAML (or JSON) file, see the module docs for the format.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| pacer_core::CoreError::io(path, e))?;
        serde_yaml::from_str(&text).map_err(|e| {
            DataError::Core(pacer_core::CoreError::format(
                path,
                format!("not an ordering: {e}"),
            ))
        })
    }
}

impl std::fmt::Display for Ordering {
    /// `concrete > {asphalt, red_brick} > grass`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (l, t) in self.tiers.iter().enumerate() {
            if l > 0 {
                f.write_str(" > ")?;
            }
            if t.len() == 1 {
                f.write_str(&t[0])?;
            } else {
                write!(f, "{{{}}}", t.join(", "))?;
            }
        }
        Ok(())
    }
}

/// `H` of 0-based tier `l` among `num_tiers`: `l / (L - 1)`, 0 when `L <= 1`.
pub fn tier_cost(l: usize, num_tiers: usize) -> f32 {
    if num_tiers <= 1 {
        0.0
    } else {
        l as f32 / (num_tiers - 1) as f32
    }
}

/// Min-max stretch of `values` over the cells where `valid` holds, in place: the smallest valid
/// value becomes 0 and the largest 1. With fewer than two distinct valid values every valid cell
/// becomes 0 (nothing to contrast). Invalid cells are set to 0.
///
/// This is the "contrast-stretched to `[0, 1]` over the valid area" step of the authors' code.
/// Targets computed with [`Ordering::restrict`] already span `[0, 1]`, so it changes them only
/// when the full ordering's costs are used ([`crate::dataset::TargetRule::FullStretched`]).
pub fn contrast_stretch(values: &mut [f32], valid: &[bool]) {
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    for (&v, &ok) in values.iter().zip(valid) {
        if ok {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    let span = hi - lo;
    for (v, &ok) in values.iter_mut().zip(valid) {
        *v = if ok && span > 0.0 {
            ((*v - lo) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn o(tiers: &[&[&str]]) -> Ordering {
        Ordering::new(
            tiers
                .iter()
                .map(|t| t.iter().map(|s| s.to_string()).collect())
                .collect(),
        )
        .unwrap()
    }

    #[test]
    fn cost_formula_with_ties() {
        // 4 tiers: H = 0, 1/3, 2/3, 1; b and c tie.
        let ord = o(&[&["a"], &["b", "c"], &["d"], &["e"]]);
        assert_eq!(ord.num_tiers(), 4);
        assert_eq!(ord.cost("a"), Some(0.0));
        assert_eq!(ord.cost("b"), Some(1.0 / 3.0));
        assert_eq!(ord.cost("c"), Some(1.0 / 3.0));
        assert_eq!(ord.cost("d"), Some(2.0 / 3.0));
        assert_eq!(ord.cost("e"), Some(1.0));
        assert_eq!(ord.cost("zzz"), None);
        // L = 1: everything costs 0.
        let one = o(&[&["a", "b"]]);
        assert_eq!(one.cost("a"), Some(0.0));
        assert_eq!(one.cost("b"), Some(0.0));
    }

    #[test]
    fn realistic_ordering_follows_paper_example() {
        let r = Ordering::realistic();
        let paper = [
            "concrete",
            "pebble_pavement",
            "grass",
            "marble_rock",
            "bush",
        ];
        for w in paper.windows(2) {
            assert_eq!(
                r.compare(w[0], w[1]),
                Some(std::cmp::Ordering::Less),
                "{w:?}"
            );
        }
        assert_eq!(r.num_terrains(), 9);
        assert_eq!(r.num_pairs(), 33);
        assert_eq!(r.pairs().len(), 33);
        assert_eq!(r.cost("mulch"), Some(4.0 / 6.0));
        assert_eq!(
            r.to_string(),
            "concrete > {asphalt, red_brick, yellow_brick} > pebble_pavement > grass > mulch > marble_rock > bush"
        );
    }

    #[test]
    fn pairs_skip_ties_and_respect_order() {
        let ord = o(&[&["a"], &["b", "c"], &["d"]]);
        let pairs = ord.pairs();
        let expect: Vec<(String, String)> =
            [("a", "b"), ("a", "c"), ("a", "d"), ("b", "d"), ("c", "d")]
                .iter()
                .map(|(a, b)| (a.to_string(), b.to_string()))
                .collect();
        assert_eq!(pairs, expect);
        assert_eq!(ord.num_pairs(), 5);
    }

    #[test]
    fn restrict_closes_ranks() {
        let ord = o(&[&["a"], &["b", "c"], &["d"], &["e"]]);
        let r = ord.restrict(|n| n == "a" || n == "c" || n == "e").unwrap();
        assert_eq!(r, o(&[&["a"], &["c"], &["e"]]));
        assert_eq!(r.cost("c"), Some(0.5));
        assert!(ord.restrict(|_| false).is_none());
    }

    #[test]
    fn inversion_flips_costs_and_swaps_pairs() {
        let ord = o(&[&["a"], &["b", "c"], &["d"], &["e"]]);
        let inv = ord.inverted();
        for n in ord.terrains() {
            let (c, ci) = (ord.cost(n).unwrap(), inv.cost(n).unwrap());
            assert!((c + ci - 1.0).abs() < 1e-6, "{n}: {c} {ci}");
        }
        let mut swapped: Vec<_> = ord.pairs().into_iter().map(|(a, b)| (b, a)).collect();
        let mut got = inv.pairs();
        swapped.sort();
        got.sort();
        assert_eq!(got, swapped);
    }

    #[test]
    fn shuffle_keeps_profile_and_names_and_varies() {
        let r = Ordering::realistic();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut distinct = std::collections::HashSet::new();
        for _ in 0..20 {
            let s = r.shuffled(&mut rng);
            let sizes: Vec<_> = s.tiers().iter().map(Vec::len).collect();
            assert_eq!(sizes, vec![1, 3, 1, 1, 1, 1, 1]);
            let mut a: Vec<_> = s.terrains().collect();
            let mut b: Vec<_> = r.terrains().collect();
            a.sort();
            b.sort();
            assert_eq!(a, b);
            distinct.insert(s.to_string());
        }
        assert!(distinct.len() > 15, "{}", distinct.len());
    }

    #[test]
    fn permutation_is_strict_over_the_same_names() {
        let r = Ordering::realistic();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let p = r.permuted(&mut rng);
        assert_eq!(p.num_tiers(), 9);
        assert_eq!(p.num_pairs(), 36);
        let mut a: Vec<_> = p.terrains().collect();
        let mut b: Vec<_> = r.terrains().collect();
        a.sort();
        b.sort();
        assert_eq!(a, b);
        assert_ne!(p, r.permuted(&mut rng));
    }

    #[test]
    fn new_rejects_bad_tiers_and_substitute_checks_names() {
        assert!(Ordering::new(vec![]).is_err());
        assert!(Ordering::new(vec![vec![]]).is_err());
        let err = Ordering::new(vec![vec!["a".into()], vec!["a".into()]]).unwrap_err();
        assert!(err.to_string().contains("`a` appears twice"), "{err}");
        let ord = o(&[&["a"], &["b"]]);
        assert_eq!(ord.substitute("b", "x").unwrap(), o(&[&["a"], &["x"]]));
        assert!(ord.substitute("q", "x").is_err());
        assert!(ord.substitute("a", "b").is_err());
    }

    #[test]
    fn yaml_round_trip_with_ties() {
        let ord: Ordering =
            serde_yaml::from_str("[concrete, [asphalt, red_brick], grass]").unwrap();
        assert_eq!(
            ord,
            o(&[&["concrete"], &["asphalt", "red_brick"], &["grass"]])
        );
        let back: Ordering = serde_yaml::from_str(&serde_yaml::to_string(&ord).unwrap()).unwrap();
        assert_eq!(back, ord);
        assert!(serde_yaml::from_str::<Ordering>("[a, [b, a]]").is_err());
    }

    #[test]
    fn contrast_stretch_over_valid_area() {
        let mut v = vec![0.25, 0.5, 0.75, 9.0];
        contrast_stretch(&mut v, &[true, true, true, false]);
        assert_eq!(v, vec![0.0, 0.5, 1.0, 0.0]);
        let mut c = vec![0.4, 0.4, 0.1];
        contrast_stretch(&mut c, &[true, true, false]);
        assert_eq!(c, vec![0.0, 0.0, 0.0]);
    }
}
