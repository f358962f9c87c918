//! The fast inference path ([`pacer_model::fast::FastGenerator`]) against the burn forward, on
//! random weights and random inputs, for every kind of config it supports.
//!
//! Weights: a network is built by burn, given batch-norm statistics away from their initial
//! values (one training-mode forward), saved, and then every tensor of the file is perturbed
//! randomly (so temperatures, colour scales, norms and statistics are all "random", not at
//! their initial values); both paths load that same file through their own loaders.

use std::collections::HashMap;
use std::path::Path;

use burn::prelude::*;
use image::{Rgb, RgbImage};
use pacer_core::{Patch, PreferenceContext, PreferencePair};
use pacer_model::fast::FastGenerator;
use pacer_model::{
    load_model, save_model, CostmapGenerator, MatchConfig, ModelConfig, ModelInput, RawInput,
    UnetConfig,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use safetensors::{serialize, Dtype, SafeTensors};

const TOLERANCE: f32 = 1e-4;

/// burn's device seed is process-wide and the tests of this file run on parallel threads: the
/// lock makes seeding and initialisation one step, so every test gets the same weights on every
/// run (unseeded, a narrow U-Net now and then came out with logits too small to compare).
static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Writes a model of `cfg` with perturbed random weights into `dir`.
fn random_model(cfg: &ModelConfig, dir: &Path, seed: u64) {
    let train_dev = Device::flex().autodiff();
    let model = {
        let _guard = INIT.lock().unwrap_or_else(|e| e.into_inner());
        train_dev.seed(seed);
        let model = cfg.init(&train_dev).unwrap();
        // One training-mode forward moves the batch-norm running statistics off (0, 1). It
        // runs under the lock too: burn initialises parameters lazily, on first use, so a
        // forward outside the lock drew them from whatever another thread had seeded (the
        // cause of a rare "logits too small to compare").
        let warm = raw(cfg, 2, 2, [64, 128], [16, 16], seed, None);
        let _ = model.forward(&ModelInput::from_raw(warm, &train_dev).unwrap());
        model
    };
    let model = model.valid();
    save_model(dir, &model, cfg).unwrap();
    let path = dir.join("model.safetensors");
    let bytes = std::fs::read(&path).unwrap();
    let st = SafeTensors::deserialize(&bytes).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    // `tensors()` comes in hash-map order, different on every run: sorted, the seeded
    // perturbation lands on the same tensors every time (unsorted, now and then a model came
    // out with logits too small to compare).
    let mut named = st.tensors();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    for (name, view) in named {
        assert_eq!(view.dtype(), Dtype::F32);
        let data: Vec<u8> = view
            .data()
            .chunks_exact(4)
            .flat_map(|b| {
                let v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
                let v = v * rng.random_range(0.7..1.3) + 0.05 * (rng.random::<f32>() - 0.5);
                v.to_le_bytes()
            })
            .collect();
        tensors.push((name, view.shape().to_vec(), data));
    }
    let views: HashMap<String, safetensors::tensor::TensorView<'_>> = tensors
        .iter()
        .map(|(n, s, d)| {
            (
                n.clone(),
                safetensors::tensor::TensorView::new(Dtype::F32, s.clone(), d).unwrap(),
            )
        })
        .collect();
    // Rewritten weights get a new checksum (the old one would refuse them).
    pacer_model::store::write_weights_with_checksum(&path, &serialize(&views, &None).unwrap())
        .unwrap();
}

/// Random inputs: BEV and context in [0, 1], ~20% masked pixels, the given pair mask.
fn raw(
    _cfg: &ModelConfig,
    b: usize,
    p: usize,
    [h, w]: [usize; 2],
    [ph, pw]: [usize; 2],
    seed: u64,
    pair_mask: Option<Vec<f32>>,
) -> RawInput {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let mut u = |n: usize| (0..n).map(|_| rng.random::<f32>()).collect::<Vec<f32>>();
    let bev = u(b * 3 * h * w);
    let mask = u(b * h * w)
        .into_iter()
        .map(|v| if v < 0.2 { 0.0 } else { 1.0 })
        .collect();
    let context = u(b * p * 6 * ph * pw);
    RawInput {
        batch: b,
        n_pairs: p,
        bev_size: [h, w],
        patch_size: [ph, pw],
        bev,
        mask,
        context,
        pair_mask,
    }
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
}

/// Burn's logits and the fast path's on the same input, on 1, 2 and 3 threads; and the fast
/// path's the same bits whatever the thread count (the benchmark's numbers may not depend on
/// the machine's cores: every chunking of a layer must give each pixel the same arithmetic).
fn check(cfg: &ModelConfig, dir: &Path, input: RawInput, what: &str) {
    // Every burn call of this binary runs under the lock: burn's random stream is shared by
    // the process, and a model built here while another test seeds and initialises its own
    // draws from that stream mid-way, which left a random model near zero ("logits too small
    // to compare", seen once in three full runs even with only `random_model` locked).
    let _guard = INIT.lock().unwrap_or_else(|e| e.into_inner());
    let dev = Device::flex();
    let (model, _) = load_model(dir, &dev).unwrap();
    let model = model.valid();
    let x = ModelInput::from_raw(input.clone(), &dev).unwrap();
    model.check_input(&x).unwrap();
    let want: Vec<f32> = model.forward(&x).into_data().try_to_vec::<f32>().unwrap();
    let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(
        scale > 0.05,
        "{what}: logits too small to compare ({scale})"
    );
    let mut first: Option<Vec<u32>> = None;
    for threads in [1, 2, 3] {
        let fast = FastGenerator::load_with_threads(dir, threads).unwrap();
        assert_eq!(fast.config(), cfg);
        let got = fast.logits(&input).unwrap();
        let bits: Vec<u32> = got.iter().map(|v| v.to_bits()).collect();
        match &first {
            None => first = Some(bits),
            Some(one) => assert!(
                *one == bits,
                "{what}: {threads} threads changed the logits' bits (max diff {:e})",
                max_diff(
                    &got,
                    &one.iter().map(|b| f32::from_bits(*b)).collect::<Vec<_>>()
                )
            ),
        }
        let d = max_diff(&got, &want);
        println!("{what}, {threads} threads: max diff {d:.2e}, max |logit| {scale:.2}");
        assert!(
            d <= TOLERANCE,
            "{what}, {threads} threads: max |fast - burn| = {d:e} (max |logit| {scale})"
        );
    }
}

fn match_configs() -> Vec<MatchConfig> {
    vec![
        MatchConfig::default(),
        MatchConfig {
            enc_width: 4,
            embed_dim: 8,
            heads: 2,
            token_layers: 0,
            dec_width: 4,
            context_prior: false,
        },
        MatchConfig {
            enc_width: 8,
            embed_dim: 24,
            heads: 3,
            token_layers: 2,
            dec_width: 6,
            context_prior: true,
        },
        MatchConfig {
            enc_width: 12,
            embed_dim: 16,
            heads: 1,
            token_layers: 1,
            dec_width: 10,
            context_prior: false,
        },
    ]
}

#[test]
fn match_configs_match_burn_for_1_to_8_pairs_with_masks() {
    for (i, mc) in match_configs().into_iter().enumerate() {
        let cfg = ModelConfig::Match(mc);
        let dir = tempfile::tempdir().unwrap();
        random_model(&cfg, dir.path(), 100 + i as u64);
        for p in 1..=8usize {
            // Sample 0: all pairs; sample 1: every third slot is padding (never all).
            let pm: Vec<f32> = (0..p)
                .map(|_| 1.0)
                .chain((0..p).map(|k| if k % 3 == 2 { 0.0 } else { 1.0 }))
                .collect();
            let size = if i == 0 && p == 3 {
                [128, 256]
            } else {
                [32, 48]
            };
            let input = raw(&cfg, 2, p, size, [16, 8], 7 * p as u64 + i as u64, Some(pm));
            check(
                &cfg,
                dir.path(),
                input,
                &format!("{cfg:?}, {p} pairs, {size:?}"),
            );
        }
    }
}

fn unet_configs() -> Vec<UnetConfig> {
    vec![
        UnetConfig::default(),
        UnetConfig {
            base_width: 4,
            depth: 2,
            ctx_width: 4,
            ctx_depth: 2,
            fc_dim: 8,
            n_pairs: 2,
            fusion: pacer_model::Fusion::Add,
            ctx_pool: pacer_model::CtxPool::Global,
            film: false,
        },
        UnetConfig {
            base_width: 6,
            depth: 3,
            ctx_width: 5,
            ctx_depth: 3,
            fc_dim: 24,
            n_pairs: 5,
            fusion: pacer_model::Fusion::Concat,
            ctx_pool: pacer_model::CtxPool::Global,
            film: false,
        },
        UnetConfig::reads_context(),
        UnetConfig {
            base_width: 6,
            depth: 3,
            ctx_width: 5,
            ctx_depth: 3,
            fc_dim: 24,
            n_pairs: 5,
            fusion: pacer_model::Fusion::Add,
            ctx_pool: pacer_model::CtxPool::Halves,
            film: true,
        },
    ]
}

#[test]
fn unet_configs_match_burn_with_padding_and_fewer_pairs() {
    for (i, uc) in unet_configs().into_iter().enumerate() {
        let n = uc.n_pairs;
        let size = if uc.depth == 6 { [128, 256] } else { [32, 64] };
        let cfg = ModelConfig::Unet(uc);
        let dir = tempfile::tempdir().unwrap();
        random_model(&cfg, dir.path(), 200 + i as u64);
        for p in 1..=n {
            let pm: Vec<f32> = (0..p)
                .map(|_| 1.0)
                .chain((0..p).map(|k| if k == 0 || k % 2 == 0 { 1.0 } else { 0.0 }))
                .collect();
            let input = raw(
                &cfg,
                2,
                p,
                size,
                [16, 16],
                11 * p as u64 + i as u64,
                Some(pm),
            );
            check(
                &cfg,
                dir.path(),
                input,
                &format!("{cfg:?}, {p} of {n} pairs"),
            );
        }
    }
}

fn noise_image(rng: &mut ChaCha8Rng, w: u32, h: u32) -> RgbImage {
    let base: [u8; 3] = [rng.random(), rng.random(), rng.random()];
    RgbImage::from_fn(w, h, |_, _| {
        Rgb(base.map(|c| c.saturating_add(rng.random_range(0..40))))
    })
}

fn context(rng: &mut ChaCha8Rng, n: usize, side: u32) -> PreferenceContext {
    let pairs = (0..n)
        .map(|_| PreferencePair {
            preferred: Patch::new(noise_image(rng, side, side), "a"),
            other: Patch::new(noise_image(rng, side, side), "b"),
        })
        .collect();
    PreferenceContext::new(pairs).unwrap()
}

/// The image-level API: contexts encoded once and reused for several BEVs, and the
/// `costmaps` convenience with contexts of different lengths, against `CostmapGenerator`.
#[test]
fn cached_context_costmaps_match_the_burn_generator() {
    let configs = [
        ModelConfig::Match(MatchConfig::default()),
        ModelConfig::Unet(UnetConfig::default()),
    ];
    for (i, cfg) in configs.iter().enumerate() {
        let dir = tempfile::tempdir().unwrap();
        random_model(cfg, dir.path(), 300 + i as u64);
        // The burn generator loads and runs under the lock too (see `INIT`): a load outside it
        // ran while another test was initialising its model from the shared stream.
        let _guard = INIT.lock().unwrap_or_else(|e| e.into_inner());
        let burn = CostmapGenerator::load(dir.path(), &Device::flex()).unwrap();
        let fast = FastGenerator::load_with_threads(dir.path(), 2).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(9 + i as u64);
        let ctxs = [
            context(&mut rng, 3, 32),
            context(&mut rng, 1, 32),
            context(&mut rng, 2, 32),
        ];
        let encoded: Vec<_> = ctxs
            .iter()
            .map(|c| fast.encode_context(c).unwrap())
            .collect();
        for frame in 0..2 {
            let bev = noise_image(&mut rng, 256, 128);
            let valid: Vec<bool> = (0..256 * 128).map(|q| (q / 7 + frame) % 5 != 0).collect();
            let refs: Vec<&PreferenceContext> = ctxs.iter().collect();
            let want = burn.costmaps(&bev, &valid, &refs).unwrap();
            let got = fast.costmaps(&bev, &valid, &refs).unwrap();
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!((g.height(), g.width()), (w.height(), w.width()));
                assert_eq!(g.mask(), w.mask());
                let d = max_diff(g.costs(), w.costs());
                assert!(d <= TOLERANCE, "{cfg:?} frame {frame} ctx {k}: {d:e}");
            }
            for (k, enc) in encoded.iter().enumerate() {
                let one = fast.costmap(&bev, &valid, enc).unwrap();
                let d = max_diff(one.costs(), want[k].costs());
                assert!(
                    d <= TOLERANCE,
                    "{cfg:?} cached frame {frame} ctx {k}: {d:e}"
                );
            }
        }
    }
}

#[test]
fn bad_inputs_and_weights_are_errors() {
    let cfg = ModelConfig::Match(MatchConfig::tiny());
    let dir = tempfile::tempdir().unwrap();
    random_model(&cfg, dir.path(), 5);
    let fast = FastGenerator::load(dir.path()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let ctx = fast.encode_context(&context(&mut rng, 2, 16)).unwrap();
    let bev = noise_image(&mut rng, 36, 16); // 36 is not a multiple of 8
    assert!(fast.costmap(&bev, &vec![true; 36 * 16], &ctx).is_err());
    let bev = noise_image(&mut rng, 32, 16);
    assert!(fast.costmap(&bev, &[true; 5], &ctx).is_err());
    assert!(fast.costmap(&bev, &vec![true; 32 * 16], &ctx).is_ok());
    // A unet config with the match weights.
    let unet = ModelConfig::Unet(UnetConfig::default());
    std::fs::write(dir.path().join("config.json"), unet.to_json().unwrap()).unwrap();
    assert!(FastGenerator::load(dir.path()).is_err());
}

/// Callers on several threads at once (the benchmark's simulator threads) share one
/// generator: its buffers stay at one set per concurrent caller, however many calls overlap,
/// and the costmaps are those of one caller alone.
#[test]
fn concurrent_callers_keep_one_buffer_set_each() {
    let cfg = ModelConfig::Match(MatchConfig::default());
    let dir = tempfile::tempdir().unwrap();
    random_model(&cfg, dir.path(), 41);
    let fast = FastGenerator::load_with_threads(dir.path(), 2).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let ctx = fast.encode_context(&context(&mut rng, 3, 32)).unwrap();
    let bev = noise_image(&mut rng, 256, 128);
    let valid = vec![true; 256 * 128];
    let alone = fast.costmap(&bev, &valid, &ctx).unwrap();
    let one_set = fast.buffer_bytes();
    assert!(one_set > 0, "a call leaves its buffers for the next");
    let callers = 3;
    std::thread::scope(|scope| {
        for _ in 0..callers {
            scope.spawn(|| {
                for _ in 0..8 {
                    let map = fast.costmap(&bev, &valid, &ctx).unwrap();
                    assert_eq!(map.costs(), alone.costs());
                }
            });
        }
    });
    let held = fast.buffer_bytes();
    assert!(
        held <= callers * one_set,
        "{held} bytes held after {callers} concurrent callers; one set is {one_set}"
    );
}

/// The pairs readout ([`pacer_model::readout`]) on the fast path against the same readout
/// built from burn's attention weights and logits: the fused per-chunk sums of the fast path
/// against [`pacer_model::readout::cells_from_attention`], then the same composition.
#[test]
fn pairs_readout_matches_burn_attention_and_logits() {
    use pacer_model::readout::{
        cells_from_attention, compose, context_readout, tile_patch, token_costs, Mix,
    };
    use pacer_model::{PacerModel, Readout};
    for (i, mc) in [MatchConfig::default(), match_configs()[2].clone()]
        .into_iter()
        .enumerate()
    {
        let cfg = ModelConfig::Match(mc.clone());
        let dir = tempfile::tempdir().unwrap();
        random_model(&cfg, dir.path(), 700 + i as u64);
        let mut rng = ChaCha8Rng::seed_from_u64(70 + i as u64);
        // Three pairs over four named terrains (a > b, b > c, d > c): the chain shows in the
        // implied costs, and a shared name groups two patches.
        let names = [("a", "b"), ("b", "c"), ("d", "c")];
        let pairs = names
            .iter()
            .map(|(a, b)| PreferencePair {
                preferred: Patch::new(noise_image(&mut rng, 32, 32), "p").with_terrain(*a),
                other: Patch::new(noise_image(&mut rng, 32, 32), "o").with_terrain(*b),
            })
            .collect();
        let ctx = PreferenceContext::new(pairs).unwrap();
        let plain = FastGenerator::load_with_threads(dir.path(), 2).unwrap();
        // The network's cost of each patch, as the readout asks for it.
        let plain_ctx = plain.encode_context(&ctx).unwrap();
        let patch_costs: Vec<f32> = ctx
            .pairs()
            .iter()
            .flat_map(|p| [&p.preferred, &p.other])
            .map(|p| {
                let m = plain
                    .costmap(
                        &tile_patch(&p.image, 128, 256),
                        &vec![true; 128 * 256],
                        &plain_ctx,
                    )
                    .unwrap();
                m.costs().iter().sum::<f32>() / m.costs().len() as f32
            })
            .collect();
        let (costs, trust) = context_readout(&ctx, &patch_costs);
        assert!(costs[0] < costs[1] && costs[1] == costs[2] && costs[3] > costs[2]);
        // The composition is checked at a trust strictly inside (0, 1) whatever the random
        // network thinks of the patches, and at the generator's own.
        let mixed_trust = 0.35;
        let bev = noise_image(&mut rng, 256, 128);
        let valid: Vec<bool> = (0..256 * 128).map(|q| q % 11 != 0).collect();

        let (h, w) = (128usize, 256usize);
        let want = {
            let _guard = INIT.lock().unwrap_or_else(|e| e.into_inner());
            let dev = Device::flex();
            let (model, _) = load_model(dir.path(), &dev).unwrap();
            let PacerModel::Match(net) = model.valid() else {
                panic!("a match config built another network")
            };
            let mut raw_bev = vec![0.0f32; 3 * h * w];
            pacer_model::input::write_planar_rgb(&bev, &mut raw_bev);
            let mut mask = vec![0.0f32; h * w];
            pacer_model::input::write_mask(&valid, &mut mask);
            let input = RawInput {
                batch: 1,
                n_pairs: 3,
                bev_size: [h, w],
                patch_size: [32, 32],
                bev: raw_bev,
                mask: mask.clone(),
                context: pacer_model::input::context_pairs(&ctx),
                pair_mask: None,
            };
            let x = ModelInput::from_raw(input, &dev).unwrap();
            let out = net.forward_parts(x.bev, x.mask, x.context, x.pair_mask);
            let logits: Vec<f32> = out.logits.into_data().try_to_vec().unwrap();
            let att: Vec<f32> = out.attention.into_data().try_to_vec().unwrap();
            let cells = cells_from_attention(&att, mc.heads, &costs);
            [
                Mix::posterior(trust),
                Mix::posterior(mixed_trust),
                Mix::PAIRS,
            ]
            .map(|m| {
                let mut l = logits.clone();
                compose(&mut l, &mask, h, w, &cells, m);
                // Through a costmap, as the fast path's come: cells outside the mask as it
                // stores them.
                let cost = l.iter().map(|l| 1.0 / (1.0 + (-l).exp())).collect();
                pacer_core::Costmap::new(h, w, cost, valid.clone())
                    .unwrap()
                    .costs()
                    .to_vec()
            })
        };
        assert_eq!(costs, token_costs(&ctx));
        for (readout, want) in [(Readout::Posterior, &want[0]), (Readout::Pairs, &want[2])] {
            let fast = FastGenerator::load_with_threads(dir.path(), 2)
                .unwrap()
                .with_readout(readout)
                .unwrap();
            let got = fast.costmaps(&bev, &valid, &[&ctx]).unwrap().remove(0);
            let d = max_diff(got.costs(), want);
            assert!(
                d <= TOLERANCE,
                "{mc:?} {readout:?} (trust {trust}): max |fast - burn| {d:e}"
            );
        }
        let explicit = plain
            .encode_pairs_with(
                &pacer_model::input::context_pairs(&ctx),
                &[1.0; 3],
                [32, 32],
                Some((&costs, Mix::posterior(mixed_trust))),
            )
            .unwrap();
        let got = plain.costmap(&bev, &valid, &explicit).unwrap();
        let d = max_diff(got.costs(), &want[1]);
        assert!(
            d <= TOLERANCE,
            "{mc:?} trust {mixed_trust}: max |fast - burn| {d:e}"
        );
        // The readout changes the costs (a no-op would pass the comparison above only if
        // burn's side were a no-op too).
        let own = plain.costmap(&bev, &valid, &plain_ctx).unwrap();
        let moved = max_diff(got.costs(), own.costs());
        assert!(
            moved > 1e-3,
            "{mc:?}: the readout left the costs as they were"
        );
    }
}
