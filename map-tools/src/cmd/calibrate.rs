//! `map-tools calibrate`: fits the localizer's confidence model on a study's queries and
//! chooses the acceptance threshold (see [`crate::calibrate`]).

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, ensure};
use semloc::pipeline::integrity::ConfidenceModel;

use crate::calibrate::{Row, fit_model, model_source, read_rows};
use crate::eval::integrity::{self, Sample};
use crate::eval::{DAY_CONDITIONS, NIGHT_CONDITIONS};

/// Arguments of `map-tools calibrate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A study's queries.csv (`map-tools study --out DIR` writes DIR/queries.csv); repeat
    /// to fit on several studies.
    #[arg(long = "queries", value_name = "CSV", required = true)]
    pub queries: Vec<PathBuf>,
    /// Output folder: model.md (the fitted model as Rust source, the threshold and the
    /// trade-off), integrity_curve.png, reliability.png.
    #[arg(long, value_name = "DIR", default_value = "calibration")]
    pub out: PathBuf,
    /// The day threshold is the smallest confidence at which at most this percentage of
    /// each reference method's reported day poses is beyond (5 m, 10 deg): counted, and as
    /// expected from their confidences (the mean of 1 - confidence); the night threshold
    /// likewise; the threshold for a query of unknown lighting is the larger.
    #[arg(long, value_name = "PERCENT", default_value_t = 1.0)]
    pub max_wrong: f64,
    /// A method whose reported poses choose the thresholds (repeat for several: each
    /// threshold is then the largest any of them needs). Default: semloc's two modes.
    #[arg(long, default_values_t = ["semloc semantic".to_string(), "semloc plain".to_string()])]
    pub reference: Vec<String>,
    /// Ridge penalty of the fit, `l2 |w|^2` over the weights of the standardized features
    /// and their products (5: chosen on the tuning seeds' out-of-fold confidences).
    #[arg(long, default_value_t = 5.0)]
    pub l2: f64,
    /// The threshold is chosen on out-of-fold confidences: the seeds are dealt into this
    /// many folds, and each fold's estimates are judged by a model fitted on the other
    /// folds, as the localizer's model judges worlds it was not fitted on. 1: in-sample.
    #[arg(long, default_value_t = 2)]
    pub folds: usize,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<ExitCode> {
    let mut rows = Vec::new();
    for path in &args.queries {
        rows.extend(read_rows(path)?);
    }
    // Retrieval alone reports a database image's pose without any evidence to judge it by.
    let rows: Vec<Row> = rows.into_iter().filter(|r| r.method != "retrieval").collect();
    ensure!(!rows.is_empty(), "no localizer records in the given files");
    let semantic: Vec<&Row> = rows.iter().filter(|r| r.semantic).collect();
    let geometric: Vec<&Row> = rows.iter().filter(|r| !r.semantic).collect();
    let model = ConfidenceModel {
        semantic: fit_model(&semantic, args.l2).context("fitting the semantic model")?,
        geometric: fit_model(&geometric, args.l2).context("fitting the geometric model")?,
    };
    let out_of_fold = out_of_fold_confidences(&rows, args.folds, args.l2, &model)?;
    let samples_by = |method: &str, conditions: &[&str], confidence_of: &dyn Fn(usize, &Row) -> f64| -> Vec<Sample> {
        rows.iter()
            .enumerate()
            .filter(|(_, r)| r.method == method && conditions.contains(&r.condition.as_str()))
            .map(|(i, r)| r.sample(confidence_of(i, r)))
            .collect()
    };
    let fitted = |_: usize, r: &Row| row_confidence(&model, r);
    let held_out = |i: usize, _: &Row| out_of_fold[i];
    let samples = |method: &str, conditions: &[&str]| samples_by(method, conditions, &fitted);
    // Both the counted and the expected share must hold: a group with a handful of
    // confident wrong poses (the tuning seeds' nights have four) counts its rate with a
    // large error, while the calibrated confidences give its expectation smoothly.
    let threshold_of = |s: &[Sample]| {
        (0..=100)
            .map(|i| i as f64 / 100.0)
            .find(|&t| {
                let at = integrity::at_threshold(s, t);
                at.wrong_coarse <= args.max_wrong && at.expected_wrong <= args.max_wrong
            })
            .unwrap_or(1.0)
    };
    // Per reference method and lighting: the fitted and the out-of-fold samples, and the
    // threshold the out-of-fold ones need.
    let mut references = Vec::new();
    for method in &args.reference {
        let mut groups = Vec::new();
        for (label, conditions) in [("day", &DAY_CONDITIONS[..]), ("night", &NIGHT_CONDITIONS[..])] {
            let held_out = samples_by(method, conditions, &held_out);
            let needed = threshold_of(&held_out);
            groups.push((label, samples(method, conditions), held_out, needed));
        }
        ensure!(groups.iter().any(|g| !g.1.is_empty()), "no records of the reference method {method:?}");
        references.push((method.as_str(), groups));
    }
    let needed = |group: usize| references.iter().map(|(_, g)| g[group].3).fold(0.0, f64::max);
    let (day_threshold, night_threshold) = (needed(0), needed(1));
    // A query whose lighting the caller does not know must meet both.
    let threshold = day_threshold.max(night_threshold);

    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Confidence model\n\nFitted on {} estimates from {} ({} rows).\n",
        rows.iter().filter(|r| r.has_estimate).count(),
        args.queries.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "),
        rows.len()
    );
    let _ = writeln!(
        md,
        "```rust\npub const DEFAULT_CONFIDENCE: ConfidenceModel = ConfidenceModel {{\n{}{}}};\n```\n",
        model_source("semantic", &model.semantic),
        model_source("geometric", &model.geometric)
    );
    let judged = if args.folds > 1 {
        format!(
            "each estimate judged by the model fitted on the other {} of {} folds of seeds",
            args.folds - 1,
            args.folds
        )
    } else {
        "in-sample".to_string()
    };
    let _ = writeln!(
        md,
        "Default thresholds: the smallest at which at most {} % of the reported poses of each of {} are beyond (5 m, 10 deg), counted and as their confidences expect, {judged}: by day **{day_threshold:.2}**, by night **{night_threshold:.2}**, and for a query of unknown lighting, which must meet both, **{threshold:.2}**.\n",
        args.max_wrong,
        args.reference.iter().map(|m| format!("`{m}`")).collect::<Vec<_>>().join(", "),
    );
    let _ = writeln!(md, "| method | needs by day | needs by night |\n| --- | --- | --- |");
    for (method, groups) in &references {
        let _ = writeln!(md, "| {method} | {:.2} | {:.2} |", groups[0].3, groups[1].3);
    }
    let _ = writeln!(
        md,
        "\n```rust\npub const DEFAULT_MIN_CONFIDENCE: f64 = {threshold:.2};\npub const DEFAULT_DAY_MIN_CONFIDENCE: f64 = {day_threshold:.2};\npub const DEFAULT_NIGHT_MIN_CONFIDENCE: f64 = {night_threshold:.2};\n```\n"
    );
    let mut methods: Vec<String> = Vec::new();
    for r in &rows {
        if !methods.contains(&r.method) {
            methods.push(r.method.clone());
        }
    }
    let _ = writeln!(md, "| method | group | ECE (10 bins) |\n| --- | --- | --- |");
    let mut sets = Vec::new();
    for method in &methods {
        for (label, conditions) in [("day", &DAY_CONDITIONS[..]), ("night", &NIGHT_CONDITIONS[..])] {
            let s = samples(method, conditions);
            let ece = integrity::expected_calibration_error(&integrity::reliability(&s, 10));
            let _ = writeln!(md, "| {method} | {label} | {ece:.3} |");
        }
        let all: Vec<&str> = DAY_CONDITIONS.iter().chain(&NIGHT_CONDITIONS).copied().collect();
        sets.push((method.clone(), samples(method, &all)));
    }
    md.push('\n');
    for (method, groups) in &references {
        for (label, fitted, held_out, _) in groups {
            let mut tables = vec![("fitted model", fitted)];
            if args.folds > 1 {
                tables.push(("out of fold", held_out));
            }
            for (how, s) in tables {
                md.push_str(&integrity::tradeoff_markdown(
                    &format!("{method} ({label}, {how})"),
                    s,
                    &[0.0, 0.5, day_threshold, night_threshold, 0.9],
                ));
                md.push('\n');
            }
        }
    }
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    integrity::write_plots(&args.out, &sets, &[("day", day_threshold), ("night", night_threshold)])?;
    let path = args.out.join("model.md");
    std::fs::write(&path, &md).with_context(|| format!("writing {}", path.display()))?;
    println!("{md}");
    Ok(ExitCode::SUCCESS)
}

/// The confidence `model` gives the row's estimate (0 without one).
fn row_confidence(model: &ConfidenceModel, r: &Row) -> f64 {
    let evidence_model = if r.semantic { &model.semantic } else { &model.geometric };
    if r.has_estimate { evidence_model.probability(&r.features) } else { 0.0 }
}

/// Each row's confidence under the models fitted without its fold: the sorted distinct
/// seeds are dealt round-robin into `folds` folds. With one fold, the confidences of
/// `fitted`, the model fitted on all rows.
fn out_of_fold_confidences(rows: &[Row], folds: usize, l2: f64, fitted: &ConfidenceModel) -> Result<Vec<f64>> {
    ensure!(folds >= 1, "--folds must be at least 1");
    if folds == 1 {
        return Ok(rows.iter().map(|r| row_confidence(fitted, r)).collect());
    }
    let mut seeds: Vec<u64> = rows.iter().map(|r| r.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    ensure!(folds <= seeds.len(), "--folds {folds} needs at least {folds} seeds; the studies hold {}", seeds.len());
    let fold_of = |seed: u64| seeds.binary_search(&seed).unwrap_or(0) % folds;
    let mut out = vec![0.0; rows.len()];
    for fold in 0..folds {
        let train = |semantic: bool| -> Vec<&Row> {
            rows.iter().filter(|r| r.semantic == semantic && fold_of(r.seed) != fold).collect()
        };
        let model = ConfidenceModel {
            semantic: fit_model(&train(true), l2)
                .with_context(|| format!("fitting the semantic model without fold {fold}"))?,
            geometric: fit_model(&train(false), l2)
                .with_context(|| format!("fitting the geometric model without fold {fold}"))?,
        };
        for (dst, r) in out.iter_mut().zip(rows) {
            if fold_of(r.seed) == fold {
                *dst = row_confidence(&model, r);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use semloc::pipeline::integrity::NUM_FEATURES;
    use semloc::rng::SplitMix64;

    /// Estimates whose correctness follows `sigma(2 x0 - 1)`, over seeds 1-4, each mode.
    fn rows() -> Vec<Row> {
        let mut rng = SplitMix64::new(11);
        let mut rows = Vec::new();
        for i in 0..4000 {
            let mut features = [0.0; NUM_FEATURES];
            features[0] = rng.normal();
            let right = rng.next_f64() < 1.0 / (1.0 + (1.0 - 2.0 * features[0]).exp());
            rows.push(Row {
                method: "semloc semantic".into(),
                size: "small".into(),
                seed: 1 + (i / 2 % 4) as u64,
                condition: "dusk".into(),
                has_estimate: true,
                estimate_error: if right { (0.1, 0.5) } else { (80.0, 3.0) },
                confidence: 0.0,
                semantic: i % 2 == 0,
                features,
                mahalanobis: None,
            });
        }
        rows
    }

    #[test]
    fn out_of_fold_confidences_come_from_models_fitted_without_the_rows_seeds() {
        let rows = rows();
        let by_mode = |semantic: bool| rows.iter().filter(|r| r.semantic == semantic).collect::<Vec<_>>();
        let fitted = ConfidenceModel {
            semantic: fit_model(&by_mode(true), 1e-3).unwrap(),
            geometric: fit_model(&by_mode(false), 1e-3).unwrap(),
        };
        // One fold is the fitted model itself, without a second fit.
        let in_sample = out_of_fold_confidences(&rows, 1, 1e-3, &fitted).unwrap();
        for (c, r) in in_sample.iter().zip(&rows) {
            assert_eq!(*c, row_confidence(&fitted, r));
        }
        // Two folds: each row judged by a model of the other seeds, close to the fitted
        // one on this homogeneous data but not the same.
        let held_out = out_of_fold_confidences(&rows, 2, 1e-3, &fitted).unwrap();
        let largest = held_out.iter().zip(&in_sample).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(largest > 0.0 && largest < 0.05, "{largest}");
        let err = out_of_fold_confidences(&rows, 5, 1e-3, &fitted).unwrap_err().to_string();
        assert!(err.contains("--folds 5 needs at least 5 seeds"), "{err}");
    }
}
