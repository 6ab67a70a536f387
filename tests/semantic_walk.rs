//! The semantic score's walk over the map (`visit_visible_points`) skips grid cells that
//! lie wholly outside the view: behind the camera, or beyond its image's left or right
//! edge. These tests hold it to the plain walk, which tests every point of every cell near
//! the camera: the same points visited in the same order, the same count of tested points,
//! and the same budget cut, for cameras looking in every direction on the tiny world, with
//! and without distortion.

mod common;

use std::f64::consts::{FRAC_PI_2, PI};

use glam::{DQuat, DVec3, Mat3, Vec3};
use semloc::geometry::{Camera, CameraModelId, Pose};
use semloc::map::layout::{MapMeta, PointRecord};
use semloc::map::{Map, MappedFile};
use semloc::rng::SplitMix64;
use semloc::semantics::{LabelView, passes_eq1, visit_visible_points};
use zerocopy::little_endian::U32;

/// What one walk saw: every visit `(pixel bits, map label, query label)`, the points
/// tested and whether the budget cut it.
#[derive(Debug, PartialEq)]
struct Walk {
    visits: Vec<([u64; 2], u8, u8)>,
    tested: u32,
    truncated: bool,
}

/// What every walk of a test reads: the map's sections, the camera, the query's labels and
/// the scoring radius.
struct Scene<'a> {
    meta: &'a MapMeta,
    points: &'a [PointRecord],
    cells: &'a [U32],
    camera: &'a Camera,
    labels: LabelView<'a>,
    radius: f32,
}

fn culled_walk(scene: &Scene<'_>, pose: &Pose, budget: usize) -> Walk {
    let Scene { meta, points, cells, camera, labels, radius } = scene;
    let mut visits = Vec::new();
    let (tested, truncated) =
        visit_visible_points(meta, points, cells, pose, camera, labels, *radius, budget, |px, map_label, seen| {
            visits.push(([px.x.to_bits(), px.y.to_bits()], map_label, seen))
        });
    Walk { visits, tested, truncated }
}

/// The walk without the cull: every point of every cell of the square around the camera,
/// rows nearest the camera first, as `visit_visible_points` documents it.
fn plain_walk(scene: &Scene<'_>, pose: &Pose, budget: usize) -> Walk {
    let &Scene { meta, points, cells, camera, ref labels, radius } = scene;
    let mut walk = Walk { visits: Vec::new(), tested: 0, truncated: false };
    let centre = pose.center().as_vec3();
    let (nu, nv) = (meta.grid_nu.get() as i64, meta.grid_nv.get() as i64);
    let cell = meta.grid_cell_size.get();
    let axis = |a: [zerocopy::little_endian::F32; 3]| Vec3::from_array(a.map(|v| v.get()));
    let (u, v) = (
        centre.dot(axis(meta.grid_axis_u)) - meta.grid_origin_uv[0].get(),
        centre.dot(axis(meta.grid_axis_v)) - meta.grid_origin_uv[1].get(),
    );
    let clamp = |x: f32, n: i64| ((x / cell).floor() as i64).clamp(0, n - 1);
    let (u0, u1) = (clamp(u - radius, nu), clamp(u + radius, nu));
    let (v0, v1) = (clamp(v - radius, nv), clamp(v + radius, nv));
    let rotation = Mat3::from_quat(pose.rotation.as_quat());
    let translation = pose.translation.as_vec3();
    let centre_row = clamp(v, nv);
    for k in 0..(v1 - v0 + 1) * 2 + 1 {
        let offset = (k + 1) / 2;
        let iv = if k % 2 == 1 { centre_row - offset } else { centre_row + offset };
        if iv < v0 || iv > v1 {
            continue;
        }
        let start = cells[(iv * nu + u0) as usize].get() as usize;
        let end = cells[(iv * nu + u1 + 1) as usize].get() as usize;
        for p in &points[start..end] {
            if walk.tested as usize >= budget {
                walk.truncated = true;
                return walk;
            }
            walk.tested += 1;
            if p.label == 255
                || !passes_eq1(p.position(), p.view_dir(), p.d_min.get(), p.d_max.get(), p.theta.get(), centre)
            {
                continue;
            }
            let x_cam = rotation * p.position() + translation;
            if !(x_cam.z > 0.0) {
                continue;
            }
            let Some(px) = camera.project(x_cam.as_dvec3()) else { continue };
            if !(px.x >= 0.0 && px.y >= 0.0 && px.x < camera.width as f64 && px.y < camera.height as f64) {
                continue;
            }
            let seen = labels.sample(px.x, px.y, camera.width, camera.height);
            if seen != 255 {
                walk.visits.push(([px.x.to_bits(), px.y.to_bits()], p.label, seen));
            }
        }
    }
    walk
}

/// A unit vector uniform on the sphere.
fn random_direction(rng: &mut SplitMix64) -> DVec3 {
    loop {
        let v = DVec3::new(rng.next_f64() * 2.0 - 1.0, rng.next_f64() * 2.0 - 1.0, rng.next_f64() * 2.0 - 1.0);
        if v.length_squared() > 1e-4 && v.length_squared() <= 1.0 {
            return v.normalize();
        }
    }
}

/// The database camera `pose` itself, turned about its vertical axis by quarter turns, and
/// `random` random orientations (looking up, down, backwards), all at its centre.
fn turned_poses(pose: &Pose, random: usize, rng: &mut SplitMix64) -> Vec<Pose> {
    let mut rotations = vec![pose.rotation];
    for quarter in 1..4 {
        rotations.push(DQuat::from_rotation_y(f64::from(quarter) * FRAC_PI_2) * pose.rotation);
    }
    for _ in 0..random {
        rotations.push(DQuat::from_axis_angle(random_direction(rng), rng.next_f64() * PI));
    }
    let centre = pose.center();
    rotations.into_iter().map(|rotation| Pose::new(rotation, -(rotation * centre))).collect()
}

/// Runs `test` on the tiny world's map, with the camera and labels of its first query
/// that has labels, at the map's largest `d_max` as the radius.
fn on_the_tiny_world(test: impl FnOnce(&Scene<'_>, &Map<MappedFile>)) {
    let tiny = common::tiny();
    let map = tiny.map();
    let query = tiny.queries.iter().find(|q| q.labels.is_some()).expect("a query with labels");
    let label_image = query.labels.as_ref().expect("labels");
    let scene = Scene {
        meta: map.meta(),
        points: map.points(),
        cells: map.grid_cells(),
        camera: &query.camera,
        labels: LabelView::new(label_image.width, label_image.height, &label_image.data).expect("label view"),
        radius: map.meta().max_d_max.get(),
    };
    test(&scene, &map);
}

/// The query's camera and variants that move the image's left and right edges, each
/// with whether [`Camera::column_bounds`] bounds it: a narrow pinhole with its principal
/// point off centre, pincushion distortion (bounded), barrel distortion and tangential
/// terms (not bounded: the walk culls only what lies behind them).
fn cameras(query: &Camera) -> Vec<(Camera, bool)> {
    let (w, h) = (query.width, query.height);
    let (wf, hf) = (f64::from(w), f64::from(h));
    let f = query.focal_xy()[0];
    let camera = |model, params: &[f64]| Camera::new(model, w, h, params).expect("camera");
    vec![
        (*query, query.column_bounds().is_some()),
        (camera(CameraModelId::Pinhole, &[2.5 * f, 2.0 * f, 0.3 * wf, 0.6 * hf]), true),
        (camera(CameraModelId::SimpleRadial, &[0.6 * f, 0.5 * wf, 0.5 * hf, 0.4]), true),
        (camera(CameraModelId::Radial, &[0.8 * f, 0.7 * wf, 0.5 * hf, 0.1, 0.05]), true),
        (camera(CameraModelId::SimpleRadial, &[0.6 * f, 0.5 * wf, 0.5 * hf, -0.2]), false),
        (camera(CameraModelId::OpenCv, &[f, f, 0.5 * wf, 0.5 * hf, 0.01, 0.0, 0.001, 0.0]), false),
    ]
}

#[test]
fn the_culled_walk_visits_what_the_plain_walk_visits_for_every_camera() {
    on_the_tiny_world(|scene, map| {
        let mut rng = SplitMix64::for_stream(11, 0);
        for (camera, bounded) in cameras(scene.camera) {
            assert_eq!(camera.column_bounds().is_some(), bounded, "{camera:?}");
            let scene = Scene { camera: &camera, ..*scene };
            let mut visited = 0;
            for image in map.images().iter().step_by(5) {
                for turned in turned_poses(&image.pose().expect("database pose"), 1, &mut rng) {
                    for budget in [usize::MAX, 1_000] {
                        let culled = culled_walk(&scene, &turned, budget);
                        assert_eq!(culled, plain_walk(&scene, &turned, budget), "{camera:?}, {turned:?}, {budget}");
                        visited += culled.visits.len();
                    }
                }
            }
            assert!(visited > 100, "{camera:?}: the walks visited {visited} points");
        }
    });
}

#[test]
fn the_culled_walk_visits_what_the_plain_walk_visits_in_every_direction() {
    on_the_tiny_world(|scene, map| {
        let mut rng = SplitMix64::for_stream(7, 0);
        let (mut poses, mut visited, mut cut) = (0, 0, 0);
        for image in map.images().iter().step_by(3) {
            for turned in turned_poses(&image.pose().expect("database pose"), 4, &mut rng) {
                for budget in [usize::MAX, 30_000, 1_000, 97] {
                    let culled = culled_walk(scene, &turned, budget);
                    assert_eq!(culled, plain_walk(scene, &turned, budget), "pose {turned:?}, budget {budget}");
                    visited += culled.visits.len();
                    cut += usize::from(culled.truncated);
                }
                poses += 1;
            }
        }
        assert!(poses >= 50, "{poses} poses");
        assert!(visited > 1_000 && cut > 0, "the walks visited {visited} points, {cut} cut by the budget");
    });
}

#[test]
fn the_walk_still_reads_labels_where_it_culls_nothing() {
    // A camera looking straight down from above the map's points: no cell lies wholly
    // behind it, so both walks test every point of the square.
    on_the_tiny_world(|scene, map| {
        let up = Vec3::from_array(scene.meta.up.map(|v| v.get())).as_dvec3();
        let points = map.points();
        let mean = points.iter().map(|p| p.position().as_dvec3()).sum::<DVec3>() / points.len() as f64;
        let centre = mean + up * 20.0;
        // The camera's optical axis along -up.
        let rotation = DQuat::from_rotation_arc(-up, DVec3::Z);
        let pose = Pose::new(rotation, -(rotation * centre));
        let culled = culled_walk(scene, &pose, usize::MAX);
        assert_eq!(culled, plain_walk(scene, &pose, usize::MAX));
        assert!(culled.tested > 0);
    });
}
