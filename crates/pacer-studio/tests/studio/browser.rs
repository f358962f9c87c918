//! The page in a real browser: Debian's headless Chromium, driven by chromedriver over
//! WebDriver (fantoccini). Loads a world view, cuts four patches by mouse drags, forms two
//! pairs, reads the heatmap canvas over a block of each terrain, swaps the pairs and sees the
//! costs flip, then clicks a start and a goal and sees the path drawn.
//!
//! Where no Chromium is installed it says so and returns, except under CI (`CI` set), where
//! `.ci/run` installs it and its absence is a failure.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::actions::{InputSource, MouseActions, PointerAction, MOUSE_BUTTON_LEFT};
use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::{json, Value};

use crate::common::*;

fn tool(env: &str, default: &str) -> Option<PathBuf> {
    let p = std::env::var_os(env)
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(default));
    p.exists().then_some(p)
}

/// chromedriver, killed when the test ends however it ends.
struct Driver(Child);

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn start_driver(driver: &PathBuf) -> (Driver, u16) {
    let port = free_port();
    let child = Command::new(driver)
        .arg(format!("--port={port}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: cannot start: {e}", driver.display()));
    let d = Driver(child);
    let t = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "chromedriver did not listen on {port}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    (d, port)
}

/// The studio on a loopback port of its own thread.
fn start_studio() -> SocketAddr {
    let (tx, rx) = std::sync::mpsc::channel();
    let st = studio();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(pacer_studio::serve(
            st,
            "127.0.0.1:0".parse().unwrap(),
            move |a| {
                tx.send(a).unwrap();
            },
        ))
        .unwrap();
    });
    rx.recv_timeout(Duration::from_secs(30))
        .expect("the studio starts")
}

async fn js(c: &Client, script: &str) -> Value {
    c.execute(script, Vec::new())
        .await
        .unwrap_or_else(|e| panic!("{script}: {e}"))
}

async fn wait_js(c: &Client, cond: &str, what: &str, secs: u64) {
    let t = Instant::now();
    loop {
        if js(c, &format!("return !!({cond});")).await == json!(true) {
            return;
        }
        if t.elapsed() > Duration::from_secs(secs) {
            let err = js(
                c,
                "return window.studioStats && window.studioStats.lastError;",
            )
            .await;
            panic!("timed out waiting for {what} (page error: {err})");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Viewport position of image pixel `(x, y)` (plus a third of a pixel, so rounding lands on
/// the pixel) of canvas `id`, which shows its image at `scale` canvas pixels per pixel.
async fn at(c: &Client, id: &str, x: f64, y: f64, scale: f64) -> (i64, i64) {
    let r = js(
        c,
        &format!(
            "const e = document.getElementById('{id}'); e.scrollIntoView({{block: 'nearest'}});
         const r = e.getBoundingClientRect(); return [r.left, r.top, r.width / e.width];"
        ),
    )
    .await;
    let f = |i: usize| r[i].as_f64().unwrap();
    let k = scale * f(2);
    (
        (f(0) + (x + 0.33) * k).round() as i64,
        (f(1) + (y + 0.33) * k).round() as i64,
    )
}

async fn drag(c: &Client, id: &str, from: (f64, f64), to: (f64, f64)) {
    let (x0, y0) = at(c, id, from.0, from.1, 3.0).await;
    let (x1, y1) = at(c, id, to.0, to.1, 3.0).await;
    let mouse = MouseActions::new("mouse".into())
        .then(PointerAction::MoveTo {
            duration: None,
            x: x0,
            y: y0,
        })
        .then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        })
        .then(PointerAction::MoveTo {
            duration: Some(Duration::from_millis(60)),
            x: (x0 + x1) / 2,
            y: (y0 + y1) / 2,
        })
        .then(PointerAction::MoveTo {
            duration: Some(Duration::from_millis(60)),
            x: x1,
            y: y1,
        })
        .then(PointerAction::Up {
            button: MOUSE_BUTTON_LEFT,
        });
    c.perform_actions(mouse).await.unwrap();
}

async fn click_at(c: &Client, id: &str, x: f64, y: f64, scale: f64) {
    let (vx, vy) = at(c, id, x, y, scale).await;
    let mouse = MouseActions::new("mouse".into())
        .then(PointerAction::MoveTo {
            duration: None,
            x: vx,
            y: vy,
        })
        .then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        })
        .then(PointerAction::Up {
            button: MOUSE_BUTTON_LEFT,
        });
    c.perform_actions(mouse).await.unwrap();
}

/// Mean luminance of the heatmap canvas over a 32 x 32 block: inferno's lightness rises with
/// cost, so this orders blocks by cost.
async fn block_luma(c: &Client, b: [u32; 2]) -> f64 {
    js(c, &format!(
        "const d = document.getElementById('heat').getContext('2d').getImageData({}, {}, 96, 96).data;
         let s = 0; for (let i = 0; i < d.length; i += 4) s += 0.299 * d[i] + 0.587 * d[i + 1] + 0.114 * d[i + 2];
         return s / (d.length / 4);", b[0] * 3, b[1] * 3
    ))
    .await
    .as_f64()
    .unwrap()
}

async fn drawn(c: &Client) -> u64 {
    js(c, "return window.studioStats.drawn;")
        .await
        .as_u64()
        .unwrap()
}

async fn settle(c: &Client, before: u64, what: &str) {
    wait_js(
        c,
        &format!("window.studioIdle() && window.studioStats.drawn > {before}"),
        what,
        60,
    )
    .await;
}

#[test]
fn the_page_cuts_pairs_flips_costs_and_draws_a_path() {
    let (Some(chromium), Some(driver)) = (
        tool("CHROMIUM", "/usr/bin/chromium"),
        tool("CHROMEDRIVER", "/usr/bin/chromedriver"),
    ) else {
        let msg = "no Chromium: install Debian's chromium and chromium-driver (or set CHROMIUM and CHROMEDRIVER)";
        assert!(
            std::env::var_os("CI").is_none(),
            "{msg}; CI must have them (.ci/run installs them)"
        );
        eprintln!("SKIPPED the browser test: {msg}");
        return;
    };
    let (ex, blocks) = demo_view();
    let addr = start_studio();
    let (_driver, port) = start_driver(&driver);
    let profile = tempfile::tempdir().unwrap();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let caps = json!({
            "browserName": "chrome",
            "goog:chromeOptions": {
                "binary": chromium,
                "args": ["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                         "--disable-background-networking", "--disable-component-update",
                         "--disable-sync", "--disable-quic", "--no-first-run",
                         "--window-size=1700,1150", format!("--user-data-dir={}", profile.path().display())],
            }
        });
        let caps = caps.as_object().unwrap().clone().into_iter().collect();
        let c = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
            .capabilities(caps)
            .connect(&format!("http://127.0.0.1:{port}"))
            .await
            .expect("chromedriver gives a session");
        c.goto(&format!("http://{addr}/")).await.unwrap();
        wait_js(&c, "document.body.dataset.ready === '1'", "the page to start", 30).await;

        c.find(Locator::Id("seed")).await.unwrap().clear().await.unwrap();
        c.find(Locator::Id("seed")).await.unwrap().send_keys("0").await.unwrap();
        c.find(Locator::Id("load-world")).await.unwrap().click().await.unwrap();
        wait_js(&c, "document.getElementById('source-name').textContent.includes('world seed 0')", "the world view", 120).await;

        // Four patches by mouse drags: blocks 0 and 1 of terrain A and of terrain B.
        let cuts = [blocks[0][0], blocks[1][0], blocks[0][1], blocks[1][1]];
        for b in cuts {
            let (x, y) = (f64::from(b[0]), f64::from(b[1]));
            drag(&c, "source", (x, y), (x + 32.0, y + 32.0)).await;
        }
        let crops = js(&c, "return [...document.querySelectorAll('#patches .patch')].map(d => d.dataset.patch);").await;
        assert_eq!(crops, json!(["p1", "p2", "p3", "p4"]));

        // Two pairs: A > B twice.
        let before = drawn(&c).await;
        for id in ["p1", "p2", "p3", "p4"] {
            c.find(Locator::Css(&format!("div.patch[data-patch='{id}'] canvas"))).await.unwrap().click().await.unwrap();
        }
        settle(&c, before, "the first costmap").await;
        assert_eq!(js(&c, "return document.querySelectorAll('#pairs li').length;").await, json!(2));
        let probe = [blocks[0][2], blocks[1][2]];
        let (a, b) = (block_luma(&c, probe[0]).await, block_luma(&c, probe[1]).await);
        assert!(a < b, "preferred terrain A should be darker (cheaper) than B: {a:.1} vs {b:.1}");

        // Swap both pairs: B > A.
        for k in 1..=2 {
            let before = drawn(&c).await;
            c.find(Locator::Css(&format!("#pairs li:nth-child({k}) button[data-action='swap']"))).await.unwrap().click().await.unwrap();
            settle(&c, before, "the costmap after a swap").await;
        }
        let (a2, b2) = (block_luma(&c, probe[0]).await, block_luma(&c, probe[1]).await);
        assert!(a2 > b2, "after the swap A should be brighter (costlier) than B: {a2:.1} vs {b2:.1}");

        // A start and a goal: the path is drawn in cyan on the overlay.
        let (start, goal) = pacer_eval::demo::bev_endpoints(&ex.valid, 128, 256).unwrap();
        let before = drawn(&c).await;
        click_at(&c, "overlay", start.1 as f64, start.0 as f64, 3.0).await;
        click_at(&c, "overlay", goal.1 as f64, goal.0 as f64, 3.0).await;
        settle(&c, before, "the path").await;
        let info = c.find(Locator::Id("path-info")).await.unwrap().text().await.unwrap();
        assert!(info.starts_with("path:"), "{info}");
        let cyan = js(&c, "const d = document.getElementById('overlay').getContext('2d').getImageData(0, 0, 768, 384).data;
            let n = 0; for (let i = 0; i < d.length; i += 4) if (d[i] < 40 && d[i + 1] > 200 && d[i + 2] > 230) n++; return n;").await;
        assert!(cyan.as_u64().unwrap() > 100, "path pixels on the overlay: {cyan}");

        // A contradiction is shown with its pairs: a third pair p1 > p2 reverses the (swapped)
        // pair 0, p2 > p1.
        c.find(Locator::Css("div.patch[data-patch='p1'] canvas")).await.unwrap().click().await.unwrap();
        c.find(Locator::Css("div.patch[data-patch='p2'] canvas")).await.unwrap().click().await.unwrap();
        wait_js(&c, "window.studioIdle() && !document.getElementById('error').hidden", "the cycle message", 30).await;
        let err = c.find(Locator::Id("error")).await.unwrap().text().await.unwrap();
        assert!(err.contains("contradictory pairs form a cycle") && err.contains("pair 2"), "{err}");
        let marked = js(&c, "return [...document.querySelectorAll('#pairs li')].map(li => li.classList.contains('bad'));").await;
        assert_eq!(marked, json!([true, false, true]), "the page marks the pairs of the cycle");
        c.find(Locator::Css("#pairs li:nth-child(3) button[data-action='delete']")).await.unwrap().click().await.unwrap();
        wait_js(&c, "window.studioIdle() && document.getElementById('error').hidden", "the cycle to clear", 30).await;

        let stats = js(&c, "return window.studioStats.updates;").await;
        let mut fresh: Vec<f64> = stats
            .as_array()
            .unwrap()
            .iter()
            .filter(|u| u["cached"]["context"] == json!(false))
            .map(|u| u["ms"].as_f64().unwrap())
            .collect();
        fresh.sort_by(f64::total_cmp);
        eprintln!(
            "studio in Chromium: {} updates with a new context, change -> drawn median {:.0} ms, max {:.0} ms",
            fresh.len(),
            fresh[fresh.len() / 2],
            fresh.last().unwrap()
        );

        let shot = c.screenshot().await.unwrap();
        let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("studio.png");
        std::fs::write(&out, &shot).unwrap();
        if let Some(p) = std::env::var_os("PACER_STUDIO_SCREENSHOT") {
            std::fs::write(&p, &shot).unwrap();
        }
        eprintln!("screenshot: {}", out.display());

        // Map mode: a 512 px world, start and goal clicked, the robot run with the context.
        js(&c, "document.getElementById('world-size').value = '512'; return true;").await;
        c.find(Locator::Id("world-generate")).await.unwrap().click().await.unwrap();
        wait_js(&c, "window.studioMap().map !== null", "the generated world", 120).await;
        click_at(&c, "world", 40.0, 470.0, 1.5).await;
        click_at(&c, "world", 470.0, 40.0, 1.5).await;
        c.find(Locator::Id("world-run")).await.unwrap().click().await.unwrap();
        wait_js(&c, "!window.studioMap().running && window.studioMap().result !== null", "the simulation", 300).await;
        let info = c.find(Locator::Id("world-info")).await.unwrap().text().await.unwrap();
        assert!(info.contains("regret") && info.contains("Ground Truth"), "{info}");
        let start = js(&c, "return window.studioMap().result.executed.path[0];").await;
        assert_eq!(start, json!([470, 40]), "the clicked start is where the robot starts");
        let shot = c.screenshot().await.unwrap();
        std::fs::write(PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("studio_map.png"), &shot).unwrap();
        c.close().await.unwrap();
    });
}
