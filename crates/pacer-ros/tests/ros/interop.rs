//! The node end to end against a DDS implementation we did not write: Eclipse Cyclone DDS
//! (its Python binding, `peer/peer.py`) publishes a BEV frame on the ROS 2 topic and type
//! names, the node (our binary) answers with an OccupancyGrid, bad input is refused while the
//! node keeps answering, and a context sent as YAML text replaces the one in force.
//!
//! RustDDS discovers peers by multicast and skips loopback, so both run inside the network
//! namespace `.ci/ros-netns` makes (as root). Without the namespace or the Python peer
//! (`PACER_ROS_PYTHON`, a Python with `cyclonedds`) the test says so and returns, except
//! under CI (`CI` set), where `.ci/run` provides both and their absence is a failure.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use pacer_core::{PreferenceContext, TerrainLibrary};
use pacer_ros::convert::{occupancy_grid, GridGeometry};
use pacer_ros::msg::Time;
use serde_json::Value;

/// The DDS tests share one domain and the default topic names: they take turns, or one's peer
/// would talk to the other's node.
fn dds_turn() -> std::sync::MutexGuard<'static, ()> {
    static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());
    TURN.lock().unwrap_or_else(|p| p.into_inner())
}

/// What a DDS test needs: the namespace, the Cyclone DDS Python, and its turn on the domain.
pub(crate) struct DdsPeer {
    pub(crate) ns: String,
    pub(crate) py: PathBuf,
    pub(crate) _turn: std::sync::MutexGuard<'static, ()>,
}

/// The namespace and the peer's Python, or `None` after [`skip_or_fail`] says which is missing.
pub(crate) fn dds_peer() -> Option<DdsPeer> {
    let Some(ns) = netns() else {
        skip_or_fail("no network namespace `pacer-ros` (make it with `.ci/ros-netns` as root)");
        return None;
    };
    let Some(py) = python() else {
        skip_or_fail("no PACER_ROS_PYTHON with the `cyclonedds` package");
        return None;
    };
    Some(DdsPeer {
        ns,
        py,
        _turn: dds_turn(),
    })
}

impl DdsPeer {
    /// The node in the namespace under `ctx` with `args`, stopping after `duration_s`; its
    /// output piped, for [`finish`].
    pub(crate) fn node(&self, ctx: &Path, args: &[&str], duration_s: u32) -> Kill {
        self.node_to(ctx, args, duration_s, Stdio::piped(), Stdio::piped())
    }

    /// [`Self::node`] with its stdout and stderr sent to `out` and `err`.
    pub(crate) fn node_to(
        &self,
        ctx: &Path,
        args: &[&str],
        duration_s: u32,
        out: Stdio,
        err: Stdio,
    ) -> Kill {
        let node = Command::new("ip")
            .args([
                "netns",
                "exec",
                &self.ns,
                env!("CARGO_BIN_EXE_pacer-ros"),
                "--context",
            ])
            .arg(ctx)
            .args(args)
            .args(["--duration-s", &duration_s.to_string()])
            .stdout(out)
            .stderr(err)
            .spawn()
            .expect("the node starts");
        Kill(node)
    }

    /// Runs the peer script `script` of `tests/ros/peer` (its working folder) in the namespace.
    pub(crate) fn peer<I, A>(&self, script: &str, args: I) -> std::process::Output
    where
        I: IntoIterator<Item = A>,
        A: AsRef<std::ffi::OsStr>,
    {
        let peer_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros/peer");
        Command::new("ip")
            .args(["netns", "exec", &self.ns])
            .arg(&self.py)
            .arg(peer_dir.join(script))
            .args(args)
            .current_dir(&peer_dir)
            .output()
            .expect("the peer runs")
    }
}

/// Stops `node` and returns its log; fails with the peer's error and that log (and `what`) if
/// the peer failed.
pub(crate) fn finish(mut node: Kill, peer: &std::process::Output, what: &str) -> String {
    let _ = node.0.kill();
    let log = node.0.wait_with_output_lossy();
    assert!(
        peer.status.success(),
        "peer failed{what}: {}\nnode log:\n{log}",
        String::from_utf8_lossy(&peer.stderr)
    );
    log
}

pub(crate) fn skip_or_fail(why: &str) {
    assert!(
        std::env::var_os("CI").is_none(),
        "{why}; CI must provide it (.ci/run does)"
    );
    eprintln!("SKIPPED the ROS 2 interop test: {why}");
}

pub(crate) fn netns() -> Option<String> {
    let ns = std::env::var("PACER_ROS_NETNS").unwrap_or_else(|_| "pacer-ros".into());
    let out = Command::new("ip").args(["netns", "list"]).output().ok()?;
    String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .any(|w| w == ns)
        .then_some(ns)
}

pub(crate) fn python() -> Option<PathBuf> {
    let p = PathBuf::from(std::env::var_os("PACER_ROS_PYTHON")?);
    let ok = Command::new(&p)
        .args(["-c", "import cyclonedds"])
        .status()
        .ok()?
        .success();
    ok.then_some(p)
}

pub(crate) fn context_yaml(dir: &Path, name: &str, pairs: &[([u32; 2], [u32; 2])]) -> PathBuf {
    let mut y = String::from("pairs:\n");
    for (a, b) in pairs {
        y.push_str(&format!(
            "  - preferred: {{ image: bev.png, crop: [{}, {}, 32, 32] }}\n    other: {{ image: bev.png, crop: [{}, {}, 32, 32] }}\n",
            a[0], a[1], b[0], b[1]
        ));
    }
    let p = dir.join(name);
    std::fs::write(&p, y).unwrap();
    p
}

pub(crate) fn grid_data(v: &Value) -> Vec<i8> {
    v["data"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_i64().unwrap() as i8)
        .collect()
}

/// Mean occupancy over the grid cells of BEV block `b` (32 x 32 at `[x, y]`).
fn block_mean(grid: &[i8], b: [u32; 2]) -> f64 {
    let (h, w) = (128usize, 256usize);
    let mut s = 0.0;
    for row in b[1] as usize..b[1] as usize + 32 {
        for col in b[0] as usize..b[0] as usize + 32 {
            let (i, j) = (h - 1 - row, w - 1 - col);
            s += f64::from(grid[j * h + i]);
        }
    }
    s / 1024.0
}

#[test]
fn the_node_answers_a_cyclone_dds_peer_and_swaps_the_context_live() {
    let Some(dds) = dds_peer() else {
        return;
    };
    // The demo's view of world seed 7 (= examples/bev/campus_a.png), two terrains' blocks.
    let lib = TerrainLibrary::load(&pacer_core::terrain::bundled_terrain_dir()).unwrap();
    let cfg = pacer_eval::demo::DemoConfig {
        seed: 7,
        ..Default::default()
    };
    let ex = pacer_eval::demo::demo_example(&lib, &cfg).unwrap();
    let blocks = pacer_eval::demo::pure_blocks(&ex, 32);
    assert!(
        blocks.len() >= 2 && blocks[1].1.len() >= 2,
        "two terrains with two blocks each"
    );
    let (a, b) = (&blocks[0].1, &blocks[1].1);
    let dir = tempfile::tempdir().unwrap();
    ex.bev.save(dir.path().join("bev.png")).unwrap();
    std::fs::write(dir.path().join("bev.rgb"), ex.bev.as_raw()).unwrap();
    let ctx_a = context_yaml(dir.path(), "a.yaml", &[(a[0], b[0])]);
    let ctx_b = context_yaml(dir.path(), "b.yaml", &[(b[0], a[0])]);

    let node = dds.node(&ctx_a, &[], 90);
    let out = dir.path().join("out.json");
    let t = Instant::now();
    let peer = dds.peer(
        "peer.py",
        [
            dir.path().join("bev.rgb").as_os_str(),
            "256".as_ref(),
            "128".as_ref(),
            ctx_b.as_os_str(),
            out.as_os_str(),
        ],
    );
    let node_out = finish(node, &peer, &format!(" after {:?}", t.elapsed()));
    let got: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();

    // What `pacer costmap` makes of the same frame and contexts, as a grid.
    let gen: Box<dyn pacer_model::CostmapModel> = Box::new(
        pacer_model::fast::FastGenerator::load(&pacer_model::bundled_model_dir()).unwrap(),
    );
    let expect = |ctx: &Path, stamp: Time| {
        let ctx = PreferenceContext::load_yaml(ctx).unwrap();
        let map = gen.costmap(&ex.bev, &vec![true; 256 * 128], &ctx).unwrap();
        occupancy_grid(&map, stamp, &GridGeometry::default()).data
    };
    let first = &got["first"];
    assert_eq!(
        (first["width"].as_u64(), first["height"].as_u64()),
        (Some(128), Some(256))
    );
    assert_eq!(
        first["stamp"],
        serde_json::json!([1, 7]),
        "the stamp is the image's"
    );
    assert_eq!(first["frame_id"], "base_link");
    let under_a = expect(&ctx_a, Time::default());
    let under_b = expect(&ctx_b, Time::default());
    assert_eq!(
        grid_data(first),
        under_a,
        "the grid is pacer costmap's under context A"
    );
    assert_eq!(
        grid_data(&got["alive"]),
        under_a,
        "after bad input the node still answers"
    );
    let swapped = grid_data(&got["after_swap"]);
    assert_eq!(
        swapped, under_b,
        "after the swap the grid is pacer costmap's under context B"
    );
    let m = |g: &[i8], k: usize| block_mean(g, [a, b][k][1]);
    assert!(
        m(&under_a, 0) < m(&under_a, 1) && m(&swapped, 0) > m(&swapped, 1),
        "the costs flip"
    );
    assert!(
        node_out.contains("frame refused") && node_out.contains("context refused"),
        "bad input is logged:\n{node_out}"
    );
}

/// A child process killed when the test ends, passed or not.
pub(crate) struct Kill(pub(crate) std::process::Child);

impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

pub(crate) trait OutputLossy {
    fn wait_with_output_lossy(self) -> String;
}

impl OutputLossy for &mut std::process::Child {
    fn wait_with_output_lossy(self) -> String {
        let _ = self.wait();
        let mut s = String::new();
        if let Some(mut e) = self.stderr.take() {
            let _ = std::io::Read::read_to_string(&mut e, &mut s);
        }
        s
    }
}
