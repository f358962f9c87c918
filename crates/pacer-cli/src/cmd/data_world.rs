//! `pacer data splits` and `pacer data world`.

/// Arguments of `pacer data splits`.
#[derive(Debug, clap::Args)]
pub struct SplitsArgs {}

/// Arguments of `pacer data world`.
#[derive(Debug, clap::Args)]
pub struct WorldArgs {}

/// Runs `pacer data splits`.
pub fn run_splits(_a: SplitsArgs) -> anyhow::Result<()> {
    anyhow::bail!("pacer data splits is being written")
}

/// Runs `pacer data world`.
pub fn run_world(_a: WorldArgs) -> anyhow::Result<()> {
    anyhow::bail!("pacer data world is being written")
}
