//! The seeded, parallel stream of examples over an engine, and the fixed held-out set.

use super::*;

/// A seeded stream of examples over an engine: example `i` is a pure function of
/// `(engine, seed, i, mix)`.
#[derive(Debug, Clone)]
pub struct ExampleStream {
    engine: Arc<ExampleEngine>,
    seed: u64,
    next: u64,
}

impl ExampleStream {
    /// A stream starting at example 0.
    pub fn new(engine: Arc<ExampleEngine>, seed: u64) -> Self {
        ExampleStream {
            engine,
            seed,
            next: 0,
        }
    }

    /// The engine.
    pub fn engine(&self) -> &ExampleEngine {
        &self.engine
    }

    /// Index of the next example.
    pub fn position(&self) -> u64 {
        self.next
    }

    /// Moves to example `index` (to resume training).
    pub fn seek(&mut self, index: u64) {
        self.next = index;
    }

    /// The next `size` examples, each from a dataset drawn uniformly from `mix`, made in
    /// parallel; the same bytes for a seed whatever the number of threads.
    pub fn batch(&mut self, mix: &[DatasetKind], size: usize) -> Result<Vec<Example>> {
        let start = self.next;
        let out = examples_range(&self.engine, self.seed, start, size, mix)?;
        self.next = start + size as u64;
        Ok(out)
    }

    /// The next `size` examples of a training phase.
    pub fn phase_batch(&mut self, phase: Phase, size: usize) -> Result<Vec<Example>> {
        self.batch(phase.kinds(), size)
    }
}

/// Seed offset of [`held_out_set`]'s stream, so its examples are not those of a training
/// stream with the same seed.
const HELD_OUT_STREAM_SEED: u64 = 77_777;

/// A fixed held-out set: `per_dataset` examples of each of the three datasets (D_synthetic only
/// if the engine has novel kinds), in dataset order, from a stream seeded apart from
/// training's. Training's validation and the benchmark's ranking-error examples are made by
/// it (from engines over held-out worlds).
pub fn held_out_set(
    engine: &Arc<ExampleEngine>,
    per_dataset: usize,
    seed: u64,
) -> Result<Vec<Example>> {
    let mut stream = ExampleStream::new(engine.clone(), seed.wrapping_add(HELD_OUT_STREAM_SEED));
    let mut out = Vec::new();
    for kind in DatasetKind::ALL {
        if kind == DatasetKind::Synthetic && !engine.has_synthetic() {
            continue;
        }
        out.extend(stream.batch(&[kind], per_dataset)?);
    }
    Ok(out)
}

pub(super) fn examples_range(
    engine: &ExampleEngine,
    seed: u64,
    start: u64,
    size: usize,
    mix: &[DatasetKind],
) -> Result<Vec<Example>> {
    (start..start + size as u64)
        .into_par_iter()
        .map(|i| engine.example(seed, i, mix))
        .collect()
}
