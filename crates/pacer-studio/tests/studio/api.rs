//! The API on the router: costmaps equal `pacer costmap`'s for the same view and context,
//! cycles and bad uploads are 4xx with a reason, limits hold, and sessions are apart.

use std::io::Read;

use axum::http::StatusCode;
use pacer_core::{Costmap, InputLimits, PreferenceContext};
use pacer_model::CostmapModel;
use serde_json::json;

use crate::common::*;

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

fn png(img: &image::DynamicImage) -> Vec<u8> {
    let mut b = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut b), image::ImageFormat::Png)
        .unwrap();
    b
}

fn costs_of(v: &serde_json::Value) -> (Vec<f32>, Vec<bool>) {
    let arr = v["costs"].as_array().expect("costs");
    let valid: Vec<bool> = arr.iter().map(|c| !c.is_null()).collect();
    let costs = arr
        .iter()
        .map(|c| c.as_f64().unwrap_or(0.0) as f32)
        .collect();
    (costs, valid)
}

/// The studio's costmap of a world view under a two-pair context is the one `pacer costmap`
/// makes from the exported BEV, mask and context bundle (the same library calls as
/// `cmd/costmap.rs`), value for value; and the exported .npy is that costmap.
#[test]
fn costmap_equals_pacer_costmap_on_the_exported_context() {
    rt().block_on(async {
        let st = studio();
        let s = session(&st).await;
        let (ex, blocks) = demo_view();
        let img = post_json(&st, &format!("{s}/images/world"), &json!({"seed": 0})).await;
        assert_eq!(
            img.status,
            StatusCode::OK,
            "{}",
            String::from_utf8_lossy(&img.body)
        );
        let bev = img.json()["id"].as_u64().unwrap() as u32;
        let req = json!({"bev": bev, "context": two_pairs(bev, blocks)});
        let r = post_json(&st, &format!("{s}/costmap"), &req).await;
        assert_eq!(
            r.status,
            StatusCode::OK,
            "{}",
            String::from_utf8_lossy(&r.body)
        );
        let v = r.json();
        assert_eq!(
            (v["width"].as_u64(), v["height"].as_u64()),
            (Some(256), Some(128))
        );
        assert_eq!(
            v["resolution"],
            json!(0.05),
            "the f32 resolution as written, not widened to 0.05000000074505806"
        );
        let (costs, valid) = costs_of(&v);
        assert_eq!(
            valid, ex.valid,
            "masked cells are the view's invalid pixels"
        );

        // The exported bundle, read back the way `pacer costmap --context` reads it.
        let zip = post_json(&st, &format!("{s}/export/context.zip"), &req).await;
        assert_eq!(
            zip.status,
            StatusCode::OK,
            "{}",
            String::from_utf8_lossy(&zip.body)
        );
        let dir = tempfile::tempdir().unwrap();
        let mut archive = zip::ZipArchive::new(std::io::Cursor::new(zip.body)).unwrap();
        archive.extract(dir.path()).unwrap();
        let ctx = PreferenceContext::load_yaml(&dir.path().join("context.yaml")).unwrap();
        assert_eq!(ctx.len(), 2);
        let served = send(&st, "GET", &format!("{s}/images/{bev}"), Vec::new()).await;
        assert_eq!(served.content_type, "image/png");
        std::fs::write(dir.path().join("bev.png"), &served.body).unwrap();
        let bev_img = InputLimits::default()
            .read_rgb(&dir.path().join("bev.png"), "BEV")
            .unwrap();
        assert_eq!(bev_img, ex.bev);
        let gen: Box<dyn CostmapModel> = Box::new(
            pacer_model::fast::FastGenerator::load(&pacer_model::bundled_model_dir()).unwrap(),
        );
        let fitted = pacer_model::fit_bev(bev_img, ex.valid.clone()).unwrap();
        let cli = gen.costmap(&fitted.image, &fitted.valid, &ctx).unwrap();
        let cli = fitted.restore(cli).unwrap();
        for (i, ((&a, &b), &ok)) in costs.iter().zip(cli.costs()).zip(cli.mask()).enumerate() {
            if ok {
                assert!(
                    (a - b).abs() <= 1e-6,
                    "cell {i}: studio {a}, pacer costmap {b}"
                );
            }
        }
        // The preferred terrain is the cheaper one in this view.
        let (a, b) = (
            block_mean(&costs, 256, blocks[0][2]),
            block_mean(&costs, 256, blocks[1][2]),
        );
        assert!(a < b, "preferred terrain {a} vs other {b}");

        // .npy and Nav2 exports of the same request.
        let npy = post_json(&st, &format!("{s}/export/costmap.npy"), &req).await;
        let back = Costmap::from_npy_bytes(&npy.body, &InputLimits::default()).unwrap();
        assert_eq!(back.costs().len(), costs.len());
        let nav2 = post_json(&st, &format!("{s}/export/costmap_nav2.zip"), &req).await;
        let mut z = zip::ZipArchive::new(std::io::Cursor::new(nav2.body)).unwrap();
        let mut yaml = String::new();
        z.by_name("costmap.yaml")
            .unwrap()
            .read_to_string(&mut yaml)
            .unwrap();
        assert!(yaml.contains("image: costmap.pgm"), "{yaml}");
        assert!(z.by_name("costmap.pgm").is_ok());
        let heat = post_json(&st, &format!("{s}/export/costmap.png"), &req).await;
        assert_eq!(&heat.body[1..4], b"PNG");
    });
}

/// Start and goal give a path between them; changing only lambda re-plans on the cached
/// context and costmap; swapping the pairs makes the preferred terrain the costly one.
#[test]
fn paths_caches_and_a_swap_flips_the_costs() {
    rt().block_on(async {
        let st = studio();
        let s = session(&st).await;
        let (ex, blocks) = demo_view();
        let bev = post_json(&st, &format!("{s}/images/world"), &json!({"seed": 0}))
            .await
            .json()["id"]
            .as_u64()
            .unwrap();
        let (start, goal) = pacer_eval::demo::bev_endpoints(&ex.valid, 128, 256).unwrap();
        let mut req = json!({"bev": bev, "context": two_pairs(bev as u32, blocks),
                             "start": [start.0, start.1], "goal": [goal.0, goal.1]});
        let v = post_json(&st, &format!("{s}/costmap"), &req).await.json();
        assert_eq!(v["cached"], json!({"context": false, "costmap": false}));
        let path = v["path"].as_array().expect("a path");
        assert_eq!(path.first().unwrap(), &json!([start.0, start.1]));
        assert_eq!(path.last().unwrap(), &json!([goal.0, goal.1]));
        req["lambda"] = json!(2.5);
        let v2 = post_json(&st, &format!("{s}/costmap"), &req).await.json();
        assert_eq!(v2["cached"], json!({"context": true, "costmap": true}));
        assert_eq!(v2["costs"], v["costs"]);
        assert!(v2["path_cost"].as_f64().unwrap() <= v["path_cost"].as_f64().unwrap());

        req["context"]["pairs"] = json!([["b0", "a0"], ["b1", "a1"]]);
        let v3 = post_json(&st, &format!("{s}/costmap"), &req).await.json();
        assert_eq!(v3["cached"]["context"], json!(false));
        let (before, _) = costs_of(&v);
        let (after, _) = costs_of(&v3);
        let m = |c: &[f32], k: usize| block_mean(c, 256, blocks[k][2]);
        assert!(
            m(&before, 0) < m(&before, 1) && m(&after, 0) > m(&after, 1),
            "A vs B: {} / {} before, {} / {} after the swap",
            m(&before, 0),
            m(&before, 1),
            m(&after, 0),
            m(&after, 1)
        );

        // A start outside the map is the user's mistake, named.
        req["start"] = json!([500, 3]);
        let r = post_json(&st, &format!("{s}/costmap"), &req).await;
        assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
        assert!(r.error().contains("start [500, 3]"), "{}", r.error());
        // Sizes are width x height, as everywhere else.
        assert!(
            r.error().contains("256 x 128 (width x height)"),
            "{}",
            r.error()
        );
    });
}

#[test]
fn contradictions_are_reported_with_their_pairs() {
    rt().block_on(async {
        let st = studio();
        let s = session(&st).await;
        let bev = post_json(&st, &format!("{s}/images/terrain"), &json!({"index": 0}))
            .await
            .json()["id"]
            .clone();
        let p = |id: &str, x: u32| json!({"id": id, "image": bev, "crop": [x, 0, 32, 32]});
        let ctx = json!({"patches": [p("a", 0), p("b", 32), p("c", 64)],
                         "pairs": [["a", "b"], ["b", "c"], ["c", "a"]]});
        let r = post_json(
            &st,
            &format!("{s}/costmap"),
            &json!({"bev": bev, "context": ctx}),
        )
        .await;
        assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
        let e = r.error();
        assert_eq!(
            e, "contradictory pairs form a cycle: pair 1: a > b; pair 2: b > c; pair 3: c > a",
            "pairs counted from 1 and patches named as the page labels them"
        );
        for (ctx, want) in [
            (json!({"patches": [], "pairs": []}), "no pairs yet"),
            (
                json!({"patches": [p("a", 0)], "pairs": [["a", "zz"]]}),
                "`zz`",
            ),
            (
                json!({"patches": [p("a", 0), p("a", 9)], "pairs": [["a", "a"]]}),
                "used twice",
            ),
            (
                json!({"patches": [p("a", 240), p("b", 0)], "pairs": [["a", "b"]]}),
                "outside",
            ),
        ] {
            let r = post_json(
                &st,
                &format!("{s}/costmap"),
                &json!({"bev": bev, "context": ctx}),
            )
            .await;
            assert!(r.status.is_client_error(), "{}", r.status);
            assert!(r.error().contains(want), "{want}: {}", r.error());
        }
        let r = send(&st, "POST", &format!("{s}/costmap"), b"{not json".to_vec()).await;
        assert_eq!(r.status, StatusCode::BAD_REQUEST);
        assert!(r.error().contains("bad JSON"), "{}", r.error());
    });
}

/// The compact reply (docs/STUDIO.md, "The costmap reply"), decoded here by hand: `PCF1`, a
/// little-endian u32 header length, the JSON header, then the f32 costs.
fn decode_f32_reply(body: &[u8]) -> (serde_json::Value, Vec<f32>) {
    assert_eq!(&body[..4], b"PCF1");
    let n = u32::from_le_bytes(body[4..8].try_into().unwrap()) as usize;
    assert_eq!((8 + n) % 4, 0, "the floats start at a multiple of 4");
    let head: serde_json::Value = serde_json::from_slice(&body[8..8 + n]).unwrap();
    let costs: Vec<f32> = body[8 + n..]
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    (head, costs)
}

/// The compact reply holds the JSON reply's costs bit for bit (NaN where JSON says null) and
/// its other fields; a costmap above the JSON limit (a 2048 x 1024 BEV) is refused as JSON
/// with a pointer to `"format": "f32"`, and comes back whole in it.
#[test]
fn the_compact_reply_carries_the_json_costs_and_large_costmaps_need_it() {
    rt().block_on(async {
        let st = studio();
        let s = session(&st).await;
        let (_, blocks) = demo_view();
        let img = post_json(&st, &format!("{s}/images/world"), &json!({"seed": 0})).await;
        let bev = img.json()["id"].as_u64().unwrap() as u32;
        let req = json!({"bev": bev, "context": two_pairs(bev, blocks),
                         "start": [10, 10], "goal": [100, 200]});
        let j = post_json(&st, &format!("{s}/costmap"), &req).await.json();
        let mut f32_req = req.clone();
        f32_req["format"] = json!("f32");
        let r = post_json(&st, &format!("{s}/costmap"), &f32_req).await;
        assert_eq!(r.status, StatusCode::OK);
        assert_eq!(r.content_type, "application/x-pacer-costmap");
        let (head, costs) = decode_f32_reply(&r.body);
        for key in [
            "width",
            "height",
            "resolution",
            "path",
            "path_cost",
            "warnings",
        ] {
            assert_eq!(head[key], j[key], "{key}");
        }
        assert!(head.get("costs").is_none());
        let (jc, valid) = costs_of(&j);
        assert_eq!(costs.len(), 256 * 128);
        for (i, ((&a, &b), &ok)) in costs.iter().zip(&jc).zip(&valid).enumerate() {
            assert!(
                if ok {
                    a.to_bits() == b.to_bits()
                } else {
                    a.is_nan()
                },
                "cell {i}: {a} vs {b}"
            );
        }
        assert!(valid.iter().any(|v| !v), "the view has masked cells");

        // A 2048 x 1024 BEV: 2 097 152 cells, over the JSON limit.
        let big = image::DynamicImage::ImageRgb8(image::RgbImage::from_fn(2048, 1024, |x, y| {
            image::Rgb([(x / 8) as u8, (y / 4) as u8, 60])
        }));
        let up = send(&st, "POST", &format!("{s}/images"), png(&big)).await;
        assert_eq!(
            up.status,
            StatusCode::OK,
            "{}",
            String::from_utf8_lossy(&up.body)
        );
        let big_id = up.json()["id"].as_u64().unwrap();
        let mut big_req = json!({"bev": big_id, "context": two_pairs(bev, blocks)});
        let r = post_json(&st, &format!("{s}/costmap"), &big_req).await;
        assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
        assert!(
            r.error().contains("2048 x 1024") && r.error().contains("\"format\": \"f32\""),
            "{}",
            r.error()
        );
        big_req["format"] = json!("f32");
        let r = post_json(&st, &format!("{s}/costmap"), &big_req).await;
        assert_eq!(
            r.status,
            StatusCode::OK,
            "{}",
            String::from_utf8_lossy(&r.body)
        );
        let (head, costs) = decode_f32_reply(&r.body);
        assert_eq!(
            (head["width"].as_u64(), head["height"].as_u64()),
            (Some(2048), Some(1024))
        );
        assert_eq!(costs.len(), 2048 * 1024);
        assert!(
            costs.iter().all(|c| (0.0..=1.0).contains(c)),
            "an upload is valid everywhere"
        );
        big_req["format"] = json!("png");
        let r = post_json(&st, &format!("{s}/costmap"), &big_req).await;
        assert_eq!(r.status, StatusCode::BAD_REQUEST);
    });
}

/// Not an image, empty, corrupt, grayscale, a header claiming 100000 x 100000 pixels, a body
/// over the limit: each a 4xx with the reason, and the server goes on serving.
#[test]
fn bad_uploads_get_a_reason_and_limits_hold() {
    rt().block_on(async {
        let st = studio();
        let s = session(&st).await;
        let up = format!("{s}/images");
        let rgb = image::DynamicImage::ImageRgb8(image::RgbImage::from_pixel(
            256,
            128,
            image::Rgb([10, 200, 30]),
        ));
        let mut bomb = png(&image::DynamicImage::ImageRgb8(image::RgbImage::new(1, 1)));
        bomb[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        bomb[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        let crc = crc32fast::hash(&bomb[12..29]);
        bomb[29..33].copy_from_slice(&crc.to_be_bytes());
        let mut corrupt = png(&rgb);
        corrupt.truncate(corrupt.len() / 2);
        let gray = png(&image::DynamicImage::ImageLuma8(image::GrayImage::new(
            256, 128,
        )));
        for (body, status, want) in [
            (Vec::new(), StatusCode::BAD_REQUEST, "empty"),
            (
                b"hello, not an image".to_vec(),
                StatusCode::UNPROCESSABLE_ENTITY,
                "not an image",
            ),
            (
                corrupt,
                StatusCode::UNPROCESSABLE_ENTITY,
                "cannot be decoded",
            ),
            (gray, StatusCode::UNPROCESSABLE_ENTITY, "grayscale"),
            (bomb, StatusCode::UNPROCESSABLE_ENTITY, "100000 x 100000"),
            (
                vec![0u8; pacer_studio::DEFAULT_MAX_BODY + 1],
                StatusCode::PAYLOAD_TOO_LARGE,
                "limit",
            ),
        ] {
            let r = send(&st, "POST", &up, body).await;
            assert_eq!(
                r.status,
                status,
                "{want}: {}",
                String::from_utf8_lossy(&r.body)
            );
            assert!(r.error().contains(want), "{want}: {}", r.error());
        }
        let ok = send(&st, "POST", &up, png(&rgb)).await;
        assert_eq!(ok.status, StatusCode::OK);
        assert_eq!(ok.json()["width"], json!(256));
        let r = send(
            &st,
            "POST",
            &format!("{s}/import"),
            b"PK\x03\x04 broken".to_vec(),
        )
        .await;
        assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY);
        let r = post_json(
            &st,
            &format!("{s}/images/terrain"),
            &json!({"index": 100_000}),
        )
        .await;
        assert_eq!(r.status, StatusCode::NOT_FOUND);
    });
}

/// One tab cannot use another's images, an unknown session is refused, and an imported
/// bundle comes back as images and pairs of the importing session only.
#[test]
fn sessions_are_apart_and_a_bundle_imports() {
    rt().block_on(async {
        let st = studio();
        let (a, b) = (session(&st).await, session(&st).await);
        let img = post_json(&st, &format!("{a}/images/terrain"), &json!({"index": 3})).await.json();
        let id = img["id"].as_u64().unwrap();
        assert_eq!(send(&st, "GET", &format!("{a}/images/{id}"), Vec::new()).await.status, StatusCode::OK);
        let r = send(&st, "GET", &format!("{b}/images/{id}"), Vec::new()).await;
        assert_eq!(r.status, StatusCode::NOT_FOUND, "session b sees a's image");
        let r = send(&st, "GET", "/api/sessions/0123/images/1", Vec::new()).await;
        assert_eq!(r.status, StatusCode::NOT_FOUND);
        assert!(r.error().contains("session"), "{}", r.error());

        let p = |id: &str, x: u32| json!({"id": id, "image": id_of(&img), "crop": [x, 8, 32, 32], "terrain": id});
        let ctx = json!({"patches": [p("grass", 0), p("mud", 64)], "pairs": [["grass", "mud"]]});
        let zip = post_json(&st, &format!("{a}/export/context.zip"), &json!({"bev": id, "context": ctx})).await;
        assert_eq!(zip.status, StatusCode::OK, "{}", String::from_utf8_lossy(&zip.body));
        let r = send(&st, "POST", &format!("{b}/import"), zip.body.clone()).await;
        assert_eq!(r.status, StatusCode::OK, "{}", String::from_utf8_lossy(&r.body));
        let v = r.json();
        assert_eq!(v["context"]["pairs"].as_array().unwrap().len(), 1);
        assert_eq!(v["context"]["patches"][0]["terrain"], json!("grass"));
        let new_id = v["images"][0]["id"].as_u64().unwrap();
        assert_eq!(send(&st, "GET", &format!("{b}/images/{new_id}"), Vec::new()).await.status, StatusCode::OK);
        // The same bundle again: patch ids of its own, never those of the first import.
        let again = send(&st, "POST", &format!("{b}/import"), zip.body.clone()).await.json();
        let ids = |v: &serde_json::Value| -> Vec<String> {
            v["context"]["patches"].as_array().unwrap().iter().map(|p| p["id"].as_str().unwrap().to_string()).collect()
        };
        let (first, second) = (ids(&v), ids(&again));
        assert!(first.iter().all(|i| !second.contains(i)), "{first:?} then {second:?}");
    });
}

fn id_of(v: &serde_json::Value) -> u64 {
    v["id"].as_u64().unwrap()
}

#[test]
fn the_page_and_its_info_are_served() {
    rt().block_on(async {
        let st = studio();
        let page = send(&st, "GET", "/", Vec::new()).await;
        assert!(page.content_type.starts_with("text/html"));
        assert!(String::from_utf8_lossy(&page.body).contains("app.js"));
        assert_eq!(
            send(&st, "GET", "/app.js", Vec::new()).await.status,
            StatusCode::OK
        );
        let info = send(&st, "GET", "/api/info", Vec::new()).await.json();
        assert_eq!(info["colormap"].as_array().unwrap().len(), 256);
        assert_eq!(info["patch_size"], json!(32));
        let t = send(&st, "GET", "/api/terrains", Vec::new()).await.json();
        assert!(t["terrains"].as_array().unwrap().len() > 10);
        assert_eq!(
            send(&st, "GET", "/../../etc/passwd", Vec::new())
                .await
                .status,
            StatusCode::NOT_FOUND
        );
    });
}

/// A URL path value that does not parse (an image id that is not a number, or too large) is a
/// 400 with the studio's `{"error"}` JSON, not axum's plain-text "Invalid URL".
#[test]
fn bad_url_path_values_are_json_errors() {
    rt().block_on(async {
        let st = studio();
        let s = session(&st).await;
        for uri in [
            format!("{s}/images/abc"),
            format!("{s}/images/99999999999"),
            format!("{s}/jobs/-1"),
            "/api/terrains/x".to_string(),
        ] {
            let r = send(&st, "GET", &uri, Vec::new()).await;
            assert_eq!(r.status, StatusCode::BAD_REQUEST, "{uri}");
            assert!(
                r.content_type.starts_with("application/json"),
                "{uri}: {}",
                r.content_type
            );
            assert!(!r.error().is_empty(), "{uri}");
        }
    });
}

/// Map mode: a generated world, a simulated run with progress and a scored result; the same
/// world saved by `World::save` and uploaded as a zip loads back; folder names that are paths
/// are refused.
#[test]
fn map_mode_runs_the_robot_and_scores_it() {
    rt().block_on(async {
        let st = studio();
        let s = session(&st).await;
        let w = post_json(&st, &format!("{s}/maps/world"), &json!({"seed": 3, "style": "campus", "size": 512})).await;
        assert_eq!(w.status, StatusCode::OK, "{}", String::from_utf8_lossy(&w.body));
        let w = w.json();
        assert_eq!((w["width"].as_u64(), w["env"].as_str()), (Some(512), Some("seen")));
        let res = w["resolution"].to_string();
        assert!(res.len() <= 6, "the world's resolution as written: {res}");
        let (map, image) = (w["map"].as_u64().unwrap(), w["image"]["id"].as_u64().unwrap());
        let p = |id: &str, x: u32| json!({"id": id, "image": image, "crop": [x, 200, 32, 32]});
        let ctx = json!({"patches": [p("a", 100), p("b", 300)], "pairs": [["a", "b"]]});
        let run = json!({"context": ctx, "start": [470, 40], "goal": [40, 470], "preference": "inverted"});
        let r = post_json(&st, &format!("{s}/maps/{map}/run"), &run).await;
        assert_eq!(r.status, StatusCode::OK, "{}", String::from_utf8_lossy(&r.body));
        let job = r.json()["job"].as_u64().unwrap();
        let t = std::time::Instant::now();
        let result = loop {
            let v = send(&st, "GET", &format!("{s}/jobs/{job}"), Vec::new()).await.json();
            match v["state"].as_str().unwrap() {
                "running" => assert!(t.elapsed().as_secs() < 600, "the run takes too long"),
                "done" => break v["result"].clone(),
                other => panic!("{other}: {v}"),
            }
            tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        };
        let exec = &result["executed"];
        assert_eq!(exec["path"][0], json!([470, 40]));
        assert_eq!(result["ground_truth"]["path"][0], json!([470, 40]));
        assert_eq!(result["ground_truth"]["path"].as_array().unwrap().last().unwrap(), &json!([40, 470]));
        let sum: f64 = exec["shares"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).sum();
        assert!((sum - 1.0).abs() < 1e-9, "{sum}");
        assert!(exec["regret"].as_f64().unwrap() >= -1e-9, "{exec}");
        assert_eq!(result["preference"], json!("inverted"));

        // A bad cell, a bad preference, an unknown world.
        let mut bad = run.clone();
        bad["goal"] = json!([40, 9000]);
        let r = post_json(&st, &format!("{s}/maps/{map}/run"), &bad).await;
        assert!(r.error().contains("outside the 512 x 512 (width x height) world"), "{}", r.error());
        bad["goal"] = json!([40, 470]);
        bad["preference"] = json!("sideways");
        assert_eq!(post_json(&st, &format!("{s}/maps/{map}/run"), &bad).await.status, StatusCode::BAD_REQUEST);
        assert_eq!(post_json(&st, &format!("{s}/maps/999/run"), &run).await.status, StatusCode::NOT_FOUND);

        // Upload: the folder `pacer data world` writes, zipped.
        let lib = pacer_core::TerrainLibrary::load(&pacer_core::terrain::bundled_terrain_dir()).unwrap();
        let world = pacer_studio::map::generate(&lib, "novel", 5, 256).unwrap();
        let dir = tempfile::tempdir().unwrap();
        world.save(dir.path()).unwrap();
        let read = |n: &str| std::fs::read(dir.path().join(n)).unwrap();
        let (a, b, c) = (read("world.png"), read("labels.png"), read("legend.json"));
        let zip = pacer_studio::spec::zip_files(&[("world.png", &a), ("labels.png", &b), ("legend.json", &c)]).unwrap();
        let up = send(&st, "POST", &format!("{s}/maps/upload"), zip).await;
        assert_eq!(up.status, StatusCode::OK, "{}", String::from_utf8_lossy(&up.body));
        assert_eq!(up.json()["env"], json!("unseen"));
        let no_labels = pacer_studio::spec::zip_files(&[("world.png", &a), ("legend.json", &c)]).unwrap();
        let r = send(&st, "POST", &format!("{s}/maps/upload"), no_labels).await;
        assert!(r.error().contains("no labels.png"), "{}", r.error());
        let r = post_json(&st, &format!("{s}/maps/folder"), &json!({"name": "../../etc"})).await;
        assert_eq!(r.status, StatusCode::NOT_FOUND);
    });
}

/// Map upload refuses, each with its `{"error"}`: a grayscale world.png, absurd resolutions
/// (1e30, 0, 1e-9 m/px) and a legend with a label repeated 300 times; the good zip still loads.
#[test]
fn map_upload_refuses_gray_worlds_absurd_resolutions_and_repeated_legend_entries() {
    rt().block_on(async {
        let st = studio();
        let s = session(&st).await;
        let lib =
            pacer_core::TerrainLibrary::load(&pacer_core::terrain::bundled_terrain_dir()).unwrap();
        let world = pacer_studio::map::generate(&lib, "novel", 5, 256).unwrap();
        let dir = tempfile::tempdir().unwrap();
        world.save(dir.path()).unwrap();
        let read = |n: &str| std::fs::read(dir.path().join(n)).unwrap();
        let (rgb, labels, legend) = (read("world.png"), read("labels.png"), read("legend.json"));
        let upload = |w: Vec<u8>, l: Vec<u8>| {
            let st = st.clone();
            let uri = format!("{s}/maps/upload");
            let labels = labels.clone();
            async move {
                let zip = pacer_studio::spec::zip_files(&[
                    ("world.png", &w),
                    ("labels.png", &labels),
                    ("legend.json", &l),
                ])
                .unwrap();
                send(&st, "POST", &uri, zip).await
            }
        };
        let with = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut v: serde_json::Value = serde_json::from_slice(&legend).unwrap();
            f(&mut v);
            serde_json::to_vec(&v).unwrap()
        };
        let gray = png(&image::DynamicImage::ImageLuma8(
            image::load_from_memory(&rgb).unwrap().to_luma8(),
        ));
        let repeated = with(&|v| {
            let e = v["entries"][0].clone();
            v["entries"] = serde_json::Value::Array(vec![e; 300]);
        });
        let mut cases = vec![
            (gray, legend.clone(), "world.png is a grayscale image"),
            (
                rgb.clone(),
                repeated,
                "legend entries 1 and 2 both list label",
            ),
        ];
        for r in [1e30, 0.0, 1e-9, -0.05] {
            let l = with(&|v| v["resolution_m_per_px"] = json!(r));
            cases.push((rgb.clone(), l, "m/px is outside 0.001..=10 m/px"));
        }
        for (w, l, want) in cases {
            let r = upload(w, l).await;
            assert_eq!(r.status, StatusCode::UNPROCESSABLE_ENTITY, "{want}");
            assert!(r.error().contains(want), "{want}: {}", r.error());
        }
        let r = upload(rgb.clone(), legend.clone()).await;
        assert_eq!(
            r.status,
            StatusCode::OK,
            "{}",
            String::from_utf8_lossy(&r.body)
        );
    });
}

/// docs/STUDIO.md's example costmap request, sent as written to a session whose image 1 is
/// `examples/bev/campus_a`: both crops lie on valid ground, and the path is found.
#[test]
fn the_documented_request_crops_valid_ground() {
    rt().block_on(async {
        let doc =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/STUDIO.md"))
                .unwrap();
        let block = doc
            .split("A costmap request:\n\n```json\n")
            .nth(1)
            .and_then(|rest| rest.split("\n```").next())
            .expect("STUDIO.md has the example request");
        let req: serde_json::Value = serde_json::from_str(block).expect("the example is JSON");
        let st = studio();
        let s = session(&st).await;
        let img = post_json(
            &st,
            &format!("{s}/images/example"),
            &json!({"name": "campus_a"}),
        )
        .await
        .json();
        assert_eq!(
            img["id"], req["bev"],
            "the example's image is the session's first"
        );
        let r = post_json(&st, &format!("{s}/costmap"), &req).await;
        assert_eq!(
            r.status,
            StatusCode::OK,
            "{}",
            String::from_utf8_lossy(&r.body)
        );
        let v = r.json();
        let (costs, valid) = costs_of(&v);
        let w = v["width"].as_u64().unwrap() as usize;
        for p in req["context"]["patches"].as_array().unwrap() {
            let c: Vec<usize> = p["crop"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_u64().unwrap() as usize)
                .collect();
            let masked = (c[1]..c[1] + c[3])
                .flat_map(|y| (c[0]..c[0] + c[2]).map(move |x| y * w + x))
                .filter(|&i| !valid[i])
                .count();
            assert_eq!(
                masked, 0,
                "patch {}: {masked} of its pixels are masked",
                p["id"]
            );
        }
        assert!(
            v["path"].as_array().is_some_and(|p| p.len() > 50),
            "{}",
            v["path"]
        );
        assert!(costs.iter().all(|c| c.is_finite()));
    });
}
