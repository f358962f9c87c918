//! Weight files: safetensors weights with the [`ModelConfig`] as `config.json` beside them, and
//! a SHA-256 checksum of the weights as `model.safetensors.sha256` (sha256sum format, so
//! `sha256sum -c model.safetensors.sha256` checks it too).
//!
//! The config is the recipe for the architecture and the safetensors file holds only tensors,
//! so loading builds the network from `config.json` first, then fills in the weights (a weight
//! file missing a tensor, or holding one the network lacks, is refused).
//!
//! Layout: `save_model(dir)` writes `dir/model.safetensors`, its `.sha256` and
//! `dir/config.json`; `save_model(dir/name.safetensors)` writes that file, its `.sha256` and
//! `dir/config.json`, so several checkpoints of one run can share a directory and its config.
//! Each file is written through a temp file and a rename, so a crash leaves the old file or the
//! new one, never a torn one.
//!
//! Loading checks, before anything is allocated from what the file claims: the 8-byte header
//! length and the JSON header against the file's size, every tensor's offsets inside the file
//! and consistent with its shape, dtype F32, every value finite, no value beyond a trained
//! network's magnitude and not all of them zero (a checksum only says the file is the one that
//! was written, not that it is a network); then the names and shapes
//! against the configured network. A checksum file, where there is one, must match (the
//! shipped weights all have one; weights trained elsewhere may have none and load unchecked).
//! [`read_weight_file`] and [`check_weight_bytes`] run these checks on their own.

use std::ops::Range;
use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::prelude::*;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use sha2::{Digest, Sha256};

use crate::error::{ModelError, Result};
use crate::model::{ModelConfig, PacerModel};

/// File name of the weights when a directory is given.
pub const WEIGHTS_FILE: &str = "model.safetensors";
/// File name of the config, beside the weights.
pub const CONFIG_FILE: &str = "config.json";
/// Extension added to a weight file's name for its checksum file (`model.safetensors.sha256`).
pub const CHECKSUM_EXTENSION: &str = "sha256";

/// `(weights, config)` paths for a directory or a `.safetensors` path.
pub fn model_paths(path: &Path) -> (PathBuf, PathBuf) {
    let is_file = path.extension().is_some_and(|e| e == "safetensors");
    if is_file {
        let dir = path.parent().unwrap_or_else(|| Path::new(""));
        (path.to_path_buf(), dir.join(CONFIG_FILE))
    } else {
        (path.join(WEIGHTS_FILE), path.join(CONFIG_FILE))
    }
}

/// The checksum file of `weights`: its path with `.sha256` appended.
pub fn checksum_path(weights: &Path) -> PathBuf {
    let mut s = weights.as_os_str().to_owned();
    s.push(".");
    s.push(CHECKSUM_EXTENSION);
    PathBuf::from(s)
}

/// SHA-256 of `bytes` as 64 lowercase hex digits.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use std::fmt::Write;
    let digest = Sha256::digest(bytes);
    digest.iter().fold(String::with_capacity(64), |mut s, b| {
        let _ = write!(s, "{b:02x}");
        s
    })
}

/// The checksum file's content for `bytes` stored as `weights`: one `sha256sum` line,
/// `<hex>  <file name>\n`.
pub fn checksum_line(weights: &Path, bytes: &[u8]) -> String {
    let name = weights
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| WEIGHTS_FILE.to_owned());
    format!("{}  {name}\n", sha256_hex(bytes))
}

/// Writes the checksum file of `weights`, whose content is `bytes`, atomically; returns its
/// path.
pub fn write_checksum(weights: &Path, bytes: &[u8]) -> Result<PathBuf> {
    let path = checksum_path(weights);
    pacer_core::atomic_write(&path, checksum_line(weights, bytes).as_bytes())?;
    Ok(path)
}

/// Writes `bytes` as the weight file `weights` and then its checksum file, each atomically.
///
/// An old checksum file is removed first, so a crash between the two writes leaves weights
/// with no checksum (which load, unchecked), never new weights beside the old checksum.
pub fn write_weights_with_checksum(weights: &Path, bytes: &[u8]) -> Result<PathBuf> {
    let sum = checksum_path(weights);
    match std::fs::remove_file(&sum) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => {
            return Err(ModelError::Io {
                path: sum,
                source: e,
            })
        }
    }
    pacer_core::atomic_write(weights, bytes)?;
    write_checksum(weights, bytes)
}

/// Checks `bytes`, the content of `weights`, against the checksum file beside it. `Ok(true)`:
/// it matches; `Ok(false)`: there is no checksum file. A checksum file that does not match, or
/// that is not one `sha256sum` line, is an error naming both files.
pub fn verify_checksum(weights: &Path, bytes: &[u8]) -> Result<bool> {
    let sum = checksum_path(weights);
    let text = match std::fs::read(&sum) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
        Err(e) => {
            return Err(ModelError::Io {
                path: sum,
                source: e,
            })
        }
    };
    let name = weights
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let bad = |problem: String| ModelError::Weights {
        path: sum.clone(),
        problem,
    };
    let lines: Vec<&str> = std::str::from_utf8(&text)
        .map(|t| t.lines().filter(|l| !l.trim().is_empty()).collect())
        .unwrap_or_default();
    if lines.len() > 1 {
        return Err(bad(format!(
            "{} lines; a checksum file is one sha256sum line `<64 hex digits>  {name}`",
            lines.len()
        )));
    }
    let mut fields = lines
        .first()
        .map(|l| l.split_whitespace())
        .into_iter()
        .flatten();
    let expected = fields
        .next()
        .filter(|h| h.len() == 64 && h.bytes().all(|b| b.is_ascii_hexdigit()))
        .map(str::to_ascii_lowercase)
        .ok_or_else(|| {
            bad(format!(
                "not a checksum file: expected one sha256sum line `<64 hex digits>  {name}` \
                 ({} bytes found)",
                text.len()
            ))
        })?;
    // sha256sum writes `*NAME` for binary mode; a line naming another file checks nothing here.
    if let Some(named) = fields.next().map(|n| n.trim_start_matches('*')) {
        if named != name {
            return Err(bad(format!(
                "its line names `{named}`, not `{name}`: it is the checksum of another file"
            )));
        }
    }
    let found = sha256_hex(bytes);
    if found != expected {
        return Err(ModelError::Checksum {
            weights: weights.to_path_buf(),
            checksum: sum,
            detail: format!(
                "its SHA-256 is {found}, the checksum file says {expected}; restore the \
                 original file, or if you replaced the weights on purpose, regenerate the \
                 checksum (`sha256sum {name} > {name}.{CHECKSUM_EXTENSION}`) or delete it"
            ),
        });
    }
    Ok(true)
}

/// One tensor of a checked weight file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorInfo {
    /// Its name (the burn parameter path, such as `Match.dec0.conv.weight`).
    pub name: String,
    /// Its shape.
    pub shape: Vec<usize>,
    /// Where its little-endian F32 values lie in the file's bytes.
    pub bytes: Range<usize>,
}

/// A weight file read and checked by [`read_weight_file`] or [`parse_weight_bytes`]: its bytes
/// and its tensors (sorted by name).
#[derive(Debug, Clone)]
pub struct WeightFile {
    bytes: Vec<u8>,
    tensors: Vec<TensorInfo>,
}

impl WeightFile {
    /// The tensors, sorted by name.
    pub fn tensors(&self) -> &[TensorInfo] {
        &self.tensors
    }

    /// The file's bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// The file's bytes, by value.
    pub fn into_bytes(self) -> Vec<u8> {
        self.bytes
    }

    /// The values of `tensor` (one of [`Self::tensors`]), row-major.
    pub fn values(&self, tensor: &TensorInfo) -> Vec<f32> {
        f32_values(&self.bytes[tensor.bytes.clone()]).collect()
    }
}

fn f32_values(bytes: &[u8]) -> impl Iterator<Item = f32> + '_ {
    bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
}

/// The entry of one tensor in a safetensors header.
#[derive(serde::Deserialize)]
struct HeaderEntry {
    dtype: String,
    shape: Vec<u64>,
    data_offsets: [u64; 2],
}

/// The safetensors reader's own limit on the JSON header.
const MAX_HEADER_BYTES: u64 = 100_000_000;

/// Checks the bytes of a safetensors weight file and lists its tensors (sorted by name); the
/// error is the problem in words, without a file name.
///
/// Checked, in this order, with every length compared to the file's own size before anything
/// sized from the header is allocated: the 8-byte header length; a JSON header; each tensor's
/// entry (dtype F32, a shape whose F32 size is its byte range, the range inside the file);
/// the tensors cover the data without gaps or overlaps; every value is finite; the magnitudes
/// are those of a trained network ([`MAX_WEIGHT_MAGNITUDE`], not all zero).
pub fn parse_weight_bytes(bytes: &[u8]) -> std::result::Result<Vec<TensorInfo>, String> {
    let len = bytes.len();
    if len < 8 {
        return Err(format!(
            "not a safetensors file: header too small (file is {len} bytes; a safetensors \
             file starts with an 8-byte header length)"
        ));
    }
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8 bytes"));
    let rest = (len - 8) as u64;
    if len == 8 || bytes[8] != b'{' || n < 2 {
        return Err(format!(
            "not a safetensors file: no JSON header after the 8-byte header length (file is \
             {len} bytes)"
        ));
    }
    if n > MAX_HEADER_BYTES {
        return Err(format!(
            "not a safetensors file: the header length field says {n} bytes, more than the \
             {MAX_HEADER_BYTES} a safetensors reader accepts (file is {len} bytes)"
        ));
    }
    if n > rest {
        return Err(format!(
            "truncated: the header needs {} bytes, the file has {len}",
            n + 8
        ));
    }
    let n = n as usize;
    let header = std::str::from_utf8(&bytes[8..8 + n])
        .map_err(|e| format!("damaged header: not UTF-8 text ({e})"))?;
    let entries: std::collections::BTreeMap<String, serde_json::Value> =
        serde_json::from_str(header)
            .map_err(|e| format!("damaged header: not a JSON object of tensors ({e})"))?;
    let data_start = 8 + n;
    let data_len = (len - data_start) as u64;
    let mut tensors = Vec::with_capacity(entries.len());
    for (name, value) in entries {
        if name == "__metadata__" {
            let ok = value
                .as_object()
                .is_some_and(|m| m.values().all(serde_json::Value::is_string));
            if !ok {
                return Err("damaged header: __metadata__ is not a map of strings".into());
            }
            continue;
        }
        let entry: HeaderEntry = serde_json::from_value(value)
            .map_err(|e| format!("damaged header: tensor {name}: {e}"))?;
        if entry.dtype != "F32" {
            return Err(format!(
                "tensor {name} has dtype {}, expected F32",
                entry.dtype
            ));
        }
        let [s, e] = entry.data_offsets;
        let size = entry
            .shape
            .iter()
            .try_fold(4u64, |acc, &d| acc.checked_mul(d))
            .ok_or_else(|| {
                format!(
                    "damaged header: tensor {name} has shape {:?}, too large for any file",
                    entry.shape
                )
            })?;
        if e < s {
            return Err(format!(
                "damaged header: tensor {name} ends (data byte {e}) before it starts ({s})"
            ));
        }
        if e - s != size {
            return Err(format!(
                "damaged header: tensor {name} has shape {:?} ({size} bytes of F32) but {} \
                 bytes of data",
                entry.shape,
                e - s
            ));
        }
        tensors.push((name, entry.shape, s, e));
    }
    // The tensors must tile the data exactly, as the safetensors format requires; the first
    // that runs past the end of the file is the one truncation cut.
    let mut order: Vec<&(String, Vec<u64>, u64, u64)> = tensors.iter().collect();
    order.sort_by_key(|t| (t.2, t.3));
    let mut at = 0u64;
    for (name, _, s, e) in order {
        if *s != at {
            return Err(format!(
                "damaged header: tensor {name} starts at byte {}, expected {} (tensors must \
                 follow each other without gaps or overlaps)",
                (data_start as u64).saturating_add(*s),
                data_start as u64 + at
            ));
        }
        if *e > data_len {
            return Err(format!(
                "truncated: tensor {name} needs {} bytes, the file has {len}",
                (data_start as u64).saturating_add(*e)
            ));
        }
        at = *e;
    }
    if at != data_len {
        return Err(format!(
            "damaged file: {} bytes after the last tensor (it ends at byte {} of {len})",
            data_len - at,
            data_start as u64 + at
        ));
    }
    // Every offset is now inside the file, so the ranges fit in memory's index type.
    let tensors: Vec<TensorInfo> = tensors
        .into_iter()
        .map(|(name, shape, s, e)| TensorInfo {
            name,
            shape: shape.iter().map(|&d| d as usize).collect(),
            bytes: data_start + s as usize..data_start + e as usize,
        })
        .collect();
    for t in &tensors {
        let mut bad = f32_values(&bytes[t.bytes.clone()])
            .enumerate()
            .filter(|(_, v)| !v.is_finite());
        if let Some((first, v)) = bad.next() {
            let count = 1 + bad.count();
            return Err(format!(
                "tensor {} has {count} non-finite values (first at index {first}: {v})",
                t.name
            ));
        }
    }
    weight_norm_problem(bytes, &tensors).map_or(Ok(tensors), Err)
}

/// Largest magnitude a weight may have. Trained networks' weights and batch-norm statistics
/// stay far below it (the shipped models' largest is a running variance of about 600), so a
/// file beyond it was scaled or damaged, and would give a constant costmap without a word.
pub const MAX_WEIGHT_MAGNITUDE: f32 = 1e6;

/// What is wrong with the weights' magnitudes, if anything: a value beyond
/// [`MAX_WEIGHT_MAGNITUDE`], or every value zero (a wiped file; no network is all zeros). A
/// checksum cannot catch either: it only says the file is the one that was written.
fn weight_norm_problem(bytes: &[u8], tensors: &[TensorInfo]) -> Option<String> {
    let mut any_nonzero = false;
    for t in tensors {
        let mut largest = (0usize, 0f32);
        for (i, v) in f32_values(&bytes[t.bytes.clone()]).enumerate() {
            any_nonzero |= v != 0.0;
            if v.abs() > largest.1.abs() {
                largest = (i, v);
            }
        }
        if largest.1.abs() > MAX_WEIGHT_MAGNITUDE {
            return Some(format!(
                "tensor {} holds {:e} at index {}, beyond the {MAX_WEIGHT_MAGNITUDE:e} no trained \
                 network reaches (scaled or damaged weights)",
                t.name, largest.1, largest.0
            ));
        }
    }
    (!any_nonzero && !tensors.is_empty()).then(|| {
        "every weight is 0 (a wiped or never-trained file); it would give one constant costmap"
            .to_string()
    })
}

/// Reads the weight file `weights` and checks it without building a network: it exists, it
/// matches its checksum file if there is one ([`verify_checksum`]), and its bytes pass
/// [`parse_weight_bytes`].
pub fn read_weight_file(weights: &Path) -> Result<WeightFile> {
    if !weights.exists() {
        return Err(ModelError::Io {
            path: weights.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such weight file"),
        });
    }
    // A link to /dev/zero, a FIFO or a folder is refused before anything is read.
    let mut file = pacer_core::limits::open_regular_file(weights)?;
    let mut bytes = Vec::new();
    std::io::Read::read_to_end(&mut file, &mut bytes).map_err(|e| ModelError::Io {
        path: weights.to_path_buf(),
        source: e,
    })?;
    verify_checksum(weights, &bytes)?;
    let tensors = parse_weight_bytes(&bytes).map_err(|problem| ModelError::Weights {
        path: weights.to_path_buf(),
        problem,
    })?;
    Ok(WeightFile { bytes, tensors })
}

/// Runs every check loading applies to a weight file, on its bytes and no file: the file's
/// layout and values ([`parse_weight_bytes`]), then the tensors' names and shapes against the
/// network `config` describes (the fast path's loader: every tensor of the network present
/// with its shape, no other). Errors name the file `model.safetensors`. For fuzzing.
pub fn check_weight_bytes(bytes: &[u8], config: &ModelConfig) -> Result<()> {
    let path = Path::new(WEIGHTS_FILE);
    config.validate()?;
    let tensors = parse_weight_bytes(bytes).map_err(|problem| ModelError::Weights {
        path: path.to_path_buf(),
        problem,
    })?;
    let file = WeightFile {
        bytes: bytes.to_vec(),
        tensors,
    };
    crate::fast::check_weights(path, &file, config)
}

/// Saves `model`'s weights, their checksum and `config` (see the module docs for the paths);
/// returns the path of the weight file.
///
/// `config` must be the one the model was built from; the kinds are checked.
pub fn save_model(path: &Path, model: &PacerModel, config: &ModelConfig) -> Result<PathBuf> {
    if model.kind() != config.kind() {
        return Err(ModelError::Config(format!(
            "saving a {} model with a {} config",
            model.kind(),
            config.kind()
        )));
    }
    let (weights, config_path) = model_paths(path);
    save_module_weights(&weights, model)?;
    let json = serde_json::to_string_pretty(config).map_err(|e| ModelError::ConfigFile {
        path: config_path.clone(),
        source: e,
    })?;
    pacer_core::atomic_write(&config_path, json.as_bytes())?;
    Ok(weights)
}

/// Writes any burn module's weights as the safetensors file `weights` and its checksum file
/// ([`write_weights_with_checksum`]). [`save_model`] and the baselines' store use it.
pub fn save_module_weights<M: Module>(weights: &Path, module: &M) -> Result<()> {
    let err = |e: String| ModelError::Weights {
        path: weights.to_path_buf(),
        problem: e,
    };
    let mut store = SafetensorsStore::from_bytes(None);
    module
        .save_into(&mut store)
        .map_err(|e| err(e.to_string()))?;
    let bytes = store.get_bytes().map_err(|e| err(e.to_string()))?;
    write_weights_with_checksum(weights, &bytes)?;
    Ok(())
}

/// Reads the [`ModelConfig`] beside the weights at `path` (a directory or a `.safetensors`
/// file); a missing file, bad JSON, an unknown kind and invalid values are errors naming it.
pub fn load_config(path: &Path) -> Result<ModelConfig> {
    let (weights, config_path) = model_paths(path);
    let text = match std::fs::read_to_string(&config_path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let dir = weights.parent().filter(|d| !d.as_os_str().is_empty());
            let (path, what) = match dir {
                Some(d) if !d.is_dir() => (d.to_path_buf(), "no such model directory"),
                _ => (
                    config_path,
                    "no such config file (a model is config.json beside model.safetensors)",
                ),
            };
            return Err(ModelError::Io {
                path,
                source: std::io::Error::new(std::io::ErrorKind::NotFound, what),
            });
        }
        Err(e) => {
            return Err(ModelError::Io {
                path: config_path,
                source: e,
            })
        }
    };
    // Editors on Windows save UTF-8 with a byte-order mark, which JSON allows readers to skip.
    let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
    let cfg: ModelConfig =
        serde_json::from_str(text).map_err(|e| match config_shape_problem(text) {
            Some(problem) => ModelError::ConfigInvalid {
                path: config_path.clone(),
                problem,
            },
            None => ModelError::ConfigFile {
                path: config_path.clone(),
                source: e,
            },
        })?;
    cfg.validate().map_err(|e| ModelError::ConfigInvalid {
        path: config_path.clone(),
        problem: match e {
            ModelError::Config(p) => p,
            other => other.to_string(),
        },
    })?;
    Ok(cfg)
}

/// Why a config that is JSON but not a model config failed, in words serde does not find:
/// the whole file is not one object, or a field holds an object or a list where a model
/// config has a number, string or boolean. `None` for other failures (serde says them well).
fn config_shape_problem(text: &str) -> Option<String> {
    let v: serde_json::Value = serde_json::from_str(text).ok()?;
    let kind = |v: &serde_json::Value| match v {
        serde_json::Value::Array(_) => "a list",
        serde_json::Value::Object(_) => "an object",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Null => "null",
    };
    let Some(fields) = v.as_object() else {
        return Some(format!(
            "the file is {}, not one JSON object like {{\"kind\": \"match\", \"enc_width\": 16, ...}}",
            kind(&v)
        ));
    };
    fields
        .iter()
        .find(|(_, f)| f.is_object() || f.is_array())
        .map(|(name, f)| {
            format!(
                "field `{name}` is {}; a model config's fields are numbers, strings and booleans, \
                 not nested",
                kind(f)
            )
        })
}

/// Loads `weights` into `model` (built from a matching config); every tensor of the network
/// must be in the file and every tensor of the file must belong to the network. The file is
/// checked first ([`read_weight_file`]).
pub fn load_weights(model: &mut PacerModel, weights: &Path) -> Result<()> {
    load_module_weights(model, weights)
}

/// [`load_weights`] for any burn module: checks the file ([`read_weight_file`]), then loads
/// it, refusing missing tensors, extra tensors and tensors of another shape.
pub fn load_module_weights<M: Module>(module: &mut M, weights: &Path) -> Result<()> {
    load_module_weights_but(module, weights, |_| false)
}

/// [`load_weights`] for a warm start from weights saved for `saved`, a config `wanted` (the
/// model's) can start from ([`ModelConfig::can_start_from`]): the tensors `wanted` adds may be
/// missing from the file and keep their initial values. Any other config is an error.
pub fn load_weights_from(
    model: &mut PacerModel,
    weights: &Path,
    saved: &ModelConfig,
    wanted: &ModelConfig,
) -> Result<()> {
    if !wanted.can_start_from(saved) {
        return Err(ModelError::Weights {
            path: weights.to_path_buf(),
            problem: "the weights are of another network config".into(),
        });
    }
    let added = wanted.added_tensors(saved);
    load_module_weights_but(model, weights, |p| added.is_some_and(|a| p.contains(a)))
}

fn load_module_weights_but<M: Module>(
    module: &mut M,
    weights: &Path,
    new: impl Fn(&str) -> bool,
) -> Result<()> {
    let file = read_weight_file(weights)?;
    let err = |problem: String| ModelError::Weights {
        path: weights.to_path_buf(),
        problem,
    };
    let mut store = SafetensorsStore::from_bytes(Some(file.into_bytes()))
        .validate(false)
        .allow_partial(true);
    let applied = module
        .load_from(&mut store)
        .map_err(|e| err(e.to_string()))?;
    if let Some(e) = applied.errors.first() {
        let more = match applied.errors.len() {
            1 => String::new(),
            n => format!(" (and {} more)", n - 1),
        };
        return Err(err(match e {
            burn::store::ApplyError::ShapeMismatch {
                path,
                expected,
                found,
            } => format!(
                "tensor {path} has shape {:?}, the config needs {:?}{more}",
                found.as_slice(),
                expected.as_slice()
            ),
            other => format!("{other}{more}"),
        }));
    }
    let names: Vec<&str> = applied
        .missing
        .iter()
        .map(|(p, _)| p.as_str())
        .filter(|p| !new(p))
        .collect();
    if !names.is_empty() {
        return Err(err(format!(
            "missing tensors the configured network needs: {}",
            names.join(", ")
        )));
    }
    if !applied.unused.is_empty() {
        return Err(err(format!(
            "tensors not in the configured network: {}",
            applied.unused.join(", ")
        )));
    }
    Ok(())
}

/// Builds the network described by the `config.json` beside `path` on `device` and loads the
/// weights at `path` (a directory or a `.safetensors` file) into it.
pub fn load_model(path: &Path, device: &Device) -> Result<(PacerModel, ModelConfig)> {
    let cfg = load_config(path)?;
    let (weights, _) = model_paths(path);
    let mut model = cfg.init(device)?;
    load_weights(&mut model, &weights)?;
    Ok((model, cfg))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::input::{ModelInput, RawInput};
    use crate::matchnet::MatchConfig;
    use crate::unet::UnetConfig;

    fn input(dev: &Device) -> ModelInput {
        let (b, p, h, w, ph, pw) = (2, 3, 32, 64, 16, 16);
        let f = |n: usize, k: usize| (0..n).map(|i| ((i * k) % 97) as f32 / 97.0).collect();
        ModelInput::from_raw(
            RawInput {
                batch: b,
                n_pairs: p,
                bev_size: [h, w],
                patch_size: [ph, pw],
                bev: f(b * 3 * h * w, 7),
                mask: (0..b * h * w).map(|i| (i % 5 != 0) as u8 as f32).collect(),
                context: f(b * p * 2 * 3 * ph * pw, 13),
                pair_mask: None,
            },
            dev,
        )
        .unwrap()
    }

    fn small_configs() -> Vec<ModelConfig> {
        vec![
            ModelConfig::Unet(UnetConfig {
                base_width: 4,
                depth: 3,
                ctx_width: 4,
                ctx_depth: 3,
                fc_dim: 16,
                n_pairs: 3,
                ..UnetConfig::default()
            }),
            ModelConfig::Match(MatchConfig::tiny()),
        ]
    }

    #[test]
    fn round_trip_gives_bit_identical_outputs() {
        let dev = Device::flex();
        let x = input(&dev);
        for cfg in small_configs() {
            dev.seed(7);
            // One training-mode forward moves the batch-norm running statistics away from their
            // initial values, so the round trip must carry them too.
            let train_dev = Device::flex().autodiff();
            let model = cfg.init(&train_dev).unwrap();
            let _ = model.forward(&x.to_device(&train_dev));
            let model = model.valid();
            let before: Vec<f32> = model.forward(&x).into_data().try_to_vec::<f32>().unwrap();

            let dir = tempfile::tempdir().unwrap();
            let written = save_model(dir.path(), &model, &cfg).unwrap();
            assert_eq!(written, dir.path().join(WEIGHTS_FILE));
            let (loaded, cfg2) = load_model(dir.path(), &dev).unwrap();
            assert_eq!(cfg2, cfg);
            let after: Vec<f32> = loaded
                .valid()
                .forward(&x)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            assert_eq!(before.len(), after.len());
            assert!(before
                .iter()
                .zip(&after)
                .all(|(a, b)| a.to_bits() == b.to_bits()));

            // A fresh network differs, so the comparison above is not vacuous.
            let fresh: Vec<f32> = cfg
                .init(&dev)
                .unwrap()
                .valid()
                .forward(&x)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            assert!(before.iter().zip(&fresh).any(|(a, b)| a != b));

            // Named checkpoint files share the directory's config.
            let named = dir.path().join("epoch_3.safetensors");
            save_model(&named, &model, &cfg).unwrap();
            let (again, _) = load_model(&named, &dev).unwrap();
            let again: Vec<f32> = again
                .valid()
                .forward(&x)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap();
            assert_eq!(again, after);
            let names: Vec<String> = std::fs::read_dir(dir.path())
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            assert_eq!(
                names.len(),
                5,
                "weights, checksums and config, no temp files left: {names:?}"
            );
        }
    }

    #[test]
    fn mismatched_weights_and_missing_files_are_errors() {
        let dev = Device::flex();
        let cfgs = small_configs();
        let dir = tempfile::tempdir().unwrap();
        let unet = cfgs[0].init(&dev).unwrap();
        assert!(matches!(
            save_model(dir.path(), &unet, &cfgs[1]),
            Err(ModelError::Config(_))
        ));
        assert!(matches!(
            load_model(dir.path(), &dev),
            Err(ModelError::Io { .. })
        ));
        save_model(dir.path(), &unet, &cfgs[0]).unwrap();
        // The match net's config with the unet's weights.
        std::fs::write(dir.path().join(CONFIG_FILE), cfgs[1].to_json().unwrap()).unwrap();
        assert!(matches!(
            load_model(dir.path(), &dev),
            Err(ModelError::Weights { .. })
        ));
        // A wider unet: same names, other shapes.
        let wider = match &cfgs[0] {
            ModelConfig::Unet(u) => ModelConfig::Unet(UnetConfig {
                base_width: 8,
                ..u.clone()
            }),
            other => other.clone(),
        };
        std::fs::write(dir.path().join(CONFIG_FILE), wider.to_json().unwrap()).unwrap();
        assert!(load_model(dir.path(), &dev).is_err());
        std::fs::write(dir.path().join(CONFIG_FILE), "{\"kind\": ").unwrap();
        assert!(matches!(
            load_model(dir.path(), &dev),
            Err(ModelError::ConfigFile { .. })
        ));
    }

    /// A small saved match model in a temp dir: (dir, config, weight bytes).
    fn saved_small() -> (tempfile::TempDir, ModelConfig, Vec<u8>) {
        let dev = Device::flex();
        let cfg = small_configs().remove(1);
        dev.seed(3);
        let model = cfg.init(&dev).unwrap();
        let dir = tempfile::tempdir().unwrap();
        save_model(dir.path(), &model, &cfg).unwrap();
        let bytes = std::fs::read(dir.path().join(WEIGHTS_FILE)).unwrap();
        (dir, cfg, bytes)
    }

    /// `bytes` with its header and data rewritten by `f` (header as a JSON map).
    fn rebuild(
        bytes: &[u8],
        f: impl FnOnce(&mut serde_json::Map<String, serde_json::Value>, &mut Vec<u8>),
    ) -> Vec<u8> {
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
        let mut header: serde_json::Map<String, serde_json::Value> =
            serde_json::from_slice(&bytes[8..8 + n]).unwrap();
        let mut data = bytes[8 + n..].to_vec();
        f(&mut header, &mut data);
        let h = serde_json::to_vec(&header).unwrap();
        let mut out = (h.len() as u64).to_le_bytes().to_vec();
        out.extend(h);
        out.extend(data);
        out
    }

    /// The first tensor (by name) of at least 4 values whose reversed shape is another shape,
    /// with its `[start, end)` data range.
    fn reshapable(header: &serde_json::Map<String, serde_json::Value>) -> (String, usize, usize) {
        header
            .iter()
            .filter(|(k, _)| *k != "__metadata__")
            .find_map(|(k, v)| {
                let shape: Vec<u64> = serde_json::from_value(v["shape"].clone()).unwrap();
                let mut rev = shape.clone();
                rev.reverse();
                let o: [usize; 2] = serde_json::from_value(v["data_offsets"].clone()).unwrap();
                let n: u64 = shape.iter().product();
                (rev != shape && n >= 4).then(|| (k.clone(), o[0], o[1]))
            })
            .unwrap()
    }

    /// Each damage, and a substring of the error every loader must give for it.
    fn damages(good: &[u8]) -> Vec<(&'static str, Vec<u8>, &'static str)> {
        let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
        let nan_tensor = rebuild(good, |h, data| {
            let (_, s, e) = reshapable(h);
            for c in data[s..e].chunks_exact_mut(4) {
                c.copy_from_slice(&f32::NAN.to_le_bytes());
            }
        });
        let one_inf = rebuild(good, |h, data| {
            let (_, s, _) = reshapable(h);
            data[s + 12..s + 16].copy_from_slice(&f32::INFINITY.to_le_bytes());
        });
        let all_nan = rebuild(good, |_, data| {
            for c in data.chunks_exact_mut(4) {
                c.copy_from_slice(&f32::NAN.to_le_bytes());
            }
        });
        let f16 = rebuild(good, |h, _| {
            let (name, _, _) = reshapable(h);
            h[&name]["dtype"] = "F16".into();
        });
        let huge = rebuild(good, |h, _| {
            // A header claiming a 40 GB tensor at the end of a small file.
            let (name, _, _) = reshapable(h);
            let end = h
                .values()
                .filter_map(|v| v.get("data_offsets"))
                .map(|o| o[1].as_u64().unwrap())
                .max()
                .unwrap();
            h.insert(
                "huge".into(),
                serde_json::json!({"dtype": "F32", "shape": [100000, 100000],
                    "data_offsets": [end, end + 40_000_000_000u64]}),
            );
            let _ = name;
        });
        let near_max = rebuild(good, |h, _| {
            // Offsets whose sum with the header's size overflows 64 bits.
            let end = h
                .values()
                .filter_map(|v| v.get("data_offsets"))
                .map(|o| o[1].as_u64().unwrap())
                .max()
                .unwrap();
            let k = (u64::MAX - end) / 4;
            h.insert(
                "huge".into(),
                serde_json::json!({"dtype": "F32", "shape": [k],
                    "data_offsets": [end, end + 4 * k]}),
            );
        });
        let far = rebuild(good, |h, _| {
            let (name, _, _) = reshapable(h);
            let size = h[&name]["data_offsets"][1].as_u64().unwrap()
                - h[&name]["data_offsets"][0].as_u64().unwrap();
            h[&name]["data_offsets"] = serde_json::json!([u64::MAX - size, u64::MAX]);
        });
        let overflow = rebuild(good, |h, _| {
            let (name, _, _) = reshapable(h);
            h[&name]["shape"] = serde_json::json!([u64::MAX, 3]);
        });
        let gap = rebuild(good, |h, _| {
            let (name, s, e) = reshapable(h);
            h[&name]["data_offsets"] = serde_json::json!([s + 4, e + 4]);
        });
        let mut trailing = good.to_vec();
        trailing.extend([0u8; 16]);
        let mut bad_json = good.to_vec();
        bad_json[8 + n / 2] = b'\\';
        vec![
            ("empty file", vec![], "header too small (file is 0 bytes"),
            (
                "five bytes",
                good[..5].to_vec(),
                "header too small (file is 5 bytes",
            ),
            (
                "text",
                b"this is not a model at all".to_vec(),
                "not a safetensors file",
            ),
            ("zeros", vec![0u8; 4096], "not a safetensors file"),
            (
                "cut inside the header",
                good[..8 + n / 2].to_vec(),
                "truncated: the header needs",
            ),
            (
                "cut inside the data",
                good[..8 + n + (good.len() - 8 - n) / 2].to_vec(),
                "truncated: tensor",
            ),
            ("header not JSON", bad_json, "damaged header"),
            ("trailing bytes", trailing, "16 bytes after the last tensor"),
            ("dtype F16", f16, "dtype F16, expected F32"),
            ("huge tensor", huge, "truncated: tensor huge needs 40000"),
            ("shape overflow", overflow, "too large for any file"),
            (
                "offsets near 2^64",
                near_max,
                "truncated: tensor huge needs",
            ),
            ("offsets past the file", far, "damaged header: tensor"),
            ("offsets with a gap", gap, "damaged header: tensor"),
            (
                "NaN tensor",
                nan_tensor,
                "non-finite values (first at index 0: NaN)",
            ),
            (
                "one inf",
                one_inf,
                "has 1 non-finite values (first at index 3: inf)",
            ),
            ("all NaN", all_nan, "non-finite values"),
        ]
    }

    #[test]
    fn damaged_weight_files_are_refused_in_words_by_every_loader() {
        let (dir, cfg, good) = saved_small();
        assert!(parse_weight_bytes(&good).is_ok());
        check_weight_bytes(&good, &cfg).unwrap();
        let dev = Device::flex();
        let weights = dir.path().join(WEIGHTS_FILE);
        // Damaged files with no checksum beside them: the checks of the bytes must find it.
        std::fs::remove_file(checksum_path(&weights)).unwrap();
        load_model(dir.path(), &dev).unwrap();
        let mut failed = Vec::new();
        for (what, bytes, needle) in damages(&good) {
            std::fs::write(&weights, &bytes).unwrap();
            let errors = [
                (
                    "parse",
                    parse_weight_bytes(&bytes).err().unwrap_or_default(),
                ),
                (
                    "check",
                    check_weight_bytes(&bytes, &cfg)
                        .err()
                        .map(|e| e.to_string())
                        .unwrap_or_default(),
                ),
                (
                    "burn",
                    load_model(dir.path(), &dev)
                        .err()
                        .map(|e| e.to_string())
                        .unwrap_or_default(),
                ),
                (
                    "fast",
                    crate::fast::FastGenerator::load(dir.path())
                        .err()
                        .map(|e| e.to_string())
                        .unwrap_or_default(),
                ),
            ];
            for (loader, msg) in errors {
                let named = loader == "parse" || msg.contains(WEIGHTS_FILE);
                if !msg.contains(needle) || !named || msg.contains('\n') {
                    failed.push(format!("{what} / {loader}: {msg:?} lacks {needle:?}"));
                }
            }
        }
        assert!(failed.is_empty(), "{}", failed.join("\n"));
    }

    #[test]
    fn shapes_that_do_not_fit_the_config_are_named_by_both_loaders() {
        let (dir, cfg, good) = saved_small();
        let mut swapped = String::new();
        let bytes = rebuild(&good, |h, _| {
            let (name, _, _) = reshapable(h);
            let mut shape: Vec<u64> = serde_json::from_value(h[&name]["shape"].clone()).unwrap();
            shape.reverse();
            h[&name]["shape"] = serde_json::json!(shape);
            swapped = name;
        });
        // Layout and values are fine; only the network can tell.
        assert!(parse_weight_bytes(&bytes).is_ok());
        let weights = dir.path().join(WEIGHTS_FILE);
        write_weights_with_checksum(&weights, &bytes).unwrap();
        let needle = format!("tensor {swapped} has shape");
        for msg in [
            check_weight_bytes(&bytes, &cfg).unwrap_err().to_string(),
            load_model(dir.path(), &Device::flex())
                .unwrap_err()
                .to_string(),
            crate::fast::FastGenerator::load(dir.path())
                .unwrap_err()
                .to_string(),
        ] {
            assert!(
                msg.contains(&needle) && msg.contains("the config needs"),
                "{msg}"
            );
        }
        // A tensor the network lacks, and one it needs but the file lacks.
        let renamed = rebuild(&good, |h, _| {
            let v = h.remove(&swapped).unwrap();
            h.insert("Match.extra.weight".into(), v);
        });
        write_weights_with_checksum(&weights, &renamed).unwrap();
        let burn = load_model(dir.path(), &Device::flex())
            .unwrap_err()
            .to_string();
        assert!(
            burn.contains("missing tensors") && burn.contains(&swapped),
            "{burn}"
        );
        let fast = check_weight_bytes(&renamed, &cfg).unwrap_err().to_string();
        assert!(
            fast.contains("missing tensor") && fast.contains(&swapped),
            "{fast}"
        );
    }

    #[test]
    fn arbitrary_damage_never_panics() {
        use rand::{Rng, SeedableRng};
        let (_dir, cfg, good) = saved_small();
        let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
        let mut refused = 0;
        for i in 0..400 {
            let mut b = good.clone();
            match i % 4 {
                // Bytes of the header and its length.
                0 | 1 => {
                    for _ in 0..1 + i % 3 {
                        let at = rng.random_range(0..8 + n);
                        b[at] = rng.random();
                    }
                }
                2 => b.truncate(rng.random_range(0..good.len())),
                _ => {
                    let at = rng.random_range(8 + n..good.len());
                    b[at] ^= 1 << rng.random_range(0..8);
                }
            }
            if check_weight_bytes(&b, &cfg).is_err() {
                refused += 1;
            }
        }
        // Header damage and truncation are nearly always caught; flipped data bits mostly
        // still give finite values (that is what the checksum is for).
        assert!(refused > 150, "{refused}");
    }

    #[test]
    fn save_writes_a_sha256sum_checksum_and_load_checks_it() {
        let (dir, cfg, good) = saved_small();
        let weights = dir.path().join(WEIGHTS_FILE);
        let sum = checksum_path(&weights);
        assert_eq!(sum, dir.path().join("model.safetensors.sha256"));
        let line = std::fs::read_to_string(&sum).unwrap();
        assert_eq!(line, format!("{}  model.safetensors\n", sha256_hex(&good)));
        // The digest itself, against a known vector.
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert!(verify_checksum(&weights, &good).unwrap());
        let dev = Device::flex();
        load_model(dir.path(), &dev).unwrap();

        // One flipped bit of one weight: still a valid, finite file, refused by the checksum.
        let n = u64::from_le_bytes(good[..8].try_into().unwrap()) as usize;
        let mut flipped = good.clone();
        flipped[8 + n + 100] ^= 0x01;
        assert!(parse_weight_bytes(&flipped).is_ok());
        std::fs::write(&weights, &flipped).unwrap();
        for e in [
            load_model(dir.path(), &dev).unwrap_err(),
            crate::fast::FastGenerator::load(dir.path()).unwrap_err(),
        ] {
            assert!(matches!(e, ModelError::Checksum { .. }), "{e}");
            let msg = e.to_string();
            assert!(
                msg.contains("model.safetensors does not match")
                    && msg.contains("model.safetensors.sha256")
                    && msg.contains("damaged or was replaced"),
                "{msg}"
            );
        }
        // A checksum file that is not one.
        std::fs::write(&weights, &good).unwrap();
        std::fs::write(&sum, "hello\n").unwrap();
        let msg = load_model(dir.path(), &dev).unwrap_err().to_string();
        assert!(
            msg.contains("model.safetensors.sha256") && msg.contains("not a checksum file"),
            "{msg}"
        );
        // A line naming another file, or a second line, is not this file's checksum.
        let right = format!("{}  model.safetensors\n", sha256_hex(&good));
        for (text, needle) in [
            (
                format!("{}  other.safetensors\n", sha256_hex(&good)),
                "names `other.safetensors`",
            ),
            (
                format!("{right}{}  model.safetensors\n", "0".repeat(64)),
                "2 lines",
            ),
        ] {
            std::fs::write(&sum, text).unwrap();
            let msg = load_model(dir.path(), &dev).unwrap_err().to_string();
            assert!(
                msg.contains("model.safetensors.sha256") && msg.contains(needle),
                "{msg}"
            );
        }
        std::fs::write(&sum, format!("{}  *model.safetensors\n", sha256_hex(&good))).unwrap();
        load_model(dir.path(), &dev).unwrap();
        // Weights that are a link to a device are refused by name, without reading.
        #[cfg(unix)]
        {
            let linked = tempfile::tempdir().unwrap();
            std::fs::copy(
                dir.path().join(CONFIG_FILE),
                linked.path().join(CONFIG_FILE),
            )
            .unwrap();
            std::os::unix::fs::symlink("/dev/zero", linked.path().join(WEIGHTS_FILE)).unwrap();
            let msg = load_model(linked.path(), &dev).unwrap_err().to_string();
            assert!(
                msg.contains("model.safetensors") && msg.contains("regular file"),
                "{msg}"
            );
        }
        // No checksum file: user-trained weights load unchecked.
        std::fs::remove_file(&sum).unwrap();
        assert!(!verify_checksum(&weights, &flipped).unwrap());
        load_model(dir.path(), &dev).unwrap();
        // Saving again replaces a stale checksum; a named checkpoint gets its own.
        std::fs::write(&sum, format!("{}  model.safetensors\n", "0".repeat(64))).unwrap();
        let model = cfg.init(&dev).unwrap();
        save_model(dir.path(), &model, &cfg).unwrap();
        assert!(verify_checksum(&weights, &std::fs::read(&weights).unwrap()).unwrap());
        let named = dir.path().join("epoch_3.safetensors");
        save_model(&named, &model, &cfg).unwrap();
        let line = std::fs::read_to_string(dir.path().join("epoch_3.safetensors.sha256")).unwrap();
        assert!(line.ends_with("  epoch_3.safetensors\n"), "{line}");
    }

    #[test]
    fn every_shipped_weight_file_has_a_matching_checksum() {
        // Retraining a shipped model without regenerating its checksum fails here:
        // `cd models/NAME && sha256sum model.safetensors > model.safetensors.sha256`.
        let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models");
        let mut stack = vec![models];
        let mut found = Vec::new();
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else if p.extension().is_some_and(|x| x == "safetensors") {
                    found.push(p);
                }
            }
        }
        found.sort();
        let mut failed = Vec::new();
        for w in &found {
            let bytes = std::fs::read(w).unwrap();
            let ok = matches!(verify_checksum(w, &bytes), Ok(true))
                && std::fs::read_to_string(checksum_path(w)).ok() == Some(checksum_line(w, &bytes));
            if !ok {
                failed.push(w.display().to_string());
            }
            if let Err(e) = parse_weight_bytes(&bytes) {
                failed.push(format!("{}: {e}", w.display()));
            }
        }
        // default, match-phase1/2/3, unet, baselines/classifier and baselines/sterling.
        assert!(found.len() >= 7, "{found:?}");
        assert!(failed.is_empty(), "no or stale checksum: {failed:?}");
    }

    #[test]
    fn config_problems_name_the_config_file() {
        let (dir, _, _) = saved_small();
        let dev = Device::flex();
        let config = dir.path().join(CONFIG_FILE);
        let cases = [
            ("{\"kind\": ", "model config"),
            ("{\"kind\": \"resnet\"}", "unknown variant `resnet`"),
            (
                "{\"kind\": \"match\", \"enc_width\": 0, \"embed_dim\": 8, \"heads\": 2, \
                 \"dec_width\": 4}",
                "invalid model config",
            ),
        ];
        for (text, needle) in cases {
            std::fs::write(&config, text).unwrap();
            for msg in [
                load_model(dir.path(), &dev).unwrap_err().to_string(),
                crate::fast::FastGenerator::load(dir.path())
                    .unwrap_err()
                    .to_string(),
            ] {
                assert!(
                    msg.contains(&config.display().to_string()) && msg.contains(needle),
                    "{text}: {msg}"
                );
            }
        }
        std::fs::remove_file(&config).unwrap();
        let msg = load_model(dir.path(), &dev).unwrap_err().to_string();
        assert!(
            msg.contains("config.json") && msg.contains("no such config file"),
            "{msg}"
        );
        let nowhere = dir.path().join("nope");
        let msg = load_model(&nowhere, &dev).unwrap_err().to_string();
        assert!(msg.contains("nope: no such model directory"), "{msg}");
    }
}
