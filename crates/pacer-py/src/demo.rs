//! `pacer.demo_view`: the held-out view, realistic context and endpoints of `pacer demo`
//! (`pacer_data::demo`), so a Python user draws the README's demo figure from the same data.

use std::path::PathBuf;

use numpy::{PyArray2, PyArray3};
use pacer_core::terrain::bundled_terrain_dir;
use pacer_core::{PreferenceContext, PreferencePair, TerrainLibrary};
use pacer_data::demo::{bev_endpoints, demo_example, DemoScene};
use pyo3::prelude::*;

use crate::arrays::{plane_array, rgb_array};
use crate::errors::err;
use crate::model::Context;

/// The view `pacer demo --seed S` shows: `rgb` `(128, 256, 3)` uint8, `mask` `(128, 256)`
/// bool, `labels` `(128, 256)` uint16 (indices into `terrains`), the realistic `context` (its
/// `inverted()` is the demo's other side), and the `start` and `goal` cells `(row, col)` the
/// demo plans between.
#[pyclass(frozen, module = "pacer")]
pub struct DemoView {
    #[pyo3(get)]
    rgb: Py<PyArray3<u8>>,
    #[pyo3(get)]
    mask: Py<PyArray2<bool>>,
    #[pyo3(get)]
    labels: Py<PyArray2<u16>>,
    #[pyo3(get)]
    terrains: Vec<String>,
    #[pyo3(get)]
    context: Py<Context>,
    #[pyo3(get)]
    start: (usize, usize),
    #[pyo3(get)]
    goal: (usize, usize),
}

#[pymethods]
impl DemoView {
    fn __repr__(&self) -> String {
        format!(
            "DemoView(terrains={:?}, start={:?}, goal={:?})",
            self.terrains, self.start, self.goal
        )
    }
}

/// The held-out campus view and realistic context of `pacer demo --seed seed`; `terrain`: a
/// terrain folder (default: the shipped data/terrain, as the CLI).
#[pyfunction]
#[pyo3(signature = (seed=0, terrain=None))]
pub fn demo_view(py: Python<'_>, seed: u64, terrain: Option<PathBuf>) -> PyResult<DemoView> {
    let dir = terrain.unwrap_or_else(bundled_terrain_dir);
    let scene = DemoScene {
        seed,
        ..DemoScene::default()
    };
    let ex = py
        .allow_threads(|| -> Result<_, String> {
            let lib = TerrainLibrary::load(&dir)
                .map_err(|e| format!("loading terrain from {}: {e}", dir.display()))?;
            demo_example(&lib, &scene).map_err(|e| format!("the demo view of seed {seed}: {e}"))
        })
        .map_err(err)?;
    // The engine's patches carry no names; the example knows each pair's terrains.
    let named = ex
        .context
        .pairs()
        .iter()
        .zip(&ex.pairs)
        .map(|(p, (a, b))| PreferencePair {
            preferred: p.preferred.clone().with_terrain(a),
            other: p.other.clone().with_terrain(b),
        })
        .collect();
    let context = PreferenceContext::new(named).map_err(|e| err(e.to_string()))?;
    let (w, h) = ex.dimensions();
    let dims = (h as usize, w as usize);
    let (start, goal) = bev_endpoints(&ex.valid, dims.0, dims.1).ok_or_else(|| {
        err(format!(
            "the demo view of seed {seed} has no valid start or goal"
        ))
    })?;
    Ok(DemoView {
        rgb: rgb_array(py, &ex.bev).unbind(),
        mask: plane_array(py, dims, ex.valid.clone()).unbind(),
        labels: plane_array(py, dims, ex.labels.clone()).unbind(),
        terrains: ex.terrains.clone(),
        context: Py::new(py, Context::from_inner(context))?,
        start,
        goal,
    })
}
