//! `pacer-ros`: the pacer ROS 2 node (see docs/ROS2.md). Thin: arguments, logging, then
//! `pacer_ros::node::run`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Parser;
use pacer_core::{InputLimits, PreferenceContext};
use pacer_ros::camera_input::CameraInput;
use pacer_ros::convert::GridGeometry;
use pacer_ros::fuse_node::FuseSettings;
use pacer_ros::fused::{FuseConfig, RollingMap};
use pacer_ros::node::{run, CameraSettings, Topics};
use pacer_ros::pipeline::Pipeline;

/// BEV images or calibrated camera frames in (sensor_msgs/Image), Nav2-ready costmaps out
/// (nav_msgs/OccupancyGrid); the preference context is replaced live by a std_msgs/String
/// carrying its YAML.
#[derive(Debug, Parser)]
#[command(name = "pacer-ros", version, about)]
struct Args {
    /// Preference context YAML in force at start (as `pacer costmap --context`).
    #[arg(long)]
    context: PathBuf,
    /// The folder contexts sent on the context topic may read patches from: their patch paths
    /// are relative to it and must name regular files inside it. Default: --context's folder.
    #[arg(long)]
    context_dir: Option<PathBuf>,
    /// Model directory (config.json + model.safetensors); default: the shipped weights.
    #[arg(long)]
    model: Option<PathBuf>,
    /// BEV image topic (rgb8, bgr8, rgba8 or bgra8).
    #[arg(long, default_value = "/pacer/bev")]
    bev_topic: String,
    /// Optional mono8 validity mask topic (non-zero = valid) for BEVs of its size.
    #[arg(long)]
    mask_topic: Option<String>,
    /// Topic of std_msgs/String messages carrying a new context YAML.
    #[arg(long, default_value = "/pacer/context")]
    context_topic: String,
    /// Output nav_msgs/OccupancyGrid topic (reliable, transient local).
    #[arg(long, default_value = "/pacer/costmap")]
    costmap_topic: String,
    /// Frame of the published grid.
    #[arg(long, default_value = "base_link")]
    frame_id: String,
    /// x of the BEV's near edge in that frame (m); default: the data engine's camera.
    #[arg(long)]
    origin_x: Option<f64>,
    /// y of the BEV's right edge in that frame (m); default: centred on the robot.
    #[arg(long, allow_hyphen_values = true)]
    origin_y: Option<f64>,
    /// Grid value of cost 1 (1..=99): cost c is published round(MAX c). 98 keeps every cost a
    /// graded cost on every Nav2 (99 is inscribed since Nav2 PR #5781, 100 lethal).
    #[arg(long, default_value_t = pacer_core::costmap_io::NAV2_DEFAULT_MAX_VALUE)]
    max_value: u8,
    /// Opt-in: costs above this (in [0, 1)) are published 100, lethal (an obstacle).
    #[arg(long)]
    lethal_above: Option<f32>,
    /// Also fuse every frame into a rolling map centred on the robot in the odometry frame,
    /// published on --fused-topic (full grids) and <--fused-topic>_updates (changed windows).
    #[arg(long)]
    fuse: bool,
    /// nav_msgs/Odometry topic placing the frames (with --fuse).
    #[arg(long, default_value = "/odom")]
    odom_topic: String,
    /// Fused nav_msgs/OccupancyGrid topic (with --fuse).
    #[arg(long, default_value = "/pacer/costmap_fused")]
    fused_topic: String,
    /// Frame of the odometry and of the fused grid.
    #[arg(long, default_value = "odom")]
    odom_frame: String,
    /// Side of the fused square window, metres.
    #[arg(long, default_value_t = 20.0)]
    fuse_size_m: f64,
    /// Metres per cell of the fused window.
    #[arg(long, default_value_t = 0.05)]
    fuse_resolution: f32,
    /// Full fused grids per second.
    #[arg(long, default_value_t = 5.0)]
    fuse_rate_hz: f64,
    /// Fused-grid updates per second at most.
    #[arg(long, default_value_t = 30.0)]
    fuse_update_hz: f64,
    /// Odometry moving more than this between two frames resets the fused map, metres.
    #[arg(long, default_value_t = 2.0)]
    fuse_max_jump_m: f64,
    /// With --fuse: publish Nav2 speed zones, a speed mask (100 % on cost 0 down to this
    /// percent on cost 1) and its nav2_msgs/CostmapFilterInfo.
    #[arg(long)]
    speed_zones_min_percent: Option<u8>,
    /// Speed mask topic.
    #[arg(long, default_value = "/pacer/speed_mask")]
    speed_mask_topic: String,
    /// CostmapFilterInfo topic.
    #[arg(long, default_value = "/pacer/costmap_filter_info")]
    filter_info_topic: String,
    /// Raw camera frames in: the camera file (ROS camera_calibration YAML plus camera_pose,
    /// docs/CAMERA.md). Frames (rgb8 or bgr8 at the calibrated size) on --camera-topic, else on
    /// --bev-topic, are warped into the BEV; cells the camera does not see are unknown (-1).
    /// With --camera-info-topic the CameraInfo's intrinsics replace the file's, the mount stays.
    #[arg(long, value_name = "CAM.yaml")]
    camera: Option<PathBuf>,
    /// sensor_msgs/CameraInfo topic of the camera frames; without --camera the mount comes
    /// from --tf-static-topic (the transform --base-frame -> the camera's optical frame).
    #[arg(long)]
    camera_info_topic: Option<String>,
    /// Topic of raw camera frames (with --camera or --camera-info-topic); default: --bev-topic.
    #[arg(long)]
    camera_topic: Option<String>,
    /// tf2_msgs/TFMessage static transforms (with --camera-info-topic and no --camera).
    #[arg(long, default_value = "/tf_static")]
    tf_static_topic: String,
    /// Parent frame of the camera's transform on --tf-static-topic.
    #[arg(long, default_value = "base_link")]
    base_frame: String,
    /// The camera's optical frame on --tf-static-topic; default: the CameraInfo's frame_id.
    #[arg(long)]
    camera_frame: Option<String>,
    /// DDS domain (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    domain_id: Option<u16>,
    /// Largest width or height of an image accepted from the wire.
    #[arg(long, default_value_t = 4096)]
    max_image_side: u32,
    /// Inference threads (default: one per core). On a robot whose camera driver and DDS share
    /// the cores, fewer threads can answer sooner: measure with the benchmark in
    /// docs/PERFORMANCE.md.
    #[arg(long, value_parser = clap::value_parser!(u16).range(1..=256))]
    threads: Option<u16>,
    /// Stop after this many seconds and print the counters as JSON (for tests and benchmarks).
    #[arg(long)]
    duration_s: Option<f64>,
    /// Log more (repeat for debug output).
    #[arg(short, long, action = clap::ArgAction::Count)]
    verbose: u8,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let level = match args.verbose {
        0 => "info",
        1 => "debug",
        _ => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_env("PACER_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(format!("warn,pacer_ros={level}")));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    match go(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let line: Vec<String> = e.chain().map(|c| c.to_string()).collect();
            eprintln!("error: {}", line.join(": ").replace('\n', " "));
            ExitCode::FAILURE
        }
    }
}

fn go(args: Args) -> anyhow::Result<()> {
    let scale = pacer_core::costmap_io::OccupancyScale::new(args.max_value, args.lethal_above)
        .map_err(|e| anyhow::anyhow!("--max-value / --lethal-above: {e}"))?;
    let limits = InputLimits::with_max_side(args.max_image_side)?;
    let ctx = PreferenceContext::load_yaml_limited(&args.context, &limits)?;
    let model_dir = args
        .model
        .clone()
        .unwrap_or_else(pacer_model::bundled_model_dir);
    let model = match args.threads {
        Some(n) => pacer_model::fast::FastGenerator::load_with_threads(&model_dir, n.into()),
        None => pacer_model::fast::FastGenerator::load(&model_dir),
    }
    .with_context(|| format!("{}: cannot load the model", model_dir.display()))?;
    let mut geo = GridGeometry {
        frame_id: args.frame_id.clone(),
        scale,
        ..GridGeometry::default()
    };
    if let Some(x) = args.origin_x {
        geo.origin_x = x;
    }
    if let Some(y) = args.origin_y {
        geo.origin_y = y;
    }
    let dir = args
        .context_dir
        .clone()
        .unwrap_or_else(|| match args.context.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        });
    let fuse = fuse_settings(&args, scale, &geo, &limits)?;
    let pipeline = Pipeline::new(model, &ctx, geo, limits, dir)
        .map_err(|e| anyhow::anyhow!("{}: {e}", args.context.display()))?;
    let domain = match args.domain_id {
        Some(d) => d,
        None => match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) => v
                .parse()
                .with_context(|| format!("ROS_DOMAIN_ID `{v}` is not a number"))?,
            Err(_) => 0,
        },
    };
    let topics = Topics {
        bev: args.bev_topic.clone(),
        mask: args.mask_topic.clone(),
        context: args.context_topic.clone(),
        costmap: args.costmap_topic.clone(),
        domain,
        fuse,
        camera: camera_settings(&args)?,
    };
    let t0 = Instant::now();
    let until = args.duration_s.map(Duration::from_secs_f64);
    let stop = move || until.is_some_and(|d| t0.elapsed() >= d);
    let stats = run(pipeline, &topics, &stop).map_err(|e| anyhow::anyhow!(e))?;
    let mut ms: Vec<f64> = stats.ms.iter().copied().collect();
    ms.sort_by(f64::total_cmp);
    let q = |p: f64| {
        ms.get(((ms.len().max(1) - 1) as f64 * p).round() as usize)
            .copied()
    };
    let fused = stats.fuse.as_ref().map_or(String::new(), |f| {
        let mut ms: Vec<f64> = f.ms.iter().copied().collect();
        ms.sort_by(f64::total_cmp);
        let q = |p: f64| {
            ms.get(((ms.len().max(1) - 1) as f64 * p).round() as usize)
                .map_or("null".into(), |v| format!("{v:.2}"))
        };
        format!(
            ", \"fused\": {}, \"fuse_dropped\": {}, \"fuse_resets\": {}, \"bad_odometry\": {}, \"fused_grids\": {}, \"fused_updates\": {}, \"fuse_ms_p50\": {}, \"fuse_ms_p99\": {}",
            f.fused, f.dropped, f.resets, f.bad_odometry, f.grids, f.updates, q(0.5), q(0.99)
        )
    });
    println!(
        "{{\"published\": {}, \"dropped\": {}, \"rejected\": {}, \"lost\": {}, \"processing_ms_p50\": {}, \"processing_ms_p99\": {}{fused}}}",
        stats.published,
        stats.dropped,
        stats.rejected,
        stats.lost,
        q(0.5).map_or("null".into(), |v| format!("{v:.2}")),
        q(0.99).map_or("null".into(), |v| format!("{v:.2}"))
    );
    Ok(())
}

/// The `--fuse` settings, checked before the node starts (a window over `--max-image-side`,
/// bad rates); `None` without `--fuse`.
fn fuse_settings(
    args: &Args,
    scale: pacer_core::costmap_io::OccupancyScale,
    geo: &GridGeometry,
    limits: &InputLimits,
) -> anyhow::Result<Option<FuseSettings>> {
    if !args.fuse {
        if args.speed_zones_min_percent.is_some() {
            anyhow::bail!(
                "--speed-zones-min-percent needs --fuse (the zones come from the fused map)"
            );
        }
        return Ok(None);
    }
    for (name, hz) in [
        ("--fuse-rate-hz", args.fuse_rate_hz),
        ("--fuse-update-hz", args.fuse_update_hz),
    ] {
        if !(hz.is_finite() && hz > 0.0) {
            anyhow::bail!("{name} {hz} is not a positive rate");
        }
    }
    if let Some(p) = args.speed_zones_min_percent {
        if !(1..=100).contains(&p) {
            anyhow::bail!("--speed-zones-min-percent {p} is not 1..=100");
        }
    }
    let settings = FuseSettings {
        map: FuseConfig {
            size_m: args.fuse_size_m,
            resolution: args.fuse_resolution,
            frame_id: args.odom_frame.clone(),
            max_jump_m: args.fuse_max_jump_m,
            min_speed_percent: args.speed_zones_min_percent,
            ..FuseConfig::default()
        },
        odom_topic: args.odom_topic.clone(),
        fused_topic: args.fused_topic.clone(),
        rate_hz: args.fuse_rate_hz,
        update_hz: args.fuse_update_hz,
        speed_mask_topic: args.speed_mask_topic.clone(),
        filter_info_topic: args.filter_info_topic.clone(),
        scale,
        geometry: geo.clone(),
        limits: *limits,
    };
    RollingMap::new(settings.map.clone(), limits).map_err(|e| anyhow::anyhow!("--fuse: {e}"))?;
    Ok(Some(settings))
}

/// The camera input, checked before the node starts (a camera file that does not load or whose
/// camera sees no ground); `None` without --camera and --camera-info-topic.
fn camera_settings(args: &Args) -> anyhow::Result<Option<CameraSettings>> {
    let input = match (&args.camera, &args.camera_info_topic) {
        (Some(path), _) => {
            let cam = pacer_data::camera::Camera::load_yaml(path)?;
            let input = CameraInput::from_file(cam)
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
            if let Some(w) = input.low_coverage() {
                tracing::warn!("{}: {w}", path.display());
            }
            input
        }
        (None, Some(_)) => CameraInput::from_tf(args.base_frame.clone(), args.camera_frame.clone()),
        (None, None) => {
            if args.camera_topic.is_some() {
                anyhow::bail!("--camera-topic needs --camera or --camera-info-topic");
            }
            return Ok(None);
        }
    };
    Ok(Some(CameraSettings {
        input,
        frames: args.camera_topic.clone(),
        info: args.camera_info_topic.clone(),
        tf_static: args.camera.is_none().then(|| args.tf_static_topic.clone()),
    }))
}
