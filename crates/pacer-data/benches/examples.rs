//! Training-example throughput: examples generated per second by [`ExampleStream::batch`] on
//! rendered campus worlds, per dataset and for the phase-3 mix, on all cores rayon sees.
//!
//! `cargo bench -p pacer-data --bench examples`; criterion reports `thrpt` in elements (=
//! examples) per second. Training needs about 16 examples per second (one batch of 16 per
//! second), so the target is >= 160/s, aimed at > 300/s.

use std::sync::Arc;

use criterion::{criterion_main, BenchmarkId, Criterion, Throughput};
use pacer_core::terrain::bundled_terrain_dir;
use pacer_core::TerrainLibrary;
use pacer_data::world_source::{world_engine, WorldSource};
use pacer_data::{
    BankConfig, BevCamera, DatasetKind, ExampleConfig, ExampleStream, Phase, TerrainSplits,
};

const BATCH: usize = 64;

fn bench_examples(c: &mut Criterion) {
    let lib = TerrainLibrary::load(&bundled_terrain_dir()).expect("bundled terrain");
    let splits = TerrainSplits::new(&lib);
    let source =
        WorldSource::generate(&lib, &splits, 2, 1024, 7, &BevCamera::default()).expect("worlds");
    let engine = Arc::new(
        world_engine(
            &lib,
            &splits,
            source,
            ExampleConfig::default(),
            &BankConfig::default(),
            7,
        )
        .expect("engine"),
    );
    let mut group = c.benchmark_group("examples");
    group.throughput(Throughput::Elements(BATCH as u64));
    group.sample_size(20);
    let mixes: [(&str, &[DatasetKind]); 4] = [
        ("real", &[DatasetKind::Real]),
        ("shuffled", &[DatasetKind::Shuffled]),
        ("synthetic", &[DatasetKind::Synthetic]),
        ("phase3", Phase::Three.kinds()),
    ];
    for (name, mix) in mixes {
        let mut stream = ExampleStream::new(engine.clone(), 1);
        group.bench_with_input(BenchmarkId::new("batch64", name), &mix, |b, mix| {
            b.iter(|| stream.batch(mix, BATCH).expect("batch"))
        });
    }
    group.finish();
}

// criterion_group! generates an undocumented `pub fn`, called only by criterion_main!.
#[allow(missing_docs)]
mod harness {
    criterion::criterion_group!(benches, super::bench_examples);
}
criterion_main!(harness::benches);
