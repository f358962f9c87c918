//! One browser test per bug fixed in the page, each written against what a user does and
//! sees, so that it fails on the page before its fix: the path.json export, a stale costmap
//! painted after the last pair is deleted mid-request, a context imported twice, and an
//! upload the browser gives no type (refused by the server's content-type rule before the page
//! sent its uploads as `application/octet-stream`), and another site's page driving the
//! studio (cross-origin requests, refused by the request guard).

use fantoccini::Client;
use serde_json::{json, Value};

use crate::browser::*;

/// Records the page's downloads (`a.click()` on a blob URL) in `window.downloads` instead of
/// handing them to the browser.
async fn catch_downloads(c: &Client) {
    js(
        c,
        "window.downloads = [];
         HTMLAnchorElement.prototype.click = function () {
             window.downloads.push({ name: this.download, href: this.href });
         };
         return true;",
    )
    .await;
}

/// Clicks the export button of `kind` and waits for its download; fails with the page's error
/// if it shows one instead.
async fn export(c: &Client, kind: &str) -> Value {
    let n = js(c, "return window.downloads.length;")
        .await
        .as_u64()
        .unwrap();
    click(c, &format!("[data-export='{kind}']")).await;
    wait_js(
        c,
        &format!("window.downloads.length > {n} || window.studioStats.lastError"),
        kind,
        60,
    )
    .await;
    let err = js(c, "return window.studioStats.lastError;").await;
    assert_eq!(err, Value::Null, "{kind}: the page shows an error");
    js(c, &format!("return window.downloads[{n}];")).await
}

/// The example BEV with patches p1 (gravel) and p2 (grass) and the pair p1 > p2, drawn.
async fn one_pair(c: &Client) {
    load_example(c).await;
    let (a, b) = (CAMPUS_A_GRAVEL[0], CAMPUS_A_GRASS[0]);
    cut(c, a[0], a[1]).await;
    cut(c, b[0], b[1]).await;
    let before = drawn(c).await;
    pair(c, "p1", "p2").await;
    settle(c, before, "the first costmap").await;
}

/// Bug: `api()` parsed the JSON answer of path.json into an object, which
/// `URL.createObjectURL` refuses, so that export never worked. All five exports download.
#[test]
fn path_json_and_every_other_export_download() {
    with_page(1366, 768, |c| async move {
        one_pair(&c).await;
        let before = drawn(&c).await;
        // (row 12, col 40) to (row 12, col 210): both on the example's valid ground.
        click_at(&c, "overlay", 40.0, 12.0, 3.0).await;
        click_at(&c, "overlay", 210.0, 12.0, 3.0).await;
        settle(&c, before, "the path").await;
        catch_downloads(&c).await;
        let d = export(&c, "path.json").await;
        assert_eq!(d["name"], json!("path.json"));
        let script = format!("return fetch({}).then(r => r.json());", d["href"]);
        let v = js(&c, &script).await;
        let path = v["path"]
            .as_array()
            .unwrap_or_else(|| panic!("no path in path.json: {v}"));
        assert_eq!(path.first(), Some(&json!([12, 40])), "{v}");
        assert_eq!(path.last(), Some(&json!([12, 210])), "{v}");
        assert!(v["path_cost"].as_f64().unwrap() > 0.0, "{v}");
        for kind in [
            "costmap.png",
            "costmap.npy",
            "costmap_nav2.zip",
            "context.zip",
        ] {
            let d = export(&c, kind).await;
            assert_eq!(d["name"], json!(kind));
            let script = format!(
                "return fetch({}).then(r => r.blob()).then(b => b.size);",
                d["href"]
            );
            let size = js(&c, &script).await.as_u64().unwrap();
            assert!(size > 100, "{kind}: {size} bytes");
        }
        c
    });
}

/// Bug: with the pair count down to 0, the page cleared the map but let the request in flight
/// paint its answer: an empty pair list under a full costmap saying "updated in 92 ms".
#[test]
fn deleting_the_last_pair_mid_request_paints_no_stale_costmap() {
    with_page(1366, 768, |c| async move {
        one_pair(&c).await;
        // Swap, then delete, in one script: the swap's request is in flight when the delete lands.
        let in_flight = js(
            &c,
            "document.querySelector(\"#pairs li button[data-action='swap']\").click();
             const inFlight = !window.studioIdle();
             document.querySelector(\"#pairs li button[data-action='delete']\").click();
             return inFlight;",
        )
        .await;
        assert_eq!(
            in_flight,
            json!(true),
            "the swap's request was in flight at the delete"
        );
        wait_js(&c, "window.studioIdle()", "the swap's answer", 60).await;
        // Its answer has come back; give a late paint a chance to show before looking.
        tokio::time::sleep(std::time::Duration::from_millis(300)).await;
        assert_eq!(
            js(&c, "return document.querySelectorAll('#pairs li').length;").await,
            json!(0)
        );
        let painted = js(
            &c,
            "const d = document.getElementById('heat').getContext('2d').getImageData(0, 0, 768, 384).data;
             let n = 0; for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++; return n;",
        )
        .await;
        assert_eq!(
            painted,
            json!(0),
            "heatmap pixels painted with no pairs left"
        );
        let status = js(&c, "return document.getElementById('status').textContent;").await;
        assert_eq!(status, json!("form a pair"));
        // The page is not stuck: a new pair is drawn.
        let before = drawn(&c).await;
        pair(&c, "p1", "p2").await;
        settle(&c, before, "the costmap of a new pair").await;
        c
    });
}

/// Bug: importing one context.zip twice repeated the patch ids (`imported0p`), which the
/// server refused, and the page stayed "not updated"; an import also kept the old patches
/// while it replaced the pairs. Now each import replaces both, with ids of its own.
#[test]
fn importing_one_context_twice_replaces_the_patches_and_pairs() {
    with_page(1366, 768, |c| async move {
        two_pairs(&c, "the first costmap").await;
        catch_downloads(&c).await;
        let d = export(&c, "context.zip").await;
        let script = format!("return fetch({}).then(r => r.blob()).then(b => {{ window.contextZip = b; return b.size; }});", d["href"]);
        assert!(js(&c, &script).await.as_u64().unwrap() > 100);
        // A fifth patch in no pair: the import replaces it too.
        cut(&c, 136.0, 24.0).await;
        for round in 1..=2 {
            let before = drawn(&c).await;
            import_file(&c, "window.contextZip", "context.zip", "application/zip").await;
            wait_js(
                &c,
                &format!("(window.studioIdle() && window.studioStats.drawn > {before}) || window.studioStats.lastError"),
                "the imported context's costmap",
                60,
            )
            .await;
            let err = js(&c, "return window.studioStats.lastError;").await;
            assert_eq!(err, Value::Null, "import {round}: the page shows an error");
            let ids = patch_ids(&c).await;
            let ids: Vec<&str> = ids
                .as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_str().unwrap())
                .collect();
            let mut unique = ids.clone();
            unique.sort_unstable();
            unique.dedup();
            assert_eq!(
                (ids.len(), unique.len()),
                (4, 4),
                "import {round}: the bundle's four patches, once each: {ids:?}"
            );
            assert_eq!(
                js(&c, "return document.querySelectorAll('#pairs li').length;").await,
                json!(2)
            );
            let status = js(&c, "return document.getElementById('status').textContent;").await;
            assert!(
                status.as_str().unwrap().starts_with("updated in"),
                "import {round}: {status}"
            );
        }
        c
    });
}

/// Bug: the page uploaded a file with the type the browser gave it, which is none for a file
/// without a known extension, and the server refuses a POST without a JSON or upload content
/// type (docs/STUDIO.md, "Security"). A PNG named `bev` (no type) and one the browser takes for
/// text both load.
#[test]
fn an_untyped_upload_loads() {
    with_page(1366, 768, |c| async move {
        for (name, ty) in [("bev", ""), ("bev.txt", "text/plain")] {
            let n = js(&c, "return Object.keys(S.images).length;").await;
            js(
                &c,
                &format!(
                    "fetch('/api/terrains/0').then(r => r.blob()).then(b => {{
                         const dt = new DataTransfer();
                         dt.items.add(new File([b], '{name}', {{ type: '{ty}' }}));
                         const input = document.getElementById('upload');
                         input.files = dt.files;
                         input.dispatchEvent(new Event('change', {{ bubbles: true }}));
                     }});
                     return true;"
                ),
            )
            .await;
            wait_js(
                &c,
                &format!("Object.keys(S.images).length > {n} || window.studioStats.lastError"),
                name,
                60,
            )
            .await;
            let err = js(&c, "return window.studioStats.lastError;").await;
            assert_eq!(err, Value::Null, "{name}: the page shows an error");
        }
        c
    });
}

/// Bug: any web page the user visited could drive the local studio: the server checked neither
/// `Origin` nor the content type, and took JSON sent as `text/plain`, which a page of another
/// site may send without asking. A tab of another origin (a second studio, on another port)
/// posts an example image into this page's session; the session gets no image, and the page
/// goes on working.
#[test]
fn another_sites_page_cannot_drive_the_studio_and_the_page_keeps_working() {
    let other = spawn_studio(pacer_studio::ServeLimits::default());
    with_page(1366, 768, |c| async move {
        one_pair(&c).await;
        let host = js(&c, "return location.host;").await;
        let session = js(&c, "return S.session;").await;
        let next = 1 + js(&c, "return Math.max(...Object.keys(S.images).map(Number));")
            .await
            .as_u64()
            .expect("the page holds images");
        let (host, session) = (host.as_str().unwrap(), session.as_str().unwrap());
        let ours = c.window().await.unwrap();
        let tab = c.new_window(true).await.unwrap();
        c.switch_to_window(tab.handle).await.unwrap();
        c.goto(&format!("http://{other}/")).await.unwrap();
        // no-cors: what a foreign page can send without a preflight; the promise resolves once
        // an answer came back, whatever its status, so "sent" proves the request arrived.
        let sent = js(
            &c,
            &format!(
                "return fetch('http://{host}/api/sessions/{session}/images/example', {{
                     method: 'POST', mode: 'no-cors',
                     headers: {{ 'Content-Type': 'text/plain' }},
                     body: JSON.stringify({{ name: 'campus_a' }}),
                 }}).then(() => 'sent', e => 'not sent: ' + e);"
            ),
        )
        .await;
        assert_eq!(
            sent,
            json!("sent"),
            "the foreign request reached the studio"
        );
        c.close_window().await.unwrap();
        c.switch_to_window(ours).await.unwrap();
        let status = js(
            &c,
            &format!("return fetch('/api/sessions/{session}/images/{next}').then(r => r.status);"),
        )
        .await;
        assert_eq!(
            status,
            json!(404),
            "the foreign page added image {next} to the session"
        );
        // The page itself still works: a third patch, a second pair, a new costmap.
        let g = CAMPUS_A_GRAVEL[1];
        cut(&c, g[0], g[1]).await;
        let before = drawn(&c).await;
        pair(&c, "p3", "p2").await;
        settle(&c, before, "the costmap after the foreign request").await;
        let err = js(&c, "return window.studioStats.lastError;").await;
        assert_eq!(err, Value::Null, "the page shows an error");
        c
    });
}
