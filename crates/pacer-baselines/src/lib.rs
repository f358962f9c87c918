//! The two baselines of the paper's section VI, trained and run on pacer's worlds:
//!
//! - [`Classifier`] (the semantics-based baseline): a patch classifier over the campus
//!   classes; its costmap gives each pixel the ordering cost of its predicted class
//!   ([`Classifier::costmap`]). It cannot express preferences over terrains it was not
//!   trained on.
//! - [`Sterling`] (the representation-learning baseline, Karnan et al., CoRL 2023): a patch
//!   encoder trained self-supervised with VICReg between two views of the same ground;
//!   [`Sterling::fit_preference`] clusters labelled patches (k by silhouette), ranks the
//!   clusters by the ordering and regresses a small utility head, refitted for every
//!   preference ([`SterlingUtility::costmap`]).
//!
//! Both produce [`pacer_core::Costmap`]s from a BEV and its validity mask by scoring a grid of
//! sliding windows in one batch ([`windows`]). Weights live in a folder as
//! `model.safetensors` + `config.json` (+ `train.json`, the run record), see [`store`];
//! `pacer train-baseline classifier|sterling` trains them ([`train`]).
//!
//! ```no_run
//! use burn::prelude::Device;
//! use pacer_baselines::{Classifier, Sterling};
//! # fn main() -> pacer_baselines::Result<()> {
//! let dev = Device::flex();
//! let classifier = Classifier::load(&pacer_baselines::bundled_dir("classifier"), &dev)?;
//! let sterling = Sterling::load(&pacer_baselines::bundled_dir("sterling"), &dev)?;
//! # let _ = (classifier, sterling);
//! # Ok(()) }
//! ```

mod classifier;
pub mod error;
pub mod kmeans;
mod net;
pub mod pairs;
mod patches;
pub mod sterling;
pub mod store;
pub mod train;
pub mod utility;
pub mod vicreg;
mod windows;

pub use classifier::{Classifier, ClassifierConfig};
pub use error::{BaselineError, Result};
pub use sterling::{FitReport, PreferenceFit, Sterling, SterlingConfig, SterlingUtility};

/// Folder of a baseline shipped in this repository (`models/baselines/<name>`), resolved at
/// compile time from this crate's location so `cargo run` from a clone finds it.
pub fn bundled_dir(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models/baselines")
        .join(name)
}
