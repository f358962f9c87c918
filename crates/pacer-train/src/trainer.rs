//! The training loop: phases, validation, checkpoints, resume.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use burn::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamWConfig, ModuleOptimizer};
use burn::prelude::*;
use pacer_core::{Progress, ProgressFn};
use pacer_data::dataset::{ExampleEngine, ExampleStream};
use pacer_data::source::derive_rng;
use pacer_data::Example;
use pacer_model::fastgrad::{gradients, gradients_with_attention};
use pacer_model::{
    attention_match_loss, level_rank_hinge, save_model, soft_bce_with_logits, ModelConfig,
    PacerModel,
};
use rand::Rng;

use crate::batcher::{attention_targets, level_tensors, raw_batch};
use crate::checkpoint::{self, CheckpointMeta};
use crate::config::TrainConfig;
use crate::error::{Result, TrainError};
use crate::log::{plot_curves, read_rows, write_rows, MetricsRow};
use crate::validate::{logits, score, ValReport};

/// How to run (not part of what is trained, so not in [`TrainConfig`]).
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Run directory (created if missing).
    pub run_dir: PathBuf,
    /// Continue from the newest checkpoint of `run_dir`.
    pub resume: bool,
    /// Base (non-autodiff) device; training wraps it with autodiff.
    pub device: Device,
    /// Stop after this many steps in this invocation, as if killed (tests, time-boxed sessions).
    pub stop_after: Option<u64>,
    /// Checkpoints kept on disk.
    pub keep_checkpoints: usize,
    /// Split version of the data, recorded in checkpoints.
    pub split_version: String,
}

/// What a run did.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// Steps done in total (including earlier sessions).
    pub steps: u64,
    /// Whether every phase is complete.
    pub finished: bool,
    /// The last validation report.
    pub last_val: Option<ValReport>,
    /// Wall time of the whole run so far, seconds.
    pub wall_s: f64,
    /// Metrics rows so far.
    pub rows: Vec<MetricsRow>,
}

/// `RUN/phases/phaseN`: the weights at the end of phase N.
pub fn phase_dir(run: &Path, phase: u32) -> PathBuf {
    run.join("phases").join(format!("phase{phase}"))
}

/// `RUN/final`: the weights at the end of the last phase.
pub fn final_dir(run: &Path) -> PathBuf {
    run.join("final")
}

fn optimizer(cfg: &TrainConfig) -> ModuleOptimizer {
    let mut c = AdamWConfig::new()
        .with_beta_1(cfg.optim.beta1)
        .with_beta_2(cfg.optim.beta2)
        .with_weight_decay(cfg.optim.weight_decay);
    if let Some(n) = cfg.optim.grad_clip_norm {
        c = c.with_grad_clipping(Some(GradientClippingConfig::Norm(n)));
    }
    c.init()
}

#[cfg(test)]
pub(crate) fn optimizer_for_tests(cfg: &TrainConfig) -> ModuleOptimizer {
    optimizer(cfg)
}

/// How many pairs each sample of the batch at `step` keeps (variable-length models only).
fn pair_counts(cfg: &TrainConfig, step: u64, batch: usize) -> Option<Vec<usize>> {
    if !cfg.variable_pairs() || cfg.min_pairs == cfg.pairs {
        return None;
    }
    let mut rng = derive_rng(cfg.seed, 0x7a17_5a11, step);
    Some(
        (0..batch)
            .map(|_| rng.random_range(cfg.min_pairs..=cfg.pairs))
            .collect(),
    )
}

fn check_run_dir(run: &Path, cfg: &TrainConfig, resume: bool) -> Result<()> {
    let toml_path = run.join("train.toml");
    let text = cfg.to_toml()?;
    match std::fs::read_to_string(&toml_path) {
        Ok(existing) => {
            let stored: TrainConfig =
                toml::from_str(&existing).map_err(|e| TrainError::Config {
                    path: toml_path.clone(),
                    problem: e.to_string(),
                })?;
            if !resume {
                return Err(TrainError::Config {
                    path: run.into(),
                    problem: "run directory already holds a run: pass --resume to continue it, or choose another --run".into(),
                });
            }
            if stored != *cfg {
                return Err(TrainError::Config {
                    path: toml_path,
                    problem: "the stored config differs from the requested one; resume with the run's own config".into(),
                });
            }
            Ok(())
        }
        Err(_) => Ok(pacer_core::atomic_write(&toml_path, text.as_bytes())?),
    }
}

/// Loads the weights of `init` into `model` (fine-tuning); its config must be `expected`.
fn warm_start(model: &mut PacerModel, init: &Path, expected: &ModelConfig) -> Result<()> {
    let found = pacer_model::load_config(init)?;
    if !expected.can_start_from(&found) {
        return Err(TrainError::Config {
            path: init.into(),
            problem: "the initial weights are of another network config than `model`".into(),
        });
    }
    let (weights, _) = pacer_model::model_paths(init);
    pacer_model::load_weights_from(model, &weights, &found, expected)?;
    tracing::info!("initialised from {}", init.display());
    Ok(())
}

/// Checks `cfg` and the run directory (created if needed; an existing one must hold the same
/// run, and `--resume` needs one) and clears temp files of an interrupted checkpoint write.
fn open_run(cfg: &TrainConfig, opts: &RunOptions) -> Result<PathBuf> {
    cfg.validate()?;
    let run = opts.run_dir.as_path();
    if opts.resume && !run.join("train.toml").is_file() {
        return Err(TrainError::NothingToResume { run: run.into() });
    }
    std::fs::create_dir_all(run).map_err(|e| pacer_core::CoreError::io(run, e))?;
    check_run_dir(run, cfg, opts.resume)?;
    checkpoint::remove_stale_temps(run)?;
    Ok(run.to_path_buf())
}

/// A metrics row of a validation at `step`; the training figures (loss, learning rate,
/// throughput, wall time) are 0 for the caller to fill in.
fn metrics_row(step: u64, phase: u32, report: &ValReport) -> MetricsRow {
    MetricsRow {
        step,
        phase,
        train_loss: 0.0,
        val_bce: report.overall.bce,
        val_mre: report.overall.ranking.mre,
        val_nc1: report.overall.ranking.nc1,
        lr: 0.0,
        examples_per_s: 0.0,
        wall_s: 0.0,
    }
}

/// Trains `cfg` on examples of `engine`, validating on `val` (a fixed held-out set).
pub fn train(
    cfg: &TrainConfig,
    engine: Arc<ExampleEngine>,
    val: &[Example],
    opts: &RunOptions,
    progress: &mut ProgressFn<'_>,
) -> Result<TrainSummary> {
    let run_dir = open_run(cfg, opts)?;
    let run = run_dir.as_path();

    let dev = opts.device.clone().autodiff();
    dev.seed(cfg.seed);
    let mut model: PacerModel = cfg.model.init(&dev)?;
    let mut optim = optimizer(cfg);
    let mut step = 0u64;
    let mut wall_prev = 0.0f64;
    let mut pending = (0.0f64, 0u64);
    let csv = run.join("metrics.csv");
    let mut rows = read_rows(&csv)?;
    if opts.resume {
        if let Some(dir) = checkpoint::latest(run)? {
            let meta = checkpoint::read_meta(&dir)?;
            optim = checkpoint::restore(&dir, &mut model, optim, &dev)?;
            step = meta.step;
            wall_prev = meta.wall_s;
            pending = meta.pending_loss;
            tracing::info!("resuming {} at step {step}", dir.display());
        }
    }
    if step == 0 {
        if let Some(init) = &cfg.init {
            warm_start(&mut model, init, &cfg.model)?;
        }
    }
    rows.retain(|r| r.step <= step);

    let total = cfg.total_steps();
    let mut stream = ExampleStream::new(engine, cfg.seed);
    let session_start = Instant::now();
    let mut last_val = None;
    if step == 0 && rows.is_empty() {
        // A row before any step, so the curves (and the smoke test) start from the untrained
        // network's loss.
        let report = score(
            val,
            &logits(&model.valid(), val, cfg.batch_size, &opts.device)?,
            cfg.data.val_points,
        );
        rows.push(MetricsRow {
            train_loss: f64::NAN,
            ..metrics_row(0, cfg.phases[0].phase, &report)
        });
        last_val = Some(report);
    }
    let mut since_row = (Instant::now(), 0u64);
    let mut done_here = 0u64;
    while step < total {
        if opts.stop_after.is_some_and(|n| done_here >= n) {
            break;
        }
        let (pi, _) = cfg.locate(step);
        let phase_cfg = &cfg.phases[pi];
        let phase = phase_cfg.phase()?;
        let stage = format!("phase {}", phase_cfg.phase);
        stream.seek(step * cfg.batch_size as u64);
        let examples = stream.phase_batch(phase, cfg.batch_size)?;
        let keep = pair_counts(cfg, step, examples.len());
        let batch = raw_batch(&examples, keep.as_deref())?.into_device(&dev)?;
        let levels = if cfg.loss.rank_weight > 0.0 {
            Some(level_tensors(&examples, &dev)?)
        } else {
            None
        };
        let costmap_loss = |out: Tensor<4>| {
            let loss = soft_bce_with_logits(out.clone(), batch.target, batch.input.mask.clone());
            match levels {
                Some((levels, level_cost)) => {
                    loss + level_rank_hinge(out, levels, level_cost)
                        .mul_scalar(cfg.loss.rank_weight)
                }
                None => loss,
            }
        };
        let (loss, grads) = if cfg.loss.attention_weight > 0.0 {
            let pairs = batch.input.context.dims()[1];
            let (target, cells) = attention_targets(&examples, keep.as_deref(), pairs, &dev)?;
            gradients_with_attention(&model, &batch.input, |out, attention| {
                costmap_loss(out)
                    + attention_match_loss(attention, target, cells)
                        .mul_scalar(cfg.loss.attention_weight)
            })?
        } else {
            gradients(&model, &batch.input, cfg.grad, costmap_loss)?
        };
        let loss_value = f64::from(loss.into_scalar::<f32>());
        if !loss_value.is_finite() {
            return Err(TrainError::Diverged {
                step,
                loss: loss_value,
            });
        }
        model = optim.step(cfg.lr_at(step), model, grads);
        step += 1;
        done_here += 1;
        pending.0 += loss_value;
        pending.1 += 1;
        since_row.1 += examples.len() as u64;
        let note = format!("loss {:.4}", pending.0 / pending.1 as f64);
        progress(&Progress::new(&stage, step, total).with_note(&note));

        let (pi_next, _) = cfg.locate(step);
        let phase_end = step == total || pi_next != pi;
        if step.is_multiple_of(cfg.val_every) || phase_end {
            let eval_model = model.valid();
            let lg = logits(&eval_model, val, cfg.batch_size, &opts.device)?;
            let report = score(val, &lg, cfg.data.val_points);
            let wall = wall_prev + session_start.elapsed().as_secs_f64();
            rows.push(MetricsRow {
                train_loss: pending.0 / pending.1.max(1) as f64,
                lr: cfg.lr_at(step - 1),
                examples_per_s: since_row.1 as f64 / since_row.0.elapsed().as_secs_f64().max(1e-9),
                wall_s: wall,
                ..metrics_row(step, phase_cfg.phase, &report)
            });
            pending = (0.0, 0);
            since_row = (Instant::now(), 0);
            write_rows(&csv, &rows)?;
            plot_curves(&run.join("curves.png"), &rows)?;
            let line = format!(
                "step {step} phase {}: val BCE {:.4}, MRE {:.4}, NC1 {:.4}",
                phase_cfg.phase,
                report.overall.bce,
                report.overall.ranking.mre,
                report.overall.ranking.nc1
            );
            progress(&Progress::new(&stage, step, total).with_line(&line));
            last_val = Some(report);
        }
        if phase_end {
            save_model(&phase_dir(run, phase_cfg.phase), &model.valid(), &cfg.model)?;
        }
        if step.is_multiple_of(cfg.checkpoint_every) || phase_end {
            let meta = CheckpointMeta {
                step,
                phase: phase_cfg.phase,
                stream_position: step * cfg.batch_size as u64,
                seed: cfg.seed,
                split_version: opts.split_version.clone(),
                model: cfg.model.clone(),
                wall_s: wall_prev + session_start.elapsed().as_secs_f64(),
                pending_loss: pending,
            };
            checkpoint::save(run, &meta, &model, &optim, opts.keep_checkpoints)?;
        }
    }
    let finished = step >= total;
    if finished {
        save_model(&final_dir(run), &model.valid(), &cfg.model)?;
    }
    Ok(TrainSummary {
        steps: step,
        finished,
        last_val,
        wall_s: wall_prev + session_start.elapsed().as_secs_f64(),
        rows,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::{frame_engine, model_lock};
    use pacer_core::no_progress;
    use pacer_data::dataset::ExampleStream;
    use pacer_data::DatasetKind;

    fn val_set(engine: &Arc<ExampleEngine>) -> Vec<Example> {
        let mut s = ExampleStream::new(engine.clone(), 999);
        let mut v = s.batch(&[DatasetKind::Real], 4).unwrap();
        v.extend(s.batch(&[DatasetKind::Shuffled], 4).unwrap());
        v
    }

    fn opts(dir: &Path, resume: bool, stop_after: Option<u64>) -> RunOptions {
        RunOptions {
            run_dir: dir.to_path_buf(),
            resume,
            device: Device::flex(),
            stop_after,
            keep_checkpoints: 2,
            split_version: "test".into(),
        }
    }

    /// A run of `cfg` to its end in a fresh temporary directory (kept alive by the caller).
    fn fresh_run(
        cfg: &TrainConfig,
        engine: &Arc<ExampleEngine>,
        val: &[Example],
    ) -> (tempfile::TempDir, Result<TrainSummary>) {
        let dir = tempfile::tempdir().unwrap();
        let out = train(
            cfg,
            engine.clone(),
            val,
            &opts(dir.path(), false, None),
            &mut no_progress,
        );
        (dir, out)
    }

    fn weights(dir: &Path) -> Vec<u8> {
        std::fs::read(dir.join("model.safetensors")).unwrap()
    }

    /// Largest absolute difference between two safetensors files' f32 values, tensor by tensor.
    fn max_weight_diff(a: &[u8], b: &[u8]) -> f32 {
        let ta = safetensors::SafeTensors::deserialize(a).unwrap();
        let tb = safetensors::SafeTensors::deserialize(b).unwrap();
        let floats = |v: &[u8]| -> Vec<f32> {
            v.chunks(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        };
        let mut d = 0.0f32;
        for (name, va) in ta.tensors() {
            let vb = tb.tensor(&name).unwrap();
            for (x, y) in floats(va.data()).iter().zip(&floats(vb.data())) {
                d = d.max((x - y).abs());
            }
        }
        d
    }

    #[test]
    fn smoke_training_lowers_validation_loss() {
        let _guard = model_lock();
        let engine = frame_engine(3, 1);
        let val = val_set(&engine);
        let dir = tempfile::tempdir().unwrap();
        let cfg = TrainConfig::smoke_preset();
        let s = train(
            &cfg,
            engine,
            &val,
            &opts(dir.path(), false, None),
            &mut no_progress,
        )
        .unwrap();
        assert!(s.finished);
        let first = s.rows.first().unwrap().val_bce;
        let last = s.rows.last().unwrap().val_bce;
        assert!(
            last < first,
            "validation BCE did not fall: {first} -> {last}"
        );
        for p in 1..=3 {
            assert!(phase_dir(dir.path(), p).join("model.safetensors").is_file());
        }
        assert!(dir.path().join("curves.png").is_file());
        assert!(dir.path().join("metrics.csv").is_file());
    }

    #[test]
    fn warm_start_begins_where_the_initial_model_ended() {
        let _guard = model_lock();
        let engine = frame_engine(3, 1);
        let val = val_set(&engine);
        let mut cfg = TrainConfig::smoke_preset();
        for p in &mut cfg.phases {
            p.steps = 2;
        }
        let (a, first) = fresh_run(&cfg, &engine, &val);
        let first = first.unwrap();
        let ended = first.rows.last().unwrap().val_bce;

        let mut tuned = cfg.clone();
        tuned.init = Some(final_dir(a.path()));
        tuned.phases.truncate(1);
        let (_b, second) = fresh_run(&tuned, &engine, &val);
        let second = second.unwrap();
        // The row before any step scores the loaded weights: the first run's final ones.
        let start = second.rows.first().unwrap();
        assert_eq!(start.step, 0);
        assert!(
            (start.val_bce - ended).abs() < 1e-6,
            "{} vs {ended}",
            start.val_bce
        );

        // Weights of another network are refused with the path in the message.
        let mut other = tuned.clone();
        if let ModelConfig::Unet(u) = &mut other.model {
            u.base_width = 8;
        }
        let (_c, err) = fresh_run(&other, &engine, &val);
        let err = err.unwrap_err();
        assert!(err.to_string().contains("another network config"), "{err}");
    }

    #[test]
    fn rank_term_is_deterministic_and_changes_the_weights() {
        let _guard = model_lock();
        let engine = frame_engine(3, 1);
        let val = val_set(&engine);
        // The level tensors of a batch: one mask per level, together covering the valid pixels.
        let examples: Vec<_> = (0..2)
            .map(|i| engine.example(5, i, &[DatasetKind::Real]).unwrap())
            .collect();
        let (levels, costs) = crate::batcher::level_tensors(&examples, &Device::flex()).unwrap();
        let [b, l, h, w] = levels.dims();
        assert_eq!((b, costs.dims()), (2, [2, l]));
        assert_eq!(h * w, examples[0].target.len());
        let covered: f32 = levels.sum().into_scalar();
        let valid = examples
            .iter()
            .flat_map(|e| &e.valid)
            .filter(|&&v| v)
            .count();
        assert_eq!(covered as usize, valid);

        let mut cfg = TrainConfig::smoke_preset();
        cfg.phases.truncate(1);
        cfg.phases[0].steps = 2;
        term_is_deterministic_and_moves_the_weights(&cfg, &engine, &val, "rank", |c, w| {
            c.loss.rank_weight = w
        });
    }

    /// Two steps of `cfg` with a loss term at weight 0 and twice at weight 1 (`set` puts the
    /// weight in): the two weighted runs give the same weights, and differ from the plain one.
    fn term_is_deterministic_and_moves_the_weights(
        cfg: &TrainConfig,
        engine: &Arc<ExampleEngine>,
        val: &[Example],
        term: &str,
        set: impl Fn(&mut TrainConfig, f64),
    ) {
        let run = |weight: f64| {
            let mut c = cfg.clone();
            set(&mut c, weight);
            let (dir, run) = fresh_run(&c, engine, val);
            run.unwrap();
            weights(&final_dir(dir.path()))
        };
        let (plain, weighted, again) = (run(0.0), run(1.0), run(1.0));
        let same = max_weight_diff(&weighted, &again);
        assert!(same <= 1e-6, "same seed, weights differ by {same}");
        let moved = max_weight_diff(&plain, &weighted);
        assert!(
            moved > 1e-5,
            "the {term} term changed the weights by only {moved}"
        );
    }

    #[test]
    fn attention_term_targets_each_cells_terrain_and_changes_the_weights() {
        let _guard = model_lock();
        let engine = frame_engine(3, 1);
        let val = val_set(&engine);
        let examples: Vec<_> = (0..2)
            .map(|i| engine.example(5, i, &[DatasetKind::Real]).unwrap())
            .collect();
        // Sample 0 keeps one pair of its three, sample 1 all three.
        let keep = [1usize, 3];
        let (target, cells) =
            crate::batcher::attention_targets(&examples, Some(&keep), 3, &Device::flex()).unwrap();
        assert_eq!(target.dims(), [2, 32 * 64, 7]);
        let target: Vec<f32> = target.into_data().try_to_vec().unwrap();
        let cells: Vec<f32> = cells.into_data().try_to_vec().unwrap();
        let (mut null, mut named, mut masked) = (0, 0, 0);
        for (s, ex) in examples.iter().enumerate() {
            for cell in 0..32 * 64 {
                let (r, c) = (cell / 64 * 4 + 2, cell % 64 * 4 + 2);
                let px = r * 256 + c;
                let row = &target[(s * 2048 + cell) * 7..][..7];
                if !ex.valid[px] {
                    masked += 1;
                    assert_eq!(cells[s * 2048 + cell], 0.0);
                    continue;
                }
                assert_eq!(cells[s * 2048 + cell], 1.0);
                let terrain = &ex.terrains[ex.labels[px] as usize];
                let sum: f32 = row.iter().sum();
                assert!((sum - 1.0).abs() < 1e-6, "{row:?}");
                for (j, &v) in row[..6].iter().enumerate() {
                    let (pair, side) = (j / 2, j % 2);
                    let names = ex.pairs.get(pair).filter(|_| pair < keep[s]);
                    let of = names.map(|n| if side == 0 { &n.0 } else { &n.1 });
                    assert_eq!(
                        v > 0.0,
                        of == Some(terrain),
                        "sample {s} cell {cell} token {j}"
                    );
                }
                if row[6] > 0.0 {
                    null += 1;
                } else {
                    named += 1;
                }
            }
        }
        assert!(
            null > 0 && named > 0 && masked > 0,
            "{null} {named} {masked}"
        );

        let mut cfg = TrainConfig::smoke_preset();
        cfg.model = ModelConfig::Match(pacer_model::MatchConfig::tiny());
        cfg.phases.truncate(1);
        cfg.phases[0].steps = 2;
        term_is_deterministic_and_moves_the_weights(&cfg, &engine, &val, "attention", |c, w| {
            c.loss.attention_weight = w
        });
        // Only the match network has the attention the term reads.
        let mut unet = TrainConfig::smoke_preset();
        unet.loss.attention_weight = 0.5;
        let err = unet.validate().unwrap_err().to_string();
        assert!(err.contains("attention_weight"), "{err}");
    }

    #[test]
    fn a_match_network_warm_starts_into_its_context_prior_variant() {
        let _guard = model_lock();
        let engine = frame_engine(3, 1);
        let val = val_set(&engine);
        let small = pacer_model::MatchConfig::tiny();
        let mut cfg = TrainConfig::smoke_preset();
        cfg.model = ModelConfig::Match(small.clone());
        cfg.phases.truncate(1);
        cfg.phases[0].steps = 2;
        let (a, first) = fresh_run(&cfg, &engine, &val);
        let first = first.unwrap();
        let ended = first.rows.last().unwrap().val_bce;

        let mut wider = cfg.clone();
        wider.model = ModelConfig::Match(pacer_model::MatchConfig {
            context_prior: true,
            ..small
        });
        wider.init = Some(final_dir(a.path()));
        let (b, second) = fresh_run(&wider, &engine, &val);
        let second = second.unwrap();
        // The added modulation starts at identity: the first row scores the loaded network.
        let start = second.rows.first().unwrap().val_bce;
        assert!((start - ended).abs() < 1e-6, "{start} vs {ended}");

        // The other way round (dropping saved tensors) is still refused.
        let mut narrower = cfg.clone();
        narrower.init = Some(final_dir(b.path()));
        let (_c, err) = fresh_run(&narrower, &engine, &val);
        let err = err.unwrap_err();
        assert!(err.to_string().contains("another network config"), "{err}");
    }

    /// Issue #13: `--resume` on a directory without a run silently started a new one.
    #[test]
    fn resume_without_a_run_is_an_error_naming_the_run_dir() {
        let engine = frame_engine(3, 1);
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("does_not_exist");
        let cfg = TrainConfig::smoke_preset();
        let err = train(
            &cfg,
            engine,
            &[],
            &opts(&run, true, Some(1)),
            &mut no_progress,
        )
        .unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("no run to resume") && msg.contains("does_not_exist"),
            "{msg}"
        );
        assert!(!run.exists(), "a failed resume created {}", run.display());
    }

    /// Issue #13: a checkpoint save killed mid-write left `checkpoints/.step-N.tmp-PID/`
    /// behind for ever.
    #[test]
    fn resume_removes_stale_temp_checkpoint_dirs() {
        let _guard = model_lock();
        let engine = frame_engine(3, 1);
        let val = val_set(&engine);
        let mut cfg = TrainConfig::smoke_preset();
        for p in &mut cfg.phases {
            p.steps = 2;
        }
        cfg.checkpoint_every = 1;
        let dir = tempfile::tempdir().unwrap();
        let part = train(
            &cfg,
            engine.clone(),
            &val,
            &opts(dir.path(), false, Some(1)),
            &mut no_progress,
        )
        .unwrap();
        assert_eq!(part.steps, 1);
        let stale = checkpoint::checkpoints_dir(dir.path()).join(".step-00000002.tmp-999999");
        std::fs::create_dir_all(&stale).unwrap();
        std::fs::write(stale.join("model.bpk"), b"half a checkpoint").unwrap();
        assert_eq!(
            checkpoint::resume_point(dir.path())
                .unwrap()
                .map(|m| m.step),
            Some(1)
        );
        let resumed = train(
            &cfg,
            engine,
            &val,
            &opts(dir.path(), true, Some(1)),
            &mut no_progress,
        )
        .unwrap();
        assert_eq!(resumed.steps, 2);
        assert!(!stale.exists(), "{} survived the resume", stale.display());
    }

    #[test]
    fn killed_and_resumed_run_matches_uninterrupted_run() {
        let _guard = model_lock();
        let engine = frame_engine(3, 1);
        let val = val_set(&engine);
        let mut cfg = TrainConfig::smoke_preset();
        cfg.phases[0].steps = 6;
        cfg.phases[1].steps = 4;
        cfg.phases[2].steps = 3;
        cfg.checkpoint_every = 4;
        cfg.val_every = 5;

        let (a, full) = fresh_run(&cfg, &engine, &val);
        let full = full.unwrap();
        assert!(full.finished);

        let b = tempfile::tempdir().unwrap();
        // "Killed" after 9 steps: the last checkpoint is at step 8, step 9 is lost.
        let part = train(
            &cfg,
            engine.clone(),
            &val,
            &opts(b.path(), false, Some(9)),
            &mut no_progress,
        )
        .unwrap();
        assert!(!part.finished);
        assert_eq!(
            checkpoint::read_meta(&checkpoint::latest(b.path()).unwrap().unwrap())
                .unwrap()
                .step,
            8
        );
        // A fresh start in the same directory is refused.
        assert!(train(
            &cfg,
            engine.clone(),
            &val,
            &opts(b.path(), false, None),
            &mut no_progress
        )
        .is_err());
        let resumed = train(
            &cfg,
            engine,
            &val,
            &opts(b.path(), true, None),
            &mut no_progress,
        )
        .unwrap();
        assert!(resumed.finished);
        assert_eq!(resumed.steps, full.steps);

        let (wa, wb) = (weights(&final_dir(a.path())), weights(&final_dir(b.path())));
        // Not always bit-identical: compare values to 1e-6.
        let d = max_weight_diff(&wa, &wb);
        assert!(d <= 1e-6, "max weight diff {d}");
        // The metrics log of the resumed run equals the uninterrupted one's, step by step.
        let steps = |r: &[MetricsRow]| r.iter().map(|x| x.step).collect::<Vec<_>>();
        assert_eq!(steps(&resumed.rows), steps(&full.rows));
        for (x, y) in resumed.rows.iter().zip(&full.rows) {
            assert!((x.val_bce - y.val_bce).abs() < 1e-5, "{x:?} vs {y:?}");
            let same_loss = (x.train_loss - y.train_loss).abs() < 1e-5
                || (x.train_loss.is_nan() && y.train_loss.is_nan());
            assert!(same_loss, "{x:?} vs {y:?}");
        }
    }
}
