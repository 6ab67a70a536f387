//! Latency measurement shared by `map-tools bench` and the criterion benches: percentiles
//! of the localizer's per-stage timings, the adversarial worst-case query, the process's
//! peak memory, the machine's description and limits, and the p99 regression gate.
//!
//! Every time is in microseconds. Percentiles are nearest-rank on the sorted samples
//! (`p50` of 1, 2, 3, 4 is 2), so every reported value is one query's real time.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use semloc::geometry::Camera;
use semloc::map::Map;
use semloc::pipeline::{Localization, Localizer, StageTimings};
use semloc::rng::SplitMix64;
use serde_json::{Map as JsonMap, Value, json};

use crate::dataset::DatasetPaths;
use crate::import::colmap_db::{ColmapDatabase, FeatureSource};
use crate::import::colmap_model::read_model;
use crate::import::global::read_global_descriptors;
use crate::import::labels::{LabelFormat, label_path, read_label_png, sample_label};
use crate::localize::LoadedQuery;
use crate::model::{ImageDef, LabelImage};
use crate::pack::{PackOptions, PackSources, compile, write::write_packed};

/// The stages reported, in pipeline order, as JSON keys.
///
/// - `retrieval`, `pooling`, `final_ransac`, `refinement`, `integrity` (evidence, second
///   mode, covariance and confidence), `total`: wall time, as the
///   localizer's [`StageTimings`] measures them.
/// - `matching`, `temporary_pose`, `semantic`: SUMMED over the candidates (CPU time across
///   the worker threads, so with 2 threads they may exceed the wall time they took).
/// - `projection`: wall time of a compressed map's projection of the query's descriptors into
///   its code (0 for other maps), on both workers; part of `candidates_wall`.
/// - `candidates_wall`: wall time of the parallel per-candidate phase (query preparation,
///   then matching, temporary pose and semantic score of every candidate).
/// - `end_to_end`: wall time around the `localize` call, measured by the bench.
pub const STAGES: [&str; 12] = [
    "retrieval",
    "projection",
    "matching",
    "temporary_pose",
    "semantic",
    "candidates_wall",
    "pooling",
    "final_ransac",
    "refinement",
    "integrity",
    "total",
    "end_to_end",
];

/// The index of the stage `name` in [`STAGES`]. Called in a constant (`const {
/// stage_index("matching") }`), a name that is not a stage stops the build.
pub const fn stage_index(name: &str) -> usize {
    let mut i = 0;
    while i < STAGES.len() {
        let (stage, name) = (STAGES[i].as_bytes(), name.as_bytes());
        if stage.len() == name.len() {
            let mut k = 0;
            while k < stage.len() && stage[k] == name[k] {
                k += 1;
            }
            if k == stage.len() {
                return i;
            }
        }
        i += 1;
    }
    panic!("not a stage of STAGES")
}

/// The values of [`STAGES`] of one query; `end_to_end_us` is the bench's own wall time.
pub fn stage_values(t: &StageTimings, end_to_end_us: u64) -> [u64; STAGES.len()] {
    [
        t.retrieval_us,
        t.projection_us,
        t.matching_us,
        t.temporary_pose_us,
        t.semantic_us,
        t.candidates_wall_us,
        t.pooling_us,
        t.final_ransac_us,
        t.refinement_us,
        t.integrity_us,
        t.total_us,
        end_to_end_us,
    ]
}

/// p50, p90, p99 and max of a sample, microseconds (nearest rank).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Percentiles {
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// Largest value.
    pub max: u64,
}

impl Percentiles {
    /// Percentiles of `values` (any order); all zero for an empty sample.
    pub fn of(values: &[u64]) -> Self {
        let mut v = values.to_vec();
        v.sort_unstable();
        let rank = |p: f64| nearest_rank(&v, p).unwrap_or(0);
        Self { p50: rank(0.5), p90: rank(0.9), p99: rank(0.99), max: v.last().copied().unwrap_or(0) }
    }

    /// The element-wise median over repeats (the middle one; the lower middle for an even
    /// count), so one noisy repeat moves no statistic.
    pub fn median_of(repeats: &[Percentiles]) -> Self {
        let pick = |f: fn(&Percentiles) -> u64| -> u64 {
            let mut v: Vec<u64> = repeats.iter().map(f).collect();
            v.sort_unstable();
            v.get(v.len().saturating_sub(1) / 2).copied().unwrap_or(0)
        };
        Self { p50: pick(|p| p.p50), p90: pick(|p| p.p90), p99: pick(|p| p.p99), max: pick(|p| p.max) }
    }

    /// `{"p50": .., "p90": .., "p99": .., "max": ..}`.
    pub fn to_json(&self) -> Value {
        json!({ "p50": self.p50, "p90": self.p90, "p99": self.p99, "max": self.max })
    }
}

/// Nearest rank on a sorted sample: the smallest value with at least a share `p` of the
/// sample at or below it; `None` for an empty sample.
fn nearest_rank<T: Copy>(sorted: &[T], p: f64) -> Option<T> {
    let index = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len().max(1)) - 1;
    sorted.get(index).copied()
}

/// The candidate phase against the machine's limit for its matching work, over one pass:
/// per query, `limit` is the time its matching multiply-adds take at `peak_per_core`
/// multiply-adds per second on each of `threads` cores (the phase's other work, temporary
/// poses and semantic scores, counts as overhead). Reports, as JSON, the limit's
/// percentiles (microseconds), the phase's p50 over the limit's p50 and its p99 over the
/// limit's p99 (`p50_ratio`, `p99_ratio`), and the percentiles of each query's own ratio
/// (`per_query`; queries without matching work are left out).
pub fn candidates_over_limit(pass: &Pass, peak_per_core: f64, threads: usize) -> Value {
    let wall = const { stage_index("candidates_wall") };
    let rate = peak_per_core * threads.max(1) as f64;
    let limits: Vec<f64> = pass.matching_madds_per_query.iter().map(|m| m / rate * 1e6).collect();
    let limit_us = Percentiles::of(&limits.iter().map(|l| l.round() as u64).collect::<Vec<_>>());
    let phase = Percentiles::of(&pass.stages.iter().map(|v| v[wall]).collect::<Vec<_>>());
    let mut ratios: Vec<f64> =
        pass.stages.iter().zip(&limits).filter(|(_, l)| **l > 0.0).map(|(v, l)| v[wall] as f64 / l).collect();
    ratios.sort_by(f64::total_cmp);
    let rank = |p: f64| nearest_rank(&ratios, p);
    let over = |a: u64, b: u64| (b > 0).then(|| a as f64 / b as f64);
    json!({
        "limit_us": limit_us.to_json(),
        "p50_ratio": over(phase.p50, limit_us.p50),
        "p99_ratio": over(phase.p99, limit_us.p99),
        "per_query": { "p50": rank(0.5), "p90": rank(0.9), "p99": rank(0.99), "max": ratios.last() },
    })
}

/// One pass over a query set.
#[derive(Clone, Debug, Default)]
pub struct Pass {
    /// Per query, the [`STAGES`] values.
    pub stages: Vec<[u64; STAGES.len()]>,
    /// Per entry of `stages`, whether the query is a night query (`bench --night-k`).
    pub night: Vec<bool>,
    /// Wall time of the pass, seconds.
    pub wall_secs: f64,
    /// Queries localized.
    pub localized: usize,
    /// Queries the localizer refused (malformed input).
    pub refused: usize,
    /// Descriptor multiply-adds of the matching stage, summed (query features x database
    /// features x dimension per candidate).
    pub matching_madds: f64,
    /// Per entry of `stages`, the query's matching multiply-adds.
    pub matching_madds_per_query: Vec<f64>,
    /// Multiply-adds of retrieval (database images x reduced dimension, plus the PCA
    /// projection source dimension x reduced dimension), summed.
    pub retrieval_fmas: f64,
    /// Bytes of global descriptors read by retrieval, summed.
    pub retrieval_bytes: f64,
    /// Final RANSAC iterations, summed.
    pub final_iterations: u64,
    /// Queries marked degraded (a deadline passed or a work budget cut candidates).
    pub degraded: usize,
    /// Largest matching work of one query, descriptor pairs (query features x database
    /// features, summed over its candidates): compare with
    /// `LocalizerConfig::matching_budget_pairs`.
    pub max_matching_pairs: u64,
    /// Refused queries by reason.
    pub refusals: std::collections::BTreeMap<String, usize>,
}

impl Pass {
    /// Percentiles of each stage, in [`STAGES`] order.
    pub fn percentiles(&self) -> Vec<Percentiles> {
        (0..STAGES.len()).map(|s| Percentiles::of(&self.stages.iter().map(|v| v[s]).collect::<Vec<_>>())).collect()
    }

    /// Sum of one stage over the queries, microseconds.
    pub fn stage_sum(&self, stage: usize) -> u64 {
        self.stages.iter().map(|v| v.get(stage).copied().unwrap_or(0)).sum()
    }
}

/// Percentiles over the queries of each query's *median* over the passes, per stage in
/// [`STAGES`] order. A stall that hits one query in one pass (scheduling, a host-side
/// page fault on a shared virtual machine) moves the per-pass percentiles, not this; it
/// measures the work each query needs. Passes must hold the same queries in the same
/// order (they do: refusals are deterministic).
pub fn per_query_median(passes: &[Pass]) -> Vec<Percentiles> {
    per_query_median_of(passes, |_| true)
}

/// End to end over the night queries of each pass (`bench --night-k`): the median over the
/// passes of each pass's percentiles, and the percentiles of each query's median.
pub fn night_end_to_end(passes: &[Pass]) -> (Percentiles, Percentiles) {
    let end = STAGES.len() - 1;
    let per_pass: Vec<Percentiles> = passes
        .iter()
        .map(|p| {
            let values: Vec<u64> = p.stages.iter().zip(&p.night).filter(|(_, n)| **n).map(|(v, _)| v[end]).collect();
            Percentiles::of(&values)
        })
        .collect();
    let night = passes.first().map(|p| p.night.clone()).unwrap_or_default();
    let robust = per_query_median_of(passes, |q| night.get(q).copied().unwrap_or(false));
    (Percentiles::median_of(&per_pass), robust[end])
}

/// [`per_query_median`] over the queries `keep` accepts (by index in the pass).
fn per_query_median_of(passes: &[Pass], keep: impl Fn(usize) -> bool) -> Vec<Percentiles> {
    let queries = passes.iter().map(|p| p.stages.len()).min().unwrap_or(0);
    (0..STAGES.len())
        .map(|s| {
            let medians: Vec<u64> = (0..queries)
                .filter(|&q| keep(q))
                .map(|q| {
                    let mut v: Vec<u64> = passes.iter().map(|p| p.stages[q][s]).collect();
                    v.sort_unstable();
                    v[(v.len() - 1) / 2]
                })
                .collect();
            Percentiles::of(&medians)
        })
        .collect()
}

/// How many candidates each query retrieves: `k`, or `night_k` for the queries flagged in
/// `night` (the paper's k = 50 at night).
#[derive(Clone, Debug)]
pub struct Candidates {
    /// Candidates of a day query.
    pub k: usize,
    /// Candidates of a night query, `None` for `k` everywhere.
    pub night_k: Option<usize>,
    /// Per query (in the order of the queries given to [`run_pass`]), whether it is a night
    /// query.
    pub night: Vec<bool>,
}

/// Localizes every query once and records the timings and the work done. The work
/// counters are computed after each query, outside the timed call.
pub fn run_pass<D: AsRef<[u8]> + Sync>(
    localizer: &mut Localizer<D, &Map<D>>,
    map: &Map<D>,
    queries: &[LoadedQuery],
    candidates: &Candidates,
) -> Pass {
    let mut pass = Pass { stages: Vec::with_capacity(queries.len()), ..Pass::default() };
    let started = Instant::now();
    for (index, q) in queries.iter().enumerate() {
        let night = candidates.night.get(index).copied().unwrap_or(false);
        let k = if night { candidates.night_k.unwrap_or(candidates.k) } else { candidates.k };
        if localizer.config().k != k {
            localizer.set_k(k);
        }
        let query = q.as_query();
        let t = Instant::now();
        let result = localizer.localize(&query);
        let end_to_end = t.elapsed().as_micros() as u64;
        match result {
            Ok(loc) => {
                pass.stages.push(stage_values(&loc.timings, end_to_end));
                pass.night.push(night);
                pass.localized += usize::from(loc.success());
                pass.final_iterations += u64::from(loc.iterations);
                pass.degraded += usize::from(loc.degraded);
                let (madds, fmas, bytes) = work_of(map, localizer, q, &loc);
                let dim = f64::from(map.meta().descriptor_dim.get()).max(1.0);
                pass.max_matching_pairs = pass.max_matching_pairs.max((madds / dim) as u64);
                pass.matching_madds += madds;
                pass.matching_madds_per_query.push(madds);
                pass.retrieval_fmas += fmas;
                pass.retrieval_bytes += bytes;
            }
            Err(e) => {
                pass.refused += 1;
                *pass.refusals.entry(e.to_string()).or_default() += 1;
            }
        }
    }
    pass.wall_secs = started.elapsed().as_secs_f64();
    pass
}

/// (matching multiply-adds, retrieval FMAs, retrieval bytes) of one localized query.
fn work_of<D: AsRef<[u8]> + Sync>(
    map: &Map<D>,
    localizer: &Localizer<D, &Map<D>>,
    q: &LoadedQuery,
    loc: &Localization,
) -> (f64, f64, f64) {
    let meta = map.meta();
    let dim = f64::from(meta.descriptor_dim.get());
    let features = q.keypoints.len().min(localizer.config().capacities.max_query_features) as f64;
    let madds = loc
        .candidates
        .iter()
        .filter_map(|c| map.image_observations(c.image as usize))
        .map(|(obs, _)| features * obs.len() as f64 * dim)
        .sum();
    if q.candidates.is_some() || q.global.is_none() {
        return (madds, 0.0, 0.0);
    }
    let images = map.images().len() as f64;
    let global_dim = f64::from(meta.global_dim.get());
    let pca = if map.pca().is_some() { f64::from(meta.global_source_dim.get()) * global_dim } else { 0.0 };
    (madds, images * global_dim + pca, images * global_dim * 4.0)
}

/// The adversarial query: `features` keypoints drawn uniformly over the image, each with
/// a descriptor copied from a random observation of the `k` database images the query's
/// global descriptor retrieves. Every descriptor then has an exact match in some candidate
/// (the ratio test passes), but at a random keypoint, so every 2D-3D match is a geometric
/// outlier and every RANSAC runs to its iteration budget. The global descriptor is a
/// random database image's own (random normal values on a PCA map, whose stored
/// descriptors are reduced); the label image is random.
///
/// Uniformly random descriptors would be the obvious choice, but they fail the ratio
/// test against real map descriptors: nothing reaches the pose stages and the "worst
/// case" measures matching alone.
pub fn worst_case_query<D: AsRef<[u8]>>(
    map: &Map<D>,
    camera: Camera,
    label_size: (u32, u32),
    features: usize,
    k: usize,
    seed: u64,
) -> Result<LoadedQuery> {
    let mut rng = SplitMix64::new(seed);
    let meta = map.meta();
    let row_bytes = map.query_descriptor_row_bytes();
    let images = map.images().len();
    if images == 0 || row_bytes == 0 {
        bail!("the map has no images or no descriptors");
    }
    let source_dim = meta.global_source_dim.get() as usize;
    let dim = meta.global_dim.get() as usize;
    let mut candidates: Vec<u32> = Vec::new();
    let global = match map.global_descriptors() {
        Some(database) if dim > 0 => {
            let pick = rng.below(images as u32) as usize;
            let (global, reduced) = match (map.pca(), map.global_descriptor(pick)) {
                (None, Some(own)) => {
                    let own: Vec<f32> = own.iter().map(|v| v.get()).collect();
                    (own.clone(), own)
                }
                (pca, _) => {
                    let global: Vec<f32> = (0..source_dim).map(|_| rng.normal() as f32).collect();
                    let mut reduced = vec![0.0; dim];
                    match pca {
                        Some((mean, components)) => {
                            semloc::retrieval::project_pca(mean, components, source_dim, dim, &global, &mut reduced)
                                .map_err(|e| anyhow::anyhow!("PCA projection: {e:?}"))?
                        }
                        None => reduced.copy_from_slice(&global[..dim]),
                    }
                    (global, reduced)
                }
            };
            let mut reduced = reduced;
            semloc::retrieval::normalize(&mut reduced);
            let mut retriever = semloc::retrieval::Retriever::new(k.max(1), semloc::retrieval::Kernel::detect());
            let top =
                retriever.top_k(&reduced, database, dim, k.max(1)).map_err(|e| anyhow::anyhow!("retrieval: {e:?}"))?;
            candidates.extend(top.iter().map(|c| c.image));
            Some(global)
        }
        _ => None,
    };
    if candidates.is_empty() {
        candidates.extend((0..k.max(1).min(images)).map(|_| rng.below(images as u32)));
    }
    let (w, h) = (camera.width as f64, camera.height as f64);
    let keypoints = (0..features).map(|_| [(rng.next_f64() * w) as f32, (rng.next_f64() * h) as f32]).collect();
    let mut descriptors = Vec::with_capacity(features * row_bytes);
    for _ in 0..features {
        let image = candidates[rng.below(candidates.len() as u32) as usize];
        let rows = map.image_observations(image as usize).map(|(_, d)| d).filter(|d| d.len() >= row_bytes);
        match rows {
            Some(rows) => {
                let row = rng.below((rows.len() / row_bytes) as u32) as usize;
                descriptors.extend_from_slice(&rows[row * row_bytes..(row + 1) * row_bytes]);
            }
            None => descriptors.extend((0..row_bytes).map(|_| rng.below(128) as u8)),
        }
    }
    let (lw, lh) = (label_size.0.max(1), label_size.1.max(1));
    let labels = LabelImage {
        width: lw,
        height: lh,
        data: (0..lw as usize * lh as usize).map(|_| rng.below(19) as u8).collect(),
    };
    Ok(LoadedQuery {
        name: "worst-case".into(),
        camera,
        keypoints,
        descriptors,
        labels: Some(labels),
        global,
        candidates: None,
        prior: None,
    })
}

/// A field of `/proc/self/status` in bytes (`VmHWM`, `VmRSS`, `RssAnon`, ...); `None`
/// where the file does not exist (not Linux) or lacks the field.
pub fn proc_status_bytes(field: &str) -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.split(':').next() == Some(field))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
}

/// The machine: CPU model, logical cores, kernel release.
pub fn machine() -> Value {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split(':').nth(1))
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|| "unknown".into());
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0);
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into());
    let load = std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_default();
    json!({ "cpu_model": model, "cores": cores, "kernel": kernel, "loadavg_at_start": load })
}

/// Sustained read bandwidth of one core over `bytes` (well beyond the last-level cache),
/// bytes per second, best of three passes.
pub fn read_bandwidth(bytes: usize) -> f64 {
    let words = vec![1u64; bytes / 8];
    let mut best = f64::INFINITY;
    for _ in 0..3 {
        let t = Instant::now();
        // Four independent sums, so the adds do not serialise and the loads dominate.
        let mut acc = [0u64; 4];
        for chunk in words.chunks_exact(4) {
            for (a, v) in acc.iter_mut().zip(chunk) {
                *a = a.wrapping_add(*v);
            }
        }
        std::hint::black_box(acc);
        best = best.min(t.elapsed().as_secs_f64());
    }
    (words.len() * 8) as f64 / best
}

/// A p99 that grew beyond the tolerance.
#[derive(Clone, Debug, PartialEq)]
pub struct Regression {
    /// `threads.<n>.<stage>` or `worst_case.<n>`.
    pub key: String,
    /// Baseline p99, microseconds.
    pub baseline_us: u64,
    /// Current p99, microseconds.
    pub current_us: u64,
}

/// Compares the p99 of every (thread count, stage) pair present in both reports: a pair
/// regressed when `current > baseline * (1 + tolerance)` and the growth exceeds
/// `min_delta_us` (so a 30 us stage going to 40 us on a shared machine is not a failure).
/// Returns the regressions and the number of pairs compared.
pub fn compare_p99(current: &Value, baseline: &Value, tolerance: f64, min_delta_us: u64) -> (Vec<Regression>, usize) {
    let mut regressions = Vec::new();
    let mut compared = 0;
    let Some(threads) = current.get("threads").and_then(Value::as_object) else { return (regressions, 0) };
    for (t, cur) in threads {
        let Some(base) = baseline.get("threads").and_then(|b| b.get(t)) else { continue };
        for stage in STAGES {
            let p99 = |v: &Value| {
                v.get("stages").and_then(|s| s.get(stage)).and_then(|s| s.get("p99")).and_then(Value::as_u64)
            };
            let (Some(c), Some(b)) = (p99(cur), p99(base)) else { continue };
            compared += 1;
            if c as f64 > b as f64 * (1.0 + tolerance) && c.saturating_sub(b) > min_delta_us {
                regressions.push(Regression { key: format!("threads.{t}.{stage}"), baseline_us: b, current_us: c });
            }
        }
    }
    (regressions, compared)
}

/// Builds a JSON object from `(key, value)` pairs, in order.
pub fn object(pairs: impl IntoIterator<Item = (String, Value)>) -> Value {
    Value::Object(pairs.into_iter().collect::<JsonMap<String, Value>>())
}

/// Packs a dataset folder (the [`DatasetPaths`] layout: sfm/, database.db, labels/,
/// global descriptors) into map bytes in memory, with the default pack options, for
/// [`Map::from_bytes`]: what `map-tools pack --dataset DIR` writes, without the file.
pub fn pack_dataset_in_memory(dir: &Path) -> Result<Vec<u8>> {
    let ds = DatasetPaths::new(dir);
    let recon = read_model(&ds.sfm).with_context(|| format!("reading the SfM model {}", ds.sfm.display()))?;
    let mut source =
        ColmapDatabase::open(&ds.database).with_context(|| format!("opening {}", ds.database.display()))?;
    let mut features = |img: &ImageDef| source.features_by_name(&img.name);
    let cameras = &recon.cameras;
    let labels_dir = ds.labels.clone();
    let load_labels = |img: &ImageDef| -> Result<Box<dyn Fn([f64; 2]) -> u8>> {
        let path = label_path(&labels_dir, &img.name);
        if !path.exists() {
            bail!("label image {} for database image {} is missing", path.display(), img.name);
        }
        let label = read_label_png(&path, LabelFormat::TrainIds)?;
        let cam =
            cameras.get(&img.camera_id).with_context(|| format!("camera {} of image {}", img.camera_id, img.name))?;
        let (w, h) = (cam.width as u32, cam.height as u32);
        Ok(Box::new(move |xy: [f64; 2]| sample_label(&label, w, h, xy)))
    };
    let global = if ds.global.exists() {
        Some(read_global_descriptors(&ds.global).with_context(|| format!("reading {}", ds.global.display()))?)
    } else {
        None
    };
    let has_labels = ds.labels.exists();
    let sources = PackSources {
        features: &mut features,
        labels: if has_labels { Some(&load_labels) } else { None },
        global: global.as_ref(),
    };
    let packed = compile(&recon, sources, &PackOptions::default())?;
    let mut bytes = Vec::new();
    write_packed(&packed, r#"{"tool":"map_tools::bench::pack_dataset_in_memory"}"#, &mut bytes)?;
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let p = Percentiles::of(&[4, 1, 3, 2]);
        assert_eq!(p, Percentiles { p50: 2, p90: 4, p99: 4, max: 4 });
        let hundred: Vec<u64> = (1..=100).collect();
        let p = Percentiles::of(&hundred);
        assert_eq!((p.p50, p.p90, p.p99, p.max), (50, 90, 99, 100));
        assert_eq!(Percentiles::of(&[]), Percentiles::default());
    }

    #[test]
    fn median_of_repeats_ignores_one_outlier() {
        let a = Percentiles { p50: 10, p90: 20, p99: 30, max: 40 };
        let noisy = Percentiles { p50: 100, p90: 200, p99: 300, max: 400 };
        assert_eq!(Percentiles::median_of(&[a, noisy, a]), a);
    }

    #[test]
    fn per_query_median_drops_a_stall_that_hits_one_pass() {
        let pass = |stalled: Option<usize>| Pass {
            stages: (0..100u64)
                .map(|q| [q + 1 + if Some(q as usize) == stalled { 10_000 } else { 0 }; STAGES.len()])
                .collect(),
            ..Pass::default()
        };
        // Each pass stalls a different query: every per-pass max is 10,000 off.
        let passes = [pass(Some(3)), pass(Some(50)), pass(Some(97))];
        assert!(passes.iter().all(|p| p.percentiles()[9].max > 10_000));
        let robust = per_query_median(&passes);
        assert_eq!((robust[9].p50, robust[9].p99, robust[9].max), (50, 99, 100));
    }

    #[test]
    fn candidate_phase_is_compared_with_the_time_its_matching_needs_at_the_peak() {
        let wall = const { stage_index("candidates_wall") };
        // Query q: (q + 1) M multiply-adds, a phase of 3 (q + 1) ms; one query without work.
        let mut stages: Vec<[u64; STAGES.len()]> = (0..100u64)
            .map(|q| {
                let mut v = [0; STAGES.len()];
                v[wall] = 3_000 * (q + 1);
                v
            })
            .collect();
        stages.push([0; STAGES.len()]);
        let mut madds: Vec<f64> = (0..100).map(|q| (q + 1) as f64 * 1e6).collect();
        madds.push(0.0);
        let pass = Pass { stages, matching_madds_per_query: madds, ..Pass::default() };
        // 1e9 multiply-adds per second per core on two cores: (q + 1) M take (q + 1) / 2 ms.
        let v = candidates_over_limit(&pass, 1e9, 2);
        assert_eq!(v["limit_us"]["p50"], 25_000, "the 51st of 101 limits, 50 M at 2e9 per second");
        assert_eq!(v["limit_us"]["p99"], 49_500, "the 100th");
        assert_eq!(v["p50_ratio"].as_f64().unwrap(), 6.0);
        assert_eq!(v["p99_ratio"].as_f64().unwrap(), 6.0);
        // Every query with work needs 6x its limit; the one without is left out.
        for p in ["p50", "p90", "p99", "max"] {
            assert_eq!(v["per_query"][p].as_f64().unwrap(), 6.0, "{p}");
        }
        let empty = candidates_over_limit(&Pass::default(), 1e9, 2);
        assert!(empty["p50_ratio"].is_null() && empty["per_query"]["p99"].is_null());
    }

    #[test]
    fn p99_gate_uses_tolerance_and_floor() {
        let report = |p99: u64| json!({ "threads": { "1": { "stages": { "total": { "p99": p99 } } } } });
        let (r, n) = compare_p99(&report(1100), &report(1000), 0.10, 0);
        assert_eq!((r.len(), n), (0, 1), "exactly 10% is within tolerance");
        let (r, _) = compare_p99(&report(1101), &report(1000), 0.10, 0);
        assert_eq!(r, vec![Regression { key: "threads.1.total".into(), baseline_us: 1000, current_us: 1101 }]);
        let (r, _) = compare_p99(&report(40), &report(30), 0.10, 50);
        assert!(r.is_empty(), "growth below the absolute floor is noise");
    }
}
