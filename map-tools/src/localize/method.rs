//! The localizer's method as command-line flags: a preset (`--method semloc|paper`) and
//! one flag per choice that changes the method, each overriding the preset.

use semloc::pipeline::{LocalizerConfig, Pooling, SecondModeRetry, SemanticWeighting};

/// `--method` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    /// semloc's defaults: relative-agreement weights that also score the final RANSAC, the
    /// inliers of each candidate's temporary pose pooled.
    Semloc,
    /// Shi et al. (ICIP 2019) exactly: every 2D-3D match of every retrieved image pooled,
    /// each sampled with its image's normalised count of label-consistent points; the
    /// weights bias sampling only. With `--mode plain`: the paper's "Non-semantics" row.
    Paper,
}

/// `--weighting` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum WeightingArg {
    /// semloc: each candidate's label-agreement ratio relative to the best candidate's
    /// gates its weight.
    Agreement,
    /// The paper: the weight is the count of label-consistent projected points.
    Paper,
}

/// `--pooling` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PoolingArg {
    /// Every ratio-test match of every candidate (the paper).
    All,
    /// Only the inliers of each candidate's temporary pose (semloc).
    TemporaryInliers,
    /// The temporary inliers when some candidate has a reliable temporary pose, else every
    /// match of every candidate with uniform weights.
    Adaptive,
}

/// `--scoring` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ScoringArg {
    /// The final RANSAC scores models by the weighted MSAC cost: the weights decide which
    /// model wins (semloc).
    Weighted,
    /// Models are scored by their plain MSAC cost; weights bias sampling only (the paper).
    Count,
}

/// `--second-mode-retry` values: which modes take a second look at a rejected pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SecondModeRetryArg {
    /// Neither mode.
    #[value(name = "false")]
    Never,
    /// Semantic and plain mode.
    #[value(name = "true")]
    Always,
    /// Semantic mode only (semloc's default).
    Semantic,
}

impl SecondModeRetryArg {
    /// The localizer's setting.
    pub fn config(self) -> SecondModeRetry {
        match self {
            SecondModeRetryArg::Never => SecondModeRetry::Never,
            SecondModeRetryArg::Always => SecondModeRetry::Always,
            SecondModeRetryArg::Semantic => SecondModeRetry::SemanticMode,
        }
    }

    /// The value as the flag spells it.
    pub fn name(self) -> &'static str {
        match self {
            SecondModeRetryArg::Never => "false",
            SecondModeRetryArg::Always => "true",
            SecondModeRetryArg::Semantic => "semantic",
        }
    }
}

/// The method flags of `localize`, `demo` and `study`.
#[derive(clap::Args, Clone, Debug, PartialEq)]
pub struct MethodArgs {
    /// Preset for everything below: `semloc` (semloc's defaults) or `paper` (Shi et al.
    /// exactly). A flag below overrides its part of the preset.
    #[arg(long, value_enum, default_value = "semloc")]
    pub method: MethodArg,
    /// How semantic mode turns scores into RANSAC weights. Default: the method's
    /// (semloc: agreement; paper: paper).
    #[arg(long, value_enum)]
    pub weighting: Option<WeightingArg>,
    /// Which matches of each candidate the final RANSAC sees. Default: the method's
    /// (semloc: temporary-inliers; paper: all, as the paper pools every match).
    #[arg(long, value_enum)]
    pub pooling: Option<PoolingArg>,
    /// How the final RANSAC scores its models. Default: count with the paper's weighting
    /// (its weights bias sampling only), weighted otherwise.
    #[arg(long, value_enum)]
    pub scoring: Option<ScoringArg>,
    /// Count a 2D-3D match found through several candidates once, summing their weights.
    /// Default false (the paper pools every candidate's matches as they are).
    #[arg(long, value_name = "BOOL")]
    pub merge_duplicates: Option<bool>,
    /// Weight of a candidate whose semantic score is zero (or too few points to judge),
    /// relative to full weight. Default 0 (the paper: a zero score gives a zero weight).
    #[arg(long, value_name = "W")]
    pub zero_score_weight: Option<f64>,
    /// Lowe's ratio. Default 0.9 (the paper's, relaxed to keep possibly correct matches).
    #[arg(long, value_name = "R")]
    pub ratio: Option<f32>,
    /// Fewest final inliers for a pose. Default 12 (the paper does not say).
    #[arg(long, value_name = "N")]
    pub min_inliers: Option<u32>,
    /// Fewest 2D-3D matches a candidate needs for a temporary pose. Default 6 (the paper
    /// does not say).
    #[arg(long, value_name = "N")]
    pub min_candidate_matches: Option<usize>,
    /// When the final pose is rejected with a confidence below 0.5, judge its second mode
    /// as the final pose and report it if accepted (`LocalizerConfig::second_mode_retry`):
    /// in semantic mode (`semantic`), in both modes (`true`) or in neither (`false`).
    /// Default `semantic` for semloc (plain mode's second look needs a higher day
    /// threshold: docs/accuracy.md), `false` for the paper's preset.
    #[arg(long, value_name = "WHEN")]
    pub second_mode_retry: Option<SecondModeRetryArg>,
    /// The smallest temporary pose each candidate's RANSAC looks for, in inliers: with a
    /// smaller best model it stops once a pose this large would have been drawn
    /// (`RansacOptions::adaptive_min_inliers`). Default 0, the plain adaptive rule, which
    /// the paper's preset always uses: 8 makes the temporary poses cheaper where most
    /// candidates are wrong places, at a few weak poses (docs/PERFORMANCE.md).
    #[arg(long, value_name = "N")]
    pub candidate_min_inliers: Option<u32>,
}

impl MethodArgs {
    /// The flags of the preset `method` alone.
    pub fn preset(method: MethodArg) -> Self {
        Self {
            method,
            weighting: None,
            pooling: None,
            scoring: None,
            merge_duplicates: None,
            zero_score_weight: None,
            ratio: None,
            min_inliers: None,
            min_candidate_matches: None,
            second_mode_retry: None,
            candidate_min_inliers: None,
        }
    }

    /// Applies the preset, then every flag that was given.
    pub fn apply(&self, config: &mut LocalizerConfig) {
        let (weighting, pooling) = match self.method {
            MethodArg::Semloc => (WeightingArg::Agreement, PoolingArg::TemporaryInliers),
            MethodArg::Paper => (WeightingArg::Paper, PoolingArg::All),
        };
        let weighting = self.weighting.unwrap_or(weighting);
        // The paper's count weights go with its sampling-only use of them.
        let scoring = if weighting == WeightingArg::Paper { ScoringArg::Count } else { ScoringArg::Weighted };
        let defaults = LocalizerConfig::default();
        config.semantic_weighting = match weighting {
            WeightingArg::Agreement => SemanticWeighting::default(),
            WeightingArg::Paper => SemanticWeighting::Count,
        };
        config.pooling = match self.pooling.unwrap_or(pooling) {
            PoolingArg::All => Pooling::AllMatches,
            PoolingArg::TemporaryInliers => Pooling::TemporaryInliers,
            PoolingArg::Adaptive => Pooling::Adaptive,
        };
        config.final_ransac.weighted_scoring = self.scoring.unwrap_or(scoring) == ScoringArg::Weighted;
        config.merge_duplicate_matches = self.merge_duplicates.unwrap_or(defaults.merge_duplicate_matches);
        config.zero_score_weight = self.zero_score_weight.unwrap_or(defaults.zero_score_weight);
        config.ratio = self.ratio.unwrap_or(defaults.ratio);
        config.min_inliers = self.min_inliers.unwrap_or(defaults.min_inliers);
        config.min_candidate_matches = self.min_candidate_matches.unwrap_or(defaults.min_candidate_matches);
        let (second_mode_retry, candidate_min_inliers) = match self.method {
            MethodArg::Semloc => (defaults.second_mode_retry, defaults.candidate_ransac.adaptive_min_inliers),
            MethodArg::Paper => (SecondModeRetry::Never, 0),
        };
        config.second_mode_retry = self.second_mode_retry.map_or(second_mode_retry, SecondModeRetryArg::config);
        config.candidate_ransac.adaptive_min_inliers = self.candidate_min_inliers.unwrap_or(candidate_min_inliers);
    }

    /// A short name for tables: `semloc`, `paper`, or the preset with its overrides.
    pub fn label(&self) -> String {
        let mut label = match self.method {
            MethodArg::Semloc => "semloc".to_string(),
            MethodArg::Paper => "paper".to_string(),
        };
        let mut add = |flag: &str, value: Option<String>| {
            if let Some(v) = value {
                label.push_str(&format!(" {flag}={v}"));
            }
        };
        add("weighting", self.weighting.map(|w| format!("{w:?}").to_lowercase()));
        add("pooling", self.pooling.map(|p| format!("{p:?}").to_lowercase()));
        add("scoring", self.scoring.map(|s| format!("{s:?}").to_lowercase()));
        add("merge", self.merge_duplicates.map(|b| b.to_string()));
        add("zero-weight", self.zero_score_weight.map(|w| w.to_string()));
        add("ratio", self.ratio.map(|r| r.to_string()));
        add("min-inliers", self.min_inliers.map(|n| n.to_string()));
        add("min-candidate-matches", self.min_candidate_matches.map(|n| n.to_string()));
        add("second-mode-retry", self.second_mode_retry.map(|w| w.name().to_string()));
        add("candidate-min-inliers", self.candidate_min_inliers.map(|n| n.to_string()));
        label
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_preset_is_the_papers_method_and_flags_override_it() {
        let mut config = LocalizerConfig::default();
        MethodArgs::preset(MethodArg::Paper).apply(&mut config);
        assert_eq!(config.semantic_weighting, SemanticWeighting::Count);
        assert_eq!(config.pooling, Pooling::AllMatches);
        assert!(!config.final_ransac.weighted_scoring && !config.merge_duplicate_matches);
        assert_eq!(config.zero_score_weight, 0.0);
        assert_eq!(config.second_mode_retry, SecondModeRetry::Never, "the paper has no second look at a rejected pose");
        let mut config = LocalizerConfig::default();
        let always = Some(SecondModeRetryArg::Always);
        MethodArgs { second_mode_retry: always, ..MethodArgs::preset(MethodArg::Semloc) }.apply(&mut config);
        assert_eq!(config.second_mode_retry, SecondModeRetry::Always);
        let mut config = LocalizerConfig::default();
        MethodArgs { candidate_min_inliers: Some(8), ..MethodArgs::preset(MethodArg::Semloc) }.apply(&mut config);
        assert_eq!(config.candidate_ransac.adaptive_min_inliers, 8);
        let mut config = LocalizerConfig::default();
        config.candidate_ransac.adaptive_min_inliers = 8;
        MethodArgs::preset(MethodArg::Paper).apply(&mut config);
        assert_eq!(config.candidate_ransac.adaptive_min_inliers, 0, "the paper's RANSAC keeps the plain rule");

        let semloc = MethodArgs::preset(MethodArg::Semloc);
        let mut config = LocalizerConfig::default();
        semloc.apply(&mut config);
        let defaults = LocalizerConfig::default();
        assert_eq!(config.pooling, defaults.pooling);
        assert_eq!(config.semantic_weighting, defaults.semantic_weighting);
        assert_eq!(config.final_ransac.weighted_scoring, defaults.final_ransac.weighted_scoring);
        assert_eq!(config.second_mode_retry, defaults.second_mode_retry);

        let mixed = MethodArgs { pooling: Some(PoolingArg::All), ..MethodArgs::preset(MethodArg::Semloc) };
        let mut config = LocalizerConfig::default();
        mixed.apply(&mut config);
        assert_eq!(config.pooling, Pooling::AllMatches);
        assert_eq!(config.semantic_weighting, SemanticWeighting::default());
        assert_eq!(mixed.label(), "semloc pooling=all");
    }
}
