//! `pacer studio`: serves the preference studio page (see docs/STUDIO.md).

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;

use anyhow::Context;
use pacer_core::InputLimits;
use pacer_studio::{Studio, StudioConfig};

/// Arguments of `pacer studio`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Port to listen on (0: any free port).
    #[arg(long, default_value_t = 8080)]
    pub port: u16,
    /// Address to listen on. Anything but a loopback address lets other machines use the
    /// studio, so it warns.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: IpAddr,
    /// Model directory (config.json + model.safetensors); default: the shipped weights.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Terrain library for the gallery and the views from generated worlds; default: the
    /// shipped `data/terrain`.
    #[arg(long)]
    pub terrain: Option<PathBuf>,
    /// A folder of `pacer data world` outputs (one sub-folder each) that map mode offers.
    #[arg(long, value_name = "DIR")]
    pub worlds: Option<PathBuf>,
    /// Largest request body (uploads, imported contexts), in MiB.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub max_body_mib: u32,
}

/// Runs `pacer studio` until interrupted.
pub fn run(args: Args, limits: &InputLimits) -> anyhow::Result<()> {
    let shipped = StudioConfig::shipped();
    let cfg = StudioConfig {
        model: args.model.unwrap_or(shipped.model),
        terrain: Some(
            args.terrain
                .unwrap_or_else(pacer_core::terrain::bundled_terrain_dir),
        ),
        worlds: args.worlds,
        limits: *limits,
        max_body: (args.max_body_mib as usize) << 20,
        threads: shipped.threads,
    };
    if let Some(w) = &cfg.worlds {
        if !w.is_dir() {
            anyhow::bail!("{}: --worlds is not a folder", w.display());
        }
    }
    let studio = Studio::load(&cfg)?;
    let addr = SocketAddr::new(args.host, args.port);
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("cannot start the server's runtime")?;
    rt.block_on(pacer_studio::serve(studio, addr, |bound| {
        use std::io::Write as _;
        // Not `say!`, which returns early: a closed stdout must not stop the server.
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "pacer studio: open http://{bound}/ (Ctrl-C to stop)");
        let _ = out.flush();
    }))?;
    Ok(())
}
