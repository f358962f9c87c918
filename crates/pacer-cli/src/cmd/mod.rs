//! One module per subcommand.
//!
//! Commands print through [`say!`] and [`say_inline!`], never `println!`: `println!` panics
//! when stdout fails (`pacer plan ... > /dev/full`), and a closed pipe (`pacer data splits |
//! head`) should end the command quietly rather than as an error.

/// `println!` that returns an error naming stdout when it cannot be written, and ends the
/// process quietly (exit 0) when stdout is a closed pipe; see [`write_stdout`].
macro_rules! say {
    ($($t:tt)*) => {
        $crate::cmd::write_stdout(format_args!("{}\n", format_args!($($t)*)))?
    };
}

/// [`say!`] without the newline (`print!`).
macro_rules! say_inline {
    ($($t:tt)*) => {
        $crate::cmd::write_stdout(format_args!($($t)*))?
    };
}

/// Writes to stdout and flushes: an error names stdout, a closed pipe ends the process with
/// exit 0 (`pacer data splits | head` is not a failure).
pub fn write_stdout(text: std::fmt::Arguments<'_>) -> anyhow::Result<()> {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    match out.write_fmt(text).and_then(|()| out.flush()) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        Err(e) => Err(anyhow::anyhow!("cannot write to stdout: {e}")),
    }
}

pub mod bar;
pub mod bench;
pub mod bev;
pub mod costmap;
pub mod data;
pub mod data_examples;
pub mod data_world;
pub mod demo;
pub mod eval;
pub mod plan;
pub mod report;
pub mod studio;
pub mod train;
pub mod train_baseline;

/// Creates `dir` and checks that a file can be written in it (a probe file is written and
/// removed): commands call it before long work, so a run that would only fail at its end fails
/// at once.
pub fn writable_dir(dir: &std::path::Path) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let probe = dir.join(format!(".pacer-probe-{}", std::process::id()));
    std::fs::write(&probe, b"")?;
    std::fs::remove_file(&probe)
}

/// [`writable_dir`] for an output folder given by `flag`, as an error naming the folder.
pub fn check_writable_dir(dir: &std::path::Path, flag: &str) -> anyhow::Result<()> {
    writable_dir(dir)
        .map_err(|e| anyhow::anyhow!("{}: {flag} cannot be written: {e}", dir.display()))
}
