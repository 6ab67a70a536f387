//! Stage 5 of the paper: the final weighted RANSAC on the pooled matches, then a
//! refinement of its pose on the inliers; then, beyond the paper, the pose's integrity:
//! its evidence, covariance and calibrated confidence, and whether it is reported.

use std::time::Instant;

use crate::geometry::refine::{RefineOptions, Summation, refine_pose_summed};
use crate::geometry::{Camera, CauchyLoss, Pose, pose_covariance};
use crate::map::Map;
use crate::pipeline::candidates::Match2D3D;
use crate::pipeline::config::{LocalizerConfig, Mode};
use crate::pipeline::integrity::{self, Evidence, SecondMode, Status};
use crate::pipeline::pooling::Pool;
use crate::pipeline::prior::Prior;
use crate::pipeline::result::{Localization, micros};
use crate::ransac::{AbsolutePoseRansac, PoseEstimate, RansacOptions, StopReason};
use crate::rng::SplitMix64;
use crate::semantics::{LabelView, score_pose};
use crate::sys::workers::Workers;

/// What judging a final pose reads besides the pool.
pub(super) struct AssessInputs<'a, D: AsRef<[u8]>> {
    pub map: &'a Map<D>,
    pub config: &'a LocalizerConfig,
    pub pool: &'a Pool,
    pub keypoints: &'a [[f32; 2]],
    pub camera: &'a Camera,
    /// The query's labels, in semantic mode only.
    pub labels: Option<LabelView<'a>>,
    /// The candidates' temporary poses (local frame) and inliers, most inliers first.
    pub temporary_poses: &'a [(Pose, u32)],
    /// The query's prior, if any.
    pub prior: Option<&'a Prior>,
}

/// Distinct temporary poses evaluated as second modes (the strongest by their own inliers):
/// bounds the cost at a few scans of the pool.
const SECOND_MODE_CANDIDATES: usize = 3;

/// The final stage's workspace.
pub(super) struct FinalStage {
    ransac: AbsolutePoseRansac,
    /// Indices (into the pool) of the distinct inliers the refinement uses.
    inliers: Vec<u32>,
    /// `keep_distinct_inliers`' sort keys: keypoint, map point and pool index, one each.
    distinct_keys: Vec<u128>,
}

impl FinalStage {
    pub(super) fn with_capacity(capacity: usize) -> Self {
        Self {
            ransac: AbsolutePoseRansac::with_capacity(capacity),
            inliers: Vec::with_capacity(capacity),
            distinct_keys: Vec::with_capacity(capacity),
        }
    }

    pub(super) fn workspace_bytes(&self) -> usize {
        self.ransac.workspace_bytes() + self.inliers.capacity() * 4 + self.distinct_keys.capacity() * 16
    }

    /// The evidence for the refined final pose `refined` (local frame), its covariance,
    /// confidence and status, into `out`; `out.pose` is set when the pose is reported.
    /// Returns the second mode (local frame), if there is one.
    pub(super) fn assess<D: AsRef<[u8]>>(
        &self,
        inputs: &AssessInputs<'_, D>,
        refined: &Pose,
        out: &mut Localization,
    ) -> Option<Pose> {
        let config = inputs.config;
        let pool = inputs.pool;
        let focal = inputs.camera.mean_focal();
        let threshold = config.final_ransac.max_error_px / focal;
        let threshold2 = threshold * threshold;
        let consistent = |pose: &Pose| {
            integrity::consistent_with(pose, &pool.image_points, &pool.world_points, &pool.weights, threshold2)
        };
        let (best_count, best_mass) = consistent(refined);
        let agreement = |pose: &Pose| {
            inputs.labels.map(|labels| {
                let meta = inputs.map.meta();
                let radius = meta.max_d_max.get().min(config.max_semantic_radius);
                let map = inputs.map;
                let budget = config.capacities.max_projected_points;
                let s = score_pose(meta, map.points(), map.grid_cells(), pose, inputs.camera, &labels, radius, budget);
                let share = if s.projected > 0 { f64::from(s.consistent) / f64::from(s.projected) } else { 0.0 };
                (share, s.projected)
            })
        };
        let own_agreement = agreement(refined);
        let meta = inputs.map.meta();
        let second_mode_pose = inputs
            .temporary_poses
            .iter()
            .filter(|(pose, _)| integrity::distinct(pose, refined))
            .take(SECOND_MODE_CANDIDATES)
            .map(|(pose, _)| (pose, consistent(pose)))
            .max_by_key(|(_, (count, _))| *count)
            .filter(|(_, (count, _))| *count > 0);
        let second_mode = second_mode_pose.map(|(pose, (count, mass))| SecondMode {
            pose: meta.pose_to_world(pose),
            inliers: count,
            inlier_ratio: f64::from(count) / f64::from(best_count.max(1)),
            weight_ratio: if best_mass > 0.0 { mass / best_mass } else { 1.0 },
            distance: pose.position_error(refined),
            semantic_agreement: agreement(pose).map(|(share, _)| share),
        });
        let keypoints = self.inliers.iter().filter_map(|&i| pool.pairs.get(i as usize));
        let estimate = meta.pose_to_world(refined);
        // A shift of the frame changes neither orientation nor centre errors: the local
        // frame's covariance is the world frame's.
        out.covariance = pose_covariance(refined, &pool.image_points, &pool.world_points, &self.inliers);
        out.evidence = Evidence {
            // Distinct (keypoint, map point) inliers: a match pooled through several
            // candidates is one piece of evidence.
            inliers: self.inliers.len() as u32,
            inlier_ratio: f64::from(out.inliers) / f64::from(out.pooled_matches.max(1)),
            spread: integrity::spread(
                keypoints.filter_map(|m| inputs.keypoints.get(m.keypoint as usize).copied()),
                inputs.camera.width,
                inputs.camera.height,
            ),
            semantic_agreement: own_agreement.map(|(share, _)| share),
            semantic_points: own_agreement.map_or(0, |(_, points)| points),
            second_mode,
            agreeing_candidates: inputs.temporary_poses.iter().filter(|(p, _)| !integrity::distinct(p, refined)).count()
                as u32,
            posed_candidates: inputs.temporary_poses.len() as u32,
            prior_distance: inputs.prior.map(|prior| prior.check_distance(estimate.center(), &config.prior)),
            residual_ratio: out.covariance.map_or(1.0, |c| c.residual_sigma / threshold),
            position_sigma: out.covariance.map_or(f64::INFINITY, |c| c.position_sigma_max()),
        };
        out.confidence = config.confidence.confidence(&out.evidence);
        out.estimate = Some(estimate);
        // A pose in the prior's gate is judged by the prior's threshold; one outside it by
        // the general one (and then by `judge_prior`).
        let min_confidence = match out.evidence.prior_distance {
            Some(d) if d <= config.prior.gate_sigmas => config.prior.min_confidence,
            _ => config.min_confidence,
        };
        if out.confidence >= min_confidence {
            out.status = Status::Localized;
            out.pose = Some(estimate);
        } else {
            let model = config.confidence.for_evidence(&out.evidence);
            out.status = Status::Rejected(model.weakest(&out.evidence.features()));
        }
        second_mode_pose.map(|(pose, _)| *pose)
    }

    /// The final pose (local frame) from the pooled correspondences, if RANSAC finds one
    /// with at least `config.min_inliers` inliers; fills the RANSAC statistics and the
    /// final stages' times of `out`. `focal_px` converts the pixel thresholds. The
    /// refinements' sums over the pool are taken in two halves, on `workers` when given
    /// (the same pose at any thread count).
    pub(super) fn estimate(
        &mut self,
        config: &LocalizerConfig,
        pool: &Pool,
        focal_px: f64,
        deadline: Option<Instant>,
        out: &mut Localization,
        mut workers: Option<&mut Workers>,
    ) -> Option<Pose> {
        let t = Instant::now();
        let estimate = self.weighted_ransac(config, pool, focal_px, deadline, workers.as_deref_mut());
        out.timings.final_ransac_us = micros(t);
        let estimate = estimate?;
        let t = Instant::now();
        let refined = self.refine(config, pool, focal_px, &estimate.pose, workers);
        out.timings.refinement_us = micros(t);
        let stats = estimate.stats;
        out.inliers = stats.num_inliers;
        out.iterations = stats.iterations;
        out.stopped_by = Some(stats.stopped_by);
        out.degraded |= stats.stopped_by == StopReason::Deadline;
        (stats.num_inliers >= config.min_inliers).then_some(refined)
    }

    /// RANSAC over the pool, sampling by the semantic weights in semantic mode (and
    /// scoring by them with [`RansacOptions::weighted_scoring`]), uniformly otherwise.
    fn weighted_ransac(
        &mut self,
        config: &LocalizerConfig,
        pool: &Pool,
        focal_px: f64,
        deadline: Option<Instant>,
        workers: Option<&mut Workers>,
    ) -> Option<PoseEstimate> {
        let opts = RansacOptions {
            seed: SplitMix64::for_stream(config.seed, u64::MAX).next_u64(),
            deadline,
            final_refinement: false,
            ..config.final_ransac
        };
        let weights = (config.mode == Mode::Semantic).then_some(&pool.weights[..]);
        let summation = Summation::Halves(workers);
        self.ransac.estimate_summed(&pool.image_points, &pool.world_points, weights, focal_px, &opts, summation).ok()
    }

    /// Refinement on the inliers with a Cauchy loss at `config.refinement_loss_px`, as
    /// RANSAC's own final refinement but timed on its own. A match pooled through several
    /// candidates adds no information: each distinct (keypoint, map point) counts once.
    fn refine(
        &mut self,
        config: &LocalizerConfig,
        pool: &Pool,
        focal_px: f64,
        pose: &Pose,
        workers: Option<&mut Workers>,
    ) -> Pose {
        self.inliers.clear();
        let flags = self.ransac.inliers().iter().enumerate();
        self.inliers.extend(flags.filter(|(_, inlier)| **inlier).map(|(i, _)| i as u32));
        self.keep_distinct_inliers(pool);
        self.refine_on_inliers(config, pool, focal_px, pose, workers)
    }

    /// A second mode `pose` (local frame) refined as the final pose is, on the pooled
    /// matches within the final RANSAC's threshold of it, and their number; `None` when
    /// fewer than `config.min_inliers` of them are distinct (a pose the final RANSAC did
    /// not choose needs its own support, not the same match pooled many times).
    pub(super) fn refine_second_mode(
        &mut self,
        config: &LocalizerConfig,
        pool: &Pool,
        focal_px: f64,
        pose: &Pose,
        workers: Option<&mut Workers>,
    ) -> Option<(Pose, u32)> {
        let threshold = config.final_ransac.max_error_px / focal_px;
        self.inliers.clear();
        // At most the pool's size, the capacity: never reallocates.
        let within = integrity::within(pose, &pool.image_points, &pool.world_points, threshold * threshold);
        self.inliers.extend(within.map(|i| i as u32));
        let pooled = self.inliers.len() as u32;
        self.keep_distinct_inliers(pool);
        if (self.inliers.len() as u32) < config.min_inliers {
            return None;
        }
        Some((self.refine_on_inliers(config, pool, focal_px, pose, workers), pooled))
    }

    /// Keeps one of each distinct (keypoint, map point) among `self.inliers`: the one of
    /// lowest pool index, in (keypoint, map point) order. The sort runs on keys packing
    /// pair and index, not on indices compared through the pool: up to 19,000 inliers at
    /// the city world's tail, where every indirect comparison missed the cache.
    fn keep_distinct_inliers(&mut self, pool: &Pool) {
        let key = |m: &Match2D3D, i: u32| (u128::from(m.keypoint) << 64) | (u128::from(m.point) << 32) | u128::from(i);
        self.distinct_keys.clear();
        // At most the inliers' number, within the capacity: never reallocates.
        self.distinct_keys.extend(self.inliers.iter().filter_map(|&i| pool.pairs.get(i as usize).map(|m| key(m, i))));
        self.distinct_keys.sort_unstable();
        self.distinct_keys.dedup_by_key(|k| *k >> 32);
        self.inliers.clear();
        self.inliers.extend(self.distinct_keys.iter().map(|&k| k as u32));
    }

    /// The refinement on the distinct pool indices in `self.inliers`.
    fn refine_on_inliers(
        &mut self,
        config: &LocalizerConfig,
        pool: &Pool,
        focal_px: f64,
        pose: &Pose,
        workers: Option<&mut Workers>,
    ) -> Pose {
        let threshold = config.refinement_loss_px / focal_px;
        let options = RefineOptions::default().max_iterations(config.final_ransac.final_iterations);
        let (refined, _) = refine_pose_summed(
            pose,
            &pool.image_points,
            &pool.world_points,
            None,
            Some(&self.inliers),
            &CauchyLoss::new(threshold),
            &options,
            &mut Summation::Halves(workers),
        );
        refined
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distinct_inliers_keep_the_lowest_index_of_each_pair_in_pair_order() {
        let mut pool = Pool::with_capacity(16);
        let pairs = [(3, 7), (1, 9), (3, 7), (1, 2), (u32::MAX, u32::MAX), (1, 9), (0, 5), (3, 6)];
        pool.pairs.extend(pairs.iter().map(|&(keypoint, point)| Match2D3D { keypoint, point }));
        let mut stage = FinalStage::with_capacity(16);
        stage.inliers.extend([7, 5, 2, 0, 1, 3, 4, 6]);
        stage.keep_distinct_inliers(&pool);
        // (0, 5) at 6, (1, 2) at 3, (1, 9) at 1 and 5, (3, 6) at 7, (3, 7) at 0 and 2, (max, max) at 4.
        assert_eq!(stage.inliers, [6, 3, 1, 7, 0, 4]);
        // As the sort of indices by (pair, index) and a dedup by pair did.
        let mut expected: Vec<u32> = (0..pairs.len() as u32).collect();
        expected.sort_unstable_by_key(|&i| (pool.pairs[i as usize], i));
        expected.dedup_by_key(|i| pool.pairs[*i as usize]);
        assert_eq!(stage.inliers, expected);
    }
}
