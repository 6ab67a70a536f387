//! `localize --sequence` on the tiny generated world: the drive's frames tracked with
//! their odometry. The tracker's flags at their default values give the defaults' poses,
//! other values change what the tracker does, and a bad value is refused with its flag
//! named before any output is written.

mod common;

use common::{map_tools, path};
use std::process::Output;

#[test]
fn the_trackers_flags_apply_and_bad_values_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("tiny");
    let map = dir.path().join("tiny.semloc");
    for args in [
        vec!["synth", "--size", "tiny", "--seed", "1", "-o", path(&data)],
        vec!["pack", "--dataset", path(&data), "-o", path(&map), "--quiet"],
    ] {
        let out = map_tools(&args);
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    }
    let odometry = data.join("odometry.txt");
    let localize = |name: &str, extra: &[&str]| -> (Output, String) {
        let poses = dir.path().join(format!("{name}.txt"));
        let stats = dir.path().join(format!("{name}.jsonl"));
        let mut args = vec!["localize", "--map", path(&map), "--dataset", path(&data)];
        args.extend(["--odometry", path(&odometry), "--sequence", "--stats", path(&stats), "-o", path(&poses)]);
        args.extend(extra);
        let out = map_tools(&args);
        let written = std::fs::read_to_string(&poses).unwrap_or_default();
        if !out.status.success() {
            assert!(!poses.exists() && !stats.exists(), "{extra:?}: an output was written");
        }
        (out, written)
    };
    let (out, defaults) = localize("defaults", &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(defaults.lines().count() > 10, "the drive localizes");
    let explicit = [
        "--odometry-drift",
        "0.02",
        "--odometry-heading-drift",
        "0.002",
        "--tracker-min-sigma",
        "1",
        "--tracker-max-sigma",
        "60",
        "--tracker-max-failures",
        "8",
    ];
    let (out, same) = localize("explicit", &explicit);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(same, defaults, "the flags at the defaults' values");
    // A prediction is never surer than `--tracker-min-sigma` (1 m), so below that
    // `--tracker-max-sigma` drops every prediction and each frame is localized alone.
    let (out, vague) = localize("vague", &["--tracker-max-sigma", "0.1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let alone = {
        let poses = dir.path().join("alone.txt");
        let out = map_tools(&["localize", "--map", path(&map), "--dataset", path(&data), "-o", path(&poses)]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        std::fs::read_to_string(&poses).unwrap()
    };
    assert_eq!(vague, alone, "with every prediction dropped, the drive is localized frame by frame");
    assert_ne!(defaults, alone, "the tracker changes what the tiny drive reports");

    for (flag, value, message) in [
        ("--odometry-drift", "-0.5", "--odometry-drift: drift_per_distance must be non-negative and finite"),
        ("--odometry-heading-drift", "inf", "--odometry-heading-drift: heading_drift_per_distance must be"),
        ("--tracker-min-sigma", "NaN", "--tracker-min-sigma: min_sigma must be non-negative and finite"),
        ("--tracker-max-sigma", "0", "--tracker-max-sigma: max_sigma must be positive and finite"),
    ] {
        let value = format!("{flag}={value}");
        let (out, _) = localize("bad", &[value.as_str()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(message), "{value}: {stderr}");
    }
    // Without --sequence the tracker's flags mean nothing: refused.
    let poses = dir.path().join("no-sequence.txt");
    let out = map_tools(&[
        "localize",
        "--map",
        path(&map),
        "--dataset",
        path(&data),
        "--odometry-drift",
        "0.1",
        "-o",
        path(&poses),
    ]);
    assert!(!out.status.success() && !poses.exists());
}
