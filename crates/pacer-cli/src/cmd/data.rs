//! `pacer data ...`: the terrain data engine.

/// Subcommands of `pacer data`.
#[derive(Debug, clap::Subcommand)]
pub enum DataCommand {
    /// Print the versioned train/test split of the terrain textures.
    Splits,
}

/// Runs a `pacer data` subcommand.
pub fn run(cmd: DataCommand) -> anyhow::Result<()> {
    match cmd {
        DataCommand::Splits => anyhow::bail!("pacer data splits is being written"),
    }
}
