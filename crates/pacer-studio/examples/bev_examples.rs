//! Writes the studio's shipped example BEV frames, `examples/bev/NAME.png` and
//! `NAME_mask.png` (white = valid), from the demo's held-out views of two world seeds, so
//! that they can be remade: `cargo run --release -p pacer-studio --example bev_examples`.

use pacer_core::TerrainLibrary;
use pacer_eval::demo::{demo_example, DemoConfig};

fn main() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/bev");
    std::fs::create_dir_all(&root).unwrap();
    let lib = TerrainLibrary::load(&pacer_core::terrain::bundled_terrain_dir()).unwrap();
    for (name, seed) in [("campus_a", 7u64), ("campus_b", 11)] {
        let ex = demo_example(
            &lib,
            &DemoConfig {
                seed,
                ..DemoConfig::default()
            },
        )
        .unwrap();
        let (w, h) = ex.dimensions();
        let mask = image::GrayImage::from_fn(w, h, |x, y| {
            image::Luma([if ex.valid[(y * w + x) as usize] {
                255
            } else {
                0
            }])
        });
        pacer_core::write_png(&ex.bev, &root.join(format!("{name}.png"))).unwrap();
        let m = root.join(format!("{name}_mask.png"));
        mask.save(&m).unwrap();
        println!("{name}: world seed {seed}, terrains {:?}", ex.terrains);
    }
}
