//! Preview grids of training examples, like the paper's Fig. 3: one row per example with its
//! context pairs side by side (preferred patch on top), the BEV (invalid area grey) and the
//! target costmap (dark = cheap, bright = costly, invalid grey).
//!
//! A coloured bar on the left of each row tells the dataset: blue D_real, orange D_shuffled
//! (red when it is the inverted ordering), green D_synthetic. Above each row a caption (DejaVu
//! Sans, embedded in `pacer-core`) names the dataset, the context pairs left to right and the
//! view's terrains cheapest first; [`describe`] gives the full text (ordering, replacements,
//! costs) for a caption file.

use image::{Rgb, RgbImage};
use pacer_core::colormap::{cost_color, MASKED_GREY};
use pacer_core::figure::{draw_text, fit_text, upscale};

use crate::dataset::{DatasetKind, Example};

const BACKGROUND: Rgb<u8> = Rgb([24, 24, 28]);
const BAR_W: u32 = 8;
const GAP: u32 = 8;
const PAIR_GAP: u32 = 4;
/// Gap between the two patches of a pair, so the pair reads as "top over bottom".
const INNER_GAP: u32 = 2;
const ROW_GAP: u32 = 6;
/// Height of the caption strip above each row, and its font size.
const CAPTION_H: u32 = 16;
const CAPTION_PX: f64 = 12.0;
const CAPTION_COLOR: Rgb<u8> = Rgb([225, 225, 225]);

/// Colour of the dataset bar of an example.
pub fn dataset_color(ex: &Example) -> Rgb<u8> {
    match (ex.dataset, ex.inverted) {
        (DatasetKind::Real, _) => Rgb([60, 120, 230]),
        (DatasetKind::Shuffled, false) => Rgb([235, 150, 30]),
        (DatasetKind::Shuffled, true) => Rgb([220, 50, 50]),
        (DatasetKind::Synthetic, _) => Rgb([60, 185, 90]),
    }
}

/// Layout numbers shared by every row of a grid.
struct GridLayout {
    zoom: u32,
    patch: (u32, u32),
    pairs: usize,
    bev: (u32, u32),
}

impl GridLayout {
    fn context_w(&self) -> u32 {
        let n = self.pairs as u32;
        n * self.patch.0 * self.zoom + n.saturating_sub(1) * PAIR_GAP
    }

    fn row_h(&self) -> u32 {
        (2 * self.patch.1 * self.zoom + INNER_GAP).max(self.bev.1)
    }

    fn row_w(&self) -> u32 {
        BAR_W + GAP + self.context_w() + GAP + self.bev.0 + GAP + self.bev.0 + GAP
    }
}

/// Draws a grid of examples, one row each under its caption. All examples should share n and
/// the BEV size (the first example's are used). Patches are magnified so a pair is as tall as
/// the BEV.
pub fn preview_grid(examples: &[Example]) -> RgbImage {
    let Some(first) = examples.first() else {
        return RgbImage::from_pixel(1, 1, BACKGROUND);
    };
    let patch = first.context.patch_size();
    let bev = first.bev.dimensions();
    let zoom = (bev.1.saturating_sub(INNER_GAP) / (2 * patch.1.max(1))).max(1);
    let layout = GridLayout {
        zoom,
        patch,
        pairs: examples.iter().map(|e| e.context.len()).max().unwrap_or(1),
        bev,
    };
    let row_h = layout.row_h();
    let pitch = CAPTION_H + row_h + ROW_GAP;
    let height = ROW_GAP + examples.len() as u32 * pitch;
    let mut canvas = RgbImage::from_pixel(layout.row_w(), height, BACKGROUND);
    for (r, ex) in examples.iter().enumerate() {
        let y = ROW_GAP + r as u32 * pitch;
        let max_w = canvas.width().saturating_sub(BAR_W + GAP + GAP);
        let text = fit_text(&caption(ex), CAPTION_PX, max_w);
        draw_text(
            &mut canvas,
            &text,
            (BAR_W + GAP) as i32,
            (y + 1) as i32,
            CAPTION_PX,
            CAPTION_COLOR,
        );
        draw_row(&mut canvas, ex, &layout, y + CAPTION_H);
    }
    canvas
}

/// The caption of a row: dataset (and D_synthetic replacements), the pairs left to right, the
/// view's terrains cheapest first.
pub fn caption(ex: &Example) -> String {
    let kind = match (ex.dataset, ex.inverted) {
        (DatasetKind::Shuffled, true) => "inverted".to_owned(),
        (k, _) => k.to_string(),
    };
    let pairs: Vec<String> = ex.pairs.iter().map(|(a, b)| format!("{a} > {b}")).collect();
    let mut view: Vec<(f32, &str)> = ex
        .terrain_costs
        .iter()
        .zip(&ex.terrains)
        .map(|(c, t)| (*c, t.as_str()))
        .collect();
    view.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(b.1)));
    let mut order = String::new();
    for (i, (c, t)) in view.iter().enumerate() {
        if i > 0 {
            order.push_str(if *c == view[i - 1].0 { " = " } else { " < " });
        }
        order.push_str(t);
    }
    let replaced: String = ex
        .replaced
        .iter()
        .map(|r| format!(" [{} -> {}]", r.original, r.name))
        .collect();
    format!(
        "{kind}{replaced}: {}   |   view cost: {order}",
        pairs.join(", ")
    )
}

fn draw_row(canvas: &mut RgbImage, ex: &Example, l: &GridLayout, y0: u32) {
    let row_h = l.row_h();
    fill_rect(canvas, 0, y0, BAR_W, row_h, dataset_color(ex));
    let mut x = BAR_W + GAP;
    let ctx_h = 2 * l.patch.1 * l.zoom + INNER_GAP;
    let cy = y0 + (row_h - ctx_h) / 2;
    for pair in ex.context.pairs() {
        blit_zoomed(canvas, &pair.preferred.image, x, cy, l.zoom);
        blit_zoomed(
            canvas,
            &pair.other.image,
            x,
            cy + l.patch.1 * l.zoom + INNER_GAP,
            l.zoom,
        );
        x += l.patch.0 * l.zoom + PAIR_GAP;
    }
    x = BAR_W + GAP + l.context_w() + GAP;
    let by = y0 + (row_h - l.bev.1) / 2;
    let (w, h) = ex.bev.dimensions();
    for yy in 0..h.min(l.bev.1) {
        for xx in 0..w.min(l.bev.0) {
            let i = (yy * w + xx) as usize;
            let ok = ex.valid.get(i).copied().unwrap_or(false);
            let px = if ok {
                *ex.bev.get_pixel(xx, yy)
            } else {
                MASKED_GREY
            };
            canvas.put_pixel(x + xx, by + yy, px);
            let cost = if ok {
                cost_color(ex.target.get(i).copied().unwrap_or(0.0))
            } else {
                MASKED_GREY
            };
            canvas.put_pixel(x + l.bev.0 + GAP + xx, by + yy, cost);
        }
    }
}

fn fill_rect(canvas: &mut RgbImage, x: u32, y: u32, w: u32, h: u32, c: Rgb<u8>) {
    for yy in y..(y + h).min(canvas.height()) {
        for xx in x..(x + w).min(canvas.width()) {
            canvas.put_pixel(xx, yy, c);
        }
    }
}

/// Pastes `patch` magnified by an integer `zoom` into `canvas` at `(x, y)`, nearest neighbour
/// so the preview shows the patch's real pixels.
fn blit_zoomed(canvas: &mut RgbImage, patch: &RgbImage, x: u32, y: u32, zoom: u32) {
    image::imageops::replace(canvas, &upscale(patch, zoom), i64::from(x), i64::from(y));
}

/// One caption line per example: row, dataset, ordering, context pairs, replacements, and the
/// target cost of each terrain in view.
pub fn describe(examples: &[Example]) -> String {
    let mut out = String::new();
    for (r, ex) in examples.iter().enumerate() {
        let kind = match (ex.dataset, ex.inverted) {
            (DatasetKind::Shuffled, true) => "shuffled (inverted)".to_owned(),
            (k, _) => k.to_string(),
        };
        let pairs: Vec<String> = ex.pairs.iter().map(|(a, b)| format!("{a} > {b}")).collect();
        let costs: Vec<String> = ex
            .terrains
            .iter()
            .zip(&ex.terrain_costs)
            .map(|(t, c)| format!("{t}={c:.2}"))
            .collect();
        out.push_str(&format!(
            "row {r}: {kind} | example {} scene {} | ordering {} | context [{}] | view costs {}",
            ex.index,
            ex.scene,
            ex.ordering,
            pairs.join("; "),
            costs.join(" ")
        ));
        if !ex.replaced.is_empty() {
            let rep: Vec<String> = ex
                .replaced
                .iter()
                .map(|r| format!("{} -> {} ({})", r.original, r.name, r.texture))
                .collect();
            out.push_str(&format!(" | replaced {}", rep.join(", ")));
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ordering::Ordering;
    use crate::Pose;
    use pacer_core::{Patch, PreferenceContext, PreferencePair};

    fn example(dataset: DatasetKind, inverted: bool) -> Example {
        let (w, h) = (64u32, 32u32);
        let n = (w * h) as usize;
        // Left half cheap (0), right half costly (1), first column invalid.
        let valid: Vec<bool> = (0..n).map(|i| i % w as usize != 0).collect();
        let target: Vec<f32> = (0..n)
            .map(|i| {
                if valid[i] && i % w as usize >= 32 {
                    1.0
                } else {
                    0.0
                }
            })
            .collect();
        let patch = |c: u8| Patch::new(RgbImage::from_pixel(8, 8, Rgb([c, c, c])), "t");
        let pairs = (0..2)
            .map(|_| PreferencePair {
                preferred: patch(10),
                other: patch(240),
            })
            .collect();
        Example {
            bev: RgbImage::from_pixel(w, h, Rgb([0, 200, 0])),
            valid,
            target,
            context: PreferenceContext::new(pairs).unwrap(),
            dataset,
            index: 3,
            terrains: vec!["concrete".into(), "grass".into()],
            terrain_costs: vec![0.0, 1.0],
            labels: vec![0; n],
            ordering: Ordering::strict(["concrete", "grass"]).unwrap(),
            pairs: vec![("concrete".into(), "grass".into()); 2],
            inverted,
            replaced: vec![],
            scene: 0,
            pose: Pose {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
        }
    }

    #[test]
    fn grid_layout_and_colours() {
        let exs = vec![
            example(DatasetKind::Real, false),
            example(DatasetKind::Shuffled, true),
        ];
        let g = preview_grid(&exs);
        // zoom = (32 - 2) / 16 = 1; context 2*8 + 4 = 20 wide; row 32 tall.
        let row_w = BAR_W + GAP + 20 + GAP + 64 + GAP + 64 + GAP;
        let pitch = CAPTION_H + 32 + ROW_GAP;
        assert_eq!(g.dimensions(), (row_w, ROW_GAP + 2 * pitch));
        let y0 = ROW_GAP + CAPTION_H;
        let y = y0 + 10;
        assert_eq!(*g.get_pixel(0, y), Rgb([60, 120, 230]));
        assert_eq!(*g.get_pixel(0, y + pitch), Rgb([220, 50, 50]));
        // The caption strip holds drawn text (bright pixels); the bar does not reach it.
        let strip_bright = (ROW_GAP..y0)
            .flat_map(|yy| (BAR_W + GAP..row_w).map(move |xx| (xx, yy)))
            .filter(|&(xx, yy)| g.get_pixel(xx, yy).0[0] > 150)
            .count();
        assert!(strip_bright > 20, "{strip_bright}");
        assert_eq!(*g.get_pixel(0, ROW_GAP + 2), BACKGROUND);
        // Preferred patch (dark) on top of the other (bright).
        // The pair (18 px tall) is centred in the 32 px row: top patch rows 7..15.
        let (cx, cy) = (BAR_W + GAP + 2, y0 + 7);
        assert_eq!(*g.get_pixel(cx, cy), Rgb([10, 10, 10]));
        assert_eq!(*g.get_pixel(cx, cy + 7), Rgb([10, 10, 10]));
        assert_eq!(*g.get_pixel(cx, cy + 8), BACKGROUND);
        assert_eq!(*g.get_pixel(cx, cy + 8 + INNER_GAP), Rgb([240, 240, 240]));
        // BEV: invalid column grey, else the image.
        let bx = BAR_W + GAP + 20 + GAP;
        assert_eq!(*g.get_pixel(bx, y), MASKED_GREY);
        assert_eq!(*g.get_pixel(bx + 5, y), Rgb([0, 200, 0]));
        // Heatmap: cheap dark, costly bright, invalid grey.
        let hx = bx + 64 + GAP;
        assert_eq!(*g.get_pixel(hx, y), MASKED_GREY);
        assert_eq!(*g.get_pixel(hx + 5, y), cost_color(0.0));
        assert_eq!(*g.get_pixel(hx + 40, y), cost_color(1.0));
        let lum = |p: &Rgb<u8>| p.0.iter().map(|&c| u32::from(c)).sum::<u32>();
        assert!(lum(g.get_pixel(hx + 40, y)) > lum(g.get_pixel(hx + 5, y)) + 300);
    }

    #[test]
    fn row_caption_orders_view_terrains_and_fits() {
        let mut ex = example(DatasetKind::Real, false);
        ex.terrains = vec!["a".into(), "b".into(), "c".into()];
        ex.terrain_costs = vec![1.0, 0.0, 0.0];
        assert_eq!(
            caption(&ex),
            "real: concrete > grass, concrete > grass   |   view cost: b = c < a"
        );
        let mut syn = example(DatasetKind::Synthetic, false);
        syn.replaced = vec![crate::dataset::Replacement {
            original: "grass".into(),
            name: "mud".into(),
            texture: "novel/mud/m.png".into(),
        }];
        assert!(caption(&syn).starts_with("synthetic [grass -> mud]: concrete > grass"));
        let cut = fit_text(&caption(&ex), CAPTION_PX, 80);
        assert!(
            cut.ends_with("...") && pacer_core::figure::text_width(&cut, CAPTION_PX) <= 80,
            "{cut}"
        );
    }

    #[test]
    fn caption_names_dataset_and_pairs() {
        let text = describe(&[example(DatasetKind::Shuffled, true)]);
        assert!(text.starts_with("row 0: shuffled (inverted)"), "{text}");
        assert!(
            text.contains("concrete > grass; concrete > grass"),
            "{text}"
        );
        assert!(text.contains("grass=1.00"), "{text}");
    }
}
