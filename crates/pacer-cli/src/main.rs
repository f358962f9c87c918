//! The `pacer` binary: parses the command line and hands over to the library crates.
//!
//! Every subcommand lives in `cmd/<name>.rs` with its clap `Args` and a `run` function; the real
//! work is in the `pacer-*` library crates. Errors are printed on one line and give exit code 1;
//! usage errors give clap's exit code 2.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;

// burn's flex backend allocates a fresh buffer for nearly every tensor op; with glibc's malloc,
// buffers above the mmap threshold go back to the OS on free and are faulted in again (zeroed
// pages, TLB shootdowns) on the next op: a quarter of a training step was in the kernel.
// mimalloc keeps them. Measured by `pacer bench --only train` (see docs/PERFORMANCE.md).
#[cfg(feature = "mimalloc")]
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Preference-conditioned terrain costmaps for ground robots (PACER, RA-L 2025).
#[derive(Debug, Parser)]
#[command(name = "pacer", version, about, long_about = None)]
struct Cli {
    /// Log more (repeat for debug output). Logs go to stderr.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    /// Largest width or height, in pixels or cells, of an image or costmap read (BEVs, masks,
    /// patch images, .npy and PGM costmaps); larger inputs are refused before decoding.
    #[arg(long, global = true, value_name = "PX", default_value_t = pacer_core::limits::DEFAULT_MAX_SIDE,
          value_parser = clap::value_parser!(u32).range(1..=65_536))]
    max_image_side: u32,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the shipped model on a held-out view with realistic and inverted preferences.
    Demo(cmd::demo::Args),
    /// Make a costmap from a BEV image (or a camera frame) and a preference context YAML.
    Costmap(cmd::costmap::Args),
    /// Warp a calibrated camera frame into the BEV footprint: bev.png + mask.png.
    Bev(cmd::bev::Args),
    /// Plan an A* path on a costmap (.npy) minimising length + lambda x terrain cost.
    Plan(cmd::plan::Args),
    /// Terrain data engine: splits, worlds, previews, imports.
    #[command(subcommand)]
    Data(cmd::data::DataCommand),
    /// Train PACER in the paper's three phases (checkpoints, resume, metrics, curves).
    Train(cmd::train::Args),
    /// Benchmarks: costmap inference (burn and fast path), training step, A*, renders, warp.
    Bench(cmd::bench::Args),
    /// Navigation benchmark (paper section VI): tier shares, regret, margin ranking error.
    Eval(cmd::eval::Args),
    /// Regenerate the docs' result and performance tables from the committed JSON files.
    Report(cmd::report::Args),
    /// Train a baseline of the paper's evaluation (semantic classifier or STERLING).
    TrainBaseline(cmd::train_baseline::Args),
    /// Serve the preference studio: pick patch pairs in a browser, see the costmap and path.
    Studio(cmd::studio::Args),
}

fn init_logging(verbose: u8) {
    let level = match verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_env("PACER_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
}

fn run(cli: Cli) -> anyhow::Result<()> {
    let limits = pacer_core::InputLimits::with_max_side(cli.max_image_side)?;
    match cli.command {
        Command::Demo(args) => cmd::demo::run(args),
        Command::Costmap(args) => cmd::costmap::run(args, &limits),
        Command::Bev(args) => cmd::bev::run(args, &limits),
        Command::Plan(args) => cmd::plan::run(args, &limits),
        Command::Data(args) => cmd::data::run(args),
        Command::Train(args) => cmd::train::run(args),
        Command::Bench(args) => cmd::bench::run(args),
        Command::Eval(args) => cmd::eval::run(args),
        Command::Report(args) => cmd::report::run(args),
        Command::TrainBaseline(args) => cmd::train_baseline::run(args),
        Command::Studio(args) => {
            purge_freed_memory_at_once();
            cmd::studio::run(args, &limits)
        }
    }
}

/// The whole cause chain on one line, outermost first. Library errors often print their cause
/// in their own message too, so a cause already contained in the line is not repeated.
fn one_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line.replace('\n', " ")
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(cli.verbose);
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// The studio's memory bound (docs/STUDIO.md) is a bound on resident memory under hostile
/// uploads of 8192 x 4096 frames. mimalloc keeps freed memory for 10 ms before it returns it to
/// the OS, and a decode frees and allocates a hundred MiB at a time, so up to 400 MiB
/// of freed memory stayed resident (peak 1017-1081 MiB against 608-640 MiB with no delay). A
/// server that waits on the network between requests loses nothing by purging at once.
#[cfg(feature = "mimalloc")]
fn purge_freed_memory_at_once() {
    // `mi_option_purge_delay`, which the Rust binding does not name: in mimalloc v2 and v3
    // alike it is the entry just before `mi_option_use_numa_nodes` (15 and 16).
    const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t =
        libmimalloc_sys::mi_option_use_numa_nodes - 1;
    // SAFETY: mi_option_set stores an option value; mimalloc reads options at any time.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, 0) }
}

#[cfg(not(feature = "mimalloc"))]
fn purge_freed_memory_at_once() {}
