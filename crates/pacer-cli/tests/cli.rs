//! End-to-end tests of the `pacer` binary: outputs, exit codes and one-line errors.

use std::path::{Path, PathBuf};

use assert_cmd::Command;

mod docs;
mod errors;
mod fuzz;
mod sets;
mod studio_memory;
mod terrain;

fn pacer() -> Command {
    Command::cargo_bin("pacer").unwrap()
}

fn example_costmap() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/costmap.npy")
}

fn stderr_of(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn every_subcommand_has_help() {
    let subs: [&[&str]; 16] = [
        &["demo"],
        &["costmap"],
        &["bev"],
        &["plan"],
        &["data"],
        &["data", "splits"],
        &["data", "world"],
        &["data", "preview"],
        &["data", "import"],
        &["data", "init-terrain"],
        &["train"],
        &["bench"],
        &["eval"],
        &["report"],
        &["train-baseline"],
        &["studio"],
    ];
    for sub in subs {
        let out = pacer().args(sub).arg("--help").output().unwrap();
        assert!(out.status.success(), "{sub:?}: {}", stderr_of(&out));
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("Usage: pacer"),
            "{sub:?}"
        );
    }
}

/// `data splits` lists every class and kind of the shipped folder, each in one group.
#[test]
fn data_splits_lists_every_terrain_in_one_group() {
    let out = pacer().args(["data", "splits"]).output().unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    let lib =
        pacer_core::TerrainLibrary::load(&pacer_core::terrain::bundled_terrain_dir()).unwrap();
    let rows: Vec<&str> = text
        .lines()
        .filter(|l| l.starts_with("campus ") || l.starts_with("novel "))
        .collect();
    let n = lib.group(pacer_core::TerrainGroup::Campus).count()
        + lib.group(pacer_core::TerrainGroup::Novel).count();
    assert_eq!(rows.len(), n, "{text}");
    for row in rows {
        let group = row.split_whitespace().nth(2).unwrap();
        assert!(
            ["seen", "synthetic-train", "unseen-test"].contains(&group),
            "{row}"
        );
    }
}

/// `data preview` with two datasets mixed: a picture with one row per example and its
/// caption file, the same for the same seed.
#[test]
fn data_preview_mixes_datasets_and_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let run = |name: &str| {
        let out_png = dir.path().join(name);
        let out = pacer()
            .args(["data", "preview", "--dataset", "real,shuffled", "--n", "3"])
            .args(["--world-size", "256", "--out"])
            .arg(&out_png)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", stderr_of(&out));
        out_png
    };
    let (a, b) = (run("a.png"), run("b.png"));
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let img = image::open(&a).unwrap();
    assert!(img.width() > 0 && img.height() > 0);
    let caption = std::fs::read_to_string(a.with_extension("txt")).unwrap();
    let rows = caption.lines().filter(|l| !l.trim().is_empty()).count();
    assert!(rows >= 3, "{caption}");
    assert!(
        caption.contains("real") || caption.contains("shuffled"),
        "{caption}"
    );
}

/// `bench --only render --json`: the JSON report holds the render figures (world and BEV) and
/// only them.
#[test]
fn bench_writes_the_chosen_groups_as_json() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let out = pacer()
        .args(["bench", "--only", "render", "--samples", "1", "--json"])
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let figures = v["figures"].as_array().unwrap();
    assert!(!figures.is_empty());
    for f in figures {
        let name = f["name"].as_str().unwrap();
        assert!(
            name.starts_with("world/") || name.starts_with("bev/"),
            "{name}"
        );
        assert!(f["median_ms"].as_f64().unwrap() > 0.0, "{f}");
    }
}

/// `train-baseline classifier` for two steps writes a folder that `eval` would load: config,
/// weights and the run record with its held-out accuracy.
#[test]
fn train_baseline_writes_a_loadable_classifier_folder() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("classifier");
    let out = pacer()
        .args(["train-baseline", "classifier", "--steps", "2", "--out"])
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("train.json")).unwrap()).unwrap();
    let acc = report["val_accuracy"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&acc), "{report}");
    pacer_baselines::Classifier::load(&out_dir, &burn::prelude::Device::flex()).unwrap();
}

#[test]
fn plan_json_is_one_object_whose_cost_matches_its_path() {
    let out = pacer()
        .args(["plan", "--costmap"])
        .arg(example_costmap())
        .args(["--start", "250,10", "--goal", "5,500", "--json"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let path = v["path"].as_array().unwrap();
    assert_eq!(path.first().unwrap(), &serde_json::json!([250, 10]));
    assert_eq!(path.last().unwrap(), &serde_json::json!([5, 500]));
    let len = v["length_cells"].as_f64().unwrap();
    let cost = v["cost"].as_f64().unwrap();
    // Every step costs at least its length and at most (1 + lambda) times it.
    assert!(
        cost >= len && cost <= 11.0 * len,
        "cost {cost}, length {len}"
    );
    // Recompute the objective from the path and the map, independently of the planner.
    let map = pacer_core::Costmap::read_npy(&example_costmap()).unwrap();
    let mut recomputed = 0.0f64;
    for w in path.windows(2) {
        let a = (
            w[0][0].as_u64().unwrap() as usize,
            w[0][1].as_u64().unwrap() as usize,
        );
        let b = (
            w[1][0].as_u64().unwrap() as usize,
            w[1][1].as_u64().unwrap() as usize,
        );
        let d = if a.0 != b.0 && a.1 != b.1 {
            2f64.sqrt()
        } else {
            1.0
        };
        let m = (f64::from(map.get(a).unwrap()) + f64::from(map.get(b).unwrap())) / 2.0;
        recomputed += d * (1.0 + 10.0 * m);
    }
    assert!(
        (recomputed - cost).abs() < 1e-3 * cost,
        "{recomputed} vs {cost}"
    );
}

#[test]
fn plan_overlay_is_written_and_bad_inputs_fail_on_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let overlay = dir.path().join("o.png");
    pacer()
        .args(["plan", "--costmap"])
        .arg(example_costmap())
        .args(["--start", "250,10", "--goal", "5,500", "--overlay"])
        .arg(&overlay)
        .assert()
        .success();
    assert!(image::open(&overlay).is_ok());

    let missing = dir.path().join("missing.npy");
    let out = pacer()
        .args(["plan", "--costmap"])
        .arg(&missing)
        .args(["--start", "0,0", "--goal", "1,1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = stderr_of(&out);
    assert!(
        err.contains("missing.npy") && err.lines().count() == 1,
        "{err}"
    );

    let out = pacer()
        .args(["plan", "--costmap"])
        .arg(example_costmap())
        .args(["--start", "9999,0", "--goal", "1,1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert_eq!(stderr_of(&out).lines().count(), 1);

    // Usage errors are clap's (exit code 2).
    pacer()
        .args([
            "plan",
            "--costmap",
            "x.npy",
            "--start",
            "3x0",
            "--goal",
            "1,1",
        ])
        .assert()
        .code(2);
}

fn tiny_model(dir: &Path) -> PathBuf {
    let cfg = pacer_model::ModelConfig::from_json(
        r#"{"kind": "match", "enc_width": 4, "embed_dim": 8, "heads": 2, "dec_width": 4}"#,
    )
    .unwrap();
    let device = burn::prelude::Device::flex();
    let model = cfg.init(&device).unwrap();
    let out = dir.join("model");
    pacer_model::save_model(&out, &model, &cfg).unwrap();
    out
}

#[test]
fn demo_writes_both_costmaps_and_the_figure() {
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_model(dir.path());
    let out = dir.path().join("demo");
    let o = pacer()
        .args(["demo", "--model"])
        .arg(&model)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr_of(&o));
    for f in [
        "demo.png",
        "costmap_realistic.png",
        "costmap_realistic.npy",
        "costmap_realistic.yaml",
        "costmap_realistic.pgm",
        "costmap_inverted.npy",
        "path_inverted.json",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("inference:"), "{stdout}");
}

#[test]
fn costmap_command_writes_all_formats_and_reports_bad_context() {
    let dir = tempfile::tempdir().unwrap();
    let model = tiny_model(dir.path());
    let bev = image::RgbImage::from_fn(256, 128, |x, y| {
        image::Rgb([(x % 256) as u8, (y * 2) as u8, 90])
    });
    bev.save(dir.path().join("bev.png")).unwrap();
    image::RgbImage::from_pixel(32, 32, image::Rgb([200, 10, 10]))
        .save(dir.path().join("a.png"))
        .unwrap();
    image::RgbImage::from_pixel(32, 32, image::Rgb([10, 200, 10]))
        .save(dir.path().join("b.png"))
        .unwrap();
    std::fs::write(
        dir.path().join("ctx.yaml"),
        "pairs:\n  - preferred: {file: a.png}\n    other: {file: b.png}\n",
    )
    .unwrap();
    let out = dir.path().join("out");
    let costmap = |ctx: &str| {
        pacer()
            .arg("costmap")
            .arg("--bev")
            .arg(dir.path().join("bev.png"))
            .arg("--context")
            .arg(dir.path().join(ctx))
            .arg("--model")
            .arg(&model)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap()
    };
    let o = costmap("ctx.yaml");
    assert!(o.status.success(), "{}", stderr_of(&o));
    let map = pacer_core::Costmap::read_npy(&out.join("costmap.npy")).unwrap();
    assert_eq!((map.height(), map.width()), (128, 256));
    assert!(pacer_core::Costmap::read_nav2(&out.join("costmap.yaml")).is_ok());
    assert!(out.join("costmap.png").is_file());
    // The PGM holds round(98 c) by default; --max-value and --lethal-above change it.
    let pgm_of = |out: &std::path::Path| {
        let b = std::fs::read(out.join("costmap.pgm")).unwrap();
        b[b.len() - 256 * 128..].to_vec()
    };
    let want = |scale: pacer_core::costmap_io::OccupancyScale| -> Vec<u8> {
        map.costs().iter().map(|&c| scale.value(c)).collect()
    };
    assert_eq!(pgm_of(&out), want(Default::default()));
    let (lo, hi) = map
        .costs()
        .iter()
        .fold((1f32, 0f32), |(a, b), &c| (a.min(c), b.max(c)));
    let mid = 0.5 * (lo + hi);
    let o = pacer()
        .arg("costmap")
        .arg("--bev")
        .arg(dir.path().join("bev.png"))
        .arg("--context")
        .arg(dir.path().join("ctx.yaml"))
        .arg("--model")
        .arg(&model)
        .arg("--out")
        .arg(dir.path().join("scaled"))
        .args(["--max-value", "60", "--lethal-above", &mid.to_string()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr_of(&o));
    let scaled = pgm_of(&dir.path().join("scaled"));
    let scale = pacer_core::costmap_io::OccupancyScale::new(60, Some(mid)).unwrap();
    assert_eq!(scaled, want(scale));
    assert!(scaled.contains(&100) && scaled.iter().all(|&v| v <= 60 || v == 100));

    std::fs::write(dir.path().join("bad.yaml"), "pairs: []\n").unwrap();
    let o = costmap("bad.yaml");
    assert_eq!(o.status.code(), Some(1));
    let err = stderr_of(&o);
    assert!(err.contains("bad.yaml") && err.contains("n = 0"), "{err}");
}

/// `pacer studio` serves the page on the port it prints; a taken port and a missing
/// `--worlds` folder are one-line errors with exit code 1.
#[test]
fn studio_serves_and_refuses_a_taken_port() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    let out = pacer().args(["studio", "--port", &port]).output().unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", stderr_of(&out));
    let e = stderr_of(&out);
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(e.contains(&format!("127.0.0.1:{port}")), "{e}");
    let out = pacer()
        .args(["studio", "--worlds", "/no/such/dir"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(
        stderr_of(&out).contains("/no/such/dir: --worlds is not a folder"),
        "{}",
        stderr_of(&out)
    );

    // Served: the printed URL answers with the page.
    let mut child = std::process::Command::new(assert_cmd::cargo::cargo_bin("pacer"))
        .args(["studio", "--port", "0"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(child.stdout.take().unwrap()),
        &mut line,
    )
    .unwrap();
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .map(String::from);
    let page = url.as_deref().map(|u| {
        let addr = u.trim_start_matches("http://").trim_end_matches('/');
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        // The studio answers only requests addressed to it by name (its Host check).
        let request = format!("GET / HTTP/1.0\r\nHost: {addr}\r\n\r\n");
        std::io::Write::write_all(&mut s, request.as_bytes()).unwrap();
        let mut body = String::new();
        std::io::Read::read_to_string(&mut s, &mut body).unwrap();
        body
    });
    let _ = child.kill();
    let _ = child.wait();
    let page = page.unwrap_or_else(|| panic!("no URL printed: {line}"));
    assert!(
        page.starts_with("HTTP/1.") && page.contains("pacer studio"),
        "{page}"
    );
}

/// The round trip on exact data through the binary: `pacer data world --camera-frames`
/// renders camera frames with the engine's BEV of each pose, `pacer bev` warps each frame,
/// and the two BEVs agree (mean absolute difference per channel <= 3 of 255 on cells valid in
/// both, mask IoU >= 0.98); `pacer costmap --image --camera` then gives a costmap whose
/// unknown cells are the mask's.
#[test]
fn camera_frames_round_trip_through_pacer_bev_and_costmap() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("world");
    let out = pacer()
        .args([
            "data",
            "world",
            "--size",
            "640x640",
            "--seed",
            "4",
            "--camera-frames",
            "2",
        ])
        .arg("--out")
        .arg(&world)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let cams = world.join("camera");
    let camera = cams.join("camera.yaml");
    for i in 0..2 {
        let b = dir.path().join(format!("b{i}"));
        let out = pacer()
            .arg("bev")
            .arg("--image")
            .arg(cams.join(format!("frame_{i:03}.png")))
            .arg("--camera")
            .arg(&camera)
            .arg("--out")
            .arg(&b)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", stderr_of(&out));
        let ours = image::open(b.join("bev.png")).unwrap().to_rgb8();
        let our_mask = image::open(b.join("mask.png")).unwrap().to_luma8();
        let theirs = image::open(cams.join(format!("bev_{i:03}.png")))
            .unwrap()
            .to_rgb8();
        let their_mask = image::open(cams.join(format!("bev_{i:03}_mask.png")))
            .unwrap()
            .to_luma8();
        let (mut inter, mut union, mut sum, mut n) = (0usize, 0usize, [0u64; 3], 0u64);
        for (k, (a, b)) in our_mask.pixels().zip(their_mask.pixels()).enumerate() {
            let (a, b) = (a[0] > 0, b[0] > 0);
            inter += usize::from(a && b);
            union += usize::from(a || b);
            if a && b {
                n += 1;
                for (ch, s) in sum.iter_mut().enumerate() {
                    let (x, y) = (ours.as_raw()[k * 3 + ch], theirs.as_raw()[k * 3 + ch]);
                    *s += u64::from(x.abs_diff(y));
                }
            }
        }
        let iou = inter as f64 / union as f64;
        let mad = sum.map(|s| s as f64 / n as f64);
        assert!(iou >= 0.98, "frame {i}: mask IoU {iou}");
        assert!(
            mad.iter().all(|m| *m <= 3.0),
            "frame {i}: mean abs difference {mad:?}"
        );
    }
    // One step from the frame to a costmap; the mask's unseen cells come out unknown (NaN).
    let b0 = dir.path().join("b0");
    std::fs::write(
        b0.join("ctx.yaml"),
        "pairs:\n  - preferred: {image: bev.png, crop: [96, 0, 32, 32]}\n    other: {image: bev.png, crop: [128, 0, 32, 32]}\n",
    )
    .unwrap();
    let model = tiny_model(dir.path());
    let cm = dir.path().join("cm");
    let out = pacer()
        .arg("costmap")
        .arg("--image")
        .arg(cams.join("frame_000.png"))
        .arg("--camera")
        .arg(&camera)
        .arg("--context")
        .arg(b0.join("ctx.yaml"))
        .arg("--model")
        .arg(&model)
        .arg("--out")
        .arg(&cm)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr_of(&out));
    let map = pacer_core::Costmap::read_npy(&cm.join("costmap.npy")).unwrap();
    let mask = image::open(b0.join("mask.png")).unwrap().to_luma8();
    let unseen = mask.pixels().filter(|p| p[0] == 0).count();
    assert_eq!((map.width(), map.height()), (256, 128));
    assert_eq!(map.width() * map.height() - map.valid_count(), unseen);
    let seen_mask: Vec<bool> = mask.pixels().map(|p| p[0] > 0).collect();
    assert_eq!(map.mask(), &seen_mask[..]);
}
