//! Forward passes checked against an independent NumPy implementation of the same layers.
//!
//! `tools/reference/unet_numpy.py` draws the weights (under burn's parameter names), the inputs,
//! and computes the expected logits from the layer formulas in float64; it writes them to
//! `tests/fixtures/{unet_concat,unet_add,unet_film,match}/`. Here each network is rebuilt from the
//! fixture's `config.json` through [`load_model`] (so the weight-file path is exercised too),
//! run in evaluation mode, and compared. See the script's header to regenerate the fixtures.

use std::collections::HashMap;
use std::path::PathBuf;

use burn::prelude::*;
use pacer_model::{load_model, ModelInput, RawInput};
use safetensors::{Dtype, SafeTensors};

const TOLERANCE: f32 = 1e-4;

fn fixture_dir(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// Every tensor of an all-f32 safetensors file: name -> (shape, values).
fn read_f32(path: &std::path::Path) -> HashMap<String, (Vec<usize>, Vec<f32>)> {
    let bytes = std::fs::read(path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    st.tensors()
        .into_iter()
        .map(|(name, view)| {
            assert_eq!(view.dtype(), Dtype::F32, "{name}");
            let values = view
                .data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            (name, (view.shape().to_vec(), values))
        })
        .collect()
}

/// Max abs difference between the network's logits and NumPy's for one fixture.
fn max_diff(name: &str) -> f32 {
    let dir = fixture_dir(name);
    let dev = Device::flex();
    let (model, _cfg) = load_model(&dir, &dev).unwrap();
    let model = model.valid();
    let mut io = read_f32(&dir.join("io.safetensors"));
    let mut take = |k: &str| io.remove(k).unwrap();
    let (bev_shape, bev) = take("bev");
    let (_, mask) = take("mask");
    let (ctx_shape, context) = take("context");
    let (_, pair_mask) = take("pair_mask");
    let (logit_shape, expected) = take("logits");
    let input = ModelInput::from_raw(
        RawInput {
            batch: bev_shape[0],
            n_pairs: ctx_shape[1],
            bev_size: [bev_shape[2], bev_shape[3]],
            patch_size: [ctx_shape[4], ctx_shape[5]],
            bev,
            mask,
            context,
            pair_mask: Some(pair_mask),
        },
        &dev,
    )
    .unwrap();
    model.check_input(&input).unwrap();
    let logits = model.forward(&input);
    assert_eq!(logits.dims().to_vec(), logit_shape);
    let got: Vec<f32> = logits.into_data().try_to_vec::<f32>().unwrap();
    // The comparison means something only if the expected logits are far from zero.
    let scale = expected.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(scale > 0.5, "{name}: expected logits too small ({scale})");
    let diff = got
        .iter()
        .zip(&expected)
        .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
    println!("{name}: max |rust - numpy| = {diff:.3e} (max |logit| {scale:.3})");
    diff
}

#[test]
fn unet_concat_matches_numpy() {
    let d = max_diff("unet_concat");
    assert!(d <= TOLERANCE, "{d}");
}

#[test]
fn unet_add_matches_numpy() {
    let d = max_diff("unet_add");
    assert!(d <= TOLERANCE, "{d}");
}

#[test]
fn unet_with_per_patch_pooling_and_film_matches_numpy() {
    let d = max_diff("unet_film");
    assert!(d <= TOLERANCE, "{d}");
}

#[test]
fn match_matches_numpy() {
    let d = max_diff("match");
    assert!(d <= TOLERANCE, "{d}");
}
