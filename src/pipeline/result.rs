//! What a localization returns: the pose, the evidence, and where the time went.

use std::time::Instant;

use crate::geometry::{Pose, PoseCovariance};
use crate::pipeline::integrity::{Evidence, Status};
use crate::ransac::StopReason;

/// Largest number of candidates a result reports (a compile-time bound, so results are
/// returned by value without allocation). Configured capacities above it are clamped.
pub const MAX_REPORTED_CANDIDATES: usize = 128;

/// Microseconds from `since` to now, as [`StageTimings`] counts them.
pub(super) fn micros(since: Instant) -> u64 {
    since.elapsed().as_micros() as u64
}

/// Microseconds spent per stage of one query.
///
/// Retrieval, pooling, final RANSAC and refinement are wall time. Matching, temporary
/// poses and semantic scoring run per candidate on the worker threads: their times are
/// summed over candidates (CPU time), and `candidates_wall` is the wall time of that
/// parallel phase.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StageTimings {
    /// Global-descriptor retrieval (PCA projection and top-k).
    pub retrieval_us: u64,
    /// A compressed map's projection of the query's local descriptors into its code (0 for
    /// a map that stores descriptors as they are); wall time, part of `candidates_wall_us`.
    pub projection_us: u64,
    /// Descriptor matching and lifting to 2D-3D, summed over candidates.
    pub matching_us: u64,
    /// Temporary pose RANSAC, summed over candidates.
    pub temporary_pose_us: u64,
    /// Semantic scoring, summed over candidates.
    pub semantic_us: u64,
    /// Wall time of the per-candidate phase (the query's preparation, then every candidate).
    pub candidates_wall_us: u64,
    /// Pooling and weighting of the matches.
    pub pooling_us: u64,
    /// Final weighted RANSAC (including its local optimisation).
    pub final_ransac_us: u64,
    /// Final refinement on the inliers.
    pub refinement_us: u64,
    /// The pose's integrity: evidence, covariance and confidence.
    pub integrity_us: u64,
    /// The whole query.
    pub total_us: u64,
}

/// One retrieved (or given) database image and what the localizer made of it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CandidateResult {
    /// Map image index.
    pub image: u32,
    /// Retrieval similarity (dot product of unit descriptors; NaN for given candidates).
    pub retrieval_score: f32,
    /// 2D-3D matches after the ratio test.
    pub matches: u32,
    /// Matches dropped at the per-candidate capacity.
    pub matches_dropped: u32,
    /// Temporary pose (world-to-camera, world frame), if one was found.
    pub temporary_pose: Option<Pose>,
    /// Inliers of the temporary pose.
    pub inliers: u32,
    /// Semantic score: map points passing Eq. (1) whose label agrees with the query's
    /// label image at their projection.
    pub semantic_score: u32,
    /// Map points that passed Eq. (1) and projected into the image with a usable label.
    pub semantic_projected: u32,
    /// Whether the scoring stopped at the projected-point budget.
    pub semantic_truncated: bool,
    /// Normalised sampling weight of this candidate's matches in the final RANSAC.
    pub weight: f64,
}

impl CandidateResult {
    /// A candidate that was not (or not yet) processed.
    pub fn empty(image: u32, retrieval_score: f32) -> Self {
        Self {
            image,
            retrieval_score,
            matches: 0,
            matches_dropped: 0,
            temporary_pose: None,
            inliers: 0,
            semantic_score: 0,
            semantic_projected: 0,
            semantic_truncated: false,
            weight: 0.0,
        }
    }
}

/// The outcome of one query.
#[derive(Clone, Debug, PartialEq)]
pub struct Localization {
    /// The reported pose (world-to-camera, world frame): the final estimate when its
    /// confidence reaches [`crate::LocalizerConfig::min_confidence`].
    pub pose: Option<Pose>,
    /// Localized, rejected (with the reason) or not localized.
    pub status: Status,
    /// The final estimate (world-to-camera, world frame) whether reported or not: a
    /// rejected pose stays here for debugging.
    pub estimate: Option<Pose>,
    /// The calibrated probability that `estimate` is right (within 5 m and 10 deg), in
    /// [0, 1]; 0 without an estimate.
    pub confidence: f64,
    /// Covariance of `estimate` (see [`PoseCovariance`] for the parametrisation and frame).
    pub covariance: Option<PoseCovariance>,
    /// What the confidence is computed from.
    pub evidence: Evidence,
    /// What the query's prior did, when it had one.
    pub prior: Option<PriorOutcome>,
    /// The final estimate is the final RANSAC's second mode: its first pose was rejected,
    /// and the second mode, refined and judged the same way, was reported
    /// ([`crate::LocalizerConfig::second_mode_retry`]).
    pub from_second_mode: bool,
    /// Final inliers.
    pub inliers: u32,
    /// Pooled 2D-3D matches the final RANSAC saw.
    pub pooled_matches: u32,
    /// Final RANSAC iterations.
    pub iterations: u32,
    /// Why the final RANSAC stopped.
    pub stopped_by: Option<StopReason>,
    /// Candidates in retrieval order.
    pub candidates: heapless::Vec<CandidateResult, MAX_REPORTED_CANDIDATES>,
    /// Time per stage.
    pub timings: StageTimings,
    /// Stages were cut short: the deadline passed, or the matching budget
    /// ([`crate::pipeline::LocalizerConfig::matching_budget_pairs`]) left lower-ranked
    /// candidates unmatched.
    pub degraded: bool,
    /// Query features beyond the capacity, ignored.
    pub features_truncated: u32,
    /// Pooled matches beyond the capacity, ignored.
    pub pooled_truncated: u32,
}

impl Localization {
    /// Nothing found yet: no pose, no candidates, zero timings.
    pub fn empty() -> Self {
        Self {
            pose: None,
            status: Status::NotLocalized,
            estimate: None,
            confidence: 0.0,
            covariance: None,
            evidence: Evidence::default(),
            prior: None,
            from_second_mode: false,
            inliers: 0,
            pooled_matches: 0,
            iterations: 0,
            stopped_by: None,
            candidates: heapless::Vec::new(),
            timings: StageTimings::default(),
            degraded: false,
            features_truncated: 0,
            pooled_truncated: 0,
        }
    }

    /// Whether the query was localized.
    pub fn success(&self) -> bool {
        self.pose.is_some()
    }
}

/// What a prior did to one query.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PriorOutcome {
    /// Database images inside the prior's retrieval gate.
    pub gated_images: u32,
    /// The gated run found no pose agreeing with the prior and the query ran again with
    /// global retrieval.
    pub fell_back: bool,
    /// Mahalanobis distance (in standard deviations, with the check margin) of the final
    /// estimate's camera centre from the prior; `None` without an estimate.
    pub distance: Option<f64>,
    /// Whether the final estimate agrees with the prior (`distance <= gate_sigmas`).
    pub agrees: bool,
}
