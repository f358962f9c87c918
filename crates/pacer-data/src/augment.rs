//! Appearance augmentation of training examples: colour, brightness, contrast and saturation
//! jitter of the BEV and its context patches, and random quarter turns and flips of the
//! patches.
//!
//! Why: the network must recognise a terrain it was trained on in a photo taken under other
//! light or by another camera (issue "alignment v2": PACER fell behind both baselines on new
//! photos of known classes). A deployment's BEV and its context patches usually come from the
//! same camera and light, so one *shared* jitter is drawn per example and applied to the BEV and
//! every patch, and each patch gets a smaller jitter of its own on top (the patches of a real
//! context are cut from other frames). Patches are textures with no up or down, so the eight
//! symmetries of the square leave their meaning unchanged. Labels, validity and targets are
//! untouched: only appearance changes.
//!
//! Determinism: the jitter of example `i` is drawn from its own stream
//! (`derive_rng(seed, DOMAIN_AUGMENT, i)`), so switching augmentation on or off changes no other
//! random choice of the example.

use image::{imageops, RgbImage};
use pacer_core::{Patch, PreferenceContext, PreferencePair};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::Result;

/// Jitter ranges. Every gain is drawn uniformly from `[1 - x, 1 + x]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Augment {
    /// Overall brightness gain range, shared by the BEV and the patches.
    pub brightness: f32,
    /// Contrast gain (around the image's mean grey) range, shared.
    pub contrast: f32,
    /// Saturation gain (mix with the pixel's grey) range, shared.
    pub saturation: f32,
    /// Per-channel gain range, shared (a white-balance shift).
    pub channel: f32,
    /// Extra brightness gain range drawn for each patch on its own.
    pub patch_brightness: f32,
    /// Random quarter turn and flip of each patch.
    pub patch_symmetry: bool,
}

impl Default for Augment {
    fn default() -> Self {
        Augment {
            brightness: 0.2,
            contrast: 0.2,
            saturation: 0.3,
            channel: 0.06,
            patch_brightness: 0.06,
            patch_symmetry: true,
        }
    }
}

/// One drawn photometric change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jitter {
    /// Gain per channel (brightness times white balance).
    pub gain: [f32; 3],
    /// Contrast gain around the mean grey.
    pub contrast: f32,
    /// Saturation gain.
    pub saturation: f32,
}

impl Jitter {
    /// No change.
    pub const IDENTITY: Jitter = Jitter {
        gain: [1.0; 3],
        contrast: 1.0,
        saturation: 1.0,
    };

    /// Applies the jitter to `img` in place: contrast around the image's mean grey, then
    /// saturation around each pixel's grey, then the channel gains; rounded and clamped to u8.
    pub fn apply(&self, img: &mut RgbImage) {
        let n = (img.width() * img.height()).max(1) as f32;
        let mean: f32 = img.pixels().map(|p| grey(p.0)).sum::<f32>() / n;
        for p in img.pixels_mut() {
            let g_c = mean + (grey(p.0) - mean) * self.contrast;
            for (c, v) in p.0.iter_mut().enumerate() {
                let contrasted = mean + (f32::from(*v) - mean) * self.contrast;
                let saturated = g_c + (contrasted - g_c) * self.saturation;
                *v = (saturated * self.gain[c]).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
}

/// Rec. 601 luma, the grey the saturation mixes towards.
fn grey(p: [u8; 3]) -> f32 {
    0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2])
}

fn gain<R: Rng + ?Sized>(rng: &mut R, range: f32) -> f32 {
    if range <= 0.0 {
        1.0
    } else {
        rng.random_range(1.0 - range..=1.0 + range)
    }
}

impl Augment {
    /// Draws the shared jitter of one example.
    pub fn draw<R: Rng + ?Sized>(&self, rng: &mut R) -> Jitter {
        let b = gain(rng, self.brightness);
        let contrast = gain(rng, self.contrast);
        let saturation = gain(rng, self.saturation);
        let mut g = [b; 3];
        for c in &mut g {
            *c *= gain(rng, self.channel);
        }
        Jitter {
            gain: g,
            contrast,
            saturation,
        }
    }

    /// Augments one example's BEV and context in place (see the module docs).
    pub fn apply<R: Rng + ?Sized>(
        &self,
        bev: &mut RgbImage,
        context: &mut PreferenceContext,
        rng: &mut R,
    ) -> Result<()> {
        let shared = self.draw(rng);
        shared.apply(bev);
        let patch = |p: &Patch, rng: &mut R| -> Patch {
            let mut img = if self.patch_symmetry {
                symmetry(&p.image, rng.random_range(0..8))
            } else {
                p.image.clone()
            };
            let extra = gain(rng, self.patch_brightness);
            let mut j = shared;
            for g in &mut j.gain {
                *g *= extra;
            }
            j.apply(&mut img);
            Patch {
                image: img,
                ..p.clone()
            }
        };
        let pairs: Vec<PreferencePair> = context
            .pairs()
            .iter()
            .map(|pair| PreferencePair {
                preferred: patch(&pair.preferred, rng),
                other: patch(&pair.other, rng),
            })
            .collect();
        *context = PreferenceContext::new(pairs)?;
        Ok(())
    }
}

/// Symmetry `k` (0..8) of the square: `k % 4` quarter turns, then a horizontal flip if `k >= 4`.
/// A non-square image is only flipped, so its size never changes.
pub fn symmetry(img: &RgbImage, k: u8) -> RgbImage {
    let turned = if img.width() == img.height() {
        match k % 4 {
            1 => imageops::rotate90(img),
            2 => imageops::rotate180(img),
            3 => imageops::rotate270(img),
            _ => img.clone(),
        }
    } else {
        img.clone()
    };
    if k >= 4 {
        imageops::flip_horizontal(&turned)
    } else {
        turned
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn identity_jitter_changes_nothing() {
        let mut img = RgbImage::from_fn(5, 3, |x, y| Rgb([x as u8 * 40, y as u8 * 60, 7]));
        let before = img.clone();
        Jitter::IDENTITY.apply(&mut img);
        assert_eq!(img, before);
    }

    #[test]
    fn jitter_matches_a_hand_computed_pixel() {
        // Two pixels: grey means 0.299*100+0.587*50+0.114*0 = 59.25 and 0.0; image mean 29.625.
        let mut img = RgbImage::from_vec(2, 1, vec![100, 50, 0, 0, 0, 0]).unwrap();
        let j = Jitter {
            gain: [1.1, 1.0, 0.9],
            contrast: 0.5,
            saturation: 2.0,
        };
        j.apply(&mut img);
        let mean = 29.625f32;
        let g_c = mean + (59.25 - mean) * 0.5;
        let expect = |v: f32, gain: f32| {
            let c = mean + (v - mean) * 0.5;
            ((g_c + (c - g_c) * 2.0) * gain).round().clamp(0.0, 255.0) as u8
        };
        assert_eq!(
            img.get_pixel(0, 0).0,
            [expect(100.0, 1.1), expect(50.0, 1.0), expect(0.0, 0.9)]
        );
        // The black pixel: contrast pulls it to the mean, grey equals it, so saturation keeps it.
        let black = (mean * 0.5).round() as u8;
        let g = |gain: f32| ((mean * 0.5) * gain).round() as u8;
        assert_eq!(black, 15);
        assert_eq!(img.get_pixel(1, 0).0, [g(1.1), g(1.0), g(0.9)]);
    }

    #[test]
    fn the_eight_symmetries_are_distinct_and_keep_the_pixels() {
        let img = RgbImage::from_fn(3, 3, |x, y| Rgb([(y * 3 + x) as u8, 0, 0]));
        let all: Vec<RgbImage> = (0..8).map(|k| symmetry(&img, k)).collect();
        for (i, a) in all.iter().enumerate() {
            let mut v: Vec<u8> = a.pixels().map(|p| p.0[0]).collect();
            v.sort_unstable();
            assert_eq!(v, (0..9).collect::<Vec<u8>>(), "symmetry {i} lost pixels");
            for b in &all[i + 1..] {
                assert_ne!(a, b, "two symmetries coincide");
            }
        }
        // A quarter turn moves the top-left corner to the top-right.
        assert_eq!(all[1].get_pixel(2, 0).0[0], 0);
    }

    #[test]
    fn augmenting_is_seeded_and_keeps_sizes() {
        let patch = |v: u8| Patch::new(RgbImage::from_pixel(4, 4, Rgb([v, v / 2, 30])), "t");
        let ctx = PreferenceContext::new(vec![PreferencePair {
            preferred: patch(200),
            other: patch(60),
        }])
        .unwrap();
        let bev = RgbImage::from_fn(8, 4, |x, _| Rgb([x as u8 * 20, 90, 40]));
        let run = |seed: u64| {
            let (mut b, mut c) = (bev.clone(), ctx.clone());
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            Augment::default().apply(&mut b, &mut c, &mut rng).unwrap();
            (b, c)
        };
        let (b1, c1) = run(3);
        let (b2, c2) = run(3);
        let (b3, _) = run(4);
        assert_eq!((&b1, &c1), (&b2, &c2));
        assert_ne!(b1, b3);
        assert_eq!(b1.dimensions(), bev.dimensions());
        assert_eq!(c1.patch_size(), (4, 4));
        assert_ne!(b1, bev);
    }
}
