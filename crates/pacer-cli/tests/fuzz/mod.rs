//! Structured fuzzing of every loader a user's file reaches (issue #13), on stable Rust with
//! proptest: each target starts from valid files and mutates them (byte flips, truncation,
//! forged header fields, random field values), plus fully random input, and asserts that the
//! loader returns (never panics) and that what it accepts is well formed.
//!
//! - quick run: part of `cargo test` (`PACER_FUZZ_CASES`, default 256 cases per target);
//! - long run: `PACER_FUZZ_CASES=20000 PACER_FUZZ_SEED=7 cargo test -p pacer-cli --test cli
//!   fuzz -- --nocapture` (prints the cases run per target);
//! - corpus: `tests/fuzz/corpus/TARGET/*` are inputs that once crashed or were accepted
//!   wrongly; every run replays them first. A new failure's input goes there.

use std::path::{Path, PathBuf};

use pacer_core::costmap_io::{costmap_from_pgm, parse_nav2_yaml};
use pacer_core::{Costmap, InputLimits, PreferenceContext};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};

mod loaders;

/// Cases per target (`PACER_FUZZ_CASES`).
fn cases() -> u32 {
    std::env::var("PACER_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(256)
}

/// The runner of one target: seeded from `PACER_FUZZ_SEED` and the target's name, so runs are
/// reproducible and targets do not share a sequence.
fn runner(target: &str) -> TestRunner {
    let seed: u64 = std::env::var("PACER_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(13);
    let mut bytes = [0u8; 32];
    bytes[..8].copy_from_slice(&seed.to_le_bytes());
    for (i, b) in target.bytes().enumerate() {
        bytes[8 + i % 24] ^= b;
    }
    let config = Config {
        cases: cases(),
        failure_persistence: None,
        ..Config::default()
    };
    TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &bytes))
}

/// Runs `check` on every corpus file of `target`, then on `cases()` generated inputs; panics
/// with the shrunk failing input. Returns the number of cases run.
fn fuzz<S: Strategy>(
    target: &str,
    strategy: S,
    check: impl Fn(S::Value) -> Result<(), TestCaseError>,
    from_corpus: impl Fn(Vec<u8>) -> S::Value,
) -> usize
where
    S::Value: std::fmt::Debug,
{
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fuzz/corpus")
        .join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|d| d.map(|e| e.unwrap().path()).collect())
        .unwrap_or_default();
    files.sort();
    for f in &files {
        let input = from_corpus(std::fs::read(f).unwrap());
        if let Err(e) = check(input) {
            panic!("{target}: corpus file {} fails again: {e}", f.display());
        }
    }
    let mut run = runner(target);
    if let Err(e) = run.run(&strategy, &check) {
        panic!("{target}: {e}");
    }
    let n = files.len() + cases() as usize;
    eprintln!(
        "fuzz {target}: {n} cases ({} from the corpus), 0 failures",
        files.len()
    );
    n
}

/// Byte-level mutations of `seed`: flips, overwrites, truncation, insertion, or random bytes.
fn mutated(seed: Vec<u8>) -> impl Strategy<Value = Vec<u8>> {
    let len = seed.len().max(1);
    let edits = prop::collection::vec((0..len, any::<u8>(), 0u8..4), 1..8);
    prop_oneof![
        8 => (Just(seed.clone()), edits, 0..=len).prop_map(|(mut b, edits, cut)| {
            for (i, v, kind) in edits {
                match kind {
                    0 if i < b.len() => b[i] ^= v | 1,
                    1 if i < b.len() => b[i] = v,
                    2 => b.insert(i.min(b.len()), v),
                    _ => {}
                }
            }
            if cut < b.len() / 2 {
                b.truncate(b.len() - cut);
            }
            b
        }),
        1 => prop::collection::vec(any::<u8>(), 0..256),
    ]
}

/// A valid `.npy` of an `h x w` costmap with some NaN cells.
fn npy_seed(h: usize, w: usize) -> Vec<u8> {
    let cost: Vec<f32> = (0..h * w).map(|i| (i % 7) as f32 / 6.0).collect();
    let valid: Vec<bool> = (0..h * w).map(|i| i % 5 != 0).collect();
    Costmap::new(h, w, cost, valid)
        .unwrap()
        .npy_bytes()
        .unwrap()
}

/// An npy whose header's shape is replaced by `(a, b)` (forged sizes; the payload stays).
fn npy_forged_shape(a: u64, b: u64) -> Vec<u8> {
    let seed = npy_seed(3, 4);
    let text = String::from_utf8_lossy(&seed[10..]).into_owned();
    let start = text.find("(3, 4)").unwrap();
    let header = format!("{}({a}, {b}){}", &text[..start], &text[start + 6..]);
    let mut out = seed[..10].to_vec();
    out.extend_from_slice(header.as_bytes());
    out
}

fn check_costmap(map: &Costmap) -> Result<(), TestCaseError> {
    prop_assert_eq!(map.costs().len(), map.width() * map.height());
    prop_assert!(map.width() > 0 && map.height() > 0);
    prop_assert!(map.costs().iter().all(|c| (0.0..=1.0).contains(c)));
    Ok(())
}

#[test]
fn fuzz_npy_costmaps() {
    let limits = InputLimits::with_max_side(64).unwrap();
    let strategy = prop_oneof![
        4 => mutated(npy_seed(3, 4)),
        1 => (0u64..u64::MAX, 0u64..100_000).prop_map(|(a, b)| npy_forged_shape(a, b)),
    ];
    fuzz(
        "npy",
        strategy,
        |bytes| {
            if let Ok(map) = Costmap::from_npy_bytes(&bytes, &limits) {
                check_costmap(&map)?;
                prop_assert!(map.width() <= 64 && map.height() <= 64);
            }
            Ok(())
        },
        |b| b,
    );
}

#[test]
fn fuzz_nav2_yaml_and_pgm() {
    let limits = InputLimits::with_max_side(64).unwrap();
    let map = Costmap::new(
        3,
        4,
        (0..12).map(|i| i as f32 / 11.0).collect(),
        (0..12).map(|i| i != 5).collect(),
    )
    .unwrap();
    let (yaml, pgm) = map.nav2_bytes("m.pgm").unwrap();
    // The corpus holds PGMs; the YAML side is mutated as text.
    let strategy = (mutated(yaml), mutated(pgm));
    fuzz(
        "pgm",
        strategy,
        |(yaml, pgm)| {
            let text = String::from_utf8_lossy(&yaml);
            let y = match parse_nav2_yaml(&text) {
                Ok(y) => {
                    prop_assert!(y.resolution > 0.0 && y.resolution.is_finite());
                    y
                }
                Err(_) => parse_nav2_yaml(&String::from_utf8_lossy(
                    &Costmap::filled(1, 1, 0.0).nav2_bytes("m.pgm").unwrap().0,
                ))
                .unwrap(),
            };
            if let Ok(m) = costmap_from_pgm(&pgm, &y, &limits) {
                check_costmap(&m)?;
            }
            Ok(())
        },
        |b| {
            let (yaml, _) = Costmap::filled(1, 1, 0.0).nav2_bytes("m.pgm").unwrap();
            (yaml, b)
        },
    );
}

/// Fixture files a fuzzed context may name.
fn context_fixtures(dir: &Path) {
    use image::{Rgb, RgbImage};
    std::fs::create_dir_all(dir.join("p")).unwrap();
    RgbImage::from_pixel(32, 32, Rgb([200, 10, 10]))
        .save(dir.join("p/a.png"))
        .unwrap();
    RgbImage::from_pixel(40, 20, Rgb([10, 200, 10]))
        .save(dir.join("p/b.png"))
        .unwrap();
    image::GrayImage::new(8, 8)
        .save(dir.join("p/g.png"))
        .unwrap();
    std::fs::write(dir.join("p/junk.png"), b"\x89PNG\r\n\x1a\n junk").unwrap();
}

/// One patch entry of a generated context.
fn patch_entry() -> impl Strategy<Value = String> {
    let file = prop::sample::select(vec![
        "p/a.png",
        "p/b.png",
        "./p/a.png",
        "p/../p/a.png",
        "p/g.png",
        "p/junk.png",
        "nope.png",
        "p",
        "/dev/null",
        "",
    ]);
    let crop = prop::option::of(prop::array::uniform4(prop_oneof![0u32..64, any::<u32>()]));
    let terrain = prop::option::of(prop::sample::select(vec!["grass", "mulch", "x"]));
    (file, crop, any::<bool>(), terrain).prop_map(|(f, crop, as_image, terrain)| {
        let mut fields = Vec::new();
        match (as_image, crop) {
            (true, Some(c)) => {
                fields.push(format!("image: \"{f}\""));
                fields.push(format!("crop: [{}, {}, {}, {}]", c[0], c[1], c[2], c[3]));
            }
            (true, None) => fields.push(format!("image: \"{f}\"")),
            (false, _) => fields.push(format!("file: \"{f}\"")),
        }
        if let Some(t) = terrain {
            fields.push(format!("terrain: {t}"));
        }
        format!("{{{}}}", fields.join(", "))
    })
}

fn context_yaml() -> impl Strategy<Value = Vec<u8>> {
    let pairs = prop::collection::vec((patch_entry(), patch_entry()), 0..11);
    let size = prop::option::of(prop_oneof![0u32..80, any::<u32>()]);
    let structured = (pairs, size).prop_map(|(pairs, size)| {
        let mut s = String::new();
        if let Some(z) = size {
            s.push_str(&format!("patch_size: {z}\n"));
        }
        s.push_str("pairs:\n");
        for (a, b) in pairs {
            s.push_str(&format!("  - preferred: {a}\n    other: {b}\n"));
        }
        s.into_bytes()
    });
    let valid = b"pairs:\n  - preferred: {file: p/a.png, terrain: a}\n    other: {image: p/b.png, crop: [0, 0, 20, 20]}\n".to_vec();
    prop_oneof![4 => structured, 1 => mutated(valid)]
}

#[test]
fn fuzz_context_yaml() {
    let dir = tempfile::tempdir().unwrap();
    context_fixtures(dir.path());
    let limits = InputLimits::with_max_side(512).unwrap();
    let path = dir.path().join("ctx.yaml");
    fuzz(
        "context",
        context_yaml(),
        |yaml| {
            std::fs::write(&path, &yaml).unwrap();
            match PreferenceContext::load_yaml_limited(&path, &limits) {
                Ok(ctx) => {
                    prop_assert!((1..=pacer_core::context::MAX_PAIRS).contains(&ctx.len()));
                    let (w, h) = ctx.patch_size();
                    prop_assert!(w == h && (1..=pacer_core::MAX_PATCH_SIZE).contains(&w));
                }
                Err(e) => {
                    let text = e.to_string();
                    prop_assert!(text.contains("ctx.yaml") || text.contains("p/"), "{}", text);
                    prop_assert!(!text.contains('\n'), "multi-line error: {}", text);
                }
            }
            Ok(())
        },
        |b| b,
    );
}
