//! The query's projection into a compressed map's code (`pack --descriptors pca128-int2`:
//! 128 u8 dimensions into 128 int8 values, 128 x 128 f32 products per descriptor) of 730
//! descriptors (one query of the city world, as the matching bench's `pipeline_shape`),
//! one core, per kernel.
//!
//! `Throughput::Elements(descriptors * 128 * 128)`: criterion's "elements/s" are f32 FMAs
//! per second. A summary line per kernel compares its best time with `peak_fma_rate`.
//!
//! Run: `cargo bench --bench projection -- --warm-up-time 1 --measurement-time 3`

use criterion::{BenchmarkId, Criterion, Throughput};
use semloc::matching::{DescriptorKind, DescriptorProjector, Kernel, peak_fma_rate};
use semloc::rng::SplitMix64;
use std::hint::black_box;
use std::time::Instant;
use zerocopy::little_endian::F32;

const DESCRIPTORS: usize = 730;
const DIM: usize = 128;

fn main() {
    let mut criterion = Criterion::default().configure_from_args();
    let mut rng = SplitMix64::new(5);
    let mean: Vec<F32> = (0..DIM).map(|_| F32::new(rng.below(60) as f32)).collect();
    let components: Vec<F32> = (0..DIM * DIM).map(|_| F32::new((rng.next_f64() - 0.5) as f32 * 0.2)).collect();
    let descriptors: Vec<u8> = (0..DESCRIPTORS * DIM).map(|_| rng.below(256) as u8).collect();
    let fmas = (DESCRIPTORS * DIM * DIM) as u64;
    let mut summary = Vec::new();
    let mut group = criterion.benchmark_group(format!("projection_U8x{DIM}_to_{DIM}_{DESCRIPTORS}"));
    group.throughput(Throughput::Elements(fmas));
    group.sample_size(20);
    for kernel in Kernel::available() {
        let mut projector = DescriptorProjector::new(DescriptorKind::U8, &mean, &components, 4.0, DESCRIPTORS, kernel);
        group.bench_function(BenchmarkId::from_parameter(kernel.name()), |b| {
            b.iter(|| black_box(projector.project(&descriptors, DESCRIPTORS).unwrap().len()))
        });
        let mut best = f64::INFINITY;
        for _ in 0..20 {
            let start = Instant::now();
            black_box(projector.project(&descriptors, DESCRIPTORS).unwrap().len());
            best = best.min(start.elapsed().as_secs_f64());
        }
        summary.push((kernel, best));
    }
    group.finish();
    criterion.final_summary();
    println!("\nprojection of {DESCRIPTORS} descriptors, {DIM} x {DIM}, best of 20, one core:");
    for (kernel, seconds) in summary {
        let rate = fmas as f64 / seconds;
        println!(
            "  {:<10} {:>8.1} us, {:>6.1} G FMA/s = {:>5.1}% of peak ({:.1} G FMA/s)",
            kernel.name(),
            seconds * 1e6,
            rate / 1e9,
            100.0 * rate / peak_fma_rate(kernel),
            peak_fma_rate(kernel) / 1e9
        );
    }
}
