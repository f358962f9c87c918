//! The baselines of the paper's evaluation as [`CostmapMethod`]s: thin adapters over
//! `pacer-baselines`, which knows nothing of the benchmark.
//!
//! - [`ClassifierMethod`]: a semantic classifier over the campus classes; the preference is the
//!   hidden ordering over its labels. It cannot name unseen terrains, so it runs on seen worlds
//!   only (unseen rows say n/a, as in the paper).
//! - [`SterlingMethod`]: the STERLING-style representation; each deployment re-fits k-means and
//!   the utility head to the hidden ordering, using labelled patches of the world's terrains
//!   (the operator ranking clusters, simulated through the patches' true labels).
//!
//! Neither reads the preference *context*: they get the ordering itself, the most favourable
//! form of the preference, so their rows are an upper bound of what those paradigms achieve.

use std::path::Path;

use burn::prelude::Device;
use image::RgbImage;
use pacer_baselines::{BaselineError, Classifier, Sterling, SterlingUtility};
use pacer_core::Costmap;
use pacer_data::Ordering;

use crate::error::{EvalError, Result};
use crate::method::{CostmapMethod, PreferenceSpec};
use crate::scenario::Env;

fn baseline_err(name: &str, e: BaselineError) -> EvalError {
    EvalError::Scenario(format!("{name}: {e}"))
}

fn not_prepared(name: &str) -> EvalError {
    EvalError::Scenario(format!("{name}: costmap asked before prepare"))
}

/// The semantic-classifier baseline.
pub struct ClassifierMethod {
    inner: Classifier,
    ordering: Option<Ordering>,
}

impl ClassifierMethod {
    /// Loads trained weights (`pacer train-baseline classifier --out DIR`).
    pub fn load(dir: &Path, device: &Device) -> Result<Self> {
        let inner = Classifier::load(dir, device).map_err(|e| baseline_err("classifier", e))?;
        Ok(ClassifierMethod {
            inner,
            ordering: None,
        })
    }
}

impl CostmapMethod for ClassifierMethod {
    fn name(&self) -> String {
        "classifier".into()
    }

    fn supports(&self, env: Env) -> bool {
        env == Env::Seen
    }

    fn uses_context(&self) -> bool {
        false
    }

    fn prepare(&mut self, pref: &PreferenceSpec<'_>) -> Result<()> {
        self.ordering = Some(pref.ordering.clone());
        Ok(())
    }

    fn costmap(&self, bev: &RgbImage, valid: &[bool]) -> Result<Costmap> {
        let ordering = self
            .ordering
            .as_ref()
            .ok_or_else(|| not_prepared("classifier"))?;
        self.inner
            .costmap(bev, valid, ordering)
            .map_err(|e| baseline_err("classifier", e))
    }
}

/// The STERLING-style baseline.
pub struct SterlingMethod {
    inner: Sterling,
    fitted: Option<SterlingUtility>,
    seed: u64,
    fits: u64,
}

impl SterlingMethod {
    /// Loads a trained encoder (`pacer train-baseline sterling --out DIR`); `seed` seeds the
    /// per-deployment k-means and utility fits.
    pub fn load(dir: &Path, device: &Device, seed: u64) -> Result<Self> {
        let inner = Sterling::load(dir, device).map_err(|e| baseline_err("sterling", e))?;
        Ok(SterlingMethod {
            inner,
            fitted: None,
            seed,
            fits: 0,
        })
    }
}

/// The bank's patches with their terrain names, in the bank's (sorted) key order.
fn labelled(pref: &PreferenceSpec<'_>) -> Vec<(RgbImage, String)> {
    pref.patches
        .keys()
        .flat_map(|k| {
            pref.patches
                .patches(k)
                .iter()
                .map(move |p| (p.image.clone(), k.to_owned()))
        })
        .collect()
}

impl CostmapMethod for SterlingMethod {
    fn name(&self) -> String {
        "sterling".into()
    }

    fn uses_context(&self) -> bool {
        false
    }

    fn prepare(&mut self, pref: &PreferenceSpec<'_>) -> Result<()> {
        let patches = labelled(pref);
        // One seed per deployment, in call order: the suite prepares methods in a fixed
        // order, so the fits are reproducible for a suite seed.
        let seed = self.seed.wrapping_mul(1_000_003).wrapping_add(self.fits);
        self.fits += 1;
        let fitted = self
            .inner
            .fit_preference(&patches, pref.ordering, seed)
            .map_err(|e| baseline_err("sterling", e))?;
        tracing::debug!(report = ?fitted.report(), "sterling fit");
        self.fitted = Some(fitted);
        Ok(())
    }

    fn costmap(&self, bev: &RgbImage, valid: &[bool]) -> Result<Costmap> {
        self.fitted
            .as_ref()
            .ok_or_else(|| not_prepared("sterling"))?
            .costmap(bev, valid)
            .map_err(|e| baseline_err("sterling", e))
    }
}
