//! End-to-end test of `pacer eval` on the hidden tiny suite with a random-weight model saved
//! through pacer-model's store: outputs, their shape, determinism, and the missing-model error.

use std::path::Path;

use assert_cmd::Command;

fn save_random_model(dir: &Path) {
    let device = burn::prelude::Device::flex();
    let cfg = pacer_model::ModelConfig::from_json(
        r#"{"kind": "match", "enc_width": 4, "embed_dim": 8, "heads": 2, "dec_width": 4}"#,
    )
    .unwrap();
    let model = cfg.init(&device).unwrap();
    pacer_model::save_model(dir, &model, &cfg).unwrap();
}

fn eval(model: &Path, out: &Path) -> std::process::Output {
    Command::cargo_bin("pacer")
        .unwrap()
        .args([
            "eval",
            "--suite",
            "tiny",
            "--seed",
            "1",
            "--no-baselines",
            "--model",
        ])
        .arg(model)
        .arg("--json")
        .arg(out.join("eval.json"))
        .arg("--report")
        .arg(out.join("eval.md"))
        .arg("--figures")
        .arg(out.join("figs"))
        .output()
        .unwrap()
}

#[test]
fn eval_tiny_suite_writes_json_report_and_figures_deterministically() {
    let tmp = tempfile::tempdir().unwrap();
    let model = tmp.path().join("match-random");
    save_random_model(&model);
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    for out in [&a, &b] {
        let o = eval(&model, out);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(stdout.contains("wall time"), "{stdout}");
    }
    let ja = std::fs::read_to_string(a.join("eval.json")).unwrap();
    assert_eq!(ja, std::fs::read_to_string(b.join("eval.json")).unwrap());
    let v: serde_json::Value = serde_json::from_str(&ja).unwrap();
    let rows = v["scenarios"].as_array().unwrap();
    assert!(!rows.is_empty());
    for r in rows {
        let s: f64 = ["low", "medium", "high"]
            .iter()
            .map(|k| r[k].as_f64().unwrap())
            .sum();
        assert!((s - 1.0).abs() < 1e-9, "{r}");
        assert!(["seen", "unseen"].contains(&r["env"].as_str().unwrap()));
        assert!(["realistic", "inverted"].contains(&r["preference"].as_str().unwrap()));
        assert!(["informative", "uninformative"].contains(&r["context"].as_str().unwrap()));
    }
    assert!(rows.iter().any(|r| r["method"] == "pacer:match-random"));
    assert!(rows.iter().any(|r| r["method"] == "ground_truth"));
    let mre = v["margin_ranking_error"].as_array().unwrap();
    let datasets: Vec<&str> = mre.iter().map(|r| r["dataset"].as_str().unwrap()).collect();
    assert_eq!(datasets, ["real", "shuffled", "synthetic"]);
    let md = std::fs::read_to_string(a.join("eval.md")).unwrap();
    for t in ["Table I:", "Table II:", "Table V"] {
        assert!(md.contains(t), "{t} missing");
    }
    // One model: the per-model tables would repeat Tables I and II.
    for t in ["Table III", "Table IV"] {
        assert!(!md.contains(t), "{t} present with one model");
    }
    for f in ["paths_seen.png", "paths_unseen.png"] {
        let img = image::open(a.join("figs").join(f)).unwrap();
        assert!(img.width() > 512);
    }
}

#[test]
fn eval_with_a_missing_model_fails_on_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let o = eval(&tmp.path().join("models/match-phase1"), tmp.path());
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("match-phase1") && err.contains("does not exist"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}
