//! What the API and browser tests share: one loaded studio, requests on its router, and the
//! held-out demo view with the blocks of its two largest terrains.

use std::sync::{Arc, OnceLock};

use axum::body::Body;
use axum::http::{Request, StatusCode};
use http_body_util::BodyExt;
use pacer_core::TerrainLibrary;
use pacer_studio::{Studio, StudioConfig};
use serde_json::Value;
use tower::ServiceExt;

/// The shipped model and terrain, loaded once for every test of this binary.
pub fn studio() -> Arc<Studio> {
    static S: OnceLock<Arc<Studio>> = OnceLock::new();
    S.get_or_init(|| Studio::load(&StudioConfig::shipped()).expect("the shipped studio loads"))
        .clone()
}

/// A response: status, content type and body bytes.
pub struct Reply {
    pub status: StatusCode,
    pub content_type: String,
    pub body: Vec<u8>,
}

impl Reply {
    pub fn json(&self) -> Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| {
            panic!(
                "{}: not JSON ({e}): {}",
                self.status,
                String::from_utf8_lossy(&self.body)
            )
        })
    }

    /// The `error` message of a JSON error reply.
    pub fn error(&self) -> String {
        self.json()["error"]
            .as_str()
            .expect("an error message")
            .to_string()
    }
}

/// Sends one request to a fresh router of `studio`.
pub async fn send(studio: &Arc<Studio>, method: &str, uri: &str, body: Vec<u8>) -> Reply {
    let req = Request::builder()
        .method(method)
        .uri(uri)
        .body(Body::from(body))
        .expect("request");
    let resp = pacer_studio::router(studio.clone())
        .oneshot(req)
        .await
        .expect("infallible");
    let status = resp.status();
    let content_type = resp
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap_or("").to_string())
        .unwrap_or_default();
    let body = resp
        .into_body()
        .collect()
        .await
        .expect("body")
        .to_bytes()
        .to_vec();
    Reply {
        status,
        content_type,
        body,
    }
}

/// POSTs JSON.
pub async fn post_json(studio: &Arc<Studio>, uri: &str, v: &Value) -> Reply {
    send(studio, "POST", uri, serde_json::to_vec(v).unwrap()).await
}

/// A new session's `/api/sessions/{token}` prefix.
pub async fn session(studio: &Arc<Studio>) -> String {
    let r = send(studio, "POST", "/api/sessions", Vec::new()).await;
    assert_eq!(r.status, StatusCode::OK);
    format!("/api/sessions/{}", r.json()["session"].as_str().unwrap())
}

/// The demo view of world seed 0 (what `images/world {"seed": 0}` loads) and 32 x 32 blocks
/// of its two largest terrains: `(example, [blocks of A, blocks of B])`, three blocks each,
/// non-overlapping, wholly one terrain and valid. Blocks are `[x, y]` top-left corners.
pub fn demo_view() -> &'static (pacer_data::dataset::Example, [Vec<[u32; 2]>; 2]) {
    static V: OnceLock<(pacer_data::dataset::Example, [Vec<[u32; 2]>; 2])> = OnceLock::new();
    V.get_or_init(|| {
        let lib = TerrainLibrary::load(&pacer_core::terrain::bundled_terrain_dir()).unwrap();
        let ex =
            pacer_eval::demo::demo_example(&lib, &pacer_eval::demo::DemoConfig::default()).unwrap();
        let labels: Vec<(u16, Vec<[u32; 2]>)> = pacer_eval::demo::pure_blocks(&ex, 32)
            .into_iter()
            .filter(|(_, b)| b.len() >= 3)
            .collect();
        assert!(
            labels.len() >= 2,
            "the demo view has two terrains with three pure blocks each"
        );
        let pick = |k: usize| labels[k].1[..3].to_vec();
        (ex, [pick(0), pick(1)])
    })
}

/// A context spec of two pairs, (A block i > B block i) for i = 0, 1, on session image `bev`.
pub fn two_pairs(bev: u32, blocks: &[Vec<[u32; 2]>; 2]) -> Value {
    let patch = |id: &str, b: [u32; 2]| serde_json::json!({"id": id, "image": bev, "crop": [b[0], b[1], 32, 32]});
    serde_json::json!({
        "patches": [patch("a0", blocks[0][0]), patch("b0", blocks[1][0]),
                    patch("a1", blocks[0][1]), patch("b1", blocks[1][1])],
        "pairs": [["a0", "b0"], ["a1", "b1"]],
    })
}

/// Mean of `costs` (row-major, width `w`) over the 32 x 32 block at `b`.
pub fn block_mean(costs: &[f32], w: u32, b: [u32; 2]) -> f32 {
    let mut s = 0.0;
    for y in b[1]..b[1] + 32 {
        for x in b[0]..b[0] + 32 {
            s += costs[(y * w + x) as usize];
        }
    }
    s / 1024.0
}
