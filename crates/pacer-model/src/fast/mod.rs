//! Deployment inference path: the trained networks rebuilt for fast CPU inference.
//!
//! [`FastGenerator`] loads the same `config.json` + safetensors as [`crate::load_model`] and
//! gives the same costmaps as [`crate::CostmapGenerator`] (tested to 1e-4 on the logits in
//! `tests/fast_path.rs`), faster:
//!
//! - **folding**: eval-mode batch norm into the convolution weights and biases (U-Net); the
//!   match network's layer-norm affine into the projection after it, the attention
//!   temperature into the keys, and everything that follows the attention weights up to the
//!   `matched` unit's pre-activation (values, output projection, side evidence) into one
//!   `[heads * T, d]` matrix per context; its `up0 -> dec0` pair (a transposed conv followed
//!   by a 1x1 conv) into one matrix;
//! - **layout**: channels-last activations, so every convolution is a GEMM on contiguous rows
//!   (`gemm` crate, AVX-512 where the CPU has it) with bias, channel norm and ReLU fused into
//!   the pass that produces the rows ([`conv`]);
//! - **fewer multiplies**: the 3x3 stride-1 convolutions run as Winograd F(2x2, 3x3)
//!   ([`winograd`]: 16 products per 2 x 2 outputs instead of 36, no im2col);
//! - **SIMD for our own loops**: the per-pixel work (epilogues, transforms, attention,
//!   full-resolution stage, `exp`) is compiled for AVX2 + FMA beside the x86-64 baseline and
//!   picked at run time (`multiversion`), the channel norm is an AVX2 kernel, and `exp` is a
//!   slice function that vectorises ([`math`]);
//! - **buffers allocated once**: activations come from a pool kept in the generator, im2col
//!   scratch is per thread;
//! - **context cached**: [`FastGenerator::encode_context`] runs the patch encoder, the token
//!   layers and the folds once; [`FastGenerator::costmap`] then runs only the BEV side. With
//!   several contexts for one BEV ([`FastGenerator::costmaps`]) the BEV encoder runs once.
//! - **threads**: an explicit rayon pool of N threads per generator
//!   ([`FastGenerator::load_with_threads`]).
//!
//! Both kinds are supported: `match` (any widths) and `unet` (any widths and depths, both
//! fusions), on any BEV and patch size the burn networks accept.

/// Runs `$body` with `$v` rebound to the matching constant when it is one of the listed values
/// (and to itself otherwise): the body is expanded once per constant, so the compiler
/// specialises its loops for the common channel counts (fixed-size copies, unrolled channel
/// loops) while other values take the general code.
macro_rules! specialise {
    ($v:tt in [$($c:tt),+] => $body:block) => {
        match $v {
            $($c => {
                #[allow(unused_parens)]
                let $v = $c;
                $body
            })+
            _ => $body,
        }
    };
}

pub(crate) mod conv;
mod matchnet;
mod math;
mod unet;
mod winograd;

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use image::RgbImage;
use pacer_core::{Costmap, PreferenceContext};

use crate::error::{ModelError, Result};
use crate::input::{context_pairs, RawInput};
use crate::model::ModelConfig;
use crate::readout::{Mix, Readout};
use crate::store::{load_config, model_paths, read_weight_file, WeightFile};

use conv::Pool;
use matchnet::{FastMatch, MatchContext};
use unet::{FastUnet, UnetContext};

/// Where the fast networks get their tensors from, by burn parameter name (without the
/// `Match.` / `Unet.` prefix) and expected shape.
pub(crate) trait Source {
    /// The tensor `name` of shape `shape`, row-major.
    fn get(&mut self, name: &str, shape: &[usize]) -> Result<Vec<f32>>;
}

/// Tensors of a safetensors file; every tensor must be asked for exactly once.
struct FileSource {
    path: PathBuf,
    prefix: &'static str,
    tensors: HashMap<String, (Vec<usize>, Vec<f32>)>,
    used: HashSet<String>,
}

impl FileSource {
    fn open(path: &Path, prefix: &'static str) -> Result<Self> {
        let file = read_weight_file(path)?;
        Ok(Self::new(path, prefix, &file))
    }

    /// The tensors of an already checked file (see [`read_weight_file`]).
    fn new(path: &Path, prefix: &'static str, file: &WeightFile) -> Self {
        let tensors = file
            .tensors()
            .iter()
            .map(|t| (t.name.clone(), (t.shape.clone(), file.values(t))))
            .collect();
        FileSource {
            path: path.to_path_buf(),
            prefix,
            tensors,
            used: HashSet::new(),
        }
    }

    fn finish(&self) -> Result<()> {
        let mut unused: Vec<&String> = self
            .tensors
            .keys()
            .filter(|k| !self.used.contains(*k))
            .collect();
        unused.sort();
        if unused.is_empty() {
            Ok(())
        } else {
            Err(ModelError::Weights {
                path: self.path.clone(),
                problem: format!("tensors not in the configured network: {unused:?}"),
            })
        }
    }
}

impl Source for FileSource {
    fn get(&mut self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let full = format!("{}{name}", self.prefix);
        let (got, values) = self.tensors.get(&full).ok_or_else(|| ModelError::Weights {
            path: self.path.clone(),
            problem: format!("missing tensor {full}, which the configured network needs"),
        })?;
        if got != shape {
            return Err(ModelError::Weights {
                path: self.path.clone(),
                problem: format!("tensor {full} has shape {got:?}, the config needs {shape:?}"),
            });
        }
        self.used.insert(full);
        Ok(values.clone())
    }
}

/// The tensor prefix of a config's network in weight files.
fn prefix(config: &ModelConfig) -> &'static str {
    match config {
        ModelConfig::Match(_) => "Match.",
        ModelConfig::Unet(_) => "Unet.",
    }
}

/// Checks the tensors of a parsed weight file (named `path` in errors) against the network
/// `config` describes, by building the fast network from them: every tensor of the network
/// present with its shape, and no other. See [`crate::store::check_weight_bytes`].
pub(crate) fn check_weights(path: &Path, file: &WeightFile, config: &ModelConfig) -> Result<()> {
    let mut src = FileSource::new(path, prefix(config), file);
    FastGenerator::build(config, &mut src)?;
    src.finish()
}

/// Random weights of plausible scale (He-normal weights, batch-norm statistics near 1 / 0),
/// for timing configurations that have no weight file, such as the paper-width U-Net.
struct RandomSource {
    state: u64,
}

impl RandomSource {
    fn next_u64(&mut self) -> u64 {
        // splitmix64: a good, tiny generator; the values only need to look random.
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    fn normal(&mut self) -> f32 {
        let u1 = self.uniform().max(1e-7);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    }
}

impl Source for RandomSource {
    fn get(&mut self, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
        let n: usize = shape.iter().product();
        let last = name.rsplit('.').next().unwrap_or(name);
        let v = match last {
            "running_var" | "gamma" => (0..n).map(|_| 0.8 + 0.4 * self.uniform()).collect(),
            "beta" | "bias" | "running_mean" => (0..n).map(|_| 0.1 * self.normal()).collect(),
            "weight" => {
                // conv [co, ci, k, k]: fan-in ci*k*k; linear [d_in, d_out]: d_in; transposed
                // conv [ci, co, 2, 2]: ci (close enough for timing).
                let fan_in = if shape.len() == 4 && !name.starts_with("up") {
                    shape[1] * shape[2] * shape[3]
                } else {
                    shape[0]
                };
                let s = (2.0 / fan_in.max(1) as f32).sqrt();
                (0..n).map(|_| s * self.normal()).collect()
            }
            _ => (0..n).map(|_| 0.1 * self.normal()).collect(),
        };
        Ok(v)
    }
}

enum FastNet {
    Match(Box<FastMatch>),
    Unet(Box<FastUnet>),
}

/// A context prepared for [`FastGenerator::costmap`]: for `match` the patch tokens, keys and
/// the folded per-context matrix; for `unet` the context half of the first FC layer.
#[derive(Debug, Clone)]
pub struct EncodedContext {
    inner: ContextInner,
    patch_size: [usize; 2],
}

#[derive(Debug, Clone)]
enum ContextInner {
    Match(MatchContext),
    Unet(UnetContext),
}

impl EncodedContext {
    /// `[h, w]` of the patches it was encoded from.
    pub fn patch_size(&self) -> [usize; 2] {
        self.patch_size
    }
}

/// The fast inference path of a trained network; see the module docs.
pub struct FastGenerator {
    net: FastNet,
    config: ModelConfig,
    pool: rayon::ThreadPool,
    threads: usize,
    /// One buffer pool per call in flight: a call pops one (or starts an empty one) and pushes
    /// it back, so the pools number at most the callers that ever ran at once. One shared pool
    /// that concurrent callers each took whole and merged back grew by a full set of
    /// activations at every overlap (2.3 GB of the quick suite's heap, measured with heaptrack).
    buffers: Mutex<Vec<Pool>>,
    readout: Readout,
}

impl std::fmt::Debug for FastGenerator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FastGenerator")
            .field("config", &self.config)
            .field("threads", &self.threads)
            .finish_non_exhaustive()
    }
}

fn build_pool(threads: usize) -> Result<rayon::ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("pacer-fast-{i}"))
        .build()
        .map_err(|e| ModelError::Config(format!("thread pool of {threads}: {e}")))
}

impl FastGenerator {
    /// Loads `config.json` + weights (a directory or a `.safetensors` path, as
    /// [`crate::load_model`]), on as many threads as the machine has cores.
    pub fn load(path: &Path) -> Result<Self> {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        Self::load_with_threads(path, threads)
    }

    /// [`Self::load`] on an explicit pool of `threads` threads (>= 1).
    pub fn load_with_threads(path: &Path, threads: usize) -> Result<Self> {
        let config = load_config(path)?;
        let (weights, _) = model_paths(path);
        let mut src = FileSource::open(&weights, prefix(&config))?;
        let net = Self::build(&config, &mut src)?;
        src.finish()?;
        Self::assemble(net, config, threads)
    }

    /// A network of `config` with random weights (seeded), for timing configurations that
    /// have no trained weights.
    pub fn random(config: &ModelConfig, seed: u64, threads: usize) -> Result<Self> {
        config.validate()?;
        let mut src = RandomSource { state: seed };
        let net = Self::build(config, &mut src)?;
        Self::assemble(net, config.clone(), threads)
    }

    fn build(config: &ModelConfig, src: &mut dyn Source) -> Result<FastNet> {
        Ok(match config {
            ModelConfig::Match(c) => FastNet::Match(Box::new(FastMatch::new(c, src)?)),
            ModelConfig::Unet(c) => FastNet::Unet(Box::new(FastUnet::new(c, src)?)),
        })
    }

    fn assemble(net: FastNet, config: ModelConfig, threads: usize) -> Result<Self> {
        let threads = threads.max(1);
        Ok(FastGenerator {
            net,
            config,
            pool: build_pool(threads)?,
            threads,
            buffers: Mutex::new(Vec::new()),
            readout: Readout::Network,
        })
    }

    /// Bytes of activation buffers kept for reuse between calls: one set per call that ran at
    /// the same time as others, at most.
    pub fn buffer_bytes(&self) -> usize {
        self.buffers.lock().map_or(0, |pools| {
            pools.iter().map(Pool::capacity_floats).sum::<usize>() * std::mem::size_of::<f32>()
        })
    }

    /// How the costs are read out of the network ([`crate::readout`]); contexts encoded from
    /// then on use it. The readouts other than the network's own need the match network's
    /// attention.
    pub fn with_readout(mut self, readout: Readout) -> Result<Self> {
        if readout.reads_attention() && !matches!(self.net, FastNet::Match(_)) {
            return Err(ModelError::Config(format!(
                "the {readout:?} readout needs a match network (it reads the attention)"
            )));
        }
        self.readout = readout;
        Ok(self)
    }

    /// The readout contexts are encoded with.
    pub fn readout(&self) -> Readout {
        self.readout
    }

    /// The model's config.
    pub fn config(&self) -> &ModelConfig {
        &self.config
    }

    /// Threads of this generator's pool.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Encodes a context once, for any number of [`Self::costmap`] calls.
    pub fn encode_context(&self, ctx: &PreferenceContext) -> Result<EncodedContext> {
        let (pw, ph) = ctx.patch_size();
        let pairs = context_pairs(ctx);
        let mask = vec![1.0; ctx.len()];
        let size = [ph as usize, pw as usize];
        let plain = self.encode_pairs_with(&pairs, &mask, size, None)?;
        let mix = match self.readout {
            Readout::Network => return Ok(plain),
            Readout::Pairs => {
                let costs = crate::readout::token_costs(ctx);
                return self.encode_pairs_with(&pairs, &mask, size, Some((&costs, Mix::PAIRS)));
            }
            Readout::Posterior => Mix::posterior,
        };
        // The network's cost of each patch, on a view tiled from it, under this context.
        let patch_costs = ctx
            .pairs()
            .iter()
            .flat_map(|p| [&p.preferred, &p.other])
            .map(|patch| {
                let tile = crate::readout::tile_patch(
                    &patch.image,
                    crate::input::BEV_HEIGHT,
                    crate::input::BEV_WIDTH,
                );
                let valid = vec![true; crate::input::BEV_HEIGHT * crate::input::BEV_WIDTH];
                let map = self.costmap(&tile, &valid, &plain)?;
                Ok(map.costs().iter().sum::<f32>() / map.costs().len() as f32)
            })
            .collect::<Result<Vec<f32>>>()?;
        let (costs, trust) = crate::readout::context_readout(ctx, &patch_costs);
        self.encode_pairs_with(&pairs, &mask, size, Some((&costs, mix(trust))))
    }

    /// Encodes a context given as buffers: `pairs` `[P, 2, 3, h, w]` (as [`RawInput`]'s
    /// `context` for one sample) and its pair mask `[P]` (1 real, 0 padding).
    pub fn encode_pairs(
        &self,
        pairs: &[f32],
        pair_mask: &[f32],
        patch_size: [usize; 2],
    ) -> Result<EncodedContext> {
        self.encode_pairs_with(pairs, pair_mask, patch_size, None)
    }

    /// [`Self::encode_pairs`] with a readout: the implied cost of every patch (`[P, 2]`) and
    /// its mix with the network ([`crate::readout`]); `None`: the network's own costs.
    pub fn encode_pairs_with(
        &self,
        pairs: &[f32],
        pair_mask: &[f32],
        patch_size: [usize; 2],
        readout: Option<(&[f32], Mix)>,
    ) -> Result<EncodedContext> {
        let [ph, pw] = patch_size;
        if let Some((c, _)) = readout.filter(|(c, _)| c.len() != 2 * pair_mask.len()) {
            return Err(ModelError::Input(format!(
                "{} implied costs for {} pairs (expected two a pair)",
                c.len(),
                pair_mask.len()
            )));
        }
        let p = pair_mask.len();
        if p == 0 || pairs.len() != p * 6 * ph * pw {
            return Err(ModelError::Input(format!(
                "context: {} values for {p} pairs of {pw} x {ph} (width x height) patches",
                pairs.len()
            )));
        }
        if !pair_mask.contains(&1.0) {
            return Err(ModelError::Input("context has no real pair".into()));
        }
        let inner = self.pool.install(|| match &self.net {
            FastNet::Match(m) => {
                if !ph.is_multiple_of(8) || !pw.is_multiple_of(8) {
                    return Err(ModelError::Input(format!(
                        "patches {pw} x {ph} (width x height): match needs sides that are multiples of 8"
                    )));
                }
                Ok(ContextInner::Match(m.encode_context(
                    pairs,
                    pair_mask,
                    ph,
                    pw,
                    readout,
                    self.threads,
                )))
            }
            FastNet::Unet(u) => Ok(ContextInner::Unet(u.encode_context(
                pairs,
                pair_mask,
                ph,
                pw,
                self.threads,
            )?)),
        })?;
        Ok(EncodedContext { inner, patch_size })
    }

    /// Logits `[n_ctx, H, W]` (times the mask) of one BEV `[3, H, W]` (values in `[0, 1]`)
    /// under each encoded context.
    pub fn logits_encoded(
        &self,
        bev: &[f32],
        mask: &[f32],
        size: [usize; 2],
        contexts: &[&EncodedContext],
    ) -> Result<Vec<f32>> {
        let [h, w] = size;
        if bev.len() != 3 * h * w || mask.len() != h * w {
            return Err(ModelError::Input(format!(
                "BEV {} / mask {} values for {w} x {h} (width x height)",
                bev.len(),
                mask.len()
            )));
        }
        let mut out = vec![0.0; contexts.len() * h * w];
        // The pool moves into the worker pool's closure and back (a guard cannot cross threads).
        let mut pool = self
            .buffers
            .lock()
            .map_err(|_| ModelError::Input("buffer pool poisoned by a panic".into()))?
            .pop()
            .unwrap_or_default();
        let result = self.pool.install(|| match &self.net {
            FastNet::Match(m) => {
                if !h.is_multiple_of(8) || !w.is_multiple_of(8) {
                    return Err(ModelError::Input(format!(
                        "BEV {w} x {h} (width x height): match needs sides that are multiples of 8"
                    )));
                }
                let ctxs = contexts
                    .iter()
                    .map(|c| match &c.inner {
                        ContextInner::Match(m) => Ok(m),
                        ContextInner::Unet(_) => Err(ModelError::Input(
                            "a unet context given to a match model".into(),
                        )),
                    })
                    .collect::<Result<Vec<_>>>()?;
                m.forward(bev, mask, h, w, &ctxs, &mut out, &mut pool, self.threads);
                Ok(())
            }
            FastNet::Unet(u) => {
                let ctxs = contexts
                    .iter()
                    .map(|c| match &c.inner {
                        ContextInner::Unet(u) => Ok(u),
                        ContextInner::Match(_) => Err(ModelError::Input(
                            "a match context given to a unet model".into(),
                        )),
                    })
                    .collect::<Result<Vec<_>>>()?;
                u.forward(bev, mask, h, w, &ctxs, &mut out, &mut pool, self.threads)
            }
        });
        if let Ok(mut pools) = self.buffers.lock() {
            pools.push(pool);
        }
        result?;
        Ok(out)
    }

    /// The logits of a batch, as [`crate::PacerModel::forward`] gives them (`[B, 1, H, W]`,
    /// flattened): each sample's context is encoded and its BEV run through the network.
    pub fn logits(&self, raw: &RawInput) -> Result<Vec<f32>> {
        let [h, w] = raw.bev_size;
        let [ph, pw] = raw.patch_size;
        let (b, p) = (raw.batch, raw.n_pairs);
        let plane = h * w;
        let pair_len = p * 6 * ph * pw;
        let ones = vec![1.0; b * p];
        let pm = raw.pair_mask.as_deref().unwrap_or(&ones);
        if raw.bev.len() != b * 3 * plane
            || raw.mask.len() != b * plane
            || raw.context.len() != b * pair_len
            || pm.len() != b * p
        {
            return Err(ModelError::Input(
                "buffer lengths do not match the sizes".into(),
            ));
        }
        let mut out = Vec::with_capacity(b * plane);
        for i in 0..b {
            let ctx = self.encode_pairs(
                &raw.context[i * pair_len..(i + 1) * pair_len],
                &pm[i * p..(i + 1) * p],
                [ph, pw],
            )?;
            out.extend(self.logits_encoded(
                &raw.bev[i * 3 * plane..(i + 1) * 3 * plane],
                &raw.mask[i * plane..(i + 1) * plane],
                [h, w],
                &[&ctx],
            )?);
        }
        Ok(out)
    }

    /// The costmap of one BEV under an encoded context.
    pub fn costmap(&self, bev: &RgbImage, valid: &[bool], ctx: &EncodedContext) -> Result<Costmap> {
        let mut v = self.costmaps_encoded(bev, valid, &[ctx])?;
        v.pop()
            .ok_or_else(|| ModelError::Input("no costmap produced".into()))
    }

    /// One costmap per encoded context for the same BEV (the BEV side runs once).
    pub fn costmaps_encoded(
        &self,
        bev: &RgbImage,
        valid: &[bool],
        contexts: &[&EncodedContext],
    ) -> Result<Vec<Costmap>> {
        let (h, w) = crate::input::bev_dims(bev, valid)?;
        let plane = h * w;
        let mut rgb = vec![0.0f32; 3 * plane];
        crate::input::write_planar_rgb(bev, &mut rgb);
        let mut mask = vec![0.0f32; plane];
        crate::input::write_mask(valid, &mut mask);
        let logits = self.logits_encoded(&rgb, &mask, [h, w], contexts)?;
        logits
            .chunks_exact(plane)
            .map(|l| {
                let mut cost = vec![0.0; plane];
                math::sigmoid_into(l, &mut cost);
                Ok(Costmap::new(h, w, cost, valid.to_vec())?)
            })
            .collect()
    }

    /// One costmap per context for the same BEV: the same signature and results as
    /// [`crate::CostmapGenerator::costmaps`] (contexts encoded on every call; cache them with
    /// [`Self::encode_context`] when they repeat).
    pub fn costmaps(
        &self,
        bev: &RgbImage,
        valid: &[bool],
        contexts: &[&PreferenceContext],
    ) -> Result<Vec<Costmap>> {
        let encoded = contexts
            .iter()
            .map(|c| self.encode_context(c))
            .collect::<Result<Vec<_>>>()?;
        let refs: Vec<&EncodedContext> = encoded.iter().collect();
        self.costmaps_encoded(bev, valid, &refs)
    }
}
