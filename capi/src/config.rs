//! The localizer's configuration as a plain struct.

use std::time::Duration;

use runtime::pipeline::{LocalizerConfig, Mode, SecondModeRetry};

use super::boundary;
use super::error::{Error, Invalid, semloc_status};
use super::ffi_ptr;

/// The paper: pooled matches, RANSAC sampling weighted by each candidate's semantic
/// score. Needs a map with labels and a label image per query.
pub const SEMLOC_MODE_SEMANTIC: u32 = 0;
/// No semantics: pooled matches, uniform sampling weights.
pub const SEMLOC_MODE_PLAIN: u32 = 1;
/// Retrieval only: the pose of the best retrieved database image.
pub const SEMLOC_MODE_RETRIEVAL: u32 = 2;

/// `second_mode_retry`: a rejected pose stays rejected.
pub const SEMLOC_SECOND_LOOK_NEVER: u8 = 0;
/// `second_mode_retry`: semantic and plain mode take the second look.
pub const SEMLOC_SECOND_LOOK_ALWAYS: u8 = 1;
/// `second_mode_retry`: semantic mode takes the second look, plain mode does not (the
/// default: docs/accuracy.md).
pub const SEMLOC_SECOND_LOOK_SEMANTIC_MODE: u8 = 2;

/// The default `min_confidence`, for queries whose lighting is not known: it meets the
/// day and the night target (docs/accuracy.md).
pub const SEMLOC_DEFAULT_MIN_CONFIDENCE: f64 = 0.96;
/// The calibrated `min_confidence` of day queries: a caller who knows the lighting, as it
/// knows which k to use, sets it in the day localizer's configuration.
pub const SEMLOC_DAY_MIN_CONFIDENCE: f64 = 0.77;
/// The calibrated `min_confidence` of night queries (`night`, `night-rain`).
pub const SEMLOC_NIGHT_MIN_CONFIDENCE: f64 = 0.96;
/// The default `prior_min_confidence`, day and night.
pub const SEMLOC_PRIOR_MIN_CONFIDENCE: f64 = 0.5;

/// A localizer's configuration. Fill it with `semloc_config_default`, change what you
/// need, pass it to `semloc_localizer_new` (which copies it). Flags are `uint8_t`, 0 or 1.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct semloc_config {
    /// Threads of the localizer, the calling thread included (`threads - 1` worker threads
    /// are started by `semloc_localizer_new`). Results do not depend on it. Default 2.
    pub threads: u32,
    /// Candidates retrieved per query (the paper: 30 by day, 50 at night), at most
    /// `max_candidates`. Default 30.
    pub k: u32,
    /// `SEMLOC_MODE_*`. Default `SEMLOC_MODE_SEMANTIC`.
    pub mode: u32,
    /// Lowe's ratio, in (0, 1]. Default 0.9.
    pub ratio: f32,
    /// A pose is reported only with at least this confidence, in [0, 1]; below it the
    /// result is `SEMLOC_REJECTED` with the pose in `estimate`. Default
    /// `SEMLOC_DEFAULT_MIN_CONFIDENCE`; `SEMLOC_DAY_MIN_CONFIDENCE` and
    /// `SEMLOC_NIGHT_MIN_CONFIDENCE` when the lighting is known.
    pub min_confidence: f64,
    /// RANSAC inlier threshold on the reprojection error, pixels (the candidates' and the
    /// final RANSAC). Default 12.
    pub ransac_threshold_px: f64,
    /// Fewest final inliers for a pose. Default 12.
    pub min_inliers: u32,
    /// Query features kept (the first ones), a capacity fixed at construction. Default 8192.
    pub max_query_features: u32,
    /// Largest k, a capacity fixed at construction (at most 128). Default 64.
    pub max_candidates: u32,
    /// Pixels of the label buffer preallocated in the localizer, for label images whose
    /// stride differs from their width (they are copied into it, row by row). Label
    /// images with `stride == width` are read in place whatever their size. Default
    /// 2,097,152 (1920 x 1080 fits).
    pub max_label_pixels: u32,
    /// Per-query matching budget in descriptor pairs (query features x candidate
    /// descriptors, summed over the candidates); lower-ranked candidates beyond it are
    /// skipped and the result is marked degraded. 0 = unlimited. Default 2^27.
    pub matching_budget_pairs: u64,
    /// Wall-clock budget of one query, microseconds; when it passes the localizer
    /// finishes with what it has and marks the result degraded. 0 = none. Default 0.
    pub deadline_us: u64,
    /// Seed of every random stream: equal inputs and seeds give bit-identical results.
    pub seed: u64,
    /// Prior gate width in standard deviations. Default 4.
    pub prior_gate_sigmas: f64,
    /// How far (map units) from the prior a database camera may stand and still be
    /// retrieved. Default 25.
    pub prior_retrieval_margin: f64,
    /// Slack (map units) of the check of the final pose against the prior. Default 2.
    pub prior_check_margin: f64,
    /// A fallback pose that disagrees with the prior is reported only with at least this
    /// confidence. Default 0.95.
    pub prior_override_confidence: f64,
    /// A pose that agrees with the query's prior is reported from this confidence on, in
    /// [0, 1], in place of `min_confidence` (which judges a pose that disagrees): the
    /// prior has ruled out the far places confident wrong poses come from. Default
    /// `SEMLOC_PRIOR_MIN_CONFIDENCE`.
    pub prior_min_confidence: f64,
    /// 1: when the gated run finds no pose agreeing with the prior, run again with global
    /// retrieval (the prior may be an outlier). Default 1.
    pub prior_fallback: u8,
    /// Which modes take a second look at a rejected pose whose confidence is below 0.5:
    /// its second mode (the strongest distinct hypothesis) is refined on the pooled
    /// matches, judged the same way and reported if it is accepted (`from_second_mode` in
    /// the result). One of `SEMLOC_SECOND_LOOK_*`; default
    /// `SEMLOC_SECOND_LOOK_SEMANTIC_MODE` (docs/accuracy.md).
    pub second_mode_retry: u8,
}

impl Default for semloc_config {
    fn default() -> Self {
        let d = LocalizerConfig::default();
        let caps = d.capacities;
        let count = |v: usize| u32::try_from(v).unwrap_or(u32::MAX);
        Self {
            threads: count(d.threads),
            k: count(d.k),
            mode: SEMLOC_MODE_SEMANTIC,
            ratio: d.ratio,
            min_confidence: d.min_confidence,
            ransac_threshold_px: d.final_ransac.max_error_px,
            min_inliers: d.min_inliers,
            max_query_features: count(caps.max_query_features),
            max_candidates: count(caps.max_candidates),
            max_label_pixels: 1 << 21,
            matching_budget_pairs: if d.matching_budget_pairs == u64::MAX { 0 } else { d.matching_budget_pairs },
            deadline_us: d.deadline.map_or(0, |t| u64::try_from(t.as_micros()).unwrap_or(u64::MAX)),
            seed: d.seed,
            prior_gate_sigmas: d.prior.gate_sigmas,
            prior_retrieval_margin: d.prior.retrieval_margin,
            prior_check_margin: d.prior.check_margin,
            prior_override_confidence: d.prior.override_confidence,
            prior_min_confidence: d.prior.min_confidence,
            prior_fallback: u8::from(d.prior.fallback),
            second_mode_retry: match d.second_mode_retry {
                SecondModeRetry::Never => SEMLOC_SECOND_LOOK_NEVER,
                SecondModeRetry::Always => SEMLOC_SECOND_LOOK_ALWAYS,
                SecondModeRetry::SemanticMode => SEMLOC_SECOND_LOOK_SEMANTIC_MODE,
            },
        }
    }
}

/// Writes the default configuration (the runtime's defaults, as `map-tools localize` uses
/// them) to `*out_config`. Thread-safe.
///
/// # Safety
/// `out_config` is NULL or valid for a write of a `semloc_config`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn semloc_config_default(out_config: *mut semloc_config) -> semloc_status {
    boundary::status("semloc_config_default", || ffi_ptr::write(out_config, semloc_config::default(), "out_config"))
}

impl semloc_config {
    /// The runtime's configuration, with the values the runtime does not check itself
    /// checked here. Returns it with the label buffer's size.
    pub fn runtime_config(&self) -> Result<(LocalizerConfig, usize), Error> {
        let mode = match self.mode {
            SEMLOC_MODE_SEMANTIC => Mode::Semantic,
            SEMLOC_MODE_PLAIN => Mode::Plain,
            SEMLOC_MODE_RETRIEVAL => Mode::Retrieval,
            other => return Err(Invalid::Mode(other).into()),
        };
        let bad = |what| Err(Error::Invalid(Invalid::Config(what)));
        if !(self.ransac_threshold_px > 0.0 && self.ransac_threshold_px.is_finite()) {
            return bad("ransac_threshold_px must be positive and finite");
        }
        if !(0.0..=1.0).contains(&self.min_confidence) {
            return bad("min_confidence must be in [0, 1]");
        }
        if !(self.prior_gate_sigmas > 0.0 && self.prior_gate_sigmas.is_finite()) {
            return bad("prior_gate_sigmas must be positive and finite");
        }
        let non_negative = |v: f64| v >= 0.0 && v.is_finite();
        if !non_negative(self.prior_retrieval_margin) || !non_negative(self.prior_check_margin) {
            return bad("prior margins must be non-negative and finite");
        }
        if !(0.0..=1.0).contains(&self.prior_override_confidence) {
            return bad("prior_override_confidence must be in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.prior_min_confidence) {
            return bad("prior_min_confidence must be in [0, 1]");
        }
        if self.prior_fallback > 1 {
            return Err(Invalid::Flag("config->prior_fallback").into());
        }
        let second_mode_retry = match self.second_mode_retry {
            SEMLOC_SECOND_LOOK_NEVER => SecondModeRetry::Never,
            SEMLOC_SECOND_LOOK_ALWAYS => SecondModeRetry::Always,
            SEMLOC_SECOND_LOOK_SEMANTIC_MODE => SecondModeRetry::SemanticMode,
            _ => return bad("second_mode_retry must be one of SEMLOC_SECOND_LOOK_* (0, 1 or 2)"),
        };
        let mut c = LocalizerConfig::default();
        c.threads = self.threads as usize;
        c.k = self.k as usize;
        c.mode = mode;
        c.ratio = self.ratio;
        c.min_confidence = self.min_confidence;
        c.candidate_ransac.max_error_px = self.ransac_threshold_px;
        c.final_ransac.max_error_px = self.ransac_threshold_px;
        c.min_inliers = self.min_inliers;
        c.capacities.max_query_features = self.max_query_features as usize;
        c.capacities.max_candidates = self.max_candidates as usize;
        c.matching_budget_pairs = if self.matching_budget_pairs == 0 { u64::MAX } else { self.matching_budget_pairs };
        c.deadline = (self.deadline_us > 0).then(|| Duration::from_micros(self.deadline_us));
        c.seed = self.seed;
        c.prior.gate_sigmas = self.prior_gate_sigmas;
        c.prior.retrieval_margin = self.prior_retrieval_margin;
        c.prior.check_margin = self.prior_check_margin;
        c.prior.override_confidence = self.prior_override_confidence;
        c.prior.min_confidence = self.prior_min_confidence;
        c.prior.fallback = self.prior_fallback == 1;
        c.second_mode_retry = second_mode_retry;
        Ok((c, self.max_label_pixels as usize))
    }
}

#[cfg(test)]
mod tests {
    use runtime::pipeline::config::{
        DEFAULT_DAY_MIN_CONFIDENCE, DEFAULT_MIN_CONFIDENCE, DEFAULT_NIGHT_MIN_CONFIDENCE, DEFAULT_PRIOR_MIN_CONFIDENCE,
    };

    use super::*;

    #[test]
    fn the_c_thresholds_are_the_runtimes() {
        // cbindgen writes literals only, so the header's values are restated here.
        assert_eq!(SEMLOC_DEFAULT_MIN_CONFIDENCE, DEFAULT_MIN_CONFIDENCE);
        assert_eq!(SEMLOC_DAY_MIN_CONFIDENCE, DEFAULT_DAY_MIN_CONFIDENCE);
        assert_eq!(SEMLOC_NIGHT_MIN_CONFIDENCE, DEFAULT_NIGHT_MIN_CONFIDENCE);
        assert_eq!(SEMLOC_PRIOR_MIN_CONFIDENCE, DEFAULT_PRIOR_MIN_CONFIDENCE);
        assert_eq!(semloc_config::default().min_confidence, DEFAULT_MIN_CONFIDENCE);
        assert_eq!(semloc_config::default().prior_min_confidence, DEFAULT_PRIOR_MIN_CONFIDENCE);
    }
}
