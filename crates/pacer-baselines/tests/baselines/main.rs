//! Integration tests of pacer-baselines, in one binary (one link of burn instead of five).

mod classifier;
mod common;
mod kmeans;
mod sterling;
mod vicreg;

/// The evaluation may hold baselines across threads.
#[test]
fn baselines_are_send_and_sync() {
    fn check<T: Send + Sync>() {}
    check::<pacer_baselines::Classifier>();
    check::<pacer_baselines::Sterling>();
    check::<pacer_baselines::SterlingUtility>();
}
