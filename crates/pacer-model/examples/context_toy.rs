//! A toy that only a context-reading network can solve: each BEV is two noisy colour textures
//! side by side, the context is one pair of fresh patches of those two textures in random
//! order, and the target cost is 0 on the preferred texture, 1 on the other. A network that
//! ignores the context cannot beat `ln 2 = 0.693` (the order is a coin flip).
//!
//! ```text
//! cargo run -p pacer-model --example context_toy [-- STEPS [unet|unet-halves|unet-film|match|CONFIG_JSON]]
//! ```
//!
//! Prints the training loss every 25 steps and a held-out loss and pixel accuracy at the end.

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use pacer_model::{soft_bce_with_logits, ModelConfig, ModelError, ModelInput, RawInput};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const H: usize = 64;
const W: usize = 64;
const P: usize = 32;
/// Half-width of the uniform per-pixel noise on each colour channel.
const NOISE: f32 = 0.15;
const COLOURS: [[f32; 3]; 6] = [
    [0.8, 0.2, 0.2],
    [0.2, 0.7, 0.2],
    [0.2, 0.3, 0.8],
    [0.8, 0.8, 0.3],
    [0.5, 0.5, 0.5],
    [0.7, 0.4, 0.8],
];

/// Pixel `(y, x)` of texture `t`: its colour with per-pixel noise.
fn texel(rng: &mut ChaCha8Rng, t: usize, ch: usize) -> f32 {
    (COLOURS[t][ch] + rng.random_range(-NOISE..NOISE)).clamp(0.0, 1.0)
}

/// `(raw input, target)` for `b` samples.
fn batch(rng: &mut ChaCha8Rng, b: usize) -> (RawInput, Vec<f32>) {
    let mut raw = RawInput {
        batch: b,
        n_pairs: 1,
        bev_size: [H, W],
        patch_size: [P, P],
        bev: Vec::with_capacity(b * 3 * H * W),
        mask: vec![1.0; b * H * W],
        context: Vec::with_capacity(b * 2 * 3 * P * P),
        pair_mask: None,
    };
    let mut target = Vec::with_capacity(b * H * W);
    for _ in 0..b {
        let ta = rng.random_range(0..COLOURS.len());
        let tb = (ta + rng.random_range(1..COLOURS.len())) % COLOURS.len();
        let split = rng.random_range(W / 4..3 * W / 4);
        let a_preferred = rng.random_bool(0.5);
        let mut img = vec![0.0f32; 3 * H * W];
        for ch in 0..3 {
            for y in 0..H {
                for x in 0..W {
                    let t = if x < split { ta } else { tb };
                    img[(ch * H + y) * W + x] = texel(rng, t, ch);
                }
            }
        }
        raw.bev.extend(img);
        for _ in 0..H {
            for x in 0..W {
                target.push(if (x < split) == a_preferred { 0.0 } else { 1.0 });
            }
        }
        let (pref, other) = if a_preferred { (ta, tb) } else { (tb, ta) };
        for t in [pref, other] {
            for ch in 0..3 {
                for _ in 0..P * P {
                    raw.context.push(texel(rng, t, ch));
                }
            }
        }
    }
    (raw, target)
}

fn main() -> Result<(), ModelError> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let steps: usize = args.first().and_then(|s| s.parse().ok()).unwrap_or(300);
    let kind = args.get(1).map_or("match", String::as_str);
    let cfg = match kind {
        "unet" => ModelConfig::from_json(r#"{"kind": "unet", "n_pairs": 1}"#)?,
        "unet-film" => ModelConfig::from_json(
            r#"{"kind": "unet", "n_pairs": 1, "ctx_pool": "halves", "film": true}"#,
        )?,
        "unet-halves" => {
            ModelConfig::from_json(r#"{"kind": "unet", "n_pairs": 1, "ctx_pool": "halves"}"#)?
        }
        json if json.starts_with('{') => ModelConfig::from_json(json)?,
        _ => ModelConfig::from_json(r#"{"kind": "match"}"#)?,
    };
    let dev = Device::flex().autodiff();
    dev.seed(1);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut model = cfg.init(&dev)?;
    let mut optim = AdamWConfig::new().init();
    let mut recent = Vec::new();
    for step in 1..=steps {
        let (raw, target) = batch(&mut rng, 8);
        let input = ModelInput::from_raw(raw, &dev)?;
        let target = Tensor::<4>::from_data(TensorData::new(target, [8, 1, H, W]), &dev);
        let loss = soft_bce_with_logits(model.forward(&input), target, input.mask.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(2e-3, model, grads);
        recent.push(loss.into_scalar::<f32>());
        if step % 25 == 0 {
            let mean = recent.iter().sum::<f32>() / recent.len() as f32;
            println!("{kind} step {step}: train loss {mean:.3}");
            recent.clear();
        }
    }
    let eval = Device::flex();
    let model = model.valid();
    let (raw, target) = batch(&mut ChaCha8Rng::seed_from_u64(999), 32);
    let input = ModelInput::from_raw(raw, &eval)?;
    let t = Tensor::<4>::from_data(TensorData::new(target.clone(), [32, 1, H, W]), &eval);
    let logits = model.forward(&input);
    let loss: f32 = soft_bce_with_logits(logits.clone(), t, input.mask.clone()).into_scalar();
    let costs: Vec<f32> = burn::tensor::activation::sigmoid(logits)
        .into_data()
        .try_to_vec::<f32>()
        .map_err(|e| ModelError::Input(format!("{e:?}")))?;
    let correct = costs
        .iter()
        .zip(&target)
        .filter(|(c, t)| (**c > 0.5) == (**t > 0.5))
        .count();
    println!(
        "{kind} held out: loss {loss:.3} (context-blind floor 0.693), pixel accuracy {:.1}%",
        100.0 * correct as f64 / target.len() as f64
    );
    Ok(())
}
