//! `map-tools eval`: the benchmark's evaluation of poses files against ground truth
//! (the paper's Table 1). See [`crate::eval`] for the rules.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use std::collections::HashMap;

use anyhow::{Context, Result, bail};

use crate::eval::integrity::{self, Sample};
use crate::eval::{self, MethodResult, sequences};
use crate::import::priors::read_odometry;
use crate::import::text::{read_conditions, read_poses};

/// Arguments of `map-tools eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Poses file to evaluate (`name qw qx qy qz tx ty tz`, world-to-camera); repeat for
    /// several methods, one table row each.
    #[arg(long = "poses", value_name = "POSES", required = true)]
    pub poses: Vec<PathBuf>,
    /// Row names, in the order of `--poses` (default: the file stem).
    #[arg(long = "name", value_name = "NAME")]
    pub names: Vec<String>,
    /// Ground-truth poses (same format).
    #[arg(long, value_name = "GT")]
    pub gt: PathBuf,
    /// `name condition` per line; without it there is one column, "all".
    #[arg(long, value_name = "FILE")]
    pub conditions: Option<PathBuf>,
    /// Write table.md, table.csv, errors.csv and position_error_cdf.png into this folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print the results as one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// `localize --stats` output of each `--poses`, in the same order: adds what an
    /// integrator asks (reported poses that are wrong, by condition group; the trade-off
    /// against the confidence threshold; a reliability diagram) to the output, and
    /// integrity.md, integrity_curve.png and reliability.png to `--out`.
    #[arg(long = "stats", value_name = "STATS.jsonl")]
    pub stats: Vec<PathBuf>,
    /// The drives' odometry (`name_from name_to ...`, as `localize --odometry` reads it):
    /// adds, per drive, the share of frames localized, the longest run of frames without a
    /// pose and the error of the reported poses (sequences.md in `--out`).
    #[arg(long, value_name = "FILE")]
    pub odometry: Option<PathBuf>,
}

/// The row name of a poses file without `--name`: its stem.
fn stem(path: &Path) -> String {
    path.file_stem().map_or_else(|| path.display().to_string(), |s| s.to_string_lossy().into_owned())
}

/// Row names: `--name` in order, then file stems; stems that collide get their parent
/// folder prepended (`run_a/poses`, `run_b/poses`).
fn row_names(paths: &[PathBuf], names: &[String]) -> Result<Vec<String>> {
    if names.len() > paths.len() {
        bail!("{} --name given for {} --poses", names.len(), paths.len());
    }
    let mut rows: Vec<String> =
        paths.iter().enumerate().map(|(i, p)| names.get(i).cloned().unwrap_or_else(|| stem(p))).collect();
    let original = rows.clone();
    for i in names.len()..paths.len() {
        if original.iter().filter(|r| **r == original[i]).count() > 1 {
            let parent = paths[i].parent().and_then(Path::file_name).map(|p| p.to_string_lossy().into_owned());
            if let Some(parent) = parent {
                rows[i] = format!("{parent}/{}", rows[i]);
            }
        }
    }
    for (i, row) in rows.iter().enumerate() {
        if rows[..i].contains(row) {
            bail!("two rows would both be named {row:?}: give each --poses a --name");
        }
    }
    Ok(rows)
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<ExitCode> {
    let rows = row_names(&args.poses, &args.names)?;
    let gt = read_poses(&args.gt)?;
    let conditions = args.conditions.as_deref().map(read_conditions).transpose()?;
    let mut results: Vec<(String, MethodResult)> = Vec::with_capacity(args.poses.len());
    for (path, row) in args.poses.iter().zip(rows) {
        let estimates = read_poses(path)?;
        let result = eval::evaluate(&gt, conditions.as_deref(), &estimates);
        if result.ignored_estimates > 0 {
            eprintln!(
                "warning: {}: ignored {} pose(s) whose names are not in the ground truth {}",
                path.display(),
                result.ignored_estimates,
                args.gt.display()
            );
        }
        // The same for every method: say it once.
        if let (true, true, Some(file)) = (results.is_empty(), result.without_condition > 0, &args.conditions) {
            eprintln!(
                "warning: {} ground-truth quer(y/ies) not listed in {} (column {:?})",
                result.without_condition,
                file.display(),
                eval::NO_CONDITION
            );
        }
        results.push((row, result));
    }
    let methods: Vec<(&str, &MethodResult)> = results.iter().map(|(n, r)| (n.as_str(), r)).collect();
    if args.json {
        println!("{}", eval::to_json(&methods));
    } else {
        print!("{}", eval::format_table(&methods));
    }
    if let Some(dir) = &args.out {
        eval::write_outputs(dir, &methods)?;
        eprintln!("wrote table.md, table.csv, errors.csv, position_error_cdf.png to {}", dir.display());
    }
    if !args.stats.is_empty() {
        integrity_report(&args, &results, &gt, conditions.as_deref())?;
    }
    if let Some(path) = &args.odometry {
        let drives = sequences::drives(&sequences::steps_of(&read_odometry(path)?));
        let condition_of: HashMap<&str, &str> =
            conditions.as_deref().unwrap_or(&[]).iter().map(|(n, c)| (n.as_str(), c.as_str())).collect();
        let mut md = String::from("## Drives\n\n");
        for (row, result) in &results {
            let stats = sequences::drive_stats(&drives, &result.queries);
            md.push_str(&sequences::drives_markdown(row, &stats, &result.queries, &condition_of));
            md.push('\n');
        }
        print!("\n{md}");
        if let Some(dir) = &args.out {
            let path = dir.join("sequences.md");
            std::fs::write(&path, &md).with_context(|| format!("writing {}", path.display()))?;
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The integrity part of the evaluation, from the `--stats` files.
fn integrity_report(
    args: &Args,
    results: &[(String, MethodResult)],
    gt: &[(String, semloc::geometry::Pose)],
    conditions: Option<&[(String, String)]>,
) -> Result<()> {
    if args.stats.len() != args.poses.len() {
        bail!(
            "{} --stats for {} --poses: give one statistics file per poses file, in order",
            args.stats.len(),
            args.poses.len()
        );
    }
    let truth: HashMap<&str, &semloc::geometry::Pose> = gt.iter().map(|(n, p)| (n.as_str(), p)).collect();
    let condition_of: HashMap<&str, &str> =
        conditions.unwrap_or(&[]).iter().map(|(n, c)| (n.as_str(), c.as_str())).collect();
    let mut md = String::from("## Integrity\n\n");
    let mut sets = Vec::new();
    for ((row, _), path) in results.iter().zip(&args.stats) {
        let samples = read_samples(path, &truth)?;
        let groups: [(&str, Vec<Sample>); 3] = [
            ("all", samples.iter().map(|(_, s)| *s).collect()),
            (
                "day",
                samples
                    .iter()
                    .filter(|(n, _)| is_in(&condition_of, n, &eval::DAY_CONDITIONS))
                    .map(|(_, s)| *s)
                    .collect(),
            ),
            (
                "night",
                samples
                    .iter()
                    .filter(|(n, _)| is_in(&condition_of, n, &eval::NIGHT_CONDITIONS))
                    .map(|(_, s)| *s)
                    .collect(),
            ),
        ];
        for (group, s) in &groups {
            if s.is_empty() || (*group == "all" && conditions.is_some()) {
                continue;
            }
            let bins = integrity::reliability(s, 10);
            md.push_str(&format!(
                "{row}, {group}: expected calibration error {:.3} (10 bins)\n\n",
                integrity::expected_calibration_error(&bins)
            ));
            md.push_str(&integrity::tradeoff_markdown(&format!("{row} ({group})"), s, &[0.0, 0.25, 0.5, 0.75, 0.9]));
            md.push('\n');
        }
        sets.push((row.clone(), groups[0].1.clone()));
    }
    print!("\n{md}");
    if let Some(dir) = &args.out {
        integrity::write_plots(dir, &sets, &[])?;
        let path = dir.join("integrity.md");
        std::fs::write(&path, &md).with_context(|| format!("writing {}", path.display()))?;
        eprintln!("wrote integrity.md, integrity_curve.png, reliability.png to {}", dir.display());
    }
    Ok(())
}

/// Whether query `name` has one of `conditions`.
fn is_in(condition_of: &HashMap<&str, &str>, name: &str, conditions: &[&str]) -> bool {
    condition_of.get(name).is_some_and(|c| conditions.contains(c))
}

/// The estimates and confidences of a `localize --stats` file, against the ground truth.
fn read_samples(path: &Path, truth: &HashMap<&str, &semloc::geometry::Pose>) -> Result<Vec<(String, Sample)>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let v: serde_json::Value =
            serde_json::from_str(line).with_context(|| format!("{}: line {}: not JSON", path.display(), i + 1))?;
        let name = v["name"].as_str().with_context(|| format!("{}: line {}: no name", path.display(), i + 1))?;
        let Some(truth) = truth.get(name) else { continue };
        let estimate = match &v["estimate"] {
            serde_json::Value::Array(a) if a.len() == 7 => {
                let n: Vec<f64> = a.iter().filter_map(serde_json::Value::as_f64).collect();
                match n[..] {
                    [qw, qx, qy, qz, tx, ty, tz] => semloc::geometry::Pose::from_wxyz_t([qw, qx, qy, qz], [tx, ty, tz]),
                    _ => None,
                }
            }
            _ => None,
        };
        let error =
            estimate.map_or((f64::INFINITY, f64::INFINITY), |e| (e.position_error(truth), e.rotation_error_deg(truth)));
        let confidence = v["confidence"].as_f64().unwrap_or(0.0);
        out.push((name.to_string(), Sample { confidence, has_estimate: estimate.is_some(), error }));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_names_follow_names_then_stems() {
        let paths: Vec<PathBuf> = ["a/poses.txt", "b/poses.txt", "c/other.txt"].iter().map(PathBuf::from).collect();
        assert_eq!(row_names(&paths, &[]).unwrap(), ["a/poses", "b/poses", "other"]);
        assert_eq!(row_names(&paths, &["mine".into()]).unwrap(), ["mine", "poses", "other"]);
        assert!(row_names(&paths, &["x".into(), "x".into()]).is_err());
        assert!(row_names(&paths[..1], &["x".into(), "y".into()]).is_err());
    }
}
