//! Localizer configuration: capacities (fixed at construction), budgets and modes.

use std::time::Duration;

use crate::pipeline::integrity::{ConfidenceModel, LogisticModel};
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

/// Which modes take a second look at a rejected pose
/// ([`LocalizerConfig::second_mode_retry`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum SecondModeRetry {
    /// Neither: a rejected pose stays rejected.
    Never,
    /// Semantic mode (the default). In plain mode the second look's poses are wrong more
    /// often: on the tuning seeds the day threshold would have had to rise from 0.77 to
    /// 0.79 for them (docs/accuracy.md).
    #[default]
    SemanticMode,
    /// Semantic and plain mode.
    Always,
}

impl SecondModeRetry {
    /// Whether a localizer in `mode` takes the second look.
    pub fn applies_to(self, mode: Mode) -> bool {
        match self {
            SecondModeRetry::Never => false,
            SecondModeRetry::SemanticMode => mode == Mode::Semantic,
            SecondModeRetry::Always => true,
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
    /// The inliers of the temporary poses when at least one candidate has a reliable one
    /// (at least [`LocalizerConfig::min_inliers`] inliers); otherwise every match of every
    /// candidate, uniformly weighted. At night few candidates match well enough for a
    /// temporary pose, and the correct matches spread over many of them only add up in
    /// the pool.
    Adaptive,
}

/// How each candidate's semantic score becomes the sampling weight of its matches in the
/// final RANSAC (semantic mode). Weights are normalised over the candidates either way.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SemanticWeighting {
    /// The paper: the weight is the score itself, the number of label-consistent projected
    /// map points. It grows with how many map points a pose sees, so a wrong pose in a
    /// busy street can outweigh the right one in a sparse place.
    Count,
    /// The candidate's agreement ratio (consistent / projected points) relative to the
    /// best candidate's: full weight from `full_weight_at` of the best ratio up, falling
    /// off as the `falloff_power`-th power below it; candidates with fewer than
    /// `min_projected` usable projections get no weight (too few points to judge). The
    /// best ratio is taken over the candidates whose temporary pose has at least
    /// [`LocalizerConfig::min_inliers`] inliers (all candidates if none has), so that a
    /// pose fitted to a handful of matches does not set the bar. Semantics then vetoes
    /// poses whose surroundings disagree with the query's labels, and leaves candidates it
    /// cannot tell apart (an aliased copy in the same kind of street) to the geometry.
    /// Default.
    RelativeAgreement {
        /// Fraction of the best candidate's agreement ratio that gets full weight, in (0, 1].
        full_weight_at: f64,
        /// Steepness of the fall-off below `full_weight_at`.
        falloff_power: i32,
        /// Fewest usable projected points for a candidate to get any weight.
        min_projected: u32,
    },
}

impl Default for SemanticWeighting {
    fn default() -> Self {
        SemanticWeighting::RelativeAgreement { full_weight_at: 0.8, falloff_power: 8, min_projected: 10 }
    }
}

impl SemanticWeighting {
    /// The unnormalised weight of a candidate that scored `consistent` of `projected`
    /// points, given the best agreement ratio among the query's candidates
    /// ([`SemanticWeighting::best_ratio`]) and the weight given to a zero count.
    pub fn weight(self, consistent: u32, projected: u32, best_ratio: f64, zero_score_weight: f64) -> f64 {
        match self {
            SemanticWeighting::Count if consistent == 0 => zero_score_weight,
            SemanticWeighting::Count => consistent as f64,
            SemanticWeighting::RelativeAgreement { full_weight_at, falloff_power, min_projected } => {
                if projected < min_projected.max(1) || !(best_ratio > 0.0) {
                    return zero_score_weight;
                }
                let relative = consistent as f64 / projected as f64 / best_ratio / full_weight_at;
                if relative >= 1.0 { 1.0 } else { relative.powi(falloff_power.max(1)).max(zero_score_weight) }
            }
        }
    }

    /// The reference agreement ratio of a query's candidates (0 if none qualifies):
    /// `scores` yields (consistent, projected, temporary inliers) per candidate with a
    /// temporary pose; the best ratio among those with enough projected points and at
    /// least `min_inliers` inliers, or, if none has that many inliers, among all.
    pub fn best_ratio(self, scores: impl Iterator<Item = (u32, u32, u32)> + Clone, min_inliers: u32) -> f64 {
        let min_projected = match self {
            SemanticWeighting::Count => return 0.0,
            SemanticWeighting::RelativeAgreement { min_projected, .. } => min_projected.max(1),
        };
        let best = |min_inliers: u32| {
            scores
                .clone()
                .filter(|&(_, p, i)| p >= min_projected && i >= min_inliers)
                .map(|(c, p, _)| c as f64 / p as f64)
                .fold(0.0, f64::max)
        };
        let reliable = best(min_inliers);
        if reliable > 0.0 { reliable } else { best(0) }
    }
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
    /// Threads of the localizer, the caller included (a team of `threads - 1` worker
    /// threads started once in `Localizer::new`; see `sys::workers`). Default 2.
    pub threads: usize,
    /// Candidates retrieved per query (the paper: 30 by day, 50 at night). Default 30.
    pub k: usize,
    /// Lowe's ratio (the paper: 0.9, relaxed to keep possibly correct matches).
    pub ratio: f32,
    /// Final-pose mode.
    pub mode: Mode,
    /// RANSAC of each candidate's temporary pose (uniform weights). Default: at most 500
    /// iterations, confidence 0.999. Its `adaptive_min_inliers` (0 by default) trades
    /// weak temporary poses for time where most candidates are wrong places: with 8, a
    /// wrong candidate's RANSAC stops once an 8-inlier pose would have been drawn instead
    /// of running to its cap (`localize --candidate-min-inliers`; docs/PERFORMANCE.md has
    /// what it gains and loses).
    pub candidate_ransac: RansacOptions,
    /// The final weighted RANSAC on the pooled matches. Its local optimizations refine on
    /// at most 1,000 inliers by default (`RansacOptions::lo_max_inliers`): day pools of
    /// 8,000-19,000 matches that are nearly all inliers otherwise spend most of the final
    /// RANSAC re-refining every new best model; the refinement after it uses every inlier.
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
    /// How semantic scores become sampling weights (semantic mode).
    pub semantic_weighting: SemanticWeighting,
    /// Weight of a candidate whose semantic score is zero (or, with
    /// [`SemanticWeighting::RelativeAgreement`], too few points to judge or a weight below
    /// this), relative to full weight, so that its matches stay sampleable. Default 0.
    pub zero_score_weight: f64,
    /// The calibrated confidence of a final pose (see [`crate::pipeline::integrity`]).
    /// Default: the model `map-tools calibrate` fitted on the generated calibration worlds
    /// (docs/accuracy.md).
    pub confidence: ConfidenceModel,
    /// A final pose is reported only with at least this confidence; below it the result is
    /// `Status::Rejected` and the pose stays in `Localization::estimate`. 0 reports every
    /// pose with enough inliers. Default [`DEFAULT_MIN_CONFIDENCE`], for a query whose
    /// lighting is not known; a caller who knows it, as it knows which k to use, sets
    /// [`DEFAULT_DAY_MIN_CONFIDENCE`] or [`DEFAULT_NIGHT_MIN_CONFIDENCE`]
    /// (`Localizer::set_min_confidence`; docs/accuracy.md shows the trade-off). In [0, 1].
    pub min_confidence: f64,
    /// How position priors gate retrieval and check the final pose.
    pub prior: PriorOptions,
    /// When the final pose is rejected and its own confidence is below
    /// [`SECOND_MODE_MAX_FIRST_CONFIDENCE`], refine its second mode (the strongest
    /// distinct temporary pose) on the pool and judge it as the final pose is; report it if
    /// it is accepted. The final RANSAC votes by the candidates' weights, and at an aliased
    /// place the right copy can lose that vote while its own evidence is stronger. Only
    /// rejected queries change. Default [`SecondModeRetry::SemanticMode`]: it reports more
    /// right poses at the same thresholds (docs/accuracy.md).
    pub second_mode_retry: SecondModeRetry,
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
    /// `candidate_ransac_budget`. Default 2^27 (~134 M pairs: 2,048 features against 30
    /// images of ~2,200 descriptors). What it bounds: the matching of one query to
    /// 17 G multiply-adds of 128-element descriptors, about 70 ms of one core at the
    /// ~240 G/s the matcher sustains in the pipeline (docs/PERFORMANCE.md), so a query
    /// that would match far more (the adversarial worst case, or k raised to the
    /// capacity) costs at most about that. It is 1.6x the most a query of the generated
    /// city worlds needs at k = 30 (82.9 M pairs, seed 3), so no such query is degraded.
    /// Raise it with the features per query and the candidates' sizes (4,096 SuperPoint
    /// features against 50 images of 2,000 keypoints is ~410 M pairs); `u64::MAX` turns
    /// it off.
    pub matching_budget_pairs: u64,
    /// With two or more threads, databases of at least this many images are scanned by
    /// two workers, one half each (the merged top k is exactly the one-thread result).
    /// Default 2,048: below it, waking the second worker costs more than half a scan saves.
    pub parallel_retrieval_min_images: usize,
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
            // The semantic weights decide which model wins, not only which are drawn (see
            // `RansacOptions::weighted_scoring`); plain mode has no weights, so no effect.
            final_ransac: RansacOptions {
                weighted_scoring: true,
                lo_max_inliers: FINAL_LO_MAX_INLIERS,
                ..RansacOptions::default()
            },
            pooling: Pooling::TemporaryInliers,
            refinement_loss_px: 2.0,
            merge_duplicate_matches: false,
            min_candidate_matches: 6,
            min_inliers: 12,
            max_semantic_radius: 150.0,
            semantic_weighting: SemanticWeighting::default(),
            zero_score_weight: 0.0,
            confidence: DEFAULT_CONFIDENCE,
            min_confidence: DEFAULT_MIN_CONFIDENCE,
            prior: PriorOptions::default(),
            second_mode_retry: SecondModeRetry::SemanticMode,
            deadline: None,
            seed: 0x005E_310C,
            candidate_ransac_budget: 15_000,
            matching_budget_pairs: 1 << 27,
            parallel_retrieval_min_images: 2048,
        }
    }
}

/// The default acceptance threshold by day: on the calibration worlds, the smallest
/// confidence at which at most 0.8 % of the day poses semloc reports are beyond (5 m,
/// 10 deg), in semantic mode and in plain mode, on the worlds of each descriptor model
/// apart (isotropic: semantic needs 0.51, plain 0.73; SIFT's statistics: 0.59 and 0.77),
/// counted and as the poses' own confidences expect, each pose judged by the model fitted
/// on the other half of the seeds (`map-tools calibrate --max-wrong 0.8 --per-study`).
/// The 0.2 points below the 1 % target are a margin for the sampling noise of a threshold
/// chosen at its edge (docs/accuracy.md).
pub const DEFAULT_DAY_MIN_CONFIDENCE: f64 = 0.77;

/// The default acceptance threshold at night (`night` and `night-rain`), chosen as
/// [`DEFAULT_DAY_MIN_CONFIDENCE`] is on the night poses (isotropic worlds: semantic needs
/// 0.94, plain 0.89; SIFT's statistics: 0.96 and 0.96).
pub const DEFAULT_NIGHT_MIN_CONFIDENCE: f64 = 0.96;

/// The default acceptance threshold of [`LocalizerConfig::min_confidence`], for a query
/// whose lighting is not known: it must meet the day and the night target, so it is the
/// larger of [`DEFAULT_DAY_MIN_CONFIDENCE`] and [`DEFAULT_NIGHT_MIN_CONFIDENCE`].
pub const DEFAULT_MIN_CONFIDENCE: f64 = DEFAULT_DAY_MIN_CONFIDENCE.max(DEFAULT_NIGHT_MIN_CONFIDENCE);

/// The default acceptance threshold of a final pose that agrees with the query's prior
/// ([`PriorOptions::min_confidence`]), day and night. `map-tools calibrate` applies the rule
/// of [`DEFAULT_DAY_MIN_CONFIDENCE`] to the poses of semloc's two modes with GNSS priors and
/// in sequence mode that agree with their prior: at most 0.1 % of them are wrong at any
/// threshold on the tuning seeds, so this is calibrate's floor (`--min-threshold`), under
/// which a pose its own confidence calls more likely wrong than right would be reported.
pub const DEFAULT_PRIOR_MIN_CONFIDENCE: f64 = 0.5;

/// The second look ([`LocalizerConfig::second_mode_retry`]) is taken only for a rejected
/// pose whose own confidence is below this. A rejected pose that its confidence calls more
/// likely right than wrong, beside a strong second mode elsewhere, is an ambiguous place,
/// and the query stays rejected. On the tuning seeds (both modes, both descriptor models)
/// 68 of the second look's 75 wrong poses replaced such a first pose, and 132 of its 382
/// right ones (docs/accuracy.md).
pub const SECOND_MODE_MAX_FIRST_CONFIDENCE: f64 = 0.5;

/// Largest inlier set of a final-RANSAC local optimization by default (see
/// [`LocalizerConfig::final_ransac`]). Pools below it are unaffected.
pub const FINAL_LO_MAX_INLIERS: u32 = 1000;

/// The default confidence model (see [`LocalizerConfig::confidence`]), quadratic in the
/// evidence: fitted by `map-tools calibrate --queries A/queries.csv --queries
/// B/queries.csv --max-wrong 0.8 --per-study` on the small and medium generated worlds of
/// seeds 1-6 and 19-30, with both descriptor models (`map-tools study --sizes small,medium
/// --seeds 1-6,19-30 --priors --out A`, and the same with `--descriptor-model sift-like
/// --out B`), 143,079 estimates, 71,606 of them without a prior; checked on seeds 7-18 of
/// both models in docs/accuracy.md.
#[rustfmt::skip]
pub const DEFAULT_CONFIDENCE: ConfidenceModel = ConfidenceModel {
    semantic: LogisticModel {
        bias: -8.515856853268517,
        weights: [0.6421466352449261, -6.82030463499702, 58.75288224843626, 18.134655458026902, -1.6233907072450597, 0.23732630639019958, 0.0, 4.2326691425450695, -7.5229218133029185, -9.14970026773501, 1.6461246480292187, -3.7084434884229247],
        pair_weights: [0.13807133854650072, 1.3106065417092472, -3.8600993825566965, 1.0109002124409312, -1.05370781641725, -0.3946549220954695, 0.0, -0.732833492352124, -0.5398754941478848, 2.1584180994051763, 0.05900861761345077, 0.18321984553579224, 5.3416664178110755, -18.093625388216964, -6.592873083047558, 7.87406007676457, -0.034612704473922805, 0.0, 1.7152914553790195, -0.5635494717177744, -7.084678046944031, -0.8743448902886888, -2.643006937671578, -15.104454431052359, -4.5894153113146094, -8.07535440649038, -1.9594591369612495, 0.0, 0.8448301520866274, -13.027970060767665, -2.8399264609382753, -0.5499426503957662, -7.2184803033715585, -4.3012571248809115, -1.0531845732130738, -2.973737166113923, 0.0, -2.4823083165126327, 3.5078053303046217, -19.5307964110472, 0.46724972607340126, 3.76627315544897, 0.5934671723686363, -0.025355948010488846, 0.0, -0.05302600113177105, -2.28685869205039, 5.146789172952477, -0.5493566011001562, 0.6696540213409872, 0.7039394452324327, 0.0, -0.247899855392433, -0.5618479907430284, -0.6286314645967689, -0.6491874087777927, 5.094561690692557, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.43219211434028687, -2.1514716886100604, 4.651279752378555, -0.16819809349264594, 1.6241696371445926, 12.597807642915361, -5.7397009428085815, 0.0147963639272918, 3.7431862011851798, -11.977300881738254, -1.4716199595852328, 3.9092609452292275, 0.1564758523664022, 0.07214873279903604, -3.026838172458821],
        lower: [1.3862943611198906, 0.012797074954296161, 0.015625, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.019843345284824076, -6.0543953367803205, -1.0],
        upper: [6.9957661563048505, 1.0, 0.609375, 1.0, 4.0, 4.0, 0.0, 3.6375861597263857, 1.0, 1.0, 4.0, 1.0],
        reference: [5.027804446693704, 0.7822726976170163, 0.2902105785485856, 0.8423887960585044, 0.143345856858783, 0.07133313134184767, 0.0, 2.764430064281379, 0.6573095010066383, 0.0734548504136301, -4.320663421237404, 0.3399004176507566],
    },
    geometric: LogisticModel {
        bias: -3.785541365854292,
        weights: [2.3092957469799362, -9.247608292429867, 49.21842272813675, 0.0, -1.2778887300780741, -1.2778887300771435, 0.0, 4.48586371641169, -4.523864971440562, -10.413335187058975, 1.1200909470668243, 0.0],
        pair_weights: [0.08204773833829596, 0.19959755171270305, -3.5429353125308767, 0.0, -1.0979139628677639, -1.0979139628678185, 0.0, -0.8028424406761668, -0.8729360636141904, 1.0591237386824268, -0.18335403667532554, 0.0, 8.19486206640779, -16.50300096675444, 0.0, 3.6721127962890527, 3.6721127962881317, 0.0, 1.6353219698551409, -3.2841870283923718, -5.273705559553421, -0.4617936098364942, 0.0, -19.395369203360737, 0.0, -3.459044437636528, -3.4590444376402347, 0.0, 1.8852958596423435, -13.762315871189347, 2.0343216449992467, -0.8528344644489904, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.9649346235400524, 0.9649346235413371, 0.0, -0.15862896628953013, -1.0725883983056936, -1.9881551206985937, -0.34939545912816067, 0.0, 0.9649346235426234, 0.0, -0.15862896628928752, -1.0725883983055366, -1.9881551206987176, -0.3493954591280809, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.7951247191803688, -0.5416515971140524, 3.9202810056957396, 0.09464661910360363, 0.0, 11.353712035669627, -4.910297759399787, -0.0579222903905374, 0.0, -25.32809659537289, -0.3660632864182003, 0.0, 0.06892506121171985, 0.0, 0.0],
        lower: [1.3862943611198906, 0.01775147928994083, 0.015625, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.002779982028313109, -6.17703311877635, 0.0],
        upper: [6.9957661563048505, 1.0, 0.609375, 0.0, 2.857142857142857, 2.857142857142859, 0.0, 3.6375861597263857, 1.0, 1.0, 4.0, 0.0],
        reference: [5.058467541648362, 0.7920344297527666, 0.2926529081898752, 0.0, 0.12197244478216895, 0.12197244478216904, 0.0, 2.780105287271602, 0.6650937933484269, 0.07329198590199973, -4.342841917774512, 0.0],
    },
    semantic_with_prior: LogisticModel {
        bias: 5.45495092745736,
        weights: [2.0231081875576584, -13.023376962833055, 17.76023426184754, 14.985296694751641, -2.9554232704228265, -14.519092223855262, -1.0983862624597418, 2.4473679881082715, -14.248653083789796, -22.196286311778675, 0.7746072936065737, -2.648043928277981],
        pair_weights: [0.14941064240980537, -0.19444125506719404, 0.029938659292932792, -1.7916105478852307, -0.3355738926543325, 0.4421468360127583, -0.12338724342187724, -0.46744179694378735, -0.336300774758479, -4.741597228866234, -0.10511787158354395, 0.2867422219538351, -2.72812906230037, -22.079919929887904, 0.5934592050185385, 1.8803333211203377, 15.33196548243037, 1.580729917151953, 3.105467548749082, 13.002631029126574, -61.49070028052274, -2.316127720224684, 1.947275633772477, 11.043776696208962, -4.093862214984205, -1.9953471124805333, 8.861920761494014, 2.0896953713250053, -2.2643347399583247, -7.7786562915807345, 193.43447173132964, 0.6032797259939529, 2.2277338179666115, 0.9267810230156971, 4.976505706409405, -9.510283585275818, 0.12620671820311388, -2.1988467092417165, 4.704526709483402, -27.402748216868737, 0.1609495818000383, -1.4075123999736843, 1.042148098186846, -1.059148433561322, -0.3398281944031303, 1.6889836304374783, -2.4286430525247957, -35.812976241330325, 0.2596975460828388, 0.8385149615560864, 4.1267988598452945, 0.47037014628939855, 0.4202296977989716, -6.817389536740286, 61.854163474038046, 0.15488348318536935, 6.974426226894867, 0.024839171092812626, -0.12964870477956694, -0.8828541253838806, -0.8766187209021903, -0.07072688000148435, 0.16984945665205622, -0.06916305982781792, -1.540248814304246, 4.272751997663969, 0.23242579244120787, 1.0451094692621303, 5.645609824135843, 60.1851297576384, 1.0829233712314166, 1.3085169283672369, 16.97804406949764, -0.7076417869533843, 7.595259412932838, 0.05305527419260086, 0.7949471585238622, -2.410009809793897],
        lower: [1.3862943611198906, 0.012797074954296161, 0.03125, 0.0, 0.0, 0.0, 0.0020646291239340597, 0.0, 0.0, 0.008586513076807661, -6.053953793437097, -0.6185567010309279],
        upper: [6.996681488176539, 1.0, 0.625, 1.0, 4.0, 1.2, 10.0, 3.784189633918261, 1.0, 1.0, 4.0, 1.0],
        reference: [4.921682076334743, 0.900248636508759, 0.28327522559476104, 0.8388259842964212, 0.10665766939043443, 0.05453762475443605, 1.0032718141069619, 2.9301379320300107, 0.7487207564450117, 0.07403665937157847, -4.252773506038793, 0.32200123285566323],
    },
    geometric_with_prior: LogisticModel {
        bias: 8.42111564310532,
        weights: [0.6192502951562868, -21.23947504738927, 47.02232068284383, 0.0, -4.253845831855076, -4.253845831852689, -1.241338337866189, 1.6214206452456206, -8.906389707769346, 41.85872498996821, -0.1590261506195906, 0.0],
        pair_weights: [0.19652825304551055, -0.08212545913239885, -1.4781513859514228, 0.0, -0.48634563605792597, -0.48634563605802733, -0.06974321610616058, -0.39704074970233677, 0.2335449175902513, -8.05995075707666, -0.0027731410332547473, 0.0, 0.8847921651987061, -17.758725398286433, 0.0, 8.975513072372067, 8.975513072370465, 1.8257003096287252, 3.522255035386747, 11.575450964930988, -23.35264249181404, -1.8301650689720617, 0.0, -2.308899248509681, 0.0, 0.40808668569611123, 0.4080866856944962, 1.927414605516213, -2.0924903171811446, -2.4149856278942656, 49.36941805184692, 3.669580835771787, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2091848120662239, 0.20918481206787606, 0.03789995040453015, 0.2533284759588863, -3.4570832887942675, -5.119389508078316, -0.21945304606995283, 0.0, 0.20918481206956024, 0.037899950404653666, 0.25332847595894714, -3.4570832887945855, -5.119389508079218, -0.21945304606982183, 0.0, 0.039616636092446374, -0.05853241110863763, -0.9725676079090565, -1.8223186980204453, 0.013966074607066408, 0.0, -0.48804297170630584, -3.4402790031428627, 13.27699152506544, -0.1315561935587874, 0.0, 5.81216240457018, 36.61325456264767, 0.4325987193034003, 0.0, -158.284985124488, 9.21888743420161, 0.0, 0.02771878504118801, 0.0, 0.0],
        lower: [1.3862943611198906, 0.07407407407407407, 0.015625, 0.0, 0.0, 0.0, 0.0020646291240078696, 0.0, 0.0, 0.010333967575405353, -6.053953793437097, 0.0],
        upper: [6.996681488176539, 1.0, 0.625, 0.0, 1.244186046511628, 1.244186046511626, 10.0, 3.784189633918261, 1.0, 1.0, 4.0, 0.0],
        reference: [4.936132749888861, 0.9045430238426211, 0.28459159298346137, 0.0, 0.09575377515400746, 0.09575377515400761, 0.9978247723864037, 2.9357652832426506, 0.7522243511911308, 0.07398725345814071, -4.264274166194046, 0.0],
    },
};

/// How priors are used (`k`, `m` and `m_c` as in the [`crate::pipeline::prior`] module
/// docs).
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub struct PriorOptions {
    /// Gate width in standard deviations (`k`). Default 4: a correct
    /// fix with Gaussian error falls outside it with probability below 0.3 % (chi-square,
    /// 3 degrees of freedom), and the margins below widen it further.
    pub gate_sigmas: f64,
    /// How far from the prior's centre a database camera may stand and still see the
    /// query's surroundings, map units (`m`). Default 25: about one block of street
    /// frontage in the generated and the RobotCar worlds.
    pub retrieval_margin: f64,
    /// Slack of the final check, map units (`m_c`): the geo-registration's own error.
    /// Default 2.
    pub check_margin: f64,
    /// When the gated run finds no pose that agrees with the prior, run again with global
    /// retrieval (the prior may be a multipath outlier). Default true.
    pub fallback: bool,
    /// A fallback pose that disagrees with the prior is reported only with at least this
    /// confidence: the image evidence must be strong to overrule the prior. Default 0.95.
    pub override_confidence: f64,
    /// The acceptance threshold of a final pose that agrees with the prior, in [0, 1], in
    /// place of [`crate::pipeline::LocalizerConfig::min_confidence`] (which still applies to
    /// a pose that disagrees): the prior has already ruled out the far, aliased places that
    /// confident wrong poses come from, so fewer right poses need to be turned away. Default
    /// [`DEFAULT_PRIOR_MIN_CONFIDENCE`], day and night.
    pub min_confidence: f64,
    /// With an orientation prior, database images whose optical axis is further than this
    /// from the prior's (plus `gate_sigmas` of its standard deviation) are not retrieved,
    /// radians. Default 1.2 (about 70 degrees: a query sees what cameras looking roughly
    /// the same way saw).
    pub heading_margin: f64,
}

impl Default for PriorOptions {
    fn default() -> Self {
        Self {
            gate_sigmas: 4.0,
            retrieval_margin: 25.0,
            check_margin: 2.0,
            fallback: true,
            override_confidence: 0.95,
            min_confidence: DEFAULT_PRIOR_MIN_CONFIDENCE,
            heading_margin: 1.2,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn count_weighting_is_the_papers_score() {
        let w = SemanticWeighting::Count;
        assert_eq!(w.weight(42, 100, 0.0, 0.0), 42.0);
        assert_eq!(w.weight(0, 100, 0.0, 0.25), 0.25);
        assert_eq!(w.best_ratio([(9, 10, 50)].into_iter(), 12), 0.0);
    }

    #[test]
    fn relative_agreement_vetoes_disagreeing_candidates_and_ties_agreeing_ones() {
        let w = SemanticWeighting::default();
        // The right place: 85 % of its points agree; an aliased copy in the same kind of
        // street 80 %; a copy in another setting 45 %.
        let best = w.best_ratio([(85, 100, 40), (80, 100, 35), (45, 100, 30)].into_iter(), 12);
        assert_eq!(best, 0.85);
        assert_eq!(w.weight(85, 100, best, 0.0), 1.0);
        assert_eq!(w.weight(80, 100, best, 0.0), 1.0);
        assert!(w.weight(45, 100, best, 0.0) < 0.05);
        // Too few points to judge: no weight, or the floor.
        assert_eq!(w.weight(9, 9, best, 0.0), 0.0);
        assert_eq!(w.weight(9, 9, best, 0.1), 0.1);
    }

    #[test]
    fn a_pose_fitted_to_a_handful_of_matches_does_not_set_the_bar() {
        let w = SemanticWeighting::default();
        // 30 of 30 agree, but its temporary pose has 4 inliers.
        let best = w.best_ratio([(30, 30, 4), (22, 46, 40)].into_iter(), 12);
        assert!((best - 22.0 / 46.0).abs() < 1e-12);
        // With no reliable candidate, every candidate counts.
        assert_eq!(w.best_ratio([(30, 30, 4), (22, 46, 5)].into_iter(), 12), 1.0);
    }
}
