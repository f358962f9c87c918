//! Kernels of the deployment path: channels-last (NHWC) convolutions lowered onto the `gemm`
//! crate, with the per-pixel epilogues (bias, channel norm, ReLU) fused into the same pass.
//!
//! Layout: an activation of one sample is `[H, W, C]` row-major, so a pixel's channels are
//! contiguous. That makes a 1x1 convolution a plain GEMM on the activation as it is, a 3x3 one
//! a GEMM on an im2col copy whose rows are nine contiguous runs, and the channel norm of
//! [`crate::blocks::ChannelNorm`] a pass over contiguous rows.
//!
//! Why chunks: the convolutions of these networks have few channels (3..64) over many pixels,
//! so a whole-layer im2col would be several MB and stream through memory twice. Instead the
//! output pixels are cut into chunks of a few hundred; one worker builds the chunk's im2col
//! rows (a few hundred KB, in L2), multiplies them by the weights and applies the epilogue on
//! the output rows while they are still in cache. Layers with few pixels and many channels
//! (the deep levels of the paper-width U-Net) have too few chunks to feed the threads; they
//! run as one GEMM that `gemm` parallelises internally.

use std::cell::RefCell;

use gemm::Parallelism;
use multiversion::multiversion;
use rayon::prelude::*;

use super::winograd::Winograd;
use crate::blocks::NORM_EPS;

thread_local! {
    /// Per-thread im2col scratch, grown on first use and then reused by every call.
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// `dst[m, n] (+)= a[m, k] · b[k, n]`; `a` has row stride `lda`, `b` is dense row-major,
/// `dst` has row stride `ldd`. With `accumulate`, the product is added to `dst`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn matmul(
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    lda: usize,
    b: &[f32],
    dst: &mut [f32],
    ldd: usize,
    accumulate: bool,
    par: Parallelism,
) {
    if m == 0 || n == 0 {
        return;
    }
    assert!(a.len() >= (m - 1) * lda + k, "lhs too short");
    assert!(b.len() >= k * n, "rhs too short");
    assert!(dst.len() >= (m - 1) * ldd + n, "dst too short");
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                dst[r * ldd..r * ldd + n].fill(0.0);
            }
        }
        return;
    }
    // SAFETY: the asserts above bound every element gemm reads or writes: rows r < m of
    // `a` end at (m-1)*lda + k, of `dst` at (m-1)*ldd + n; `b` is k x n dense. `dst` is a
    // unique borrow, so it does not alias `a` or `b`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            ldd as isize,
            accumulate,
            a.as_ptr(),
            1,
            lda as isize,
            b.as_ptr(),
            1,
            n as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}

/// `dst[m, n] (+)= sum_k a[m, k] b[k, n]` over strided operands (row stride `*_rs`, column
/// stride `*_cs`), single-threaded: the training path's products, and any with a transposed
/// operand, which [`matmul`] does not take.
#[allow(clippy::too_many_arguments)]
pub(crate) fn strided_gemm(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    dst_rs: usize,
    a: &[f32],
    a_rs: usize,
    a_cs: usize,
    b: &[f32],
    b_rs: usize,
    b_cs: usize,
    accumulate: bool,
) {
    if m == 0 || n == 0 {
        return;
    }
    let last = |rows: usize, rs: usize, cols: usize, cs: usize| (rows - 1) * rs + (cols - 1) * cs;
    assert!(dst.len() > last(m, dst_rs, n, 1), "dst too short");
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                dst[r * dst_rs..r * dst_rs + n].fill(0.0);
            }
        }
        return;
    }
    assert!(a.len() > last(m, a_rs, k, a_cs), "lhs too short");
    assert!(b.len() > last(k, b_rs, n, b_cs), "rhs too short");
    // SAFETY: the asserts bound the last element each operand is read or written at, with the
    // strides given; `dst` is a unique borrow, so it aliases neither input.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            a.as_ptr(),
            a_cs as isize,
            a_rs as isize,
            b.as_ptr(),
            b_cs as isize,
            b_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// What follows a convolution, applied per output pixel after the bias.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Post<'a> {
    /// Nothing.
    Linear,
    /// `max(x, 0)` (batch norm already folded into the weights).
    Relu,
    /// [`crate::blocks::ChannelNorm`] with `(gamma, beta)`, then ReLU.
    NormRelu(&'a [f32], &'a [f32]),
}

/// Bias + epilogue on `rows` consecutive output pixels of `co` channels (row stride `co`).
#[multiversion(targets("x86_64+avx2+fma"))]
pub(crate) fn epilogue<'a>(out: &mut [f32], co: usize, bias: &[f32], post: Post<'a>) {
    #[cfg(target_arch = "x86_64")]
    if let Post::NormRelu(gamma, beta) = post {
        if co.is_multiple_of(8) && norm_avx::available() {
            // SAFETY: AVX2 and FMA are present (checked just above).
            unsafe { norm_avx::norm_relu(out, co, bias, gamma, beta) };
            return;
        }
    }
    let out = match post {
        Post::NormRelu(gamma, beta) => norm_relu_lanes(out, co, bias, gamma, beta),
        _ => out,
    };
    for px in out.chunks_exact_mut(co) {
        for (v, b) in px.iter_mut().zip(bias) {
            *v += b;
        }
        match post {
            Post::Linear => {}
            Post::Relu => px.iter_mut().for_each(|v| *v = v.max(0.0)),
            Post::NormRelu(gamma, beta) => norm_relu(px, gamma, beta),
        }
    }
}

/// Bias + channel norm + ReLU with AVX2 intrinsics, for channel counts that are a multiple of 8.
///
/// Why by hand: per pixel, the norm is a chain of two reductions, a square root and a division
/// over 16..64 channels, too short to vectorise well alone; the portable version transposes
/// blocks of 8 pixels through memory with scalar stores, which stall on store forwarding (it
/// cost about 85 cycles per pixel, an eighth of a frame). Here each pixel's sums run down its
/// channels in 8-lane partial sums, eight pixels' partials are reduced together with
/// horizontal adds, and mean and `1 / sqrt(var + eps)` come out as one vector for the eight.
/// The order of every sum is fixed (lane `l` of a pixel sums channels `l, l + 8, ...`, then a
/// fixed tree), so a pixel's result does not depend on where its block starts: pixels left over
/// at the end of a run are padded into a block of their own.
#[cfg(target_arch = "x86_64")]
mod norm_avx {
    use std::arch::x86_64::*;

    use crate::blocks::NORM_EPS;

    pub fn available() -> bool {
        is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")
    }

    /// The sums of the lanes of each of `v[0..8]`, as lanes `0..8` of one vector.
    #[target_feature(enable = "avx2,fma")]
    fn lane_sums(v: &[__m256; 8]) -> __m256 {
        let a01 = _mm256_hadd_ps(v[0], v[1]);
        let a23 = _mm256_hadd_ps(v[2], v[3]);
        let a45 = _mm256_hadd_ps(v[4], v[5]);
        let a67 = _mm256_hadd_ps(v[6], v[7]);
        // Lanes 0..4: pixels 0..4 over their low 128 bits, 4..8: over their high 128 bits.
        let b0 = _mm256_hadd_ps(a01, a23);
        let b1 = _mm256_hadd_ps(a45, a67);
        let lo = _mm256_permute2f128_ps(b0, b1, 0x20);
        let hi = _mm256_permute2f128_ps(b0, b1, 0x31);
        _mm256_add_ps(lo, hi)
    }

    /// One block of 8 pixels of `co` channels at `px` (`8 * co` values): bias, norm, ReLU.
    ///
    /// # Safety
    /// AVX2 and FMA must be available; `px` holds `8 * co` values, `bias`, `gamma` and `beta`
    /// `co` each, and `co` is a multiple of 8.
    #[target_feature(enable = "avx2,fma")]
    unsafe fn block(
        px: *mut f32,
        co: usize,
        bias: *const f32,
        gamma: *const f32,
        beta: *const f32,
    ) {
        let zero = _mm256_setzero_ps();
        let mut part = [zero; 8];
        for (p, acc) in part.iter_mut().enumerate() {
            let row = px.add(p * co);
            for j in (0..co).step_by(8) {
                let x = _mm256_add_ps(_mm256_loadu_ps(row.add(j)), _mm256_loadu_ps(bias.add(j)));
                _mm256_storeu_ps(row.add(j), x);
                *acc = _mm256_add_ps(*acc, x);
            }
        }
        let inv_n = _mm256_set1_ps(1.0 / co as f32);
        let mean = _mm256_mul_ps(lane_sums(&part), inv_n);
        let mut means = [0.0f32; 8];
        _mm256_storeu_ps(means.as_mut_ptr(), mean);
        for (p, acc) in part.iter_mut().enumerate() {
            let row = px.add(p * co);
            let m = _mm256_set1_ps(means[p]);
            *acc = zero;
            for j in (0..co).step_by(8) {
                let d = _mm256_sub_ps(_mm256_loadu_ps(row.add(j)), m);
                *acc = _mm256_fmadd_ps(d, d, *acc);
            }
        }
        let var = _mm256_mul_ps(lane_sums(&part), inv_n);
        let std = _mm256_sqrt_ps(_mm256_add_ps(var, _mm256_set1_ps(NORM_EPS as f32)));
        let inv = _mm256_div_ps(_mm256_set1_ps(1.0), std);
        let mut invs = [0.0f32; 8];
        _mm256_storeu_ps(invs.as_mut_ptr(), inv);
        for p in 0..8 {
            let row = px.add(p * co);
            let (m, s) = (_mm256_set1_ps(means[p]), _mm256_set1_ps(invs[p]));
            for j in (0..co).step_by(8) {
                let xh = _mm256_mul_ps(_mm256_sub_ps(_mm256_loadu_ps(row.add(j)), m), s);
                let y = _mm256_fmadd_ps(
                    xh,
                    _mm256_loadu_ps(gamma.add(j)),
                    _mm256_loadu_ps(beta.add(j)),
                );
                _mm256_storeu_ps(row.add(j), _mm256_max_ps(y, zero));
            }
        }
    }

    /// Bias + norm + ReLU on every pixel of `out` (`co` channels each, `co % 8 == 0`).
    ///
    /// # Safety
    /// AVX2 and FMA must be available.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn norm_relu(out: &mut [f32], co: usize, bias: &[f32], gamma: &[f32], beta: &[f32]) {
        assert!(co.is_multiple_of(8) && bias.len() >= co && gamma.len() >= co && beta.len() >= co);
        let whole = out.len() / (8 * co) * 8 * co;
        let (blocks, rest) = out.split_at_mut(whole);
        for blk in blocks.chunks_exact_mut(8 * co) {
            // SAFETY: `blk` is 8 pixels of `co`; the parameters hold `co` each (asserted).
            unsafe {
                block(
                    blk.as_mut_ptr(),
                    co,
                    bias.as_ptr(),
                    gamma.as_ptr(),
                    beta.as_ptr(),
                )
            };
        }
        if !rest.is_empty() {
            let mut pad = vec![0.0f32; 8 * co];
            pad[..rest.len()].copy_from_slice(rest);
            // SAFETY: as above, on the padded block.
            unsafe {
                block(
                    pad.as_mut_ptr(),
                    co,
                    bias.as_ptr(),
                    gamma.as_ptr(),
                    beta.as_ptr(),
                )
            };
            rest.copy_from_slice(&pad[..rest.len()]);
        }
    }
}

/// Pixels per block of [`norm_relu_lanes`]: one AVX2 register of f32.
const LANES: usize = 8;

/// Bias + [`norm_relu`] on whole blocks of [`LANES`] pixels; returns the pixels left over.
///
/// A pixel's channel sums are sequential f32 additions, which the compiler may not reorder, so
/// per pixel they cannot be vectorised. Transposed to channel-major, a block computes its
/// pixels' sums side by side, one lane each, in the same order: the same bits as `norm_relu`
/// per pixel, several times faster (this epilogue was about a tenth of inference).
#[inline(always)]
fn norm_relu_lanes<'a>(
    out: &'a mut [f32],
    co: usize,
    bias: &[f32],
    gamma: &[f32],
    beta: &[f32],
) -> &'a mut [f32] {
    let whole = out.len() / (co * LANES) * co * LANES;
    let (blocks, rest) = out.split_at_mut(whole);
    let mut t = vec![0.0f32; co * LANES];
    for blk in blocks.chunks_exact_mut(co * LANES) {
        for (l, px) in blk.chunks_exact(co).enumerate() {
            for (c, (&v, &b)) in px.iter().zip(bias).enumerate() {
                t[c * LANES + l] = v + b;
            }
        }
        let (mut mean, mut inv) = ([0.0f32; LANES], [0.0f32; LANES]);
        lane_stats(&t, co, &mut mean, &mut inv);
        for (l, px) in blk.chunks_exact_mut(co).enumerate() {
            for (c, ((v, &g), &b)) in px.iter_mut().zip(gamma).zip(beta).enumerate() {
                *v = ((t[c * LANES + l] - mean[l]) * inv[l] * g + b).max(0.0);
            }
        }
    }
    rest
}

/// Channel-norm statistics of `mean.len()` pixels stored channel-major (`t[c * lanes + l]`,
/// `co` channels): each pixel's mean and `1 / sqrt(var + eps)`, with [`norm_relu`]'s arithmetic
/// in its order, one pixel per lane, so the loops vectorise across pixels.
#[inline(always)]
pub(crate) fn lane_stats(t: &[f32], co: usize, mean: &mut [f32], inv: &mut [f32]) {
    let lanes = mean.len();
    let inv_n = 1.0 / co as f32;
    let rows = || t.chunks_exact(lanes).take(co);
    mean.fill(-0.0);
    for x in rows() {
        mean.iter_mut().zip(x).for_each(|(m, &x)| *m += x);
    }
    mean.iter_mut().for_each(|m| *m *= inv_n);
    inv.fill(-0.0);
    for x in rows() {
        for ((s, &x), &m) in inv.iter_mut().zip(x).zip(mean.iter()) {
            *s += (x - m) * (x - m);
        }
    }
    let eps = NORM_EPS as f32;
    inv.iter_mut()
        .for_each(|s| *s = 1.0 / (*s * inv_n + eps).sqrt());
}

/// Channel norm of one pixel (two-pass variance, as burn computes it), affine, then ReLU.
#[inline(always)]
pub(crate) fn norm_relu(px: &mut [f32], gamma: &[f32], beta: &[f32]) {
    let inv_n = 1.0 / px.len() as f32;
    let mean = px.iter().sum::<f32>() * inv_n;
    let var = px.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() * inv_n;
    let inv = 1.0 / (var + NORM_EPS as f32).sqrt();
    for ((v, g), b) in px.iter_mut().zip(gamma).zip(beta) {
        *v = ((*v - mean) * inv * g + b).max(0.0);
    }
}

/// `sum_i a[i] * b[i]` in eight interleaved partial sums. Neither path needs burn's summation
/// order, only a fixed one, and the partial sums let the compiler vectorise a pixel's
/// few-channel reductions (a plain sequential f32 sum cannot be).
#[inline]
pub(crate) fn dot8(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = acc.iter().sum::<f32>();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// `sum_i a[i]` in the partial sums of [`dot8`].
#[inline]
pub(crate) fn sum8(a: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let ca = a.chunks_exact(8);
    let r = ca.remainder();
    for x in ca {
        for l in 0..8 {
            acc[l] += x[l];
        }
    }
    acc.iter().sum::<f32>() + r.iter().sum::<f32>()
}

/// Layer norm without affine (the affine is folded into the projection that follows).
#[inline]
pub(crate) fn normalise(src: &[f32], dst: &mut [f32]) {
    let inv_n = 1.0 / src.len() as f32;
    let mean = sum8(src) * inv_n;
    for (d, s) in dst.iter_mut().zip(src) {
        *d = s - mean;
    }
    let inv = 1.0 / (dot8(dst, dst) * inv_n + NORM_EPS as f32).sqrt();
    dst.iter_mut().for_each(|d| *d *= inv);
}

/// The most channel pairs (`ci x co`) a convolution is given Winograd weights for. Beyond
/// 512 x 512 the transformed weights (16/9 of the direct ones) are most of a network's memory
/// (the paper-width U-Net's deepest levels hold most of its 2.2 GB), and such layers have few
/// pixels, so reading 1.8x the weights per frame costs about what the saved multiplies gain.
const WINOGRAD_MAX_PAIRS: usize = 512 * 512;

/// A convolution with a square `k x k` kernel (1 or 3), padding `k / 2`, and its bias, with the
/// weights repacked for the GEMM as `[(ky, kx, ci), co]`.
#[derive(Debug, Clone)]
pub(crate) struct Conv {
    pub k: usize,
    pub stride: usize,
    pub ci: usize,
    pub co: usize,
    /// `[k * k * ci, co]` row-major; empty once [`Conv::with_winograd`] replaced it.
    pub w: Vec<f32>,
    /// `[co]`.
    pub b: Vec<f32>,
    /// The Winograd form of a 3x3 stride-1 convolution, which [`Conv::forward`] then runs
    /// (see [`Conv::with_winograd`]).
    pub wino: Option<Winograd>,
}

impl Conv {
    /// From burn's `[co, ci, k, k]` weight and an optional bias (zeros if absent).
    pub fn from_burn(w: &[f32], shape: &[usize], bias: Option<&[f32]>, stride: usize) -> Self {
        let (co, ci, k) = (shape[0], shape[1], shape[2]);
        let mut packed = vec![0.0; k * k * ci * co];
        for o in 0..co {
            for c in 0..ci {
                for ky in 0..k {
                    for kx in 0..k {
                        packed[((ky * k + kx) * ci + c) * co + o] =
                            w[((o * ci + c) * k + ky) * k + kx];
                    }
                }
            }
        }
        Conv {
            k,
            stride,
            ci,
            co,
            w: packed,
            b: bias.map_or_else(|| vec![0.0; co], <[f32]>::to_vec),
            wino: None,
        }
    }

    /// For inference: a 3x3 stride-1 convolution gets its Winograd weights, so that
    /// [`Conv::forward`] runs F(2x2, 3x3) instead of im2col (the training path, which builds
    /// its convolutions afresh every step, keeps im2col and skips the transform). The GEMM
    /// weights `w` are then dropped: nothing reads them, and the paper-width U-Net would hold
    /// its 2.2 GB of weights twice.
    pub fn with_winograd(mut self) -> Self {
        if self.k == 3 && self.stride == 1 && self.ci * self.co <= WINOGRAD_MAX_PAIRS {
            self.wino = Some(Winograd::new(&self.w, self.ci, self.co));
            self.w = Vec::new();
        }
        self
    }

    /// Multiplies output channel `o` by `scale[o]` and adds `shift[o]` to its bias (folds an
    /// eval-mode batch norm: `y = (x - mean) / sqrt(var + eps) * gamma + beta`).
    pub fn fold_affine(&mut self, scale: &[f32], shift: &[f32]) {
        for row in self.w.chunks_exact_mut(self.co) {
            for (v, s) in row.iter_mut().zip(scale) {
                *v *= s;
            }
        }
        for ((b, s), t) in self.b.iter_mut().zip(scale).zip(shift) {
            *b = *b * s + t;
        }
        if let Some(wino) = &mut self.wino {
            wino.scale_outputs(scale);
        }
    }

    /// Output size for an `h x w` input.
    pub fn out_size(&self, h: usize, w: usize) -> (usize, usize) {
        if self.k == 1 {
            (h.div_ceil(self.stride), w.div_ceil(self.stride))
        } else {
            ((h - 1) / self.stride + 1, (w - 1) / self.stride + 1)
        }
    }

    /// Output pixels `p0..p1` into `out` (`(p1 - p0) * co` values): GEMM + epilogue.
    #[allow(clippy::too_many_arguments)]
    fn run_chunk(
        &self,
        x: &[f32],
        h: usize,
        w: usize,
        wo: usize,
        p0: usize,
        p1: usize,
        out: &mut [f32],
        post: Post<'_>,
        par: Parallelism,
    ) {
        let m = p1 - p0;
        let kk = self.k * self.k * self.ci;
        if self.k == 1 && self.stride == 1 {
            matmul(
                m,
                self.co,
                kk,
                &x[p0 * kk..],
                kk,
                &self.w,
                out,
                self.co,
                false,
                par,
            );
        } else {
            SCRATCH.with(|cell| {
                let mut rows = cell.borrow_mut();
                if rows.len() < m * kk {
                    rows.resize(m * kk, 0.0);
                }
                im2col(self.k, self.ci, self.stride, x, h, w, wo, p0, p1, &mut rows);
                matmul(m, self.co, kk, &rows, kk, &self.w, out, self.co, false, par);
            });
        }
        epilogue(out, self.co, &self.b, post);
    }

    /// The convolution of `x: [h, w, ci]` into `out: [ho, wo, co]` on the current rayon pool.
    ///
    /// `threads` is the pool's size (1 runs everything on the calling thread).
    pub fn forward(
        &self,
        x: &[f32],
        h: usize,
        w: usize,
        out: &mut [f32],
        post: Post<'_>,
        threads: usize,
    ) {
        if let Some(wino) = &self.wino {
            return wino.forward(x, h, w, out, &self.b, post, threads);
        }
        let (ho, wo) = self.out_size(h, w);
        let total = ho * wo;
        assert!(x.len() >= h * w * self.ci && out.len() >= total * self.co);
        let out = &mut out[..total * self.co];
        let kk = self.k * self.k * self.ci;
        // About 192 KB of im2col rows per chunk (L2 holds several), and at least 4 chunks per
        // thread so that uneven progress (a shared machine) balances out.
        let mut chunk = (48 * 1024 / kk).clamp(16, 2048);
        if threads > 1 {
            chunk = chunk.min(total.div_ceil(4 * threads)).max(16);
        }
        let n_chunks = total.div_ceil(chunk);
        // Chunk `i` of the output, on the calling thread.
        let run = |(i, o): (usize, &mut [f32])| {
            let p0 = i * chunk;
            let p1 = (p0 + chunk).min(total);
            self.run_chunk(x, h, w, wo, p0, p1, o, post, Parallelism::None);
        };
        if threads <= 1 {
            out.chunks_mut(chunk * self.co).enumerate().for_each(run);
        } else if n_chunks >= 2 * threads {
            out.par_chunks_mut(chunk * self.co)
                .enumerate()
                .for_each(run);
        } else {
            // Few pixels, many channels: one GEMM split by gemm itself (over output columns).
            self.run_chunk(
                x,
                h,
                w,
                wo,
                0,
                total,
                out,
                post,
                Parallelism::Rayon(threads),
            );
        }
    }
}

/// Fills `rows` (row stride `k*k*ci`) with the im2col rows of output pixels `p0..p1` of a
/// `k x k`, stride-`s` convolution of `x: [h, w, ci]` (output width `wo`).
///
/// A tap row's `k` input pixels are contiguous, so away from the border each is one copy of
/// `k * ci` values; with the usual channel counts a constant, so that the copies are inline
/// moves rather than calls (a 3x3 convolution of an RGB image copies 9 floats per tap row).
#[multiversion(targets("x86_64+avx2+fma"))]
#[allow(clippy::too_many_arguments)]
fn im2col(
    k: usize,
    ci: usize,
    s: usize,
    x: &[f32],
    h: usize,
    w: usize,
    wo: usize,
    p0: usize,
    p1: usize,
    rows: &mut [f32],
) {
    specialise!((k, ci) in [(3, 3), (3, 16), (3, 32)] => {
        let kk = k * k * ci;
        let run = k * ci;
        let pad = (k / 2) as isize;
        for (r, p) in (p0..p1).enumerate() {
            let (oy, ox) = (p / wo, p % wo);
            let row = &mut rows[r * kk..(r + 1) * kk];
            let ix0 = (ox * s) as isize - pad;
            let inside = ix0 >= 0 && ix0 + k as isize <= w as isize;
            for (ky, dst) in row.chunks_exact_mut(run).enumerate() {
                let iy = (oy * s) as isize + ky as isize - pad;
                if iy < 0 || iy >= h as isize {
                    dst.fill(0.0);
                } else if inside {
                    let src = (iy as usize * w + ix0 as usize) * ci;
                    dst.copy_from_slice(&x[src..src + run]);
                } else {
                    for (kx, d) in dst.chunks_exact_mut(ci).enumerate() {
                        let ix = ix0 + kx as isize;
                        if ix < 0 || ix >= w as isize {
                            d.fill(0.0);
                        } else {
                            let src = (iy as usize * w + ix as usize) * ci;
                            d.copy_from_slice(&x[src..src + ci]);
                        }
                    }
                }
            }
        }
    })
}

/// A 2x2, stride-2 transposed convolution, weights repacked as `[ci, (u, v, co)]`.
#[derive(Debug, Clone)]
pub(crate) struct UpConv {
    pub ci: usize,
    pub co: usize,
    pub w: Vec<f32>,
    pub b: Vec<f32>,
}

impl UpConv {
    /// From burn's `[ci, co, 2, 2]` weight and `[co]` bias.
    pub fn from_burn(w: &[f32], shape: &[usize], bias: &[f32]) -> Self {
        let (ci, co) = (shape[0], shape[1]);
        let mut packed = vec![0.0; ci * 4 * co];
        for c in 0..ci {
            for o in 0..co {
                for uv in 0..4 {
                    packed[(c * 4 + uv) * co + o] = w[(c * co + o) * 4 + uv];
                }
            }
        }
        UpConv {
            ci,
            co,
            w: packed,
            b: bias.to_vec(),
        }
    }

    /// `x: [h, w, ci]` to channels `off..off + co` of `out: [2h, 2w, ld]`; `tmp` holds
    /// `h * w * 4 * co` values.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        x: &[f32],
        h: usize,
        w: usize,
        tmp: &mut [f32],
        out: &mut [f32],
        ld: usize,
        off: usize,
        threads: usize,
    ) {
        let (ci, co) = (self.ci, self.co);
        let n = 4 * co;
        let tmp = &mut tmp[..h * w * n];
        gemm_rows(h * w, n, ci, x, &self.w, tmp, threads);
        // Scatter: input pixel (i, j), tap (u, v) -> output pixel (2i + u, 2j + v).
        let w2 = 2 * w;
        let row_len = 2 * w2 * ld; // two output rows per input row
        let body = |i: usize, rows: &mut [f32]| {
            for j in 0..w {
                let src = &tmp[(i * w + j) * n..(i * w + j + 1) * n];
                for u in 0..2 {
                    for v in 0..2 {
                        let dst = (u * w2 + 2 * j + v) * ld + off;
                        let s = &src[(u * 2 + v) * co..(u * 2 + v + 1) * co];
                        for ((d, s), b) in rows[dst..dst + co].iter_mut().zip(s).zip(&self.b) {
                            *d = s + b;
                        }
                    }
                }
            }
        };
        let out = &mut out[..h * row_len];
        if threads > 1 {
            out.par_chunks_mut(row_len)
                .enumerate()
                .for_each(|(i, r)| body(i, r));
        } else {
            out.chunks_mut(row_len)
                .enumerate()
                .for_each(|(i, r)| body(i, r));
        }
    }
}

/// `dst[m, n] = a[m, k] · b[k, n]`, all dense, split over rows across the pool (or inside gemm
/// when there are too few rows).
pub(crate) fn gemm_rows(
    m: usize,
    n: usize,
    k: usize,
    a: &[f32],
    b: &[f32],
    dst: &mut [f32],
    threads: usize,
) {
    let rows = (32 * 1024 / (k + n).max(1)).clamp(16, 1024);
    if threads <= 1 {
        matmul(m, n, k, a, k, b, dst, n, false, Parallelism::None);
    } else if m >= 64 * threads {
        let rows = rows.min(m.div_ceil(4 * threads)).max(16);
        dst[..m * n]
            .par_chunks_mut(rows * n)
            .enumerate()
            .for_each(|(i, d)| {
                let r0 = i * rows;
                let mm = d.len() / n;
                matmul(mm, n, k, &a[r0 * k..], k, b, d, n, false, Parallelism::None);
            });
    } else {
        matmul(m, n, k, a, k, b, dst, n, false, Parallelism::Rayon(threads));
    }
}

/// 2x2 max-pool of `x: [h, w, c]` into `out: [h/2, w/2, c]`.
pub(crate) fn maxpool2(x: &[f32], h: usize, w: usize, c: usize, out: &mut [f32], threads: usize) {
    let (ho, wo) = (h / 2, w / 2);
    let body = |oy: usize, row: &mut [f32]| {
        for ox in 0..wo {
            let a = ((2 * oy) * w + 2 * ox) * c;
            let b = ((2 * oy + 1) * w + 2 * ox) * c;
            let d = &mut row[ox * c..(ox + 1) * c];
            for ch in 0..c {
                d[ch] = x[a + ch]
                    .max(x[a + c + ch])
                    .max(x[b + ch].max(x[b + c + ch]));
            }
        }
    };
    let out = &mut out[..ho * wo * c];
    if threads > 1 && ho * wo * c > 1 << 14 {
        out.par_chunks_mut(wo * c)
            .enumerate()
            .for_each(|(i, r)| body(i, r));
    } else {
        out.chunks_mut(wo * c)
            .enumerate()
            .for_each(|(i, r)| body(i, r));
    }
}

/// `[c, h, w]` to `[h, w, c]`.
pub(crate) fn to_channels_last(x: &[f32], c: usize, h: usize, w: usize, out: &mut [f32]) {
    let plane = h * w;
    for p in 0..plane {
        for ch in 0..c {
            out[p * c + ch] = x[ch * plane + p];
        }
    }
}

/// Mean over pixels of `x: [n_px, c]`.
pub(crate) fn spatial_mean(x: &[f32], c: usize) -> Vec<f32> {
    let mut acc = vec![0.0f64; c];
    let mut n = 0usize;
    for px in x.chunks_exact(c) {
        for (a, v) in acc.iter_mut().zip(px) {
            *a += f64::from(*v);
        }
        n += 1;
    }
    acc.iter().map(|a| (*a / n.max(1) as f64) as f32).collect()
}

/// `y = x · w + b` for a burn linear (`w: [d_in, d_out]`).
pub(crate) fn linear(x: &[f32], w: &[f32], b: &[f32]) -> Vec<f32> {
    let mut y = b.to_vec();
    for (xi, row) in x.iter().zip(w.chunks_exact(b.len())) {
        for (yo, wv) in y.iter_mut().zip(row) {
            *yo += xi * wv;
        }
    }
    y
}

/// Buffers reused across calls: `take` hands out the smallest free vector that holds `n`
/// values (allocating only when none does), `give` returns it. A forward pass takes the same
/// sizes every time, so after the first call nothing is allocated.
#[derive(Debug, Default)]
pub(crate) struct Pool {
    free: Vec<Vec<f32>>,
}

impl Pool {
    /// A buffer of length `n` with unspecified contents (every user overwrites it fully).
    pub fn take(&mut self, n: usize) -> Vec<f32> {
        let best = self
            .free
            .iter()
            .enumerate()
            .filter(|(_, v)| v.capacity() >= n)
            .min_by_key(|(_, v)| v.capacity())
            .map(|(i, _)| i);
        let mut v = match best {
            Some(i) => self.free.swap_remove(i),
            None => Vec::with_capacity(n),
        };
        if v.len() >= n {
            v.truncate(n);
        } else {
            v.resize(n, 0.0);
        }
        v
    }

    /// Floats the free buffers can hold.
    pub fn capacity_floats(&self) -> usize {
        self.free.iter().map(Vec::capacity).sum()
    }

    /// Returns buffers for reuse.
    pub fn give(&mut self, bufs: impl IntoIterator<Item = Vec<f32>>) {
        self.free.extend(bufs);
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A xorshift stream of values uniform in `[lo, hi)`: test data without a rand dependency
    /// in the unit tests, the same on every run.
    pub(crate) fn uniform(seed: u32, lo: f32, hi: f32) -> impl FnMut() -> f32 {
        let mut state = seed;
        move || {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            lo + (state as f32 / u32::MAX as f32) * (hi - lo)
        }
    }

    /// Direct `k x k` convolution (padding `k / 2`, the conv's stride) in f64: the reference.
    pub(crate) fn direct_conv(x: &[f32], h: usize, w: usize, conv: &Conv) -> Vec<f64> {
        let (k, s, ci, co) = (conv.k, conv.stride, conv.ci, conv.co);
        let (ho, wo) = conv.out_size(h, w);
        let pad = (k / 2) as isize;
        let mut y = vec![0.0f64; ho * wo * co];
        for oy in 0..ho {
            for ox in 0..wo {
                for o in 0..co {
                    let mut acc = f64::from(conv.b[o]);
                    for ky in 0..k {
                        for kx in 0..k {
                            let iy = (oy * s) as isize + ky as isize - pad;
                            let ix = (ox * s) as isize + kx as isize - pad;
                            if iy < 0 || ix < 0 || iy >= h as isize || ix >= w as isize {
                                continue;
                            }
                            for c in 0..ci {
                                let tap = ((ky * k + kx) * ci + c) * co + o;
                                acc += f64::from(x[(iy as usize * w + ix as usize) * ci + c])
                                    * f64::from(conv.w[tap]);
                            }
                        }
                    }
                    y[(oy * wo + ox) * co + o] = acc;
                }
            }
        }
        y
    }

    /// The im2col path (whole tap rows inside, per tap at the border, the constant channel
    /// counts and others) against the direct convolution, stride 1 and 2, odd and even sizes.
    #[test]
    fn im2col_convolution_matches_the_direct_one() {
        let mut next = uniform(0x51ed_2701, -1.0, 1.0);
        for (h, w, ci, co, stride) in [
            (9, 12, 3, 16, 2),
            (8, 8, 16, 32, 2),
            (7, 5, 32, 8, 2),
            (6, 7, 5, 4, 1),
            (1, 3, 3, 2, 2),
            (4, 4, 32, 16, 1),
        ] {
            let shape = [co, ci, 3, 3];
            let wt: Vec<f32> = (0..co * ci * 9).map(|_| next() * 0.3).collect();
            let b: Vec<f32> = (0..co).map(|_| next()).collect();
            let conv = Conv::from_burn(&wt, &shape, Some(&b), stride);
            let x: Vec<f32> = (0..h * w * ci).map(|_| next()).collect();
            let want = direct_conv(&x, h, w, &conv);
            let mut got = vec![f32::NAN; want.len()];
            conv.forward(&x, h, w, &mut got, Post::Linear, 1);
            for (g, r) in got.iter().zip(&want) {
                assert!(
                    (f64::from(*g) - r).abs() <= 1e-5,
                    "{h}x{w} {ci}->{co} s{stride}"
                );
            }
        }
    }

    /// The blocked epilogue gives the per-pixel `norm_relu` bit for bit, on whole blocks and on
    /// the pixels left over, for narrow and wide channel counts.
    #[test]
    fn blocked_norm_relu_is_the_per_pixel_one() {
        let mut next = uniform(0x2545_f491, -2.0, 2.0);
        for co in [1, 3, 16, 33] {
            for pixels in [1, 7, 8, 19, 64] {
                let data: Vec<f32> = (0..co * pixels).map(|_| next()).collect();
                let bias: Vec<f32> = (0..co).map(|_| next()).collect();
                let gamma: Vec<f32> = (0..co).map(|_| next()).collect();
                let beta: Vec<f32> = (0..co).map(|_| next()).collect();
                let mut want = data.clone();
                for px in want.chunks_exact_mut(co) {
                    px.iter_mut().zip(&bias).for_each(|(v, b)| *v += b);
                    norm_relu(px, &gamma, &beta);
                }
                let mut got = data;
                let rest = norm_relu_lanes(&mut got, co, &bias, &gamma, &beta);
                for px in rest.chunks_exact_mut(co) {
                    px.iter_mut().zip(&bias).for_each(|(v, b)| *v += b);
                    norm_relu(px, &gamma, &beta);
                }
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&want), "co {co}, {pixels} pixels");
            }
        }
    }

    /// The epilogue (the AVX2 kernel where the CPU has it and `co % 8 == 0`) against an f64
    /// norm, and each pixel's result the same bits whether it is in a whole block of 8 or in the
    /// padded left-over block (so a chunk's boundaries, which follow the thread count, do not
    /// move the bits).
    #[test]
    fn epilogue_norm_matches_f64_and_is_position_free() {
        let mut next = uniform(0x0bad_5eed, -2.0, 2.0);
        for co in [8, 16, 24, 32, 64] {
            let pixels = 19;
            let data: Vec<f32> = (0..co * pixels).map(|_| next() * 2.0 + 0.5).collect();
            let bias: Vec<f32> = (0..co).map(|_| next()).collect();
            let gamma: Vec<f32> = (0..co).map(|_| next()).collect();
            let beta: Vec<f32> = (0..co).map(|_| next()).collect();
            let post = Post::NormRelu(&gamma, &beta);
            let mut got = data.clone();
            epilogue(&mut got, co, &bias, post);
            for (p, (g, x)) in got.chunks_exact(co).zip(data.chunks_exact(co)).enumerate() {
                let x: Vec<f64> = x
                    .iter()
                    .zip(&bias)
                    .map(|(v, b)| f64::from(*v + *b))
                    .collect();
                let mean = x.iter().sum::<f64>() / co as f64;
                let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / co as f64;
                let inv = 1.0 / (var + NORM_EPS).sqrt();
                for c in 0..co {
                    let want =
                        ((x[c] - mean) * inv * f64::from(gamma[c]) + f64::from(beta[c])).max(0.0);
                    assert!(
                        (f64::from(g[c]) - want).abs() <= 1e-5,
                        "co {co} px {p} c {c}"
                    );
                }
                let mut alone = data[p * co..(p + 1) * co].to_vec();
                epilogue(&mut alone, co, &bias, post);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(&alone),
                    bits(g),
                    "co {co} px {p}: block position moved the bits"
                );
            }
        }
    }

    /// The per-pixel norm against the same norm in f64 (two-pass variance, affine, ReLU), for
    /// channel counts below, on and off the partial sums' width.
    #[test]
    fn norm_matches_an_f64_norm() {
        let mut next = uniform(0x2545_f491, -2.0, 2.0);
        for co in [1, 3, 8, 16, 33, 64] {
            for _ in 0..20 {
                let px: Vec<f32> = (0..co).map(|_| next() * 3.0 + 1.0).collect();
                let gamma: Vec<f32> = (0..co).map(|_| next()).collect();
                let beta: Vec<f32> = (0..co).map(|_| next()).collect();
                let x: Vec<f64> = px.iter().map(|&v| f64::from(v)).collect();
                let mean = x.iter().sum::<f64>() / co as f64;
                let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / co as f64;
                let inv = 1.0 / (var + NORM_EPS).sqrt();
                let mut got = px.clone();
                norm_relu(&mut got, &gamma, &beta);
                for (c, (&g, &v)) in got.iter().zip(&x).enumerate() {
                    let want =
                        ((v - mean) * inv * f64::from(gamma[c]) + f64::from(beta[c])).max(0.0);
                    assert!(
                        (f64::from(g) - want).abs() <= 1e-5,
                        "co {co} c {c}: {g} vs {want}"
                    );
                }
                let mut ln = vec![0.0; co];
                normalise(&px, &mut ln);
                for (&g, &v) in ln.iter().zip(&x) {
                    assert!(
                        (f64::from(g) - (v - mean) * inv).abs() <= 1e-5,
                        "layer norm, co {co}"
                    );
                }
            }
        }
    }
}
