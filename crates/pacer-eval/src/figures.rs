//! Figures of the benchmark (like the paper's Fig. 5/6): the executed path of every method over
//! the first world of each environment, realistic preference on the left, inverted on the
//! right, with a colour legend.

use std::path::{Path, PathBuf};

use image::{Rgb, RgbImage};
use pacer_core::figure::{draw_text, hstack_captioned, vstack};
use pacer_plan::{draw_path, PathStyle};

use crate::error::Result;
use crate::scenario::{ContextKind, Env, PreferenceKind};
use crate::suite::{SuiteOutput, GROUND_TRUTH, ORACLE};

/// Longest side of a world panel, pixels.
const PANEL: u32 = 512;

const PALETTE: [Rgb<u8>; 7] = [
    Rgb([0, 255, 255]),
    Rgb([255, 60, 220]),
    Rgb([255, 150, 0]),
    Rgb([60, 110, 255]),
    Rgb([170, 255, 60]),
    Rgb([255, 40, 40]),
    Rgb([160, 90, 255]),
];

/// The paths to draw: `(label, context, method, colour)`, Ground Truth first (drawn under the
/// others).
fn legend(out: &SuiteOutput) -> Vec<(String, ContextKind, String, Rgb<u8>)> {
    let mut v = vec![(
        "Ground Truth".to_owned(),
        ContextKind::Informative,
        GROUND_TRUTH.to_owned(),
        Rgb([255, 255, 255]),
    )];
    let mut k = 0;
    let mut next = || {
        let c = PALETTE[k % PALETTE.len()];
        k += 1;
        c
    };
    for (name, _) in &out.models {
        v.push((name.clone(), ContextKind::Informative, name.clone(), next()));
    }
    if let Some((name, _)) = out.models.first() {
        v.push((
            format!("{name} (uninformative context)"),
            ContextKind::Uninformative,
            name.clone(),
            Rgb([255, 235, 0]),
        ));
    }
    for name in &out.other_methods {
        v.push((name.clone(), ContextKind::Informative, name.clone(), next()));
    }
    if out.figure_runs.iter().any(|r| r.method == ORACLE) {
        v.push((
            "local oracle (true local costs)".into(),
            ContextKind::Informative,
            ORACLE.into(),
            Rgb([120, 120, 120]),
        ));
    }
    v
}

/// The figure of one environment, `None` if it has no world.
pub fn env_figure(out: &SuiteOutput, env: Env) -> Option<RgbImage> {
    let (_, rgb, _, _) = out.figure_worlds.iter().find(|(e, ..)| *e == env)?;
    let (w, h) = rgb.dimensions();
    let scale = f64::from(PANEL) / f64::from(w.max(h));
    let (pw, ph) = (
        ((f64::from(w) * scale).round() as u32).max(1),
        ((f64::from(h) * scale).round() as u32).max(1),
    );
    let base = image::imageops::resize(rgb, pw, ph, image::imageops::FilterType::Triangle);
    let items = legend(out);
    let panels: Vec<(RgbImage, String)> = PreferenceKind::ALL
        .iter()
        .map(|&pref| {
            let mut img = base.clone();
            for (_, ctx, method, colour) in &items {
                if let Some(run) = out.figure_runs.iter().find(|r| {
                    r.env == env && r.preference == pref && r.context == *ctx && r.method == *method
                }) {
                    let style = PathStyle {
                        line: *colour,
                        ..PathStyle::default()
                    };
                    draw_path(&mut img, (h as usize, w as usize), &run.path, &style);
                }
            }
            (img, format!("{} preference", pref.name()))
        })
        .collect();
    let refs: Vec<(&RgbImage, &str)> = panels.iter().map(|(i, c)| (i, c.as_str())).collect();
    let row = hstack_captioned(&refs, 8, 20);
    let line_h = 20;
    let mut key = RgbImage::from_pixel(
        row.width(),
        (items.len() as u32 + 1) * line_h + 8,
        Rgb([255, 255, 255]),
    );
    draw_text(
        &mut key,
        &format!(
            "{} environment, world seed {}: executed paths (start green, goal blue)",
            env.name(),
            out.worlds
                .iter()
                .find(|x| x.env == env)
                .map_or(0, |x| x.seed)
        ),
        8,
        4,
        16.0,
        Rgb([0, 0, 0]),
    );
    for (i, (label, _, _, colour)) in items.iter().enumerate() {
        let y = (i as u32 + 1) * line_h + 4;
        for yy in y + 3..y + 15 {
            for xx in 8..40 {
                let c = if yy == y + 3 || yy == y + 14 || xx == 8 || xx == 39 {
                    Rgb([0, 0, 0])
                } else {
                    *colour
                };
                key.put_pixel(xx, yy, c);
            }
        }
        draw_text(&mut key, label, 48, y as i32, 16.0, Rgb([0, 0, 0]));
    }
    Some(vstack(&[row, key], 0))
}

/// Writes `paths_seen.png` and `paths_unseen.png` into `dir`; returns their paths.
pub fn write_figures(out: &SuiteOutput, dir: &Path) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    for env in Env::ALL {
        if let Some(fig) = env_figure(out, env) {
            let p = dir.join(format!("paths_{}.png", env.name()));
            pacer_core::write_png(&fig, &p)?;
            written.push(p);
        }
    }
    Ok(written)
}
