//! The Markdown report of a suite run: the paper's Tables I-V (navigation in seen and unseen
//! environments, per-phase ablations, margin ranking error), with regret columns, the worlds
//! used, a short reading of the numbers and the targets checked against them. Every
//! number comes from the run's [`SuiteOutput`].

use std::fmt::Write as _;

use pacer_data::DatasetKind;

use crate::scenario::{ContextKind, Env, PreferenceKind};
use crate::sim::Fusion;
use crate::suite::{
    fusion_row_name, RowDetail, ScenarioRow, SuiteOutput, CONTEXT_ORACLE, EXTRA_FUSIONS,
    GROUND_TRUTH, ORACLE, ORACLE_IN_VIEW,
};

/// Looks a row up.
pub fn find<'a>(
    out: &'a SuiteOutput,
    env: Env,
    pref: PreferenceKind,
    ctx: ContextKind,
    method: &str,
) -> Option<(&'a ScenarioRow, &'a RowDetail)> {
    out.json.scenarios.iter().zip(&out.details).find(|(r, _)| {
        r.env == env && r.preference == pref && r.context == ctx && r.method == method
    })
}

/// `path` as a reader of the report can use it: relative to the working directory or to the
/// checkout (the bundled weights), so that reports carry no paths of the machine they ran on.
pub fn shown_path(path: &std::path::Path) -> String {
    let abs = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    let checkout = pacer_model::bundled_model_dir().join("../..");
    let bases = [std::env::current_dir().ok(), Some(checkout)];
    for base in bases.into_iter().flatten() {
        if let Ok(base) = base.canonicalize() {
            if let Ok(rel) = abs.strip_prefix(&base) {
                if !rel.as_os_str().is_empty() {
                    return rel.display().to_string();
                }
            }
        }
    }
    path.display().to_string()
}

fn pct(x: f64) -> String {
    format!("{:.2}%", 100.0 * x)
}

fn row_line(label: &str, r: Option<(&ScenarioRow, &RowDetail)>) -> String {
    match r {
        Some((r, d)) => format!(
            "| {label} | {} | {} | {} | {:.3} | {:.3} | {} | {}/{} |\n",
            pct(r.low),
            pct(r.medium),
            pct(r.high),
            r.regret,
            d.regret_p90,
            r.posterior_gap
                .map_or_else(|| "n/a".to_owned(), |g| format!("{g:.4}")),
            d.reached,
            r.runs
        ),
        None => format!("| {label} | n/a | n/a | n/a | n/a | n/a | n/a | 0 |\n"),
    }
}

const HEADER: &str = "| Method | Low (%) | Medium (%) | High (%) | Regret (mean) | Regret (p90) | Posterior gap | Reached/runs |\n|---|---|---|---|---|---|---|---|\n";

fn nav_table(out: &SuiteOutput, env: Env, pref: PreferenceKind) -> String {
    let mut s = String::from(HEADER);
    if let Some((primary, _)) = out.models.first() {
        s += &row_line(
            &format!("PACER (`{primary}`)"),
            find(out, env, pref, ContextKind::Informative, primary),
        );
        s += &row_line(
            &format!("PACER (`{primary}`, uninformative context)"),
            find(out, env, pref, ContextKind::Uninformative, primary),
        );
        for fusion in EXTRA_FUSIONS {
            let label = match fusion {
                Fusion::Mean => "views fused by their mean",
                Fusion::None => "no fusion: current view only",
                Fusion::Latest => "newest view wins",
            };
            let name = fusion_row_name(primary, fusion);
            if let Some(r) = find(out, env, pref, ContextKind::Informative, &name) {
                s += &row_line(&format!("PACER (`{primary}`, {label})"), Some(r));
            }
        }
    }
    for m in &out.other_methods {
        s += &row_line(m, find(out, env, pref, ContextKind::Informative, m));
    }
    if let Some(r) = find(out, env, pref, ContextKind::Informative, ORACLE) {
        s += &row_line("Local oracle (true local costs, same simulator)", Some(r));
    }
    if let Some(r) = find(out, env, pref, ContextKind::Informative, ORACLE_IN_VIEW) {
        s += &row_line(
            "Local oracle, costs re-ranked per view (perfect training targets)",
            Some(r),
        );
    }
    if let Some(r) = find(out, env, pref, ContextKind::Informative, CONTEXT_ORACLE) {
        s += &row_line(
            "Context oracle (true terrains, costs the context implies under the training prior)",
            Some(r),
        );
    }
    s += &row_line(
        "Ground Truth",
        find(out, env, pref, ContextKind::Informative, GROUND_TRUTH),
    );
    s
}

fn ablation_table(out: &SuiteOutput, env: Env) -> String {
    let mut s = String::from(HEADER);
    for pref in PreferenceKind::ALL {
        let _ = writeln!(s, "| **{} preference** | | | | | | | |", pref.name());
        for (m, _) in &out.models {
            s += &row_line(
                &format!("`{m}`"),
                find(out, env, pref, ContextKind::Informative, m),
            );
        }
    }
    s
}

fn mre_table(out: &SuiteOutput, nc1: bool) -> String {
    let mut s = String::from("| Model | D_real | D_shuffled | D_synthetic |\n|---|---|---|---|\n");
    for (m, _) in &out.models {
        let _ = write!(s, "| `{m}` |");
        for d in DatasetKind::ALL {
            match out
                .json
                .margin_ranking_error
                .iter()
                .find(|r| r.model == *m && r.dataset == d)
            {
                Some(r) => {
                    let _ = write!(s, " {:.4} |", if nc1 { r.nc1 } else { r.mre });
                }
                None => s += " n/a |",
            }
        }
        s.push('\n');
    }
    s
}

/// Sentences comparing the headline model with the ground truth and the baselines, and the
/// issue's targets checked one by one.
fn reading(out: &SuiteOutput) -> String {
    let mut s = String::new();
    let Some((p, _)) = out.models.first() else {
        return "No PACER model was evaluated.\n".into();
    };
    let inf = ContextKind::Informative;
    let mut checks: Vec<(String, bool)> = Vec::new();
    for env in Env::ALL {
        for pref in PreferenceKind::ALL {
            let (Some((m, _)), Some((g, _))) = (
                find(out, env, pref, inf, p),
                find(out, env, pref, inf, GROUND_TRUTH),
            ) else {
                continue;
            };
            let _ = writeln!(
                s,
                "- {} / {}: PACER keeps {} of its path on low-tier terrain against {} for Ground \
                 Truth ({:+.1} points), {} on high-tier terrain (GT {}); mean regret {:.3}.",
                env.name(),
                pref.name(),
                pct(m.low),
                pct(g.low),
                100.0 * (m.low - g.low),
                pct(m.high),
                pct(g.high),
                m.regret
            );
            let gap = 100.0 * (g.low - m.low);
            checks.push((
                format!(
                    "{} / {} / informative: low share >= GT - 3 points (gap {gap:.1} points) and \
                     high share <= 3 % ({}; GT itself: {})",
                    env.name(),
                    pref.name(),
                    pct(m.high),
                    pct(g.high)
                ),
                gap <= 3.0 && m.high <= 0.03,
            ));
        }
        let get = |pref, method: &str| find(out, env, pref, inf, method).map(|(r, _)| r);
        if let (Some(r), Some(i), Some(gr), Some(gi)) = (
            get(PreferenceKind::Realistic, p),
            get(PreferenceKind::Inverted, p),
            get(PreferenceKind::Realistic, GROUND_TRUTH),
            get(PreferenceKind::Inverted, GROUND_TRUTH),
        ) {
            let d = 100.0 * (i.low - r.low);
            checks.push((
                format!(
                    "{}: inverted low share within 3 points of realistic ({d:+.1} points; Ground \
                     Truth itself differs by {:+.1})",
                    env.name(),
                    100.0 * (gi.low - gr.low)
                ),
                d.abs() <= 3.0,
            ));
            // The worlds have much less low-tier ground under one preference than under the
            // other, so the same comparison relative to Ground Truth is the one a model can
            // meet: the shortfall from GT should not grow when the preference is inverted.
            let (sr, si) = (100.0 * (gr.low - r.low), 100.0 * (gi.low - i.low));
            checks.push((
                format!(
                    "{}: shortfall from GT's low share, inverted within 3 points of realistic \
                     ({si:.1} vs {sr:.1} points)",
                    env.name()
                ),
                si - sr <= 3.0,
            ));
        }
    }
    let uninf = find(
        out,
        Env::Seen,
        PreferenceKind::Realistic,
        ContextKind::Uninformative,
        p,
    );
    let classifier = out
        .other_methods
        .iter()
        .find(|m| m.contains("classifier"))
        .and_then(|m| find(out, Env::Seen, PreferenceKind::Realistic, inf, m));
    match (uninf, classifier) {
        (Some((u, _)), Some((c, _))) => checks.push((
            format!(
                "seen / uninformative: low share {} >= classifier's {}",
                pct(u.low),
                pct(c.low)
            ),
            u.low >= c.low,
        )),
        (Some((u, _)), None) => {
            let _ = writeln!(
                s,
                "- seen / realistic / uninformative context: low share {} (no classifier \
                 baseline in this run to compare with).",
                pct(u.low)
            );
        }
        _ => {}
    }
    for d in DatasetKind::ALL {
        if let Some(r) = out
            .json
            .margin_ranking_error
            .iter()
            .find(|r| r.model == *p && r.dataset == d)
        {
            checks.push((
                format!(
                    "margin ranking error on D_{} <= 0.010 ({:.4})",
                    d.name(),
                    r.mre
                ),
                r.mre <= 0.010,
            ));
        }
    }
    s += "\nTargets of issue #5 (headline model):\n\n";
    for (text, ok) in checks {
        let _ = writeln!(s, "- [{}] {text}", if ok { "x" } else { " " });
    }
    s
}

/// The whole report.
pub fn markdown(out: &SuiteOutput) -> String {
    let c = &out.config;
    let mut s = String::from("# pacer eval report\n\n");
    let _ = writeln!(
        s,
        "Suite `{:?}`, seed {}, mode `{:?}`, {} world(s) per environment of {} px ({:.1} m), \
         {} start/goal pair(s) per world ({:.0}-{:.0} m apart), {} context pairs, advance {:.1} \
         m per step, lambda {}, prior cost of unobserved cells {}. Wall time {:.1} s (set-up \
         {:.1} s, simulation {:.1} s, ranking errors {:.1} s).\n",
        c.kind,
        c.scenario.seed,
        c.mode,
        c.scenario.worlds,
        c.scenario.world_size,
        c.scenario.world_size as f64 * 0.05,
        c.scenario.runs_per_world,
        c.scenario.min_distance_m,
        c.scenario.max_distance_m,
        c.scenario.pairs,
        c.sim.advance_m,
        c.sim.lambda,
        c.sim.prior_cost,
        out.timings.total_s,
        out.timings.setup_s,
        out.timings.sim_s,
        out.timings.mre_s
    );
    s += "Models:\n\n";
    for (m, path) in &out.models {
        let _ = writeln!(s, "- `{m}`: `{}`", shown_path(path));
    }
    s += "\nWorlds (terrains per realistic tier: low / medium / high):\n\n| Env | Seed | Scene | Low | Medium | High |\n|---|---|---|---|---|---|\n";
    for w in &out.worlds {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} |",
            w.env.name(),
            w.seed,
            w.scene,
            w.tiers[0].join(", "),
            w.tiers[1].join(", "),
            w.tiers[2].join(", ")
        );
    }
    s += "\nShares are of executed path length by ground-truth label; regret is the executed \
          path's planning cost on the ground-truth costmap over the Ground Truth path's, minus \
          one. Runs that did not reach the goal are completed by the ground-truth path for the \
          regret. The local oracle drives the same simulator on the true costs of what it sees: \
          its gap to Ground Truth is what the receding horizon alone costs. The context oracle \
          recognises every terrain too, but costs each one by what the context's pairs imply \
          under the training data's prior over orderings (its posterior mean): its gap to the \
          local oracle is what the context leaves open, and a model's gap to it is the model's \
          own. The posterior gap measures that gap per pixel: the mean |cost - context-oracle \
          cost| over every cell of every view the row's drives costed (informative context; \
          0 for a perfect reader of the context).\n\n";
    for (n, env) in [("I", Env::Seen), ("II", Env::Unseen)] {
        for pref in PreferenceKind::ALL {
            let _ = writeln!(
                s,
                "## Table {n}{}: {} environment, {} preference\n",
                if pref == PreferenceKind::Inverted {
                    "-b"
                } else {
                    ""
                },
                env.name(),
                pref.name()
            );
            s += &nav_table(out, env, pref);
            s.push('\n');
        }
    }
    // With one model the ablation tables would only repeat Tables I and II.
    let ablations = if out.models.len() > 1 {
        &[("III", Env::Seen), ("IV", Env::Unseen)][..]
    } else {
        &[]
    };
    for &(n, env) in ablations {
        let _ = writeln!(
            s,
            "## Table {n}: {} environment, each model (training phase), informative context\n",
            env.name()
        );
        s += &ablation_table(out, env);
        s.push('\n');
    }
    s += "## Table V: margin ranking error on held-out examples (lower is better)\n\n";
    s += &mre_table(out, false);
    s += "\nNC1 equivalence error (mean |predicted difference| over equal-target pairs):\n\n";
    s += &mre_table(out, true);
    s += "\n## Contexts of the first world\n\n";
    for (env, pref, ctx, pairs) in &out.contexts {
        let p: Vec<String> = pairs.iter().map(|(a, b)| format!("{a} > {b}")).collect();
        let _ = writeln!(
            s,
            "- {} / {} / {}: {}",
            env.name(),
            pref.name(),
            ctx.name(),
            p.join(", ")
        );
    }
    s += "\n## Reading\n\n";
    s += &reading(out);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn report_paths_are_relative_to_the_checkout_or_the_working_directory() {
        let bundled = pacer_model::bundled_model_dir();
        assert_eq!(shown_path(&bundled), "models/default");
        let cwd = std::env::current_dir().unwrap();
        let here = cwd.join("Cargo.toml");
        assert_eq!(shown_path(&here), "Cargo.toml");
        // Outside both, and not there: as given.
        let elsewhere = std::path::Path::new("/nonexistent-pacer/model");
        assert_eq!(shown_path(elsewhere), "/nonexistent-pacer/model");
    }
}
