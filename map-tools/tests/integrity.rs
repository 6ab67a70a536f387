//! What the integrator relies on, on a generated world that no default was fitted on
//! (small, seed 7; the confidence model was fitted on seeds 1-6 and 19-30): an estimate at an
//! aliased place (> 20 m off) whose second mode the sampling weights support as well is
//! never reported, whatever its mode, and few aliased estimates are reported at all; the
//! confidence is calibrated (expected calibration error at most 0.05 over 10 bins); and a
//! pose from few inliers has a wider covariance than one from many. Read from
//! `localize --stats`.

mod common;

use std::collections::HashMap;
use std::path::Path;

use common::{map_tools_ok, path};
use map_tools::import::text::read_poses;
use semloc::geometry::Pose;
use serde_json::Value;

/// One query's estimate as `--stats` reports it.
struct Estimate {
    pose: Pose,
    confidence: f64,
    reported: bool,
    inliers: u64,
    /// The second mode's weighted support relative to the final pose's (0 without one).
    second_mode_weight_ratio: f64,
    /// Variance of the camera centre, summed over the axes (map units squared).
    position_variance: f64,
    /// The final pose's semantic agreement (semantic mode) and the map points it counts.
    semantic_agreement: Option<f64>,
    semantic_points: u64,
}

fn estimates(stats: &Path) -> HashMap<String, Estimate> {
    let text = std::fs::read_to_string(stats).unwrap();
    text.lines()
        .filter_map(|line| {
            let r: Value = serde_json::from_str(line).unwrap();
            let v: Vec<f64> = r["estimate"].as_array()?.iter().map(|x| x.as_f64().unwrap()).collect();
            let pose = Pose::from_wxyz_t([v[0], v[1], v[2], v[3]], [v[4], v[5], v[6]]).unwrap();
            let covariance: Vec<f64> = r["covariance"].as_array()?.iter().map(|x| x.as_f64().unwrap()).collect();
            let estimate = Estimate {
                pose,
                confidence: r["confidence"].as_f64().unwrap(),
                reported: r["status"] == "localized",
                inliers: r["inliers"].as_u64().unwrap(),
                second_mode_weight_ratio: r["evidence"]["second_mode"]["weight_ratio"].as_f64().unwrap_or(0.0),
                position_variance: covariance[21] + covariance[28] + covariance[35],
                semantic_agreement: r["evidence"]["semantic_agreement"].as_f64(),
                semantic_points: r["evidence"]["semantic_points"].as_u64().unwrap(),
            };
            Some((r["name"].as_str().unwrap().to_string(), estimate))
        })
        .collect()
}

#[test]
fn aliased_estimates_with_a_supported_second_mode_are_not_reported_and_the_confidence_is_calibrated() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("small7");
    let map = dir.path().join("small7.semloc");
    map_tools_ok(&["synth", "--size", "small", "--seed", "7", "-o", path(&data)]);
    map_tools_ok(&["pack", "--dataset", path(&data), "-o", path(&map), "--quiet"]);
    let truth: HashMap<String, Pose> = read_poses(data.join("gt_poses.txt")).unwrap().into_iter().collect();

    let mut all: Vec<(f64, bool)> = Vec::new();
    for mode in ["semantic", "plain"] {
        let stats = dir.path().join(format!("{mode}.jsonl"));
        let poses = dir.path().join(format!("{mode}.txt"));
        map_tools_ok(&[
            "localize",
            "--map",
            path(&map),
            "--dataset",
            path(&data),
            "--mode",
            mode,
            "-o",
            path(&poses),
            "--stats",
            path(&stats),
        ]);
        let estimates = estimates(&stats);
        let (mut aliased, mut aliased_reported) = (0, 0);
        for (name, e) in &estimates {
            let t = &truth[name];
            if e.pose.position_error(t) > 20.0 {
                aliased += 1;
                aliased_reported += usize::from(e.reported);
                // Two places that both explain the weighted matches: never a confident pose.
                assert!(
                    !(e.reported && e.second_mode_weight_ratio >= 0.5),
                    "{mode}, {name}: an aliased estimate with a second mode of weight ratio {} reported with confidence {}",
                    e.second_mode_weight_ratio,
                    e.confidence
                );
            }
            let right = e.pose.position_error(t) <= 5.0 && e.pose.rotation_error_deg(t) <= 10.0;
            all.push((e.confidence, right));
            // The agreement is a share of the points it counts; plain mode has neither.
            match (mode, e.semantic_agreement) {
                ("semantic", Some(share)) if e.semantic_points > 0 => {
                    let consistent = share * e.semantic_points as f64;
                    assert!(
                        (consistent - consistent.round()).abs() < 1e-6,
                        "{name}: {share} of {} points",
                        e.semantic_points
                    );
                }
                ("semantic", Some(share)) => assert_eq!(share, 0.0, "{name}: an agreement over no points"),
                ("plain", None) => assert_eq!(e.semantic_points, 0, "{name}: plain mode counted map points"),
                (_, agreement) => panic!("{mode}, {name}: semantic agreement {agreement:?}"),
            }
        }
        // The world does alias: the test would prove nothing otherwise.
        assert!(aliased > 0, "{mode}: no estimate at an aliased place");
        // Where the semantic weights vetoed the other place, the confidence may still be
        // high and wrong, as often as calibration allows: the default threshold targets 1 %
        // of reported poses over many worlds, which one world of 180 queries cannot pin
        // down (here semantic mode reports two such night poses, at 0.905 and 0.914).
        let reported = estimates.values().filter(|e| e.reported).count();
        assert!(
            aliased_reported * 50 <= reported,
            "{mode}: {aliased_reported} of {reported} reported poses at an aliased place (more than 2 %)"
        );
        // `-o` holds exactly the reported poses.
        let written = read_poses(&poses).unwrap();
        assert_eq!(written.len(), estimates.values().filter(|e| e.reported).count(), "{mode}");

        // Few inliers, wide covariance: the quarter of estimates with the fewest inliers
        // against the quarter with the most, by median position variance.
        let mut by_inliers: Vec<&Estimate> = estimates.values().collect();
        by_inliers.sort_by_key(|e| e.inliers);
        let quarter = by_inliers.len() / 4;
        let median = |es: &[&Estimate]| {
            let mut v: Vec<f64> = es.iter().map(|e| e.position_variance).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let (few, many) = (median(&by_inliers[..quarter]), median(&by_inliers[by_inliers.len() - quarter..]));
        assert!(few > 10.0 * many, "{mode}: position variance {few} with few inliers, {many} with many");
    }

    // Expected calibration error over 10 equal-width bins, both modes together.
    let mut bins = vec![(0.0f64, 0.0f64, 0usize); 10];
    for &(confidence, right) in &all {
        let bin = &mut bins[((confidence * 10.0) as usize).min(9)];
        bin.0 += confidence;
        bin.1 += f64::from(u8::from(right));
        bin.2 += 1;
    }
    let ece: f64 = bins.iter().filter(|b| b.2 > 0).map(|b| (b.0 - b.1).abs()).sum::<f64>() / all.len() as f64;
    eprintln!("seed 7: ECE {ece:.3} over {} estimates", all.len());
    assert!(ece <= 0.05, "expected calibration error {ece:.3} on a world not used for fitting");
}
