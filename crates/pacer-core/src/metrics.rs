//! Ranking metrics of costmaps against targets (paper section VI-C), shared by training
//! (validation) and the benchmark.
//!
//! - *Margin ranking error* (MRE): over pairs of points with different target cost, 0 when the
//!   predicted costs are in the target's order, otherwise the absolute difference of the
//!   predicted costs; averaged over those pairs. It measures violations of the partial-ordering
//!   condition (NC2), weighted by how badly they are violated.
//! - *NC1 equivalence error*: mean absolute predicted difference over pairs with equal target
//!   cost (the equivalence condition NC1).
//! - *Spearman rank correlation* of two costmaps over their common valid pixels: how far one
//!   preference context reorders the terrain costs of another (realistic vs inverted should be
//!   strongly negative).

/// Both ranking metrics over one set of points, plus the pair counts they average over.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct RankingErrors {
    /// Margin ranking error (mean over unequal-target pairs; 0 when there are none).
    pub mre: f64,
    /// NC1 equivalence error (mean over equal-target pairs; 0 when there are none).
    pub nc1: f64,
    /// Number of pairs with different targets.
    pub unequal_pairs: u64,
    /// Number of pairs with equal targets.
    pub equal_pairs: u64,
}

impl RankingErrors {
    /// Combines two sets of pairs, weighting each mean by its pair count.
    pub fn merge(self, other: RankingErrors) -> RankingErrors {
        let wmean = |a: f64, na: u64, b: f64, nb: u64| {
            if na + nb == 0 {
                0.0
            } else {
                (a * na as f64 + b * nb as f64) / (na + nb) as f64
            }
        };
        RankingErrors {
            mre: wmean(self.mre, self.unequal_pairs, other.mre, other.unequal_pairs),
            nc1: wmean(self.nc1, self.equal_pairs, other.nc1, other.equal_pairs),
            unequal_pairs: self.unequal_pairs + other.unequal_pairs,
            equal_pairs: self.equal_pairs + other.equal_pairs,
        }
    }
}

/// Ranking errors over all pairs of the given points (`pred[i]`, `target[i]`).
///
/// Targets closer than `1e-6` count as equal. A pair ordered correctly needs a strict
/// predicted order; equal predictions for unequal targets are a violation of margin 0.
pub fn ranking_errors(pred: &[f32], target: &[f32]) -> RankingErrors {
    assert_eq!(pred.len(), target.len(), "pred and target lengths differ");
    let (mut mre_sum, mut nc1_sum) = (0.0f64, 0.0f64);
    let (mut n_uneq, mut n_eq) = (0u64, 0u64);
    for i in 0..pred.len() {
        for j in (i + 1)..pred.len() {
            let dt = f64::from(target[i]) - f64::from(target[j]);
            let dp = f64::from(pred[i]) - f64::from(pred[j]);
            if dt.abs() < 1e-6 {
                n_eq += 1;
                nc1_sum += dp.abs();
            } else {
                n_uneq += 1;
                if dt * dp <= 0.0 {
                    mre_sum += dp.abs();
                }
            }
        }
    }
    RankingErrors {
        mre: if n_uneq > 0 {
            mre_sum / n_uneq as f64
        } else {
            0.0
        },
        nc1: if n_eq > 0 { nc1_sum / n_eq as f64 } else { 0.0 },
        unequal_pairs: n_uneq,
        equal_pairs: n_eq,
    }
}

/// Fractional ranks (1-based; tied values share the mean of their ranks), the convention
/// that makes Spearman's rho the Pearson correlation of ranks.
fn fractional_ranks(v: &[f32]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut ranks = vec![0.0; v.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i + 1;
        while j < order.len() && v[order[j]] == v[order[i]] {
            j += 1;
        }
        // Positions i..j (0-based) hold equal values: ranks i+1..=j, mean (i + j + 1) / 2.
        let mean = (i + j + 1) as f64 / 2.0;
        for &k in &order[i..j] {
            ranks[k] = mean;
        }
        i = j;
    }
    ranks
}

fn pearson(a: &[f64], b: &[f64]) -> Option<f64> {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (&x, &y) in a.iter().zip(b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma) * (x - ma);
        sbb += (y - mb) * (y - mb);
    }
    (saa > 0.0 && sbb > 0.0).then(|| sab / (saa * sbb).sqrt())
}

/// Spearman's rank correlation of `a` and `b` (ties get fractional ranks); `None` with fewer
/// than two values or when either side is constant (the correlation is undefined).
pub fn spearman(a: &[f32], b: &[f32]) -> Option<f64> {
    assert_eq!(a.len(), b.len(), "spearman: lengths differ");
    if a.len() < 2 {
        return None;
    }
    pearson(&fractional_ranks(a), &fractional_ranks(b))
}

/// Spearman's rank correlation of two costmaps over the pixels valid in both.
pub fn costmap_spearman(a: &crate::Costmap, b: &crate::Costmap) -> Option<f64> {
    if a.height() != b.height() || a.width() != b.width() {
        return None;
    }
    let (mut va, mut vb) = (Vec::new(), Vec::new());
    for i in 0..a.height() * a.width() {
        if a.mask()[i] && b.mask()[i] {
            va.push(a.costs()[i]);
            vb.push(b.costs()[i]);
        }
    }
    spearman(&va, &vb)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_hand_computed_cases() {
        // Monotone maps give +-1 whatever the spacing.
        let s = spearman(&[0.1, 0.5, 0.9, 2.0], &[1.0, 2.0, 30.0, 31.0]).unwrap();
        assert!((s - 1.0).abs() < 1e-12);
        let s = spearman(&[0.1, 0.5, 0.9], &[3.0, 2.0, 1.0]).unwrap();
        assert!((s + 1.0).abs() < 1e-12);
        // No ties: rho = 1 - 6 sum d^2 / (n (n^2 - 1)); ranks a = 1,2,3,4, b = 2,1,4,3:
        // sum d^2 = 4, rho = 1 - 24/60 = 0.6.
        let s = spearman(&[1.0, 2.0, 3.0, 4.0], &[0.2, 0.1, 0.4, 0.3]).unwrap();
        assert!((s - 0.6).abs() < 1e-12, "{s}");
        // Ties: a ranks 1.5,1.5,3 ; b ranks 1,2,3 -> Pearson of those = sqrt(3)/2.
        let s = spearman(&[0.0, 0.0, 1.0], &[0.0, 0.5, 1.0]).unwrap();
        assert!((s - 3f64.sqrt() / 2.0).abs() < 1e-12, "{s}");
        assert_eq!(spearman(&[1.0, 1.0], &[0.0, 1.0]), None);
        assert_eq!(spearman(&[1.0], &[0.0]), None);
    }

    #[test]
    fn costmap_spearman_uses_pixels_valid_in_both() {
        let a = crate::Costmap::new(1, 4, vec![0.1, 0.2, 0.3, 0.9], vec![true; 4]).unwrap();
        // The last pixel would break the inversion but is masked in b.
        let b = crate::Costmap::new(
            1,
            4,
            vec![0.9, 0.5, 0.1, 0.95],
            vec![true, true, true, false],
        )
        .unwrap();
        let s = costmap_spearman(&a, &b).unwrap();
        assert!((s + 1.0).abs() < 1e-12, "{s}");
    }

    #[test]
    fn hand_computed_case() {
        // targets 0, 0, 1; preds 0.2, 0.5, 0.3
        // pairs: (0,1) equal: |0.2-0.5| = 0.3
        //        (0,2) 0<1 and 0.2<0.3: right -> 0
        //        (1,2) 0<1 but 0.5>0.3: wrong -> 0.2
        let e = ranking_errors(&[0.2, 0.5, 0.3], &[0.0, 0.0, 1.0]);
        assert_eq!((e.unequal_pairs, e.equal_pairs), (2, 1));
        assert!((e.mre - 0.1).abs() < 1e-6, "{e:?}");
        assert!((e.nc1 - 0.3).abs() < 1e-6, "{e:?}");
    }

    #[test]
    fn perfect_ranking_has_zero_error_and_ties_are_violations_of_margin_zero() {
        let e = ranking_errors(&[0.0, 0.5, 1.0], &[0.0, 0.5, 1.0]);
        assert_eq!(e.mre, 0.0);
        let e = ranking_errors(&[0.4, 0.4], &[0.0, 1.0]);
        assert_eq!((e.mre, e.unequal_pairs), (0.0, 1));
        let e = ranking_errors(&[0.9, 0.1], &[0.0, 1.0]);
        assert!((e.mre - 0.8).abs() < 1e-6);
    }

    #[test]
    fn merge_weights_by_pair_count() {
        let a = RankingErrors {
            mre: 1.0,
            nc1: 0.0,
            unequal_pairs: 1,
            equal_pairs: 0,
        };
        let b = RankingErrors {
            mre: 0.0,
            nc1: 0.5,
            unequal_pairs: 3,
            equal_pairs: 2,
        };
        let m = a.merge(b);
        assert!((m.mre - 0.25).abs() < 1e-12);
        assert!((m.nc1 - 0.5).abs() < 1e-12);
        assert_eq!((m.unequal_pairs, m.equal_pairs), (4, 2));
    }
}
