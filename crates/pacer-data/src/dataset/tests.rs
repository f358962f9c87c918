//! Tests of the dataset module: targets, contexts, the three datasets, the stream and the
//! on-disk example set.

use super::engine::*;
use super::set::*;
use super::stream::*;
use super::*;
use crate::source::{painted_view, FrameSource};
use pacer_core::TerrainGroup;
use std::cmp::Ordering::Less;

/// 128 x 80 frame: top half label 0, bottom-left label 1, bottom-right label 2, a 16 x 16
/// invalid block in the bottom-left corner.
fn three_way(names: [&str; 3]) -> (crate::bev::BevView, LabelNames, String) {
    let v = painted_view(128, 80, |x, y| {
        if x < 16 && y >= 64 {
            None
        } else if y < 40 {
            Some(0)
        } else if x < 64 {
            Some(1)
        } else {
            Some(2)
        }
    });
    let names = LabelNames::new(
        names
            .iter()
            .enumerate()
            .map(|(i, n)| (i as u16, n.to_string())),
    );
    (v, names, "three".into())
}

fn single(name: &str) -> (crate::bev::BevView, LabelNames, String) {
    let v = painted_view(128, 80, |_, _| Some(5));
    (
        v,
        LabelNames::new([(5, name.to_string())]),
        format!("single {name}"),
    )
}

fn mud() -> TerrainClass {
    let mut img = RgbImage::new(16, 16);
    for (x, y, p) in img.enumerate_pixels_mut() {
        *p = image::Rgb([200, (x * 8) as u8, (y * 8) as u8]);
    }
    TerrainClass {
        name: "mud".into(),
        group: TerrainGroup::Novel,
        textures: vec![Texture {
            file: "novel/mud/m.png".into(),
            image: img,
            look: Default::default(),
        }],
    }
}

fn snow() -> TerrainClass {
    TerrainClass {
        name: "snow".into(),
        group: TerrainGroup::Novel,
        textures: vec![Texture {
            file: "novel/snow/s.png".into(),
            image: RgbImage::from_pixel(8, 8, image::Rgb([250, 250, 251])),
            look: Default::default(),
        }],
    }
}

fn engine_with(
    frames: Vec<(crate::bev::BevView, LabelNames, String)>,
    config: ExampleConfig,
) -> Result<ExampleEngine> {
    let src = Arc::new(FrameSource::new(frames)?);
    let bank_cfg = BankConfig {
        per_terrain: 12,
        max_views: 48,
        ..BankConfig::default()
    };
    ExampleEngine::build(src, &[&mud(), &snow()], config, &bank_cfg, 11)
}

/// Three frames that between them show all nine campus classes.
fn campus_frames() -> Vec<(crate::bev::BevView, LabelNames, String)> {
    vec![
        three_way(["concrete", "grass", "bush"]),
        three_way(["asphalt", "red_brick", "marble_rock"]),
        three_way(["pebble_pavement", "mulch", "yellow_brick"]),
    ]
}

fn engine() -> ExampleEngine {
    engine_with(campus_frames(), ExampleConfig::default()).unwrap()
}

fn strs(v: &[(&str, &str)]) -> Vec<(String, String)> {
    v.iter()
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect()
}

#[test]
fn pairs_drawn_without_replacement_in_view_first() {
    let ord = Ordering::strict(["a", "b", "c", "d"]).unwrap();
    let in_view = |t: &str| t != "d";
    let mut rng = derive_rng(0, 0, 0);
    for _ in 0..20 {
        let mut p = choose_pairs(&ord, in_view, |_| true, 3, &mut rng);
        p.sort();
        assert_eq!(p, strs(&[("a", "b"), ("a", "c"), ("b", "c")]));
        let mut p = choose_pairs(&ord, in_view, |_| true, 5, &mut rng);
        assert_eq!(p.len(), 5);
        p.sort();
        p.dedup();
        assert_eq!(p.len(), 5, "no pair twice while enough are left");
        assert!(p.contains(&("b".into(), "c".into())));
    }
    // Only 6 pairs exist: n = 8 takes all 6, then 2 again.
    let mut p = choose_pairs(&ord, in_view, |_| true, 8, &mut rng);
    assert_eq!(p.len(), 8);
    p.sort();
    p.dedup();
    assert_eq!(p.len(), 6);
    // Terrains without a bank never appear.
    let p = choose_pairs(&ord, in_view, |t| t != "a", 3, &mut rng);
    assert!(p.iter().all(|(x, y)| x != "a" && y != "a"), "{p:?}");
    assert!(choose_pairs(&ord, in_view, |t| t == "a", 3, &mut rng).is_empty());
}

#[test]
fn presentation_order_varies() {
    let ord = Ordering::strict(["a", "b", "c"]).unwrap();
    let mut rng = derive_rng(3, 0, 0);
    let firsts: BTreeSet<_> = (0..30)
        .map(|_| choose_pairs(&ord, |_| true, |_| true, 3, &mut rng)[0].clone())
        .collect();
    assert_eq!(firsts.len(), 3);
}

#[test]
fn real_target_hand_computed_with_in_view_ranks() {
    // concrete (H 0) > pebble_pavement (2/6) > bush (1) in the realistic ordering.
    let e = engine_with(
        vec![three_way(["concrete", "pebble_pavement", "bush"])],
        ExampleConfig::default(),
    )
    .unwrap();
    let ex = e.example(1, 0, &[DatasetKind::Real]).unwrap();
    assert_eq!(ex.terrains, vec!["bush", "concrete", "pebble_pavement"]);
    assert_eq!(ex.terrain_costs, vec![1.0, 0.0, 0.5]);
    let w = 128;
    assert_eq!(ex.target[5 * w + 5], 0.0); // concrete
    assert_eq!(ex.target[50 * w + 30], 0.5); // pebble
    assert_eq!(ex.target[50 * w + 100], 1.0); // bush
    assert!(!ex.valid[70 * w + 3]);
    assert_eq!(ex.target[70 * w + 3], 0.0);
    assert_eq!(ex.labels[70 * w + 3], NO_LABEL);
    // The full ordering's H stretched: pebble keeps 2/6 of the way.
    let e = engine_with(
        vec![three_way(["concrete", "pebble_pavement", "bush"])],
        ExampleConfig {
            target_rule: TargetRule::FullStretched,
            ..ExampleConfig::default()
        },
    )
    .unwrap();
    let ex = e.example(1, 0, &[DatasetKind::Real]).unwrap();
    assert!((ex.target[50 * w + 30] - 1.0 / 3.0).abs() < 1e-6);
}

#[test]
fn context_target_hand_computed_ties_and_terrains_out_of_view() {
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    // a > {b, c} > d > e: H = 0, 1/3, 1/3, 2/3, 1 over the whole ordering.
    let ord = Ordering::new(vec![
        vec!["a".into()],
        vec!["b".into(), "c".into()],
        vec!["d".into()],
        vec!["e".into()],
    ])
    .unwrap();
    let t = |v: &[&str]| terrain_targets(TargetRule::Context, &ord, &names(v)).unwrap();
    let third = 1.0 / 3.0;
    assert_eq!(t(&["b", "c"]), vec![third, third], "a tie keeps one cost");
    assert_eq!(t(&["d", "b"]), vec![2.0 * third, third]);
    // d costs the same whatever shares its view; per view it would be 1 then 0.
    assert_eq!(t(&["a", "d"])[1], t(&["d", "e"])[0]);
    let view = |v: &[&str]| terrain_targets(TargetRule::InView, &ord, &names(v)).unwrap();
    assert_eq!(view(&["a", "d"]), vec![0.0, 1.0]);
    assert_eq!(view(&["d", "e"]), vec![0.0, 1.0]);
    assert_eq!(view(&["b", "c"]), vec![0.0, 0.0]);
    // Unknown to the ordering: 0, as documented (the engine refuses such views earlier).
    assert_eq!(t(&["zz"]), vec![0.0]);
}

#[test]
fn posterior_target_by_hand() {
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let ord = Ordering::strict(["a", "b", "c"]).unwrap();
    let pair = |x: &str, y: &str| (x.to_owned(), y.to_owned());
    // A prior of the realistic family alone: the realistic costs, whatever the pairs say.
    let real = OrderingPrior {
        families: vec![(1.0, ord.clone())],
        uniform: 0.0,
    };
    let t = posterior_targets(&real, &ord, &[pair("a", "c")], &names(&["c", "b", "a"])).unwrap();
    assert_eq!(t, vec![1.0, 0.5, 0.0]);
    // Uniform alone, one pair a > b among three: abc, acb, cab, so a costs 1/6, b 5/6 and c
    // 1/2; a view terrain outside the ordering costs 0.5.
    let uniform = OrderingPrior {
        families: vec![],
        uniform: 1.0,
    };
    let t = posterior_targets(
        &uniform,
        &ord,
        &[pair("a", "b")],
        &names(&["a", "b", "c", "zz"]),
    )
    .unwrap();
    for (g, w) in t.iter().zip([1.0 / 6.0, 5.0 / 6.0, 0.5, 0.5]) {
        assert!((g - w).abs() < 1e-6, "{t:?}");
    }
    // Pairs that contradict the only family leave no ordering: an error, not a guess.
    assert!(posterior_targets(&real, &ord, &[pair("c", "a")], &names(&["a"])).is_err());
}

#[test]
fn context_target_agrees_across_views_and_contexts() {
    // grass is in two of the three scenes; its cost must not depend on the view nor on
    // whether the context names it (once, twice or not at all).
    let e = engine_with(
        vec![
            three_way(["concrete", "grass", "bush"]),
            three_way(["grass", "mulch", "marble_rock"]),
            three_way(["asphalt", "red_brick", "pebble_pavement"]),
        ],
        ExampleConfig {
            target_rule: TargetRule::Context,
            // Half the contexts uniform over the ordering, so some leave grass out.
            uniform_context_share: 0.5,
            ..ExampleConfig::default()
        },
    )
    .unwrap();
    let (mut named, mut unnamed, mut twice) = (0, 0, 0);
    for i in 0..60 {
        let ex = e.example(4, i, &[DatasetKind::Real]).unwrap();
        for (t, &c) in ex.terrains.iter().zip(&ex.terrain_costs) {
            let expect = Ordering::realistic().cost(t).unwrap();
            assert_eq!(c, expect, "{t} in example {i}");
        }
        if ex.terrains.iter().any(|t| t == "grass") {
            let n = ex
                .pairs
                .iter()
                .filter(|(a, b)| a == "grass" || b == "grass")
                .count();
            match n {
                0 => unnamed += 1,
                1 => named += 1,
                _ => twice += 1,
            }
        }
    }
    assert!(
        named > 0 && unnamed > 0 && twice > 0,
        "{named} {unnamed} {twice}"
    );
    // Inverted orderings flip the costs, still view-independent.
    let ex = (0..40)
        .map(|i| e.example(5, i, &[DatasetKind::Shuffled]).unwrap())
        .find(|ex| ex.inverted && ex.terrains.iter().any(|t| t == "bush"))
        .expect("an inverted example with bush");
    let bush = ex.terrains.iter().position(|t| t == "bush").unwrap();
    assert_eq!(ex.terrain_costs[bush], 0.0);
}

#[test]
fn augmentation_changes_only_appearance_and_is_seeded() {
    let plain = engine();
    let cfg = ExampleConfig {
        augment: Some(crate::augment::Augment::default()),
        ..ExampleConfig::default()
    };
    let aug = engine_with(campus_frames(), cfg).unwrap();
    for i in 0..6 {
        let mix = [
            DatasetKind::Real,
            DatasetKind::Shuffled,
            DatasetKind::Synthetic,
        ];
        let a = plain.example(9, i, &mix).unwrap();
        let b = aug.example(9, i, &mix).unwrap();
        assert_eq!(b, aug.example(9, i, &mix).unwrap(), "seeded");
        assert_eq!(
            (&a.target, &a.labels, &a.valid, &a.pairs),
            (&b.target, &b.labels, &b.valid, &b.pairs)
        );
        assert_eq!((a.scene, a.pose, a.dataset), (b.scene, b.pose, b.dataset));
        assert_ne!(a.bev, b.bev, "example {i} not augmented");
        assert_eq!(a.context.len(), b.context.len());
    }
}

#[test]
fn tied_terrains_share_a_cost_and_give_no_pair() {
    let e = engine_with(
        vec![
            three_way(["asphalt", "red_brick", "grass"]),
            three_way(["concrete", "mulch", "bush"]),
        ],
        ExampleConfig::default(),
    )
    .unwrap();
    let examples = (0..40).map(|i| e.example(2, i, &[DatasetKind::Real]).unwrap());
    let from_first: Vec<Example> = examples.filter(|ex| ex.scene == 0).collect();
    assert!(from_first.len() >= 10, "{}", from_first.len());
    for ex in from_first {
        assert_eq!(ex.terrain_costs, vec![0.0, 1.0, 0.0]); // asphalt, grass, red_brick
        assert!(!ex.pairs.iter().any(|(a, b)| {
            (a == "asphalt" && b == "red_brick") || (a == "red_brick" && b == "asphalt")
        }));
        // Two in-view pairs exist (asphalt>grass, red_brick>grass); the third is a fill
        // pair with one terrain in view, drawn from the other frame's banks.
        assert!(ex
            .pairs
            .iter()
            .any(|(a, b)| ex.terrains.contains(a) != ex.terrains.contains(b)));
        let in_view = ex
            .pairs
            .iter()
            .filter(|(a, b)| ex.terrains.contains(a) && ex.terrains.contains(b))
            .count();
        assert_eq!(in_view, 2, "{:?}", ex.pairs);
    }
}

#[test]
fn uniform_contexts_leave_the_view() {
    // (pairs not both in view, of the example's in-view strict pairs the most that fit)
    let count = |share: f64| {
        let e = engine_with(
            vec![
                three_way(["concrete", "grass", "bush"]),
                three_way(["asphalt", "red_brick", "marble_rock"]),
            ],
            ExampleConfig {
                uniform_context_share: share,
                ..ExampleConfig::default()
            },
        )
        .unwrap();
        let ord = Ordering::realistic();
        let (mut outside, mut avoidable) = (0, 0);
        for i in 0..30 {
            let ex = e.example(4, i, &[DatasetKind::Real]).unwrap();
            let t = &ex.terrains;
            let in_view_pairs = t
                .iter()
                .enumerate()
                .flat_map(|(i, a)| t[i + 1..].iter().map(move |b| (a, b)))
                .filter(|(a, b)| ord.compare(a, b) != Some(std::cmp::Ordering::Equal))
                .count();
            let out = ex
                .pairs
                .iter()
                .filter(|(a, b)| !(t.contains(a) && t.contains(b)))
                .count();
            outside += out;
            // Out-of-view pairs beyond what the view's own pairs could not fill.
            avoidable += out.saturating_sub(ex.pairs.len().saturating_sub(in_view_pairs));
        }
        (outside, avoidable)
    };
    // View-first: out-of-view pairs only fill up what the view's pairs cannot.
    assert_eq!(count(0.0).1, 0);
    // Uniform over the six terrains' pairs: most leave the view, needed or not.
    let (outside, avoidable) = count(1.0);
    assert!(outside > 30 && avoidable > 10, "{outside} {avoidable}");
}

#[test]
fn every_pair_and_pixel_agrees_with_the_ordering() {
    let e = engine();
    let mut stream = ExampleStream::new(Arc::new(e), 5);
    let batch = stream.batch(&DatasetKind::ALL, 60).unwrap();
    let kinds: BTreeSet<_> = batch.iter().map(|e| e.dataset).collect();
    assert_eq!(kinds.len(), 3);
    for ex in &batch {
        assert_eq!(ex.context.len(), 3);
        assert_eq!(ex.pairs.len(), 3);
        match (ex.dataset, ex.inverted) {
            (DatasetKind::Real, _) => assert_eq!(ex.ordering, Ordering::realistic()),
            (DatasetKind::Shuffled, true) => {
                assert_eq!(ex.ordering, Ordering::realistic().inverted())
            }
            // Random orderings are strict permutations.
            _ => assert_eq!(ex.ordering.num_tiers(), 9, "{}", ex.ordering),
        }
        for ((a, b), pair) in ex.pairs.iter().zip(ex.context.pairs()) {
            assert_eq!(
                ex.ordering.compare(a, b),
                Some(Less),
                "{a} {b} {}",
                ex.ordering
            );
            // Patches come from the bank of the named terrain (or of its texture).
            for (t, patch) in [(a, &pair.preferred), (b, &pair.other)] {
                let key = ex
                    .replaced
                    .iter()
                    .find(|r| &r.name == t)
                    .map_or(t.clone(), |r| r.texture.clone());
                assert!(
                    patch.source.starts_with(&format!("{key}: ")),
                    "{}",
                    patch.source
                );
            }
        }
        for (i, ta) in ex.terrains.iter().enumerate() {
            for (j, tb) in ex.terrains.iter().enumerate() {
                let ord = ex.ordering.compare(ta, tb).unwrap();
                let cost = ex.terrain_costs[i]
                    .partial_cmp(&ex.terrain_costs[j])
                    .unwrap();
                assert_eq!(ord, cost, "{ta} vs {tb} under {}", ex.ordering);
            }
        }
        let lo = ex.terrain_costs.iter().cloned().fold(f32::MAX, f32::min);
        let hi = ex.terrain_costs.iter().cloned().fold(f32::MIN, f32::max);
        assert_eq!(lo, 0.0);
        // 1 unless every terrain of the view is in one tier (a tie: constant 0).
        let tiers: BTreeSet<_> = ex.terrains.iter().map(|t| ex.ordering.tier_of(t)).collect();
        assert_eq!(hi, if tiers.len() > 1 { 1.0 } else { 0.0 });
        for ((&t, &l), &v) in ex.target.iter().zip(&ex.labels).zip(&ex.valid) {
            if v {
                assert_eq!(t, ex.terrain_costs[l as usize]);
            } else {
                assert_eq!((t, l), (0.0, NO_LABEL));
            }
        }
    }
}

#[test]
fn inversion_swaps_pairs_and_flips_targets() {
    let frames = vec![three_way(["concrete", "grass", "bush"])];
    let e = engine_with(
        frames,
        ExampleConfig {
            inverted_probability: 1.0,
            ..ExampleConfig::default()
        },
    )
    .unwrap();
    let real = e.example(9, 0, &[DatasetKind::Real]).unwrap();
    let realistic = Ordering::realistic();
    for i in 0..8 {
        let inv = e.example(9, i, &[DatasetKind::Shuffled]).unwrap();
        assert!(inv.inverted);
        assert_eq!(inv.ordering, realistic.inverted());
        for (a, b) in &inv.pairs {
            assert_eq!(realistic.compare(b, a), Some(Less), "{a} {b} not swapped");
        }
        for ((t, r), v) in inv.target.iter().zip(&real.target).zip(&real.valid) {
            if *v {
                assert_eq!(*t, 1.0 - r);
            }
        }
    }
    // With probability 0 they are all relabellings (one of them may equal the inversion by
    // chance, so count).
    let e = engine_with(
        vec![three_way(["concrete", "grass", "bush"])],
        ExampleConfig {
            inverted_probability: 0.0,
            ..ExampleConfig::default()
        },
    )
    .unwrap();
    let n_inv = (0..20)
        .filter(|&i| e.example(9, i, &[DatasetKind::Shuffled]).unwrap().inverted)
        .count();
    assert_eq!(n_inv, 0);
}

#[test]
fn synthetic_replaces_terrains_with_novel_ones() {
    let e = engine();
    let mut seen_k = BTreeSet::new();
    for i in 0..30 {
        let ex = e.example(4, i, &[DatasetKind::Synthetic]).unwrap();
        assert!(!ex.replaced.is_empty() && ex.replaced.len() <= 2);
        seen_k.insert(ex.replaced.len());
        for r in &ex.replaced {
            assert!(ex.terrains.contains(&r.name));
            assert!(!ex.terrains.contains(&r.original));
            assert!(ex.ordering.contains(&r.name) && !ex.ordering.contains(&r.original));
            // The pixels of the replaced terrain show the novel texture.
            let k = ex.terrains.iter().position(|t| *t == r.name).unwrap() as u16;
            let w = ex.bev.width() as usize;
            let i = ex.labels.iter().position(|&l| l == k).unwrap();
            let px = ex.bev.get_pixel((i % w) as u32, (i / w) as u32);
            if r.name == "snow" {
                assert_eq!(px.0, [250, 250, 251]);
            } else {
                assert_eq!(px.0[0], 200);
            }
        }
    }
    assert_eq!(
        seen_k,
        BTreeSet::from([1, 2]),
        "two novel kinds: k in 1..=2"
    );
}

#[test]
fn determinism_across_thread_counts() {
    let e = Arc::new(engine());
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut s = ExampleStream::new(e.clone(), 77);
            let a = s.batch(Phase::Three.kinds(), 12).unwrap();
            let b = s.batch(Phase::Three.kinds(), 5).unwrap();
            (a, b)
        })
    };
    let (a1, b1) = run(1);
    let (a2, b2) = run(3);
    assert_eq!(a1, a2);
    assert_eq!(b1, b2);
    assert_eq!(b1[0].index, 12);
    assert_ne!(a1[0].context.pack(), b1[0].context.pack());
    let mut other = ExampleStream::new(e, 78);
    assert_ne!(other.batch(Phase::Three.kinds(), 12).unwrap(), a1);
}

#[test]
fn single_terrain_views_are_skipped() {
    let e = engine_with(
        vec![
            single("grass"),
            three_way(["concrete", "grass", "bush"]),
            single("bush"),
        ],
        ExampleConfig::default(),
    )
    .unwrap();
    for i in 0..20 {
        assert_eq!(e.example(0, i, &[DatasetKind::Real]).unwrap().scene, 1);
    }
    let e = engine_with(
        vec![single("grass"), single("bush")],
        ExampleConfig::default(),
    )
    .unwrap();
    let err = e.example(0, 0, &[DatasetKind::Real]).unwrap_err();
    assert!(err.to_string().contains("at least 2 terrains"), "{err}");
    // Kept on request: constant target 0, all pairs fill pairs.
    let e = engine_with(
        vec![single("grass"), single("bush")],
        ExampleConfig {
            min_terrains: 1,
            ..ExampleConfig::default()
        },
    )
    .unwrap();
    let ex = e.example(0, 0, &[DatasetKind::Real]).unwrap();
    assert!(ex.target.iter().all(|&t| t == 0.0));
    assert_eq!(ex.pairs.len(), 3);
}

#[test]
fn context_size_follows_n_and_is_checked() {
    for n in 1..=MAX_PAIRS {
        let e = engine_with(
            vec![
                three_way(["concrete", "grass", "bush"]),
                three_way(["pebble_pavement", "mulch", "marble_rock"]),
            ],
            ExampleConfig {
                pairs: n,
                ..ExampleConfig::default()
            },
        )
        .unwrap();
        let ex = e.example(0, 0, &[DatasetKind::Real]).unwrap();
        assert_eq!(ex.context.len(), n);
        assert_eq!(ex.context.packed_shape(), (3 * n, 64, 32));
        let mut p = ex.pairs.clone();
        p.sort();
        p.dedup();
        assert_eq!(p.len(), n);
    }
    for n in [0, MAX_PAIRS + 1] {
        let err = engine_with(
            vec![three_way(["concrete", "grass", "bush"])],
            ExampleConfig {
                pairs: n,
                ..ExampleConfig::default()
            },
        )
        .unwrap_err();
        assert!(err.to_string().contains("outside 1..=8"), "{err}");
    }
}

#[test]
fn unordered_terrain_is_rejected_by_name() {
    let err = engine_with(
        vec![three_way(["concrete", "lava", "bush"])],
        ExampleConfig::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("lava"), "{err}");
}

#[test]
fn example_set_round_trips_bit_exact() {
    let e = engine();
    let set = ExampleSet::generate(&e, Phase::Three.kinds(), 9, 123).unwrap();
    let dir = tempfile::tempdir().unwrap();
    set.write(dir.path()).unwrap();
    let back = ExampleSet::read(dir.path()).unwrap();
    assert_eq!(back, set);
    // Same seed, same files.
    let dir2 = tempfile::tempdir().unwrap();
    ExampleSet::generate(&e, Phase::Three.kinds(), 9, 123)
        .unwrap()
        .write(dir2.path())
        .unwrap();
    for f in [
        "index.json",
        "000004_bev.png",
        "000004_context.png",
        "000004_labels.png",
    ] {
        assert_eq!(
            std::fs::read(dir.path().join(f)).unwrap(),
            std::fs::read(dir2.path().join(f)).unwrap(),
            "{f}"
        );
    }
    std::fs::remove_file(dir.path().join("000002_labels.png")).unwrap();
    let err = ExampleSet::read(dir.path()).unwrap_err();
    assert!(err.to_string().contains("000002_labels.png"), "{err}");
}

#[test]
fn kinds_and_phases_parse() {
    assert_eq!(
        "synthetic".parse::<DatasetKind>().unwrap(),
        DatasetKind::Synthetic
    );
    assert!("fake".parse::<DatasetKind>().is_err());
    assert_eq!(
        Phase::from_number(2).unwrap().kinds(),
        &[DatasetKind::Real, DatasetKind::Shuffled]
    );
    assert!(Phase::from_number(4).is_err());
}

#[test]
fn implied_target_on_hand_computed_contexts() {
    let names = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let pairs = strs;
    // Hidden: a > {b, c} > d > e > f.
    let ord = Ordering::new(vec![
        vec!["a".into()],
        vec!["b".into(), "c".into()],
        vec!["d".into()],
        vec!["e".into()],
        vec!["f".into()],
    ])
    .unwrap();
    let all = names(&["a", "b", "c", "d", "e", "f", "zz"]);

    // A chain a > d > f: levels 0, 1, 2. b and c tie with nothing named and sit between a and
    // d (midpoint 0.25); e between d and f (0.75); zz is not ordered (0.5).
    let got = implied_costs(&ord, &pairs(&[("d", "f"), ("a", "d")]), &all);
    assert_eq!(got, vec![0.0, 0.25, 0.25, 0.5, 0.75, 1.0, 0.5]);

    // d in two pairs takes the longer chain: b > d, a > b, d > e gives a 0, b 1/3, d 2/3,
    // e 1; c ties with b and takes its cost; f is below every named terrain.
    let got = implied_costs(&ord, &pairs(&[("b", "d"), ("a", "b"), ("d", "e")]), &all);
    let third = 1.0 / 3.0;
    assert_eq!(&got[..6], &[0.0, third, third, 2.0 * third, 1.0, 1.0]);

    // Two disjoint pairs a > b, d > e: both preferred ends level 0, both others level 1, what
    // the context says and all it says; c ties with b (1); f below everything (1).
    let got = implied_costs(&ord, &pairs(&[("a", "b"), ("d", "e")]), &all);
    assert_eq!(&got[..6], &[0.0, 1.0, 1.0, 0.0, 1.0, 1.0]);

    // Every named terrain below a: a is preferred to all of them (0); a repeated pair (a
    // context padded to its size) changes nothing.
    let got = implied_costs(&ord, &pairs(&[("d", "e"), ("d", "e")]), &all);
    assert_eq!(&got[..6], &[0.0, 0.0, 0.0, 0.0, 1.0, 1.0]);

    // The same context gives the same cost in any view: consistent like `Context`.
    let p = pairs(&[("a", "d"), ("d", "f")]);
    let one = implied_costs(&ord, &p, &names(&["e", "b"]));
    let two = implied_costs(&ord, &p, &names(&["b", "a", "e"]));
    assert_eq!((one[0], one[1]), (two[2], two[0]));
}

#[test]
fn implied_target_examples_follow_their_own_pairs() {
    let e = engine_with(
        campus_frames(),
        ExampleConfig {
            target_rule: TargetRule::Implied,
            uniform_context_share: 0.5,
            ..ExampleConfig::default()
        },
    )
    .unwrap();
    for i in 0..24 {
        let ex = e.example(9, i, &DatasetKind::ALL).unwrap();
        let want = implied_costs(&ex.ordering, &ex.pairs, &ex.terrains);
        assert_eq!(ex.terrain_costs, want, "example {i}");
        for (k, &l) in ex.labels.iter().enumerate() {
            let c = if l == NO_LABEL {
                0.0
            } else {
                want[usize::from(l)]
            };
            assert_eq!(ex.target[k], c);
        }
        // Each pair's preferred terrain is cheaper where both are in view.
        for (a, b) in &ex.pairs {
            let pos = |t: &str| ex.terrains.iter().position(|x| x == t);
            if let (Some(ia), Some(ib)) = (pos(a), pos(b)) {
                assert!(want[ia] < want[ib], "{a} vs {b} in example {i}");
            }
        }
    }
}
