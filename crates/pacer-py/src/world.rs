//! `pacer.World` (the data engine's worlds and BEV views, `pacer_data`), `pacer.Bev` and
//! `pacer.bev` (a calibrated camera frame warped into the BEV footprint, as `pacer bev`).

use std::path::PathBuf;
use std::sync::Arc;

use numpy::{PyArray2, PyArray3};
use pacer_core::terrain::bundled_terrain_dir;
use pacer_core::TerrainLibrary;
use pacer_data::camera::{Camera, GroundWarp};
use pacer_data::footprint::Footprint;
use pacer_data::layout::MAX_WORLD_SIDE;
use pacer_data::{BevCamera, BevRenderer, Pose, Split, TerrainSplits, WorldConfig, WorldStyle};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::SeedableRng;

use crate::arrays::{finite, plane_array, rgb_arg, rgb_array};
use crate::errors::{arg_err, collect_warnings, err, warn_all};

/// A BEV view: `rgb` `(H, W, 3)` uint8, `mask` `(H, W)` bool (True = seen), and, for a view
/// of a `World`, `labels` `(H, W)` uint16 (the world's label per cell; see `World.legend`),
/// else None. Row 0 is the far edge; the last row is just in front of the robot.
#[pyclass(frozen, module = "pacer")]
pub struct Bev {
    #[pyo3(get)]
    rgb: Py<PyArray3<u8>>,
    #[pyo3(get)]
    mask: Py<PyArray2<bool>>,
    #[pyo3(get)]
    labels: Option<Py<PyArray2<u16>>>,
}

#[pymethods]
impl Bev {
    fn __repr__(&self, py: Python<'_>) -> String {
        let shape = numpy::PyUntypedArrayMethods::shape(self.rgb.bind(py)).to_vec();
        format!(
            "Bev({} x {}, labels={})",
            shape[1],
            shape[0],
            self.labels.is_some()
        )
    }
}

/// A generated world of real terrain textures with exact labels (the data engine's).
///
/// `World.generate(style, seed, size)`: `style` "campus" or "novel", `size` (width, height)
/// in pixels (16..=8192 each) or one int for a square; same arguments, same world.
#[pyclass(frozen, module = "pacer")]
pub struct World {
    world: Arc<pacer_data::World>,
    renderer: Arc<BevRenderer>,
}

fn size_arg(obj: &Bound<'_, PyAny>) -> PyResult<(usize, usize)> {
    let (w, h) = if let Ok(n) = obj.extract::<i64>() {
        (n, n)
    } else {
        obj.extract::<(i64, i64)>().map_err(|_| {
            arg_err(
                "size",
                "expected (width, height) in pixels, or one int for a square",
            )
        })?
    };
    let side = |n: i64| {
        usize::try_from(n)
            .ok()
            .filter(|n| (16..=MAX_WORLD_SIDE).contains(n))
            .ok_or_else(|| {
                arg_err(
                    "size",
                    format!("each side must be 16..={MAX_WORLD_SIDE} px, got {w} x {h}"),
                )
            })
    };
    Ok((side(w)?, side(h)?))
}

#[pymethods]
impl World {
    /// Generates a world as `pacer data world` does. `split`: "train", "test" or "all", the
    /// textures drawn from; `resolution`: metres per pixel; `terrain`: a terrain folder
    /// (default: the shipped data/terrain).
    #[staticmethod]
    #[pyo3(signature = (style="campus", seed=0, size=None, split="all", resolution=0.05, shadows=true, terrain=None))]
    #[allow(clippy::too_many_arguments)]
    fn generate(
        py: Python<'_>,
        style: &str,
        seed: u64,
        size: Option<&Bound<'_, PyAny>>,
        split: &str,
        resolution: f64,
        shadows: bool,
        terrain: Option<PathBuf>,
    ) -> PyResult<World> {
        let style: WorldStyle = style.parse().map_err(|e| arg_err("style", e))?;
        let split: Split = split.parse().map_err(|e| arg_err("split", e))?;
        let (width, height) = match size {
            Some(s) => size_arg(s)?,
            None => (2048, 2048),
        };
        let resolution = finite("resolution", resolution)?;
        let cfg = WorldConfig {
            style,
            seed,
            width,
            height,
            resolution,
            shadows,
        };
        let dir = terrain.unwrap_or_else(bundled_terrain_dir);
        let world = py.allow_threads(|| -> Result<_, String> {
            let lib = TerrainLibrary::load(&dir)
                .map_err(|e| format!("loading terrain from {}: {e}", dir.display()))?;
            let splits = TerrainSplits::new(&lib);
            pacer_data::World::generate(&lib, &splits, split, &cfg).map_err(|e| {
                format!(
                    "laying out a {style} world from terrain folder {}: {e}",
                    dir.display()
                )
            })
        });
        let world = world.map_err(err)?;
        let renderer = BevRenderer::new(&BevCamera::default()).map_err(|e| err(e.to_string()))?;
        Ok(World {
            world: Arc::new(world),
            renderer: Arc::new(renderer),
        })
    }

    /// The aerial image, `(height, width, 3)` uint8.
    #[getter]
    fn rgb<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<u8>> {
        rgb_array(py, &self.world.rgb)
    }

    /// The label of every pixel, `(height, width)` uint16.
    #[getter]
    fn labels<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<u16>> {
        plane_array(
            py,
            (self.world.height(), self.world.width()),
            self.world.labels.clone(),
        )
    }

    /// `{label: terrain name}`.
    #[getter]
    fn legend<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for e in &self.world.legend.entries {
            d.set_item(e.index, &e.name)?;
        }
        Ok(d)
    }

    /// Metres per pixel.
    #[getter]
    fn resolution(&self) -> f64 {
        self.world.resolution()
    }

    /// A random pose `(x, y, yaw)` (metres, radians) whose whole BEV view is inside the world,
    /// drawn from `seed`.
    #[pyo3(signature = (seed=0))]
    fn random_pose(&self, seed: u64) -> PyResult<(f64, f64, f64)> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let p = self
            .renderer
            .random_pose(&self.world, &mut rng)
            .map_err(|e| err(e.to_string()))?;
        Ok((p.x, p.y, p.yaw))
    }

    /// The BEV view (256 x 128 cells of 5 cm, the networks' footprint) from `pose`
    /// `(x, y, yaw)` in metres and radians (yaw 0 faces +x), with its labels.
    fn bev(&self, py: Python<'_>, pose: (f64, f64, f64)) -> PyResult<Bev> {
        let pose = Pose {
            x: finite("pose", pose.0)?,
            y: finite("pose", pose.1)?,
            yaw: finite("pose", pose.2)?,
        };
        let (world, renderer) = (Arc::clone(&self.world), Arc::clone(&self.renderer));
        let view = py
            .allow_threads(|| renderer.render(&world, &pose))
            .map_err(|e| arg_err("pose", e))?;
        let (w, h) = view.rgb.dimensions();
        let dims = (h as usize, w as usize);
        Ok(Bev {
            rgb: rgb_array(py, &view.rgb).unbind(),
            mask: plane_array(py, dims, view.valid).unbind(),
            labels: Some(plane_array(py, dims, view.labels).unbind()),
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "World({} x {} px, {} m/px, {} terrains)",
            self.world.width(),
            self.world.height(),
            self.world.resolution(),
            self.world.legend.entries.len()
        )
    }
}

/// Share of the footprint below which a camera is worth a warning (as `pacer bev`).
const LOW_COVERAGE: f64 = 0.10;

/// Warps a camera frame (`(H, W, 3)` uint8 RGB) into the BEV footprint with the camera file
/// `camera` (ROS camera_calibration YAML plus camera_pose), as `pacer bev`: a frame of another
/// size with the same aspect ratio scales the calibration, with a warning. Returns a `Bev`
/// (labels None); its mask marks the cells the camera sees.
#[pyfunction]
pub fn bev(py: Python<'_>, image: &Bound<'_, PyAny>, camera: PathBuf) -> PyResult<Bev> {
    let frame = rgb_arg("image", image)?;
    let (warped, warnings) = py.allow_threads(|| {
        collect_warnings(|| -> PyResult<_> {
            let cam = Camera::load_yaml(&camera).map_err(|e| err(e.to_string()))?;
            let (w, h) = frame.dimensions();
            let (cam, scale) = cam
                .for_image(w, h)
                .map_err(|e| arg_err("image", format!("{e} (camera file {})", camera.display())))?;
            if let Some(s) = scale {
                let (cw, ch) = (w as f64 / s, h as f64 / s);
                tracing::warn!(
                    "the frame is {w} x {h}, the camera file {} is calibrated at {cw:.0} x \
                     {ch:.0}; the calibration is scaled by {s:.4} (same aspect ratio)",
                    camera.display()
                );
            }
            let warp = GroundWarp::new(&cam, &Footprint::PACER)
                .map_err(|e| arg_err("camera", format!("{}: {e}", camera.display())))?;
            if warp.coverage() < LOW_COVERAGE {
                tracing::warn!(
                    "{}: the camera sees {:.1} % of the BEV footprint (less than {:.0} %); most \
                     of the costmap will be unknown",
                    camera.display(),
                    100.0 * warp.coverage(),
                    100.0 * LOW_COVERAGE
                );
            }
            warp.warp(&frame).map_err(|e| arg_err("image", e))
        })
    });
    warn_all(py, "image", &warnings)?;
    let warped = warped?;
    let (w, h) = warped.rgb.dimensions();
    Ok(Bev {
        rgb: rgb_array(py, &warped.rgb).unbind(),
        mask: plane_array(py, (h as usize, w as usize), warped.valid).unbind(),
        labels: None,
    })
}
