//! `pacer plan`: A* on a costmap file, printed as a summary or one JSON object, optionally drawn
//! over the costmap's heatmap. The planning itself is `pacer_plan`'s; this module only parses
//! arguments and does the file I/O.

use std::path::PathBuf;

use pacer_core::{Cell, Costmap, InputLimits};
use pacer_plan::{PathStyle, Planner, PlannerConfig, Unknown, DEFAULT_LAMBDA, MAX_WEIGHT};

/// Smallest side, in pixels, of an overlay image: small maps are scaled up (nearest neighbour)
/// so the path and markers stay readable.
const MIN_OVERLAY_PX: u32 = 512;

/// Arguments of `pacer plan`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Costmap: float32 (H, W) .npy, costs in [0, 1], NaN for unknown cells.
    #[arg(long, value_name = "FILE.npy")]
    pub costmap: PathBuf,
    /// Start cell as ROW,COL (row 0 is the top row).
    #[arg(long, value_name = "ROW,COL", value_parser = parse_cell, allow_hyphen_values = true)]
    pub start: Cell,
    /// Goal cell as ROW,COL.
    #[arg(long, value_name = "ROW,COL", value_parser = parse_cell, allow_hyphen_values = true)]
    pub goal: Cell,
    /// Weight of terrain cost against path length: each step costs its length x
    /// (1 + lambda x mean cost of its two cells).
    #[arg(long, value_name = "L", default_value_t = DEFAULT_LAMBDA, value_parser = parse_weight,
          allow_negative_numbers = true)]
    pub lambda: f32,
    /// Let the path cross unknown (NaN) cells at this prior cost; without it they are
    /// impassable.
    #[arg(long, value_name = "C", value_parser = parse_weight, allow_negative_numbers = true)]
    pub unknown_cost: Option<f32>,
    /// Print exactly one JSON object {"cost", "length_cells", "path": [[row, col], ...]}.
    #[arg(long)]
    pub json: bool,
    /// Also write the heatmap with the path drawn over it to this PNG (start green, goal blue).
    #[arg(long, value_name = "OUT.png")]
    pub overlay: Option<PathBuf>,
}

/// Parses `ROW,COL` (spaces around the numbers allowed).
fn parse_cell(s: &str) -> Result<Cell, String> {
    let (r, c) = s
        .split_once(',')
        .ok_or_else(|| format!("expected ROW,COL, got {s:?}"))?;
    let num = |x: &str| {
        x.trim()
            .parse::<usize>()
            .map_err(|e| format!("expected ROW,COL of non-negative integers, got {s:?} ({e})"))
    };
    Ok((num(r)?, num(c)?))
}

/// Parses a weight in `[0, MAX_WEIGHT]`.
pub(crate) fn parse_weight(s: &str) -> Result<f32, String> {
    let x: f32 = s.trim().parse().map_err(|e| format!("{s:?}: {e}"))?;
    if (0.0..=MAX_WEIGHT).contains(&x) {
        Ok(x)
    } else {
        Err(format!("must be a number in [0, {MAX_WEIGHT:e}], got {s}"))
    }
}

/// Runs `pacer plan`.
pub fn run(args: Args, limits: &InputLimits) -> anyhow::Result<()> {
    // Before planning, so a bad overlay name costs nothing.
    if let Some(out) = &args.overlay {
        pacer_core::check_png_name(out).map_err(|e| anyhow::anyhow!("--overlay: {e}"))?;
    }
    // Formatted rather than chained: the core error already names the file, and its I/O
    // source would otherwise be printed a second time on the one error line.
    let map = Costmap::read_npy_limited(&args.costmap, limits)
        .map_err(|e| anyhow::anyhow!("cannot read the costmap: {e}"))?;
    let cfg = PlannerConfig {
        lambda: args.lambda,
        unknown: args.unknown_cost.map_or(Unknown::Impassable, Unknown::Cost),
    };
    let started = std::time::Instant::now();
    let plan = Planner::new(cfg)?.plan(&map, args.start, args.goal)?;
    tracing::info!(
        "planned on {} x {} cells in {:.1} ms",
        map.height(),
        map.width(),
        started.elapsed().as_secs_f64() * 1e3
    );

    if let Some(out) = &args.overlay {
        let mut img = pacer_core::colormap::heatmap_image(&map);
        let side = img.width().min(img.height()).max(1);
        if side < MIN_OVERLAY_PX {
            let k = MIN_OVERLAY_PX.div_ceil(side);
            img = pacer_core::figure::upscale(&img, k);
        }
        pacer_plan::draw_path(
            &mut img,
            (map.height(), map.width()),
            &plan.path,
            &PathStyle::default(),
        );
        pacer_core::write_png(&img, out)
            .map_err(|e| anyhow::anyhow!("cannot write the overlay: {e}"))?;
    }

    if args.json {
        say!("{}", serde_json::to_string(&plan)?);
    } else {
        let unknown = match cfg.unknown {
            Unknown::Impassable => "impassable".to_owned(),
            Unknown::Cost(c) => format!("cost {c}"),
        };
        say!(
            "path of {} cells from ({}, {}) to ({}, {}): length {:.2} cells ({:.2} m), \
             cost {:.4} (lambda {}, unknown cells {unknown})",
            plan.path.len(),
            args.start.0,
            args.start.1,
            args.goal.0,
            args.goal.1,
            plan.length_cells,
            plan.length_cells * f64::from(map.resolution),
            plan.cost,
            cfg.lambda,
        );
        if let Some(out) = &args.overlay {
            say!("overlay: {}", out.display());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_cells_and_rejects_bad_syntax() {
        assert_eq!(parse_cell("3,4"), Ok((3, 4)));
        assert_eq!(parse_cell(" 10 , 0 "), Ok((10, 0)));
        for bad in ["3", "3,", ",4", "-1,2", "a,b", "1,2,3", "1.5,2"] {
            assert!(parse_cell(bad).is_err(), "{bad}");
        }
        assert_eq!(parse_weight("2.5"), Ok(2.5));
        for bad in ["-1", "nan", "inf", "x", "2e6"] {
            assert!(parse_weight(bad).is_err(), "{bad}");
        }
    }
}
