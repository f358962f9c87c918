//! [`InputLimits`]: how large an input may be before pacer refuses it, and the one image
//! reader that enforces them.
//!
//! Every file pacer reads on a user's behalf is bounded *before* anything sized from its header
//! is allocated: an image's dimensions are checked against [`InputLimits::max_side`] from the
//! header and decoding runs under the `image` crate's allocation limit, a `.npy` file's header
//! is checked against the file's own size, a context's `patch_size` against
//! [`MAX_PATCH_SIZE`]. So peak memory is a function of what the user meant (documented per
//! command in the README), not of what a header claims.

use std::path::Path;

use image::{DynamicImage, ImageDecoder, ImageReader, RgbImage};

use crate::error::{CoreError, Result};

/// Default largest side, in pixels, of an image or a costmap pacer reads (BEVs, masks, patch
/// sources, imported frames, `.npy` and PGM costmaps). 8192 px is 410 m at 5 cm per cell,
/// far beyond any BEV, and bounds one decoded RGBA image at 256 MiB.
pub const DEFAULT_MAX_SIDE: u32 = 8192;

/// Largest context patch side. The paper's patches are 32 px; 256 px is a whole BEV's height
/// twice over, so anything larger is a typo, and a 100000 px patch would allocate 30 GB.
pub const MAX_PATCH_SIZE: u32 = 256;

/// Size limits of the inputs of one command. `Default` is what the CLI uses unless
/// `--max-image-side` says otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputLimits {
    /// Largest width or height of an image or costmap, in pixels / cells.
    pub max_side: u32,
}

impl Default for InputLimits {
    fn default() -> Self {
        InputLimits {
            max_side: DEFAULT_MAX_SIDE,
        }
    }
}

impl InputLimits {
    /// Limits with `max_side`; 0 is refused (nothing could be read).
    pub fn with_max_side(max_side: u32) -> Result<Self> {
        if max_side == 0 {
            return Err(CoreError::Invalid(
                "the largest image side must be at least 1 px".into(),
            ));
        }
        Ok(InputLimits { max_side })
    }

    /// Largest number of cells (pixels) of one image or costmap.
    pub fn max_cells(&self) -> u64 {
        u64::from(self.max_side) * u64::from(self.max_side)
    }

    /// What is wrong with a `width x height` input called `what`, if it is empty or over the
    /// limit.
    pub fn dims_problem(&self, what: &str, width: u64, height: u64) -> Option<String> {
        let side = u64::from(self.max_side);
        if width == 0 || height == 0 {
            Some(format!(
                "the {what} is empty ({width} x {height}, width x height)"
            ))
        } else if width > side || height > side {
            Some(format!(
                "the {what} is {width} x {height} (width x height), above the limit of {side} px \
                 per side (raise it with --max-image-side)"
            ))
        } else {
            None
        }
    }

    /// Reads an image whose dimensions are checked from its header before decoding, and decodes
    /// it under an allocation limit; `what` names it in errors ("BEV", "mask"...).
    pub fn read_image(&self, path: &Path, what: &str) -> Result<DynamicImage> {
        let image_err = |source| CoreError::Image {
            path: path.to_path_buf(),
            source,
        };
        let file = open_regular_file(path)?;
        let mut reader = ImageReader::new(std::io::BufReader::new(file));
        if let Ok(format) = image::ImageFormat::from_path(path) {
            reader.set_format(format);
        }
        let reader = reader
            .with_guessed_format()
            .map_err(|e| CoreError::io(path, e))?;
        self.decode(reader, what).map_err(|e| match e {
            Decode::Image(source) => image_err(source),
            Decode::Dims(problem) => CoreError::format(path, problem),
        })
    }

    /// [`Self::read_image`] for an image held in memory (an upload): the header's dimensions
    /// are checked before decoding, under the same allocation limit. The error is the problem,
    /// for the caller to name the upload.
    pub fn decode_bytes(
        &self,
        bytes: &[u8],
        what: &str,
    ) -> std::result::Result<DynamicImage, String> {
        let reader = ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| format!("cannot read the {what}: {e}"))?;
        if reader.format().is_none() {
            return Err(format!("the {what} is not an image (PNG or JPEG expected)"));
        }
        self.decode(reader, what).map_err(|e| match e {
            Decode::Image(source) => format!(
                "the {what} cannot be decoded: {}",
                crate::error::image_error_words(&source)
            ),
            Decode::Dims(problem) => problem,
        })
    }

    fn decode<R: std::io::BufRead + std::io::Seek>(
        &self,
        reader: ImageReader<R>,
        what: &str,
    ) -> std::result::Result<DynamicImage, Decode> {
        let mut decoder = reader.into_decoder().map_err(Decode::Image)?;
        let (w, h) = decoder.dimensions();
        if let Some(problem) = self.dims_problem(what, u64::from(w), u64::from(h)) {
            return Err(Decode::Dims(problem));
        }
        let mut limits = image::Limits::default();
        limits.max_image_width = Some(self.max_side);
        limits.max_image_height = Some(self.max_side);
        // The largest layout `image` decodes to is 16-bit RGBA (8 bytes per pixel).
        limits.max_alloc = Some(8 * self.max_cells() + (1 << 20));
        decoder.set_limits(limits).map_err(Decode::Image)?;
        DynamicImage::from_decoder(decoder).map_err(Decode::Image)
    }

    /// [`Self::read_image`] for an image the networks read as colour: grayscale images are
    /// refused (the networks were trained on RGB photographs, and a gray image replicated to
    /// three channels gives a confident but meaningless costmap); alpha is dropped.
    pub fn read_rgb(&self, path: &Path, what: &str) -> Result<RgbImage> {
        let img = self.read_image(path, what)?;
        if !img.color().has_color() {
            return Err(CoreError::format(
                path,
                format!(
                    "the {what} is a grayscale image ({:?}); pacer reads colour: give an RGB or \
                     RGBA image",
                    img.color()
                ),
            ));
        }
        Ok(img.to_rgb8())
    }
}

/// Why [`InputLimits::decode`] refused an image.
enum Decode {
    Image(image::ImageError),
    Dims(String),
}

/// Opens `path` for reading if it is a regular file (links followed), else fails naming it.
/// The open itself does not block (`O_NONBLOCK`, which regular files ignore) and the check is
/// made on the opened handle, so a file swapped for a FIFO between a check and the open cannot
/// freeze the reader either.
pub fn open_regular_file(path: &Path) -> Result<std::fs::File> {
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NONBLOCK | libc::O_NOCTTY);
    }
    let file = options.open(path).map_err(|e| CoreError::io(path, e))?;
    let meta = file.metadata().map_err(|e| CoreError::io(path, e))?;
    if meta.is_file() {
        return Ok(file);
    }
    Err(not_regular(path, &meta))
}

fn not_regular(path: &Path, meta: &std::fs::Metadata) -> CoreError {
    let kind = if meta.is_dir() {
        "a folder"
    } else {
        "not a regular file (a FIFO, socket or device)"
    };
    CoreError::format(
        path,
        format!("is {kind}; inputs are read from regular files only"),
    )
}

/// Fails unless `path` names a regular file (links followed). Opening a FIFO blocks until a
/// writer comes, and a device can be read for ever, so every file an input names (by a user,
/// or by a message over the network) is checked before it is opened.
pub fn require_regular_file(path: &Path) -> Result<()> {
    let meta = std::fs::metadata(path).map_err(|e| CoreError::io(path, e))?;
    if meta.is_file() {
        return Ok(());
    }
    Err(not_regular(path, &meta))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A FIFO with no writer would block `open` for ever: refused at once, by name.
    #[cfg(unix)]
    #[test]
    fn a_fifo_is_refused_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("patch.png");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        assert!(made.is_ok_and(|s| s.success()), "mkfifo failed");
        let (tx, rx) = std::sync::mpsc::channel();
        let path = fifo.clone();
        std::thread::spawn(move || {
            let _ = tx.send(InputLimits::default().read_image(&path, "patch image"));
        });
        let got = rx
            .recv_timeout(std::time::Duration::from_secs(5))
            .expect("reading a FIFO blocked");
        let err = got.unwrap_err().to_string();
        assert!(
            err.contains("patch.png") && err.contains("regular file"),
            "{err}"
        );
        let err = InputLimits::default()
            .read_image(dir.path(), "BEV")
            .unwrap_err()
            .to_string();
        assert!(err.contains("a folder"), "{err}");
    }

    /// A valid PNG whose IHDR claims `w x h`, with almost no data: what a decompression bomb
    /// or a forged header looks like to the reader.
    fn png_claiming(w: u32, h: u32) -> Vec<u8> {
        let small = image::RgbImage::new(1, 1);
        let mut buf = Vec::new();
        small
            .write_to(&mut std::io::Cursor::new(&mut buf), image::ImageFormat::Png)
            .unwrap();
        // IHDR data starts at byte 16: width, height big-endian; then fix the chunk's CRC.
        buf[16..20].copy_from_slice(&w.to_be_bytes());
        buf[20..24].copy_from_slice(&h.to_be_bytes());
        let crc = crc32fast::hash(&buf[12..29]);
        buf[29..33].copy_from_slice(&crc.to_be_bytes());
        buf
    }

    #[test]
    fn huge_claimed_dimensions_are_refused_before_decoding() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bomb.png");
        std::fs::write(&p, png_claiming(100_000, 100_000)).unwrap();
        let e = InputLimits::default()
            .read_image(&p, "BEV")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bomb.png") && e.contains("100000 x 100000") && e.contains("8192"),
            "{e}"
        );
    }

    #[test]
    fn uploads_are_bounded_like_files() {
        let limits = InputLimits::default();
        let e = limits
            .decode_bytes(&png_claiming(100_000, 100_000), "upload")
            .unwrap_err();
        assert!(e.contains("100000 x 100000") && e.contains("8192"), "{e}");
        let e = limits
            .decode_bytes(b"not an image at all", "upload")
            .unwrap_err();
        assert!(e.contains("not an image"), "{e}");
        let mut truncated = png_claiming(64, 64);
        truncated.truncate(40);
        assert!(limits.decode_bytes(&truncated, "upload").is_err());
        let mut ok = Vec::new();
        image::RgbImage::from_pixel(3, 2, image::Rgb([9, 8, 7]))
            .write_to(&mut std::io::Cursor::new(&mut ok), image::ImageFormat::Png)
            .unwrap();
        let img = limits.decode_bytes(&ok, "upload").unwrap().to_rgb8();
        assert_eq!(
            (img.dimensions(), img.get_pixel(2, 1).0),
            ((3, 2), [9, 8, 7])
        );
    }

    #[test]
    fn limit_is_overridable_and_applies_per_side() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("wide.png");
        image::RgbImage::new(40, 10).save(&p).unwrap();
        let tight = InputLimits::with_max_side(32).unwrap();
        assert!(tight.read_image(&p, "BEV").is_err());
        let loose = InputLimits::with_max_side(40).unwrap();
        assert_eq!(loose.read_image(&p, "BEV").unwrap().width(), 40);
        assert!(InputLimits::with_max_side(0).is_err());
    }

    #[test]
    fn grayscale_is_refused_for_colour_inputs() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("gray.png");
        image::GrayImage::new(8, 8).save(&p).unwrap();
        let e = InputLimits::default()
            .read_rgb(&p, "BEV")
            .unwrap_err()
            .to_string();
        assert!(e.contains("gray.png") && e.contains("grayscale"), "{e}");
        let q = dir.path().join("rgba.png");
        image::RgbaImage::new(8, 8).save(&q).unwrap();
        assert_eq!(
            InputLimits::default().read_rgb(&q, "BEV").unwrap().width(),
            8
        );
    }
}
