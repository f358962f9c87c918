//! Bad model folders given to `costmap`, `demo`, `eval` and `train --validate`: missing weights,
//! missing or bad config, damaged safetensors, non-finite weights, a checksum mismatch. Each must
//! fail with one line naming the file and the problem, before any work is done.

use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};

use super::{arg, run_table, Case};

/// One bad model folder: its name, how it is made from a good one, and what the error says.
struct BadModel {
    name: &'static str,
    needles: &'static [&'static str],
    make: fn(&Path, &[u8]),
}

/// Bytes of `good` (a safetensors file) with every weight replaced by NaN.
fn all_nan(good: &[u8]) -> Vec<u8> {
    every_weight(good, |_| f32::NAN)
}

/// Bytes of `good` with every weight `w` replaced by `f(w)`.
fn every_weight(good: &[u8], f: impl Fn(f32) -> f32) -> Vec<u8> {
    let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
    let mut b = good.to_vec();
    for c in b[8 + n..].chunks_exact_mut(4) {
        let w = f32::from_le_bytes(c.try_into().unwrap());
        c.copy_from_slice(&f(w).to_le_bytes());
    }
    b
}

const WEIGHTS: &str = "model.safetensors";
const CHECKSUM: &str = "model.safetensors.sha256";

fn bad_models() -> Vec<BadModel> {
    vec![
        BadModel {
            name: "missing weights",
            needles: &["model.safetensors: no such weight file"],
            make: |d, _| std::fs::remove_file(d.join(WEIGHTS)).unwrap(),
        },
        BadModel {
            name: "missing config",
            needles: &["config.json: no such config file"],
            make: |d, _| std::fs::remove_file(d.join("config.json")).unwrap(),
        },
        BadModel {
            name: "bad config JSON",
            needles: &["config.json: model config: EOF while parsing"],
            make: |d, _| std::fs::write(d.join("config.json"), "{\"kind\": ").unwrap(),
        },
        BadModel {
            name: "unknown model kind",
            needles: &["config.json: model config: unknown variant `resnet`"],
            make: |d, _| std::fs::write(d.join("config.json"), "{\"kind\": \"resnet\"}").unwrap(),
        },
        BadModel {
            name: "invalid config value",
            needles: &["config.json: invalid model config"],
            make: |d, _| {
                std::fs::write(
                    d.join("config.json"),
                    r#"{"kind": "match", "enc_width": 0, "embed_dim": 8, "heads": 2, "dec_width": 4}"#,
                )
                .unwrap()
            },
        },
        BadModel {
            name: "truncated safetensors",
            needles: &["model.safetensors: weights: truncated: tensor"],
            make: |d, good| {
                std::fs::remove_file(d.join(CHECKSUM)).unwrap();
                std::fs::write(d.join(WEIGHTS), &good[..good.len() * 2 / 3]).unwrap();
            },
        },
        BadModel {
            name: "garbage bytes",
            needles: &["model.safetensors: weights: not a safetensors file"],
            make: |d, _| {
                std::fs::remove_file(d.join(CHECKSUM)).unwrap();
                std::fs::write(d.join(WEIGHTS), b"GIF89a this is a picture, not weights").unwrap();
            },
        },
        BadModel {
            name: "tiny file",
            needles: &["header too small (file is 3 bytes"],
            make: |d, _| {
                std::fs::remove_file(d.join(CHECKSUM)).unwrap();
                std::fs::write(d.join(WEIGHTS), b"abc").unwrap();
            },
        },
        BadModel {
            name: "NaN weights",
            needles: &["model.safetensors: weights: tensor", "non-finite values"],
            make: |d, good| {
                std::fs::remove_file(d.join(CHECKSUM)).unwrap();
                std::fs::write(d.join(WEIGHTS), all_nan(good)).unwrap();
            },
        },
        BadModel {
            name: "config as a list",
            needles: &[
                "config.json: invalid model config: the file is a list, not one JSON object",
            ],
            make: |d, _| std::fs::write(d.join("config.json"), "[1, 2]").unwrap(),
        },
        BadModel {
            name: "config with a nested object",
            needles: &["config.json: invalid model config: field `enc_width` is an object"],
            make: |d, _| {
                std::fs::write(
                    d.join("config.json"),
                    r#"{"kind": "match", "enc_width": {"value": 16}, "embed_dim": 8, "heads": 2, "dec_width": 4}"#,
                )
                .unwrap()
            },
        },
        BadModel {
            name: "weights scaled by 1e30 with a matching checksum",
            needles: &[
                "model.safetensors: weights: tensor",
                "scaled or damaged weights",
            ],
            make: |d, good| {
                let b = every_weight(good, |w| w * 1e30);
                pacer_model::store::write_weights_with_checksum(&d.join(WEIGHTS), &b).unwrap();
            },
        },
        BadModel {
            name: "all-zero weights with a matching checksum",
            needles: &["model.safetensors: weights: every weight is 0"],
            make: |d, good| {
                let b = every_weight(good, |_| 0.0);
                pacer_model::store::write_weights_with_checksum(&d.join(WEIGHTS), &b).unwrap();
            },
        },
        BadModel {
            name: "checksum mismatch",
            needles: &[
                "model.safetensors does not match",
                "model.safetensors.sha256: the file is damaged or was replaced",
            ],
            make: |d, good| {
                // One flipped bit in the last weight: a valid, finite file, only the checksum
                // can tell.
                let mut b = good.to_vec();
                let last = b.len() - 2;
                b[last] ^= 0x01;
                std::fs::write(d.join(WEIGHTS), b).unwrap();
            },
        },
    ]
}

/// A copy of the model folder `good` in `root/name`, damaged by `bad.make`.
fn damaged(root: &Path, good: &Path, bad: &BadModel) -> PathBuf {
    let dir = root.join(bad.name.replace(' ', "_"));
    std::fs::create_dir_all(&dir).unwrap();
    for f in [WEIGHTS, CHECKSUM, "config.json"] {
        std::fs::copy(good.join(f), dir.join(f)).unwrap();
    }
    let bytes = std::fs::read(good.join(WEIGHTS)).unwrap();
    (bad.make)(&dir, &bytes);
    dir
}

/// The good tiny model, the damaged copies of it, and a BEV + context for `costmap`.
struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
    models: Vec<(BadModel, String)>,
}

impl Fixture {
    fn new() -> Fixture {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().to_path_buf();
        let good = crate::tiny_model(&root);
        assert!(
            good.join(CHECKSUM).is_file(),
            "save_model writes the checksum"
        );
        let bev = RgbImage::from_fn(256, 128, |x, y| Rgb([x as u8, (y * 2) as u8, 90]));
        bev.save(root.join("bev.png")).unwrap();
        RgbImage::from_pixel(32, 32, Rgb([200, 10, 10]))
            .save(root.join("a.png"))
            .unwrap();
        RgbImage::from_pixel(32, 32, Rgb([10, 200, 10]))
            .save(root.join("b.png"))
            .unwrap();
        std::fs::write(
            root.join("ctx.yaml"),
            "pairs:\n  - preferred: {file: a.png}\n    other: {file: b.png}\n",
        )
        .unwrap();
        let models = bad_models()
            .into_iter()
            .map(|bad| {
                let m = arg(&damaged(&root, &good, &bad));
                (bad, m)
            })
            .collect();
        Fixture {
            _dir: dir,
            root,
            models,
        }
    }

    fn path(&self, name: &str) -> String {
        arg(&self.root.join(name))
    }
}

/// `name` for a table row, which wants a `&'static str`.
fn row_name(command: &str, bad: &BadModel) -> &'static str {
    Box::leak(format!("{command}: {}", bad.name).into_boxed_str())
}

#[test]
fn bad_model_folders_are_refused_by_costmap_demo_and_eval() {
    let f = Fixture::new();
    let (bev, ctx) = (f.path("bev.png"), f.path("ctx.yaml"));
    let mut cases = Vec::new();
    for (bad, model) in &f.models {
        let slug = bad.name.replace(' ', "_");
        let (cm_out, demo_out) = (
            f.path(&format!("cm_{slug}")),
            f.path(&format!("demo_{slug}")),
        );
        let costmap = |inference: &'static str| {
            vec![
                "costmap",
                "--bev",
                &bev,
                "--context",
                &ctx,
                "--out",
                &cm_out,
                "--inference",
                inference,
            ]
        };
        let commands: [(&str, Vec<&str>); 4] = [
            ("costmap", costmap("fast")),
            ("costmap --inference burn", costmap("burn")),
            ("demo", vec!["demo", "--out", &demo_out]),
            // Fails before the suite runs (the quick suite would take minutes).
            ("eval", vec!["eval", "--suite", "quick", "--no-baselines"]),
        ];
        for (command, mut args) in commands {
            args.extend(["--model", model.as_str()]);
            cases.push(Case::new(row_name(command, bad), &args, 1, bad.needles));
        }
    }
    run_table(&cases);
    // `costmap` writes nothing when it cannot load its model.
    let left: Vec<_> = std::fs::read_dir(&f.root)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("cm_"))
        .collect();
    assert!(left.is_empty(), "outputs of failed costmap runs: {left:?}");
}

#[test]
fn bad_model_folders_are_refused_by_train_validate() {
    // `train --validate` builds the smoke preset's validation data (about 10 s) before it
    // loads the models, so this table has its own test, run beside the other.
    let f = Fixture::new();
    let run = f.path("run");
    let cases: Vec<Case> = f
        .models
        .iter()
        .filter(|(bad, _)| !matches!(bad.name, "tiny file" | "unknown model kind"))
        .map(|(bad, model)| {
            let args = [
                "train",
                "--preset",
                "smoke",
                "--run",
                &run,
                "--validate",
                model,
            ];
            Case::new(row_name("train --validate", bad), &args, 1, bad.needles)
        })
        .collect();
    assert_eq!(cases.len(), 12);
    run_table(&cases);
}

#[test]
fn the_good_model_folder_of_the_table_loads() {
    // The damaged folders are copies of this one: it must work, or the table proves nothing.
    // Its config is saved with a UTF-8 byte-order mark, as Windows editors write it, which JSON
    // readers may skip and pacer does.
    let tmp = tempfile::tempdir().unwrap();
    let good = crate::tiny_model(tmp.path());
    let config = good.join("config.json");
    let text = std::fs::read_to_string(&config).unwrap();
    std::fs::write(&config, format!("\u{feff}{text}")).unwrap();
    let out = tmp.path().join("demo");
    let o = super::run_pacer(&[
        "demo".into(),
        "--model".into(),
        arg(&good),
        "--out".into(),
        arg(&out),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
