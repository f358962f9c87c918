//! The STERLING baseline: unit representations, view pairs, the per-preference fit,
//! costmaps, storage and determinism.

use burn::prelude::*;
use image::RgbImage;
use pacer_baselines::pairs::{viewpoint_pairs, ViewPair};
use pacer_baselines::sterling::fit_utility;
use pacer_baselines::train::{train_sterling, SterlingData, SterlingTrainConfig};
use pacer_baselines::{PreferenceFit, Sterling, SterlingConfig};
use pacer_data::Ordering;
use rand::{Rng, SeedableRng};

use crate::common::{bev_mask, model_lock, noisy, COLOURS};

fn fresh(seed: u64) -> Sterling {
    let dev = Device::flex();
    dev.seed(seed);
    let cfg = SterlingConfig::default();
    Sterling::new(cfg.init(&dev).unwrap(), cfg, dev).unwrap()
}

fn probe() -> Vec<RgbImage> {
    vec![
        noisy([200, 30, 30], 64, 64, 1),
        noisy([20, 150, 30], 64, 64, 2),
        // Other sizes are cropped or mirror-tiled to 64.
        noisy([90, 90, 90], 32, 32, 3),
        noisy([10, 10, 200], 80, 70, 4),
    ]
}

#[test]
fn representations_are_unit_vectors_of_64() {
    let _g = model_lock();
    let s = fresh(1);
    for z in s.embed(&probe()).unwrap() {
        assert_eq!(z.len(), 64);
        let n: f32 = z.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!((n - 1.0).abs() < 1e-5, "norm {n}");
    }
}

/// `per` points around each of `centres` unit directions in 64-d (blob `i` along axis
/// `3 i`), labelled by `labels[i]`.
fn toy(labels: &[&str], per: usize, seed: u64) -> (Vec<Vec<f32>>, Vec<String>) {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut z = Vec::new();
    let mut l = Vec::new();
    for (i, name) in labels.iter().enumerate() {
        for _ in 0..per {
            let mut v: Vec<f32> = (0..64).map(|_| rng.random_range(-0.05f32..0.05)).collect();
            v[3 * i] += 1.0;
            let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
            z.push(v.iter().map(|x| x / n).collect());
            l.push((*name).to_owned());
        }
    }
    (z, l)
}

fn mean_cost(head: &pacer_baselines::utility::UtilityHead, z: &[Vec<f32>]) -> f32 {
    z.iter().map(|v| head.cost(v)).sum::<f32>() / z.len() as f32
}

#[test]
fn utility_is_monotone_in_the_ordering_on_separable_clusters() {
    let names = ["asphalt", "grass", "mulch", "bush"];
    let (z, l) = toy(&names, 15, 4);
    let labels: Vec<&str> = l.iter().map(String::as_str).collect();
    for ordering in [
        Ordering::strict(names).unwrap(),
        Ordering::strict(names).unwrap().inverted(),
        Ordering::strict(["mulch", "asphalt", "bush", "grass"]).unwrap(),
    ] {
        let (head, report) =
            fit_utility(&z, &labels, &ordering, 1, &PreferenceFit::default()).unwrap();
        assert_eq!(report.k, 4, "{:?}", report.silhouettes);
        assert_eq!(report.purity, 1.0);
        let costs: Vec<f32> = (0..4)
            .map(|i| mean_cost(&head, &z[i * 15..(i + 1) * 15]))
            .collect();
        let mut by_rank: Vec<(usize, f32)> = names
            .iter()
            .map(|n| ordering.tier_of(n).unwrap())
            .zip(costs.iter().copied())
            .collect();
        by_rank.sort_by_key(|(r, _)| *r);
        for w in by_rank.windows(2) {
            assert!(w[0].1 + 0.1 < w[1].1, "{ordering:?}: {by_rank:?}");
        }
        // Every point is within 0.1 of its cluster's cost.
        for (v, name) in z.iter().zip(&labels) {
            assert!((head.cost(v) - ordering.cost(name).unwrap()).abs() < 0.1);
        }
    }
    // Deterministic for a seed.
    let o = Ordering::strict(names).unwrap();
    let a = fit_utility(&z, &labels, &o, 5, &PreferenceFit::default()).unwrap();
    let b = fit_utility(&z, &labels, &o, 5, &PreferenceFit::default()).unwrap();
    assert_eq!(a.0, b.0);
    // Clusters whose terrain the ordering leaves out are not regressed on; none in it fails.
    let (head, report) = fit_utility(
        &z,
        &labels,
        &Ordering::strict(["grass", "bush"]).unwrap(),
        1,
        &PreferenceFit::default(),
    )
    .unwrap();
    assert_eq!(
        report.clusters.iter().filter(|c| c.cost.is_none()).count(),
        2
    );
    assert!(mean_cost(&head, &z[15..30]) < mean_cost(&head, &z[45..60]));
    assert!(fit_utility(
        &z,
        &labels,
        &Ordering::strict(["sand"]).unwrap(),
        1,
        &PreferenceFit::default()
    )
    .is_err());
}

fn colour_patches(per: usize) -> Vec<(RgbImage, String)> {
    COLOURS
        .iter()
        .enumerate()
        .flat_map(|(k, (name, c))| {
            (0..per).map(move |i| {
                (
                    noisy(*c, 64, 64, 100 * k as u64 + i as u64),
                    (*name).to_owned(),
                )
            })
        })
        .collect()
}

#[test]
fn costmaps_are_in_range_masked_and_reproducible() {
    let _g = model_lock();
    let s = fresh(2);
    let ordering = Ordering::strict(["grey", "green", "blue"]).unwrap();
    let patches = colour_patches(8);
    let u = s.fit_preference(&patches, &ordering, 3).unwrap();
    let valid = bev_mask();
    let bev = RgbImage::from_fn(256, 128, |x, y| {
        let c = COLOURS[(x / 86) as usize].1;
        let n = ((x * 7 + y * 13) % 21) as i16 - 10;
        image::Rgb(c.map(|v| (i16::from(v) + n).clamp(0, 255) as u8))
    });
    let map = u.costmap(&bev, &valid).unwrap();
    assert_eq!((map.height(), map.width()), (128, 256));
    assert_eq!(map.mask(), valid.as_slice());
    assert!(map.costs().iter().all(|c| (0.0..=1.0).contains(c)));
    assert!(map.costs().iter().zip(&valid).all(|(&c, &v)| v || c == 0.0));
    // Even an untrained encoder separates flat colours: blue (left) costs more than grey.
    if u.report().purity == 1.0 {
        let left = map.get((40, 40)).unwrap();
        let right = map.get((40, 215)).unwrap();
        assert!(left > right, "blue {left} vs grey {right}");
    }
    let again = s.fit_preference(&patches, &ordering, 3).unwrap();
    assert_eq!(again.costmap(&bev, &valid).unwrap(), map);
    assert!(u.costmap(&bev, &valid[..10]).is_err());
}

fn synthetic_pairs(n: usize, seed: u64) -> Vec<ViewPair> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|i| {
            let c = [
                rng.random_range(0..=255u8),
                rng.random_range(0..=255u8),
                rng.random_range(0..=255u8),
            ];
            ViewPair {
                a: noisy(c, 64, 64, seed * 10_000 + 2 * i as u64),
                b: noisy(c, 64, 64, seed * 10_000 + 2 * i as u64 + 1),
            }
        })
        .collect()
}

#[test]
fn training_is_deterministic_lowers_held_out_vicreg_and_round_trips() {
    let _g = model_lock();
    let data = SterlingData {
        train: synthetic_pairs(64, 1),
        val: synthetic_pairs(24, 2),
        val_labelled: Vec::new(),
    };
    let cfg = |steps| SterlingTrainConfig {
        seed: 4,
        steps,
        batch_size: 12,
        ..SterlingTrainConfig::default()
    };
    let (a, ra) = train_sterling(
        &cfg(3),
        &data,
        &Device::flex(),
        &mut pacer_core::no_progress,
    )
    .unwrap();
    let (b, rb) = train_sterling(
        &cfg(3),
        &data,
        &Device::flex(),
        &mut pacer_core::no_progress,
    )
    .unwrap();
    assert_eq!(a.embed(&probe()).unwrap(), b.embed(&probe()).unwrap());
    assert_eq!(ra.final_train_loss, rb.final_train_loss);

    let (t, report) = train_sterling(
        &cfg(25),
        &data,
        &Device::flex(),
        &mut pacer_core::no_progress,
    )
    .unwrap();
    assert!(
        report.val_after.loss < report.val_before.loss,
        "{:?} -> {:?}",
        report.val_before,
        report.val_after
    );

    let dir = tempfile::tempdir().unwrap();
    t.save(dir.path()).unwrap();
    let back = Sterling::load(dir.path(), &Device::flex()).unwrap();
    assert_eq!(back.config(), t.config());
    let (x, y) = (t.embed(&probe()).unwrap(), back.embed(&probe()).unwrap());
    assert!(x
        .iter()
        .flatten()
        .zip(y.iter().flatten())
        .all(|(p, q)| p.to_bits() == q.to_bits()));
}

fn mean_rgb(img: &RgbImage) -> [f64; 3] {
    let mut s = [0.0; 3];
    for p in img.pixels() {
        for c in 0..3 {
            s[c] += f64::from(p[c]);
        }
    }
    s.map(|v| v / f64::from(img.width() * img.height()))
}

#[test]
fn view_pairs_show_the_same_ground() {
    let src = crate::common::bundled_world_source(11);
    let pairs = viewpoint_pairs(&src, 40, 64, 5).unwrap();
    assert_eq!(pairs.len(), 40);
    assert_eq!(pairs, viewpoint_pairs(&src, 40, 64, 5).unwrap());
    let d = |a: &RgbImage, b: &RgbImage| {
        let (x, y) = (mean_rgb(a), mean_rgb(b));
        (0..3).map(|c| (x[c] - y[c]).abs()).sum::<f64>()
    };
    let same: f64 = pairs.iter().map(|p| d(&p.a, &p.b)).sum::<f64>() / 40.0;
    let shuffled: f64 = (0..40)
        .map(|i| d(&pairs[i].a, &pairs[(i + 7) % 40].b))
        .sum::<f64>()
        / 40.0;
    assert!(
        same * 2.0 < shuffled,
        "same ground {same:.1} vs unrelated {shuffled:.1}"
    );
    for p in &pairs {
        assert_eq!(p.a.dimensions(), (64, 64));
        assert_ne!(p.a, p.b, "two poses see the ground differently");
    }
}
