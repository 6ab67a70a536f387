//! The study's tables: recall per method and condition over seeds (mean, min, max), the
//! cells where a semantic method falls below its plain twin, where each method fails, and
//! how often a reported pose is wrong.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};

use super::{Outcome, QueryRecord};
use crate::eval::integrity::{self, Sample};
use crate::eval::{ALL_DAY, ALL_NIGHT, DAY_CONDITIONS, NIGHT_CONDITIONS, THRESHOLDS};
use crate::synth::Size;

/// The columns of a table: the conditions in the benchmark's order, then the aggregates.
pub fn columns(records: &[QueryRecord]) -> Vec<String> {
    let present = |c: &str| records.iter().any(|r| r.condition == c);
    let mut columns: Vec<String> =
        DAY_CONDITIONS.iter().chain(&NIGHT_CONDITIONS).filter(|c| present(c)).map(|c| c.to_string()).collect();
    if DAY_CONDITIONS.iter().any(|c| present(c)) {
        columns.push(ALL_DAY.to_string());
    }
    if NIGHT_CONDITIONS.iter().any(|c| present(c)) {
        columns.push(ALL_NIGHT.to_string());
    }
    columns
}

/// Whether a record counts in `column`.
pub fn in_column(record: &QueryRecord, column: &str) -> bool {
    match column {
        ALL_DAY => DAY_CONDITIONS.contains(&record.condition.as_str()),
        ALL_NIGHT => NIGHT_CONDITIONS.contains(&record.condition.as_str()),
        c => record.condition == c,
    }
}

/// Which error a recall counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Counted {
    /// The reported poses (at the localizer's confidence threshold).
    Reported,
    /// Every estimate, reported or not (the benchmark's Table 1 counts every pose a
    /// method gives).
    Estimates,
}

impl Counted {
    fn error(self, r: &QueryRecord) -> (f64, f64) {
        match self {
            Counted::Reported => r.error,
            Counted::Estimates => r.estimate_error,
        }
    }
}

/// The percentages of `records` within each threshold, and how many there are.
pub fn recall(records: &[&QueryRecord], counted: Counted) -> ([f64; 3], usize) {
    let n = records.len();
    let mut out = [0.0; 3];
    for (value, t) in out.iter_mut().zip(&THRESHOLDS) {
        let within = records
            .iter()
            .filter(|r| {
                let e = counted.error(r);
                t.accepts(e.0, e.1)
            })
            .count();
        *value = if n == 0 { 0.0 } else { 100.0 * within as f64 / n as f64 };
    }
    (out, n)
}

/// One table cell over seeds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OverSeeds {
    /// Mean of the seeds' percentages.
    pub mean: f64,
    /// Smallest.
    pub min: f64,
    /// Largest.
    pub max: f64,
}

/// Percentages per (method, size, column, seed) and threshold.
pub type PerSeed = BTreeMap<(String, String, String, u64), ([f64; 3], usize)>;

/// The recall of every (method, size, column, seed).
pub fn per_seed(records: &[QueryRecord], counted: Counted) -> PerSeed {
    let mut groups: BTreeMap<(String, String, u64), Vec<&QueryRecord>> = BTreeMap::new();
    for r in records {
        groups.entry((r.method.clone(), size_name(r.size), r.seed)).or_default().push(r);
    }
    let columns = columns(records);
    let mut out = PerSeed::new();
    for ((method, size, seed), group) in &groups {
        for column in &columns {
            let members: Vec<&QueryRecord> = group.iter().copied().filter(|r| in_column(r, column)).collect();
            if !members.is_empty() {
                out.insert((method.clone(), size.clone(), column.clone(), *seed), recall(&members, counted));
            }
        }
    }
    out
}

/// Mean, min and max over seeds of one (method, size, column) at each threshold.
pub fn over_seeds(per_seed: &PerSeed, method: &str, size: &str, column: &str) -> Option<[OverSeeds; 3]> {
    let values: Vec<&[f64; 3]> = per_seed
        .iter()
        .filter(|((m, s, c, _), _)| m == method && s == size && c == column)
        .map(|(_, (v, _))| v)
        .collect();
    if values.is_empty() {
        return None;
    }
    let mut out = [OverSeeds::default(); 3];
    for (i, cell) in out.iter_mut().enumerate() {
        let xs = values.iter().map(|v| v[i]);
        cell.mean = xs.clone().sum::<f64>() / values.len() as f64;
        cell.min = xs.clone().fold(f64::INFINITY, f64::min);
        cell.max = xs.fold(f64::NEG_INFINITY, f64::max);
    }
    Some(out)
}

/// A (seed, condition, threshold) cell where `worse` is below `better`.
#[derive(Clone, Debug, PartialEq)]
pub struct BelowCell {
    /// World size.
    pub size: String,
    /// Seed.
    pub seed: u64,
    /// Condition.
    pub condition: String,
    /// Index into [`THRESHOLDS`].
    pub threshold: usize,
    /// Queries fewer.
    pub queries: i64,
}

/// The (seed, condition, threshold) cells, conditions only, where `semantic` localizes
/// fewer queries than `plain`.
pub fn below(per_seed: &PerSeed, semantic: &str, plain: &str) -> Vec<BelowCell> {
    let mut out = Vec::new();
    for ((method, size, column, seed), (values, n)) in per_seed {
        if method != semantic || column == ALL_DAY || column == ALL_NIGHT {
            continue;
        }
        let Some((other, _)) = per_seed.get(&(plain.to_string(), size.clone(), column.clone(), *seed)) else {
            continue;
        };
        for t in 0..3 {
            let queries = ((other[t] - values[t]) * *n as f64 / 100.0).round() as i64;
            if queries > 0 {
                out.push(BelowCell {
                    size: size.clone(),
                    seed: *seed,
                    condition: column.clone(),
                    threshold: t,
                    queries,
                });
            }
        }
    }
    out
}

/// The size's name as tables spell it.
pub fn size_name(size: Size) -> String {
    format!("{size:?}").to_lowercase()
}

fn methods_in_order(records: &[QueryRecord]) -> Vec<String> {
    let mut methods: Vec<String> = Vec::new();
    for r in records {
        if !methods.contains(&r.method) {
            methods.push(r.method.clone());
        }
    }
    methods
}

fn sizes_in_order(records: &[QueryRecord]) -> Vec<String> {
    let mut sizes: Vec<String> = Vec::new();
    for r in records {
        let s = size_name(r.size);
        if !sizes.contains(&s) {
            sizes.push(s);
        }
    }
    sizes
}

/// The recall table in Markdown: per size, one row per method, one column per condition;
/// each cell the mean over seeds at the three thresholds, with the range over seeds below.
pub fn recall_markdown(records: &[QueryRecord], counted: Counted) -> String {
    let per_seed = per_seed(records, counted);
    let columns = columns(records);
    let mut md = String::new();
    for size in sizes_in_order(records) {
        let seeds: Vec<u64> = {
            let mut s: Vec<u64> = records.iter().filter(|r| size_name(r.size) == size).map(|r| r.seed).collect();
            s.sort_unstable();
            s.dedup();
            s
        };
        let _ = writeln!(
            md,
            "**{size} world, seeds {}** ({} seeds): % of queries within (0.25 m, 2 deg) / (0.5 m, 5 deg) / (5 m, 10 deg), mean over seeds [min-max at (5 m, 10 deg)]\n",
            seed_ranges(&seeds),
            seeds.len()
        );
        let _ = writeln!(md, "| method | {} |", columns.join(" | "));
        let _ = writeln!(md, "| --- |{}", " --- |".repeat(columns.len()));
        for method in methods_in_order(records) {
            let cells: Vec<String> = columns
                .iter()
                .map(|c| match over_seeds(&per_seed, &method, &size, c) {
                    Some(v) => {
                        format!("{:.1}/{:.1}/{:.1} [{:.0}-{:.0}]", v[0].mean, v[1].mean, v[2].mean, v[2].min, v[2].max)
                    }
                    None => "-".to_string(),
                })
                .collect();
            let _ = writeln!(md, "| {method} | {} |", cells.join(" | "));
        }
        md.push('\n');
    }
    md
}

/// `1-6,9` from sorted seeds.
pub fn seed_ranges(seeds: &[u64]) -> String {
    let mut parts = Vec::new();
    let mut i = 0;
    while i < seeds.len() {
        let start = seeds[i];
        while i + 1 < seeds.len() && seeds[i + 1] == seeds[i] + 1 {
            i += 1;
        }
        parts.push(if seeds[i] == start { start.to_string() } else { format!("{start}-{}", seeds[i]) });
        i += 1;
    }
    parts.join(",")
}

/// The cells where each semantic method falls below its plain twin, in Markdown.
pub fn below_markdown(records: &[QueryRecord], pairs: &[(&str, &str)], counted: Counted) -> String {
    let per_seed = per_seed(records, counted);
    let mut md = String::new();
    let cells_total: usize = per_seed
        .keys()
        .filter(|(m, _, c, _)| Some(m.as_str()) == pairs.first().map(|p| p.0) && c != ALL_DAY && c != ALL_NIGHT)
        .count()
        * 3;
    for (semantic, plain) in pairs {
        let cells = below(&per_seed, semantic, plain);
        let more_than_one = cells.iter().filter(|c| c.queries > 1).count();
        let _ = writeln!(
            md,
            "- {semantic} below {plain}: {} of {cells_total} (seed, condition, threshold) cells, {more_than_one} of them by more than one query",
            cells.len()
        );
        for c in cells.iter().filter(|c| c.queries > 1) {
            let _ = writeln!(
                md,
                "  - {} seed {}, {} at {}: {} queries",
                c.size, c.seed, c.condition, THRESHOLDS[c.threshold].key, c.queries
            );
        }
    }
    md
}

/// Where each method's queries end (see [`Outcome`]), by day and night, summed over seeds.
pub fn outcomes_markdown(records: &[QueryRecord]) -> String {
    let mut md = String::new();
    let groups = [(ALL_DAY, "day"), (ALL_NIGHT, "night")];
    let _ = writeln!(
        md,
        "| method | group | queries | {} |",
        Outcome::ALL.iter().map(|o| o.name()).collect::<Vec<_>>().join(" | ")
    );
    let _ = writeln!(md, "| --- | --- | --- |{}", " --- |".repeat(Outcome::ALL.len()));
    for method in methods_in_order(records) {
        for (column, label) in groups {
            let members: Vec<&QueryRecord> =
                records.iter().filter(|r| r.method == method && in_column(r, column)).collect();
            if members.is_empty() {
                continue;
            }
            let counts: Vec<String> =
                Outcome::ALL.iter().map(|o| members.iter().filter(|r| r.outcome == *o).count().to_string()).collect();
            let _ = writeln!(md, "| {method} | {label} | {} | {} |", members.len(), counts.join(" | "));
        }
    }
    md
}

/// How often a reported pose is wrong, and how many queries are localized correctly, by
/// method and group.
pub fn integrity_markdown(records: &[QueryRecord]) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "| method | group | reported | wrong beyond (5 m, 10 deg) | wrong beyond (0.5 m, 5 deg) | localized within (5 m, 10 deg) |"
    );
    let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- |");
    for method in methods_in_order(records) {
        for (column, label) in [(ALL_DAY, "day"), (ALL_NIGHT, "night")] {
            let members: Vec<&QueryRecord> =
                records.iter().filter(|r| r.method == method && in_column(r, column)).collect();
            if members.is_empty() {
                continue;
            }
            let reported: Vec<&&QueryRecord> = members.iter().filter(|r| r.pose.is_some()).collect();
            let wrong = |t: usize| reported.iter().filter(|r| !THRESHOLDS[t].accepts(r.error.0, r.error.1)).count();
            let correct = members.iter().filter(|r| THRESHOLDS[2].accepts(r.error.0, r.error.1)).count();
            let pct = |n: usize, of: usize| if of == 0 { 0.0 } else { 100.0 * n as f64 / of as f64 };
            let _ = writeln!(
                md,
                "| {method} | {label} | {} of {} | {:.1} % | {:.1} % | {:.1} % |",
                reported.len(),
                members.len(),
                pct(wrong(2), reported.len()),
                pct(wrong(1), reported.len()),
                pct(correct, members.len())
            );
        }
    }
    md
}

/// A record as an integrity sample (its estimate and confidence).
fn sample(r: &QueryRecord) -> Sample {
    let has_estimate = r.status == "localized" || r.status == "rejected";
    Sample { confidence: r.confidence, has_estimate, error: r.estimate_error }
}

/// The expected calibration error of each method's confidence, by day and night, and the
/// Mahalanobis check of the covariance (the median squared Mahalanobis distance of the
/// true camera centre under the reported covariance, for right estimates, against the
/// chi-square median for 3 degrees of freedom, 2.366).
pub fn calibration_markdown(records: &[QueryRecord]) -> String {
    let mut md = String::from(
        "| method | group | estimates | ECE (10 bins) | median squared Mahalanobis distance of right estimates (chi-square, 3 dof: 2.366) |\n| --- | --- | --- | --- | --- |\n",
    );
    for method in methods_in_order(records).into_iter().filter(|m| m != "retrieval") {
        for (column, label) in [(ALL_DAY, "day"), (ALL_NIGHT, "night")] {
            let members: Vec<&QueryRecord> =
                records.iter().filter(|r| r.method == method && in_column(r, column)).collect();
            let samples: Vec<Sample> = members.iter().map(|r| sample(r)).collect();
            let ece = integrity::expected_calibration_error(&integrity::reliability(&samples, 10));
            let right = members
                .iter()
                .filter(|r| THRESHOLDS[2].accepts(r.estimate_error.0, r.estimate_error.1))
                .filter_map(|r| r.mahalanobis.map(|d| d * d));
            let _ = writeln!(
                md,
                "| {method} | {label} | {} | {ece:.3} | {:.2} |",
                samples.iter().filter(|s| s.has_estimate).count(),
                crate::eval::median(right)
            );
        }
    }
    md
}

/// Every record as CSV (one line per method x query), for analysis and calibration.
pub fn records_csv(records: &[QueryRecord]) -> String {
    let mut csv = String::from(
        "size,seed,method,name,condition,status,outcome,position_error_m,rotation_error_deg,estimate_position_error_m,estimate_rotation_error_deg,confidence,semantic,prior,mahalanobis,micros",
    );
    for name in semloc::pipeline::integrity::FEATURE_NAMES {
        csv.push(',');
        csv.push_str(name);
    }
    csv.push_str(",from_second_mode\n");
    for r in records {
        let _ = write!(
            csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            size_name(r.size),
            r.seed,
            r.method,
            r.name,
            r.condition,
            r.status,
            r.outcome.name(),
            r.error.0,
            r.error.1,
            r.estimate_error.0,
            r.estimate_error.1,
            r.confidence,
            r.semantic as u8,
            r.prior as u8,
            r.mahalanobis.map_or(String::new(), |m| m.to_string()),
            r.micros
        );
        for f in r.features {
            let _ = write!(csv, ",{f}");
        }
        let _ = writeln!(csv, ",{}", r.from_second_mode as u8);
    }
    csv
}

/// The per-seed recall as CSV: method, size, column, seed, queries, three percentages.
pub fn per_seed_csv(records: &[QueryRecord]) -> String {
    let mut csv =
        format!("method,size,column,seed,queries,{},{},{}\n", THRESHOLDS[0].key, THRESHOLDS[1].key, THRESHOLDS[2].key);
    for ((method, size, column, seed), (v, n)) in per_seed(records, Counted::Reported) {
        let _ = writeln!(csv, "{method},{size},{column},{seed},{n},{},{},{}", v[0], v[1], v[2]);
    }
    csv
}

/// Writes `table.md` (every table), `per_seed.csv`, `queries.csv` and the integrity and
/// reliability plots (the named `thresholds` marked) into `dir`.
pub fn write(
    dir: &Path,
    records: &[QueryRecord],
    header: &str,
    pairs: &[(&str, &str)],
    thresholds: &[(&str, f64)],
) -> Result<String> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut md = String::new();
    md.push_str(header);
    md.push_str("\n## Recall of every estimate (the benchmark's Table 1)\n\n");
    md.push_str(&recall_markdown(records, Counted::Estimates));
    md.push_str("## Recall of the reported poses (at the confidence threshold)\n\n");
    md.push_str(&recall_markdown(records, Counted::Reported));
    md.push_str("## Semantic below plain\n\nEvery estimate:\n\n");
    md.push_str(&below_markdown(records, pairs, Counted::Estimates));
    md.push_str("\nReported poses:\n\n");
    md.push_str(&below_markdown(records, pairs, Counted::Reported));
    md.push_str("\n## Where queries end\n\n");
    md.push_str(&outcomes_markdown(records));
    md.push_str("\n## Reported poses that are wrong\n\n");
    md.push_str(&integrity_markdown(records));
    md.push_str("\n## Calibration of the confidence\n\n");
    md.push_str(&calibration_markdown(records));
    let sets: Vec<(String, Vec<Sample>)> = methods_in_order(records)
        .into_iter()
        .filter(|m| m != "retrieval")
        .map(|m| {
            let samples = records.iter().filter(|r| r.method == m).map(sample).collect();
            (m, samples)
        })
        .collect();
    integrity::write_plots(dir, &sets, thresholds)?;
    let write = |name: &str, text: &str| {
        let path = dir.join(name);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
    };
    write("table.md", &md)?;
    write("per_seed.csv", &per_seed_csv(records))?;
    write("queries.csv", &records_csv(records))?;
    Ok(md)
}
