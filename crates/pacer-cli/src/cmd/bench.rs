//! `pacer bench`: medians of the measured items of `pacer-bench`, printed and optionally
//! written as JSON; `--dump DIR` also writes the inputs, weights and logits the PyTorch
//! reference (`bench/reference/`) checks itself against.
//!
//! Peak-memory items run in a child process (`pacer bench --child ITEM`) so that each one's
//! `VmHWM` is its own.

use std::path::PathBuf;
use std::process::Command;

use anyhow::{bail, Context, Result};
use burn::prelude::Device;
use pacer_bench::report::BenchReport;
use pacer_bench::{Figure, Frame};
use pacer_model::fastgrad::GradPath;
use pacer_model::{ModelConfig, UnetConfig};

/// Arguments of `pacer bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Also write the figures as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Timed calls per item (after warm-up).
    #[arg(long, default_value_t = 30)]
    samples: usize,
    /// Comma-separated groups to run (default: all but paper-burn, which takes minutes).
    #[arg(long, value_enum, value_delimiter = ',')]
    only: Vec<Group>,
    /// Model directory to time (default: the shipped weights, else random default weights).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Write the PyTorch reference's inputs (model, frame, both paths' logits) to DIR.
    #[arg(long)]
    dump: Option<PathBuf>,
    /// Runs one peak-memory item and prints its figure as JSON (used by `pacer bench` itself).
    #[arg(long, hide = true)]
    child: Option<String>,
}

fn training_running() -> bool {
    // Another `pacer train` sharing the cores inflates every figure; say so in the report.
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return false;
    };
    dir.flatten().any(|e| {
        std::fs::read(e.path().join("cmdline")).is_ok_and(|c| {
            let s = String::from_utf8_lossy(&c).replace('\0', " ");
            s.contains("pacer train ") && !s.contains("bench")
        })
    })
}

fn child(item: &str, model: &std::path::Path, dev: &Device) -> Result<Figure> {
    let fig = match item {
        "paper-fast-1" => pacer_bench::unet_fast_frame(&UnetConfig::paper(), 1, 3)?,
        "paper-fast-2" => pacer_bench::unet_fast_frame(&UnetConfig::paper(), 2, 3)?,
        "paper-burn" => pacer_bench::unet_burn_frame(&UnetConfig::paper(), 2, dev)?,
        "rss-fast-2" => pacer_bench::fast_rss(model, 2, 10)?,
        "loop-fast-1" => pacer_bench::fast_rss(model, 1, 1000)?,
        "loop-encode-1" => pacer_bench::fast_encode_loop(model, 2000)?,
        "rss-burn" => pacer_bench::burn_rss(model, dev)?,
        other => bail!("unknown child item {other}"),
    };
    let rss = pacer_bench::peak_rss_kib().unwrap_or(0);
    let note = match &fig.note {
        Some(n) => format!("{n}; peak RSS {:.0} MiB", rss as f64 / 1024.0),
        None => format!("peak RSS {:.0} MiB", rss as f64 / 1024.0),
    };
    Ok(fig.with_note(note))
}

fn in_child(item: &str, model: &std::path::Path) -> Result<Figure> {
    let exe = std::env::current_exe().context("locating the pacer binary")?;
    let out = Command::new(exe)
        .args(["bench", "--child", item, "--model"])
        .arg(model)
        .output()
        .with_context(|| format!("running child {item}"))?;
    if !out.status.success() {
        bail!(
            "child {item} failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    serde_json::from_slice::<Figure>(&out.stdout)
        .with_context(|| format!("child {item} printed no figure"))
}

fn print(f: &Figure) -> Result<()> {
    let rate = match (f.rate, &f.rate_unit) {
        (Some(r), Some(u)) => format!("{r:9.1} {u}"),
        _ => String::new(),
    };
    say!(
        "{:32} median {:10.2} ms  min {:10.2} ms  n={:<3} {rate:24} {}",
        f.name,
        f.median_ms,
        f.min_ms,
        f.samples,
        f.note.as_deref().unwrap_or("")
    );
    Ok(())
}

/// The groups `--only` may name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Group {
    /// Costmap inference: burn and the fast path, cached and not, 1 and 2 threads.
    Infer,
    /// One training step (forward, backward, AdamW), batch 16.
    Train,
    /// A* on 1024^2 (fresh and replanned) and 4096^2.
    Astar,
    /// World and BEV rendering.
    Render,
    /// The ground-plane warp of a 1280 x 720 camera frame into the BEV (one thread).
    Warp,
    /// One receding-horizon eval step, and its breakdown.
    Eval,
    /// Peak RSS of inference (child processes).
    Rss,
    /// The paper-width U-Net on the fast path.
    Paper,
    /// The paper-width U-Net through burn (minutes; only when named).
    PaperBurn,
}

/// Runs `pacer bench`.
pub fn run(args: Args) -> Result<()> {
    let scratch = tempfile_dir()?;
    let dev = Device::flex();
    let (model, trained) = match &args.model {
        Some(m) => (m.clone(), true),
        None => pacer_bench::default_model(&scratch, &dev)?,
    };
    if let Some(item) = &args.child {
        let fig = child(item, &model, &dev)?;
        say!("{}", serde_json::to_string(&fig)?);
        return Ok(());
    }
    let want = |g: Group| {
        if args.only.is_empty() {
            g != Group::PaperBurn
        } else {
            args.only.contains(&g)
        }
    };
    let cfg = pacer_model::load_config(&model)?;
    let load_before = pacer_bench::load_average();
    let busy = training_running();
    say!(
        "model {} ({}, {}), load {:.2} {:.2} {:.2}{}",
        model.display(),
        cfg.kind(),
        if trained {
            "trained weights"
        } else {
            "random weights"
        },
        load_before[0],
        load_before[1],
        load_before[2],
        if busy {
            ", a `pacer train` is running: figures are inflated"
        } else {
            ""
        }
    );
    let s = args.samples.max(1);
    let frame = Frame::new(3, 1)?;
    if let Some(dir) = &args.dump {
        pacer_bench::dump(&model, &frame, dir, &dev)?;
        say!("reference inputs written to {}", dir.display());
    }
    let mut figures = Vec::new();
    let emit = |f: Figure, figures: &mut Vec<Figure>| -> Result<()> {
        print(&f)?;
        figures.push(f);
        Ok(())
    };
    if want(Group::Infer) {
        for f in pacer_bench::inference(&model, &frame, &[1, 2], s, &dev)? {
            emit(f, &mut figures)?;
        }
        for f in pacer_bench::inference_scaled(&model, 2, &[1, 2], (s / 2).max(3))? {
            emit(f, &mut figures)?;
        }
    }
    if want(Group::Train) {
        for path in [GradPath::Fast, GradPath::Burn] {
            let f = pacer_bench::training_step(&cfg, 16, (s / 3).max(3), &dev, path)?;
            emit(f, &mut figures)?;
        }
    }
    if want(Group::Astar) {
        emit(pacer_bench::astar(1024, s.min(20))?, &mut figures)?;
        emit(pacer_bench::astar_replan(1024, s.min(20))?, &mut figures)?;
        emit(pacer_bench::astar(4096, (s / 6).max(3))?, &mut figures)?;
    }
    if want(Group::Render) {
        emit(pacer_bench::world_render((s / 10).max(3))?, &mut figures)?;
        emit(pacer_bench::bev_render(s)?, &mut figures)?;
    }
    if want(Group::Warp) {
        emit(pacer_bench::camera_warp(s.max(20))?, &mut figures)?;
    }
    if want(Group::Eval) {
        use pacer_eval::sim::Replanning;
        for r in [Replanning::Astar, Replanning::Incremental] {
            emit(pacer_bench::eval_step(&model, &frame, 3, r)?, &mut figures)?;
        }
        for f in pacer_bench::eval_breakdown(&model, &frame, 3)? {
            emit(f, &mut figures)?;
        }
    }
    if want(Group::Rss) {
        emit(in_child("rss-fast-2", &model)?, &mut figures)?;
        emit(in_child("rss-burn", &model)?, &mut figures)?;
    }
    if want(Group::Paper) {
        emit(in_child("paper-fast-1", &model)?, &mut figures)?;
        emit(in_child("paper-fast-2", &model)?, &mut figures)?;
    }
    if want(Group::PaperBurn) {
        emit(in_child("paper-burn", &model)?, &mut figures)?;
    }
    let report = BenchReport {
        load_before,
        load_after: pacer_bench::load_average(),
        training_running: busy,
        model: model.display().to_string(),
        trained_weights: trained,
        cpu: pacer_bench::report::cpu_name(),
        cores: std::thread::available_parallelism().map_or(0, usize::from),
        unix_time: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
        figures,
    };
    say!(
        "load after {:.2} {:.2} {:.2}",
        report.load_after[0],
        report.load_after[1],
        report.load_after[2]
    );
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    // Only the default match config is cheap enough to rebuild here; keep the type in use.
    let _: &ModelConfig = &cfg;
    Ok(())
}

/// A scratch directory for random default weights, removed at exit by the OS's tmp policy
/// (it holds one small safetensors file).
fn tempfile_dir() -> Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("pacer-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}
