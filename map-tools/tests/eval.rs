//! `map-tools eval` end to end: the built binary on hand-made ground truth, poses and
//! conditions files, and on the real lund files when they are present.

mod common;

use std::path::Path;

use common::{map_tools, stderr, stdout};
use map_tools::export::text::write_poses;
use map_tools::import::text::{read_poses, read_queries_with_intrinsics};
use semloc::geometry::CameraModelId;

fn write(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_owned()
}

/// What the lund tests of this file read.
const LUND_FILES: &[&str] = &["gt_poses.txt"];

/// Six ground-truth queries with identity rotation (the centre of
/// `name 1 0 0 0 tx ty tz` is `-t`), and their conditions.
const GT: &str = "\
# name qw qx qy qz tx ty tz
s1.jpg 1 0 0 0 0 0 0
s2.jpg 1 0 0 0 10 0 0\r
s3.jpg 1 0 0 0 20 0 0
d1.jpg 1 0 0 0 0 0 0

n1.jpg 1 0 0 0 0 20 0
n2.jpg 1 0 0 0 0 30 0
";

const CONDITIONS: &str = "s1.jpg sun\ns2.jpg sun\ns3.jpg sun\nd1.jpg dawn\nn1.jpg night\nn2.jpg night-rain\n";

/// Estimates: s1 exact; s2 0.3 m off (2nd and 3rd thresholds); s3 missing; d1 rotated
/// 3 deg about z (2nd and 3rd); n1 6 m off (none); n2 exact; plus one name not in GT.
/// `cos(1.5 deg), sin(1.5 deg)` make the 3 degree rotation.
const ESTIMATES: &str = "\
s1.jpg 1 0 0 0 0 0 0
s2.jpg 1 0 0 0 10.3 0 0
d1.jpg 0.9996573249755573 0 0 0.026176948307873153 0 0 0
n1.jpg 1 0 0 0 0 26 0
n2.jpg 1 0 0 0 0 30 0
stranger.jpg 1 0 0 0 5 5 5
";

#[test]
fn table_has_the_right_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let gt = write(dir.path(), "gt_poses.txt", GT);
    let conditions = write(dir.path(), "conditions.txt", CONDITIONS);
    let est = write(dir.path(), "ours.txt", ESTIMATES);
    let output = map_tools(&[
        "eval",
        "--poses",
        &est,
        "--poses",
        &gt,
        "--name",
        "semantic",
        "--gt",
        &gt,
        "--conditions",
        &conditions,
    ]);
    assert!(output.status.success(), "{}", stderr(&output));
    let text = stdout(&output);
    let lines: Vec<&str> = text.lines().collect();
    let header: Vec<&str> = lines[0].split_whitespace().collect();
    // "all day" and "all night" are two words each in the header.
    assert_eq!(header, ["method", "dawn", "sun", "night", "night-rain", "all", "day", "all", "night"]);
    let row: Vec<&str> = lines[2].split_whitespace().collect();
    assert_eq!(
        row,
        [
            "semantic",
            "0.0/100.0/100.0",
            "33.3/66.7/66.7",
            "0.0/0.0/0.0",
            "100.0/100.0/100.0",
            "25.0/75.0/75.0",
            "50.0/50.0/50.0"
        ]
    );
    // The second row is the ground truth itself, named by its file stem.
    let row: Vec<&str> = lines[3].split_whitespace().collect();
    assert_eq!(row[0], "gt_poses");
    assert!(row[1..].iter().all(|c| *c == "100.0/100.0/100.0"), "{text}");
    // Medians over all six: errors sorted 0, 0, 0 (rotation-only), 0.3, 6, inf -> 0.15 m.
    assert!(text.contains("semantic: median error 0.150 m, 0.000 deg; 1 of 6 queries not localized; ignored poses not in the ground truth: 1"), "{text}");
    assert!(stderr(&output).contains("ignored 1 pose(s)"));
}

#[test]
fn out_writes_all_four_files_and_the_png_decodes() {
    let dir = tempfile::tempdir().unwrap();
    let gt = write(dir.path(), "gt_poses.txt", GT);
    let conditions = write(dir.path(), "conditions.txt", CONDITIONS);
    let est = write(dir.path(), "ours.txt", ESTIMATES);
    let out = dir.path().join("report");
    let output =
        map_tools(&["eval", "--poses", &est, "--gt", &gt, "--conditions", &conditions, "--out", out.to_str().unwrap()]);
    assert!(output.status.success(), "{}", stderr(&output));

    let md = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(md.contains("| method | dawn | sun | night | night-rain | all day | all night |"), "{md}");
    assert!(md.contains("| ours | 0.0/100.0/100.0 | 33.3/66.7/66.7 |"), "{md}");

    let table = std::fs::read_to_string(out.join("table.csv")).unwrap();
    let rows: Vec<Vec<&str>> = table.lines().map(|l| l.split(',').collect()).collect();
    assert_eq!(
        rows[0][..7],
        ["method", "condition", "count", "localized", "pct_0.25m_2deg", "pct_0.5m_5deg", "pct_5m_10deg"]
    );
    assert_eq!(rows.len(), 1 + 6);
    let sun = rows.iter().find(|r| r[1] == "sun").unwrap();
    assert_eq!(sun[2..4], ["3", "2"]);
    assert_eq!(sun[7..10], ["1", "2", "2"]);

    let errors = std::fs::read_to_string(out.join("errors.csv")).unwrap();
    assert_eq!(errors.lines().next().unwrap(), "method,name,condition,position_error_m,rotation_error_deg,localized");
    assert_eq!(errors.lines().count(), 1 + 6);
    assert!(errors.contains("ours,s3.jpg,sun,inf,inf,false"), "{errors}");
    let d1: Vec<&str> = errors.lines().find(|l| l.contains("d1.jpg")).unwrap().split(',').collect();
    assert!(d1[3].parse::<f64>().unwrap() < 1e-12);
    assert!((d1[4].parse::<f64>().unwrap() - 3.0).abs() < 1e-9);

    let png = image::open(out.join("position_error_cdf.png")).expect("the CDF plot decodes");
    assert_eq!((png.width(), png.height()), (1000, 650));
}

#[test]
fn json_and_missing_queries() {
    let dir = tempfile::tempdir().unwrap();
    let gt = write(dir.path(), "gt_poses.txt", GT);
    // Only two of six given, both exact: 33.3 % everywhere, medians infinite (null).
    let est = write(dir.path(), "sparse.txt", "s1.jpg 1 0 0 0 0 0 0\nn2.jpg 1 0 0 0 0 30 0\n");
    let output = map_tools(&["eval", "--poses", &est, "--gt", &gt, "--json"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let json: serde_json::Value = serde_json::from_str(&stdout(&output)).expect("stdout is one JSON object");
    let method = &json["methods"][0];
    assert_eq!(method["name"], "sparse");
    let all = &method["conditions"]["all"];
    assert_eq!(all["count"], 6);
    for key in ["0.25m_2deg", "0.5m_5deg", "5m_10deg"] {
        assert!((all[key].as_f64().unwrap() - 100.0 / 3.0).abs() < 1e-9, "{json}");
    }
    assert!(method["median_position_error_m"].is_null());
    assert!(method["median_rotation_error_deg"].is_null());

    // An empty poses file: everything failed.
    let empty = write(dir.path(), "empty.txt", "# nothing localized\n");
    let output = map_tools(&["eval", "--poses", &empty, "--gt", &gt]);
    assert!(output.status.success());
    assert!(stdout(&output).lines().nth(2).unwrap().ends_with("0.0/0.0/0.0"), "{}", stdout(&output));
    assert!(stdout(&output).contains("median error inf m, inf deg; 6 of 6 queries not localized"));
}

#[test]
fn malformed_lines_fail_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let gt = write(dir.path(), "gt_poses.txt", "a 1 0 0 0 0 0 0\n# comment\nb 1 0 0 0 0 0\n");
    let est = write(dir.path(), "est.txt", "a 1 0 0 0 0 0 0\n");
    let output = map_tools(&["eval", "--poses", &est, "--gt", &gt]);
    assert!(!output.status.success());
    assert!(stderr(&output).contains("gt_poses.txt:3: expected 8 fields, got 7"), "{}", stderr(&output));

    let good_gt = write(dir.path(), "good.txt", "a 1 0 0 0 0 0 0\n");
    let bad_est = write(dir.path(), "bad.txt", "a 1 0 0 0 0 zero 0\n");
    let output = map_tools(&["eval", "--poses", &bad_est, "--gt", &good_gt]);
    assert!(!output.status.success());
    assert!(stderr(&output).contains("bad.txt:1: ty: cannot parse \"zero\""), "{}", stderr(&output));

    let spaced = write(dir.path(), "spaced.txt", "my photo.jpg 1 0 0 0 0 0 0\n");
    let output = map_tools(&["eval", "--poses", &spaced, "--gt", &good_gt]);
    assert!(!output.status.success());
    assert!(
        stderr(&output).contains("spaced.txt:1: expected 8 fields, got 9 (image names with spaces are not supported")
    );

    let conditions = write(dir.path(), "conditions.txt", "a\n");
    let output = map_tools(&["eval", "--poses", &est, "--gt", &good_gt, "--conditions", &conditions]);
    assert!(!output.status.success());
    assert!(stderr(&output).contains("conditions.txt:1: expected 2 fields, got 1"), "{}", stderr(&output));

    let missing = dir.path().join("nope.txt");
    let output = map_tools(&["eval", "--poses", missing.to_str().unwrap(), "--gt", &good_gt]);
    assert!(!output.status.success());
    assert!(stderr(&output).contains("nope.txt"));
}

#[test]
fn lund_files_parse_and_gt_against_itself_is_perfect() {
    let Some(lund) = common::lund(LUND_FILES) else { return };
    let gt_path = lund.join("gt_poses.txt");
    let gt = read_poses(&gt_path).unwrap();
    let names: Vec<&str> = gt.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["05.jpg", "10.jpg", "15.jpg", "20.jpg", "25.jpg"]);
    let queries = read_queries_with_intrinsics(lund.join("queries_with_intrinsics.txt")).unwrap();
    assert_eq!(queries.len(), 5);
    for q in &queries {
        assert_eq!(q.camera.model, CameraModelId::SimpleRadial);
        assert_eq!((q.camera.width, q.camera.height), (1024, 768));
        assert_eq!(q.camera.params, [1035.3593713889532, 512.0, 384.0, 0.0]);
    }
    // The reader keeps unit quaternions as written, so writing gives back the same numbers.
    let dir = tempfile::tempdir().unwrap();
    let copy = dir.path().join("copy.txt");
    write_poses(&copy, &gt).unwrap();
    let again = read_poses(&copy).unwrap();
    for ((_, a), (_, b)) in gt.iter().zip(&again) {
        assert_eq!(a.to_wxyz_t(), b.to_wxyz_t());
    }
    let text = std::fs::read_to_string(&gt_path).unwrap();
    let first_written = std::fs::read_to_string(&copy).unwrap();
    assert_eq!(text.lines().next(), first_written.lines().next(), "lund's first line is reproduced textually");

    let output =
        map_tools(&["eval", "--poses", gt_path.to_str().unwrap(), "--gt", gt_path.to_str().unwrap(), "--json"]);
    assert!(output.status.success(), "{}", stderr(&output));
    let json: serde_json::Value = serde_json::from_str(&stdout(&output)).unwrap();
    let all = &json["methods"][0]["conditions"]["all"];
    assert_eq!(all["count"], 5);
    for key in ["0.25m_2deg", "0.5m_5deg", "5m_10deg"] {
        assert_eq!(all[key], 100.0);
    }
    assert!(json["methods"][0]["median_position_error_m"].as_f64().unwrap() < 1e-12);
}

#[test]
fn plot_helpers_write_decodable_pngs() {
    let dir = tempfile::tempdir().unwrap();
    let curves = dir.path().join("curves.png");
    let series = vec![("a".to_owned(), vec![0.5, 1.0, 2.0, f64::INFINITY]), ("b".to_owned(), vec![])];
    map_tools::plot::cumulative_curves_png(&curves, "Inliers", "inliers", &series, 10.0).unwrap();
    let png = image::open(&curves).unwrap();
    assert_eq!((png.width(), png.height()), (1000, 650));

    let bars_path = dir.path().join("bars.png");
    let bars: Vec<(String, f64, bool)> =
        [("road", 120.0, false), ("building", 300.5, true), ("vegetation", -20.0, false)]
            .iter()
            .map(|(l, v, h)| (l.to_string(), *v, *h))
            .collect();
    map_tools::plot::bar_chart_png(&bars_path, "Points per class", &bars).unwrap();
    let png = image::open(&bars_path).unwrap().to_rgb8();
    assert_eq!(png.width(), 1000);
    // The highlighted bar is orange (Tableau 255,127,14) and the others blue (31,119,180).
    let has = |rgb: [u8; 3]| png.pixels().any(|p| p.0 == rgb);
    assert!(has([255, 127, 14]) && has([31, 119, 180]));

    assert!(map_tools::plot::bar_chart_png(dir.path().join("empty.png"), "Nothing", &[]).is_ok());
    assert!(map_tools::plot::cumulative_curves_png(dir.path().join("x.png"), "t", "x", &series, 0.0).is_err());
}
