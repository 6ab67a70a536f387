//! `map-tools synth --layout robotcar` on the tiny world, taken the way a RobotCar Seasons
//! user takes the real dataset: `pack` from the NVM model and the intrinsics files,
//! `localize` per condition query list, and a submission file in the benchmark's names
//! (`rear/<16-digit timestamp>.jpg`) and pose convention (world-to-camera,
//! `name qw qx qy qz tx ty tz`), checked against the ground truth.

mod common;

use std::collections::HashMap;
use std::path::Path;

use common::map_tools_ok;
use semloc::geometry::Pose;

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

fn is_timestamp_name(name: &str, camera: &str) -> bool {
    let Some(rest) = name.strip_prefix(camera).and_then(|r| r.strip_prefix('/')) else { return false };
    let Some(ts) = rest.strip_suffix(".jpg") else { return false };
    ts.len() == 16 && ts.bytes().all(|b| b.is_ascii_digit())
}

/// `name qw qx qy qz tx ty tz` lines.
fn read_poses(path: &Path) -> Vec<(String, Pose)> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let t: Vec<&str> = l.split_whitespace().collect();
            assert_eq!(t.len(), 8, "{l}");
            let v: Vec<f64> = t[1..].iter().map(|x| x.parse().unwrap()).collect();
            let q = glam::DQuat::from_xyzw(v[1], v[2], v[3], v[0]);
            let pose = Pose::new(q, glam::DVec3::new(v[4], v[5], v[6]));
            (t[0].to_string(), pose)
        })
        .collect()
}

#[test]
fn robotcar_layout_packs_localizes_and_submits() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("robotcar");
    map_tools_ok(&["synth", "--size", "tiny", "--seed", "3", "--layout", "robotcar", "-o", p(&data)]);

    // The dataset's files, in its names and formats.
    for side in ["left", "right", "rear"] {
        let text = std::fs::read_to_string(data.join(format!("intrinsics/{side}_intrinsics.txt"))).unwrap();
        let keys: Vec<&str> = text.lines().map(|l| l.split_whitespace().next().unwrap()).collect();
        assert_eq!(keys, ["fx", "fy", "cx", "cy"], "{text}");
    }
    let nvm = data.join("3D-models/all-merged/all.nvm");
    let nvm_text = std::fs::read_to_string(&nvm).unwrap();
    assert!(nvm_text.starts_with("NVM_V3"));
    let mut cameras_seen = HashMap::new();
    let image_count: usize =
        nvm_text.lines().find(|l| !l.trim().is_empty() && !l.starts_with("NVM")).unwrap().trim().parse().unwrap();
    for line in nvm_text.lines().skip_while(|l| l.trim() != image_count.to_string()).skip(1).take(image_count) {
        let name = line.split_whitespace().next().unwrap();
        let side = name.split('/').nth(1).unwrap();
        assert!(is_timestamp_name(name.strip_prefix("overcast-reference/").unwrap(), side), "{name}");
        *cameras_seen.entry(side.to_string()).or_insert(0) += 1;
    }
    assert_eq!(cameras_seen.len(), 3, "left, right and rear database images: {cameras_seen:?}");
    let gt = read_poses(&data.join("gt_poses.txt"));
    assert!(gt.len() >= 12);
    assert!(gt.iter().all(|(n, _)| is_timestamp_name(n, "rear")), "gt is in submission names");

    // Pack from the NVM and the intrinsics files, as a RobotCar user would.
    let map = tmp.path().join("robotcar.semloc");
    let features = data.join("features.db");
    let global = data.join("global_descriptors.npy");
    let labels = data.join("labels");
    map_tools_ok(&[
        "pack",
        "--nvm",
        p(&nvm),
        "--robotcar-intrinsics",
        p(&data.join("intrinsics")),
        "--database",
        p(&features),
        "--labels",
        p(&labels),
        "--global",
        p(&global),
        "-o",
        p(&map),
    ]);

    // Localize each condition's query list; the submission is their concatenation.
    let mut lists: Vec<_> = std::fs::read_dir(data.join("queries")).unwrap().map(|e| e.unwrap().path()).collect();
    lists.sort();
    assert_eq!(lists.len(), 2, "the tiny world has two conditions: {lists:?}");
    let mut submission = String::new();
    for (i, list) in lists.iter().enumerate() {
        let name = list.file_name().unwrap().to_str().unwrap();
        assert!(name.ends_with("_queries_with_intrinsics.txt"), "{name}");
        let first = std::fs::read_to_string(list).unwrap();
        let condition = name.trim_end_matches("_queries_with_intrinsics.txt");
        assert!(
            first
                .lines()
                .all(|l| l.starts_with(&format!("{condition}/rear/")) && l.contains(" SIMPLE_RADIAL 1024 1024 ")),
            "{first}"
        );
        let out = tmp.path().join(format!("poses-{i}.txt"));
        map_tools_ok(&[
            "localize",
            "--map",
            p(&map),
            "--queries",
            p(list),
            "--database",
            p(&features),
            "--global",
            p(&global),
            "--mode",
            "plain",
            "--submission-names",
            "camera-file",
            "-o",
            p(&out),
        ]);
        submission += &std::fs::read_to_string(&out).unwrap();
    }
    let submission_path = tmp.path().join("submission.txt");
    std::fs::write(&submission_path, &submission).unwrap();

    let submitted = read_poses(&submission_path);
    let truth: HashMap<&str, &Pose> = gt.iter().map(|(n, p)| (n.as_str(), p)).collect();
    assert!(submitted.iter().all(|(n, _)| truth.contains_key(n.as_str())), "every submitted name is a benchmark name");
    let close = submitted
        .iter()
        .filter(|(n, pose)| {
            let t = truth[n.as_str()];
            (pose.center() - t.center()).length() < 0.5 && pose.rotation_error_deg(t) < 2.0
        })
        .count();
    eprintln!("{close} of {} queries within 0.5 m / 2 deg ({} submitted)", gt.len(), submitted.len());
    assert!(close * 10 >= gt.len() * 7, "{close} of {} queries within 0.5 m / 2 deg", gt.len());

    // The benchmark's own evaluation path reads it too.
    let report = map_tools_ok(&[
        "eval",
        "--poses",
        p(&submission_path),
        "--gt",
        p(&data.join("gt_poses.txt")),
        "--conditions",
        p(&data.join("conditions.txt")),
    ]);
    assert!(
        !String::from_utf8_lossy(&report.stdout).contains("ignored"),
        "{}",
        String::from_utf8_lossy(&report.stdout)
    );
}
