//! `map-tools calibrate`: fits the localizer's confidence model on a study's queries and
//! chooses the acceptance threshold (see [`crate::calibrate`]).

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result, ensure};
use semloc::pipeline::PriorOptions;
use semloc::pipeline::integrity::{ConfidenceModel, LogisticModel};
use semloc::rng::SplitMix64;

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
    /// trade-off), integrity_curve.png, reliability.png, and split_test.png with
    /// `--split-test`.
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
    /// A method whose reported poses with a prior choose the prior's threshold
    /// (`DEFAULT_PRIOR_MIN_CONFIDENCE`), on its estimates that agree with their prior, day
    /// and night (repeat for several: the largest any of them needs). Default: semloc's two
    /// modes with GNSS priors and in sequence mode (`map-tools study --priors`).
    #[arg(long, default_values_t = [
        "semloc semantic + gnss".to_string(),
        "semloc plain + gnss".to_string(),
        "semloc semantic sequence".to_string(),
        "semloc plain sequence".to_string(),
    ])]
    pub prior_reference: Vec<String>,
    /// No threshold is chosen below this: a pose that its own confidence calls more likely
    /// wrong than right is not reported, however few such poses there are.
    #[arg(long, value_name = "C", default_value_t = 0.5)]
    pub min_threshold: f64,
    /// Ridge penalty of the fit, `l2 |w|^2` over the weights of the standardized features
    /// and their products (5: chosen on the tuning seeds' out-of-fold confidences).
    #[arg(long, default_value_t = 5.0)]
    pub l2: f64,
    /// The threshold is chosen on out-of-fold confidences: the seeds are dealt into this
    /// many folds, and each fold's estimates are judged by a model fitted on the other
    /// folds, as the localizer's model judges worlds it was not fitted on. 1: in-sample.
    #[arg(long, default_value_t = 2)]
    pub folds: usize,
    /// Each threshold must hold on each `--queries` study's reference poses apart, not only
    /// on all of them together: with one study per kind of world (`map-tools study
    /// --descriptor-model`), a threshold that holds on their mix can still fail on one kind.
    #[arg(long)]
    pub per_study: bool,
    /// Also test the rule on seeds it did not see: this many random splits, each choosing
    /// the thresholds on two thirds of the seeds (as above) and reporting the share of
    /// wrong reported poses on the other third (model.md's "Split test"). 0: none.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub split_test: usize,
    /// The held-back share of wrong reported poses a split must stay within (percent;
    /// the integrity target's 1 %): the split test counts the splits beyond it.
    #[arg(long, value_name = "PERCENT", default_value_t = 1.0)]
    pub split_limit: f64,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<ExitCode> {
    ensure!((0.0..=1.0).contains(&args.min_threshold), "--min-threshold {}: must be in [0, 1]", args.min_threshold);
    let mut rows = Vec::new();
    for (study, path) in args.queries.iter().enumerate() {
        rows.extend(read_rows(path)?.into_iter().map(|r| Row { study, ..r }));
    }
    // Retrieval alone reports a database image's pose without any evidence to judge it by.
    let rows: Vec<Row> = rows.into_iter().filter(|r| r.method != "retrieval").collect();
    ensure!(!rows.is_empty(), "no localizer records in the given files");
    let model = fit_models(&rows.iter().collect::<Vec<_>>(), args.l2, "")?;
    let out_of_fold = out_of_fold_confidences(&rows, args.folds, args.l2, &model)?;
    let judged = Judged { rows: &rows, model: &model, out_of_fold: &out_of_fold, args: &args };
    let references = judged.references()?;
    let (day_threshold, night_threshold) = needs(&references);
    // A query whose lighting the caller does not know must meet both.
    let threshold = day_threshold.max(night_threshold);
    // The prior's threshold judges the poses that agree with their prior, day and night;
    // the override threshold those of the fallback that disagree with it (a GNSS outlier).
    let gate_sigmas = PriorOptions::default().gate_sigmas;
    let prior_groups = |agreeing: bool| -> Vec<(String, Vec<Group>)> {
        let studies = studies(&args);
        args.prior_reference
            .iter()
            .flat_map(|method| studies.iter().map(move |&study| (method, study)))
            .map(|(method, study)| {
                let keep = |r: &Row| r.prior && r.agrees_with_prior(gate_sigmas) == agreeing && in_study(study, r);
                (reference_name(&args, method, study), judged.groups(method, &keep))
            })
            .filter(|(_, groups)| groups.iter().any(|g| !g.1.is_empty()))
            .collect()
    };
    let (prior_references, override_references) = (prior_groups(true), prior_groups(false));
    let largest = |references: &[(String, Vec<Group>)]| {
        (!references.is_empty()).then(|| references.iter().flat_map(|(_, g)| g.iter().map(|g| g.3)).fold(0.0, f64::max))
    };
    let (prior_threshold, override_threshold) = (largest(&prior_references), largest(&override_references));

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
        "```rust\npub const DEFAULT_CONFIDENCE: ConfidenceModel = ConfidenceModel {{\n{}{}{}{}}};\n```\n",
        model_source("semantic", &model.semantic),
        model_source("geometric", &model.geometric),
        model_source("semantic_with_prior", &model.semantic_with_prior),
        model_source("geometric_with_prior", &model.geometric_with_prior)
    );
    let how_judged = if args.folds > 1 {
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
        "Default thresholds: the smallest, from {:.2} on, at which at most {} % of the reported poses of each of {} are beyond (5 m, 10 deg), counted and as their confidences expect, {how_judged}: by day **{day_threshold:.2}**, by night **{night_threshold:.2}**, and for a query of unknown lighting, which must meet both, **{threshold:.2}**.\n",
        args.min_threshold,
        args.max_wrong,
        references.iter().map(|(m, _)| format!("`{m}`")).collect::<Vec<_>>().join(", "),
    );
    let _ = writeln!(md, "| method | needs by day | needs by night |\n| --- | --- | --- |");
    for (method, groups) in &references {
        let _ = writeln!(md, "| {method} | {:.2} | {:.2} |", groups[0].3, groups[1].3);
    }
    let _ = writeln!(
        md,
        "\n```rust\npub const DEFAULT_MIN_CONFIDENCE: f64 = {threshold:.2};\npub const DEFAULT_DAY_MIN_CONFIDENCE: f64 = {day_threshold:.2};\npub const DEFAULT_NIGHT_MIN_CONFIDENCE: f64 = {night_threshold:.2};\n```\n"
    );
    match prior_threshold {
        Some(t) => {
            let _ = writeln!(
                md,
                "The prior's threshold: the smallest, from {:.2} on, at which the same holds for the estimates of each of {} that agree with their prior, day and night: **{t:.2}**.\n",
                args.min_threshold,
                prior_references.iter().map(|(m, _)| format!("`{m}`")).collect::<Vec<_>>().join(", "),
            );
            let _ = writeln!(
                md,
                "| method, pose agreeing with its prior | needs by day | needs by night |\n| --- | --- | --- |"
            );
            for (method, groups) in &prior_references {
                let _ = writeln!(md, "| {method} | {:.2} | {:.2} |", groups[0].3, groups[1].3);
            }
            let _ = writeln!(md, "\n```rust\npub const DEFAULT_PRIOR_MIN_CONFIDENCE: f64 = {t:.2};\n```\n");
            // Shown, not chosen: the fallback's few disagreeing night poses cannot place a
            // threshold by this rule (it asks for none or one wrong among a hundred).
            let _ = writeln!(
                md,
                "A pose that disagrees with its prior is reported only after the fallback to global retrieval, from `PriorOptions::override_confidence` on (default {:.2}, not chosen here). The same rule would need **{:.2}**:\n",
                PriorOptions::default().override_confidence,
                override_threshold.unwrap_or(1.0),
            );
            let _ = writeln!(
                md,
                "| method, pose disagreeing with its prior | needs by day | needs by night |\n| --- | --- | --- |"
            );
            for (method, groups) in &override_references {
                let _ = writeln!(md, "| {method} | {:.2} | {:.2} |", groups[0].3, groups[1].3);
            }
            md.push('\n');
        }
        None => {
            let _ = writeln!(
                md,
                "No estimates of {} with a prior: the prior's threshold is not chosen (`map-tools study --priors` writes them).\n",
                args.prior_reference.iter().map(|m| format!("`{m}`")).collect::<Vec<_>>().join(", "),
            );
        }
    }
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
            let s = judged.samples(method, conditions, &|_| true, &judged.fitted());
            let ece = integrity::expected_calibration_error(&integrity::reliability(&s, 10));
            let _ = writeln!(md, "| {method} | {label} | {ece:.3} |");
        }
        let all: Vec<&str> = DAY_CONDITIONS.iter().chain(&NIGHT_CONDITIONS).copied().collect();
        sets.push((method.clone(), judged.samples(method, &all, &|_| true, &judged.fitted())));
    }
    md.push('\n');
    let agreeing = prior_references.iter().map(|(m, g)| (format!("{m}, agreeing with its prior"), g));
    let disagreeing = override_references.iter().map(|(m, g)| (format!("{m}, disagreeing with its prior"), g));
    for (method, groups) in references.iter().map(|(m, g)| (m.clone(), g)).chain(agreeing).chain(disagreeing) {
        for (label, fitted, held_out, _) in groups {
            let mut tables = vec![("fitted model", fitted)];
            if args.folds > 1 {
                tables.push(("out of fold", held_out));
            }
            for (how, s) in tables {
                md.push_str(&integrity::tradeoff_markdown(
                    &format!("{method} ({label}, {how})"),
                    s,
                    &[0.0, prior_threshold.unwrap_or(0.5), day_threshold, night_threshold, 0.9],
                ));
                md.push('\n');
            }
        }
    }
    let split = if args.split_test > 0 { Some(split_test(&rows, &args)?) } else { None };
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    if let Some((split_md, bars)) = split {
        md.push_str(&split_md);
        let title =
            format!("Split test: held-back wrong share, % (worst reference); orange above {} %", args.split_limit);
        crate::plot::bar_chart_png(args.out.join("split_test.png"), &title, &bars)?;
    }
    integrity::write_plots(&args.out, &sets, &[("day", day_threshold), ("night", night_threshold)])?;
    let path = args.out.join("model.md");
    std::fs::write(&path, &md).with_context(|| format!("writing {}", path.display()))?;
    println!("{md}");
    Ok(ExitCode::SUCCESS)
}

/// A lighting's fitted and out-of-fold samples of one reference method, and the threshold
/// the out-of-fold ones need.
type Group = (&'static str, Vec<Sample>, Vec<Sample>, f64);

/// Rows with their confidences: from the fitted model and out of fold.
struct Judged<'a> {
    rows: &'a [Row],
    model: &'a ConfidenceModel,
    out_of_fold: &'a [f64],
    args: &'a Args,
}

impl Judged<'_> {
    /// The samples of `method` in `conditions` whose rows `keep` accepts, each with its
    /// confidence from `confidence_of` (given the row's index).
    fn samples(
        &self,
        method: &str,
        conditions: &[&str],
        keep: &dyn Fn(&Row) -> bool,
        confidence_of: &dyn Fn(usize, &Row) -> f64,
    ) -> Vec<Sample> {
        self.rows
            .iter()
            .enumerate()
            .filter(|(_, r)| r.method == method && conditions.contains(&r.condition.as_str()) && keep(r))
            .map(|(i, r)| r.sample(confidence_of(i, r)))
            .collect()
    }

    /// A row's confidence under the fitted model (for [`Self::samples`]).
    fn fitted(&self) -> impl Fn(usize, &Row) -> f64 + '_ {
        |_, r| row_confidence(self.model, r)
    }

    /// Per lighting, the fitted and the out-of-fold samples of `method`'s rows that `keep`
    /// accepts, and the threshold the out-of-fold ones need.
    fn groups(&self, method: &str, keep: &dyn Fn(&Row) -> bool) -> Vec<Group> {
        let held_out = |i: usize, _: &Row| self.out_of_fold[i];
        [("day", &DAY_CONDITIONS[..]), ("night", &NIGHT_CONDITIONS[..])]
            .into_iter()
            .map(|(label, conditions)| {
                let out_of_fold = self.samples(method, conditions, keep, &held_out);
                let needed = threshold_of(&out_of_fold, self.args);
                (label, self.samples(method, conditions, keep, &self.fitted()), out_of_fold, needed)
            })
            .collect()
    }

    /// The groups of every reference method, on all studies together or each apart.
    fn references(&self) -> Result<Vec<(String, Vec<Group>)>> {
        let mut references = Vec::new();
        for method in &self.args.reference {
            for study in studies(self.args) {
                let groups = self.groups(method, &|r| in_study(study, r));
                let name = reference_name(self.args, method, study);
                ensure!(groups.iter().any(|g| !g.1.is_empty()), "no records of the reference method {name:?}");
                references.push((name, groups));
            }
        }
        Ok(references)
    }
}

/// The rule's threshold for `samples`: the smallest confidence, from `--min-threshold` on
/// in steps of 0.01, at which at most `--max-wrong` percent of the reported poses are
/// beyond (5 m, 10 deg). Both the counted and the expected share must hold: a group with a
/// handful of confident wrong poses (the tuning seeds' nights have four) counts its rate
/// with a large error, while the calibrated confidences give its expectation smoothly.
fn threshold_of(samples: &[Sample], args: &Args) -> f64 {
    (0..=100)
        .map(|i| i as f64 / 100.0)
        .filter(|&t| t >= args.min_threshold)
        .find(|&t| {
            let at = integrity::at_threshold(samples, t);
            at.wrong_coarse <= args.max_wrong && at.expected_wrong <= args.max_wrong
        })
        .unwrap_or(1.0)
}

/// The day and night thresholds: the largest any reference needs.
fn needs(references: &[(String, Vec<Group>)]) -> (f64, f64) {
    let needed = |group: usize| references.iter().map(|(_, g)| g[group].3).fold(0.0, f64::max);
    (needed(0), needed(1))
}

/// The sets of rows a threshold must hold on: all studies together, or each apart.
fn studies(args: &Args) -> Vec<Option<usize>> {
    if args.per_study { (0..args.queries.len()).map(Some).collect() } else { vec![None] }
}

fn in_study(study: Option<usize>, r: &Row) -> bool {
    study.is_none_or(|s| r.study == s)
}

fn reference_name(args: &Args, method: &str, study: Option<usize>) -> String {
    match study {
        Some(s) => format!("{method} ({})", args.queries[s].display()),
        None => method.to_string(),
    }
}

/// The random stream of the split test's splits (split `i` is stream `i`).
const SPLIT_SEED: u64 = 0x5EED_5917;

/// One bar of `split_test.png`: its label, the held-back share (percent) and whether it
/// is beyond `--split-limit`.
type SplitBar = (String, f64, bool);

/// `--split-test`: how often the rule's thresholds, chosen on two thirds of the seeds,
/// hold on the other third, judged by the model fitted on the two thirds, as the
/// defaults meet worlds they were not chosen on. Markdown (one row per split and a
/// summary) and the bars of its picture (per split and lighting).
fn split_test(rows: &[Row], args: &Args) -> Result<(String, Vec<SplitBar>)> {
    let mut seeds: Vec<u64> = rows.iter().map(|r| r.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    ensure!(seeds.len() >= 3, "--split-test needs at least 3 seeds; the studies hold {}", seeds.len());
    let held_count = seeds.len().div_ceil(3);
    let mut md = format!(
        "## Split test\n\n{} random splits of the {} seeds: the rule above chooses the thresholds on {} of them, and the model fitted on those judges the other {}. Each lighting's cell gives the largest share of the held-back seeds' reported poses beyond (5 m, 10 deg) at the chosen threshold over the references, its count, and which reference it is.\n\n| split | held-back seeds | day threshold | day, held back | night threshold | night, held back |\n| --- | --- | --- | --- | --- | --- |\n",
        args.split_test,
        seeds.len(),
        seeds.len() - held_count,
        held_count
    );
    let mut above = [0usize; 2];
    let mut bars = Vec::new();
    for split in 0..args.split_test {
        let mut rng = SplitMix64::for_stream(SPLIT_SEED, split as u64);
        let mut order = seeds.clone();
        rng.shuffle(&mut order);
        let mut held = order[..held_count].to_vec();
        held.sort_unstable();
        let (test, calibration): (Vec<Row>, Vec<Row>) = rows.iter().cloned().partition(|r| held.contains(&r.seed));
        let what = format!(" (split {split})");
        let model = fit_models(&calibration.iter().collect::<Vec<_>>(), args.l2, &what)?;
        let out_of_fold = out_of_fold_confidences(&calibration, args.folds, args.l2, &model)?;
        let chosen = Judged { rows: &calibration, model: &model, out_of_fold: &out_of_fold, args }.references()?;
        let (day, night) = needs(&chosen);
        // The held-back rows are judged by the fitted model alone.
        let fitted: Vec<f64> = test.iter().map(|r| row_confidence(&model, r)).collect();
        let held_back = Judged { rows: &test, model: &model, out_of_fold: &fitted, args }.references()?;
        let mut cells = Vec::new();
        for (group, lighting, threshold) in [(0, "day", day), (1, "night", night)] {
            let worst = held_back
                .iter()
                .map(|(name, groups)| (name, integrity::at_threshold(&groups[group].1, threshold)))
                .max_by(|a, b| a.1.wrong_coarse.total_cmp(&b.1.wrong_coarse));
            let Some((name, at)) = worst else { continue };
            let beyond = at.wrong_coarse > args.split_limit;
            above[group] += usize::from(beyond);
            bars.push((format!("split {split}, {lighting} (threshold {threshold:.2})"), at.wrong_coarse, beyond));
            if at.reported == 0 {
                cells.push(format!("{threshold:.2} | none reported"));
                continue;
            }
            let wrong = (at.wrong_coarse * at.reported as f64 / 100.0).round();
            cells.push(format!("{threshold:.2} | {:.2} % ({wrong} of {}), {name}", at.wrong_coarse, at.reported));
        }
        let held: Vec<String> = held.iter().map(u64::to_string).collect();
        let _ = writeln!(md, "| {split} | {} | {} |", held.join(", "), cells.join(" | "));
    }
    let _ = writeln!(
        md,
        "\nThe held-back share exceeds {} % in {} of {} splits by day and in {} at night.\n",
        args.split_limit, above[0], args.split_test, above[1]
    );
    Ok((md, bars))
}

/// The confidence `model` gives the row's estimate (0 without one).
fn row_confidence(model: &ConfidenceModel, r: &Row) -> f64 {
    if r.has_estimate { model.model(r.semantic, r.prior).probability(&r.features) } else { 0.0 }
}

/// The four models, each fitted on its rows (`what` names the rows in errors). Without
/// rows with a prior, the models with a prior are those without.
fn fit_models(rows: &[&Row], l2: f64, what: &str) -> Result<ConfidenceModel> {
    let group = |semantic: bool, prior: bool| -> Vec<&Row> {
        rows.iter().copied().filter(|r| r.semantic == semantic && r.prior == prior).collect()
    };
    let fit = |semantic: bool, prior: bool| -> Result<LogisticModel> {
        let name =
            format!("{}{}", if semantic { "semantic" } else { "geometric" }, if prior { " with a prior" } else { "" });
        fit_model(&group(semantic, prior), l2).with_context(|| format!("fitting the {name} model{what}"))
    };
    let with_prior = |semantic: bool, without: LogisticModel| -> Result<LogisticModel> {
        if group(semantic, true).iter().any(|r| r.has_estimate) { fit(semantic, true) } else { Ok(without) }
    };
    let (semantic, geometric) = (fit(true, false)?, fit(false, false)?);
    Ok(ConfidenceModel {
        semantic_with_prior: with_prior(true, semantic)?,
        geometric_with_prior: with_prior(false, geometric)?,
        semantic,
        geometric,
    })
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
        let train: Vec<&Row> = rows.iter().filter(|r| fold_of(r.seed) != fold).collect();
        let model = fit_models(&train, l2, &format!(" without fold {fold}"))?;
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
    use semloc::pipeline::integrity::{FEATURE_NAMES, NUM_FEATURES, PRIOR_DISTANCE_FEATURE};
    use semloc::rng::SplitMix64;

    /// Estimates whose correctness follows `sigma(2 x0 - 1)` without a prior and
    /// `sigma(2 x0 + 2)` with one (a third of them), over seeds 1-4, each mode.
    fn rows() -> Vec<Row> {
        let mut rng = SplitMix64::new(11);
        let mut rows = Vec::new();
        for i in 0..12_000 {
            let mut features = [0.0; NUM_FEATURES];
            features[0] = rng.normal();
            let prior = i % 3 == 2;
            features[PRIOR_DISTANCE_FEATURE] = if prior { 1.0 + rng.next_f64() } else { 0.0 };
            let offset = if prior { 2.0 } else { -1.0 };
            let right = rng.next_f64() < 1.0 / (1.0 + (-offset - 2.0 * features[0]).exp());
            rows.push(Row {
                method: "semloc semantic".into(),
                size: "small".into(),
                seed: 1 + (i / 2 % 4) as u64,
                condition: "dusk".into(),
                has_estimate: true,
                estimate_error: if right { (0.1, 0.5) } else { (80.0, 3.0) },
                confidence: 0.0,
                semantic: i % 2 == 0,
                prior,
                features,
                mahalanobis: None,
                study: 0,
            });
        }
        rows
    }

    #[test]
    fn out_of_fold_confidences_come_from_models_fitted_without_the_rows_seeds() {
        let rows = rows();
        let fitted = fit_models(&rows.iter().collect::<Vec<_>>(), 1e-3, "").unwrap();
        // One fold is the fitted model itself, without a second fit.
        let in_sample = out_of_fold_confidences(&rows, 1, 1e-3, &fitted).unwrap();
        for (c, r) in in_sample.iter().zip(&rows) {
            assert_eq!(*c, row_confidence(&fitted, r));
        }
        // Two folds: each row judged by a model of the other seeds, close to the fitted
        // one on this homogeneous data but not the same.
        let held_out = out_of_fold_confidences(&rows, 2, 1e-3, &fitted).unwrap();
        let largest = held_out.iter().zip(&in_sample).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(largest > 0.0 && largest < 0.1, "{largest}");
        let err = out_of_fold_confidences(&rows, 5, 1e-3, &fitted).unwrap_err().to_string();
        assert!(err.contains("--folds 5 needs at least 5 seeds"), "{err}");
    }

    /// A study's queries.csv in which an estimate is right with probability
    /// `(1 - aliased) sigma(4 (log_inliers - 2))`, log_inliers uniform in [1, 7], for both
    /// of semloc's modes, by day and at night, over seeds 1-4.
    fn write_study(path: &std::path::Path, aliased: f64, rng: &mut SplitMix64) {
        let mut csv = format!(
            "size,seed,method,condition,status,estimate_position_error_m,estimate_rotation_error_deg,confidence,semantic,prior,mahalanobis,{}\n",
            FEATURE_NAMES.join(",")
        );
        for i in 0..1600 {
            let (method, semantic) = if i % 2 == 0 { ("semloc semantic", 1) } else { ("semloc plain", 0) };
            let condition = if i / 2 % 2 == 0 { "dusk" } else { "night" };
            let x = 1.0 + 6.0 * rng.next_f64();
            let right = rng.next_f64() < (1.0 - aliased) / (1.0 + (-4.0 * (x - 2.0)).exp());
            let error = if right { "0.1,0.5" } else { "80,3" };
            let mut features = [0.0; NUM_FEATURES];
            features[0] = x;
            let features = features.map(|f| f.to_string()).join(",");
            let seed = 1 + i / 4 % 4;
            csv += &format!("small,{seed},{method},{condition},localized,{error},0,{semantic},0,,{features}\n");
        }
        std::fs::write(path, csv).unwrap();
    }

    /// The command's defaults for semloc's two modes without priors, on `queries`.
    fn test_args(queries: Vec<PathBuf>, out: PathBuf, max_wrong: f64) -> Args {
        Args {
            queries,
            out,
            max_wrong,
            reference: vec!["semloc semantic".into(), "semloc plain".into()],
            prior_reference: vec![],
            min_threshold: 0.5,
            l2: 5.0,
            folds: 2,
            per_study: false,
            split_test: 0,
            split_limit: 1.0,
        }
    }

    /// The thresholds `calibrate` chose, from its model.md: (day, night).
    fn chosen_thresholds(out: &std::path::Path) -> (f64, f64) {
        let md = std::fs::read_to_string(out.join("model.md")).unwrap();
        let constant = |name: &str| -> f64 {
            let line = md.lines().find(|l| l.starts_with(&format!("pub const {name}: f64 = "))).unwrap();
            line.rsplit(' ').next().unwrap().trim_end_matches(';').parse().unwrap()
        };
        (constant("DEFAULT_DAY_MIN_CONFIDENCE"), constant("DEFAULT_NIGHT_MIN_CONFIDENCE"))
    }

    #[test]
    fn per_study_thresholds_hold_on_each_study_not_only_on_their_mix() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = SplitMix64::new(5);
        // In study b, 3 % of the estimates are wrong whatever their evidence (an aliased
        // place its features do not show); in study a none are.
        let (a, b) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
        write_study(&a, 0.0, &mut rng);
        write_study(&b, 0.03, &mut rng);
        let calibrate = |out: &str, per_study: bool| {
            let args = Args { per_study, ..test_args(vec![a.clone(), b.clone()], dir.path().join(out), 5.0) };
            run(args).unwrap();
            chosen_thresholds(&dir.path().join(out))
        };
        let (mixed, apart) = (calibrate("mixed", false), calibrate("apart", true));
        assert!(apart.0 > mixed.0 && apart.1 > mixed.1, "per study {apart:?}, mixed {mixed:?}");
        // Each study's needs are listed under its own name.
        let md = std::fs::read_to_string(dir.path().join("apart/model.md")).unwrap();
        for path in [&a, &b] {
            assert!(md.contains(&format!("| semloc plain ({}) |", path.display())), "{md}");
        }
    }

    #[test]
    fn queries_with_a_prior_get_their_own_models() {
        let rows = rows();
        let all: Vec<&Row> = rows.iter().collect();
        let model = fit_models(&all, 1e-3, "").unwrap();
        // At x0 = 0: sigma(-1) without a prior, sigma(2) with one, in either mode.
        let mut features = [0.0; NUM_FEATURES];
        for semantic in [true, false] {
            let without = model.model(semantic, false).probability(&features);
            assert!((without - 0.269).abs() < 0.04, "{without}");
            features[PRIOR_DISTANCE_FEATURE] = 1.5;
            let with = model.model(semantic, true).probability(&features);
            assert!((with - 0.881).abs() < 0.04, "{with}");
            features[PRIOR_DISTANCE_FEATURE] = 0.0;
        }
        // Without rows with a prior, the models with a prior are those without.
        let no_prior: Vec<&Row> = rows.iter().filter(|r| !r.prior).collect();
        let model = fit_models(&no_prior, 1e-3, "").unwrap();
        assert_eq!(model.semantic_with_prior, model.semantic);
        assert_eq!(model.geometric_with_prior, model.geometric);
    }

    #[test]
    fn each_split_chooses_the_thresholds_the_rule_gives_on_its_calibration_seeds_alone() {
        let dir = tempfile::tempdir().unwrap();
        let mut rng = SplitMix64::new(9);
        let all = dir.path().join("all.csv");
        write_study(&all, 0.0, &mut rng);
        let args = |queries: PathBuf, out: &str, split_test: usize| Args {
            split_test,
            ..test_args(vec![queries], dir.path().join(out), 2.0)
        };
        run(args(all.clone(), "split", 3)).unwrap();
        let md = std::fs::read_to_string(dir.path().join("split/model.md")).unwrap();
        let table: Vec<&str> = md.lines().skip_while(|l| !l.starts_with("| split |")).skip(2).take(3).collect();
        assert_eq!(table.len(), 3, "{md}");
        let csv = std::fs::read_to_string(&all).unwrap();
        for line in table {
            let cells: Vec<&str> = line.split(" | ").collect();
            // Four seeds: two held back, two to choose on (one per fold).
            let held: Vec<u64> = cells[1].split(", ").map(|s| s.parse().unwrap()).collect();
            assert_eq!(held.len(), 2, "{line}");
            let kept: String = csv
                .lines()
                .enumerate()
                .filter(|(i, l)| *i == 0 || !held.contains(&l.split(',').nth(1).unwrap().parse().unwrap()))
                .map(|(_, l)| format!("{l}\n"))
                .collect();
            let path = dir.path().join("calibration.csv");
            std::fs::write(&path, kept).unwrap();
            run(args(path, "calibration", 0)).unwrap();
            let (day, night) = chosen_thresholds(&dir.path().join("calibration"));
            assert_eq!(cells[2].parse::<f64>().unwrap(), day, "{line}");
            assert_eq!(cells[4].parse::<f64>().unwrap(), night, "{line}");
            // The held-back seeds' poses at those thresholds, judged by the split's model.
            for cell in [cells[3], cells[5]] {
                let reported: usize = cell.split(" of ").nth(1).unwrap().split(')').next().unwrap().parse().unwrap();
                assert!(reported > 20, "{line}");
            }
        }
        assert!(md.contains(" of 3 splits by day"), "{md}");
        assert!(dir.path().join("split/split_test.png").is_file());
        // Two seeds cannot be split into thirds.
        let two: String = csv
            .lines()
            .enumerate()
            .filter(|(i, l)| *i == 0 || l.split(',').nth(1).unwrap().parse::<u64>().unwrap() <= 2)
            .map(|(_, l)| format!("{l}\n"))
            .collect();
        let path = dir.path().join("two.csv");
        std::fs::write(&path, two).unwrap();
        let err = run(args(path, "two", 2)).unwrap_err().to_string();
        assert!(err.contains("--split-test needs at least 3 seeds; the studies hold 2"), "{err}");
    }
}
