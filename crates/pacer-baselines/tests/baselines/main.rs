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

/// The shipped weights load and give costmaps in range on a rendered view.
#[test]
fn shipped_weights_load_and_make_costmaps() {
    use pacer_data::source::ViewSource;
    let dev = burn::prelude::Device::flex();
    let c = pacer_baselines::Classifier::load(&pacer_baselines::bundled_dir("classifier"), &dev)
        .unwrap();
    let s =
        pacer_baselines::Sterling::load(&pacer_baselines::bundled_dir("sterling"), &dev).unwrap();
    assert_eq!(c.classes().len(), 9);
    let src = crate::common::bundled_world_source(77);
    let patches = pacer_baselines::sterling::labelled_patches(&src, 64, 6, 0).unwrap();
    let ordering = pacer_data::Ordering::realistic();
    let u = s.fit_preference(&patches, &ordering, 0).unwrap();
    let mut rng = pacer_data::source::derive_rng(1, 2, 3);
    let view = src.render(&src.sample_key(&mut rng).unwrap()).unwrap();
    for map in [
        c.costmap(&view.rgb, &view.valid, &ordering).unwrap(),
        u.costmap(&view.rgb, &view.valid).unwrap(),
    ] {
        assert_eq!(map.mask(), view.valid.as_slice());
        assert!(map.costs().iter().all(|v| (0.0..=1.0).contains(v)));
    }
}
