//! The preference studio: `pacer studio` serves a web page where an operator cuts terrain
//! patches from a BEV frame (or the terrain gallery), forms (preferred, other) pairs, and sees
//! the costmap and the A* path change after every edit.
//!
//! This crate owns the server ([`Studio`], [`router`], [`serve`]): the JSON/PNG API under
//! `/api/...` (docs/STUDIO.md), the per-tab [`session::Sessions`] with their cached encoded
//! context and costmap, the context bundle import/export ([`spec`]), and the page itself
//! (`assets/`, embedded in the binary, so nothing is built or installed to run it).
//! Inference is the fast path with the context encoded once per change; planning is
//! `pacer_plan`'s A*. It knows nothing of training.

mod api;
pub mod error;
mod guard;
pub mod map;
pub mod reply;
mod session;
pub mod spec;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;

use pacer_core::{InputLimits, TerrainLibrary};
use pacer_model::fast::FastGenerator;

pub use api::router;
pub use error::{ApiError, ApiResult};
pub use guard::{
    ServeLimits, DEFAULT_BODY_TIMEOUT, DEFAULT_HEADER_TIMEOUT, DEFAULT_MAX_CONNECTIONS,
};
pub use session::{SERVER_BYTES, SESSION_BYTES};

/// Largest request body: an uploaded 8-bit RGBA BEV of 4096 x 2048 compresses far below this.
pub const DEFAULT_MAX_BODY: usize = 16 << 20;

/// Largest side of an uploaded image: a BEV is 256 x 128, and 4096 px bounds one decoded
/// upload at 64 MiB.
pub const DEFAULT_MAX_SIDE: u32 = 4096;

/// Largest BEV the studio costs, width x height: the costmap comes back at the BEV's size, and
/// 2048 x 1024 keeps that reply at 8 MiB of raw floats ([`reply`]; JSON only up to
/// [`reply::JSON_MAX_CELLS`]).
pub const MAX_COSTMAP_SIDES: (u64, u64) = (2048, 1024);
/// [`MAX_COSTMAP_SIDES`] in cells.
pub const MAX_COSTMAP_CELLS: u64 = MAX_COSTMAP_SIDES.0 * MAX_COSTMAP_SIDES.1;

/// How the studio is set up.
#[derive(Debug, Clone)]
pub struct StudioConfig {
    /// Model directory (config.json + model.safetensors).
    pub model: PathBuf,
    /// Terrain library for the gallery, the views from generated worlds and map mode's
    /// worlds and Ground Truth; `None`: none of them.
    pub terrain: Option<PathBuf>,
    /// A folder of `pacer data world` outputs (one sub-folder per world) that map mode lists;
    /// the page names a world by its sub-folder's name, never by a path.
    pub worlds: Option<PathBuf>,
    /// Limits on uploaded images.
    pub limits: InputLimits,
    /// Largest request body in bytes.
    pub max_body: usize,
    /// Threads of the inference pool.
    pub threads: usize,
}

impl StudioConfig {
    /// The shipped model and terrain, default limits, every core.
    pub fn shipped() -> Self {
        StudioConfig {
            model: pacer_model::bundled_model_dir(),
            terrain: Some(pacer_core::terrain::bundled_terrain_dir()),
            worlds: None,
            limits: InputLimits::with_max_side(DEFAULT_MAX_SIDE).expect("non-zero"),
            max_body: DEFAULT_MAX_BODY,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }
}

/// Why the studio could not start.
#[derive(Debug, thiserror::Error)]
pub enum StudioError {
    /// The model would not load.
    #[error("{path}: cannot load the model: {source}")]
    Model {
        /// Model directory.
        path: PathBuf,
        /// Why.
        source: pacer_model::ModelError,
    },
    /// The terrain library would not load.
    #[error("{path}: cannot load the terrain library: {source}")]
    Terrain {
        /// Library folder.
        path: PathBuf,
        /// Why.
        source: pacer_core::CoreError,
    },
    /// The address could not be bound or served.
    #[error("{addr}: {source}")]
    Io {
        /// The address.
        addr: String,
        /// Why.
        source: std::io::Error,
    },
}

/// Everything the handlers share: the model, the terrain library, the limits, the sessions.
pub struct Studio {
    model: FastGenerator,
    model_name: String,
    patch_size: u32,
    terrain: Option<TerrainLibrary>,
    orderings: Option<pacer_eval::scenario::Orderings>,
    worlds: Option<PathBuf>,
    limits: InputLimits,
    max_body: usize,
    sessions: session::Sessions,
    /// One costmap at a time: the fast path's pool already uses every core, so concurrent
    /// inferences only contend, and this semaphore is fair (first come, first served), which
    /// bounds the tail latency of many tabs at once.
    infer: tokio::sync::Semaphore,
}

impl Studio {
    /// Loads the model and the terrain library of `cfg`.
    pub fn load(cfg: &StudioConfig) -> Result<Arc<Self>, StudioError> {
        let model =
            FastGenerator::load_with_threads(&cfg.model, cfg.threads).map_err(|source| {
                StudioError::Model {
                    path: cfg.model.clone(),
                    source,
                }
            })?;
        let terrain = match &cfg.terrain {
            None => None,
            Some(p) => Some(
                TerrainLibrary::load(p).map_err(|source| StudioError::Terrain {
                    path: p.clone(),
                    source,
                })?,
            ),
        };
        let orderings =
            match &terrain {
                None => None,
                Some(lib) => Some(pacer_eval::scenario::Orderings::of_library(lib).map_err(
                    |e| StudioError::Terrain {
                        path: lib.root.clone(),
                        source: pacer_core::CoreError::Invalid(e.to_string()),
                    },
                )?),
            };
        let model_name = cfg.model.file_name().map_or_else(
            || cfg.model.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        Ok(Arc::new(Studio {
            model,
            model_name,
            patch_size: pacer_core::DEFAULT_PATCH_SIZE,
            terrain,
            orderings,
            worlds: cfg.worlds.clone(),
            limits: cfg.limits,
            max_body: cfg.max_body,
            sessions: session::Sessions::default(),
            infer: tokio::sync::Semaphore::new(1),
        }))
    }
}

/// A length that was stored as `f32` (a costmap's or a world's metres per pixel), as the
/// decimal it was written as: widening 0.05f32 to f64 gives 0.05000000074505806, which the
/// page would print as is.
pub(crate) fn as_written(x: f64) -> f64 {
    let narrow = x as f32;
    narrow.to_string().parse().unwrap_or(x)
}

/// Whether `addr` can only be reached from this machine.
pub fn is_loopback(addr: &SocketAddr) -> bool {
    addr.ip().is_loopback()
}

/// Serves `studio` on `addr` until the process ends; `on_ready` gets the bound address (port
/// 0 picks a free one) once it accepts connections. The default [`ServeLimits`].
pub async fn serve(
    studio: Arc<Studio>,
    addr: SocketAddr,
    on_ready: impl FnOnce(SocketAddr),
) -> Result<(), StudioError> {
    serve_with(studio, addr, ServeLimits::default(), on_ready).await
}

/// [`serve`] with other timeouts and connection cap. Every request is guarded (docs/STUDIO.md,
/// "Security"): its `Host` must be the address it came in on or `localhost`, its `Origin`, if
/// any, this page's, a state-changing request must say it is JSON (or an upload), and its body
/// must arrive within `limits.body_timeout`.
pub async fn serve_with(
    studio: Arc<Studio>,
    addr: SocketAddr,
    limits: ServeLimits,
    on_ready: impl FnOnce(SocketAddr),
) -> Result<(), StudioError> {
    let io = |source| StudioError::Io {
        addr: addr.to_string(),
        source,
    };
    let listener = tokio::net::TcpListener::bind(addr).await.map_err(io)?;
    let bound = listener.local_addr().map_err(io)?;
    if !is_loopback(&bound) {
        tracing::warn!(
            "the studio listens on {bound}: anyone who can reach this machine can use it (and its CPU)"
        );
    }
    on_ready(bound);
    let max_body = studio.max_body;
    guard::accept_loop(listener, router(studio), max_body, limits)
        .await
        .map_err(io)
}

#[cfg(test)]
mod tests {
    #[test]
    fn f32_lengths_are_served_as_written() {
        assert_eq!(super::as_written(f64::from(0.05f32)), 0.05);
        assert_eq!(super::as_written(f64::from(0.1f32)), 0.1);
        assert_eq!(super::as_written(0.25), 0.25);
    }
}
