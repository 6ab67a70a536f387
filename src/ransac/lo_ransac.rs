//! The LO-RANSAC loop, generic over a small estimator contract ([`Estimator`]), in the
//! spirit of PoseLib's `ransac_impl` and rust-cv's `sample-consensus`:
//!
//! - minimal samples of distinct indices drawn from an [`AliasSampler`] (weighted or
//!   uniform, O(1) per draw);
//! - MSAC scoring (`sum_i min(r_i^2, threshold^2)`, lower is better), visiting the points in
//!   a seeded random order so that two early exits are unbiased: an exact bail-out once the
//!   running cost can no longer beat the best model, and Wald's sequential probability
//!   ratio test (Matas and Chum, "Randomized RANSAC with Sequential Probability Ratio Test",
//!   ICCV 2005) with the likelihood ratio threshold fixed at [`SPRT_DECISION_THRESHOLD`];
//! - local optimization of every new best model (non-minimal refinement on its inliers,
//!   repeated while the MSAC cost improves);
//! - adaptive termination from the **sampling-weighted** inlier ratio of the best model (the
//!   probability that one weighted draw is an inlier), see [`required_iterations`];
//! - a final refinement on the best model's inliers.
//!
//! Everything is deterministic from the seed, and nothing allocates once the
//! [`ConsensusWorkspace`] exists.

use std::time::Instant;

use heapless::Vec as FixedVec;

use super::sampler::AliasSampler;
use crate::rng::SplitMix64;

/// Most models one minimal sample may produce (P3P: 4).
pub const MAX_MODELS_PER_SAMPLE: usize = 4;

/// SPRT decision threshold `A`: a model is rejected once the likelihood ratio "bad model /
/// good model" of the points seen so far exceeds `A`. A good model is wrongly rejected with
/// probability at most `1 / A` (0.1 %), small enough to leave out of the termination rule.
pub const SPRT_DECISION_THRESHOLD: f64 = 1000.0;

/// The estimator contract of the loop.
pub trait Estimator {
    /// A hypothesis.
    type Model: Clone;
    /// Size of a minimal sample.
    const SAMPLE_SIZE: usize;
    /// Number of data points (correspondences).
    fn num_data(&self) -> usize;
    /// Models consistent with the minimal sample `sample` (distinct indices), appended to
    /// `models` (empty on entry). A degenerate sample yields none.
    fn minimal_models(&mut self, sample: &[u32], models: &mut FixedVec<Self::Model, MAX_MODELS_PER_SAMPLE>);
    /// Squared residual of point `index` under `model`, in the units of the threshold given
    /// to [`run`]. NaN or infinity means "not explained" (an outlier).
    fn residual2(&self, model: &Self::Model, index: usize) -> f64;
    /// A non-minimal estimate from `model` and its inliers `inliers`; `stage` says whether
    /// this is local optimization (cheap) or the final refinement. `None` if it failed.
    fn refine(&mut self, model: &Self::Model, inliers: &[u32], stage: RefineStage) -> Option<Self::Model>;
}

/// Which refinement [`Estimator::refine`] is asked for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RefineStage {
    /// Local optimization of a new best model inside the loop.
    Local,
    /// The final refinement of the returned model.
    Final,
}

/// Options of the RANSAC loop. Construct with `RansacOptions::default()` and the by-value
/// setters (the struct is `#[non_exhaustive]`).
#[derive(Clone, Copy, Debug)]
#[non_exhaustive]
pub struct RansacOptions {
    /// Inlier threshold on the reprojection error, in pixels. Default: 12.0.
    pub max_error_px: f64,
    /// Probability of having drawn at least one all-inlier sample when the loop stops
    /// adaptively. Default: 0.9999.
    pub confidence: f64,
    /// Iterations (minimal samples) run before adaptive termination may stop. Default: 10.
    pub min_iterations: u32,
    /// Hard cap on iterations. Default: 10 000.
    pub max_iterations: u32,
    /// Seed of the sampling stream; equal inputs and seeds give bit-identical results.
    /// Default: 0.
    pub seed: u64,
    /// Locally optimize every new best model. Default: true.
    pub local_optimization: bool,
    /// Refine the best model on its inliers at the end. Default: true.
    pub final_refinement: bool,
    /// Stop sampling at this instant (checked every [`DEADLINE_CHECK_PERIOD`] iterations);
    /// the best model so far is still locally optimized and refined. Default: none.
    pub deadline: Option<Instant>,
    /// Reject hopeless models early with the SPRT (the exact MSAC bail-out is always on).
    /// Default: true.
    pub early_rejection: bool,
    /// Levenberg-Marquardt iterations of each local optimization. Default: 4.
    pub lo_iterations: u32,
    /// Rounds of local optimization per new best model (each re-collects the inliers).
    /// Default: 2.
    pub lo_rounds: u32,
    /// Levenberg-Marquardt iterations of the final refinement. Default: 20.
    pub final_iterations: u32,
    /// Largest inlier set a local optimization refines on: beyond it, a uniform random
    /// subset of this size (the first inliers in the loop's shuffled scoring order). The
    /// refined model is still scored on every point, and the final refinement always uses
    /// every inlier, so this bounds the cost of a new best model on large, inlier-rich
    /// pools (as LO+-RANSAC limits the inliers of its least squares: Lebeda, Matas and
    /// Chum, BMVC 2012). Default: `u32::MAX` (every inlier).
    pub lo_max_inliers: u32,
    /// The smallest model the adaptive stop looks for, in inliers (uniform sampling only).
    /// While the best model has fewer, the stop is computed as if it had this many: the
    /// loop ends once a model of this size would have been drawn with `confidence`,
    /// rather than running to `max_iterations` in search of the few-inlier models below
    /// it. A RANSAC on a wrong match set, whose best model is a handful of accidental
    /// inliers, then stops early; one whose best model is at least this large stops as
    /// before. Default: 0 (the plain adaptive rule).
    pub adaptive_min_inliers: u32,
    /// Score models by the *weighted* MSAC cost `sum_i n p_i min(r_i^2, threshold^2)`,
    /// `p_i` the sampling probability of correspondence `i` (so uniform weights give the
    /// plain MSAC cost): the sampling weights then decide not only which models are drawn
    /// but also which one wins, and zero-weight correspondences neither vote nor draw.
    /// Turns the SPRT off (it tests counts, not weights). No effect without weights.
    /// Default: false (weights bias sampling only, as in the paper).
    pub weighted_scoring: bool,
}

/// How often (in iterations) the deadline is checked.
pub const DEADLINE_CHECK_PERIOD: u32 = 8;

impl Default for RansacOptions {
    fn default() -> Self {
        Self {
            max_error_px: 12.0,
            confidence: 0.9999,
            min_iterations: 10,
            max_iterations: 10_000,
            seed: 0,
            local_optimization: true,
            final_refinement: true,
            deadline: None,
            early_rejection: true,
            lo_iterations: 4,
            lo_rounds: 2,
            final_iterations: 20,
            lo_max_inliers: u32::MAX,
            adaptive_min_inliers: 0,
            weighted_scoring: false,
        }
    }
}

macro_rules! setters {
    ($($(#[$doc:meta])* $name:ident: $ty:ty),* $(,)?) => {
        impl RansacOptions {
            $($(#[$doc])* pub fn $name(mut self, value: $ty) -> Self { self.$name = value; self })*
        }
    };
}

setters! {
    /// Sets [`RansacOptions::max_error_px`].
    max_error_px: f64,
    /// Sets [`RansacOptions::confidence`].
    confidence: f64,
    /// Sets [`RansacOptions::min_iterations`].
    min_iterations: u32,
    /// Sets [`RansacOptions::max_iterations`].
    max_iterations: u32,
    /// Sets [`RansacOptions::seed`].
    seed: u64,
    /// Sets [`RansacOptions::local_optimization`].
    local_optimization: bool,
    /// Sets [`RansacOptions::final_refinement`].
    final_refinement: bool,
    /// Sets [`RansacOptions::deadline`].
    deadline: Option<Instant>,
    /// Sets [`RansacOptions::early_rejection`].
    early_rejection: bool,
    /// Sets [`RansacOptions::lo_iterations`].
    lo_iterations: u32,
    /// Sets [`RansacOptions::lo_rounds`].
    lo_rounds: u32,
    /// Sets [`RansacOptions::final_iterations`].
    final_iterations: u32,
    /// Sets [`RansacOptions::lo_max_inliers`].
    lo_max_inliers: u32,
    /// Sets [`RansacOptions::adaptive_min_inliers`].
    adaptive_min_inliers: u32,
    /// Sets [`RansacOptions::weighted_scoring`].
    weighted_scoring: bool,
}

/// Why the loop stopped sampling.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// Adaptive termination: enough iterations for the requested confidence.
    Converged,
    /// [`RansacOptions::max_iterations`] reached.
    MaxIterations,
    /// [`RansacOptions::deadline`] passed.
    Deadline,
}

/// Statistics of one run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RansacStats {
    /// Minimal samples drawn.
    pub iterations: u32,
    /// Inliers of the returned model.
    pub num_inliers: u32,
    /// `num_inliers / number of correspondences`.
    pub inlier_ratio: f64,
    /// Sampling probability mass of the inliers (equals `inlier_ratio` for uniform weights);
    /// the quantity adaptive termination uses.
    pub weighted_inlier_ratio: f64,
    /// MSAC cost of the returned model, `sum_i min(r_i^2, threshold^2)` (weighted by `n p_i`
    /// with [`RansacOptions::weighted_scoring`]) in the estimator's
    /// units (normalized image plane for absolute pose); lower is better.
    pub score: f64,
    /// Local optimizations run (one per new best model).
    pub lo_runs: u32,
    /// Models produced by the minimal solver.
    pub models: u32,
    /// Models rejected by the SPRT before all points were seen.
    pub sprt_rejections: u32,
    /// Residuals evaluated in scoring (the loop's main cost, in point evaluations).
    pub residuals_evaluated: u64,
    /// Iterations the adaptive rule asked for at the end (capped to `max_iterations`).
    pub required_iterations: u32,
    /// Why sampling stopped.
    pub stopped_by: StopReason,
}

/// Errors of a RANSAC estimate.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RansacError {
    /// Fewer correspondences than a minimal sample.
    #[error("too few correspondences for a minimal sample")]
    TooFewCorrespondences,
    /// More correspondences than the workspace was built for.
    #[error("more correspondences than the workspace capacity")]
    CapacityExceeded,
    /// Inconsistent or unusable arguments (the text names which).
    #[error("invalid input: {0}")]
    InvalidInput(&'static str),
    /// No hypothesis explained any correspondence (degenerate or non-finite data).
    #[error("no model found")]
    NoModel,
}

/// Iterations needed so that, with probability `confidence`, at least one minimal sample
/// of `sample_size` draws is all inliers, when one draw is an inlier with probability
/// `inlier_probability`: `ceil(ln(1 - confidence) / ln(1 - p^sample_size))`, saturating at
/// `u32::MAX` (and 0 for `confidence <= 0`, 1 for `p >= 1`).
pub fn required_iterations(inlier_probability: f64, confidence: f64, sample_size: u32) -> u32 {
    if !(confidence > 0.0) {
        return 0;
    }
    if !(inlier_probability > 0.0) || !(confidence < 1.0) {
        return u32::MAX;
    }
    let p_good = inlier_probability.min(1.0).powi(sample_size as i32);
    if p_good >= 1.0 {
        return 1;
    }
    // ln_1p keeps precision when p_good is tiny.
    let denominator = (-p_good).ln_1p();
    if !(denominator < 0.0) {
        return u32::MAX;
    }
    let k = ((1.0 - confidence).ln() / denominator).ceil();
    if k >= u32::MAX as f64 { u32::MAX } else { k.max(1.0) as u32 }
}

/// The smallest inlier probability for which `max_iterations` minimal samples still reach
/// `confidence` (the inverse of [`required_iterations`]): `(1 - (1 - confidence)^(1/k))^(1/s)`.
/// 0 when no such ratio exists (confidence outside (0, 1), no iterations).
pub fn min_detectable_inlier_ratio(confidence: f64, max_iterations: u32, sample_size: u32) -> f64 {
    if !(confidence > 0.0 && confidence < 1.0) || max_iterations == 0 || sample_size == 0 {
        return 0.0;
    }
    // 1 - (1 - c)^(1/k), computed as -expm1(ln(1 - c) / k) for precision.
    let p_good = -((-confidence).ln_1p() / max_iterations as f64).exp_m1();
    p_good.powf(1.0 / sample_size as f64)
}

/// Buffers of the loop, allocated once.
#[derive(Clone, Debug)]
pub struct ConsensusWorkspace {
    /// Random visiting order of the points.
    order: Vec<u32>,
    /// Inlier indices of the model being refined.
    inliers: Vec<u32>,
}

impl ConsensusWorkspace {
    /// Buffers for up to `capacity` points.
    pub fn with_capacity(capacity: usize) -> Self {
        Self { order: Vec::with_capacity(capacity), inliers: Vec::with_capacity(capacity) }
    }
    /// Maximum number of points.
    pub fn capacity(&self) -> usize {
        self.order.capacity().min(self.inliers.capacity())
    }
    /// Heap bytes held.
    pub fn heap_bytes(&self) -> usize {
        (self.order.capacity() + self.inliers.capacity()) * std::mem::size_of::<u32>()
    }
}

/// MSAC score of a model.
#[derive(Clone, Copy, Debug)]
struct Score {
    cost: f64,
    num_inliers: u32,
    inlier_mass: f64,
}

/// SPRT parameters: `epsilon` the inlier ratio of a good model (the best so far), `delta`
/// the probability that a point is consistent with a bad model (estimated from rejected
/// models).
#[derive(Clone, Copy, Debug)]
struct Sprt {
    epsilon: f64,
    delta: f64,
    tested: f64,
    consistent: f64,
}

impl Sprt {
    const INITIAL_DELTA: f64 = 0.01;

    fn active(&self) -> bool {
        // The test only separates good from bad models when epsilon is well above delta.
        self.epsilon > 2.0 * self.delta && self.epsilon < 1.0
    }

    fn record_rejection(&mut self, tested: u32, consistent: u32) {
        self.tested += tested as f64;
        self.consistent += consistent as f64;
        if self.tested >= 200.0 {
            self.delta = (self.consistent / self.tested).clamp(1e-4, 0.5);
        }
    }
}

enum Evaluation {
    Scored(Score),
    /// Could not beat the best (exact bail-out) after `tested` points of which `consistent`
    /// were inliers.
    Hopeless {
        tested: u32,
        consistent: u32,
    },
    /// Rejected by the SPRT after `tested` points of which `consistent` were inliers.
    SprtRejected {
        tested: u32,
        consistent: u32,
    },
}

/// What scoring a model reads besides the model: the squared threshold, the seeded
/// visiting order, the sampling probabilities (weighted MSAC and the inlier mass) and
/// whether the cost is weighted.
struct Scoring<'a> {
    threshold2: f64,
    order: &'a [u32],
    sampler: &'a AliasSampler,
    weighted: bool,
}

/// The MSAC cost of `model`, visiting the points in `scoring.order` from `start` on, with
/// the exact bail-out at `bound` and, if given, the SPRT; `evaluated` counts residuals.
fn evaluate<E: Estimator>(
    estimator: &E,
    model: &E::Model,
    scoring: &Scoring<'_>,
    bound: f64,
    sprt: Option<&Sprt>,
    start: usize,
    evaluated: &mut u64,
) -> Evaluation {
    let Scoring { threshold2, order, sampler, weighted } = *scoring;
    let (head, tail) = order.split_at(start.min(order.len()));
    // Weighted MSAC scales each term by n p_i, so that uniform weights give the plain cost.
    let mass_scale = order.len() as f64;
    let mut cost = 0.0;
    let mut num_inliers = 0u32;
    let mut inlier_mass = 0.0;
    let mut tested = 0u32;
    let (inlier_factor, outlier_factor) = match sprt {
        Some(s) => (s.delta / s.epsilon, (1.0 - s.delta) / (1.0 - s.epsilon)),
        None => (1.0, 1.0),
    };
    let mut likelihood_ratio = 1.0;
    for &index in tail.iter().chain(head.iter()) {
        let i = index as usize;
        let r2 = estimator.residual2(model, i);
        tested += 1;
        let term_weight = if weighted { mass_scale * sampler.probability(i) } else { 1.0 };
        if r2 < threshold2 {
            cost += term_weight * r2;
            num_inliers += 1;
            inlier_mass += sampler.probability(i);
            likelihood_ratio *= inlier_factor;
        } else {
            cost += term_weight * threshold2;
            likelihood_ratio *= outlier_factor;
        }
        if cost >= bound {
            *evaluated += tested as u64;
            return Evaluation::Hopeless { tested, consistent: num_inliers };
        }
        if likelihood_ratio > SPRT_DECISION_THRESHOLD {
            *evaluated += tested as u64;
            return Evaluation::SprtRejected { tested, consistent: num_inliers };
        }
    }
    *evaluated += tested as u64;
    Evaluation::Scored(Score { cost, num_inliers, inlier_mass })
}

/// The inliers of `model` among `candidates`, in their order, stopping after `limit`.
fn collect_inliers<E: Estimator>(
    estimator: &E,
    model: &E::Model,
    threshold2: f64,
    candidates: impl Iterator<Item = u32>,
    limit: usize,
    out: &mut Vec<u32>,
) {
    out.clear();
    for index in candidates {
        if out.len() >= limit {
            break;
        }
        if estimator.residual2(model, index as usize) < threshold2 {
            // At most n <= capacity indices: never reallocates.
            out.push(index);
        }
    }
}

/// Draws `E::SAMPLE_SIZE` distinct indices into `sample`; false if the sampler could not
/// produce distinct indices in a bounded number of draws.
fn draw_sample(sampler: &AliasSampler, rng: &mut SplitMix64, sample: &mut [u32]) -> bool {
    for k in 0..sample.len() {
        let mut attempts = 0;
        loop {
            let candidate = sampler.sample(rng);
            if !sample[..k].contains(&candidate) {
                sample[k] = candidate;
                break;
            }
            attempts += 1;
            if attempts > 64 {
                return false;
            }
        }
    }
    true
}

/// Runs LO-RANSAC. `sampler` must already be built over `estimator.num_data()` points;
/// `threshold2` is the squared inlier threshold in the units of
/// [`Estimator::residual2`]. Returns the best model and its statistics.
pub fn run<E: Estimator>(
    estimator: &mut E,
    sampler: &AliasSampler,
    workspace: &mut ConsensusWorkspace,
    threshold2: f64,
    opts: &RansacOptions,
) -> Result<(E::Model, RansacStats), RansacError> {
    let n = estimator.num_data();
    let s = E::SAMPLE_SIZE;
    check_inputs(n, s, sampler, workspace, threshold2)?;
    let mut rng = SplitMix64::new(opts.seed);
    shuffle_order(&mut workspace.order, n, &mut rng);
    let ConsensusWorkspace { order, inliers } = workspace;
    let scoring = Scoring { threshold2, order, sampler, weighted: opts.weighted_scoring && !sampler.is_uniform() };

    let mut stats = RansacStats {
        iterations: 0,
        num_inliers: 0,
        inlier_ratio: 0.0,
        weighted_inlier_ratio: 0.0,
        score: f64::INFINITY,
        lo_runs: 0,
        models: 0,
        sprt_rejections: 0,
        residuals_evaluated: 0,
        required_iterations: opts.max_iterations,
        stopped_by: StopReason::MaxIterations,
    };
    let mut search = Search::new(sampler, opts, s);
    let mut sample_buf = [0u32; 16];
    let mut models: FixedVec<E::Model, MAX_MODELS_PER_SAMPLE> = FixedVec::new();
    stats.stopped_by = loop {
        if let Some(reason) = search.stop_reason(stats.iterations, opts) {
            break reason;
        }
        stats.iterations += 1;
        let sample = &mut sample_buf[..s];
        if !draw_sample(sampler, &mut rng, sample) {
            continue;
        }
        models.clear();
        estimator.minimal_models(sample, &mut models);
        let start = rng.below(n as u32) as usize;
        for model in models.iter() {
            search.consider(estimator, model, &scoring, start, inliers, opts, &mut stats);
        }
    };

    let Some(mut best) = search.best else { return Err(RansacError::NoModel) };
    if best.1.num_inliers == 0 {
        return Err(RansacError::NoModel);
    }
    if opts.final_refinement {
        best = final_refinement(estimator, best, &scoring, inliers, &mut stats.residuals_evaluated);
    }
    stats.num_inliers = best.1.num_inliers;
    stats.inlier_ratio = best.1.num_inliers as f64 / n as f64;
    stats.weighted_inlier_ratio = best.1.inlier_mass;
    stats.score = best.1.cost;
    stats.required_iterations = search.required;
    Ok((best.0, stats))
}

/// The arguments of [`run`] that would make the loop meaningless.
fn check_inputs(
    n: usize,
    s: usize,
    sampler: &AliasSampler,
    workspace: &ConsensusWorkspace,
    threshold2: f64,
) -> Result<(), RansacError> {
    if s == 0 || s > 16 {
        return Err(RansacError::InvalidInput("sample size must be in 1..=16"));
    }
    if n < s {
        return Err(RansacError::TooFewCorrespondences);
    }
    if n > workspace.capacity() || n > u32::MAX as usize {
        return Err(RansacError::CapacityExceeded);
    }
    if sampler.len() != n {
        return Err(RansacError::InvalidInput("sampler not built over the data"));
    }
    if sampler.num_positive() < s {
        return Err(RansacError::NoModel);
    }
    if !(threshold2 > 0.0) || !threshold2.is_finite() {
        return Err(RansacError::InvalidInput("threshold must be positive and finite"));
    }
    Ok(())
}

/// A seeded random visiting order of `0..n` (Fisher-Yates): it makes early exits unbiased.
fn shuffle_order(order: &mut Vec<u32>, n: usize, rng: &mut SplitMix64) {
    order.clear();
    order.extend(0..n as u32);
    rng.shuffle(order);
}

/// The state of the hypothesis search: the best model so far, the SPRT, and the iterations
/// the adaptive rule asks for.
struct Search<M> {
    best: Option<(M, Score)>,
    sprt: Sprt,
    epsilon_floor: f64,
    /// The inlier ratio the adaptive stop assumes at least (`adaptive_min_inliers / n`).
    sought_ratio: f64,
    required: u32,
    sample_size: u32,
}

impl<M: Clone> Search<M> {
    fn new(sampler: &AliasSampler, opts: &RansacOptions, sample_size: usize) -> Self {
        // The SPRT needs the inlier ratio of a good model before one is found. With uniform
        // sampling no ratio below `min_detectable_inlier_ratio` can be found within the
        // budget anyway, so half of it is a safe lower bound: it lets the test reject junk
        // models from the first iteration instead of scoring them on every point. With
        // weights the inlier *count* ratio can be far lower than the sampling probability,
        // so there is no floor.
        let epsilon_floor = if sampler.is_uniform() {
            0.5 * min_detectable_inlier_ratio(opts.confidence, opts.max_iterations, sample_size as u32)
        } else {
            0.0
        };
        // A count floor has no meaning as a share of sampling weight, so weighted sampling
        // keeps the plain rule. Uniform sampling draws among the positive points, as the
        // inlier mass counts them.
        let sought_ratio = if sampler.is_uniform() && sampler.num_positive() > 0 {
            (f64::from(opts.adaptive_min_inliers) / sampler.num_positive() as f64).min(1.0)
        } else {
            0.0
        };
        let mut search = Self {
            best: None,
            sprt: Sprt { epsilon: epsilon_floor, delta: Sprt::INITIAL_DELTA, tested: 0.0, consistent: 0.0 },
            epsilon_floor,
            sought_ratio,
            required: opts.max_iterations,
            sample_size: sample_size as u32,
        };
        // Before any model, the search looks for one of at least the floor's inliers.
        search.required = search.required_for(0.0, opts);
        search
    }

    /// The iterations the adaptive rule asks for when the best model's inlier mass (the
    /// share of sampling weight on its inliers) is `inlier_mass`, at most the cap.
    fn required_for(&self, inlier_mass: f64, opts: &RansacOptions) -> u32 {
        required_iterations(inlier_mass.max(self.sought_ratio), opts.confidence, self.sample_size)
            .min(opts.max_iterations)
    }

    /// Why sampling stops before iteration `iterations + 1`, if it does.
    fn stop_reason(&self, iterations: u32, opts: &RansacOptions) -> Option<StopReason> {
        if iterations >= opts.max_iterations {
            return Some(StopReason::MaxIterations);
        }
        if iterations >= opts.min_iterations && iterations >= self.required {
            return Some(StopReason::Converged);
        }
        let check_deadline = iterations.is_multiple_of(DEADLINE_CHECK_PERIOD);
        if check_deadline && opts.deadline.is_some_and(|deadline| Instant::now() >= deadline) {
            return Some(StopReason::Deadline);
        }
        None
    }

    /// Scores one minimal model; a new best is locally optimized and updates the SPRT and
    /// the adaptive iteration count.
    #[allow(clippy::too_many_arguments)] // the loop's state, passed apart so borrows stay disjoint
    fn consider<E: Estimator<Model = M>>(
        &mut self,
        estimator: &mut E,
        model: &M,
        scoring: &Scoring<'_>,
        start: usize,
        inliers: &mut Vec<u32>,
        opts: &RansacOptions,
        stats: &mut RansacStats,
    ) {
        stats.models += 1;
        let bound = self.best.as_ref().map_or(f64::INFINITY, |(_, b)| b.cost);
        let test = (opts.early_rejection && !scoring.weighted && self.sprt.active()).then_some(&self.sprt);
        match evaluate(estimator, model, scoring, bound, test, start, &mut stats.residuals_evaluated) {
            Evaluation::Hopeless { tested, consistent } => self.sprt.record_rejection(tested, consistent),
            Evaluation::SprtRejected { tested, consistent } => {
                stats.sprt_rejections += 1;
                self.sprt.record_rejection(tested, consistent);
            }
            Evaluation::Scored(score) => {
                let mut candidate = (model.clone(), score);
                if opts.local_optimization {
                    stats.lo_runs += 1;
                    candidate =
                        local_optimize(estimator, candidate, scoring, inliers, opts, &mut stats.residuals_evaluated);
                }
                let n = scoring.order.len() as f64;
                self.sprt.epsilon = (candidate.1.num_inliers as f64 / n).max(self.epsilon_floor);
                self.required = self.required_for(candidate.1.inlier_mass, opts);
                self.best = Some(candidate);
            }
        }
    }
}

/// Refines the best model on its inliers; the refined model replaces it if it costs no more.
fn final_refinement<E: Estimator>(
    estimator: &mut E,
    best: (E::Model, Score),
    scoring: &Scoring<'_>,
    inliers: &mut Vec<u32>,
    evaluated: &mut u64,
) -> (E::Model, Score) {
    let every_point = 0..scoring.order.len() as u32;
    collect_inliers(estimator, &best.0, scoring.threshold2, every_point, usize::MAX, inliers);
    if inliers.len() < E::SAMPLE_SIZE {
        return best;
    }
    let Some(refined) = estimator.refine(&best.0, inliers, RefineStage::Final) else { return best };
    match evaluate(estimator, &refined, scoring, f64::INFINITY, None, 0, evaluated) {
        Evaluation::Scored(score) if score.cost <= best.1.cost => (refined, score),
        _ => best,
    }
}

/// Non-minimal refinement of a new best model on its inliers, repeated while the MSAC cost
/// improves (at most `opts.lo_rounds` rounds).
fn local_optimize<E: Estimator>(
    estimator: &mut E,
    mut current: (E::Model, Score),
    scoring: &Scoring<'_>,
    inliers: &mut Vec<u32>,
    opts: &RansacOptions,
    evaluated: &mut u64,
) -> (E::Model, Score) {
    for _ in 0..opts.lo_rounds {
        // Beyond the limit, the first inliers in the shuffled order: a uniform random
        // subset, found without scoring the rest. Within it, every inlier in index order.
        let (threshold2, limit, n) = (scoring.threshold2, opts.lo_max_inliers as usize, scoring.order.len());
        if n > limit {
            collect_inliers(estimator, &current.0, threshold2, scoring.order.iter().copied(), limit, inliers);
        } else {
            collect_inliers(estimator, &current.0, threshold2, 0..n as u32, usize::MAX, inliers);
        }
        if inliers.len() < E::SAMPLE_SIZE {
            break;
        }
        let Some(refined) = estimator.refine(&current.0, inliers, RefineStage::Local) else { break };
        match evaluate(estimator, &refined, scoring, current.1.cost, None, 0, evaluated) {
            Evaluation::Scored(score) if score.cost < current.1.cost => current = (refined, score),
            _ => break,
        }
    }
    current
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iteration_counts() {
        // ln(0.01) / ln(1 - 0.125) = 34.49 -> 35.
        assert_eq!(required_iterations(0.5, 0.99, 3), 35);
        // ln(1e-4) / ln(1 - 0.001) = 9205.7 -> 9206.
        assert_eq!(required_iterations(0.1, 0.9999, 3), 9206);
        assert_eq!(required_iterations(1.0, 0.9999, 3), 1);
        assert_eq!(required_iterations(0.0, 0.9999, 3), u32::MAX);
        assert_eq!(required_iterations(f64::NAN, 0.9999, 3), u32::MAX);
        assert_eq!(required_iterations(1e-9, 0.9999, 3), u32::MAX);
        assert_eq!(required_iterations(0.5, 1.0, 3), u32::MAX);
        assert_eq!(required_iterations(0.5, 0.0, 3), 0);
        // Monotone in the inlier probability.
        let mut last = u32::MAX;
        for k in 1..100 {
            let r = required_iterations(k as f64 / 100.0, 0.999, 3);
            assert!(r <= last);
            last = r;
        }
    }

    #[test]
    fn min_detectable_ratio_inverts_required_iterations() {
        for &(conf, k) in &[(0.9999, 10_000u32), (0.99, 100), (0.5, 7)] {
            let eps = min_detectable_inlier_ratio(conf, k, 3);
            assert!(required_iterations(eps * 1.001, conf, 3) <= k);
            assert!(required_iterations(eps * 0.999, conf, 3) >= k);
        }
        assert!((min_detectable_inlier_ratio(0.9999, 10_000, 3) - 0.0973).abs() < 1e-3);
        assert_eq!(min_detectable_inlier_ratio(1.0, 10, 3), 0.0);
        assert_eq!(min_detectable_inlier_ratio(0.9, 0, 3), 0.0);
    }

    /// A mock estimator: 1D location estimation. A sample of one value is the model; the
    /// residual is the squared difference; refinement is the inlier mean.
    struct Location {
        data: Vec<f64>,
        refinements: u32,
        /// Largest inlier set, and largest index, each stage refined on.
        largest: [(usize, u32); 2],
    }

    impl Estimator for Location {
        type Model = f64;
        const SAMPLE_SIZE: usize = 1;
        fn num_data(&self) -> usize {
            self.data.len()
        }
        fn minimal_models(&mut self, sample: &[u32], models: &mut FixedVec<f64, MAX_MODELS_PER_SAMPLE>) {
            let _ = models.push(self.data[sample[0] as usize]);
        }
        fn residual2(&self, model: &f64, index: usize) -> f64 {
            (self.data[index] - model).powi(2)
        }
        fn refine(&mut self, _model: &f64, inliers: &[u32], stage: RefineStage) -> Option<f64> {
            self.refinements += 1;
            let seen = &mut self.largest[stage as usize];
            seen.0 = seen.0.max(inliers.len());
            seen.1 = seen.1.max(inliers.iter().copied().max().unwrap_or(0));
            Some(inliers.iter().map(|&i| self.data[i as usize]).sum::<f64>() / inliers.len() as f64)
        }
    }

    fn location_problem(n: usize, inlier_fraction: f64) -> Location {
        let mut rng = SplitMix64::new(4);
        let data = (0..n)
            .map(|i| {
                if (i as f64) < inlier_fraction * n as f64 {
                    5.0 + 0.01 * rng.normal()
                } else {
                    100.0 * rng.next_f64() + 10.0
                }
            })
            .collect();
        Location { data, refinements: 0, largest: [(0, 0); 2] }
    }

    fn run_mock(est: &mut Location, opts: &RansacOptions) -> Result<(f64, RansacStats), RansacError> {
        let n = est.data.len();
        let mut sampler = AliasSampler::with_capacity(n);
        sampler.rebuild(n, None, |_| true).unwrap();
        let mut ws = ConsensusWorkspace::with_capacity(n);
        run(est, &sampler, &mut ws, 0.05 * 0.05, opts)
    }

    #[test]
    fn mock_loop_finds_the_location_and_terminates_adaptively() {
        let mut est = location_problem(500, 0.3);
        let opts = RansacOptions::default().confidence(0.999).min_iterations(1);
        let (model, stats) = run_mock(&mut est, &opts).unwrap();
        assert!((model - 5.0).abs() < 0.01, "{model}");
        assert_eq!(stats.num_inliers, 150);
        assert_eq!(stats.stopped_by, StopReason::Converged);
        // With 30 % inliers and a sample of one, 0.999 needs ceil(ln 0.001 / ln 0.7) = 20.
        assert_eq!(stats.required_iterations, required_iterations(0.3, 0.999, 1));
        assert_eq!(stats.iterations, stats.required_iterations.max(1));
        assert!(stats.lo_runs >= 1 && est.refinements >= 2);
    }

    #[test]
    fn a_floor_on_the_sought_model_stops_junk_early_and_leaves_good_models_alone() {
        // 10 of 500 points agree: the plain rule keeps sampling for a 2 % model.
        let opts = RansacOptions::default().confidence(0.999).min_iterations(1);
        let (_, plain) = run_mock(&mut location_problem(500, 0.02), &opts).unwrap();
        assert_eq!(plain.iterations, required_iterations(0.02, 0.999, 1));
        // Looking only for models of at least 100 inliers (20 %), it stops once such a
        // model would have been drawn, and still returns its best.
        let floored = opts.adaptive_min_inliers(100);
        let (model, junk) = run_mock(&mut location_problem(500, 0.02), &floored).unwrap();
        assert_eq!(junk.iterations, required_iterations(0.2, 0.999, 1));
        assert_eq!(junk.stopped_by, StopReason::Converged);
        assert!(junk.iterations < plain.iterations / 5 && junk.num_inliers >= 1, "{junk:?}");
        assert!(model.is_finite());
        // A model above the floor is found and stopped on exactly as without it.
        let (plain_model, plain_stats) = run_mock(&mut location_problem(500, 0.3), &opts).unwrap();
        let (model, stats) = run_mock(&mut location_problem(500, 0.3), &floored).unwrap();
        assert_eq!((model, stats), (plain_model, plain_stats));
        // Weighted sampling keeps the plain rule (a count is no share of weight).
        let weights: Vec<f64> = (0..500).map(|i| 1.0 + (i % 2) as f64).collect();
        let weighted = |opts: &RansacOptions| {
            let mut sampler = AliasSampler::with_capacity(500);
            sampler.rebuild(500, Some(&weights), |_| true).unwrap();
            assert!(!sampler.is_uniform());
            let mut ws = ConsensusWorkspace::with_capacity(500);
            run(&mut location_problem(500, 0.02), &sampler, &mut ws, 0.05 * 0.05, opts).unwrap()
        };
        assert_eq!(weighted(&floored), weighted(&opts));
    }

    #[test]
    fn local_optimization_refines_on_a_random_subset_of_at_most_lo_max_inliers() {
        let mut est = location_problem(2_000, 0.8);
        let (full, _) = run_mock(&mut est, &RansacOptions::default()).unwrap();
        assert_eq!(est.largest[RefineStage::Local as usize].0, 1_600);
        let mut capped = location_problem(2_000, 0.8);
        let (model, stats) = run_mock(&mut capped, &RansacOptions::default().lo_max_inliers(100)).unwrap();
        let [(local, local_max_index), (last, _)] = capped.largest;
        assert_eq!(local, 100);
        // The shuffled order, not the first indices: the subset reaches far into the data.
        assert!(local_max_index > 800, "{local_max_index}");
        // The final refinement still sees every inlier, and the answer is the same.
        assert_eq!((last, stats.num_inliers), (1_600, 1_600));
        assert!((model - full).abs() < 1e-3, "{model} vs {full}");
    }

    #[test]
    fn mock_loop_respects_min_max_and_deadline() {
        let mut est = location_problem(200, 0.5);
        let opts = RansacOptions::default().min_iterations(50);
        let (_, stats) = run_mock(&mut est, &opts).unwrap();
        assert_eq!(stats.iterations, 50);
        let opts = RansacOptions::default().max_iterations(3).confidence(1.0);
        let (_, stats) = run_mock(&mut est, &opts).unwrap();
        assert_eq!((stats.iterations, stats.stopped_by), (3, StopReason::MaxIterations));
        let opts = RansacOptions::default().deadline(Some(Instant::now())).confidence(1.0);
        assert_eq!(run_mock(&mut est, &opts), Err(RansacError::NoModel));
        let mut tiny = Location { data: vec![], refinements: 0, largest: [(0, 0); 2] };
        let mut ws = ConsensusWorkspace::with_capacity(4);
        let sampler = AliasSampler::with_capacity(4);
        assert_eq!(run(&mut tiny, &sampler, &mut ws, 1.0, &opts), Err(RansacError::TooFewCorrespondences));
    }
}
