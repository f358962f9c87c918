//! The CLI's bad-input table (issue #13): for each class of bad input, the command, the exit
//! code it must give and a substring its one-line error must contain. Every error path of every
//! subcommand appears here at least once; a case that panics (exit 101), aborts (a signal) or
//! succeeds fails its table.
//!
//! Each submodule builds its fixtures in a temp dir and hands a table to [`run_table`], which
//! runs every row and reports all the rows that failed, not only the first.

use std::path::{Path, PathBuf};
use std::process::Output;

mod camera;
mod core_cases;
pub(crate) mod train_data;
mod weights;

/// One row of a table.
pub struct Case {
    /// What the row guards (printed when it fails).
    pub name: &'static str,
    /// Arguments after `pacer`.
    pub args: Vec<String>,
    /// Expected exit code: 1 for a runtime error, 2 for a usage error.
    pub code: i32,
    /// Substrings the error output must contain (all of them).
    pub needles: Vec<String>,
}

impl Case {
    /// A row; `args` are joined as given, `needles` all have to appear on stderr.
    pub fn new(name: &'static str, args: &[&str], code: i32, needles: &[&str]) -> Case {
        Case {
            name,
            args: args.iter().map(|s| s.to_string()).collect(),
            code,
            needles: needles.iter().map(|s| s.to_string()).collect(),
        }
    }
}

/// Runs `pacer ARGS` with stdout and stderr captured.
pub fn run_pacer(args: &[String]) -> Output {
    assert_cmd::Command::cargo_bin("pacer")
        .unwrap()
        .args(args)
        .env_remove("PACER_LOG")
        .output()
        .unwrap()
}

/// Runs every row; panics with the list of failed rows.
pub fn run_table(cases: &[Case]) {
    let mut failed = Vec::new();
    for c in cases {
        let out = run_pacer(&c.args);
        let err = String::from_utf8_lossy(&out.stderr);
        // The error itself is the last line; warnings may come before it.
        let last = err.lines().last().unwrap_or("");
        let problems: Vec<String> = [
            (out.status.code() != Some(c.code))
                .then(|| format!("exit {:?}, expected {}", out.status.code(), c.code)),
            (c.code == 1 && !last.starts_with("error: "))
                .then(|| "the last stderr line is not `error: ...`".to_owned()),
            c.needles
                .iter()
                .find(|n| !err.contains(n.as_str()))
                .map(|n| format!("missing {n:?}")),
        ]
        .into_iter()
        .flatten()
        .collect();
        if !problems.is_empty() {
            failed.push(format!(
                "{}: {} (pacer {})\n  stderr: {}",
                c.name,
                problems.join("; "),
                c.args.join(" "),
                err.trim_end().replace('\n', "\n          ")
            ));
        }
    }
    assert!(
        failed.is_empty(),
        "{} of {} rows failed:\n{}",
        failed.len(),
        cases.len(),
        failed.join("\n")
    );
}

/// `p` as a string argument.
pub fn arg(p: &Path) -> String {
    p.display().to_string()
}

/// A PNG whose header claims `w x h` but that holds one pixel: a forged header or a
/// decompression bomb, as far as a reader can tell before decoding. The IHDR chunk's CRC is
/// recomputed so the decoder gets past the checksum.
pub fn png_claiming(w: u32, h: u32) -> Vec<u8> {
    let mut buf = Vec::new();
    image::RgbImage::new(1, 1)
        .write_to(&mut std::io::Cursor::new(&mut buf), image::ImageFormat::Png)
        .unwrap();
    buf[16..20].copy_from_slice(&w.to_be_bytes());
    buf[20..24].copy_from_slice(&h.to_be_bytes());
    let crc = crc32fast::hash(&buf[12..29]);
    buf[29..33].copy_from_slice(&crc.to_be_bytes());
    buf
}

/// The shipped example costmap.
pub fn example_costmap() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/costmap.npy")
}
