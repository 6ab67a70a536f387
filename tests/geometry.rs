//! Integration tests of the geometry core: camera models against pycolmap, P3P, refinement
//! and weighted LO-RANSAC on generated data.

use glam::{DVec2, DVec3};
use semloc::geometry::{Camera, CameraModelId};
use semloc::rng::SplitMix64;

// ---------------------------------------------------------------------------------------
// Camera models

struct FixtureCamera {
    camera: Camera,
    /// `[px, py, nx, ny]`; `nx`/`ny` NaN where pycolmap could not unproject.
    unproject: Vec<[f64; 4]>,
    /// `[X, Y, Z, px, py]`.
    project: Vec<[f64; 5]>,
}

fn load_camera_fixtures() -> Vec<FixtureCamera> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/camera_models.json");
    let text = std::fs::read_to_string(path).expect("camera fixture present");
    let json: serde_json::Value = serde_json::from_str(&text).expect("camera fixture is JSON");
    let num = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    json["cameras"]
        .as_array()
        .expect("cameras array")
        .iter()
        .map(|c| {
            let model = CameraModelId::from_name(c["model"].as_str().unwrap()).unwrap();
            let params: Vec<f64> = c["params"].as_array().unwrap().iter().map(num).collect();
            let camera =
                Camera::new(model, c["width"].as_u64().unwrap() as u32, c["height"].as_u64().unwrap() as u32, &params)
                    .unwrap();
            let rows = |key: &str| -> Vec<Vec<f64>> {
                c[key].as_array().unwrap().iter().map(|r| r.as_array().unwrap().iter().map(num).collect()).collect()
            };
            FixtureCamera {
                camera,
                unproject: rows("unproject").iter().map(|r| [r[0], r[1], r[2], r[3]]).collect(),
                project: rows("project").iter().map(|r| [r[0], r[1], r[2], r[3], r[4]]).collect(),
            }
        })
        .collect()
}

#[test]
fn camera_models_match_pycolmap() {
    let fixtures = load_camera_fixtures();
    assert_eq!(fixtures.len(), 9, "one fixture camera per supported model");
    let mut checked = 0;
    for f in &fixtures {
        let name = f.camera.model.name();
        for row in &f.unproject {
            let got = f.camera.normalized_from_pixel(DVec2::new(row[0], row[1]));
            if row[2].is_nan() {
                assert!(got.is_none(), "{name}: pycolmap failed on {row:?}, we gave {got:?}");
                continue;
            }
            let got = got.unwrap_or_else(|| panic!("{name}: no unprojection of {row:?}"));
            let err = (got - DVec2::new(row[2], row[3])).length();
            assert!(err < 1e-9, "{name}: unproject {row:?} gave {got:?} (error {err:e})");
            checked += 1;
        }
        for row in &f.project {
            let got = f.camera.project(DVec3::new(row[0], row[1], row[2])).unwrap();
            let err = (got - DVec2::new(row[3], row[4])).length();
            assert!(err < 1e-8, "{name}: project {row:?} gave {got:?} (error {err:e} px)");
            checked += 1;
        }
    }
    assert!(checked > 800, "checked {checked} values");
}

#[test]
fn camera_round_trip_over_the_image() {
    // Property: project(unproject(px)) == px within 1e-6 px for pixels all over the image,
    // corners included, for every supported model with realistic distortion.
    let mut rng = SplitMix64::new(11);
    for f in load_camera_fixtures() {
        let cam = f.camera;
        let (w, h) = (cam.width as f64, cam.height as f64);
        let mut pixels: Vec<DVec2> = (0..=20)
            .flat_map(|i| (0..=15).map(move |j| DVec2::new(w * i as f64 / 20.0, h * j as f64 / 15.0)))
            .collect();
        pixels.extend((0..500).map(|_| DVec2::new(rng.next_f64() * w, rng.next_f64() * h)));
        for px in pixels {
            let bearing = cam.unproject(px).unwrap_or_else(|| panic!("{}: unproject {px}", cam.model.name()));
            assert!((bearing.length() - 1.0).abs() < 1e-12);
            let back = cam.project(bearing * 7.5).unwrap();
            assert!((back - px).length() < 1e-6, "{}: {px} -> {back}", cam.model.name());
            let n = cam.normalized_from_pixel(px).unwrap();
            assert!((cam.pixel_from_normalized(n).unwrap() - px).length() < 1e-6);
        }
    }
}

#[test]
fn camera_rejects_bad_points() {
    for f in load_camera_fixtures() {
        let cam = f.camera;
        assert!(cam.project(DVec3::new(0.1, 0.2, -1.0)).is_none(), "behind the camera");
        assert!(cam.project(DVec3::new(0.1, 0.2, 0.0)).is_none(), "on the camera plane");
        assert!(cam.project(DVec3::new(f64::NAN, 0.2, 1.0)).is_none());
        assert!(cam.project(DVec3::new(0.0, 0.0, f64::INFINITY)).is_none());
        assert!(cam.unproject(DVec2::new(f64::NAN, 3.0)).is_none());
        assert!(cam.unproject(DVec2::new(f64::INFINITY, 3.0)).is_none());
        assert!(cam.normalized_from_pixel(DVec2::new(1.0, f64::NEG_INFINITY)).is_none());
    }
    // Far outside a strongly distorted image the undistortion has no solution: an error,
    // not a panic or a NaN.
    let cam = Camera::new(CameraModelId::SimpleRadial, 1000, 1000, &[500.0, 500.0, 500.0, -0.5]).unwrap();
    assert!(cam.normalized_from_pixel(DVec2::new(1e6, 1e6)).is_none());
}

#[test]
fn column_bounds_hold_for_the_cameras_that_have_them() {
    // Every fixture camera (pycolmap's models) that has bounds: a point beyond them, at any
    // row and depth, projects outside the image's columns; one just inside may not.
    let mut rng = SplitMix64::new(21);
    let mut bounded = 0;
    for f in load_camera_fixtures() {
        let cam = f.camera;
        let Some([x_lo, x_hi]) = cam.column_bounds() else { continue };
        bounded += 1;
        assert!(x_lo < 0.0 && x_hi > 0.0, "{cam:?}");
        for _ in 0..2_000 {
            let (y, z) = (rng.normal() * 2.0, 0.1 + 50.0 * rng.next_f64());
            let beyond = 1.0 + 3.0 * rng.next_f64();
            for x in [x_lo * beyond, x_hi * beyond] {
                let Some(px) = cam.project(DVec3::new(x * z, y * z, z)) else { continue };
                assert!(px.x < 0.0 || px.x >= f64::from(cam.width), "{cam:?}: x/z {x} lands at {px}");
            }
        }
    }
    assert!(bounded > 0, "no fixture camera has column bounds");
    let camera = |model, params: &[f64]| Camera::new(model, 640, 480, params).unwrap();
    // Exactly the pinhole's edges.
    let pinhole = camera(CameraModelId::Pinhole, &[400.0, 410.0, 300.0, 250.0]);
    assert_eq!(pinhole.column_bounds(), Some([-300.0 / 400.0, 340.0 / 400.0]));
    // Pincushion keeps them; barrel, tangential and fisheye terms, or a principal point
    // outside the image, have none.
    assert!(camera(CameraModelId::Radial, &[400.0, 320.0, 240.0, 0.1, 0.0]).column_bounds().is_some());
    assert!(camera(CameraModelId::SimpleRadial, &[400.0, 320.0, 240.0, -0.01]).column_bounds().is_none());
    assert!(camera(CameraModelId::Radial, &[400.0, 320.0, 240.0, 0.1, -1e-3]).column_bounds().is_none());
    let opencv = camera(CameraModelId::OpenCv, &[400.0, 400.0, 320.0, 240.0, 0.0, 0.0, 0.0, 0.0]);
    assert!(opencv.column_bounds().is_none());
    assert!(camera(CameraModelId::SimpleRadialFisheye, &[400.0, 320.0, 240.0, 0.0]).column_bounds().is_none());
    assert!(camera(CameraModelId::SimplePinhole, &[400.0, 640.0, 240.0]).column_bounds().is_none());
    assert!(camera(CameraModelId::SimplePinhole, &[400.0, -1.0, 240.0]).column_bounds().is_none());
}

// ---------------------------------------------------------------------------------------
// P3P, refinement and RANSAC on generated problems

use semloc::geometry::refine::{RefineOptions, apply_update};
use semloc::geometry::{CauchyLoss, Pose, TrivialLoss, p3p, refine_pose};
use semloc::ransac::{AbsolutePoseRansac, RansacError, RansacOptions, StopReason};

#[path = "support/pnp_problem.rs"]
mod pnp_problem;
use pnp_problem::{FOCAL_PX, Problem, make_problem};

fn mean_reprojection_px(pose: &Pose, p: &Problem) -> f64 {
    let mut sum = 0.0;
    let mut count = 0;
    for i in (0..p.is_inlier.len()).filter(|&i| p.is_inlier[i]) {
        let c = pose.transform(p.world_points[i]);
        sum += (DVec2::new(c.x / c.z, c.y / c.z) - p.image_points[i]).length() * FOCAL_PX;
        count += 1;
    }
    sum / count as f64
}

#[test]
fn p3p_recovers_pose_on_many_configurations() {
    let mut found = 0;
    let trials = 3000;
    for t in 0..trials {
        let p = make_problem(3, 0.0, 0.0, 1000 + t);
        let bearings = [0, 1, 2].map(|i| DVec3::new(p.image_points[i].x, p.image_points[i].y, 1.0).normalize());
        let world = [p.world_points[0], p.world_points[1], p.world_points[2]];
        let sols = p3p(&bearings, &world);
        if sols.iter().any(|s| s.rotation_error_deg(&p.truth) < 1e-5 && s.position_error(&p.truth) < 1e-5) {
            found += 1;
        }
    }
    assert!(found >= trials * 998 / 1000, "recovered {found} of {trials}");
}

#[test]
fn refinement_lowers_reprojection_error() {
    let p = make_problem(300, 0.0, 1.0, 7);
    let start = apply_update(&p.truth, &[0.01, -0.008, 0.005, 0.3, -0.2, 0.4]);
    let before = mean_reprojection_px(&start, &p);
    let (refined, summary) =
        refine_pose(&start, &p.image_points, &p.world_points, None, &TrivialLoss, &RefineOptions::default());
    let after = mean_reprojection_px(&refined, &p);
    assert!(summary.final_cost < summary.initial_cost);
    assert!(after < 0.2 * before && after < 1.5, "{before} px -> {after} px");
    assert!(refined.position_error(&p.truth) < 0.5 && refined.rotation_error_deg(&p.truth) < 0.2);
    // Weighted, robust variant on data with outliers still improves on the truth's cost.
    let q = make_problem(300, 0.3, 1.0, 8);
    let weights = vec![2.0; 300];
    let loss = CauchyLoss::new(3.0 / FOCAL_PX);
    let start = apply_update(&q.truth, &[0.005, 0.0, -0.004, 0.1, 0.1, -0.2]);
    let (refined, summary) =
        refine_pose(&start, &q.image_points, &q.world_points, Some(&weights), &loss, &RefineOptions::default());
    assert!(summary.final_cost < summary.initial_cost);
    assert!(mean_reprojection_px(&refined, &q) < mean_reprojection_px(&start, &q));
}

#[test]
fn ransac_recovers_pose_at_90_percent_outliers() {
    let p = make_problem(1000, 0.9, 1.0, 42);
    let mut ransac = AbsolutePoseRansac::with_capacity(1000);
    let opts = RansacOptions::default().max_error_px(6.0).seed(1);
    let est = ransac.estimate(&p.image_points, &p.world_points, None, FOCAL_PX, &opts).unwrap();
    assert!(est.pose.position_error(&p.truth) < 0.5, "{:?}", est.stats);
    assert!(est.pose.rotation_error_deg(&p.truth) < 0.5);
    let true_inliers = p.is_inlier.iter().filter(|b| **b).count() as u32;
    assert!(
        est.stats.num_inliers >= true_inliers * 95 / 100 && est.stats.num_inliers <= true_inliers + 10,
        "{:?}",
        est.stats
    );
    assert_eq!(ransac.inliers().len(), 1000);
    assert_eq!(ransac.inliers().iter().filter(|b| **b).count() as u32, est.stats.num_inliers);
    assert!(est.stats.lo_runs >= 1);
    eprintln!("90% outliers: {:?}", est.stats);
}

#[test]
fn ransac_at_low_outlier_ratio_stops_early() {
    let p = make_problem(4000, 0.25, 1.0, 3);
    let mut ransac = AbsolutePoseRansac::with_capacity(4000);
    let est = ransac.estimate(&p.image_points, &p.world_points, None, FOCAL_PX, &RansacOptions::default()).unwrap();
    assert_eq!(est.stats.stopped_by, StopReason::Converged);
    assert!(est.stats.iterations < 100, "{:?}", est.stats);
    assert!(est.pose.position_error(&p.truth) < 0.2 && est.pose.rotation_error_deg(&p.truth) < 0.1);
}

#[test]
fn weights_matter_at_a_tiny_iteration_budget() {
    // 95 % outliers and 15 samples: uniform sampling draws an all-inlier sample with
    // probability about 1 - (1 - 0.05^3)^15 = 0.2 %; with the correct matches weighted 100x
    // the weighted inlier ratio is 0.84 and nearly every sample is good.
    let n = 1000;
    let opts = RansacOptions::default().max_error_px(6.0).min_iterations(1).max_iterations(15);
    let mut ransac = AbsolutePoseRansac::with_capacity(n);
    let mut uniform_ok = 0;
    let mut weighted_ok = 0;
    let trials = 10;
    for t in 0..trials {
        let p = make_problem(n, 0.95, 1.0, 500 + t);
        let good = |e: &Result<semloc::ransac::PoseEstimate, RansacError>| {
            e.as_ref().is_ok_and(|e| e.pose.position_error(&p.truth) < 1.0 && e.pose.rotation_error_deg(&p.truth) < 1.0)
        };
        let opts = opts.seed(t);
        if good(&ransac.estimate(&p.image_points, &p.world_points, None, FOCAL_PX, &opts)) {
            uniform_ok += 1;
        }
        let weights: Vec<f64> = p.is_inlier.iter().map(|&b| if b { 100.0 } else { 1.0 }).collect();
        let weighted = ransac.estimate(&p.image_points, &p.world_points, Some(&weights), FOCAL_PX, &opts);
        if good(&weighted) {
            weighted_ok += 1;
            assert!(weighted.unwrap().stats.weighted_inlier_ratio > 0.8);
        }
    }
    assert_eq!(weighted_ok, trials, "weighted sampling must always succeed");
    assert!(uniform_ok <= 1, "uniform sampling succeeded {uniform_ok} of {trials} times");
}

#[test]
fn weighted_scoring_lets_the_weights_pick_between_two_consistent_poses() {
    // Two places explain the matches: 300 correspondences agree with pose A, 500 with
    // pose B (an aliased copy seen by more retrieved images). With A's matches weighted
    // 3x, sampling alone still lets B win on the inlier count; weighted scoring picks A.
    let a = make_problem(300, 0.0, 0.5, 900);
    let b = make_problem(500, 0.0, 0.5, 901);
    let image_points: Vec<DVec2> = a.image_points.iter().chain(&b.image_points).copied().collect();
    let world_points: Vec<DVec3> = a.world_points.iter().chain(&b.world_points).copied().collect();
    let weights: Vec<f64> = (0..800).map(|i| if i < 300 { 3.0 } else { 1.0 }).collect();
    let mut ransac = AbsolutePoseRansac::with_capacity(800);
    let at = |e: &semloc::ransac::PoseEstimate, truth: &Pose| e.pose.position_error(truth) < 0.1;
    for seed in 0..5 {
        let opts = RansacOptions::default().max_error_px(4.0).seed(seed).min_iterations(200);
        let sampled = ransac.estimate(&image_points, &world_points, Some(&weights), FOCAL_PX, &opts).unwrap();
        assert!(at(&sampled, &b.truth), "seed {seed}: unweighted scoring keeps the larger consensus");
        let scored = ransac
            .estimate(&image_points, &world_points, Some(&weights), FOCAL_PX, &opts.weighted_scoring(true))
            .unwrap();
        assert!(at(&scored, &a.truth), "seed {seed}: weighted scoring follows the weights");
        assert_eq!(scored.stats.num_inliers, 300);
        // Without weights the option changes nothing.
        let plain = ransac.estimate(&image_points, &world_points, None, FOCAL_PX, &opts).unwrap();
        let plain_flag =
            ransac.estimate(&image_points, &world_points, None, FOCAL_PX, &opts.weighted_scoring(true)).unwrap();
        assert_eq!(plain.pose, plain_flag.pose);
    }
}

#[test]
fn ransac_is_deterministic() {
    let p = make_problem(1000, 0.5, 1.0, 9);
    let weights: Vec<f64> = (0..1000).map(|i| 1.0 + (i % 7) as f64).collect();
    let opts = RansacOptions::default().seed(77);
    let a = AbsolutePoseRansac::with_capacity(1000)
        .estimate(&p.image_points, &p.world_points, Some(&weights), FOCAL_PX, &opts)
        .unwrap();
    let mut ransac = AbsolutePoseRansac::with_capacity(2000);
    // A previous call with other data must not influence the next one.
    let q = make_problem(1500, 0.2, 1.0, 10);
    ransac.estimate(&q.image_points, &q.world_points, None, FOCAL_PX, &opts).unwrap();
    let b = ransac.estimate(&p.image_points, &p.world_points, Some(&weights), FOCAL_PX, &opts).unwrap();
    let bits = |e: &semloc::ransac::PoseEstimate| e.pose.to_wxyz_t().map(f64::to_bits);
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.stats, b.stats);
    let c = ransac.estimate(&p.image_points, &p.world_points, Some(&weights), FOCAL_PX, &opts.seed(78)).unwrap();
    // Another seed takes another path to the same pose.
    assert!(c.pose.position_error(&p.truth) < 0.5);
}

#[test]
fn ransac_bad_inputs_give_errors_not_panics() {
    let mut ransac = AbsolutePoseRansac::with_capacity(100);
    let opts = RansacOptions::default();
    let p = make_problem(50, 0.2, 1.0, 11);
    let (img, wld) = (&p.image_points[..], &p.world_points[..]);
    assert_eq!(ransac.estimate(&img[..2], &wld[..2], None, FOCAL_PX, &opts), Err(RansacError::TooFewCorrespondences));
    assert!(matches!(ransac.estimate(img, &wld[..49], None, FOCAL_PX, &opts), Err(RansacError::InvalidInput(_))));
    assert!(matches!(ransac.estimate(img, wld, Some(&[1.0; 3]), FOCAL_PX, &opts), Err(RansacError::InvalidInput(_))));
    assert!(matches!(ransac.estimate(img, wld, None, f64::NAN, &opts), Err(RansacError::InvalidInput(_))));
    assert!(matches!(ransac.estimate(img, wld, None, 0.0, &opts), Err(RansacError::InvalidInput(_))));
    assert!(matches!(
        ransac.estimate(img, wld, None, FOCAL_PX, &opts.max_error_px(-1.0)),
        Err(RansacError::InvalidInput(_))
    ));
    let big = make_problem(101, 0.2, 1.0, 12);
    assert_eq!(
        ransac.estimate(&big.image_points, &big.world_points, None, FOCAL_PX, &opts),
        Err(RansacError::CapacityExceeded)
    );
    assert!(ransac.inliers().is_empty());

    // All NaN / infinite.
    let nan_img = vec![DVec2::NAN; 50];
    assert_eq!(ransac.estimate(&nan_img, wld, None, FOCAL_PX, &opts), Err(RansacError::NoModel));
    let inf_wld = vec![DVec3::INFINITY; 50];
    assert_eq!(ransac.estimate(img, &inf_wld, None, FOCAL_PX, &opts), Err(RansacError::NoModel));
    // Duplicated correspondences: every sample is degenerate.
    let dup_img = vec![img[0]; 50];
    let dup_wld = vec![wld[0]; 50];
    assert_eq!(
        ransac.estimate(&dup_img, &dup_wld, None, FOCAL_PX, &opts.max_iterations(200)),
        Err(RansacError::NoModel)
    );
    // Collinear world points.
    let line_wld: Vec<DVec3> = (0..50).map(|i| DVec3::new(i as f64, 2.0 * i as f64, 5.0)).collect();
    let line = ransac.estimate(img, &line_wld, None, FOCAL_PX, &opts.max_iterations(200));
    assert!(line.is_err() || line.unwrap().pose.is_finite());
    // Some bad entries among good ones, and pathological weights: still the right pose.
    let mut img2 = p.image_points.clone();
    let mut wld2 = p.world_points.clone();
    img2[3] = DVec2::new(f64::NAN, 0.0);
    wld2[4] = DVec3::new(0.0, f64::INFINITY, 0.0);
    img2[5] = img2[6];
    wld2[5] = wld2[6];
    let weights: Vec<f64> = (0..50)
        .map(|i| match i % 4 {
            0 => f64::NAN,
            1 => -1.0,
            2 => 0.0,
            _ => f64::INFINITY,
        })
        .collect();
    let est = ransac.estimate(&img2, &wld2, Some(&weights), FOCAL_PX, &opts).unwrap();
    assert!(est.pose.position_error(&p.truth) < 0.5);
    assert!(!ransac.inliers()[3] && !ransac.inliers()[4]);
    // A deadline in the past stops sampling at once: no model (nothing was tried).
    let past = std::time::Instant::now();
    assert_eq!(ransac.estimate(img, wld, None, FOCAL_PX, &opts.deadline(Some(past))), Err(RansacError::NoModel));
}
