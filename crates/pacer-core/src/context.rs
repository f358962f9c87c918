//! [`PreferenceContext`]: n ordered pairs of terrain patches, the user's preferences.
//!
//! The paper (section IV-A) packs n pairs into one `(n*3) x 2h x w` tensor, each pair's patches
//! stacked vertically with the *preferred* patch on top, values in `[0, 1]`;
//! [`PreferenceContext::pack`] produces exactly that layout (channel-major, row-major).

use image::RgbImage;

use crate::error::{CoreError, Result};

/// Default patch side in pixels (the paper's 32 x 32 patches).
pub const DEFAULT_PATCH_SIZE: u32 = 32;

/// One RGB terrain patch.
#[derive(Debug, Clone, PartialEq)]
pub struct Patch {
    /// Pixels.
    pub image: RgbImage,
    /// Where it came from (a file, a crop of a file, a terrain bank), for messages.
    pub source: String,
}

impl Patch {
    /// Wraps an image.
    pub fn new(image: RgbImage, source: impl Into<String>) -> Self {
        Patch {
            image,
            source: source.into(),
        }
    }

    /// `(width, height)`.
    pub fn dimensions(&self) -> (u32, u32) {
        self.image.dimensions()
    }
}

/// "The terrain of `preferred` is preferred to the terrain of `other`."
#[derive(Debug, Clone, PartialEq)]
pub struct PreferencePair {
    /// The more preferred (cheaper) terrain.
    pub preferred: Patch,
    /// The less preferred (costlier) terrain.
    pub other: Patch,
}

/// An ordered list of n >= 1 preference pairs, all patches of one size.
#[derive(Debug, Clone, PartialEq)]
pub struct PreferenceContext {
    pairs: Vec<PreferencePair>,
    patch_w: u32,
    patch_h: u32,
}

impl PreferenceContext {
    /// Builds a context; fails on n = 0 or patches of different sizes.
    pub fn new(pairs: Vec<PreferencePair>) -> Result<Self> {
        let first = pairs.first().ok_or_else(|| CoreError::Context {
            path: "<memory>".into(),
            problem: "a context needs at least one pair (n = 0)".into(),
        })?;
        let (patch_w, patch_h) = first.preferred.dimensions();
        for (i, p) in pairs.iter().enumerate() {
            for patch in [&p.preferred, &p.other] {
                if patch.dimensions() != (patch_w, patch_h) {
                    return Err(CoreError::Context {
                        path: "<memory>".into(),
                        problem: format!(
                            "pair {i}: patch {} is {}x{}, expected {patch_w}x{patch_h} like the first",
                            patch.source,
                            patch.dimensions().0,
                            patch.dimensions().1
                        ),
                    });
                }
            }
        }
        Ok(PreferenceContext {
            pairs,
            patch_w,
            patch_h,
        })
    }

    /// The pairs, in order.
    pub fn pairs(&self) -> &[PreferencePair] {
        &self.pairs
    }

    /// Number of pairs n.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Always false: a context has at least one pair.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Patch `(width, height)`.
    pub fn patch_size(&self) -> (u32, u32) {
        (self.patch_w, self.patch_h)
    }

    /// Shape of [`Self::pack`]: `(channels = n*3, height = 2h, width = w)`.
    pub fn packed_shape(&self) -> (usize, usize, usize) {
        (
            self.pairs.len() * 3,
            2 * self.patch_h as usize,
            self.patch_w as usize,
        )
    }

    /// The paper's tensor layout `(n*3) x 2h x w`, values in `[0, 1]`: pair k occupies channels
    /// `3k..3k+3` (R, G, B); rows `0..h` hold the preferred patch, rows `h..2h` the other.
    pub fn pack(&self) -> Vec<f32> {
        let (c, h2, w) = self.packed_shape();
        let h = h2 / 2;
        let mut out = vec![0.0f32; c * h2 * w];
        for (k, pair) in self.pairs.iter().enumerate() {
            for (half, patch) in [&pair.preferred, &pair.other].into_iter().enumerate() {
                for (x, y, px) in patch.image.enumerate_pixels() {
                    for ch in 0..3 {
                        let row = half * h + y as usize;
                        out[((3 * k + ch) * h2 + row) * w + x as usize] = px[ch] as f32 / 255.0;
                    }
                }
            }
        }
        out
    }
}
