//! The second look at a rejected pose (`LocalizerConfig::second_mode_retry`, semantic mode
//! by default, `localize --second-mode-retry semantic|true|false`), on a generated world of
//! the tuning seeds (small, seed 3), where the final RANSAC picks an aliased copy for
//! several day queries and the confidence rejects it. With the retry: every query reported
//! without it is reported with the same pose; a query reported only with it had its first
//! pose rejected at a confidence below `SECOND_MODE_MAX_FIRST_CONFIDENCE`, now reports its
//! second mode (`from_second_mode`) on at least `min_inliers` distinct inliers, and that
//! pose is right (within 5 m and 10 deg); a rejected pose at a higher confidence stays
//! rejected. The default is the retry in semantic mode and none in plain mode. Read from
//! `localize --stats`.

mod common;

use std::collections::HashMap;
use std::path::Path;

use common::{map_tools_ok, path};
use map_tools::import::text::read_poses;
use semloc::geometry::Pose;
use semloc::pipeline::config::SECOND_MODE_MAX_FIRST_CONFIDENCE;
use semloc::pipeline::integrity::{DISTINCT_DEG, DISTINCT_M};
use serde_json::Value;

/// Each query's statistics line, by name.
fn stats(file: &Path) -> HashMap<String, Value> {
    std::fs::read_to_string(file)
        .unwrap()
        .lines()
        .map(|line| serde_json::from_str::<Value>(line).unwrap())
        .map(|v| (v["name"].as_str().unwrap().to_string(), v))
        .collect()
}

fn pose(v: &Value) -> Option<Pose> {
    let p: Vec<f64> = v.as_array()?.iter().map(|x| x.as_f64().unwrap()).collect();
    Pose::from_wxyz_t([p[0], p[1], p[2], p[3]], [p[4], p[5], p[6]])
}

#[test]
fn a_rejected_pose_gives_way_to_its_second_mode_only_when_that_is_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("small3");
    let map = dir.path().join("small3.semloc");
    map_tools_ok(&["synth", "--size", "small", "--seed", "3", "-o", path(&data)]);
    map_tools_ok(&["pack", "--dataset", path(&data), "-o", path(&map), "--quiet"]);
    let truth: HashMap<String, Pose> = read_poses(data.join("gt_poses.txt")).unwrap().into_iter().collect();
    let run = |name: &str, extra: &[&str]| {
        let file = dir.path().join(format!("{name}.jsonl"));
        let mut args = vec!["localize", "--map", path(&map), "--dataset", path(&data), "--night-k", "50"];
        args.extend_from_slice(&["-o", "/dev/null", "--stats", path(&file)]);
        args.extend_from_slice(extra);
        map_tools_ok(&args);
        stats(&file)
    };
    let min_inliers = semloc::LocalizerConfig::default().min_inliers;

    let without = run("without", &["--second-mode-retry", "false"]);
    let with = run("with", &["--second-mode-retry", "true"]);
    assert_eq!(without.len(), with.len());
    let mut retried = 0;
    let mut kept_rejected = 0;
    for (name, before) in &without {
        let after = &with[name];
        if before["status"] == "localized" {
            assert_eq!(after["pose"], before["pose"], "{name}: a reported pose changed");
            assert_eq!(after["from_second_mode"], false, "{name}");
            continue;
        }
        let first_confidence = before["confidence"].as_f64().unwrap();
        if before["status"] == "rejected" && first_confidence >= SECOND_MODE_MAX_FIRST_CONFIDENCE {
            assert_eq!(after["status"], "rejected", "{name}: a pose more likely right than wrong keeps the query");
            assert_eq!(after["estimate"], before["estimate"], "{name}");
            kept_rejected += 1;
        }
        if after["status"] != "localized" {
            assert_eq!(after["from_second_mode"], false, "{name}");
            continue;
        }
        retried += 1;
        assert_eq!(before["status"], "rejected", "{name}: only a rejected pose is looked at again");
        assert!(first_confidence < SECOND_MODE_MAX_FIRST_CONFIDENCE, "{name}: its first pose at {first_confidence}");
        assert_eq!(after["from_second_mode"], true, "{name}");
        assert!(after["evidence"]["inliers"].as_u64().unwrap() >= u64::from(min_inliers), "{name}");
        let reported = pose(&after["pose"]).unwrap();
        let first = pose(&before["estimate"]).unwrap();
        let distinct =
            reported.position_error(&first) > DISTINCT_M || reported.rotation_error_deg(&first) > DISTINCT_DEG;
        assert!(distinct, "{name}: the second mode is another hypothesis");
        let truth = &truth[name];
        assert!(
            reported.position_error(truth) <= 5.0 && reported.rotation_error_deg(truth) <= 10.0,
            "{name}: the second mode reported is {:.1} m off",
            reported.position_error(truth)
        );
    }
    assert!(retried >= 3, "only {retried} rejected poses gave way to their second mode");
    assert!(kept_rejected >= 1, "no rejected pose above the guard's confidence on this world");

    // By default semantic mode takes the second look (the same poses as with it) and plain
    // mode does not (the same as without it).
    let same = |a: &HashMap<String, Value>, b: &HashMap<String, Value>, what: &str| {
        for (name, x) in a {
            for key in ["status", "pose", "from_second_mode"] {
                assert_eq!(x[key], b[name][key], "{what}: {name}: {key}");
            }
        }
    };
    same(&run("default", &[]), &with, "semantic mode by default");
    let plain_default = run("plain-default", &["--mode", "plain"]);
    same(
        &plain_default,
        &run("plain-without", &["--mode", "plain", "--second-mode-retry", "false"]),
        "plain mode by default",
    );
    assert!(plain_default.values().all(|v| v["from_second_mode"] == false));
}
