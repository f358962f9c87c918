//! Issue #14: a terrain class is data. A folder of photos plus its lines in `terrains.yaml`
//! must work through `data world`, `train` and `eval --terrain` with no code change, and a
//! folder without the file must say how to make one.

use std::path::Path;

use crate::errors::train_data::copy_terrain;
use crate::errors::{arg, run_pacer};

fn argv(parts: &[&str]) -> Vec<String> {
    parts.iter().map(|s| s.to_string()).collect()
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A new class folder: `n` photos made from a shipped texture with its colours turned, so the
/// class looks like nothing shipped.
fn add_class(root: &Path, group: &str, name: &str, from: &str, n: usize) {
    let shipped = pacer_core::terrain::bundled_terrain_dir();
    let src = std::fs::read_dir(shipped.join(from))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "png"))
        .unwrap();
    let img = image::open(&src).unwrap().to_rgb8();
    let dst = root.join(group).join(name);
    std::fs::create_dir_all(&dst).unwrap();
    for i in 0..n {
        let mut im = img.clone();
        for p in im.pixels_mut() {
            let [r, g, b] = p.0;
            p.0 = [b.saturating_add(40 + i as u8 * 9), r / 2, g / 3];
        }
        im.save(dst.join(format!("mine__{name}{i}.png"))).unwrap();
    }
}

fn append(root: &Path, section: &str, line: &str) {
    let p = root.join(pacer_core::TERRAIN_META_FILE);
    let text = std::fs::read_to_string(&p).unwrap();
    let head = format!("{section}:\n");
    let at = text.find(&head).unwrap() + head.len();
    let text = format!("{}  {line}\n{}", &text[..at], &text[at..]);
    std::fs::write(p, text).unwrap();
}

/// Names in a world's legend.json.
fn legend_names(dir: &Path) -> Vec<String> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("legend.json")).unwrap()).unwrap();
    v["entries"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["name"].as_str().unwrap().to_owned())
        .collect()
}

/// Renders `data world` until a seed shows `name` (a small world may leave a class out).
fn world_shows(t: &Path, out: &Path, style: &str, name: &str) -> bool {
    (0..6).any(|seed| {
        let o = run_pacer(&argv(&[
            "data",
            "world",
            "--style",
            style,
            "--split",
            "all",
            "--size",
            "384x384",
            "--seed",
            &seed.to_string(),
            "--terrain",
            &arg(t),
            "--out",
            &arg(out),
        ]));
        assert!(o.status.success(), "{style} seed {seed}: {}", stderr(&o));
        legend_names(out).iter().any(|n| n == name)
    })
}

#[test]
fn a_new_terrain_class_needs_only_photos_and_its_metadata_lines() {
    let dir = tempfile::tempdir().unwrap();
    let t = copy_terrain(
        &dir.path().join("terrain"),
        &["concrete", "grass", "bush", "asphalt"],
        &["moss", "soil", "water", "dirt"],
        2,
    );
    add_class(&t, "campus", "slate_walk", "novel/gravel_dark", 2);
    add_class(&t, "novel", "lava", "novel/volcanic_rock", 1);
    append(
        &t,
        "campus",
        // With the optional texturing keys: laid as a regular pattern, 1.5 m per photo.
        "slate_walk: { role: paving, walkway: true, tier: 2, tile_m: 1.5, pattern: regular }",
    );
    append(
        &t,
        "novel",
        "lava: { role: feature, tier: 9, themes: [trail, beach, yard, field, snow, mud] }",
    );

    assert!(
        world_shows(&t, &dir.path().join("w_campus"), "campus", "slate_walk"),
        "no campus world paved with the new class"
    );
    assert!(
        world_shows(&t, &dir.path().join("w_novel"), "novel", "lava"),
        "no novel world with the new kind"
    );

    // Before issue #14 this stopped with "terrain `lava` is not in the hidden ordering".
    let model = crate::tiny_model(dir.path());
    let json = dir.path().join("e.json");
    let o = run_pacer(&argv(&[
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
        &arg(&json),
    ]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(json.is_file());

    let o = run_pacer(&argv(&[
        "train",
        "--preset",
        "smoke",
        "--run",
        &arg(&dir.path().join("run")),
        "--terrain",
        &arg(&t),
        "--max-steps",
        "1",
    ]));
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_folder_without_metadata_is_refused_until_init_terrain_writes_it() {
    let dir = tempfile::tempdir().unwrap();
    let t = copy_terrain(
        &dir.path().join("terrain"),
        &["grass", "concrete"],
        &["moss"],
        2,
    );
    let meta = t.join(pacer_core::TERRAIN_META_FILE);
    std::fs::remove_file(&meta).unwrap();
    let out = dir.path().join("w");
    let world = argv(&[
        "data",
        "world",
        "--size",
        "128x128",
        "--terrain",
        &arg(&t),
        "--out",
        &arg(&out),
    ]);
    let o = run_pacer(&world);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("terrains.yaml") && err.contains("pacer data init-terrain"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");

    let init = argv(&["data", "init-terrain", &arg(&t)]);
    let o = run_pacer(&init);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&meta).unwrap();
    assert!(text.contains("grass:") && text.contains("moss:") && text.contains("# "));
    let o = run_pacer(&world);
    assert!(o.status.success(), "{}", stderr(&o));

    // A second init does not overwrite the user's edits unless asked to.
    let o = run_pacer(&init);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("already exists"), "{}", stderr(&o));
    let o = run_pacer(&argv(&["data", "init-terrain", "--force", &arg(&t)]));
    assert!(o.status.success(), "{}", stderr(&o));

    // A typo in a class name is an error naming the line, not a silently different world.
    std::fs::write(&meta, text.replace("grass:", "gras:")).unwrap();
    let o = run_pacer(&world);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("terrains.yaml") && err.contains("line ") && err.contains("`gras`"),
        "{err}"
    );
}
