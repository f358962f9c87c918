//! The `pacer` Python module: the library crates' costmaps, planner, Nav2 files, worlds and
//! camera warp, with NumPy arrays in and out. This crate owns only the Python boundary:
//! argument checks that name the argument, conversions between arrays and the library's
//! types, the GIL released around every heavy call, and library warnings turned into
//! Python `warnings`. The logic is the library crates', called as the CLI calls it.

use pyo3::prelude::*;

mod arrays;
mod demo;
mod errors;
mod model;
mod plan;
mod world;

pub use errors::PacerError;

/// pacer: preference-conditioned terrain costmaps for ground robots.
///
/// A BEV image of the ground plus a preference context (pairs of terrain patches, "the first
/// is preferred to the second") gives a per-cell cost in [0, 1]; `plan` runs A* on it and
/// `to_nav2` writes it for Nav2. Every error pacer reports is a `pacer.PacerError`, a
/// `ValueError`.
#[pymodule]
#[pyo3(name = "pacer")]
fn pacer_py(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("PacerError", m.py().get_type::<PacerError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<model::Model>()?;
    m.add_class::<model::Context>()?;
    m.add_class::<model::EncodedContext>()?;
    m.add_class::<plan::Path>()?;
    m.add_class::<world::World>()?;
    m.add_class::<world::Bev>()?;
    m.add_class::<demo::DemoView>()?;
    m.add_function(wrap_pyfunction!(plan::plan, m)?)?;
    m.add_function(wrap_pyfunction!(plan::to_nav2, m)?)?;
    m.add_function(wrap_pyfunction!(plan::read_costmap, m)?)?;
    m.add_function(wrap_pyfunction!(world::bev, m)?)?;
    m.add_function(wrap_pyfunction!(demo::demo_view, m)?)?;
    Ok(())
}
