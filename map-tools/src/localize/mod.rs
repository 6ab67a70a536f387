//! Batch localization helpers shared by `localize`, `demo` and `bench`: loaded queries,
//! descriptor encoding in the map's format, per-query statistics and debug pictures.

pub mod debug;

use anyhow::{Result, bail};
use semloc::geometry::Camera;
use semloc::map::Map;
use semloc::matching::DescriptorKind;
use semloc::pipeline::{LocalizeError, Localization, Mode};
use serde_json::{Value, json};

use crate::model::{DescriptorData, LabelImage};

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
}

/// Encodes query descriptors the way the map stores its own: uint8 as they are, floats
/// as float16 bits or int8 with the map's scale.
pub fn encode_descriptors(data: &DescriptorData, kind: DescriptorKind, scale: f32) -> Result<Vec<u8>> {
    Ok(match (data, kind) {
        (DescriptorData::U8 { data, .. }, DescriptorKind::U8) => data.clone(),
        (DescriptorData::F32 { data, .. }, DescriptorKind::F16) => data.iter().flat_map(|v| half::f16::from_f32(*v).to_bits().to_le_bytes()).collect(),
        (DescriptorData::F32 { data, .. }, DescriptorKind::I8) => {
            let s = if scale > 0.0 { scale } else { 1.0 };
            data.iter().map(|v| (v / s).round().clamp(-127.0, 127.0) as i8 as u8).collect()
        }
        (DescriptorData::U8 { .. }, k) => bail!("the query has uint8 descriptors but the map stores {k:?}: use the same feature extractor for map and queries"),
        (DescriptorData::F32 { .. }, k) => bail!("the query has float descriptors but the map stores {k:?}: use the same feature extractor for map and queries"),
    })
}

/// The STATS line of one query: name, mode, success, inliers, per-stage microseconds,
/// and the candidates with their semantic scores.
pub fn stats_json<D: AsRef<[u8]>>(name: &str, mode: Mode, result: &Result<Localization, LocalizeError>, map: &Map<D>) -> Value {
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
            json!({
                "name": name,
                "mode": mode.name(),
                "success": loc.success(),
                "inliers": loc.inliers,
                "pooled_matches": loc.pooled_matches,
                "iterations": loc.iterations,
                "degraded": loc.degraded,
                "pose": loc.pose.map(|p| p.to_wxyz_t().to_vec()),
                "micros": {
                    "retrieval": t.retrieval_us,
                    "matching": t.matching_us,
                    "temporary_pose": t.temporary_pose_us,
                    "semantic": t.semantic_us,
                    "candidates_wall": t.candidates_wall_us,
                    "pooling": t.pooling_us,
                    "final_ransac": t.final_ransac_us,
                    "refinement": t.refinement_us,
                    "total": t.total_us,
                },
                "candidates": candidates,
            })
        }
    }
}
