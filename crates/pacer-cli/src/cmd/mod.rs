//! One module per subcommand.
//!
//! Commands print through [`say!`] and [`say_inline!`], never `println!`: `println!` panics
//! when stdout fails (`pacer plan ... > /dev/full`), and a closed pipe (`pacer data splits |
//! head`) should end the command quietly rather than as an error.

/// `println!` that returns an error naming stdout when it cannot be written, and ends the
/// process quietly (exit 0) when stdout is a closed pipe.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let mut out = std::io::stdout().lock();
        if let Err(e) = writeln!(out, $($t)*).and_then(|()| out.flush()) {
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                std::process::exit(0);
            }
            return Err(anyhow::anyhow!("cannot write to stdout: {e}"));
        }
    }};
}

/// [`say!`] without the newline (`print!`).
macro_rules! say_inline {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let mut out = std::io::stdout().lock();
        if let Err(e) = write!(out, $($t)*).and_then(|()| out.flush()) {
            if e.kind() == std::io::ErrorKind::BrokenPipe {
                std::process::exit(0);
            }
            return Err(anyhow::anyhow!("cannot write to stdout: {e}"));
        }
    }};
}

pub mod bench;
pub mod costmap;
pub mod data;
pub mod data_examples;
pub mod data_world;
pub mod demo;
pub mod eval;
pub mod plan;
pub mod train;
pub mod train_baseline;

/// Checks, before any long work, that files can be written in `dir` (creating it): a run
/// that would only fail at its end, after minutes of training, fails now and names the folder.
pub fn check_writable_dir(dir: &std::path::Path, flag: &str) -> anyhow::Result<()> {
    let fail = |e: &dyn std::fmt::Display| {
        anyhow::anyhow!("{}: {flag} cannot be written: {e}", dir.display())
    };
    std::fs::create_dir_all(dir).map_err(|e| fail(&e))?;
    let probe = dir.join(format!(".pacer-probe-{}", std::process::id()));
    std::fs::write(&probe, b"").map_err(|e| fail(&e))?;
    std::fs::remove_file(&probe).map_err(|e| fail(&e))
}

/// `--inference`: which implementation of the network makes the costmaps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum InferenceArg {
    /// Folded, GEMM-based CPU path (same costmaps to 1e-4).
    Fast,
    /// The burn network.
    Burn,
}

impl From<InferenceArg> for pacer_model::Inference {
    fn from(a: InferenceArg) -> Self {
        match a {
            InferenceArg::Fast => pacer_model::Inference::Fast,
            InferenceArg::Burn => pacer_model::Inference::Burn,
        }
    }
}
