//! Output sets survive a kill as sets: `pacer data world` (world.png, labels.png, legend.json)
//! and `pacer costmap` (its four files) are killed (SIGKILL) at each point of their swap (a
//! pause injected with `PACER_TEST_PAUSE_AT`), and at the first change of any of their files
//! seen from outside; afterwards the folder holds the old set or the new set, never a mix, and
//! the next run removes what the killed one left. A failed run leaves nothing.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const WORLD: [&str; 3] = ["world.png", "labels.png", "legend.json"];
const COSTMAP: [&str; 4] = ["costmap.png", "costmap.npy", "costmap.pgm", "costmap.yaml"];

fn pacer(args: &[String]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_pacer"));
    c.args(args).env_remove("PACER_LOG");
    c
}

fn terrain() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data/terrain")
        .display()
        .to_string()
}

fn world_args(out: &Path, seed: u32) -> Vec<String> {
    [
        "data",
        "world",
        "--size",
        "64x64",
        "--terrain",
        &terrain(),
        "--seed",
        &seed.to_string(),
        "--out",
        &out.display().to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn run_ok(args: &[String]) {
    let out = pacer(args).output().unwrap();
    assert!(
        out.status.success(),
        "pacer {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The bytes of each member (None: missing).
fn read_set(dir: &Path, members: &[&str]) -> Vec<Option<Vec<u8>>> {
    members
        .iter()
        .map(|m| std::fs::read(dir.join(m)).ok())
        .collect()
}

/// Runs `args` paused at `point` and kills it there.
fn kill_at(args: &[String], point: &str) {
    let mut child = pacer(args)
        .env("PACER_TEST_PAUSE_AT", point)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    let want = format!("paused at {point}");
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if line.contains(&want) {
                let _ = tx.send(Ok(()));
                return;
            }
            let _ = tx.send(Err(line));
        }
    });
    let t0 = Instant::now();
    let mut log = Vec::new();
    loop {
        match rx.recv_timeout(Duration::from_secs(300).saturating_sub(t0.elapsed())) {
            Ok(Ok(())) => break,
            Ok(Err(line)) => log.push(line),
            Err(_) => {
                let _ = child.kill();
                panic!("pacer {} never paused at {point}: {log:?}", args.join(" "));
            }
        }
    }
    child.kill().unwrap();
    child.wait().unwrap();
}

/// Runs `args` and kills it the moment any member's file changes (its inode, size or mtime),
/// as a reader looking at the folder would first see the new output.
fn kill_at_first_change(args: &[String], dir: &Path, members: &[&str]) {
    let stamp = |m: &str| {
        std::fs::metadata(dir.join(m)).ok().map(|md| {
            use std::os::unix::fs::MetadataExt;
            (md.ino(), md.len(), md.mtime_nsec(), md.mtime())
        })
    };
    let before: Vec<_> = members.iter().map(|m| stamp(m)).collect();
    let mut child = pacer(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    loop {
        let now: Vec<_> = members.iter().map(|m| stamp(m)).collect();
        if now != before {
            child.kill().unwrap();
            break;
        }
        if child.try_wait().unwrap().is_some() {
            // It finished between two looks (a small world is written in milliseconds): the
            // folder then holds the new set, which the caller's check accepts.
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(300), "no change seen");
    }
    child.wait().unwrap();
}

fn leftovers(parent: &Path, name: &str) -> Vec<String> {
    std::fs::read_dir(parent)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&format!(".{name}.")))
        .collect()
}

fn assert_old_or_new(
    got: &[Option<Vec<u8>>],
    old: &[Option<Vec<u8>>],
    new: &[Option<Vec<u8>>],
    when: &str,
) {
    let whose: Vec<&str> = got
        .iter()
        .zip(old.iter().zip(new))
        .map(|(g, (o, n))| match (g == o, g == n) {
            (true, true) => "both",
            (true, false) => "old",
            (false, true) => "new",
            (false, false) => "neither",
        })
        .collect();
    assert!(
        got == old || got == new,
        "{when}: the folder holds a mix (per file: {whose:?})"
    );
}

#[test]
fn a_world_survives_a_kill_at_every_swap_point_as_a_set() {
    let top = tempfile::tempdir().unwrap();
    let (out, reference) = (top.path().join("w"), top.path().join("ref"));
    run_ok(&world_args(&out, 1));
    run_ok(&world_args(&reference, 2));
    let old = read_set(&out, &WORLD);
    let new = read_set(&reference, &WORLD);
    assert_ne!(old[0], new[0], "two seeds, two worlds");

    kill_at(&world_args(&out, 2), "staged");
    assert_eq!(
        read_set(&out, &WORLD),
        old,
        "killed before the swap: the old set"
    );
    assert!(
        !leftovers(top.path(), "w").is_empty(),
        "the staging folder stays"
    );
    kill_at(&world_args(&out, 2), "swapped");
    assert_eq!(
        read_set(&out, &WORLD),
        new,
        "killed after the swap: the new set"
    );
    run_ok(&world_args(&out, 1));
    assert_eq!(read_set(&out, &WORLD), old);
    assert_eq!(
        leftovers(top.path(), "w"),
        Vec::<String>::new(),
        "the next run removes what killed runs left"
    );
    for _ in 0..3 {
        kill_at_first_change(&world_args(&out, 2), &out, &WORLD);
        assert_old_or_new(
            &read_set(&out, &WORLD),
            &old,
            &new,
            "killed at the first change",
        );
        run_ok(&world_args(&out, 1));
    }
}

#[test]
fn a_failed_world_leaves_nothing_and_keeps_the_old_one() {
    let top = tempfile::tempdir().unwrap();
    let out = top.path().join("w");
    let mut args = world_args(&out, 1);
    args.extend(["--bev-samples".into(), "100000".into()]);
    let o = pacer(&args).output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("too small"));
    assert!(!out.exists(), "a failed run wrote {}", out.display());
    assert_eq!(leftovers(top.path(), "w"), Vec::<String>::new());
    run_ok(&world_args(&out, 1));
    let old = read_set(&out, &WORLD);
    let o = pacer(&args).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert_eq!(read_set(&out, &WORLD), old, "the old world stays whole");
}

fn costmap_args(out: &Path, context: &Path) -> Vec<String> {
    let bev = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/bev/campus_a.png");
    [
        "costmap".to_string(),
        "--bev".into(),
        bev.display().to_string(),
        "--context".into(),
        context.display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ]
    .to_vec()
}

#[test]
fn a_costmap_survives_a_kill_at_every_swap_point_as_a_set() {
    let top = tempfile::tempdir().unwrap();
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/bev");
    let ctx = |name: &str, a: [u32; 2], b: [u32; 2]| -> PathBuf {
        let p = top.path().join(name);
        std::fs::write(
            &p,
            format!(
                "pairs:\n  - preferred: {{ image: '{0}/campus_a.png', crop: [{1}, {2}, 32, 32] }}\n    other: {{ image: '{0}/campus_a.png', crop: [{3}, {4}, 32, 32] }}\n",
                examples.display(), a[0], a[1], b[0], b[1]
            ),
        )
        .unwrap();
        p
    };
    let (ca, cb) = (
        ctx("a.yaml", [112, 96], [40, 80]),
        ctx("b.yaml", [40, 80], [112, 96]),
    );
    let (out, reference) = (top.path().join("c"), top.path().join("ref"));
    run_ok(&costmap_args(&out, &ca));
    run_ok(&costmap_args(&reference, &cb));
    // A file of the user's beside the set, and a temp file an older version left when killed.
    std::fs::write(out.join("notes.txt"), b"mine").unwrap();
    std::fs::write(out.join(".costmap.npy.4242.tmp"), b"torn").unwrap();
    let old = read_set(&out, &COSTMAP);
    let new = read_set(&reference, &COSTMAP);
    assert_ne!(old[1], new[1], "two contexts, two costmaps");

    kill_at(&costmap_args(&out, &cb), "staged");
    assert_eq!(
        read_set(&out, &COSTMAP),
        old,
        "killed before the swap: the old set"
    );
    kill_at(&costmap_args(&out, &cb), "swapped");
    assert_eq!(
        read_set(&out, &COSTMAP),
        new,
        "killed after the swap: the new set"
    );
    kill_at_first_change(&costmap_args(&out, &ca), &out, &COSTMAP);
    assert_old_or_new(
        &read_set(&out, &COSTMAP),
        &old,
        &new,
        "killed at the first change",
    );
    run_ok(&costmap_args(&out, &ca));
    assert_eq!(read_set(&out, &COSTMAP), old);
    assert_eq!(std::fs::read(out.join("notes.txt")).unwrap(), b"mine");
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "costmap.npy",
            "costmap.pgm",
            "costmap.png",
            "costmap.yaml",
            "notes.txt"
        ],
        "stale temp files are removed"
    );
    assert_eq!(leftovers(top.path(), "c"), Vec::<String>::new());
}
