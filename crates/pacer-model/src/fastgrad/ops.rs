//! Per-sample kernels of the training path, forward and backward, on channels-last (`[H, W, C]`)
//! activations: 3x3 / 1x1 convolutions, the 2x2 stride-2 transposed convolution, the channel
//! norm + ReLU of [`crate::blocks::ConvNormAct`], nearest x2 upsampling and channel concat.
//!
//! Why channels-last: every convolution here becomes one GEMM over pixels (on the activation
//! itself for 1x1, on an im2col copy for 3x3), the channel norm is a pass over contiguous
//! rows, and each kernel's weight gradient is one more GEMM of the same shapes transposed.
//! All GEMMs run single-threaded: the caller parallelises over samples, which keeps every
//! sum in a fixed order whatever the thread count (the training run's determinism).

use multiversion::multiversion;

use crate::blocks::NORM_EPS;
use crate::fast::conv::{dot8, strided_gemm, sum8};
pub(crate) use crate::fast::conv::{Conv, UpConv};

/// One sample's activation, `[h, w, c]` row-major.
#[derive(Debug, Clone, Default)]
pub(crate) struct Act {
    pub h: usize,
    pub w: usize,
    pub c: usize,
    pub data: Vec<f32>,
}

impl Act {
    pub fn zeros(h: usize, w: usize, c: usize) -> Self {
        Act {
            h,
            w,
            c,
            data: vec![0.0; h * w * c],
        }
    }

    pub fn pixels(&self) -> usize {
        self.h * self.w
    }

    /// From one channels-first sample `[c, h, w]`.
    pub fn from_chw(x: &[f32], c: usize, h: usize, w: usize) -> Self {
        let mut data = vec![0.0; h * w * c];
        crate::fast::conv::to_channels_last(x, c, h, w, &mut data);
        Act { h, w, c, data }
    }

    /// Into channels-first `[c, h, w]`, written to `out`.
    #[cfg(test)]
    pub fn write_chw(&self, out: &mut [f32]) {
        let plane = self.pixels();
        for (p, px) in self.data.chunks_exact(self.c).enumerate() {
            for (ch, &v) in px.iter().enumerate() {
                out[ch * plane + p] = v;
            }
        }
    }
}

/// Gradients of a [`Conv`] or an [`UpConv`], in its layout.
#[derive(Debug, Clone)]
pub(crate) struct ConvGrad {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
}

impl ConvGrad {
    pub fn add(&mut self, other: &ConvGrad) {
        add_into(&mut self.w, &other.w);
        add_into(&mut self.b, &other.b);
    }
}

pub(crate) fn add_into(dst: &mut [f32], src: &[f32]) {
    dst.iter_mut().zip(src).for_each(|(d, s)| *d += s);
}

/// The training path's side of the deployment path's convolution (same weights layout).
impl Conv {
    /// A gradient in this layout back to burn's `[co, ci, k, k]`.
    pub fn weight_to_burn(&self, g: &[f32]) -> Vec<f32> {
        let (k, ci, co) = (self.k, self.ci, self.co);
        let mut out = vec![0.0; g.len()];
        for o in 0..co {
            for c in 0..ci {
                for t in 0..k * k {
                    out[(o * ci + c) * k * k + t] = g[(t * ci + c) * co + o];
                }
            }
        }
        out
    }

    pub fn zero_grad(&self) -> ConvGrad {
        ConvGrad {
            w: vec![0.0; self.w.len()],
            b: vec![0.0; self.co],
        }
    }

    /// Output pixels per im2col chunk: a chunk's rows stay in L2 (about 256 KB) while the
    /// GEMMs read them; a whole layer's im2col is several MB and would stream through memory
    /// once per GEMM.
    fn train_chunk(&self) -> usize {
        (65536 / (9 * self.ci)).max(32)
    }

    /// Calls `f(row_offset, pixel_offset)` for every tap of output pixels `p0..p1` of a 3x3
    /// convolution that lands inside an `h x w` input: `row_offset` into the im2col rows
    /// (relative to `p0`'s row), `pixel_offset` into the channels-last input.
    fn taps(
        &self,
        h: usize,
        w: usize,
        wo: usize,
        p0: usize,
        p1: usize,
        mut f: impl FnMut(usize, usize),
    ) {
        let (ci, s) = (self.ci, self.stride);
        for p in p0..p1 {
            let (oy, ox) = (p / wo, p % wo);
            let row = (p - p0) * 9 * ci;
            for ky in 0..3 {
                let iy = (oy * s + ky) as isize - 1;
                if iy < 0 || iy >= h as isize {
                    continue;
                }
                for kx in 0..3 {
                    let ix = (ox * s + kx) as isize - 1;
                    if ix < 0 || ix >= w as isize {
                        continue;
                    }
                    f(
                        row + (ky * 3 + kx) * ci,
                        (iy as usize * w + ix as usize) * ci,
                    );
                }
            }
        }
    }

    /// im2col rows `[(oy, ox), (ky, kx, ci)]` of output pixels `p0..p1`, zero outside `x`.
    fn gather_rows(&self, x: &Act, wo: usize, p0: usize, p1: usize, col: &mut Vec<f32>) {
        let ci = self.ci;
        col.clear();
        col.resize((p1 - p0) * 9 * ci, 0.0);
        self.taps(x.h, x.w, wo, p0, p1, |r, a| {
            col[r..r + ci].copy_from_slice(&x.data[a..a + ci]);
        });
    }

    /// Adds im2col-shaped gradients of output pixels `p0..p1` back onto the input pixels
    /// they were copied from.
    fn scatter_rows(&self, dcol: &[f32], wo: usize, p0: usize, p1: usize, dx: &mut Act) {
        let ci = self.ci;
        let (h, w) = (dx.h, dx.w);
        self.taps(h, w, wo, p0, p1, |r, a| {
            add_into(&mut dx.data[a..a + ci], &dcol[r..r + ci]);
        });
    }

    /// `conv(x) + bias`; `col` is scratch.
    pub fn forward_act(&self, x: &Act, col: &mut Vec<f32>) -> Act {
        debug_assert_eq!(x.c, self.ci);
        let (ho, wo) = self.out_size(x.h, x.w);
        let (p, co) = (ho * wo, self.co);
        // The bias is the accumulator's start: no zero fill and no bias pass afterwards.
        let mut data = Vec::with_capacity(p * co);
        for _ in 0..p {
            data.extend_from_slice(&self.b);
        }
        let mut y = Act {
            h: ho,
            w: wo,
            c: co,
            data,
        };
        let kk = self.k * self.k * self.ci;
        if self.k == 1 {
            strided_gemm(
                p,
                co,
                kk,
                &mut y.data,
                co,
                &x.data,
                kk,
                1,
                &self.w,
                co,
                1,
                true,
            );
        } else {
            let step = self.train_chunk();
            for p0 in (0..p).step_by(step) {
                let p1 = (p0 + step).min(p);
                self.gather_rows(x, wo, p0, p1, col);
                let out = &mut y.data[p0 * co..p1 * co];
                strided_gemm(p1 - p0, co, kk, out, co, col, kk, 1, &self.w, co, 1, true);
            }
        }
        y
    }

    /// Accumulates the weight and bias gradients of `forward(x)` given `dy`, and returns the
    /// input's gradient when `need_dx`.
    pub fn backward(
        &self,
        x: &Act,
        dy: &Act,
        grad: &mut ConvGrad,
        need_dx: bool,
        col: &mut Vec<f32>,
    ) -> Option<Act> {
        let wo = dy.w;
        let (p, co) = (dy.pixels(), self.co);
        let kk = self.k * self.k * self.ci;
        for px in dy.data.chunks_exact(co) {
            add_into(&mut grad.b, px);
        }
        let mut dx = need_dx.then(|| Act::zeros(x.h, x.w, x.c));
        if self.k == 1 {
            // dW[kk, co] += x^T [kk, p] dy [p, co]; dx [p, kk] = dy [p, co] W^T [co, kk]
            strided_gemm(
                kk,
                co,
                p,
                &mut grad.w,
                co,
                &x.data,
                1,
                kk,
                &dy.data,
                co,
                1,
                true,
            );
            if let Some(dx) = &mut dx {
                strided_gemm(
                    p,
                    kk,
                    co,
                    &mut dx.data,
                    kk,
                    &dy.data,
                    co,
                    1,
                    &self.w,
                    1,
                    co,
                    false,
                );
            }
            return dx;
        }
        let mut dcol = Vec::new();
        let step = self.train_chunk();
        for p0 in (0..p).step_by(step) {
            let p1 = (p0 + step).min(p);
            let (m, g) = (p1 - p0, &dy.data[p0 * co..p1 * co]);
            self.gather_rows(x, wo, p0, p1, col);
            strided_gemm(kk, co, m, &mut grad.w, co, col, 1, kk, g, co, 1, true);
            if let Some(dx) = &mut dx {
                dcol.resize(m * kk, 0.0);
                strided_gemm(m, kk, co, &mut dcol, kk, g, co, 1, &self.w, 1, co, false);
                self.scatter_rows(&dcol, wo, p0, p1, dx);
            }
        }
        dx
    }
}

/// The training path's side of the deployment path's transposed convolution.
impl UpConv {
    /// A gradient in this layout back to burn's `[ci, co, 2, 2]`.
    pub fn weight_to_burn(&self, g: &[f32]) -> Vec<f32> {
        let (ci, co) = (self.ci, self.co);
        let mut out = vec![0.0; g.len()];
        for c in 0..ci {
            for o in 0..co {
                for t in 0..4 {
                    out[(c * co + o) * 4 + t] = g[c * 4 * co + t * co + o];
                }
            }
        }
        out
    }

    pub fn zero_grad(&self) -> ConvGrad {
        ConvGrad {
            w: vec![0.0; self.w.len()],
            b: vec![0.0; self.co],
        }
    }

    /// `[h, w, ci] -> [2h, 2w, co]`; `z` is scratch.
    pub fn forward_act(&self, x: &Act, z: &mut Vec<f32>) -> Act {
        let (p, co) = (x.pixels(), self.co);
        z.resize(p * 4 * co, 0.0);
        strided_gemm(
            p,
            4 * co,
            self.ci,
            z,
            4 * co,
            &x.data,
            self.ci,
            1,
            &self.w,
            4 * co,
            1,
            false,
        );
        let mut y = Act::zeros(2 * x.h, 2 * x.w, co);
        let yw = y.w;
        for i in 0..x.h {
            for j in 0..x.w {
                let src = &z[(i * x.w + j) * 4 * co..][..4 * co];
                for a in 0..2 {
                    for b in 0..2 {
                        let at = ((2 * i + a) * yw + 2 * j + b) * co;
                        let dst = &mut y.data[at..at + co];
                        for ((d, s), bias) in
                            dst.iter_mut().zip(&src[(a * 2 + b) * co..]).zip(&self.b)
                        {
                            *d = s + bias;
                        }
                    }
                }
            }
        }
        y
    }

    /// Accumulates the gradients of `forward(x)` given `dy` and returns the input's gradient.
    pub fn backward(&self, x: &Act, dy: &Act, grad: &mut ConvGrad, dz: &mut Vec<f32>) -> Act {
        let (p, co) = (x.pixels(), self.co);
        for px in dy.data.chunks_exact(co) {
            add_into(&mut grad.b, px);
        }
        dz.resize(p * 4 * co, 0.0);
        for i in 0..x.h {
            for j in 0..x.w {
                let dst = &mut dz[(i * x.w + j) * 4 * co..][..4 * co];
                for a in 0..2 {
                    for b in 0..2 {
                        let at = ((2 * i + a) * dy.w + 2 * j + b) * co;
                        dst[(a * 2 + b) * co..][..co].copy_from_slice(&dy.data[at..at + co]);
                    }
                }
            }
        }
        // dW[ci, 4co] += x^T [ci, p] dz [p, 4co]
        strided_gemm(
            self.ci,
            4 * co,
            p,
            &mut grad.w,
            4 * co,
            &x.data,
            1,
            self.ci,
            dz,
            4 * co,
            1,
            true,
        );
        // dx [p, ci] = dz [p, 4co] W^T [4co, ci]
        let mut dx = Act::zeros(x.h, x.w, x.c);
        strided_gemm(
            p,
            self.ci,
            4 * co,
            &mut dx.data,
            self.ci,
            dz,
            4 * co,
            1,
            &self.w,
            1,
            4 * co,
            false,
        );
        dx
    }
}

/// What the channel norm + ReLU keeps for its backward: the normalised values and each pixel's
/// `1 / sqrt(var + eps)`, and its output.
#[derive(Debug, Clone, Default)]
pub(crate) struct NormCache {
    pub xhat: Vec<f32>,
    pub inv: Vec<f32>,
}

/// `relu(gamma * (y - mean) / sqrt(var + eps) + beta)` per pixel over channels (without the
/// ReLU when `!relu`: a layer norm); `y` becomes the output and the cache holds what the
/// backward needs.
#[multiversion(targets("x86_64+avx2+fma"))]
pub(crate) fn norm_forward(y: &mut Act, gamma: &[f32], beta: &[f32], relu: bool) -> NormCache {
    let c = y.c;
    let inv_n = 1.0 / c as f32;
    let eps = NORM_EPS as f32;
    let mut xhat = Vec::with_capacity(y.data.len());
    let mut inv = Vec::with_capacity(y.pixels());
    for px in y.data.chunks_exact_mut(c) {
        let mean = sum8(px) * inv_n;
        let at = xhat.len();
        xhat.extend(px.iter().map(|v| v - mean));
        let xh = &mut xhat[at..];
        let s = 1.0 / (dot8(xh, xh) * inv_n + eps).sqrt();
        inv.push(s);
        for (((v, h), g), b) in px.iter_mut().zip(xh.iter_mut()).zip(gamma).zip(beta) {
            *h *= s;
            let o = *h * g + b;
            *v = if relu { o.max(0.0) } else { o };
        }
    }
    NormCache { xhat, inv }
}

/// Backward of [`norm_forward`]: accumulates `dgamma`, `dbeta` and turns `dout` into the
/// gradient of the pre-norm values, in place.
#[multiversion(targets("x86_64+avx2+fma"))]
pub(crate) fn norm_backward(
    cache: &NormCache,
    gamma: &[f32],
    beta: &[f32],
    relu: bool,
    dout: &mut Act,
    dgamma: &mut [f32],
    dbeta: &mut [f32],
) {
    let c = dout.c;
    let inv_n = 1.0 / c as f32;
    let mut g = vec![0.0; c];
    for ((d, xh), &s) in dout
        .data
        .chunks_exact_mut(c)
        .zip(cache.xhat.chunks_exact(c))
        .zip(&cache.inv)
    {
        for (((((gv, &dv), &h), &ga), &be), (dga, dbe)) in g
            .iter_mut()
            .zip(d.iter())
            .zip(xh)
            .zip(gamma)
            .zip(beta)
            .zip(dgamma.iter_mut().zip(dbeta.iter_mut()))
        {
            let dy = if !relu || h * ga + be > 0.0 { dv } else { 0.0 };
            *dga += dy * h;
            *dbe += dy;
            *gv = dy * ga;
        }
        let m1 = sum8(&g) * inv_n;
        let m2 = dot8(&g, xh) * inv_n;
        for ((o, &gv), &h) in d.iter_mut().zip(&g).zip(xh) {
            *o = s * (gv - m1 - h * m2);
        }
    }
}

/// Nearest-neighbour x2 upsampling.
pub(crate) fn upsample2(x: &Act) -> Act {
    let c = x.c;
    let mut y = Act::zeros(2 * x.h, 2 * x.w, c);
    for oy in 0..y.h {
        for ox in 0..y.w {
            let src = ((oy / 2) * x.w + ox / 2) * c;
            let dst = (oy * y.w + ox) * c;
            y.data[dst..dst + c].copy_from_slice(&x.data[src..src + c]);
        }
    }
    y
}

/// Backward of [`upsample2`]: each input pixel gets the sum of its four copies' gradients.
pub(crate) fn upsample2_backward(dy: &Act) -> Act {
    let c = dy.c;
    let mut dx = Act::zeros(dy.h / 2, dy.w / 2, c);
    for oy in 0..dy.h {
        for ox in 0..dy.w {
            let src = (oy * dy.w + ox) * c;
            let dst = ((oy / 2) * dx.w + ox / 2) * c;
            add_into(&mut dx.data[dst..dst + c], &dy.data[src..src + c]);
        }
    }
    dx
}

/// `[a | b]` along channels (same height and width).
pub(crate) fn concat(a: &Act, b: &Act) -> Act {
    let c = a.c + b.c;
    let mut data = Vec::with_capacity(a.pixels() * c);
    for (pa, pb) in a.data.chunks_exact(a.c).zip(b.data.chunks_exact(b.c)) {
        data.extend_from_slice(pa);
        data.extend_from_slice(pb);
    }
    Act {
        h: a.h,
        w: a.w,
        c,
        data,
    }
}

/// The first `c` channels of `x`'s gradient, and the rest.
pub(crate) fn split(dx: &Act, c: usize) -> (Act, Act) {
    assert!(c > 0 && c < dx.c, "split of {} channels at {c}", dx.c);
    let n = dx.pixels();
    let (mut a, mut b) = (
        Vec::with_capacity(n * c),
        Vec::with_capacity(n * (dx.c - c)),
    );
    for src in dx.data.chunks_exact(dx.c) {
        a.extend_from_slice(&src[..c]);
        b.extend_from_slice(&src[c..]);
    }
    let act = |c: usize, data: Vec<f32>| Act {
        h: dx.h,
        w: dx.w,
        c,
        data,
    };
    (act(c, a), act(dx.c - c, b))
}
