//! Training both baselines: data from rendered campus worlds, seeded and deterministic loops,
//! and the run record written beside the weights.
//!
//! - Classifier: class-balanced batches of bank patches (32 x 32, cut from BEV views of the
//!   training worlds, so they carry the BEV's warp and blur), cross-entropy, AdamW. Held-out
//!   accuracy is measured on banks of other worlds (other seeds, so other layouts).
//! - STERLING: batches of [`ViewPair`]s, VICReg on the projections of the two views, AdamW on
//!   encoder + projector. The held-out VICReg loss is measured on pairs from other worlds.
//!
//! Both augment each patch with a random symmetry of the square (terrain in a BEV turns with
//! the robot's heading) and, for a quarter of the patches, a mean-filled half-plane (what a
//! window at the edge of the BEV's valid area looks like at inference). The classifier also
//! gets a mild colour jitter (photos of one class differ in exposure); STERLING does not,
//! since jittering its two views independently would teach it to ignore colour, the main cue
//! between terrains. Every random choice
//! of step `s` comes from `derive_rng(seed, _, s)` and weights from the device seed, so a run
//! is the same for a seed (burn's device seed is process-wide: do not train two models at
//! once in one process).

use std::path::Path;
use std::time::Instant;

use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use image::RgbImage;
use pacer_core::{Progress, ProgressFn, TerrainLibrary};
use pacer_data::bank::{BankConfig, PatchBank};
use pacer_data::source::derive_rng;
use pacer_data::splits::TerrainSplits;
use pacer_data::world_source::WorldSource;
use pacer_data::BevCamera;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::classifier::{Classifier, ClassifierConfig, ClassifierNet};
use crate::error::{BaselineError, Result};
use crate::pairs::{viewpoint_pairs, ViewPair};
use crate::patches::{colour_jitter, dihedral, push_planar, random_mean_fill};
use crate::sterling::{labelled_patches, Projector, Sterling, SterlingConfig, SterlingEncoder};
use crate::vicreg::{vicreg, VicRegWeights};

const DOMAIN_CLS_BATCH: u64 = 0xc1a5_0001;
const DOMAIN_STE_BATCH: u64 = 0x57e1_0002;
/// Validation worlds are generated from `seed + VALIDATION_WORLD_SEED ..`.
pub const VALIDATION_WORLD_SEED: u64 = 2_000_000;

/// Where training patches come from: campus worlds rendered for training and for validation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WorldData {
    /// Training worlds.
    pub worlds: usize,
    /// Validation worlds (other seeds).
    pub val_worlds: usize,
    /// Side of each square world (pixels of 5 cm).
    pub world_size: usize,
}

impl Default for WorldData {
    fn default() -> Self {
        WorldData {
            worlds: 16,
            val_worlds: 4,
            world_size: 512,
        }
    }
}

fn campus_source(
    lib: &TerrainLibrary,
    splits: &TerrainSplits,
    data: &WorldData,
    count: usize,
    seed: u64,
) -> Result<WorldSource> {
    Ok(WorldSource::generate(
        lib,
        splits,
        count.max(1),
        data.world_size,
        seed,
        &BevCamera::default(),
    )?)
}

/// Optimiser settings shared by both loops.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Optim {
    /// Peak learning rate.
    pub lr: f64,
    /// Decoupled weight decay.
    pub weight_decay: f32,
    /// Linear warm-up steps, then cosine decay to 5 % of `lr`.
    pub warmup_steps: u64,
}

impl Optim {
    fn lr_at(&self, step: u64, total: u64) -> f64 {
        pacer_model::schedule::warmup_cosine(self.lr, 0.05, self.warmup_steps, total, step)
    }
}

/// Training configuration of the classifier.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassifierTrainConfig {
    /// Seed of weights, batches and worlds.
    pub seed: u64,
    /// Optimiser steps.
    pub steps: u64,
    /// Patches per step.
    pub batch_size: usize,
    /// Optimiser.
    pub optim: Optim,
    /// Worlds.
    pub data: WorldData,
    /// Bank patches per class from the training worlds.
    pub per_class: usize,
    /// Bank patches per class from the validation worlds.
    pub val_per_class: usize,
}

impl Default for ClassifierTrainConfig {
    fn default() -> Self {
        ClassifierTrainConfig {
            seed: 0,
            steps: 3000,
            batch_size: 64,
            optim: Optim {
                lr: 3e-3,
                weight_decay: 1e-4,
                warmup_steps: 30,
            },
            data: WorldData {
                worlds: 32,
                val_worlds: 6,
                world_size: 512,
            },
            per_class: 384,
            val_per_class: 96,
        }
    }
}

/// Labelled patches of the classifier: training and held-out banks.
#[derive(Debug, Clone)]
pub struct ClassifierData {
    /// Training patches by class.
    pub train: PatchBank,
    /// Held-out patches by class (other worlds).
    pub val: PatchBank,
}

impl ClassifierData {
    /// Banks of 32 x 32 patches of the campus classes, from training and validation worlds
    /// rendered from the textures in `terrain`.
    pub fn build(terrain: &Path, cfg: &ClassifierTrainConfig) -> Result<Self> {
        let lib = TerrainLibrary::load(terrain)?;
        let splits = TerrainSplits::new(&lib);
        let bank = |count: usize, seed: u64, per: usize| -> Result<PatchBank> {
            let src = campus_source(&lib, &splits, &cfg.data, count, seed)?;
            let bc = BankConfig {
                per_terrain: per,
                ..BankConfig::default()
            };
            Ok(PatchBank::build(&src, &bc, seed)?)
        };
        let train = bank(cfg.data.worlds, cfg.seed, cfg.per_class)?;
        let val = bank(
            cfg.data.val_worlds,
            cfg.seed + VALIDATION_WORLD_SEED,
            cfg.val_per_class,
        )?;
        Ok(ClassifierData { train, val })
    }
}

/// What a classifier run did (its `train.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassifierReport {
    /// The training configuration.
    pub config: ClassifierTrainConfig,
    /// Classes, in output order.
    pub classes: Vec<String>,
    /// Training patches per class.
    pub train_patches: Vec<usize>,
    /// Mean training loss over the last 10 % of steps.
    pub final_train_loss: f64,
    /// Accuracy on the held-out patches (class-balanced mean of per-class accuracies).
    pub val_accuracy: f64,
    /// Held-out accuracy per class (same order as `classes`; NaN-free: classes without
    /// held-out patches are left out of `val_accuracy` and reported as -1).
    pub val_per_class: Vec<f64>,
    /// Held-out patches used.
    pub val_patches: usize,
    /// Chance level (1 / classes).
    pub chance: f64,
    /// Wall time of the loop (seconds, data building excluded).
    pub wall_s: f64,
}

fn augment<R: Rng + ?Sized>(p: &RgbImage, rng: &mut R) -> RgbImage {
    let mut q = dihedral(p, rng.random_range(0..8));
    if rng.random_bool(0.25) {
        random_mean_fill(&mut q, rng);
    }
    q
}

/// One optimiser step of a baseline loop: the loss value (a non-finite one stops training as
/// diverged at `step`), then backward and the update at `lr`.
fn descend<M: Module>(
    net: M,
    optim: &mut ModuleOptimizer,
    loss: Tensor<1>,
    lr: f64,
    step: u64,
) -> Result<(M, f64)> {
    let value = f64::from(loss.clone().into_scalar::<f32>());
    if !value.is_finite() {
        return Err(BaselineError::Diverged { step, loss: value });
    }
    let grads = GradientsParams::from_grads(loss.backward(), &net);
    Ok((optim.step(lr, net, grads), value))
}

/// Trains a classifier on `data.train` (classes = its keys, sorted) and scores it on
/// `data.val`, on `device` (wrapped with autodiff for training). `progress` is called after
/// every step.
pub fn train_classifier(
    cfg: &ClassifierTrainConfig,
    data: &ClassifierData,
    device: &Device,
    progress: &mut ProgressFn<'_>,
) -> Result<(Classifier, ClassifierReport)> {
    let classes: Vec<String> = data.train.keys().map(str::to_owned).collect();
    let model_cfg = ClassifierConfig::new(classes.clone());
    model_cfg.validate()?;
    if cfg.batch_size == 0 || cfg.steps == 0 {
        return Err(BaselineError::Config(
            "steps and batch_size must be > 0".into(),
        ));
    }
    let base = device.clone();
    let dev = base.clone().autodiff();
    dev.seed(cfg.seed);
    let mut net: ClassifierNet = model_cfg.init(&dev)?;
    let mut optim = AdamWConfig::new()
        .with_weight_decay(cfg.optim.weight_decay)
        .init();
    let s = model_cfg.patch_size;
    let k = classes.len();
    let start = Instant::now();
    let mut losses = Vec::with_capacity(cfg.steps as usize);
    for step in 0..cfg.steps {
        let mut rng = derive_rng(cfg.seed, DOMAIN_CLS_BATCH, step);
        let mut pixels = Vec::with_capacity(cfg.batch_size * 3 * s * s);
        let mut onehot = vec![0.0f32; cfg.batch_size * k];
        for b in 0..cfg.batch_size {
            let c = rng.random_range(0..k);
            let bank = data.train.patches(&classes[c]);
            let p = &bank[rng.random_range(0..bank.len())].image;
            let mut q = augment(p, &mut rng);
            colour_jitter(&mut q, &mut rng);
            push_planar(&q, &mut pixels);
            onehot[b * k + c] = 1.0;
        }
        let x = Tensor::<4>::from_data(TensorData::new(pixels, [cfg.batch_size, 3, s, s]), &dev);
        let y = Tensor::<2>::from_data(TensorData::new(onehot, [cfg.batch_size, k]), &dev);
        let logp = log_softmax(net.forward(x), 1);
        let loss = (logp * y).sum().neg().div_scalar(cfg.batch_size as f64);
        let lr = cfg.optim.lr_at(step, cfg.steps);
        let value;
        (net, value) = descend(net, &mut optim, loss, lr, step)?;
        losses.push(value);
        let note = format!("loss {value:.4}");
        progress(&Progress::new("classifier", step + 1, cfg.steps).with_note(&note));
    }
    let wall_s = start.elapsed().as_secs_f64();
    let classifier = Classifier::new(net.valid(), model_cfg, base)?;
    let (val_accuracy, val_per_class, val_patches) = held_out_accuracy(&classifier, &data.val)?;
    let tail = (losses.len() / 10).max(1);
    let report = ClassifierReport {
        config: cfg.clone(),
        train_patches: classes.iter().map(|c| data.train.len_of(c)).collect(),
        classes,
        final_train_loss: losses[losses.len() - tail..].iter().sum::<f64>() / tail as f64,
        val_accuracy,
        val_per_class,
        val_patches,
        chance: 1.0 / k as f64,
        wall_s,
    };
    tracing::info!(
        "classifier: held-out accuracy {:.3} on {} patches ({:.0} s)",
        report.val_accuracy,
        report.val_patches,
        wall_s
    );
    Ok((classifier, report))
}

/// Class-balanced accuracy of `classifier` on `bank` (classes it does not know are skipped),
/// per-class accuracies (-1 where a class has no patch) and the number of patches scored.
pub fn held_out_accuracy(
    classifier: &Classifier,
    bank: &PatchBank,
) -> Result<(f64, Vec<f64>, usize)> {
    let mut per = Vec::new();
    let mut total = 0;
    for (c, name) in classifier.classes().iter().enumerate() {
        let imgs: Vec<RgbImage> = bank.patches(name).iter().map(|p| p.image.clone()).collect();
        if imgs.is_empty() {
            per.push(-1.0);
            continue;
        }
        let pred = classifier.predict(&imgs)?;
        let right = pred.iter().filter(|&&p| p == c).count();
        per.push(right as f64 / imgs.len() as f64);
        total += imgs.len();
    }
    let scored: Vec<f64> = per.iter().copied().filter(|&a| a >= 0.0).collect();
    if scored.is_empty() {
        return Err(BaselineError::Input(
            "no held-out patch of any classifier class".into(),
        ));
    }
    Ok((scored.iter().sum::<f64>() / scored.len() as f64, per, total))
}

/// Training configuration of the STERLING encoder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SterlingTrainConfig {
    /// Seed of weights, batches and worlds.
    pub seed: u64,
    /// Optimiser steps.
    pub steps: u64,
    /// Pairs per step.
    pub batch_size: usize,
    /// Optimiser.
    pub optim: Optim,
    /// Worlds.
    pub data: WorldData,
    /// Training pairs rendered up front (batches are drawn from them).
    pub pairs: usize,
    /// Held-out pairs (other worlds).
    pub val_pairs: usize,
    /// Labelled 64 x 64 patches per campus class from the validation worlds, for the
    /// cluster-purity figure of the report (0: skip).
    pub val_labelled_per_class: usize,
    /// Network.
    pub model: SterlingConfig,
    /// Loss weights.
    pub vicreg: VicRegWeights,
}

impl Default for SterlingTrainConfig {
    fn default() -> Self {
        SterlingTrainConfig {
            seed: 0,
            steps: 2000,
            batch_size: 64,
            optim: Optim {
                lr: 2e-3,
                weight_decay: 1e-4,
                warmup_steps: 30,
            },
            data: WorldData::default(),
            pairs: 6000,
            val_pairs: 256,
            val_labelled_per_class: 24,
            model: SterlingConfig::default(),
            vicreg: VicRegWeights::default(),
        }
    }
}

/// View pairs for STERLING.
#[derive(Debug, Clone)]
pub struct SterlingData {
    /// Training pairs.
    pub train: Vec<ViewPair>,
    /// Held-out pairs (other worlds).
    pub val: Vec<ViewPair>,
    /// Labelled 64 x 64 patches of the validation worlds (may be empty).
    pub val_labelled: Vec<(RgbImage, String)>,
}

impl SterlingData {
    /// Renders pairs from training and validation campus worlds made from `terrain`.
    pub fn build(terrain: &Path, cfg: &SterlingTrainConfig) -> Result<Self> {
        let lib = TerrainLibrary::load(terrain)?;
        let splits = TerrainSplits::new(&lib);
        let size = cfg.model.patch_size as u32;
        let src = campus_source(&lib, &splits, &cfg.data, cfg.data.worlds, cfg.seed)?;
        let train = viewpoint_pairs(&src, cfg.pairs, size, cfg.seed)?;
        let vseed = cfg.seed + VALIDATION_WORLD_SEED;
        let vsrc = campus_source(&lib, &splits, &cfg.data, cfg.data.val_worlds, vseed)?;
        let val = viewpoint_pairs(&vsrc, cfg.val_pairs, size, vseed)?;
        let val_labelled = labelled_patches(&vsrc, size, cfg.val_labelled_per_class, vseed)?;
        Ok(SterlingData {
            train,
            val,
            val_labelled,
        })
    }
}

/// What a STERLING run did (its `train.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SterlingReport {
    /// The training configuration.
    pub config: SterlingTrainConfig,
    /// Training pairs.
    pub train_pairs: usize,
    /// Mean training VICReg loss over the first 10 % of steps.
    pub first_train_loss: f64,
    /// Mean training VICReg loss over the last 10 % of steps.
    pub final_train_loss: f64,
    /// Held-out VICReg loss (and its unweighted terms) of the untrained encoder.
    pub val_before: ValTerms,
    /// Held-out VICReg loss (and its unweighted terms) after training.
    pub val_after: ValTerms,
    /// Cluster purity of a preference fit on the labelled held-out patches (k by
    /// silhouette), if there were any.
    pub val_cluster_purity: Option<f32>,
    /// The k the silhouette chose on them.
    pub val_k: Option<usize>,
    /// Wall time of the loop (seconds, data building excluded).
    pub wall_s: f64,
}

/// Held-out VICReg figures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ValTerms {
    /// Weighted loss.
    pub loss: f64,
    /// Invariance term.
    pub invariance: f64,
    /// Variance term.
    pub variance: f64,
    /// Covariance term.
    pub covariance: f64,
}

/// Encoder and projector trained together.
#[derive(Module, Debug)]
struct SterlingTrainNet {
    encoder: SterlingEncoder,
    projector: Projector,
}

fn pair_batch<R: Rng + ?Sized>(
    pairs: &[&ViewPair],
    augmenting: Option<&mut R>,
) -> (Vec<f32>, Vec<f32>) {
    let (mut a, mut b) = (Vec::new(), Vec::new());
    match augmenting {
        Some(rng) => {
            for p in pairs {
                push_planar(&augment(&p.a, rng), &mut a);
                push_planar(&augment(&p.b, rng), &mut b);
            }
        }
        None => {
            for p in pairs {
                push_planar(&p.a, &mut a);
                push_planar(&p.b, &mut b);
            }
        }
    }
    (a, b)
}

fn val_terms(
    net: &SterlingTrainNet,
    val: &[ViewPair],
    s: usize,
    w: &VicRegWeights,
    dev: &Device,
) -> Result<ValTerms> {
    // One batch of all held-out pairs: VICReg's variance and covariance are batch statistics,
    // so chunking would change the figure.
    let refs: Vec<&ViewPair> = val.iter().collect();
    let n = refs.len();
    if n < 2 {
        return Err(BaselineError::Input(
            "need at least two held-out pairs".into(),
        ));
    }
    let (a, b) = pair_batch::<rand_chacha::ChaCha8Rng>(&refs, None);
    let t = |v: Vec<f32>| Tensor::<4>::from_data(TensorData::new(v, [n, 3, s, s]), dev);
    let za = net.projector.forward(net.encoder.forward(t(a)));
    let zb = net.projector.forward(net.encoder.forward(t(b)));
    let terms = vicreg(za, zb, w);
    let f = |x: Tensor<1>| f64::from(x.into_scalar::<f32>());
    Ok(ValTerms {
        loss: f(terms.loss),
        invariance: f(terms.invariance),
        variance: f(terms.variance),
        covariance: f(terms.covariance),
    })
}

/// Trains the STERLING encoder with VICReg on `data.train`, on `device`. `progress` is called
/// after every step.
pub fn train_sterling(
    cfg: &SterlingTrainConfig,
    data: &SterlingData,
    device: &Device,
    progress: &mut ProgressFn<'_>,
) -> Result<(Sterling, SterlingReport)> {
    cfg.model.validate()?;
    if cfg.batch_size < 2 || cfg.steps == 0 || data.train.is_empty() {
        return Err(BaselineError::Config(
            "need steps > 0, batch_size >= 2 and training pairs".into(),
        ));
    }
    let s = cfg.model.patch_size;
    let base = device.clone();
    let dev = base.clone().autodiff();
    dev.seed(cfg.seed);
    let mut net = SterlingTrainNet {
        encoder: cfg.model.init(&dev)?,
        projector: cfg.model.init_projector(&dev)?,
    };
    let val_before = val_terms(&net.valid(), &data.val, s, &cfg.vicreg, &base)?;
    let mut optim = AdamWConfig::new()
        .with_weight_decay(cfg.optim.weight_decay)
        .init();
    let start = Instant::now();
    let mut losses = Vec::with_capacity(cfg.steps as usize);
    for step in 0..cfg.steps {
        let mut rng = derive_rng(cfg.seed, DOMAIN_STE_BATCH, step);
        let picks: Vec<&ViewPair> = (0..cfg.batch_size)
            .map(|_| &data.train[rng.random_range(0..data.train.len())])
            .collect();
        let (a, b) = pair_batch(&picks, Some(&mut rng));
        let n = picks.len();
        let t = |v: Vec<f32>| Tensor::<4>::from_data(TensorData::new(v, [n, 3, s, s]), &dev);
        let za = net.projector.forward(net.encoder.forward(t(a)));
        let zb = net.projector.forward(net.encoder.forward(t(b)));
        let loss = vicreg(za, zb, &cfg.vicreg).loss;
        let lr = cfg.optim.lr_at(step, cfg.steps);
        let value;
        (net, value) = descend(net, &mut optim, loss, lr, step)?;
        losses.push(value);
        let note = format!("VICReg {value:.3}");
        progress(&Progress::new("sterling", step + 1, cfg.steps).with_note(&note));
    }
    let wall_s = start.elapsed().as_secs_f64();
    let trained = net.valid();
    let val_after = val_terms(&trained, &data.val, s, &cfg.vicreg, &base)?;
    let sterling = Sterling::new(trained.encoder, cfg.model.clone(), base)?;
    let (val_cluster_purity, val_k) = labelled_purity(&sterling, &data.val_labelled, cfg.seed)?;
    let tail = (losses.len() / 10).max(1);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let report = SterlingReport {
        config: cfg.clone(),
        train_pairs: data.train.len(),
        first_train_loss: mean(&losses[..tail]),
        final_train_loss: mean(&losses[losses.len() - tail..]),
        val_before,
        val_after,
        val_cluster_purity,
        val_k,
        wall_s,
    };
    tracing::info!(
        "sterling: held-out VICReg {:.3} -> {:.3} ({:.0} s)",
        report.val_before.loss,
        report.val_after.loss,
        wall_s
    );
    Ok((sterling, report))
}

/// Cluster purity and chosen k of a preference fit on labelled patches (None if there are
/// fewer than 3 patches).
fn labelled_purity(
    sterling: &Sterling,
    patches: &[(RgbImage, String)],
    seed: u64,
) -> Result<(Option<f32>, Option<usize>)> {
    if patches.len() < 3 {
        return Ok((None, None));
    }
    let mut names: Vec<String> = patches.iter().map(|(_, n)| n.clone()).collect();
    names.sort();
    names.dedup();
    let ordering = pacer_data::Ordering::strict(names)?;
    let fit = sterling.fit_preference(patches, &ordering, seed)?;
    Ok((Some(fit.report().purity), Some(fit.report().k)))
}

/// Writes a trained classifier and its run record into `dir`.
pub fn save_classifier_run(dir: &Path, c: &Classifier, report: &ClassifierReport) -> Result<()> {
    c.save(dir)?;
    crate::store::write_json(&dir.join(crate::store::TRAIN_FILE), report)
}

/// Writes a trained STERLING encoder and its run record into `dir`.
pub fn save_sterling_run(dir: &Path, s: &Sterling, report: &SterlingReport) -> Result<()> {
    s.save(dir)?;
    crate::store::write_json(&dir.join(crate::store::TRAIN_FILE), report)
}
