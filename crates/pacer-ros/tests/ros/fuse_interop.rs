//! `--fuse` end to end against Eclipse Cyclone DDS (`peer/fuse_peer.py`, in the network
//! namespace as `interop.rs`): odometry and frames in; the fused grid in `odom`, its updates,
//! the speed mask and the CostmapFilterInfo out, read with Nav2's message layouts. The robot
//! turns 90 degrees on the spot: the cells it saw before and sees no more are still known and
//! hold the first view's values; bad odometry is refused in the log.

use pacer_core::costmap_io::OccupancyScale;
use pacer_core::{InputLimits, PreferenceContext, TerrainLibrary};
use pacer_data::Pose;
use pacer_ros::convert::GridGeometry;
use pacer_ros::fused::{FuseConfig, RollingMap};
use pacer_ros::msg::Time;
use serde_json::Value;

use crate::interop::{context_yaml, dds_peer, finish};

fn values(v: &Value) -> Vec<i8> {
    v["data"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_i64().unwrap() as i8)
        .collect()
}

/// The full grid of the default rolling map after one frame of `map` from `pose`.
fn one_view(map: &pacer_core::Costmap, pose: Pose) -> Vec<i8> {
    let mut m = RollingMap::new(FuseConfig::default(), &InputLimits::default()).unwrap();
    m.fuse(Time::default(), pose, map, &GridGeometry::default());
    m.full_grid(Time::default(), &OccupancyScale::default())
        .data
}

#[test]
fn the_fused_map_remembers_a_turn_and_the_speed_zones_reach_a_cyclone_dds_peer() {
    let Some(dds) = dds_peer() else {
        return;
    };
    let lib = TerrainLibrary::load(&pacer_core::terrain::bundled_terrain_dir()).unwrap();
    let cfg = pacer_eval::demo::DemoConfig {
        seed: 7,
        ..Default::default()
    };
    let ex = pacer_eval::demo::demo_example(&lib, &cfg).unwrap();
    let blocks = pacer_eval::demo::pure_blocks(&ex, 32);
    let (a, b) = (&blocks[0].1, &blocks[1].1);
    let dir = tempfile::tempdir().unwrap();
    ex.bev.save(dir.path().join("bev.png")).unwrap();
    std::fs::write(dir.path().join("bev.rgb"), ex.bev.as_raw()).unwrap();
    let ctx = context_yaml(dir.path(), "a.yaml", &[(a[0], b[0])]);

    let node = dds.node(&ctx, &["--fuse", "--speed-zones-min-percent", "40"], 120);
    let out = dir.path().join("out.json");
    let peer = dds.peer(
        "fuse_peer.py",
        [
            dir.path().join("bev.rgb").as_os_str(),
            "256".as_ref(),
            "128".as_ref(),
            out.as_os_str(),
        ],
    );
    let log = finish(node, &peer, "");
    let got: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();

    // The same frame's costmap, fused alone from each heading by the node's code.
    let gen = pacer_model::fast::FastGenerator::load(&pacer_model::bundled_model_dir()).unwrap();
    let context = PreferenceContext::load_yaml(&ctx).unwrap();
    let map = pacer_model::CostmapModel::costmap(&gen, &ex.bev, &vec![true; 256 * 128], &context)
        .unwrap();
    let pose = |yaw| Pose {
        x: 0.0,
        y: 0.0,
        yaw,
    };
    let ahead = one_view(&map, pose(0.0));
    let left = one_view(&map, pose(std::f64::consts::FRAC_PI_2));

    for g in [&got["before"], &got["after"]] {
        assert_eq!(g["frame_id"], "odom");
        assert_eq!(
            (g["width"].as_u64(), g["height"].as_u64()),
            (Some(400), Some(400))
        );
        assert!(
            (g["origin"][0].as_f64().unwrap() + 10.0).abs() < 1e-4,
            "{}",
            g["origin"]
        );
        assert!((g["origin"][1].as_f64().unwrap() + 10.0).abs() < 1e-4);
    }
    // Before the turn: the first view (the running mean of one value repeated can move a cell
    // by a rounding, never more).
    let before = values(&got["before"]);
    let exact = before.iter().zip(&ahead).filter(|(a, b)| a == b).count();
    assert!(before
        .iter()
        .zip(&ahead)
        .all(|(a, b)| (a - b).abs() <= 1 && (*a < 0) == (*b < 0)));
    assert!(
        exact * 1000 >= ahead.len() * 999,
        "{exact} of {} exact",
        ahead.len()
    );
    let after = values(&got["after"]);
    let (mut behind, mut new, mut both) = (0, 0, 0);
    for i in 0..after.len() {
        match (ahead[i] >= 0, left[i] >= 0) {
            (true, false) => {
                // Seen before the turn only: still known, with the values of then.
                assert!((after[i] - ahead[i]).abs() <= 1, "cell {i}");
                behind += usize::from(after[i] == ahead[i]);
            }
            (false, true) => {
                assert!((after[i] - left[i]).abs() <= 1, "cell {i}");
                new += 1;
            }
            (true, true) => {
                assert!(after[i] >= 0);
                both += 1;
            }
            (false, false) => assert_eq!(after[i], -1, "cell {i} was never seen"),
        }
    }
    let seen_before = ahead
        .iter()
        .zip(&left)
        .filter(|(a, l)| **a >= 0 && **l < 0)
        .count();
    assert!(
        seen_before > 10_000 && behind * 100 >= seen_before * 99,
        "{behind} of {seen_before} cells of the first view that the turned robot cannot see \
         are remembered exactly"
    );
    assert!(new > 10_000 && both > 1000, "{new} new, {both} overlapping");

    // Updates: in `odom`, inside the grid, width x height values, and some after the turn.
    let updates = got["updates"].as_array().unwrap();
    assert!(!updates.is_empty(), "no updates");
    for u in updates {
        assert_eq!(u["frame_id"], "odom");
        let [x, y, w, h] = ["x", "y", "width", "height"].map(|k| u[k].as_i64().unwrap());
        assert!(x >= 0 && y >= 0 && x + w <= 400 && y + h <= 400, "{u}");
        assert_eq!(u["n"].as_i64().unwrap(), w * h);
    }
    // Speed zones: the filter info Nav2's SpeedFilter reads, and a mask of the last grid.
    let info = &got["info"][0];
    assert_eq!(info["type"], 1, "SPEED_FILTER_PERCENT");
    assert_eq!(info["topic"], "/pacer/speed_mask");
    assert_eq!(
        (info["base"].as_f64(), info["multiplier"].as_f64()),
        (Some(0.0), Some(1.0))
    );
    let mask = &got["mask"];
    assert_eq!(mask["stamp"], got["after"]["stamp"]);
    assert_eq!(mask["frame_id"], "odom");
    let mask = values(mask);
    let mut pairs: Vec<(i8, i8)> = after.iter().copied().zip(mask.iter().copied()).collect();
    for &(g, s) in &pairs {
        assert_eq!(g < 0, s < 0, "the mask knows the cells the grid knows");
        assert!(s < 0 || (40..=100).contains(&s), "speed {s}");
    }
    // Costlier cells are never faster.
    pairs.retain(|p| p.0 >= 0);
    pairs.sort();
    assert!(pairs
        .windows(2)
        .all(|w| w[0].1 >= w[1].1 || w[0].0 == w[1].0));
    assert!(
        log.contains("not finite") && log.contains("older than the last"),
        "bad odometry is logged:\n{log}"
    );
}
