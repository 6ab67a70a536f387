//! Absolute pose (PnP) with weighted LO-RANSAC: P3P hypotheses, MSAC scoring on the
//! normalized-plane reprojection error, Levenberg-Marquardt local optimization and final
//! refinement (Cauchy loss at the inlier threshold, on the inliers).

use glam::{DMat3, DVec2, DVec3};
use heapless::Vec as FixedVec;

use super::lo_ransac::{
    self, ConsensusWorkspace, Estimator, MAX_MODELS_PER_SAMPLE, RansacError, RansacOptions, RansacStats, RefineStage,
};
use super::sampler::{AliasSampler, SamplerError};
use crate::geometry::loss::CauchyLoss;
use crate::geometry::p3p::p3p;
use crate::geometry::pose::Pose;
use crate::geometry::refine::{RefineOptions, Summation, refine_pose_summed};

/// The result of [`AbsolutePoseRansac::estimate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseEstimate {
    /// World-to-camera pose (`x_cam = R * X + t`).
    pub pose: Pose,
    /// What the loop did.
    pub stats: RansacStats,
}

/// Weighted LO-RANSAC for absolute pose with every buffer allocated once, in
/// [`AbsolutePoseRansac::with_capacity`]; [`AbsolutePoseRansac::estimate`] does not allocate.
#[derive(Clone, Debug)]
pub struct AbsolutePoseRansac {
    sampler: AliasSampler,
    consensus: ConsensusWorkspace,
    bearings: Vec<DVec3>,
    inliers: Vec<bool>,
    capacity: usize,
}

impl AbsolutePoseRansac {
    /// A solver for up to `max_correspondences` correspondences per call.
    pub fn with_capacity(max_correspondences: usize) -> Self {
        Self {
            sampler: AliasSampler::with_capacity(max_correspondences),
            consensus: ConsensusWorkspace::with_capacity(max_correspondences),
            bearings: Vec::with_capacity(max_correspondences),
            inliers: Vec::with_capacity(max_correspondences),
            capacity: max_correspondences,
        }
    }

    /// Maximum correspondences per call.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Heap bytes held by the workspace.
    pub fn workspace_bytes(&self) -> usize {
        self.sampler.heap_bytes()
            + self.consensus.heap_bytes()
            + self.bearings.capacity() * std::mem::size_of::<DVec3>()
            + self.inliers.capacity() * std::mem::size_of::<bool>()
    }

    /// Estimates the world-to-camera pose from 2D-3D correspondences.
    ///
    /// - `image_points`: undistorted normalized image coordinates `(x/z, y/z)` of the query
    ///   keypoints (see [`crate::geometry::Camera::normalized_from_pixel`]);
    /// - `world_points`: their 3D points (map units);
    /// - `weights`: per-correspondence sampling weights (`None` = uniform). Zero, negative
    ///   and NaN weights are treated as zero; if all are zero sampling is uniform. Weights
    ///   only steer sampling (and so termination), not scoring;
    /// - `focal_px`: focal length in pixels, converting `opts.max_error_px` into the
    ///   normalized plane.
    ///
    /// Non-finite correspondences are never sampled and always count as outliers.
    pub fn estimate(
        &mut self,
        image_points: &[DVec2],
        world_points: &[DVec3],
        weights: Option<&[f64]>,
        focal_px: f64,
        opts: &RansacOptions,
    ) -> Result<PoseEstimate, RansacError> {
        self.estimate_summed(image_points, world_points, weights, focal_px, opts, Summation::Whole)
    }

    /// [`AbsolutePoseRansac::estimate`] with the local optimizations' and the final
    /// refinement's sums taken as `summation` says. The localizer's final RANSAC sums in
    /// two fixed halves ([`Summation::Halves`], on both workers): the same result at any
    /// thread count, on a pool of up to tens of thousands of matches.
    pub(crate) fn estimate_summed(
        &mut self,
        image_points: &[DVec2],
        world_points: &[DVec3],
        weights: Option<&[f64]>,
        focal_px: f64,
        opts: &RansacOptions,
        summation: Summation<'_>,
    ) -> Result<PoseEstimate, RansacError> {
        self.inliers.clear();
        let n = image_points.len();
        if world_points.len() != n {
            return Err(RansacError::InvalidInput("image_points and world_points differ in length"));
        }
        if weights.is_some_and(|w| w.len() != n) {
            return Err(RansacError::InvalidInput("weights and points differ in length"));
        }
        if !(focal_px > 0.0) || !focal_px.is_finite() {
            return Err(RansacError::InvalidInput("focal_px must be positive and finite"));
        }
        if !(opts.max_error_px > 0.0) || !opts.max_error_px.is_finite() {
            return Err(RansacError::InvalidInput("max_error_px must be positive and finite"));
        }
        if n < 3 {
            return Err(RansacError::TooFewCorrespondences);
        }
        if n > self.capacity {
            return Err(RansacError::CapacityExceeded);
        }
        let valid = |i: usize| image_points[i].is_finite() && world_points[i].is_finite();
        match self.sampler.rebuild(n, weights, valid) {
            Ok(()) => {}
            Err(SamplerError::CapacityExceeded) => return Err(RansacError::CapacityExceeded),
            Err(SamplerError::NoValidItem) => return Err(RansacError::NoModel),
        }
        self.bearings.clear();
        self.bearings.extend(image_points.iter().map(|x| DVec3::new(x.x, x.y, 1.0).normalize_or_zero()));

        let threshold = opts.max_error_px / focal_px;
        let mut estimator = PoseEstimator {
            image_points,
            world_points,
            bearings: &self.bearings,
            threshold,
            // LO only has to improve the consensus set, not reach machine precision.
            lo_options: RefineOptions::default().max_iterations(opts.lo_iterations).step_tolerance(1e-7),
            final_options: RefineOptions::default().max_iterations(opts.final_iterations).step_tolerance(1e-9),
            summation,
        };
        let (model, stats) =
            lo_ransac::run(&mut estimator, &self.sampler, &mut self.consensus, threshold * threshold, opts)?;
        let threshold2 = threshold * threshold;
        self.inliers.extend((0..n).map(|i| estimator.residual2(&model, i) < threshold2));
        Ok(PoseEstimate { pose: model.pose, stats })
    }

    /// Inlier mask of the last successful [`AbsolutePoseRansac::estimate`] (empty after a
    /// failed one).
    pub fn inliers(&self) -> &[bool] {
        &self.inliers
    }
}

/// A pose hypothesis with its rotation matrix cached for scoring.
#[derive(Clone, Copy, Debug)]
pub struct PoseModel {
    /// The pose.
    pub pose: Pose,
    rotation: DMat3,
}

impl PoseModel {
    fn new(pose: Pose) -> Self {
        Self { pose, rotation: pose.rotation_matrix() }
    }
}

struct PoseEstimator<'a, 'w> {
    image_points: &'a [DVec2],
    world_points: &'a [DVec3],
    bearings: &'a [DVec3],
    threshold: f64,
    lo_options: RefineOptions,
    final_options: RefineOptions,
    summation: Summation<'w>,
}

impl Estimator for PoseEstimator<'_, '_> {
    type Model = PoseModel;
    const SAMPLE_SIZE: usize = 3;

    fn num_data(&self) -> usize {
        self.image_points.len()
    }

    fn minimal_models(&mut self, sample: &[u32], models: &mut FixedVec<PoseModel, MAX_MODELS_PER_SAMPLE>) {
        let (Some(&a), Some(&b), Some(&c)) = (sample.first(), sample.get(1), sample.get(2)) else { return };
        let (a, b, c) = (a as usize, b as usize, c as usize);
        let (Some(ba), Some(bb), Some(bc)) = (self.bearings.get(a), self.bearings.get(b), self.bearings.get(c)) else {
            return;
        };
        let (Some(wa), Some(wb), Some(wc)) =
            (self.world_points.get(a), self.world_points.get(b), self.world_points.get(c))
        else {
            return;
        };
        for pose in p3p(&[*ba, *bb, *bc], &[*wa, *wb, *wc]) {
            let _ = models.push(PoseModel::new(pose));
        }
    }

    #[inline]
    fn residual2(&self, model: &PoseModel, index: usize) -> f64 {
        let p = model.rotation * self.world_points[index] + model.pose.translation;
        if !(p.z > 0.0) {
            return f64::INFINITY;
        }
        let inv_z = 1.0 / p.z;
        let x = self.image_points[index];
        let dx = p.x * inv_z - x.x;
        let dy = p.y * inv_z - x.y;
        dx * dx + dy * dy
    }

    fn refine(&mut self, model: &PoseModel, inliers: &[u32], stage: RefineStage) -> Option<PoseModel> {
        let options = match stage {
            RefineStage::Local => &self.lo_options,
            RefineStage::Final => &self.final_options,
        };
        let loss = CauchyLoss::new(self.threshold);
        let (pose, summary) = refine_pose_summed(
            &model.pose,
            self.image_points,
            self.world_points,
            None,
            Some(inliers),
            &loss,
            options,
            &mut self.summation,
        );
        (summary.num_used >= 3 && pose.is_finite()).then(|| PoseModel::new(pose))
    }
}
