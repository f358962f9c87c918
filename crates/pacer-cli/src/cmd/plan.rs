//! `pacer plan`: A* on a costmap file.

/// Arguments of `pacer plan`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs `pacer plan`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("pacer plan is being written")
}
