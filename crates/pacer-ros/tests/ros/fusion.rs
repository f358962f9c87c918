//! One fusion for the benchmark and the node: the views of a simulated drive (the benchmark's
//! receding-horizon robot, its poses from the simulator's `pose_of` and `heading`), fused by the
//! node's rolling map, equal the benchmark's `fusion_mean` map of the same views, cell for
//! cell and bit for bit.

use pacer_core::{Costmap, InputLimits};
use pacer_data::world::{Legend, LegendEntry, World};
use pacer_data::{BevCamera, BevRenderer, Pose};
use pacer_eval::sim::{heading, pose_of, receding_horizon_with, Fusion, GlobalMap, SimConfig};
use pacer_ros::convert::GridGeometry;
use pacer_ros::fused::{FuseConfig, Fused, RollingMap};
use pacer_ros::msg::Time;

/// A 30 x 30 m world of two terrains in diagonal bands.
fn world() -> World {
    let n = 600usize;
    let labels: Vec<u16> = (0..n * n)
        .map(|i| u16::from(((i / n + i % n) / 70) % 2 == 1))
        .collect();
    let rgb = image::RgbImage::from_fn(n as u32, n as u32, |x, y| {
        let v = if labels[y as usize * n + x as usize] == 1 {
            220
        } else {
            40
        };
        image::Rgb([v, 255 - v, 90])
    });
    let entry = |index, name: &str| LegendEntry {
        index,
        name: name.into(),
        group: pacer_core::TerrainGroup::Campus,
        texture: format!("campus/{name}/x.png"),
    };
    let legend = Legend {
        resolution_m_per_px: 0.05,
        entries: vec![entry(0, "grass"), entry(1, "concrete")],
        world: None,
    };
    World::new(rgb, labels, legend).unwrap()
}

/// A local costmap that tells cells apart: the label's cost plus a ripple over the BEV.
fn local_costmap(cam: &BevCamera, labels: &[u16], valid: &[bool]) -> Costmap {
    let cost = labels
        .iter()
        .enumerate()
        .map(|(i, &l)| (0.2 + 0.6 * f32::from(l) + (i % 17) as f32 * 0.01).min(1.0))
        .collect();
    Costmap::new(cam.height, cam.width, cost, valid.to_vec()).unwrap()
}

#[test]
fn the_node_fuses_a_simulated_drive_as_the_benchmark_does() {
    let world = world();
    let cam = BevCamera::default();
    let renderer = BevRenderer::new(&cam).unwrap();
    let cfg = SimConfig {
        fusion: Fusion::Mean,
        max_steps: 30,
        ..SimConfig::default()
    };
    let (start, goal) = ((450, 150), (150, 450));
    let mut local = |v: &pacer_data::BevView| Ok(local_costmap(&cam, &v.labels, &v.valid));
    let run = receding_horizon_with(
        &world,
        &renderer,
        &mut local,
        start,
        goal,
        &cfg,
        &mut cfg.robot().unwrap(),
    )
    .unwrap();
    // Poses along the executed path, as the simulator makes them, facing 1 m ahead; the last
    // ones turn on the spot through 90 degrees.
    let path = &run.path;
    assert!(path.len() > 100, "the drive is long enough: {}", path.len());
    let mut poses: Vec<Pose> = (0..path.len() - 20)
        .step_by(15)
        .map(|i| pose_of(&world, path[i], heading(path[i], path[i + 20])))
        .collect();
    let last = *poses.last().unwrap();
    poses.extend((1..=6).map(|k| Pose {
        yaw: last.yaw + f64::from(k) * std::f64::consts::FRAC_PI_2 / 6.0,
        ..last
    }));
    let poses: Vec<Pose> = poses
        .into_iter()
        .filter(|p| renderer.fits(&world, p))
        .collect();
    assert!(poses.len() > 10, "{} poses in the world", poses.len());

    // The benchmark's map and the node's (a window wide enough to keep the whole world).
    let mut global = GlobalMap::new(&world).unwrap().with_fusion(Fusion::Mean);
    let fuse = FuseConfig {
        size_m: 60.0,
        resolution: world.legend.resolution_m_per_px,
        // Poses out of the world are skipped; the gap they leave is no odometry jump.
        max_jump_m: 100.0,
        ..FuseConfig::default()
    };
    let mut node = RollingMap::new(fuse, &InputLimits::default()).unwrap();
    let geo = GridGeometry::default();
    for (k, pose) in poses.iter().enumerate() {
        let view = renderer.render(&world, pose).unwrap();
        let map = local_costmap(&cam, &view.labels, &view.valid);
        let n = global.observe(&world, &renderer, pose, &map, None);
        let stamp = Time {
            sec: k as i32,
            nanosec: 0,
        };
        assert_eq!(node.fuse(stamp, *pose, &map, &geo), Fused::Written(n));
    }

    let (g, m) = (&global.map, node.map());
    let (wh, ww, side) = (g.height(), g.width(), m.width());
    let res = f64::from(g.resolution);
    // The node's lower-left cell in world cells.
    let cx = (m.origin[0] / res).round() as i64;
    let cy = (m.origin[1] / res).round() as i64;
    let (mut same, mut known) = (0, 0);
    for row in 0..wh {
        for col in 0..ww {
            let (gx, gy) = (col as i64 - cx, (wh - 1 - row) as i64 - cy);
            assert!((0..side as i64).contains(&gx) && (0..side as i64).contains(&gy));
            let at = (side - 1 - gy as usize, gx as usize);
            let (a, b) = (g.get((row, col)), m.get(at));
            assert_eq!(
                a.map(f32::to_bits),
                b.map(f32::to_bits),
                "world cell ({row}, {col})"
            );
            same += 1;
            known += usize::from(a.is_some());
        }
    }
    assert_eq!(m.valid_count(), known, "nothing outside the world");
    assert!(known > 20_000, "{known} of {same} cells seen");
}
