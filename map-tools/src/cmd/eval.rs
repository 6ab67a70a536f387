//! `map-tools eval`: the benchmark's evaluation of poses files against ground truth
//! (the paper's Table 1). See [`crate::eval`] for the rules.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Result, bail};

use crate::eval::{self, MethodResult};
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
    Ok(ExitCode::SUCCESS)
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
