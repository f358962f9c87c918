//! The example engine: one view, an ordering and patch banks in, an example (context, BEV,
//! target) out, for each of the three datasets.

use super::*;
use crate::bev::BevView;
use crate::source::ViewKey;

/// A novel terrain kind available to D_synthetic.
#[derive(Debug, Clone)]
struct SyntheticKind {
    name: String,
    textures: Vec<Texture>,
}

/// Everything examples are made from: a view source, patch banks, novel textures and the
/// configuration. Shared (`Arc`) by any number of [`ExampleStream`]s.
pub struct ExampleEngine {
    source: Arc<dyn ViewSource>,
    terrain_bank: PatchBank,
    synthetic: Vec<SyntheticKind>,
    texture_bank: PatchBank,
    config: ExampleConfig,
}

impl std::fmt::Debug for ExampleEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExampleEngine")
            .field("scenes", &self.source.num_scenes())
            .field("terrain_patches", &self.terrain_bank.total())
            .field("synthetic_kinds", &self.synthetic.len())
            .field("texture_patches", &self.texture_bank.total())
            .field("config", &self.config)
            .finish()
    }
}

impl ExampleEngine {
    /// Builds the banks (terrain banks from `source`, texture banks for every texture of the
    /// `synthetic` kinds) with `seed` and checks the configuration.
    ///
    /// `synthetic` are the synthetic-train novel kinds; pass none to use only D_real and
    /// D_shuffled.
    pub fn build(
        source: Arc<dyn ViewSource>,
        synthetic: &[&TerrainClass],
        config: ExampleConfig,
        bank_config: &BankConfig,
        seed: u64,
    ) -> Result<Self> {
        // Fail on a bad configuration before the (seconds-long) bank building.
        check_config(source.as_ref(), synthetic, &config)?;
        let terrain_bank = PatchBank::build(source.as_ref(), bank_config, seed)?;
        let textures: Vec<(String, &Texture)> = synthetic
            .iter()
            .flat_map(|c| c.textures.iter().map(|t| (t.file.clone(), t)))
            .collect();
        let texture_bank =
            PatchBank::build_textures(source.as_ref(), &textures, bank_config, seed)?;
        ExampleEngine::from_parts(source, terrain_bank, synthetic, texture_bank, config)
    }

    /// Assembles an engine from banks built elsewhere (imported, or loaded).
    ///
    /// Fails if n is outside 1..=8, if the realistic ordering implies no pair, if a terrain of
    /// the source is not ordered, or if a novel kind's name is also an ordered terrain.
    pub fn from_parts(
        source: Arc<dyn ViewSource>,
        terrain_bank: PatchBank,
        synthetic: &[&TerrainClass],
        texture_bank: PatchBank,
        config: ExampleConfig,
    ) -> Result<Self> {
        check_config(source.as_ref(), synthetic, &config)?;
        let mut kinds = Vec::new();
        for c in synthetic {
            let textures: Vec<Texture> = c
                .textures
                .iter()
                .filter(|t| texture_bank.has(&t.file))
                .cloned()
                .collect();
            if !textures.is_empty() {
                kinds.push(SyntheticKind {
                    name: c.name.clone(),
                    textures,
                });
            }
        }
        if config.realistic.num_pairs() < config.pairs {
            tracing::warn!(
                "the ordering implies {} pairs, fewer than n = {}: contexts repeat pairs",
                config.realistic.num_pairs(),
                config.pairs
            );
        }
        Ok(ExampleEngine {
            source,
            terrain_bank,
            synthetic: kinds,
            texture_bank,
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ExampleConfig {
        &self.config
    }

    /// The view source.
    pub fn source(&self) -> &dyn ViewSource {
        self.source.as_ref()
    }

    /// Banks of the seen terrains, keyed by name.
    pub fn terrain_bank(&self) -> &PatchBank {
        &self.terrain_bank
    }

    /// Banks of the synthetic textures, keyed by texture file.
    pub fn texture_bank(&self) -> &PatchBank {
        &self.texture_bank
    }

    /// Whether D_synthetic examples can be made (some novel texture has a bank).
    pub fn has_synthetic(&self) -> bool {
        !self.synthetic.is_empty()
    }

    /// Example `index` of the stream with `seed`, of a dataset drawn uniformly from `mix`.
    pub fn example(&self, seed: u64, index: u64, mix: &[DatasetKind]) -> Result<Example> {
        let mut rng = derive_rng(seed, DOMAIN_EXAMPLE, index);
        let kind = *mix
            .choose(&mut rng)
            .ok_or_else(|| DataError::Invalid("empty dataset mix".into()))?;
        if kind == DatasetKind::Synthetic && self.synthetic.is_empty() {
            return Err(DataError::Invalid(
                "D_synthetic needs novel textures (synthetic-train kinds with a patch bank)".into(),
            ));
        }
        for _ in 0..self.config.max_tries.max(1) {
            if let Some(mut ex) = self.try_example(kind, index, mix, &mut rng)? {
                if let Some(aug) = &self.config.augment {
                    let mut rng = derive_rng(seed, DOMAIN_AUGMENT, index);
                    aug.apply(&mut ex.bev, &mut ex.context, &mut rng)?;
                }
                return Ok(ex);
            }
        }
        Err(DataError::Invalid(format!(
            "example {index}: no view with at least {} terrains in {} tries",
            self.config.min_terrains, self.config.max_tries
        )))
    }

    /// The prior over orderings that a batch drawn uniformly from `mix` samples from: the
    /// realistic ordering with D_real's share, its inversion and uniformly random orderings
    /// with D_shuffled's two parts, uniformly random ones with D_synthetic's.
    fn mix_prior(&self, mix: &[DatasetKind]) -> OrderingPrior {
        let share = |k: DatasetKind| {
            mix.iter().filter(|&&m| m == k).count() as f64 / mix.len().max(1) as f64
        };
        let inv = self.config.inverted_probability.clamp(0.0, 1.0);
        let shuffled = share(DatasetKind::Shuffled);
        OrderingPrior {
            families: vec![
                (share(DatasetKind::Real), self.config.realistic.clone()),
                (shuffled * inv, self.config.realistic.inverted()),
            ],
            uniform: shuffled * (1.0 - inv) + share(DatasetKind::Synthetic),
        }
    }

    /// A random ordering of `base`'s terrains, see [`ExampleConfig::random_ties`].
    fn random_ordering(&self, base: &Ordering, rng: &mut ChaCha8Rng) -> Ordering {
        if self.config.random_ties {
            base.shuffled(rng)
        } else {
            base.permuted(rng)
        }
    }

    /// One attempt on a freshly drawn view; `None` if the view is unusable.
    fn try_example(
        &self,
        kind: DatasetKind,
        index: u64,
        mix: &[DatasetKind],
        rng: &mut ChaCha8Rng,
    ) -> Result<Option<Example>> {
        let key = self.source.sample_key(rng)?;
        let names = LabelNames::new(self.source.scene_labels(key.scene));
        let Some(significant) = self.significant_terrains(&key, &names)? else {
            return Ok(None);
        };
        let (view, ordering, inverted, replaced) =
            self.draw_view(kind, &key, &names, &significant, rng)?;
        let labelled = label_view(&view, &names, &replaced, key.scene)?;
        let (context, pairs) = self.draw_context(&ordering, &labelled.terrains, &replaced, rng)?;
        // Costed after the context is drawn: the implied target needs its pairs (the others
        // do not, and costing draws nothing from the stream).
        let terrain_costs = match self.config.target_rule {
            TargetRule::Implied => implied_costs(&ordering, &pairs, &labelled.terrains),
            TargetRule::Posterior => {
                posterior_targets(&self.mix_prior(mix), &ordering, &pairs, &labelled.terrains)?
            }
            rule => terrain_targets(rule, &ordering, &labelled.terrains)?,
        };
        let target = labelled
            .labels
            .iter()
            .map(|&l| {
                if l == NO_LABEL {
                    0.0
                } else {
                    terrain_costs[usize::from(l)]
                }
            })
            .collect();
        Ok(Some(Example {
            bev: view.rgb,
            valid: view.valid,
            target,
            context,
            dataset: kind,
            index,
            terrains: labelled.terrains,
            terrain_costs,
            labels: labelled.labels,
            ordering,
            pairs,
            inverted,
            replaced,
            scene: key.scene,
            pose: key.pose,
        }))
    }

    /// The terrains of the view at `key` large enough to count (from its labels alone, before
    /// the costly render), or `None` when there are fewer than the config's minimum.
    fn significant_terrains(
        &self,
        key: &ViewKey,
        names: &LabelNames,
    ) -> Result<Option<Vec<String>>> {
        let (pre_labels, pre_valid) = self.source.view_labels(key)?;
        let counts = terrain_pixels(&pre_labels, &pre_valid, names, key.scene)?;
        let total: usize = counts.values().sum();
        // Terrains large enough to see: a sliver of a few pixels does not make a view
        // "two-terrain", nor is it worth replacing.
        let min_px = (f64::from(self.config.min_terrain_share) * total as f64).ceil() as usize;
        let significant: Vec<String> = counts
            .iter()
            .filter(|(_, &n)| n >= min_px.max(1))
            .map(|(t, _)| t.clone())
            .collect();
        Ok((significant.len() >= self.config.min_terrains.max(1)).then_some(significant))
    }

    /// The rendered view and the example's ordering for `kind`: the realistic one (D_real),
    /// inverted or random (D_shuffled), or random over the view with some terrains re-textured
    /// by synthetic-train kinds (D_synthetic); with whether it is the inversion and what was
    /// replaced.
    fn draw_view(
        &self,
        kind: DatasetKind,
        key: &ViewKey,
        names: &LabelNames,
        significant: &[String],
        rng: &mut ChaCha8Rng,
    ) -> Result<(BevView, Ordering, bool, Vec<Replacement>)> {
        let mut ordering = self.config.realistic.clone();
        let mut inverted = false;
        let mut replaced = Vec::new();
        let view = match kind {
            DatasetKind::Real => self.source.render(key)?,
            DatasetKind::Shuffled => {
                if rng.random_bool(self.config.inverted_probability.clamp(0.0, 1.0)) {
                    ordering = ordering.inverted();
                    inverted = true;
                } else {
                    ordering = self.random_ordering(&ordering, rng);
                }
                self.source.render(key)?
            }
            DatasetKind::Synthetic => {
                let max_k = self
                    .config
                    .max_replaced
                    .min(significant.len())
                    .min(self.synthetic.len())
                    .max(1);
                let k = rng.random_range(1..=max_k);
                let terrains = rand::seq::index::sample(rng, significant.len(), k).into_vec();
                let kinds = rand::seq::index::sample(rng, self.synthetic.len(), k).into_vec();
                let mut overrides: Vec<(u16, &Texture)> = Vec::new();
                for (&t, &s) in terrains.iter().zip(&kinds) {
                    let original = significant[t].clone();
                    let novel = &self.synthetic[s];
                    let tex = novel
                        .textures
                        .choose(rng)
                        .ok_or_else(|| DataError::Invalid("novel kind without texture".into()))?;
                    overrides.extend(names.labels_of(&original).map(|l| (l, tex)));
                    ordering = ordering.substitute(&original, &novel.name)?;
                    replaced.push(Replacement {
                        original,
                        name: novel.name.clone(),
                        texture: tex.file.clone(),
                    });
                }
                let view = self
                    .source
                    .render_overridden(key, &overrides, rng.random())?;
                ordering = self.random_ordering(&ordering, rng);
                view
            }
        };
        Ok((view, ordering, inverted, replaced))
    }

    /// The context: pairs chosen from `ordering` (see [`choose_pairs`]; uniformly for the
    /// config's share of examples), each patch drawn from the terrain's bank, or from the
    /// replacing texture's bank for a re-textured terrain.
    fn draw_context(
        &self,
        ordering: &Ordering,
        terrains: &[String],
        replaced: &[Replacement],
        rng: &mut ChaCha8Rng,
    ) -> Result<(PreferenceContext, Vec<(String, String)>)> {
        let in_view: BTreeSet<&str> = terrains.iter().map(String::as_str).collect();
        let bank_key = |t: &str| -> (bool, String) {
            match replaced.iter().find(|r| r.name == t) {
                Some(r) => (true, r.texture.clone()),
                None => (false, t.to_owned()),
            }
        };
        let has_bank = |t: &str| {
            let (tex, k) = bank_key(t);
            if tex {
                self.texture_bank.has(&k)
            } else {
                self.terrain_bank.has(&k)
            }
        };
        let share = self.config.uniform_context_share;
        let uniform = share > 0.0 && rng.random_bool(share.min(1.0));
        let pairs = choose_pairs(
            ordering,
            |t| !uniform && in_view.contains(t),
            has_bank,
            self.config.pairs,
            rng,
        );
        if pairs.is_empty() {
            return Err(DataError::Invalid(format!(
                "no pair of `{ordering}` has patches in both banks"
            )));
        }
        let mut draw = |t: &str| -> Result<pacer_core::Patch> {
            let (tex, k) = bank_key(t);
            let bank = if tex {
                &self.texture_bank
            } else {
                &self.terrain_bank
            };
            bank.sample(&k, rng)
                .cloned()
                .ok_or_else(|| DataError::Invalid(format!("no patch of `{k}`")))
        };
        let mut context_pairs = Vec::with_capacity(pairs.len());
        for (a, b) in &pairs {
            let preferred = draw(a)?;
            let other = draw(b)?;
            context_pairs.push(PreferencePair { preferred, other });
        }
        Ok((PreferenceContext::new(context_pairs)?, pairs))
    }
}

/// A rendered view's labels mapped to the example's terrains (sorted names, after
/// replacement).
struct LabelledView {
    terrains: Vec<String>,
    labels: Vec<u16>,
}

/// Labels of `view`: each valid pixel gets its terrain's index among the view's terrains,
/// other pixels [`NO_LABEL`].
fn label_view(
    view: &BevView,
    names: &LabelNames,
    replaced: &[Replacement],
    scene: usize,
) -> Result<LabelledView> {
    let present = terrain_pixels(&view.labels, &view.valid, names, scene)?;
    // Scene labels -> view terrain names (after replacement).
    let renamed = |n: &str| -> String {
        replaced
            .iter()
            .find(|r| r.original == n)
            .map_or_else(|| n.to_owned(), |r| r.name.clone())
    };
    let terrains: Vec<String> = {
        let mut v: Vec<String> = present.keys().map(|n| renamed(n)).collect();
        v.sort();
        v
    };
    let local: HashMap<u16, u16> = names
        .iter()
        .filter_map(|(l, n)| {
            let n = renamed(n);
            terrains.iter().position(|t| *t == n).map(|i| (l, i as u16))
        })
        .collect();
    let labels = view
        .labels
        .iter()
        .zip(&view.valid)
        .map(|(&l, &ok)| match (ok, local.get(&l)) {
            (true, Some(&i)) => i,
            _ => NO_LABEL,
        })
        .collect();
    Ok(LabelledView { terrains, labels })
}

/// Costs of `terrains` under [`TargetRule::Implied`]: levels of the order that the context's
/// `pairs` (`(preferred, other)` names) imply, placed on `[0, 1]`.
///
/// - A terrain the context names gets `level / (levels - 1)`, its level being the longest
///   chain of pairs that leads to it from a terrain no pair prefers anything to (the
///   context's most preferred terrains are level 0). A terrain in two pairs takes the longer
///   chain. This needs nothing but the context, so the network can read it off the patches.
/// - A terrain it does not name is placed by the hidden `ordering` between its nearest named
///   neighbours: the mean cost of the named terrains it ties with if there are any, else the
///   midpoint of the nearest more and less preferred named tiers' mean costs; 1 if every named
///   terrain is preferred to it, 0 if it is preferred to every named terrain, 0.5 if it is
///   not ordered or the context names nothing ordered. This part is the learnt prior's job at
///   deployment (the context does not say it).
///
/// Pairs that would close a cycle (contexts are drawn from an ordering, so none do) are not
/// followed beyond the number of named terrains.
pub fn implied_costs(
    ordering: &Ordering,
    pairs: &[(String, String)],
    terrains: &[String],
) -> Vec<f32> {
    let mut named: Vec<&str> = Vec::new();
    for (a, b) in pairs {
        for t in [a.as_str(), b.as_str()] {
            if !named.contains(&t) {
                named.push(t);
            }
        }
    }
    let edges: Vec<(usize, usize)> = pairs
        .iter()
        .filter_map(|(a, b)| {
            let at = |t: &String| named.iter().position(|n| n == t);
            Some((at(a)?, at(b)?))
        })
        .collect();
    // Longest-chain levels by relaxation: at most `named.len()` rounds on an acyclic context.
    let mut level = vec![0usize; named.len()];
    for _ in 0..named.len() {
        let mut changed = false;
        for &(ia, ib) in &edges {
            if level[ib] < level[ia] + 1 {
                level[ib] = level[ia] + 1;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    let top = level.iter().copied().max().unwrap_or(0).max(1) as f32;
    let named_cost = |t: &str| {
        named
            .iter()
            .position(|n| *n == t)
            .map(|i| level[i] as f32 / top)
    };
    let mean = |tier: usize| -> Option<f32> {
        let costs: Vec<f32> = ordering.tiers()[tier]
            .iter()
            .filter_map(|t| named_cost(t))
            .collect();
        (!costs.is_empty()).then(|| costs.iter().sum::<f32>() / costs.len() as f32)
    };
    terrains
        .iter()
        .map(|t| {
            if let Some(c) = named_cost(t) {
                return c;
            }
            let Some(tier) = ordering.tier_of(t) else {
                return 0.5;
            };
            if let Some(c) = mean(tier) {
                return c;
            }
            let above = (0..tier).rev().find_map(mean);
            let below = (tier + 1..ordering.num_tiers()).find_map(mean);
            match (above, below) {
                (Some(a), Some(b)) => 0.5 * (a + b),
                (Some(_), None) => 1.0,
                (None, Some(_)) => 0.0,
                (None, None) => 0.5,
            }
        })
        .collect()
}

/// Costs of `terrains` under [`TargetRule::Posterior`]: the posterior mean cost of each, given
/// the context's `pairs` and `prior`, over the terrains `ordering` holds (the example's
/// ordered terrains; a terrain of the view it lacks costs 0.5).
pub fn posterior_targets(
    prior: &OrderingPrior,
    ordering: &Ordering,
    pairs: &[(String, String)],
    terrains: &[String],
) -> Result<Vec<f32>> {
    let ordered: Vec<String> = ordering.terrains().map(str::to_owned).collect();
    let costs = posterior_costs(&ordered, pairs, prior)?;
    Ok(terrains
        .iter()
        .map(|t| {
            ordered
                .iter()
                .position(|o| o == t)
                .map_or(0.5, |i| costs[i] as f32)
        })
        .collect())
}

/// Target cost of each of a view's `terrains` (distinct names) under `rule` and the example's
/// `ordering`, see the module docs. Under [`TargetRule::Context`] a terrain's cost depends on
/// the ordering only, never on the other terrains of the view. A terrain the ordering does
/// not hold costs 0 (the engine checks beforehand that the ordering holds every terrain).
/// [`TargetRule::Implied`] also needs the context's pairs: it is an error here, see
/// [`implied_costs`].
pub fn terrain_targets(
    rule: TargetRule,
    ordering: &Ordering,
    terrains: &[String],
) -> Result<Vec<f32>> {
    let mut costs: Vec<f32> = match rule {
        TargetRule::InView => {
            let restricted = ordering
                .restrict(|n| terrains.iter().any(|t| t == n))
                .ok_or_else(|| DataError::Ordering("no terrain of the view is ordered".into()))?;
            terrains
                .iter()
                .map(|t| restricted.cost(t).unwrap_or(0.0))
                .collect()
        }
        TargetRule::Implied | TargetRule::Posterior => {
            return Err(DataError::Invalid(
                "the implied and posterior targets need the context's pairs: use \
                 `implied_costs` or `posterior_targets`"
                    .into(),
            ))
        }
        TargetRule::FullStretched | TargetRule::Context => terrains
            .iter()
            .map(|t| ordering.cost(t).unwrap_or(0.0))
            .collect(),
    };
    if rule != TargetRule::Context {
        // Every listed terrain has a valid pixel, so stretching the per-terrain costs is the
        // stretch over the valid area.
        let all = vec![true; costs.len()];
        contrast_stretch(&mut costs, &all);
    }
    Ok(costs)
}

/// The checks of [`ExampleEngine::from_parts`] that need no bank.
fn check_config(
    source: &dyn ViewSource,
    synthetic: &[&TerrainClass],
    config: &ExampleConfig,
) -> Result<()> {
    if !(1..=MAX_PAIRS).contains(&config.pairs) {
        return Err(DataError::Invalid(format!(
            "context pairs n = {} is outside 1..={MAX_PAIRS}",
            config.pairs
        )));
    }
    if config.realistic.num_pairs() == 0 {
        return Err(DataError::Ordering(format!(
            "`{}` has a single tier: it implies no preference pair",
            config.realistic
        )));
    }
    let unordered: Vec<String> = source
        .terrain_names()
        .into_iter()
        .filter(|n| !config.realistic.contains(n))
        .collect();
    if !unordered.is_empty() {
        return Err(DataError::Ordering(format!(
            "terrains {} of the views are not in the ordering `{}`",
            unordered.join(", "),
            config.realistic
        )));
    }
    if let Some(c) = synthetic
        .iter()
        .find(|c| config.realistic.contains(&c.name))
    {
        return Err(DataError::Ordering(format!(
            "novel kind `{}` is also a terrain of the ordering",
            c.name
        )));
    }
    Ok(())
}

/// Valid pixels per terrain name in the view (names with none are absent); fails on a label
/// the scene does not name.
fn terrain_pixels(
    labels: &[u16],
    valid: &[bool],
    names: &LabelNames,
    scene: usize,
) -> Result<BTreeMap<String, usize>> {
    let mut by_label: BTreeMap<u16, usize> = BTreeMap::new();
    let mut run: Option<(u16, usize)> = None;
    // Labels come in long runs: count runs, not pixels, in the map.
    for (&l, &ok) in labels.iter().zip(valid) {
        if !ok {
            continue;
        }
        match &mut run {
            Some((cur, n)) if *cur == l => *n += 1,
            _ => {
                if let Some((cur, n)) = run {
                    *by_label.entry(cur).or_default() += n;
                }
                run = Some((l, 1));
            }
        }
    }
    if let Some((cur, n)) = run {
        *by_label.entry(cur).or_default() += n;
    }
    let mut out = BTreeMap::new();
    for (l, n) in by_label {
        let name = names.get(l).ok_or_else(|| {
            DataError::Invalid(format!("scene {scene}: label {l} has no terrain name"))
        })?;
        *out.entry(name.to_owned()).or_default() += n;
    }
    Ok(out)
}

/// Draws the `n` context pairs of an example (see the module docs for the rule): eligible pairs
/// are those of `ordering` whose two terrains are `available`; they are taken without
/// replacement, pairs with both terrains `in_view` first, then with one, then the rest, each
/// group in random order; only if fewer than `n` are eligible are they drawn again. The result
/// is shuffled. Empty if no pair is eligible.
pub fn choose_pairs<R: Rng + ?Sized>(
    ordering: &Ordering,
    in_view: impl Fn(&str) -> bool,
    available: impl Fn(&str) -> bool,
    n: usize,
    rng: &mut R,
) -> Vec<(String, String)> {
    let mut groups: [Vec<(String, String)>; 3] = Default::default();
    for (a, b) in ordering.pairs() {
        if !(available(&a) && available(&b)) {
            continue;
        }
        let seen = usize::from(in_view(&a)) + usize::from(in_view(&b));
        groups[2 - seen].push((a, b));
    }
    let eligible: usize = groups.iter().map(Vec::len).sum();
    if eligible == 0 {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        for g in &groups {
            let mut g = g.clone();
            g.shuffle(rng);
            let room = n - out.len();
            out.extend(g.into_iter().take(room));
        }
    }
    out.shuffle(rng);
    out
}
