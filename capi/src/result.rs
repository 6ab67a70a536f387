//! The result of one localization, as plain structs.

use std::mem::MaybeUninit;

use runtime::Pose;
use runtime::pipeline::{CandidateResult, Localization, RejectReason, Status};

/// A camera pose, world to camera, COLMAP's convention: `x_cam = R * X_world + t`, with `R`
/// the rotation of the unit quaternion `quat_wxyz` (Hamilton, w first) and `t` the
/// translation, in the map's world frame and units. The camera centre is `-R^T t`.
/// Poses the library writes have `quat_wxyz[0] >= 0`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct semloc_pose {
    /// Rotation world to camera, `w, x, y, z`.
    pub quat_wxyz: [f64; 4],
    /// Translation world to camera.
    pub translation: [f64; 3],
}

impl From<&Pose> for semloc_pose {
    fn from(p: &Pose) -> Self {
        let t = p.translation;
        Self { quat_wxyz: p.quat_wxyz(), translation: [t.x, t.y, t.z] }
    }
}

/// What a localization found.
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum semloc_outcome {
    /// No pose: no candidate matched, or the final RANSAC found too few inliers.
    #[default]
    SEMLOC_NOT_LOCALIZED = 0,
    /// A pose is reported (`has_pose`).
    SEMLOC_LOCALIZED = 1,
    /// A pose was found but not reported (`reject_reason`); it is in `estimate`.
    SEMLOC_REJECTED = 2,
}

/// Why a pose was not reported (`SEMLOC_REJECTED`).
#[repr(u32)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum semloc_reject_reason {
    /// Not rejected.
    #[default]
    SEMLOC_REJECT_NONE = 0,
    /// Too little geometric support (few inliers, a low ratio, inliers in one corner).
    SEMLOC_REJECT_FEW_INLIERS = 1,
    /// A distinct hypothesis explains nearly as much (an aliased place).
    SEMLOC_REJECT_SECOND_MODE = 2,
    /// The pose's surroundings disagree with the query's labels.
    SEMLOC_REJECT_SEMANTIC_DISAGREEMENT = 3,
    /// The pose lies outside the prior's gate.
    SEMLOC_REJECT_PRIOR_DISAGREEMENT = 4,
}

/// One retrieved (or given) database image and what the localizer made of it.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct semloc_candidate {
    /// Map image index.
    pub image: u32,
    /// Retrieval similarity (NaN for candidates given in the query).
    pub retrieval_score: f32,
    /// 2D-3D matches after the ratio test.
    pub matches: u32,
    /// Inliers of the temporary pose.
    pub inliers: u32,
    /// Semantic score: projected map points whose label agrees with the label image.
    pub semantic_score: u32,
    /// Map points projected onto a usable label.
    pub semantic_projected: u32,
    /// Normalised sampling weight of its matches in the final RANSAC.
    pub weight: f64,
    /// Whether `temporary_pose` holds the candidate's temporary pose.
    pub has_temporary_pose: bool,
    /// The temporary pose (world to camera, world frame).
    pub temporary_pose: semloc_pose,
}

/// Microseconds per stage. Matching, temporary poses and semantic scoring are summed over
/// the candidates (CPU time); `candidates_wall_us` is the wall time of that phase.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct semloc_timings {
    /// Global-descriptor retrieval.
    pub retrieval_us: u64,
    /// A compressed map's projection of the query's descriptors into its code, on the
    /// workers (wall time, part of `candidates_wall_us`); 0 for a map that stores
    /// descriptors as they are.
    pub projection_us: u64,
    /// Descriptor matching, summed over candidates.
    pub matching_us: u64,
    /// Temporary-pose RANSAC, summed over candidates.
    pub temporary_pose_us: u64,
    /// Semantic scoring, summed over candidates.
    pub semantic_us: u64,
    /// Wall time of the per-candidate phase.
    pub candidates_wall_us: u64,
    /// Pooling and weighting of the matches.
    pub pooling_us: u64,
    /// Final weighted RANSAC.
    pub final_ransac_us: u64,
    /// Final refinement.
    pub refinement_us: u64,
    /// Evidence, covariance and confidence.
    pub integrity_us: u64,
    /// The whole call.
    pub total_us: u64,
}

/// What the confidence is computed from.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct semloc_evidence {
    /// Final inliers over pooled matches.
    pub inlier_ratio: f64,
    /// Share of an 8 x 8 grid over the image holding a final inlier, 0..1.
    pub spread: f64,
    /// Whether `semantic_agreement` is set (semantic mode).
    pub has_semantic_agreement: bool,
    /// Label-consistent over projected map points at the final pose.
    pub semantic_agreement: f64,
    /// Whether a distinct second hypothesis exists.
    pub has_second_mode: bool,
    /// Pooled matches the second hypothesis explains.
    pub second_mode_inliers: u32,
    /// Those relative to the final pose's.
    pub second_mode_inlier_ratio: f64,
    /// Distance of its camera centre from the final one, map units.
    pub second_mode_distance: f64,
}

/// What the query's prior did.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct semloc_prior_outcome {
    /// Whether the query had a prior (the other fields are 0 otherwise).
    pub had_prior: bool,
    /// Database images inside the prior's gate.
    pub gated_images: u32,
    /// The gated run found no agreeing pose and the query ran again globally.
    pub fell_back: bool,
    /// Whether `distance` is set (there is an estimate).
    pub has_distance: bool,
    /// Mahalanobis distance of the estimate's camera centre from the prior, sigmas.
    pub distance: f64,
    /// Whether the estimate agrees with the prior.
    pub agrees: bool,
}

/// The result of `semloc_localize`. The caller sets `candidates` and
/// `candidates_capacity` (NULL and 0 for none); the call writes every other field (on
/// failure too: an empty result), and up to `candidates_capacity` candidates.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct semloc_result {
    /// In: where to write the top candidates, in retrieval order.
    pub candidates: *mut semloc_candidate,
    /// In: how many `candidates` can hold.
    pub candidates_capacity: usize,
    /// Candidates written to `candidates`: `min(candidates_capacity, total_candidates)`.
    pub num_candidates: usize,
    /// Candidates the localizer considered.
    pub total_candidates: usize,
    /// Localized, rejected or not localized.
    pub outcome: semloc_outcome,
    /// Why, when rejected.
    pub reject_reason: semloc_reject_reason,
    /// Whether `pose` holds the reported pose (`SEMLOC_LOCALIZED`).
    pub has_pose: bool,
    /// The reported pose.
    pub pose: semloc_pose,
    /// Whether `estimate` holds the final estimate (reported or not).
    pub has_estimate: bool,
    /// The final estimate, also when it was rejected.
    pub estimate: semloc_pose,
    /// Calibrated probability that `estimate` is right (within 5 m and 10 deg), 0..1.
    pub confidence: f64,
    /// `estimate` is the final RANSAC's second mode: the first pose was rejected, and its
    /// second mode, refined and judged the same way, was reported (`second_mode_retry`).
    pub from_second_mode: bool,
    /// Whether `covariance` is set.
    pub has_covariance: bool,
    /// Covariance of `estimate`, 6 x 6 row-major, world frame: the orientation error as a
    /// rotation vector (3, radians, `R_cam_to_world_true = exp([theta]x) R_cam_to_world`),
    /// then the camera centre's error (3, map units).
    pub covariance: [f64; 36],
    /// Final inliers.
    pub inliers: u32,
    /// Pooled 2D-3D matches the final RANSAC saw.
    pub pooled_matches: u32,
    /// Stages were cut short (deadline or matching budget).
    pub degraded: bool,
    /// Query features beyond `max_query_features`, ignored.
    pub features_truncated: u32,
    /// What the confidence is computed from.
    pub evidence: semloc_evidence,
    /// What the prior did.
    pub prior: semloc_prior_outcome,
    /// Microseconds per stage.
    pub timings: semloc_timings,
}

impl semloc_result {
    /// An empty result keeping the caller's candidate buffer.
    pub fn empty(candidates: *mut semloc_candidate, candidates_capacity: usize) -> Self {
        Self {
            candidates,
            candidates_capacity,
            num_candidates: 0,
            total_candidates: 0,
            outcome: semloc_outcome::SEMLOC_NOT_LOCALIZED,
            reject_reason: semloc_reject_reason::SEMLOC_REJECT_NONE,
            has_pose: false,
            pose: semloc_pose::default(),
            has_estimate: false,
            estimate: semloc_pose::default(),
            confidence: 0.0,
            from_second_mode: false,
            has_covariance: false,
            covariance: [0.0; 36],
            inliers: 0,
            pooled_matches: 0,
            degraded: false,
            features_truncated: 0,
            evidence: semloc_evidence::default(),
            prior: semloc_prior_outcome::default(),
            timings: semloc_timings::default(),
        }
    }

    /// Fills the result from `loc`, writing its candidates into `out`.
    pub fn fill(&mut self, loc: &Localization, out: &mut [MaybeUninit<semloc_candidate>]) {
        use semloc_outcome::*;
        use semloc_reject_reason::*;
        (self.outcome, self.reject_reason) = match loc.status {
            Status::Localized => (SEMLOC_LOCALIZED, SEMLOC_REJECT_NONE),
            Status::NotLocalized => (SEMLOC_NOT_LOCALIZED, SEMLOC_REJECT_NONE),
            Status::Rejected(reason) => (
                SEMLOC_REJECTED,
                match reason {
                    RejectReason::FewInliers => SEMLOC_REJECT_FEW_INLIERS,
                    RejectReason::SecondMode => SEMLOC_REJECT_SECOND_MODE,
                    RejectReason::SemanticDisagreement => SEMLOC_REJECT_SEMANTIC_DISAGREEMENT,
                    RejectReason::PriorDisagreement => SEMLOC_REJECT_PRIOR_DISAGREEMENT,
                },
            ),
        };
        (self.has_pose, self.pose) = pose_of(loc.pose.as_ref());
        (self.has_estimate, self.estimate) = pose_of(loc.estimate.as_ref());
        self.confidence = loc.confidence;
        self.from_second_mode = loc.from_second_mode;
        self.has_covariance = loc.covariance.is_some();
        if let Some(c) = &loc.covariance {
            for (dst, src) in self.covariance.chunks_exact_mut(6).zip(&c.matrix) {
                dst.copy_from_slice(src);
            }
        }
        self.inliers = loc.inliers;
        self.pooled_matches = loc.pooled_matches;
        self.degraded = loc.degraded;
        self.features_truncated = loc.features_truncated;
        let e = &loc.evidence;
        let second = e.second_mode;
        self.evidence = semloc_evidence {
            inlier_ratio: e.inlier_ratio,
            spread: e.spread,
            has_semantic_agreement: e.semantic_agreement.is_some(),
            semantic_agreement: e.semantic_agreement.unwrap_or(0.0),
            has_second_mode: second.is_some(),
            second_mode_inliers: second.map_or(0, |s| s.inliers),
            second_mode_inlier_ratio: second.map_or(0.0, |s| s.inlier_ratio),
            second_mode_distance: second.map_or(0.0, |s| s.distance),
        };
        self.prior = loc.prior.map_or_else(semloc_prior_outcome::default, |p| semloc_prior_outcome {
            had_prior: true,
            gated_images: p.gated_images,
            fell_back: p.fell_back,
            has_distance: p.distance.is_some(),
            distance: p.distance.unwrap_or(0.0),
            agrees: p.agrees,
        });
        let t = &loc.timings;
        self.timings = semloc_timings {
            retrieval_us: t.retrieval_us,
            projection_us: t.projection_us,
            matching_us: t.matching_us,
            temporary_pose_us: t.temporary_pose_us,
            semantic_us: t.semantic_us,
            candidates_wall_us: t.candidates_wall_us,
            pooling_us: t.pooling_us,
            final_ransac_us: t.final_ransac_us,
            refinement_us: t.refinement_us,
            integrity_us: t.integrity_us,
            total_us: t.total_us,
        };
        self.total_candidates = loc.candidates.len();
        self.num_candidates = out.len().min(loc.candidates.len());
        for (dst, c) in out.iter_mut().zip(&loc.candidates) {
            dst.write(candidate(c));
        }
    }
}

fn pose_of(pose: Option<&Pose>) -> (bool, semloc_pose) {
    pose.map_or((false, semloc_pose::default()), |p| (true, p.into()))
}

fn candidate(c: &CandidateResult) -> semloc_candidate {
    let (has_temporary_pose, temporary_pose) = pose_of(c.temporary_pose.as_ref());
    semloc_candidate {
        image: c.image,
        retrieval_score: c.retrieval_score,
        matches: c.matches,
        inliers: c.inliers,
        semantic_score: c.semantic_score,
        semantic_projected: c.semantic_projected,
        weight: c.weight,
        has_temporary_pose,
        temporary_pose,
    }
}
