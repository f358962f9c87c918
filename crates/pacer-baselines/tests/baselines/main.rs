//! Integration tests of pacer-baselines, in one binary (one link of burn instead of five).

mod classifier;
mod common;
mod kmeans;
mod sterling;
mod vicreg;
