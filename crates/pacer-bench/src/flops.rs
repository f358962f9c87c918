//! Multiply-accumulates of one forward pass, counted analytically from the layer shapes of the
//! burn networks (not of the folded fast path, which does fewer): FLOPs = 2 x MACs.

use pacer_model::{MatchConfig, ModelConfig, UnetConfig};

/// MACs of one frame, split into the BEV side (what a cached-context frame costs) and the
/// context side (patch encoder, token layers: what encoding a context costs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Macs {
    /// Per frame with the context cached.
    pub bev: f64,
    /// Per context encoding.
    pub context: f64,
}

impl Macs {
    /// Both sides.
    pub fn total(&self) -> f64 {
        self.bev + self.context
    }
}

fn conv(px: usize, ci: usize, co: usize, k: usize) -> f64 {
    (px * ci * co * k * k) as f64
}

fn encoder(c: usize, d: usize, h: usize, w: usize) -> f64 {
    let (p2, p4, p8) = (h * w / 4, h * w / 16, h * w / 64);
    conv(p2, 3, c, 3)
        + conv(p4, c, 2 * c, 3)
        + conv(p4, 2 * c, 2 * c, 3)
        + conv(p8, 2 * c, 4 * c, 3)
        + conv(p8, 4 * c, 4 * c, 3)
        + conv(p8, 4 * c, d, 1)
        + conv(p4, 2 * c, d, 1)
        + conv(p4, d, d, 3)
}

fn match_macs(m: &MatchConfig, h: usize, w: usize, pairs: usize, [ph, pw]: [usize; 2]) -> Macs {
    let (c, d, dw, heads) = (m.enc_width, m.embed_dim, m.dec_width, m.heads);
    let n = h * w / 16;
    let t = 2 * pairs + 1;
    let bev = encoder(c, d, h, w)
        + (n * d * d) as f64 // query projection
        + (2 * n * t * d) as f64 // scores and weighted values
        + (n * d * d) as f64 // output projection
        + (n * heads * t) as f64 // side evidence
        + conv(n, d, d, 3) // prior
        + conv(n, 2 * d + heads, d, 1) // matched
        + conv(n, d, dw, 2) // up1 (2x2 taps per input pixel)
        + conv(4 * n, dw + c, dw, 3) // dec1
        + conv(4 * n, dw, dw / 2, 2) // up0
        + conv(16 * n, dw / 2 + 3, dw / 2, 1) // dec0
        + conv(16 * n, dw / 2, 1, 1); // head
    let tok = 2 * pairs;
    let layer = tok * (4 * d * d + 4 * d * d) + 2 * tok * tok * d;
    let context = tok as f64 * encoder(c, d, ph, pw)
        + (m.token_layers * layer) as f64
        + (2 * tok * d * d) as f64;
    Macs { bev, context }
}

fn block(px: usize, ci: usize, co: usize) -> f64 {
    conv(px, ci, co, 3) + conv(px, co, co, 3)
}

fn unet_macs(u: &UnetConfig, h: usize, w: usize, [ph, pw]: [usize; 2]) -> Macs {
    let width = |i: usize| u.base_width << i;
    let px = |i: usize| (h >> i) * (w >> i);
    let mut bev = 0.0;
    let mut ci = 3;
    for i in 0..=u.depth {
        bev += block(px(i), ci, width(i));
        ci = width(i);
    }
    let bott = width(u.depth);
    let mut up_in = match u.fusion {
        pacer_model::Fusion::Concat => 2 * bott,
        pacer_model::Fusion::Add => bott,
    };
    for i in (0..u.depth).rev() {
        bev += conv(px(i + 1), up_in, width(i), 2);
        bev += block(px(i), 2 * width(i), width(i));
        up_in = width(i);
    }
    bev += conv(px(0), width(0), 1, 1);
    bev += ((bott + u.ctx_out()) * u.fc_dim + u.fc_dim * bott) as f64;
    let mut context = 0.0;
    let mut ci = 3 * u.n_pairs;
    let cpx = |k: usize| ((2 * ph) >> k) * (pw >> k);
    for k in 0..u.ctx_depth {
        context += block(cpx(k), ci, u.ctx_width << k);
        ci = u.ctx_width << k;
    }
    Macs { bev, context }
}

/// MACs of one frame of `cfg` on an `h x w` BEV with `pairs` pairs of `patch` patches.
pub fn macs(cfg: &ModelConfig, h: usize, w: usize, pairs: usize, patch: [usize; 2]) -> Macs {
    match cfg {
        ModelConfig::Match(m) => match_macs(m, h, w, pairs, patch),
        ModelConfig::Unet(u) => unet_macs(u, h, w, patch),
    }
}
