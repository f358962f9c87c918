//! Benchmark scenarios (paper section VI): the environments, the hidden preferences, the
//! preference contexts and the start/goal pairs of each world.
//!
//! - *Seen* environment: campus-style worlds of the campus classes, with world seeds
//!   [`EVAL_WORLD_SEED`]`+ ...`, never used by training (0..), validation (1 000 000..) or the
//!   demo (2 000 000..): the textures are the training ones, the layouts are new.
//! - *Unseen* environment: novel-style worlds of the unseen-test novel kinds only
//!   ([`Split::Test`]), or every novel kind of the terrain folder with [`Split::All`].
//! - Hidden orderings: *realistic* = the tiers of the terrain folder's `terrains.yaml`
//!   ([`Orderings::of_library`]; for the shipped folder [`Ordering::realistic`] for campus worlds
//!   and [`unseen_realistic`] for novel kinds), each replaceable from a file; *inverted* = the
//!   realistic one reversed, so every pairwise preference flips. Tiers follow
//!   [`crate::tiers`].
//! - Contexts: *informative* = `n` pairs of the hidden ordering between terrains present in
//!   the world, patches cut from views of that world; *uninformative* = `n` pairs of the other
//!   environment's realistic (or inverted) ordering, between terrains absent from the world,
//!   patches cut from the other environment's worlds (campus classes for unseen worlds, novel
//!   kinds for seen ones). The inverted context of a world has the realistic one's patches
//!   with every pair swapped, so the two differ only in the direction of the preferences.
//! - Start/goal pairs: `K` per world, both at least `margin` from the world's edge, a
//!   straight-line distance in a range, and a straight line that crosses at least two tiers
//!   (checked on every cell the line passes through).
//!
//! Every random choice is seeded from `(seed, domain, index)` with
//! [`pacer_data::source::derive_rng`].

use pacer_core::{Cell, PreferenceContext, PreferencePair, TerrainLibrary};
use pacer_data::bank::{BankConfig, PatchBank};
use pacer_data::dataset::choose_pairs;
use pacer_data::source::derive_rng;
use pacer_data::world_source::WorldSource;
use pacer_data::{BevCamera, Ordering, Split, TerrainSplits, World, WorldConfig, WorldStyle};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};
use crate::tiers::TierMap;

/// First world seed of benchmark worlds (training 0.., validation 1 000 000.., demo
/// 2 000 000..). Seen worlds of suite seed `s` use `EVAL_WORLD_SEED + 10 000 s + i`, unseen
/// worlds `EVAL_WORLD_SEED + 10 000 s + 5 000 + i`.
pub const EVAL_WORLD_SEED: u64 = 3_000_000;

const DOMAIN_PAIRS: u64 = 0xe7a1_0001;
const DOMAIN_CONTEXT: u64 = 0xe7a1_0002;
const DOMAIN_BANK: u64 = 0xe7a1_0003;

/// Which environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Env {
    /// Campus worlds of the seen terrains.
    Seen,
    /// Novel worlds of unseen terrains.
    Unseen,
}

impl Env {
    /// Both, seen first.
    pub const ALL: [Env; 2] = [Env::Seen, Env::Unseen];

    /// `seen` or `unseen`.
    pub fn name(self) -> &'static str {
        match self {
            Env::Seen => "seen",
            Env::Unseen => "unseen",
        }
    }

    /// The other environment (whose terrains make this one's uninformative contexts).
    pub fn other(self) -> Env {
        match self {
            Env::Seen => Env::Unseen,
            Env::Unseen => Env::Seen,
        }
    }
}

/// Which hidden preference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PreferenceKind {
    /// The realistic ordering.
    Realistic,
    /// The realistic ordering reversed.
    Inverted,
}

impl PreferenceKind {
    /// Both, realistic first.
    pub const ALL: [PreferenceKind; 2] = [PreferenceKind::Realistic, PreferenceKind::Inverted];

    /// `realistic` or `inverted`.
    pub fn name(self) -> &'static str {
        match self {
            PreferenceKind::Realistic => "realistic",
            PreferenceKind::Inverted => "inverted",
        }
    }

    /// `realistic` itself or reversed.
    pub fn apply(self, realistic: &Ordering) -> Ordering {
        match self {
            PreferenceKind::Realistic => realistic.clone(),
            PreferenceKind::Inverted => realistic.inverted(),
        }
    }
}

/// Which context.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContextKind {
    /// Pairs of terrains present in the world.
    Informative,
    /// Pairs only of terrains absent from the world.
    Uninformative,
}

impl ContextKind {
    /// Both, informative first.
    pub const ALL: [ContextKind; 2] = [ContextKind::Informative, ContextKind::Uninformative];

    /// `informative` or `uninformative`.
    pub fn name(self) -> &'static str {
        match self {
            ContextKind::Informative => "informative",
            ContextKind::Uninformative => "uninformative",
        }
    }
}

/// The realistic ordering of the bundled novel kinds (the unseen environment's hidden
/// realistic preference), from the shipped `data/terrain/terrains.yaml`, which says why: 9 tiers
/// from smooth flat paving to what is not traversable, for a small wheeled robot that should
/// keep to firm, even, dry ground.
pub fn unseen_realistic() -> Ordering {
    Ordering::realistic_of(
        pacer_core::TerrainMeta::shipped(),
        pacer_core::TerrainGroup::Novel,
    )
    .unwrap_or_else(|e| unreachable!("the shipped terrains.yaml ranks novel kinds: {e}"))
}

/// How the worlds of a suite are made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScenarioConfig {
    /// Suite seed.
    pub seed: u64,
    /// Worlds per environment.
    pub worlds: usize,
    /// World side, pixels (5 cm).
    pub world_size: usize,
    /// Start/goal pairs per world (K).
    pub runs_per_world: usize,
    /// Straight-line start-goal distance range, metres.
    pub min_distance_m: f64,
    /// Upper end of that range.
    pub max_distance_m: f64,
    /// Start and goal keep this far from the world's edge, metres.
    pub margin_m: f64,
    /// Context pairs n.
    pub pairs: usize,
    /// Patches per terrain cut from each world (informative contexts, baselines' patches).
    pub bank_per_terrain: usize,
    /// Views the bank of a world may use.
    pub bank_views: usize,
    /// Texture split of the unseen worlds.
    pub split: Split,
}

/// The realistic orderings of both environments.
#[derive(Debug, Clone, PartialEq)]
pub struct Orderings {
    /// Campus worlds.
    pub seen: Ordering,
    /// Novel worlds.
    pub unseen: Ordering,
}

impl Default for Orderings {
    fn default() -> Self {
        Orderings {
            seen: Ordering::realistic(),
            unseen: unseen_realistic(),
        }
    }
}

impl Orderings {
    /// The realistic orderings of a terrain folder, from its `terrains.yaml` tiers (campus
    /// classes for seen worlds, novel kinds for unseen ones).
    pub fn of_library(lib: &TerrainLibrary) -> Result<Self> {
        Ok(Orderings {
            seen: Ordering::realistic_of(&lib.meta, pacer_core::TerrainGroup::Campus)?,
            unseen: Ordering::realistic_of(&lib.meta, pacer_core::TerrainGroup::Novel)?,
        })
    }

    /// The realistic ordering of `env`.
    pub fn of(&self, env: Env) -> &Ordering {
        match env {
            Env::Seen => &self.seen,
            Env::Unseen => &self.unseen,
        }
    }
}

/// One benchmark world, its patches and its start/goal pairs.
#[derive(Debug, Clone)]
pub struct EvalWorld {
    /// Environment.
    pub env: Env,
    /// Index within the environment.
    pub index: usize,
    /// The world (as a one-world view source, which owns the BEV renderer).
    pub source: WorldSource,
    /// Patches of the world's terrains cut from views of it, keyed by terrain name.
    pub bank: PatchBank,
    /// Tiers under the realistic hidden ordering.
    pub realistic: TierMap,
    /// Tiers under the inverted hidden ordering.
    pub inverted: TierMap,
    /// Start and goal cells (world pixels, row 0 at the top).
    pub pairs: Vec<(Cell, Cell)>,
}

impl EvalWorld {
    /// The world.
    pub fn world(&self) -> &World {
        &self.source.worlds()[0]
    }

    /// Tiers under a preference.
    pub fn tiers(&self, pref: PreferenceKind) -> &TierMap {
        match pref {
            PreferenceKind::Realistic => &self.realistic,
            PreferenceKind::Inverted => &self.inverted,
        }
    }

    /// Terrain names present in the world.
    pub fn terrain_names(&self) -> Vec<String> {
        self.world()
            .legend
            .entries
            .iter()
            .map(|e| e.name.clone())
            .collect()
    }
}

/// The worlds of both environments.
#[derive(Debug, Clone)]
pub struct Scenarios {
    /// Seen worlds, then unseen worlds.
    pub worlds: Vec<EvalWorld>,
    /// Realistic orderings.
    pub orderings: Orderings,
    /// Context pairs n.
    pub pairs: usize,
    /// Suite seed.
    pub seed: u64,
}

/// World seed of world `i` of `env` for suite seed `seed`.
pub fn world_seed(env: Env, seed: u64, i: usize) -> u64 {
    let base = EVAL_WORLD_SEED + 10_000 * seed;
    match env {
        Env::Seen => base + i as u64,
        Env::Unseen => base + 5_000 + i as u64,
    }
}

/// Cells the straight segment from `a` to `b` passes through (sampled every 0.25 cell).
pub fn line_cells(a: Cell, b: Cell) -> Vec<Cell> {
    let (dr, dc) = (b.0 as f64 - a.0 as f64, b.1 as f64 - a.1 as f64);
    let n = ((dr.abs().max(dc.abs())) * 4.0).ceil().max(1.0) as usize;
    let mut out: Vec<Cell> = Vec::with_capacity(n / 4 + 2);
    for k in 0..=n {
        let t = k as f64 / n as f64;
        let c = (
            (a.0 as f64 + 0.5 + t * dr).floor() as usize,
            (a.1 as f64 + 0.5 + t * dc).floor() as usize,
        );
        if out.last() != Some(&c) {
            out.push(c);
        }
    }
    out
}

/// `k` start/goal pairs on `world`, see the module docs.
pub fn choose_start_goals(
    world: &World,
    tiers: &TierMap,
    cfg: &ScenarioConfig,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<(Cell, Cell)>> {
    let res = world.resolution();
    let (h, w) = (world.height(), world.width());
    let margin = (cfg.margin_m / res).ceil() as usize;
    if 2 * margin + 2 > h.min(w) {
        return Err(EvalError::Scenario(format!(
            "a {w} x {h} world is too small for a {} m margin",
            cfg.margin_m
        )));
    }
    let (dmin, dmax) = (cfg.min_distance_m / res, cfg.max_distance_m / res);
    let mut out = Vec::with_capacity(cfg.runs_per_world);
    for _ in 0..200_000 {
        if out.len() == cfg.runs_per_world {
            break;
        }
        let pick = |rng: &mut ChaCha8Rng| -> Cell {
            (
                rng.random_range(margin..h - margin),
                rng.random_range(margin..w - margin),
            )
        };
        let (s, g) = (pick(rng), pick(rng));
        let d = (s.0 as f64 - g.0 as f64).hypot(s.1 as f64 - g.1 as f64);
        if d < dmin || d > dmax {
            continue;
        }
        let mut seen = [false; 3];
        for c in line_cells(s, g) {
            seen[tiers.tier(world.labels[c.0 * w + c.1]).index()] = true;
        }
        if seen.iter().filter(|&&x| x).count() >= 2 {
            out.push((s, g));
        }
    }
    if out.len() < cfg.runs_per_world {
        return Err(EvalError::Scenario(format!(
            "found only {} of {} start/goal pairs crossing two tiers in a {w} x {h} world",
            out.len(),
            cfg.runs_per_world
        )));
    }
    Ok(out)
}

/// `n` pairs of `ordering` between terrains that have patches in `bank` and pass `allowed`,
/// as a context (patches drawn from the bank) and as terrain names. `None` if no pair is
/// possible.
pub fn make_context(
    ordering: &Ordering,
    bank: &PatchBank,
    allowed: impl Fn(&str) -> bool,
    n: usize,
    rng: &mut ChaCha8Rng,
) -> Result<Option<ScenarioContext>> {
    let names = choose_pairs(ordering, |_| true, |t| bank.has(t) && allowed(t), n, rng);
    if names.is_empty() {
        return Ok(None);
    }
    let mut pairs = Vec::with_capacity(names.len());
    for (a, b) in &names {
        let (Some(pa), Some(pb)) = (bank.sample(a, rng), bank.sample(b, rng)) else {
            return Ok(None);
        };
        pairs.push(PreferencePair {
            preferred: pa.clone().with_terrain(a.clone()),
            other: pb.clone().with_terrain(b.clone()),
        });
    }
    Ok(Some(ScenarioContext {
        context: PreferenceContext::new(pairs)?,
        pairs: names,
    }))
}

/// The context of one (world, preference, context kind), with the names of its pairs.
#[derive(Debug, Clone)]
pub struct ScenarioContext {
    /// Patches.
    pub context: PreferenceContext,
    /// `(preferred, other)` terrain names per pair.
    pub pairs: NamedPairs,
}

/// Terrain names of context pairs, `(preferred, other)`.
pub type NamedPairs = Vec<(String, String)>;

impl Scenarios {
    /// Generates the worlds, their banks and start/goal pairs.
    pub fn build(
        lib: &TerrainLibrary,
        cfg: &ScenarioConfig,
        orderings: Orderings,
        camera: &BevCamera,
    ) -> Result<Self> {
        let splits = TerrainSplits::new(lib);
        let mut worlds = Vec::new();
        for env in Env::ALL {
            for i in 0..cfg.worlds {
                let seed = world_seed(env, cfg.seed, i);
                let (style, split) = match env {
                    Env::Seen => (WorldStyle::Campus, Split::Test),
                    Env::Unseen => (WorldStyle::Novel, cfg.split),
                };
                let wcfg = WorldConfig {
                    style,
                    seed,
                    width: cfg.world_size,
                    height: cfg.world_size,
                    ..WorldConfig::default()
                };
                let world = World::generate(lib, &splits, split, &wcfg)?;
                let realistic_all = orderings.of(env);
                let realistic = TierMap::for_world(&world, realistic_all)?;
                let inverted = TierMap::for_world(&world, &realistic_all.inverted())?;
                let mut rng = derive_rng(seed, DOMAIN_PAIRS, 0);
                let pairs = choose_start_goals(&world, &realistic, cfg, &mut rng)?;
                let source = WorldSource::new(vec![world], camera)?;
                let bank_cfg = BankConfig {
                    per_terrain: cfg.bank_per_terrain,
                    max_views: cfg.bank_views,
                    ..BankConfig::default()
                };
                let bank = PatchBank::build(&source, &bank_cfg, seed ^ DOMAIN_BANK)?;
                tracing::info!(
                    "{} world {i} (seed {seed}): {} terrains, {} patches",
                    env.name(),
                    realistic.labels.len(),
                    bank.total()
                );
                worlds.push(EvalWorld {
                    env,
                    index: i,
                    source,
                    bank,
                    realistic,
                    inverted,
                    pairs,
                });
            }
        }
        Ok(Scenarios {
            worlds,
            orderings,
            pairs: cfg.pairs,
            seed: cfg.seed,
        })
    }

    /// The worlds of one environment.
    pub fn of(&self, env: Env) -> impl Iterator<Item = &EvalWorld> {
        self.worlds.iter().filter(move |w| w.env == env)
    }

    /// Patches of every terrain of an environment's worlds (merged banks).
    pub fn env_bank(&self, env: Env) -> PatchBank {
        let mut bank = PatchBank::new();
        for w in self.of(env) {
            bank.extend(w.bank.clone());
        }
        bank
    }

    /// The context a world gets for a preference and context kind, or `None` when the terrain
    /// folder offers no pair for it (e.g. no other environment's patches).
    pub fn context(
        &self,
        world: &EvalWorld,
        pref: PreferenceKind,
        kind: ContextKind,
        other_bank: &PatchBank,
    ) -> Result<Option<ScenarioContext>> {
        let idx = (world.env as u64) << 32 | world.index as u64;
        let mut rng = derive_rng(self.seed, DOMAIN_CONTEXT ^ kind as u64, idx);
        let present = world.terrain_names();
        // Drawn for the realistic preference; the inverted context swaps each pair.
        let found = match kind {
            ContextKind::Informative => make_context(
                &world.realistic.ordering,
                &world.bank,
                |_| true,
                self.pairs,
                &mut rng,
            )?,
            ContextKind::Uninformative => make_context(
                self.orderings.of(world.env.other()),
                other_bank,
                |t| !present.iter().any(|p| p == t),
                self.pairs,
                &mut rng,
            )?,
        };
        let Some(ScenarioContext { context, pairs }) = found else {
            return Ok(None);
        };
        Ok(Some(match pref {
            PreferenceKind::Realistic => ScenarioContext { context, pairs },
            PreferenceKind::Inverted => ScenarioContext {
                context: context.inverted(),
                pairs: pairs.into_iter().map(|(a, b)| (b, a)).collect(),
            },
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unseen_ordering_covers_every_bundled_novel_kind() {
        let lib = TerrainLibrary::load(&pacer_core::terrain::bundled_terrain_dir()).unwrap();
        let o = unseen_realistic();
        for c in lib.group(pacer_core::TerrainGroup::Novel) {
            assert!(o.contains(&c.name), "{} is not ordered", c.name);
        }
        assert_eq!(
            o.num_terrains(),
            lib.group(pacer_core::TerrainGroup::Novel).count()
        );
        // The tiers written in Rust before they moved to terrains.yaml, member order included.
        assert_eq!(
            o.to_string(),
            "{limestone_paving, sandstone_flagstones, stone_mosaic_tan, terracotta_tiles} > \
             {wood_deck, wood_planks, metal_grating} > \
             {granite_setts, stone_setts, cobblestone_dark, cobblestone_grey} > \
             {gravel_brown, gravel_dark, dirt, clay, lakebed_dry, dry_mud_cracked} > \
             {dry_grass, dry_grass_field, moss, forest_floor, dry_forest_litter, soil} > \
             {sand_fine, ploughed_field, rocky_dirt, rubble_ground} > \
             {sand_dunes, snow, snow_crust, mud, mud_puddles, mud_dark} > \
             {ice_cracked, ice_dark} > {granite_rock, volcanic_rock, water}"
        );
        assert_eq!(Orderings::of_library(&lib).unwrap(), Orderings::default());
    }

    #[test]
    fn line_cells_are_connected_and_end_at_both_cells() {
        let cells = line_cells((10, 3), (2, 20));
        assert_eq!(cells.first(), Some(&(10, 3)));
        assert_eq!(cells.last(), Some(&(2, 20)));
        for w in cells.windows(2) {
            assert!(w[0].0.abs_diff(w[1].0) <= 1 && w[0].1.abs_diff(w[1].1) <= 1);
        }
    }
}
