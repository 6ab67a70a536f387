//! `pack --descriptors pca64 | pca64-int4 | pca128-int2` on a generated world: the map
//! stores projected codes (the flag, the projection section, 64 or 32 bytes per
//! descriptor), `pack` reports
//! the code's recall, queries are given in the source encoding, and localization through
//! the codes equals the exact descriptors' within one query per condition. The flag is a
//! contract: a map whose flag and section disagree is refused. No timing is asserted.

mod common;

use std::path::Path;

use common::{map_tools_ok, path};
use semloc::map::{DescriptorKind, Map, SectionKind};
use serde_json::Value;

/// `condition -> [within 0.25 m, 0.5 m, 5 m]` counts of `localize` on `map`.
fn accuracy(dir: &Path, dataset: &Path, map: &Path, name: &str) -> Vec<(String, [i64; 3])> {
    let poses = dir.join(format!("poses_{name}.txt"));
    map_tools_ok(&[
        "localize",
        "--map",
        path(map),
        "--dataset",
        path(dataset),
        "--min-confidence",
        "0",
        "-o",
        path(&poses),
    ]);
    let out = map_tools_ok(&[
        "eval",
        "--poses",
        path(&poses),
        "--gt",
        path(&dataset.join("gt_poses.txt")),
        "--conditions",
        path(&dataset.join("conditions.txt")),
        "--json",
    ]);
    let json: Value = serde_json::from_slice(&out.stdout).unwrap();
    let conditions = json["methods"][0]["conditions"].as_object().expect("conditions");
    conditions
        .iter()
        .map(|(condition, cell)| {
            let count = cell["count"].as_f64().unwrap();
            let within = ["0.25m_2deg", "0.5m_5deg", "5m_10deg"]
                .map(|key| (cell[key].as_f64().unwrap() * count / 100.0).round() as i64);
            (condition.clone(), within)
        })
        .collect()
}

#[test]
fn projected_codes_localize_like_the_exact_descriptors() {
    let dir = tempfile::tempdir().unwrap();
    let dataset = dir.path().join("tiny");
    map_tools_ok(&["synth", "--size", "tiny", "--seed", "5", "-o", path(&dataset)]);
    let exact = dir.path().join("f16.semloc");
    map_tools_ok(&["pack", "--dataset", path(&dataset), "-o", path(&exact)]);
    let reference = accuracy(dir.path(), &dataset, &exact, "f16");
    let exact_map = Map::open(&exact).unwrap();
    assert!(!exact_map.meta().descriptors_projected());
    assert!(exact_map.descriptor_projection().is_none());

    let encodings = [
        ("pca64", DescriptorKind::I8, 64, 64),
        ("pca64-int4", DescriptorKind::I4, 32, 64),
        ("pca128-int2", DescriptorKind::I2, 32, 128),
    ];
    for (encoding, kind, row_bytes, dim) in encodings {
        let file = dir.path().join(format!("{encoding}.semloc"));
        let out = map_tools_ok(&["pack", "--dataset", path(&dataset), "--descriptors", encoding, "-o", path(&file)]);
        let printed = String::from_utf8_lossy(&out.stdout);
        assert!(printed.contains("code recall"), "{encoding}: pack reports the recall:\n{printed}");

        let map = Map::open(&file).unwrap();
        map.verify().unwrap();
        assert!(map.meta().descriptors_projected(), "{encoding}");
        assert_eq!(map.descriptor_kind(), kind, "{encoding}");
        assert_eq!(map.descriptor_row_bytes(), row_bytes, "{encoding}");
        let projection = map.descriptor_projection().expect("DESCRIPTOR_PROJECTION");
        assert_eq!(projection.components.len(), dim * projection.source_dim);
        assert_eq!(map.query_descriptor_kind(), exact_map.descriptor_kind(), "queries in the source encoding");
        assert_eq!(map.query_descriptor_row_bytes(), exact_map.descriptor_row_bytes());
        assert!(
            map.as_bytes().len() * 10 < exact_map.as_bytes().len() * 7,
            "{encoding}: {} bytes against {}",
            map.as_bytes().len(),
            exact_map.as_bytes().len()
        );

        let got = accuracy(dir.path(), &dataset, &file, encoding);
        for ((condition, exact_counts), (_, counts)) in reference.iter().zip(&got) {
            for (e, c) in exact_counts.iter().zip(counts) {
                assert!(c + 1 >= *e, "{encoding}, {condition}: {counts:?} within against {exact_counts:?} exact");
            }
        }
    }

    // The projected flag and DESCRIPTOR_PROJECTION go together: clearing the flag of a
    // compressed map, or setting it in an exact one, makes the map unreadable (opening
    // checks the rule; the section CRCs are `verify`'s, so the rule alone refuses it).
    for (file, flag_set) in [("pca64-int4.semloc", true), ("f16.semloc", false)] {
        let mut bytes = std::fs::read(dir.path().join(file)).unwrap();
        let kind_at = {
            let map = Map::from_bytes(bytes.as_slice()).unwrap();
            let meta = map.section_bytes(SectionKind::META).expect("META");
            meta.as_ptr() as usize - bytes.as_ptr() as usize
                + std::mem::offset_of!(semloc::map::layout::MapMeta, descriptor_kind)
        };
        // DESCRIPTORS_PROJECTED (0x100) is bit 0 of the second little-endian byte.
        bytes[kind_at + 1] ^= 0x01;
        assert_eq!(bytes[kind_at + 1] & 0x01 == 0, flag_set);
        let error = Map::from_bytes(bytes.as_slice()).unwrap_err().to_string();
        assert!(error.contains("DESCRIPTOR_PROJECTION"), "{file}: {error}");
    }
}

/// The `(xx.x% of the variance kept)` figure of `pack`'s summary.
fn variance_kept(printed: &str) -> f64 {
    let (_, after) = printed.split_once("PCA codes").expect("the descriptors line");
    let (before, _) = after.split_once("% of the variance kept").expect("the variance kept");
    before.rsplit('(').next().unwrap().trim().parse().unwrap()
}

#[test]
fn sift_like_worlds_compress_as_real_sift_does() {
    // The isotropic world's 64 components keep little of the variance; `synth
    // --descriptor-model sift-like` has real SIFT's spectrum (lund: 94.7 % in 64), and its
    // 4-bit codes localize like its exact descriptors.
    let dir = tempfile::tempdir().unwrap();
    let mut kept = Vec::new();
    for model in ["isotropic", "sift-like"] {
        let dataset = dir.path().join(model);
        map_tools_ok(&["synth", "--size", "tiny", "--seed", "6", "--descriptor-model", model, "-o", path(&dataset)]);
        let file = dir.path().join(format!("{model}-int4.semloc"));
        let out =
            map_tools_ok(&["pack", "--dataset", path(&dataset), "--descriptors", "pca64-int4", "-o", path(&file)]);
        kept.push(variance_kept(&String::from_utf8_lossy(&out.stdout)));
        if model == "sift-like" {
            let exact = dir.path().join("sift-like.semloc");
            map_tools_ok(&["pack", "--dataset", path(&dataset), "-o", path(&exact)]);
            let reference = accuracy(dir.path(), &dataset, &exact, "sift-exact");
            let got = accuracy(dir.path(), &dataset, &file, "sift-int4");
            assert!(
                reference.iter().map(|(_, c)| c[2]).sum::<i64>() > 0,
                "the sift-like world localizes: {reference:?}"
            );
            for ((condition, exact_counts), (_, counts)) in reference.iter().zip(&got) {
                for (e, c) in exact_counts.iter().zip(counts) {
                    assert!(c + 1 >= *e, "{condition}: {counts:?} within against {exact_counts:?} exact");
                }
            }
        }
    }
    assert!(kept[0] < 65.0, "isotropic: {:.1} % of the variance in 64 components", kept[0]);
    assert!(kept[1] > 88.0, "sift-like: {:.1} % of the variance in 64 components", kept[1]);

    let refused = common::map_tools(&[
        "synth",
        "--size",
        "tiny",
        "--descriptor-model",
        "surf",
        "-o",
        path(&dir.path().join("x")),
    ]);
    assert!(!refused.status.success());
    assert!(common::stderr(&refused).contains("--descriptor-model"), "{}", common::stderr(&refused));
    assert!(!dir.path().join("x").exists(), "nothing written for a refused model");
}
