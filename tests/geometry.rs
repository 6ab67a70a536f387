//! Integration tests of the geometry core: camera models against pycolmap, P3P, refinement
//! and weighted LO-RANSAC on generated data.

use glam::{DQuat, DVec2, DVec3};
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
            let camera = Camera::new(
                model,
                c["width"].as_u64().unwrap() as u32,
                c["height"].as_u64().unwrap() as u32,
                &params,
            )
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
