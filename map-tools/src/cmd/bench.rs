//! `map-tools bench`: the localizer's latency distribution on a dataset's queries, per
//! stage, for 1 and 2 threads, with the adversarial worst case beside it, and a p99 gate
//! against a committed baseline.
//!
//! Protocol: the queries are loaded first (not timed); each thread count gets its own
//! localizer (default capacities, `--k` candidates), a warm-up pass over the first
//! `--warmup` queries, then `--repeats` passes over every query. Each statistic is the
//! median over the repeats of that pass's nearest-rank percentile, so one noisy pass on a
//! shared machine does not move it. Stage semantics: see [`crate::bench::STAGES`].
//!
//! Memory: `peak_rss_beyond_map_bytes` is `VmHWM` (the peak resident set of the process,
//! from `/proc/self/status`) minus the map file's size. The map is verified after opening,
//! which reads every page of it, so the whole file is resident and counted in `VmHWM`;
//! what remains is the heap (the localizers' workspaces, the loaded queries, which the
//! report gives separately as `loaded_queries_bytes`), the stacks and the binary. It is
//! read before the machine limits are measured (their buffers would count).

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use semloc::map::Map;
use semloc::matching::{DescriptorKind, Kernel, PeakRates, peak_madd_rate};
use semloc::pipeline::{Localizer, LocalizerConfig};
use serde_json::{Value, json};

use crate::bench::{
    Candidates, Pass, Percentiles, STAGES, candidates_over_limit, compare_p99, machine, night_end_to_end, object,
    per_query_median, proc_status_bytes, read_bandwidth, run_pass, stage_index, worst_case_query,
};
use crate::eval::NIGHT_CONDITIONS;
use crate::import::text::read_conditions;
use crate::localize::{LoadedQuery, QuerySources, load_queries};

/// Arguments of `map-tools bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The packed map.
    #[arg(long, value_name = "MAP")]
    pub map: PathBuf,
    /// A dataset folder: queries_with_intrinsics.txt, database.db, labels/, global descriptors.
    #[arg(long, value_name = "DIR")]
    pub dataset: PathBuf,
    /// Worker threads: 1 or 2 (default: both, 1 first).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=2))]
    pub threads: Option<u32>,
    /// Candidates per query.
    #[arg(long, default_value_t = 30)]
    pub k: usize,
    /// Candidates of the night queries (`night`, `night-rain` in DATASET/conditions.txt;
    /// the paper's 50); their end-to-end latency is then also reported apart (`night`).
    /// Default: `--k` for every query.
    #[arg(long, value_name = "N")]
    pub night_k: Option<usize>,
    /// Write the report as JSON.
    #[arg(long, value_name = "FILE.json")]
    pub out: Option<PathBuf>,
    /// A previous report: exit with status 2 when a p99 regressed beyond the tolerance.
    #[arg(long, value_name = "FILE.json")]
    pub baseline: Option<PathBuf>,
    /// Relative p99 growth allowed by the gate.
    #[arg(long, default_value_t = 0.10)]
    pub tolerance: f64,
    /// Absolute p99 growth, microseconds, below which the gate ignores a stage (timer and
    /// scheduler noise on stages of a few tens of microseconds).
    #[arg(long, default_value_t = 100)]
    pub min_delta_us: u64,
    /// Timed passes over every query; statistics are medians over them.
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Queries localized before timing (page faults, caches, the thread pool).
    #[arg(long, default_value_t = 32)]
    pub warmup: usize,
    /// Keypoints of the adversarial worst-case query. The default, 2048, is the query
    /// feature bound of the benchmark (the localizer's own capacity is 8192).
    #[arg(long, default_value_t = 2048)]
    pub worst_features: usize,
    /// The smallest temporary pose each candidate's RANSAC looks for
    /// (`localize --candidate-min-inliers`). Default: the localizer's (0, the plain
    /// adaptive rule).
    #[arg(long, value_name = "N")]
    pub candidate_min_inliers: Option<u32>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<ExitCode> {
    if args.repeats == 0 {
        bail!("--repeats must be at least 1");
    }
    if !(args.tolerance >= 0.0) {
        bail!("--tolerance must be a non-negative fraction (0.10 = 10%)");
    }
    let threads: Vec<usize> = match args.threads {
        Some(t) => vec![t as usize],
        None => vec![1, 2],
    };
    let started = Instant::now();
    let machine = machine();
    let map = Map::open(&args.map).with_context(|| format!("opening map {}", args.map.display()))?;
    // Reads every page: the whole map is resident, which the memory figure relies on.
    map.verify().with_context(|| format!("verifying map {}", args.map.display()))?;
    let map_bytes = map.as_bytes().len() as u64;
    let sources = QuerySources::for_dataset(&args.dataset, true);
    let queries = load_queries(&sources, &map)?;
    if queries.is_empty() {
        bail!("{}: the dataset has no queries", args.dataset.display());
    }
    let loaded_bytes: usize = queries.iter().map(LoadedQuery::heap_bytes).sum();
    let max_features = queries.iter().map(|q| q.keypoints.len()).max().unwrap_or(0);
    let night: Vec<bool> = match args.night_k {
        None => vec![false; queries.len()],
        Some(_) => {
            let path = args.dataset.join("conditions.txt");
            let conditions: std::collections::HashMap<String, String> = read_conditions(&path)
                .with_context(|| format!("--night-k reads {}", path.display()))?
                .into_iter()
                .collect();
            queries
                .iter()
                .map(|q| conditions.get(&q.name).is_some_and(|c| NIGHT_CONDITIONS.contains(&c.as_str())))
                .collect()
        }
    };
    let candidates = Candidates { k: args.k, night_k: args.night_k, night };
    let first = &queries[0];
    let label_size = first.labels.as_ref().map_or((1, 1), |l| (l.width, l.height));

    let candidate_min_inliers =
        args.candidate_min_inliers.unwrap_or(LocalizerConfig::default().candidate_ransac.adaptive_min_inliers);
    let mut per_thread = Vec::new();
    // Per thread count, the pass the rates are read from (the middle one), for the limits.
    let mut middle_passes = Vec::new();
    let mut worst_cases = Vec::new();
    let mut kernel = None;
    let mut summaries = Vec::new();
    for &t in &threads {
        let mut config = LocalizerConfig::default();
        config.threads = t;
        config.k = args.k;
        config.candidate_ransac.adaptive_min_inliers = candidate_min_inliers;
        let mut localizer = Localizer::new(&map, config).context("building the localizer")?;
        kernel = Some(localizer.kernel());
        let k = localizer.config().k;
        let k_max = localizer.config().capacities.max_candidates;
        eprintln!("bench: {} queries, {t} thread(s), k = {k}, {} repeat(s)", queries.len(), args.repeats);
        run_pass(&mut localizer, &map, &queries[..args.warmup.min(queries.len())], &candidates);
        let passes: Vec<Pass> =
            (0..args.repeats).map(|_| run_pass(&mut localizer, &map, &queries, &candidates)).collect();
        localizer.set_k(k);
        let stats: Vec<Percentiles> = (0..STAGES.len())
            .map(|s| Percentiles::median_of(&passes.iter().map(|p| p.percentiles()[s]).collect::<Vec<_>>()))
            .collect();
        let robust = per_query_median(&passes);
        let qps = median(passes.iter().map(|p| p.stages.len() as f64 / p.wall_secs.max(1e-9)).collect());
        let pass = &passes[passes.len() / 2];
        let stage_secs = |stage: usize| pass.stage_sum(stage) as f64 * 1e-6;
        let matching_rate = pass.matching_madds / stage_secs(const { stage_index("matching") }).max(1e-9);
        let retrieval_secs = stage_secs(const { stage_index("retrieval") }).max(1e-9);
        let workspace = localizer.workspace_bytes();

        // The worst case: at the run's k and at the largest k the capacities allow.
        let mut cases = Vec::new();
        for case_k in [k, k_max] {
            localizer.set_k(case_k);
            let worst = worst_case_query(&map, first.camera, label_size, args.worst_features, case_k, 0xBAD_C0DE)?;
            let mut runs = Vec::new();
            let mut last = None;
            for _ in 0..args.repeats.max(1) {
                let q = worst.as_query();
                let t0 = Instant::now();
                let result = localizer.localize(&q).context("the worst-case query was refused")?;
                runs.push(t0.elapsed().as_micros() as u64);
                last = Some(result);
            }
            let end_to_end = Percentiles::of(&runs).p50;
            let loc = last.context("no worst-case run")?;
            let st = crate::bench::stage_values(&loc.timings, end_to_end);
            let stages = object(STAGES.iter().zip(st).map(|(s, v)| (s.to_string(), json!(v))));
            cases.push(json!({
                "k": case_k,
                "features": worst.keypoints.len(),
                "end_to_end_us": end_to_end,
                "stages_us": stages,
                "final_iterations": loc.iterations,
                "final_stopped_by": loc.stopped_by.map(|s| format!("{s:?}")),
                "pooled_matches": loc.pooled_matches,
                "localized": loc.success(),
                "degraded": loc.degraded,
                "ratio_to_p99": end_to_end as f64 / stats[STAGES.len() - 1].p99.max(1) as f64,
            }));
        }
        localizer.set_k(k);
        worst_cases.push((t.to_string(), Value::Array(cases)));

        let night_json = args.night_k.map(|night_k| {
            let (per_pass, per_query) = night_end_to_end(&passes);
            json!({
                "k": night_k,
                "queries": pass.night.iter().filter(|n| **n).count(),
                "end_to_end": per_pass.to_json(),
                "end_to_end_per_query_median": per_query.to_json(),
            })
        });
        summaries.push((t, stats.clone(), qps, robust.clone()));
        let stages_json = object(STAGES.iter().zip(&stats).map(|(s, p)| (s.to_string(), p.to_json())));
        let robust_json = object(STAGES.iter().zip(&robust).map(|(s, p)| (s.to_string(), p.to_json())));
        middle_passes.push(pass.clone());
        per_thread.push((
            t.to_string(),
            json!({
                "stages": stages_json,
                "stages_per_query_median": robust_json,
                "qps": qps,
                "workspace_bytes": workspace,
                "queries": pass.stages.len(),
                "localized": pass.localized,
                "refused": pass.refused,
                "degraded": pass.degraded,
                "max_matching_pairs_per_query": pass.max_matching_pairs,
                "refusals": pass.refusals,
                "k": k,
                "matching_madd_per_s_per_core": matching_rate,
                "retrieval_fma_per_s": pass.retrieval_fmas / retrieval_secs,
                "retrieval_bytes_per_s": pass.retrieval_bytes / retrieval_secs,
                "final_ransac_us_per_iteration": stage_secs(const { stage_index("final_ransac") }) * 1e6 / (pass.final_iterations.max(1) as f64),
                "night": night_json,
            }),
        ));
    }
    let peak_rss = proc_status_bytes("VmHWM");
    let beyond_map = peak_rss.map(|p| p.saturating_sub(map_bytes));

    // Machine limits, measured in this run (after the memory reading: their buffers would count).
    let kernel = kernel.context("no localizer was built")?;
    let peaks = PeakRates::measure(kernel);
    let (madd_peak, fma_peak) = (peaks.madd, peaks.fma);
    // AMX's peak is a matrix unit's; VNNI's, the vector units' the rest of the work shares.
    let vnni_peak = (kernel == Kernel::Amx).then(|| peak_madd_rate(Kernel::Avx512Vnni));
    let bandwidth = read_bandwidth(256 << 20);
    // The instruction this map's descriptors are matched with (AVX2: `vpmaddubsw` for I4, I2).
    let matching_peak = peaks.matching(map.descriptor_kind());
    for (((_, v), pass), &t) in per_thread.iter_mut().zip(&middle_passes).zip(&threads) {
        v["candidates_wall_over_matching_limit"] = candidates_over_limit(pass, matching_peak, t);
        if let Some(vnni) = vnni_peak.filter(|_| map.descriptor_kind() != DescriptorKind::F16) {
            v["candidates_wall_over_vpdpbusd_limit"] = candidates_over_limit(pass, vnni, t);
        }
        let m = v["matching_madd_per_s_per_core"].as_f64().unwrap_or(0.0);
        let r = v["retrieval_fma_per_s"].as_f64().unwrap_or(0.0);
        let b = v["retrieval_bytes_per_s"].as_f64().unwrap_or(0.0);
        v["matching_fraction_of_peak"] = json!(m / matching_peak);
        if let Some(vnni) = vnni_peak.filter(|_| map.descriptor_kind() != DescriptorKind::F16) {
            v["matching_fraction_of_vpdpbusd_peak"] = json!(m / vnni);
        }
        v["retrieval_fraction_of_fma_peak"] = json!(r / fma_peak);
        v["retrieval_fraction_of_read_bandwidth"] = json!(b / bandwidth);
    }

    let meta = map.meta();
    let report = json!({
        "tool": "map-tools bench",
        "version": env!("CARGO_PKG_VERSION"),
        "map": args.map.display().to_string(),
        "map_bytes": map_bytes,
        "dataset": args.dataset.display().to_string(),
        "map_images": map.images().len(),
        "map_points": map.points().len(),
        "descriptor": format!("{:?} x {}", map.descriptor_kind(), meta.descriptor_dim.get()),
        "global_dim": meta.global_dim.get(),
        "queries": queries.len(),
        "max_query_features": max_features,
        "k": args.k,
        "night_k": args.night_k,
        "candidate_min_inliers": candidate_min_inliers,
        "repeats": args.repeats,
        "warmup": args.warmup.min(queries.len()),
        "machine": machine,
        "kernel": format!("{kernel:?}"),
        "threads": object(per_thread),
        "peak_rss_bytes": peak_rss,
        "peak_rss_beyond_map_bytes": beyond_map,
        "loaded_queries_bytes": loaded_bytes,
        "worst_case": object(worst_cases),
        "limits": {
            "peak_madd_per_s_per_core": madd_peak,
            "peak_vpdpbusd_madd_per_s_per_core": vnni_peak,
            "peak_fma_per_s_per_core": fma_peak,
            "peak_matching_madd_per_s_per_core": matching_peak,
            "read_bytes_per_s_per_core": bandwidth,
        },
        "loadavg_at_end": std::fs::read_to_string("/proc/loadavg").map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" ")).unwrap_or_default(),
        "seconds": started.elapsed().as_secs_f64(),
    });

    print_summary(&report, &summaries);
    if let Some(out) = &args.out {
        let text = serde_json::to_string_pretty(&report)? + "\n";
        crate::atomic::write_atomically(out, |w| Ok(w.write_all(text.as_bytes())?))
            .with_context(|| format!("writing {}", out.display()))?;
        println!("report written to {}", out.display());
    }
    if let Some(path) = &args.baseline {
        let text = std::fs::read_to_string(path).with_context(|| format!("reading baseline {}", path.display()))?;
        let baseline: Value =
            serde_json::from_str(&text).with_context(|| format!("parsing baseline {}", path.display()))?;
        let (regressions, compared) = compare_p99(&report, &baseline, args.tolerance, args.min_delta_us);
        if compared == 0 {
            bail!("baseline {}: no (threads, stage) p99 in common with this run", path.display());
        }
        if !regressions.is_empty() {
            for r in &regressions {
                println!(
                    "REGRESSED {}: p99 {} us vs baseline {} us (+{:.1}%, tolerance {:.0}%)",
                    r.key,
                    r.current_us,
                    r.baseline_us,
                    100.0 * (r.current_us as f64 / r.baseline_us.max(1) as f64 - 1.0),
                    100.0 * args.tolerance
                );
            }
            println!("{} of {compared} p99s regressed against {}", regressions.len(), path.display());
            return Ok(ExitCode::from(2));
        }
        println!(
            "no p99 regressed beyond {:.0}% against {} ({compared} compared)",
            100.0 * args.tolerance,
            path.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len().saturating_sub(1) / 2).copied().unwrap_or(0.0)
}

fn print_summary(report: &Value, summaries: &[(usize, Vec<Percentiles>, f64, Vec<Percentiles>)]) {
    println!(
        "map {} ({} images, {} points), {} queries, k = {}, kernel {}, {} repeat(s)",
        report["map"].as_str().unwrap_or("?"),
        report["map_images"],
        report["map_points"],
        report["queries"],
        report["k"],
        report["kernel"].as_str().unwrap_or("?"),
        report["repeats"]
    );
    for (t, stats, qps, robust) in summaries {
        println!(
            "{t} thread(s): {qps:.1} queries/s; microseconds (matching, temporary_pose, semantic summed over candidates):"
        );
        println!("  {:<16} {:>9} {:>9} {:>9} {:>9}", "stage", "p50", "p90", "p99", "max");
        for (s, p) in STAGES.iter().zip(stats) {
            println!("  {s:<16} {:>9} {:>9} {:>9} {:>9}", p.p50, p.p90, p.p99, p.max);
        }
        if let Some(e) = robust.last() {
            println!(
                "  end_to_end over each query's median of the passes (stalls of one pass removed): p50 {} p90 {} p99 {} max {}",
                e.p50, e.p90, e.p99, e.max
            );
        }
        let limit = &report["threads"][t.to_string()]["candidates_wall_over_matching_limit"];
        if let (Some(p50), Some(p99)) = (limit["p50_ratio"].as_f64(), limit["p99_ratio"].as_f64()) {
            println!(
                "  candidates_wall over the time the matching peak allows for the matching work: p50 {p50:.2}x, p99 {p99:.2}x (per query: p50 {:.2}x, p99 {:.2}x)",
                limit["per_query"]["p50"].as_f64().unwrap_or(f64::NAN),
                limit["per_query"]["p99"].as_f64().unwrap_or(f64::NAN)
            );
        }
        let night = &report["threads"][t.to_string()]["night"];
        if night.is_object() {
            println!(
                "  night queries ({}, k = {}): end_to_end p50 {} p99 {} per pass, p99 {} over each query's median",
                night["queries"],
                night["k"],
                night["end_to_end"]["p50"],
                night["end_to_end"]["p99"],
                night["end_to_end_per_query_median"]["p99"]
            );
        }
        if let Some(cases) = report["worst_case"][t.to_string()].as_array() {
            for c in cases {
                println!(
                    "  worst case (k = {}, {} features, all outliers): {} us = {:.2} x p99",
                    c["k"],
                    c["features"],
                    c["end_to_end_us"],
                    c["ratio_to_p99"].as_f64().unwrap_or(0.0)
                );
            }
        }
    }
    println!(
        "peak RSS beyond the map: {} bytes (loaded queries {} bytes)",
        report["peak_rss_beyond_map_bytes"], report["loaded_queries_bytes"]
    );
}
