//! What an integrator asks of a localizer beyond Table 1: how often a reported pose is
//! wrong, how that trades against the share of queries localized as the confidence
//! threshold moves, and whether the confidence means what it says (a reliability diagram
//! and the expected calibration error).

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Result;

use super::THRESHOLDS;
use crate::plot;

/// One query's estimate as the integrity metrics see it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// The localizer's confidence in its estimate (0 without one).
    pub confidence: f64,
    /// Whether there was an estimate at all.
    pub has_estimate: bool,
    /// The estimate's position and rotation errors (infinite without one).
    pub error: (f64, f64),
}

impl Sample {
    /// Whether the estimate is within `THRESHOLDS[t]`.
    pub fn within(&self, t: usize) -> bool {
        self.has_estimate && THRESHOLDS[t].accepts(self.error.0, self.error.1)
    }
}

/// The integrity of reporting the estimates with at least a given confidence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AtThreshold {
    /// The confidence threshold.
    pub threshold: f64,
    /// Estimates reported.
    pub reported: usize,
    /// Reported poses beyond (5 m, 10 deg), percent of the reported.
    pub wrong_coarse: f64,
    /// Reported poses beyond (0.5 m, 5 deg), percent of the reported.
    pub wrong_medium: f64,
    /// The share of the reported poses that their own confidences expect to be beyond
    /// (5 m, 10 deg), the mean of `1 - confidence`, percent: what `wrong_coarse` should
    /// be if the confidences are calibrated, without its counting noise.
    pub expected_wrong: f64,
    /// Queries reported within (5 m, 10 deg), percent of all queries.
    pub correct: f64,
}

/// Reporting at `threshold`: the estimates with confidence `>= threshold`.
pub fn at_threshold(samples: &[Sample], threshold: f64) -> AtThreshold {
    let reported: Vec<&Sample> = samples.iter().filter(|s| s.has_estimate && s.confidence >= threshold).collect();
    let pct = |n: usize, of: usize| if of == 0 { 0.0 } else { 100.0 * n as f64 / of as f64 };
    AtThreshold {
        threshold,
        reported: reported.len(),
        wrong_coarse: pct(reported.iter().filter(|s| !s.within(2)).count(), reported.len()),
        wrong_medium: pct(reported.iter().filter(|s| !s.within(1)).count(), reported.len()),
        expected_wrong: if reported.is_empty() {
            0.0
        } else {
            100.0 * reported.iter().map(|s| 1.0 - s.confidence).sum::<f64>() / reported.len() as f64
        },
        correct: pct(reported.iter().filter(|s| s.within(2)).count(), samples.len()),
    }
}

/// [`at_threshold`] for 0, 0.01, ..., 1.
pub fn curve(samples: &[Sample]) -> Vec<AtThreshold> {
    (0..=100).map(|i| at_threshold(samples, i as f64 / 100.0)).collect()
}

/// One bin of a reliability diagram.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bin {
    /// Lower edge (inclusive).
    pub lo: f64,
    /// Upper edge (exclusive; the last bin includes 1).
    pub hi: f64,
    /// Estimates in the bin.
    pub count: usize,
    /// Their mean confidence.
    pub mean_confidence: f64,
    /// The share of them within (5 m, 10 deg).
    pub accuracy: f64,
}

/// The reliability diagram of the estimates in `bins` equal confidence bins.
pub fn reliability(samples: &[Sample], bins: usize) -> Vec<Bin> {
    let bins = bins.max(1);
    (0..bins)
        .map(|b| {
            let (lo, hi) = (b as f64 / bins as f64, (b + 1) as f64 / bins as f64);
            let members: Vec<&Sample> = samples
                .iter()
                .filter(|s| {
                    s.has_estimate && s.confidence >= lo && (s.confidence < hi || (b + 1 == bins && s.confidence <= hi))
                })
                .collect();
            let n = members.len();
            let mean = |f: &dyn Fn(&Sample) -> f64| {
                if n == 0 { 0.0 } else { members.iter().map(|s| f(s)).sum::<f64>() / n as f64 }
            };
            Bin {
                lo,
                hi,
                count: n,
                mean_confidence: mean(&|s| s.confidence),
                accuracy: mean(&|s| f64::from(u8::from(s.within(2)))),
            }
        })
        .collect()
}

/// The expected calibration error: `sum_b (n_b / n) |accuracy_b - confidence_b|` over the
/// bins of the estimates.
pub fn expected_calibration_error(bins: &[Bin]) -> f64 {
    let total: usize = bins.iter().map(|b| b.count).sum();
    if total == 0 {
        return 0.0;
    }
    bins.iter().map(|b| b.count as f64 / total as f64 * (b.accuracy - b.mean_confidence).abs()).sum()
}

/// A Markdown table of the trade-off at a few thresholds.
pub fn tradeoff_markdown(name: &str, samples: &[Sample], thresholds: &[f64]) -> String {
    let mut md = format!(
        "| {name}: min confidence | reported | wrong beyond (5 m, 10 deg) | wrong beyond (0.5 m, 5 deg) | localized within (5 m, 10 deg) | wrong as the confidences expect |\n| --- | --- | --- | --- | --- | --- |\n"
    );
    for &t in thresholds {
        let a = at_threshold(samples, t);
        let _ = writeln!(
            md,
            "| {t:.2} | {} of {} | {:.1} % | {:.1} % | {:.1} % | {:.1} % |",
            a.reported,
            samples.len(),
            a.wrong_coarse,
            a.wrong_medium,
            a.correct,
            a.expected_wrong
        );
    }
    md
}

/// Draws `integrity_curve.png` (two panels against the confidence threshold: the
/// reported poses that are wrong, and the queries localized correctly; each of
/// `thresholds`, named, marked) and `reliability.png` (observed share correct against predicted
/// confidence, with the diagonal) for each named set of samples, into `dir`.
pub fn write_plots(dir: &Path, sets: &[(String, Vec<Sample>)], thresholds: &[(&str, f64)]) -> Result<()> {
    let (mut wrong, mut correct) = (Vec::new(), Vec::new());
    for (i, (name, samples)) in sets.iter().enumerate() {
        let c = curve(samples);
        let series = |points: Vec<(f64, f64)>| plot::Series { name: name.clone(), points, color: i, dashed: false };
        wrong.push(series(c.iter().map(|a| (a.threshold, a.wrong_coarse)).collect()));
        correct.push(series(c.iter().map(|a| (a.threshold, a.correct)).collect()));
    }
    // The wrong rate is a few percent: zoom on it.
    let top = wrong.iter().flat_map(|s| s.points.iter().map(|p| p.1)).fold(0.0f64, f64::max);
    let wrong_top = ((top / 5.0).ceil() * 5.0).clamp(5.0, 100.0);
    let labels: Vec<String> = thresholds.iter().map(|(name, t)| format!("{name} threshold {t:.2}")).collect();
    let markers: Vec<(f64, &str)> = thresholds.iter().zip(&labels).map(|((_, t), l)| (*t, l.as_str())).collect();
    let panel = |title, y_label, y_range, series, legend| plot::Panel {
        title,
        x_label: "minimum confidence",
        y_label,
        x_range: (0.0, 1.0),
        y_range,
        series,
        diagonal: false,
        markers: &markers,
        legend,
    };
    plot::panels_png(
        dir.join("integrity_curve.png"),
        Some("Reporting the estimates with at least a confidence"),
        &[
            panel("wrong: beyond (5 m, 10 deg), % of reported", "%", (0.0, wrong_top), &wrong, false),
            panel("localized within (5 m, 10 deg), % of queries", "%", (0.0, 100.0), &correct, true),
        ],
        (1500, 650),
    )?;
    let mut diagram = Vec::new();
    for (i, (name, samples)) in sets.iter().enumerate() {
        let bins = reliability(samples, 10);
        let ece = expected_calibration_error(&bins);
        diagram.push(plot::Series {
            name: format!("{name} (ECE {ece:.3})"),
            points: bins.iter().filter(|b| b.count > 0).map(|b| (b.mean_confidence, b.accuracy)).collect(),
            color: i,
            dashed: false,
        });
    }
    plot::line_chart_png(
        dir.join("reliability.png"),
        "Reliability: share of estimates within (5 m, 10 deg) per confidence bin",
        "predicted confidence (bin mean)",
        "observed share correct",
        (0.0, 1.0),
        (0.0, 1.0),
        &diagram,
        true,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(confidence: f64, correct: bool) -> Sample {
        let error = if correct { (0.1, 0.5) } else { (80.0, 3.0) };
        Sample { confidence, has_estimate: true, error }
    }

    #[test]
    fn a_calibrated_confidence_has_a_small_ece_and_the_threshold_trades_wrong_for_right() {
        // In each bin, a fraction equal to its confidence is right.
        let mut samples = Vec::new();
        for b in 0..10 {
            let c = (b as f64 + 0.5) / 10.0;
            for i in 0..100 {
                samples.push(sample(c, i < b * 10 + 5));
            }
        }
        let bins = reliability(&samples, 10);
        assert!(expected_calibration_error(&bins) < 1e-9);
        let all = at_threshold(&samples, 0.0);
        let strict = at_threshold(&samples, 0.9);
        assert_eq!(all.reported, 1000);
        assert!(strict.wrong_coarse < all.wrong_coarse && strict.correct < all.correct);
        assert!((strict.wrong_coarse - 5.0).abs() < 1e-9);
        // Calibrated, the confidences expect the share that is counted.
        assert!((strict.expected_wrong - 5.0).abs() < 1e-9 && (all.expected_wrong - 50.0).abs() < 1e-9);
        // An overconfident one is not: it expects 1 % wrong where half are.
        let over: Vec<Sample> = samples.iter().map(|s| Sample { confidence: 0.99, ..*s }).collect();
        assert!(expected_calibration_error(&reliability(&over, 10)) > 0.4);
        let over_all = at_threshold(&over, 0.0);
        assert!((over_all.expected_wrong - 1.0).abs() < 1e-9 && (over_all.wrong_coarse - 50.0).abs() < 1e-9);
    }
}
