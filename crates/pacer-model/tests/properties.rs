//! Properties of the networks that hold for any weights: PrefMatchNet's invariance to the order
//! of the pairs and to padding, shapes for 1..8 pairs, and that a few AdamW steps on one batch
//! lower the loss of both networks (gradients reach the parameters).

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use pacer_model::{
    soft_bce_with_logits, MatchConfig, ModelConfig, ModelInput, PacerModel, RawInput, UnetConfig,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const H: usize = 64;
const W: usize = 128;
const PATCH: usize = 32;
const PAIR_LEN: usize = 2 * 3 * PATCH * PATCH;

fn uniform(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.random::<f32>()).collect()
}

/// One sample: BEV, mask, and `pairs` random pairs `[pairs, 2, 3, 32, 32]`.
struct Sample {
    bev: Vec<f32>,
    mask: Vec<f32>,
    pairs: Vec<Vec<f32>>,
}

fn sample(rng: &mut ChaCha8Rng, pairs: usize) -> Sample {
    Sample {
        bev: uniform(rng, 3 * H * W),
        mask: (0..H * W)
            .map(|_| (rng.random::<f32>() > 0.1) as u8 as f32)
            .collect(),
        pairs: (0..pairs).map(|_| uniform(rng, PAIR_LEN)).collect(),
    }
}

/// A batch of one sample whose pair slots are `slots` (`Some(i)` = pair `i`, `None` = padding
/// filled with `filler`).
fn input_with_slots(
    s: &Sample,
    slots: &[Option<usize>],
    filler: &[f32],
    dev: &Device,
) -> ModelInput {
    let mut context = Vec::new();
    let mut pair_mask = Vec::new();
    for slot in slots {
        match slot {
            Some(i) => {
                context.extend_from_slice(&s.pairs[*i]);
                pair_mask.push(1.0);
            }
            None => {
                context.extend_from_slice(filler);
                pair_mask.push(0.0);
            }
        }
    }
    ModelInput::from_raw(
        RawInput {
            batch: 1,
            n_pairs: slots.len(),
            bev_size: [H, W],
            patch_size: [PATCH, PATCH],
            bev: s.bev.clone(),
            mask: s.mask.clone(),
            context,
            pair_mask: Some(pair_mask),
        },
        dev,
    )
    .unwrap()
}

fn logits(model: &PacerModel, input: &ModelInput) -> Vec<f32> {
    model.check_input(input).unwrap();
    model
        .forward(input)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap()
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

fn match_model(dev: &Device) -> PacerModel {
    dev.seed(11);
    ModelConfig::Match(MatchConfig::default())
        .init(dev)
        .unwrap()
        .valid()
}

#[test]
fn match_is_invariant_to_pair_order_but_not_to_sides() {
    let dev = Device::flex();
    let model = match_model(&dev);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let s = sample(&mut rng, 5);
    let base = logits(
        &model,
        &input_with_slots(
            &s,
            &[Some(0), Some(1), Some(2), Some(3), Some(4)],
            &[],
            &dev,
        ),
    );
    for order in [[4, 3, 2, 1, 0], [1, 0, 3, 4, 2], [2, 4, 0, 1, 3]] {
        let slots: Vec<_> = order.iter().map(|&i| Some(i)).collect();
        let d = max_diff(
            &base,
            &logits(&model, &input_with_slots(&s, &slots, &[], &dev)),
        );
        assert!(d <= 1e-5, "order {order:?}: {d}");
    }
    // Swapping the two patches of one pair reverses that preference and must matter.
    let mut swapped = Sample {
        bev: s.bev.clone(),
        mask: s.mask.clone(),
        pairs: s.pairs.clone(),
    };
    let (top, bottom) = s.pairs[2].split_at(PAIR_LEN / 2);
    swapped.pairs[2] = [bottom, top].concat();
    let slots: Vec<_> = (0..5).map(Some).collect();
    let d = max_diff(
        &base,
        &logits(&model, &input_with_slots(&swapped, &slots, &[], &dev)),
    );
    assert!(d > 1e-3, "sides ignored: {d}");
}

#[test]
fn match_ignores_padding_pairs_wherever_they_sit() {
    let dev = Device::flex();
    let model = match_model(&dev);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let s = sample(&mut rng, 3);
    let base = logits(
        &model,
        &input_with_slots(&s, &[Some(0), Some(1), Some(2)], &[], &dev),
    );
    let garbage = uniform(&mut rng, PAIR_LEN);
    for slots in [
        vec![Some(0), Some(1), Some(2), None, None, None, None, None],
        vec![None, Some(2), None, Some(0), None, Some(1)],
        vec![Some(1), None, Some(0), Some(2)],
    ] {
        let d = max_diff(
            &base,
            &logits(&model, &input_with_slots(&s, &slots, &garbage, &dev)),
        );
        assert!(d <= 1e-5, "{slots:?}: {d}");
    }
    // The same slot unmasked does change the output.
    let extra = Sample {
        bev: s.bev.clone(),
        mask: s.mask.clone(),
        pairs: vec![
            s.pairs[0].clone(),
            s.pairs[1].clone(),
            s.pairs[2].clone(),
            garbage.clone(),
        ],
    };
    let d = max_diff(
        &base,
        &logits(
            &model,
            &input_with_slots(&extra, &[Some(0), Some(1), Some(2), Some(3)], &[], &dev),
        ),
    );
    assert!(d > 1e-4, "a real fourth pair changed nothing: {d}");
}

#[test]
fn match_takes_one_to_eight_pairs_in_one_mixed_batch() {
    let dev = Device::flex();
    let model = match_model(&dev);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let samples: Vec<Sample> = (1..=8).map(|n| sample(&mut rng, n)).collect();
    // Sample n-1 has n real pairs, padded to 8 slots.
    let mut raw = RawInput {
        batch: 8,
        n_pairs: 8,
        bev_size: [H, W],
        patch_size: [PATCH, PATCH],
        bev: Vec::new(),
        mask: Vec::new(),
        context: Vec::new(),
        pair_mask: Some(Vec::new()),
    };
    for s in &samples {
        raw.bev.extend_from_slice(&s.bev);
        raw.mask.extend_from_slice(&s.mask);
        for k in 0..8 {
            let real = k < s.pairs.len();
            raw.context
                .extend_from_slice(if real { &s.pairs[k] } else { &s.pairs[0] });
            raw.pair_mask.as_mut().unwrap().push(real as u8 as f32);
        }
    }
    let batch = ModelInput::from_raw(raw, &dev).unwrap();
    let out = logits(&model, &batch);
    assert_eq!(out.len(), 8 * H * W);
    for (i, s) in samples.iter().enumerate() {
        let slots: Vec<_> = (0..s.pairs.len()).map(Some).collect();
        let alone = logits(&model, &input_with_slots(s, &slots, &[], &dev));
        let d = max_diff(&out[i * H * W..(i + 1) * H * W], &alone);
        assert!(d <= 1e-5, "sample with {} pairs: {d}", s.pairs.len());
        // Logits are zero exactly where the mask is.
        for (l, m) in alone.iter().zip(&s.mask) {
            assert!(*m == 1.0 || *l == 0.0);
        }
    }
}

#[test]
fn unet_rejects_more_pairs_than_configured() {
    let dev = Device::flex();
    let model = ModelConfig::Unet(UnetConfig::default()).init(&dev).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let s = sample(&mut rng, 4);
    let four = input_with_slots(&s, &[Some(0), Some(1), Some(2), Some(3)], &[], &dev);
    assert!(model.check_input(&four).is_err());
    let two = input_with_slots(&s, &[Some(0), Some(1)], &[], &dev);
    assert_eq!(logits(&model, &two).len(), H * W);
}

/// A few AdamW steps on one fixed batch must lower the loss.
fn loss_drops(cfg: ModelConfig) {
    let dev = Device::flex().autodiff();
    dev.seed(5);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (b, p) = (2, 3);
    let samples: Vec<Sample> = (0..b).map(|_| sample(&mut rng, p)).collect();
    let raw = RawInput {
        batch: b,
        n_pairs: p,
        bev_size: [H, W],
        patch_size: [PATCH, PATCH],
        bev: samples.iter().flat_map(|s| s.bev.clone()).collect(),
        mask: samples.iter().flat_map(|s| s.mask.clone()).collect(),
        context: samples.iter().flat_map(|s| s.pairs.concat()).collect(),
        pair_mask: None,
    };
    let input = ModelInput::from_raw(raw, &dev).unwrap();
    // Target: cost follows the red channel, a function of the image the nets can fit.
    let target = input.bev.clone().narrow(1, 0, 1);
    let mut model = cfg.init(&dev).unwrap();
    let mut optim = AdamWConfig::new().init();
    let mut losses = Vec::new();
    for _ in 0..8 {
        let loss = soft_bce_with_logits(model.forward(&input), target.clone(), input.mask.clone());
        losses.push(loss.clone().into_scalar::<f32>());
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(3e-3, model, grads);
    }
    assert!(losses.iter().all(|l| l.is_finite()), "{losses:?}");
    assert!(
        losses[7] < losses[0] - 0.01,
        "{} loss did not drop: {losses:?}",
        cfg.kind()
    );
}

#[test]
fn unet_trains() {
    loss_drops(ModelConfig::Unet(UnetConfig::default()));
}

#[test]
fn match_trains() {
    loss_drops(ModelConfig::Match(MatchConfig::default()));
}
