//! [`ModelInput`]: one batch of BEV images, validity masks and preference contexts as tensors.
//!
//! Contexts are held pair by pair, `[B, P, 2, 3, h, w]` (side 0 = preferred, side 1 = less
//! preferred), with a `[B, P]` pair mask so one batch can mix contexts of different lengths:
//! a sample with `n < P` pairs fills its last `P - n` slots with anything and marks them 0.
//! [`ModelInput::packed_context`] turns this into the paper's `(n*3) x 2h x w` layout for the
//! `unet`; [`pairs_from_packed`] goes the other way for data already in that layout
//! ([`pacer_core::PreferenceContext::pack`]).

use burn::prelude::*;
use image::RgbImage;
use pacer_core::PreferenceContext;

use crate::error::{ModelError, Result};

/// BEV height of the paper's input (pixels).
pub const BEV_HEIGHT: usize = 128;
/// BEV width of the paper's input (pixels).
pub const BEV_WIDTH: usize = 256;
/// Side of the paper's square context patches (pixels).
pub const PATCH_SIZE: usize = 32;

/// Plain buffers of one batch, row-major, for [`ModelInput::from_raw`].
#[derive(Debug, Clone, PartialEq)]
pub struct RawInput {
    /// Batch size `B`.
    pub batch: usize,
    /// Pair slots per sample `P` (>= 1).
    pub n_pairs: usize,
    /// `[H, W]` of the BEV image.
    pub bev_size: [usize; 2],
    /// `[h, w]` of each context patch.
    pub patch_size: [usize; 2],
    /// `[B, 3, H, W]` RGB in `[0, 1]`.
    pub bev: Vec<f32>,
    /// `[B, 1, H, W]`, 1 valid / 0 invalid.
    pub mask: Vec<f32>,
    /// `[B, P, 2, 3, h, w]`: pair `p` of sample `b`, side 0 preferred, side 1 less preferred.
    pub context: Vec<f32>,
    /// `[B, P]`, 1 for a real pair, 0 for a padding slot; `None` means all ones.
    pub pair_mask: Option<Vec<f32>>,
}

/// One batch, as tensors on one device.
///
/// Build it with [`ModelInput::new`] (paper sizes) or [`ModelInput::from_raw`] (any sizes); both
/// check every length and value, so a model's `forward` only has to check sizes against its
/// own configuration.
#[derive(Debug, Clone)]
pub struct ModelInput {
    /// `[B, 3, H, W]`, RGB in `[0, 1]`.
    pub bev: Tensor<4>,
    /// `[B, 1, H, W]`, 1 valid / 0 invalid.
    pub mask: Tensor<4>,
    /// `[B, P, 2, 3, h, w]`, side 0 preferred, side 1 less preferred.
    pub context: Tensor<6>,
    /// `[B, P]`, 1 real pair / 0 padding; every sample has at least one real pair.
    pub pair_mask: Tensor<2>,
}

fn check_len(name: &str, got: usize, shape: &[usize]) -> Result<()> {
    let want: usize = shape.iter().product();
    if got != want {
        return Err(ModelError::Input(format!(
            "{name}: {got} values, expected {want} for shape {shape:?}"
        )));
    }
    Ok(())
}

fn check_finite(name: &str, v: &[f32]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(ModelError::Input(format!(
            "{name}: value {} at index {i} is not finite",
            v[i]
        ))),
        None => Ok(()),
    }
}

fn check_binary(name: &str, v: &[f32]) -> Result<()> {
    match v.iter().position(|&x| x != 0.0 && x != 1.0) {
        Some(i) => Err(ModelError::Input(format!(
            "{name}: value {} at index {i} is neither 0 nor 1",
            v[i]
        ))),
        None => Ok(()),
    }
}

impl ModelInput {
    /// A batch of paper-sized inputs: BEV `128 x 256`, patches `32 x 32`.
    ///
    /// `bev` is `[batch, 3, 128, 256]`, `mask` `[batch, 1, 128, 256]`, `context`
    /// `[batch, n_pairs, 2, 3, 32, 32]` (see [`RawInput`]), `pair_mask` `[batch, n_pairs]` or
    /// `None` for all pairs real.
    pub fn new(
        batch: usize,
        n_pairs: usize,
        bev: Vec<f32>,
        mask: Vec<f32>,
        context: Vec<f32>,
        pair_mask: Option<Vec<f32>>,
        device: &Device,
    ) -> Result<Self> {
        Self::from_raw(
            RawInput {
                batch,
                n_pairs,
                bev_size: [BEV_HEIGHT, BEV_WIDTH],
                patch_size: [PATCH_SIZE, PATCH_SIZE],
                bev,
                mask,
                context,
                pair_mask,
            },
            device,
        )
    }

    /// Checks the buffers of `raw` and moves them to `device`.
    ///
    /// Fails on a zero size, a length that does not match its shape, a non-finite value, a mask
    /// or pair-mask value other than 0 / 1, or a sample without any real pair.
    pub fn from_raw(raw: RawInput, device: &Device) -> Result<Self> {
        let RawInput {
            batch: b,
            n_pairs: p,
            bev_size: [h, w],
            patch_size: [ph, pw],
            bev,
            mask,
            context,
            pair_mask,
        } = raw;
        if [b, p, h, w, ph, pw].contains(&0) {
            return Err(ModelError::Input(format!(
                "zero size: batch {b}, pairs {p}, bev {w} x {h}, patch {pw} x {ph} (width x height)"
            )));
        }
        check_len("bev", bev.len(), &[b, 3, h, w])?;
        check_len("mask", mask.len(), &[b, 1, h, w])?;
        check_len("context", context.len(), &[b, p, 2, 3, ph, pw])?;
        let pair_mask = pair_mask.unwrap_or_else(|| vec![1.0; b * p]);
        check_len("pair_mask", pair_mask.len(), &[b, p])?;
        check_finite("bev", &bev)?;
        check_finite("context", &context)?;
        check_binary("mask", &mask)?;
        check_binary("pair_mask", &pair_mask)?;
        if let Some(s) = pair_mask
            .chunks(p)
            .position(|row| row.iter().all(|&m| m == 0.0))
        {
            return Err(ModelError::Input(format!(
                "pair_mask: sample {s} has no real pair (a context needs n >= 1)"
            )));
        }
        Ok(ModelInput {
            bev: Tensor::from_data(TensorData::new(bev, [b, 3, h, w]), device),
            mask: Tensor::from_data(TensorData::new(mask, [b, 1, h, w]), device),
            context: Tensor::from_data(TensorData::new(context, [b, p, 2, 3, ph, pw]), device),
            pair_mask: Tensor::from_data(TensorData::new(pair_mask, [b, p]), device),
        })
    }

    /// Batch size `B`.
    pub fn batch_size(&self) -> usize {
        self.bev.dims()[0]
    }

    /// Pair slots per sample `P` (real pairs plus padding).
    pub fn n_pairs(&self) -> usize {
        self.context.dims()[1]
    }

    /// `[H, W]` of the BEV image.
    pub fn bev_size(&self) -> [usize; 2] {
        let [_, _, h, w] = self.bev.dims();
        [h, w]
    }

    /// `[h, w]` of a context patch.
    pub fn patch_size(&self) -> [usize; 2] {
        let [_, _, _, _, h, w] = self.context.dims();
        [h, w]
    }

    /// The same batch on another device (e.g. the autodiff one).
    pub fn to_device(&self, device: &Device) -> Self {
        ModelInput {
            bev: self.bev.clone().to_device(device),
            mask: self.mask.clone().to_device(device),
            context: self.context.clone().to_device(device),
            pair_mask: self.pair_mask.clone().to_device(device),
        }
    }

    /// The paper's packed context for `n` pairs: `[B, 3n, 2h, w]`, pair `k` in channels
    /// `3k..3k+3`, preferred patch in rows `0..h`.
    ///
    /// Padding pairs (pair mask 0) are zeroed so their content cannot leak in; if `n` is larger
    /// than the batch's `P`, the missing pairs are zeros too. Fails if `n < P`.
    ///
    /// # Shapes
    /// - output: `[B, 3n, 2h, w]`
    pub fn packed_context(&self, n: usize) -> Result<Tensor<4>> {
        let p = self.n_pairs();
        if n < p {
            return Err(ModelError::Input(format!(
                "context has {p} pair slots, the unet takes n = {n}"
            )));
        }
        Ok(self.pack_pairs(n))
    }

    /// [`Self::packed_context`] for `max(n, P)` pairs (a too-small `n` then shows up as a
    /// channel mismatch in the network).
    pub(crate) fn pack_pairs(&self, n: usize) -> Tensor<4> {
        let [b, p, _, _, ph, pw] = self.context.dims();
        let n = n.max(p);
        let m = self.pair_mask.clone().reshape([b, p, 1, 1, 1, 1]);
        let mut ctx = self.context.clone() * m; // [B, P, 2, 3, h, w]
        if n > p {
            let pad = Tensor::zeros([b, n - p, 2, 3, ph, pw], &ctx.device());
            ctx = Tensor::cat(vec![ctx, pad], 1); // [B, n, 2, 3, h, w]
        }
        // [B, n, 3, 2, h, w]: channel-major with the two sides stacked vertically.
        ctx.swap_dims(2, 3).reshape([b, 3 * n, 2 * ph, pw])
    }
}

/// Converts one context from the paper's packed layout `(n*3) x 2h x w` (as
/// [`PreferenceContext::pack`] gives it) to the pair layout `[n, 2, 3, h, w]` of [`RawInput`].
pub fn pairs_from_packed(
    packed: &[f32],
    n: usize,
    patch_h: usize,
    patch_w: usize,
) -> Result<Vec<f32>> {
    check_len(
        "packed context",
        packed.len(),
        &[3 * n, 2 * patch_h, patch_w],
    )?;
    let plane = patch_h * patch_w;
    let mut out = vec![0.0f32; packed.len()];
    for k in 0..n {
        for ch in 0..3 {
            for side in 0..2 {
                // Packed: channel 3k+ch, rows side*h .. side*h+h; pairs: [k][side][ch].
                let src = ((3 * k + ch) * 2 + side) * plane;
                let dst = ((k * 2 + side) * 3 + ch) * plane;
                out[dst..dst + plane].copy_from_slice(&packed[src..src + plane]);
            }
        }
    }
    Ok(out)
}

/// One sample for [`RawInput::from_samples`]: a BEV image, its validity mask and a context of
/// which the first `keep` pairs are used (the rest become padding).
#[derive(Debug, Clone, Copy)]
pub struct Sample<'a> {
    /// RGB BEV image.
    pub bev: &'a image::RgbImage,
    /// Row-major validity mask, one entry per pixel.
    pub valid: &'a [bool],
    /// The preference context.
    pub context: &'a PreferenceContext,
    /// Pairs to use, `1..=context.len()` (clamped).
    pub keep: usize,
}

impl RawInput {
    /// Packs samples into buffers (normalising pixels to `[0, 1]`): the one place images and
    /// contexts become model buffers, for training batches and inference alike. `n_pairs` is
    /// the longest context; shorter ones are padded and marked so in the pair mask.
    pub fn from_samples(samples: &[Sample<'_>]) -> Result<Self> {
        let first = samples
            .first()
            .ok_or_else(|| ModelError::Input("no sample given".into()))?;
        let (w, h) = first.bev.dimensions();
        let (w, h) = (w as usize, h as usize);
        let (pw, ph) = first.context.patch_size();
        let (pw, ph) = (pw as usize, ph as usize);
        let plane = h * w;
        let p = samples
            .iter()
            .map(|s| s.keep.clamp(1, s.context.len()))
            .max()
            .unwrap_or(1);
        let pair_len = 2 * 3 * ph * pw;
        let b = samples.len();
        let mut bev = vec![0.0f32; b * 3 * plane];
        let mut mask = vec![0.0f32; b * plane];
        let mut context = vec![0.0f32; b * p * pair_len];
        let mut pair_mask = vec![0.0f32; b * p];
        for (i, s) in samples.iter().enumerate() {
            if s.bev.dimensions() != first.bev.dimensions()
                || s.context.patch_size() != first.context.patch_size()
                || s.valid.len() != plane
            {
                return Err(ModelError::Input(format!(
                    "sample {i}: BEV, mask or patch size differs from the first sample's"
                )));
            }
            write_planar_rgb(s.bev, &mut bev[i * 3 * plane..(i + 1) * 3 * plane]);
            write_mask(s.valid, &mut mask[i * plane..(i + 1) * plane]);
            let keep = s.keep.clamp(1, s.context.len());
            let pairs = context_pairs(s.context);
            context[i * p * pair_len..(i * p + keep) * pair_len]
                .copy_from_slice(&pairs[..keep * pair_len]);
            pair_mask[i * p..i * p + keep].fill(1.0);
        }
        Ok(RawInput {
            batch: b,
            n_pairs: p,
            bev_size: [h, w],
            patch_size: [ph, pw],
            bev,
            mask,
            context,
            pair_mask: Some(pair_mask),
        })
    }
}

/// The `(height, width)` of a BEV whose row-major validity mask is `valid`, or an error when
/// the mask has another length.
pub(crate) fn bev_dims(bev: &RgbImage, valid: &[bool]) -> Result<(usize, usize)> {
    let (w, h) = bev.dimensions();
    let (w, h) = (w as usize, h as usize);
    if valid.len() != w * h {
        return Err(ModelError::Input(format!(
            "mask has {} entries for a {w} x {h} (width x height) BEV",
            valid.len()
        )));
    }
    Ok((h, w))
}

/// A BEV's pixels normalised to `[0, 1]`, as three planar channels into `out` (`3 h w`).
pub fn write_planar_rgb(bev: &RgbImage, out: &mut [f32]) {
    let plane = out.len() / 3;
    for (q, px) in bev.pixels().enumerate() {
        for c in 0..3 {
            out[c * plane + q] = f32::from(px[c]) / 255.0;
        }
    }
}

/// A validity mask as 0 / 1 floats into `out`.
pub fn write_mask(valid: &[bool], out: &mut [f32]) {
    for (m, &v) in out.iter_mut().zip(valid) {
        *m = f32::from(u8::from(v));
    }
}

/// One context in the pair layout `[n, 2, 3, h, w]` of [`RawInput`], values in `[0, 1]`.
pub fn context_pairs(context: &PreferenceContext) -> Vec<f32> {
    let (c, h2, w) = context.packed_shape();
    // The packed buffer always has the right length, so the conversion cannot fail.
    pairs_from_packed(&context.pack(), c / 3, h2 / 2, w).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn raw(b: usize, p: usize) -> RawInput {
        let (h, w, ph, pw) = (8, 16, 4, 4);
        RawInput {
            batch: b,
            n_pairs: p,
            bev_size: [h, w],
            patch_size: [ph, pw],
            bev: vec![0.5; b * 3 * h * w],
            mask: vec![1.0; b * h * w],
            context: (0..b * p * 2 * 3 * ph * pw).map(|i| i as f32).collect(),
            pair_mask: None,
        }
    }

    #[test]
    fn from_samples_normalises_pads_and_masks() {
        use pacer_core::{Patch, PreferencePair};
        let px = |c: u8| image::RgbImage::from_pixel(2, 2, image::Rgb([c, 0, 255]));
        let pair = |a: u8, b: u8| PreferencePair {
            preferred: Patch::new(px(a), "a"),
            other: Patch::new(px(b), "b"),
        };
        let long = PreferenceContext::new(vec![pair(51, 102), pair(153, 204)]).unwrap();
        let short = PreferenceContext::new(vec![pair(255, 0)]).unwrap();
        let bev = image::RgbImage::from_pixel(4, 2, image::Rgb([255, 51, 0]));
        let valid = [true, false, true, true, true, true, true, false];
        let raw = RawInput::from_samples(&[
            Sample {
                bev: &bev,
                valid: &valid,
                context: &long,
                keep: 2,
            },
            Sample {
                bev: &bev,
                valid: &valid,
                context: &short,
                keep: 5,
            },
        ])
        .unwrap();
        assert_eq!(
            (raw.batch, raw.n_pairs, raw.bev_size, raw.patch_size),
            (2, 2, [2, 4], [2, 2])
        );
        assert_eq!(raw.pair_mask.as_deref(), Some(&[1.0, 1.0, 1.0, 0.0][..]));
        assert_eq!(raw.mask[1], 0.0);
        assert_eq!(raw.mask[8 + 7], 0.0);
        assert!((raw.bev[8] - 0.2).abs() < 1e-6); // sample 0, G plane
        let pair_len = 2 * 3 * 4;
        // Sample 0, pair 1, side 0 (preferred), R: 153 / 255.
        assert!((raw.context[pair_len] - 0.6).abs() < 1e-6);
        // Sample 1, pair 0, side 1 (other), B: 255 / 255; its padding pair stays zero.
        assert_eq!(raw.context[2 * pair_len + 12 + 8], 1.0);
        assert!(raw.context[3 * pair_len..].iter().all(|&v| v == 0.0));
    }

    #[test]
    fn rejects_bad_buffers() {
        let dev = Device::flex();
        let mut r = raw(2, 3);
        r.bev.pop();
        assert!(matches!(
            ModelInput::from_raw(r, &dev),
            Err(ModelError::Input(_))
        ));
        let mut r = raw(2, 3);
        r.mask[5] = 0.5;
        assert!(ModelInput::from_raw(r, &dev).is_err());
        let mut r = raw(2, 3);
        r.bev[0] = f32::NAN;
        assert!(ModelInput::from_raw(r, &dev).is_err());
        let mut r = raw(2, 3);
        r.pair_mask = Some(vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let err = ModelInput::from_raw(r, &dev).unwrap_err().to_string();
        assert!(err.contains("sample 1"), "{err}");
        assert!(ModelInput::from_raw(raw(2, 3), &dev).is_ok());
    }

    #[test]
    fn packing_matches_the_paper_layout_and_round_trips() {
        let dev = Device::flex();
        let (p, ph, pw) = (3, 4, 4);
        let r = raw(1, p);
        let pairs = r.context.clone();
        let input = ModelInput::from_raw(r, &dev).unwrap();
        let packed: Vec<f32> = input
            .packed_context(p)
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        // Pair k, channel ch, side s, pixel (y, x) sits at channel 3k+ch, row s*h+y.
        for k in 0..p {
            for s in 0..2 {
                for ch in 0..3 {
                    for y in 0..ph {
                        for x in 0..pw {
                            let src = ((((k * 2 + s) * 3 + ch) * ph + y) * pw) + x;
                            let dst = ((3 * k + ch) * 2 * ph + s * ph + y) * pw + x;
                            assert_eq!(packed[dst], pairs[src]);
                        }
                    }
                }
            }
        }
        assert_eq!(pairs_from_packed(&packed, p, ph, pw).unwrap(), pairs);
    }

    #[test]
    fn packing_zeroes_padding_pairs_and_pads_up_to_n() {
        let dev = Device::flex();
        let mut r = raw(1, 2);
        r.pair_mask = Some(vec![1.0, 0.0]);
        let input = ModelInput::from_raw(r, &dev).unwrap();
        assert!(input.packed_context(1).is_err());
        let packed = input.packed_context(4).unwrap();
        assert_eq!(packed.dims(), [1, 12, 8, 4]);
        let v: Vec<f32> = packed.into_data().try_to_vec::<f32>().unwrap();
        let per_pair = 3 * 8 * 4;
        assert!(v[per_pair..].iter().all(|&x| x == 0.0));
        assert!(v[1..per_pair].iter().all(|&x| x != 0.0));
    }
}
