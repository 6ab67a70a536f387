//! `map-tools study`: accuracy over many generated worlds (see [`crate::study`]).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use semloc::pipeline::LocalizerConfig;

use crate::localize::Thresholds;
use crate::localize::method::{MethodArg, SecondModeRetryArg};
use crate::study::{self, StudyMethod, StudyOptions};
use crate::synth::{DescriptorModel, Size};

/// Arguments of `map-tools study`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// World sizes, comma-separated (tiny, small, medium, city).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "small")]
    pub sizes: Vec<Size>,
    /// Seeds, as a list of numbers and ranges (`1-6`, `7-18`, `1,3,5`).
    #[arg(long, default_value = "7-18")]
    pub seeds: String,
    /// Output folder: table.md, per_seed.csv, queries.csv (and worlds/ with --keep-worlds).
    #[arg(long, value_name = "DIR", default_value = "study")]
    pub out: PathBuf,
    /// Worlds generated and localized at once (each localizer on one thread). Default:
    /// the machine's cores.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Candidates per day query (the paper: 30).
    #[arg(long, default_value_t = 30)]
    pub k: usize,
    /// Candidates per night query (the paper: 50).
    #[arg(long, default_value_t = 50)]
    pub night_k: usize,
    /// Keep the generated worlds and maps in OUT/worlds/ (a later study reuses them).
    #[arg(long)]
    pub keep_worlds: bool,
    /// Report poses only from this confidence on (the localizer's --min-confidence).
    /// Default: each query its lighting's (`DEFAULT_DAY_MIN_CONFIDENCE`,
    /// `DEFAULT_NIGHT_MIN_CONFIDENCE`).
    #[arg(long, value_name = "C")]
    pub min_confidence: Option<f64>,
    /// `--min-confidence` for the night queries. Default: `--min-confidence` if given,
    /// else `DEFAULT_NIGHT_MIN_CONFIDENCE`.
    #[arg(long, value_name = "C")]
    pub night_min_confidence: Option<f64>,
    /// Report a pose that agrees with its prior (the `--priors` methods) from this
    /// confidence on (the localizer's --prior-min-confidence). Default: `--min-confidence`
    /// if given, else `DEFAULT_PRIOR_MIN_CONFIDENCE`.
    #[arg(long, value_name = "C")]
    pub prior_min_confidence: Option<f64>,
    /// Also run semloc's semantic and plain modes with the worlds' GNSS priors and in
    /// sequence mode (odometry through the tracker).
    #[arg(long)]
    pub priors: bool,
    /// Which of semloc's methods take a second look at a rejected pose (`localize
    /// --second-mode-retry`: `semantic`, `true` or `false`); the paper's never do.
    /// Default: the localizer's (`semantic`).
    #[arg(long, value_name = "WHEN")]
    pub second_mode_retry: Option<SecondModeRetryArg>,
    /// The smallest temporary pose semloc's candidate RANSACs look for (`localize
    /// --candidate-min-inliers`); the paper's keep the plain adaptive rule. Default: the
    /// localizer's.
    #[arg(long, value_name = "N")]
    pub candidate_min_inliers: Option<u32>,
    /// The worlds' local descriptor statistics (`synth --descriptor-model`).
    #[arg(long, value_enum, default_value = "isotropic")]
    pub descriptor_model: DescriptorModel,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<ExitCode> {
    let seeds = study::parse_seeds(&args.seeds).context("--seeds")?;
    let thresholds = Thresholds::from_flags(args.min_confidence, args.night_min_confidence, args.prior_min_confidence)?;
    // Every query gets its lighting's threshold (`set_min_confidence`), so the base keeps
    // the library's; the prior's threshold is one for all.
    let mut base = LocalizerConfig::default();
    base.prior.min_confidence = thresholds.prior;
    let (day_min_confidence, night_min_confidence) = (thresholds.day, thresholds.night);
    let options = StudyOptions {
        sizes: args.sizes.clone(),
        seeds: seeds.clone(),
        methods: {
            let mut methods = StudyMethod::defaults();
            if args.priors {
                methods.extend(StudyMethod::with_priors());
            }
            for m in methods.iter_mut().filter(|m| m.method.method == MethodArg::Semloc) {
                m.method.second_mode_retry = args.second_mode_retry;
                m.method.candidate_min_inliers = args.candidate_min_inliers;
            }
            methods
        },
        k: args.k,
        night_k: args.night_k,
        jobs: args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        worlds_dir: study::worlds_dir(&args.out),
        keep_worlds: args.keep_worlds,
        day_min_confidence,
        night_min_confidence,
        base,
        descriptors: args.descriptor_model,
    };
    let started = std::time::Instant::now();
    let records = study::run(&options)?;
    let sizes: Vec<String> = args.sizes.iter().map(|s| study::report::size_name(*s)).collect();
    let header = format!(
        "# Study: {} world(s), seeds {}\n\nCommand: `map-tools study --sizes {} --seeds {} --out DIR{}`; k = {} by day, {} at night.\n",
        sizes.join(", "),
        study::report::seed_ranges(&seeds),
        sizes.join(","),
        args.seeds,
        args.min_confidence.map_or(String::new(), |c| format!(" --min-confidence {c}"))
            + &args.night_min_confidence.map_or(String::new(), |c| format!(" --night-min-confidence {c}"))
            + &args.prior_min_confidence.map_or(String::new(), |c| format!(" --prior-min-confidence {c}"))
            + if args.priors { " --priors" } else { "" }
            + &args.second_mode_retry.map_or(String::new(), |w| format!(" --second-mode-retry {}", w.name()))
            + &args.candidate_min_inliers.map_or(String::new(), |n| format!(" --candidate-min-inliers {n}"))
            + &match args.descriptor_model {
                DescriptorModel::Isotropic => String::new(),
                other => format!(" --descriptor-model {}", other.name()),
            },
        args.k,
        args.night_k
    );
    let prior_min_confidence = thresholds.prior;
    let with_prior = match args.priors {
        true => format!("; a pose that agrees with its prior from {prior_min_confidence:.2}"),
        false => String::new(),
    };
    let header = format!(
        "{header}Poses are reported from a confidence of {day_min_confidence:.2} by day and {night_min_confidence:.2} at night{with_prior}.\n"
    );
    let pairs = [("semloc semantic", "semloc plain"), ("paper semantic", "paper non-semantic")];
    let mut thresholds = vec![("day", day_min_confidence), ("night", night_min_confidence)];
    if args.priors {
        thresholds.push(("prior", prior_min_confidence));
    }
    let md = study::report::write(&args.out, &records, &header, &pairs, &thresholds)?;
    println!("{md}");
    println!(
        "{} records in {:.0} s; tables in {}",
        records.len(),
        started.elapsed().as_secs_f64(),
        args.out.join("table.md").display()
    );
    Ok(ExitCode::SUCCESS)
}
