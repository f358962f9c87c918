//! The docs' generated tables: every figure of a result or performance table in the README
//! and `docs/` comes from a committed JSON file, through this module (`pacer report`).
//!
//! A generated block in a Markdown file is
//!
//! ```text
//! <!-- pacer report: KIND FILE... -->
//! ...generated text...
//! <!-- end of pacer report -->
//! ```
//!
//! where `FILE`s are paths from the repository root. [`refresh`] rewrites each block from its
//! files; [`stale_blocks`] says which committed blocks differ from what their files give
//! (the test that fails on a stale number). Kinds:
//!
//! - `results-headline EVAL_JSON`: the shipped default beside the baselines, the context
//!   oracle and Ground Truth, every scenario (`pacer eval --json`);
//! - `results-tables EVAL_JSON`: every row of every scenario, and the ranking errors;
//! - `bench-headline BENCH_JSON MEASURED_JSON`: how fast, one line per item with its command
//!   (`pacer bench --json` and the figures of other commands, [`MeasuredFile`]);
//! - `glance EVAL_JSON BENCH_JSON MEASURED_JSON`: the README's few figures;
//! - `models EVAL_JSON BENCH_JSON...`: every folder of `models/`, its purpose, speed and
//!   quality;
//! - `measured MEASURED_JSON NAME...`: the named items of a [`MeasuredFile`], one line each.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use pacer_eval::scenario::{ContextKind, Env, PreferenceKind};
use pacer_eval::suite::{ScenarioRow, CONTEXT_ORACLE, GROUND_TRUTH, ORACLE, ORACLE_IN_VIEW};
use pacer_eval::BenchmarkJson;

use crate::report::{BenchReport, MeasuredFile};
use crate::{BenchError, Figure, Result};

const BEGIN: &str = "<!-- pacer report:";
const END: &str = "<!-- end of pacer report -->";

/// The shipped default's row name in the eval JSON.
const SHIPPED: &str = "pacer:default";

/// The Markdown files that may hold generated blocks, from the repository root: the README
/// and every `.md` directly under `docs/`.
pub fn doc_files(root: &Path) -> Result<Vec<PathBuf>> {
    let mut out = vec![root.join("README.md")];
    let dir = root.join("docs");
    let entries = std::fs::read_dir(&dir)
        .map_err(|e| BenchError::Other(format!("{}: {e}", dir.display())))?;
    let mut md: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .collect();
    md.sort();
    out.extend(md);
    Ok(out)
}

/// `text` with every generated block rewritten from its files (paths from `root`).
pub fn refresh(text: &str, root: &Path) -> Result<String> {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(start) = rest.find(BEGIN) {
        let header_end = rest[start..]
            .find("-->")
            .map(|i| start + i + 3)
            .ok_or_else(|| BenchError::Other("a `pacer report` marker is not closed".into()))?;
        let header = &rest[start + BEGIN.len()..header_end - 3];
        let body_end = rest[header_end..]
            .find(END)
            .map(|i| header_end + i)
            .ok_or_else(|| {
                BenchError::Other(format!(
                    "generated block `{}` has no `{END}`",
                    header.trim()
                ))
            })?;
        out.push_str(&rest[..header_end]);
        out.push_str("\n\n");
        out.push_str(&generate(header.trim(), root)?);
        out.push('\n');
        out.push_str(END);
        rest = &rest[body_end + END.len()..];
    }
    out.push_str(rest);
    Ok(out)
}

/// The doc files (of [`doc_files`]) whose generated blocks differ from what their files give.
pub fn stale_blocks(root: &Path) -> Result<Vec<PathBuf>> {
    let mut stale = Vec::new();
    for path in doc_files(root)? {
        let text = std::fs::read_to_string(&path)
            .map_err(|e| BenchError::Other(format!("{}: {e}", path.display())))?;
        let fresh = refresh(&text, root)
            .map_err(|e| BenchError::Other(format!("{}: {e}", path.display())))?;
        if fresh != text {
            stale.push(path);
        }
    }
    Ok(stale)
}

/// The text of one block from its header (`KIND FILE...`).
pub fn generate(header: &str, root: &Path) -> Result<String> {
    let mut words = header.split_whitespace();
    let kind = words.next().unwrap_or_default();
    let files: Vec<&str> = words.collect();
    let need = |n: usize| -> Result<()> {
        if files.len() < n {
            return Err(BenchError::Other(format!(
                "generated block `{kind}` needs {n} file(s), got {}",
                files.len()
            )));
        }
        Ok(())
    };
    let eval = |i: usize| read_eval(&root.join(files[i]));
    let bench = |i: usize| BenchReport::read(&root.join(files[i]));
    let measured = |i: usize| MeasuredFile::read(&root.join(files[i]));
    match kind {
        "results-headline" => {
            need(1)?;
            Ok(results_headline(&eval(0)?, files[0]))
        }
        "results-tables" => {
            need(1)?;
            Ok(results_tables(&eval(0)?, files[0]))
        }
        "bench-headline" => {
            need(2)?;
            bench_headline(&bench(0)?, files[0], &measured(1)?, files[1])
        }
        "glance" => {
            need(3)?;
            glance(&eval(0)?, &bench(1)?, &measured(2)?, &files)
        }
        "models" => {
            need(2)?;
            let benches = files[1..]
                .iter()
                .map(|f| Ok((BenchReport::read(&root.join(f))?, *f)))
                .collect::<Result<Vec<_>>>()?;
            models_table(root, &eval(0)?, files[0], &benches)
        }
        "measured" => {
            need(2)?;
            measured_lines(&measured(0)?, files[0], &files[1..])
        }
        other => Err(BenchError::Other(format!(
            "unknown generated block kind `{other}`"
        ))),
    }
}

fn read_eval(path: &Path) -> Result<BenchmarkJson> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| BenchError::Other(format!("{}: {e}", path.display())))?;
    serde_json::from_str(&text).map_err(|e| BenchError::Other(format!("{}: {e}", path.display())))
}

fn row<'a>(
    j: &'a BenchmarkJson,
    env: Env,
    pref: PreferenceKind,
    ctx: ContextKind,
    method: &str,
) -> Option<&'a ScenarioRow> {
    j.scenarios
        .iter()
        .find(|r| r.env == env && r.preference == pref && r.context == ctx && r.method == method)
}

/// `66.4 / 2.4 %, 0.224`: low and high share, mean regret.
fn cell(r: Option<&ScenarioRow>) -> String {
    match r {
        Some(r) => format!(
            "{:.1} / {:.1} %, {:.3}",
            100.0 * r.low,
            100.0 * r.high,
            r.regret
        ),
        None => "n/a".into(),
    }
}

fn scenarios() -> impl Iterator<Item = (Env, PreferenceKind)> {
    Env::ALL
        .into_iter()
        .flat_map(|e| PreferenceKind::ALL.into_iter().map(move |p| (e, p)))
}

fn mre_line(j: &BenchmarkJson, model: &str) -> Option<String> {
    let rows: Vec<_> = j
        .margin_ranking_error
        .iter()
        .filter(|r| r.model == model)
        .collect();
    if rows.is_empty() {
        return None;
    }
    let mre: Vec<String> = rows
        .iter()
        .map(|r| format!("D_{} {:.4}", r.dataset, r.mre))
        .collect();
    let nc1: Vec<String> = rows.iter().map(|r| format!("{:.4}", r.nc1)).collect();
    Some(format!(
        "Margin ranking error of `{model}` on held-out examples (lower is better): {}; NC1 {}.",
        mre.join(", "),
        nc1.join(" / ")
    ))
}

/// The first screen of `docs/RESULTS.md`.
pub fn results_headline(j: &BenchmarkJson, source: &str) -> String {
    let inf = ContextKind::Informative;
    let mut s = format!(
        "From `{source}`. Each cell: share of the executed path on low / high-tier terrain, \
         mean regret (0 = Ground Truth's path; lower is better). Informative context unless \
         the row says otherwise.\n\n"
    );
    s += "| Scenario | PACER (`models/default`) | classifier | STERLING | context oracle | Ground Truth |\n";
    s += "|---|---|---|---|---|---|\n";
    for (env, pref) in scenarios() {
        let _ = writeln!(
            s,
            "| {} / {} | {} | {} | {} | {} | {} |",
            env.name(),
            pref.name(),
            cell(row(j, env, pref, inf, SHIPPED)),
            cell(row(j, env, pref, inf, "classifier")),
            cell(row(j, env, pref, inf, "sterling")),
            cell(row(j, env, pref, inf, CONTEXT_ORACLE)),
            cell(row(j, env, pref, inf, GROUND_TRUTH)),
        );
    }
    for (env, pref) in scenarios() {
        if let Some(r) = row(j, env, pref, ContextKind::Uninformative, SHIPPED) {
            let _ = writeln!(
                s,
                "| {} / {}, uninformative context | {} | | | | |",
                env.name(),
                pref.name(),
                cell(Some(r))
            );
        }
    }
    if let Some(l) = mre_line(j, SHIPPED) {
        s.push('\n');
        s += &l;
        s.push('\n');
    }
    s
}

fn method_label(m: &str) -> String {
    match m {
        GROUND_TRUTH => "Ground Truth".into(),
        ORACLE => "local oracle (true costs of what the robot sees)".into(),
        ORACLE_IN_VIEW => "local oracle, costs re-ranked per view".into(),
        CONTEXT_ORACLE => "context oracle (true terrains, costs the context implies)".into(),
        m => format!("`{m}`"),
    }
}

/// Every row of every scenario, and the ranking errors.
pub fn results_tables(j: &BenchmarkJson, source: &str) -> String {
    let mut s = format!("From `{source}`.\n");
    for (env, pref) in scenarios() {
        for ctx in [ContextKind::Informative, ContextKind::Uninformative] {
            let rows: Vec<&ScenarioRow> = j
                .scenarios
                .iter()
                .filter(|r| r.env == env && r.preference == pref && r.context == ctx)
                .collect();
            if rows.is_empty() {
                continue;
            }
            let _ = writeln!(
                s,
                "\n**{} environment, {} preference, {} context**\n",
                env.name(),
                pref.name(),
                ctx.name()
            );
            s += "| Method | Low (%) | Medium (%) | High (%) | Regret (mean) | Runs |\n";
            s += "|---|---|---|---|---|---|\n";
            for r in rows {
                let _ = writeln!(
                    s,
                    "| {} | {:.2} | {:.2} | {:.2} | {:.3} | {} |",
                    method_label(&r.method),
                    100.0 * r.low,
                    100.0 * r.medium,
                    100.0 * r.high,
                    r.regret,
                    r.runs
                );
            }
        }
    }
    if !j.margin_ranking_error.is_empty() {
        s += "\n**Margin ranking error and NC1 on held-out examples (lower is better)**\n\n";
        s += "| Model | Dataset | Margin ranking error | NC1 |\n|---|---|---|---|\n";
        for r in &j.margin_ranking_error {
            let _ = writeln!(
                s,
                "| `{}` | D_{} | {:.4} | {:.4} |",
                r.model, r.dataset, r.mre, r.nc1
            );
        }
    }
    s
}

/// Where a headline performance figure comes from.
enum Src {
    /// A `pacer bench` item: its median (and rate).
    Bench(&'static str),
    /// A `pacer bench` item whose note carries the figure (peak RSS).
    BenchNote(&'static str),
    /// An item of the measured file.
    Measured(&'static str),
}

/// The items of the performance headline, in order: (what, where from, command for a bench
/// item).
const BENCH_ITEMS: &[(&str, Src, &str)] = &[
    (
        "Costmap, 256 x 128 BEV, 3 pairs, fast path, 2 threads, context cached",
        Src::Bench("infer/fast/2t/cached"),
        "pacer bench --only infer",
    ),
    (
        "same, context encoded every call",
        Src::Bench("infer/fast/2t/uncached"),
        "pacer bench --only infer",
    ),
    (
        "same, 1 thread, context cached",
        Src::Bench("infer/fast/1t/cached"),
        "pacer bench --only infer",
    ),
    (
        "same through burn (`--inference burn`), 1 thread",
        Src::Bench("infer/burn/1t/uncached"),
        "pacer bench --only infer",
    ),
    (
        "Peak memory of inference (fast path, 2 threads)",
        Src::BenchNote("rss/fast/2t"),
        "pacer bench --only rss",
    ),
    (
        "Training step, batch 16, 2 threads (the match network's own gradients)",
        Src::Bench("train/match/b16/fast"),
        "pacer bench --only train",
    ),
    (
        "Training run, `pacer train --preset default` (2 400 steps)",
        Src::Measured("train/preset-default"),
        "",
    ),
    (
        "A* on a 1024 x 1024 costmap, corner to corner, from scratch",
        Src::Bench("astar/1024"),
        "pacer bench --only astar",
    ),
    (
        "A* on 4096 x 4096",
        Src::Bench("astar/4096"),
        "pacer bench --only astar",
    ),
    (
        "One receding-horizon step of the benchmark (render, costmap, map write, A*)",
        Src::Bench("eval/receding-step"),
        "pacer bench --only eval",
    ),
    (
        "Benchmark, `pacer eval --suite full` (both baselines)",
        Src::Measured("eval/full"),
        "",
    ),
    (
        "Camera frame to BEV: 1280 x 720 warped into 256 x 128, 1 thread, lookup table built once",
        Src::Bench("camera/warp-1280x720"),
        "pacer bench --only warp",
    ),
    (
        "ROS 2 node, frame published to costmap received (30 Hz, 60 s)",
        Src::Measured("ros/latency"),
        "",
    ),
    (
        "ROS 2 node with the fused map (`--fuse`, odometry in): processing per frame, p99",
        Src::Measured("ros/fused-processing-p99"),
        "",
    ),
    (
        "ROS 2 node with camera frames in (`--camera`, 1280 x 720 at 30 Hz), frame to grid",
        Src::Measured("ros/camera-latency"),
        "",
    ),
    (
        "Python call over the Rust fast path (`pacer.Model.costmap`, 2 threads, context cached)",
        Src::Measured("python/overhead"),
        "",
    ),
    (
        "Studio, edit to costmap and path drawn (headless Chromium)",
        Src::Measured("studio/edit-to-screen"),
        "",
    ),
];

fn bench_value(f: &Figure) -> String {
    match (f.rate, &f.rate_unit) {
        (Some(r), Some(u)) if u == "costmaps/s" || u == "examples/s" => {
            format!("{:.2} ms ({r:.0} {u})", f.median_ms)
        }
        _ => format!("{:.2} ms", f.median_ms),
    }
}

fn measured_value(value: &str, unit: &str) -> String {
    format!("{value} {unit}")
}

fn missing(what: &str, file: &str) -> BenchError {
    BenchError::Other(format!("{file} has no item `{what}`"))
}

fn peak_rss_of(f: &Figure) -> Option<String> {
    let note = f.note.as_deref()?;
    let i = note.find("peak RSS ")?;
    Some(
        note[i + "peak RSS ".len()..]
            .split(';')
            .next()?
            .trim()
            .to_string(),
    )
}

/// The first screen of `docs/PERFORMANCE.md`.
pub fn bench_headline(
    b: &BenchReport,
    bench_file: &str,
    m: &MeasuredFile,
    measured_file: &str,
) -> Result<String> {
    let mut run = vec![b.date()];
    if b.cores > 0 {
        run.push(format!("{} cores", b.cores));
    }
    if !b.cpu.is_empty() {
        run.push(b.cpu.clone());
    }
    let mut s = format!(
        "Machine: {}. `pacer bench` figures from `{bench_file}` ({}, load average {:.1} before \
         and {:.1} after{}); the others from `{measured_file}`, each with its own date. \
         Medians; `pacer` is `target/release/pacer`.\n\n",
        m.machine,
        run.join(", "),
        b.load_before[0],
        b.load_after[0],
        if b.training_running {
            ", a training run sharing the cores: the figures are inflated"
        } else {
            ""
        },
    );
    s += "| Item | Figure | Command |\n|---|---|---|\n";
    for (what, src, cmd) in BENCH_ITEMS {
        let (value, command) = match src {
            Src::Bench(name) => {
                let f = b.figure(name).ok_or_else(|| missing(name, bench_file))?;
                (bench_value(f), format!("`{cmd}`"))
            }
            Src::BenchNote(name) => {
                let f = b.figure(name).ok_or_else(|| missing(name, bench_file))?;
                let rss = peak_rss_of(f).ok_or_else(|| {
                    BenchError::Other(format!("{bench_file}: `{name}` has no peak RSS"))
                })?;
                (rss, format!("`{cmd}`"))
            }
            Src::Measured(name) => {
                let x = m.item(name).ok_or_else(|| missing(name, measured_file))?;
                let mut v = measured_value(&x.value, &x.unit);
                if !x.note.is_empty() {
                    v = format!("{v} ({})", x.note);
                }
                (format!("{v}; {}", x.measured), format!("`{}`", x.command))
            }
        };
        let _ = writeln!(s, "| {what} | {value} | {command} |");
    }
    Ok(s)
}

/// One line per named item of `m`: the figure, what it is, when, and the command.
pub fn measured_lines(m: &MeasuredFile, file: &str, names: &[&str]) -> Result<String> {
    let mut s = String::new();
    for name in names {
        let x = m.item(name).ok_or_else(|| missing(name, file))?;
        let _ = writeln!(
            s,
            "- **{}** ({}; {}): `{}`",
            measured_value(&x.value, &x.unit),
            x.note,
            x.measured,
            x.command
        );
    }
    let _ = writeln!(
        s,
        "
(From `{file}`.)"
    );
    Ok(s)
}

/// The README's figures: a few lines, each naming its file.
pub fn glance(
    j: &BenchmarkJson,
    b: &BenchReport,
    m: &MeasuredFile,
    files: &[&str],
) -> Result<String> {
    let inf = ContextKind::Informative;
    let fig = |n: &str| b.figure(n).ok_or_else(|| missing(n, files[1]));
    let item = |n: &str| m.item(n).ok_or_else(|| missing(n, files[2]));
    let mut s = String::new();
    let (cached, one) = (fig("infer/fast/2t/cached")?, fig("infer/fast/1t/cached")?);
    let _ = writeln!(
        s,
        "- **Speed** (`{}`, {}, load average {:.1}): a 256 x 128 costmap in {:.1} ms on 2 \
         threads ({:.1} ms on 1), A* corner to corner on 1024 x 1024 in {:.0} ms.",
        files[1],
        m.machine,
        b.load_before[0],
        cached.median_ms,
        one.median_ms,
        fig("astar/1024")?.median_ms
    );
    let full = item("eval/full")?;
    let _ = writeln!(
        s,
        "- **Benchmark** (`{}`): `pacer eval --suite full` takes {} ({}).",
        files[2],
        measured_value(&full.value, &full.unit),
        full.note
    );
    let lines: Vec<String> = scenarios()
        .filter_map(|(env, pref)| {
            let p = row(j, env, pref, inf, SHIPPED)?;
            let g = row(j, env, pref, inf, GROUND_TRUTH)?;
            Some(format!(
                "{} / {} {:.1} % (Ground Truth {:.1} %)",
                env.name(),
                pref.name(),
                100.0 * p.low,
                100.0 * g.low
            ))
        })
        .collect();
    let _ = writeln!(
        s,
        "- **Quality** (`{}`): share of the executed path on the preferred (low) tier, \
         `models/default`: {}.",
        files[0],
        lines.join("; ")
    );
    Ok(s)
}

/// What each folder of `models/` is for. A folder missing here fails the `models` block, so a
/// new model cannot ship without its line.
const PURPOSES: &[(&str, &str)] = &[
    (
        "default",
        "the shipped model, used unless `--model` says otherwise (consistent target: a terrain \
         costs the same in every view)",
    ),
    (
        "default-v1",
        "the previous default (per-view target), for comparison",
    ),
    (
        "match-phase1",
        "training checkpoint after phase 1 (D_real only): ignores the context",
    ),
    ("match-phase2", "checkpoint after phase 2 (+ D_shuffled)"),
    (
        "match-phase3",
        "checkpoint after phase 3 (+ D_synthetic), which `default-v1` continues",
    ),
    (
        "unet",
        "the paper's U-Net topology, reading the context (patches pooled apart, FiLM)",
    ),
    (
        "unet-v1",
        "the plain paper topology; it ignores the context (a negative example)",
    ),
    (
        "baselines/classifier",
        "semantic-classifier baseline: needs the ordering over its 9 classes, seen worlds only",
    ),
    (
        "baselines/sterling",
        "STERLING-style baseline: refitted per preference on labelled patches of the world",
    ),
];

/// Folders under `models/` with a `config.json` (one level of nesting: `baselines/*`).
fn model_folders(root: &Path) -> Result<Vec<String>> {
    let dir = root.join("models");
    let io = |e: std::io::Error| BenchError::Other(format!("{}: {e}", dir.display()));
    let mut out = Vec::new();
    for e in std::fs::read_dir(&dir).map_err(io)?.flatten() {
        let p = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        if p.join("config.json").is_file() {
            out.push(name);
        } else if p.is_dir() {
            for e2 in std::fs::read_dir(&p).map_err(io)?.flatten() {
                if e2.path().join("config.json").is_file() {
                    out.push(format!("{name}/{}", e2.file_name().to_string_lossy()));
                }
            }
        }
    }
    out.sort();
    Ok(out)
}

fn config_text(path: &Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(path.join("config.json")).ok()?).ok()
}

/// Every folder of `models/`: purpose, network, speed (the bench file that timed it, or one
/// that timed the same config) and quality (its rows of the eval file).
pub fn models_table(
    root: &Path,
    j: &BenchmarkJson,
    eval_file: &str,
    benches: &[(BenchReport, &str)],
) -> Result<String> {
    let inf = ContextKind::Informative;
    let bench_names: Vec<String> = benches.iter().map(|(_, f)| format!("`{f}`")).collect();
    let mut s = format!(
        "Speed: `pacer bench --only infer --model models/NAME` (from {}), the fast path on a \
         256 x 128 BEV with 3 pairs, context cached, 1 / 2 threads. Quality: `{eval_file}`, \
         each cell low / high-tier share of the executed path and mean regret, informative \
         context.\n\n",
        bench_names.join(", ")
    );
    s += "| Folder | For | Network | ms, 1 / 2 threads | seen / realistic | seen / inverted | unseen / realistic | unseen / inverted |\n";
    s += "|---|---|---|---|---|---|---|---|\n";
    for folder in model_folders(root)? {
        let purpose = PURPOSES
            .iter()
            .find(|(f, _)| *f == folder)
            .map(|(_, p)| *p)
            .ok_or_else(|| {
                BenchError::Other(format!(
                    "models/{folder} has no purpose in pacer_bench::docs::PURPOSES"
                ))
            })?;
        let dir = root.join("models").join(&folder);
        let (network, method) = match folder.strip_prefix("baselines/") {
            Some(b) => (format!("{b} baseline"), b.to_string()),
            None => {
                let cfg = pacer_model::load_config(&dir)?;
                (
                    format!(
                        "`{}`, {:.0} k parameters",
                        cfg.kind(),
                        cfg.param_count() as f64 / 1e3
                    ),
                    format!("pacer:{folder}"),
                )
            }
        };
        let own = config_text(&dir);
        let timed = benches.iter().find(|(b, _)| {
            let m = Path::new(&b.model);
            let m = m.strip_prefix(root).unwrap_or(m);
            m == Path::new("models").join(&folder)
        });
        let same = || {
            benches
                .iter()
                .find(|(b, _)| own.is_some() && config_text(&root.join(&b.model)) == own)
        };
        let speed = match timed.or_else(same) {
            _ if folder.starts_with("baselines/") => "[BASELINES.md](BASELINES.md)".into(),
            Some((b, _)) => match (
                b.figure("infer/fast/1t/cached"),
                b.figure("infer/fast/2t/cached"),
            ) {
                (Some(a), Some(c)) => format!("{:.1} / {:.1}", a.median_ms, c.median_ms),
                _ => "not timed".into(),
            },
            None => "not timed".into(),
        };
        let cells: Vec<String> = scenarios()
            .map(|(e, p)| cell(row(j, e, p, inf, &method)))
            .collect();
        let _ = writeln!(
            s,
            "| `models/{folder}` | {purpose} | {network} | {speed} | {} |",
            cells.join(" | ")
        );
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval_json() -> BenchmarkJson {
        serde_json::from_str(
            r#"{"scenarios":[
              {"env":"seen","preference":"realistic","context":"informative","method":"pacer:default","low":0.5,"medium":0.25,"high":0.25,"regret":0.2,"runs":3},
              {"env":"seen","preference":"realistic","context":"informative","method":"ground_truth","low":0.75,"medium":0.25,"high":0.0,"regret":0.0,"runs":3}
            ],"margin_ranking_error":[{"model":"pacer:default","dataset":"real","mre":0.01,"nc1":0.02}]}"#,
        )
        .unwrap()
    }

    #[test]
    fn headline_cells_are_the_json_rows() {
        let s = results_headline(&eval_json(), "x.json");
        assert!(s.contains("From `x.json`"));
        assert!(s.contains(
            "| seen / realistic | 50.0 / 25.0 %, 0.200 | n/a | n/a | n/a | 75.0 / 0.0 %, 0.000 |"
        ));
        assert!(s.contains("| unseen / inverted | n/a |"));
        assert!(s.contains("D_real 0.0100"));
    }

    #[test]
    fn refresh_rewrites_a_stale_block_and_keeps_the_rest() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join("e.json"),
            serde_json::to_string(&eval_json()).unwrap(),
        )
        .unwrap();
        let doc = "# T\n\nbefore\n\n<!-- pacer report: results-headline e.json -->\n\nold 99.9\n\n<!-- end of pacer report -->\n\nafter\n";
        let fresh = refresh(doc, dir.path()).unwrap();
        assert!(fresh.starts_with(
            "# T\n\nbefore\n\n<!-- pacer report: results-headline e.json -->\n\nFrom `e.json`"
        ));
        assert!(fresh.ends_with("<!-- end of pacer report -->\n\nafter\n"));
        assert!(!fresh.contains("99.9"));
        // Refreshing twice changes nothing: a fresh doc is not stale.
        assert_eq!(refresh(&fresh, dir.path()).unwrap(), fresh);
        assert!(refresh(
            "<!-- pacer report: results-headline e.json -->\nx",
            dir.path()
        )
        .is_err());
        assert!(refresh(
            "<!-- pacer report: nosuch e.json -->\n<!-- end of pacer report -->",
            dir.path()
        )
        .is_err());
        assert!(refresh(
            "<!-- pacer report: results-headline gone.json -->\n<!-- end of pacer report -->",
            dir.path()
        )
        .is_err());
    }

    #[test]
    fn peak_rss_is_read_from_the_note() {
        let f = Figure::new("rss/fast/2t", &[1.0]).with_note("12.0 GFLOP/s; peak RSS 14 MiB");
        assert_eq!(peak_rss_of(&f).as_deref(), Some("14 MiB"));
    }
}
