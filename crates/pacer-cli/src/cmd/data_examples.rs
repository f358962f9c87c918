//! `pacer data preview` and `pacer data import`.

/// Arguments of `pacer data preview`.
#[derive(Debug, clap::Args)]
pub struct PreviewArgs {}

/// Arguments of `pacer data import`.
#[derive(Debug, clap::Args)]
pub struct ImportArgs {}

/// Runs `pacer data preview`.
pub fn run_preview(_a: PreviewArgs) -> anyhow::Result<()> {
    anyhow::bail!("pacer data preview is being written")
}

/// Runs `pacer data import`.
pub fn run_import(_a: ImportArgs) -> anyhow::Result<()> {
    anyhow::bail!("pacer data import is being written")
}
