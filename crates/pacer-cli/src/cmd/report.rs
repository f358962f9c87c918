//! `pacer report`: regenerates the docs' result and performance tables from the committed
//! JSON files (`pacer_bench::docs`), or with `--check` says which docs are stale.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};

/// Arguments of `pacer report`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The repository root: the README, `docs/` and the JSON files the tables name.
    #[arg(long, default_value = ".")]
    root: PathBuf,
    /// Change nothing; fail, naming them, if some docs' tables differ from their JSON.
    #[arg(long)]
    check: bool,
}

/// Runs `pacer report`.
pub fn run(args: Args) -> Result<()> {
    let files = pacer_bench::docs::doc_files(&args.root)?;
    let mut changed = Vec::new();
    for path in files {
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let fresh = pacer_bench::docs::refresh(&text, &args.root)
            .with_context(|| path.display().to_string())?;
        if fresh == text {
            continue;
        }
        if !args.check {
            pacer_core::atomic::atomic_write(&path, fresh.as_bytes())
                .with_context(|| format!("writing {}", path.display()))?;
        }
        changed.push(path);
    }
    let names: Vec<String> = changed.iter().map(|p| p.display().to_string()).collect();
    match (args.check, names.is_empty()) {
        (_, true) => say!("every generated table matches its JSON"),
        (true, false) => bail!(
            "stale generated tables in {} (run `pacer report` to regenerate them)",
            names.join(", ")
        ),
        (false, false) => say!("regenerated the tables of {}", names.join(", ")),
    }
    Ok(())
}
