//! Reports of evaluation results: the aligned text table (the paper's Table 1), Markdown,
//! CSV, JSON and the position-error CDF plot.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use serde_json::{Map, Value, json};

use super::{ConditionStats, MethodResult, THRESHOLDS, sort_columns};

/// The union of the methods' columns, in table order.
fn columns(methods: &[(&str, &MethodResult)]) -> Vec<String> {
    let mut columns: Vec<String> =
        methods.iter().flat_map(|(_, m)| m.conditions.iter().map(|c| c.condition.clone())).collect();
    sort_columns(&mut columns);
    columns
}

/// A table cell: `a/b/c`, the three percentages with one decimal (e.g. `54.2/79.9/95.2`).
pub fn format_cell(stats: &ConditionStats) -> String {
    let [a, b, c] = stats.percents();
    format!("{a:.1}/{b:.1}/{c:.1}")
}

/// A median as text: `-` for NaN (no queries), `inf` when at least half failed.
fn format_median(value: f64, decimals: usize) -> String {
    if value.is_nan() {
        "-".to_owned()
    } else if value.is_infinite() {
        "inf".to_owned()
    } else {
        format!("{value:.decimals$}")
    }
}

/// The rows of Table 1: a header and one row per method (`-` where a method lacks a column).
fn table_rows(methods: &[(&str, &MethodResult)]) -> (Vec<String>, Vec<Vec<String>>) {
    let columns = columns(methods);
    let header = std::iter::once("method".to_owned()).chain(columns.iter().cloned()).collect();
    let rows = methods
        .iter()
        .map(|(name, result)| {
            std::iter::once((*name).to_owned())
                .chain(columns.iter().map(|c| result.condition(c).map_or_else(|| "-".to_owned(), format_cell)))
                .collect()
        })
        .collect();
    (header, rows)
}

/// The line explaining the cells.
fn legend() -> String {
    let pairs: Vec<String> =
        THRESHOLDS.iter().map(|t| format!("({} m, {} deg)", t.max_position_m, t.max_rotation_deg)).collect();
    format!("cells: % of queries localized within {}", pairs.join(" / "))
}

/// One summary line per method: medians, missing and ignored counts.
fn summary_line(name: &str, result: &MethodResult) -> String {
    let mut line = format!(
        "{name}: median error {} m, {} deg; {} of {} queries not localized",
        format_median(result.median_position_error_m, 3),
        format_median(result.median_rotation_error_deg, 3),
        result.missing,
        result.queries.len()
    );
    if result.ignored_estimates > 0 {
        let _ = write!(line, "; ignored poses not in the ground truth: {}", result.ignored_estimates);
    }
    if result.without_condition > 0 {
        let _ = write!(line, "; queries without a condition: {}", result.without_condition);
    }
    line
}

/// The paper's Table 1 as aligned text: one row per method, one column per condition, cells
/// `a/b/c` (see [`format_cell`]), then a legend and one median line per method.
pub fn format_table(methods: &[(&str, &MethodResult)]) -> String {
    let (header, rows) = table_rows(methods);
    let widths: Vec<usize> = (0..header.len())
        .map(|i| {
            std::iter::once(&header).chain(&rows).map(|r| r.get(i).map_or(0, |c| c.chars().count())).max().unwrap_or(0)
        })
        .collect();
    let format_row = |row: &[String]| {
        let cells: Vec<String> = row
            .iter()
            .zip(&widths)
            .enumerate()
            .map(|(i, (cell, &width))| if i == 0 { format!("{cell:<width$}") } else { format!("{cell:>width$}") })
            .collect();
        cells.join("  ").trim_end().to_owned()
    };
    let mut out = String::new();
    let header_line = format_row(&header);
    let _ = writeln!(out, "{header_line}");
    let _ = writeln!(out, "{}", "-".repeat(header_line.chars().count()));
    for row in &rows {
        let _ = writeln!(out, "{}", format_row(row));
    }
    let _ = writeln!(out, "{}", legend());
    for (name, result) in methods {
        let _ = writeln!(out, "{}", summary_line(name, result));
    }
    out
}

/// Escapes a Markdown table cell.
fn markdown_cell(text: &str) -> String {
    text.replace('|', "\\|")
}

/// Table 1 and a medians table in Markdown.
pub fn format_markdown(methods: &[(&str, &MethodResult)]) -> String {
    let (header, rows) = table_rows(methods);
    let mut out = String::from("## Localization recall\n\n");
    let line =
        |cells: &[String]| format!("| {} |\n", cells.iter().map(|c| markdown_cell(c)).collect::<Vec<_>>().join(" | "));
    out.push_str(&line(&header));
    out.push_str(&format!("|{}\n", " --- |".repeat(header.len())));
    for row in &rows {
        out.push_str(&line(row));
    }
    let _ = writeln!(out, "\n{}\n", legend());
    out.push_str("## Median errors\n\n| method | median position error (m) | median orientation error (deg) | queries | not localized |\n| --- | --- | --- | --- | --- |\n");
    for (name, r) in methods {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} |",
            markdown_cell(name),
            format_median(r.median_position_error_m, 3),
            format_median(r.median_rotation_error_deg, 3),
            r.queries.len(),
            r.missing
        );
    }
    out
}

/// Quotes a CSV field when needed (RFC 4180).
fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) { format!("\"{}\"", text.replace('"', "\"\"")) } else { text.to_owned() }
}

/// A float for CSV: full precision, `inf` for infinite (pandas and numpy read it), empty
/// for NaN.
fn csv_float(value: f64) -> String {
    if value.is_nan() { String::new() } else { value.to_string() }
}

/// `table.csv`: one row per method x column with the three percentages, the counts and the
/// column's medians.
pub fn format_table_csv(methods: &[(&str, &MethodResult)]) -> String {
    let mut out = String::from("method,condition,count,localized");
    for t in &THRESHOLDS {
        let _ = write!(out, ",pct_{}", t.key);
    }
    for t in &THRESHOLDS {
        let _ = write!(out, ",within_{}", t.key);
    }
    out.push_str(",median_position_error_m,median_rotation_error_deg\n");
    for (name, result) in methods {
        for stats in &result.conditions {
            let _ =
                write!(out, "{},{},{},{}", csv_field(name), csv_field(&stats.condition), stats.count, stats.localized);
            for p in stats.percents() {
                let _ = write!(out, ",{p}");
            }
            for n in stats.within {
                let _ = write!(out, ",{n}");
            }
            let _ = writeln!(
                out,
                ",{},{}",
                csv_float(stats.median_position_error_m),
                csv_float(stats.median_rotation_error_deg)
            );
        }
    }
    out
}

/// `errors.csv`: one row per method x query, errors infinite (`inf`) when not localized.
pub fn format_errors_csv(methods: &[(&str, &MethodResult)]) -> String {
    let mut out = String::from("method,name,condition,position_error_m,rotation_error_deg,localized\n");
    for (name, result) in methods {
        for q in &result.queries {
            let _ = writeln!(
                out,
                "{},{},{},{},{},{}",
                csv_field(name),
                csv_field(&q.name),
                csv_field(&q.condition),
                csv_float(q.position_error_m),
                csv_float(q.rotation_error_deg),
                q.localized
            );
        }
    }
    out
}

/// A JSON number, `null` for infinite or NaN (JSON has neither).
fn json_number(value: f64) -> Value {
    serde_json::Number::from_f64(value).map_or(Value::Null, Value::Number)
}

/// The results as one JSON object, for regression gates:
/// `{"methods": [{"name", "conditions": {cond: {"0.25m_2deg": pct, "0.5m_5deg": pct,
/// "5m_10deg": pct, "count": n}}, "median_position_error_m", "median_rotation_error_deg"}]}`
/// (percentages 0-100; medians `null` when infinite, i.e. at least half the queries failed).
pub fn to_json(methods: &[(&str, &MethodResult)]) -> Value {
    let methods: Vec<Value> = methods
        .iter()
        .map(|(name, result)| {
            let conditions: Map<String, Value> = result
                .conditions
                .iter()
                .map(|stats| {
                    let mut cell = Map::new();
                    for (t, pct) in THRESHOLDS.iter().zip(stats.percents()) {
                        cell.insert(t.key.to_owned(), json_number(pct));
                    }
                    cell.insert("count".to_owned(), json!(stats.count));
                    (stats.condition.clone(), Value::Object(cell))
                })
                .collect();
            json!({
                "name": name,
                "conditions": conditions,
                "median_position_error_m": json_number(result.median_position_error_m),
                "median_rotation_error_deg": json_number(result.median_rotation_error_deg),
            })
        })
        .collect();
    json!({ "methods": methods })
}

/// Writes `table.md`, `table.csv`, `errors.csv` and `position_error_cdf.png` into `dir`
/// (created if needed).
pub fn write_outputs(dir: impl AsRef<Path>, methods: &[(&str, &MethodResult)]) -> Result<()> {
    let dir = dir.as_ref();
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let write = |file: &str, text: String| {
        let path = dir.join(file);
        std::fs::write(&path, text).with_context(|| format!("cannot write {}", path.display()))
    };
    write("table.md", format_markdown(methods))?;
    write("table.csv", format_table_csv(methods))?;
    write("errors.csv", format_errors_csv(methods))?;
    let series: Vec<(String, Vec<f64>)> = methods
        .iter()
        .map(|(name, r)| {
            (format!("{name} (n = {})", r.queries.len()), r.queries.iter().map(|q| q.position_error_m).collect())
        })
        .collect();
    crate::plot::cumulative_curves_log_png(
        dir.join("position_error_cdf.png"),
        "Cumulative position error",
        "position error (m, log scale)",
        &series,
        0.01,
        10.0,
    )
}
