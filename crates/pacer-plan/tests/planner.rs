//! Tests of the planner against an independent brute-force reference (a plain Dijkstra over the
//! same graph, written here from the objective's definition rather than from the crate's code),
//! plus hand-made cases for the behaviours the objective is meant to have.

use std::collections::BinaryHeap;
use std::f64::consts::SQRT_2;

use pacer_core::{Cell, Costmap};
use pacer_plan::{
    path_cost, path_length, plan, Endpoint, IncrementalPlanner, PlanError, Planner, PlannerConfig,
    Region, Unknown,
};
use proptest::prelude::*;

/// Cost of a cell as the reference sees it, `None` if it may not be entered.
fn ref_cell_cost(map: &Costmap, cfg: &PlannerConfig, cell: Cell) -> Option<f64> {
    if cell.0 >= map.height() || cell.1 >= map.width() {
        return None;
    }
    match map.get(cell) {
        Some(c) => Some(f64::from(c)),
        None => match cfg.unknown {
            Unknown::Impassable => None,
            Unknown::Cost(c) => Some(f64::from(c)),
        },
    }
}

/// The 8 moves allowed from `a`, with their costs: a diagonal needs both corner cells passable.
fn ref_edges(map: &Costmap, cfg: &PlannerConfig, a: Cell) -> Vec<(Cell, f64)> {
    let mut out = Vec::new();
    let Some(ca) = ref_cell_cost(map, cfg, a) else {
        return out;
    };
    let lambda = f64::from(cfg.lambda);
    for dr in -1i64..=1 {
        for dc in -1i64..=1 {
            if dr == 0 && dc == 0 {
                continue;
            }
            let r = a.0 as i64 + dr;
            let c = a.1 as i64 + dc;
            if r < 0 || c < 0 {
                continue;
            }
            let b = (r as usize, c as usize);
            let Some(cb) = ref_cell_cost(map, cfg, b) else {
                continue;
            };
            let diagonal = dr != 0 && dc != 0;
            if diagonal
                && (ref_cell_cost(map, cfg, (b.0, a.1)).is_none()
                    || ref_cell_cost(map, cfg, (a.0, b.1)).is_none())
            {
                continue;
            }
            let len = if diagonal { SQRT_2 } else { 1.0 };
            out.push((b, len * (1.0 + lambda * (ca + cb) / 2.0)));
        }
    }
    out
}

/// Plain Dijkstra from `start`: optimal cost to `goal`, `None` if unreachable or either end
/// is impassable.
fn reference_cost(map: &Costmap, cfg: &PlannerConfig, start: Cell, goal: Cell) -> Option<f64> {
    ref_cell_cost(map, cfg, start)?;
    ref_cell_cost(map, cfg, goal)?;
    let w = map.width();
    let mut dist = vec![f64::INFINITY; map.height() * w];
    // Max-heap of (negated distance bits are not ordered), so store Reverse on a total order.
    #[derive(PartialEq)]
    struct Item(f64, Cell);
    impl Eq for Item {}
    impl PartialOrd for Item {
        fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
            Some(self.cmp(o))
        }
    }
    impl Ord for Item {
        fn cmp(&self, o: &Self) -> std::cmp::Ordering {
            o.0.total_cmp(&self.0)
        }
    }
    let mut heap = BinaryHeap::new();
    dist[start.0 * w + start.1] = 0.0;
    heap.push(Item(0.0, start));
    while let Some(Item(d, a)) = heap.pop() {
        if d > dist[a.0 * w + a.1] {
            continue;
        }
        if a == goal {
            return Some(d);
        }
        for (b, c) in ref_edges(map, cfg, a) {
            let nd = d + c;
            if nd < dist[b.0 * w + b.1] {
                dist[b.0 * w + b.1] = nd;
                heap.push(Item(nd, b));
            }
        }
    }
    None
}

/// Checks everything a returned plan promises, independently of the planner's code.
fn check_plan(map: &Costmap, cfg: &PlannerConfig, start: Cell, goal: Cell, p: &pacer_plan::Plan) {
    assert_eq!(p.path.first(), Some(&start));
    assert_eq!(p.path.last(), Some(&goal));
    let mut total = 0.0;
    for wdw in p.path.windows(2) {
        let (a, b) = (wdw[0], wdw[1]);
        let edge = ref_edges(map, cfg, a).into_iter().find(|&(c, _)| c == b);
        let Some((_, c)) = edge else {
            panic!("step {a:?} -> {b:?} is not an allowed move");
        };
        total += c;
    }
    for &cell in &p.path {
        assert!(
            ref_cell_cost(map, cfg, cell).is_some(),
            "{cell:?} impassable"
        );
    }
    let rel = |a: f64, b: f64| (a - b).abs() / a.abs().max(b.abs()).max(1.0);
    assert!(rel(total, p.cost) < 1e-6, "edge sum {total} vs {}", p.cost);
    let pc = path_cost(map, &p.path, cfg);
    assert!(rel(pc, p.cost) < 1e-12, "path_cost {pc} vs {}", p.cost);
    assert!(rel(path_length(&p.path), p.length_cells) < 1e-12);
}

/// Random grid up to 20 x 20: costs in [0, 1], some quantised so ties occur, a random share of
/// masked cells, random lambda and unknown policy, random endpoints inside the map.
fn scenario() -> impl Strategy<Value = (Costmap, PlannerConfig, Cell, Cell)> {
    (1usize..=20, 1usize..=20, 0.0f64..0.45, any::<bool>())
        .prop_flat_map(|(h, w, p_mask, quantise)| {
            let n = h * w;
            (
                Just((h, w)),
                prop::collection::vec(0.0f32..=1.0, n),
                prop::collection::vec(prop::bool::weighted(p_mask), n),
                Just(quantise),
                0.0f32..50.0,
                prop_oneof![
                    Just(Unknown::Impassable),
                    (0.0f32..2.0).prop_map(Unknown::Cost)
                ],
                (0..h, 0..w),
                (0..h, 0..w),
            )
        })
        .prop_map(|((h, w), costs, masked, quantise, lambda, unknown, s, g)| {
            let costs = if quantise {
                costs.iter().map(|c| (c * 4.0).round() / 4.0).collect()
            } else {
                costs
            };
            let valid = masked.iter().map(|m| !m).collect();
            let map = Costmap::new(h, w, costs, valid).unwrap();
            (map, PlannerConfig { lambda, unknown }, s, g)
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(600))]

    #[test]
    fn matches_brute_force_dijkstra((map, cfg, start, goal) in scenario(), shift in 1u32..=4) {
        let reference = reference_cost(&map, &cfg, start, goal);
        // Every size of the bound's lattice blocks gives an optimal plan.
        let got = Planner::new(cfg)
            .and_then(|p| p.with_bound_block(1 << shift))
            .and_then(|mut p| p.plan(&map, start, goal));
        match (reference, got) {
            (Some(best), Ok(p)) => {
                check_plan(&map, &cfg, start, goal, &p);
                let rel = (p.cost - best).abs() / best.max(1.0);
                prop_assert!(rel < 1e-6, "planner {} vs reference {best}", p.cost);
            }
            (None, Err(PlanError::Impassable { cell, which })) => {
                prop_assert!(ref_cell_cost(&map, &cfg, cell).is_none());
                prop_assert_eq!(cell, if which == Endpoint::Start { start } else { goal });
            }
            (None, Err(PlanError::Unreachable { .. })) => {
                prop_assert!(ref_cell_cost(&map, &cfg, start).is_some());
                prop_assert!(ref_cell_cost(&map, &cfg, goal).is_some());
            }
            (r, g) => prop_assert!(false, "reference {r:?} but planner {g:?}"),
        }
    }
}

#[test]
fn reused_planner_matches_fresh_planner_across_sizes() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let cfg = PlannerConfig {
        lambda: 8.0,
        unknown: Unknown::Impassable,
    };
    let mut planner = Planner::new(cfg).unwrap();
    for round in 0..60 {
        // Alternate sizes so buffers both grow and shrink between calls.
        let (h, w) = if round % 2 == 0 { (30, 17) } else { (9, 41) };
        let costs = (0..h * w).map(|_| rng.random::<f32>()).collect();
        let valid = (0..h * w).map(|_| rng.random::<f32>() > 0.2).collect();
        let map = Costmap::new(h, w, costs, valid).unwrap();
        let s = (rng.random_range(0..h), rng.random_range(0..w));
        let g = (rng.random_range(0..h), rng.random_range(0..w));
        let reused = planner.plan(&map, s, g);
        let fresh = plan(&map, s, g, &cfg);
        assert_eq!(reused, fresh);
        if let Ok(p) = &reused {
            check_plan(&map, &cfg, s, g, p);
            let best = reference_cost(&map, &cfg, s, g).unwrap();
            assert!((p.cost - best).abs() < 1e-9 * best.max(1.0));
        }
    }
}

fn cfg(lambda: f32, unknown: Unknown) -> PlannerConfig {
    PlannerConfig { lambda, unknown }
}

/// 11 x 21 map of cost 0 with a vertical strip of cost 1 (cols 9..=11, rows 1..=9): the
/// straight path from (5, 0) to (5, 20) crosses it, the detour passes through row 0 or row 10.
fn strip_map() -> Costmap {
    let mut map = Costmap::filled(11, 21, 0.0);
    for r in 1..=9 {
        for c in 9..=11 {
            map.set((r, c), 1.0);
        }
    }
    map
}

#[test]
fn detour_around_expensive_strip_only_when_lambda_is_large() {
    let map = strip_map();
    let crosses = |p: &pacer_plan::Plan| p.path.iter().any(|&c| map.get(c) == Some(1.0));

    let large = plan(&map, (5, 0), (5, 20), &cfg(10.0, Unknown::Impassable)).unwrap();
    assert!(
        !crosses(&large),
        "lambda 10 should walk around: {:?}",
        large.path
    );
    assert!(large.length_cells > 20.0 + 1e-9);
    // The detour is on free terrain only, so its cost is its length.
    assert!((large.cost - large.length_cells).abs() < 1e-9);

    let small = plan(&map, (5, 0), (5, 20), &cfg(0.5, Unknown::Impassable)).unwrap();
    assert!(crosses(&small), "lambda 0.5 should cross: {:?}", small.path);
    // Straight across: 20 steps, the strip contributes mean costs 0.5 + 1 + 1 + 0.5 = 3.
    assert!((small.length_cells - 20.0).abs() < 1e-12);
    assert!((small.cost - (20.0 + 0.5 * 3.0)).abs() < 1e-9);
}

#[test]
fn lambda_zero_is_shortest_path() {
    let p = plan(
        &strip_map(),
        (5, 0),
        (5, 20),
        &cfg(0.0, Unknown::Impassable),
    )
    .unwrap();
    assert_eq!(p.cost, 20.0);
    assert_eq!(p.length_cells, 20.0);
}

#[test]
fn uniform_cost_line_has_closed_form_cost() {
    let map = Costmap::filled(1, 10, 0.25);
    let p = plan(&map, (0, 0), (0, 9), &cfg(4.0, Unknown::Impassable)).unwrap();
    assert_eq!(p.path, (0..10).map(|c| (0, c)).collect::<Vec<_>>());
    assert!((p.cost - 9.0 * 2.0).abs() < 1e-12);
    let diag = plan(
        &Costmap::filled(5, 5, 0.5),
        (4, 0),
        (0, 4),
        &cfg(2.0, Unknown::Impassable),
    )
    .unwrap();
    assert_eq!(diag.path.len(), 5);
    assert!((diag.cost - 4.0 * SQRT_2 * 2.0).abs() < 1e-12);
}

/// 7 x 7 map of cost 0 with column 3 unknown.
fn walled_map() -> Costmap {
    let mut map = Costmap::filled(7, 7, 0.0);
    for r in 0..7 {
        map.invalidate((r, 3));
    }
    map
}

#[test]
fn unknown_wall_is_unreachable_when_impassable_and_crossable_with_a_prior() {
    let map = walled_map();
    let err = plan(&map, (3, 0), (3, 6), &cfg(10.0, Unknown::Impassable)).unwrap_err();
    assert_eq!(
        err,
        PlanError::Unreachable {
            start: (3, 0),
            goal: (3, 6)
        }
    );
    assert!(err.to_string().contains("unreachable"), "{err}");

    let p = plan(&map, (3, 0), (3, 6), &cfg(10.0, Unknown::Cost(0.5))).unwrap();
    assert_eq!(p.path.len(), 7);
    // Two steps touch the unknown column, each with mean cost 0.25.
    assert!((p.cost - (6.0 + 10.0 * 0.5)).abs() < 1e-9, "{}", p.cost);
}

#[test]
fn unknown_prior_cost_trades_off_against_observed_terrain() {
    // Row 0 is unknown, rows 1..=2 observed: a band of cost 0.8 blocks row 1 and 2 at col 4.
    let mut map = Costmap::filled(3, 9, 0.0);
    for c in 0..9 {
        map.invalidate((0, c));
    }
    map.set((1, 4), 0.8);
    map.set((2, 4), 0.8);
    let through_unknown = |p: &pacer_plan::Plan| p.path.iter().any(|&(r, _)| r == 0);
    let cheap_prior = plan(&map, (1, 0), (1, 8), &cfg(10.0, Unknown::Cost(0.0))).unwrap();
    assert!(through_unknown(&cheap_prior), "{:?}", cheap_prior.path);
    let dear_prior = plan(&map, (1, 0), (1, 8), &cfg(10.0, Unknown::Cost(1.0))).unwrap();
    assert!(!through_unknown(&dear_prior), "{:?}", dear_prior.path);
    let impassable = plan(&map, (1, 0), (1, 8), &cfg(10.0, Unknown::Impassable)).unwrap();
    assert_eq!(impassable.path, dear_prior.path);
}

#[test]
fn endpoints_outside_the_map_are_errors() {
    let map = Costmap::filled(4, 5, 0.0);
    let c = PlannerConfig::default();
    let err = plan(&map, (4, 0), (0, 0), &c).unwrap_err();
    assert!(matches!(
        err,
        PlanError::OutOfMap {
            which: Endpoint::Start,
            cell: (4, 0),
            height: 4,
            width: 5
        }
    ));
    assert!(
        err.to_string()
            .starts_with("start (row 4, col 0) is outside the costmap of 5 x 4"),
        "{err}"
    );
    let err = plan(&map, (0, 0), (0, 5), &c).unwrap_err();
    assert!(matches!(
        err,
        PlanError::OutOfMap {
            which: Endpoint::Goal,
            ..
        }
    ));
    assert!(plan(&map, (usize::MAX, 0), (0, 0), &c).is_err());
}

#[test]
fn endpoints_on_impassable_cells_are_errors() {
    let map = walled_map();
    let c = cfg(1.0, Unknown::Impassable);
    assert_eq!(
        plan(&map, (2, 3), (0, 0), &c).unwrap_err(),
        PlanError::Impassable {
            which: Endpoint::Start,
            cell: (2, 3)
        }
    );
    assert_eq!(
        plan(&map, (0, 0), (6, 3), &c).unwrap_err(),
        PlanError::Impassable {
            which: Endpoint::Goal,
            cell: (6, 3)
        }
    );
    // With a prior cost the same cells are fine.
    assert!(plan(&map, (2, 3), (6, 3), &cfg(1.0, Unknown::Cost(0.3))).is_ok());
}

#[test]
fn diagonal_moves_never_cut_impassable_corners() {
    // Squeezing between two diagonal unknown cells is not allowed.
    let mut map = Costmap::filled(2, 2, 0.0);
    map.invalidate((0, 1));
    map.invalidate((1, 0));
    let c = cfg(1.0, Unknown::Impassable);
    assert!(matches!(
        plan(&map, (0, 0), (1, 1), &c),
        Err(PlanError::Unreachable { .. })
    ));
    assert_eq!(path_cost(&map, &[(0, 0), (1, 1)], &c), f64::INFINITY);

    // Clipping the corner of a single unknown cell is not allowed either.
    let mut map = Costmap::filled(3, 3, 0.0);
    map.invalidate((0, 1));
    let p = plan(&map, (0, 0), (1, 1), &c).unwrap();
    assert_eq!(p.path, vec![(0, 0), (1, 0), (1, 1)]);
    assert_eq!(p.cost, 2.0);

    // A passable prior makes the diagonal fine.
    let p = plan(&map, (0, 0), (1, 1), &cfg(1.0, Unknown::Cost(0.0))).unwrap();
    assert_eq!(p.path, vec![(0, 0), (1, 1)]);
}

#[test]
fn start_equal_to_goal_is_a_one_cell_plan() {
    let map = Costmap::filled(3, 3, 0.7);
    let p = plan(&map, (1, 2), (1, 2), &PlannerConfig::default()).unwrap();
    assert_eq!(p.path, vec![(1, 2)]);
    assert_eq!(p.cost, 0.0);
    assert_eq!(p.length_cells, 0.0);
}

#[test]
fn largest_weights_still_plan_exactly() {
    // Every cell at the largest prior: unknown cells stay passable and the cost is exact.
    let mut map = Costmap::filled(3, 40, 0.0);
    for r in 0..3 {
        for c in 0..40 {
            map.invalidate((r, c));
        }
    }
    let w = pacer_plan::MAX_WEIGHT;
    let p = plan(&map, (1, 0), (1, 39), &cfg(w, Unknown::Cost(w))).unwrap();
    let expected = 39.0 * (1.0 + f64::from(w) * f64::from(w));
    assert!(
        (p.cost - expected).abs() < 1e-6 * expected,
        "{} vs {expected}",
        p.cost
    );
    assert_eq!(p.path.len(), 40);
}

#[test]
fn bound_blocks_that_are_not_a_power_of_two_from_2_to_64_are_rejected() {
    for cells in [0, 1, 3, 6, 12, 128, usize::MAX] {
        let got = Planner::new(PlannerConfig::default()).and_then(|p| p.with_bound_block(cells));
        assert!(
            matches!(got, Err(PlanError::InvalidConfig(_))),
            "{cells}: {got:?}"
        );
    }
    for cells in [2, 4, 8, 16, 32, 64] {
        assert!(Planner::new(PlannerConfig::default())
            .and_then(|p| p.with_bound_block(cells))
            .is_ok());
    }
}

#[test]
fn invalid_configurations_are_rejected() {
    let map = Costmap::filled(3, 3, 0.0);
    for bad in [
        cfg(-1.0, Unknown::Impassable),
        cfg(f32::NAN, Unknown::Impassable),
        cfg(f32::INFINITY, Unknown::Impassable),
        cfg(1.0, Unknown::Cost(-0.1)),
        cfg(1.0, Unknown::Cost(f32::NAN)),
        cfg(2e6, Unknown::Impassable),
        cfg(1.0, Unknown::Cost(2e6)),
    ] {
        assert!(matches!(
            plan(&map, (0, 0), (2, 2), &bad),
            Err(PlanError::InvalidConfig(_))
        ));
        assert!(Planner::new(bad).is_err());
    }
    assert_eq!(PlannerConfig::default().lambda, pacer_plan::DEFAULT_LAMBDA);
    assert_eq!(PlannerConfig::default().unknown, Unknown::Impassable);
}

#[test]
fn path_cost_rejects_paths_that_are_not_walkable() {
    let map = walled_map();
    let c = cfg(2.0, Unknown::Impassable);
    assert_eq!(path_cost(&map, &[], &c), f64::INFINITY);
    assert_eq!(path_cost(&map, &[(0, 0)], &c), 0.0);
    assert_eq!(
        path_cost(&map, &[(0, 0), (0, 2)], &c),
        f64::INFINITY,
        "jump"
    );
    assert_eq!(
        path_cost(&map, &[(0, 2), (0, 3)], &c),
        f64::INFINITY,
        "unknown"
    );
    assert_eq!(
        path_cost(&map, &[(6, 6), (7, 6)], &c),
        f64::INFINITY,
        "off map"
    );
    assert_eq!(path_cost(&map, &[(7, 7)], &c), f64::INFINITY, "off map");
    // Repeated cells are zero-length steps.
    assert_eq!(path_cost(&map, &[(0, 0), (0, 0), (1, 1)], &c), SQRT_2);
    let mut m = Costmap::filled(2, 2, 0.5);
    m.set((1, 1), 1.0);
    assert!((path_cost(&m, &[(0, 0), (1, 1)], &c) - SQRT_2 * (1.0 + 2.0 * 0.75)).abs() < 1e-12);
}

/// The rectangle `region` of `map` as a costmap of its own.
fn crop(map: &Costmap, r: Region) -> Costmap {
    let (mut cost, mut valid) = (Vec::new(), Vec::new());
    for row in r.row0..r.row0 + r.height {
        let i = row * map.width() + r.col0;
        cost.extend_from_slice(&map.costs()[i..i + r.width]);
        valid.extend_from_slice(&map.mask()[i..i + r.width]);
    }
    Costmap::new(r.height, r.width, cost, valid).unwrap()
}

/// A receding-horizon-like sequence on one map: per step, a rectangle of cells is rewritten
/// (new costs, some cells turned valid or invalid), the start moves, and now and then the
/// region or goal changes; `quantise` makes equal-cost ties common.
#[allow(clippy::type_complexity)]
fn replanning() -> impl Strategy<
    Value = (
        Costmap,
        PlannerConfig,
        Vec<(Region, Cell, Cell, (usize, usize, usize, usize), f32, bool)>,
    ),
> {
    (
        4usize..=24,
        4usize..=24,
        any::<bool>(),
        0.0f32..30.0,
        any::<bool>(),
    )
        .prop_flat_map(|(h, w, quantise, lambda, prior)| {
            let n = h * w;
            let step = (
                (0..h, 0..w, 1..=h, 1..=w),
                (0..h, 0..w),
                (0..h, 0..w),
                (0..h, 0..w, 1usize..6, 1usize..6),
                0.0f32..=1.0,
                prop::bool::weighted(0.25),
            );
            (
                Just((h, w, quantise)),
                prop::collection::vec(0.0f32..=1.0, n),
                prop::collection::vec(prop::bool::weighted(0.8), n),
                Just(PlannerConfig {
                    lambda,
                    unknown: if prior {
                        Unknown::Cost(0.5)
                    } else {
                        Unknown::Impassable
                    },
                }),
                prop::collection::vec(step, 1..12),
            )
        })
        .prop_map(|((h, w, quantise), costs, valid, cfg, steps)| {
            let q = |c: f32| if quantise { (c * 4.0).round() / 4.0 } else { c };
            let map = Costmap::new(h, w, costs.into_iter().map(q).collect(), valid).unwrap();
            // Regions clipped to the map, endpoints clamped into them; the region and goal of
            // step 0 stay until a step asks for new ones.
            let mut out = Vec::new();
            let mut keep: Option<(Region, Cell)> = None;
            for (i, ((r0, c0, rh, rw), s, g, edit, v, change)) in steps.into_iter().enumerate() {
                let (region, goal) = match keep {
                    Some(k) if !change => k,
                    _ => {
                        let region = Region {
                            row0: r0,
                            col0: c0,
                            height: rh.min(h - r0),
                            width: rw.min(w - c0),
                        };
                        (region, g)
                    }
                };
                let clamp = |c: Cell| {
                    (
                        c.0.clamp(region.row0, region.row0 + region.height - 1),
                        c.1.clamp(region.col0, region.col0 + region.width - 1),
                    )
                };
                let goal = clamp(goal);
                keep = Some((region, goal));
                out.push((region, clamp(s), goal, edit, q(v), i % 3 == 2));
            }
            (map, cfg, out)
        })
}

/// A fresh planner's outcome on the crop of `region` (`fresh`) and a reused planner's on the
/// map (`got`) are the same: the same cost and length bits and path (shifted), or the same error.
fn same_outcome(
    fresh: Result<pacer_plan::Plan, PlanError>,
    got: Result<pacer_plan::Plan, PlanError>,
    region: Region,
) -> Result<(), TestCaseError> {
    match (fresh, got) {
        (Ok(f), Ok(g)) => {
            prop_assert_eq!(f.cost.to_bits(), g.cost.to_bits());
            prop_assert_eq!(f.length_cells.to_bits(), g.length_cells.to_bits());
            let shifted: Vec<Cell> = f
                .path
                .iter()
                .map(|c| (c.0 + region.row0, c.1 + region.col0))
                .collect();
            prop_assert_eq!(shifted, g.path);
        }
        (
            Err(PlanError::Impassable { which: a, .. }),
            Err(PlanError::Impassable { which: b, .. }),
        ) => {
            prop_assert_eq!(a, b);
        }
        (Err(PlanError::Unreachable { .. }), Err(PlanError::Unreachable { .. })) => {}
        (f, g) => prop_assert!(false, "fresh {f:?} but reused {g:?}"),
    }
    Ok(())
}

/// One step's map update of [`replanning`]: the rectangle `(row, col, height, width)` (clipped
/// to the map) set to cost `v`, or with `invalidate` every other cell of it made unknown.
fn apply_edit(
    map: &mut Costmap,
    (er, ec, eh, ew): (usize, usize, usize, usize),
    v: f32,
    invalidate: bool,
) {
    for r in er..(er + eh).min(map.height()) {
        for c in ec..(ec + ew).min(map.width()) {
            if invalidate && (r + c) % 2 == 0 {
                map.invalidate((r, c));
            } else {
                map.set((r, c), v);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// A planner replanning on a changing map (its grid updated in place) returns exactly what
    /// a fresh planner returns on a copy of the region: same cost bits, same path.
    #[test]
    fn incremental_reload_matches_a_fresh_planner(
        (mut map, cfg, steps) in replanning(),
        shift in 1u32..=3,
    ) {
        let planner = || Planner::new(cfg).unwrap().with_bound_block(1 << shift).unwrap();
        let mut reused = planner();
        for (region, start, goal, edit, v, invalidate) in steps {
            apply_edit(&mut map, edit, v, invalidate);
            let local = |c: Cell| (c.0 - region.row0, c.1 - region.col0);
            let fresh = planner().plan(&crop(&map, region), local(start), local(goal));
            let got = reused.plan_region(&map, region, start, goal);
            same_outcome(fresh, got, region)?;
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// A planner told which rectangle changed since its last call (the edit's, clipped or not,
    /// or nothing when a step edits nothing) returns exactly what a fresh planner returns, also
    /// when the region moves between calls (the hint is then not about the loaded cells).
    #[test]
    fn hinted_replanning_matches_a_fresh_planner(
        (mut map, cfg, steps) in replanning(),
        skip in prop::collection::vec(prop::bool::weighted(0.2), 12),
    ) {
        let mut reused = Planner::new(cfg).unwrap();
        for (k, (region, start, goal, edit, v, invalidate)) in steps.into_iter().enumerate() {
            let (er, ec, eh, ew) = edit;
            let hint = if skip[k] {
                None
            } else {
                apply_edit(&mut map, edit, v, invalidate);
                Some(Region { row0: er, col0: ec, height: eh, width: ew })
            };
            let local = |c: Cell| (c.0 - region.row0, c.1 - region.col0);
            let fresh = plan(&crop(&map, region), local(start), local(goal), &cfg);
            let got = reused.replan_region(&map, region, start, goal, hint);
            same_outcome(fresh, got, region)?;
        }
    }
}

#[test]
fn a_wrong_hint_is_believed() {
    // The contract has teeth: a change outside the hint is not seen (which is why only a
    // caller that knows what it wrote may give one). A wall across the map, then planning
    // with a hint that misses it, keeps the old straight path.
    let mut map = Costmap::filled(9, 9, 0.0);
    let cfg = PlannerConfig::default();
    let mut planner = Planner::new(cfg).unwrap();
    let before = planner.plan(&map, (4, 0), (4, 8)).unwrap();
    for r in 0..9 {
        if r != 0 {
            map.invalidate((r, 4));
        }
    }
    let mut replan = |(row0, col0, height, width)| {
        let hint = Region {
            row0,
            col0,
            height,
            width,
        };
        planner.replan_region(&map, Region::whole(&map), (4, 0), (4, 8), Some(hint))
    };
    let stale = replan((0, 0, 1, 1)).unwrap();
    assert_eq!(stale.path, before.path);
    let told = replan((0, 4, 9, 1)).unwrap();
    assert_eq!(Some(told), plan(&map, (4, 0), (4, 8), &cfg).ok());
}

#[test]
fn regions_outside_the_map_and_endpoints_outside_the_region_are_errors() {
    let map = Costmap::filled(6, 8, 0.2);
    let mut p = Planner::new(PlannerConfig::default()).unwrap();
    let region = Region {
        row0: 1,
        col0: 2,
        height: 4,
        width: 5,
    };
    let got = p.plan_region(&map, region, (1, 2), (4, 6)).unwrap();
    assert_eq!(got.path.first(), Some(&(1, 2)));
    assert_eq!(got.path.last(), Some(&(4, 6)));
    assert!(matches!(
        p.plan_region(&map, region, (0, 2), (4, 6)),
        Err(PlanError::OutOfRegion {
            which: Endpoint::Start,
            ..
        })
    ));
    assert!(matches!(
        p.plan_region(&map, region, (1, 2), (9, 6)),
        Err(PlanError::OutOfMap {
            which: Endpoint::Goal,
            ..
        })
    ));
    for bad in [
        Region { width: 7, ..region },
        Region {
            height: 0,
            ..region
        },
        Region {
            row0: usize::MAX,
            ..region
        },
    ] {
        assert!(matches!(
            p.plan_region(&map, bad, (1, 2), (4, 6)),
            Err(PlanError::InvalidRegion { .. })
        ));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// D* Lite repairing its search after every update returns a path of the optimal cost: the
    /// cost of a fresh A* on the same map (to rounding of the two summation orders), the path
    /// walkable and its reported cost exactly `path_cost` of it; failures agree too.
    #[test]
    fn incremental_planner_matches_a_fresh_astar((mut map, cfg, steps) in replanning()) {
        let mut dstar = IncrementalPlanner::new(cfg).unwrap();
        for (region, start, goal, edit, v, invalidate) in steps {
            apply_edit(&mut map, edit, v, invalidate);
            let fresh = Planner::new(cfg).unwrap().plan_region(&map, region, start, goal);
            let got = dstar.plan_region(&map, region, start, goal);
            match (fresh, got) {
                (Ok(f), Ok(g)) => {
                    let rel = (f.cost - g.cost).abs() / f.cost.max(1.0);
                    prop_assert!(rel < 1e-9, "A* {} vs D* Lite {}", f.cost, g.cost);
                    prop_assert_eq!(g.path.first(), Some(&start));
                    prop_assert_eq!(g.path.last(), Some(&goal));
                    prop_assert!(g.path.iter().all(|&c| region.contains(c)));
                    let pc = path_cost(&map, &g.path, &cfg);
                    prop_assert_eq!(pc.to_bits(), g.cost.to_bits());
                    prop_assert!((path_length(&g.path) - g.length_cells).abs() < 1e-9);
                }
                (Err(PlanError::Impassable { which: a, .. }), Err(PlanError::Impassable { which: b, .. })) => {
                    prop_assert_eq!(a, b);
                }
                (Err(PlanError::Unreachable { .. }), Err(PlanError::Unreachable { .. })) => {}
                (f, g) => prop_assert!(false, "A* {f:?} but D* Lite {g:?}"),
            }
        }
    }
}

#[test]
fn incremental_planner_on_a_large_map_matches_astar_over_a_drive() {
    use rand::{Rng, SeedableRng};
    // A robot-like sequence: a 120 x 120 window, prior cost everywhere at first, a patch of
    // observed terrain ahead of the robot written before each plan, the robot advancing along
    // its plan.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let n = 120;
    let cfg = PlannerConfig {
        lambda: 10.0,
        unknown: Unknown::Cost(0.5),
    };
    let mut map = Costmap::new(n, n, vec![0.0; n * n], vec![false; n * n]).unwrap();
    // Costs in quarters: many paths of exactly equal cost, where float keys tie.
    let terrain: Vec<f32> = (0..n * n)
        .map(|i| {
            let c: f32 = rng.random();
            if i % 2 == 0 {
                (c * 4.0).round() / 4.0
            } else {
                0.5
            }
        })
        .collect();
    let (mut cell, goal): (Cell, Cell) = ((5, 5), (110, 100));
    let mut dstar = IncrementalPlanner::new(cfg).unwrap();
    let mut astar = Planner::new(cfg).unwrap();
    for _ in 0..60 {
        for r in cell.0.saturating_sub(4)..(cell.0 + 20).min(n) {
            for c in cell.1.saturating_sub(4)..(cell.1 + 20).min(n) {
                map.set((r, c), terrain[r * n + c]);
            }
        }
        let a = astar.plan(&map, cell, goal).unwrap();
        let d = dstar.plan(&map, cell, goal).unwrap();
        assert!(
            (a.cost - d.cost).abs() / a.cost.max(1.0) < 1e-9,
            "{} vs {}",
            a.cost,
            d.cost
        );
        if cell == goal {
            break;
        }
        cell = d.path[d.path.len().min(6) - 1];
    }
}
