//! Localizer configuration: capacities (fixed at construction), budgets and modes.

use std::time::Duration;

use crate::ransac::RansacOptions;

/// How the final pose is found (the paper's Table 1 rows).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Mode {
    /// The paper: pooled matches, RANSAC sampling weighted by each retrieved image's
    /// semantic consistency score.
    #[default]
    Semantic,
    /// The paper's "Non-semantics" ablation: pooled matches, uniform sampling weights.
    Plain,
    /// Image retrieval only: the pose of the top-1 retrieved database image (the paper's
    /// NetVLAD row).
    Retrieval,
}

impl Mode {
    /// The mode's name as the CLI and the statistics spell it.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Semantic => "semantic",
            Mode::Plain => "plain",
            Mode::Retrieval => "retrieval",
        }
    }
}

/// Which 2D-3D matches of a candidate are pooled for the final RANSAC.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum Pooling {
    /// Every ratio-test match of every candidate, as the paper describes.
    AllMatches,
    /// Only the inliers of each candidate's temporary pose (candidates without one pool
    /// nothing). The map keeps only triangulated keypoints, so a ratio test against one
    /// image's few hundred descriptors passes many wrong matches; the temporary pose
    /// already separates them, and the final RANSAC then sees a far higher inlier ratio.
    /// The semantic weights act exactly as with all matches. Default.
    #[default]
    TemporaryInliers,
}

/// Capacities: every buffer of the localizer is allocated once from these, in
/// [`crate::pipeline::Localizer::new`]. Inputs beyond a capacity are truncated and the
/// truncation is counted in the result, never an error.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub struct Capacities {
    /// Query features kept (the first ones; detectors emit the strongest first). Default 8192.
    pub max_query_features: usize,
    /// Largest k (retrieved or caller-given candidates). Default 64.
    pub max_candidates: usize,
    /// 2D-3D matches kept per candidate image. Default 4096.
    pub max_matches_per_candidate: usize,
    /// Pooled 2D-3D matches for the final RANSAC. Default 65,536.
    pub max_pooled_matches: usize,
    /// Map points tested by Eq. (1) per candidate's semantic score. Default 30,000.
    pub max_projected_points: usize,
}

impl Default for Capacities {
    fn default() -> Self {
        Self {
            max_query_features: 8192,
            max_candidates: 64,
            max_matches_per_candidate: 4096,
            max_pooled_matches: 65_536,
            max_projected_points: 30_000,
        }
    }
}

/// Configuration of a [`crate::pipeline::Localizer`].
#[derive(Clone, Debug)]
#[non_exhaustive]
pub struct LocalizerConfig {
    /// Buffer sizes, fixed at construction.
    pub capacities: Capacities,
    /// Worker threads of the localizer's own pool (not rayon's global one). Default 2.
    pub threads: usize,
    /// Candidates retrieved per query (the paper: 30 by day, 50 at night). Default 30.
    pub k: usize,
    /// Lowe's ratio (the paper: 0.9, relaxed to keep possibly correct matches).
    pub ratio: f32,
    /// Final-pose mode.
    pub mode: Mode,
    /// RANSAC of each candidate's temporary pose (uniform weights).
    pub candidate_ransac: RansacOptions,
    /// The final weighted RANSAC on the pooled matches.
    pub final_ransac: RansacOptions,
    /// Which matches of each candidate go into the final RANSAC.
    pub pooling: Pooling,
    /// Count a 2D-3D match found through several candidates once (summing their weights).
    /// The paper pools every candidate's matches as they are, so a place that many
    /// retrieved images show gathers more votes; that is the bias its semantic weights
    /// correct. Default false (the paper).
    pub merge_duplicate_matches: bool,
    /// Scale of the Cauchy loss of the final refinement on the inliers, pixels (COLMAP's
    /// `loss_function_scale`). Default 2: about twice the keypoint noise of SIFT, so
    /// matches a few pixels off still pull, gross ones hardly.
    pub refinement_loss_px: f64,
    /// Fewest 2D-3D matches a candidate needs for a temporary pose.
    pub min_candidate_matches: usize,
    /// Fewest final inliers for a query to count as localized. Default 12.
    pub min_inliers: u32,
    /// Cap on the search radius of the semantic score around the temporary camera centre,
    /// map units (the map's largest `d_max` bounds it anyway). Default 150.
    pub max_semantic_radius: f32,
    /// Weight of a candidate whose semantic score is zero, relative to a score of one, so
    /// that its matches stay sampleable (the paper's soft constraint). Default 0.
    pub zero_score_weight: f64,
    /// Wall-clock budget of one query; when it passes, the localizer finishes with what it
    /// has and marks the result degraded. Default none.
    pub deadline: Option<Duration>,
    /// Seed of every random stream (per candidate and final, derived deterministically).
    pub seed: u64,
    /// Per-query budget of the candidates' temporary-pose RANSACs, in iterations in total:
    /// each matched candidate may run at most `candidate_ransac_budget / candidates`
    /// iterations (and never more than `candidate_ransac.max_iterations`). Bounds the worst
    /// case (every match an outlier, every RANSAC at its cap) by the same amount at any k,
    /// deterministically: the split depends on k and the budget only, never on time or the
    /// thread count. Default 15,000 = 30 x 500: queries at the default k = 30 are not
    /// affected.
    pub candidate_ransac_budget: u32,
    /// Per-query budget of the matching stage, in descriptor pairs compared (query features
    /// x db descriptors, summed over the candidates): candidates are matched in rank order
    /// while the budget lasts, the first always; the rest are skipped (their result is
    /// empty and the localization is marked degraded). Deterministic like
    /// `candidate_ransac_budget`. Default 2^26 (~67 M pairs, 2,048 features against 30
    /// images of ~1,100 descriptors), above every query of the generated city world at
    /// k = 30; it cuts the adversarial k = 64 worst case to about the cost of k = 30.
    pub matching_budget_pairs: u64,
}

impl Default for LocalizerConfig {
    fn default() -> Self {
        // A temporary pose only has to be good enough to score: a lower confidence and
        // budget than the final pose.
        let candidate_ransac = RansacOptions { max_iterations: 500, confidence: 0.999, ..RansacOptions::default() };
        Self {
            capacities: Capacities::default(),
            threads: 2,
            k: 30,
            ratio: 0.9,
            mode: Mode::Semantic,
            candidate_ransac,
            final_ransac: RansacOptions::default(),
            pooling: Pooling::TemporaryInliers,
            refinement_loss_px: 2.0,
            merge_duplicate_matches: false,
            min_candidate_matches: 6,
            min_inliers: 12,
            max_semantic_radius: 150.0,
            zero_score_weight: 0.0,
            deadline: None,
            seed: 0x5E31_0C,
            candidate_ransac_budget: 15_000,
            matching_budget_pairs: 1 << 26,
        }
    }
}
