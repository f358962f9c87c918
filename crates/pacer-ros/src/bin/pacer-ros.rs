//! `pacer-ros`: the pacer ROS 2 node (see docs/ROS2.md). Thin: arguments, logging, then
//! `pacer_ros::node::run`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Parser;
use pacer_core::{InputLimits, PreferenceContext};
use pacer_ros::convert::GridGeometry;
use pacer_ros::node::{run, Topics};
use pacer_ros::pipeline::Pipeline;

/// BEV images in (sensor_msgs/Image), Nav2-ready costmaps out (nav_msgs/OccupancyGrid); the
/// preference context is replaced live by a std_msgs/String carrying its YAML.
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
    /// DDS domain (default: $ROS_DOMAIN_ID, else 0).
    #[arg(long)]
    domain_id: Option<u16>,
    /// Largest width or height of an image accepted from the wire.
    #[arg(long, default_value_t = 4096)]
    max_image_side: u32,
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
    let limits = InputLimits::with_max_side(args.max_image_side)?;
    let ctx = PreferenceContext::load_yaml_limited(&args.context, &limits)?;
    let model_dir = args
        .model
        .clone()
        .unwrap_or_else(pacer_model::bundled_model_dir);
    let model = pacer_model::fast::FastGenerator::load(&model_dir)
        .with_context(|| format!("{}: cannot load the model", model_dir.display()))?;
    let mut geo = GridGeometry {
        frame_id: args.frame_id.clone(),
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
    println!(
        "{{\"published\": {}, \"dropped\": {}, \"rejected\": {}, \"lost\": {}, \"processing_ms_p50\": {}, \"processing_ms_p99\": {}}}",
        stats.published,
        stats.dropped,
        stats.rejected,
        stats.lost,
        q(0.5).map_or("null".into(), |v| format!("{v:.2}")),
        q(0.99).map_or("null".into(), |v| format!("{v:.2}"))
    );
    Ok(())
}
