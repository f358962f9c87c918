//! [`Sessions`]: what each browser tab has loaded (images) and the caches of its last context
//! and costmap. Tabs never see each other's: every request names its session by an
//! unguessable token, and a session only ever resolves its own image ids.
//!
//! Memory is bounded in bytes, not only in counts: the decoded images of one session (pixels
//! and validity masks) hold at most [`SESSION_IMAGE_BYTES`], the least recently used ones
//! forgotten to make room, and those of all sessions at most [`SERVER_IMAGE_BYTES`], the least
//! recently used sessions forgotten first. An image larger than a session's budget is refused.

use std::cell::Cell;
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
/// Most bytes of decoded images (pixels and masks) one session holds: two 8192 x 4096 uploads
/// (128 MiB each), or some 3000 BEVs of 256 x 128.
pub const SESSION_IMAGE_BYTES: usize = 384 << 20;
/// Most bytes of decoded images all sessions together hold.
pub const SERVER_IMAGE_BYTES: usize = 1 << 30;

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

impl StoredImage {
    /// Bytes it holds: 3 per pixel and 1 per mask cell.
    pub fn bytes(&self) -> usize {
        self.rgb.as_raw().len() + self.valid.len()
    }
}

/// One tab's state.
#[derive(Default)]
pub struct Session {
    /// Images by id, with the tick of their last use.
    images: HashMap<u32, (StoredImage, Cell<u64>)>,
    /// Bytes of `images`.
    image_bytes: usize,
    /// Most bytes of `images` (0: [`SESSION_IMAGE_BYTES`]).
    image_budget: usize,
    /// Uses so far, the clock of the images' least-recently-used order.
    tick: Cell<u64>,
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
    /// Adds an image and returns its id. To stay within [`SESSION_IMAGE_BYTES`] the least
    /// recently used images are forgotten; an image larger than that is refused.
    pub fn add(&mut self, image: StoredImage) -> ApiResult<u32> {
        if self.images.len() >= MAX_IMAGES {
            return Err(ApiError::TooMany(format!(
                "this session holds {MAX_IMAGES} images already; reload the page to start a new one"
            )));
        }
        let bytes = image.bytes();
        let budget = self.budget();
        if bytes > budget {
            return Err(ApiError::Unprocessable(format!(
                "the image is {} x {} (width x height), {} MiB decoded; a session holds at most \
                 {} MiB of images",
                image.rgb.width(),
                image.rgb.height(),
                bytes >> 20,
                budget >> 20
            )));
        }
        while self.image_bytes + bytes > budget {
            if !self.forget_oldest_image() {
                break;
            }
        }
        self.next_id += 1;
        self.image_bytes += bytes;
        let tick = self.next_tick();
        self.images.insert(self.next_id, (image, Cell::new(tick)));
        Ok(self.next_id)
    }

    /// Bytes of the images this session holds.
    pub fn image_bytes(&self) -> usize {
        self.image_bytes
    }

    /// Forgets the least recently used image; false if there was none.
    fn forget_oldest_image(&mut self) -> bool {
        let Some(id) = self
            .images
            .iter()
            .min_by_key(|(_, (_, t))| t.get())
            .map(|(&id, _)| id)
        else {
            return false;
        };
        if let Some((img, _)) = self.images.remove(&id) {
            self.image_bytes -= img.bytes();
            tracing::info!(
                "forgetting image {id} ({} MiB), the least recently used, to stay within the \
                 session's {} MiB",
                img.bytes() >> 20,
                self.budget() >> 20
            );
        }
        true
    }

    fn budget(&self) -> usize {
        if self.image_budget == 0 {
            SESSION_IMAGE_BYTES
        } else {
            self.image_budget
        }
    }

    fn next_tick(&self) -> u64 {
        let t = self.tick.get() + 1;
        self.tick.set(t);
        t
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

    /// The image of `id` (a use, for the least-recently-used order).
    pub fn image(&self, id: u32) -> ApiResult<StoredImage> {
        let (img, used) = self.images.get(&id).ok_or_else(|| {
            ApiError::NotFound(format!(
                "no image {id} in this session (or it was forgotten to stay within the memory \
                 budget; add it again)"
            ))
        })?;
        used.set(self.next_tick());
        Ok(img.clone())
    }
}

/// Every live session, by token.
pub struct Sessions {
    map: Mutex<HashMap<String, Session>>,
    /// Most bytes of images per session, and for all sessions together.
    budget: (usize, usize),
}

impl Default for Sessions {
    fn default() -> Self {
        Sessions::with_budget(SESSION_IMAGE_BYTES, SERVER_IMAGE_BYTES)
    }
}

impl Sessions {
    /// No sessions yet; images bounded to `session` bytes per session and `server` in all.
    pub fn with_budget(session: usize, server: usize) -> Self {
        Sessions {
            map: Mutex::new(HashMap::new()),
            budget: (session.max(1), server),
        }
    }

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
            image_budget: self.budget.0,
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
        let out = f(s);
        Self::keep_within_budget(&mut map, token, self.budget.1);
        out
    }

    /// Forgets the least recently used sessions other than `keep` while all sessions' images
    /// together exceed `budget` bytes.
    fn keep_within_budget(map: &mut HashMap<String, Session>, keep: &str, budget: usize) {
        loop {
            let total: usize = map.values().map(Session::image_bytes).sum();
            if total <= budget {
                return;
            }
            let oldest = map
                .iter()
                .filter(|(k, s)| k.as_str() != keep && s.image_bytes() > 0)
                .min_by_key(|(_, s)| s.last_used)
                .map(|(k, _)| k.clone());
            let Some(k) = oldest else { return };
            tracing::info!(
                "forgetting the least recently used session to keep images within {} MiB",
                budget >> 20
            );
            map.remove(&k);
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Session>> {
        // A handler that panicked mid-update leaves at worst a stale cache entry, which every
        // reader re-validates by key, so a poisoned lock is safe to keep using.
        self.map.lock().unwrap_or_else(|p| p.into_inner())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(side: u32) -> StoredImage {
        let n = (side * side) as usize;
        StoredImage {
            rgb: Arc::new(RgbImage::new(side, side)),
            valid: Arc::new(vec![true; n]),
            name: "upload".into(),
        }
    }

    /// 10 x 10 images are 400 bytes: a session of 1000 bytes holds two, forgetting the least
    /// recently used; the server's 1500 bytes forget the least recently used session.
    #[test]
    fn images_are_bounded_in_bytes_per_session_and_per_server() {
        let sessions = Sessions::with_budget(1000, 1500);
        let a = sessions.open();
        let ids: Vec<u32> = (0..2)
            .map(|_| sessions.with(&a, |s| s.add(image(10))).unwrap())
            .collect();
        // A use of the first makes the second the least recently used.
        sessions.with(&a, |s| s.image(ids[0])).unwrap();
        let third = sessions.with(&a, |s| s.add(image(10))).unwrap();
        let held = |t: &str, id: u32| sessions.with(t, |s| s.image(id)).is_ok();
        assert!(held(&a, ids[0]) && !held(&a, ids[1]) && held(&a, third));
        assert_eq!(sessions.with(&a, |s| Ok(s.image_bytes())).unwrap(), 800);
        let e = sessions
            .with(&a, |s| s.add(image(20)))
            .unwrap_err()
            .to_string();
        assert!(e.contains("20 x 20") && e.contains("at most"), "{e}");
        // A second session pushes the total over 1500: the first one, older, is forgotten.
        std::thread::sleep(std::time::Duration::from_millis(5));
        let b = sessions.open();
        for _ in 0..2 {
            sessions.with(&b, |s| s.add(image(10))).unwrap();
        }
        assert!(
            sessions.with(&a, |_| Ok(())).is_err(),
            "the older session is forgotten"
        );
        assert!(sessions.with(&b, |_| Ok(())).is_ok());
    }
}
