//! The page in a real browser: Debian's headless Chromium, driven by chromedriver over
//! WebDriver (fantoccini). This module holds the harness and the main interaction test (a world
//! view, four patches cut by mouse drags, two pairs, the heatmap read over a block of each
//! terrain, swaps that flip the costs, a path, a cycle, the keyboard, map mode);
//! `browser_fixes` has one test per fixed bug and `browser_layout` the geometry at laptop and
//! desktop sizes.
//!
//! Where no Chromium is installed each says so and returns, except under CI (`CI` set), where
//! `.ci/run` installs it and its absence is a failure.

use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use fantoccini::actions::{
    InputSource, KeyAction, KeyActions, MouseActions, PointerAction, MOUSE_BUTTON_LEFT,
};
use fantoccini::key::Key;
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

/// The studio on a loopback port of its own thread, one for all browser tests (each page
/// opens its own session).
fn studio_addr() -> SocketAddr {
    static A: OnceLock<SocketAddr> = OnceLock::new();
    *A.get_or_init(start_studio)
}

fn start_studio() -> SocketAddr {
    spawn_studio(pacer_studio::ServeLimits::default())
}

/// A studio of the test data served with `limits` on a free port of 127.0.0.1, on a runtime of
/// its own thread; returns its address once it listens.
pub fn spawn_studio(limits: pacer_studio::ServeLimits) -> SocketAddr {
    let (tx, rx) = std::sync::mpsc::channel();
    let st = studio();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(pacer_studio::serve_with(
            st,
            "127.0.0.1:0".parse().unwrap(),
            limits,
            move |a| tx.send(a).unwrap(),
        ))
        .unwrap();
    });
    rx.recv_timeout(std::time::Duration::from_secs(60))
        .expect("the studio starts")
}

pub async fn js(c: &Client, script: &str) -> Value {
    c.execute(script, Vec::new())
        .await
        .unwrap_or_else(|e| panic!("{script}: {e}"))
}

pub async fn wait_js(c: &Client, cond: &str, what: &str, secs: u64) {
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

/// Viewport position, to the nearest whole CSS pixel, of image point `(x, y)` of canvas `id`,
/// which shows its image at `scale` canvas pixels per pixel. On a laptop-sized page a canvas
/// is shown smaller than it is drawn, so an image pixel can be as little as 2.2 CSS pixels and
/// the whole-pixel rounding moves the point by up to a quarter of an image pixel: callers aim
/// at a pixel's centre where the page floors (clicks) and at its corner where it rounds (the
/// corners of a dragged box).
pub async fn at(c: &Client, id: &str, x: f64, y: f64, scale: f64) -> (i64, i64) {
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
    ((f(0) + x * k).round() as i64, (f(1) + y * k).round() as i64)
}

pub async fn drag(c: &Client, id: &str, from: (f64, f64), to: (f64, f64)) {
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

pub async fn click_at(c: &Client, id: &str, x: f64, y: f64, scale: f64) {
    let (vx, vy) = at(c, id, x + 0.5, y + 0.5, scale).await;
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
pub async fn block_luma(c: &Client, b: [u32; 2]) -> f64 {
    js(c, &format!(
        "const d = document.getElementById('heat').getContext('2d').getImageData({}, {}, 96, 96).data;
         let s = 0; for (let i = 0; i < d.length; i += 4) s += 0.299 * d[i] + 0.587 * d[i + 1] + 0.114 * d[i + 2];
         return s / (d.length / 4);", b[0] * 3, b[1] * 3
    ))
    .await
    .as_f64()
    .unwrap()
}

pub async fn drawn(c: &Client) -> u64 {
    js(c, "return window.studioStats.drawn;")
        .await
        .as_u64()
        .unwrap()
}

pub async fn settle(c: &Client, before: u64, what: &str) {
    wait_js(
        c,
        &format!("window.studioIdle() && window.studioStats.drawn > {before}"),
        what,
        60,
    )
    .await;
}

/// Presses and releases `key` in the page (at the focused element, or the document).
pub async fn press(c: &Client, key: Key) {
    let k: char = key.into();
    let keys = KeyActions::new("keyboard".into())
        .then(KeyAction::Down { value: k })
        .then(KeyAction::Up { value: k });
    c.perform_actions(keys).await.unwrap();
}

/// Clicks the element `css` selects.
pub async fn click(c: &Client, css: &str) {
    c.find(Locator::Css(css))
        .await
        .unwrap_or_else(|e| panic!("{css}: {e}"))
        .click()
        .await
        .unwrap_or_else(|e| panic!("{css}: {e}"));
}

/// Resizes the window so that the page's viewport is `w` x `h` CSS pixels, whatever the
/// window's decorations take.
pub async fn viewport(c: &Client, w: u32, h: u32) {
    let mut size = (w, h);
    // Chromium applies a resize asynchronously, and on a loaded machine the first read can
    // still see the old size: each try waits for the size to settle before correcting it.
    for _ in 0..10 {
        c.set_window_size(size.0, size.1).await.unwrap();
        let mut inner = js(c, "return [window.innerWidth, window.innerHeight];").await;
        for _ in 0..20 {
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
            let again = js(c, "return [window.innerWidth, window.innerHeight];").await;
            if again == inner {
                break;
            }
            inner = again;
        }
        let (iw, ih) = (inner[0].as_i64().unwrap(), inner[1].as_i64().unwrap());
        if (iw, ih) == (i64::from(w), i64::from(h)) {
            return;
        }
        size = (
            (i64::from(size.0) + i64::from(w) - iw) as u32,
            (i64::from(size.1) + i64::from(h) - ih) as u32,
        );
    }
    panic!("cannot make the viewport {w} x {h}");
}

/// The page's current viewport as a PNG, also written to `CARGO_TARGET_TMPDIR/name`.
pub async fn screenshot(c: &Client, name: &str) -> Vec<u8> {
    let shot = c.screenshot().await.unwrap();
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    std::fs::write(&out, &shot).unwrap();
    eprintln!("screenshot: {}", out.display());
    shot
}

/// Loads `examples/bev/campus_a` (embedded in the server, so quick) as the BEV.
pub async fn load_example(c: &Client) {
    js(
        c,
        "document.getElementById('example').value = 'campus_a'; return true;",
    )
    .await;
    click(c, "#load-example").await;
    wait_js(
        c,
        "document.getElementById('source-name').textContent.includes('campus_a')",
        "the example BEV",
        60,
    )
    .await;
}

/// Cuts a 32 px patch at image pixel `(x, y)` of the source canvas by a mouse drag.
pub async fn cut(c: &Client, x: f64, y: f64) {
    drag(c, "source", (x, y), (x + 32.0, y + 32.0)).await;
}

/// Clicks patch `a`, then patch `b`: the pair a > b.
pub async fn pair(c: &Client, a: &str, b: &str) {
    for id in [a, b] {
        click(c, &format!("div.patch[data-patch='{id}'] canvas")).await;
    }
}

/// Whole 32 px blocks of `examples/bev/campus_a` on valid ground: two of the grey gravel on
/// the left and two of the grass on the right (`[x, y]` top-left corners).
pub const CAMPUS_A_GRAVEL: [[f64; 2]; 2] = [[40.0, 8.0], [64.0, 16.0]];
/// See [`CAMPUS_A_GRAVEL`].
pub const CAMPUS_A_GRASS: [[f64; 2]; 2] = [[192.0, 0.0], [184.0, 4.0]];

/// Serialises the browser tests: each runs its own Chromium, and the interaction test's
/// latency figure should not include another page's inference.
static ONE_BROWSER: Mutex<()> = Mutex::new(());

/// Runs `body` on a fresh headless Chromium showing the studio's page at a `w` x `h`
/// viewport; without Chromium, says so and returns (a failure under CI).
pub fn with_page<F, Fut>(w: u32, h: u32, body: F)
where
    F: FnOnce(Client) -> Fut,
    Fut: Future<Output = Client>,
{
    let (Some(chromium), Some(driver)) = (
        tool("CHROMIUM", "/usr/bin/chromium"),
        tool("CHROMEDRIVER", "/usr/bin/chromedriver"),
    ) else {
        let msg = "no Chromium: install Debian's chromium and chromium-driver (or set CHROMIUM and CHROMEDRIVER)";
        assert!(
            std::env::var_os("CI").is_none(),
            "{msg}; CI must have them (.ci/run installs them)"
        );
        eprintln!("SKIPPED a browser test: {msg}");
        return;
    };
    let _one = ONE_BROWSER.lock().unwrap_or_else(|p| p.into_inner());
    let addr = studio_addr();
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
                         "--disable-sync", "--disable-quic", "--no-first-run", "--hide-scrollbars",
                         format!("--window-size={w},{h}"),
                         format!("--user-data-dir={}", profile.path().display())],
            }
        });
        let caps = caps.as_object().unwrap().clone().into_iter().collect();
        let c = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
            .capabilities(caps)
            .connect(&format!("http://127.0.0.1:{port}"))
            .await
            .expect("chromedriver gives a session");
        viewport(&c, w, h).await;
        c.goto(&format!("http://{addr}/")).await.unwrap();
        wait_js(
            &c,
            "document.body.dataset.ready === '1'",
            "the page to start",
            30,
        )
        .await;
        let c = body(c).await;
        c.close().await.unwrap();
    });
}

/// Ids of the patches in the list, in order.
/// The text of the element with id `id`.
pub async fn text(c: &Client, id: &str) -> String {
    c.find(Locator::Id(id)).await.unwrap().text().await.unwrap()
}

/// The example view with two gravel and two grass patches cut, paired p1 > p2 and p3 > p4,
/// and its costmap drawn.
pub async fn two_pairs(c: &Client, what: &str) {
    load_example(c).await;
    for b in [
        CAMPUS_A_GRAVEL[0],
        CAMPUS_A_GRASS[0],
        CAMPUS_A_GRAVEL[1],
        CAMPUS_A_GRASS[1],
    ] {
        cut(c, b[0], b[1]).await;
    }
    let before = drawn(c).await;
    pair(c, "p1", "p2").await;
    pair(c, "p3", "p4").await;
    settle(c, before, what).await;
}

/// Gives the page's import input one file, `name` with the bytes of the JS expression
/// `blob` and MIME type `mime`, as a user's file choice does.
pub async fn import_file(c: &Client, blob: &str, name: &str, mime: &str) {
    let script = format!(
        "const dt = new DataTransfer();
         dt.items.add(new File([{blob}], '{name}', {{ type: '{mime}' }}));
         const input = document.getElementById('import');
         input.files = dt.files;
         input.dispatchEvent(new Event('change', {{ bubbles: true }}));
         return true;"
    );
    js(c, &script).await;
}

pub async fn patch_ids(c: &Client) -> Value {
    js(
        c,
        "return [...document.querySelectorAll('#patches .patch')].map(d => d.dataset.patch);",
    )
    .await
}

/// The text of each pair row.
pub async fn pair_rows(c: &Client) -> Vec<String> {
    let v = js(c, "return [...document.querySelectorAll('#pairs li')].map(li => li.querySelector('.num').textContent + ' ' + [...li.querySelectorAll('.name')].map(n => n.textContent).join(' > '));").await;
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_str().unwrap().to_string())
        .collect()
}

/// The interaction test, at the 1366 x 768 of most laptops: its screenshot is
/// docs/img/studio.png (`PACER_STUDIO_SCREENSHOT=docs/img/studio.png` writes it there).
#[test]
fn the_page_cuts_pairs_flips_costs_and_draws_a_path() {
    let (ex, blocks) = demo_view();
    with_page(1366, 768, |c| async move {
        c.find(Locator::Id("seed"))
            .await
            .unwrap()
            .clear()
            .await
            .unwrap();
        c.find(Locator::Id("seed"))
            .await
            .unwrap()
            .send_keys("0")
            .await
            .unwrap();
        click(&c, "#load-world").await;
        wait_js(
            &c,
            "document.getElementById('source-name').textContent.includes('world seed 0')",
            "the world view",
            120,
        )
        .await;

        // Four patches by mouse drags: blocks 0 and 1 of terrain A and of terrain B.
        let cuts = [blocks[0][0], blocks[1][0], blocks[0][1], blocks[1][1]];
        for b in cuts {
            cut(&c, f64::from(b[0]), f64::from(b[1])).await;
        }
        assert_eq!(patch_ids(&c).await, json!(["p1", "p2", "p3", "p4"]));

        // Two pairs: A > B twice, numbered from 1 in the list.
        let before = drawn(&c).await;
        pair(&c, "p1", "p2").await;
        pair(&c, "p3", "p4").await;
        settle(&c, before, "the first costmap").await;
        assert_eq!(pair_rows(&c).await, ["pair 1: p1 > p2", "pair 2: p3 > p4"]);
        let probe = [blocks[0][2], blocks[1][2]];
        let (a, b) = (
            block_luma(&c, probe[0]).await,
            block_luma(&c, probe[1]).await,
        );
        assert!(
            a < b,
            "preferred terrain A should be darker (cheaper) than B: {a:.1} vs {b:.1}"
        );

        // Swap both pairs: B > A.
        for k in 1..=2 {
            let before = drawn(&c).await;
            click(
                &c,
                &format!("#pairs li:nth-child({k}) button[data-action='swap']"),
            )
            .await;
            settle(&c, before, "the costmap after a swap").await;
        }
        let (a2, b2) = (
            block_luma(&c, probe[0]).await,
            block_luma(&c, probe[1]).await,
        );
        assert!(
            a2 > b2,
            "after the swap A should be brighter (costlier) than B: {a2:.1} vs {b2:.1}"
        );

        // A start and a goal: the path is drawn in cyan on the overlay.
        let (start, goal) = pacer_eval::demo::bev_endpoints(&ex.valid, 128, 256).unwrap();
        let before = drawn(&c).await;
        click_at(&c, "overlay", start.1 as f64, start.0 as f64, 3.0).await;
        click_at(&c, "overlay", goal.1 as f64, goal.0 as f64, 3.0).await;
        settle(&c, before, "the path").await;
        let info = text(&c, "path-info").await;
        assert!(info.starts_with("path:"), "{info}");
        let cyan = js(&c, "const d = document.getElementById('overlay').getContext('2d').getImageData(0, 0, 768, 384).data;
            let n = 0; for (let i = 0; i < d.length; i += 4) if (d[i] < 40 && d[i + 1] > 200 && d[i + 2] > 230) n++; return n;").await;
        assert!(
            cyan.as_u64().unwrap() > 100,
            "path pixels on the overlay: {cyan}"
        );

        // A contradiction is shown with its pairs, in the list's words: a third pair p1 > p2
        // reverses the (swapped) pair 1, p2 > p1.
        pair(&c, "p1", "p2").await;
        wait_js(
            &c,
            "window.studioIdle() && !document.getElementById('error').hidden",
            "the cycle message",
            30,
        )
        .await;
        let err = text(&c, "error").await;
        assert_eq!(
            err,
            "contradictory pairs form a cycle: pair 1: p2 > p1; pair 3: p1 > p2"
        );
        let beside = text(&c, "pairs-error").await;
        assert_eq!(beside, err, "the error is also shown beside the pairs");
        let marked = js(&c, "return [...document.querySelectorAll('#pairs li')].map(li => li.classList.contains('bad'));").await;
        assert_eq!(
            marked,
            json!([true, false, true]),
            "the page marks the pairs of the cycle"
        );

        // The keyboard: the new pair is selected, and Delete removes it.
        assert_eq!(
            js(
                &c,
                "return document.querySelector('#pairs li.selected').dataset.pair;"
            )
            .await,
            json!("3")
        );
        press(&c, Key::Delete).await;
        wait_js(
            &c,
            "window.studioIdle() && document.getElementById('error').hidden",
            "the cycle to clear",
            30,
        )
        .await;
        assert_eq!(pair_rows(&c).await, ["pair 1: p2 > p1", "pair 2: p4 > p3"]);

        // One patch clicked twice is refused at the click, with the reason beside the pairs;
        // Escape cancels the half-made pair.
        pair(&c, "p1", "p1").await;
        let why = text(&c, "pairs-error").await;
        assert!(why.contains("p1 was clicked twice"), "{why}");
        assert_eq!(pair_rows(&c).await.len(), 2, "no self-pair was made");
        assert_eq!(
            js(
                &c,
                "return document.querySelector('#patches .patch.selected').dataset.patch;"
            )
            .await,
            json!("p1")
        );
        press(&c, Key::Escape).await;
        assert_eq!(
            js(
                &c,
                "return document.querySelectorAll('#patches .patch.selected').length;"
            )
            .await,
            json!(0)
        );
        // A row clicked is selected; Delete with the focus in a terrain name edits the name.
        click(&c, "#pairs li:nth-child(2) .num").await;
        c.find(Locator::Css("div.patch[data-patch='p1'] input"))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
        press(&c, Key::Delete).await;
        assert_eq!(
            pair_rows(&c).await.len(),
            2,
            "Delete in a text field keeps the pairs"
        );
        // Terrain names show in the rows: p1 gets its true name.
        let a0 = blocks[0][0];
        let name =
            &ex.terrains[usize::from(ex.labels[(a0[1] * ex.dimensions().0 + a0[0]) as usize])];
        let before = drawn(&c).await;
        c.find(Locator::Css("div.patch[data-patch='p1'] input"))
            .await
            .unwrap()
            .send_keys(&format!("{name}\n"))
            .await
            .unwrap();
        js(&c, "document.querySelector(\"div.patch[data-patch='p1'] input\").dispatchEvent(new Event('change')); return true;").await;
        settle(&c, before, "the costmap after naming a terrain").await;
        assert_eq!(
            pair_rows(&c).await,
            [
                "pair 1: p2 > p1 (".to_string() + name + ")",
                "pair 2: p4 > p3".into()
            ]
        );
        click(&c, "#pairs li:nth-child(2) .num").await;
        assert_eq!(
            js(
                &c,
                "return document.querySelector('#pairs li.selected').dataset.pair;"
            )
            .await,
            json!("2")
        );
        js(&c, "document.activeElement.blur(); return true;").await;

        let stats = js(&c, "return window.studioStats.updates;").await;
        let mut fresh: Vec<f64> = stats
            .as_array()
            .unwrap()
            .iter()
            .filter(|u| u["cached"]["context"] == json!(false))
            .map(|u| u["ms"].as_f64().unwrap())
            .collect();
        fresh.sort_by(f64::total_cmp);
        // Every answer came as the compact reply: 4 bytes a cell of the 256 x 128 view and a
        // short JSON header, not JSON text of the costs (some 10 bytes a cell).
        for u in stats.as_array().unwrap() {
            let bytes = u["bytes"].as_u64().unwrap_or(0);
            assert!(
                (4 * 256 * 128..4 * 256 * 128 + 4096).contains(&bytes),
                "a costmap reply of {bytes} bytes: {u}"
            );
        }
        eprintln!(
            "studio in Chromium: {} updates with a new context, change -> drawn median {:.0} ms, max {:.0} ms",
            fresh.len(),
            fresh[fresh.len() / 2],
            fresh.last().unwrap()
        );

        let shot = screenshot(&c, "studio.png").await;
        if let Some(p) = std::env::var_os("PACER_STUDIO_SCREENSHOT") {
            std::fs::write(&p, &shot).unwrap();
        }

        // Map mode, in its own section, collapsed until opened: a 512 px world, start and
        // goal clicked, the robot run with the context.
        assert_eq!(
            js(&c, "return document.getElementById('world-panel').open;").await,
            json!(false)
        );
        click(&c, "#world-panel summary").await;
        js(
            &c,
            "document.getElementById('world-size').value = '512'; return true;",
        )
        .await;
        click(&c, "#world-generate").await;
        wait_js(
            &c,
            "window.studioMap().map !== null",
            "the generated world",
            120,
        )
        .await;
        let info = text(&c, "world-info").await;
        let res = info
            .split(" at ")
            .nth(1)
            .and_then(|t| t.split(" m/px").next())
            .unwrap_or_else(|| panic!("{info}"));
        assert!(
            res.parse::<f64>().is_ok() && res.len() <= 6,
            "the resolution as written: {info}"
        );
        click_at(&c, "world", 40.0, 470.0, 1.5).await;
        click_at(&c, "world", 470.0, 40.0, 1.5).await;
        click(&c, "#world-run").await;
        wait_js(
            &c,
            "!window.studioMap().running && window.studioMap().result !== null",
            "the simulation",
            300,
        )
        .await;
        let info = text(&c, "world-info").await;
        assert!(
            info.contains("regret") && info.contains("Ground Truth"),
            "{info}"
        );
        let start = js(&c, "return window.studioMap().result.executed.path[0];").await;
        assert_eq!(
            start,
            json!([470, 40]),
            "the clicked start is where the robot starts"
        );
        let bar = js(&c, "const p = document.getElementById('world-progress'); return [p.value, p.max, window.studioMap().result.executed.steps];").await;
        assert_eq!(
            bar[0], bar[1],
            "the progress bar is full when the run ends (after {} steps)",
            bar[2]
        );
        screenshot(&c, "studio_map.png").await;
        c
    });
}
