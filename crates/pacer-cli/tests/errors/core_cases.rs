//! Bad input to `plan` and `costmap`: files, images, contexts, masks, outputs, stdout.

use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};

use super::{arg, example_costmap, png_claiming, run_pacer, run_table, Case};

/// An `.npy` v1 file with the given header dict and payload.
fn npy_with_header(dict: &str, payload: &[u8]) -> Vec<u8> {
    let mut header = dict.to_owned();
    while !(10 + header.len() + 1).is_multiple_of(64) {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(payload);
    out
}

/// The fixtures of the costmap cases, in one temp dir.
struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
    model: PathBuf,
}

impl Fixture {
    fn new() -> Fixture {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().to_path_buf();
        let model = crate::tiny_model(&root);
        let bev = RgbImage::from_fn(256, 128, |x, y| Rgb([x as u8, (y * 2) as u8, 90]));
        bev.save(root.join("bev.png")).unwrap();
        image::imageops::resize(&bev, 512, 256, image::imageops::FilterType::Nearest)
            .save(root.join("bev_2x.png"))
            .unwrap();
        image::GrayImage::new(256, 128)
            .save(root.join("gray.png"))
            .unwrap();
        RgbImage::new(300, 300)
            .save(root.join("square.png"))
            .unwrap();
        RgbImage::new(16, 8).save(root.join("tiny.png")).unwrap();
        std::fs::write(root.join("bomb.png"), png_claiming(10_000, 10_000)).unwrap();
        std::fs::write(root.join("garbage.png"), b"not an image at all").unwrap();
        // One flipped bit of the IHDR chunk's checksum.
        let mut bad_crc = std::fs::read(root.join("bev.png")).unwrap();
        bad_crc[29] ^= 0x01;
        std::fs::write(root.join("bad_crc.png"), bad_crc).unwrap();
        image::GrayImage::new(256, 128)
            .save(root.join("mask_zero.png"))
            .unwrap();
        image::GrayImage::from_pixel(100, 50, image::Luma([255]))
            .save(root.join("mask_small.png"))
            .unwrap();
        std::fs::create_dir_all(root.join("patches")).unwrap();
        std::fs::create_dir_all(root.join("ctx")).unwrap();
        RgbImage::from_pixel(32, 32, Rgb([200, 10, 10]))
            .save(root.join("patches/a.png"))
            .unwrap();
        RgbImage::from_pixel(32, 32, Rgb([10, 200, 10]))
            .save(root.join("patches/b.png"))
            .unwrap();
        image::GrayImage::new(32, 32)
            .save(root.join("patches/gray.png"))
            .unwrap();
        let pair = "  - preferred: {file: ../patches/a.png}\n    other: {file: ../patches/b.png}\n";
        let write =
            |name: &str, text: &str| std::fs::write(root.join("ctx").join(name), text).unwrap();
        write("ok.yaml", &format!("pairs:\n{pair}"));
        write("empty.yaml", "pairs: []\n");
        write("nine.yaml", &format!("pairs:\n{}", pair.repeat(9)));
        write(
            "huge_patch.yaml",
            &format!("patch_size: 100000\npairs:\n{pair}"),
        );
        write("patch7.yaml", &format!("patch_size: 7\npairs:\n{pair}"));
        write(
            "cycle_spelling.yaml",
            "pairs:\n  - preferred: {file: ../patches/a.png}\n    other: {file: ../patches/b.png}\n  - preferred: {file: ./../patches/b.png}\n    other: {file: .././patches/a.png}\n",
        );
        write("unknown_key.yaml", &format!("pairs:\n{pair}colour: red\n"));
        write(
            "gray_patch.yaml",
            "pairs:\n  - preferred: {file: ../patches/gray.png}\n    other: {file: ../patches/b.png}\n",
        );
        write(
            "crop_outside.yaml",
            "pairs:\n  - preferred: {image: ../bev.png, crop: [250, 0, 32, 32]}\n    other: {file: ../patches/b.png}\n",
        );
        write("big.yaml", &"#".repeat(2 << 20));
        std::fs::write(root.join("a_file"), b"x").unwrap();
        Fixture {
            _dir: dir,
            root,
            model,
        }
    }

    fn p(&self, name: &str) -> String {
        arg(&self.root.join(name))
    }

    /// `pacer costmap` on the given BEV and context (under ctx/), optional mask and output.
    fn costmap(&self, bev: &str, ctx: &str, extra: &[&str]) -> Vec<String> {
        let mut v: Vec<String> = vec![
            "costmap".into(),
            "--bev".into(),
            self.p(bev),
            "--context".into(),
            self.p(&format!("ctx/{ctx}")),
            "--model".into(),
            arg(&self.model),
            "--out".into(),
            self.p("out"),
        ];
        v.extend(extra.iter().map(|s| s.to_string()));
        v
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

#[test]
fn costmap_bad_inputs_fail_with_one_line_naming_the_input() {
    let f = Fixture::new();
    let mask = |m: &str| vec!["--mask".to_string(), f.p(m)];
    let with_mask = |m: &str| {
        let mut a = f.costmap("bev.png", "ok.yaml", &[]);
        a.extend(mask(m));
        a
    };
    let mut no_model = f.costmap("bev.png", "ok.yaml", &[]);
    no_model[6] = f.p("no_model");
    let mut out_is_file = f.costmap("bev.png", "ok.yaml", &[]);
    out_is_file[8] = f.p("a_file");
    let cases = vec![
        case(
            "bev_missing",
            f.costmap("nope.png", "ok.yaml", &[]),
            1,
            &["nope.png"],
        ),
        case(
            "bev_not_an_image",
            f.costmap("garbage.png", "ok.yaml", &[]),
            1,
            &["garbage.png"],
        ),
        case(
            // Was "... while decoding ChunkType { type: IHDR, critical: true, ... } chunk".
            "bev_with_a_bad_png_crc",
            f.costmap("bad_crc.png", "ok.yaml", &[]),
            1,
            &[
                "bad_crc.png",
                "CRC error",
                "while decoding IHDR chunk",
                "the file is damaged",
            ],
        ),
        case(
            "bev_forged_huge_header",
            f.costmap("bomb.png", "ok.yaml", &[]),
            1,
            &["bomb.png", "10000 x 10000", "8192"],
        ),
        case(
            "bev_grayscale",
            f.costmap("gray.png", "ok.yaml", &[]),
            1,
            &["gray.png", "grayscale"],
        ),
        case(
            "bev_not_two_to_one",
            f.costmap("square.png", "ok.yaml", &[]),
            1,
            &["square.png", "300 x 300", "256 x 128"],
        ),
        case(
            "bev_too_small",
            f.costmap("tiny.png", "ok.yaml", &[]),
            1,
            &["tiny.png", "too small"],
        ),
        case(
            "mask_wrong_size",
            with_mask("mask_small.png"),
            1,
            &["mask_small.png", "100 x 50", "must match"],
        ),
        case(
            "mask_all_zero",
            with_mask("mask_zero.png"),
            1,
            &["mask_zero.png", "no pixel valid"],
        ),
        case("mask_missing", with_mask("nomask.png"), 1, &["nomask.png"]),
        case(
            "context_missing",
            f.costmap("bev.png", "nope.yaml", &[]),
            1,
            &["nope.yaml"],
        ),
        case(
            "context_empty",
            f.costmap("bev.png", "empty.yaml", &[]),
            1,
            &["empty.yaml", "n = 0"],
        ),
        case(
            "context_nine_pairs",
            f.costmap("bev.png", "nine.yaml", &[]),
            1,
            &["nine.yaml", "9 pairs", "1..=8"],
        ),
        case(
            "context_patch_size_huge",
            f.costmap("bev.png", "huge_patch.yaml", &[]),
            1,
            &["huge_patch.yaml", "patch_size 100000", "1..=256"],
        ),
        case(
            "context_patch_size_7_blames_the_context",
            f.costmap("bev.png", "patch7.yaml", &[]),
            1,
            &["patch7.yaml", "7 x 7", "multiples of 8"],
        ),
        case(
            "context_cycle_through_two_spellings",
            f.costmap("bev.png", "cycle_spelling.yaml", &[]),
            1,
            &["cycle_spelling.yaml", "cycle", "pair 0", "pair 1"],
        ),
        case(
            "context_unknown_key",
            f.costmap("bev.png", "unknown_key.yaml", &[]),
            1,
            &["unknown_key.yaml", "colour"],
        ),
        case(
            "context_grayscale_patch",
            f.costmap("bev.png", "gray_patch.yaml", &[]),
            1,
            &["gray.png", "grayscale"],
        ),
        case(
            "context_crop_outside",
            f.costmap("bev.png", "crop_outside.yaml", &[]),
            1,
            &["crop_outside.yaml", "outside"],
        ),
        case(
            "context_file_huge",
            f.costmap("bev.png", "big.yaml", &[]),
            1,
            &["big.yaml", "bytes"],
        ),
        case(
            "model_missing",
            no_model,
            1,
            &["no_model", "cannot load the model"],
        ),
        case("out_is_a_file", out_is_file, 1, &["a_file", "is a file"]),
        case(
            "max_image_side_below_the_bev",
            {
                let mut a = f.costmap("bev.png", "ok.yaml", &[]);
                a.extend(["--max-image-side".to_string(), "200".to_string()]);
                a
            },
            1,
            &["bev.png", "256 x 128", "above the limit of 200"],
        ),
        case(
            "max_image_side_zero_is_a_usage_error",
            {
                let mut a = f.costmap("bev.png", "ok.yaml", &[]);
                a.extend(["--max-image-side".to_string(), "0".to_string()]);
                a
            },
            2,
            &["max-image-side"],
        ),
        case(
            "max_value_100_is_lethal_not_a_grade",
            f.costmap("bev.png", "ok.yaml", &["--max-value", "100"]),
            1,
            &["--max-value", "1..=99", "--lethal-above"],
        ),
        case(
            "lethal_above_one_is_no_cost",
            f.costmap("bev.png", "ok.yaml", &["--lethal-above", "1.5"]),
            1,
            &["--lethal-above", "1.5", "[0, 1)"],
        ),
        case(
            "missing_required_flag",
            vec!["costmap".into(), "--bev".into(), f.p("bev.png")],
            2,
            &["--context"],
        ),
    ];
    run_table(&cases);
}

#[test]
fn costmap_of_a_2x_bev_is_resized_with_a_warning_and_the_true_resolution() {
    let f = Fixture::new();
    let out = run_pacer(&f.costmap("bev_2x.png", "ok.yaml", &[]));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("512 x 256") && err.contains("resized"),
        "{err}"
    );
    let map = pacer_core::Costmap::read_npy(&f.root.join("out/costmap.npy")).unwrap();
    assert_eq!((map.width(), map.height()), (512, 256));
    let yaml = std::fs::read_to_string(f.root.join("out/costmap.yaml")).unwrap();
    assert!(yaml.contains("resolution: 0.025\n"), "{yaml}");
    // The native run: its costs are the 2x run's at every other cell (same network input up
    // to the resize filter's rounding).
    let native = run_pacer(&f.costmap("bev.png", "ok.yaml", &[]));
    assert!(native.status.success());
    let small = pacer_core::Costmap::read_npy(&f.root.join("out/costmap.npy")).unwrap();
    let yaml = std::fs::read_to_string(f.root.join("out/costmap.yaml")).unwrap();
    assert!(
        yaml.contains("resolution: 0.05\n"),
        "an f32 printed as f64: {yaml}"
    );
    let mut worst = 0.0f32;
    for r in 0..128 {
        for c in 0..256 {
            let a = small.get((r, c)).unwrap();
            let b = map.get((2 * r, 2 * c)).unwrap();
            worst = worst.max((a - b).abs());
        }
    }
    assert!(
        worst < 0.05,
        "2x BEV costs differ from the native run by up to {worst}"
    );
}

#[test]
fn failed_costmap_leaves_earlier_outputs_intact() {
    let f = Fixture::new();
    let ok = run_pacer(&f.costmap("bev.png", "ok.yaml", &[]));
    assert!(ok.status.success());
    let out = f.root.join("out");
    let before: Vec<Vec<u8>> = ["costmap.png", "costmap.npy", "costmap.pgm"]
        .iter()
        .map(|n| std::fs::read(out.join(n)).unwrap())
        .collect();
    // costmap.yaml cannot be written (a directory is in its way): nothing else may change.
    std::fs::remove_file(out.join("costmap.yaml")).unwrap();
    std::fs::create_dir(out.join("costmap.yaml")).unwrap();
    let o = run_pacer(&f.costmap("bev_2x.png", "ok.yaml", &[]));
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("costmap.yaml"), "{err}");
    for (n, old) in ["costmap.png", "costmap.npy", "costmap.pgm"]
        .iter()
        .zip(&before)
    {
        assert_eq!(
            &std::fs::read(out.join(n)).unwrap(),
            old,
            "{n} was replaced"
        );
    }
    let stray: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(stray.is_empty(), "temp files left: {stray:?}");
}

#[test]
fn plan_bad_inputs_fail_with_one_line_naming_the_input() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let write = |name: &str, bytes: &[u8]| {
        std::fs::write(root.join(name), bytes).unwrap();
        arg(&root.join(name))
    };
    let liar = write(
        "liar.npy",
        &npy_with_header(
            "{'descr': '<f4', 'fortran_order': False, 'shape': (100000, 100000), }",
            &[0u8; 10_000],
        ),
    );
    let three_d = write(
        "cube.npy",
        &npy_with_header(
            "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2, 2), }",
            &[0u8; 32],
        ),
    );
    let ints = write(
        "ints.npy",
        &npy_with_header(
            "{'descr': '<i4', 'fortran_order': False, 'shape': (2, 2), }",
            &[0u8; 16],
        ),
    );
    let three: Vec<u8> = std::iter::repeat_n(3.0f32.to_le_bytes(), 4)
        .flatten()
        .collect();
    let out_of_range = write(
        "three.npy",
        &npy_with_header(
            "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2), }",
            &three,
        ),
    );
    let garbage = write("garbage.npy", b"garbage");
    let ex = arg(&example_costmap());
    let plan = |costmap: &str, rest: &[&str]| {
        let mut v = vec!["plan".to_string(), "--costmap".into(), costmap.to_string()];
        v.extend(rest.iter().map(|s| s.to_string()));
        v
    };
    let se = ["--start", "250,10", "--goal", "5,500"];
    let jpg = arg(&root.join("x.jpg"));
    let cases = vec![
        case(
            "npy_missing",
            plan(&arg(&root.join("missing.npy")), &se),
            1,
            &["missing.npy"],
        ),
        case(
            "npy_a_device_is_not_read",
            plan("/dev/zero", &se),
            1,
            &["/dev/zero", "regular file"],
        ),
        case(
            "npy_garbage",
            plan(&garbage, &se),
            1,
            &["garbage.npy", "not a 2-D float32"],
        ),
        case(
            "npy_header_claims_40_gb",
            plan(&liar, &se),
            1,
            &["liar.npy", "its header says", "10128 bytes"],
        ),
        case(
            "npy_three_dimensional",
            plan(&three_d, &se),
            1,
            &["cube.npy", "2-D"],
        ),
        case(
            "npy_integers",
            plan(&ints, &se),
            1,
            &["ints.npy", "float32"],
        ),
        case(
            "npy_cost_out_of_range",
            plan(&out_of_range, &se),
            1,
            &["three.npy", "outside [0, 1]"],
        ),
        case(
            "npy_above_max_side",
            {
                let mut a = plan(&ex, &se);
                a.extend(["--max-image-side".to_string(), "100".to_string()]);
                a
            },
            1,
            &["costmap.npy", "100 x 100", "--max-image-side"],
        ),
        case(
            "start_outside_the_map",
            plan(&ex, &["--start", "9999,0", "--goal", "1,1"]),
            1,
            &["9999"],
        ),
        case(
            "lambda_negative_with_a_space",
            plan(
                &ex,
                &["--start", "250,10", "--goal", "5,500", "--lambda", "-1"],
            ),
            2,
            &["must be a number in [0"],
        ),
        case(
            "lambda_nan",
            plan(
                &ex,
                &["--start", "250,10", "--goal", "5,500", "--lambda", "nan"],
            ),
            2,
            &["--lambda"],
        ),
        case(
            "unknown_cost_negative",
            plan(
                &ex,
                &[
                    "--start",
                    "250,10",
                    "--goal",
                    "5,500",
                    "--unknown-cost",
                    "-0.5",
                ],
            ),
            2,
            &["must be a number in [0"],
        ),
        case(
            "start_negative",
            plan(&ex, &["--start", "-1,2", "--goal", "5,500"]),
            2,
            &["non-negative integers"],
        ),
        case(
            "start_bad_syntax",
            plan(&ex, &["--start", "3x0", "--goal", "5,500"]),
            2,
            &["ROW,COL"],
        ),
        case(
            "overlay_not_png",
            plan(
                &ex,
                &["--start", "250,10", "--goal", "5,500", "--overlay", &jpg],
            ),
            1,
            &["x.jpg", ".png"],
        ),
    ];
    run_table(&cases);
    assert!(!root.join("x.jpg").exists(), "no overlay under a .jpg name");
}

/// `pacer plan > /dev/full` and `pacer costmap > /dev/full` used to panic in `println!`.
#[test]
fn a_full_stdout_is_an_error_not_a_panic() {
    let full = Path::new("/dev/full");
    assert!(
        full.exists(),
        "/dev/full is missing: this test needs a Linux /dev"
    );
    let f = Fixture::new();
    let plan: Vec<String> = [
        "plan",
        "--costmap",
        &arg(&example_costmap()),
        "--start",
        "250,10",
        "--goal",
        "5,500",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    for args in [plan, f.costmap("bev.png", "ok.yaml", &[])] {
        let out = std::process::Command::new(assert_cmd::cargo::cargo_bin("pacer"))
            .args(&args)
            .stdout(std::fs::File::create(full).unwrap())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains("cannot write to stdout") && !err.contains("panicked"),
            "{err}"
        );
    }
}

#[test]
fn demo_bench_and_train_baseline_refuse_bad_arguments_before_working() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a_file");
    std::fs::write(&file, b"x").unwrap();
    let out = arg(&dir.path().join("out"));
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let cases = vec![
        case(
            "demo_out_is_a_file",
            s(&["demo", "--out", &arg(&file)]),
            1,
            &["a_file", "--out cannot be written"],
        ),
        case(
            "demo_lambda_negative",
            s(&["demo", "--out", &out, "--lambda", "-1"]),
            2,
            &["must be a number in [0"],
        ),
        case(
            "bench_unknown_group",
            s(&["bench", "--only", "infer,nope"]),
            2,
            &["invalid value 'nope'", "astar"],
        ),
        case(
            "train_baseline_out_is_a_file",
            s(&["train-baseline", "classifier", "--out", &arg(&file)]),
            1,
            &["a_file", "--out cannot be written"],
        ),
        case(
            "train_baseline_zero_steps",
            s(&["train-baseline", "sterling", "--out", &out, "--steps", "0"]),
            1,
            &["--steps 0"],
        ),
        case(
            "train_baseline_unknown_kind",
            s(&["train-baseline", "resnet", "--out", &out]),
            2,
            &["resnet"],
        ),
        case("unknown_subcommand", s(&["fly"]), 2, &["fly"]),
    ];
    run_table(&cases);
}
