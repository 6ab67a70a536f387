//! `map-tools study`: accuracy over many generated worlds, so that a claim is a property of
//! the method and not of one world. Each world (size, seed) is generated, packed and
//! localized with every method; every query's outcome is kept (its error, status,
//! confidence and evidence), and [`report`] aggregates them over the seeds.

pub mod report;

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use semloc::geometry::Pose;
use semloc::map::Map;
use semloc::pipeline::{Localization, Localizer, LocalizerConfig, Mode, Query, Status};
use semloc::tracker::{Frame, Tracker, TrackerOptions};

use crate::cmd::pack;
use crate::dataset::DatasetPaths;
use crate::eval::NIGHT_CONDITIONS;
use crate::import::text::{read_conditions, read_poses};
use crate::localize::method::{MethodArg, MethodArgs};
use crate::localize::priors::{PriorFrameArg, attach_priors, odometry_by_target, read_priors};
use crate::localize::{QuerySources, load_queries};
use crate::synth::{DescriptorModel, Size, SynthConfig, generate_and_write};

/// What a method knows besides the images.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PriorUse {
    /// Nothing: global retrieval.
    None,
    /// Each frame's GNSS fix (the world's `priors/gnss.txt`).
    Gnss,
    /// The drives in order through the tracker: odometry (`odometry.txt`) chaining the last
    /// accepted pose, the GNSS fix when there is no prediction.
    Sequence,
}

/// One method of the study: a mode, the method flags and the priors it uses.
#[derive(Clone, Debug, PartialEq)]
pub struct StudyMethod {
    /// Row name in the tables.
    pub name: String,
    /// Final-pose mode.
    pub mode: Mode,
    /// Method flags (preset and overrides).
    pub method: MethodArgs,
    /// Priors.
    pub priors: PriorUse,
}

impl StudyMethod {
    /// A method from its parts, without priors.
    pub fn new(name: &str, mode: Mode, method: MethodArgs) -> Self {
        Self { name: name.to_string(), mode, method, priors: PriorUse::None }
    }

    /// semloc's semantic and plain modes with GNSS priors and in sequence mode.
    pub fn with_priors() -> Vec<StudyMethod> {
        let semloc = MethodArgs::preset(MethodArg::Semloc);
        let with = |name: &str, mode, priors| StudyMethod { priors, ..Self::new(name, mode, semloc.clone()) };
        vec![
            with("semloc semantic + gnss", Mode::Semantic, PriorUse::Gnss),
            with("semloc semantic sequence", Mode::Semantic, PriorUse::Sequence),
            with("semloc plain + gnss", Mode::Plain, PriorUse::Gnss),
            with("semloc plain sequence", Mode::Plain, PriorUse::Sequence),
        ]
    }

    /// The study's default methods: the paper's semantic method and its "Non-semantics",
    /// semloc's semantic default and its plain mode, and retrieval alone.
    pub fn defaults() -> Vec<StudyMethod> {
        let paper = MethodArgs::preset(MethodArg::Paper);
        let semloc = MethodArgs::preset(MethodArg::Semloc);
        vec![
            Self::new("paper semantic", Mode::Semantic, paper.clone()),
            Self::new("paper non-semantic", Mode::Plain, paper),
            Self::new("semloc semantic", Mode::Semantic, semloc.clone()),
            Self::new("semloc plain", Mode::Plain, semloc.clone()),
            Self::new("retrieval", Mode::Retrieval, semloc),
        ]
    }
}

/// What the study runs.
#[derive(Clone, Debug)]
pub struct StudyOptions {
    /// World sizes.
    pub sizes: Vec<Size>,
    /// Seeds of each size.
    pub seeds: Vec<u64>,
    /// Methods.
    pub methods: Vec<StudyMethod>,
    /// Candidates per day query.
    pub k: usize,
    /// Candidates per night query.
    pub night_k: usize,
    /// Worlds generated and localized at once.
    pub jobs: usize,
    /// Where the worlds go (`DIR/<size>-<seed>/`); kept when `keep_worlds`.
    pub worlds_dir: PathBuf,
    /// Keep every generated world and its map.
    pub keep_worlds: bool,
    /// Acceptance threshold of the day queries.
    pub day_min_confidence: f64,
    /// Acceptance threshold of the night queries.
    pub night_min_confidence: f64,
    /// Configuration applied to every localizer before the method's flags.
    pub base: LocalizerConfig,
    /// How the generated worlds' local descriptors are distributed.
    pub descriptors: DescriptorModel,
}

/// How a query ended, for the failure analysis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Outcome {
    /// Reported within (5 m, 10 deg).
    Correct,
    /// Reported, more than 5 m or 10 deg off but within 20 m: a pose off by a few metres.
    OffByMetres,
    /// Reported more than 20 m off: the wrong place (an aliased copy).
    WrongPlace,
    /// A pose was found but not reported (its confidence was too low, or the prior
    /// disagreed).
    Rejected,
    /// Not localized although some candidate had a temporary pose.
    NoFinalPose,
    /// Not localized: no candidate had a temporary pose.
    NoTemporaryPose,
    /// The query was refused.
    Error,
}

impl Outcome {
    /// Every outcome, in table order.
    pub const ALL: [Outcome; 7] = [
        Outcome::Correct,
        Outcome::OffByMetres,
        Outcome::WrongPlace,
        Outcome::Rejected,
        Outcome::NoFinalPose,
        Outcome::NoTemporaryPose,
        Outcome::Error,
    ];

    /// Its name in tables and CSV.
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Correct => "correct",
            Outcome::OffByMetres => "off by metres",
            Outcome::WrongPlace => "wrong place",
            Outcome::Rejected => "rejected",
            Outcome::NoFinalPose => "no final pose",
            Outcome::NoTemporaryPose => "no temporary pose",
            Outcome::Error => "error",
        }
    }
}

/// One query's result under one method in one world.
#[derive(Clone, Debug, PartialEq)]
pub struct QueryRecord {
    /// World size.
    pub size: Size,
    /// World seed.
    pub seed: u64,
    /// Method row name.
    pub method: String,
    /// Query name.
    pub name: String,
    /// Its condition.
    pub condition: String,
    /// The reported pose, if any.
    pub pose: Option<Pose>,
    /// Position and rotation error of the reported pose (infinite without one).
    pub error: (f64, f64),
    /// Position and rotation error of the estimate, reported or not (infinite without one).
    pub estimate_error: (f64, f64),
    /// Localized / rejected / not localized / error.
    pub status: String,
    /// The localizer's confidence in its estimate.
    pub confidence: f64,
    /// The confidence model's features of the estimate (see `semloc::pipeline::integrity`).
    pub features: [f64; semloc::pipeline::integrity::NUM_FEATURES],
    /// Whether the features include a semantic agreement (semantic mode).
    pub semantic: bool,
    /// Whether the query had a prior (the features include its distance).
    pub prior: bool,
    /// Whether the estimate is the final RANSAC's second mode, taken after the first pose
    /// was rejected (`Localization::from_second_mode`).
    pub from_second_mode: bool,
    /// Normalised position error of the estimate under its covariance (Mahalanobis),
    /// when both exist.
    pub mahalanobis: Option<f64>,
    /// The failure analysis class.
    pub outcome: Outcome,
    /// End-to-end microseconds.
    pub micros: u64,
}

/// Generates, packs and localizes one world with every method.
pub fn run_world(size: Size, seed: u64, options: &StudyOptions, progress: &dyn Fn(&str)) -> Result<Vec<QueryRecord>> {
    let dir = world_dir(&options.worlds_dir, size, seed, options.descriptors);
    let paths = DatasetPaths::new(&dir);
    let map_path = dir.join("map.semloc");
    if !map_path.exists() {
        let mut config = SynthConfig::preset(size, seed);
        config.threads = 1;
        config.descriptors = options.descriptors;
        generate_and_write(&config, &dir).with_context(|| format!("generating {}", dir.display()))?;
        let mut args = pack::Args::for_dataset(&dir, &map_path);
        args.quiet = true;
        pack::run(args).with_context(|| format!("packing {}", dir.display()))?;
    }
    let map = Map::open(&map_path).with_context(|| format!("opening {}", map_path.display()))?;
    let mut queries = load_queries(&QuerySources::for_dataset(&dir, true), &map)?;
    let wants_priors = options.methods.iter().any(|m| m.priors != PriorUse::None);
    if wants_priors {
        let records = read_priors(&paths.priors, &map, PriorFrameArg::Map)?;
        attach_priors(&mut queries, &records, &map, (5.0, 5.0))?;
    }
    let odometry = if options.methods.iter().any(|m| m.priors == PriorUse::Sequence) {
        odometry_by_target(&paths.odometry)?
    } else {
        HashMap::new()
    };
    let gt: HashMap<String, Pose> = read_poses(&paths.gt_poses)?.into_iter().collect();
    let conditions: HashMap<String, String> = read_conditions(&paths.conditions)?.into_iter().collect();
    let mut records = Vec::with_capacity(queries.len() * options.methods.len());
    for method in &options.methods {
        progress(&method.name);
        let mut config = options.base.clone();
        config.threads = 1;
        config.mode = method.mode;
        method.method.apply(&mut config);
        let localizer = Localizer::new(&map, config).context("building the localizer")?;
        let mut tracker = Tracker::new(localizer, TrackerOptions::default());
        for (i, q) in queries.iter().enumerate() {
            let condition = conditions.get(&q.name).cloned().unwrap_or_default();
            let night = NIGHT_CONDITIONS.contains(&condition.as_str());
            tracker.localizer().set_k(if night { options.night_k } else { options.k });
            let min_confidence = if night { options.night_min_confidence } else { options.day_min_confidence };
            tracker.localizer().set_min_confidence(min_confidence).context("the acceptance threshold")?;
            let result = match method.priors {
                PriorUse::None => tracker.localizer().localize(&Query { prior: None, ..q.as_query() }),
                PriorUse::Gnss => tracker.localizer().localize(&q.as_query()),
                PriorUse::Sequence => {
                    let previous = i.checked_sub(1).map(|p| queries[p].name.as_str());
                    let motion =
                        odometry.get(&q.name).filter(|(from, _)| Some(from.as_str()) == previous).map(|(_, m)| *m);
                    let frame = Frame { query: Query { prior: None, ..q.as_query() }, odometry: motion, gnss: q.prior };
                    tracker.track(&frame).map(|t| t.localization)
                }
            };
            let truth = gt.get(&q.name).with_context(|| format!("{}: no ground truth", q.name))?;
            records.push(record(size, seed, &method.name, &q.name, condition, truth, &result));
        }
    }
    if !options.keep_worlds {
        drop(map);
        std::fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
    }
    Ok(records)
}

/// The record of one localization.
fn record(
    size: Size,
    seed: u64,
    method: &str,
    name: &str,
    condition: String,
    truth: &Pose,
    result: &Result<Localization, semloc::pipeline::QueryError>,
) -> QueryRecord {
    let errors = |pose: Option<Pose>| {
        pose.map_or((f64::INFINITY, f64::INFINITY), |p| (p.position_error(truth), p.rotation_error_deg(truth)))
    };
    let mut r = QueryRecord {
        size,
        seed,
        method: method.to_string(),
        name: name.to_string(),
        condition,
        pose: None,
        error: (f64::INFINITY, f64::INFINITY),
        estimate_error: (f64::INFINITY, f64::INFINITY),
        status: "error".to_string(),
        confidence: 0.0,
        features: [0.0; semloc::pipeline::integrity::NUM_FEATURES],
        semantic: false,
        prior: false,
        from_second_mode: false,
        mahalanobis: None,
        outcome: Outcome::Error,
        micros: 0,
    };
    let Ok(loc) = result else { return r };
    r.pose = loc.pose;
    r.error = errors(loc.pose);
    r.estimate_error = errors(loc.estimate);
    r.status = loc.status.name().to_string();
    r.confidence = loc.confidence;
    r.features = loc.evidence.features();
    r.semantic = loc.evidence.semantic_agreement.is_some();
    r.prior = loc.evidence.prior_distance.is_some();
    r.from_second_mode = loc.from_second_mode;
    r.mahalanobis = match (loc.estimate, &loc.covariance) {
        (Some(estimate), Some(c)) => c.position_mahalanobis2(estimate.center() - truth.center()).map(f64::sqrt),
        _ => None,
    };
    r.micros = loc.timings.total_us;
    let any_temporary = loc.candidates.iter().any(|c| c.temporary_pose.is_some());
    r.outcome = match (loc.status, loc.pose) {
        (Status::Localized, Some(_)) if r.error.0 <= 5.0 && r.error.1 <= 10.0 => Outcome::Correct,
        (Status::Localized, Some(_)) if r.error.0 <= 20.0 => Outcome::OffByMetres,
        (Status::Localized, Some(_)) => Outcome::WrongPlace,
        (Status::Rejected(_), _) => Outcome::Rejected,
        _ if any_temporary => Outcome::NoFinalPose,
        _ => Outcome::NoTemporaryPose,
    };
    r
}

/// Runs every world, `options.jobs` at once, with a progress bar; the records of all.
pub fn run(options: &StudyOptions) -> Result<Vec<QueryRecord>> {
    use indicatif::{ProgressBar, ProgressStyle};
    use rayon::prelude::*;
    std::fs::create_dir_all(&options.worlds_dir)
        .with_context(|| format!("creating {}", options.worlds_dir.display()))?;
    let worlds: Vec<(Size, u64)> =
        options.sizes.iter().flat_map(|&size| options.seeds.iter().map(move |&seed| (size, seed))).collect();
    let bar = ProgressBar::new((worlds.len() * options.methods.len()) as u64).with_style(
        ProgressStyle::with_template("study [{bar:40}] {pos}/{len} world x method, {elapsed} ({eta} left) {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let pool = rayon::ThreadPoolBuilder::new().num_threads(options.jobs.max(1)).build().context("study threads")?;
    let results: Vec<Result<Vec<QueryRecord>>> = pool.install(|| {
        // One world per job: rayon's adaptive splitting otherwise leaves runs of several
        // worlds to one thread, and the study's last minutes on one core.
        worlds
            .par_iter()
            .with_max_len(1)
            .map(|&(size, seed)| {
                let progress = |method: &str| {
                    bar.set_message(format!("{size:?} {seed} {method}"));
                    bar.inc(1);
                };
                run_world(size, seed, options, &progress)
            })
            .collect()
    });
    bar.finish_and_clear();
    let mut records = Vec::new();
    for result in results {
        records.extend(result?);
    }
    Ok(records)
}

/// Parses `1-6,9,11-12` into seeds.
pub fn parse_seeds(text: &str) -> Result<Vec<u64>> {
    let mut seeds = Vec::new();
    for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (u64, u64) = (a.trim().parse()?, b.trim().parse()?);
                anyhow::ensure!(a <= b, "seed range {part}: the first seed is larger than the last");
                seeds.extend(a..=b);
            }
            None => seeds.push(part.parse().with_context(|| format!("seed {part:?} is not a number"))?),
        }
    }
    anyhow::ensure!(!seeds.is_empty(), "no seeds in {text:?}");
    Ok(seeds)
}

/// The conventional study folder layout.
pub fn worlds_dir(out: &Path) -> PathBuf {
    out.join("worlds")
}

/// The folder of one world under `worlds`: `<size>-<seed>`, and `-sift-like` for that
/// model (a world of the other model is another world, never reused for this one).
pub fn world_dir(worlds: &Path, size: Size, seed: u64, descriptors: DescriptorModel) -> PathBuf {
    let model = match descriptors {
        DescriptorModel::Isotropic => String::new(),
        other => format!("-{}", other.name()),
    };
    worlds.join(format!("{}-{seed}{model}", format!("{size:?}").to_lowercase()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_parse_as_lists_and_ranges() {
        assert_eq!(parse_seeds("1-3,7, 9-10").unwrap(), vec![1, 2, 3, 7, 9, 10]);
        assert!(parse_seeds("3-1").is_err());
        assert!(parse_seeds("x").is_err());
        assert!(parse_seeds("").is_err());
    }

    #[test]
    fn each_descriptor_model_has_its_own_worlds() {
        let worlds = Path::new("study/worlds");
        assert_eq!(world_dir(worlds, Size::Medium, 7, DescriptorModel::Isotropic), worlds.join("medium-7"));
        assert_eq!(world_dir(worlds, Size::Medium, 7, DescriptorModel::SiftLike), worlds.join("medium-7-sift-like"));
    }
}
