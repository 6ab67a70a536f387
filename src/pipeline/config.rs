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
    /// RANSAC of each candidate's temporary pose (uniform weights).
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
    /// When the final pose is rejected, refine its second mode (the strongest distinct
    /// temporary pose) on the pool and judge it as the final pose is; report it if it is
    /// accepted. The final RANSAC votes by the candidates' weights, and at an aliased place
    /// the right copy can lose that vote while its own evidence is stronger. Only rejected
    /// queries change. Default false: on the held-out worlds it reports more right poses,
    /// but the night's wrong share of semantic mode rises above the 1 % target
    /// (docs/accuracy.md).
    pub second_mode_retry: bool,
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
            second_mode_retry: false,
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
/// 10 deg), in semantic mode (which needs 0.50) and in plain mode (0.72), counted and as
/// the poses' own confidences expect, each pose judged by the model fitted on the other
/// half of the seeds (`map-tools calibrate --max-wrong 0.8`). The 0.2 points below the 1 %
/// target are a margin for the sampling noise of a threshold chosen at its edge
/// (docs/accuracy.md).
pub const DEFAULT_DAY_MIN_CONFIDENCE: f64 = 0.72;

/// The default acceptance threshold at night (`night` and `night-rain`), chosen as
/// [`DEFAULT_DAY_MIN_CONFIDENCE`] is on the night poses.
pub const DEFAULT_NIGHT_MIN_CONFIDENCE: f64 = 0.9;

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

/// Largest inlier set of a final-RANSAC local optimization by default (see
/// [`LocalizerConfig::final_ransac`]). Pools below it are unaffected.
pub const FINAL_LO_MAX_INLIERS: u32 = 1000;

/// The default confidence model (see [`LocalizerConfig::confidence`]), quadratic in the
/// evidence: fitted by `map-tools calibrate --queries A/queries.csv --queries
/// B/queries.csv --max-wrong 0.8` on the small and medium generated worlds of seeds 1-6 and
/// 19-30 (`map-tools study --sizes small,medium --seeds 1-6 --priors --out A`, and `--seeds
/// 19-30 --out B`), 71,022 estimates, 35,264 of them without a prior; checked on seeds 7-18
/// in docs/accuracy.md.
#[rustfmt::skip]
pub const DEFAULT_CONFIDENCE: ConfidenceModel = ConfidenceModel {
    semantic: LogisticModel {
        bias: -9.247206591116148,
        weights: [-1.1217765316082415, 4.687901722550115, 64.92774404909541, 20.85118822285937, -0.26453769227724977, 3.4496356013467757, 0.0, 1.2922926659042677, -2.73967819552924, 6.618416781152856, 2.2314906560261023, -0.9191949328938334],
        pair_weights: [0.18521249804036843, 1.6849595036151674, -2.436186743845527, 0.47736688891661055, -0.5864332727815006, -1.3195780483146395, 0.0, -0.4487337010084361, 0.348846866776912, 1.4367380910267362, 0.10408101877867403, -0.04967852517905261, -12.029897120810377, -18.697261633399663, -6.945186822775801, 6.975957833241166, 2.9333910357693918, 0.0, 6.497992442006686, 1.8621951794013172, -10.617095033662403, -1.0164970998854572, -1.7570129567719763, -11.385618552984624, -6.70302455237675, -13.060511403361755, -1.4801913269984814, 0.0, -1.2483006026029932, -14.298317451321747, 15.826118251635855, 1.104536674563962, -3.7592528177576656, -3.741898036942435, -2.6764663748517794, -3.09372439981158, 0.0, -2.9528319784771493, 1.2429355013812795, -25.37268642405576, -0.43344385839330685, 3.0024163431747306, 0.2347688248270863, -0.6400492877819292, 0.0, 0.5658215494792945, -3.2065046942825735, 9.447449122601096, -0.6411098419155878, 0.9631933534468201, 0.7810027454210802, 0.0, -0.7909804953360726, -4.59461425441352, 4.063584236034122, -1.332136122662345, 6.017917911488663, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.18088183179611944, -5.497856712142461, 7.716882944210255, -0.22786822482587793, 1.0554533822876089, 13.609490687220067, -4.420276870662287, 0.6045722626377581, 2.2236553855280334, -101.21754547671058, -1.4085936754670694, -3.8393514595133937, 0.2077299552298385, 0.16251992602022183, -2.6405010471759494],
        lower: [1.3862943611198906, 0.012797074954296161, 0.015625, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.019843345284824076, -6.054395336120063, -0.8950030193236715],
        upper: [6.994849985833071, 1.0, 0.609375, 1.0, 4.0, 4.0, 0.0, 3.6375861597263857, 1.0, 1.0, 4.0, 1.0],
        reference: [5.0452808214041855, 0.8544192151747275, 0.29126330983803167, 0.841803354885025, 0.13030026626103813, 0.06611815628623954, 0.0, 2.759404633487946, 0.7799403240620224, 0.07287223622152474, -4.33401449119135, 0.2173270200964454],
    },
    geometric: LogisticModel {
        bias: -0.7971756239425773,
        weights: [0.31892588168697666, -2.1410212224459935, 56.1436121983979, 0.0, -1.0223504609839056, -1.0223504609832381, 0.0, 1.523470852859864, -2.9965798851002434, -13.937071532407213, 0.8842096071649808, 0.0],
        pair_weights: [0.10272780513245805, 1.3308596736033877, -2.4378918868742936, 0.0, -1.1848805038726828, -1.1848805038727723, 0.0, -0.5911264958664265, 0.0821285630157687, 1.2943395854403459, -0.06742076774379538, 0.0, -7.300382817948946, -21.022363975169146, 0.0, 4.026998321202932, 4.026998321202941, 0.0, 5.867034538955953, -0.4765932178309411, -1.6799999835148185, -0.6631286833132204, 0.0, -13.916537649925944, 0.0, -5.7816808789205165, -5.781680878922189, 0.0, -2.2653315521134543, -8.371744455235765, 16.35588764035328, 0.06573039505887104, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.7274457222267603, 0.7274457222270251, 0.0, 0.09718014210744659, -2.363582601610136, 4.370887655663175, -0.6958282763863072, 0.0, 0.7274457222271358, 0.0, 0.09718014210758777, -2.363582601610025, 4.370887655663094, -0.695828276386257, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.3308048444102417, -4.715099653722447, 4.654223756237463, -0.01990688303825042, 0.0, 14.086591616781423, 1.5492774545748658, 1.0258441333406203, 0.0, -71.12065439896242, 0.6348951757397104, 0.0, 0.1402975723160449, 0.0, 0.0],
        lower: [1.3862943611198906, 0.15315315315315314, 0.015625, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.019843345284824076, -6.054395336120063, 0.0],
        upper: [6.994849985833071, 1.0, 0.609375, 0.0, 1.3865168539325843, 1.3865168539325805, 0.0, 3.6375861597263857, 1.0, 1.0, 4.0, 0.0],
        reference: [5.065436399735586, 0.8619522908473743, 0.29298819823921907, 0.0, 0.11140357234185143, 0.11140357234185155, 0.0, 2.7699980868999843, 0.7863492751942066, 0.07275343273757957, -4.348574552747341, 0.0],
    },
    semantic_with_prior: LogisticModel {
        bias: -1.6867843470589847,
        weights: [-1.0056502807684558, 20.082959982783354, -4.507906821810683, 28.12541225479811, -5.529244371325345, -8.693031740692666, -1.5476570488099382, 0.3239157061869604, -45.434015547015534, 121.9983324168632, -3.5273645882459492, 1.4385009133550661],
        pair_weights: [0.20618635533387836, 0.08031729502319997, 0.9248296950858446, -1.043449478011579, -0.3571774394627185, -0.10873623067406957, 0.015518721787626442, -0.287920424374191, 0.8857175088786614, -11.533561414135539, -0.11329926190736452, 0.22886260430419972, -11.854896644577085, -19.739639560235826, -7.1220637178024475, 5.531151294399928, 20.42349696184585, 1.3079926669525714, 1.6234991853586196, 13.357078016061044, -9.700351172273033, 0.8255130290030447, 2.2008012347521615, 7.384834659064539, 14.028909526284245, -3.19993639443825, 18.817040810927445, 1.2769371557103926, -3.3500638456532092, -2.2000657004954216, 158.84401516385466, -0.420626015319329, 2.99902662785771, 14.091452430668419, 1.726119554191461, -3.5926661385869494, 0.15552582239336635, -5.569125532827874, 0.4961621127320291, -210.9944331074296, 2.6383416415143293, -3.466053646404023, 0.6681864512789311, -0.8903470627629695, -0.08370225625543294, 1.5214220390036592, -2.64990731854044, 8.158262219015661, 0.5002906637644564, 4.440907851225265, -0.3133941742625762, 0.6139585017437432, -2.8544939253636685, -14.566228905564783, 28.75721501320132, -1.0327067185874654, 6.567661427915617, -0.022876528722881255, -0.05428610786132091, -0.2367209373779819, -1.5826373532603024, -0.03531156947349715, 0.15930611390683544, 1.089253656709104, -1.4135824090535607, 26.250232483432736, 0.4784809374469793, -0.6344831724251639, 14.722316173788489, 93.76873401420546, -0.18034834312708062, 1.6655109925651108, -253.59094733202488, 9.52770810470283, -18.06915520795902, 0.09258313185117041, 0.05341667397871254, -3.2627411958064707],
        lower: [1.6094379124341003, 0.012797074954296161, 0.03125, 0.0, 0.0, 0.0, 0.002064629202034323, 0.0, 0.0, 0.025867930484373674, -6.053953793437097, -0.5],
        upper: [6.9957661563048505, 1.0, 0.625, 1.0, 4.0, 1.2, 10.0, 3.784189633918261, 1.0, 0.2170318324459367, 0.7031485658909309, 1.0],
        reference: [4.950391026035553, 0.9445373250420188, 0.285180290497426, 0.8387255685978654, 0.0863036923337361, 0.03882702593092811, 1.0060802714273305, 2.9384590556648695, 0.8910373056526584, 0.0733508363818693, -4.276838803238056, 0.17375583091321908],
    },
    geometric_with_prior: LogisticModel {
        bias: 13.261401218854557,
        weights: [0.4224852798824413, 3.284205720069503, 20.684563484633763, 0.0, -3.475961236868066, -3.475961236865751, -1.6630971311115377, -2.6663258185937706, -34.512741302663336, -12.174578442974337, -3.1273922449479823, 0.0],
        pair_weights: [0.1525799938607397, 0.2660166692380272, -0.35168255866689646, 0.0, -0.7750205323499659, -0.7750205323500354, -0.0005965250906810948, -0.16827293573799626, 0.5501493307386208, -18.844517873850553, 0.06424389797188335, 0.0, -11.88322078134799, -13.831565981794474, 0.0, 3.6864881661858773, 3.6864881661846787, 1.6745177576744286, 4.201950258244827, 14.90481018656486, -23.42209800854056, 0.10058909317590664, 0.0, -3.1763250378091117, 0.0, 2.364304395674764, 2.3643043956740293, 1.2748573716929898, -1.2772679700762404, 2.374221115586812, 97.50199169903973, 1.729290596790991, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1140400088335312, 0.11404000883468468, 0.10116553741171183, 0.21181095004876477, -0.36156310712402867, 12.908876609090164, -0.2813999015720949, 0.0, 0.11404000883575971, 0.10116553741176255, 0.2118109500487587, -0.3615631071243432, 12.90887660908494, -0.2813999015720235, 0.0, 0.023762874505670762, -0.06287391301562135, -0.3216899676940094, -2.4921272409334327, -0.027670619926172892, 0.0, 0.3927515785170625, -5.103551735987814, 36.913308891081236, 0.3218072304350828, 0.0, 13.990516020569698, 111.84812554094931, 0.03290973095117813, 0.0, -149.51121828593807, 19.062347129124856, 0.0, 0.042549893132199645, 0.0, 0.0],
        lower: [1.6094379124341003, 0.210016155088853, 0.015625, 0.0, 0.0, 0.0, 0.002064629202034323, 0.0, 0.0, 0.025867930484373674, -6.053953793437097, 0.0],
        upper: [6.9957661563048505, 1.0, 0.625, 0.0, 1.1186046511627907, 1.1186046511627907, 10.0, 3.784189633918261, 1.0, 0.3310881560530908, 4.0, 0.0],
        reference: [4.97046328535449, 0.9492803573308367, 0.28705714285714673, 0.0, 0.07261864068977321, 0.07261864068977336, 1.0009071733354362, 2.9437367824845735, 0.8955777502833323, 0.07327387413894451, -4.293477752264871, 0.0],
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
