//! What `pacer bench --json` writes ([`BenchReport`]), and the figures measured by other
//! commands that the docs quote beside it ([`MeasuredFile`]: whole-command wall times, the
//! ROS 2 node's and the studio's latencies, each with the command that gave it).
//!
//! Both are read back by [`crate::docs`], which generates the docs' tables from them.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{BenchError, Figure, Result};

/// The JSON file of one `pacer bench` run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BenchReport {
    /// Load averages (1, 5, 15 min) before the first item.
    pub load_before: [f64; 3],
    /// Load averages after the last item.
    pub load_after: [f64; 3],
    /// Whether a `pacer train` shared the machine (the figures are then inflated).
    pub training_running: bool,
    /// The timed model's folder, as given.
    pub model: String,
    /// Trained weights (false: random weights of the default config).
    pub trained_weights: bool,
    /// The CPU's model name (`/proc/cpuinfo`); empty where unknown.
    #[serde(default)]
    pub cpu: String,
    /// Cores the process could use.
    #[serde(default)]
    pub cores: usize,
    /// When the run ended, seconds since the Unix epoch (0: not recorded).
    #[serde(default)]
    pub unix_time: u64,
    /// The measured items.
    pub figures: Vec<Figure>,
}

impl BenchReport {
    /// Reads a report written by `pacer bench --json`.
    pub fn read(path: &Path) -> Result<Self> {
        read_json(path)
    }

    /// The figure named `name`.
    pub fn figure(&self, name: &str) -> Option<&Figure> {
        self.figures.iter().find(|f| f.name == name)
    }

    /// `2026-12-24` from [`Self::unix_time`], or a sentence saying it was not recorded.
    pub fn date(&self) -> String {
        if self.unix_time == 0 {
            "run date not recorded in the file".into()
        } else {
            civil_date(self.unix_time)
        }
    }
}

/// The CPU's model name from `/proc/cpuinfo` (Linux; empty elsewhere).
pub fn cpu_name() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_default()
}

/// A figure that `pacer bench` does not measure, as measured by the command that gives it.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Measured {
    /// Key the docs refer to, e.g. `train/preset-default`.
    pub name: String,
    /// The figure as measured: one number, or a range over repeated runs (`40-47`).
    pub value: String,
    /// Its unit (`s`, `ms`, `GB`, ...).
    pub unit: String,
    /// What else the reader needs to trust it (the spread, what it counts from).
    #[serde(default)]
    pub note: String,
    /// The command that gives it, runnable from the repository root.
    pub command: String,
    /// When, and on what machine state (`2026-12-18, load 1.6-2.1`).
    pub measured: String,
}

/// The committed file of [`Measured`] figures.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MeasuredFile {
    /// The machine all of them were measured on.
    pub machine: String,
    /// The figures.
    pub items: Vec<Measured>,
}

impl MeasuredFile {
    /// Reads the file.
    pub fn read(path: &Path) -> Result<Self> {
        read_json(path)
    }

    /// The item named `name`.
    pub fn item(&self, name: &str) -> Option<&Measured> {
        self.items.iter().find(|m| m.name == name)
    }
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| BenchError::Other(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| BenchError::Other(format!("{}: {e}", path.display())))
}

/// `YYYY-MM-DD` (UTC) of a Unix time: the proleptic Gregorian calendar from the day count
/// (H. Hinnant's `civil_from_days`).
pub fn civil_date(unix: u64) -> String {
    let z = (unix / 86_400) as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_date_matches_known_days() {
        assert_eq!(civil_date(0), "1970-01-01");
        // 2000-02-29 12:00 UTC (a leap day of a century year divisible by 400).
        assert_eq!(civil_date(951_825_600), "2000-02-29");
        // 2026-12-24 01:00 UTC.
        assert_eq!(civil_date(1_798_074_000), "2026-12-24");
        assert_eq!(civil_date(1_798_070_399), "2026-12-23");
    }
}
