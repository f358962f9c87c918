//! Winograd F(2x2, 3x3) for the deployment path's 3x3 stride-1 convolutions.
//!
//! Why: those convolutions are about two thirds of a match-network frame's multiply-adds
//! (113 of 175 M at 128 x 256), and at 16..64 channels the im2col GEMM they ran as also paid
//! nine short copies per output pixel. F(2x2, 3x3) computes a 2 x 2 block of outputs from a
//! 4 x 4 block of inputs with 16 products per (input, output) channel pair instead of 36, so
//! the GEMM work drops 2.25x and no im2col is built; the transforms are additions over a
//! pixel's contiguous channels. No crate offers a channels-last Winograd on top of `gemm`.
//!
//! Layout (Lavin & Gray, "Fast Algorithms for Convolutional Neural Networks", 2016):
//! `Y = Aᵀ [(G g Gᵀ) ⊙ (Bᵀ d B)] A` per channel pair, summed over input channels. The
//! transformed weights are `u: [16, ci, co]`; a chunk of `T` tiles has its transformed inputs
//! in `v: [T, 16, ci]` and the 16 products in `m: [T, 16, co]`, so the 16 GEMMs
//! `m[:, k, :] = v[:, k, :] · u[k]` read and write strided rows and each tile's values stay
//! contiguous for its transforms.

use std::cell::RefCell;

use gemm::Parallelism;
use multiversion::multiversion;
use rayon::prelude::*;

use super::conv::{epilogue, Post};

thread_local! {
    /// Per-thread scratch for a chunk's transformed inputs, products and row transforms.
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// The transformed weights of one 3x3 stride-1 convolution.
#[derive(Debug, Clone)]
pub(crate) struct Winograd {
    ci: usize,
    co: usize,
    /// `[16, ci, co]`: `G g Gᵀ` for every channel pair, flattened row-major over the 4 x 4.
    u: Vec<f32>,
}

/// `G` of F(2, 3).
const G: [[f64; 3]; 4] = [
    [1.0, 0.0, 0.0],
    [0.5, 0.5, 0.5],
    [0.5, -0.5, 0.5],
    [0.0, 0.0, 1.0],
];

impl Winograd {
    /// From the GEMM layout of [`super::conv::Conv`]: `w: [(ky, kx, ci), co]`.
    pub fn new(w: &[f32], ci: usize, co: usize) -> Self {
        assert_eq!(w.len(), 9 * ci * co, "3x3 weights");
        let mut u = vec![0.0f32; 16 * ci * co];
        for c in 0..ci {
            for o in 0..co {
                let g = |ky: usize, kx: usize| f64::from(w[((ky * 3 + kx) * ci + c) * co + o]);
                // G g Gᵀ in f64, rounded once: the products then carry no extra weight error.
                for i in 0..4 {
                    for j in 0..4 {
                        let mut s = 0.0;
                        for (ky, gi) in G[i].iter().enumerate() {
                            for (kx, gj) in G[j].iter().enumerate() {
                                s += gi * g(ky, kx) * gj;
                            }
                        }
                        u[((i * 4 + j) * ci + c) * co + o] = s as f32;
                    }
                }
            }
        }
        Winograd { ci, co, u }
    }

    /// Multiplies output channel `o` by `scale[o]` (the transform is linear in the weights).
    pub fn scale_outputs(&mut self, scale: &[f32]) {
        for row in self.u.chunks_exact_mut(self.co) {
            row.iter_mut().zip(scale).for_each(|(v, s)| *v *= s);
        }
    }

    /// `x: [h, w, ci]` into `out: [h, w, co]` (padding 1), then `bias` and `post` per pixel;
    /// on the current rayon pool of `threads` threads.
    #[allow(clippy::too_many_arguments)]
    pub fn forward(
        &self,
        x: &[f32],
        h: usize,
        w: usize,
        out: &mut [f32],
        bias: &[f32],
        post: Post<'_>,
        threads: usize,
    ) {
        let (ci, co) = (self.ci, self.co);
        assert!(x.len() >= h * w * ci && out.len() >= h * w * co);
        if h == 0 || w == 0 {
            return;
        }
        let out = &mut out[..h * w * co];
        let (th, tw) = (h.div_ceil(2), w.div_ceil(2));
        // About 256 KB of transformed inputs and products per chunk, in whole tile rows; at
        // least 4 chunks per thread so that uneven progress (a shared machine) balances out.
        let tiles = (4096 / (ci + co)).max(16);
        let mut rows = (tiles / tw).clamp(1, th);
        if threads > 1 {
            rows = rows.min(th.div_ceil(4 * threads)).max(1);
        }
        let n_chunks = th.div_ceil(rows);
        let run = |i: usize, o: &mut [f32], par: Parallelism| {
            let r0 = i * rows;
            let r1 = (r0 + rows).min(th);
            SCRATCH.with(|cell| self.run_chunk(x, h, w, r0, r1, o, &mut cell.borrow_mut(), par));
            epilogue(o, co, bias, post);
        };
        let chunk_len = 2 * rows * w * co;
        if threads <= 1 {
            out.chunks_mut(chunk_len)
                .enumerate()
                .for_each(|(i, o)| run(i, o, Parallelism::None));
        } else if n_chunks >= 2 * threads {
            out.par_chunks_mut(chunk_len)
                .enumerate()
                .for_each(|(i, o)| run(i, o, Parallelism::None));
        } else {
            // Few pixels, many channels: one chunk whose 16 GEMMs run in parallel. Its buffer
            // is its own, not the thread's scratch: while this thread waits for the GEMMs,
            // rayon may hand it other work that uses the scratch.
            let mut buf = Vec::new();
            self.run_chunk(x, h, w, 0, th, out, &mut buf, Parallelism::Rayon(threads));
            epilogue(out, co, bias, post);
        }
    }

    /// Tile rows `r0..r1` (output rows `2 r0 .. min(2 r1, h)`) into `out`, without bias;
    /// `buf` is scratch. With `Parallelism::Rayon`, the 16 GEMMs are spread over the pool.
    #[allow(clippy::too_many_arguments)]
    fn run_chunk(
        &self,
        x: &[f32],
        h: usize,
        w: usize,
        r0: usize,
        r1: usize,
        out: &mut [f32],
        buf: &mut Vec<f32>,
        par: Parallelism,
    ) {
        let (ci, co) = (self.ci, self.co);
        let tw = w.div_ceil(2);
        let t = (r1 - r0) * tw;
        // One row transform per input column and tile row: columns -1..=w of the tile's
        // four input rows, shared by the two tiles each column belongs to.
        let cols = 2 * tw + 2;
        let (nv, nm, nr) = (t * 16 * ci, t * 16 * co, (cols * 4 * ci).max(8 * co));
        if buf.len() < nv + nm + nr + ci {
            buf.resize(nv + nm + nr + ci, 0.0);
        }
        let (v, rest) = buf.split_at_mut(nv);
        let (m, rest) = rest.split_at_mut(nm);
        let (rt, zero) = rest.split_at_mut(nr);
        let zero = &mut zero[..ci];
        zero.fill(0.0);
        for ty in r0..r1 {
            let vrow = &mut v[(ty - r0) * tw * 16 * ci..][..tw * 16 * ci];
            input_row(x, h, w, ci, 2 * ty as isize - 1, cols, zero, rt, vrow);
        }
        let v: &[f32] = v;
        // Product `k` writes columns `k co .. (k + 1) co` of every tile's row of `m`: disjoint
        // across `k` but interleaved, so when the products run in parallel the rows are shared
        // by pointer.
        struct Rows(*mut f32);
        // SAFETY: the pointer is only used for the disjoint writes described above, while `m`
        // is borrowed by this call.
        unsafe impl Sync for Rows {}
        let rows = Rows(m.as_mut_ptr());
        assert!(v.len() >= t * 16 * ci && m.len() >= t * 16 * co);
        assert!(self.u.len() >= 16 * ci * co);
        let product = |k: usize| {
            let rows = &rows;
            // SAFETY: dst element (j, o) is `m[(j * 16 + k) * co + o]` (j < t, o < co), lhs
            // (j, c) is `v[(j * 16 + k) * ci + c]`, rhs (c, o) is `u[(k * ci + c) * co + o]`:
            // inside the slices (asserted), and no other `k` writes the same elements.
            unsafe {
                gemm::gemm(
                    t,
                    co,
                    ci,
                    rows.0.add(k * co),
                    1,
                    (16 * co) as isize,
                    false,
                    v.as_ptr().add(k * ci),
                    1,
                    (16 * ci) as isize,
                    self.u.as_ptr().add(k * ci * co),
                    1,
                    co as isize,
                    1.0,
                    1.0,
                    false,
                    false,
                    false,
                    Parallelism::None,
                );
            }
        };
        match par {
            Parallelism::None => (0..16).for_each(product),
            _ => (0..16).into_par_iter().for_each(product),
        }
        output_rows(m, co, h, w, r0, r1, &mut rt[..8 * co], out);
    }
}

/// The input transforms of one tile row (tiles `[tw, 16, ci]` into `vrow`; `zero` is `ci`
/// zeros, the padding), with the common channel counts as constants ([`specialise!`]).
#[multiversion(targets("x86_64+avx2+fma"))]
#[allow(clippy::too_many_arguments)]
fn input_row(
    x: &[f32],
    h: usize,
    w: usize,
    ci: usize,
    y0: isize,
    cols: usize,
    zero: &[f32],
    rt: &mut [f32],
    vrow: &mut [f32],
) {
    specialise!(ci in [8, 16, 32, 64] => {
        row_transform(x, h, w, ci, y0, cols, zero, rt);
        for (tx, vt) in vrow.chunks_exact_mut(16 * ci).enumerate() {
            column_transform(rt, ci, cols, 2 * tx, vt);
        }
    })
}

/// The output transforms of tile rows `r0..r1` (`m: [tiles, 16, co]`) into `out`, which starts
/// at output row `2 r0`; `s` is scratch of `8 co`. Common channel counts as constants.
#[multiversion(targets("x86_64+avx2+fma"))]
#[allow(clippy::too_many_arguments)]
fn output_rows(
    m: &[f32],
    co: usize,
    h: usize,
    w: usize,
    r0: usize,
    r1: usize,
    s: &mut [f32],
    out: &mut [f32],
) {
    let tw = w.div_ceil(2);
    specialise!(co in [8, 16, 32, 64] => {
        for ty in r0..r1 {
            for tx in 0..tw {
                let mt = &m[((ty - r0) * tw + tx) * 16 * co..][..16 * co];
                output_tile(mt, co, h, w, 2 * ty, 2 * tx, 2 * r0, s, out);
            }
        }
    })
}

/// `c = a - b`, `c = a + b` over a pixel's channels (vectorised by the compiler).
#[inline(always)]
fn sub(a: &[f32], b: &[f32], c: &mut [f32]) {
    c.iter_mut()
        .zip(a)
        .zip(b)
        .for_each(|((c, a), b)| *c = a - b);
}

#[inline(always)]
fn add(a: &[f32], b: &[f32], c: &mut [f32]) {
    c.iter_mut()
        .zip(a)
        .zip(b)
        .for_each(|((c, a), b)| *c = a + b);
}

/// `Bᵀ d` down the four input rows `y0..y0 + 4` for every input column `-1..cols - 1`:
/// `rt[col, i, ci]` with `Bᵀ = [[1, 0, -1, 0], [0, 1, 1, 0], [0, -1, 1, 0], [0, 1, 0, -1]]`;
/// rows and columns outside the image read `zero` (the padding).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn row_transform(
    x: &[f32],
    h: usize,
    w: usize,
    ci: usize,
    y0: isize,
    cols: usize,
    zero: &[f32],
    rt: &mut [f32],
) {
    let z = &zero[..ci];
    let px = |y: isize, xx: isize| -> &[f32] {
        if y < 0 || xx < 0 || y >= h as isize || xx >= w as isize {
            z
        } else {
            let at = (y as usize * w + xx as usize) * ci;
            &x[at..at + ci]
        }
    };
    for (col, dst) in rt.chunks_exact_mut(4 * ci).take(cols).enumerate() {
        let xx = col as isize - 1;
        let d = [px(y0, xx), px(y0 + 1, xx), px(y0 + 2, xx), px(y0 + 3, xx)];
        let (t0, rest) = dst.split_at_mut(ci);
        let (t1, rest) = rest.split_at_mut(ci);
        let (t2, t3) = rest.split_at_mut(ci);
        sub(d[0], d[2], t0);
        add(d[1], d[2], t1);
        sub(d[2], d[1], t2);
        sub(d[1], d[3], t3);
    }
}

/// `(Bᵀ d) B` of the tile whose input columns start at row-transform column `c0`, into
/// `vt: [16, ci]` (row-major over the 4 x 4).
#[inline(always)]
fn column_transform(rt: &[f32], ci: usize, cols: usize, c0: usize, vt: &mut [f32]) {
    debug_assert!(c0 + 4 <= cols);
    let at = |col: usize, i: usize| &rt[(col * 4 + i) * ci..][..ci];
    for (i, vi) in vt.chunks_exact_mut(4 * ci).enumerate() {
        let (v0, rest) = vi.split_at_mut(ci);
        let (v1, rest) = rest.split_at_mut(ci);
        let (v2, v3) = rest.split_at_mut(ci);
        let (t0, t1, t2, t3) = (at(c0, i), at(c0 + 1, i), at(c0 + 2, i), at(c0 + 3, i));
        sub(t0, t2, v0);
        add(t1, t2, v1);
        sub(t2, t1, v2);
        sub(t1, t3, v3);
    }
}

/// `Aᵀ m A` of one tile (`m: [16, co]`), written to output pixels `(oy..oy + 2, ox..ox + 2)`
/// that lie inside the `h x w` output; `out` starts at output row `y0`. With
/// `Aᵀ = [[1, 1, 1, 0], [0, 1, -1, -1]]`; `s` is scratch of `8 co` for `Aᵀ m`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn output_tile(
    mt: &[f32],
    co: usize,
    h: usize,
    w: usize,
    oy: usize,
    ox: usize,
    y0: usize,
    s: &mut [f32],
    out: &mut [f32],
) {
    let s = &mut s[..8 * co];
    let row = |i: usize, j: usize| &mt[(i * 4 + j) * co..][..co];
    for j in 0..4 {
        let (m0, m1, m2, m3) = (row(0, j), row(1, j), row(2, j), row(3, j));
        let (s0, s1) = s.split_at_mut(4 * co);
        let s0 = &mut s0[j * co..(j + 1) * co];
        let s1 = &mut s1[j * co..(j + 1) * co];
        for c in 0..co {
            s0[c] = m0[c] + m1[c] + m2[c];
            s1[c] = m1[c] - m2[c] - m3[c];
        }
    }
    for a in 0..2 {
        let y = oy + a;
        if y >= h {
            break;
        }
        let sa = &s[a * 4 * co..(a + 1) * 4 * co];
        let (q0, q1, q2, q3) = (
            &sa[..co],
            &sa[co..2 * co],
            &sa[2 * co..3 * co],
            &sa[3 * co..4 * co],
        );
        let base = ((y - y0) * w + ox) * co;
        let d0 = &mut out[base..base + co];
        for c in 0..co {
            d0[c] = q0[c] + q1[c] + q2[c];
        }
        if ox + 1 < w {
            let d1 = &mut out[base + co..base + 2 * co];
            for c in 0..co {
                d1[c] = q1[c] - q2[c] - q3[c];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::conv::tests::{direct_conv, uniform};
    use super::super::conv::Conv;
    use super::*;

    /// Against a direct f64 convolution and the im2col path, on odd and even sizes, channel
    /// counts on and off the SIMD width, 1 and 2 threads, every epilogue.
    #[test]
    fn winograd_matches_the_direct_convolution() {
        let mut next = uniform(0x9e37_79b9, -1.0, 1.0);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        for (h, w, ci, co) in [
            (1, 1, 3, 2),
            (5, 7, 16, 16),
            (8, 9, 32, 17),
            (12, 40, 64, 64),
            (33, 6, 70, 8),
        ] {
            let shape = [co, ci, 3, 3];
            let wt: Vec<f32> = (0..co * ci * 9).map(|_| next() * 0.3).collect();
            let b: Vec<f32> = (0..co).map(|_| next()).collect();
            let conv = Conv::from_burn(&wt, &shape, Some(&b), 1);
            let x: Vec<f32> = (0..h * w * ci).map(|_| next()).collect();
            let want = direct_conv(&x, h, w, &conv);
            let wino = Winograd::new(&conv.w, ci, co);
            let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for threads in [1, 2] {
                let mut got = vec![f32::NAN; h * w * co];
                pool.install(|| wino.forward(&x, h, w, &mut got, &conv.b, Post::Linear, threads));
                let err = got
                    .iter()
                    .zip(&want)
                    .fold(0.0f64, |m, (g, r)| m.max((f64::from(*g) - r).abs()));
                assert!(
                    err <= 1e-5 * scale,
                    "{h}x{w} {ci}->{co} t{threads}: {err} of {scale}"
                );
            }
            let gamma: Vec<f32> = (0..co).map(|_| next()).collect();
            let beta: Vec<f32> = (0..co).map(|_| next()).collect();
            for post in [Post::Relu, Post::NormRelu(&gamma, &beta)] {
                let mut reference = vec![0.0; h * w * co];
                conv.forward(&x, h, w, &mut reference, post, 1);
                let mut got = vec![f32::NAN; h * w * co];
                wino.forward(&x, h, w, &mut got, &conv.b, post, 1);
                let err = got
                    .iter()
                    .zip(&reference)
                    .fold(0.0f32, |m, (g, r)| m.max((g - r).abs()));
                assert!(err <= 1e-4, "{h}x{w} {ci}->{co} {post:?}: {err}");
            }
        }
    }

    /// Folding an output scale into the transformed weights is folding it into the weights.
    #[test]
    fn scaled_outputs_are_scaled_weights() {
        let mut next = uniform(0x1234_5679, -1.0, 1.0);
        let (ci, co) = (4, 5);
        let shape = [co, ci, 3, 3];
        let wt: Vec<f32> = (0..co * ci * 9).map(|_| next()).collect();
        let mut conv = Conv::from_burn(&wt, &shape, None, 1);
        let scale: Vec<f32> = (0..co).map(|_| next()).collect();
        let mut a = Winograd::new(&conv.w, ci, co);
        a.scale_outputs(&scale);
        conv.fold_affine(&scale, &vec![0.0; co]);
        let b = Winograd::new(&conv.w, ci, co);
        for (x, y) in a.u.iter().zip(&b.u) {
            assert!((x - y).abs() <= 1e-6 * (1.0 + y.abs()), "{x} vs {y}");
        }
    }
}
