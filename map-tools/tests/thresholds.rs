//! `localize`'s acceptance thresholds by lighting, on the tiny generated world: with the
//! conditions known (`--night-k`), each query is reported from its lighting's threshold
//! (day and night defaults, `--min-confidence`, `--night-min-confidence`); without them,
//! from the threshold for an unknown lighting; with GNSS priors, a pose that agrees with
//! its prior from `--prior-min-confidence`; a threshold outside [0, 1] or a night
//! threshold without conditions is refused with the flag named. Read from `--stats`.

mod common;

use std::collections::{HashMap, HashSet};
use std::path::Path;
use std::process::Output;

use common::{map_tools, path};
use semloc::pipeline::config::{DEFAULT_DAY_MIN_CONFIDENCE, DEFAULT_MIN_CONFIDENCE, DEFAULT_NIGHT_MIN_CONFIDENCE};
use serde_json::Value;

/// Each query with an estimate: (confidence, reported).
fn estimates(stats: &Path) -> HashMap<String, (f64, bool)> {
    std::fs::read_to_string(stats)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|v| !v["estimate"].is_null())
        .map(|v| {
            let name = v["name"].as_str().unwrap().to_string();
            (name, (v["confidence"].as_f64().unwrap(), v["status"] == "localized"))
        })
        .collect()
}

#[test]
fn each_query_is_reported_from_its_lightings_threshold() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("tiny");
    let map = dir.path().join("tiny.semloc");
    for args in [
        vec!["synth", "--size", "tiny", "--seed", "5", "-o", path(&data)],
        vec!["pack", "--dataset", path(&data), "-o", path(&map), "--quiet"],
    ] {
        let out = map_tools(&args);
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    }
    let conditions = std::fs::read_to_string(data.join("conditions.txt")).unwrap();
    let night: HashSet<String> = conditions
        .lines()
        .filter_map(|l| l.split_once(' '))
        .filter(|(_, c)| matches!(c.trim(), "night" | "night-rain"))
        .map(|(n, _)| n.to_string())
        .collect();
    assert!(!night.is_empty() && night.len() < conditions.lines().count(), "the tiny world has day and night");

    let localize = |name: &str, extra: &[&str]| -> (Output, std::path::PathBuf) {
        let stats = dir.path().join(format!("{name}.jsonl"));
        let poses = dir.path().join(format!("{name}.txt"));
        let mut args = vec![
            "localize",
            "--map",
            path(&map),
            "--dataset",
            path(&data),
            "-o",
            path(&poses),
            "--stats",
            path(&stats),
        ];
        args.extend_from_slice(extra);
        (map_tools(&args), stats)
    };
    let check = |name: &str, extra: &[&str], day: f64, night_threshold: f64| {
        let (out, stats) = localize(name, extra);
        assert!(out.status.success(), "{extra:?}: {}", String::from_utf8_lossy(&out.stderr));
        let estimates = estimates(&stats);
        assert!(estimates.len() > 10, "{name}: too few estimates to check");
        for (query, (confidence, reported)) in &estimates {
            let threshold = if night.contains(query) { night_threshold } else { day };
            assert_eq!(*reported, *confidence >= threshold, "{name}: {query} at {confidence} against {threshold}");
        }
    };
    // The conditions known: each lighting its default.
    check("by_lighting", &["--night-k", "50"], DEFAULT_DAY_MIN_CONFIDENCE, DEFAULT_NIGHT_MIN_CONFIDENCE);
    // Not known: the one threshold that meets both.
    check("unknown", &[], DEFAULT_MIN_CONFIDENCE, DEFAULT_MIN_CONFIDENCE);
    // --min-confidence sets both; --night-min-confidence the night's.
    check("both", &["--night-k", "50", "--min-confidence", "0.5"], 0.5, 0.5);
    check("apart", &["--night-min-confidence", "0", "--min-confidence", "1"], 1.0, 0.0);

    // With GNSS priors: a pose that agrees with its prior from --prior-min-confidence, one
    // that disagrees (a fallback's) from the general threshold.
    let gnss = data.join("priors").join("gnss.txt");
    let (out, stats) =
        localize("prior", &["--priors", path(&gnss), "--prior-min-confidence", "0", "--min-confidence", "1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut agreeing = 0;
    for line in std::fs::read_to_string(&stats).unwrap().lines() {
        let v: Value = serde_json::from_str(line).unwrap();
        if v["estimate"].is_null() {
            continue;
        }
        let agrees = v["prior"]["agrees"] == true;
        let threshold = if agrees { 0.0 } else { 1.0 };
        agreeing += agrees as usize;
        let reported = v["status"] == "localized";
        assert_eq!(reported, v["confidence"].as_f64().unwrap() >= threshold, "{}", v["name"]);
    }
    assert!(agreeing > 10, "only {agreeing} poses agreed with their prior");

    for (extra, expect) in [
        (vec!["--prior-min-confidence", "2"], "--prior-min-confidence 2"),
        (vec!["--min-confidence", "1.5"], "--min-confidence 1.5"),
        (vec!["--night-k", "50", "--night-min-confidence=-0.1"], "--night-min-confidence -0.1"),
        (vec!["--night-min-confidence", "0.5", "--conditions", "/nonexistent/conditions.txt"], "conditions.txt"),
    ] {
        let (out, _) = localize("bad", &extra);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(expect), "{extra:?}: {stderr}");
        assert!(!dir.path().join("bad.txt").exists(), "{extra:?}: no poses written");
    }
}
