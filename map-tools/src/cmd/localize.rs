//! `map-tools localize`: localize a batch of queries against a map.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use semloc::map::Map;
use semloc::pipeline::{Localization, Localizer, LocalizerConfig, Mode, Query, QueryError};
use semloc::tracker::{Frame, Tracker, TrackerOptions};

use crate::dataset::DatasetPaths;
use crate::eval::NIGHT_CONDITIONS;
use crate::export::text::{write_geodetic_poses, write_poses};
use crate::import::text::read_conditions;
use crate::localize::method::MethodArgs;
use crate::localize::priors::{PriorFrameArg, attach_priors, map_geo, odometry_by_target, parse_sigma, read_priors};
use crate::localize::{LoadedQuery, QuerySources, Thresholds, debug, load_queries, stats_json};

/// Arguments of `map-tools localize`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The packed map.
    #[arg(long, value_name = "MAP")]
    pub map: PathBuf,
    /// A dataset folder: queries_with_intrinsics.txt, database.db, labels/, global descriptors.
    #[arg(long, value_name = "DIR")]
    pub dataset: Option<PathBuf>,
    /// hloc queries_with_intrinsics.txt.
    #[arg(long, value_name = "FILE")]
    pub queries: Option<PathBuf>,
    /// COLMAP database.db holding the queries' features.
    #[arg(long, value_name = "DB", conflicts_with = "features")]
    pub database: Option<PathBuf>,
    /// hloc features.h5 holding the queries' features.
    #[arg(long, value_name = "H5")]
    pub features: Option<PathBuf>,
    /// Folder of query label PNGs (Cityscapes trainIds).
    #[arg(long, value_name = "DIR")]
    pub labels: Option<PathBuf>,
    /// Global descriptors of the queries (.npy + _names.txt, hloc .h5, kapture).
    #[arg(long, value_name = "PATH", conflicts_with = "pairs")]
    pub global: Option<PathBuf>,
    /// Retrieval pairs instead of global descriptors (`query_name db_name` per line, best first).
    #[arg(long, value_name = "FILE")]
    pub pairs: Option<PathBuf>,
    /// semantic (the paper), plain (no semantics: the paper's "Non-semantics" with
    /// `--method paper`) or retrieval (top-1 image pose).
    #[arg(long, value_enum, default_value = "semantic")]
    pub mode: ModeArg,
    /// The method and each of its choices.
    #[command(flatten)]
    pub method: MethodArgs,
    /// Candidates per query (the paper: 30 by day, 50 at night).
    #[arg(long, default_value_t = 30)]
    pub k: usize,
    /// k for night queries (the paper: 30 by day, 50 at night); night = a condition named
    /// in `--conditions` as `night` or `night-rain` (the query's name as listed or as
    /// submitted). Default: `--k` for every query.
    #[arg(long, value_name = "N")]
    pub night_k: Option<usize>,
    /// Per-query matching budget in descriptor pairs (query features x candidate
    /// descriptors, summed over the candidates); lower-ranked candidates beyond it are
    /// skipped and the query reported degraded. Default: the library's (2^27); raise it
    /// for large feature sets (e.g. SuperPoint 4096 at k = 50), 0 = unlimited.
    #[arg(long, value_name = "PAIRS")]
    pub matching_budget: Option<u64>,
    /// `name condition` per line, for `--night-k` and `--night-min-confidence` (default:
    /// DATASET/conditions.txt).
    #[arg(long, value_name = "FILE")]
    pub conditions: Option<PathBuf>,
    /// Worker threads of the localizer.
    #[arg(long, default_value_t = 2)]
    pub threads: usize,
    /// RANSAC inlier threshold, pixels.
    #[arg(long, default_value_t = 12.0)]
    pub threshold: f64,
    /// Output poses, visuallocalization.net format (`name qw qx qy qz tx ty tz`).
    #[arg(short = 'o', long = "output", value_name = "POSES")]
    pub output: PathBuf,
    /// Query names in the output: as listed (`full`), the file name only (`file`, as
    /// Aachen Day-Night submissions name queries), or camera folder and file name
    /// (`camera-file`, as RobotCar Seasons submissions do: `night/rear/T.jpg` -> `rear/T.jpg`,
    /// hloc's `prepend_camera_name`).
    #[arg(long, value_enum, default_value = "full")]
    pub submission_names: SubmissionNames,
    /// One JSON object per query: name, mode, success, inliers, timings, candidates.
    #[arg(long, value_name = "STATS.jsonl")]
    pub stats: Option<PathBuf>,
    /// Per query: the label image with the map projected by the final pose, and the
    /// candidates' scores as a bar chart.
    #[arg(long, value_name = "DIR")]
    pub debug_dir: Option<PathBuf>,
    /// Write debug pictures for the first N queries only.
    #[arg(long, value_name = "N", default_value_t = usize::MAX, hide_default_value = true)]
    pub debug_limit: usize,
    /// Report a pose only from this confidence on (below it the query is `rejected`: left
    /// out of the poses, kept in --stats and the debug pictures), in [0, 1]. Default: when
    /// the query's lighting is known (`--night-k` or `--night-min-confidence` read the
    /// conditions, and the query is listed there), the library's threshold for it
    /// (`DEFAULT_DAY_MIN_CONFIDENCE` or `DEFAULT_NIGHT_MIN_CONFIDENCE`); otherwise the one
    /// for an unknown lighting (`LocalizerConfig::min_confidence`); see docs/accuracy.md.
    #[arg(long, value_name = "C")]
    pub min_confidence: Option<f64>,
    /// `--min-confidence` for night queries (night as for `--night-k`). Default:
    /// `--min-confidence` if given, else `DEFAULT_NIGHT_MIN_CONFIDENCE`.
    #[arg(long, value_name = "C")]
    pub night_min_confidence: Option<f64>,
    /// Report a pose that agrees with its query's prior (`--priors`, or odometry with
    /// `--odometry`) from this confidence on, day or night, in [0, 1]; a pose that
    /// disagrees is judged as without a prior. Default: `--min-confidence` if given, else
    /// `DEFAULT_PRIOR_MIN_CONFIDENCE`.
    #[arg(long, value_name = "C")]
    pub prior_min_confidence: Option<f64>,
    /// Position priors of the queries: a text file (`name x y z sigma_h sigma_v`, map
    /// frame), a COLMAP database (`.db`: the classic `prior_t*` columns or the
    /// `pose_priors` table), or a kapture folder with `sensors/records_gnss.txt` (WGS84 or
    /// UTM, converted through the map's geo-registration). Retrieval is then restricted
    /// to the images near each prior; a pose that disagrees with it is rejected.
    #[arg(long, value_name = "SOURCE")]
    pub priors: Option<PathBuf>,
    /// Frame of the classic COLMAP database prior columns (which do not record it).
    #[arg(long, value_enum, default_value = "map")]
    pub prior_frame: PriorFrameArg,
    /// Standard deviation `H,V` (horizontal, vertical) of priors that come without one:
    /// metres for WGS84, map units otherwise.
    #[arg(long, value_name = "H,V", default_value = "5,5")]
    pub prior_sigma: String,
    /// Odometry between consecutive frames (`name_from name_to qw qx qy qz tx ty tz`,
    /// `x_to = R * x_from + t`), for --sequence.
    #[arg(long, value_name = "FILE")]
    pub odometry: Option<PathBuf>,
    /// Localize the queries as drives: in list order, each frame's prior the last accepted
    /// pose carried by the odometry (a GNSS prior from --priors when there is none), with
    /// re-initialisation after a run of failures (see `semloc::tracker`).
    #[arg(long, requires = "odometry")]
    pub sequence: bool,
    /// With --sequence: the odometry's position error per distance travelled (standard
    /// deviation, a fraction of the distance). Default 0.02 (`TrackerOptions`).
    #[arg(long, value_name = "F", requires = "sequence")]
    pub odometry_drift: Option<f64>,
    /// With --sequence: the odometry's heading error per distance travelled, radians per
    /// map unit. Default 0.002.
    #[arg(long, value_name = "RAD", requires = "sequence")]
    pub odometry_heading_drift: Option<f64>,
    /// With --sequence: the smallest position standard deviation of a prediction, map
    /// units. Default 1.
    #[arg(long, value_name = "SIGMA", requires = "sequence")]
    pub tracker_min_sigma: Option<f64>,
    /// With --sequence: a prediction vaguer than this (largest position standard
    /// deviation, map units) is dropped. Default 60.
    #[arg(long, value_name = "SIGMA", requires = "sequence")]
    pub tracker_max_sigma: Option<f64>,
    /// With --sequence: frames in a row that may fail before the tracker drops its
    /// prediction. Default 8.
    #[arg(long, value_name = "N", requires = "sequence")]
    pub tracker_max_failures: Option<u32>,
    /// Also write the localized poses in WGS84 (`name lat lon height qw qx qy qz`, the
    /// rotation from the geographic frame to the camera), through the map's
    /// geo-registration.
    #[arg(long, value_name = "FILE")]
    pub output_geodetic: Option<PathBuf>,
}

impl Args {
    /// The arguments of `localize --map MAP --dataset DIR -o POSES`, every other one clap's
    /// default.
    pub fn for_dataset(map: &Path, dataset: &Path, output: &Path) -> Self {
        let args = [super::flag("map", map), super::flag("dataset", dataset), super::flag("output", output)];
        super::parse_args("localize", &args)
            .expect("localize --map MAP --dataset DIR -o POSES is a complete command line")
    }
}

/// `--mode` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// The paper: semantic-score-weighted RANSAC sampling.
    Semantic,
    /// No semantics: uniform sampling of the pooled matches.
    Plain,
    /// The top-1 retrieved database image's pose.
    Retrieval,
}

impl From<ModeArg> for Mode {
    fn from(m: ModeArg) -> Mode {
        match m {
            ModeArg::Semantic => Mode::Semantic,
            ModeArg::Plain => Mode::Plain,
            ModeArg::Retrieval => Mode::Retrieval,
        }
    }
}

/// `--submission-names` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SubmissionNames {
    /// The names as the query list has them.
    Full,
    /// The file name only.
    File,
    /// The parent folder (the camera) and the file name.
    CameraFile,
}

impl SubmissionNames {
    /// The output name of query `name`.
    pub fn apply(self, name: &str) -> &str {
        let mut slashes = name.rmatch_indices('/').map(|(i, _)| i);
        let cut = match self {
            Self::Full => None,
            Self::File => slashes.next(),
            Self::CameraFile => slashes.nth(1),
        };
        cut.map_or(name, |i| &name[i + 1..])
    }
}

/// What a batch run produced.
#[derive(Clone, Debug, Default)]
pub struct BatchReport {
    /// Localized queries and their poses (world-to-camera).
    pub poses: Vec<(String, semloc::geometry::Pose)>,
    /// Queries not localized, with the reason.
    pub failed: Vec<String>,
    /// End-to-end latency per query, microseconds, in query order.
    pub latencies_us: Vec<u64>,
    /// Queries attempted.
    pub queries: usize,
    /// Queries whose result is marked degraded (work budget or deadline).
    pub degraded: usize,
}

impl BatchReport {
    /// Latency percentile `p` in `[0, 1]`, milliseconds.
    pub fn latency_ms(&self, p: f64) -> f64 {
        let mut v = self.latencies_us.clone();
        v.sort_unstable();
        v.get(((v.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(0) as f64 / 1000.0
    }
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<ExitCode> {
    execute(&args, true)?;
    Ok(ExitCode::SUCCESS)
}

/// Localizes every query of `args`, writes the outputs, and returns what happened;
/// `verbose` prints the summary and shows a progress bar.
pub fn execute(args: &Args, verbose: bool) -> Result<BatchReport> {
    // Checked before anything is read or written.
    let tracker_options = tracker_options(args)?;
    let ds = args.dataset.as_ref().map(DatasetPaths::new);
    let mode: Mode = args.mode.into();
    let sources = query_sources(args, ds.as_ref(), mode)?;
    let map = Map::open(&args.map).with_context(|| format!("opening map {}", args.map.display()))?;
    map.verify().with_context(|| format!("verifying map {}", args.map.display()))?;
    // Load everything first, so the timed loop measures localization only.
    let mut loaded = load_queries(&sources, &map)?;
    if let Some(source) = &args.priors {
        let records = read_priors(source, &map, args.prior_frame)?;
        let attached = attach_priors(&mut loaded, &records, &map, parse_sigma(&args.prior_sigma)?)?;
        if verbose {
            println!("priors: {attached} of {} queries have one ({})", loaded.len(), source.display());
        }
    }
    let localizer = Localizer::new(&map, config(args, mode)?).context("building the localizer")?;
    let lighting = query_lighting(args, ds.as_ref())?;
    // The conditions file may name queries as the list does or as the submission does.
    let lighting_of =
        |name: &str| lighting.get(name).or_else(|| lighting.get(args.submission_names.apply(name))).copied();
    let k_of = |name: &str| match lighting_of(name) {
        Some(Lighting::Night) => args.night_k.unwrap_or(args.k),
        _ => args.k,
    };
    let thresholds = Thresholds::from_flags(args.min_confidence, args.night_min_confidence, args.prior_min_confidence)?;
    let min_confidence_of = |name: &str| match lighting_of(name) {
        Some(Lighting::Day) => thresholds.day,
        Some(Lighting::Night) => thresholds.night,
        None => thresholds.unknown,
    };

    let bar = if verbose { ProgressBar::new(loaded.len() as u64) } else { ProgressBar::hidden() }.with_style(
        ProgressStyle::with_template("localize [{bar:40}] {pos}/{len} {per_sec} ({eta} left)")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut stats_out = match &args.stats {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    if let Some(dir) = &args.debug_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut report = BatchReport { queries: loaded.len(), ..BatchReport::default() };
    let mut record = |qi: usize, q: &LoadedQuery, result: &Result<Localization, QueryError>| -> Result<()> {
        bar.inc(1);
        match result {
            Ok(loc) => {
                report.latencies_us.push(loc.timings.total_us);
                report.degraded += loc.degraded as usize;
                match loc.pose {
                    Some(p) => report.poses.push((q.name.clone(), p)),
                    None => report.failed.push(format!("{} ({}, {} inliers)", q.name, loc.status.name(), loc.inliers)),
                }
            }
            Err(e) => report.failed.push(format!("{} ({e})", q.name)),
        }
        if let Some(out) = stats_out.as_mut() {
            writeln!(out, "{}", stats_json(&q.name, mode, result, &map))?;
        }
        if let (Some(dir), Ok(loc), true) = (&args.debug_dir, result, qi < args.debug_limit) {
            debug::write_debug(dir, &map, q, loc).with_context(|| format!("debug images of {}", q.name))?;
        }
        Ok(())
    };
    let kernel = localizer.kernel();
    if args.sequence {
        let odometry = odometry_by_target(args.odometry.as_deref().context("--sequence needs --odometry FILE")?)?;
        let mut tracker = Tracker::new(localizer, tracker_options);
        for (qi, q) in loaded.iter().enumerate() {
            tracker.localizer().set_k(k_of(&q.name));
            tracker.localizer().set_min_confidence(min_confidence_of(&q.name))?;
            // A step counts only from the frame just before this one in the list.
            let previous = qi.checked_sub(1).map(|p| loaded[p].name.as_str());
            let motion = odometry.get(&q.name).filter(|(from, _)| Some(from.as_str()) == previous).map(|(_, m)| *m);
            let frame = Frame { query: Query { prior: None, ..q.as_query() }, odometry: motion, gnss: q.prior };
            let result = tracker.track(&frame).map(|t| t.localization);
            record(qi, q, &result)?;
        }
    } else {
        let mut localizer = localizer;
        for (qi, q) in loaded.iter().enumerate() {
            localizer.set_k(k_of(&q.name));
            localizer.set_min_confidence(min_confidence_of(&q.name))?;
            let result = localizer.localize(&q.as_query());
            record(qi, q, &result)?;
        }
    }
    bar.finish_and_clear();
    if let Some(mut out) = stats_out {
        out.flush()?;
    }
    write_outputs(args, &map, &report)?;
    if verbose {
        print_summary(args, mode, kernel, &report);
    }
    Ok(report)
}

/// Where the queries come from: the explicit flags, else the dataset folder's files.
fn query_sources(args: &Args, ds: Option<&DatasetPaths>, mode: Mode) -> Result<QuerySources> {
    let existing = |p: &Path| p.exists().then(|| p.to_path_buf());
    Ok(QuerySources {
        queries: args
            .queries
            .clone()
            .or_else(|| ds.map(|d| d.queries.clone()))
            .context("give --queries FILE (or --dataset DIR)")?,
        database: args
            .database
            .clone()
            .or_else(|| if args.features.is_none() { ds.map(|d| d.database.clone()) } else { None }),
        features: args.features.clone(),
        labels: args.labels.clone().or_else(|| ds.and_then(|d| existing(&d.labels))),
        global: if args.pairs.is_some() {
            None
        } else {
            args.global.clone().or_else(|| ds.and_then(|d| existing(&d.global)))
        },
        pairs: args.pairs.clone(),
        require_labels: mode == Mode::Semantic,
    })
}

/// The localizer configuration of the flags.
fn config(args: &Args, mode: Mode) -> Result<LocalizerConfig> {
    let mut config = LocalizerConfig::default();
    config.mode = mode;
    config.k = args.k;
    config.threads = args.threads;
    config.final_ransac.max_error_px = args.threshold;
    config.candidate_ransac.max_error_px = args.threshold;
    args.method.apply(&mut config);
    if let Some(pairs) = args.matching_budget {
        config.matching_budget_pairs = if pairs == 0 { u64::MAX } else { pairs };
    }
    let thresholds = Thresholds::from_flags(args.min_confidence, args.night_min_confidence, args.prior_min_confidence)?;
    config.min_confidence = thresholds.unknown;
    config.prior.min_confidence = thresholds.prior;
    Ok(config)
}

/// Whether a query was taken by day or at night, as the conditions file says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Lighting {
    Day,
    Night,
}

/// The lighting of the queries the conditions file lists, for `--night-k` and
/// `--night-min-confidence` (empty without either).
fn query_lighting(args: &Args, ds: Option<&DatasetPaths>) -> Result<HashMap<String, Lighting>> {
    if args.night_k.is_none() && args.night_min_confidence.is_none() {
        return Ok(HashMap::new());
    }
    let path = args.conditions.clone().or_else(|| ds.map(|d| d.conditions.clone())).context(
        "--night-k and --night-min-confidence need --conditions FILE (or --dataset DIR with conditions.txt)",
    )?;
    Ok(read_conditions(&path)?
        .into_iter()
        .map(|(name, c)| {
            let lighting = if NIGHT_CONDITIONS.contains(&c.as_str()) { Lighting::Night } else { Lighting::Day };
            (name, lighting)
        })
        .collect())
}

/// The poses file, and the WGS84 poses with --output-geodetic.
fn write_outputs<D: AsRef<[u8]>>(args: &Args, map: &Map<D>, report: &BatchReport) -> Result<()> {
    let named: Vec<(String, semloc::geometry::Pose)> =
        report.poses.iter().map(|(n, p)| (args.submission_names.apply(n).to_string(), *p)).collect();
    write_poses(&args.output, &named)?;
    if let Some(path) = &args.output_geodetic {
        let geo = map_geo(map).with_context(|| {
            format!(
                "--output-geodetic: the map {} has no geo-registration (pack --geo-registration)",
                args.map.display()
            )
        })?;
        write_geodetic_poses(path, &geo, &named)?;
    }
    Ok(())
}

/// The tracker's options: the defaults, with the flags given.
fn tracker_options(args: &Args) -> Result<TrackerOptions> {
    let mut o = TrackerOptions::default();
    o.drift_per_distance = args.odometry_drift.unwrap_or(o.drift_per_distance);
    o.heading_drift_per_distance = args.odometry_heading_drift.unwrap_or(o.heading_drift_per_distance);
    o.min_sigma = args.tracker_min_sigma.unwrap_or(o.min_sigma);
    o.max_sigma = args.tracker_max_sigma.unwrap_or(o.max_sigma);
    o.max_failures = args.tracker_max_failures.unwrap_or(o.max_failures);
    o.check().map_err(|bad| {
        // The runtime names the field; the user gave the flag.
        let flag = match bad.field {
            "drift_per_distance" => "--odometry-drift",
            "heading_drift_per_distance" => "--odometry-heading-drift",
            "min_sigma" => "--tracker-min-sigma",
            "max_sigma" => "--tracker-max-sigma",
            _ => "--sequence",
        };
        anyhow::anyhow!("{flag}: {bad}")
    })?;
    Ok(o)
}

/// What `localize` prints when it is done.
fn print_summary(args: &Args, mode: Mode, kernel: semloc::matching::Kernel, report: &BatchReport) {
    let pct = |p| report.latency_ms(p);
    println!(
        "localized {}/{} queries ({} mode, k = {}, {} threads, {:?} kernel); latency p50 {:.2} ms, p99 {:.2} ms; poses in {}",
        report.poses.len(),
        report.queries,
        mode.name(),
        args.k,
        args.threads,
        kernel,
        pct(0.5),
        pct(0.99),
        args.output.display()
    );
    if !report.failed.is_empty() {
        println!("not localized: {}", report.failed.join(", "));
    }
    if report.degraded > 0 {
        println!(
            "{} queries degraded: lower-ranked candidates skipped by the matching budget (--matching-budget) or a deadline",
            report.degraded
        );
    }
}
