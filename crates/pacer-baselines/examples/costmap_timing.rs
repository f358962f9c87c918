//! Times the two baselines' costmaps on rendered views of a held-out campus world.
//!
//! ```text
//! cargo run --release -p pacer-baselines --example costmap_timing [CLASSIFIER_DIR STERLING_DIR]
//! ```
//!
//! Defaults to the shipped `models/baselines/{classifier,sterling}`. Prints the median wall
//! time per costmap of each, the STERLING preference fit, and the mean per-pixel agreement of
//! the classifier's costs with the true ones (a sanity figure, not the benchmark).

use std::time::Instant;

use burn::prelude::Device;
use pacer_baselines::sterling::labelled_patches;
use pacer_baselines::{bundled_dir, Classifier, Sterling};
use pacer_core::TerrainLibrary;
use pacer_data::source::{derive_rng, ViewSource};
use pacer_data::world_source::WorldSource;
use pacer_data::{BevCamera, Ordering, TerrainSplits};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (cdir, sdir) = match args.as_slice() {
        [c, s] => (c.into(), s.into()),
        _ => (bundled_dir("classifier"), bundled_dir("sterling")),
    };
    let dev = Device::flex();
    let classifier = Classifier::load(&cdir, &dev)?;
    let sterling = Sterling::load(&sdir, &dev)?;
    let lib = TerrainLibrary::load(&pacer_core::terrain::bundled_terrain_dir())?;
    let splits = TerrainSplits::new(&lib);
    let src = WorldSource::generate(&lib, &splits, 1, 1024, 4_242_424, &BevCamera::default())?;
    let ordering = Ordering::realistic();

    let t = Instant::now();
    let patches = labelled_patches(&src, 64, 24, 1)?;
    let cut = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let utility = sterling.fit_preference(&patches, &ordering, 0)?;
    let fit = t.elapsed().as_secs_f64();
    println!(
        "sterling fit: {} patches cut in {:.2} s, fitted in {:.2} s; k = {}, purity {:.3}",
        patches.len(),
        cut,
        fit,
        utility.report().k,
        utility.report().purity
    );

    // The same fit from 32 x 32 bank patches (mirror-tiled to 64 by `embed`).
    let bank = pacer_data::PatchBank::build(
        &src,
        &pacer_data::BankConfig {
            per_terrain: 24,
            ..Default::default()
        },
        1,
    )?;
    let small: Vec<(image::RgbImage, String)> = bank
        .keys()
        .flat_map(|k| {
            bank.patches(k)
                .iter()
                .map(move |p| (p.image.clone(), k.to_owned()))
        })
        .collect();
    let utility32 = sterling.fit_preference(&small, &ordering, 0)?;
    println!(
        "sterling fit on {} 32 px bank patches: k = {}, purity {:.3}",
        small.len(),
        utility32.report().k,
        utility32.report().purity
    );

    let mut rng = derive_rng(7, 7, 7);
    let (mut tc, mut ts) = (Vec::new(), Vec::new());
    let (mut err_c, mut err_s, mut err_s32, mut n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    for _ in 0..20 {
        let key = src.sample_key(&mut rng)?;
        let view = src.render(&key)?;
        let names = src.scene_labels(key.scene);
        let t = Instant::now();
        let mc = classifier.costmap(&view.rgb, &view.valid, &ordering)?;
        tc.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let ms = utility.costmap(&view.rgb, &view.valid)?;
        ts.push(t.elapsed().as_secs_f64() * 1e3);
        let m32 = utility32.costmap(&view.rgb, &view.valid)?;
        for (i, &v) in view.valid.iter().enumerate() {
            if !v {
                continue;
            }
            let name = names
                .iter()
                .find(|(l, _)| *l == view.labels[i])
                .map(|(_, n)| n.as_str());
            if let Some(truth) = name.and_then(|n| ordering.cost(n)) {
                err_c += f64::from((mc.costs()[i] - truth).abs());
                err_s += f64::from((ms.costs()[i] - truth).abs());
                err_s32 += f64::from((m32.costs()[i] - truth).abs());
                n += 1;
            }
        }
    }
    println!(
        "classifier: median {:.1} ms per costmap; sterling: median {:.1} ms per costmap",
        median(tc),
        median(ts)
    );
    println!(
        "mean |cost - true cost| over valid pixels: classifier {:.3}, sterling {:.3} \
         (fitted on 32 px patches: {:.3})",
        err_c / n as f64,
        err_s / n as f64,
        err_s32 / n as f64
    );
    Ok(())
}
