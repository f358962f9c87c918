//! The pairs readout: costs of the terrains a context names taken from the pairs themselves.
//!
//! The network's own output blends what a pixel looks like with what the context says, and
//! measured on the benchmark it leans on the look (an appearance prior learnt from realistic
//! orderings) where it should follow the context. This readout gives the network one job
//! only for the terrains the context names: deciding which context patch a pixel matches.
//! Each patch costs its terrain's implied cost, its mean place in the orderings that agree
//! with the pairs ([`pacer_core::implied`]). With `a_j` the cross-attention weights of the
//! match network on the context's patches (mean over heads) and `a_null` the weight on its
//! null token, two readouts are built on that:
//!
//! - [`Readout::Pairs`]: `cost(pixel) = sum_j a_j c_j + a_null * network(pixel)`; where no
//!   patch matches, the network's own cost.
//! - [`Readout::Posterior`]: the context oracle's mixture, below.
//!
//! The attention lives at 1/4 resolution; its terms are upsampled bilinearly to the costmap's
//! pixels.
//!
//! Under the pairs alone a pixel costs `pairs(pixel) = sum_j a_j c_j + a_null * 0.5`: where no
//! patch matches, the pixel is a terrain the context does not name, whose mean place among
//! equally likely orderings is the middle.
//! The context oracle's prior has a second part besides the equally likely orderings: fixed
//! families (the realistic ordering and its inversion), which the network has learnt from
//! appearance. Its counterpart here is the network's own reading: the readout asks the
//! network for the cost of each context patch (a view tiled from the patch), and if those
//! costs put every pair in the context's order, the network's reading is a family the pairs
//! agree with. The posterior weight of that family against the uniform part, with the prior
//! weight [`NETWORK_PRIOR`] each, is the readout's *trust*:
//!
//! `cost(pixel) = trust * network(pixel) + (1 - trust) * pairs(pixel)`
//!
//! `trust = 0` when the network puts any pair the wrong way round. In both readouts a pixel
//! fully matched to a patch then costs exactly that patch's implied cost: the network cannot
//! override the order of the terrains the context names.

use pacer_core::implied::{agreeing_share, implied_costs, ContextGraph};
use pacer_core::PreferenceContext;
use serde::{Deserialize, Serialize};

/// How terrain costs are read out of a match network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Readout {
    /// The network's output as trained.
    #[default]
    Network,
    /// Named terrains cost what the pairs imply, unmatched pixels the network's cost; the
    /// network decides which patch a pixel matches (see the module docs).
    Pairs,
    /// Like `pairs` with unmatched pixels at the middle, mixed with the network's own costs
    /// by the trust the pairs give its reading (see the module docs).
    Posterior,
}

impl Readout {
    /// Suffix of a model's row name in the benchmark (`pacer:default+pairs`).
    pub fn suffix(self) -> &'static str {
        match self {
            Readout::Network => "",
            Readout::Pairs => "+pairs",
            Readout::Posterior => "+posterior",
        }
    }

    /// Whether it reads the attention (and the context's implied costs).
    pub fn reads_attention(self) -> bool {
        self != Readout::Network
    }
}

/// Terrains a world is taken to hold besides those a context names: the campus worlds the
/// networks are trained on hold up to nine classes. It sets the scale of the implied costs
/// (with one pair `a > b` among nine terrains, `a` costs 7/24 and `b` 17/24: the mean places
/// of two of nine; alone, 0 and 1).
pub const ASSUMED_TERRAINS: usize = 9;

/// The implied cost of every patch of `ctx` in token order (`[P, 2]`: pair `k`'s preferred
/// patch, then its other one), patches grouped into terrains by their names.
pub fn token_costs(ctx: &PreferenceContext) -> Vec<f32> {
    graph_token_costs(&ContextGraph::of(ctx))
}

/// [`token_costs`] of a context's graph.
fn graph_token_costs(graph: &ContextGraph) -> Vec<f32> {
    let costs = implied_costs(graph, unnamed(graph));
    graph.patch_terrain.iter().map(|&t| costs[t]).collect()
}

/// Terrains the world is taken to hold besides those `graph` names.
fn unnamed(graph: &ContextGraph) -> usize {
    ASSUMED_TERRAINS.saturating_sub(graph.terrains)
}

/// What [`Readout::Posterior`] needs of a context: [`token_costs`] and the [`trust`] in the
/// network, given the network's cost of each patch in token order.
pub fn context_readout(ctx: &PreferenceContext, patch_costs: &[f32]) -> (Vec<f32>, f32) {
    let graph = ContextGraph::of(ctx);
    let agree = agreeing_share(&graph, unnamed(&graph));
    (graph_token_costs(&graph), trust(&graph, patch_costs, agree))
}

/// A `h x w` view tiled from `patch` by mirroring (no seams), as the network sees a terrain
/// that fills the view.
pub fn tile_patch(patch: &image::RgbImage, h: usize, w: usize) -> image::RgbImage {
    let (pw, ph) = (patch.width() as usize, patch.height() as usize);
    let fold = |i: usize, n: usize| {
        let k = i % (2 * n);
        if k < n {
            k
        } else {
            2 * n - 1 - k
        }
    };
    image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
        *patch.get_pixel(fold(x as usize, pw) as u32, fold(y as usize, ph) as u32)
    })
}

/// Smallest distance of a composed cost from 0 and 1, so its logit stays finite.
const COST_EPS: f32 = 1e-6;

/// Prior weight of the network's own reading as a family of orderings, and of the equally
/// likely orderings: the phase-3 training data draws half of its orderings from fixed
/// families (realistic a third, inverted a sixth) and half uniformly.
pub const NETWORK_PRIOR: f64 = 0.5;

/// Cost of a pixel that matches no context patch under the pairs alone: the mean place of an
/// unnamed terrain among equally likely orderings.
pub const UNNAMED_COST: f32 = 0.5;

/// The readout's trust in the network (module docs): `patch_costs` are the network's costs of
/// the context's patches in token order. With `agree` the share of equally likely orderings
/// that agree with the pairs ([`pacer_core::implied::agreeing_share`]), the network's reading
/// has likelihood 1 if it orders every pair as the context does (0 otherwise) and the uniform
/// part `agree`, so the posterior weight of the network is `1 / (1 + agree)` or 0.
pub fn trust(graph: &ContextGraph, patch_costs: &[f32], agree: f64) -> f32 {
    let mut sum = vec![0.0f32; graph.terrains];
    let mut count = vec![0usize; graph.terrains];
    for (&t, &c) in graph.patch_terrain.iter().zip(patch_costs) {
        sum[t] += c;
        count[t] += 1;
    }
    let mean = |t: usize| sum[t] / count[t].max(1) as f32;
    let agrees = graph.pairs.iter().all(|&(a, b)| mean(a) < mean(b));
    if !agrees {
        return 0.0;
    }
    (NETWORK_PRIOR / (NETWORK_PRIOR + (1.0 - NETWORK_PRIOR) * agree)) as f32
}

/// How [`compose`] mixes the network with the pairs: `cost = trust * network + (1 - trust) *
/// (named + null * unnamed)`, with `unnamed` the network's cost where it is `None`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mix {
    /// Weight of the network's own cost.
    pub trust: f32,
    /// Cost of a pixel no patch matches; `None`: the network's.
    pub unnamed: Option<f32>,
}

impl Mix {
    /// [`Readout::Pairs`]: no trust, unmatched pixels at the network's cost.
    pub const PAIRS: Mix = Mix {
        trust: 0.0,
        unnamed: None,
    };

    /// [`Readout::Posterior`] with `trust`.
    pub fn posterior(trust: f32) -> Mix {
        Mix {
            trust,
            unnamed: Some(UNNAMED_COST),
        }
    }
}

/// Rewrites the logits `[h, w]` of one costmap as a readout's, mixed by `mix`, where `cells`
/// (`[h/4, w/4, 2]`) holds each 1/4-resolution cell's attention-weighted implied cost and null
/// mass, sampled bilinearly at each pixel's centre (edges clamped). Pixels whose `mask` is 0
/// keep logit 0, as the network leaves them.
pub fn compose(logits: &mut [f32], mask: &[f32], h: usize, w: usize, cells: &[f32], mix: Mix) {
    let (h4, w4) = (h / 4, w / 4);
    debug_assert_eq!(cells.len(), h4 * w4 * 2);
    let axis = |i: usize, n: usize| -> (usize, usize, f32) {
        // Pixel centre in cell coordinates: (i + 0.5) / 4 - 0.5.
        let x = ((i as f32 + 0.5) / 4.0 - 0.5).max(0.0);
        let i0 = (x.floor() as usize).min(n - 1);
        let i1 = (i0 + 1).min(n - 1);
        (i0, i1, x - i0 as f32)
    };
    let cols: Vec<(usize, usize, f32)> = (0..w).map(|x| axis(x, w4)).collect();
    for y in 0..h {
        let (r0, r1, fy) = axis(y, h4);
        for (x, &(c0, c1, fx)) in cols.iter().enumerate() {
            let i = y * w + x;
            if mask[i] == 0.0 {
                logits[i] = 0.0;
                continue;
            }
            let at = |r: usize, c: usize, k: usize| cells[(r * w4 + c) * 2 + k];
            let lerp = |k: usize| {
                let top = at(r0, c0, k) * (1.0 - fx) + at(r0, c1, k) * fx;
                let bottom = at(r1, c0, k) * (1.0 - fx) + at(r1, c1, k) * fx;
                top * (1.0 - fy) + bottom * fy
            };
            let own = 1.0 / (1.0 + (-logits[i]).exp());
            let pairs = lerp(0) + lerp(1) * mix.unnamed.unwrap_or(own);
            let cost =
                (mix.trust * own + (1.0 - mix.trust) * pairs).clamp(COST_EPS, 1.0 - COST_EPS);
            logits[i] = (cost / (1.0 - cost)).ln();
        }
    }
}

/// The cells [`compose`] reads, from attention weights `[heads, N, T]` (row-major, the null
/// token last) and the implied cost of each of the `T - 1` patch tokens: per cell the
/// mean over heads of `sum_j w_j c_j`, and of the null weight. The fast path computes the same
/// inside its fused attention; this is the reference it is tested against.
pub fn cells_from_attention(weights: &[f32], heads: usize, token_costs: &[f32]) -> Vec<f32> {
    let t = token_costs.len() + 1;
    let n = weights.len() / (heads * t);
    let mut cells = vec![0.0f32; n * 2];
    for h in 0..heads {
        for (i, cell) in cells.chunks_exact_mut(2).enumerate() {
            let row = &weights[(h * n + i) * t..][..t];
            let named: f32 = row.iter().zip(token_costs).map(|(w, c)| w * c).sum();
            cell[0] += named / heads as f32;
            cell[1] += row[t - 1] / heads as f32;
        }
    }
    cells
}

#[cfg(test)]
mod tests {
    use super::*;
    use pacer_core::context::{Patch, PreferencePair};

    fn patch(name: Option<&str>) -> Patch {
        let p = Patch::new(image::RgbImage::new(8, 8), "test");
        match name {
            Some(n) => p.with_terrain(n),
            None => p,
        }
    }

    fn ctx(pairs: &[(Option<&str>, Option<&str>)]) -> PreferenceContext {
        PreferenceContext::new(
            pairs
                .iter()
                .map(|&(a, b)| PreferencePair {
                    preferred: patch(a),
                    other: patch(b),
                })
                .collect(),
        )
        .unwrap()
    }

    #[test]
    fn token_costs_follow_the_chain_the_pairs_make() {
        // a > b, b > c among nine terrains: the chain's places are a random 3-subset of
        // 0..=8, whose order statistics have means 2.5 i - 1 (i = 1, 2, 3): 1.5, 4, 6.5 of 8.
        let c = token_costs(&ctx(&[(Some("a"), Some("b")), (Some("b"), Some("c"))]));
        let want = [1.5 / 8.0, 4.0 / 8.0, 4.0 / 8.0, 6.5 / 8.0];
        for (g, w) in c.iter().zip(want) {
            assert!((g - w).abs() < 1e-5, "{c:?}");
        }
        // Without names the two `b` patches are two terrains: the chain is broken, and both
        // pairs read as separate `x > y` among nine (mean places 7/3 and 17/3 of 8).
        let c = token_costs(&ctx(&[(Some("a"), None), (None, Some("c"))]));
        let (x, y) = (7.0 / 24.0, 17.0 / 24.0);
        for (g, w) in c.iter().zip([x, y, x, y]) {
            assert!((g - w).abs() < 1e-5, "{c:?}");
        }
    }

    fn sigmoid(x: f32) -> f32 {
        1.0 / (1.0 + (-x).exp())
    }

    #[test]
    fn compose_is_the_bilinear_mix_of_named_cost_and_the_network() {
        let (h, w) = (8, 12);
        let (h4, w4) = (2, 3);
        // Cell values: named cost and null mass vary by cell, so the interpolation shows.
        let mut cells = vec![0.0f32; h4 * w4 * 2];
        for r in 0..h4 {
            for c in 0..w4 {
                let null = 0.1 + 0.3 * c as f32 + 0.2 * r as f32;
                cells[(r * w4 + c) * 2] = (1.0 - null) * (0.2 + 0.1 * r as f32);
                cells[(r * w4 + c) * 2 + 1] = null;
            }
        }
        let own: Vec<f32> = (0..h * w).map(|i| (i as f32 * 0.37).sin()).collect();
        let mut mask = vec![1.0f32; h * w];
        mask[5] = 0.0;
        let mut logits = own.clone();
        compose(&mut logits, &mask, h, w, &cells, Mix::posterior(0.3));
        let mut pairs_logits = own.clone();
        compose(&mut pairs_logits, &mask, h, w, &cells, Mix::PAIRS);
        // Brute force: every pixel's bilinear weights written out from the pixel centre.
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if mask[i] == 0.0 {
                    assert_eq!(logits[i], 0.0);
                    continue;
                }
                let cy = ((y as f64 + 0.5) / 4.0 - 0.5).clamp(0.0, (h4 - 1) as f64);
                let cx = ((x as f64 + 0.5) / 4.0 - 0.5).clamp(0.0, (w4 - 1) as f64);
                let mut v = [0.0f64; 2];
                for r in 0..h4 {
                    for c in 0..w4 {
                        let wy = (1.0 - (cy - r as f64).abs()).max(0.0);
                        let wx = (1.0 - (cx - c as f64).abs()).max(0.0);
                        for (k, vk) in v.iter_mut().enumerate() {
                            *vk += wy * wx * f64::from(cells[(r * w4 + c) * 2 + k]);
                        }
                    }
                }
                let net = f64::from(sigmoid(own[i]));
                let want = 0.3 * net + 0.7 * (v[0] + v[1] * 0.5);
                let got = f64::from(sigmoid(logits[i]));
                assert!((got - want).abs() < 1e-5, "({y}, {x}): {got} vs {want}");
                let want = v[0] + v[1] * net;
                let got = f64::from(sigmoid(pairs_logits[i]));
                assert!(
                    (got - want).abs() < 1e-5,
                    "pairs ({y}, {x}): {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn without_trust_a_matched_pixel_costs_its_patch_and_with_full_trust_the_network() {
        let (h, w) = (4, 4);
        for mix in [Mix::posterior(0.0), Mix::PAIRS] {
            let mut logits = vec![2.0f32; 16];
            compose(&mut logits, &[1.0; 16], h, w, &[0.25, 0.0], mix);
            assert!(logits.iter().all(|&l| (sigmoid(l) - 0.25).abs() < 1e-6));
        }
        // Unmatched, no trust: the middle under the posterior readout, the network's own
        // under the pairs readout.
        let mut logits = vec![2.0f32; 16];
        compose(
            &mut logits,
            &[1.0; 16],
            h,
            w,
            &[0.0, 1.0],
            Mix::posterior(0.0),
        );
        assert!(logits.iter().all(|&l| l.abs() < 1e-5), "{logits:?}");
        let mut logits = vec![2.0f32; 16];
        compose(&mut logits, &[1.0; 16], h, w, &[0.0, 1.0], Mix::PAIRS);
        assert!(logits.iter().all(|&l| (l - 2.0).abs() < 1e-4), "{logits:?}");
        let mut logits = vec![-1.5f32; 16];
        compose(
            &mut logits,
            &[1.0; 16],
            h,
            w,
            &[0.25, 0.0],
            Mix::posterior(1.0),
        );
        assert!(logits.iter().all(|&l| (l + 1.5).abs() < 1e-4), "{logits:?}");
    }

    #[test]
    fn trust_is_the_posterior_of_an_agreeing_network_and_zero_otherwise() {
        // a > b, b > c: patches a, b, b, c.
        let g = ContextGraph::from_names(&[Some("a"), Some("b"), Some("b"), Some("c")]);
        // The network agrees (b's two patches average 0.5): weight 1 / (1 + agree).
        let t = trust(&g, &[0.1, 0.4, 0.6, 0.9], 1.0 / 6.0);
        assert!((t - 6.0 / 7.0).abs() < 1e-6, "{t}");
        // One pair the wrong way round: no trust.
        assert_eq!(trust(&g, &[0.1, 0.4, 0.6, 0.3], 1.0 / 6.0), 0.0);
        // Ties are not agreement.
        assert_eq!(trust(&g, &[0.5, 0.5, 0.5, 0.9], 1.0 / 6.0), 0.0);
    }
}
