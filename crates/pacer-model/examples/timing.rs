//! Times a training step (forward + backward + AdamW, batch 16) and batch-1 inference of the
//! default `unet` and `match` networks on paper-sized inputs (BEV 128 x 256, 3 pairs of 32 x 32
//! patches), on the flex CPU backend.
//!
//! ```text
//! cargo run -p pacer-model --example timing [-- STEPS [unet|match|CONFIG_JSON]]
//! ```
//!
//! Threads: the flex backend's rayon pool, `RAYON_NUM_THREADS` or all cores by default.
//! Prints medians; nothing is asserted.

use std::time::Instant;

use burn::optim::{AdamWConfig, GradientsParams};
use burn::prelude::*;
use pacer_model::{
    soft_bce_with_logits, ModelConfig, ModelInput, BEV_HEIGHT, BEV_WIDTH, PATCH_SIZE,
};

fn batch(b: usize, pairs: usize, dev: &Device) -> Result<ModelInput, pacer_model::ModelError> {
    let (h, w, p) = (BEV_HEIGHT, BEV_WIDTH, PATCH_SIZE);
    let wave = |n: usize, k: usize| (0..n).map(|i| ((i * k) % 251) as f32 / 251.0).collect();
    ModelInput::new(
        b,
        pairs,
        wave(b * 3 * h * w, 31),
        vec![1.0; b * h * w],
        wave(b * pairs * 2 * 3 * p * p, 17),
        None,
        dev,
    )
}

/// CPU seconds (user + system, all threads) this process has used, from `/proc/self/stat`
/// (Linux; 0 elsewhere). On a shared machine wall time includes waiting for other processes;
/// CPU time does not.
fn cpu_seconds() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // Clock ticks are 100 per second on every Linux configuration in use.
    (ticks(11) + ticks(12)) / 100.0
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time(cfg: &ModelConfig, steps: usize) -> Result<(), pacer_model::ModelError> {
    let train_dev = Device::flex().autodiff();
    train_dev.seed(0);
    let input = batch(16, 3, &train_dev)?;
    let target = input.bev.clone().narrow(1, 0, 1);
    let mut model = cfg.init(&train_dev)?;
    let mut optim = AdamWConfig::new().init();
    let mut train_ms = Vec::new();
    let mut train_cpu = Vec::new();
    for step in 0..=steps {
        let t0 = Instant::now();
        let c0 = cpu_seconds();
        let loss = soft_bce_with_logits(model.forward(&input), target.clone(), input.mask.clone());
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-3, model, grads);
        // flex runs eagerly; reading the loss also guards against a backend that does not.
        let value: f32 = loss.into_scalar();
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        if step > 0 {
            train_ms.push(ms);
            train_cpu.push((cpu_seconds() - c0) * 1e3);
        }
        if !value.is_finite() {
            return Err(pacer_model::ModelError::Input(format!("loss {value}")));
        }
    }
    let dev = Device::flex();
    let model = model.valid();
    let one = batch(1, 3, &dev)?;
    let mut infer_ms = Vec::new();
    for i in 0..=20 {
        let t0 = Instant::now();
        let out: Vec<f32> = model
            .costmap(&one)
            .into_data()
            .try_to_vec::<f32>()
            .map_err(|e| pacer_model::ModelError::Input(format!("{e:?}")))?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        if i > 0 {
            infer_ms.push(ms);
        }
        assert_eq!(out.len(), BEV_HEIGHT * BEV_WIDTH);
    }
    println!(
        "{:6} {:>9} params | train step b16: median {:7.1} ms wall, {:7.1} ms CPU (min wall {:7.1}, {} steps) | infer b1: median {:6.1} ms wall",
        cfg.kind(),
        cfg.param_count(),
        median(train_ms.clone()),
        median(train_cpu),
        train_ms.iter().cloned().fold(f64::INFINITY, f64::min),
        train_ms.len(),
        median(infer_ms),
    );
    Ok(())
}

fn main() -> Result<(), pacer_model::ModelError> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let steps = args.first().and_then(|s| s.parse().ok()).unwrap_or(5);
    let only = args.get(1).cloned();
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| {
        std::thread::available_parallelism().map_or("?".into(), |n| n.to_string())
    });
    println!("flex backend, {threads} threads, BEV {BEV_HEIGHT}x{BEV_WIDTH}, 3 pairs");
    let configs = match only.as_deref() {
        Some(json) if json.starts_with('{') => vec![ModelConfig::from_json(json)?],
        _ => vec![
            ModelConfig::default(),
            ModelConfig::from_json(r#"{"kind": "match"}"#)?,
        ],
    };
    for cfg in configs {
        if only
            .as_deref()
            .is_none_or(|k| k == cfg.kind() || k.starts_with('{'))
        {
            time(&cfg, steps)?;
        }
    }
    Ok(())
}
