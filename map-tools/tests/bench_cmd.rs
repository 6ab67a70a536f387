//! `map-tools bench` on the tiny generated world: the JSON report has every documented
//! key, and the p99 gate fails against a doctored baseline. No timing is asserted.

mod common;

use common::{map_tools, map_tools_ok, path};
use serde_json::Value;

const STAGES: [&str; 12] = [
    "retrieval",
    "projection",
    "matching",
    "temporary_pose",
    "semantic",
    "candidates_wall",
    "pooling",
    "final_ransac",
    "refinement",
    "integrity",
    "total",
    "end_to_end",
];

#[test]
fn bench_reports_every_key_and_gates_on_p99() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = dir.path().join("tiny");
    let map = dir.path().join("tiny.semloc");
    let report_path = dir.path().join("report.json");
    map_tools_ok(&["synth", "--size", "tiny", "--seed", "3", "-o", path(&dataset)]);
    map_tools_ok(&["pack", "--dataset", path(&dataset), "-o", path(&map)]);

    let out = map_tools(&[
        "bench",
        "--map",
        path(&map),
        "--dataset",
        path(&dataset),
        "--repeats",
        "1",
        "--warmup",
        "2",
        "--out",
        path(&report_path),
    ]);
    assert!(out.status.success(), "bench failed: {}", String::from_utf8_lossy(&out.stderr));
    let report: Value = serde_json::from_str(&std::fs::read_to_string(&report_path).unwrap()).unwrap();

    for t in ["1", "2"] {
        let run = &report["threads"][t];
        for stage in STAGES {
            for p in ["p50", "p90", "p99", "max"] {
                assert!(run["stages"][stage][p].is_u64(), "threads.{t}.stages.{stage}.{p} missing");
                assert!(
                    run["stages_per_query_median"][stage][p].is_u64(),
                    "threads.{t}.stages_per_query_median.{stage}.{p} missing"
                );
            }
            let s = &run["stages"][stage];
            assert!(
                s["p50"].as_u64() <= s["p90"].as_u64()
                    && s["p90"].as_u64() <= s["p99"].as_u64()
                    && s["p99"].as_u64() <= s["max"].as_u64()
            );
        }
        assert!(run["qps"].as_f64().is_some_and(|q| q > 0.0), "threads.{t}.qps");
        assert!(run["workspace_bytes"].as_u64().is_some_and(|b| b > 0), "threads.{t}.workspace_bytes");
        assert_eq!(run["refused"], 0, "no generated query is refused");
        assert!(run["localized"].as_u64().unwrap() > 0, "the tiny world localizes some queries");
        let cases = report["worst_case"][t].as_array().expect("worst_case per thread count");
        assert_eq!(cases.len(), 2, "worst case at the run's k and at the largest k");
        assert_eq!(cases[0]["features"], 2048);
        assert_eq!(cases[0]["k"], 30);
        assert_eq!(cases[1]["k"], 64);
        for c in cases {
            assert!(c["end_to_end_us"].is_u64());
            assert!(c["stages_us"]["total"].is_u64());
        }
    }
    // Two threads hold one more worker's scratch than one.
    assert!(report["threads"]["2"]["workspace_bytes"].as_u64() > report["threads"]["1"]["workspace_bytes"].as_u64());
    assert!(report["peak_rss_beyond_map_bytes"].is_u64());
    assert!(report["map_bytes"].as_u64().unwrap() > 0);
    for key in ["cpu_model", "cores", "kernel"] {
        assert!(!report["machine"][key].is_null(), "machine.{key}");
    }
    assert!(
        ["Amx", "Avx512Vnni", "Avx2", "Scalar"].contains(&report["kernel"].as_str().unwrap()),
        "kernel {}",
        report["kernel"]
    );
    let queries = std::fs::read_to_string(dataset.join("queries_with_intrinsics.txt"))
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .count();
    assert_eq!(report["queries"], queries as u64);
    assert_eq!(report["candidate_min_inliers"], 0, "the plain adaptive stop by default");

    // Without --night-k there is no night report; with it, the night queries (the tiny
    // world's second condition is `night`) are reported apart, at their k.
    assert!(report["threads"]["1"]["night"].is_null());
    let night_path = dir.path().join("night.json");
    let night_run = map_tools(&[
        "bench",
        "--map",
        path(&map),
        "--dataset",
        path(&dataset),
        "--threads",
        "1",
        "--repeats",
        "1",
        "--night-k",
        "40",
        "--candidate-min-inliers",
        "8",
        "--out",
        path(&night_path),
    ]);
    assert!(night_run.status.success(), "bench --night-k failed: {}", String::from_utf8_lossy(&night_run.stderr));
    let night: Value = serde_json::from_str(&std::fs::read_to_string(&night_path).unwrap()).unwrap();
    assert_eq!(night["candidate_min_inliers"], 8);
    let n = &night["threads"]["1"]["night"];
    assert_eq!(n["k"], 40);
    let conditions = std::fs::read_to_string(dataset.join("conditions.txt")).unwrap();
    let night_queries = conditions.lines().filter(|l| l.split_whitespace().nth(1) == Some("night")).count();
    assert!(night_queries > 0);
    assert_eq!(n["queries"], night_queries as u64);
    assert!(n["end_to_end"]["p99"].as_u64().unwrap() >= n["end_to_end"]["p50"].as_u64().unwrap());
    assert!(n["end_to_end_per_query_median"]["p99"].is_u64());

    // The same report as its own baseline passes (equal p99s), one thread only.
    let same = map_tools(&[
        "bench",
        "--map",
        path(&map),
        "--dataset",
        path(&dataset),
        "--threads",
        "1",
        "--repeats",
        "1",
        "--baseline",
        path(&report_path),
        "--tolerance",
        "1000",
    ]);
    assert!(same.status.success(), "a 100000% tolerance must pass: {}", String::from_utf8_lossy(&same.stdout));

    // A baseline 100 times faster: every sizeable p99 regressed.
    let mut doctored = report.clone();
    for t in ["1", "2"] {
        for stage in STAGES {
            let p99 = &mut doctored["threads"][t]["stages"][stage]["p99"];
            *p99 = Value::from(p99.as_u64().unwrap() / 100);
        }
    }
    let doctored_path = dir.path().join("doctored.json");
    std::fs::write(&doctored_path, serde_json::to_string(&doctored).unwrap()).unwrap();
    let gated = map_tools(&[
        "bench",
        "--map",
        path(&map),
        "--dataset",
        path(&dataset),
        "--threads",
        "1",
        "--repeats",
        "1",
        "--baseline",
        path(&doctored_path),
    ]);
    assert!(!gated.status.success(), "a doctored baseline must fail the gate");
    assert_eq!(gated.status.code(), Some(2));
    let stdout = String::from_utf8_lossy(&gated.stdout);
    assert!(stdout.contains("REGRESSED threads.1.total"), "names the regressed pair: {stdout}");
}
