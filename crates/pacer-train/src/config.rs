//! [`TrainConfig`]: everything a training run depends on, stored as `train.toml` in the run
//! directory so a run can be resumed and reproduced.

use std::path::Path;

use pacer_data::augment::Augment;
use pacer_data::dataset::TargetRule;
use pacer_data::Phase;
use pacer_model::fastgrad::GradPath;
use pacer_model::ModelConfig;
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrainError};

/// AdamW and learning-rate schedule.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimConfig {
    /// Peak learning rate.
    pub lr: f64,
    /// Decoupled weight decay.
    pub weight_decay: f32,
    /// Adam beta 1.
    pub beta1: f32,
    /// Adam beta 2.
    pub beta2: f32,
    /// Linear warm-up steps at the start of each phase.
    pub warmup_steps: u64,
    /// Cosine decay within a phase down to `lr * min_lr_ratio`.
    pub min_lr_ratio: f64,
    /// Clip the global gradient norm (None: no clipping).
    pub grad_clip_norm: Option<f32>,
}

impl Default for OptimConfig {
    fn default() -> Self {
        OptimConfig {
            lr: 2e-3,
            weight_decay: 1e-4,
            beta1: 0.9,
            beta2: 0.999,
            warmup_steps: 50,
            min_lr_ratio: 0.05,
            grad_clip_norm: Some(1.0),
        }
    }
}

/// Terms of the training loss beside the soft-target BCE.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LossConfig {
    /// Weight of [`pacer_model::level_rank_hinge`] (0: BCE alone, as every shipped model).
    pub rank_weight: f64,
    /// Weight of [`pacer_model::attention_match_loss`] on the match network's cross-attention
    /// (0: none, as every shipped model). Its steps run through burn's autodiff whatever
    /// `grad` says (the fast gradients do not cover the attention as an output).
    pub attention_weight: f64,
}

/// One training phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhaseConfig {
    /// 1, 2 or 3 (the paper's phases).
    pub phase: u32,
    /// Optimiser steps in this phase.
    pub steps: u64,
    /// Peak learning rate of this phase (default: `optim.lr`).
    #[serde(default)]
    pub lr: Option<f64>,
}

impl PhaseConfig {
    /// The phase's dataset mix.
    pub fn phase(&self) -> Result<Phase> {
        Phase::from_number(self.phase).map_err(|e| TrainError::Config {
            path: "<config>".into(),
            problem: e.to_string(),
        })
    }
}

/// The worlds training examples are rendered from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DataConfig {
    /// Number of campus training worlds.
    pub worlds: usize,
    /// Side of each (square) world in pixels.
    pub world_size: u32,
    /// Patches per terrain in the banks.
    pub bank_per_terrain: usize,
    /// Number of held-out validation examples per dataset.
    pub val_examples: usize,
    /// Valid points sampled per validation example for the ranking error (paper: 500).
    pub val_points: usize,
    /// Share of examples whose context is drawn uniformly from the ordering rather than
    /// view-first ([`pacer_data::dataset::ExampleConfig::uniform_context_share`]).
    pub uniform_context_share: f64,
    /// Target rule: `"view"` (the paper's per-view ranks, the default so configs written
    /// before the option train as they did), `"context"` (one cost per terrain for the
    /// whole ordering, [`pacer_data::dataset::TargetRule::Context`]) or `"implied"` (levels of
    /// the order the context's pairs imply, [`pacer_data::dataset::TargetRule::Implied`]; needs
    /// `min_pairs = pairs`) or `"posterior"` (the context's posterior mean cost under the
    /// batch's prior, [`pacer_data::dataset::TargetRule::Posterior`]; needs
    /// `min_pairs = pairs`).
    pub target: TargetRule,
    /// Appearance augmentation ([`pacer_data::augment`]); absent = none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub augment: Option<Augment>,
}

impl Default for DataConfig {
    fn default() -> Self {
        DataConfig {
            worlds: 6,
            world_size: 1024,
            bank_per_terrain: 256,
            val_examples: 32,
            val_points: 500,
            uniform_context_share: 0.0,
            target: TargetRule::InView,
            augment: None,
        }
    }
}

/// A whole training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Network to train.
    pub model: ModelConfig,
    /// Seed of initialisation and of the data stream.
    pub seed: u64,
    /// Examples per step.
    pub batch_size: usize,
    /// Context pairs per example (the paper: 3). Models that take a variable-length context
    /// train on a random `min_pairs..=pairs` per sample.
    pub pairs: usize,
    /// Smallest context length for variable-length models.
    #[serde(default = "one")]
    pub min_pairs: usize,
    /// Optimiser.
    #[serde(default)]
    pub optim: OptimConfig,
    /// Loss terms beside BCE.
    #[serde(default)]
    pub loss: LossConfig,
    /// The phases, run in order.
    pub phases: Vec<PhaseConfig>,
    /// Validate every this many steps (and at each phase end).
    pub val_every: u64,
    /// Checkpoint every this many steps (and at each phase end).
    pub checkpoint_every: u64,
    /// Training data.
    #[serde(default)]
    pub data: DataConfig,
    /// Model directory (or `.safetensors`) whose weights start the run instead of a random
    /// initialisation (fine-tuning); its network config must equal `model`. The optimiser
    /// starts fresh.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init: Option<std::path::PathBuf>,
    /// How each step's gradients are computed: `fast` (the default: the match network's
    /// encoder and decoder by `pacer_model::fastgrad`) or `burn` (burn's autodiff throughout,
    /// the reference). Both give the same gradients up to float rounding; the run records
    /// which it used, so a resumed run keeps its bits (and `--set grad=burn` finds the key).
    #[serde(default)]
    pub grad: GradPath,
}

fn one() -> usize {
    1
}

impl TrainConfig {
    /// The shipped model's run: the context-matching network, three phases (the paper's
    /// 100 / 5 / 100 epochs scaled to about an hour of burn's training step on a 2-core CPU:
    /// 1200 / 400 / 800 steps of 16 examples; about 13 minutes with the default `grad`).
    pub fn default_preset() -> Self {
        TrainConfig {
            model: ModelConfig::Match(pacer_model::MatchConfig::default()),
            seed: 0,
            batch_size: 16,
            pairs: 3,
            min_pairs: 1,
            optim: OptimConfig::default(),
            loss: LossConfig::default(),
            phases: vec![
                PhaseConfig {
                    phase: 1,
                    steps: 1200,
                    lr: None,
                },
                PhaseConfig {
                    phase: 2,
                    steps: 400,
                    lr: Some(1e-3),
                },
                PhaseConfig {
                    phase: 3,
                    steps: 800,
                    lr: Some(1e-3),
                },
            ],
            val_every: 200,
            checkpoint_every: 100,
            data: DataConfig::default(),
            init: None,
            grad: GradPath::default(),
        }
    }

    /// `models/default-v1` (the per-view-target default before alignment v2):
    /// `models/match-phase3` (the end of the default preset's run; path relative to the
    /// repository root) trained for 600 more phase-3 steps at half the learning rate, on a
    /// fresh data seed.
    pub fn finetune_preset() -> Self {
        let mut c = Self::default_preset();
        c.seed = 1;
        c.init = Some("models/match-phase3".into());
        c.phases = vec![PhaseConfig {
            phase: 3,
            steps: 600,
            lr: Some(5e-4),
        }];
        c
    }

    /// The shipped model since alignment v2 (`models/default`): `models/default-v1` (the
    /// per-view-target model) fine-tuned on the consistent target ([`TargetRule::Context`]),
    /// with appearance augmentation, contexts of 1..=5 pairs, half of them drawn uniformly
    /// from the ordering as a deployed context is (`docs/MODEL.md` has the reasons).
    pub fn consistent_preset() -> Self {
        let mut c = Self::default_preset();
        c.seed = 2;
        c.init = Some("models/default-v1".into());
        c.pairs = 5;
        c.phases = vec![PhaseConfig {
            phase: 3,
            steps: 1000,
            lr: Some(1e-3),
        }];
        c.data.target = TargetRule::Context;
        c.data.augment = Some(Augment::default());
        c.data.uniform_context_share = 0.5;
        c
    }

    /// The paper-topology network at the CPU widths, with what it needs to read a context
    /// ([`pacer_model::UnetConfig::reads_context`]: each patch pooled apart, FiLM on the
    /// decoder), on the default preset's data (the paper's per-view target) and a shorter
    /// schedule of 600 / 400 / 600 steps, so its run fits about 40 minutes here.
    /// `models/unet-v1` (the plain topology, blind to the context) was trained by
    /// `pacer train --config models/unet-v1/train.toml`.
    pub fn unet_preset() -> Self {
        let mut c = TrainConfig {
            model: ModelConfig::Unet(pacer_model::UnetConfig::reads_context()),
            ..Self::default_preset()
        };
        for (phase, steps) in c.phases.iter_mut().zip([600, 400, 600]) {
            phase.steps = steps;
        }
        c
    }

    /// A tiny run for tests and a first try: trains in well under a minute.
    pub fn smoke_preset() -> Self {
        let model = ModelConfig::Unet(pacer_model::UnetConfig {
            base_width: 4,
            depth: 3,
            ctx_width: 4,
            ctx_depth: 3,
            fc_dim: 32,
            n_pairs: 3,
            fusion: pacer_model::Fusion::Concat,
            ctx_pool: pacer_model::CtxPool::Global,
            film: false,
        });
        TrainConfig {
            model,
            seed: 0,
            batch_size: 4,
            pairs: 3,
            min_pairs: 1,
            optim: OptimConfig {
                lr: 5e-3,
                warmup_steps: 5,
                ..OptimConfig::default()
            },
            loss: LossConfig::default(),
            phases: vec![
                PhaseConfig {
                    phase: 1,
                    steps: 30,
                    lr: None,
                },
                PhaseConfig {
                    phase: 2,
                    steps: 10,
                    lr: None,
                },
                PhaseConfig {
                    phase: 3,
                    steps: 10,
                    lr: None,
                },
            ],
            val_every: 25,
            checkpoint_every: 20,
            data: DataConfig {
                worlds: 2,
                world_size: 512,
                bank_per_terrain: 32,
                val_examples: 4,
                val_points: 200,
                ..DataConfig::default()
            },
            init: None,
            grad: GradPath::default(),
        }
    }

    /// A preset by name (`default`, `consistent`, `finetune`, `unet`, `smoke`).
    pub fn preset(name: &str) -> Result<Self> {
        let preset: Preset = name.parse()?;
        Ok(preset.config())
    }

    /// Reads a TOML config file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| TrainError::Config {
            path: path.into(),
            problem: e.to_string(),
        })?;
        let cfg: TrainConfig = toml::from_str(&text).map_err(|e| TrainError::Config {
            path: path.into(),
            problem: e.to_string(),
        })?;
        cfg.validate().map_err(|e| match e {
            TrainError::Config { problem, .. } => TrainError::Config {
                path: path.into(),
                problem,
            },
            other => other,
        })?;
        Ok(cfg)
    }

    /// The config as TOML text.
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(self).map_err(|e| TrainError::Config {
            path: "<config>".into(),
            problem: e.to_string(),
        })
    }

    /// Checks values that would otherwise fail deep inside the loop.
    pub fn validate(&self) -> Result<()> {
        let bad = |problem: String| {
            Err(TrainError::Config {
                path: "<config>".into(),
                problem,
            })
        };
        self.model.validate()?;
        if self.batch_size == 0 {
            return bad("batch_size must be positive".into());
        }
        if !(1..=pacer_data::dataset::MAX_PAIRS).contains(&self.pairs) {
            return bad(format!("pairs must be 1..=8, got {}", self.pairs));
        }
        if self.min_pairs == 0 || self.min_pairs > self.pairs {
            return bad(format!(
                "min_pairs must be 1..=pairs ({}), got {}",
                self.pairs, self.min_pairs
            ));
        }
        if matches!(
            self.data.target,
            TargetRule::Implied | TargetRule::Posterior
        ) && self.min_pairs != self.pairs
        {
            return bad(format!(
                "data.target = \"{}\" needs min_pairs = pairs ({}), got {}: the target \
                 follows the pairs an example was made with, so none may be dropped",
                if self.data.target == TargetRule::Implied {
                    "implied"
                } else {
                    "posterior"
                },
                self.pairs,
                self.min_pairs
            ));
        }
        if self.phases.is_empty() {
            return bad("at least one phase is needed".into());
        }
        for p in &self.phases {
            p.phase()?;
        }
        if self.val_every == 0 || self.checkpoint_every == 0 {
            return bad("val_every and checkpoint_every must be positive".into());
        }
        if self.optim.lr.is_nan() || self.optim.lr <= 0.0 {
            return bad(format!("optim.lr must be positive, got {}", self.optim.lr));
        }
        let aw = self.loss.attention_weight;
        if !(aw.is_finite() && aw >= 0.0) {
            return bad(format!("loss.attention_weight must be >= 0, got {aw}"));
        }
        if aw > 0.0 && !matches!(self.model, ModelConfig::Match(_)) {
            return bad("loss.attention_weight needs the match network's cross-attention".into());
        }
        Ok(())
    }

    /// Total steps over all phases.
    pub fn total_steps(&self) -> u64 {
        self.phases.iter().map(|p| p.steps).sum()
    }

    /// `(phase index, step within phase)` of a global step.
    pub fn locate(&self, step: u64) -> (usize, u64) {
        let mut start = 0;
        for (i, p) in self.phases.iter().enumerate() {
            if step < start + p.steps {
                return (i, step - start);
            }
            start += p.steps;
        }
        (
            self.phases.len().saturating_sub(1),
            step.saturating_sub(start),
        )
    }

    /// Learning rate at a global step: linear warm-up then cosine decay, restarted per phase.
    pub fn lr_at(&self, step: u64) -> f64 {
        let (i, s) = self.locate(step);
        let phase = &self.phases[i];
        let peak = phase.lr.unwrap_or(self.optim.lr);
        let warm = self.optim.warmup_steps.min(phase.steps / 2);
        pacer_model::schedule::warmup_cosine(peak, self.optim.min_lr_ratio, warm, phase.steps, s)
    }

    /// Whether the model takes a variable number of pairs (and trains on random lengths).
    pub fn variable_pairs(&self) -> bool {
        matches!(self.model, ModelConfig::Match(_))
    }

    /// Applies `key=value` overrides (dotted keys into the TOML form), e.g. `batch_size=8`,
    /// `optim.lr=0.001`, `phases.0.steps=100`.
    pub fn with_overrides(&self, overrides: &[String]) -> Result<Self> {
        let mut value = toml::Value::try_from(self).map_err(|e| TrainError::Config {
            path: "<override>".into(),
            problem: e.to_string(),
        })?;
        for ov in overrides {
            let bad = |problem: String| TrainError::Config {
                path: "<override>".into(),
                problem: format!("`{ov}`: {problem}"),
            };
            let (key, raw) = ov
                .split_once('=')
                .ok_or_else(|| bad("expected KEY=VALUE".into()))?;
            let new: toml::Value = raw
                .parse::<toml::Value>()
                .or_else(|_| {
                    format!("v = {raw}")
                        .parse::<toml::Table>()
                        .map(|t| t["v"].clone())
                })
                .unwrap_or_else(|_| toml::Value::String(raw.to_owned()));
            let mut slot = &mut value;
            for part in key.split('.') {
                slot = match slot {
                    toml::Value::Table(t) => t
                        .get_mut(part)
                        .ok_or_else(|| bad(format!("no key `{part}`")))?,
                    toml::Value::Array(a) => {
                        let i: usize = part
                            .parse()
                            .map_err(|_| bad(format!("`{part}` is not an index")))?;
                        a.get_mut(i)
                            .ok_or_else(|| bad(format!("index {i} out of range")))?
                    }
                    _ => return Err(bad(format!("`{part}` is not inside a table"))),
                };
            }
            *slot = new;
        }
        let cfg: TrainConfig =
            value
                .try_into()
                .map_err(|e: toml::de::Error| TrainError::Config {
                    path: "<override>".into(),
                    problem: e.to_string(),
                })?;
        cfg.validate()?;
        Ok(cfg)
    }
}

/// The named starting configurations of `pacer train --preset`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Preset {
    /// The per-view-target base: the context-matching network, three phases (1200 / 400 /
    /// 800 steps), about 13 minutes on 2 cores.
    Default,
    /// Continue `models/default-v1` on the consistent target into the shipped
    /// `models/default`.
    Consistent,
    /// Continue `models/match-phase3` into `models/default-v1` (600 phase-3 steps).
    Finetune,
    /// The paper-topology network, with per-patch context pooling and FiLM so it reads the
    /// context, on a shorter schedule (about 40 minutes).
    Unet,
    /// Tiny: trains in well under a minute (tests, a first try).
    Smoke,
}

impl Preset {
    /// Every preset.
    pub const ALL: [Preset; 5] = [
        Preset::Default,
        Preset::Consistent,
        Preset::Finetune,
        Preset::Unet,
        Preset::Smoke,
    ];

    /// Lower-case name.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Default => "default",
            Preset::Consistent => "consistent",
            Preset::Finetune => "finetune",
            Preset::Unet => "unet",
            Preset::Smoke => "smoke",
        }
    }

    /// The configuration it names.
    pub fn config(self) -> TrainConfig {
        match self {
            Preset::Default => TrainConfig::default_preset(),
            Preset::Consistent => TrainConfig::consistent_preset(),
            Preset::Finetune => TrainConfig::finetune_preset(),
            Preset::Unet => TrainConfig::unet_preset(),
            Preset::Smoke => TrainConfig::smoke_preset(),
        }
    }
}

impl std::str::FromStr for Preset {
    type Err = TrainError;
    fn from_str(name: &str) -> Result<Self> {
        Preset::ALL
            .into_iter()
            .find(|p| p.name() == name)
            .ok_or_else(|| TrainError::Config {
                path: "<preset>".into(),
                problem: format!(
                    "unknown preset `{name}` (expected {})",
                    Preset::ALL.map(Preset::name).join(", ")
                ),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_validate_and_round_trip_through_toml() {
        for p in Preset::ALL.map(Preset::name) {
            let c = TrainConfig::preset(p).unwrap();
            c.validate().unwrap();
            let text = c.to_toml().unwrap();
            let back: TrainConfig = toml::from_str(&text).unwrap();
            assert_eq!(back, c);
        }
        assert!(TrainConfig::preset("huge").is_err());
    }

    #[test]
    fn locate_and_lr_schedule() {
        let c = TrainConfig::smoke_preset(); // 30 + 10 + 10 steps, warm-up 5
        assert_eq!(c.locate(0), (0, 0));
        assert_eq!(c.locate(29), (0, 29));
        assert_eq!(c.locate(30), (1, 0));
        assert_eq!(c.locate(49), (2, 9));
        let peak = c.optim.lr;
        assert!((c.lr_at(0) - peak / 5.0).abs() < 1e-12);
        assert!((c.lr_at(4) - peak).abs() < 1e-12);
        assert!(c.lr_at(29) < c.lr_at(10));
        assert!(c.lr_at(29) >= peak * c.optim.min_lr_ratio - 1e-12);
        // Phase 2 restarts with its own warm-up.
        assert!(c.lr_at(30) < c.lr_at(33));
    }

    #[test]
    fn overrides_set_nested_values_and_reject_unknown_keys() {
        let c = TrainConfig::smoke_preset();
        let o = c
            .with_overrides(&[
                "batch_size=2".into(),
                "optim.lr=0.01".into(),
                "phases.1.steps=3".into(),
            ])
            .unwrap();
        assert_eq!(o.batch_size, 2);
        assert_eq!(o.optim.lr, 0.01);
        assert_eq!(o.phases[1].steps, 3);
        assert!(c.with_overrides(&["nope=1".into()]).is_err());
        assert!(c.with_overrides(&["batch_size=0".into()]).is_err());
        assert!(c.with_overrides(&["batch_size".into()]).is_err());
        // The gradient path: a string value, and `fast` for configs written before it existed.
        assert_eq!(c.grad, GradPath::Fast);
        let b = c.with_overrides(&["grad=burn".into()]).unwrap();
        assert_eq!(b.grad, GradPath::Burn);
        assert!(c.with_overrides(&["grad=slow".into()]).is_err());
        let old = toml::to_string(&c)
            .unwrap()
            .replace("grad = \"fast\"\n", "");
        assert!(!old.contains("grad ="));
        assert_eq!(
            toml::from_str::<TrainConfig>(&old).unwrap().grad,
            GradPath::Fast
        );
    }

    #[test]
    fn implied_target_refuses_dropped_pairs() {
        let c = TrainConfig::smoke_preset().with_overrides(&[
            "data.target=\"implied\"".into(),
            "pairs=3".into(),
            "min_pairs=3".into(),
        ]);
        assert_eq!(c.unwrap().data.target, TargetRule::Implied);
        let err = TrainConfig::smoke_preset()
            .with_overrides(&[
                "data.target=\"implied\"".into(),
                "pairs=3".into(),
                "min_pairs=1".into(),
            ])
            .unwrap_err()
            .to_string();
        assert!(err.contains("min_pairs = pairs"), "{err}");
    }
}
