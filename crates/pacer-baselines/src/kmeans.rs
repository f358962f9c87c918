//! k-means (k-means++ seeding, Lloyd iterations, best of several restarts) and the
//! silhouette score used to choose k, as STERLING does on its representations.
//!
//! Written here rather than taken from `linfa-clustering`: the data is small (a few hundred
//! 64-d points per preference), the whole thing is ~150 lines, and owning it keeps every
//! random choice on our seeded ChaCha streams (bit-for-bit reproducible for a seed on any
//! machine) without pulling `ndarray`-based linfa crates into the workspace. The tests check
//! it against exhaustive search on small data.
//!
//! Distances are Euclidean, accumulated in f64. Ties (equal distances) go to the lower cluster
//! index, so results do not depend on floating-point luck beyond the data itself.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::error::{BaselineError, Result};

/// A k-means solution.
#[derive(Debug, Clone, PartialEq)]
pub struct KMeans {
    /// `k` centroids.
    pub centroids: Vec<Vec<f32>>,
    /// Cluster of each point.
    pub assignment: Vec<usize>,
    /// Sum of squared distances of the points to their centroids.
    pub inertia: f64,
}

fn dist2(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let d = f64::from(*x) - f64::from(*y);
            d * d
        })
        .sum()
}

fn check(points: &[Vec<f32>], k: usize) -> Result<usize> {
    let dim = points.first().map_or(0, Vec::len);
    if k == 0 || points.len() < k {
        return Err(BaselineError::Input(format!(
            "k-means with k = {k} on {} points",
            points.len()
        )));
    }
    if dim == 0 || points.iter().any(|p| p.len() != dim) {
        return Err(BaselineError::Input(
            "k-means points must share one non-zero dimension".into(),
        ));
    }
    if points.iter().flatten().any(|v| !v.is_finite()) {
        return Err(BaselineError::Input("k-means points must be finite".into()));
    }
    Ok(dim)
}

/// k-means++ seeding: the first centre uniformly, each next one with probability
/// proportional to the squared distance to the nearest centre chosen so far.
fn seed_centres(points: &[Vec<f32>], k: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f32>> {
    let n = points.len();
    let mut centres = vec![points[rng.random_range(0..n)].clone()];
    let mut d2: Vec<f64> = points.iter().map(|p| dist2(p, &centres[0])).collect();
    while centres.len() < k {
        let total: f64 = d2.iter().sum();
        let pick = if total > 0.0 {
            let mut r = rng.random::<f64>() * total;
            let mut idx = n - 1;
            for (i, &d) in d2.iter().enumerate() {
                if r < d {
                    idx = i;
                    break;
                }
                r -= d;
            }
            idx
        } else {
            // Every point coincides with a centre already: any point will do.
            rng.random_range(0..n)
        };
        centres.push(points[pick].clone());
        for (i, p) in points.iter().enumerate() {
            d2[i] = d2[i].min(dist2(p, &centres[centres.len() - 1]));
        }
    }
    centres
}

fn nearest(p: &[f32], centres: &[Vec<f32>]) -> (usize, f64) {
    let mut best = (0, f64::INFINITY);
    for (c, centre) in centres.iter().enumerate() {
        let d = dist2(p, centre);
        if d < best.1 {
            best = (c, d);
        }
    }
    best
}

/// Lloyd iterations from `centres` until no point changes cluster (or 300 rounds). An empty
/// cluster is re-seeded at the point farthest from its centre.
fn lloyd(points: &[Vec<f32>], mut centres: Vec<Vec<f32>>, dim: usize) -> KMeans {
    let k = centres.len();
    let mut assignment = vec![usize::MAX; points.len()];
    for _ in 0..300 {
        let mut changed = false;
        for (i, p) in points.iter().enumerate() {
            let (c, _) = nearest(p, &centres);
            if assignment[i] != c {
                assignment[i] = c;
                changed = true;
            }
        }
        let mut sums = vec![vec![0.0f64; dim]; k];
        let mut counts = vec![0usize; k];
        for (p, &c) in points.iter().zip(&assignment) {
            counts[c] += 1;
            for (s, v) in sums[c].iter_mut().zip(p) {
                *s += f64::from(*v);
            }
        }
        for c in 0..k {
            if counts[c] == 0 {
                let far = points
                    .iter()
                    .enumerate()
                    .map(|(i, p)| (i, dist2(p, &centres[assignment[i]])))
                    .fold((0, -1.0), |a, b| if b.1 > a.1 { b } else { a })
                    .0;
                centres[c] = points[far].clone();
                assignment[far] = c;
                changed = true;
            } else {
                centres[c] = sums[c]
                    .iter()
                    .map(|s| (s / counts[c] as f64) as f32)
                    .collect();
            }
        }
        if !changed {
            break;
        }
    }
    let inertia = points
        .iter()
        .zip(&assignment)
        .map(|(p, &c)| dist2(p, &centres[c]))
        .sum();
    KMeans {
        centroids: centres,
        assignment,
        inertia,
    }
}

/// k-means with `restarts` k-means++ starts (at least one), keeping the lowest inertia;
/// restart `r` draws from `derive_rng(seed, _, r)`.
pub fn kmeans(points: &[Vec<f32>], k: usize, restarts: usize, seed: u64) -> Result<KMeans> {
    let dim = check(points, k)?;
    let mut best: Option<KMeans> = None;
    for r in 0..restarts.max(1) {
        let mut rng = pacer_data::source::derive_rng(seed, 0x6b6d_0001 ^ k as u64, r as u64);
        let sol = lloyd(points, seed_centres(points, k, &mut rng), dim);
        if best.as_ref().is_none_or(|b| sol.inertia < b.inertia) {
            best = Some(sol);
        }
    }
    best.ok_or_else(|| BaselineError::Input("k-means ran no restart".into()))
}

/// Mean silhouette coefficient of a clustering (Rousseeuw 1987, as scikit-learn computes
/// it): for point i with mean distance `a` to the rest of its cluster and smallest mean
/// distance `b` to another cluster, `s = (b - a) / max(a, b)`; points alone in their cluster
/// score 0. In `[-1, 1]`; higher is better separated. Needs at least 2 clusters in use.
pub fn silhouette(points: &[Vec<f32>], assignment: &[usize]) -> Result<f64> {
    let n = points.len();
    if n == 0 || assignment.len() != n {
        return Err(BaselineError::Input(format!(
            "silhouette of {n} points with {} labels",
            assignment.len()
        )));
    }
    let k = assignment.iter().max().map_or(0, |m| m + 1);
    let mut sizes = vec![0usize; k];
    for &c in assignment {
        sizes[c] += 1;
    }
    if sizes.iter().filter(|&&s| s > 0).count() < 2 {
        return Err(BaselineError::Input(
            "silhouette needs at least two non-empty clusters".into(),
        ));
    }
    let mut total = 0.0;
    for i in 0..n {
        let ci = assignment[i];
        if sizes[ci] <= 1 {
            continue;
        }
        let mut sums = vec![0.0f64; k];
        for j in 0..n {
            if j != i {
                sums[assignment[j]] += dist2(&points[i], &points[j]).sqrt();
            }
        }
        let a = sums[ci] / (sizes[ci] - 1) as f64;
        let b = (0..k)
            .filter(|&c| c != ci && sizes[c] > 0)
            .map(|c| sums[c] / sizes[c] as f64)
            .fold(f64::INFINITY, f64::min);
        let m = a.max(b);
        if m > 0.0 {
            total += (b - a) / m;
        }
    }
    Ok(total / n as f64)
}

/// The k in `k_min..=k_max` (clamped to `2..=n-1`) whose k-means solution has the highest
/// silhouette (ties: the smaller k), with that solution and every `(k, score)` tried. With
/// fewer than 3 points, or when every point is the same, the single cluster is returned with
/// score 0.
pub fn choose_k(
    points: &[Vec<f32>],
    k_min: usize,
    k_max: usize,
    restarts: usize,
    seed: u64,
) -> Result<(KMeans, Vec<(usize, f64)>)> {
    check(points, 1)?;
    let n = points.len();
    let hi = k_max.min(n.saturating_sub(1));
    let lo = k_min.max(2);
    let distinct = points.iter().any(|p| p != &points[0]);
    if lo > hi || !distinct {
        return Ok((kmeans(points, 1, 1, seed)?, Vec::new()));
    }
    let mut best: Option<(KMeans, f64)> = None;
    let mut scores = Vec::new();
    for k in lo..=hi {
        let sol = kmeans(points, k, restarts, seed)?;
        let s = silhouette(points, &sol.assignment)?;
        scores.push((k, s));
        if best.as_ref().is_none_or(|(_, b)| s > *b) {
            best = Some((sol, s));
        }
    }
    let (sol, _) = best.ok_or_else(|| BaselineError::Input("no k tried".into()))?;
    Ok((sol, scores))
}
