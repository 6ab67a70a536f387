//! Integrity of the final pose: what the localizer knows about it ([`Evidence`]), a
//! calibrated confidence that it is right ([`ConfidenceModel`]), and the decision to
//! report it or not ([`Status`]).
//!
//! The evidence is cheap by construction: the final inliers' count, ratio, spread over the
//! image and residuals; the covariance's position sigma; the semantic agreement of the
//! final pose (one more Eq. (1) score); the strongest *distinct* hypothesis among the
//! candidates' temporary poses, evaluated on the pooled matches (an aliased place shows up
//! as a second mode that explains nearly as many matches), with its own semantic agreement
//! (one more Eq. (1) score); and the distance to a prior when one is given. The confidence is a
//! logistic model of these features and their pairwise products ([`LogisticModel`]), fitted
//! on generated worlds by `map-tools calibrate` and checked on worlds not used to fit it
//! (docs/accuracy.md).

use glam::{DVec2, DVec3};

use crate::geometry::Pose;

/// Two hypotheses are distinct when their camera centres are farther apart than this
/// (map units), or their orientations differ by more than [`DISTINCT_DEG`]: the coarse
/// threshold of the benchmark, so a second mode is a pose that would count as wrong.
pub const DISTINCT_M: f64 = 5.0;
/// See [`DISTINCT_M`].
pub const DISTINCT_DEG: f64 = 10.0;
/// Cells per side of the grid over the image whose occupancy measures the inliers' spread.
pub const SPREAD_GRID: usize = 8;

/// The strongest hypothesis distinct from the final pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SecondMode {
    /// Its pose (world-to-camera, world frame): a candidate's temporary pose.
    pub pose: Pose,
    /// Pooled matches it explains at the final RANSAC's threshold.
    pub inliers: u32,
    /// `inliers` relative to those the final pose explains on the same pool.
    pub inlier_ratio: f64,
    /// The sampling weight of the matches it explains relative to the final pose's (semantic
    /// mode: how much the semantic weights favour it; 1 without weights).
    pub weight_ratio: f64,
    /// Distance of its camera centre from the final pose's, map units.
    pub distance: f64,
    /// Its semantic agreement, as [`Evidence::semantic_agreement`] (semantic mode only):
    /// of two aliased places, the wrong one's surroundings disagree with the query's labels.
    pub semantic_agreement: Option<f64>,
}

/// What the localizer knows about its final pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Evidence {
    /// Final inliers, distinct (keypoint, map point) pairs.
    pub inliers: u32,
    /// The final RANSAC's inliers over the pooled matches (both counting a match pooled
    /// through several candidates each time).
    pub inlier_ratio: f64,
    /// Share of the cells of a `SPREAD_GRID` x `SPREAD_GRID` grid over the image that hold
    /// a final inlier (0..1): a pose resting on one corner of the image is fragile.
    pub spread: f64,
    /// Semantic agreement of the final pose: label-consistent over projected map points
    /// (semantic mode only).
    pub semantic_agreement: Option<f64>,
    /// The projected map points that `semantic_agreement` is a share of (0 in plain mode):
    /// an agreement over ten points says little. Reported for diagnosis; not a feature of
    /// the confidence model, which it did not improve (docs/accuracy.md).
    pub semantic_points: u32,
    /// The strongest distinct hypothesis, if any candidate had one.
    pub second_mode: Option<SecondMode>,
    /// Candidates whose temporary pose agrees with the final pose (not distinct from it):
    /// the right place is usually seen by several retrieved images, a lucky fit by few.
    pub agreeing_candidates: u32,
    /// Candidates with a temporary pose.
    pub posed_candidates: u32,
    /// Mahalanobis distance of the final camera centre from the position prior, when a
    /// prior was given.
    pub prior_distance: Option<f64>,
    /// The final inliers' residual standard deviation per coordinate (the covariance's
    /// `residual_sigma`) over the final RANSAC's threshold, both on the normalized image
    /// plane; 1 without a covariance. A right pose's inliers sit at the keypoints' noise,
    /// a chance fit's spread over the whole threshold.
    pub residual_ratio: f64,
    /// Standard deviation of the camera centre along its least certain axis (the
    /// covariance's `position_sigma_max`), map units; infinite without a covariance.
    pub position_sigma: f64,
}

/// Why a pose was not reported.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RejectReason {
    /// Too little geometric support: few inliers, a low inlier ratio or inliers bunched in
    /// one part of the image.
    FewInliers,
    /// A distinct hypothesis explains nearly as much (an aliased place).
    SecondMode,
    /// The final pose's surroundings disagree with the query's labels.
    SemanticDisagreement,
    /// The final pose lies outside the prior's gate.
    PriorDisagreement,
}

impl RejectReason {
    /// The reason as statistics spell it.
    pub fn name(self) -> &'static str {
        match self {
            RejectReason::FewInliers => "few_inliers",
            RejectReason::SecondMode => "second_mode",
            RejectReason::SemanticDisagreement => "semantic_disagreement",
            RejectReason::PriorDisagreement => "prior_disagreement",
        }
    }
}

/// The outcome of one query.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Status {
    /// A pose is reported.
    Localized,
    /// A pose was found but not reported (it stays in [`crate::Localization::estimate`]).
    Rejected(RejectReason),
    /// No pose: no candidate matched, or the final RANSAC found too few inliers.
    #[default]
    NotLocalized,
}

impl Status {
    /// The status as statistics spell it: `localized`, `rejected` or `not_localized`.
    pub fn name(self) -> &'static str {
        match self {
            Status::Localized => "localized",
            Status::Rejected(_) => "rejected",
            Status::NotLocalized => "not_localized",
        }
    }
}

/// Number of features of the confidence model.
pub const NUM_FEATURES: usize = 12;

/// The features, in the order of [`LogisticModel::weights`].
pub const FEATURE_NAMES: [&str; NUM_FEATURES] = [
    "log_inliers",
    "inlier_ratio",
    "spread",
    "semantic_agreement",
    "second_mode_inlier_ratio",
    "second_mode_weight_ratio",
    "prior_distance",
    "log_agreeing_candidates",
    "agreeing_share",
    "residual_ratio",
    "log_position_sigma",
    "second_mode_semantic_margin",
];

/// The index of `prior_distance` in [`FEATURE_NAMES`].
pub const PRIOR_DISTANCE_FEATURE: usize = 6;

/// Which rejection reason a feature stands for.
const FEATURE_REASONS: [RejectReason; NUM_FEATURES] = [
    RejectReason::FewInliers,
    RejectReason::FewInliers,
    RejectReason::FewInliers,
    RejectReason::SemanticDisagreement,
    RejectReason::SecondMode,
    RejectReason::SecondMode,
    RejectReason::PriorDisagreement,
    RejectReason::FewInliers,
    RejectReason::SecondMode,
    RejectReason::FewInliers,
    RejectReason::FewInliers,
    RejectReason::SecondMode,
];

impl Default for Evidence {
    /// No evidence: no inliers and, as without a covariance, a residual ratio of 1 and an
    /// infinite position sigma (zeros there would read as perfect evidence).
    fn default() -> Self {
        Self {
            inliers: 0,
            inlier_ratio: 0.0,
            spread: 0.0,
            semantic_agreement: None,
            semantic_points: 0,
            second_mode: None,
            agreeing_candidates: 0,
            posed_candidates: 0,
            prior_distance: None,
            residual_ratio: 1.0,
            position_sigma: f64::INFINITY,
        }
    }
}

impl Evidence {
    /// The feature vector of the confidence model (see [`FEATURE_NAMES`]): `ln(1 +
    /// inliers)`, the ratio, the spread, the semantic agreement (0 without), the second
    /// mode's inlier and weight ratios (0 without one), the prior distance (0 without),
    /// `ln(1 + agreeing candidates)`, their share of the candidates with a pose, the residual
    /// ratio (at most 1), `ln` of the position sigma (clamped to [`LOG_SIGMA_RANGE`]) and the
    /// final pose's semantic agreement less the second mode's (0 without either).
    pub fn features(&self) -> [f64; NUM_FEATURES] {
        let second = self.second_mode;
        [
            f64::from(self.inliers).ln_1p(),
            self.inlier_ratio,
            self.spread,
            self.semantic_agreement.unwrap_or(0.0),
            second.map_or(0.0, |s| s.inlier_ratio.min(4.0)),
            second.map_or(0.0, |s| s.weight_ratio.min(4.0)),
            self.prior_distance.map_or(0.0, |d| d.min(10.0)),
            f64::from(self.agreeing_candidates).ln_1p(),
            f64::from(self.agreeing_candidates) / f64::from(self.posed_candidates.max(1)),
            self.residual_ratio.min(1.0),
            log_sigma(self.position_sigma),
            match (self.semantic_agreement, second.and_then(|s| s.semantic_agreement)) {
                (Some(own), Some(other)) => own - other,
                _ => 0.0,
            },
        ]
    }
}

/// The range of the `log_position_sigma` feature: 0.3 mm to 55 map units.
pub const LOG_SIGMA_RANGE: (f64, f64) = (-8.0, 4.0);

fn log_sigma(sigma: f64) -> f64 {
    let (lo, hi) = LOG_SIGMA_RANGE;
    if sigma > 0.0 {
        sigma.ln().clamp(lo, hi)
    } else if sigma == 0.0 {
        lo
    } else {
        hi
    }
}

/// Products of two features, `f_i f_j` with `i <= j`: the terms of
/// [`LogisticModel::pair_weights`], in the order of [`PAIRS`].
pub const NUM_PAIRS: usize = NUM_FEATURES * (NUM_FEATURES + 1) / 2;

/// The feature pairs `(i, j)`, `i <= j`, in the order (0, 0), (0, 1), ..., (0, 11),
/// (1, 1), (1, 2), ...: the order of [`LogisticModel::pair_weights`].
pub const PAIRS: [(usize, usize); NUM_PAIRS] = {
    let mut pairs = [(0, 0); NUM_PAIRS];
    let (mut i, mut k) = (0, 0);
    while i < NUM_FEATURES {
        let mut j = i;
        while j < NUM_FEATURES {
            pairs[k] = (i, j);
            k += 1;
            j += 1;
        }
        i += 1;
    }
    pairs
};

/// A quadratic logistic model, `p = 1 / (1 + exp(-z))` with
/// `z = bias + sum_i w_i f_i + sum_{i <= j} q_ij f_i f_j`, each feature first clamped to
/// `[lower, upper]`, its range on the calibration worlds, so that the products never
/// extrapolate beyond what the fit saw. The products let one piece of evidence weigh
/// differently depending on another (a second mode matters less when the semantic margin
/// is large).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogisticModel {
    /// Intercept.
    pub bias: f64,
    /// One weight per feature of [`FEATURE_NAMES`].
    pub weights: [f64; NUM_FEATURES],
    /// One weight per product of two features (see [`NUM_PAIRS`] for the order).
    pub pair_weights: [f64; NUM_PAIRS],
    /// Each feature's smallest value on the calibration worlds.
    pub lower: [f64; NUM_FEATURES],
    /// Each feature's largest value on the calibration worlds.
    pub upper: [f64; NUM_FEATURES],
    /// The features' mean over the right poses of the calibration worlds: a rejection names
    /// the feature that pulls the confidence down most relative to it.
    pub reference: [f64; NUM_FEATURES],
}

impl LogisticModel {
    /// The model's `z` (log-odds that the pose is right) of these features.
    pub fn logit(&self, features: &[f64; NUM_FEATURES]) -> f64 {
        let mut f = [0.0; NUM_FEATURES];
        for (i, v) in f.iter_mut().enumerate() {
            // max, then min: NaN becomes the lower bound.
            *v = features[i].max(self.lower[i]).min(self.upper[i]);
        }
        // Each feature's own term, then its products with itself and the later features.
        let mut pairs = PAIRS.iter().zip(&self.pair_weights).peekable();
        let mut z = self.bias;
        for i in 0..NUM_FEATURES {
            z += self.weights[i] * f[i];
            while let Some((&(a, b), q)) = pairs.next_if(|((a, _), _)| *a == i) {
                z += q * f[a] * f[b];
            }
        }
        z
    }

    /// The probability that the pose with these features is right.
    pub fn probability(&self, features: &[f64; NUM_FEATURES]) -> f64 {
        let p = 1.0 / (1.0 + (-self.logit(features)).exp());
        if p.is_finite() { p } else { 0.0 }
    }

    /// The reason behind a low confidence: the feature whose value costs the most log-odds
    /// against its reference value, the others as they are.
    pub fn weakest(&self, features: &[f64; NUM_FEATURES]) -> RejectReason {
        let z = self.logit(features);
        let mut worst = (RejectReason::FewInliers, f64::INFINITY);
        for (i, reason) in FEATURE_REASONS.into_iter().enumerate() {
            let mut at_reference = *features;
            at_reference[i] = self.reference[i];
            let delta = z - self.logit(&at_reference);
            if delta < worst.1 {
                worst = (reason, delta);
            }
        }
        worst.0
    }
}

/// The calibrated confidence: one logistic model for queries with a semantic agreement
/// (semantic mode), one for those without, each for queries without a prior and for those
/// with one (a GNSS fix or odometry). A prior changes what the evidence means: the far
/// places that confident wrong poses come from are gated out, and the distance to the
/// prior becomes evidence of its own, so a model fitted without priors underrates the
/// poses that agree with one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConfidenceModel {
    /// Semantic mode, no prior.
    pub semantic: LogisticModel,
    /// Plain mode (no labels), no prior.
    pub geometric: LogisticModel,
    /// Semantic mode, with a prior ([`Evidence::prior_distance`] is known).
    pub semantic_with_prior: LogisticModel,
    /// Plain mode, with a prior.
    pub geometric_with_prior: LogisticModel,
}

impl ConfidenceModel {
    /// The model that applies to `evidence`: by its mode (a semantic agreement or not) and
    /// whether a prior was given.
    pub fn for_evidence(&self, evidence: &Evidence) -> &LogisticModel {
        self.model(evidence.semantic_agreement.is_some(), evidence.prior_distance.is_some())
    }

    /// The model of semantic mode (`semantic`) or the geometric ones, with a prior or not.
    pub fn model(&self, semantic: bool, prior: bool) -> &LogisticModel {
        match (semantic, prior) {
            (true, false) => &self.semantic,
            (false, false) => &self.geometric,
            (true, true) => &self.semantic_with_prior,
            (false, true) => &self.geometric_with_prior,
        }
    }

    /// The confidence in [0, 1] that a pose with this evidence is right.
    pub fn confidence(&self, evidence: &Evidence) -> f64 {
        self.for_evidence(evidence).probability(&evidence.features())
    }
}

/// Pooled correspondences consistent with `pose` (local frame) at squared normalized-plane
/// threshold `threshold2`, and the sum of their sampling weights.
pub(super) fn consistent_with(
    pose: &Pose,
    image_points: &[DVec2],
    world_points: &[DVec3],
    weights: &[f64],
    threshold2: f64,
) -> (u32, f64) {
    let mut count = 0u32;
    let mut mass = 0.0;
    for i in within(pose, image_points, world_points, threshold2) {
        count += 1;
        mass += weights.get(i).copied().filter(|w| *w > 0.0).unwrap_or(0.0);
    }
    (count, mass)
}

/// The indices of the correspondences in front of `pose` (local frame) whose squared
/// normalized-plane reprojection error is below `threshold2`.
pub(super) fn within<'a>(
    pose: &Pose,
    image_points: &'a [DVec2],
    world_points: &'a [DVec3],
    threshold2: f64,
) -> impl Iterator<Item = usize> + 'a {
    let r = pose.rotation_matrix();
    let t = pose.translation;
    image_points.iter().zip(world_points).enumerate().filter_map(move |(i, (x, world))| {
        let p = r * *world + t;
        (p.z > 1e-12 && (DVec2::new(p.x / p.z, p.y / p.z) - *x).length_squared() < threshold2).then_some(i)
    })
}

/// Whether two poses are distinct hypotheses (see [`DISTINCT_M`]).
pub(super) fn distinct(a: &Pose, b: &Pose) -> bool {
    a.position_error(b) > DISTINCT_M || a.rotation_error_deg(b) > DISTINCT_DEG
}

/// The share of the `SPREAD_GRID` x `SPREAD_GRID` cells of a `width` x `height` image that
/// hold at least one of `pixels`.
pub(super) fn spread(pixels: impl Iterator<Item = [f32; 2]>, width: u32, height: u32) -> f64 {
    let mut occupied = [false; SPREAD_GRID * SPREAD_GRID];
    let (w, h) = (width.max(1) as f32, height.max(1) as f32);
    for [x, y] in pixels {
        let cx = ((x / w * SPREAD_GRID as f32) as usize).min(SPREAD_GRID - 1);
        let cy = ((y / h * SPREAD_GRID as f32) as usize).min(SPREAD_GRID - 1);
        occupied[cy * SPREAD_GRID + cx] = true;
    }
    occupied.iter().filter(|o| **o).count() as f64 / occupied.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> LogisticModel {
        LogisticModel {
            bias: -4.0,
            weights: [1.5, 2.0, 2.0, 3.0, -4.0, -2.0, -1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            pair_weights: [0.0; NUM_PAIRS],
            lower: [-10.0; NUM_FEATURES],
            upper: [10.0; NUM_FEATURES],
            reference: [4.0, 0.6, 0.5, 0.8, 0.1, 0.1, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0],
        }
    }

    #[test]
    fn products_and_clamping() {
        let mut m = model();
        let f = [5.0, 0.5, 0.5, 0.8, 0.2, 0.1, 0.0, 1.0, 0.5, 0.1, -4.0, 0.3];
        let linear = m.logit(&f);
        // (0, 1) is the second pair, (1, 1) the thirteenth.
        m.pair_weights[1] = 2.0;
        m.pair_weights[NUM_FEATURES] = -1.0;
        assert!((m.logit(&f) - (linear + 2.0 * 5.0 * 0.5 - 0.25)).abs() < 1e-12);
        // Beyond the calibration range a feature counts as its bound; NaN as the lower one.
        m.upper[0] = 4.0;
        let mut at_bound = f;
        at_bound[0] = 4.0;
        assert_eq!(m.logit(&f), m.logit(&at_bound));
        let mut nan = f;
        nan[0] = f64::NAN;
        at_bound[0] = m.lower[0];
        assert_eq!(m.logit(&nan), m.logit(&at_bound));
    }

    #[test]
    fn confidence_rises_with_support_and_falls_with_a_second_mode() {
        let m = model();
        let strong = Evidence {
            inliers: 200,
            inlier_ratio: 0.6,
            spread: 0.5,
            semantic_agreement: Some(0.85),
            ..Default::default()
        };
        let weak = Evidence { inliers: 14, inlier_ratio: 0.1, spread: 0.1, ..strong };
        assert!(m.probability(&strong.features()) > 0.9);
        assert!(m.probability(&weak.features()) < m.probability(&strong.features()));
        assert_eq!(m.weakest(&weak.features()), RejectReason::FewInliers);
        let second = SecondMode {
            pose: Pose::IDENTITY,
            inliers: 190,
            inlier_ratio: 0.95,
            weight_ratio: 0.9,
            distance: 80.0,
            semantic_agreement: None,
        };
        let aliased = Evidence { second_mode: Some(second), ..strong };
        assert!(m.probability(&aliased.features()) < m.probability(&strong.features()));
        assert_eq!(m.weakest(&aliased.features()), RejectReason::SecondMode);
    }

    #[test]
    fn features_of_the_residuals_the_covariance_and_the_second_modes_labels() {
        let second = SecondMode {
            pose: Pose::IDENTITY,
            inliers: 40,
            inlier_ratio: 0.5,
            weight_ratio: 0.5,
            distance: 80.0,
            semantic_agreement: Some(0.6),
        };
        let e = Evidence {
            semantic_agreement: Some(0.9),
            second_mode: Some(second),
            residual_ratio: 0.2,
            position_sigma: 0.05,
            ..Default::default()
        };
        let f = e.features();
        assert_eq!(f[9], 0.2);
        assert!((f[10] - 0.05f64.ln()).abs() < 1e-12);
        assert!((f[11] - 0.3).abs() < 1e-12, "own agreement less the second mode's");
        // Without a covariance, as no evidence at all: the worst residual ratio and the
        // widest sigma.
        let none = Evidence { residual_ratio: 1.0, position_sigma: f64::INFINITY, ..e };
        assert_eq!((none.features()[9], none.features()[10]), (1.0, LOG_SIGMA_RANGE.1));
        let nothing = Evidence::default().features();
        assert_eq!((nothing[9], nothing[10]), (1.0, LOG_SIGMA_RANGE.1));
        assert_eq!(Evidence { position_sigma: f64::NAN, ..e }.features()[10], LOG_SIGMA_RANGE.1);
        // Plain mode has no labels, so no margin.
        assert_eq!(Evidence { semantic_agreement: None, ..e }.features()[11], 0.0);
    }

    #[test]
    fn the_prior_distance_index_names_its_feature() {
        assert_eq!(FEATURE_NAMES[PRIOR_DISTANCE_FEATURE], "prior_distance");
        let evidence = Evidence { prior_distance: Some(2.5), ..Evidence::default() };
        assert_eq!(evidence.features()[PRIOR_DISTANCE_FEATURE], 2.5);
    }

    #[test]
    fn spread_counts_occupied_cells() {
        assert_eq!(spread([[1.0, 1.0], [2.0, 2.0]].into_iter(), 800, 600), 1.0 / 64.0);
        let corners = [[0.0, 0.0], [799.9, 0.0], [0.0, 599.9], [800.0, 600.0]];
        assert_eq!(spread(corners.into_iter(), 800, 600), 4.0 / 64.0);
        assert_eq!(spread(std::iter::empty(), 800, 600), 0.0);
    }
}
