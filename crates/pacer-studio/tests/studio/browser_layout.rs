//! The page's layout on the screens people have: at 1366 x 768 (most laptops), 1600 x 900 and
//! 1920 x 1080 the source image, the pairs and the costmap with its legend are all in view
//! without scrolling, side by side, and map mode waits collapsed below. Screenshots at the
//! smallest and largest sizes land in `CARGO_TARGET_TMPDIR`.

use serde_json::{json, Value};

use crate::browser::*;

/// What must be in view, by element id.
const PANELS: [&str; 6] = ["source", "patches", "pairs", "overlay", "heat", "legend"];

#[test]
fn the_source_pairs_and_costmap_are_in_view_at_laptop_and_desktop_sizes() {
    with_page(1366, 768, |c| async move {
        two_pairs(&c, "the costmap").await;
        let before = drawn(&c).await;
        click_at(&c, "overlay", 40.0, 12.0, 3.0).await;
        click_at(&c, "overlay", 210.0, 12.0, 3.0).await;
        settle(&c, before, "the path").await;

        for (w, h) in [(1366, 768), (1600, 900), (1920, 1080)] {
            viewport(&c, w, h).await;
            js(&c, "window.scrollTo(0, 0); return true;").await;
            let script = format!(
                "const out = {{}};
                 for (const id of {PANELS:?}) {{
                     const r = document.getElementById(id).getBoundingClientRect();
                     out[id] = [r.left, r.top, r.right, r.bottom];
                 }}
                 return out;"
            );
            let boxes = js(&c, &script).await;
            let b = |id: &str| -> [f64; 4] {
                let v = &boxes[id];
                [0, 1, 2, 3].map(|i| v[i].as_f64().unwrap())
            };
            for id in PANELS {
                let [l, t, r, bt] = b(id);
                assert!(
                    l >= 0.0 && t >= 0.0 && r <= f64::from(w) && bt <= f64::from(h),
                    "{w} x {h}: #{id} at [{l}, {t}, {r}, {bt}] is not wholly in view"
                );
                assert!(
                    r - l > 20.0 && bt - t > 20.0,
                    "{w} x {h}: #{id} is empty: [{l}, {t}, {r}, {bt}]"
                );
            }
            // The costmap beside the source, not below it, and big enough to read.
            let (src, heat, overlay, legend) = (b("source"), b("heat"), b("overlay"), b("legend"));
            assert!(
                src[2] <= overlay[0] && src[2] <= heat[0],
                "{w} x {h}: the costmap is not beside the source"
            );
            assert!(
                legend[0] >= heat[2],
                "{w} x {h}: the legend is not beside the heatmap"
            );
            assert!(
                heat[2] - heat[0] >= 500.0,
                "{w} x {h}: the heatmap is {} px wide",
                heat[2] - heat[0]
            );
            // Both pair rows wholly in view.
            let rows = js(&c, "return [...document.querySelectorAll('#pairs li')].map(li => li.getBoundingClientRect().bottom);").await;
            for r in rows.as_array().unwrap() {
                assert!(
                    r.as_f64().unwrap() <= f64::from(h),
                    "{w} x {h}: a pair row ends at {r}"
                );
            }
            // Map mode waits collapsed, reserving no room.
            let world = js(&c, "return [document.getElementById('world-panel').open, document.getElementById('world').getBoundingClientRect().height];").await;
            assert_eq!(
                world,
                json!([false, 0]),
                "{w} x {h}: map mode is open or takes room"
            );
            if w != 1600 {
                screenshot(&c, &format!("studio_{w}x{h}.png")).await;
            }
        }

        // The colour bar runs from dark (0, preferred, at the bottom) to bright (1, at the top),
        // as the heatmap's colours do.
        let ends = js(
            &c,
            "const g = document.getElementById('colorbar').getContext('2d');
             const luma = (y) => { const d = g.getImageData(0, y, 1, 1).data; return 0.299 * d[0] + 0.587 * d[1] + 0.114 * d[2]; };
             return [luma(0), luma(255)];",
        )
        .await;
        let (top, bottom) = (ends[0].as_f64().unwrap(), ends[1].as_f64().unwrap());
        assert!(
            top > bottom + 100.0,
            "the colour bar: top {top:.0}, bottom {bottom:.0}"
        );
        let legend = text(&c, "legend").await;
        for word in [
            "0 preferred",
            "1 least preferred",
            "masked",
            "start",
            "goal",
            "path",
        ] {
            assert!(legend.contains(word), "the legend lacks `{word}`: {legend}");
        }

        // An error is shown beside the control that caused it, in view, as well as in the
        // banner: a file that is no zip, imported.
        viewport(&c, 1366, 768).await;
        import_file(&c, "'not a zip'", "notes.zip", "application/zip").await;
        wait_js(
            &c,
            "!document.getElementById('context-error').hidden",
            "the import error",
            30,
        )
        .await;
        let beside = js(&c, "const e = document.getElementById('context-error'); const r = e.getBoundingClientRect(); return [e.textContent, r.bottom <= window.innerHeight, document.getElementById('error').textContent];").await;
        let text = beside[0].as_str().unwrap();
        assert!(
            text.starts_with("notes.zip: ") && text.contains("zip"),
            "{beside}"
        );
        assert_eq!(
            beside[1],
            json!(true),
            "the import error is out of view: {beside}"
        );
        assert_eq!(beside[2], Value::from(text), "the banner says the same");
        c
    });
}
