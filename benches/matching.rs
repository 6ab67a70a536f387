//! Matcher throughput: one query of 2048 SIFT-like (u8, 128-d) features against one db
//! image of 1000 features and against 30 such images, per kernel; also I8 and F16.
//!
//! `Throughput::Elements(n_query * n_db * dim)`: criterion's "elements/s" are
//! multiply-adds per second. After the criterion runs, a summary line per kernel compares
//! the matcher's own best time with the `PeakRates` of its instruction, measured in the same
//! process.
//!
//! The `pipeline_shape` case mimics one query of the city world: 730 query features (not
//! a multiple of the 64-query register tile) against 30 images of 982 descriptors, each
//! call drawing its images from a 32 MB pool so they come from memory, not the cache, and
//! passing the next image as the prefetch hint, as the localizer does.
//!
//! Run: `cargo bench --bench matching -- --warm-up-time 1 --measurement-time 3`

use criterion::{BenchmarkId, Criterion, Throughput};
use semloc::matching::{DescriptorKind, Kernel, MatchScratch, Matcher, PeakRates, PreparedQuery, RatioMatch};
use semloc::rng::SplitMix64;
use std::hint::black_box;
use std::time::Instant;

const N_QUERY: usize = 2048;
const N_DB: usize = 1000;
const DIM: usize = 128;

/// `n` stored descriptors of `kind` (I4, I2: random codes, two or four per byte).
fn descriptors(rng: &mut SplitMix64, kind: DescriptorKind, n: usize) -> Vec<u8> {
    if kind.is_packed() {
        return (0..n * kind.row_bytes(DIM)).map(|_| rng.below(256) as u8).collect();
    }
    (0..n * DIM)
        .flat_map(|_| match kind {
            // SIFT-like: small values dominate.
            DescriptorKind::U8 => vec![(rng.below(64) * rng.below(5)).min(255) as u8],
            DescriptorKind::I8 => vec![rng.below(256) as u8],
            DescriptorKind::F16 => (0x2c00 + rng.below(0x1000) as u16).to_le_bytes().to_vec(),
            DescriptorKind::I4 | DescriptorKind::I2 => unreachable!("returned above"),
        })
        .collect()
}

struct Setup {
    query: Vec<u8>,
    images: Vec<Vec<u8>>,
}

fn setup(kind: DescriptorKind, n_images: usize) -> Setup {
    let mut rng = SplitMix64::new(42);
    // Queries against I4 and I2 codes are int8.
    let query_kind = if kind.is_packed() { DescriptorKind::I8 } else { kind };
    let query = descriptors(&mut rng, query_kind, N_QUERY);
    let images = (0..n_images).map(|_| descriptors(&mut rng, kind, N_DB)).collect();
    Setup { query, images }
}

fn match_all(matcher: &mut Matcher, setup: &Setup, out: &mut [RatioMatch]) -> usize {
    let mut written = 0;
    for image in &setup.images {
        written += matcher.match_image(image, N_DB, 0.9, out).unwrap().written;
    }
    written
}

const SHAPE_QUERY: usize = 730;
const SHAPE_DB: usize = 982;
const SHAPE_POOL: usize = 256;

/// One pipeline-shaped query: 30 images from the pool, starting at `*next`.
fn match_shape(
    scratch: &mut MatchScratch,
    prepared: &PreparedQuery,
    pool: &[u8],
    next: &mut usize,
    out: &mut [RatioMatch],
) -> usize {
    let row = SHAPE_DB * DIM;
    let mut written = 0;
    for _ in 0..30 {
        let image = &pool[*next * row..(*next + 1) * row];
        *next = (*next + 1) % SHAPE_POOL;
        let upcoming = &pool[*next * row..(*next + 1) * row];
        written += scratch.match_image_prefetching(prepared, image, SHAPE_DB, 0.9, out, upcoming).unwrap().written;
    }
    written
}

fn main() {
    let mut criterion = Criterion::default().configure_from_args();
    let kernels: Vec<Kernel> = Kernel::available().collect();
    let mut summary = Vec::new();
    let mut shape_summary = Vec::new();
    let cases = [
        (DescriptorKind::U8, 1),
        (DescriptorKind::U8, 30),
        (DescriptorKind::I8, 1),
        (DescriptorKind::I4, 1),
        (DescriptorKind::I2, 1),
        (DescriptorKind::F16, 1),
    ];
    for (kind, n_images) in cases {
        let setup = setup(kind, n_images);
        let madds = (N_QUERY * N_DB * DIM * n_images) as u64;
        let mut group = criterion.benchmark_group(format!("match_{kind:?}_2048x{n_images}x1000"));
        group.throughput(Throughput::Elements(madds));
        group.sample_size(10);
        for &kernel in &kernels {
            if kernel == Kernel::Scalar && n_images > 1 {
                continue; // seconds per iteration; the 1-image case shows its rate
            }
            let mut matcher = Matcher::new(N_QUERY, DIM, kind, kernel);
            matcher.set_query(&setup.query, N_QUERY).unwrap();
            let mut out = vec![RatioMatch::default(); N_QUERY];
            group.bench_function(BenchmarkId::from_parameter(kernel.name()), |b| {
                b.iter(|| black_box(match_all(&mut matcher, &setup, &mut out)))
            });
            // Our own best-of-N for the summary.
            let mut best = f64::INFINITY;
            for _ in 0..5 {
                let start = Instant::now();
                black_box(match_all(&mut matcher, &setup, &mut out));
                best = best.min(start.elapsed().as_secs_f64());
            }
            summary.push((kind, n_images, kernel, madds as f64 / best, best));
        }
        group.finish();
    }
    {
        let mut rng = SplitMix64::new(9);
        let query = descriptors(&mut rng, DescriptorKind::U8, SHAPE_QUERY);
        let pool = descriptors(&mut rng, DescriptorKind::U8, SHAPE_DB * SHAPE_POOL);
        let madds = (SHAPE_QUERY * SHAPE_DB * DIM * 30) as u64;
        let mut group = criterion.benchmark_group("pipeline_shape_U8_730x30x982");
        group.throughput(Throughput::Elements(madds));
        group.sample_size(10);
        for &kernel in kernels.iter().filter(|k| **k != Kernel::Scalar) {
            let mut prepared = PreparedQuery::new(8192, DIM, DescriptorKind::U8, kernel);
            prepared.set(&query, SHAPE_QUERY).unwrap();
            let mut scratch = MatchScratch::for_query(&prepared);
            let mut out = vec![RatioMatch::default(); 4096];
            let mut next = 0;
            group.bench_function(BenchmarkId::from_parameter(kernel.name()), |b| {
                b.iter(|| black_box(match_shape(&mut scratch, &prepared, &pool, &mut next, &mut out)))
            });
            let mut best = f64::INFINITY;
            for _ in 0..5 {
                let start = Instant::now();
                black_box(match_shape(&mut scratch, &prepared, &pool, &mut next, &mut out));
                best = best.min(start.elapsed().as_secs_f64());
            }
            shape_summary.push((kernel, madds as f64 / best, best));
        }
        group.finish();
    }
    criterion.final_summary();
    println!("\nmatcher vs. peak multiply-add rate of the same instruction (one core):");
    for &kernel in &kernels {
        let peaks = PeakRates::measure(kernel);
        let (int_peak, fma_peak) = (peaks.madd, peaks.fma);
        println!(
            "  {:<10} peak {:>7.1} G int madd/s ({}), {:>7.1} G f32 FMA/s",
            kernel.name(),
            int_peak / 1e9,
            match kernel {
                Kernel::Avx512Vnni => "vpdpbusd zmm",
                Kernel::Amx => "tdpbusd tmm",
                Kernel::Avx2 => "vpmaddwd+vpaddd ymm",
                Kernel::NeonDotprod => "udot v.4s",
                Kernel::Neon => "umull+uadalp v.8h",
                Kernel::Scalar => "scalar i32, nominal",
            },
            fma_peak / 1e9
        );
        for &(kind, n_images, k, rate, seconds) in summary.iter().filter(|s| s.2 == kernel) {
            // The instruction this kind's matcher is built on, named where it is not the
            // kernel's integer multiply-add or FMA above.
            let of = if kind.matched_as_codes(kernel) { " (vpmaddubsw+vpaddw ymm)" } else { "" };
            let peak = peaks.matching(kind);
            let _ = k;
            println!(
                "    {kind:?} 2048 x {n_images:>2} x 1000: {:>8.3} ms, {:>7.1} G madd/s = {:>5.1}% of peak{of}",
                seconds * 1e3,
                rate / 1e9,
                100.0 * rate / peak
            );
        }
        for &(_, rate, seconds) in shape_summary.iter().filter(|s| s.0 == kernel) {
            println!(
                "    U8 pipeline shape 730 x 30 x 982 (from memory): {:>8.3} ms, {:>7.1} G madd/s = {:>5.1}% of peak",
                seconds * 1e3,
                rate / 1e9,
                100.0 * rate / int_peak
            );
        }
    }
}
