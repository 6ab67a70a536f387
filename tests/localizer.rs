//! The localizer on the tiny synthetic world: determinism across runs and thread counts,
//! typed errors for malformed queries, budgets and deadlines.

mod common;

use std::time::Duration;

use semloc::geometry::{Camera, CameraModelId};
use semloc::pipeline::{Capacities, Localizer, LocalizerConfig, Mode, Query, QueryError, SemanticWeighting};
use semloc::semantics::LabelView;

fn config(threads: usize, mode: Mode) -> LocalizerConfig {
    let mut c = LocalizerConfig::default();
    c.threads = threads;
    c.mode = mode;
    c
}

/// Also the cross-architecture check: with `SEMLOC_POSES_DIR=DIR` set, writes the poses of
/// every mode and thread count to `DIR/{mode}-{threads}threads.txt` (the format of
/// `map-tools localize`), which `.ci/aarch64` compares byte for byte between the x86-64 build
/// and the aarch64 build under emulation.
#[test]
fn same_pose_bit_for_bit_across_runs_and_thread_counts() {
    let tiny = common::tiny();
    let map = tiny.map();
    let poses_dir = std::env::var_os("SEMLOC_POSES_DIR").map(std::path::PathBuf::from);
    for mode in [Mode::Semantic, Mode::Plain] {
        let mut poses: [Vec<(String, semloc::geometry::Pose)>; 2] = Default::default();
        let mut one = Localizer::new(&map, config(1, mode)).unwrap();
        // Two threads, with the retrieval scan split over both workers even on tiny.
        let mut split = config(2, mode);
        split.parallel_retrieval_min_images = 0;
        let mut two = Localizer::new(&map, split).unwrap();
        for q in &tiny.queries {
            let a = one.localize(&common::query(q)).unwrap();
            let b = two.localize(&common::query(q)).unwrap();
            let c = two.localize(&common::query(q)).unwrap();
            let bits = |l: &semloc::pipeline::Localization| l.pose.map(|p| p.to_wxyz_t().map(f64::to_bits));
            assert_eq!(bits(&a), bits(&b), "{}: 1 vs 2 threads", q.name);
            assert_eq!(bits(&b), bits(&c), "{}: two runs", q.name);
            assert_eq!((a.inliers, a.pooled_matches), (b.inliers, b.pooled_matches));
            let scores = |l: &semloc::pipeline::Localization| {
                l.candidates.iter().map(|c| (c.image, c.semantic_score, c.inliers)).collect::<Vec<_>>()
            };
            assert_eq!(scores(&a), scores(&b), "{}: candidates", q.name);
            for (poses, result) in poses.iter_mut().zip([&a, &b]) {
                poses.extend(result.pose.map(|p| (q.name.clone(), p)));
            }
        }
        if let Some(dir) = &poses_dir {
            std::fs::create_dir_all(dir).unwrap();
            for (threads, poses) in [1, 2].into_iter().zip(&poses) {
                let path = dir.join(format!("{}-{threads}threads.txt", format!("{mode:?}").to_lowercase()));
                map_tools::export::text::write_poses(&path, poses).unwrap();
            }
        }
    }
}

#[test]
fn localizes_the_tiny_world_and_reports_every_stage() {
    let tiny = common::tiny();
    let map = tiny.map();
    let mut localizer = Localizer::new(&map, config(2, Mode::Semantic)).unwrap();
    let (mut ok, mut scored) = (0, 0);
    for q in &tiny.queries {
        let r = localizer.localize(&common::query(q)).unwrap();
        assert_eq!(r.candidates.len(), 30, "k = 30 candidates");
        assert!(r.timings.total_us >= r.timings.final_ransac_us);
        // Every candidate with a temporary pose is scored (a dark night query may have none).
        scored += r.candidates.iter().any(|c| c.semantic_score > 0) as usize;
        assert!(r.candidates.iter().all(|c| c.temporary_pose.is_some() || c.semantic_score == 0));
        let weights: f64 = r.candidates.iter().map(|c| c.weight).sum();
        assert!((weights - 1.0).abs() < 1e-9, "normalised weights sum to one, got {weights}");
        ok += r.success() as usize;
    }
    assert!(ok * 2 > tiny.queries.len(), "most tiny queries localize ({ok}/{})", tiny.queries.len());
    assert!(scored * 2 > tiny.queries.len(), "most tiny queries have scored candidates ({scored})");
    // Default capacities keep the workspace small enough for the vehicle (< 64 MiB).
    assert!(localizer.workspace_bytes() < 64 << 20, "{} bytes", localizer.workspace_bytes());
}

#[test]
fn malformed_queries_get_typed_errors() {
    let tiny = common::tiny();
    let map = tiny.map();
    let mut localizer = Localizer::new(&map, config(2, Mode::Semantic)).unwrap();
    let q = &tiny.queries[0];
    let good = common::query(q);
    assert!(localizer.localize(&good).is_ok());
    let err = |localizer: &mut Localizer<_, _>, query: &Query| localizer.localize(query).unwrap_err().to_string();
    let check = |localizer: &mut Localizer<_, _>, query: Query, want: QueryError| {
        let e = localizer.localize(&query).unwrap_err();
        assert_eq!(e, want, "{}", e);
    };

    let mut kps = q.keypoints.clone();
    for bad in [f32::NAN, f32::INFINITY, -1.0, 1e6] {
        kps[3] = [bad, 10.0];
        check(
            &mut localizer,
            Query { keypoints: &kps, ..good },
            QueryError::InvalidKeypoint { index: 3, width: q.camera.width, height: q.camera.height },
        );
    }
    check(&mut localizer, Query { keypoints: &[], descriptors: &[], ..good }, QueryError::NoFeatures);
    let short = &q.descriptors[..q.descriptors.len() - 1];
    assert!(err(&mut localizer, &Query { descriptors: short, ..good }).contains("bytes"));
    let global = q.global.as_ref().unwrap();
    check(
        &mut localizer,
        Query { global: Some(&global[..10]), ..good },
        QueryError::GlobalDimension { got: 10, expected: global.len() },
    );
    let nan_global: Vec<f32> = global.iter().map(|_| f32::NAN).collect();
    check(&mut localizer, Query { global: Some(&nan_global), ..good }, QueryError::GlobalNotFinite);
    check(&mut localizer, Query { global: None, candidates: None, ..good }, QueryError::NoRetrieval);
    check(&mut localizer, Query { candidates: Some(&[u32::MAX]), ..good }, QueryError::InvalidCandidate(u32::MAX));
    check(&mut localizer, Query { labels: None, ..good }, QueryError::NoSemantics);
    // A label image of the wrong length cannot even be viewed.
    assert!(LabelView::new(10, 10, &[0u8; 99]).is_none());
    // An unknown or unusable camera model cannot become a query camera.
    assert!(Camera::new(CameraModelId::Fov, 100, 100, &[1.0, 1.0, 50.0, 50.0, 0.1]).is_err());
    // The localizer is still usable after refusals.
    assert!(localizer.localize(&good).is_ok());
}

#[test]
fn capacities_truncate_and_deadlines_degrade() {
    let tiny = common::tiny();
    let map = tiny.map();
    let q = &tiny.queries[0];
    let mut c = config(2, Mode::Semantic);
    let mut caps = Capacities::default();
    caps.max_query_features = 100;
    c.capacities = caps;
    let mut small = Localizer::new(&map, c).unwrap();
    let r = small.localize(&common::query(q)).unwrap();
    assert_eq!(r.features_truncated as usize, q.keypoints.len() - 100);

    let mut c = config(2, Mode::Semantic);
    c.deadline = Some(Duration::ZERO);
    let mut hurried = Localizer::new(&map, c).unwrap();
    let r = hurried.localize(&common::query(q)).unwrap();
    assert!(r.degraded, "a passed deadline marks the result degraded");
    assert!(r.candidates.iter().all(|c| c.matches == 0), "no candidate processed after the deadline");
}

#[test]
fn bad_configurations_are_refused() {
    let tiny = common::tiny();
    let map = tiny.map();
    let refused = |c: LocalizerConfig| matches!(Localizer::new(&map, c), Err(semloc::pipeline::SetupError::Config(_)));
    let mut c = config(1, Mode::Semantic);
    c.threads = 0;
    assert!(refused(c));
    let mut c = config(1, Mode::Semantic);
    c.ratio = 1.5;
    assert!(refused(c));
    for bad in [0.0, -0.5, 1.5, f64::NAN] {
        let mut c = config(1, Mode::Semantic);
        c.semantic_weighting =
            SemanticWeighting::RelativeAgreement { full_weight_at: bad, falloff_power: 8, min_projected: 10 };
        assert!(refused(c), "full_weight_at {bad}");
    }
    for bad in [-0.1, 1.5, f64::NAN] {
        let mut c = config(1, Mode::Semantic);
        c.min_confidence = bad;
        assert!(refused(c), "min_confidence {bad}");
    }
}

/// A threshold set between queries, as a caller does for a night query, decides which
/// estimates are reported and changes nothing else; a bad one is refused and kept out.
#[test]
fn the_acceptance_threshold_can_change_between_queries() {
    let tiny = common::tiny();
    let map = tiny.map();
    let mut localizer = Localizer::new(&map, config(1, Mode::Semantic)).unwrap();
    let mut estimated = 0;
    for q in &tiny.queries {
        localizer.set_min_confidence(0.0).unwrap();
        let lenient = localizer.localize(&common::query(q)).unwrap();
        localizer.set_min_confidence(1.0).unwrap();
        let strict = localizer.localize(&common::query(q)).unwrap();
        assert_eq!((lenient.estimate, lenient.confidence), (strict.estimate, strict.confidence));
        if lenient.estimate.is_some() {
            estimated += 1;
            assert!(lenient.success(), "{:?}", lenient.status);
            assert_eq!(strict.success(), lenient.confidence >= 1.0, "reported below the threshold");
        }
        for bad in [-0.5, 1.01, f64::NAN] {
            assert!(localizer.set_min_confidence(bad).is_err(), "{bad}");
        }
        let again = localizer.localize(&common::query(q)).unwrap();
        assert_eq!(again.status, strict.status, "a refused threshold leaves the last one");
    }
    assert!(estimated > 0);
}

#[test]
fn retrieval_mode_returns_the_top_database_pose() {
    let tiny = common::tiny();
    let map = tiny.map();
    let mut localizer = Localizer::new(&map, config(1, Mode::Retrieval)).unwrap();
    for q in &tiny.queries {
        let r = localizer.localize(&common::query(q)).unwrap();
        let top = r.candidates[0].image as usize;
        let local = map.images()[top].pose().unwrap();
        let origin = map.meta().origin();
        let expected = semloc::geometry::Pose::new(local.rotation, local.translation - local.rotation * origin);
        assert_eq!(r.pose, Some(expected));
    }
}

/// The per-query work budgets: a matching budget that covers only part of the candidates
/// matches the top ones in rank order and marks the result degraded; a small RANSAC
/// iteration budget caps every candidate's iterations. Both give bit-identical results at
/// 1 and 2 threads, and the defaults do not touch the tiny world's k = 30 queries.
#[test]
fn work_budgets_are_deterministic_and_cut_by_rank() {
    let tiny = common::tiny();
    let map = tiny.map();
    let q = &tiny.queries[0];
    let features = q.keypoints.len() as u64;
    let mut base = Localizer::new(&map, config(2, Mode::Semantic)).unwrap();
    let full = base.localize(&common::query(q)).unwrap();
    assert!(!full.degraded, "the default budgets leave k = 30 alone");
    // Budget for exactly the first three candidates' pairs.
    let images = map.images();
    let pairs: u64 =
        full.candidates.iter().take(3).map(|c| features * u64::from(images[c.image as usize].obs_count.get())).sum();
    let mut results = Vec::new();
    for threads in [1, 2] {
        let mut c = config(threads, Mode::Semantic);
        c.matching_budget_pairs = pairs;
        c.candidate_ransac_budget = 30; // 10 iterations per matched candidate
        let mut localizer = Localizer::new(&map, c).unwrap();
        let r = localizer.localize(&common::query(q)).unwrap();
        assert!(r.degraded, "skipped candidates mark the result degraded");
        assert_eq!(r.candidates.len(), 30, "every candidate is still reported");
        assert!(r.candidates[3..].iter().all(|c| c.matches == 0 && c.temporary_pose.is_none()));
        assert!(
            r.candidates[..3].iter().zip(&full.candidates).all(|(a, b)| a.matches == b.matches),
            "matched candidates are unchanged"
        );
        results.push(r);
    }
    let key = |l: &semloc::pipeline::Localization| {
        (
            l.pose.map(|p| p.to_wxyz_t().map(f64::to_bits)),
            l.inliers,
            l.candidates.iter().map(|c| (c.matches, c.inliers, c.semantic_score)).collect::<Vec<_>>(),
        )
    };
    assert_eq!(key(&results[0]), key(&results[1]), "1 vs 2 threads under budgets");
    // A zero matching budget still matches the top-ranked candidate.
    let mut c = config(1, Mode::Semantic);
    c.matching_budget_pairs = 0;
    let r = Localizer::new(&map, c).unwrap().localize(&common::query(q)).unwrap();
    assert_eq!(r.candidates[0].matches, full.candidates[0].matches);
    assert!(r.candidates[1..].iter().all(|c| c.matches == 0));
}

/// The paper's pooling (`Pooling::AllMatches`, `localize --pooling all`): every 2D-3D match
/// of every retrieved image reaches the final RANSAC, not only the inliers of the
/// candidates' temporary poses. Duplicates are kept apart here, so the pool is exactly the
/// sum of what the candidates contributed.
#[test]
fn pooling_all_matches_brings_non_inliers_to_the_final_ransac() {
    let tiny = common::tiny();
    let map = tiny.map();
    let with = |pooling: semloc::pipeline::Pooling| {
        let mut c = config(1, Mode::Semantic);
        c.pooling = pooling;
        c.merge_duplicate_matches = false;
        Localizer::new(&map, c).unwrap()
    };
    let mut inliers_only = with(semloc::pipeline::Pooling::TemporaryInliers);
    let mut all = with(semloc::pipeline::Pooling::AllMatches);
    let (mut pooled_inliers, mut pooled_all) = (0u64, 0u64);
    for q in &tiny.queries {
        let a = inliers_only.localize(&common::query(q)).unwrap();
        let b = all.localize(&common::query(q)).unwrap();
        assert_eq!((a.pooled_truncated, b.pooled_truncated), (0, 0), "{}", q.name);
        let matches: u32 = b.candidates.iter().map(|c| c.matches).sum();
        assert_eq!(b.pooled_matches, matches, "{}: every candidate's every match is pooled", q.name);
        assert!(a.pooled_matches <= b.pooled_matches, "{}", q.name);
        pooled_inliers += u64::from(a.pooled_matches);
        pooled_all += u64::from(b.pooled_matches);
    }
    assert!(pooled_all > pooled_inliers, "matches outside the temporary inliers must reach the pool");
}

/// `RansacOptions::adaptive_min_inliers` on the candidates' RANSACs
/// (`localize --candidate-min-inliers`) only cuts the search for poses below the floor: a
/// candidate whose temporary pose is reliable (`min_inliers` or more) drew the same
/// samples, so its pose is the same bit for bit.
#[test]
fn a_floor_on_the_temporary_poses_keeps_the_reliable_ones() {
    let tiny = common::tiny();
    let map = tiny.map();
    let plain = config(1, Mode::Semantic);
    let mut floored = plain.clone();
    floored.candidate_ransac.adaptive_min_inliers = 8;
    let mut plain = Localizer::new(&map, plain).unwrap();
    let mut floored = Localizer::new(&map, floored).unwrap();
    let mut reliable = 0;
    for q in &tiny.queries {
        let a = plain.localize(&common::query(q)).unwrap();
        let b = floored.localize(&common::query(q)).unwrap();
        for (x, y) in a.candidates.iter().zip(&b.candidates) {
            assert_eq!((x.image, x.matches), (y.image, y.matches), "{}: matching is untouched", q.name);
            if y.inliers >= plain.config().min_inliers {
                reliable += 1;
                let bits =
                    |c: &semloc::pipeline::CandidateResult| c.temporary_pose.map(|p| p.to_wxyz_t().map(f64::to_bits));
                assert_eq!((bits(x), x.inliers), (bits(y), y.inliers), "{}: candidate {}", q.name, x.image);
            }
        }
    }
    assert!(reliable > 100, "the tiny world has reliable temporary poses: {reliable}");
}
