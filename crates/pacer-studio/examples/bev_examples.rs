//! Writes the studio's shipped example BEV frames, `examples/bev/NAME.png` and
//! `NAME_mask.png` (white = valid), from the demo's held-out views of two world seeds, and the
//! shipped example context `examples/context/` (one 32 x 32 patch of each terrain of
//! `campus_a`, cut from that frame, and a `context.yaml` ranking them in the realistic
//! order), so that they can be remade:
//! `cargo run --release -p pacer-studio --example bev_examples`.

use std::fmt::Write as _;
use std::path::Path;

use pacer_core::TerrainLibrary;
use pacer_data::{Example, Ordering};
use pacer_eval::demo::{demo_example, DemoConfig};

const PATCH: u32 = 32;

fn main() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
    let bev_dir = root.join("bev");
    std::fs::create_dir_all(&bev_dir).unwrap();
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
        pacer_core::write_png(&ex.bev, &bev_dir.join(format!("{name}.png"))).unwrap();
        let m = bev_dir.join(format!("{name}_mask.png"));
        mask.save(&m).unwrap();
        println!("{name}: world seed {seed}, terrains {:?}", ex.terrains);
        if name == "campus_a" {
            write_context(&ex, &root.join("context"));
        }
    }
}

/// The block of one terrain nearest the robot (the bottom rows), on an 8-pixel grid, whose
/// every pixel is valid and of that terrain: `(x, y)` of its top-left corner.
fn nearest_block(ex: &Example, label: u16) -> Option<(u32, u32)> {
    let (w, h) = ex.dimensions();
    let pure = |x0: u32, y0: u32| {
        (y0..y0 + PATCH).all(|y| {
            (x0..x0 + PATCH).all(|x| {
                let i = (y * w + x) as usize;
                ex.valid[i] && ex.labels[i] == label
            })
        })
    };
    (0..=(h - PATCH) / 8).rev().find_map(|by| {
        let y = by * 8;
        // Of a row's candidates, the one nearest the image's centre column: the robot's path.
        let mut xs: Vec<u32> = (0..=(w - PATCH) / 8).map(|bx| bx * 8).collect();
        xs.sort_by_key(|x| (i64::from(*x + PATCH / 2) - i64::from(w / 2)).abs());
        xs.into_iter().find(|&x| pure(x, y)).map(|x| (x, y))
    })
}

/// `examples/context/`: a patch per terrain of the view with a pure block, and a context whose
/// pairs chain the terrains in the realistic order (most preferred first).
fn write_context(ex: &Example, dir: &Path) {
    std::fs::create_dir_all(dir.join("patches")).unwrap();
    let realistic = Ordering::realistic();
    let mut found: Vec<(String, (u32, u32))> = ex
        .terrains
        .iter()
        .enumerate()
        .filter_map(|(i, t)| nearest_block(ex, i as u16).map(|b| (t.clone(), b)))
        .collect();
    found.sort_by_key(|(t, _)| realistic.tier_of(t).unwrap_or(usize::MAX));
    let mut yaml = String::from(
        "# Cut from examples/bev/campus_a.png (see the README's \"Writing a context\"):\n\
         # one 32 x 32 patch of each terrain in view, from the rows nearest the robot.\n\
         # Each pair reads \"I prefer the first terrain to the second\".\n",
    );
    for (t, (x, y)) in &found {
        let _ = writeln!(
            yaml,
            "#   patches/{t}.png: crop [{x}, {y}, {PATCH}, {PATCH}]"
        );
        let patch = image::imageops::crop_imm(&ex.bev, *x, *y, PATCH, PATCH).to_image();
        pacer_core::write_png(&patch, &dir.join(format!("patches/{t}.png"))).unwrap();
    }
    yaml += "patch_size: 32\npairs:\n";
    for pair in found.windows(2) {
        let (a, b) = (&pair[0].0, &pair[1].0);
        if realistic.tier_of(a) == realistic.tier_of(b) {
            continue;
        }
        let _ = writeln!(
            yaml,
            "  - preferred: {{ file: patches/{a}.png, terrain: {a} }}\n    other:     {{ file: patches/{b}.png, terrain: {b} }}"
        );
    }
    std::fs::write(dir.join("context.yaml"), yaml).unwrap();
    println!(
        "context: {:?}",
        found.iter().map(|(t, _)| t).collect::<Vec<_>>()
    );
}
