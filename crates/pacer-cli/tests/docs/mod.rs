//! The docs as a user meets them: the README's commands run as written, the generated tables
//! equal what their committed JSON gives, and no doc names a path of the machine it was
//! written on.

use std::path::{Path, PathBuf};

use super::{pacer, stderr_of};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .canonicalize()
        .unwrap()
}

/// `pacer report --check` passes on the committed docs: every generated table is what its
/// JSON gives (a number edited by hand, or a JSON regenerated without its doc, fails here).
#[test]
fn generated_tables_equal_their_committed_json() {
    let o = pacer()
        .args(["report", "--check", "--root"])
        .arg(repo())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr_of(&o));
    // And the check does fail on a stale doc: a copy of the README with one figure changed.
    let dir = tempfile::tempdir().unwrap();
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    let begin = readme
        .find("<!-- pacer report: glance")
        .expect("the README has its generated figures");
    let at = begin + readme[begin..].find("% (Ground Truth").unwrap() - 1;
    let mut stale = readme.clone();
    let digit = if &readme[at..=at] == "1" { "2" } else { "1" };
    stale.replace_range(at..=at, digit);
    std::fs::create_dir(dir.path().join("docs")).unwrap();
    std::fs::write(dir.path().join("README.md"), stale).unwrap();
    for f in ["docs", "bench/results"] {
        std::fs::create_dir_all(dir.path().join(f)).unwrap();
    }
    for f in [
        "docs/results_full_v6.json",
        "bench/results/bench.json",
        "bench/results/measured.json",
    ] {
        std::fs::copy(repo().join(f), dir.path().join(f)).unwrap();
    }
    let o = pacer()
        .args(["report", "--check", "--root"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(!o.status.success(), "a stale README passed the check");
    assert!(stderr_of(&o).contains("README.md"), "{}", stderr_of(&o));
    // Without --check the same command mends it.
    let o = pacer()
        .args(["report", "--root"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr_of(&o));
    assert_eq!(
        std::fs::read_to_string(dir.path().join("README.md")).unwrap(),
        readme
    );
}

/// Text files of the docs: the README and everything under `docs/` that is UTF-8.
fn doc_texts() -> Vec<(PathBuf, String)> {
    let mut out = vec![(
        PathBuf::from("README.md"),
        std::fs::read_to_string(repo().join("README.md")).unwrap(),
    )];
    let mut stack = vec![repo().join("docs")];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if let Ok(text) = std::fs::read_to_string(&p) {
                out.push((p.strip_prefix(repo()).unwrap().to_path_buf(), text));
            }
        }
    }
    out
}

/// No doc names an absolute path of a build machine (a home, a temp folder, a work tree).
#[test]
fn docs_name_no_machine_paths() {
    const ROOTS: [&str; 7] = [
        "/work/", "/tmp/", "/home/", "/root/", "/Users/", "/mnt/", "C:\\",
    ];
    let texts = doc_texts();
    assert!(texts.len() > 10, "the docs were not found");
    let mut found = Vec::new();
    for (path, text) in &texts {
        for (n, line) in text.lines().enumerate() {
            if let Some(r) = ROOTS.iter().find(|r| line.contains(*r)) {
                found.push(format!("{}:{}: {r}", path.display(), n + 1));
            }
        }
    }
    assert!(
        found.is_empty(),
        "machine paths in the docs:\n{}",
        found.join("\n")
    );
}

/// The README's "Try it" commands that run the `pacer` binary, joined across `\` line ends,
/// as argument lists.
fn readme_commands() -> Vec<Vec<String>> {
    let readme = std::fs::read_to_string(repo().join("README.md")).unwrap();
    let block = readme
        .split("## Try it")
        .nth(1)
        .and_then(|r| r.split("```sh\n").nth(1))
        .and_then(|r| r.split("\n```").next())
        .expect("the README has a Try it block");
    let joined = block.replace("\\\n", " ");
    joined
        .lines()
        .filter_map(|l| {
            l.trim()
                .strip_prefix("cargo run --release -p pacer-cli -- ")
        })
        .map(|l| l.split_whitespace().map(String::from).collect())
        .collect()
}

/// `(x, y)` crops of the example context's patches, from the comments its generator writes.
fn patch_crops(yaml: &str) -> Vec<(String, usize, usize)> {
    yaml.lines()
        .filter_map(|l| {
            let rest = l.strip_prefix("#   patches/")?;
            let (name, crop) = rest.split_once(".png: crop [")?;
            let v: Vec<usize> = crop
                .trim_end_matches(']')
                .split(',')
                .map(|x| x.trim().parse().unwrap())
                .collect();
            Some((name.to_string(), v[0], v[1]))
        })
        .collect()
}

/// Every README command runs as written (outputs in a scratch folder): the demo, the example
/// context's costmap and the plan on it; and that costmap orders the example's terrains as its
/// context says, each patch's own cells being cheaper than the next one's.
#[test]
fn readme_commands_run_and_the_example_context_orders_its_terrains() {
    let cmds = readme_commands();
    let subs: Vec<&str> = cmds.iter().map(|c| c[0].as_str()).collect();
    assert_eq!(subs, ["demo", "costmap", "plan"], "{cmds:?}");
    let scratch = tempfile::tempdir().unwrap();
    for cmd in &cmds {
        // Output folders the README names relative to the working directory go to scratch.
        let args: Vec<String> = cmd
            .iter()
            .map(|a| match a.split_once('/') {
                Some((head, rest)) if head.ends_with("_out") => {
                    scratch.path().join(head).join(rest).display().to_string()
                }
                None if a.ends_with("_out") => scratch.path().join(a).display().to_string(),
                _ => a.clone(),
            })
            .collect();
        let o = pacer().current_dir(repo()).args(&args).output().unwrap();
        assert!(o.status.success(), "{args:?}: {}", stderr_of(&o));
    }
    assert!(scratch.path().join("demo_out/demo.png").is_file());
    assert!(scratch.path().join("ctx_out/plan.png").is_file());
    let yaml = std::fs::read_to_string(repo().join("examples/context/context.yaml")).unwrap();
    let crops = patch_crops(&yaml);
    assert!(crops.len() >= 3, "{yaml}");
    let cm = pacer_core::Costmap::read_npy(&scratch.path().join("ctx_out/costmap.npy")).unwrap();
    let mean = |x: usize, y: usize| {
        let v: Vec<f32> = (y..y + 32)
            .flat_map(|r| (x..x + 32).map(move |c| (r, c)))
            .filter_map(|cell| cm.get(cell))
            .collect();
        v.iter().sum::<f32>() / v.len() as f32
    };
    // The file must load as a context, and each of its pairs must come out in its order.
    let ctx =
        pacer_core::PreferenceContext::load_yaml(&repo().join("examples/context/context.yaml"))
            .unwrap();
    let terrains: Vec<&str> = yaml
        .lines()
        .filter(|l| !l.trim_start().starts_with('#'))
        .filter_map(|l| l.split("terrain: ").nth(1))
        .map(|t| t.trim_end_matches(['}', ' ']))
        .collect();
    assert_eq!(terrains.len(), 2 * ctx.len(), "{yaml}");
    let cost = |t: &str| {
        let (_, x, y) = crops.iter().find(|(n, _, _)| n == t).unwrap();
        mean(*x, *y)
    };
    for pair in terrains.chunks(2) {
        let (a, b) = (cost(pair[0]), cost(pair[1]));
        assert!(
            a < b,
            "{} ({a:.3}) should cost less than {} ({b:.3})",
            pair[0],
            pair[1]
        );
    }
}
