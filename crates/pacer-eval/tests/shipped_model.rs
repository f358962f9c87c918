//! The shipped weights (`models/default`, and the paper-topology `models/unet`) follow the
//! preference context: on held-out campus views (demo worlds, never used for training or
//! validation), the realistic context and the same pairs inverted give costmaps whose
//! per-pixel Spearman correlation is strongly negative.

use pacer_eval::demo::{self, DemoConfig};
use pacer_model::{bundled_model_dir, CostmapGenerator};

/// Spearman correlations of the realistic and the inverted context's costmaps of the model
/// in `dir` on the three held-out demo views.
fn demo_spearmans(dir: &std::path::Path) -> Vec<f64> {
    let device = burn::prelude::Device::flex();
    let gen = CostmapGenerator::load(dir, &device)
        .unwrap_or_else(|e| panic!("the shipped model in {} loads: {e}", dir.display()));
    let terrain = pacer_core::terrain::bundled_terrain_dir();
    let mut rhos = Vec::new();
    for seed in 0..3 {
        let cfg = DemoConfig {
            seed,
            world_size: 768,
            ..DemoConfig::default()
        };
        let r = demo::run(&gen, &terrain, &cfg).expect("demo scenario runs");
        let rho = r.spearman.expect("costmaps are not constant");
        eprintln!(
            "{} seed {seed}: terrains {:?}, Spearman realistic vs inverted {rho:.3}",
            dir.display(),
            r.example.terrains
        );
        rhos.push(rho);
    }
    let mean = rhos.iter().sum::<f64>() / rhos.len() as f64;
    eprintln!("mean Spearman {mean:.3} over {} held-out views", rhos.len());
    rhos
}

fn assert_anticorrelated(rhos: &[f64]) {
    let mean = rhos.iter().sum::<f64>() / rhos.len() as f64;
    assert!(
        rhos.iter().all(|&r| r < 0.0),
        "every view must be anti-correlated: {rhos:?}"
    );
    assert!(
        mean <= -0.5,
        "mean Spearman {mean:.3} is not strongly negative"
    );
}

#[test]
fn realistic_and_inverted_contexts_give_anticorrelated_costmaps() {
    assert_anticorrelated(&demo_spearmans(&bundled_model_dir()));
}

/// The paper-topology network reads the context too (issue #10, item 4): `models/unet-v1`,
/// the plain topology, did not.
#[test]
fn the_paper_topology_network_follows_the_context_too() {
    assert_anticorrelated(&demo_spearmans(&bundled_model_dir().join("../unet")));
}

/// One deployment: a fixed context, drawn as a deployed one is (uniformly from the realistic
/// ordering's pairs), and 24 held-out D_real views of one demo-seeded world.
fn deployment() -> (pacer_core::PreferenceContext, Vec<pacer_data::Example>) {
    use pacer_core::TerrainLibrary;
    use pacer_data::bank::BankConfig;
    use pacer_data::dataset::{ExampleConfig, ExampleEngine};
    use pacer_data::splits::TerrainSplits;
    use pacer_data::world_source::WorldSource;
    use pacer_data::{BevCamera, DatasetKind};
    use std::sync::Arc;

    let lib = TerrainLibrary::load(&pacer_core::terrain::bundled_terrain_dir()).unwrap();
    let splits = TerrainSplits::new(&lib);
    let seed = demo::DEMO_WORLD_SEED + 7;
    let source =
        WorldSource::generate(&lib, &splits, 1, 1024, seed, &BevCamera::default()).unwrap();
    let bank = BankConfig {
        per_terrain: 24,
        max_views: 600,
        ..BankConfig::default()
    };
    let cfg = ExampleConfig {
        uniform_context_share: 1.0,
        ..ExampleConfig::default()
    };
    let engine = ExampleEngine::build(Arc::new(source), &[], cfg, &bank, seed).unwrap();
    let example = |i| engine.example(1, i, &[DatasetKind::Real]).unwrap();
    let context = example(0).context;
    (context, (1..=24).map(example).collect())
}

/// Mean spread (standard deviation across views) of each terrain's mean predicted cost over
/// the deployment's views, with the number of terrains and the range of the terrains' mean
/// costs (the model's own contrast between terrains).
fn cost_spread_across_views(
    model_dir: &std::path::Path,
    context: &pacer_core::PreferenceContext,
    views: &[pacer_data::Example],
) -> (f64, usize, f64) {
    use std::collections::BTreeMap;

    let device = burn::prelude::Device::flex();
    let gen = CostmapGenerator::load(model_dir, &device).expect("model loads");
    // terrain -> mean cost of its pixels in each view where it covers >= 400 pixels.
    let mut per_terrain: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for ex in views {
        let map = gen
            .costmaps(&ex.bev, &ex.valid, &[context])
            .unwrap()
            .remove(0);
        let mut sums = vec![(0.0f64, 0usize); ex.terrains.len()];
        for (p, (&l, &v)) in ex.labels.iter().zip(&ex.valid).enumerate() {
            if v {
                let s = &mut sums[l as usize];
                s.0 += f64::from(map.costs()[p]);
                s.1 += 1;
            }
        }
        for (t, (sum, n)) in ex.terrains.iter().zip(sums) {
            if n >= 400 {
                per_terrain
                    .entry(t.clone())
                    .or_default()
                    .push(sum / n as f64);
            }
        }
    }
    // (mean, spread) per terrain seen in three views or more.
    let stats: Vec<(f64, f64)> = per_terrain
        .iter()
        .filter(|(_, v)| v.len() >= 3)
        .map(|(t, v)| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
            eprintln!(
                "  {t}: mean cost {m:.3}, spread {sd:.3} over {} views",
                v.len()
            );
            (m, sd)
        })
        .collect();
    let n = stats.len();
    let (lo, hi) = stats
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), &(m, _)| {
            (lo.min(m), hi.max(m))
        });
    let spread = stats.iter().map(|&(_, sd)| sd).sum::<f64>() / n.max(1) as f64;
    (spread, n, hi - lo)
}

#[test]
fn one_terrain_costs_the_same_in_every_view_of_a_deployment() {
    let root = bundled_model_dir();
    let v1 = root.with_file_name("default-v1");
    eprintln!("models/default-v1 (per-view target):");
    let (context, views) = deployment();
    let (old, _, old_range) = cost_spread_across_views(&v1, &context, &views);
    eprintln!("models/default:");
    let (spread, terrains, range) = cost_spread_across_views(&root, &context, &views);
    eprintln!(
        "mean spread across views: default {spread:.3} (terrain means span {range:.3}), \
         default-v1 {old:.3} (span {old_range:.3})"
    );
    assert!(terrains >= 4, "only {terrains} terrains seen in 3+ views");
    // The target's smallest step between two tiers of the realistic ordering is 1/6.
    let tier_gap = 1.0 / 6.0;
    assert!(
        spread < 0.5 * tier_gap,
        "one terrain's cost varies by {spread:.3} across views, the tier gap is {tier_gap:.3}"
    );
    // A flat costmap would pass the check above: the spread must also be well below the
    // model's own contrast between the terrains of the deployment.
    assert!(
        spread < 0.5 * range,
        "spread {spread:.3} is not well below the span {range:.3} of the terrains' costs"
    );
}
