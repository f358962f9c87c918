//! The shipped weights (`models/default`) follow the preference context: on held-out campus
//! views (demo worlds, never used for training or validation), the realistic context and the
//! same pairs inverted give costmaps whose per-pixel Spearman correlation is strongly negative.

use pacer_eval::demo::{self, DemoConfig};
use pacer_model::{bundled_model_dir, CostmapGenerator};

#[test]
fn realistic_and_inverted_contexts_give_anticorrelated_costmaps() {
    let device = burn::prelude::Device::flex();
    let gen = CostmapGenerator::load(&bundled_model_dir(), &device)
        .expect("the shipped model in models/default loads");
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
            "seed {seed}: terrains {:?}, Spearman realistic vs inverted {rho:.3}",
            r.example.terrains
        );
        rhos.push(rho);
    }
    let mean = rhos.iter().sum::<f64>() / rhos.len() as f64;
    eprintln!("mean Spearman {mean:.3} over {} held-out views", rhos.len());
    assert!(
        rhos.iter().all(|&r| r < 0.0),
        "every view must be anti-correlated: {rhos:?}"
    );
    assert!(
        mean <= -0.5,
        "mean Spearman {mean:.3} is not strongly negative"
    );
}
