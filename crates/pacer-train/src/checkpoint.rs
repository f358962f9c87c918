//! Checkpoints of a run directory and exact resume.
//!
//! ```text
//! RUN/train.toml                      the run's config (written once)
//! RUN/checkpoints/step-00000500/
//!     model.safetensors + config.json   weights for people and tools (pacer-model's format)
//!     model.bpk                         the same weights in burnpack, which keeps parameter ids
//!     optim.bpk                         AdamW state (keyed by those ids)
//!     meta.json                         CheckpointMeta
//! RUN/checkpoints/latest.json         {"dir": "step-00000500"}, replaced last
//! RUN/phases/phase1/                  final weights of each phase (for ablations)
//! ```
//!
//! A checkpoint directory is filled under a temporary name (`.step-N.tmp-PID`) and renamed
//! when complete; then `latest.json` is replaced atomically. A kill at any point leaves the
//! previous checkpoint intact and pointed to; the temporary directory it may leave is removed
//! by the next start or resume ([`remove_stale_temps`]). Safetensors carries no parameter identity, and AdamW's state is
//! keyed by parameter id, hence the burnpack copy for resuming.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::store::{BurnpackStore, ModuleSnapshot};
use pacer_model::{save_model, ModelConfig, PacerModel};
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};

/// What a checkpoint records besides tensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Optimiser steps done.
    pub step: u64,
    /// Phase number (1..=3) of the last step done.
    pub phase: u32,
    /// Next example index of the data stream (the stream's whole state).
    pub stream_position: u64,
    /// Seed of the run.
    pub seed: u64,
    /// Texture split version the data came from.
    pub split_version: String,
    /// Model config.
    pub model: ModelConfig,
    /// Wall time of the run up to this checkpoint, seconds.
    pub wall_s: f64,
    /// Training loss accumulated since the last metrics row (sum, count), so a resumed run
    /// reports the same row as an uninterrupted one.
    pub pending_loss: (f64, u64),
}

#[derive(Debug, Serialize, Deserialize)]
struct Latest {
    dir: String,
}

fn ck_err(path: &Path, problem: impl std::fmt::Display) -> TrainError {
    TrainError::Checkpoint {
        path: path.to_path_buf(),
        problem: problem.to_string(),
    }
}

/// `RUN/checkpoints`.
pub fn checkpoints_dir(run: &Path) -> PathBuf {
    run.join("checkpoints")
}

/// Writes a checkpoint and points `latest.json` at it; keeps the newest `keep` checkpoints.
pub fn save(
    run: &Path,
    meta: &CheckpointMeta,
    model: &PacerModel,
    optim: &ModuleOptimizer,
    keep: usize,
) -> Result<PathBuf> {
    let root = checkpoints_dir(run);
    let name = format!("step-{:08}", meta.step);
    let final_dir = root.join(&name);
    let tmp_dir = root.join(format!(".{name}.tmp-{}", std::process::id()));
    if tmp_dir.exists() {
        std::fs::remove_dir_all(&tmp_dir).map_err(|e| ck_err(&tmp_dir, e))?;
    }
    std::fs::create_dir_all(&tmp_dir).map_err(|e| ck_err(&tmp_dir, e))?;
    // BatchNorm running statistics are visited without syncing their newest update, so saving
    // the training module directly would store statistics one step old; `valid()` syncs them
    // (in the shared state, so the training module continues unchanged) and keeps parameter
    // ids, which the optimiser state refers to.
    let model = &model.valid();
    save_model(&tmp_dir, model, &meta.model)?;
    let bpk = tmp_dir.join("model.bpk");
    model
        .save_into(&mut BurnpackStore::from_file(&bpk).overwrite(true))
        .map_err(|e| ck_err(&bpk, e))?;
    let opt = tmp_dir.join("optim.bpk");
    optim.save(&opt).map_err(|e| ck_err(&opt, e))?;
    let json = serde_json::to_string_pretty(meta).map_err(|e| ck_err(&tmp_dir, e))?;
    pacer_core::atomic_write(&tmp_dir.join("meta.json"), json.as_bytes())?;
    if final_dir.exists() {
        std::fs::remove_dir_all(&final_dir).map_err(|e| ck_err(&final_dir, e))?;
    }
    std::fs::rename(&tmp_dir, &final_dir).map_err(|e| ck_err(&final_dir, e))?;
    let latest = serde_json::to_string(&Latest { dir: name }).map_err(|e| ck_err(&root, e))?;
    pacer_core::atomic_write(&root.join("latest.json"), latest.as_bytes())?;
    prune(&root, keep)?;
    Ok(final_dir)
}

/// Whether `name` is a temporary checkpoint directory name of [`save`] (`.step-N.tmp-PID`).
fn is_temp_name(name: &str) -> bool {
    name.strip_prefix(".step-")
        .and_then(|rest| rest.split_once(".tmp-"))
        .is_some_and(|(step, pid)| {
            !step.is_empty()
                && step.bytes().all(|b| b.is_ascii_digit())
                && !pid.is_empty()
                && pid.bytes().all(|b| b.is_ascii_digit())
        })
}

/// Removes the temporary checkpoint directories that a save killed mid-write left in
/// `RUN/checkpoints` (call it before a run starts or resumes, when no save is under way);
/// returns what it removed, each logged at info level.
pub fn remove_stale_temps(run: &Path) -> Result<Vec<PathBuf>> {
    let root = checkpoints_dir(run);
    let entries = match std::fs::read_dir(&root) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(ck_err(&root, e)),
    };
    let mut removed = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| ck_err(&root, e))?;
        let path = entry.path();
        let temp = entry.file_name().to_str().is_some_and(is_temp_name);
        if temp && entry.file_type().is_ok_and(|t| t.is_dir()) {
            std::fs::remove_dir_all(&path).map_err(|e| ck_err(&path, e))?;
            tracing::info!(
                "removed {}, a checkpoint whose save was interrupted",
                path.display()
            );
            removed.push(path);
        }
    }
    removed.sort();
    Ok(removed)
}

fn prune(root: &Path, keep: usize) -> Result<()> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(root)
        .map_err(|e| ck_err(root, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_dir()
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("step-"))
        })
        .collect();
    dirs.sort();
    let n = dirs.len();
    for d in dirs.into_iter().take(n.saturating_sub(keep.max(1))) {
        std::fs::remove_dir_all(&d).map_err(|e| ck_err(&d, e))?;
    }
    Ok(())
}

/// The newest complete checkpoint of a run, if any.
pub fn latest(run: &Path) -> Result<Option<PathBuf>> {
    let root = checkpoints_dir(run);
    let p = root.join("latest.json");
    let text = match std::fs::read_to_string(&p) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(ck_err(&p, e)),
    };
    let l: Latest = serde_json::from_str(&text).map_err(|e| ck_err(&p, e))?;
    let dir = root.join(l.dir);
    if !dir.join("meta.json").is_file() {
        return Err(ck_err(&dir, "latest.json points to a missing checkpoint"));
    }
    Ok(Some(dir))
}

/// The metadata of the checkpoint a resume of `run` would continue from (its newest one), if
/// any.
pub fn resume_point(run: &Path) -> Result<Option<CheckpointMeta>> {
    latest(run)?.map(|dir| read_meta(&dir)).transpose()
}

/// Reads a checkpoint's metadata.
///
/// What it records is checked, not only parsed: a phase outside 1..=3, an invalid model
/// config (found by fuzzing: `embed_dim` not divisible by `heads` parsed, and resuming then
/// failed deep inside the network) or a negative or non-finite wall time is refused here,
/// naming the file.
pub fn read_meta(dir: &Path) -> Result<CheckpointMeta> {
    let p = dir.join("meta.json");
    let text = std::fs::read_to_string(&p).map_err(|e| ck_err(&p, e))?;
    let meta: CheckpointMeta = serde_json::from_str(&text).map_err(|e| ck_err(&p, e))?;
    if !(1..=3).contains(&meta.phase) {
        return Err(ck_err(
            &p,
            format!("phase {} is not one of the phases 1..=3", meta.phase),
        ));
    }
    meta.model
        .validate()
        .map_err(|e| ck_err(&p, format!("model config: {e}")))?;
    if !(meta.wall_s.is_finite() && meta.wall_s >= 0.0) {
        return Err(ck_err(
            &p,
            format!(
                "wall_s {} is not a non-negative number of seconds",
                meta.wall_s
            ),
        ));
    }
    Ok(meta)
}

/// Loads weights (with their parameter ids) and optimiser state into freshly built ones.
///
/// `device` is the (autodiff) training device: loaded tensors land on the base device, so the
/// model is moved back and put in training mode, or BatchNorm would silently take its
/// inference path and no gradient would flow.
pub fn restore(
    dir: &Path,
    model: &mut PacerModel,
    optim: ModuleOptimizer,
    device: &burn::prelude::Device,
) -> Result<ModuleOptimizer> {
    let bpk = dir.join("model.bpk");
    model
        .load_from(&mut BurnpackStore::from_file(&bpk))
        .map_err(|e| ck_err(&bpk, unreadable(dir, e)))?;
    *model = model.valid().to_device(device).train();
    let opt = dir.join("optim.bpk");
    optim
        .load(&opt)
        .map_err(|e| ck_err(&opt, unreadable(dir, e)))
}

/// A checkpoint file burn cannot read, in words: burn says "Record I/O error: failed to fill
/// whole buffer" of a file cut short, which names neither the cause nor the way out.
fn unreadable(dir: &Path, e: impl std::fmt::Display) -> String {
    format!(
        "cannot read it, the file is truncated or damaged (a run killed while writing it, or a \
         partial copy): {e}; remove the checkpoint folder {} to resume from the one before",
        dir.display()
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batcher::raw_batch;
    use crate::config::TrainConfig;
    use crate::testutil::frame_engine;
    use burn::optim::GradientsParams;
    use burn::prelude::*;
    use pacer_data::dataset::ExampleStream;
    use pacer_data::DatasetKind;

    fn named(m: &PacerModel) -> Vec<(String, Vec<f32>)> {
        let m = &m.valid();
        let mut store = burn::store::SafetensorsStore::from_bytes(None);
        m.save_into(&mut store).unwrap();
        let bytes = store.get_bytes().unwrap();
        let t = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let mut names: Vec<_> = t.names().into_iter().cloned().collect();
        names.sort();
        names
            .iter()
            .map(|n| {
                (
                    n.clone(),
                    t.tensor(n)
                        .unwrap()
                        .data()
                        .chunks(4)
                        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                        .collect::<Vec<_>>(),
                )
            })
            .collect()
    }

    fn flat(m: &PacerModel) -> Vec<f32> {
        named(m).into_iter().flat_map(|(_, v)| v).collect()
    }

    #[test]
    fn only_save_temp_names_count_as_stale_checkpoints() {
        assert!(is_temp_name(".step-00000500.tmp-4242"));
        for n in [
            "step-00000500",
            ".step-00000500.tmp-",
            ".step-.tmp-1",
            ".step-5.tmp-1x",
            "latest.json",
            ".step-5",
        ] {
            assert!(!is_temp_name(n), "{n}");
        }
        let run = tempfile::tempdir().unwrap();
        assert!(remove_stale_temps(run.path()).unwrap().is_empty());
        let root = checkpoints_dir(run.path());
        std::fs::create_dir_all(root.join(".step-00000004.tmp-77")).unwrap();
        std::fs::write(root.join(".step-00000004.tmp-77/model.bpk"), b"partial").unwrap();
        std::fs::create_dir_all(root.join("step-00000002")).unwrap();
        let removed = remove_stale_temps(run.path()).unwrap();
        assert_eq!(removed, vec![root.join(".step-00000004.tmp-77")]);
        assert!(!root.join(".step-00000004.tmp-77").exists());
        assert!(root.join("step-00000002").is_dir());
    }

    #[test]
    fn restored_model_and_optimizer_take_the_same_step() {
        let _guard = crate::testutil::model_lock();
        let cfg = TrainConfig::smoke_preset();
        let engine = frame_engine(3, 1);
        let mut stream = ExampleStream::new(engine, 5);
        let dev = Device::flex().autodiff();
        dev.seed(3);
        let mut model = cfg.model.init(&dev).unwrap();
        let mut optim = crate::trainer::optimizer_for_tests(&cfg);
        let step = |model: PacerModel, optim: &mut ModuleOptimizer, ex: &[pacer_data::Example]| {
            let b = raw_batch(ex, None).unwrap().into_device(&dev).unwrap();
            let out = model.forward(&b.input);
            let loss = pacer_model::soft_bce_with_logits(out, b.target, b.input.mask.clone());
            let g = GradientsParams::from_grads(loss.backward(), &model);
            optim.step(1e-2, model, g)
        };
        for _ in 0..3 {
            let ex = stream.batch(&[DatasetKind::Real], 2).unwrap();
            model = step(model, &mut optim, &ex);
        }
        let dir = tempfile::tempdir().unwrap();
        let meta = CheckpointMeta {
            step: 3,
            phase: 1,
            stream_position: 6,
            seed: 0,
            split_version: "t".into(),
            model: cfg.model.clone(),
            wall_s: 0.0,
            pending_loss: (0.0, 0),
        };
        let ck = save(dir.path(), &meta, &model, &optim, 2).unwrap();
        let devices_before = format!("{:?}", model.devices());
        dev.seed(99);
        let mut model2 = cfg.model.init(&dev).unwrap();
        let mut optim2 = restore(
            &ck,
            &mut model2,
            crate::trainer::optimizer_for_tests(&cfg),
            &dev,
        )
        .unwrap();
        assert_eq!(flat(&model), flat(&model2), "weights differ after restore");
        assert_eq!(format!("{:?}", model2.devices()), devices_before);
        let ex = stream.batch(&[DatasetKind::Real], 2).unwrap();
        let a1 = named(&step(model, &mut optim, &ex));
        let b1 = named(&step(model2, &mut optim2, &ex));
        for ((n, x), (_, y)) in a1.iter().zip(&b1) {
            let d = x
                .iter()
                .zip(y)
                .map(|(p, q)| (p - q).abs())
                .fold(0.0f32, f32::max);
            assert!(d <= 1e-6, "{n}: max diff {d} after one step");
        }
        let a: Vec<f32> = a1.into_iter().flat_map(|x| x.1).collect();
        let b: Vec<f32> = b1.into_iter().flat_map(|x| x.1).collect();
        let d = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(d <= 1e-6, "max diff after one step {d}");
    }
}
