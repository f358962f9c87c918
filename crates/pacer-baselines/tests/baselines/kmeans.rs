//! k-means against exhaustive search, silhouette against a hand computation, k by silhouette.

use pacer_baselines::kmeans::{choose_k, kmeans, silhouette};
use rand::{Rng, SeedableRng};

/// Smallest within-cluster sum of squares over every assignment of `points` to `k` non-empty
/// clusters (k^n assignments), each cluster at its mean.
fn brute_force(points: &[Vec<f32>], k: usize) -> f64 {
    let n = points.len();
    let mut best = f64::INFINITY;
    let total = k.pow(n as u32);
    for code in 0..total {
        let mut a = vec![0usize; n];
        let mut c = code;
        for slot in a.iter_mut() {
            *slot = c % k;
            c /= k;
        }
        let mut sse = 0.0;
        let mut empty = false;
        for cl in 0..k {
            let members: Vec<&Vec<f32>> =
                (0..n).filter(|&i| a[i] == cl).map(|i| &points[i]).collect();
            if members.is_empty() {
                empty = true;
                break;
            }
            let dim = members[0].len();
            for d in 0..dim {
                let m: f64 =
                    members.iter().map(|p| f64::from(p[d])).sum::<f64>() / members.len() as f64;
                sse += members
                    .iter()
                    .map(|p| (f64::from(p[d]) - m).powi(2))
                    .sum::<f64>();
            }
        }
        if !empty {
            best = best.min(sse);
        }
    }
    best
}

fn random_points(n: usize, dim: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| (0..dim).map(|_| rng.random_range(-1.0f32..1.0)).collect())
        .collect()
}

#[test]
fn kmeans_reaches_the_exhaustive_optimum_on_small_data() {
    for (seed, n, k) in [(1u64, 8usize, 2usize), (2, 8, 3), (3, 9, 3), (4, 7, 4)] {
        let pts = random_points(n, 2, seed);
        let want = brute_force(&pts, k);
        let got = kmeans(&pts, k, 20, seed).unwrap();
        assert!(
            (got.inertia - want).abs() <= 1e-5 * want.max(1e-9),
            "n={n} k={k}: k-means {} vs optimum {want}",
            got.inertia
        );
        // The reported inertia is that of the reported assignment and centroids.
        let direct: f64 = pts
            .iter()
            .zip(&got.assignment)
            .map(|(p, &c)| {
                p.iter()
                    .zip(&got.centroids[c])
                    .map(|(a, b)| f64::from(a - b).powi(2))
                    .sum::<f64>()
            })
            .sum();
        assert!((direct - got.inertia).abs() <= 1e-6 * got.inertia.max(1e-9));
    }
}

#[test]
fn silhouette_matches_a_hand_computation() {
    // 1-D points 0, 1 | 4, 6:
    // a(0) = 1, b(0) = (4 + 6) / 2 = 5, s = 4/5;  a(1) = 1, b(1) = (3 + 5) / 2 = 4, s = 3/4
    // a(4) = 2, b(4) = (4 + 3) / 2 = 3.5, s = 1.5/3.5;  a(6) = 2, b(6) = (6 + 5) / 2 = 5.5,
    // s = 3.5/5.5
    let pts: Vec<Vec<f32>> = [0.0f32, 1.0, 4.0, 6.0].iter().map(|&x| vec![x]).collect();
    let got = silhouette(&pts, &[0, 0, 1, 1]).unwrap();
    let want = (0.8 + 0.75 + 1.5 / 3.5 + 3.5 / 5.5) / 4.0;
    assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    // A singleton scores 0: 0 | 4, 6 -> (0 + 2 s(4) + s(6)) / 3 with b = 4 and 6.
    let pts3: Vec<Vec<f32>> = [0.0f32, 4.0, 6.0].iter().map(|&x| vec![x]).collect();
    let got = silhouette(&pts3, &[0, 1, 1]).unwrap();
    let want = (0.0 + (4.0 - 2.0) / 4.0 + (6.0 - 2.0) / 6.0) / 3.0;
    assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    assert!(silhouette(&pts3, &[0, 0, 0]).is_err());
}

fn blobs(centres: &[[f32; 3]], per: usize, spread: f32, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    centres
        .iter()
        .flat_map(|c| {
            (0..per)
                .map(|_| {
                    c.iter()
                        .map(|v| v + rng.random_range(-spread..spread))
                        .collect()
                })
                .collect::<Vec<Vec<f32>>>()
        })
        .collect()
}

#[test]
fn silhouette_picks_the_number_of_well_separated_blobs() {
    let all = [
        [0.0, 0.0, 0.0],
        [5.0, 0.0, 0.0],
        [0.0, 5.0, 0.0],
        [0.0, 0.0, 5.0],
        [5.0, 5.0, 5.0],
    ];
    for k in 2..=5 {
        let pts = blobs(&all[..k], 12, 0.5, k as u64);
        let (sol, scores) = choose_k(&pts, 2, 8, 5, 3).unwrap();
        assert_eq!(sol.centroids.len(), k, "scores {scores:?}");
        // Every blob is one cluster.
        for b in 0..k {
            let c = sol.assignment[b * 12];
            assert!(sol.assignment[b * 12..(b + 1) * 12].iter().all(|&a| a == c));
        }
    }
    // Deterministic for a seed.
    let pts = blobs(&all[..3], 10, 1.5, 9);
    assert_eq!(
        choose_k(&pts, 2, 6, 4, 1).unwrap(),
        choose_k(&pts, 2, 6, 4, 1).unwrap()
    );
    // Degenerate inputs: one cluster.
    let same = vec![vec![1.0f32, 2.0]; 5];
    assert_eq!(choose_k(&same, 2, 4, 2, 0).unwrap().0.centroids.len(), 1);
    assert!(kmeans(&same[..1], 2, 1, 0).is_err());
}
