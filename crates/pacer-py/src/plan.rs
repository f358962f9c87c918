//! `pacer.plan` (A* of `pacer_plan`, as `pacer plan`), `pacer.to_nav2` and
//! `pacer.read_costmap` (the files of `pacer costmap`, through `pacer_core::costmap_io`).

use std::path::PathBuf;

use numpy::{PyArray2, PyArrayMethods};
use pacer_core::costmap::DEFAULT_RESOLUTION;
use pacer_core::costmap_io::{OccupancyScale, NAV2_DEFAULT_MAX_VALUE};
use pacer_core::{Cell, Costmap};
use pacer_plan::{Planner, PlannerConfig, Unknown, MAX_WEIGHT};
use pyo3::prelude::*;

use crate::arrays::{costmap_arg, costmap_array, describe, finite};
use crate::errors::{arg_err, err};

/// An A* path: `cells` (an `(N, 2)` int64 array of (row, col), start and goal included),
/// `cost` (the planner's objective) and `length` (in cells; diagonal steps count sqrt 2).
#[pyclass(frozen, module = "pacer")]
pub struct Path {
    cells: Vec<Cell>,
    /// The objective value of the path: each step costs its length x (1 + lam x mean cost of
    /// its two cells).
    #[pyo3(get)]
    cost: f64,
    /// Length in cells (straight steps 1, diagonal sqrt 2).
    #[pyo3(get)]
    length: f64,
}

#[pymethods]
impl Path {
    /// `(N, 2)` int64 array of (row, col) cells from start to goal.
    #[getter]
    fn cells<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let flat: Vec<i64> = self
            .cells
            .iter()
            .flat_map(|&(r, c)| [r as i64, c as i64])
            .collect();
        numpy::PyArray1::from_vec(py, flat).reshape([self.cells.len(), 2])
    }

    fn __len__(&self) -> usize {
        self.cells.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Path({} cells, length {:.2}, cost {:.4})",
            self.cells.len(),
            self.length,
            self.cost
        )
    }
}

/// A `(row, col)` argument of non-negative integers.
fn cell_arg(arg: &str, obj: &Bound<'_, PyAny>) -> PyResult<Cell> {
    let bad = || {
        arg_err(
            arg,
            format!(
                "expected (row, col) of non-negative integers, got {}",
                obj.repr()
                    .map(|r| r.to_string())
                    .unwrap_or_else(|_| describe(obj))
            ),
        )
    };
    let (r, c): (i64, i64) = obj.extract().map_err(|_| bad())?;
    match (usize::try_from(r), usize::try_from(c)) {
        (Ok(r), Ok(c)) => Ok((r, c)),
        _ => Err(bad()),
    }
}

/// A planner weight in `[0, MAX_WEIGHT]` (the CLI's rule for --lambda and --unknown-cost).
fn weight_arg(arg: &str, x: f64) -> PyResult<f32> {
    if (0.0..=f64::from(MAX_WEIGHT)).contains(&x) {
        Ok(x as f32)
    } else {
        Err(arg_err(
            arg,
            format!("must be a number in [0, {MAX_WEIGHT:e}], got {x}"),
        ))
    }
}

/// A* from `start` to `goal` (`(row, col)`, row 0 the top row) on `costmap` (float32
/// `(H, W)`, costs in [0, 1], NaN unknown), as `pacer plan`: each step costs its length x
/// (1 + lam x mean cost of its two cells); unknown cells are impassable unless
/// `unknown_cost` gives them a cost. Returns a `Path`; raises `PacerError` when the goal is
/// unreachable or an argument is bad.
#[pyfunction]
#[pyo3(signature = (costmap, start, goal, lam=pacer_plan::DEFAULT_LAMBDA as f64, unknown_cost=None))]
pub fn plan(
    py: Python<'_>,
    costmap: &Bound<'_, PyAny>,
    start: &Bound<'_, PyAny>,
    goal: &Bound<'_, PyAny>,
    lam: f64,
    unknown_cost: Option<f64>,
) -> PyResult<Path> {
    let map = costmap_arg("costmap", costmap, DEFAULT_RESOLUTION)?;
    let (start, goal) = (cell_arg("start", start)?, cell_arg("goal", goal)?);
    let cfg = PlannerConfig {
        lambda: weight_arg("lam", lam)?,
        unknown: match unknown_cost {
            None => Unknown::Impassable,
            Some(c) => Unknown::Cost(weight_arg("unknown_cost", c)?),
        },
    };
    let plan = py
        .allow_threads(|| Planner::new(cfg)?.plan(&map, start, goal))
        .map_err(|e| err(e.to_string()))?;
    Ok(Path {
        cells: plan.path,
        cost: plan.cost,
        length: plan.length_cells,
    })
}

/// Writes `costmap` (float32 `(H, W)`, NaN unknown) as Nav2's map_server pair
/// `{path_prefix}.yaml` + `{path_prefix}.pgm`, the files `pacer costmap` writes: cost c is the
/// PGM value round(max_value x c), unknown 255; costs above `lethal_above` are written 100
/// (lethal). `resolution` is metres per cell. Both files are written atomically, as one set.
/// Returns the two paths.
#[pyfunction]
#[pyo3(signature = (costmap, path_prefix, max_value=NAV2_DEFAULT_MAX_VALUE, lethal_above=None, resolution=DEFAULT_RESOLUTION as f64))]
pub fn to_nav2(
    py: Python<'_>,
    costmap: &Bound<'_, PyAny>,
    path_prefix: PathBuf,
    max_value: u8,
    lethal_above: Option<f64>,
    resolution: f64,
) -> PyResult<(PathBuf, PathBuf)> {
    let resolution = finite("resolution", resolution)?;
    if resolution <= 0.0 {
        return Err(arg_err(
            "resolution",
            format!("must be positive, got {resolution}"),
        ));
    }
    let lethal = lethal_above
        .map(|x| finite("lethal_above", x).map(|x| x as f32))
        .transpose()?;
    let scale = OccupancyScale::new(max_value, lethal)
        .map_err(|e| arg_err("max_value / lethal_above", e))?;
    let map = costmap_arg("costmap", costmap, resolution as f32)?;
    let stem = path_prefix
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .filter(|s| !s.is_empty())
        .ok_or_else(|| arg_err("path_prefix", "must end in a file name"))?;
    let yaml = path_prefix.with_file_name(format!("{stem}.yaml"));
    let pgm = path_prefix.with_file_name(format!("{stem}.pgm"));
    py.allow_threads(|| -> Result<(), pacer_core::CoreError> {
        let (yaml_bytes, pgm_bytes) = map.nav2_bytes_with(&format!("{stem}.pgm"), &scale)?;
        pacer_core::atomic::atomic_write_set(&[
            (pgm.clone(), pgm_bytes),
            (yaml.clone(), yaml_bytes),
        ])
    })
    .map_err(|e| err(e.to_string()))?;
    Ok((yaml, pgm))
}

/// Reads a costmap file as `pacer plan` does: a float32 `.npy` (NaN unknown), or a Nav2
/// `.yaml` (with its `.pgm`) as `pacer costmap` writes them. Returns float32 `(H, W)`, NaN
/// where unknown.
#[pyfunction]
pub fn read_costmap<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let is_yaml = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("yaml") || e.eq_ignore_ascii_case("yml"));
    let map = py
        .allow_threads(|| {
            if is_yaml {
                Costmap::read_nav2(&path)
            } else {
                Costmap::read_npy(&path)
            }
        })
        .map_err(|e| err(format!("cannot read the costmap: {e}")))?;
    Ok(costmap_array(py, &map))
}
