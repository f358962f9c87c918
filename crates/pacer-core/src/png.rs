//! PNG files: the one encoder and the one atomic PNG writer every crate uses (costmap heatmaps,
//! worlds and labels, patch banks, example sets, previews, figures). Reading goes through
//! [`crate::InputLimits`], which checks the size before decoding.

use std::path::Path;

use image::{EncodableLayout, ImageBuffer, PixelWithColorType};

use crate::atomic::atomic_write;
use crate::error::{CoreError, Result};

/// The PNG encoding of an image (RGB, grey, any 8- or 16-bit layout `image` encodes), with the
/// `image` crate's default compression, so the bytes are the same whoever writes them.
pub fn png_bytes<P, C>(img: &ImageBuffer<P, C>) -> Result<Vec<u8>>
where
    P: PixelWithColorType,
    [P::Subpixel]: EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    let mut buf = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut buf), image::ImageFormat::Png)
        .map_err(|e| CoreError::Invalid(format!("encoding a PNG: {e}")))?;
    Ok(buf)
}

/// Writes an image as a PNG file, atomically (temp file + rename). The name must end in
/// `.png`: PNG bytes under a `.jpg` name are a file that viewers and scripts misread.
pub fn write_png<P, C>(img: &ImageBuffer<P, C>, path: &Path) -> Result<()>
where
    P: PixelWithColorType,
    [P::Subpixel]: EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    check_png_name(path)?;
    let bytes = png_bytes(img).map_err(|e| CoreError::format(path, e.to_string()))?;
    atomic_write(path, &bytes)
}

/// Fails unless `path` ends in `.png` (any case): the rule of [`write_png`], for callers that
/// check an output name before their work.
pub fn check_png_name(path: &Path) -> Result<()> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        Ok(())
    } else {
        Err(CoreError::format(
            path,
            "pacer writes images as PNG: give a file name ending in .png",
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{GrayImage, Luma, Rgb, RgbImage};

    #[test]
    fn rgb_and_grey_round_trip_through_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let rgb = RgbImage::from_fn(5, 3, |x, y| Rgb([x as u8 * 40, y as u8 * 70, 9]));
        let grey = GrayImage::from_fn(4, 2, |x, y| Luma([(x + 4 * y) as u8 * 30]));
        write_png(&rgb, &dir.path().join("a.png")).unwrap();
        write_png(&grey, &dir.path().join("b.PNG")).unwrap();
        let back = image::open(dir.path().join("a.png")).unwrap().to_rgb8();
        assert_eq!(back, rgb);
        let back = image::open(dir.path().join("b.PNG")).unwrap().to_luma8();
        assert_eq!(back, grey);
    }

    #[test]
    fn other_names_are_refused_and_nothing_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.jpg");
        let err = write_png(&RgbImage::new(2, 2), &path).unwrap_err();
        assert!(err.to_string().contains(".png"), "{err}");
        assert!(!path.exists());
    }
}
