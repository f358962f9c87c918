//! The node against a hostile Cyclone DDS peer (`peer/hostile.py`) in the network namespace:
//! contexts naming files outside the context folder, a symlink out of it, a FIFO and
//! /etc/passwd are refused and the old context stays (the grid is unchanged); the FIFO does not
//! freeze the node (it still answers and stops at its --duration-s); a 25 MB frame within
//! --max-image-side is answered or counted as lost; a burst of oversized frames is counted and
//! logged at a rate limit; a mask of the wrong size is refused with its reason and the old mask
//! stays.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use pacer_core::{InputLimits, PreferenceContext};
use pacer_ros::convert::{occupancy_grid, GridGeometry};
use pacer_ros::msg::Time;
use serde_json::Value;

use crate::interop::{dds_peer, grid_data};

const P: [u32; 2] = [112, 96];
const Q: [u32; 2] = [40, 80];

fn pair_yaml(image: &str, a: [u32; 2], b: [u32; 2]) -> String {
    format!(
        "pairs:\n  - preferred: {{ image: '{image}', crop: [{}, {}, 32, 32] }}\n    other: {{ image: '{image}', crop: [{}, {}, 32, 32] }}\n",
        a[0], a[1], b[0], b[1]
    )
}

/// The example BEV at the network's size.
fn bev() -> image::RgbImage {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/bev/campus_a.png");
    image::imageops::resize(
        &image::open(src).unwrap().to_rgb8(),
        256,
        128,
        image::imageops::FilterType::Triangle,
    )
}

#[test]
fn a_hostile_peer_neither_reads_files_nor_freezes_nor_floods_the_node() {
    let Some(dds) = dds_peer() else {
        return;
    };
    let top = tempfile::tempdir().unwrap();
    let ctx_dir = top.path().join("ctx");
    std::fs::create_dir(&ctx_dir).unwrap();
    let img = bev();
    img.save(ctx_dir.join("bev.png")).unwrap();
    std::fs::write(top.path().join("bev.rgb"), img.as_raw()).unwrap();
    // A valid image outside the folder: a context naming it would be taken, were it allowed.
    let secret = top.path().join("secret.png");
    img.save(&secret).unwrap();
    std::os::unix::fs::symlink(&secret, ctx_dir.join("link.png")).unwrap();
    let fifo = ctx_dir.join("fifo.png");
    assert!(Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .is_ok_and(|s| s.success()));
    let ctx_a = ctx_dir.join("a.yaml");
    std::fs::write(&ctx_a, pair_yaml("bev.png", P, Q)).unwrap();
    // Each names the swapped pair, so one taken would change the grid.
    let hostile: Vec<String> = [
        "../secret.png",
        &secret.display().to_string(),
        "sub/../../secret.png",
        "link.png",
        "fifo.png",
        "/etc/passwd",
    ]
    .iter()
    .map(|name| pair_yaml(name, Q, P))
    .collect();
    let contexts = top.path().join("contexts.json");
    std::fs::write(&contexts, serde_json::to_string(&hostile).unwrap()).unwrap();

    let duration_s = 80;
    // Files, not pipes: a pipe nobody reads until the end could fill and stall the node.
    let file = |name: &str| std::fs::File::create(top.path().join(name)).unwrap().into();
    let mut node = dds.node_to(
        &ctx_a,
        &["--mask-topic", "/pacer/mask"],
        duration_s,
        file("node.out"),
        file("node.log"),
    );
    let t0 = Instant::now();
    let out = top.path().join("out.json");
    let peer = dds.peer(
        "hostile.py",
        [
            top.path().join("bev.rgb").as_os_str(),
            "256".as_ref(),
            "128".as_ref(),
            contexts.as_os_str(),
            out.as_os_str(),
        ],
    );
    // The node stops by itself at --duration-s: a FIFO named in a context must not freeze it.
    let deadline = Duration::from_secs(u64::from(duration_s) + 30);
    let exited = loop {
        if let Some(s) = node.0.try_wait().unwrap() {
            break Some(s);
        }
        if t0.elapsed() > deadline {
            break None;
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    let log = std::fs::read_to_string(top.path().join("node.log")).unwrap();
    let stdout = std::fs::read_to_string(top.path().join("node.out")).unwrap();
    assert!(
        peer.status.success(),
        "peer failed: {}\nnode log:\n{log}",
        String::from_utf8_lossy(&peer.stderr)
    );
    assert!(
        exited.is_some_and(|s| s.success()),
        "the node did not stop at its --duration-s ({exited:?}):\n{log}"
    );
    let stats: Value = serde_json::from_str(stdout.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("no counters from the node ({e}): {stdout}\n{log}"));
    let got: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    eprintln!(
        "node counters: {stats}; the big frame answered: {}",
        got["big_answered"]
    );

    // 1. No hostile context was taken: the grid is still context A's.
    let model = pacer_model::fast::FastGenerator::load(&pacer_model::bundled_model_dir()).unwrap();
    let ctx = PreferenceContext::from_yaml_text(
        &pair_yaml("bev.png", P, Q),
        &ctx_dir,
        Path::new("a"),
        &InputLimits::default(),
    )
    .unwrap();
    let map =
        pacer_model::CostmapModel::costmap(&model, &img, &vec![true; 256 * 128], &ctx).unwrap();
    let under_a = occupancy_grid(&map, Time::default(), &GridGeometry::default()).data;
    assert_eq!(
        grid_data(&serde_json::json!({ "data": got["after_contexts"] })),
        under_a,
        "a hostile context was taken:\n{log}"
    );
    assert!(!log.contains("new context of"), "{log}");
    assert!(
        log.contains("context refused") && log.contains("outside the context folder"),
        "{log}"
    );
    let rejected = stats["rejected"].as_u64().unwrap();
    assert!(rejected >= hostile.len() as u64 + 10, "{stats}");

    // 2. The big frame is answered or counted as lost, never silently gone.
    let lost = stats["lost"].as_u64().expect("the node counts lost frames");
    assert!(got["big_answered"] == true || lost >= 1, "{stats} {got:?}");
    if lost >= 1 {
        assert!(log.contains("never arrived whole"), "{log}");
    }

    // 3. The burst of oversized frames: counted, logged at a rate limit.
    let refused_lines = log.matches("frame refused").count();
    assert!(
        (1..=3).contains(&refused_lines),
        "{refused_lines} lines for a burst of {}:\n{log}",
        got["burst"]
    );

    // 4. The wrong-size mask is refused with its reason; the old one stays.
    assert_eq!(got["unknown_masked"], 128 * 128);
    assert_eq!(
        got["unknown_after_bad_mask"],
        128 * 128,
        "the old mask stays:\n{log}"
    );
    assert!(
        log.contains("mask refused") && log.contains("128 x 64"),
        "{log}"
    );
}
