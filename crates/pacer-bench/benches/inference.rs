//! Criterion benches of costmap inference (default model, 128 x 256, 3 pairs, batch 1): burn
//! and the fast path, context cached and not, on 1 and 2 threads; and A* on 1024^2.
//!
//! `cargo bench -p pacer-bench`; `pacer bench` prints the same items as medians (plus the
//! training step, renders and the paper-width U-Net).

use criterion::{criterion_main, Criterion};
use pacer_bench::{default_model, pool, Frame};
use pacer_model::fast::FastGenerator;
use pacer_model::CostmapGenerator;

fn bench_inference(c: &mut Criterion) {
    let scratch = tempfile::tempdir().expect("temp dir");
    let (dir, _) = default_model(scratch.path(), &burn::prelude::Device::flex()).expect("model");
    let frame = Frame::new(3, 1).expect("frame");
    let mut group = c.benchmark_group("costmap_128x256_3pairs");
    group.sample_size(20);
    for threads in [1, 2] {
        let fast = FastGenerator::load_with_threads(&dir, threads).expect("fast");
        let enc = fast.encode_context(&frame.context).expect("encode");
        group.bench_function(format!("fast/{threads}t/cached"), |b| {
            b.iter(|| {
                fast.costmap(&frame.bev, &frame.valid, &enc)
                    .expect("costmap")
            })
        });
        group.bench_function(format!("fast/{threads}t/uncached"), |b| {
            b.iter(|| {
                fast.costmaps(&frame.bev, &frame.valid, &[&frame.context])
                    .expect("costmap")
            })
        });
        let p = pool(threads).expect("pool");
        let burn = CostmapGenerator::load(&dir, &burn::prelude::Device::flex()).expect("burn");
        group.bench_function(format!("burn/{threads}t/uncached"), |b| {
            b.iter(|| {
                p.install(|| {
                    burn.costmap(&frame.bev, &frame.valid, &frame.context)
                        .expect("costmap")
                })
            })
        });
    }
    group.finish();
}

fn bench_astar(c: &mut Criterion) {
    c.bench_function("astar_1024", |b| {
        b.iter(|| pacer_bench::astar(1024, 1).expect("astar"))
    });
}

// criterion_group! generates an undocumented `pub fn`, called only by criterion_main!.
#[allow(missing_docs)]
mod harness {
    criterion::criterion_group!(benches, super::bench_inference, super::bench_astar);
}
criterion_main!(harness::benches);
