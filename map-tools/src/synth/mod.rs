//! The generated RobotCar-Seasons-like world (`map-tools synth`).
//!
//! A car drives a route through a grid of city blocks; a forward camera takes a database
//! image every 1.5-2 m; query drives under the nine RobotCar Seasons conditions follow
//! parts of the route in another lane. Everything is written in the formats real users
//! bring (COLMAP model and database, label PNGs, npy global descriptors, hloc text
//! files), so the real import and localization path runs end to end on it. The model of
//! the world is documented in `docs/synthetic-world.md`.
//!
//! - [`scene`]: boxes, cylinders, the ground plane, a uniform grid and ray casting.
//! - [`world`]: blocks, facades (with aliased store fronts in three settings), walls,
//!   furniture, trees, cars, people, landmarks (lit ones included).
//! - [`trajectory`]: the route and the database and query drives.
//! - [`conditions`]: the table of what each capture condition changes.
//! - [`features`]: detection, keypoints, descriptors.
//! - [`labels`]: label rendering and segmentation errors.
//! - [`global`]: global descriptors.
//! - [`overview`]: the top-down picture.
//!
//! The same seed gives byte-identical files (all randomness is `SplitMix64` streams
//! keyed by what they decide, never by thread).

pub mod conditions;
pub mod descriptors;
pub mod features;
pub mod global;
pub mod labels;
pub mod layout;
pub mod overview;
pub mod priors;
pub mod scene;
pub mod trajectory;
pub mod world;

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use glam::DVec3;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use semloc::geometry::{Camera, CameraModelId, Pose};
use semloc::rng::SplitMix64;
use semloc::semantics::classes::CLASS_COLORS;

use crate::dataset::DatasetPaths;
use crate::export;
use crate::model::{
    CameraDef, DescriptorData, GlobalDescriptors, ImageDef, Point2DDef, Point3DDef, QueryDef, Reconstruction,
    TrackElement,
};

use conditions::{CONDITIONS, Condition, REFERENCE};
pub use descriptors::DescriptorModel;
use features::{DESCRIPTOR_DIM, Keypoint, Source, View};
use trajectory::{CameraPlacement, DriveConfig, RoutePath};
use world::{LandmarkGrid, SET_DATABASE, SET_QUERY_BASE, World, WorldConfig, mix};

/// World size presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Size {
    /// Unit tests: one block loop, ~150 database images, two conditions.
    Tiny,
    /// The demo: 2 x 2 blocks, ~650 database images, all nine conditions.
    Small,
    /// Studies: 4 x 4 blocks, ~2,500 database images, all nine conditions, 40 queries each.
    Medium,
    /// Benchmarks: 10 x 10 blocks, > 10,000 database images, > 1,000,000 points.
    City,
}

/// Everything that determines a generated dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthConfig {
    /// Seed of every random stream.
    pub seed: u64,
    /// World layout.
    pub world: WorldConfig,
    /// Trajectories.
    pub drive: DriveConfig,
    /// Whether the route also drives the column serpentine (else one closed loop).
    pub columns_route: bool,
    /// Query conditions (indices into [`CONDITIONS`]).
    pub conditions: Vec<usize>,
    /// Image size in pixels.
    pub image_size: [u32; 2],
    /// Focal length in pixels.
    pub focal: f64,
    /// SIMPLE_RADIAL distortion coefficient `k` (0 until the geometry core distorts).
    pub radial_k: f64,
    /// Label images are `image_size / label_scale`.
    pub label_scale: u32,
    /// Global descriptor dimension.
    pub global_dim: usize,
    /// How the local descriptors are distributed.
    pub descriptors: DescriptorModel,
    /// Standard deviation of the SfM points' triangulation noise, metres.
    pub point_noise: f64,
    /// Worker threads (0: all cores).
    pub threads: usize,
    /// Show progress bars.
    pub progress: bool,
}

impl SynthConfig {
    /// The preset of `size`.
    pub fn preset(size: Size, seed: u64) -> Self {
        // Tiny halves the facade density to stay fast in the dev profile (unit tests).
        let (bx, by, columns, spacing, conditions, per_condition, label_scale, aliases, facade_density) = match size {
            Size::Tiny => (1, 1, false, 2.0, vec![2, 7], 12, 4, (2, 3), 2.0),
            Size::Small => (2, 2, true, 1.6, (0..9).collect(), 20, 4, (3, 5), 4.0),
            Size::Medium => (4, 4, true, 1.6, (0..9).collect(), 40, 4, (10, 5), 4.5),
            Size::City => (10, 10, true, 1.6, (0..9).collect(), 150, 8, (40, 5), 5.5),
        };
        SynthConfig {
            seed,
            world: WorldConfig {
                route_blocks_x: bx,
                route_blocks_y: by,
                block_size: 60.0,
                road_half_width: 6.0,
                sidewalk_width: 2.5,
                park_fraction: 0.3,
                facade_density,
                alias_groups: aliases.0,
                alias_copies: aliases.1,
                alias_size: [20.0, 8.0],
                alias_density: 1.0,
            },
            drive: DriveConfig {
                db_spacing: spacing,
                db_lane_offset: 2.0,
                camera_height: 1.6,
                queries_per_condition: per_condition,
                queries_per_segment: 5,
                query_spacing: [3.0, 8.0],
                query_lateral: [1.0, 4.0],
                query_yaw_deg: 4.0,
            },
            columns_route: columns,
            conditions,
            image_size: [1024, 768],
            focal: 720.0,
            radial_k: 0.0,
            label_scale,
            global_dim: 256,
            descriptors: DescriptorModel::Isotropic,
            point_noise: 0.02,
            threads: 0,
            progress: false,
        }
    }

    /// The database and query camera.
    pub fn camera(&self) -> Result<Camera> {
        let [w, h] = self.image_size;
        Camera::new(
            CameraModelId::SimpleRadial,
            w,
            h,
            &[self.focal, f64::from(w) / 2.0, f64::from(h) / 2.0, self.radial_k],
        )
        .context("synth camera")
    }
}

/// A query: its name, condition and true pose.
#[derive(Clone, Debug)]
pub struct QueryRecord {
    /// `query/<condition>/NNNNNN.jpg`.
    pub name: String,
    /// Index into [`CONDITIONS`].
    pub condition: usize,
    /// Where the camera was.
    pub placement: CameraPlacement,
    /// World-to-camera pose (ground truth).
    pub pose: Pose,
}

/// A generated dataset in memory (written by [`write_dataset`]).
pub struct SynthDataset {
    /// Its configuration.
    pub config: SynthConfig,
    /// The world.
    pub world: World,
    /// The camera of all images.
    pub camera: Camera,
    /// The route centre line.
    pub route: RoutePath,
    /// Database camera placements (image id = index + 1).
    pub db: Vec<CameraPlacement>,
    /// Keypoints of each database image.
    pub db_keypoints: Vec<Vec<Keypoint>>,
    /// Queries, in condition order.
    pub queries: Vec<QueryRecord>,
    /// Keypoints of each query.
    pub query_keypoints: Vec<Vec<Keypoint>>,
    /// The SfM model of the database images.
    pub reconstruction: Reconstruction,
}

/// Counts and times of a run.
#[derive(Clone, Debug)]
pub struct Summary {
    /// Database images.
    pub db_images: usize,
    /// SfM points.
    pub points: usize,
    /// Observations (track elements) in the SfM model.
    pub observations: usize,
    /// Landmarks in the world (all sets).
    pub landmarks: usize,
    /// Mean keypoints per database image.
    pub mean_db_keypoints: f64,
    /// Queries per condition name.
    pub queries_per_condition: Vec<(&'static str, usize)>,
    /// Route length in metres.
    pub route_length: f64,
    /// Seconds spent generating.
    pub generate_secs: f64,
    /// Seconds spent writing.
    pub write_secs: f64,
}

fn db_name(k: usize) -> String {
    format!("db/{k:06}.jpg")
}

fn db_stream(seed: u64, k: usize) -> u64 {
    mix(seed, 0x1000_0000 + k as u64)
}

fn query_stream(seed: u64, k: usize) -> u64 {
    mix(seed, 0x2000_0000 + k as u64)
}

fn bar(progress: bool, len: usize, what: &str) -> ProgressBar {
    if !progress {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len as u64);
    if let Ok(style) = ProgressStyle::with_template("{msg:>14} [{bar:40}] {pos}/{len} {elapsed_precise}") {
        pb.set_style(style.progress_chars("=> "));
    }
    pb.set_message(what.to_string());
    pb
}

fn thread_pool(threads: usize) -> Result<rayon::ThreadPool> {
    let mut builder = rayon::ThreadPoolBuilder::new();
    if threads > 0 {
        builder = builder.num_threads(threads);
    }
    builder.build().context("building the synth thread pool")
}

/// Generates the world, trajectories, observations and the SfM model.
pub fn generate(config: &SynthConfig) -> Result<SynthDataset> {
    let pool = thread_pool(config.threads)?;
    pool.install(|| generate_inner(config))
}

fn generate_inner(config: &SynthConfig) -> Result<SynthDataset> {
    let camera = config.camera()?;
    let seed = config.seed;
    let nodes = trajectory::route_nodes(
        config.world.route_blocks_x as i32,
        config.world.route_blocks_y as i32,
        config.columns_route,
    );
    let edges = trajectory::route_edges(&nodes);
    let sets = u8::try_from(SET_QUERY_BASE as usize + CONDITIONS.len()).context("landmark sets")?;
    let world = world::build_world(&config.world, seed, &edges, sets);
    let route = RoutePath::new(&nodes, config.world.pitch(), 7.0);
    let grid = LandmarkGrid::new(&world.landmarks, 8.0);

    let db = trajectory::database_drive(&route, &config.drive, seed);
    let db_scene = world.scene(SET_DATABASE);
    let pb = bar(config.progress, db.len(), "db features");
    let db_keypoints: Vec<Vec<Keypoint>> = db
        .par_iter()
        .enumerate()
        .map(|(k, placement)| {
            let view = View {
                camera: &camera,
                pose: placement.pose(),
                set: SET_DATABASE,
                cond: &REFERENCE,
                stream: db_stream(seed, k),
                max_keypoint_noise: 0.5,
            };
            let kps = features::observe(&world.landmarks, &grid, &db_scene, &view);
            pb.inc(1);
            kps
        })
        .collect();
    pb.finish_and_clear();

    let mut queries = Vec::new();
    for &c in &config.conditions {
        let cond = CONDITIONS.get(c).context("condition index")?;
        for (k, placement) in trajectory::query_drive(&route, &config.drive, seed, c as u64).into_iter().enumerate() {
            queries.push(QueryRecord {
                name: format!("query/{}/{k:06}.jpg", cond.name),
                condition: c,
                placement,
                pose: placement.pose(),
            });
        }
    }
    let query_scenes: Vec<_> =
        CONDITIONS.iter().enumerate().map(|(c, _)| world.scene(SET_QUERY_BASE + c as u8)).collect();
    let pb = bar(config.progress, queries.len(), "query features");
    let query_keypoints: Vec<Vec<Keypoint>> = queries
        .par_iter()
        .enumerate()
        .map(|(k, q)| {
            let view = View {
                camera: &camera,
                pose: q.pose,
                set: SET_QUERY_BASE + q.condition as u8,
                cond: &CONDITIONS[q.condition],
                stream: query_stream(seed, k),
                max_keypoint_noise: 3.0,
            };
            let kps = features::observe(&world.landmarks, &grid, &query_scenes[q.condition], &view);
            pb.inc(1);
            kps
        })
        .collect();
    pb.finish_and_clear();

    let reconstruction = build_reconstruction(config, &world, &camera, &db, &db_keypoints);
    Ok(SynthDataset {
        config: config.clone(),
        world,
        camera,
        route,
        db,
        db_keypoints,
        queries,
        query_keypoints,
        reconstruction,
    })
}

/// The SfM model: every landmark seen by at least two database images becomes a point
/// (with triangulation noise bounded so it reprojects within 2 px everywhere).
fn build_reconstruction(
    config: &SynthConfig,
    world: &World,
    camera: &Camera,
    db: &[CameraPlacement],
    db_keypoints: &[Vec<Keypoint>],
) -> Reconstruction {
    let mut tracks: BTreeMap<u32, Vec<TrackElement>> = BTreeMap::new();
    for (k, kps) in db_keypoints.iter().enumerate() {
        for (idx, kp) in kps.iter().enumerate() {
            if let Source::Landmark(l) = kp.source {
                tracks.entry(l).or_default().push(TrackElement { image_id: k as u32 + 1, point2d_idx: idx as u32 });
            }
        }
    }
    tracks.retain(|_, t| t.len() >= 2);
    let poses: Vec<Pose> = db.iter().map(|p| p.pose()).collect();
    let ids: BTreeMap<u32, u64> = tracks.keys().enumerate().map(|(i, &l)| (l, i as u64 + 1)).collect();

    let entries: Vec<(u32, Vec<TrackElement>)> = tracks.into_iter().collect();
    let points: Vec<Point3DDef> = entries
        .par_iter()
        .map(|(l, track)| {
            let lm = &world.landmarks[*l as usize];
            let mut rng = SplitMix64::new(mix(config.seed ^ 0x3D, u64::from(*l)));
            let noise = DVec3::new(rng.normal(), rng.normal(), rng.normal()) * config.point_noise;
            let reproj = |xyz: DVec3| -> Option<(f64, f64)> {
                let mut sum = 0.0;
                let mut max: f64 = 0.0;
                for t in track {
                    let pose = &poses[(t.image_id - 1) as usize];
                    let kp = db_keypoints[(t.image_id - 1) as usize][t.point2d_idx as usize];
                    let px = camera.project(pose.transform(xyz))?;
                    let e = ((px.x - f64::from(kp.xy[0])).powi(2) + (px.y - f64::from(kp.xy[1])).powi(2)).sqrt();
                    sum += e;
                    max = max.max(e);
                }
                Some((sum / track.len() as f64, max))
            };
            // Shrink the noise until every observation reprojects within 2 px.
            let mut scale = 1.0;
            let (xyz, err) = loop {
                let xyz = lm.pos + noise * scale;
                match reproj(xyz) {
                    Some((mean, max)) if max <= 1.9 => break (xyz, mean),
                    _ if scale < 1e-3 => break (lm.pos, reproj(lm.pos).map_or(0.0, |r| r.0)),
                    _ => scale *= 0.5,
                }
            };
            let base = CLASS_COLORS[usize::from(lm.class.min(18))];
            let shade = 0.75 + 0.25 * rng.next_f64();
            Point3DDef {
                id: ids[l],
                xyz: xyz.to_array(),
                rgb: base.map(|v| (f64::from(v) * shade) as u8),
                error: err,
                track: track.clone(),
            }
        })
        .collect();

    let mut rec = Reconstruction::default();
    rec.cameras.insert(1, camera_def(1, camera));
    for (k, kps) in db_keypoints.iter().enumerate() {
        let points2d = kps
            .iter()
            .map(|kp| Point2DDef {
                xy: [f64::from(kp.xy[0]), f64::from(kp.xy[1])],
                point3d_id: match kp.source {
                    Source::Landmark(l) => ids.get(&l).copied(),
                    Source::Clutter(_) => None,
                },
            })
            .collect();
        let id = k as u32 + 1;
        rec.images.insert(id, ImageDef { id, name: db_name(k), camera_id: 1, pose: poses[k], points2d });
    }
    for p in points {
        rec.points.insert(p.id, p);
    }
    rec
}

fn camera_def(id: u32, camera: &Camera) -> CameraDef {
    CameraDef {
        id,
        model: camera.model,
        width: u64::from(camera.width),
        height: u64::from(camera.height),
        params: camera.params().to_vec(),
    }
}

/// Writes the dataset folder (see [`crate::dataset`]) and returns counts.
pub fn write_dataset(ds: &SynthDataset, dir: &Path) -> Result<()> {
    let pool = thread_pool(ds.config.threads)?;
    pool.install(|| write_inner(ds, dir))
}

fn write_inner(ds: &SynthDataset, dir: &Path) -> Result<()> {
    let paths = DatasetPaths::new(dir);
    std::fs::create_dir_all(&paths.root).with_context(|| format!("creating {}", paths.root.display()))?;
    let seed = ds.config.seed;
    export::colmap_model::write_model_binary(&ds.reconstruction, &paths.sfm)?;

    let fixes = priors::gnss_fixes(&ds.config, &ds.queries);
    // database.db: database images (camera 1), then queries (camera 2) with their GNSS fix
    // as the classic position prior.
    let mut db = export::colmap_db::DatabaseWriter::create(&paths.database)?;
    db.add_camera(&camera_def(1, &ds.camera), true)?;
    db.add_camera(&camera_def(2, &ds.camera), true)?;
    struct Item<'a> {
        id: u32,
        name: String,
        camera_id: u32,
        kps: &'a [Keypoint],
        cond: &'a Condition,
        stream: u64,
    }
    let mut items: Vec<Item<'_>> = Vec::with_capacity(ds.db.len() + ds.queries.len());
    for (k, kps) in ds.db_keypoints.iter().enumerate() {
        items.push(Item {
            id: k as u32 + 1,
            name: db_name(k),
            camera_id: 1,
            kps,
            cond: &REFERENCE,
            stream: db_stream(seed, k),
        });
    }
    let n_db = ds.db.len() as u32;
    for (k, (q, kps)) in ds.queries.iter().zip(&ds.query_keypoints).enumerate() {
        items.push(Item {
            id: n_db + k as u32 + 1,
            name: q.name.clone(),
            camera_id: 2,
            kps,
            cond: &CONDITIONS[q.condition],
            stream: query_stream(seed, k),
        });
    }
    let landmarks = &ds.world.landmarks;
    let pb = bar(ds.config.progress, items.len(), "database.db");
    for chunk in items.chunks(256) {
        let blobs: Vec<(Vec<[f32; 6]>, Vec<u8>)> = chunk
            .par_iter()
            .map(|it| {
                let affine = it.kps.iter().map(Keypoint::affine).collect();
                let mut desc = vec![0u8; it.kps.len() * DESCRIPTOR_DIM];
                for (i, (kp, out)) in it.kps.iter().zip(desc.chunks_mut(DESCRIPTOR_DIM)).enumerate() {
                    features::observed_descriptor(ds.config.descriptors, landmarks, it.cond, it.stream, i, kp, out);
                }
                (affine, desc)
            })
            .collect();
        for (it, (affine, desc)) in chunk.iter().zip(blobs) {
            match it.id.checked_sub(n_db + 1).and_then(|q| fixes.get(q as usize)) {
                Some(fix) => {
                    db.add_image_with_position_prior(it.id, &it.name, it.camera_id, fix.position.to_array())?
                }
                None => db.add_image(it.id, &it.name, it.camera_id)?,
            }
            db.add_keypoints_affine(it.id, &affine)?;
            db.add_descriptors(it.id, &DescriptorData::U8 { dim: DESCRIPTOR_DIM, data: desc })?;
            pb.inc(1);
        }
    }
    db.finish()?;
    pb.finish_and_clear();

    // Labels.
    let db_scene = ds.world.scene(SET_DATABASE);
    let query_scenes: Vec<_> = (0..CONDITIONS.len()).map(|c| ds.world.scene(SET_QUERY_BASE + c as u8)).collect();
    let pb = bar(ds.config.progress, items.len(), "labels");
    items
        .par_iter()
        .enumerate()
        .map(|(k, it)| -> Result<()> {
            let (pose, scene) = if k < ds.db.len() {
                (ds.db[k].pose(), &db_scene)
            } else {
                let q = &ds.queries[k - ds.db.len()];
                (q.pose, &query_scenes[q.condition])
            };
            let mut label = labels::render_labels(&ds.world, scene, &ds.camera, &pose, ds.config.label_scale);
            labels::corrupt_labels(&mut label, it.cond, mix(it.stream, 0x1AB));
            export::labels::write_label_png(&export::labels::label_path(&paths.labels, &it.name), &label)?;
            pb.inc(1);
            Ok(())
        })
        .collect::<Result<Vec<()>>>()?;
    pb.finish_and_clear();

    // Global descriptors.
    let dim = ds.config.global_dim;
    let rows: Vec<Vec<f32>> = items
        .par_iter()
        .enumerate()
        .map(|(k, it)| {
            let cond_id = if k < ds.db.len() { u64::MAX } else { ds.queries[k - ds.db.len()].condition as u64 };
            global::global_descriptor(landmarks, it.kps, it.cond, cond_id, it.stream, dim)
        })
        .collect();
    let global = GlobalDescriptors {
        names: items.iter().map(|it| it.name.clone()).collect(),
        dim,
        data: rows.into_iter().flatten().collect(),
    };
    export::global::write_global_descriptors(&paths.global, &paths.global_names, &global)?;

    // Text files.
    let cam = camera_def(0, &ds.camera);
    let queries: Vec<QueryDef> =
        ds.queries.iter().map(|q| QueryDef { name: q.name.clone(), camera: cam.clone() }).collect();
    export::text::write_queries_with_intrinsics(&paths.queries, &queries)?;
    let poses: Vec<(String, Pose)> = ds.queries.iter().map(|q| (q.name.clone(), q.pose)).collect();
    export::text::write_poses(&paths.gt_poses, &poses)?;
    let conds: Vec<(String, String)> =
        ds.queries.iter().map(|q| (q.name.clone(), CONDITIONS[q.condition].name.to_string())).collect();
    export::text::write_conditions(&paths.conditions, &conds)?;

    // What the vehicle knows besides its images: GNSS (text, kapture), odometry, and the
    // world's geo-registration.
    let (h, v) = priors::STATED_SIGMA;
    let text: Vec<(String, [f64; 3], f64, f64)> =
        fixes.iter().map(|f| (f.name.clone(), f.position.to_array(), h, v)).collect();
    export::priors::write_text_priors(&paths.priors, &text)?;
    export::priors::write_odometry(&paths.odometry, &priors::odometry(&ds.config, &ds.queries))?;
    let camera = format!(
        "SIMPLE_RADIAL, {}, {}, {}, {}, {}, {}",
        ds.camera.width,
        ds.camera.height,
        ds.camera.params[0],
        ds.camera.params[1],
        ds.camera.params[2],
        ds.camera.params[3]
    );
    export::priors::write_kapture_gnss(&paths.root, &camera, &priors::wgs84(&fixes))?;
    export::priors::write_geo_registration(&paths.geo_registration, &priors::registration())?;

    // Overview.
    let stride = (ds.reconstruction.points.len() / 400_000).max(1);
    let pts: Vec<([f64; 3], u8)> =
        ds.reconstruction.points.values().step_by(stride).map(|p| (p.xyz, point_class(ds, p))).collect();
    let qs: Vec<(CameraPlacement, usize)> = ds.queries.iter().map(|q| (q.placement, q.condition)).collect();
    let img = overview::draw_overview(&ds.world, &pts, &ds.db, &qs, 2400);
    img.save(&paths.overview).with_context(|| format!("writing {}", paths.overview.display()))?;
    Ok(())
}

/// The true class of an SfM point (from its landmark, found through its first observation).
fn point_class(ds: &SynthDataset, p: &Point3DDef) -> u8 {
    p.track
        .first()
        .and_then(|t| ds.db_keypoints.get((t.image_id - 1) as usize)?.get(t.point2d_idx as usize))
        .and_then(|kp| match kp.source {
            Source::Landmark(l) => ds.world.landmarks.get(l as usize).map(|l| l.class),
            Source::Clutter(_) => None,
        })
        .unwrap_or(2)
}

impl SynthDataset {
    /// Counts of the dataset (times are filled by the caller).
    pub fn summary(&self) -> Summary {
        let mut per: Vec<(&'static str, usize)> = Vec::new();
        for &c in &self.config.conditions {
            per.push((CONDITIONS[c].name, self.queries.iter().filter(|q| q.condition == c).count()));
        }
        let total_kp: usize = self.db_keypoints.iter().map(Vec::len).sum();
        Summary {
            db_images: self.db.len(),
            points: self.reconstruction.points.len(),
            observations: self.reconstruction.points.values().map(|p| p.track.len()).sum(),
            landmarks: self.world.landmarks.len(),
            mean_db_keypoints: total_kp as f64 / self.db.len().max(1) as f64,
            queries_per_condition: per,
            route_length: self.route.length(),
            generate_secs: 0.0,
            write_secs: 0.0,
        }
    }
}

/// Generates and writes a dataset, timing both.
pub fn generate_and_write(config: &SynthConfig, dir: &Path) -> Result<Summary> {
    let t0 = Instant::now();
    let ds = generate(config)?;
    let t1 = Instant::now();
    write_dataset(&ds, dir)?;
    let mut s = ds.summary();
    s.generate_secs = (t1 - t0).as_secs_f64();
    s.write_secs = t1.elapsed().as_secs_f64();
    Ok(s)
}
