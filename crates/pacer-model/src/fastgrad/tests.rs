//! The training path against burn's autodiff: each kernel alone, then whole steps.

use burn::module::{Module, Param};
use burn::tensor::Distribution;

use super::bridge::{conv_of, convt_of};
use super::segments::Unit;
use super::*;
use crate::blocks::{conv1x1, conv3x3, up2x2, ConvNormAct};
use crate::matchnet::MatchConfig;

fn ad() -> Device {
    let dev = Device::flex().autodiff();
    dev.seed(11);
    dev
}

fn rand<const D: usize>(shape: [usize; D], dev: &Device) -> Tensor<D> {
    Tensor::random(shape, Distribution::Uniform(-1.0, 1.0), dev)
}

/// Largest `|a - b|` over the largest `|b|` (1 when `b` is all zeros).
fn rel(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-12);
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max)
        / scale
}

fn chw_of(act: &Act) -> Vec<f32> {
    let mut out = vec![0.0; act.data.len()];
    act.write_chw(&mut out);
    out
}

/// Forward and backward of one convolution against burn's, with the upstream gradient `r`.
fn check_conv(ci: usize, co: usize, k: usize, stride: usize, h: usize, w: usize) {
    let dev = ad();
    let m = if k == 3 {
        conv3x3(ci, co, stride, true, &dev)
    } else {
        conv1x1(ci, co, &dev)
    };
    let x = rand([1, ci, h, w], &dev).require_grad();
    let y = m.forward(x.clone());
    let r = rand(y.dims(), &dev);
    let grads = (y.clone() * r.clone()).sum().backward();

    let conv = conv_of(&m).unwrap();
    let xa = Act::from_chw(&values(x.clone()).unwrap(), ci, h, w);
    let col = &mut Vec::new();
    let ya = conv.forward_act(&xa, col);
    assert!(
        rel(&chw_of(&ya), &values(y.clone()).unwrap()) < 1e-5,
        "forward k{k} s{stride}"
    );
    let [_, _, ho, wo] = y.dims();
    let ra = Act::from_chw(&values(r).unwrap(), co, ho, wo);
    let mut g = conv.zero_grad();
    let dx = conv.backward(&xa, &ra, &mut g, true, col).unwrap();
    let want_w = values(m.weight.val().grad(&grads).unwrap()).unwrap();
    let want_b = values(m.bias.as_ref().unwrap().val().grad(&grads).unwrap()).unwrap();
    let want_x = values(x.grad(&grads).unwrap()).unwrap();
    assert!(
        rel(&conv.weight_to_burn(&g.w), &want_w) < 1e-5,
        "dW k{k} s{stride}"
    );
    assert!(rel(&g.b, &want_b) < 1e-5, "db k{k} s{stride}");
    assert!(rel(&chw_of(&dx), &want_x) < 1e-5, "dx k{k} s{stride}");
}

#[test]
fn convolutions_match_burn_forward_and_backward() {
    check_conv(3, 5, 3, 2, 8, 12);
    check_conv(4, 6, 3, 1, 7, 5);
    check_conv(6, 3, 3, 2, 9, 6); // odd height: the last row's window leaves the image
    check_conv(5, 4, 1, 1, 6, 4);
    // Several im2col chunks (227 and 455 output pixels per chunk), the last one partial.
    check_conv(32, 8, 3, 1, 20, 24);
    check_conv(16, 8, 3, 2, 48, 41);
}

#[test]
fn transposed_convolution_matches_burn_forward_and_backward() {
    let dev = ad();
    let (ci, co, h, w) = (5, 3, 4, 6);
    let m = up2x2(ci, co, &dev);
    let x = rand([1, ci, h, w], &dev).require_grad();
    let y = m.forward(x.clone());
    let r = rand(y.dims(), &dev);
    let grads = (y.clone() * r.clone()).sum().backward();

    let up = convt_of(&m).unwrap();
    let xa = Act::from_chw(&values(x.clone()).unwrap(), ci, h, w);
    let z = &mut Vec::new();
    let ya = up.forward_act(&xa, z);
    assert!(rel(&chw_of(&ya), &values(y).unwrap()) < 1e-5);
    let ra = Act::from_chw(&values(r).unwrap(), co, 2 * h, 2 * w);
    let mut g = up.zero_grad();
    let dx = up.backward(&xa, &ra, &mut g, z);
    let want_w = values(m.weight.val().grad(&grads).unwrap()).unwrap();
    let want_b = values(m.bias.as_ref().unwrap().val().grad(&grads).unwrap()).unwrap();
    assert!(rel(&up.weight_to_burn(&g.w), &want_w) < 1e-5);
    assert!(rel(&g.b, &want_b) < 1e-5);
    assert!(rel(&chw_of(&dx), &values(x.grad(&grads).unwrap()).unwrap()) < 1e-5);
}

#[test]
fn conv_norm_relu_unit_matches_burn_forward_and_backward() {
    let dev = ad();
    let (ci, co, h, w) = (4, 6, 6, 8);
    let mut m = ConvNormAct::new(ci, co, 1, &dev);
    // Non-trivial affine, so that the ReLU cuts and gamma / beta get gradients of both signs.
    m.norm.gamma = Param::from_tensor(rand([co], &dev));
    m.norm.beta = Param::from_tensor(rand([co], &dev).mul_scalar(0.5));
    let x = rand([2, ci, h, w], &dev).require_grad();
    let y = m.forward(x.clone());
    let r = rand(y.dims(), &dev);
    let grads = (y.clone() * r.clone()).sum().backward();

    let unit = Unit::of(&m).unwrap();
    let (xs, ys, rs) = (
        values(x.clone()).unwrap(),
        values(y).unwrap(),
        values(r).unwrap(),
    );
    let mut g = unit.zero_grad();
    let mut dxs = Vec::new();
    let col = &mut Vec::new();
    for s in 0..2 {
        let per =
            |v: &[f32], c: usize| Act::from_chw(&v[s * c * h * w..(s + 1) * c * h * w], c, h, w);
        let xa = per(&xs, ci);
        let o = unit.forward_act(&xa, col);
        assert!(rel(&chw_of(&o.out), &ys[s * co * h * w..(s + 1) * co * h * w]) < 1e-5);
        let dx = unit
            .backward(&xa, &o, per(&rs, co), &mut g, true, col)
            .unwrap();
        dxs.extend(chw_of(&dx));
    }
    let want = |p: &Param<Tensor<1>>| values(p.val().grad(&grads).unwrap()).unwrap();
    assert!(rel(&g.gamma, &want(&m.norm.gamma)) < 1e-5);
    assert!(rel(&g.beta, &want(&m.norm.beta)) < 1e-5);
    assert!(rel(&dxs, &values(x.grad(&grads).unwrap()).unwrap()) < 1e-4);
}

/// Every parameter's gradient, by name, from a `GradientsParams` of `net`.
fn named_grads(net: &PrefMatchNet, grads: &GradientsParams) -> Vec<(String, Vec<f32>)> {
    struct Collect<'a> {
        grads: &'a GradientsParams,
        path: Vec<String>,
        out: Vec<(String, Vec<f32>)>,
    }
    impl burn::module::ModuleVisitor for Collect<'_> {
        fn enter_module(&mut self, name: &str, _: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _: &str, _: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let g = self
                .grads
                .get::<D>(param.id)
                .unwrap_or_else(|| panic!("no gradient for {}", self.path.join(".")));
            self.out.push((self.path.join("."), values(g).unwrap()));
        }
    }
    let mut c = Collect {
        grads,
        path: Vec::new(),
        out: Vec::new(),
    };
    net.visit(&mut c);
    c.out
}

fn soft_bce(out: Tensor<4>, target: Tensor<4>, mask: Tensor<4>) -> Tensor<1> {
    crate::soft_bce_with_logits(out, target, mask)
}

/// One whole step's loss and gradients, burn alone against this module, on `cfg`.
fn check_network(cfg: MatchConfig, b: usize, p: usize, hw: [usize; 2], patch: usize) {
    let dev = ad();
    let mut net = cfg.init(&dev).unwrap();
    // Random norms' affines everywhere, as after some training (identity affines hide
    // mistakes in the gamma / beta paths).
    struct Perturb<'a>(&'a Device);
    impl burn::module::ModuleMapper for Perturb<'_> {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let dev = self.0;
            param.map(|t| {
                let noise = Tensor::random(t.dims(), Distribution::Uniform(-0.3, 0.3), dev);
                // A fresh leaf (a sum is not one) that requires gradients again.
                Tensor::from_data((t + noise).into_data(), dev).require_grad()
            })
        }
    }
    net = net.map(&mut Perturb(&dev));
    let [h, w] = hw;
    let bev = rand([b, 3, h, w], &dev).add_scalar(1.0).div_scalar(2.0);
    let mut mask_vals = vec![1.0f32; b * h * w];
    for v in mask_vals.iter_mut().step_by(7) {
        *v = 0.0;
    }
    let mask = Tensor::<4>::from_data(TensorData::new(mask_vals, [b, 1, h, w]), &dev);
    let context = rand([b, p, 2, 3, patch, patch], &dev)
        .add_scalar(1.0)
        .div_scalar(2.0);
    let mut pm = vec![1.0f32; b * p];
    if p > 1 {
        pm[b * p - 1] = 0.0; // a padding slot in the last sample
    }
    let pair_mask = Tensor::<2>::from_data(TensorData::new(pm, [b, p]), &dev);
    let target = rand([b, 1, h, w], &dev).add_scalar(1.0).div_scalar(2.0);
    let input = ModelInput {
        bev,
        mask,
        context,
        pair_mask,
    };

    let out = net.forward(
        input.bev.clone(),
        input.mask.clone(),
        input.context.clone(),
        input.pair_mask.clone(),
    );
    let loss_ref = soft_bce(out, target.clone(), input.mask.clone());
    let want_loss = values(loss_ref.clone()).unwrap()[0];
    let want = GradientsParams::from_grads(loss_ref.backward(), &net);

    let (loss, got) = match_gradients(&net, &input, |out| {
        soft_bce(out, target.clone(), input.mask.clone())
    })
    .unwrap();
    let got_loss = values(loss).unwrap()[0];
    assert!(
        (got_loss - want_loss).abs() <= 1e-5 * want_loss.abs().max(1.0),
        "loss {got_loss} vs {want_loss}"
    );
    let (want, got) = (named_grads(&net, &want), named_grads(&net, &got));
    assert_eq!(want.len(), got.len());
    let max_abs = |v: &[f32]| v.iter().fold(0.0f32, |m, x| m.max(x.abs()));
    let global = want.iter().map(|(_, w)| max_abs(w)).fold(0.0f32, f32::max);
    assert!(global > 0.0);
    for ((name, w), (_, g)) in want.iter().zip(&got) {
        // Relative to the parameter's largest gradient, but not below a thousandth of the
        // network's: some gradients are zero in exact arithmetic (a key bias shifts every
        // score of a query alike, which the softmax cancels) and both sides hold rounding.
        let scale = max_abs(w).max(1e-3 * global);
        let err = w
            .iter()
            .zip(g)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(
            err <= 1e-4 * scale,
            "{name}: error {err:e}, scale {scale:e}"
        );
    }
}

#[test]
fn whole_step_gradients_match_burn_for_every_parameter() {
    // Widths where every norm has enough channels not to saturate; one padding pair.
    let cfg = MatchConfig {
        dec_width: 8,
        ..MatchConfig::tiny()
    };
    check_network(cfg, 2, 2, [32, 40], 16);
}

#[test]
fn whole_step_gradients_match_burn_with_the_context_prior_and_two_token_layers() {
    let cfg = MatchConfig {
        enc_width: 4,
        embed_dim: 8,
        heads: 2,
        token_layers: 2,
        dec_width: 6,
        context_prior: true,
    };
    check_network(cfg, 3, 3, [24, 32], 8);
}
