//! `pacer.Model`, `pacer.Context` and `pacer.EncodedContext`: the fast CPU inference path
//! (`pacer_model::fast::FastGenerator`, what `pacer costmap` runs by default) behind the
//! CLI's checks (context against model, the BEV size rule of `pacer_model::fit`).

use std::path::PathBuf;
use std::sync::Arc;

use numpy::PyArray2;
use pacer_core::{Patch, PreferenceContext, PreferencePair};
use pacer_model::fast::{EncodedContext as Encoded, FastGenerator};
use pacer_model::{bundled_model_dir, fit_bev};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::arrays::{costmap_array, describe, mask_arg, rgb_arg, rgb_array};
use crate::errors::{arg_err, collect_warnings, err, warn_all};

/// A loaded costmap network (the fast CPU inference path).
///
/// `Model.load()` loads the shipped weights, `Model.load(path)` a model folder
/// (config.json + model.safetensors, its .sha256 checked as the CLI does).
#[pyclass(frozen, module = "pacer")]
pub struct Model {
    gen: Arc<FastGenerator>,
    dir: PathBuf,
}

#[pymethods]
impl Model {
    /// Loads the model in folder `path` (config.json + model.safetensors); `None`: the weights
    /// shipped in the checkout this package was built from (`models/default`). `threads`:
    /// the worker threads of its inference (default: the machine's cores).
    #[staticmethod]
    #[pyo3(signature = (path=None, threads=None))]
    fn load(py: Python<'_>, path: Option<PathBuf>, threads: Option<usize>) -> PyResult<Model> {
        let dir = path.unwrap_or_else(bundled_model_dir);
        if threads == Some(0) {
            return Err(arg_err("threads", "must be at least 1"));
        }
        let threads =
            threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        let gen = py
            .allow_threads(|| FastGenerator::load_with_threads(&dir, threads))
            .map_err(|e| err(format!("{}: cannot load the model: {e}", dir.display())))?;
        Ok(Model {
            gen: Arc::new(gen),
            dir,
        })
    }

    /// A dict about the network: `path`, `kind` (`match` or `unet`), `parameters`,
    /// `threads` and `config` (its config.json as a dict).
    #[getter]
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let cfg = self.gen.config();
        let d = PyDict::new(py);
        d.set_item("path", self.dir.display().to_string())?;
        d.set_item("kind", cfg.kind())?;
        d.set_item("parameters", cfg.param_count())?;
        d.set_item("threads", self.gen.threads())?;
        let json = cfg.to_json().map_err(|e| err(e.to_string()))?;
        let config = py.import("json")?.call_method1("loads", (json,))?;
        d.set_item("config", config)?;
        Ok(d)
    }

    /// The costmap of one BEV under a context.
    ///
    /// `bev`: `(H, W, 3)` uint8 RGB, 256 x 128 (width x height) = 12.8 m x 6.4 m; other 2:1
    /// sizes are resized with a warning and the costmap comes back at the BEV's size.
    /// `context`: a `Context` (encoded on each call) or an `EncodedContext` of this model
    /// (encoded once, reused across frames). `mask`: `(H, W)` bool, True = valid (default:
    /// all valid). Returns float32 `(H, W)` costs in [0, 1], NaN where masked.
    #[pyo3(signature = (bev, context, mask=None))]
    fn costmap<'py>(
        &self,
        py: Python<'py>,
        bev: &Bound<'py, PyAny>,
        context: &Bound<'py, PyAny>,
        mask: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let image = rgb_arg("bev", bev)?;
        let (w, h) = image.dimensions();
        let valid = match mask {
            None => vec![true; (w as usize) * (h as usize)],
            Some(m) => mask_arg("mask", m, (h as usize, w as usize))?,
        };
        let ctx = ContextArg::from_py(context)?;
        if let ContextArg::Encoded(e) = &ctx {
            if !Arc::ptr_eq(&e.gen, &self.gen) {
                return Err(arg_err(
                    "context",
                    "encoded by another model; encode it with this one (context.encode(model))",
                ));
            }
        }
        let gen = Arc::clone(&self.gen);
        let dir = self.dir.clone();
        // Only a BEV that is resized (or refused) makes the library warn; the native size skips
        // the scoped log subscriber, whose set-up is most of this call's overhead.
        let may_warn = pacer_model::fit::size_rule(w, h).unwrap_or(true);
        let (result, warnings) = py.allow_threads(move || {
            let run = || -> Result<_, PyErr> {
                let fitted = fit_bev(image, valid).map_err(|e| arg_err("bev", e))?;
                let owned;
                let encoded = match &ctx {
                    ContextArg::Encoded(e) => &e.inner,
                    ContextArg::Plain(c) => {
                        owned = encode(&gen, c, &dir)?;
                        &owned
                    }
                };
                gen.costmap(&fitted.image, &fitted.valid, encoded)
                    .and_then(|m| fitted.restore(m))
                    .map_err(|e| {
                        err(format!(
                            "bev with the model in {}: cannot make a costmap: {e}",
                            dir.display()
                        ))
                    })
            };
            if may_warn {
                collect_warnings(run)
            } else {
                (run(), Vec::new())
            }
        });
        warn_all(py, "bev", &warnings)?;
        Ok(costmap_array(py, &result?))
    }

    fn __repr__(&self) -> String {
        format!(
            "Model(path={:?}, kind={:?})",
            self.dir.display().to_string(),
            self.gen.config().kind()
        )
    }
}

/// The context of a `costmap` call.
enum ContextArg {
    Plain(Arc<PreferenceContext>),
    Encoded(Arc<EncodedInner>),
}

impl ContextArg {
    fn from_py(obj: &Bound<'_, PyAny>) -> PyResult<Self> {
        if let Ok(c) = obj.downcast::<Context>() {
            Ok(ContextArg::Plain(Arc::clone(&c.get().ctx)))
        } else if let Ok(e) = obj.downcast::<EncodedContext>() {
            Ok(ContextArg::Encoded(Arc::clone(&e.get().inner)))
        } else {
            Err(arg_err(
                "context",
                format!(
                    "expected a pacer.Context or pacer.EncodedContext, got {}",
                    describe(obj)
                ),
            ))
        }
    }
}

/// The CLI's context check, then the encoding.
fn encode(
    gen: &FastGenerator,
    ctx: &PreferenceContext,
    dir: &std::path::Path,
) -> PyResult<Encoded> {
    use pacer_model::CostmapModel as _;
    gen.check_context(ctx).map_err(|e| {
        arg_err(
            "context",
            format!(
                "the context does not fit the model in {}: {e}",
                dir.display()
            ),
        )
    })?;
    gen.encode_context(ctx)
        .map_err(|e| arg_err("context", format!("cannot encode the context: {e}")))
}

/// A preference context: ordered (preferred, other) pairs of terrain patches.
///
/// `Context(pairs, names=None)`: `pairs` is a list of `(preferred, other)` tuples of
/// `(h, w, 3)` uint8 RGB patches (the shipped models read 32 x 32); `names`, optional, a list
/// of `(preferred_name, other_name)` terrain names, one per pair (patches with one name are
/// one terrain). `Context.from_yaml(path)` reads a context file as `pacer costmap --context`.
#[pyclass(frozen, module = "pacer")]
pub struct Context {
    ctx: Arc<PreferenceContext>,
}

impl Context {
    /// Wraps a library context (the demo view's).
    pub(crate) fn from_inner(ctx: PreferenceContext) -> Context {
        Context { ctx: Arc::new(ctx) }
    }
}

#[pymethods]
impl Context {
    #[new]
    #[pyo3(signature = (pairs, names=None))]
    fn new(pairs: &Bound<'_, PyAny>, names: Option<&Bound<'_, PyAny>>) -> PyResult<Context> {
        let list = pairs.downcast::<PyList>().map_err(|_| {
            arg_err(
                "pairs",
                format!(
                    "expected a list of (preferred, other) array pairs, got {}",
                    describe(pairs)
                ),
            )
        })?;
        let names: Option<Vec<(String, String)>> = match names {
            None => None,
            Some(n) => Some(n.extract().map_err(|_| {
                arg_err(
                    "names",
                    format!(
                        "expected a list of (preferred_name, other_name) string pairs, got {}",
                        describe(n)
                    ),
                )
            })?),
        };
        if let Some(n) = &names {
            if n.len() != list.len() {
                return Err(arg_err(
                    "names",
                    format!("{} name pairs for {} pairs", n.len(), list.len()),
                ));
            }
        }
        let mut out = Vec::with_capacity(list.len());
        for (i, item) in list.iter().enumerate() {
            let (a, b): (Bound<'_, PyAny>, Bound<'_, PyAny>) = item.extract().map_err(|_| {
                arg_err(
                    &format!("pairs[{i}]"),
                    format!(
                        "expected a (preferred, other) tuple of arrays, got {}",
                        describe(&item)
                    ),
                )
            })?;
            let patch = |which: usize, obj: &Bound<'_, PyAny>| -> PyResult<Patch> {
                let label = format!("pairs[{i}][{which}]");
                let p = Patch::new(rgb_arg(&label, obj)?, label);
                Ok(match &names {
                    Some(n) => p.with_terrain(if which == 0 { &n[i].0 } else { &n[i].1 }),
                    None => p,
                })
            };
            out.push(PreferencePair {
                preferred: patch(0, &a)?,
                other: patch(1, &b)?,
            });
        }
        let ctx = PreferenceContext::new(out).map_err(|e| arg_err("pairs", e))?;
        Ok(Context { ctx: Arc::new(ctx) })
    }

    /// Reads a context YAML file (the format of `pacer costmap --context`; patch paths are
    /// relative to the file).
    #[staticmethod]
    fn from_yaml(py: Python<'_>, path: PathBuf) -> PyResult<Context> {
        let ctx = py
            .allow_threads(|| PreferenceContext::load_yaml(&path))
            .map_err(|e| err(e.to_string()))?;
        Ok(Context { ctx: Arc::new(ctx) })
    }

    /// Encodes the context for `model` once, for any number of `model.costmap` calls (as the
    /// ROS node does). Raises `PacerError` if the context does not fit the model.
    fn encode(&self, py: Python<'_>, model: &Model) -> PyResult<EncodedContext> {
        let (gen, dir, ctx) = (
            Arc::clone(&model.gen),
            model.dir.clone(),
            Arc::clone(&self.ctx),
        );
        let inner = py.allow_threads(|| encode(&gen, &ctx, &dir))?;
        Ok(EncodedContext {
            inner: Arc::new(EncodedInner { gen, inner }),
        })
    }

    /// The same context with each pair swapped (the preferred patch becomes the other), as
    /// `pacer demo`'s inverted side.
    fn inverted(&self) -> Context {
        Context {
            ctx: Arc::new(self.ctx.inverted()),
        }
    }

    /// The pairs as a list of `(preferred, other)` tuples of `(h, w, 3)` uint8 arrays.
    fn pairs<'py>(&self, py: Python<'py>) -> Vec<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        self.ctx
            .pairs()
            .iter()
            .map(|p| {
                (
                    rgb_array(py, &p.preferred.image).into_any(),
                    rgb_array(py, &p.other.image).into_any(),
                )
            })
            .collect()
    }

    /// Terrain names per pair, `(preferred, other)`, None where a patch names none.
    #[getter]
    fn names(&self) -> Vec<(Option<String>, Option<String>)> {
        self.ctx
            .pairs()
            .iter()
            .map(|p| (p.preferred.terrain.clone(), p.other.terrain.clone()))
            .collect()
    }

    /// Patch size `(height, width)`.
    #[getter]
    fn patch_size(&self) -> (u32, u32) {
        let (w, h) = self.ctx.patch_size();
        (h, w)
    }

    fn __len__(&self) -> usize {
        self.ctx.len()
    }

    fn __repr__(&self) -> String {
        let (w, h) = self.ctx.patch_size();
        format!("Context({} pairs of {w} x {h} patches)", self.ctx.len())
    }
}

struct EncodedInner {
    gen: Arc<FastGenerator>,
    inner: Encoded,
}

/// A context encoded for one model (`Context.encode(model)`); pass it to that model's
/// `costmap` in place of the context to skip re-encoding on every frame.
#[pyclass(frozen, module = "pacer")]
pub struct EncodedContext {
    inner: Arc<EncodedInner>,
}

#[pymethods]
impl EncodedContext {
    fn __repr__(&self) -> String {
        let [h, w] = self.inner.inner.patch_size();
        format!("EncodedContext(patches {w} x {h})")
    }
}
