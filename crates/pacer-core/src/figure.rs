//! Small picture-composition helpers: panels side by side with captions, for the figures
//! people look at (demo, previews, benchmark paths). Text is drawn with the embedded font.

use image::{Rgb, RgbImage};
use plotters::prelude::*;

/// Registers the embedded font with plotters once (plotters draws text only with a
/// registered font).
pub fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if plotters::style::register_font("sans-serif", FontStyle::Normal, crate::font::DEJAVU_SANS)
            .is_err()
        {
            tracing::warn!("could not register the embedded font; pictures will lack text");
        }
    });
}

/// Draws `text` with its top-left corner at `(x, y)`, `size` pixels high.
pub fn draw_text(img: &mut RgbImage, text: &str, x: i32, y: i32, size: f64, color: Rgb<u8>) {
    register_font();
    let (w, h) = img.dimensions();
    let buf: &mut [u8] = img.as_mut();
    let root = BitMapBackend::with_buffer(buf, (w, h)).into_drawing_area();
    let style = ("sans-serif", size)
        .into_font()
        .color(&RGBColor(color[0], color[1], color[2]));
    // A failed text draw leaves the picture without that caption; not worth failing a run.
    let _ = root.draw_text(text, &style, (x, y));
    let _ = root.present();
}

/// Width in pixels of `text` drawn `size` pixels high (0 when the font cannot measure it).
pub fn text_width(text: &str, size: f64) -> u32 {
    register_font();
    ("sans-serif", size)
        .into_font()
        .box_size(text)
        .map_or(0, |(w, _)| w)
}

/// `text`, cut with an ellipsis so that it fits `max_w` pixels at `size`.
pub fn fit_text(text: &str, size: f64, max_w: u32) -> String {
    if text_width(text, size) <= max_w {
        return text.to_owned();
    }
    let mut chars: Vec<char> = text.chars().collect();
    while chars.pop().is_some() {
        let cut: String = chars.iter().collect::<String>() + "...";
        if text_width(&cut, size) <= max_w {
            return cut;
        }
    }
    String::new()
}

/// Scales an image by an integer factor with nearest-neighbour sampling (keeps cells crisp).
pub fn upscale(img: &RgbImage, factor: u32) -> RgbImage {
    image::imageops::resize(
        img,
        img.width() * factor.max(1),
        img.height() * factor.max(1),
        image::imageops::FilterType::Nearest,
    )
}

/// Panels left to right on a white background, each with a caption above it.
pub fn hstack_captioned(panels: &[(&RgbImage, &str)], gap: u32, caption_h: u32) -> RgbImage {
    let w: u32 =
        panels.iter().map(|(p, _)| p.width()).sum::<u32>() + gap * (panels.len() as u32 + 1);
    let h = panels.iter().map(|(p, _)| p.height()).max().unwrap_or(0) + caption_h + 2 * gap;
    let mut out = RgbImage::from_pixel(w.max(1), h.max(1), Rgb([255, 255, 255]));
    let mut x = gap;
    for (p, caption) in panels {
        image::imageops::overlay(&mut out, *p, i64::from(x), i64::from(gap + caption_h));
        draw_text(
            &mut out,
            caption,
            x as i32,
            gap as i32,
            f64::from(caption_h) * 0.8,
            Rgb([20, 20, 20]),
        );
        x += p.width() + gap;
    }
    out
}

/// Images top to bottom on a white background.
pub fn vstack(rows: &[RgbImage], gap: u32) -> RgbImage {
    let w = rows.iter().map(|r| r.width()).max().unwrap_or(0);
    let h: u32 =
        rows.iter().map(|r| r.height()).sum::<u32>() + gap * rows.len().saturating_sub(1) as u32;
    let mut out = RgbImage::from_pixel(w.max(1), h.max(1), Rgb([255, 255, 255]));
    let mut y = 0;
    for r in rows {
        image::imageops::overlay(&mut out, r, 0, i64::from(y));
        y += r.height() + gap;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn captions_draw_dark_pixels_and_panels_keep_their_content() {
        let a = RgbImage::from_pixel(10, 8, Rgb([255, 0, 0]));
        let b = RgbImage::from_pixel(12, 8, Rgb([0, 0, 255]));
        let fig = hstack_captioned(&[(&a, "Ab"), (&b, "Cd")], 2, 20);
        assert_eq!(fig.dimensions(), (10 + 12 + 3 * 2, 8 + 20 + 4));
        assert_eq!(*fig.get_pixel(2 + 5, 2 + 20 + 4), Rgb([255, 0, 0]));
        assert_eq!(*fig.get_pixel(2 + 10 + 2 + 5, 2 + 20 + 4), Rgb([0, 0, 255]));
        let dark = (0..fig.width())
            .flat_map(|x| (0..20).map(move |y| (x, y)))
            .filter(|&(x, y)| fig.get_pixel(x, y)[0] < 128)
            .count();
        assert!(dark > 0, "caption text drew nothing");
        let up = upscale(&a, 3);
        assert_eq!(up.dimensions(), (30, 24));
        assert_eq!(vstack(&[a.clone(), b.clone()], 1).dimensions(), (12, 17));
    }
}
