//! Fitting the localizer's confidence model on a study's queries (`map-tools calibrate`):
//! a logistic regression of "the estimate is within (5 m, 10 deg)" on the evidence
//! features (`semloc::pipeline::integrity`), one model for semantic mode and one for the
//! geometric modes, by Newton's method with a small ridge penalty.

use std::path::Path;

use anyhow::{Context, Result, bail, ensure};
use nalgebra::{DMatrix, DVector};
use semloc::pipeline::integrity::{FEATURE_NAMES, LogisticModel, NUM_FEATURES};

use crate::eval::THRESHOLDS;
use crate::eval::integrity::Sample;

/// One estimate of a study, as calibration reads it from `queries.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// Method row name.
    pub method: String,
    /// World size.
    pub size: String,
    /// Seed.
    pub seed: u64,
    /// Condition.
    pub condition: String,
    /// Whether there was an estimate.
    pub has_estimate: bool,
    /// The estimate's errors.
    pub estimate_error: (f64, f64),
    /// The confidence the localizer gave.
    pub confidence: f64,
    /// Semantic mode (the features include a semantic agreement).
    pub semantic: bool,
    /// The evidence features.
    pub features: [f64; NUM_FEATURES],
    /// Normalised position error under the covariance, when available.
    pub mahalanobis: Option<f64>,
}

impl Row {
    /// Whether the estimate is right (within the coarse threshold).
    pub fn correct(&self) -> bool {
        self.has_estimate && THRESHOLDS[2].accepts(self.estimate_error.0, self.estimate_error.1)
    }

    /// The row as an integrity sample, with confidence `confidence`.
    pub fn sample(&self, confidence: f64) -> Sample {
        Sample { confidence, has_estimate: self.has_estimate, error: self.estimate_error }
    }
}

/// Reads a study's `queries.csv`.
pub fn read_rows(path: &Path) -> Result<Vec<Row>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().with_context(|| format!("{}: empty", path.display()))?.split(',').collect();
    let column = |name: &str| {
        header.iter().position(|h| *h == name).with_context(|| format!("{}: no column {name}", path.display()))
    };
    let (method, size, seed, condition, status) =
        (column("method")?, column("size")?, column("seed")?, column("condition")?, column("status")?);
    let (pos, rot, confidence, semantic, mahalanobis) = (
        column("estimate_position_error_m")?,
        column("estimate_rotation_error_deg")?,
        column("confidence")?,
        column("semantic")?,
        column("mahalanobis")?,
    );
    let features: Vec<usize> = FEATURE_NAMES.iter().map(|n| column(n)).collect::<Result<_>>()?;
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let fields: Vec<&str> = line.split(',').collect();
        let at = |c: usize| fields.get(c).copied().unwrap_or("");
        let number = |c: usize| -> Result<f64> {
            let v = at(c);
            match v {
                "inf" => Ok(f64::INFINITY),
                _ => v.parse().with_context(|| format!("{}: line {}: {:?} is not a number", path.display(), i + 2, v)),
            }
        };
        let mut f = [0.0; NUM_FEATURES];
        for (dst, &c) in f.iter_mut().zip(&features) {
            *dst = number(c)?;
        }
        let has_estimate = matches!(at(status), "localized" | "rejected");
        rows.push(Row {
            method: at(method).to_string(),
            size: at(size).to_string(),
            seed: at(seed).parse().with_context(|| format!("{}: line {}: seed", path.display(), i + 2))?,
            condition: at(condition).to_string(),
            has_estimate,
            estimate_error: (number(pos)?, number(rot)?),
            confidence: number(confidence)?,
            semantic: at(semantic) == "1",
            features: f,
            mahalanobis: if at(mahalanobis).is_empty() { None } else { Some(number(mahalanobis)?) },
        });
    }
    Ok(rows)
}

/// Fits `p(correct) = sigma(b + w . x)` by Newton's method (iteratively reweighted least
/// squares) with a ridge penalty `l2 |w|^2` on the weights (not the bias), which keeps the
/// fit finite when a feature is constant or separates the data.
pub fn fit_logistic(x: &[[f64; NUM_FEATURES]], y: &[bool], l2: f64) -> Result<(f64, [f64; NUM_FEATURES])> {
    ensure!(x.len() == y.len() && !x.is_empty(), "no samples to fit");
    let n = x.len();
    let d = NUM_FEATURES + 1;
    let design = DMatrix::from_fn(n, d, |i, j| if j == 0 { 1.0 } else { x[i][j - 1] });
    let target = DVector::from_fn(n, |i, _| f64::from(u8::from(y[i])));
    let mut beta = DVector::zeros(d);
    for _ in 0..100 {
        let z = &design * &beta;
        let p = z.map(|v| 1.0 / (1.0 + (-v).exp()));
        let w = p.map(|v| (v * (1.0 - v)).max(1e-9));
        let mut gradient = design.transpose() * (&p - &target);
        let mut hessian = design.transpose() * DMatrix::from_diagonal(&w) * &design;
        for j in 1..d {
            gradient[j] += 2.0 * l2 * beta[j];
            hessian[(j, j)] += 2.0 * l2;
        }
        let Some(step) = hessian.cholesky().map(|c| c.solve(&gradient)) else { bail!("the fit is singular") };
        beta -= &step;
        if step.amax() < 1e-10 {
            break;
        }
    }
    ensure!(beta.iter().all(|v| v.is_finite()), "the fit diverged");
    let mut weights = [0.0; NUM_FEATURES];
    for (dst, v) in weights.iter_mut().zip(beta.iter().skip(1)) {
        *dst = *v;
    }
    Ok((beta[0], weights))
}

/// The model of the estimates in `rows`: the fit, and the mean features of the right ones
/// as the reference.
pub fn fit_model(rows: &[&Row], l2: f64) -> Result<LogisticModel> {
    let estimates: Vec<&&Row> = rows.iter().filter(|r| r.has_estimate).collect();
    let x: Vec<[f64; NUM_FEATURES]> = estimates.iter().map(|r| r.features).collect();
    let y: Vec<bool> = estimates.iter().map(|r| r.correct()).collect();
    let (bias, weights) = fit_logistic(&x, &y, l2)?;
    let right: Vec<&&&Row> = estimates.iter().filter(|r| r.correct()).collect();
    let mut reference = [0.0; NUM_FEATURES];
    for r in &right {
        for (dst, f) in reference.iter_mut().zip(r.features) {
            *dst += f / right.len() as f64;
        }
    }
    Ok(LogisticModel { bias, weights, reference })
}

/// The model as Rust source for `semloc::pipeline::config` (shortest round-trip digits).
pub fn model_source(name: &str, model: &LogisticModel) -> String {
    let list = |v: &[f64]| v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(", ");
    format!(
        "    {name}: LogisticModel {{\n        bias: {:?},\n        weights: [{}],\n        reference: [{}],\n    }},\n",
        model.bias,
        list(&model.weights),
        list(&model.reference)
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use semloc::rng::SplitMix64;

    #[test]
    fn the_fit_recovers_a_known_logistic_model() {
        let mut rng = SplitMix64::new(3);
        let truth = [1.5, -2.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let (mut x, mut y) = (Vec::new(), Vec::new());
        for _ in 0..20_000 {
            let mut f = [0.0; NUM_FEATURES];
            for v in f.iter_mut().take(4) {
                *v = rng.normal();
            }
            let z = 0.3 + truth.iter().zip(&f).map(|(w, v)| w * v).sum::<f64>();
            y.push(rng.next_f64() < 1.0 / (1.0 + (-z).exp()));
            x.push(f);
        }
        let (bias, weights) = fit_logistic(&x, &y, 1e-3).unwrap();
        assert!((bias - 0.3).abs() < 0.1, "{bias}");
        for (w, t) in weights.iter().zip(truth) {
            assert!((w - t).abs() < 0.1, "{weights:?}");
        }
    }
}
