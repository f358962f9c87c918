//! [`Sessions`]: what each browser tab has loaded (images, worlds) and the caches of its last
//! context and costmap. Tabs never see each other's: every request names its session by an
//! unguessable token, and a session only ever resolves its own ids.
//!
//! Memory is bounded in bytes, not only in counts. What one session holds (decoded images with
//! their masks, map mode's worlds with their labels, the cached costmap) is at most
//! [`SESSION_BYTES`]: the least recently used images and worlds are forgotten to make room.
//! What all sessions hold together is at most [`SERVER_BYTES`], the least recently used
//! sessions forgotten first. One image or world larger than a session's budget is refused.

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
/// Most worlds one session holds (a 2048 px world is 20 MiB with its labels).
pub const MAX_MAPS: usize = 4;
/// Most bytes one session holds (images, worlds, cached costmap): two 8192 x 4096 uploads
/// (128 MiB each), or some 3000 BEVs of 256 x 128.
pub const SESSION_BYTES: usize = 384 << 20;
/// Most bytes all sessions together hold.
pub const SERVER_BYTES: usize = 1 << 30;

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

/// Bytes a world holds: 3 per pixel of its image and 2 per label.
fn map_bytes(m: &MapEntry) -> usize {
    m.world.rgb.as_raw().len() + 2 * m.world.labels.len()
}

/// Bytes a costmap holds: 4 per cost and 1 per mask cell.
fn costmap_bytes(m: &Costmap) -> usize {
    5 * m.costs().len()
}

/// What a session holds under one id, with the tick of its last use.
enum Held {
    Image(StoredImage),
    Map(Arc<MapEntry>),
}

impl Held {
    fn bytes(&self) -> usize {
        match self {
            Held::Image(i) => i.bytes(),
            Held::Map(m) => map_bytes(m),
        }
    }
}

/// One tab's state.
#[derive(Default)]
pub struct Session {
    /// Images and worlds by id, with the tick of their last use.
    held: HashMap<u32, (Held, Cell<u64>)>,
    /// Bytes of `held`.
    held_bytes: usize,
    /// Most bytes of the session (0: [`SESSION_BYTES`]).
    budget: usize,
    /// Uses so far, the clock of the least-recently-used order.
    tick: Cell<u64>,
    next_id: u32,
    /// `(key, encoded)` of the last context: a change of start, goal or lambda re-plans only.
    context: Option<(String, Arc<EncodedContext>)>,
    /// `(key, costmap)` of the last costmap.
    costmap: Option<(String, Arc<Costmap>)>,
    /// Simulations, by id.
    pub jobs: Jobs,
    next_job: u32,
    last_used: Option<Instant>,
}

impl Session {
    /// Adds an image and returns its id. To stay within the session's budget the least
    /// recently used images and worlds are forgotten; an image larger than that is refused.
    pub fn add(&mut self, image: StoredImage) -> ApiResult<u32> {
        if self.count(|h| matches!(h, Held::Image(_))) >= MAX_IMAGES {
            return Err(ApiError::TooMany(format!(
                "this session holds {MAX_IMAGES} images already; reload the page to start a new one"
            )));
        }
        let what = format!(
            "the image is {} x {} (width x height)",
            image.rgb.width(),
            image.rgb.height()
        );
        self.make_room(image.bytes(), &what)?;
        Ok(self.insert(Held::Image(image)))
    }

    /// Adds a world of map mode and the image the page shows of it, as one: room is made for
    /// both before either is stored, so neither pushes the other out. Returns `(image, map)`.
    pub fn add_map(&mut self, image: StoredImage, map: MapEntry) -> ApiResult<(u32, u32)> {
        if self.count(|h| matches!(h, Held::Map(_))) >= MAX_MAPS {
            return Err(ApiError::TooMany(format!(
                "this session holds {MAX_MAPS} worlds already; reload the page to start a new one"
            )));
        }
        if self.count(|h| matches!(h, Held::Image(_))) >= MAX_IMAGES {
            return Err(ApiError::TooMany(format!(
                "this session holds {MAX_IMAGES} images already; reload the page to start a new one"
            )));
        }
        let what = format!(
            "the world is {} x {} (width x height)",
            map.world.width(),
            map.world.height()
        );
        self.make_room(image.bytes() + map_bytes(&map), &what)?;
        let image = self.insert(Held::Image(image));
        let map = self.insert(Held::Map(Arc::new(map)));
        Ok((image, map))
    }

    fn count(&self, f: impl Fn(&Held) -> bool) -> usize {
        self.held.values().filter(|(h, _)| f(h)).count()
    }

    fn insert(&mut self, h: Held) -> u32 {
        self.next_id += 1;
        self.held_bytes += h.bytes();
        let tick = self.next_tick();
        self.held.insert(self.next_id, (h, Cell::new(tick)));
        self.next_id
    }

    /// Forgets the least recently used images and worlds, then the caches, until `bytes` more
    /// fit the budget; refuses (naming `what`) what could never fit.
    fn make_room(&mut self, bytes: usize, what: &str) -> ApiResult<()> {
        let budget = self.budget();
        if bytes > budget {
            return Err(ApiError::Unprocessable(format!(
                "{what}, {} MiB decoded; a session holds at most {} MiB of images and worlds",
                bytes >> 20,
                budget >> 20
            )));
        }
        while self.bytes() + bytes > budget && self.forget_oldest() {}
        if self.bytes() + bytes > budget {
            self.costmap = None;
        }
        Ok(())
    }

    /// Bytes this session holds: images, worlds and the cached costmap.
    pub fn bytes(&self) -> usize {
        self.held_bytes + self.costmap.as_ref().map_or(0, |(_, m)| costmap_bytes(m))
    }

    /// Forgets the least recently used image or world; false if there was none.
    fn forget_oldest(&mut self) -> bool {
        let Some(id) = self
            .held
            .iter()
            .min_by_key(|(_, (_, t))| t.get())
            .map(|(&id, _)| id)
        else {
            return false;
        };
        if let Some((h, _)) = self.held.remove(&id) {
            self.held_bytes -= h.bytes();
            let kind = match h {
                Held::Image(_) => "image",
                Held::Map(_) => "world",
            };
            tracing::info!(
                "forgetting {kind} {id} ({} MiB), the least recently used, to stay within the \
                 session's {} MiB",
                h.bytes() >> 20,
                self.budget() >> 20
            );
        }
        true
    }

    fn budget(&self) -> usize {
        if self.budget == 0 {
            SESSION_BYTES
        } else {
            self.budget
        }
    }

    fn next_tick(&self) -> u64 {
        let t = self.tick.get() + 1;
        self.tick.set(t);
        t
    }

    /// The world of `id` (a use, for the least-recently-used order).
    pub fn map(&self, id: u32) -> ApiResult<Arc<MapEntry>> {
        match self.held.get(&id) {
            Some((Held::Map(m), used)) => {
                used.set(self.next_tick());
                Ok(m.clone())
            }
            _ => Err(ApiError::NotFound(format!(
                "no world {id} in this session (or it was forgotten to stay within the memory \
                 budget; load it again)"
            ))),
        }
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
        match self.held.get(&id) {
            Some((Held::Image(img), used)) => {
                used.set(self.next_tick());
                Ok(img.clone())
            }
            _ => Err(ApiError::NotFound(format!(
                "no image {id} in this session (or it was forgotten to stay within the memory \
                 budget; add it again)"
            ))),
        }
    }

    /// The cached encoded context, if its key is `key`.
    pub fn cached_context(&self, key: &str) -> Option<Arc<EncodedContext>> {
        self.context
            .as_ref()
            .filter(|(k, _)| k == key)
            .map(|(_, c)| c.clone())
    }

    /// The cached costmap, if its key is `key`.
    pub fn cached_costmap(&self, key: &str) -> Option<Arc<Costmap>> {
        self.costmap
            .as_ref()
            .filter(|(k, _)| k == key)
            .map(|(_, m)| m.clone())
    }

    /// Caches the last context and costmap. The costmap counts against the session's budget,
    /// but nothing is forgotten for a cache (the BEV it was made from may be the least recently
    /// used image): one that does not fit is not cached.
    pub fn set_caches(
        &mut self,
        context: (String, Arc<EncodedContext>),
        costmap: (String, Arc<Costmap>),
    ) {
        self.context = Some(context);
        self.cache_costmap(costmap.0, costmap.1);
    }

    /// Caches `map` under `key` if it fits beside what the session holds; true if it did.
    fn cache_costmap(&mut self, key: String, map: Arc<Costmap>) -> bool {
        self.costmap = None;
        let fits = self.bytes() + costmap_bytes(&map) <= self.budget();
        if fits {
            self.costmap = Some((key, map));
        }
        fits
    }
}

/// Every live session, by token.
pub struct Sessions {
    map: Mutex<HashMap<String, Session>>,
    /// Most bytes per session, and for all sessions together.
    budget: (usize, usize),
}

impl Default for Sessions {
    fn default() -> Self {
        Sessions::with_budget(SESSION_BYTES, SERVER_BYTES)
    }
}

impl Sessions {
    /// No sessions yet; bounded to `session` bytes per session and `server` in all.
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
            budget: self.budget.0,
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

    /// Forgets the least recently used sessions other than `keep` while all sessions together
    /// hold more than `budget` bytes.
    fn keep_within_budget(map: &mut HashMap<String, Session>, keep: &str, budget: usize) {
        loop {
            let total: usize = map.values().map(Session::bytes).sum();
            if total <= budget {
                return;
            }
            let oldest = map
                .iter()
                .filter(|(k, s)| k.as_str() != keep && s.bytes() > 0)
                .min_by_key(|(_, s)| s.last_used)
                .map(|(k, _)| k.clone());
            let Some(k) = oldest else { return };
            tracing::info!(
                "forgetting the least recently used session to keep sessions within {} MiB",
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
        assert_eq!(sessions.with(&a, |s| Ok(s.bytes())).unwrap(), 800);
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

    /// A world of `side` x `side`: 5 bytes a pixel (image and labels).
    fn world(side: u32) -> MapEntry {
        let legend = pacer_data::world::Legend {
            resolution_m_per_px: 0.05,
            entries: vec![pacer_data::world::LegendEntry {
                index: 0,
                name: "grass".into(),
                group: pacer_core::TerrainGroup::Campus,
                texture: "campus/grass/0.png".into(),
            }],
            world: None,
        };
        let n = (side * side) as usize;
        let w = pacer_data::World::new(RgbImage::new(side, side), vec![0; n], legend).unwrap();
        MapEntry {
            world: Arc::new(w),
            env: pacer_eval::scenario::Env::Seen,
            name: "test".into(),
        }
    }

    fn costmap(side: usize) -> Costmap {
        Costmap::new(side, side, vec![0.5; side * side], vec![true; side * side]).unwrap()
    }

    /// Worlds and the cached costmap count against the byte budget as images do: a world
    /// (with its image) pushes out the least recently used image, a world is forgotten for a
    /// later image when it is the least recently used, a costmap that does not fit is not
    /// cached, and the server's budget counts worlds and caches too.
    #[test]
    fn worlds_and_caches_count_against_the_budgets() {
        let sessions = Sessions::with_budget(1000, 1500);
        let a = sessions.open();
        let first = sessions.with(&a, |s| s.add(image(10))).unwrap();
        let second = sessions.with(&a, |s| s.add(image(10))).unwrap();
        // A 10 x 10 world is 500 bytes and its image 400: only the newer image stays.
        let (wimg, map) = sessions
            .with(&a, |s| s.add_map(image(10), world(10)))
            .unwrap();
        let held = |id: u32| sessions.with(&a, |s| s.image(id)).is_ok();
        assert!(!held(first) && !held(second) && held(wimg));
        assert_eq!(sessions.with(&a, |s| Ok(s.bytes())).unwrap(), 900);
        // The world is now the least recently used: a new image forgets it, not its picture.
        sessions.with(&a, |s| s.image(wimg)).unwrap();
        sessions.with(&a, |s| s.add(image(10))).unwrap();
        let e = sessions
            .with(&a, |s| s.map(map))
            .err()
            .expect("forgotten")
            .to_string();
        assert!(e.contains("forgotten"), "{e}");
        assert_eq!(sessions.with(&a, |s| Ok(s.bytes())).unwrap(), 800);
        // A world larger than the session's budget is refused, naming its size.
        let e = sessions
            .with(&a, |s| s.add_map(image(10), world(20)))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("world is 20 x 20") && e.contains("at most"),
            "{e}"
        );
        // The cache: 10 x 10 costs are 500 bytes, more than the 200 left, so not kept; 6 x 6
        // (180 bytes) are, and count.
        let put = |side: usize| {
            sessions
                .with(&a, |s| {
                    Ok(s.cache_costmap("k".into(), Arc::new(costmap(side))))
                })
                .unwrap()
        };
        assert!(!put(10));
        assert!(put(6));
        assert_eq!(sessions.with(&a, |s| Ok(s.bytes())).unwrap(), 980);
        // A second session of 800 bytes takes the total to 1780 > 1500: the first goes.
        std::thread::sleep(std::time::Duration::from_millis(5));
        let b = sessions.open();
        sessions.with(&b, |s| s.add(image(10))).unwrap();
        sessions.with(&b, |s| s.add(image(10))).unwrap();
        assert!(
            sessions.with(&a, |_| Ok(())).is_err(),
            "the first session is forgotten"
        );
    }
}
