//! Bounded load check of the studio on loopback: C concurrent clients (browser tabs), each with
//! its own session and world view, send R costmap requests each, every one with a changed
//! context (the pairs swap), so none is answered from the cache. Prints p50 / p99 / max latency
//! and the error count.
//!
//! `cargo run --release -p pacer-studio --example load -- [CLIENTS] [REQUESTS]` (default 8 50).

use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::body::Bytes;
use http_body_util::{BodyExt, Full};
use hyper_util::client::legacy::Client;
use hyper_util::rt::TokioExecutor;
use pacer_studio::{Studio, StudioConfig};
use serde_json::{json, Value};

type Http = Client<hyper_util::client::legacy::connect::HttpConnector, Full<Bytes>>;

async fn post(http: &Http, url: &str, body: &Value) -> Result<Value, String> {
    let req = axum::http::Request::post(url)
        .header("content-type", "application/json")
        .body(Full::new(Bytes::from(serde_json::to_vec(body).unwrap())))
        .map_err(|e| e.to_string())?;
    let resp = http.request(req).await.map_err(|e| e.to_string())?;
    let status = resp.status();
    let bytes = resp
        .into_body()
        .collect()
        .await
        .map_err(|e| e.to_string())?
        .to_bytes();
    if !status.is_success() {
        return Err(format!("{status}: {}", String::from_utf8_lossy(&bytes)));
    }
    serde_json::from_slice(&bytes).map_err(|e| e.to_string())
}

async fn client(
    http: Http,
    base: String,
    k: u64,
    requests: usize,
    ready: Arc<tokio::sync::Barrier>,
) -> (Vec<f64>, usize) {
    let s = post(&http, &format!("{base}/api/sessions"), &json!({}))
        .await
        .expect("session");
    let s = format!("{base}/api/sessions/{}", s["session"].as_str().unwrap());
    let img = post(&http, &format!("{s}/images/world"), &json!({"seed": k}))
        .await
        .expect("world view");
    let bev = img["id"].clone();
    let p = |id: &str, x: u32, y: u32| json!({"id": id, "image": bev, "crop": [x, y, 32, 32]});
    let patches = json!([
        p("a", 112, 96),
        p("b", 40, 80),
        p("c", 184, 80),
        p("d", 112, 40)
    ]);
    // Every client has its world view before any is timed: generating one is seconds of CPU.
    ready.wait().await;
    let (mut lat, mut errors) = (Vec::with_capacity(requests), 0);
    for i in 0..requests {
        let pairs = if i % 2 == 0 {
            json!([["a", "b"], ["c", "d"]])
        } else {
            json!([["b", "a"], ["d", "c"]])
        };
        let req = json!({"bev": bev, "context": {"patches": patches, "pairs": pairs},
                         "start": [120, 128], "goal": [20, 128]});
        let t = Instant::now();
        match post(&http, &format!("{s}/costmap"), &req).await {
            Ok(v) => {
                assert_eq!(
                    v["cached"]["context"],
                    json!(false),
                    "every request is a new context"
                );
                lat.push(t.elapsed().as_secs_f64() * 1e3);
            }
            Err(e) => {
                eprintln!("client {k} request {i}: {e}");
                errors += 1;
            }
        }
    }
    (lat, errors)
}

fn main() {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("a count"))
        .collect();
    let clients = args.first().copied().unwrap_or(8);
    let requests = args.get(1).copied().unwrap_or(50);
    let studio = Studio::load(&StudioConfig::shipped()).expect("the shipped studio loads");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async move {
        let (tx, rx) = tokio::sync::oneshot::channel();
        tokio::spawn(pacer_studio::serve(studio, "127.0.0.1:0".parse().unwrap(), move |a| {
            let _ = tx.send(a);
        }));
        let addr = tokio::time::timeout(Duration::from_secs(30), rx).await.unwrap().unwrap();
        let base = format!("http://{addr}");
        let http: Http = Client::builder(TokioExecutor::new()).build_http();
        let ready = Arc::new(tokio::sync::Barrier::new(clients + 1));
        let tasks: Vec<_> = (0..clients as u64)
            .map(|k| tokio::spawn(client(http.clone(), base.clone(), k, requests, ready.clone())))
            .collect();
        ready.wait().await;
        let t = Instant::now();
        let (mut all, mut errors) = (Vec::new(), 0);
        for task in tasks {
            let (lat, e) = task.await.unwrap();
            all.extend(lat);
            errors += e;
        }
        let wall = t.elapsed().as_secs_f64();
        all.sort_by(f64::total_cmp);
        let q = |p: f64| all[((all.len() as f64 - 1.0) * p).round() as usize];
        println!(
            "{clients} clients x {requests} costmap requests (new context each, with A*): {} ok, {errors} errors; \
             latency p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms; {:.1} requests/s over {wall:.1} s",
            all.len(), q(0.5), q(0.99), q(1.0), all.len() as f64 / wall
        );
    });
}
