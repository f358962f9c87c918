//! Bad input to `train`, `data world`, `data splits`, `data preview`, `data import` and `eval`
//! (issue #13), and the outputs those commands must (not) leave behind.

use std::path::{Path, PathBuf};

use image::{GrayImage, Luma, Rgb, RgbImage};

use super::{arg, png_claiming, run_pacer, run_table, Case};

/// A terrain folder with one texture of each named campus class and novel kind, copied from
/// the shipped data/terrain.
fn terrain(root: &Path, name: &str, campus: &[&str], novel: &[&str]) -> PathBuf {
    copy_terrain(&root.join(name), campus, novel, 1)
}

/// A terrain folder in `out` with the first `per_class` textures of each named campus class
/// and novel kind of the shipped data/terrain, and the shipped metadata lines of those classes.
pub(crate) fn copy_terrain(
    out: &Path,
    campus: &[&str],
    novel: &[&str],
    per_class: usize,
) -> PathBuf {
    let shipped = pacer_core::terrain::bundled_terrain_dir();
    for (group, classes) in [("campus", campus), ("novel", novel)] {
        for class in classes {
            let src = shipped.join(group).join(class);
            let mut files: Vec<PathBuf> = std::fs::read_dir(&src)
                .unwrap()
                .map(|e| e.unwrap().path())
                .filter(|p| p.extension().is_some_and(|e| e == "png"))
                .collect();
            files.sort();
            let dst = out.join(group).join(class);
            std::fs::create_dir_all(&dst).unwrap();
            for f in files.iter().take(per_class) {
                std::fs::copy(f, dst.join(f.file_name().unwrap())).unwrap();
            }
        }
    }
    std::fs::create_dir_all(out).unwrap();
    std::fs::write(
        out.join(pacer_core::TERRAIN_META_FILE),
        shipped_meta_lines(campus, novel),
    )
    .unwrap();
    out.to_path_buf()
}

/// The shipped terrains.yaml cut down to the entries of the named classes (section headers
/// kept), so a copied folder keeps the shipped roles and tiers.
pub(crate) fn shipped_meta_lines(campus: &[&str], novel: &[&str]) -> String {
    let shipped = pacer_core::terrain::bundled_terrain_dir();
    let text = std::fs::read_to_string(shipped.join(pacer_core::TERRAIN_META_FILE)).unwrap();
    let mut out = String::new();
    let mut keep: &[&str] = &[];
    for line in text.lines() {
        let t = line.trim_start();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        if t.len() == line.len() {
            keep = match t {
                "campus:" => campus,
                "novel:" => novel,
                _ => &[],
            };
            out.push_str(line);
            out.push('\n');
        } else if keep.contains(&t.split(':').next().unwrap_or_default()) {
            out.push_str(line);
            out.push('\n');
        }
    }
    out
}

/// Frames of 256 x 128 with a grey label PNG each: class 1 left, class 2 right.
fn frames(root: &Path) -> (PathBuf, PathBuf) {
    let (images, labels) = (root.join("images"), root.join("labels"));
    std::fs::create_dir_all(&images).unwrap();
    std::fs::create_dir_all(&labels).unwrap();
    for f in 0..2u32 {
        let rgb = RgbImage::from_fn(256, 128, |x, y| {
            if x < 128 {
                Rgb([40 + (x * 7 + y * 3 + f) as u8 % 30, 140, 40])
            } else {
                Rgb([150, 150, 150 + (x * 5 + y * 11) as u8 % 20])
            }
        });
        let lab = GrayImage::from_fn(256, 128, |x, _| Luma([if x < 128 { 1 } else { 2 }]));
        rgb.save(images.join(format!("f{f}.png"))).unwrap();
        lab.save(labels.join(format!("f{f}.png"))).unwrap();
    }
    (images, labels)
}

/// The fixtures of the tables, in one temp dir.
struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
}

impl Fixture {
    fn new() -> Fixture {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().to_path_buf();
        Fixture { _dir: dir, root }
    }

    fn p(&self, name: &str) -> String {
        arg(&self.root.join(name))
    }

    fn write(&self, name: &str, bytes: &[u8]) -> String {
        let p = self.root.join(name);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(&p, bytes).unwrap();
        arg(&p)
    }
}

fn case(name: &'static str, args: Vec<String>, code: i32, needles: &[&str]) -> Case {
    Case {
        name,
        args,
        code,
        needles: needles.iter().map(|s| s.to_string()).collect(),
    }
}

fn argv(parts: &[&str]) -> Vec<String> {
    parts.iter().map(|s| s.to_string()).collect()
}

#[test]
fn train_bad_inputs_fail_with_one_line_naming_the_input() {
    let f = Fixture::new();
    let missing_run = f.p("does_not_exist");
    let cfg = f.write("c.toml", b"batch_size = 4\n");
    let bad_cfg = f.write("bad.toml", b"batch_size = \"four\"\n");
    let train = |rest: &[&str]| {
        [&["train"][..], rest]
            .concat()
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
    };
    let cases = vec![
        case(
            "resume of a directory without a run",
            train(&["--run", &missing_run, "--resume"]),
            1,
            &["no run to resume", "does_not_exist", "train.toml"],
        ),
        case(
            "resume with --set",
            train(&["--run", &missing_run, "--resume", "--set", "batch_size=8"]),
            2,
            &["--resume", "cannot be used with", "--set"],
        ),
        case(
            "resume with --preset",
            train(&["--run", &missing_run, "--resume", "--preset", "smoke"]),
            2,
            &["--resume", "cannot be used with", "--preset"],
        ),
        case(
            "resume with --config",
            train(&["--run", &missing_run, "--resume", "--config", &cfg]),
            2,
            &["--resume", "cannot be used with", "--config"],
        ),
        case(
            "unknown preset",
            train(&["--preset", "huge", "--print-config"]),
            2,
            &["huge", "finetune"],
        ),
        case(
            "preset and config together",
            train(&["--preset", "smoke", "--config", &cfg, "--print-config"]),
            2,
            &["cannot be used with"],
        ),
        case(
            "missing config file",
            train(&["--config", &f.p("nope.toml"), "--print-config"]),
            1,
            &["nope.toml"],
        ),
        case(
            "config of the wrong type",
            train(&["--config", &bad_cfg, "--print-config"]),
            1,
            &["bad.toml", "batch_size"],
        ),
        case(
            "override of an unknown key",
            train(&[
                "--preset",
                "smoke",
                "--set",
                "no_such_key=1",
                "--print-config",
            ]),
            1,
            &["no_such_key"],
        ),
        case(
            "override without a value",
            train(&["--preset", "smoke", "--set", "batch_size", "--print-config"]),
            1,
            &["batch_size"],
        ),
        case(
            "missing terrain folder",
            train(&[
                "--preset",
                "smoke",
                "--run",
                &f.p("run_t"),
                "--terrain",
                &f.p("no_terrain"),
                "--max-steps",
                "1",
            ]),
            1,
            &["no_terrain"],
        ),
        case(
            "max-steps that is not a number",
            train(&["--max-steps", "many"]),
            2,
            &["--max-steps"],
        ),
    ];
    run_table(&cases);
    assert!(
        !f.root.join("does_not_exist").exists(),
        "a refused resume created its run directory"
    );
}

#[test]
fn preset_help_lists_every_preset() {
    let out = run_pacer(&argv(&["train", "--help"]));
    let help = String::from_utf8_lossy(&out.stdout);
    for p in ["smoke", "default", "unet", "finetune", "consistent"] {
        assert!(
            help.contains(p),
            "train --help does not list `{p}`:\n{help}"
        );
    }
}

/// `--resume` from a checkpoint whose `optim.bpk` or `model.bpk` was cut short says the file is
/// truncated and what to do, not burn's "Record I/O error: failed to fill whole buffer".
#[test]
fn resume_from_a_truncated_checkpoint_file_says_so() {
    let f = Fixture::new();
    let run = f.p("run");
    let first = run_pacer(&argv(&[
        "train",
        "--preset",
        "smoke",
        "--run",
        &run,
        "--max-steps",
        "1",
        "--set",
        "checkpoint_every=1",
    ]));
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let step = std::fs::read_dir(f.root.join("run/checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("step-")
        })
        .max()
        .expect("a checkpoint");
    for file in ["optim.bpk", "model.bpk"] {
        let path = step.join(file);
        let whole = std::fs::read(&path).unwrap();
        std::fs::write(&path, &whole[..whole.len() / 2]).unwrap();
        let again = run_pacer(&argv(&[
            "train",
            "--run",
            &run,
            "--resume",
            "--max-steps",
            "1",
        ]));
        let err = String::from_utf8_lossy(&again.stderr);
        let last = err.lines().last().unwrap_or("");
        assert_eq!(again.status.code(), Some(1), "{file}: {err}");
        assert!(
            last.starts_with("error: ")
                && last.contains(file)
                && last.contains("truncated or damaged")
                && last.contains("to resume from the one before"),
            "{file}: {err}"
        );
        std::fs::write(&path, whole).unwrap();
    }
}

/// Issue #13: nothing said "resumed from step N", and stale temp checkpoints stayed for ever.
#[test]
fn resume_says_its_step_and_removes_stale_temp_checkpoints() {
    let f = Fixture::new();
    let run = f.p("run");
    let first = run_pacer(&argv(&[
        "train",
        "--preset",
        "smoke",
        "--run",
        &run,
        "--max-steps",
        "2",
        "--set",
        "checkpoint_every=1",
    ]));
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let stale = f.root.join("run/checkpoints/.step-00000003.tmp-999999");
    std::fs::create_dir_all(&stale).unwrap();
    std::fs::write(stale.join("optim.bpk"), b"half").unwrap();
    let again = run_pacer(&argv(&[
        "train",
        "--run",
        &run,
        "--resume",
        "--max-steps",
        "1",
    ]));
    let stdout = String::from_utf8_lossy(&again.stdout);
    assert!(
        again.status.success(),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    assert!(stdout.contains("resumed from step 2 of 50"), "{stdout}");
    assert!(stdout.contains("at step 3/50"), "{stdout}");
    assert!(!stale.exists(), "{} survived the resume", stale.display());
}

#[test]
fn data_world_and_splits_bad_inputs_fail_with_one_line_naming_the_input() {
    let f = Fixture::new();
    let empty = f.root.join("empty_terrain");
    std::fs::create_dir_all(empty.join("campus")).unwrap();
    let novel_only = terrain(&f.root, "novel_only", &[], &["moss", "water"]);
    let corrupt = terrain(&f.root, "corrupt", &["grass"], &[]);
    std::fs::write(corrupt.join("campus/grass/broken.png"), b"not a png").unwrap();
    let out = f.p("w");
    let world = |rest: &[&str]| {
        [&["data", "world", "--out", &out][..], rest]
            .concat()
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
    };
    let cases = vec![
        case("unknown style", world(&["--style", "moon"]), 2, &["moon"]),
        case(
            "world size over the cap",
            world(&["--size", "100000x100000"]),
            2,
            &["--size", "100000x100000", "8192"],
        ),
        case(
            "world size under the minimum",
            world(&["--size", "8x8"]),
            2,
            &["--size", "16..=8192"],
        ),
        case(
            "world size without a separator",
            world(&["--size", "512"]),
            2,
            &["--size", "WIDTHxHEIGHT"],
        ),
        case("unknown split", world(&["--split", "dev"]), 2, &["dev"]),
        case(
            "zero resolution",
            world(&["--size", "64x64", "--resolution=0"]),
            1,
            &["resolution"],
        ),
        case(
            "negative resolution is a value, not a flag",
            world(&["--size", "64x64", "--resolution", "-1"]),
            1,
            &["resolution", "-1"],
        ),
        case(
            "a file given as the terrain folder",
            world(&[
                "--size",
                "64x64",
                "--terrain",
                &arg(&corrupt.join("campus/grass/broken.png")),
            ]),
            1,
            &["broken.png", "not a folder"],
        ),
        case(
            "the output names a file",
            [
                &[
                    "data",
                    "world",
                    "--out",
                    &arg(&corrupt.join("campus/grass/broken.png")),
                ][..],
                &["--size", "64x64"],
            ]
            .concat()
            .iter()
            .map(|s| s.to_string())
            .collect(),
            1,
            &["broken.png", "is a file"],
        ),
        case(
            "missing terrain folder",
            world(&["--terrain", &f.p("no_terrain")]),
            1,
            &["no_terrain"],
        ),
        case(
            "campus world from a folder without campus classes",
            world(&["--size", "64x64", "--terrain", &arg(&novel_only)]),
            1,
            &["novel_only", "no campus terrain class"],
        ),
        case(
            "unwritable output",
            vec![
                "data".into(),
                "world".into(),
                "--size".into(),
                "64x64".into(),
                "--out".into(),
                "/dev/null/w".into(),
            ],
            1,
            &["/dev/null/w"],
        ),
        case(
            "splits of a missing terrain folder",
            argv(&["data", "splits", "--terrain", &f.p("no_terrain")]),
            1,
            &["no_terrain"],
        ),
        case(
            "splits of a terrain folder without textures",
            argv(&["data", "splits", "--terrain", &arg(&empty)]),
            1,
            &["empty_terrain"],
        ),
        case(
            "splits of a terrain folder with a broken image",
            argv(&["data", "splits", "--json", "--terrain", &arg(&corrupt)]),
            1,
            &["broken.png"],
        ),
    ];
    run_table(&cases);
}

/// Issue #13: `data world --style novel` panicked (a remainder by zero) on a terrain folder
/// of one or two novel kinds.
#[test]
fn novel_world_of_one_or_two_kinds_renders() {
    let f = Fixture::new();
    for (name, kinds) in [("one", &["moss"][..]), ("two", &["moss", "soil"])] {
        let t = terrain(&f.root, name, &[], kinds);
        let out = f.root.join(format!("world_{name}"));
        for seed in ["0", "1", "2"] {
            let o = run_pacer(&argv(&[
                "data",
                "world",
                "--style",
                "novel",
                "--size",
                "256x256",
                "--seed",
                seed,
                "--terrain",
                &arg(&t),
                "--out",
                &arg(&out),
            ]));
            assert!(
                o.status.success(),
                "{kinds:?} seed {seed}: {}",
                String::from_utf8_lossy(&o.stderr)
            );
            assert!(out.join("labels.png").is_file());
        }
    }
}

#[test]
fn data_preview_bad_inputs_fail_with_one_line_naming_the_input() {
    let f = Fixture::new();
    let out = f.p("preview.png");
    let preview = |rest: &[&str]| {
        [&["data", "preview", "--out", &out][..], rest]
            .concat()
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
    };
    let cases = vec![
        case(
            "zero rows",
            preview(&["--n", "0"]),
            1,
            &["--n 0", "1..=256"],
        ),
        case(
            "rows over the cap",
            preview(&["--n", "1000000"]),
            1,
            &["--n 1000000", "1..=256"],
        ),
        case(
            "world size over the cap",
            preview(&["--world-size", "100000"]),
            1,
            &["--world-size 100000", "8192"],
        ),
        case(
            "unknown dataset",
            preview(&["--dataset", "fake"]),
            2,
            &["fake"],
        ),
        case(
            "missing saved world",
            preview(&["--world", &f.p("no_world")]),
            1,
            &["no_world"],
        ),
        case(
            "missing terrain folder",
            preview(&["--terrain", &f.p("no_terrain")]),
            1,
            &["no_terrain"],
        ),
        case(
            "no output",
            argv(&["data", "preview", "--n", "2"]),
            2,
            &["--out"],
        ),
    ];
    run_table(&cases);
    assert!(!f.root.join("preview.png").exists());
}

/// The inputs of the import cases.
struct ImportFixture {
    f: Fixture,
    images: String,
    labels: String,
    legend: String,
}

impl ImportFixture {
    fn new() -> ImportFixture {
        let f = Fixture::new();
        let (images, labels) = frames(&f.root);
        let legend = f.write("labels.yaml", b"classes:\n  1: grass\n  2: concrete\n");
        ImportFixture {
            images: arg(&images),
            labels: arg(&labels),
            legend,
            f,
        }
    }

    /// `data import` of the fixture frames into `out`, then `rest`; `--size native`,
    /// `--count 0` and `--per-class 8` unless `rest` gives them.
    fn import(&self, out: &str, rest: &[&str]) -> Vec<String> {
        let mut v = argv(&[
            "data",
            "import",
            "--images",
            &self.images,
            "--labels",
            &self.labels,
            "--legend",
            &self.legend,
            "--out",
            out,
        ]);
        for (flag, value) in [("--size", "native"), ("--count", "0"), ("--per-class", "8")] {
            if !rest.contains(&flag) {
                v.extend([flag.to_string(), value.to_string()]);
            }
        }
        v.extend(rest.iter().map(|s| s.to_string()));
        v
    }
}

/// Hidden staging folders (`.NAME.import-PID`, `.NAME.old-PID`) left in `dir`.
fn staging_left(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.') && (n.contains(".import-") || n.contains(".old-")))
        .collect()
}

#[test]
fn data_import_bad_inputs_fail_with_one_line_naming_the_input() {
    let x = ImportFixture::new();
    let f = &x.f;
    let unknown_key = f.write(
        "typo.yaml",
        b"classes:\n  1: grass\n  2: concrete\nignore: [0]\n",
    );
    let big_images = f.root.join("big/images");
    let big_labels = f.root.join("big/labels");
    f.write("big/images/huge.png", &png_claiming(100_000, 100_000));
    f.write("big/labels/huge.png", &png_claiming(100_000, 100_000));
    let used = f.write("used/old.txt", b"previous import");
    let used = Path::new(&used).parent().unwrap().display().to_string();
    let a_file = f.write("a_file", b"x");
    let bad_ordering = f.write("ordering.yaml", b"[grass, grass]\n");
    let empty_images = f.p("empty_images");
    std::fs::create_dir_all(&empty_images).unwrap();
    let out = f.p("imp");
    let cases = vec![
        case(
            "missing legend",
            argv(&[
                "data",
                "import",
                "--images",
                &x.images,
                "--labels",
                &x.labels,
                "--legend",
                &f.p("nope.yaml"),
                "--out",
                &out,
            ]),
            1,
            &["nope.yaml"],
        ),
        case(
            "legend with an unknown key",
            argv(&[
                "data",
                "import",
                "--images",
                &x.images,
                "--labels",
                &x.labels,
                "--legend",
                &unknown_key,
                "--out",
                &out,
            ]),
            1,
            &["typo.yaml", "unknown field `ignore`"],
        ),
        case(
            "size over the cap",
            x.import(&out, &["--size", "100000x100000"]),
            1,
            &["--size", "100000x100000", "1..=4096"],
        ),
        case(
            "size that is not a size",
            x.import(&out, &["--size", "big"]),
            1,
            &["--size", "WIDTHxHEIGHT"],
        ),
        case(
            "zero size",
            x.import(&out, &["--size", "0x128"]),
            1,
            &["--size", "1..=4096"],
        ),
        case(
            "missing images folder",
            argv(&[
                "data",
                "import",
                "--images",
                &f.p("no_images"),
                "--labels",
                &x.labels,
                "--legend",
                &x.legend,
                "--out",
                &out,
            ]),
            1,
            &["no_images"],
        ),
        case(
            "empty images folder",
            argv(&[
                "data",
                "import",
                "--images",
                &empty_images,
                "--labels",
                &x.labels,
                "--legend",
                &x.legend,
                "--out",
                &out,
            ]),
            1,
            &["empty_images: no images in this folder"],
        ),
        case(
            "--per-class 0 blamed on the flag, not the frames",
            x.import(&out, &["--per-class", "0"]),
            1,
            &["--per-class 0", "at least 1 patch per class"],
        ),
        case(
            "a small PNG claiming 100000 x 100000",
            argv(&[
                "data",
                "import",
                "--images",
                &arg(&big_images),
                "--labels",
                &arg(&big_labels),
                "--legend",
                &x.legend,
                "--out",
                &out,
            ]),
            1,
            &["huge.png", "too large to decode", "100000 x 100000"],
        ),
        case(
            "output folder in use",
            x.import(&used, &[]),
            1,
            &["used", "not empty", "--force"],
        ),
        case(
            "output that is a file",
            x.import(&a_file, &["--force"]),
            1,
            &["a_file", "not a folder"],
        ),
        case(
            "bad ordering",
            x.import(&out, &["--ordering", &bad_ordering]),
            1,
            &["ordering"],
        ),
        case(
            "synthetic from a missing terrain folder",
            x.import(&out, &["--synthetic", "--terrain", &f.p("no_terrain")]),
            1,
            &["no_terrain"],
        ),
    ];
    run_table(&cases);
    // No case left an output or a staging folder behind, and the used folder is untouched.
    assert!(!f.root.join("imp").exists(), "a failed import left --out");
    assert_eq!(staging_left(&f.root), Vec::<String>::new());
    assert!(f.root.join("used/old.txt").is_file());
}

/// A 4 x 4 frame resized to 256 x 128 is imported with a warning naming both sizes (its
/// patches are blurred blocks); the fixture's 256 x 128 frames at that size get none.
#[test]
fn data_import_warns_of_frames_upscaled_far() {
    let x = ImportFixture::new();
    let f = &x.f;
    let (images, labels) = (f.root.join("tiny/images"), f.root.join("tiny/labels"));
    std::fs::create_dir_all(&images).unwrap();
    std::fs::create_dir_all(&labels).unwrap();
    RgbImage::from_fn(4, 4, |x, _| {
        if x < 2 {
            Rgb([40, 140, 40])
        } else {
            Rgb([150, 150, 150])
        }
    })
    .save(images.join("t.png"))
    .unwrap();
    GrayImage::from_fn(4, 4, |x, _| Luma([if x < 2 { 1 } else { 2 }]))
        .save(labels.join("t.png"))
        .unwrap();
    let run = |images: &str, labels: &str, out: &str| {
        let o = run_pacer(&argv(&[
            "data",
            "import",
            "--images",
            images,
            "--labels",
            labels,
            "--legend",
            &x.legend,
            "--out",
            out,
            "--size",
            "256x128",
            "--count",
            "0",
            "--per-class",
            "8",
        ]));
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "{err}");
        err
    };
    let err = run(&arg(&images), &arg(&labels), &f.p("tiny_out"));
    assert!(
        err.contains("warning: ") && err.contains("t.png: upscaled from 4 x 4 to 256 x 128"),
        "{err}"
    );
    let err = run(&x.images, &x.labels, &f.p("full_out"));
    assert!(!err.contains("upscaled"), "{err}");
}

/// Issue #13: a failed import left report.json and banks/; a re-import kept stale files.
#[test]
fn data_import_is_all_or_nothing_and_force_replaces_the_whole_folder() {
    let x = ImportFixture::new();
    let out = x.f.root.join("imp");
    // Fails after the frames are imported: one legend class only leaves no context pair.
    let one_class = x.f.write("one.yaml", b"classes:\n  1: grass\n  2: ~\n");
    let mut args = x.import(&arg(&out), &["--count", "4"]);
    let legend_at = args.iter().position(|a| a == "--legend").unwrap() + 1;
    args[legend_at] = one_class;
    let failed = run_pacer(&args);
    let err = String::from_utf8_lossy(&failed.stderr);
    assert_eq!(failed.status.code(), Some(1), "{err}");
    assert!(
        err.contains("one.yaml") && err.contains("at least 2 legend classes"),
        "{err}"
    );
    assert!(!out.exists(), "a failed import left {}", out.display());
    assert_eq!(staging_left(&x.f.root), Vec::<String>::new());

    let first = run_pacer(&x.import(&arg(&out), &["--count", "4"]));
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    for p in ["report.json", "banks", "preview.png", "examples"] {
        assert!(out.join(p).exists(), "{p} missing");
    }
    std::fs::write(out.join("stale.txt"), b"from before").unwrap();
    let again = run_pacer(&x.import(&arg(&out), &[]));
    assert_eq!(again.status.code(), Some(1), "re-import without --force");
    assert!(
        out.join("examples").is_dir(),
        "a refused import changed --out"
    );
    let forced = run_pacer(&x.import(&arg(&out), &["--force"]));
    assert!(
        forced.status.success(),
        "{}",
        String::from_utf8_lossy(&forced.stderr)
    );
    assert!(out.join("report.json").is_file() && out.join("banks").is_dir());
    assert!(
        !out.join("stale.txt").exists(),
        "a stale file survived --force"
    );
    assert!(
        !out.join("examples").exists(),
        "stale examples survived --force"
    );
    assert_eq!(staging_left(&x.f.root), Vec::<String>::new());
}

#[test]
fn eval_bad_inputs_fail_at_once_naming_the_input() {
    let f = Fixture::new();
    let model = crate::tiny_model(&f.root);
    let model = arg(&model);
    let one_campus = terrain(&f.root, "one_campus", &["grass"], &["moss", "water"]);
    let one_novel = terrain(&f.root, "one_novel", &["grass", "bush"], &["moss"]);
    let tied = terrain(&f.root, "tied", &["grass", "bush"], &["moss", "soil"]);
    std::fs::create_dir_all(f.root.join("a_dir")).unwrap();
    let eval = |rest: &[&str]| {
        [&["eval", "--suite", "tiny", "--no-baselines"][..], rest]
            .concat()
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
    };
    let cases = vec![
        // The output checks come before everything else, the model included.
        case(
            "unwritable --json",
            eval(&["--model", &f.p("no_model"), "--json", "/dev/null/r.json"]),
            1,
            &["--json", "/dev/null/r.json"],
        ),
        case(
            "--report that is a folder",
            eval(&["--model", &f.p("no_model"), "--report", &f.p("a_dir")]),
            1,
            &["--report", "a_dir", "is a folder"],
        ),
        case(
            "uncreatable --figures",
            eval(&["--model", &f.p("no_model"), "--figures", "/dev/null/figs"]),
            1,
            &["--figures", "/dev/null/figs"],
        ),
        case(
            "terrain folder with one campus class",
            eval(&["--model", &model, "--terrain", &arg(&one_campus)]),
            1,
            &["one_campus", "at least 2 campus classes", "found 1: grass"],
        ),
        case(
            "terrain folder with one novel kind",
            eval(&[
                "--model",
                &model,
                "--terrain",
                &arg(&one_novel),
                "--split",
                "all",
            ]),
            1,
            &["one_novel", "at least 2 novel kinds", "found 1: moss"],
        ),
        case(
            "terrain folder whose novel kinds are all tied",
            eval(&[
                "--model",
                &model,
                "--terrain",
                &arg(&tied),
                "--split",
                "all",
            ]),
            1,
            &["tied", "all tied", "--unseen-ordering"],
        ),
        case(
            "missing terrain folder",
            eval(&["--model", &model, "--terrain", &f.p("no_terrain")]),
            1,
            &["no_terrain"],
        ),
        case(
            "missing model",
            eval(&["--model", &f.p("no_model")]),
            1,
            &["no_model", "cannot load the model"],
        ),
        case(
            "missing ordering file",
            eval(&["--model", &model, "--seen-ordering", &f.p("no.yaml")]),
            1,
            &["no.yaml"],
        ),
        case(
            "missing classifier weights",
            vec![
                "eval".into(),
                "--suite".into(),
                "tiny".into(),
                "--model".into(),
                model.clone(),
                "--classifier".into(),
                f.p("no_classifier"),
            ],
            1,
            &["no_classifier", "does not exist"],
        ),
        case(
            "unknown suite",
            argv(&["eval", "--suite", "huge"]),
            2,
            &["huge"],
        ),
    ];
    run_table(&cases);
}

/// Issue #13: `eval --terrain T --split all` panicked when T had two novel kinds.
#[test]
fn eval_on_a_terrain_folder_of_two_novel_kinds_runs() {
    let f = Fixture::new();
    let model = crate::tiny_model(&f.root);
    let t = terrain(
        &f.root,
        "small",
        &["concrete", "grass", "bush"],
        &["moss", "water"],
    );
    let out = run_pacer(&argv(&[
        "eval",
        "--suite",
        "tiny",
        "--no-baselines",
        "--split",
        "all",
        "--model",
        &arg(&model),
        "--terrain",
        &arg(&t),
        "--json",
        &f.p("e.json"),
    ]));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(f.root.join("e.json").is_file());
}
