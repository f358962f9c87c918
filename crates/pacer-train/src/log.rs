//! The metrics log (`metrics.csv`) and its picture (`curves.png`).
//!
//! The CSV is rewritten whole (atomically) at each validation rather than appended, so a kill
//! mid-write never leaves a torn line, and a resumed run first drops rows newer than the
//! checkpoint it resumes from (they belong to the lost tail of the killed run).

use std::path::Path;

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};

/// One row of `metrics.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    /// Global step (after this many optimiser steps).
    pub step: u64,
    /// Phase number 1..=3.
    pub phase: u32,
    /// Mean training loss since the previous row.
    pub train_loss: f64,
    /// Validation BCE over all held-out datasets.
    pub val_bce: f64,
    /// Validation margin ranking error.
    pub val_mre: f64,
    /// Validation NC1 equivalence error.
    pub val_nc1: f64,
    /// Learning rate at this step.
    pub lr: f64,
    /// Training examples per second since the previous row.
    pub examples_per_s: f64,
    /// Wall time of the run so far, seconds (summed over resumed sessions).
    pub wall_s: f64,
}

const HEADER: &str = "step,phase,train_loss,val_bce,val_mre,val_nc1,lr,examples_per_s,wall_s";

/// Serialises rows as CSV text.
pub fn to_csv(rows: &[MetricsRow]) -> String {
    let mut s = String::from(HEADER);
    s.push('\n');
    for r in rows {
        s.push_str(&format!(
            "{},{},{:.6},{:.6},{:.6},{:.6},{:.3e},{:.2},{:.1}\n",
            r.step,
            r.phase,
            r.train_loss,
            r.val_bce,
            r.val_mre,
            r.val_nc1,
            r.lr,
            r.examples_per_s,
            r.wall_s
        ));
    }
    s
}

/// Parses CSV text written by [`to_csv`].
pub fn from_csv(text: &str, path: &Path) -> Result<Vec<MetricsRow>> {
    let bad = |line: usize, p: String| TrainError::Config {
        path: path.into(),
        problem: format!("line {line}: {p}"),
    };
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 9 {
            return Err(bad(i + 1, format!("{} fields, expected 9", f.len())));
        }
        let num = |k: usize| f[k].parse::<f64>().map_err(|e| bad(i + 1, e.to_string()));
        rows.push(MetricsRow {
            step: f[0].parse().map_err(|_| bad(i + 1, "bad step".into()))?,
            phase: f[1].parse().map_err(|_| bad(i + 1, "bad phase".into()))?,
            train_loss: num(2)?,
            val_bce: num(3)?,
            val_mre: num(4)?,
            val_nc1: num(5)?,
            lr: num(6)?,
            examples_per_s: num(7)?,
            wall_s: num(8)?,
        });
    }
    Ok(rows)
}

/// Reads `metrics.csv` if it exists.
pub fn read_rows(path: &Path) -> Result<Vec<MetricsRow>> {
    match std::fs::read_to_string(path) {
        Ok(text) => from_csv(&text, path),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(pacer_core::CoreError::io(path, e).into()),
    }
}

/// Writes `metrics.csv` atomically.
pub fn write_rows(path: &Path, rows: &[MetricsRow]) -> Result<()> {
    Ok(pacer_core::atomic_write(path, to_csv(rows).as_bytes())?)
}

/// Draws training loss, validation BCE and validation MRE against the step, with phase
/// boundaries, into a PNG (atomically).
pub fn plot_curves(path: &Path, rows: &[MetricsRow]) -> Result<()> {
    pacer_core::figure::register_font();
    let (w, h) = (1000u32, 420u32);
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw(&root, rows).map_err(|e| TrainError::Config {
            path: path.into(),
            problem: format!("plotting failed: {e}"),
        })?;
        root.present().map_err(|e| TrainError::Config {
            path: path.into(),
            problem: format!("plotting failed: {e}"),
        })?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| TrainError::Config {
        path: path.into(),
        problem: "plot buffer has the wrong size".into(),
    })?;
    Ok(pacer_core::write_png(&img, path)?)
}

type DrawResult = std::result::Result<(), Box<dyn std::error::Error>>;

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    rows: &[MetricsRow],
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let (left, right) = root.split_horizontally(500);
    let max_step = rows.iter().map(|r| r.step).max().unwrap_or(1).max(1) as f64;
    let max_loss = rows
        .iter()
        .flat_map(|r| [r.train_loss, r.val_bce])
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max)
        .max(1e-3);
    let mut c = ChartBuilder::on(&left)
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0f64..max_step, 0f64..max_loss * 1.05)?;
    c.configure_mesh().x_desc("step").y_desc("BCE").draw()?;
    c.draw_series(LineSeries::new(
        rows.iter()
            .filter(|r| r.train_loss.is_finite())
            .map(|r| (r.step as f64, r.train_loss)),
        &BLUE,
    ))?
    .label("train loss")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLUE));
    c.draw_series(LineSeries::new(
        rows.iter().map(|r| (r.step as f64, r.val_bce)),
        &RED,
    ))?
    .label("val BCE")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], RED));
    c.configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()?;

    let max_mre = rows
        .iter()
        .map(|r| r.val_mre.max(r.val_nc1))
        .fold(0.0f64, f64::max)
        .max(1e-3);
    let mut c2 = ChartBuilder::on(&right)
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0f64..max_step, 0f64..max_mre * 1.05)?;
    c2.configure_mesh().x_desc("step").y_desc("error").draw()?;
    c2.draw_series(LineSeries::new(
        rows.iter().map(|r| (r.step as f64, r.val_mre)),
        &MAGENTA,
    ))?
    .label("val margin ranking error")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], MAGENTA));
    c2.draw_series(LineSeries::new(
        rows.iter().map(|r| (r.step as f64, r.val_nc1)),
        &GREEN,
    ))?
    .label("val NC1 error")
    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], GREEN));
    c2.configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE)
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(step: u64) -> MetricsRow {
        MetricsRow {
            step,
            phase: 1,
            train_loss: 0.5,
            val_bce: 0.25,
            val_mre: 0.125,
            val_nc1: 0.0625,
            lr: 1e-3,
            examples_per_s: 12.5,
            wall_s: 3.0,
        }
    }

    #[test]
    fn csv_round_trip_and_plot() {
        let dir = tempfile::tempdir().unwrap();
        let rows = vec![row(10), row(20)];
        let p = dir.path().join("metrics.csv");
        write_rows(&p, &rows).unwrap();
        assert_eq!(read_rows(&p).unwrap(), rows);
        assert!(read_rows(&dir.path().join("none.csv")).unwrap().is_empty());
        let png = dir.path().join("curves.png");
        plot_curves(&png, &rows).unwrap();
        assert_eq!(image::open(&png).unwrap().width(), 1000);
        std::fs::write(&p, "h\n1,2\n").unwrap();
        assert!(read_rows(&p).unwrap_err().to_string().contains("line 2"));
    }
}
