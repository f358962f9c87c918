//! Benchmark: pacer's A* against the generic `pathfinding::directed::astar::astar` on the same
//! 1024 x 1024 costmap, objective, and endpoints.
//!
//! Map: seeded (ChaCha8, seed 42) value noise, so it looks like terrain (patches of similar
//! cost at several scales) rather than white noise: three octaves of random values on coarse
//! lattices of 128, 32 and 8 cells, bilinearly interpolated, weighted 0.5 / 0.3 / 0.2, then
//! stretched to [0, 1]. Every cell is valid. Endpoints: (8, 8) -> (1015, 1015), near opposite
//! corners. lambda = `DEFAULT_LAMBDA` (10).
//!
//! `pathfinding` needs `Ord` costs, so its step costs are the same f64 step costs quantised to
//! integer micro-units (`round(cost x 1e6)`), with an integer octile heuristic rounded down to
//! stay admissible. The setup checks that both planners reach the same optimal cost within that
//! quantisation before timing anything.

use std::hint::black_box;

use criterion::{criterion_main, Criterion};
use pacer_core::{Cell, Costmap};
use pacer_plan::{path_cost, Planner, PlannerConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SIZE: usize = 1024;
const START: Cell = (8, 8);
const GOAL: Cell = (SIZE - 9, SIZE - 9);
const SCALE: f64 = 1e6;

/// One octave of value noise: random values on a lattice every `cell` cells, bilinearly
/// interpolated.
fn octave(rng: &mut ChaCha8Rng, size: usize, cell: usize) -> Vec<f32> {
    let n = size / cell + 2;
    let lattice: Vec<f32> = (0..n * n).map(|_| rng.random::<f32>()).collect();
    let mut out = vec![0.0; size * size];
    for r in 0..size {
        let (lr, fr) = (r / cell, (r % cell) as f32 / cell as f32);
        for c in 0..size {
            let (lc, fc) = (c / cell, (c % cell) as f32 / cell as f32);
            let v = |i: usize, j: usize| lattice[(lr + i) * n + lc + j];
            let top = v(0, 0) * (1.0 - fc) + v(0, 1) * fc;
            let bottom = v(1, 0) * (1.0 - fc) + v(1, 1) * fc;
            out[r * size + c] = top * (1.0 - fr) + bottom * fr;
        }
    }
    out
}

/// The benchmark's terrain-like random costmap (see the module doc).
fn terrain(size: usize, seed: u64) -> Costmap {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut cost = vec![0.0f32; size * size];
    for (cell, weight) in [(128, 0.5), (32, 0.3), (8, 0.2)] {
        for (c, o) in cost.iter_mut().zip(octave(&mut rng, size, cell)) {
            *c += weight * o;
        }
    }
    let (lo, hi) = cost
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &c| {
            (lo.min(c), hi.max(c))
        });
    for c in &mut cost {
        *c = (*c - lo) / (hi - lo);
    }
    Costmap::new(size, size, cost, vec![true; size * size]).unwrap()
}

/// Same graph and objective for `pathfinding`, on unpadded u32 indices, quantised costs.
fn pathfinding_astar(map: &Costmap, lambda: f64) -> Option<(Vec<u32>, u64)> {
    let (h, w) = (map.height(), map.width());
    let costs = map.costs();
    let idx = |(r, c): Cell| (r * w + c) as u32;
    let goal = idx(GOAL);
    let successors = |&i: &u32| {
        let (r, c) = (i as usize / w, i as usize % w);
        let ci = f64::from(costs[i as usize]);
        let mut out = Vec::with_capacity(8);
        for (dr, dc) in [
            (-1, -1),
            (-1, 0),
            (-1, 1),
            (0, -1),
            (0, 1),
            (1, -1),
            (1, 0),
            (1, 1),
        ] {
            let (nr, nc) = (r as i64 + dr, c as i64 + dc);
            if nr < 0 || nc < 0 || nr >= h as i64 || nc >= w as i64 {
                continue;
            }
            // All cells are valid, so no corner rule applies on this map.
            let j = idx((nr as usize, nc as usize));
            let len = if dr != 0 && dc != 0 {
                std::f64::consts::SQRT_2
            } else {
                1.0
            };
            let step = len * (1.0 + lambda * (ci + f64::from(costs[j as usize])) / 2.0);
            out.push((j, (step * SCALE).round() as u64));
        }
        out
    };
    let heuristic = |&i: &u32| {
        let (r, c) = (i as usize / w, i as usize % w);
        let dr = r.abs_diff(GOAL.0) as u64;
        let dc = c.abs_diff(GOAL.1) as u64;
        let (lo, hi) = (dr.min(dc), dr.max(dc));
        // 1414213 < sqrt(2) x 1e6 and every quantised step is >= its rounded length.
        (hi - lo) * 1_000_000 + lo * 1_414_213
    };
    pathfinding::directed::astar::astar(&idx(START), successors, heuristic, |&i| i == goal)
}

fn bench(c: &mut Criterion) {
    let map = terrain(SIZE, 42);
    let cfg = PlannerConfig::default();
    let mut planner = Planner::new(cfg).unwrap();

    let ours = planner.plan(&map, START, GOAL).unwrap();
    let (theirs_path, theirs_cost) = pathfinding_astar(&map, f64::from(cfg.lambda)).unwrap();
    let theirs_cells: Vec<Cell> = theirs_path
        .iter()
        .map(|&i| (i as usize / SIZE, i as usize % SIZE))
        .collect();
    let theirs = theirs_cost as f64 / SCALE;
    // Quantisation error: at most 0.5e-6 per step; f32 half factors: ~1e-7 relative.
    let tolerance = theirs_path.len() as f64 * 0.5 / SCALE + 1e-6 * ours.cost;
    assert!(
        (ours.cost - theirs).abs() <= tolerance,
        "pacer {} vs pathfinding {theirs} (tolerance {tolerance})",
        ours.cost
    );
    assert!((path_cost(&map, &theirs_cells, &cfg) - theirs).abs() <= tolerance);
    eprintln!(
        "1024 x 1024 terrain, {START:?} -> {GOAL:?}, lambda {}: pacer cost {:.6} ({} cells), \
         pathfinding cost {theirs:.6} ({} cells)",
        cfg.lambda,
        ours.cost,
        ours.path.len(),
        theirs_path.len()
    );

    let mut group = c.benchmark_group("astar_1024");
    group.sample_size(10);
    group.bench_function("pacer_planner_reused", |b| {
        b.iter(|| black_box(planner.plan(black_box(&map), START, GOAL).unwrap().cost))
    });
    group.bench_function("pacer_plan_oneshot", |b| {
        b.iter(|| {
            black_box(
                pacer_plan::plan(black_box(&map), START, GOAL, &cfg)
                    .unwrap()
                    .cost,
            )
        })
    });
    group.bench_function("pathfinding_astar", |b| {
        b.iter(|| {
            black_box(
                pathfinding_astar(black_box(&map), f64::from(cfg.lambda))
                    .unwrap()
                    .1,
            )
        })
    });
    group.finish();
}

// criterion_group! generates an undocumented `pub fn`, called only by criterion_main!.
#[allow(missing_docs)]
mod harness {
    criterion::criterion_group!(benches, super::bench);
}
criterion_main!(harness::benches);
