//! The semantic map compiler: from an SfM model, local features, label images and global
//! descriptors to the contents of one map file.
//!
//! 1. Cameras are checked usable; images are taken in id order.
//! 2. Every 3D point gets a label by maximum voting over its reprojections into its
//!    observing images ([`labels`]); points voted into a dynamic class are removed with
//!    their observations.
//! 3. The paper's Eq. (1) statistics are computed per point
//!    ([`semloc::semantics::VisibilityStats`]).
//! 4. Positions move to a local frame around a float64 origin (float32 offsets keep
//!    millimetres at city scale) and are sorted into a ground-plane grid ([`grid`]).
//! 5. Each image keeps only the keypoints that observe a kept point, with their
//!    descriptors stored contiguously per image.
//! 6. Global descriptors are matched to images by name, optionally reduced by PCA
//!    ([`pca`]), and L2-normalised.

pub mod descriptors;
pub mod grid;
pub mod labels;
pub mod pca;
pub mod write;

use std::collections::{BTreeMap, HashMap};

use anyhow::{Context, Result, bail};
use glam::DVec3;
use semloc::geometry::{Camera, Pose};
use semloc::semantics::VisibilityStats;
use semloc::semantics::classes::{IGNORE_LABEL, NUM_CLASSES, is_dynamic};

use crate::model::{DescriptorData, GlobalDescriptors, ImageDef, ImageFeatures, Point2DDef, Reconstruction};
use descriptors::{DescriptorBytes, DescriptorSink};
use grid::GroundGrid;
use pca::Pca;

/// How local descriptors are stored. `f16` and `int8` apply to float descriptors (uint8
/// ones are stored as they are); the `pcaN` codes apply to both and compress them.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum DescriptorEncoding {
    /// IEEE half precision (default).
    #[default]
    F16,
    /// Symmetric int8 quantisation with one scale per map.
    Int8,
    /// A 32-byte code: PCA to 32 dimensions, int8 (SIFT: 4x smaller); queries are
    /// projected at run time and matched code against code.
    Pca32,
    /// A 48-byte code: PCA to 48 dimensions, int8.
    Pca48,
    /// A 64-byte code: PCA to 64 dimensions, int8 (SIFT: 2x smaller).
    Pca64,
    /// A 32-byte code: PCA to 64 dimensions, rotated by a fixed random orthogonal matrix
    /// so every dimension carries the same variance, then 4 bits per dimension (SIFT: 4x
    /// smaller). Queries stay int8, at 16x the code's resolution.
    Pca64Int4,
    /// A 32-byte code: PCA to 128 dimensions (every dimension of SIFT), rotated the same
    /// way, then 2 bits per dimension (SIFT: 4x smaller). Keeps every dimension at a
    /// coarser step: better than `pca64-int4` when the variance is spread over many
    /// dimensions.
    Pca128Int2,
}

impl DescriptorEncoding {
    /// The code's dimension for the PCA encodings.
    pub fn pca_dim(self) -> Option<usize> {
        match self {
            Self::Pca32 => Some(32),
            Self::Pca48 => Some(48),
            Self::Pca64 | Self::Pca64Int4 => Some(64),
            Self::Pca128Int2 => Some(128),
            Self::F16 | Self::Int8 => None,
        }
    }

    /// Bits per code value: 8, 4 or 2.
    pub fn code_bits(self) -> u8 {
        match self {
            Self::Pca64Int4 => 4,
            Self::Pca128Int2 => 2,
            _ => 8,
        }
    }
}

/// Options of the compiler.
#[derive(Clone, Debug)]
pub struct PackOptions {
    /// Reduce global descriptors to this many dimensions by PCA.
    pub global_dims: Option<usize>,
    /// Storage of float local descriptors.
    pub descriptor_encoding: DescriptorEncoding,
    /// Floor of the Eq. (1) angle, in degrees, for points seen from (almost) one direction.
    pub theta_floor_deg: f64,
    /// Mean points per grid cell the cell size aims at.
    pub points_per_cell: f64,
    /// Folder for an anonymous temporary file holding the descriptor section while the
    /// map is compiled (`None`: in memory). The file is as large as the section; put it on
    /// the output's disk, not on a RAM-backed `/tmp`.
    pub spill_dir: Option<std::path::PathBuf>,
    /// How the map's world frame relates to a geographic frame (stored as
    /// GEO_REGISTRATION), so that GNSS fixes can be localized against it.
    pub geo_registration: Option<semloc::geo::GeoRegistration>,
}

impl Default for PackOptions {
    fn default() -> Self {
        Self {
            global_dims: None,
            descriptor_encoding: DescriptorEncoding::F16,
            theta_floor_deg: 10.0,
            points_per_cell: 256.0,
            spill_dir: None,
            geo_registration: None,
        }
    }
}

/// Descriptor storage codes, as the map's `descriptor_kind` stores them.
#[derive(Clone, Debug, PartialEq)]
pub enum StoredDescriptors {
    /// uint8, as the source had them.
    U8,
    /// float16 bits, little-endian.
    F16,
    /// int8 with a dequantisation scale.
    I8 {
        /// Value = stored * scale.
        scale: f32,
    },
    /// A PCA code: int8, 4-bit or 2-bit values of the projection, with a dequantisation
    /// scale.
    Projected {
        /// Projected value = int8 value * scale; a 4-bit code `n` stands for int8 `16 n`, a
        /// 2-bit code `c` for `32 (2c - 3)`.
        scale: f32,
        /// Bits per value: 8, 4 (two per byte) or 2 (four per byte).
        bits: u8,
        /// The projection (source dimension -> code dimension).
        pca: Pca,
        /// The encoding queries give (u8 for uint8 sources, f16 for float ones).
        source_kind: semloc::matching::DescriptorKind,
    },
}

/// One database image of the packed map.
#[derive(Clone, Debug, PartialEq)]
pub struct PackedImage {
    /// Image name.
    pub name: String,
    /// Index into [`PackedMap::cameras`].
    pub camera: u32,
    /// World-to-camera pose in the LOCAL frame (`x_cam = R * (X - origin) + t`).
    pub pose_local: Pose,
    /// First observation.
    pub obs_start: u64,
    /// Number of observations.
    pub obs_count: u32,
}

/// One map point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PackedPoint {
    /// Position relative to the origin.
    pub position: [f32; 3],
    /// Eq. (1) statistics.
    pub view_dir: [f32; 3],
    /// Eq. (1): smallest observing distance.
    pub d_min: f32,
    /// Eq. (1): largest observing distance.
    pub d_max: f32,
    /// Eq. (1): angle between the extreme viewing directions (radians, floored).
    pub theta: f32,
    /// Cityscapes trainId, 255 when unlabelled.
    pub label: u8,
}

/// One observation: a database keypoint of a kept point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PackedObservation {
    /// Keypoint in pixels (COLMAP convention).
    pub xy: [f32; 2],
    /// Index into [`PackedMap::points`].
    pub point: u32,
}

/// Global descriptors of the packed map.
#[derive(Clone, Debug, PartialEq)]
pub struct PackedGlobal {
    /// Dimension stored (after PCA).
    pub dim: usize,
    /// One unit-length row per image, in image order.
    pub data: Vec<f32>,
    /// The projection, when reduced.
    pub pca: Option<Pca>,
}

/// What pack removed and kept, for the summary.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PackStats {
    /// 3D points in the model.
    pub points_in: usize,
    /// Removed as dynamic (person, rider, car, truck, bus, train, motorcycle, bicycle).
    pub points_dynamic: usize,
    /// Removed for having no usable observation.
    pub points_degenerate: usize,
    /// Observations in the model.
    pub observations_in: usize,
    /// Kept points per trainId (index 19 = unlabelled).
    pub label_histogram: [usize; NUM_CLASSES + 1],
    /// With int8 descriptors: the fraction of float ratio-test matches between consecutive
    /// database images that the quantised descriptors still find.
    pub int8_recall: Option<f64>,
}

/// The compiled contents of one map, ready for the writer.
#[derive(Clone, Debug, PartialEq)]
pub struct PackedMap {
    /// World = origin + local.
    pub origin: DVec3,
    /// Cameras in camera-id order.
    pub cameras: Vec<Camera>,
    /// Images in image-id order.
    pub images: Vec<PackedImage>,
    /// Points, sorted by grid cell.
    pub points: Vec<PackedPoint>,
    /// Observations grouped by image.
    pub observations: Vec<PackedObservation>,
    /// Descriptor storage.
    pub descriptor_kind: StoredDescriptors,
    /// Descriptor dimension.
    pub descriptor_dim: usize,
    /// `observations * dim * element size` bytes, same order as observations, in memory
    /// or spilled to a temporary file ([`PackOptions::spill_dir`]).
    pub descriptors: DescriptorBytes,
    /// Global descriptors, if given.
    pub global: Option<PackedGlobal>,
    /// The ground grid, in the local frame.
    pub grid: GroundGrid,
    /// Prefix offsets of points per cell (`num_cells + 1`).
    pub grid_cells: Vec<u32>,
    /// Whether points carry labels.
    pub has_labels: bool,
    /// Eq. (1) angle floor in radians.
    pub theta_floor: f32,
    /// Largest `d_max` of any point.
    pub max_d_max: f32,
    /// The geo-registration, as given in the options.
    pub geo_registration: Option<semloc::geo::GeoRegistration>,
    /// Summary counts.
    pub stats: PackStats,
}

/// The local features of a database image (keypoint index = COLMAP point2D index).
pub type LoadFeatures<'a> = dyn FnMut(&ImageDef) -> Result<ImageFeatures> + 'a;

/// The label lookup of one database image: from a pixel to its trainId.
pub type PixelLabels = Box<dyn Fn([f64; 2]) -> u8>;

/// The label lookup of a database image, loaded when voting reaches it (from any thread).
pub type LoadLabels<'a> = dyn Fn(&ImageDef) -> Result<PixelLabels> + Sync + 'a;

/// Sources of per-image data for [`compile`].
pub struct PackSources<'a> {
    /// Local features of a database image (keypoint index = COLMAP point2D index).
    pub features: &'a mut LoadFeatures<'a>,
    /// The label lookup of a database image. `None` builds a geometric-only map.
    pub labels: Option<&'a LoadLabels<'a>>,
    /// Global descriptors by image name.
    pub global: Option<&'a GlobalDescriptors>,
}

/// Compiles a reconstruction into map contents, in the stages of the module doc.
pub fn compile(recon: &Reconstruction, sources: PackSources<'_>, opts: &PackOptions) -> Result<PackedMap> {
    let (cameras, camera_index) = used_cameras(recon)?;
    let model = ModelIndex::new(recon)?;
    let votes = match sources.labels {
        Some(load) => Some(vote(&model, &cameras, &camera_index, load)?),
        None => None,
    };
    let theta_floor = opts.theta_floor_deg.to_radians();
    let mut stats =
        PackStats { points_in: model.positions.len(), observations_in: model.observations_in, ..Default::default() };
    let kept = keep_static_points(&model, votes.as_ref(), theta_floor, &mut stats);
    let frame = LocalFrame::new(&model, &kept, opts.points_per_cell, &mut stats);
    let packer = ObservationPacker { model: &model, frame: &frame, camera_index: &camera_index, opts };
    let observed = packer.pack(sources.features, &mut stats)?;
    let global = match sources.global {
        None => None,
        Some(g) => Some(pack_global(g, &model.images, opts.global_dims)?),
    };
    Ok(PackedMap {
        origin: frame.origin,
        cameras,
        images: observed.images,
        points: frame.points,
        observations: observed.observations,
        descriptor_kind: observed.descriptor_kind,
        descriptor_dim: observed.descriptor_dim,
        descriptors: observed.descriptors,
        global,
        grid: frame.grid,
        grid_cells: frame.grid_cells,
        has_labels: votes.is_some(),
        theta_floor: theta_floor as f32,
        max_d_max: frame.max_d_max,
        geo_registration: opts.geo_registration,
        stats,
    })
}

/// Stage 1: the cameras registered images use, each checked usable, in camera-id order,
/// and the index of each camera id among them.
fn used_cameras(recon: &Reconstruction) -> Result<(Vec<Camera>, BTreeMap<u32, u32>)> {
    let mut camera_index = BTreeMap::new();
    let mut cameras = Vec::new();
    for img in recon.images.values() {
        if camera_index.contains_key(&img.camera_id) {
            continue;
        }
        let def = recon.cameras.get(&img.camera_id).with_context(|| {
            format!("image {} ({}) uses camera {} which does not exist", img.id, img.name, img.camera_id)
        })?;
        let (w, h) = (u32::try_from(def.width).ok(), u32::try_from(def.height).ok());
        let camera = Camera::new(def.model, w.unwrap_or(0), h.unwrap_or(0), &def.params)
            .with_context(|| format!("camera {}", def.id))?;
        camera_index.insert(img.camera_id, 0u32);
        cameras.push((def.id, camera));
    }
    cameras.sort_by_key(|(id, _)| *id);
    for (i, (id, _)) in cameras.iter().enumerate() {
        camera_index.insert(*id, i as u32);
    }
    Ok((cameras.into_iter().map(|(_, c)| c).collect(), camera_index))
}

/// The model as the later stages look it up: images in id order (their rows), points in id
/// order (their dense indices) with positions and observing rows, checked against the
/// images' points2D.
struct ModelIndex<'a> {
    images: Vec<&'a ImageDef>,
    /// Dense index of a point id.
    dense: HashMap<u64, u32>,
    positions: Vec<DVec3>,
    /// Camera centre of each image row.
    centres: Vec<DVec3>,
    /// Observing image rows of each point.
    observers: Vec<Vec<u32>>,
    observations_in: usize,
}

impl<'a> ModelIndex<'a> {
    fn new(recon: &'a Reconstruction) -> Result<Self> {
        let images: Vec<&ImageDef> = recon.images.values().collect();
        if images.is_empty() {
            bail!("the model has no registered images");
        }
        let dense: HashMap<u64, u32> = recon.points.keys().enumerate().map(|(i, id)| (*id, i as u32)).collect();
        let positions: Vec<DVec3> = recon.points.values().map(|p| DVec3::from_array(p.xyz)).collect();
        let centres: Vec<DVec3> = images.iter().map(|i| i.pose.center()).collect();
        let image_row: HashMap<u32, usize> = images.iter().enumerate().map(|(r, i)| (i.id, r)).collect();
        let mut observers: Vec<Vec<u32>> = vec![Vec::new(); positions.len()];
        let mut observations_in = 0usize;
        for (pi, p) in recon.points.values().enumerate() {
            for t in &p.track {
                let row = *image_row.get(&t.image_id).with_context(|| {
                    format!("point3D {} is observed by image {} which is not in the model", p.id, t.image_id)
                })?;
                let p2d = images[row].points2d.get(t.point2d_idx as usize).with_context(|| {
                    format!(
                        "point3D {} references point2D {} of image {} which has only {}",
                        p.id,
                        t.point2d_idx,
                        t.image_id,
                        images[row].points2d.len()
                    )
                })?;
                if p2d.point3d_id != Some(p.id) {
                    bail!(
                        "point3D {}: track says image {} point2D {} observes it, but that point2D references {:?}",
                        p.id,
                        t.image_id,
                        t.point2d_idx,
                        p2d.point3d_id
                    );
                }
                observers[pi].push(row as u32);
                observations_in += 1;
            }
        }
        Ok(Self { images, dense, positions, centres, observers, observations_in })
    }
}

/// Stage 2: every point's label by voting over its observing images.
fn vote(
    model: &ModelIndex<'_>,
    cameras: &[Camera],
    camera_index: &BTreeMap<u32, u32>,
    load: &LoadLabels<'_>,
) -> Result<labels::LabelVotes> {
    let voting: Vec<labels::VotingImage> = model
        .images
        .iter()
        .map(|img| labels::VotingImage {
            camera: &cameras[camera_index[&img.camera_id] as usize],
            pose: img.pose,
            points: img
                .points2d
                .iter()
                .filter_map(|p| p.point3d_id.and_then(|id| model.dense.get(&id).copied()))
                .collect(),
        })
        .collect();
    labels::vote_labels(&model.positions, &voting, |i| load(model.images[i]))
}

/// A point that stays in the map: its dense index, Eq. (1) statistics and label.
#[derive(Clone, Copy)]
struct KeptPoint {
    dense: usize,
    vis: VisibilityStats,
    label: u8,
}

/// Stages 2-3: the static points with usable statistics, in dense order; the others are
/// counted in `stats`.
fn keep_static_points(
    model: &ModelIndex<'_>,
    votes: Option<&labels::LabelVotes>,
    theta_floor: f64,
    stats: &mut PackStats,
) -> Vec<KeptPoint> {
    let mut kept = Vec::with_capacity(model.positions.len());
    let mut view_centres = Vec::new();
    for (pi, x) in model.positions.iter().enumerate() {
        let label = votes.map_or(IGNORE_LABEL, |v| v.winner(pi));
        if is_dynamic(label) {
            stats.points_dynamic += 1;
            continue;
        }
        view_centres.clear();
        view_centres.extend(model.observers[pi].iter().map(|&r| model.centres[r as usize]));
        match VisibilityStats::from_viewpoints(*x, &view_centres, theta_floor) {
            Some(vis) => kept.push(KeptPoint { dense: pi, vis, label }),
            None => stats.points_degenerate += 1,
        }
    }
    kept
}

/// Stage 4: the kept points in the local frame, sorted by grid cell.
struct LocalFrame {
    origin: DVec3,
    grid: GroundGrid,
    grid_cells: Vec<u32>,
    points: Vec<PackedPoint>,
    /// The map index of each dense point, `u32::MAX` for a removed one.
    new_index: Vec<u32>,
    max_d_max: f32,
}

impl LocalFrame {
    fn new(model: &ModelIndex<'_>, kept: &[KeptPoint], points_per_cell: f64, stats: &mut PackStats) -> Self {
        let positions = &model.positions;
        let origin = if kept.is_empty() {
            DVec3::ZERO
        } else {
            kept.iter().map(|k| positions[k.dense]).sum::<DVec3>() / kept.len() as f64
        };
        let local: Vec<DVec3> = kept.iter().map(|k| positions[k.dense] - origin).collect();
        let poses: Vec<Pose> = model.images.iter().map(|i| i.pose).collect();
        let grid = GroundGrid::fit(grid::estimate_up(&poses), &local, points_per_cell, 1.0, 1000.0);
        let (order, grid_cells) = grid.sort_points(&local);
        let mut new_index = vec![u32::MAX; positions.len()];
        let mut points = Vec::with_capacity(order.len());
        let mut max_d_max = 0f32;
        for (new, &k) in order.iter().enumerate() {
            let KeptPoint { dense, vis, label } = kept[k as usize];
            new_index[dense] = new as u32;
            let p = local[k as usize];
            max_d_max = max_d_max.max(vis.d_max as f32);
            stats.label_histogram[if (label as usize) < NUM_CLASSES { label as usize } else { NUM_CLASSES }] += 1;
            points.push(PackedPoint {
                position: [p.x as f32, p.y as f32, p.z as f32],
                view_dir: [vis.view_dir.x as f32, vis.view_dir.y as f32, vis.view_dir.z as f32],
                d_min: vis.d_min as f32,
                d_max: vis.d_max as f32,
                theta: vis.theta as f32,
                label,
            });
        }
        Self { origin, grid, grid_cells, points, new_index, max_d_max }
    }

    /// The map index of the point a point2D observes, if it names one that was kept.
    fn kept_index(&self, model: &ModelIndex<'_>, p2d: &Point2DDef) -> Option<u32> {
        let new = self.new_index[*model.dense.get(&p2d.point3d_id?)? as usize];
        (new != u32::MAX).then_some(new)
    }
}

/// Stage 5's result: the images with their observations, and the descriptor section.
struct Observations {
    images: Vec<PackedImage>,
    observations: Vec<PackedObservation>,
    descriptor_kind: StoredDescriptors,
    descriptor_dim: usize,
    descriptors: DescriptorBytes,
}

/// Stage 5: observations and descriptors, image by image. Each image's kept rows are
/// encoded and appended to the sink as soon as its features are read, so memory holds one
/// image's features, never all descriptors as floats. int8 needs the map-wide scale first:
/// its rows are encoded in a second pass over the features ([`Self::quantise_int8`]).
struct ObservationPacker<'a> {
    model: &'a ModelIndex<'a>,
    frame: &'a LocalFrame,
    camera_index: &'a BTreeMap<u32, u32>,
    opts: &'a PackOptions,
}

impl ObservationPacker<'_> {
    fn pack(&self, features: &mut LoadFeatures<'_>, stats: &mut PackStats) -> Result<Observations> {
        let images = &self.model.images;
        let mut packed_images = Vec::with_capacity(images.len());
        let mut observations = Vec::new();
        let mut sink = DescriptorSink::new(self.opts.spill_dir.as_deref())?;
        let mut descriptor_dim: Option<usize> = None;
        let mut is_float: Option<bool> = None;
        let mut max_abs = 0f32;
        let mut kept_keypoints: Vec<usize> = Vec::new();
        let mut row_bytes: Vec<u8> = Vec::new();
        // The PCA codes learn their projection from the rows of a few images spread over
        // the map (every eighth kept row of at most PCA_TRAINING_IMAGES images).
        let training_stride = images.len().div_ceil(PCA_TRAINING_IMAGES).max(1);
        let mut training: Vec<f32> = Vec::new();
        for (index, img) in images.iter().enumerate() {
            let obs_start = observations.len() as u64;
            let feats = read_features(features, img, &mut descriptor_dim, &mut is_float)?;
            self.observe(img, &feats, &mut observations, &mut kept_keypoints)?;
            let dim = feats.descriptors.dim();
            match (&feats.descriptors, self.opts.descriptor_encoding) {
                (data, encoding) if encoding.pca_dim().is_some() => {
                    if index % training_stride == 0 {
                        for &k in kept_keypoints.iter().step_by(8) {
                            extend_with_row(data, k, &mut training);
                        }
                    }
                }
                (DescriptorData::U8 { data, .. }, _) => {
                    for &k in &kept_keypoints {
                        sink.write(&data[k * dim..(k + 1) * dim])?;
                    }
                }
                (DescriptorData::F32 { data, .. }, DescriptorEncoding::F16) => {
                    row_bytes.clear();
                    for &k in &kept_keypoints {
                        row_bytes.extend(
                            data[k * dim..(k + 1) * dim]
                                .iter()
                                .flat_map(|v| half::f16::from_f32(*v).to_bits().to_le_bytes()),
                        );
                    }
                    sink.write(&row_bytes)?;
                }
                (DescriptorData::F32 { data, .. }, _) => {
                    for &k in &kept_keypoints {
                        max_abs = data[k * dim..(k + 1) * dim].iter().fold(max_abs, |m, v| m.max(v.abs()));
                    }
                }
            }
            let origin = self.frame.origin;
            packed_images.push(PackedImage {
                name: img.name.clone(),
                camera: self.camera_index[&img.camera_id],
                // x_cam = R X + t = R (X - o) + (t + R o)
                pose_local: Pose::new(img.pose.rotation, img.pose.translation + img.pose.rotation * origin),
                obs_start,
                obs_count: (observations.len() as u64 - obs_start) as u32,
            });
        }
        let source_dim = descriptor_dim.unwrap_or(0);
        let mut descriptor_dim = source_dim;
        let descriptor_kind = match (is_float, self.opts.descriptor_encoding) {
            (Some(float), encoding) if encoding.pca_dim().is_some() => {
                let target = encoding.pca_dim().unwrap_or(32).min(source_dim);
                let mut pca = Pca::fit(&training, source_dim, target).context("learning the descriptor projection")?;
                let bits = encoding.code_bits();
                let scale = if bits < 8 {
                    // Equal variance per dimension, so one step suits them all.
                    pca.rotate(&random_rotation(target, ROTATION_SEED));
                    let rms = projected_rms(&pca, &training);
                    // The mean-square-optimal uniform quantisers of a Gaussian: 15 levels
                    // (step 0.35 sigma), 4 levels (step 0.996 sigma); in int8 units a
                    // nibble step is 16, a 2-bit step 64.
                    if bits == 4 { 0.35 * rms / 16.0 } else { 0.996 * rms / 64.0 }
                } else {
                    projected_scale(&pca, &training)
                };
                let encoder = Encoder::Projected { pca: &pca, scale, bits };
                let pass = SecondPass { packed_images: &packed_images, dim: source_dim, encoder };
                stats.int8_recall = self.second_pass(features, &pass, &mut sink)?;
                descriptor_dim = target;
                let source_kind =
                    if float { semloc::matching::DescriptorKind::F16 } else { semloc::matching::DescriptorKind::U8 };
                StoredDescriptors::Projected { scale, bits, pca, source_kind }
            }
            (Some(true), DescriptorEncoding::F16) => StoredDescriptors::F16,
            (Some(true), DescriptorEncoding::Int8) => {
                let scale = if max_abs > 0.0 { max_abs / 127.0 } else { 1.0 };
                let encoder = Encoder::Int8 { scale };
                let pass = SecondPass { packed_images: &packed_images, dim: source_dim, encoder };
                stats.int8_recall = self.second_pass(features, &pass, &mut sink)?;
                StoredDescriptors::I8 { scale }
            }
            _ => StoredDescriptors::U8,
        };
        Ok(Observations {
            images: packed_images,
            observations,
            descriptor_kind,
            descriptor_dim,
            descriptors: sink.finish()?,
        })
    }

    /// The observations of one image: its keypoints that observe a kept point, checked
    /// against the model's points2D; their indices go to `kept_keypoints`.
    fn observe(
        &self,
        img: &ImageDef,
        feats: &ImageFeatures,
        observations: &mut Vec<PackedObservation>,
        kept_keypoints: &mut Vec<usize>,
    ) -> Result<()> {
        kept_keypoints.clear();
        for (k, p2d) in img.points2d.iter().enumerate() {
            let Some(id) = p2d.point3d_id else { continue };
            let Some(&dense_id) = self.model.dense.get(&id) else {
                bail!("image {} point2D {k} references point3D {id} which does not exist", img.name);
            };
            let new = self.frame.new_index[dense_id as usize];
            if new == u32::MAX {
                continue; // removed (dynamic or degenerate)
            }
            let Some(kp) = feats.keypoints.get(k) else {
                bail!(
                    "image {}: the model has point2D {k} but the features have only {} keypoints",
                    img.name,
                    feats.keypoints.len()
                );
            };
            let (dx, dy) = (kp[0] as f64 - p2d.xy[0], kp[1] as f64 - p2d.xy[1]);
            if dx * dx + dy * dy > 4.0 {
                bail!(
                    "image {}: keypoint {k} is at ({:.2}, {:.2}) in the features but at ({:.2}, {:.2}) in the model: the features do not belong to this model (or use another pixel convention)",
                    img.name,
                    kp[0],
                    kp[1],
                    p2d.xy[0],
                    p2d.xy[1]
                );
            }
            observations.push(PackedObservation { xy: [p2d.xy[0] as f32, p2d.xy[1] as f32], point: new });
            kept_keypoints.push(k);
        }
        Ok(())
    }

    /// The second pass of the int8 and PCA encodings: encodes every image's kept rows with
    /// the map-wide scale (and projection), keeping the exact and the decoded rows of the
    /// few images the recall estimate compares; returns that estimate.
    fn second_pass(
        &self,
        features: &mut LoadFeatures<'_>,
        pass: &SecondPass<'_>,
        sink: &mut DescriptorSink,
    ) -> Result<Option<f64>> {
        let SecondPass { packed_images, dim, encoder } = *pass;
        let pair_starts = recall_pair_starts(self.model.images.len());
        let sampled: std::collections::BTreeSet<usize> = pair_starts.iter().flat_map(|&i| [i, i + 1]).collect();
        let mut sample_rows: BTreeMap<usize, SampleRows> = BTreeMap::new();
        let mut row_bytes: Vec<u8> = Vec::new();
        let mut decoded: Vec<f32> = Vec::new();
        // One descriptor as floats, and its projection: reused for every row.
        let (mut values, mut projected): (Vec<f32>, Vec<f32>) = (Vec::new(), Vec::new());
        for (row, (img, packed)) in self.model.images.iter().zip(packed_images).enumerate() {
            let mut dim_check = Some(dim);
            let mut float_check = None;
            let feats = read_features(features, img, &mut dim_check, &mut float_check)?;
            let keys = img
                .points2d
                .iter()
                .enumerate()
                .filter_map(|(k, p2d)| self.frame.kept_index(self.model, p2d).map(|_| k));
            row_bytes.clear();
            decoded.clear();
            let mut exact = Vec::new();
            for k in keys {
                if k >= feats.descriptors.count() {
                    bail!("features of image {}: keypoint {k} changed between reads", img.name);
                }
                values.clear();
                extend_with_row(&feats.descriptors, k, &mut values);
                let start = row_bytes.len();
                encoder.encode(&values, &mut projected, &mut row_bytes);
                if sampled.contains(&row) {
                    exact.extend_from_slice(&values);
                    encoder.decode(&row_bytes[start..], dim, &mut decoded);
                }
            }
            if row_bytes.len() != packed.obs_count as usize * encoder.code_row_bytes(dim) {
                bail!("features of image {}: the kept keypoints changed between reads", img.name);
            }
            sink.write(&row_bytes)?;
            if sampled.contains(&row) {
                sample_rows.insert(row, SampleRows { exact, quantised: decoded.clone() });
            }
        }
        Ok(quantisation_recall(&sample_rows, &pair_starts, dim, encoder.code_dim(dim)))
    }
}

/// How the second pass encodes a row.
#[derive(Clone, Copy)]
enum Encoder<'a> {
    /// `int8(round(x / scale))`.
    Int8 { scale: f32 },
    /// `int8(round(W (x - mean) / scale))`; with 4 bits nibbles
    /// `clamp(round(W (x - mean) / (16 scale)), -7, 7)`, two per byte (low nibble first);
    /// with 2 bits codes `clamp(floor(W (x - mean) / (64 scale)) + 2, 0, 3)`, four per byte
    /// (lowest bits first).
    Projected { pca: &'a Pca, scale: f32, bits: u8 },
}

impl Encoder<'_> {
    /// Values of a code.
    fn code_dim(&self, source_dim: usize) -> usize {
        match self {
            Encoder::Int8 { .. } => source_dim,
            Encoder::Projected { pca, .. } => pca.target_dim,
        }
    }

    /// Bytes of a code.
    fn code_row_bytes(&self, source_dim: usize) -> usize {
        match self {
            Encoder::Projected { bits: 4, pca, .. } => pca.target_dim.div_ceil(2),
            Encoder::Projected { bits: 2, pca, .. } => pca.target_dim.div_ceil(4),
            _ => self.code_dim(source_dim),
        }
    }

    /// Appends the code of `values` to `out`.
    fn encode(&self, values: &[f32], projected: &mut Vec<f32>, out: &mut Vec<u8>) {
        let quantise = |v: f32, scale: f32| semloc::matching::round_to_code(v / scale) as u8;
        match *self {
            Encoder::Int8 { scale } => out.extend(values.iter().map(|v| quantise(*v, scale))),
            Encoder::Projected { pca, scale, bits } => {
                projected.resize(pca.target_dim, 0.0);
                pca.project_linear(values, projected);
                match bits {
                    4 => {
                        let nibble = |v: f32| ((v / (16.0 * scale)).round().clamp(-7.0, 7.0) as i8 as u8) & 0x0f;
                        out.extend(
                            projected
                                .chunks(2)
                                .map(|pair| nibble(pair[0]) | pair.get(1).map_or(0, |&high| nibble(high) << 4)),
                        );
                    }
                    2 => {
                        let code = |v: f32| ((v / (64.0 * scale)).floor() + 2.0).clamp(0.0, 3.0) as u8;
                        out.extend(
                            projected
                                .chunks(4)
                                .map(|quad| quad.iter().enumerate().fold(0u8, |b, (j, &v)| b | (code(v) << (2 * j)))),
                        );
                    }
                    _ => out.extend(projected.iter().map(|v| quantise(*v, scale))),
                }
            }
        }
    }

    /// Appends the values `code` stands for (what the matcher compares) to `out`.
    fn decode(&self, code: &[u8], source_dim: usize, out: &mut Vec<f32>) {
        match *self {
            Encoder::Projected { scale, bits: 4, .. } => {
                let nibbles = code.iter().flat_map(|&b| [(b << 4) as i8, (b & 0xf0) as i8]);
                out.extend(nibbles.take(self.code_dim(source_dim)).map(|v| f32::from(v) * scale));
            }
            Encoder::Projected { scale, bits: 2, .. } => {
                let values =
                    code.iter().flat_map(|&b| (0..4).map(move |j| 32 * (2 * i32::from((b >> (2 * j)) & 3) - 3)));
                out.extend(values.take(self.code_dim(source_dim)).map(|v| v as f32 * scale));
            }
            Encoder::Int8 { scale } | Encoder::Projected { scale, .. } => {
                out.extend(code.iter().map(|&b| f32::from(b as i8) * scale));
            }
        }
    }
}

/// Seed of the rotation of `pca64-int4` and `pca128-int2` codes: fixed, so packing is
/// deterministic.
const ROTATION_SEED: u64 = 0x005e_310c_4b17;

/// A random `n x n` orthogonal matrix, row-major: Gram-Schmidt on Gaussian rows.
fn random_rotation(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = semloc::rng::SplitMix64::new(seed);
    let mut rows: Vec<f64> = Vec::with_capacity(n * n);
    while rows.len() < n * n {
        let mut row: Vec<f64> = (0..n).map(|_| rng.normal()).collect();
        for previous in rows.chunks_exact(n) {
            let dot: f64 = row.iter().zip(previous).map(|(a, b)| a * b).sum();
            row.iter_mut().zip(previous).for_each(|(a, b)| *a -= dot * b);
        }
        let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt();
        // A Gaussian row is independent of the others with probability 1; redraw if not.
        if norm > 1e-6 {
            rows.extend(row.iter().map(|v| v / norm));
        }
    }
    rows
}

/// The RMS of the projected training rows' values (their sigma after the rotation).
fn projected_rms(pca: &Pca, training: &[f32]) -> f32 {
    let (mut sum, mut count) = (0f64, 0usize);
    let mut projected = vec![0f32; pca.target_dim];
    for row in training.chunks_exact(pca.source_dim.max(1)) {
        pca.project_linear(row, &mut projected);
        sum += projected.iter().map(|v| f64::from(*v).powi(2)).sum::<f64>();
        count += projected.len();
    }
    let rms = if count > 0 { (sum / count as f64).sqrt() as f32 } else { 0.0 };
    if rms > 0.0 && rms.is_finite() { rms } else { 1.0 }
}

/// What the second pass needs from the first: the images' observation counts, the source
/// descriptor dimension and the encoder.
#[derive(Clone, Copy)]
struct SecondPass<'a> {
    packed_images: &'a [PackedImage],
    dim: usize,
    encoder: Encoder<'a>,
}

/// Images whose rows train the descriptor projection (`pack --descriptors pcaN`).
const PCA_TRAINING_IMAGES: usize = 64;

/// Row `k` of `data` as floats (uint8 values as they are).
fn extend_with_row(data: &DescriptorData, k: usize, out: &mut Vec<f32>) {
    let dim = data.dim();
    match data {
        DescriptorData::U8 { data, .. } => out.extend(data[k * dim..(k + 1) * dim].iter().map(|v| f32::from(*v))),
        DescriptorData::F32 { data, .. } => out.extend_from_slice(&data[k * dim..(k + 1) * dim]),
    }
}

/// The int8 scale of projected rows: the 99.9th percentile of the training rows' projected
/// values over 127 (the rare larger values are clamped).
fn projected_scale(pca: &Pca, training: &[f32]) -> f32 {
    let mut magnitudes: Vec<f32> = Vec::new();
    let mut projected = vec![0f32; pca.target_dim];
    for row in training.chunks_exact(pca.source_dim.max(1)) {
        pca.project_linear(row, &mut projected);
        magnitudes.extend(projected.iter().map(|v| v.abs()));
    }
    magnitudes.sort_by(f32::total_cmp);
    let top = magnitudes.get(magnitudes.len().saturating_sub(1) * 999 / 1000).copied().unwrap_or(0.0);
    if top > 0.0 && top.is_finite() { top / 127.0 } else { 1.0 }
}

/// Image pairs sampled to measure what int8 quantisation costs.
const RECALL_PAIRS: usize = 20;

/// One sampled image's kept descriptor rows: float and dequantised int8.
struct SampleRows {
    exact: Vec<f32>,
    quantised: Vec<f32>,
}

/// First images (rows in image order) of the consecutive pairs `(i, i + 1)`, up to
/// [`RECALL_PAIRS`] of them spread over the map, that [`quantisation_recall`] compares.
fn recall_pair_starts(num_images: usize) -> Vec<usize> {
    if num_images < 2 {
        return Vec::new();
    }
    let step = (num_images - 1).div_ceil(RECALL_PAIRS).max(1);
    (0..num_images - 1).step_by(step).collect()
}

/// The fraction of ratio-test (0.9) matches between the consecutive sampled images (see
/// [`recall_pair_starts`]) found with the float descriptors that the quantised ones find too.
/// `None` when no pair has a match.
fn quantisation_recall(
    rows: &BTreeMap<usize, SampleRows>,
    pair_starts: &[usize],
    dim: usize,
    code_dim: usize,
) -> Option<f64> {
    fn ratio_matches(a: &[f32], b: &[f32], dim: usize) -> Vec<(usize, usize)> {
        let mut out = Vec::new();
        for (qa, row_a) in a.chunks_exact(dim).enumerate() {
            let (mut best, mut second, mut arg) = (f32::INFINITY, f32::INFINITY, 0usize);
            for (qb, row_b) in b.chunks_exact(dim).enumerate() {
                let d: f32 = row_a.iter().zip(row_b).map(|(x, y)| (x - y) * (x - y)).sum();
                if d < best {
                    (second, best, arg) = (best, d, qb);
                } else if d < second {
                    second = d;
                }
            }
            if best < 0.81 * second {
                out.push((qa, arg));
            }
        }
        out
    }
    if dim == 0 || code_dim == 0 {
        return None;
    }
    let (mut kept, mut total) = (0usize, 0usize);
    for i in pair_starts {
        let (Some(a), Some(b)) = (rows.get(i), rows.get(&(i + 1))) else { continue };
        let reference = ratio_matches(&a.exact, &b.exact, dim);
        let found = ratio_matches(&a.quantised, &b.quantised, code_dim);
        total += reference.len();
        kept += reference.iter().filter(|m| found.contains(m)).count();
    }
    (total > 0).then(|| kept as f64 / total as f64)
}

/// Reads one image's features and checks them against the other images' (same
/// dimension, same scalar type, one descriptor per keypoint).
fn read_features(
    features: &mut LoadFeatures<'_>,
    img: &ImageDef,
    descriptor_dim: &mut Option<usize>,
    is_float: &mut Option<bool>,
) -> Result<ImageFeatures> {
    let feats = features(img).with_context(|| format!("features of image {} ({})", img.id, img.name))?;
    if feats.keypoints.len() != feats.descriptors.count() {
        bail!(
            "features of image {}: {} keypoints but {} descriptors",
            img.name,
            feats.keypoints.len(),
            feats.descriptors.count()
        );
    }
    let dim = feats.descriptors.dim();
    if *descriptor_dim.get_or_insert(dim) != dim {
        bail!(
            "features of image {}: descriptor dimension {dim} differs from the other images' {}",
            img.name,
            descriptor_dim.unwrap_or(0)
        );
    }
    let float = matches!(feats.descriptors, DescriptorData::F32 { .. });
    if *is_float.get_or_insert(float) != float {
        bail!("features of image {}: mixes uint8 and float descriptors with other images", img.name);
    }
    Ok(feats)
}

fn pack_global(g: &GlobalDescriptors, images: &[&ImageDef], dims: Option<usize>) -> Result<PackedGlobal> {
    if g.dim == 0 || g.data.len() != g.names.len() * g.dim {
        bail!("global descriptors: {} values for {} names of dimension {}", g.data.len(), g.names.len(), g.dim);
    }
    let rows: HashMap<&str, usize> = g.names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
    let mut db = Vec::with_capacity(images.len() * g.dim);
    for img in images {
        let r = *rows
            .get(img.name.as_str())
            .with_context(|| format!("global descriptors: no descriptor for database image {}", img.name))?;
        let row = &g.data[r * g.dim..(r + 1) * g.dim];
        if !row.iter().all(|v| v.is_finite()) {
            bail!("global descriptors: the descriptor of {} is not finite", img.name);
        }
        db.extend_from_slice(row);
    }
    match dims {
        Some(k) if k != g.dim => {
            let pca = Pca::fit(&db, g.dim, k)?;
            let mut data = vec![0f32; images.len() * k];
            for (i, out) in data.chunks_exact_mut(k).enumerate() {
                pca.project(&db[i * g.dim..(i + 1) * g.dim], out);
            }
            Ok(PackedGlobal { dim: k, data, pca: Some(pca) })
        }
        _ => {
            for row in db.chunks_exact_mut(g.dim) {
                pca::l2_normalize(row);
            }
            Ok(PackedGlobal { dim: g.dim, data: db, pca: None })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{CameraDef, Point2DDef, Point3DDef, TrackElement};
    use glam::DQuat;
    use semloc::geometry::CameraModelId;

    /// Three cameras on a line looking down +Z at four points; point 3 sits on a "car".
    fn scene() -> Reconstruction {
        let mut r = Reconstruction::default();
        r.cameras.insert(
            1,
            CameraDef {
                id: 1,
                model: CameraModelId::SimplePinhole,
                width: 640,
                height: 480,
                params: vec![500.0, 320.0, 240.0],
            },
        );
        let xyz = [[0.0, 0.0, 10.0], [1.0, 0.5, 12.0], [-1.0, -0.5, 9.0], [0.5, 1.0, 11.0]];
        for (i, x) in xyz.iter().enumerate() {
            r.points.insert(
                100 + i as u64,
                Point3DDef { id: 100 + i as u64, xyz: *x, rgb: [0; 3], error: 0.5, track: vec![] },
            );
        }
        for im in 0..3u32 {
            let pose = Pose::from_center(DQuat::IDENTITY, DVec3::new(im as f64 - 1.0, 0.0, 0.0));
            let cam = Camera::new(CameraModelId::SimplePinhole, 640, 480, &[500.0, 320.0, 240.0]).unwrap();
            let mut points2d = vec![Point2DDef { xy: [5.5, 5.5], point3d_id: None }];
            for (i, x) in xyz.iter().enumerate() {
                let px = cam.project(pose.transform(DVec3::from_array(*x))).unwrap();
                let id = 100 + i as u64;
                r.points
                    .get_mut(&id)
                    .unwrap()
                    .track
                    .push(TrackElement { image_id: im + 1, point2d_idx: points2d.len() as u32 });
                points2d.push(Point2DDef { xy: [px.x, px.y], point3d_id: Some(id) });
            }
            r.images
                .insert(im + 1, ImageDef { id: im + 1, name: format!("db/{im}.jpg"), camera_id: 1, pose, points2d });
        }
        r
    }

    fn features(img: &ImageDef) -> Result<ImageFeatures> {
        let keypoints = img.points2d.iter().map(|p| [p.xy[0] as f32, p.xy[1] as f32]).collect();
        let data =
            (0..img.points2d.len()).flat_map(|k| std::iter::repeat_n((k * 10 + img.id as usize) as u8, 4)).collect();
        Ok(ImageFeatures { keypoints, descriptors: DescriptorData::U8 { dim: 4, data } })
    }

    #[test]
    fn compiles_labels_visibility_and_observations() {
        let recon = scene();
        let mut feats = features;
        // Everything is building (2) except the pixel region around point 103 ("car").
        let labels = |img: &ImageDef| -> Result<Box<dyn Fn([f64; 2]) -> u8>> {
            let cam = Camera::new(CameraModelId::SimplePinhole, 640, 480, &[500.0, 320.0, 240.0]).unwrap();
            let car = cam.project(img.pose.transform(DVec3::new(0.5, 1.0, 11.0))).unwrap();
            Ok(Box::new(
                move |px: [f64; 2]| if (px[0] - car.x).abs() < 2.0 && (px[1] - car.y).abs() < 2.0 { 13 } else { 2 },
            ))
        };
        let map = compile(
            &recon,
            PackSources { features: &mut feats, labels: Some(&labels), global: None },
            &PackOptions::default(),
        )
        .unwrap();
        assert_eq!(map.stats.points_in, 4);
        assert_eq!(map.stats.points_dynamic, 1);
        assert_eq!(map.points.len(), 3);
        assert!(map.points.iter().all(|p| p.label == 2));
        assert_eq!(map.observations.len(), 9, "3 kept points x 3 images");
        assert_eq!(map.descriptors.len(), 9 * 4);
        let descriptors = map.descriptors.in_memory().expect("no spill folder given");
        // Observations keep their descriptors: image 1's keypoint k has value k*10+1.
        let img0 = &map.images[0];
        assert_eq!((img0.obs_start, img0.obs_count), (0, 3));
        assert_eq!(descriptors[0], 11);
        // Local frame: the pose maps local points like the original maps world points.
        let world = DVec3::new(0.0, 0.0, 10.0);
        let orig = recon.images[&1].pose.transform(world);
        let local = img0.pose_local.transform(world - map.origin);
        assert!((orig - local).length() < 1e-9);
        // Eq. 1 statistics: point at (0,0,10) seen from x = -1, 0, 1.
        let p = map.points.iter().find(|p| (p.position[2] as f64 + map.origin.z - 10.0).abs() < 1e-4).unwrap();
        assert!((p.d_min - 10.0).abs() < 1e-4 && (p.d_max - 101f32.sqrt()).abs() < 1e-4);
        assert!(*map.grid_cells.last().unwrap() as usize == map.points.len());
    }

    /// Spilled descriptors are streamed into exactly the bytes `write_map` writes from
    /// memory, for every descriptor storage and with sections after the descriptors.
    #[test]
    fn spilled_descriptors_write_the_same_bytes() {
        let recon = scene();
        let float_features = |img: &ImageDef| -> Result<ImageFeatures> {
            let f = features(img)?;
            let DescriptorData::U8 { dim, data } = f.descriptors else { unreachable!() };
            let data = data.iter().enumerate().map(|(i, &v)| v as f32 * 0.37 - (i % 5) as f32).collect();
            Ok(ImageFeatures { keypoints: f.keypoints, descriptors: DescriptorData::F32 { dim, data } })
        };
        let global = GlobalDescriptors {
            names: (0..3).map(|i| format!("db/{i}.jpg")).collect(),
            dim: 4,
            data: vec![1.0, 0.2, 0.3, 0.1, 0.1, 1.0, 0.4, 0.2, 0.5, 0.3, 1.0, 0.7],
        };
        let spill = tempfile::tempdir().unwrap();
        for (float, encoding) in
            [(false, DescriptorEncoding::F16), (true, DescriptorEncoding::F16), (true, DescriptorEncoding::Int8)]
        {
            let mut bytes = Vec::new();
            for spill_dir in [None, Some(spill.path().to_path_buf())] {
                let opts = PackOptions {
                    descriptor_encoding: encoding,
                    global_dims: Some(2),
                    spill_dir: spill_dir.clone(),
                    ..PackOptions::default()
                };
                let mut feats: Box<LoadFeatures> = if float { Box::new(float_features) } else { Box::new(features) };
                let map =
                    compile(&recon, PackSources { features: &mut *feats, labels: None, global: Some(&global) }, &opts)
                        .unwrap();
                assert_eq!(map.descriptors.in_memory().is_none(), spill_dir.is_some());
                let mut out = Vec::new();
                let summary = write::write_packed(&map, r#"{"test":1}"#, &mut out).unwrap();
                assert_eq!(summary.total_bytes, out.len() as u64);
                semloc::map::Map::from_bytes(out.as_slice()).unwrap().verify().unwrap();
                bytes.push((out, summary));
            }
            assert!(bytes[0].0 == bytes[1].0, "float {float} {encoding:?}: spilled and in-memory maps differ");
            assert_eq!(bytes[0].1, bytes[1].1, "float {float} {encoding:?}: summaries differ");
        }
    }

    #[test]
    fn mismatched_features_are_refused() {
        let recon = scene();
        let mut shifted = |img: &ImageDef| {
            let mut f = features(img)?;
            f.keypoints.iter_mut().for_each(|k| k[0] += 10.0);
            Ok(f)
        };
        let err = compile(
            &recon,
            PackSources { features: &mut shifted, labels: None, global: None },
            &PackOptions::default(),
        )
        .unwrap_err();
        assert!(format!("{err:#}").contains("do not belong to this model"), "{err:#}");
    }
}

#[cfg(test)]
mod recall_tests {
    use super::*;

    #[test]
    fn int8_recall_is_measured_on_float_descriptors() {
        // Two images whose 20 float descriptors match one to one.
        let mut rng = semloc::rng::SplitMix64::new(9);
        let base: Vec<f32> = (0..20 * 8).map(|_| rng.normal() as f32).collect();
        let shifted: Vec<f32> = base.iter().map(|v| v + 0.01).collect();
        let coarse = |rows: &[f32]| -> Vec<f32> { rows.iter().map(|v| (v * 0.5).round() * 2.0).collect() };
        let exact = BTreeMap::from([
            (0, SampleRows { exact: base.clone(), quantised: base.clone() }),
            (1, SampleRows { exact: shifted.clone(), quantised: shifted.clone() }),
        ]);
        assert_eq!(quantisation_recall(&exact, &[0], 8, 8), Some(1.0));
        // Coarse quantisation loses matches.
        let lossy = BTreeMap::from([
            (0, SampleRows { exact: base.clone(), quantised: coarse(&base) }),
            (1, SampleRows { exact: shifted.clone(), quantised: coarse(&shifted) }),
        ]);
        let r = quantisation_recall(&lossy, &[0], 8, 8).unwrap();
        assert!(r < 1.0, "{r}");
        assert_eq!(quantisation_recall(&lossy, &[], 8, 8), None, "no pair, no estimate");
    }

    #[test]
    fn recall_pairs_are_spread_and_disjoint() {
        assert!(recall_pair_starts(1).is_empty());
        assert_eq!(recall_pair_starts(3), vec![0, 1]);
        let starts = recall_pair_starts(1000);
        assert!(starts.len() <= RECALL_PAIRS && starts.len() >= RECALL_PAIRS - 1, "{starts:?}");
        assert!(starts.windows(2).all(|w| w[1] >= w[0] + 2), "{starts:?}");
    }
}
