//! Benchmark tests on hand-made worlds (where the cheap route is known) and on the tiny suite
//! (structure of the rows, determinism).

use image::{Rgb, RgbImage};
use pacer_core::{Cell, Costmap, TerrainGroup, TerrainLibrary};
use pacer_data::{BevCamera, BevRenderer, Legend, LegendEntry, Ordering, World};
use pacer_eval::method::{CostmapMethod, PacerMethod, PreferenceSpec};
use pacer_eval::scenario::{ContextKind, Env, Orderings, PreferenceKind};
use pacer_eval::sim::{
    receding_horizon, score_run, tiled_map, Fusion, RunResult, SimConfig, Truth,
};
use pacer_eval::suite::{
    fusion_row_name, run_suite, SuiteConfig, SuiteKind, CONTEXT_ORACLE, GROUND_TRUTH, ORACLE,
    ORACLE_IN_VIEW,
};
use pacer_eval::tiers::{ground_truth_costmap, tier_shares, Tier, TierMap};
use pacer_plan::Planner;

const CONCRETE: u16 = 0;
const GRASS: u16 = 1;

/// A 640 x 640 px (32 m) world of grass with a U-shaped concrete walkway, 2 m wide, inside an
/// 8 m margin: down the left (cols 160..200), across the top (rows 160..200), down the right
/// (cols 440..480), rows 160..480. Concrete is white, grass black.
fn u_world() -> World {
    let n = 640usize;
    let mut labels = vec![GRASS; n * n];
    for r in 160..480 {
        for c in 160..480 {
            let left = (160..200).contains(&c);
            let right = (440..480).contains(&c);
            let top = (160..200).contains(&r);
            if left || right || top {
                labels[r * n + c] = CONCRETE;
            }
        }
    }
    let rgb = RgbImage::from_fn(n as u32, n as u32, |x, y| {
        if labels[y as usize * n + x as usize] == CONCRETE {
            Rgb([255, 255, 255])
        } else {
            Rgb([0, 0, 0])
        }
    });
    let entry = |index, name: &str| LegendEntry {
        index,
        name: name.into(),
        group: TerrainGroup::Campus,
        texture: format!("campus/{name}/x.png"),
    };
    let legend = Legend {
        resolution_m_per_px: 0.05,
        entries: vec![entry(CONCRETE, "concrete"), entry(GRASS, "grass")],
        world: None,
    };
    World::new(rgb, labels, legend).unwrap()
}

const START: Cell = (440, 180);
const GOAL: Cell = (440, 460);

/// Costs a BEV by darkness: the true realistic cost on [`u_world`].
struct Oracle;

impl CostmapMethod for Oracle {
    fn name(&self) -> String {
        "oracle".into()
    }
    fn uses_context(&self) -> bool {
        false
    }
    fn prepare(&mut self, _pref: &PreferenceSpec<'_>) -> pacer_eval::Result<()> {
        Ok(())
    }
    fn costmap(&self, bev: &RgbImage, valid: &[bool]) -> pacer_eval::Result<Costmap> {
        let cost = bev
            .pixels()
            .map(|p| 1.0 - f32::from(p[0]) / 255.0)
            .collect();
        Ok(Costmap::new(
            bev.height() as usize,
            bev.width() as usize,
            cost,
            valid.to_vec(),
        )?)
    }
}

fn truth_of(world: &World) -> (TierMap, Costmap) {
    let tiers = TierMap::for_world(world, &Ordering::realistic()).unwrap();
    let map =
        ground_truth_costmap(&world.labels, world.height(), world.width(), &tiers, 0.05).unwrap();
    (tiers, map)
}

#[test]
fn ground_truth_takes_the_walkway_and_has_zero_regret() {
    let world = u_world();
    let (tiers, gt) = truth_of(&world);
    // Two levels: concrete low (cost 0), grass high (cost 1).
    assert_eq!(tiers.tier(CONCRETE), Tier::Low);
    assert_eq!(tiers.tier(GRASS), Tier::High);
    assert_eq!((tiers.cost(CONCRETE), tiers.cost(GRASS)), (0.0, 1.0));
    let cfg = SimConfig::default();
    let mut planner = Planner::new(cfg.truth_planner()).unwrap();
    let plan = planner.plan(&gt, START, GOAL).unwrap();
    // Across the grass: 280 cells at 11 per cell; the walkway: about 840 cells at 1.
    assert!(plan.cost < 1000.0, "{}", plan.cost);
    let run = RunResult {
        path: plan.path.clone(),
        reached: true,
        steps: 1,
        blind_steps: 0,
    };
    let truth = Truth {
        world: &world,
        tiers: &tiers,
        map: &gt,
        cfg: &cfg,
    };
    let score = score_run(&run, GOAL, &truth, plan.cost, &mut planner).unwrap();
    assert_eq!(score.regret, 0.0);
    assert_eq!(score.shares, [1.0, 0.0, 0.0]);

    // The straight line: 20 cells of concrete, 240 of grass, 20 of concrete (by cell centre
    // at row 440: cols 180..200 and 440..460 are concrete).
    let line: Vec<Cell> = (180..=460).map(|c| (440, c)).collect();
    let shares = tier_shares(&line, |c| tiers.tier(world.labels[c.0 * 640 + c.1]));
    // Steps between two concrete cells: 19 + 20 = 39; between two grass cells: 239; two
    // boundary steps split half and half. Total length 280.
    let low = (39.0 + 1.0) / 280.0;
    let high = (239.0 + 1.0) / 280.0;
    assert!((shares[0] - low).abs() < 1e-12, "{shares:?}");
    assert!((shares[2] - high).abs() < 1e-12, "{shares:?}");
    assert_eq!(shares[1], 0.0);
    assert!((shares.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    let straight = score_run(
        &RunResult {
            path: line,
            reached: true,
            steps: 1,
            blind_steps: 0,
        },
        GOAL,
        &truth,
        plan.cost,
        &mut planner,
    )
    .unwrap();
    assert!(straight.regret > 1.0, "{}", straight.regret);
}

/// A 640 x 640 px world of concrete with a 6 m x 4 m block of grass (rows 380..500, cols
/// 280..360) across the straight line from [`START`] to [`GOAL`].
fn block_world() -> World {
    let mut w = u_world();
    let n = 640usize;
    for r in 0..n {
        for c in 0..n {
            let grass = (380..500).contains(&r) && (280..360).contains(&c);
            w.labels[r * n + c] = if grass { GRASS } else { CONCRETE };
            let v = if grass { 0 } else { 255 };
            w.rgb.put_pixel(c as u32, r as u32, Rgb([v, v, v]));
        }
    }
    w
}

/// Costs a BEV by brightness: the inverse of [`Oracle`].
struct AntiOracle;

impl CostmapMethod for AntiOracle {
    fn name(&self) -> String {
        "anti-oracle".into()
    }
    fn prepare(&mut self, _pref: &PreferenceSpec<'_>) -> pacer_eval::Result<()> {
        Ok(())
    }
    fn costmap(&self, bev: &RgbImage, valid: &[bool]) -> pacer_eval::Result<Costmap> {
        let cost = bev.pixels().map(|p| f32::from(p[0]) / 255.0).collect();
        Ok(Costmap::new(
            bev.height() as usize,
            bev.width() as usize,
            cost,
            valid.to_vec(),
        )?)
    }
}

#[test]
fn receding_horizon_reaches_the_goal_and_follows_the_costmap() {
    let world = block_world();
    let (tiers, gt) = truth_of(&world);
    let renderer = BevRenderer::new(&BevCamera::default()).unwrap();
    let cfg = SimConfig {
        max_steps: 120,
        ..SimConfig::default()
    };
    let mut robot = Planner::new(cfg.robot_planner()).unwrap();
    let mut truth_planner = Planner::new(cfg.truth_planner()).unwrap();
    let gt_cost = truth_planner.plan(&gt, START, GOAL).unwrap().cost;
    let truth = Truth {
        world: &world,
        tiers: &tiers,
        map: &gt,
        cfg: &cfg,
    };
    let mut scores = Vec::new();
    for method in [&Oracle as &dyn CostmapMethod, &AntiOracle] {
        let run =
            receding_horizon(&world, &renderer, method, START, GOAL, &cfg, &mut robot).unwrap();
        assert!(
            run.reached,
            "stopped at {:?} after {} steps",
            run.path.last(),
            run.steps
        );
        assert_eq!(run.path.first(), Some(&START));
        assert_eq!(run.path.last(), Some(&GOAL));
        for w in run.path.windows(2) {
            assert!(
                w[0].0.abs_diff(w[1].0) <= 1 && w[0].1.abs_diff(w[1].1) <= 1,
                "{w:?}"
            );
        }
        // Near the world's edge a view may leave the world: those steps observe nothing.
        assert!(
            run.blind_steps * 2 < run.steps,
            "{} of {}",
            run.blind_steps,
            run.steps
        );
        let score = score_run(&run, GOAL, &truth, gt_cost, &mut truth_planner).unwrap();
        assert!(score.regret >= -1e-9, "{}", score.regret);
        scores.push(score);
    }
    // Seeing the true costs, the robot walks round the grass; with inverted costs it crosses
    // it (it sees the block from 7 m away, well before it gets there).
    assert!(scores[0].shares[2] < 0.02, "{:?}", scores[0].shares);
    assert!(scores[1].shares[2] > 0.2, "{:?}", scores[1].shares);
    assert!(scores[0].regret < scores[1].regret);

    // The whole-map mode with the oracle plans round the block too.
    let (map, _unseen) = tiled_map(&world, &renderer, &Oracle, &cfg).unwrap();
    let plan = robot.plan(&map.map, START, GOAL).unwrap();
    let shares = tier_shares(&plan.path, |c| tiers.tier(world.labels[c.0 * 640 + c.1]));
    assert!(shares[2] < 0.02, "{shares:?}");
}

fn tiny_model() -> PacerMethod {
    let device = burn::prelude::Device::flex();
    let cfg = pacer_model::ModelConfig::from_json(
        r#"{"kind": "match", "enc_width": 4, "embed_dim": 8, "heads": 2, "dec_width": 4}"#,
    )
    .unwrap();
    let model = cfg.init(&device).unwrap();
    PacerMethod::new(
        "pacer:random".into(),
        "<memory>".into(),
        model,
        cfg,
        &device,
    )
}

#[test]
fn tiny_suite_rows_are_complete_consistent_and_deterministic() {
    let lib = TerrainLibrary::load(&pacer_core::terrain::bundled_terrain_dir()).unwrap();
    let cfg = SuiteConfig::preset(SuiteKind::Tiny, 0);
    let device = burn::prelude::Device::flex();
    let mut models = vec![tiny_model()];
    let mut others: Vec<Box<dyn CostmapMethod>> = Vec::new();
    let mut run = || {
        run_suite(
            &cfg,
            &lib,
            Orderings::default(),
            &mut models,
            &mut others,
            &device,
            &mut pacer_core::no_progress,
        )
        .unwrap()
    };
    let a = run();
    let b = run();
    let ja = serde_json::to_string(&a.json).unwrap();
    let jb = serde_json::to_string(&b.json).unwrap();
    assert_eq!(ja, jb, "two runs with one seed differ");

    // 2 envs x 2 preferences x (2 contexts x (PACER + GT) + the two local oracles + the
    // context oracle + PACER under the two other fusion rules).
    assert_eq!(a.json.scenarios.len(), 36);
    for fusion in [Fusion::Mean, Fusion::None] {
        let name = fusion_row_name("pacer:random", fusion);
        let rows: Vec<_> = a
            .json
            .scenarios
            .iter()
            .filter(|r| r.method == name)
            .collect();
        assert_eq!(rows.len(), 4, "{name}: one row per env and preference");
        assert!(rows
            .iter()
            .all(|r| r.context == ContextKind::Informative && r.runs > 0));
    }
    for env in Env::ALL {
        for pref in PreferenceKind::ALL {
            for ctx in ContextKind::ALL {
                let oracles = [ORACLE, ORACLE_IN_VIEW, CONTEXT_ORACLE];
                for m in [
                    "pacer:random",
                    GROUND_TRUTH,
                    ORACLE,
                    ORACLE_IN_VIEW,
                    CONTEXT_ORACLE,
                ] {
                    if oracles.contains(&m) && ctx == ContextKind::Uninformative {
                        continue;
                    }
                    let row = a
                        .json
                        .scenarios
                        .iter()
                        .find(|r| {
                            r.env == env
                                && r.preference == pref
                                && r.context == ctx
                                && r.method == m
                        })
                        .unwrap_or_else(|| panic!("no row {env:?} {pref:?} {ctx:?} {m}"));
                    assert_eq!(row.runs, cfg.scenario.runs_per_world * cfg.scenario.worlds);
                    let sum = row.low + row.medium + row.high;
                    assert!((sum - 1.0).abs() < 1e-9, "{row:?}");
                    for x in [row.low, row.medium, row.high] {
                        assert!((0.0..=1.0).contains(&x));
                    }
                    if m == GROUND_TRUTH {
                        assert_eq!(row.regret, 0.0);
                    } else {
                        assert!(row.regret >= -1e-9);
                    }
                    // The posterior gap is the method's: measured on its informative views,
                    // absent where there is no context oracle or no costmap of views.
                    match (m, ctx) {
                        ("pacer:random", ContextKind::Informative) => {
                            let g = row.posterior_gap.expect("a PACER row without a gap");
                            assert!((0.0..=1.0).contains(&g) && g > 0.0, "{row:?}");
                        }
                        _ => assert_eq!(row.posterior_gap, None, "{row:?}"),
                    }
                }
            }
        }
    }
    // One ranking-error row per dataset.
    assert_eq!(a.json.margin_ranking_error.len(), 3);
    for r in &a.json.margin_ranking_error {
        assert!(r.mre.is_finite() && r.mre >= 0.0 && r.nc1 >= 0.0);
    }
    // The JSON has exactly the issue's keys.
    let v: serde_json::Value = serde_json::from_str(&ja).unwrap();
    let keys: Vec<&String> = v.as_object().unwrap().keys().collect();
    assert_eq!(keys, ["margin_ranking_error", "scenarios"]);
    let row = v["scenarios"][0].as_object().unwrap();
    let mut rk: Vec<&String> = row.keys().collect();
    rk.sort();
    assert_eq!(
        rk,
        [
            "context",
            "env",
            "high",
            "low",
            "medium",
            "method",
            "posterior_gap",
            "preference",
            "regret",
            "runs"
        ]
    );
    // Report and figures come out of the same output.
    let md = pacer_eval::report::markdown(&a);
    assert!(md.contains("## Table V"), "{md}");
    let fig = pacer_eval::figures::env_figure(&a, Env::Seen).unwrap();
    assert!(fig.width() > 512);
}

#[test]
fn global_map_fusion_rules_on_a_hand_made_sequence() {
    use pacer_eval::sim::{pose_of, GlobalMap};
    let world = u_world();
    let renderer = BevRenderer::new(&BevCamera::default()).unwrap();
    let cam = renderer.camera();
    let view = |v: f32| Costmap::filled(cam.height, cam.width, v);
    // Two views facing +x from 1 m apart: their footprints overlap for most of their depth.
    let a = pose_of(&world, (320, 100), 0.0);
    let b = pose_of(&world, (320, 120), 0.0);
    let seen_by_a_only: Cell = (320, 100 + (cam.near_m / 0.05) as usize + 2);
    let seen_by_both: Cell = (320, 120 + (cam.near_m / 0.05) as usize + 10);
    let run = |fusion: Fusion| {
        let mut g = GlobalMap::new(&world).unwrap().with_fusion(fusion);
        for (pose, v) in [(&a, 0.2), (&b, 0.6), (&b, 1.0)] {
            if fusion == Fusion::None {
                g.clear();
            }
            assert!(g.observe(&world, &renderer, pose, &view(v), None) > 0);
        }
        g
    };
    let latest = run(Fusion::Latest);
    assert_eq!(latest.map.get(seen_by_both), Some(1.0));
    assert_eq!(latest.map.get(seen_by_a_only), Some(0.2));
    let mean = run(Fusion::Mean);
    // (0.2 + 0.6 + 1.0) / 3, computed as a running mean.
    let m = mean.map.get(seen_by_both).unwrap();
    assert!((m - 0.6).abs() < 1e-6, "{m}");
    assert_eq!(mean.map.get(seen_by_a_only), Some(0.2));
    let none = run(Fusion::None);
    assert_eq!(none.map.get(seen_by_both), Some(1.0));
    assert_eq!(none.map.get(seen_by_a_only), None, "forgotten");
    assert_eq!(none.map.valid_count(), {
        let mut g = GlobalMap::new(&world).unwrap();
        g.observe(&world, &renderer, &b, &view(1.0), None);
        g.map.valid_count()
    });
}
