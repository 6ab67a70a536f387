//! The acceptance threshold of each query by its lighting, from `--min-confidence` and
//! `--night-min-confidence`, and of a pose that agrees with its prior, from
//! `--prior-min-confidence` (`localize`, `study`).

use anyhow::{Result, ensure};
use semloc::pipeline::config::{
    DEFAULT_DAY_MIN_CONFIDENCE, DEFAULT_MIN_CONFIDENCE, DEFAULT_NIGHT_MIN_CONFIDENCE, DEFAULT_PRIOR_MIN_CONFIDENCE,
};

/// A pose is reported from these confidences on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Thresholds {
    /// Day queries: `--min-confidence`, else `DEFAULT_DAY_MIN_CONFIDENCE`.
    pub day: f64,
    /// Night queries: `--night-min-confidence`, else `--min-confidence`, else
    /// `DEFAULT_NIGHT_MIN_CONFIDENCE`.
    pub night: f64,
    /// Queries whose lighting is not known: `--min-confidence`, else
    /// `DEFAULT_MIN_CONFIDENCE`, which meets both.
    pub unknown: f64,
    /// A pose that agrees with its query's prior, day or night (`PriorOptions::min_confidence`):
    /// `--prior-min-confidence`, else `--min-confidence`, else `DEFAULT_PRIOR_MIN_CONFIDENCE`.
    pub prior: f64,
}

impl Thresholds {
    /// The thresholds of the three flags; an error naming the flag when one is outside [0, 1].
    pub fn from_flags(
        min_confidence: Option<f64>,
        night_min_confidence: Option<f64>,
        prior_min_confidence: Option<f64>,
    ) -> Result<Self> {
        for (flag, value) in [
            ("--min-confidence", min_confidence),
            ("--night-min-confidence", night_min_confidence),
            ("--prior-min-confidence", prior_min_confidence),
        ] {
            if let Some(c) = value {
                ensure!((0.0..=1.0).contains(&c), "{flag} {c}: a confidence threshold must be in [0, 1]");
            }
        }
        Ok(Self {
            day: min_confidence.unwrap_or(DEFAULT_DAY_MIN_CONFIDENCE),
            night: night_min_confidence.or(min_confidence).unwrap_or(DEFAULT_NIGHT_MIN_CONFIDENCE),
            unknown: min_confidence.unwrap_or(DEFAULT_MIN_CONFIDENCE),
            prior: prior_min_confidence.or(min_confidence).unwrap_or(DEFAULT_PRIOR_MIN_CONFIDENCE),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_override_the_defaults_and_bad_values_are_named() {
        let defaults = Thresholds::from_flags(None, None, None).unwrap();
        let prior = DEFAULT_PRIOR_MIN_CONFIDENCE;
        assert_eq!(
            defaults,
            Thresholds {
                day: DEFAULT_DAY_MIN_CONFIDENCE,
                night: DEFAULT_NIGHT_MIN_CONFIDENCE,
                unknown: DEFAULT_MIN_CONFIDENCE,
                prior,
            }
        );
        assert_eq!(
            Thresholds::from_flags(Some(0.5), None, None).unwrap(),
            Thresholds { day: 0.5, night: 0.5, unknown: 0.5, prior: 0.5 }
        );
        assert_eq!(
            Thresholds::from_flags(None, Some(0.2), Some(0.3)).unwrap(),
            Thresholds { day: DEFAULT_DAY_MIN_CONFIDENCE, night: 0.2, unknown: DEFAULT_MIN_CONFIDENCE, prior: 0.3 }
        );
        let err = Thresholds::from_flags(Some(0.5), Some(f64::NAN), None).unwrap_err().to_string();
        assert!(err.starts_with("--night-min-confidence NaN"), "{err}");
        let err = Thresholds::from_flags(None, None, Some(1.5)).unwrap_err().to_string();
        assert!(err.starts_with("--prior-min-confidence 1.5"), "{err}");
    }
}
