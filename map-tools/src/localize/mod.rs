//! Batch localization helpers shared by `localize`, `demo` and `bench`: loaded queries,
//! descriptor encoding in the map's format, per-query statistics and debug pictures.

pub mod debug;
pub mod method;
pub mod priors;
mod thresholds;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use semloc::geometry::Camera;
use semloc::map::Map;
use semloc::matching::DescriptorKind;
use semloc::pipeline::{Localization, Mode, Query, QueryError, Status};
use semloc::semantics::LabelView;
use serde_json::{Value, json};

use crate::dataset::DatasetPaths;
use crate::import::colmap_db::{ColmapDatabase, FeatureSource};
use crate::import::global::read_global_descriptors;
use crate::import::hloc_features::HlocFeatures;
use crate::import::labels::{LabelFormat, label_path, read_label_png};
use crate::import::text::{read_pairs, read_queries_with_intrinsics};
use crate::model::{DescriptorData, LabelImage};

pub use thresholds::Thresholds;

/// One query with everything the localizer needs, loaded before the timed loop.
#[derive(Clone, Debug)]
pub struct LoadedQuery {
    /// Image name.
    pub name: String,
    /// Intrinsics.
    pub camera: Camera,
    /// Keypoints, pixels (COLMAP convention).
    pub keypoints: Vec<[f32; 2]>,
    /// Descriptors in the map's encoding.
    pub descriptors: Vec<u8>,
    /// Label image, if any.
    pub labels: Option<LabelImage>,
    /// Global descriptor, if retrieval is by the map.
    pub global: Option<Vec<f32>>,
    /// Candidate map images from a pairs file, if given.
    pub candidates: Option<Vec<u32>>,
    /// The query's position prior (map frame), if given.
    pub prior: Option<semloc::pipeline::Prior>,
}

impl LoadedQuery {
    /// The localizer's view of this query (borrows every buffer).
    pub fn as_query(&self) -> Query<'_> {
        Query {
            camera: self.camera,
            keypoints: &self.keypoints,
            descriptors: &self.descriptors,
            global: self.global.as_deref(),
            candidates: self.candidates.as_deref(),
            labels: self.labels.as_ref().and_then(|l| LabelView::new(l.width, l.height, &l.data)),
            prior: self.prior,
        }
    }

    /// Heap bytes this query holds (keypoints, descriptors, labels, global, candidates).
    pub fn heap_bytes(&self) -> usize {
        self.name.capacity()
            + self.keypoints.capacity() * size_of::<[f32; 2]>()
            + self.descriptors.capacity()
            + self.labels.as_ref().map_or(0, |l| l.data.capacity())
            + self.global.as_ref().map_or(0, |g| g.capacity() * 4)
            + self.candidates.as_ref().map_or(0, |c| c.capacity() * 4)
    }
}

/// Where a batch of queries comes from.
#[derive(Clone, Debug, Default)]
pub struct QuerySources {
    /// hloc `queries_with_intrinsics.txt`.
    pub queries: PathBuf,
    /// COLMAP database with the queries' features.
    pub database: Option<PathBuf>,
    /// hloc features.h5 with the queries' features (when no database).
    pub features: Option<PathBuf>,
    /// Folder of query label PNGs (Cityscapes trainIds).
    pub labels: Option<PathBuf>,
    /// Global descriptors of the queries.
    pub global: Option<PathBuf>,
    /// Retrieval pairs (`query db` per line) instead of global descriptors.
    pub pairs: Option<PathBuf>,
    /// Refuse queries without a label image (the semantic mode needs them).
    pub require_labels: bool,
}

impl QuerySources {
    /// The sources of a dataset folder (see [`crate::dataset`]): its queries, database,
    /// labels and global descriptors, where present.
    pub fn for_dataset(dir: &Path, require_labels: bool) -> Self {
        let d = DatasetPaths::new(dir);
        let existing = |p: &Path| p.exists().then(|| p.to_path_buf());
        Self {
            queries: d.queries.clone(),
            database: Some(d.database.clone()),
            features: None,
            labels: existing(&d.labels),
            global: existing(&d.global),
            pairs: None,
            require_labels,
        }
    }
}

/// Loads every query of `sources` with its features (encoded as `map` stores its own),
/// label image, global descriptor or candidates. Errors name the file and the query.
pub fn load_queries<D: AsRef<[u8]>>(sources: &QuerySources, map: &Map<D>) -> Result<Vec<LoadedQuery>> {
    let image_index: HashMap<&str, u32> =
        (0..map.images().len()).filter_map(|i| map.image_name(i).map(|n| (n, i as u32))).collect();
    let queries_path = &sources.queries;
    let labels_dir = &sources.labels;

    let queries = read_queries_with_intrinsics(queries_path)?;
    let mut source: Box<dyn FeatureSource> = match (&sources.database, &sources.features) {
        (Some(db), _) => Box::new(ColmapDatabase::open(db)?),
        (None, Some(h5)) => Box::new(HlocFeatures::open(h5)?),
        (None, None) => bail!("give the queries' features: --database DB or --features H5 (or --dataset DIR)"),
    };
    let global = match &sources.global {
        Some(p) => {
            Some(read_global_descriptors(p).with_context(|| format!("reading global descriptors {}", p.display()))?)
        }
        None => None,
    };
    let global_rows: HashMap<&str, usize> =
        global.as_ref().map(|g| g.names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect()).unwrap_or_default();
    let mut pairs: HashMap<String, Vec<u32>> = HashMap::new();
    if let Some(p) = &sources.pairs {
        for (q, db) in read_pairs(p)? {
            let idx = *image_index
                .get(db.as_str())
                .with_context(|| format!("{}: database image {db} is not in the map", p.display()))?;
            pairs.entry(q).or_default().push(idx);
        }
    }
    if global.is_none() && sources.pairs.is_none() {
        bail!("give retrieval: --global PATH or --pairs FILE (or --dataset DIR with global descriptors)");
    }

    // Queries are given in the source encoding of a map with compressed descriptors.
    let kind = map.query_descriptor_kind();
    let scale = map.meta().descriptor_scale.get();
    let mut loaded = Vec::with_capacity(queries.len());
    for q in &queries {
        let camera = semloc::geometry::Camera::new(
            q.camera.model,
            q.camera.width as u32,
            q.camera.height as u32,
            &q.camera.params,
        )
        .with_context(|| format!("{}: query {}", queries_path.display(), q.name))?;
        let features = source.features_by_name(&q.name).with_context(|| format!("features of query {}", q.name))?;
        let descriptors = encode_descriptors(&features.descriptors, kind, scale)
            .with_context(|| format!("descriptors of query {}", q.name))?;
        let labels = match (labels_dir, sources.require_labels) {
            (Some(dir), _) => {
                let path = label_path(dir, &q.name);
                if path.exists() {
                    Some(read_label_png(&path, LabelFormat::TrainIds)?)
                } else if sources.require_labels {
                    bail!("label image {} of query {} is missing (the semantic mode needs it)", path.display(), q.name);
                } else {
                    None
                }
            }
            (None, true) => {
                bail!("the semantic mode needs query label images: give --labels DIR (or use --mode plain)")
            }
            (None, _) => None,
        };
        let global = match (&global, global_rows.get(q.name.as_str())) {
            (Some(g), Some(&row)) => Some(g.data[row * g.dim..(row + 1) * g.dim].to_vec()),
            (Some(_), None) => bail!("global descriptors: no descriptor for query {}", q.name),
            (None, _) => None,
        };
        let candidates =
            if sources.pairs.is_some() { Some(pairs.get(&q.name).cloned().unwrap_or_default()) } else { None };
        loaded.push(LoadedQuery {
            name: q.name.clone(),
            camera,
            keypoints: features.keypoints,
            descriptors,
            labels,
            global,
            candidates,
            prior: None,
        });
    }

    Ok(loaded)
}

/// Encodes query descriptors the way the map stores its own: uint8 as they are, floats
/// as float16 bits or int8 with the map's scale.
pub fn encode_descriptors(data: &DescriptorData, kind: DescriptorKind, scale: f32) -> Result<Vec<u8>> {
    Ok(match (data, kind) {
        (DescriptorData::U8 { data, .. }, DescriptorKind::U8) => data.clone(),
        (DescriptorData::F32 { data, .. }, DescriptorKind::F16) => {
            data.iter().flat_map(|v| half::f16::from_f32(*v).to_bits().to_le_bytes()).collect()
        }
        (DescriptorData::F32 { data, .. }, DescriptorKind::I8) => {
            let s = if scale > 0.0 { scale } else { 1.0 };
            data.iter().map(|v| semloc::matching::round_to_code(v / s) as u8).collect()
        }
        (DescriptorData::U8 { .. }, k) => bail!(
            "the query has uint8 descriptors but the map stores {k:?}: use the same feature extractor for map and queries"
        ),
        (DescriptorData::F32 { .. }, k) => bail!(
            "the query has float descriptors but the map stores {k:?}: use the same feature extractor for map and queries"
        ),
    })
}

/// The STATS line of one query: name, mode, success, inliers, per-stage microseconds,
/// and the candidates with their semantic scores.
pub fn stats_json<D: AsRef<[u8]>>(
    name: &str,
    mode: Mode,
    result: &Result<Localization, QueryError>,
    map: &Map<D>,
) -> Value {
    match result {
        Err(e) => json!({ "name": name, "mode": mode.name(), "success": false, "error": e.to_string() }),
        Ok(loc) => {
            let t = &loc.timings;
            let candidates: Vec<Value> = loc
                .candidates
                .iter()
                .map(|c| {
                    json!({
                        "image": map.image_name(c.image as usize).unwrap_or("?"),
                        "retrieval_score": if c.retrieval_score.is_finite() { json!(c.retrieval_score) } else { Value::Null },
                        "matches": c.matches,
                        "inliers": c.inliers,
                        "semantic_score": c.semantic_score,
                        "semantic_projected": c.semantic_projected,
                        "weight": c.weight,
                        "temporary_pose": c.temporary_pose.map(|p| p.to_wxyz_t().to_vec()),
                    })
                })
                .collect();
            let e = &loc.evidence;
            json!({
                "name": name,
                "mode": mode.name(),
                "success": loc.success(),
                "status": loc.status.name(),
                "rejected_because": match loc.status {
                    Status::Rejected(reason) => json!(reason.name()),
                    _ => Value::Null,
                },
                "confidence": loc.confidence,
                "estimate": loc.estimate.map(|p| p.to_wxyz_t().to_vec()),
                "covariance": loc.covariance.map(|c| c.matrix.iter().flatten().copied().collect::<Vec<f64>>()),
                "evidence": {
                    "inliers": e.inliers,
                    "inlier_ratio": e.inlier_ratio,
                    "spread": e.spread,
                    "semantic_agreement": e.semantic_agreement,
                    "semantic_points": e.semantic_points,
                    "prior_distance": e.prior_distance,
                    "residual_ratio": e.residual_ratio,
                    "position_sigma": e.position_sigma,
                    "second_mode": e.second_mode.map(|m| json!({
                        "pose": m.pose.to_wxyz_t().to_vec(),
                        "inliers": m.inliers,
                        "inlier_ratio": m.inlier_ratio,
                        "weight_ratio": m.weight_ratio,
                        "distance": m.distance,
                        "semantic_agreement": m.semantic_agreement,
                    })),
                    "features": e.features().to_vec(),
                },
                "prior": loc.prior.map(|p| json!({
                    "gated_images": p.gated_images,
                    "fell_back": p.fell_back,
                    "distance": p.distance,
                    "agrees": p.agrees,
                })),
                "from_second_mode": loc.from_second_mode,
                "inliers": loc.inliers,
                "pooled_matches": loc.pooled_matches,
                "iterations": loc.iterations,
                "degraded": loc.degraded,
                "pose": loc.pose.map(|p| p.to_wxyz_t().to_vec()),
                "micros": {
                    "retrieval": t.retrieval_us,
                    "projection": t.projection_us,
                    "matching": t.matching_us,
                    "temporary_pose": t.temporary_pose_us,
                    "semantic": t.semantic_us,
                    "candidates_wall": t.candidates_wall_us,
                    "pooling": t.pooling_us,
                    "final_ransac": t.final_ransac_us,
                    "refinement": t.refinement_us,
                    "integrity": t.integrity_us,
                    "total": t.total_us,
                },
                "candidates": candidates,
            })
        }
    }
}
