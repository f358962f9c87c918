//! [`Sessions`]: what each browser tab has loaded (images) and the caches of its last context
//! and costmap. Tabs never see each other's: every request names its session by an
//! unguessable token, and a session only ever resolves its own image ids.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use image::RgbImage;
use pacer_core::Costmap;
use pacer_model::fast::EncodedContext;

use crate::error::{ApiError, ApiResult};
use crate::map::{Job, Jobs, MapEntry};

/// Most sessions kept; the least recently used one is forgotten to make room.
pub const MAX_SESSIONS: usize = 64;
/// Most images one session holds (BEV frames, gallery textures, imported patches).
pub const MAX_IMAGES: usize = 256;
/// Most worlds one session holds (a 2048 px world is 16 MiB with its labels).
pub const MAX_MAPS: usize = 4;

/// An image loaded into a session, with the validity mask of a BEV (all true for uploads).
#[derive(Debug, Clone)]
pub struct StoredImage {
    /// Pixels.
    pub rgb: Arc<RgbImage>,
    /// Row-major validity mask.
    pub valid: Arc<Vec<bool>>,
    /// Where it came from, for the page ("upload", "world seed 3", "terrain campus/grass").
    pub name: String,
}

/// One tab's state.
#[derive(Default)]
pub struct Session {
    images: HashMap<u32, StoredImage>,
    next_id: u32,
    /// `(key, encoded)` of the last context: a change of start, goal or lambda re-plans only.
    pub context: Option<(String, Arc<EncodedContext>)>,
    /// `(key, costmap)` of the last costmap.
    pub costmap: Option<(String, Arc<Costmap>)>,
    /// Worlds of map mode, by id.
    pub maps: HashMap<u32, Arc<MapEntry>>,
    /// Simulations, by id.
    pub jobs: Jobs,
    next_job: u32,
    last_used: Option<Instant>,
}

impl Session {
    /// Adds an image and returns its id.
    pub fn add(&mut self, image: StoredImage) -> ApiResult<u32> {
        if self.images.len() >= MAX_IMAGES {
            return Err(ApiError::TooMany(format!(
                "this session holds {MAX_IMAGES} images already; reload the page to start a new one"
            )));
        }
        self.next_id += 1;
        self.images.insert(self.next_id, image);
        Ok(self.next_id)
    }

    /// Adds a world of map mode (its image is added separately) and returns its id.
    pub fn add_map(&mut self, map: MapEntry) -> ApiResult<u32> {
        if self.maps.len() >= MAX_MAPS {
            return Err(ApiError::TooMany(format!(
                "this session holds {MAX_MAPS} worlds already; reload the page to start a new one"
            )));
        }
        self.next_id += 1;
        self.maps.insert(self.next_id, Arc::new(map));
        Ok(self.next_id)
    }

    /// The world of `id`.
    pub fn map(&self, id: u32) -> ApiResult<Arc<MapEntry>> {
        self.maps
            .get(&id)
            .cloned()
            .ok_or_else(|| ApiError::NotFound(format!("no world {id} in this session")))
    }

    /// Registers a new simulation; one runs at a time per session, and only the last few
    /// finished ones are kept.
    pub fn add_job(&mut self, job: Arc<Job>) -> ApiResult<u32> {
        let running = |j: &Arc<Job>| j.done.lock().map(|d| d.is_none()).unwrap_or(false);
        if self.jobs.values().any(running) {
            return Err(ApiError::TooMany(
                "a simulation is already running in this session; wait for it to finish".into(),
            ));
        }
        while self.jobs.len() >= 4 {
            let oldest = *self.jobs.keys().min().expect("non-empty");
            self.jobs.remove(&oldest);
        }
        self.next_job += 1;
        self.jobs.insert(self.next_job, job);
        Ok(self.next_job)
    }

    /// The image of `id`.
    pub fn image(&self, id: u32) -> ApiResult<StoredImage> {
        self.images
            .get(&id)
            .cloned()
            .ok_or_else(|| ApiError::NotFound(format!("no image {id} in this session")))
    }
}

/// Every live session, by token.
#[derive(Default)]
pub struct Sessions {
    map: Mutex<HashMap<String, Session>>,
}

impl Sessions {
    /// Opens a session and returns its token (128 random bits, hex).
    pub fn open(&self) -> String {
        let token = format!("{:032x}", rand::random::<u128>());
        let mut map = self.lock();
        if map.len() >= MAX_SESSIONS {
            let oldest = map
                .iter()
                .min_by_key(|(_, s)| s.last_used)
                .map(|(k, _)| k.clone());
            if let Some(k) = oldest {
                tracing::info!("forgetting the least recently used session to make room");
                map.remove(&k);
            }
        }
        let session = Session {
            last_used: Some(Instant::now()),
            ..Session::default()
        };
        map.insert(token.clone(), session);
        token
    }

    /// Runs `f` on the session of `token`.
    pub fn with<T>(
        &self,
        token: &str,
        f: impl FnOnce(&mut Session) -> ApiResult<T>,
    ) -> ApiResult<T> {
        let mut map = self.lock();
        let s = map.get_mut(token).ok_or_else(|| {
            ApiError::NotFound("unknown or expired session; reload the page".into())
        })?;
        s.last_used = Some(Instant::now());
        f(s)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Session>> {
        // A handler that panicked mid-update leaves at worst a stale cache entry, which every
        // reader re-validates by key, so a poisoned lock is safe to keep using.
        self.map.lock().unwrap_or_else(|p| p.into_inner())
    }
}
