//! The classifier baseline: held-out accuracy, costmaps from an ordering, storage, determinism.

use burn::prelude::*;
use image::RgbImage;
use pacer_baselines::train::{train_classifier, ClassifierData, ClassifierTrainConfig, WorldData};
use pacer_baselines::{BaselineError, Classifier};
use pacer_data::Ordering;

use crate::common::{bev_mask, colour_bank, model_lock, noisy, COLOURS};

fn small_cfg(seed: u64, steps: u64) -> ClassifierTrainConfig {
    ClassifierTrainConfig {
        seed,
        steps,
        batch_size: 24,
        ..ClassifierTrainConfig::default()
    }
}

fn colour_data() -> ClassifierData {
    ClassifierData {
        train: colour_bank(12, 0),
        val: colour_bank(6, 1),
    }
}

fn colour_classifier(seed: u64, steps: u64) -> (Classifier, f64) {
    let (c, report) = train_classifier(
        &small_cfg(seed, steps),
        &colour_data(),
        &Device::flex(),
        &mut pacer_core::no_progress,
    )
    .unwrap();
    (c, report.val_accuracy)
}

fn probe() -> Vec<RgbImage> {
    COLOURS
        .iter()
        .enumerate()
        .map(|(i, (_, c))| noisy(*c, 32, 32, 900 + i as u64))
        .collect()
}

#[test]
fn one_class_bev_costs_that_class_and_mixed_bevs_follow_the_labels() {
    let _g = model_lock();
    let (c, acc) = colour_classifier(3, 40);
    assert_eq!(acc, 1.0, "hand-made colour classes are separable");
    assert_eq!(c.classes(), ["blue", "green", "grey"]);
    let valid = bev_mask();
    let ordering = ord(&["grey", "green", "blue"]);
    for (k, (name, colour)) in COLOURS.iter().enumerate() {
        let bev = noisy(*colour, 256, 128, 50 + k as u64);
        let map = c.costmap(&bev, &valid, &ordering).unwrap();
        let want = ordering.cost(name).unwrap();
        assert_eq!(map.mask(), valid.as_slice());
        for (i, (&cost, &v)) in map.costs().iter().zip(&valid).enumerate() {
            if v {
                assert_eq!(cost, want, "{name}: pixel {i}");
            } else {
                assert_eq!(cost, 0.0);
            }
        }
    }
    // Left half blue, right half grey: cost 1 on the left, 0 on the right, away from the seam.
    let blue = noisy(COLOURS[0].1, 256, 128, 60);
    let grey = noisy(COLOURS[2].1, 256, 128, 61);
    let bev = RgbImage::from_fn(256, 128, |x, y| {
        *if x < 128 { &blue } else { &grey }.get_pixel(x, y)
    });
    let map = c.costmap(&bev, &valid, &ordering).unwrap();
    for y in 0..128 {
        for (x, want) in [(20usize, 1.0f32), (100, 1.0), (156, 0.0), (236, 0.0)] {
            if let Some(got) = map.get((y, x)) {
                assert_eq!(got, want, "({y}, {x})");
            }
        }
    }
    // Classes the ordering leaves out are never predicted: with only `green` named (and a name
    // the classifier does not know), every window is green, at green's place in the ordering.
    let partial = ord(&["novel_mud", "green", "novel_sand"]);
    let map = c.costmap(&blue, &valid, &partial).unwrap();
    assert!(map
        .costs()
        .iter()
        .zip(&valid)
        .all(|(&x, &v)| !v || x == 0.5));
    // An ordering of unknown terrains cannot be expressed.
    let unseen = ord(&["novel_mud", "novel_sand"]);
    assert!(matches!(
        c.costmap(&blue, &valid, &unseen),
        Err(BaselineError::Unsupported(_))
    ));
    assert!(c.costmap(&blue, &valid[1..], &ordering).is_err());
}

fn ord(names: &[&str]) -> Ordering {
    Ordering::strict(names.iter().copied()).unwrap()
}

fn logits(c: &Classifier) -> Vec<f32> {
    c.logits_of(&probe())
        .unwrap()
        .into_iter()
        .flatten()
        .collect()
}

#[test]
fn save_load_round_trip_and_determinism() {
    let _g = model_lock();
    let (a, _) = colour_classifier(7, 6);
    let (b, _) = colour_classifier(7, 6);
    let (other, _) = colour_classifier(8, 6);
    assert_eq!(logits(&a), logits(&b), "same seed, same network");
    assert_ne!(logits(&a), logits(&other));

    let dir = tempfile::tempdir().unwrap();
    a.save(dir.path()).unwrap();
    let back = Classifier::load(dir.path(), &Device::flex()).unwrap();
    assert_eq!(back.config(), a.config());
    let (x, y) = (logits(&a), logits(&back));
    assert!(x.iter().zip(&y).all(|(p, q)| p.to_bits() == q.to_bits()));
    // Only the weights, their checksum and the config, no temp files.
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "config.json",
            "model.safetensors",
            "model.safetensors.sha256"
        ]
    );
    // A config that does not fit the weights is refused.
    let mut cfg = a.config().clone();
    cfg.trunk.widths = vec![8, 8];
    pacer_baselines::store::write_json(&dir.path().join("config.json"), &cfg).unwrap();
    assert!(Classifier::load(dir.path(), &Device::flex()).is_err());
}

#[test]
fn held_out_accuracy_on_rendered_campus_terrain_beats_chance() {
    let _g = model_lock();
    let cfg = ClassifierTrainConfig {
        data: WorldData {
            worlds: 1,
            val_worlds: 1,
            world_size: 512,
        },
        per_class: 40,
        val_per_class: 16,
        ..small_cfg(0, 80)
    };
    let data = ClassifierData::build(&pacer_core::terrain::bundled_terrain_dir(), &cfg).unwrap();
    let (_, report) =
        train_classifier(&cfg, &data, &Device::flex(), &mut pacer_core::no_progress).unwrap();
    assert!(report.classes.len() >= 5, "{:?}", report.classes);
    assert!(report.val_patches >= 40, "{}", report.val_patches);
    assert!(
        report.val_accuracy > report.chance + 0.2,
        "held-out accuracy {:.3} vs chance {:.3}: {:?}",
        report.val_accuracy,
        report.chance,
        report.val_per_class
    );
}
