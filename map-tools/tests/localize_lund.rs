//! End to end on the real lund dataset (a COLMAP 4.2.1 reconstruction of real photos, no
//! labels): pack, localize in plain mode from its retrieval pairs, and evaluate against
//! the ground truth and pycolmap's reference result.

mod common;

use common::map_tools_ok;

/// What the lund tests of this file read.
const LUND_FILES: &[&str] = &["sfm_db"];

#[test]
fn plain_localization_is_no_worse_than_pycolmap() {
    let Some(lund) = common::lund(LUND_FILES) else { return };
    let tmp = tempfile::tempdir().unwrap();
    let map = tmp.path().join("lund.semloc");
    let db = lund.join("database.db");
    map_tools_ok(&[
        "pack",
        "--sfm",
        lund.join("sfm_db").to_str().unwrap(),
        "--database",
        db.to_str().unwrap(),
        "-o",
        map.to_str().unwrap(),
    ]);
    let poses = tmp.path().join("poses.txt");
    let stats = tmp.path().join("stats.jsonl");
    map_tools_ok(&[
        "localize",
        "--map",
        map.to_str().unwrap(),
        "--queries",
        lund.join("queries_with_intrinsics.txt").to_str().unwrap(),
        "--database",
        db.to_str().unwrap(),
        "--pairs",
        lund.join("pairs_db.txt").to_str().unwrap(),
        "--mode",
        "plain",
        "-o",
        poses.to_str().unwrap(),
        "--stats",
        stats.to_str().unwrap(),
    ]);
    let out = map_tools_ok(&[
        "eval",
        "--poses",
        poses.to_str().unwrap(),
        "--gt",
        lund.join("gt_poses.txt").to_str().unwrap(),
        "--json",
    ]);
    let json: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let method = &json["methods"][0];
    let pos = method["median_position_error_m"].as_f64().expect("all queries localized");
    let rot = method["median_rotation_error_deg"].as_f64().expect("all queries localized");
    // reference_pycolmap.txt: median rot_err_deg 0.0117, median pos_err_m 0.0022.
    let reference = std::fs::read_to_string(lund.join("reference_pycolmap.txt")).unwrap();
    let line = reference.lines().find(|l| l.contains("median rot_err_deg")).expect("reference summary line");
    let number_after = |key: &str| -> f64 {
        let rest = &line[line.find(key).unwrap() + key.len()..];
        rest.trim_start().split(|c: char| c == ',' || c.is_whitespace()).next().unwrap().parse().unwrap()
    };
    let (ref_rot, ref_pos) = (number_after("median rot_err_deg"), number_after("median pos_err_m"));
    eprintln!("semloc plain: median {pos:.4} m, {rot:.4} deg; pycolmap: {ref_pos} m, {ref_rot} deg");
    assert!(pos <= ref_pos, "median position error {pos} m is worse than pycolmap's {ref_pos} m");
    assert!(rot <= ref_rot, "median rotation error {rot} deg is worse than pycolmap's {ref_rot} deg");
    let lines = std::fs::read_to_string(&stats).unwrap();
    assert_eq!(lines.lines().count(), 5);
    for l in lines.lines() {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        assert_eq!(v["success"], true, "{v}");
        assert_eq!(v["mode"], "plain");
    }
}
