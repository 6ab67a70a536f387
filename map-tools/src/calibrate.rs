//! Fitting the localizer's confidence model on a study's queries (`map-tools calibrate`):
//! a quadratic logistic regression of "the estimate is within (5 m, 10 deg)" on the
//! evidence features (`semloc::pipeline::integrity`) and their pairwise products, one
//! model for semantic mode and one for the geometric modes, by Newton's method with a
//! ridge penalty.

use std::path::Path;

use anyhow::{Context, Result, bail, ensure};
use nalgebra::{DMatrix, DVector};
use semloc::pipeline::integrity::{
    FEATURE_NAMES, LogisticModel, NUM_FEATURES, NUM_PAIRS, PAIRS, PRIOR_DISTANCE_FEATURE,
};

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
    /// The query had a prior (the features include its distance).
    pub prior: bool,
    /// The evidence features.
    pub features: [f64; NUM_FEATURES],
    /// Normalised position error under the covariance, when available.
    pub mahalanobis: Option<f64>,
    /// Which of the studies given to `calibrate` the row came from (its `--queries`
    /// position; 0 from [`read_rows`]).
    pub study: usize,
}

impl Row {
    /// Whether the estimate is right (within the coarse threshold).
    pub fn correct(&self) -> bool {
        self.has_estimate && THRESHOLDS[2].accepts(self.estimate_error.0, self.estimate_error.1)
    }

    /// Whether the query had a prior and the estimate lies in its gate (`gate_sigmas`, as
    /// `PriorOptions::gate_sigmas`): the poses that the prior's threshold judges.
    pub fn agrees_with_prior(&self, gate_sigmas: f64) -> bool {
        self.prior && self.features[PRIOR_DISTANCE_FEATURE] <= gate_sigmas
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
    // Studies written before the `prior` column: the prior distance is 0 exactly when no
    // prior was given (a distance under a positive check margin is never 0).
    let prior = header.iter().position(|h| *h == "prior");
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
            prior: prior.map_or(f[PRIOR_DISTANCE_FEATURE] != 0.0, |c| at(c) == "1"),
            features: f,
            mahalanobis: if at(mahalanobis).is_empty() { None } else { Some(number(mahalanobis)?) },
            study: 0,
        });
    }
    Ok(rows)
}

/// Fits `p(correct) = sigma(b + w . x)` over the columns of `x` (one row per sample) by
/// Newton's method (iteratively reweighted least squares) with a ridge penalty `l2 |w|^2`
/// on the weights (not the bias), which keeps the fit finite when a column is constant or
/// separates the data. Returns the bias and the weights.
pub fn fit_logistic(x: &DMatrix<f64>, y: &[bool], l2: f64) -> Result<(f64, Vec<f64>)> {
    ensure!(x.nrows() == y.len() && x.nrows() > 0, "no samples to fit");
    let (n, d) = (x.nrows(), x.ncols() + 1);
    let design = DMatrix::from_fn(n, d, |i, j| if j == 0 { 1.0 } else { x[(i, j - 1)] });
    let target = DVector::from_fn(n, |i, _| f64::from(u8::from(y[i])));
    let mut beta = DVector::zeros(d);
    for _ in 0..100 {
        let z = &design * &beta;
        let p = z.map(|v| 1.0 / (1.0 + (-v).exp()));
        let mut gradient = design.transpose() * (&p - &target);
        // X^T diag(w) X, with each row of X scaled by its weight rather than an n x n matrix.
        let mut weighted = design.clone();
        for (i, mut row) in weighted.row_iter_mut().enumerate() {
            row *= (p[i] * (1.0 - p[i])).max(1e-9);
        }
        let mut hessian = design.transpose() * weighted;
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
    Ok((beta[0], beta.iter().skip(1).copied().collect()))
}

/// The model of the estimates in `rows`: a quadratic logistic fit (see [`LogisticModel`]) on
/// the standardized features and their products, with the ridge penalty `l2` there,
/// written back in the raw features; the features' range; and the mean features of the
/// right estimates as the reference.
pub fn fit_model(rows: &[&Row], l2: f64) -> Result<LogisticModel> {
    let estimates: Vec<&&Row> = rows.iter().filter(|r| r.has_estimate).collect();
    ensure!(!estimates.is_empty(), "no samples to fit");
    let (mut lower, mut upper) = ([f64::INFINITY; NUM_FEATURES], [f64::NEG_INFINITY; NUM_FEATURES]);
    for r in &estimates {
        for (i, f) in r.features.iter().enumerate() {
            lower[i] = lower[i].min(*f);
            upper[i] = upper[i].max(*f);
        }
    }
    let n = estimates.len() as f64;
    let mut mean = [0.0; NUM_FEATURES];
    let mut sd = [0.0; NUM_FEATURES];
    for i in 0..NUM_FEATURES {
        mean[i] = estimates.iter().map(|r| r.features[i]).sum::<f64>() / n;
        let var = estimates.iter().map(|r| (r.features[i] - mean[i]).powi(2)).sum::<f64>() / n;
        // A constant feature standardizes to 0 whatever its scale.
        sd[i] = if var > 1e-24 { var.sqrt() } else { 1.0 };
    }
    let standardized = |r: &Row| -> [f64; NUM_FEATURES] { std::array::from_fn(|i| (r.features[i] - mean[i]) / sd[i]) };
    let x = DMatrix::from_fn(estimates.len(), NUM_FEATURES + NUM_PAIRS, |row, col| {
        let z = standardized(estimates[row]);
        match col.checked_sub(NUM_FEATURES) {
            None => z[col],
            Some(pair) => {
                let (i, j) = PAIRS[pair];
                z[i] * z[j]
            }
        }
    });
    let y: Vec<bool> = estimates.iter().map(|r| r.correct()).collect();
    let (b, w) = fit_logistic(&x, &y, l2)?;
    // z_i = (f_i - m_i) / s_i: expand b + a . z + sum c_ij z_i z_j in f.
    let mut model = LogisticModel {
        bias: b,
        weights: [0.0; NUM_FEATURES],
        pair_weights: [0.0; NUM_PAIRS],
        lower,
        upper,
        reference: [0.0; NUM_FEATURES],
    };
    for i in 0..NUM_FEATURES {
        model.weights[i] += w[i] / sd[i];
        model.bias -= w[i] * mean[i] / sd[i];
    }
    for (pair, &(i, j)) in PAIRS.iter().enumerate() {
        let c = w[NUM_FEATURES + pair] / (sd[i] * sd[j]);
        model.pair_weights[pair] = c;
        model.weights[i] -= c * mean[j];
        model.weights[j] -= c * mean[i];
        model.bias += c * mean[i] * mean[j];
    }
    let right: Vec<&&&Row> = estimates.iter().filter(|r| r.correct()).collect();
    for r in &right {
        for (dst, f) in model.reference.iter_mut().zip(r.features) {
            *dst += f / right.len() as f64;
        }
    }
    Ok(model)
}

/// The model as Rust source for `semloc::pipeline::config` (shortest round-trip digits).
pub fn model_source(name: &str, model: &LogisticModel) -> String {
    let list = |v: &[f64]| v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(", ");
    format!(
        "    {name}: LogisticModel {{\n        bias: {:?},\n        weights: [{}],\n        pair_weights: [{}],\n        lower: [{}],\n        upper: [{}],\n        reference: [{}],\n    }},\n",
        model.bias,
        list(&model.weights),
        list(&model.pair_weights),
        list(&model.lower),
        list(&model.upper),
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
        let truth = [1.5, -2.0, 0.0, 0.5];
        let (n, mut y) = (20_000, Vec::new());
        let mut x = DMatrix::zeros(n, truth.len());
        for i in 0..n {
            for j in 0..truth.len() {
                x[(i, j)] = rng.normal();
            }
            let z = 0.3 + (0..truth.len()).map(|j| truth[j] * x[(i, j)]).sum::<f64>();
            y.push(rng.next_f64() < 1.0 / (1.0 + (-z).exp()));
        }
        let (bias, weights) = fit_logistic(&x, &y, 1e-3).unwrap();
        assert!((bias - 0.3).abs() < 0.1, "{bias}");
        for (w, t) in weights.iter().zip(truth) {
            assert!((w - t).abs() < 0.1, "{weights:?}");
        }
    }

    /// Estimates whose correctness depends on a product of two features, on scales and
    /// offsets far from standard: the fitted model, written back in the raw features,
    /// gives the true probabilities.
    #[test]
    fn the_quadratic_model_recovers_an_interaction_in_the_raw_features() {
        let mut rng = SplitMix64::new(5);
        let truth = |f: &[f64; NUM_FEATURES]| {
            let (a, b) = ((f[0] - 4.0) / 0.5, (f[3] - 0.8) / 0.1);
            1.0 / (1.0 + (-(0.5 + a + 0.8 * a * b - 0.5 * b * b)).exp())
        };
        let rows: Vec<Row> = (0..30_000)
            .map(|_| {
                let mut features = [0.0; NUM_FEATURES];
                features[0] = 4.0 + 0.5 * rng.normal();
                features[3] = 0.8 + 0.1 * rng.normal();
                features[6] = 2.0; // constant, as the prior distance is without priors
                let right = rng.next_f64() < truth(&features);
                Row {
                    method: "semloc semantic".into(),
                    size: "small".into(),
                    seed: 1,
                    condition: "dusk".into(),
                    has_estimate: true,
                    estimate_error: if right { (0.1, 0.5) } else { (80.0, 3.0) },
                    confidence: 0.0,
                    semantic: true,
                    prior: false,
                    features,
                    mahalanobis: None,
                    study: 0,
                }
            })
            .collect();
        let model = fit_model(&rows.iter().collect::<Vec<_>>(), 1e-3).unwrap();
        let worst = rows[..2000]
            .iter()
            .map(|r| (model.probability(&r.features) - truth(&r.features)).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.05, "largest probability error {worst}");
        assert_eq!((model.lower[6], model.upper[6]), (2.0, 2.0));
        assert!(model.lower[0] < 3.0 && model.upper[0] > 5.0);
    }
}
