//! The HTTP API (documented in docs/STUDIO.md) and the embedded page.
//!
//! Every handler parses its own body so that a bad request gets the same one-line JSON error
//! the page shows (`{"error": "..."}`) with a 4xx status, never axum's plain-text rejections.
//! Inference, planning and world generation run on the blocking pool, so a slow costmap never
//! stalls another tab's request.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::extract::{DefaultBodyLimit, State};
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use image::RgbImage;
use pacer_core::colormap::cost_color;
use pacer_core::{Cell, Costmap};
use pacer_plan::{Planner, PlannerConfig, DEFAULT_LAMBDA};
use serde::Deserialize;
use serde_json::{json, Value};

use crate::error::{ApiError, ApiResult};
use crate::map::{Job, MapEntry, RunInput};
use crate::reply::{costmap_reply, CostsFormat};
use crate::session::StoredImage;
use crate::spec::{export_bundle, import_bundle, zip_files, ContextSpec};
use crate::Studio;

const INDEX_HTML: &str = include_str!("../assets/index.html");
const APP_JS: &str = include_str!("../assets/app.js");
const MAP_JS: &str = include_str!("../assets/map.js");
const STYLE_CSS: &str = include_str!("../assets/style.css");

/// The shipped example BEV frames and their masks (`examples/bev`, made by the
/// `bev_examples` example), embedded so that the binary needs no repository beside it.
const EXAMPLES: [(&str, &[u8], &[u8]); 2] = [
    (
        "campus_a",
        include_bytes!("../../../examples/bev/campus_a.png"),
        include_bytes!("../../../examples/bev/campus_a_mask.png"),
    ),
    (
        "campus_b",
        include_bytes!("../../../examples/bev/campus_b.png"),
        include_bytes!("../../../examples/bev/campus_b_mask.png"),
    ),
];

/// The studio's routes on `studio`.
pub fn router(studio: Arc<Studio>) -> Router {
    let max_body = studio.max_body;
    Router::new()
        .route(
            "/",
            get(|| async { page(INDEX_HTML, "text/html; charset=utf-8") }),
        )
        .route(
            "/app.js",
            get(|| async { page(APP_JS, "text/javascript; charset=utf-8") }),
        )
        .route(
            "/map.js",
            get(|| async { page(MAP_JS, "text/javascript; charset=utf-8") }),
        )
        .route(
            "/style.css",
            get(|| async { page(STYLE_CSS, "text/css; charset=utf-8") }),
        )
        .route("/api/info", get(info))
        .route("/api/terrains", get(terrains))
        .route("/api/terrains/{index}", get(terrain_png))
        .route("/api/sessions", post(open_session))
        .route("/api/sessions/{s}/images", post(upload))
        .route("/api/sessions/{s}/images/world", post(world_view))
        .route("/api/sessions/{s}/images/terrain", post(terrain_image))
        .route("/api/examples", get(examples))
        .route("/api/sessions/{s}/images/example", post(example_image))
        .route("/api/sessions/{s}/images/{id}", get(image_png))
        .route("/api/sessions/{s}/costmap", post(costmap))
        .route("/api/sessions/{s}/export/{kind}", post(export))
        .route("/api/sessions/{s}/import", post(import))
        .route("/api/worlds", get(worlds))
        .route("/api/sessions/{s}/maps/world", post(map_world))
        .route("/api/sessions/{s}/maps/folder", post(map_folder))
        .route("/api/sessions/{s}/maps/upload", post(map_upload))
        .route("/api/sessions/{s}/maps/{m}/run", post(map_run))
        .route("/api/sessions/{s}/jobs/{j}", get(job_status))
        .fallback(|| async { ApiError::NotFound("no such page or API route".into()) })
        .layer(DefaultBodyLimit::max(max_body))
        .with_state(studio)
}

fn page(body: &'static str, mime: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, mime),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

fn png_response(bytes: Vec<u8>) -> Response {
    ([(header::CONTENT_TYPE, "image/png")], bytes).into_response()
}

fn download(bytes: Vec<u8>, mime: &'static str, name: &str) -> Response {
    let disposition = format!("attachment; filename=\"{name}\"");
    (
        [
            (header::CONTENT_TYPE, mime.to_string()),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        bytes,
    )
        .into_response()
}

/// The body, or a 413 that says what the limit is.
fn body(b: Result<Bytes, BytesRejection>, max: usize) -> ApiResult<Bytes> {
    b.map_err(|e| {
        if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::TooLarge(format!(
                "the request is over the studio's limit of {max} bytes"
            ))
        } else {
            ApiError::BadRequest(format!("cannot read the request: {e}"))
        }
    })
}

/// A JSON request body as `T`, refused with the studio's own errors: 413 naming the limit,
/// 400 naming what is wrong with the JSON.
pub struct JsonBody<T>(pub T);

impl<T: serde::de::DeserializeOwned> axum::extract::FromRequest<Arc<Studio>> for JsonBody<T> {
    type Rejection = ApiError;

    async fn from_request(req: axum::extract::Request, st: &Arc<Studio>) -> ApiResult<Self> {
        let b = Bytes::from_request(req, st).await;
        Ok(JsonBody(parse(&body(b, st.max_body)?)?))
    }
}

/// A URL path's values as `T`, refused with the studio's own `{"error"}` (400) instead of
/// axum's plain-text "Invalid URL" when one does not parse (an image id that is not a number).
pub struct Path<T>(pub T);

impl<T: serde::de::DeserializeOwned + Send> axum::extract::FromRequestParts<Arc<Studio>>
    for Path<T>
{
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        st: &Arc<Studio>,
    ) -> ApiResult<Self> {
        <axum::extract::Path<T> as axum::extract::FromRequestParts<Arc<Studio>>>::from_request_parts(parts, st)
            .await
            .map(|axum::extract::Path(v)| Path(v))
            .map_err(|e| ApiError::BadRequest(e.body_text()))
    }
}

fn parse<T: serde::de::DeserializeOwned>(b: &[u8]) -> ApiResult<T> {
    serde_json::from_slice(b).map_err(|e| ApiError::BadRequest(format!("bad JSON request: {e}")))
}

async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> ApiResult<T> + Send + 'static,
) -> ApiResult<T> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ApiError::Internal(format!("a worker failed: {e}")))?
}

async fn info(State(st): State<Arc<Studio>>) -> Json<Value> {
    let lut: Vec<[u8; 3]> = (0..256).map(|i| cost_color(i as f32 / 255.0).0).collect();
    Json(json!({
        "model": st.model_name,
        "patch_size": st.patch_size,
        "max_pairs": pacer_core::context::MAX_PAIRS,
        "bev": [pacer_model::input::BEV_WIDTH, pacer_model::input::BEV_HEIGHT],
        "max_image_side": st.limits.max_side,
        "max_body_bytes": st.max_body,
        "default_lambda": DEFAULT_LAMBDA,
        "worlds": st.terrain.is_some(),
        "colormap": lut,
    }))
}

/// The gallery's textures, in library order: `(group/class, file, texture)`.
fn textures(st: &Studio) -> Vec<(String, &pacer_core::Texture)> {
    st.terrain
        .iter()
        .flat_map(|lib| lib.classes.iter())
        .flat_map(|c| {
            c.textures
                .iter()
                .map(move |t| (format!("{}/{}", c.group.dir_name(), c.name), t))
        })
        .collect()
}

async fn terrains(State(st): State<Arc<Studio>>) -> Json<Value> {
    let list: Vec<Value> = textures(&st)
        .iter()
        .enumerate()
        .map(|(i, (class, t))| {
            json!({"index": i, "class": class, "file": t.file,
                   "width": t.image.width(), "height": t.image.height(),
                   "url": format!("/api/terrains/{i}")})
        })
        .collect();
    Json(json!({ "terrains": list }))
}

fn texture(st: &Studio, index: usize) -> ApiResult<(String, RgbImage)> {
    textures(st)
        .into_iter()
        .nth(index)
        .map(|(c, t)| (format!("{c}/{}", t.file), t.image.clone()))
        .ok_or_else(|| ApiError::NotFound(format!("no terrain texture {index}")))
}

async fn terrain_png(
    State(st): State<Arc<Studio>>,
    Path(index): Path<usize>,
) -> ApiResult<Response> {
    let (_, img) = texture(&st, index)?;
    Ok(png_response(to_png(&img)?))
}

fn to_png(img: &RgbImage) -> ApiResult<Vec<u8>> {
    pacer_core::png_bytes(img).map_err(|e| ApiError::Internal(e.to_string()))
}

async fn open_session(State(st): State<Arc<Studio>>) -> Json<Value> {
    Json(json!({ "session": st.sessions.open() }))
}

fn image_json(id: u32, img: &StoredImage) -> Value {
    json!({"id": id, "width": img.rgb.width(), "height": img.rgb.height(), "name": img.name,
           "url": format!("images/{id}")})
}

fn store(st: &Studio, s: &str, img: StoredImage) -> ApiResult<Json<Value>> {
    let id = st.sessions.with(s, |sess| sess.add(img.clone()))?;
    Ok(Json(image_json(id, &img)))
}

/// `POST /api/sessions/{s}/images`: the body is a PNG or JPEG (a BEV frame or any image to cut
/// patches from). Dimensions are checked from the header before decoding.
async fn upload(
    State(st): State<Arc<Studio>>,
    Path(s): Path<String>,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult<Json<Value>> {
    let bytes = body(b, st.max_body)?;
    if bytes.is_empty() {
        return Err(ApiError::BadRequest("the upload is empty".into()));
    }
    let st2 = st.clone();
    let img = blocking(move || {
        let img = st2
            .limits
            .decode_bytes(&bytes, "upload")
            .map_err(ApiError::Unprocessable)?;
        if !img.color().has_color() {
            return Err(ApiError::Unprocessable(format!(
                "the upload is a grayscale image ({:?}); pacer reads colour: give an RGB or RGBA image",
                img.color()
            )));
        }
        Ok(img.to_rgb8())
    })
    .await?;
    let n = (img.width() * img.height()) as usize;
    store(
        &st,
        &s,
        StoredImage {
            rgb: Arc::new(img),
            valid: Arc::new(vec![true; n]),
            name: "upload".into(),
        },
    )
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct WorldReq {
    seed: u64,
}

/// `POST /api/sessions/{s}/images/world` `{"seed": N}`: the demo's view of the held-out world
/// of seed N (worlds no network trained on), with its validity mask.
async fn world_view(
    State(st): State<Arc<Studio>>,
    Path(s): Path<String>,
    JsonBody(req): JsonBody<WorldReq>,
) -> ApiResult<Json<Value>> {
    if req.seed > 1_000_000 {
        return Err(ApiError::BadRequest("world seeds are 0..=1000000".into()));
    }
    let st2 = st.clone();
    let ex = blocking(move || {
        let lib = library(&st2)?.0;
        let cfg = pacer_eval::demo::DemoConfig {
            seed: req.seed,
            ..Default::default()
        };
        pacer_eval::demo::demo_example(lib, &cfg).map_err(|e| ApiError::Internal(e.to_string()))
    })
    .await?;
    store(
        &st,
        &s,
        StoredImage {
            rgb: Arc::new(ex.bev),
            valid: Arc::new(ex.valid),
            name: format!("world seed {}", req.seed),
        },
    )
}

async fn examples() -> Json<Value> {
    Json(json!({ "examples": EXAMPLES.iter().map(|e| e.0).collect::<Vec<_>>() }))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ExampleReq {
    name: String,
}

/// `POST /api/sessions/{s}/images/example` `{"name"}`: a shipped example BEV with its mask.
async fn example_image(
    State(st): State<Arc<Studio>>,
    Path(s): Path<String>,
    JsonBody(req): JsonBody<ExampleReq>,
) -> ApiResult<Json<Value>> {
    let (name, png, mask) = EXAMPLES
        .iter()
        .find(|e| e.0 == req.name)
        .ok_or_else(|| ApiError::NotFound(format!("no example `{}`", req.name)))?;
    let limits = st.limits;
    let decode = |bytes: &[u8]| {
        limits
            .decode_bytes(bytes, "example")
            .map_err(|e| ApiError::Internal(format!("the shipped example {name}: {e}")))
    };
    let rgb = decode(png)?.to_rgb8();
    let valid = decode(mask)?
        .to_luma8()
        .pixels()
        .map(|p| p[0] > 0)
        .collect();
    store(
        &st,
        &s,
        StoredImage {
            rgb: Arc::new(rgb),
            valid: Arc::new(valid),
            name: format!("example {name}"),
        },
    )
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TerrainReq {
    index: usize,
}

/// `POST /api/sessions/{s}/images/terrain` `{"index": K}`: gallery texture K as a session image
/// to cut patches from.
async fn terrain_image(
    State(st): State<Arc<Studio>>,
    Path(s): Path<String>,
    JsonBody(req): JsonBody<TerrainReq>,
) -> ApiResult<Json<Value>> {
    let (name, img) = texture(&st, req.index)?;
    let n = (img.width() * img.height()) as usize;
    store(
        &st,
        &s,
        StoredImage {
            rgb: Arc::new(img),
            valid: Arc::new(vec![true; n]),
            name: format!("terrain {name}"),
        },
    )
}

async fn image_png(
    State(st): State<Arc<Studio>>,
    Path((s, id)): Path<(String, u32)>,
) -> ApiResult<Response> {
    let img = st.sessions.with(&s, |sess| sess.image(id))?;
    Ok(png_response(blocking(move || to_png(&img.rgb)).await?))
}

/// What the page asks for after every change.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostmapRequest {
    /// Session image id of the BEV.
    pub bev: u32,
    /// Patches and pairs.
    pub context: ContextSpec,
    /// `[row, col]` start cell of the path (with `goal`).
    #[serde(default)]
    pub start: Option<[usize; 2]>,
    /// `[row, col]` goal cell.
    #[serde(default)]
    pub goal: Option<[usize; 2]>,
    /// Weight of terrain cost against length; default [`DEFAULT_LAMBDA`].
    #[serde(default)]
    pub lambda: Option<f32>,
    /// How the reply's costs are encoded (`"json"`, the default, or the compact `"f32"`).
    #[serde(default)]
    pub format: CostsFormat,
}

/// A computed costmap (and path) with what it cost.
struct Computed {
    map: Arc<Costmap>,
    plan: Option<Result<pacer_plan::Plan, String>>,
    context_cached: bool,
    costmap_cached: bool,
    context_ms: f64,
    costmap_ms: f64,
    plan_ms: f64,
    warnings: Vec<String>,
}

/// The costmap of `req` in session `s`, through the session's caches.
async fn compute(st: &Arc<Studio>, s: &str, req: CostmapRequest) -> ApiResult<Computed> {
    req.context.check()?;
    let ctx_key = req.context.key(st.patch_size)?;
    let map_key = format!("bev {}#{ctx_key}", req.bev);
    let (bev, cached_ctx, cached_map, images) = st.sessions.with(s, |sess| {
        let bev = sess.image(req.bev)?;
        let ctx = sess.cached_context(&ctx_key);
        let map = sess.cached_costmap(&map_key);
        Ok((bev, ctx, map, patch_images(sess, &req.context)?))
    })?;
    let st2 = st.clone();
    let spec = req.context.clone();
    let (start, goal, lambda) = (req.start, req.goal, req.lambda);
    if start.is_some() != goal.is_some() {
        return Err(ApiError::BadRequest(
            "give both `start` and `goal`, or neither".into(),
        ));
    }
    // Only the network waits its turn; a request answered from the caches (a moved start or
    // goal, a new lambda) goes straight to planning.
    let turn = if cached_ctx.is_none() || cached_map.is_none() {
        Some(
            st.infer
                .acquire()
                .await
                .map_err(|e| ApiError::Internal(format!("the inference queue closed: {e}")))?,
        )
    } else {
        None
    };
    let (enc, map, stage) = blocking(move || {
        let t0 = Instant::now();
        let context_cached = cached_ctx.is_some();
        let enc = match cached_ctx {
            Some(c) => c,
            None => encode(&st2, &spec, &images)?,
        };
        let t1 = Instant::now();
        let mut warnings = Vec::new();
        let costmap_cached = cached_map.is_some();
        let map = match cached_map {
            Some(m) => m,
            None => {
                let (w, h) = bev.rgb.dimensions();
                if u64::from(w) * u64::from(h) > crate::MAX_COSTMAP_CELLS {
                    return Err(ApiError::Unprocessable(format!(
                        "the BEV is {w} x {h} (width x height); the studio costs BEVs of at most \
                         {} cells ({} x {}); downscale it, or use `pacer costmap`",
                        crate::MAX_COSTMAP_CELLS,
                        crate::MAX_COSTMAP_SIDES.0,
                        crate::MAX_COSTMAP_SIDES.1
                    )));
                }
                if pacer_model::fit::size_rule(w, h).map_err(ApiError::Unprocessable)? {
                    warnings.push(format!(
                        "the BEV is {w} x {h}; the network reads {} x {}, so it was resized and the costmap scaled back",
                        pacer_model::input::BEV_WIDTH,
                        pacer_model::input::BEV_HEIGHT
                    ));
                }
                let fitted = pacer_model::fit_bev((*bev.rgb).clone(), (*bev.valid).clone())
                    .map_err(|e| ApiError::Unprocessable(format!("BEV: {e}")))?;
                let m = st2
                    .model
                    .costmap(&fitted.image, &fitted.valid, &enc)
                    .and_then(|m| fitted.restore(m))
                    .map_err(|e| ApiError::Internal(format!("inference failed: {e}")))?;
                Arc::new(m)
            }
        };
        let ms = |a: Instant, b: Instant| (b - a).as_secs_f64() * 1e3;
        let stage = (context_cached, costmap_cached, ms(t0, t1), ms(t1, Instant::now()), warnings);
        Ok((enc, map, stage))
    })
    .await?;
    drop(turn);
    let (context_cached, costmap_cached, context_ms, costmap_ms, warnings) = stage;
    let t2 = Instant::now();
    let plan = match (start, goal) {
        (Some(a), Some(b)) => {
            let m = map.clone();
            Some(blocking(move || plan_on(&m, a, b, lambda)).await?)
        }
        _ => None,
    };
    let out = Computed {
        map,
        plan,
        context_cached,
        costmap_cached,
        context_ms,
        costmap_ms,
        plan_ms: t2.elapsed().as_secs_f64() * 1e3,
        warnings,
    };
    for w in &out.warnings {
        tracing::warn!("session {}…: {w}", &s[..s.len().min(6)]);
    }
    let map = out.map.clone();
    st.sessions.with(s, |sess| {
        sess.set_caches((ctx_key, enc), (map_key, map));
        Ok(())
    })?;
    Ok(out)
}

/// The session images a spec's patches are cut from.
fn patch_images(
    sess: &crate::session::Session,
    spec: &ContextSpec,
) -> ApiResult<HashMap<u32, Arc<RgbImage>>> {
    let mut images = HashMap::new();
    for p in &spec.patches {
        images.insert(p.image, sess.image(p.image)?.rgb);
    }
    Ok(images)
}

/// The spec's context, cut from `images` and encoded for the fast path.
fn encode(
    st: &Studio,
    spec: &ContextSpec,
    images: &HashMap<u32, Arc<RgbImage>>,
) -> ApiResult<Arc<pacer_model::fast::EncodedContext>> {
    let image = |id: u32| {
        images
            .get(&id)
            .cloned()
            .ok_or_else(|| ApiError::NotFound(format!("no image {id} in this session")))
    };
    let ctx = spec.context(st.patch_size, &image)?;
    let enc = st
        .model
        .encode_context(&ctx)
        .map_err(|e| ApiError::Unprocessable(format!("the context does not fit the model: {e}")))?;
    Ok(Arc::new(enc))
}

/// A* from `start` to `goal` (`[row, col]`); an unreachable goal is a result, not an error.
fn plan_on(
    map: &Costmap,
    start: [usize; 2],
    goal: [usize; 2],
    lambda: Option<f32>,
) -> ApiResult<Result<pacer_plan::Plan, String>> {
    let cfg = PlannerConfig {
        lambda: lambda.unwrap_or(DEFAULT_LAMBDA),
        ..PlannerConfig::default()
    };
    cfg.validate()
        .map_err(|e| ApiError::BadRequest(e.to_string()))?;
    for (what, [r, c]) in [("start", start), ("goal", goal)] {
        if r >= map.height() || c >= map.width() {
            return Err(ApiError::Unprocessable(format!(
                "the {what} [{r}, {c}] (row, col) is outside the {} x {} (width x height) costmap",
                map.width(),
                map.height()
            )));
        }
    }
    let mut planner = Planner::new(cfg).map_err(|e| ApiError::BadRequest(e.to_string()))?;
    let (a, b): (Cell, Cell) = ((start[0], start[1]), (goal[0], goal[1]));
    Ok(planner.plan(map, a, b).map_err(|e| e.to_string()))
}

fn path_json(plan: &Option<Result<pacer_plan::Plan, String>>) -> Value {
    match plan {
        None => json!({"path": null}),
        Some(Ok(p)) => json!({
            "path": p.path.iter().map(|&(r, c)| [r, c]).collect::<Vec<_>>(),
            "path_cost": p.cost,
            "path_length_cells": p.length_cells,
        }),
        Some(Err(e)) => json!({"path": null, "plan_error": e}),
    }
}

/// `POST /api/sessions/{s}/costmap`: [`CostmapRequest`] in; the costs (row-major, `null` where
/// masked, or the binary layout of [`crate::reply`]), the path, and the time each stage took
/// out.
async fn costmap(
    State(st): State<Arc<Studio>>,
    Path(s): Path<String>,
    JsonBody(req): JsonBody<CostmapRequest>,
) -> ApiResult<Response> {
    let t = Instant::now();
    let format = req.format;
    let out = compute(&st, &s, req).await?;
    let mut v = json!({
        "width": out.map.width(),
        "height": out.map.height(),
        "resolution": crate::as_written(f64::from(out.map.resolution)),
        "cached": {"context": out.context_cached, "costmap": out.costmap_cached},
        "warnings": out.warnings,
    });
    let obj = v.as_object_mut().expect("object");
    if let Value::Object(p) = path_json(&out.plan) {
        obj.extend(p);
    }
    obj.insert(
        "timing_ms".into(),
        json!({"context": out.context_ms, "costmap": out.costmap_ms, "plan": out.plan_ms,
               "server": t.elapsed().as_secs_f64() * 1e3}),
    );
    let map = out.map.clone();
    blocking(move || costmap_reply(v, &map, format)).await
}

/// `POST /api/sessions/{s}/export/{kind}`: the same body as `costmap`; `kind` is one of
/// `costmap.png`, `costmap.npy`, `costmap_nav2.zip` (map_server YAML + PGM), `path.json`,
/// `context.zip` (`context.yaml` + patches, what `pacer costmap --context` reads).
async fn export(
    State(st): State<Arc<Studio>>,
    Path((s, kind)): Path<(String, String)>,
    JsonBody(req): JsonBody<CostmapRequest>,
) -> ApiResult<Response> {
    if kind == "context.zip" {
        req.context.check()?;
        let images = st
            .sessions
            .with(&s, |sess| patch_images(sess, &req.context))?;
        let ps = st.patch_size;
        let spec = req.context.clone();
        let zip = blocking(move || {
            let ctx = spec.context(ps, &|id| {
                images
                    .get(&id)
                    .cloned()
                    .ok_or_else(|| ApiError::NotFound(format!("no image {id}")))
            })?;
            export_bundle(&ctx, &spec)
        })
        .await?;
        return Ok(download(zip, "application/zip", "context.zip"));
    }
    let out = compute(&st, &s, req).await?;
    let map = out.map.clone();
    let ierr = |e: pacer_core::CoreError| ApiError::Internal(e.to_string());
    Ok(match kind.as_str() {
        "costmap.png" => download(to_png(&pacer_core::colormap::heatmap_image(&map))?, "image/png", "costmap.png"),
        "costmap.npy" => download(map.npy_bytes().map_err(ierr)?, "application/octet-stream", "costmap.npy"),
        "costmap_nav2.zip" => {
            let (yaml, pgm) = map.nav2_bytes("costmap.pgm").map_err(ierr)?;
            let zip = zip_files(&[("costmap.yaml", &yaml), ("costmap.pgm", &pgm)])?;
            download(zip, "application/zip", "costmap_nav2.zip")
        }
        "path.json" => {
            let v = path_json(&out.plan);
            download(serde_json::to_vec_pretty(&v).map_err(|e| ApiError::Internal(e.to_string()))?, "application/json", "path.json")
        }
        other => {
            return Err(ApiError::NotFound(format!(
                "no export `{other}`; there are costmap.png, costmap.npy, costmap_nav2.zip, path.json, context.zip"
            )))
        }
    })
}

/// `POST /api/sessions/{s}/import`: a context bundle (zip) in; each patch becomes a session
/// image, and the spec that rebuilds the context comes back for the page to show.
async fn import(
    State(st): State<Arc<Studio>>,
    Path(s): Path<String>,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult<Json<Value>> {
    let bytes = body(b, st.max_body)?;
    let limits = st.limits;
    let imported = blocking(move || import_bundle(&bytes, &limits)).await?;
    let mut spec = ContextSpec {
        patches: Vec::new(),
        pairs: Vec::new(),
    };
    let mut images = Vec::new();
    st.sessions.with(&s, |sess| {
        for (k, sides) in imported.pairs.into_iter().enumerate() {
            let mut ids = Vec::with_capacity(2);
            for (side, (img, terrain)) in ["preferred", "other"].iter().zip(sides) {
                let (w, h) = img.dimensions();
                let stored = StoredImage {
                    valid: Arc::new(vec![true; (w * h) as usize]),
                    rgb: Arc::new(img),
                    name: format!("imported pair {} {side}", k + 1),
                };
                let id = sess.add(stored.clone())?;
                images.push(image_json(id, &stored));
                // Named after the session image, which is never reused, so a second import of
                // one bundle cannot repeat an id the page may still hold.
                let pid = format!("imported{id}");
                spec.patches.push(crate::spec::PatchSpec {
                    id: pid.clone(),
                    image: id,
                    crop: [0, 0, w, h],
                    terrain,
                });
                ids.push(pid);
            }
            spec.pairs.push([ids[0].clone(), ids[1].clone()]);
        }
        Ok(())
    })?;
    Ok(Json(json!({"context": spec, "images": images})))
}

fn library(
    st: &Studio,
) -> ApiResult<(
    &pacer_core::TerrainLibrary,
    &pacer_eval::scenario::Orderings,
)> {
    match (&st.terrain, &st.orderings) {
        (Some(l), Some(o)) => Ok((l, o)),
        _ => Err(ApiError::NotFound(
            "the studio was started without a terrain library".into(),
        )),
    }
}

/// Stores a world and its image in session `s`.
fn store_map(
    st: &Studio,
    s: &str,
    world: pacer_data::World,
    name: String,
) -> ApiResult<Json<Value>> {
    let (_, orderings) = library(st)?;
    let entry = MapEntry::new(world, name.clone(), orderings)?;
    let img = StoredImage {
        valid: Arc::new(vec![true; entry.world.labels.len()]),
        rgb: Arc::new(entry.world.rgb.clone()),
        name,
    };
    st.sessions.with(s, |sess| {
        let (image, id) = sess.add_map(img.clone(), entry)?;
        let mut v = sess.map(id)?.describe(id);
        v["image"] = image_json(image, &img);
        Ok(Json(v))
    })
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MapWorldReq {
    seed: u64,
    #[serde(default = "campus")]
    style: String,
    #[serde(default = "default_side")]
    size: usize,
}

fn campus() -> String {
    "campus".into()
}

fn default_side() -> usize {
    1024
}

/// `POST /api/sessions/{s}/maps/world` `{"seed", "style": "campus"|"novel", "size"}`: a
/// generated world, as `pacer data world` makes it.
async fn map_world(
    State(st): State<Arc<Studio>>,
    Path(s): Path<String>,
    JsonBody(req): JsonBody<MapWorldReq>,
) -> ApiResult<Json<Value>> {
    let st2 = st.clone();
    let (style, seed, size) = (req.style.clone(), req.seed, req.size);
    let world =
        blocking(move || crate::map::generate(library(&st2)?.0, &style, seed, size)).await?;
    store_map(
        &st,
        &s,
        world,
        format!("{} world seed {}", req.style, req.seed),
    )
}

async fn worlds(State(st): State<Arc<Studio>>) -> Json<Value> {
    let names = st
        .worlds
        .as_deref()
        .map(crate::map::folder_worlds)
        .unwrap_or_default();
    Json(json!({ "worlds": names }))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FolderReq {
    name: String,
}

/// `POST /api/sessions/{s}/maps/folder` `{"name"}`: a world of the `--worlds` folder, named as
/// `GET /api/worlds` lists it (any other name, and so any path, is refused).
async fn map_folder(
    State(st): State<Arc<Studio>>,
    Path(s): Path<String>,
    JsonBody(req): JsonBody<FolderReq>,
) -> ApiResult<Json<Value>> {
    let dir = st
        .worlds
        .clone()
        .ok_or_else(|| ApiError::NotFound("the studio was started without --worlds".into()))?;
    if !crate::map::folder_worlds(&dir).contains(&req.name) {
        return Err(ApiError::NotFound(format!(
            "no world `{}` in the worlds folder",
            req.name
        )));
    }
    let path = dir.join(&req.name);
    let world = blocking(move || {
        pacer_data::World::load(&path).map_err(|e| ApiError::Unprocessable(e.to_string()))
    })
    .await?;
    store_map(&st, &s, world, req.name)
}

/// `POST /api/sessions/{s}/maps/upload`: a zip of `world.png`, `labels.png`, `legend.json`.
async fn map_upload(
    State(st): State<Arc<Studio>>,
    Path(s): Path<String>,
    b: Result<Bytes, BytesRejection>,
) -> ApiResult<Json<Value>> {
    let bytes = body(b, st.max_body)?;
    let limits = st.limits;
    let world = blocking(move || crate::map::from_zip(&bytes, &limits)).await?;
    store_map(&st, &s, world, "uploaded world".into())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RunReq {
    context: ContextSpec,
    start: [usize; 2],
    goal: [usize; 2],
    #[serde(default)]
    lambda: Option<f32>,
    #[serde(default = "realistic")]
    preference: String,
}

fn realistic() -> String {
    "realistic".into()
}

/// `POST /api/sessions/{s}/maps/{m}/run`: starts the simulation of the context from start to
/// goal; answers `{"job"}` at once, and `GET .../jobs/{job}` reports progress and the result.
async fn map_run(
    State(st): State<Arc<Studio>>,
    Path((s, m)): Path<(String, u32)>,
    JsonBody(req): JsonBody<RunReq>,
) -> ApiResult<Json<Value>> {
    let preference = match req.preference.as_str() {
        "realistic" => pacer_eval::scenario::PreferenceKind::Realistic,
        "inverted" => pacer_eval::scenario::PreferenceKind::Inverted,
        other => {
            return Err(ApiError::BadRequest(format!(
                "preference `{other}`: realistic or inverted"
            )))
        }
    };
    let lambda = req.lambda.unwrap_or(DEFAULT_LAMBDA);
    PlannerConfig {
        lambda,
        ..PlannerConfig::default()
    }
    .validate()
    .map_err(|e| ApiError::BadRequest(e.to_string()))?;
    library(&st)?;
    req.context.check()?;
    let (entry, images) = st.sessions.with(&s, |sess| {
        Ok((sess.map(m)?, patch_images(sess, &req.context)?))
    })?;
    let st2 = st.clone();
    let spec = req.context.clone();
    let context = blocking(move || encode(&st2, &spec, &images)).await?;
    let input = RunInput {
        world: entry.world.clone(),
        env: entry.env,
        preference,
        context,
        start: (req.start[0], req.start[1]),
        goal: (req.goal[0], req.goal[1]),
        lambda,
    };
    crate::map::check_run(&input)?;
    let job = Arc::new(Job {
        max_steps: pacer_eval::sim::SimConfig::default().max_steps,
        ..Job::default()
    });
    let id = st.sessions.with(&s, |sess| sess.add_job(job.clone()))?;
    let st3 = st.clone();
    tokio::task::spawn_blocking(move || {
        let (_, orderings) = library(&st3).expect("checked above");
        let out = crate::map::run(&st3.model, orderings, &input, &job).map_err(|e| e.to_string());
        if let Err(e) = &out {
            tracing::warn!("simulation failed: {e}");
        }
        *job.done.lock().unwrap_or_else(|p| p.into_inner()) = Some(out);
    });
    Ok(Json(json!({ "job": id })))
}

async fn job_status(
    State(st): State<Arc<Studio>>,
    Path((s, j)): Path<(String, u32)>,
) -> ApiResult<Json<Value>> {
    let job = st.sessions.with(&s, |sess| {
        sess.jobs
            .get(&j)
            .cloned()
            .ok_or_else(|| ApiError::NotFound(format!("no simulation {j} in this session")))
    })?;
    Ok(Json(job.status()))
}
