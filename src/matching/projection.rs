//! Query descriptors into a map's compressed code: `int8(round(W (x - mean) / scale))`,
//! the same projection `map-tools pack --descriptors pcaN` applied to the database
//! descriptors, so that codes are matched against codes by the int8 kernels.
//!
//! The dot products run through the retrieval kernels in their canonical order, so a
//! query's code is the same bits on every CPU. The speed is the tail's (a query has up to
//! a few thousand descriptors, each 128 x 128 products for `pca128-int2`): descriptors are
//! projected four at a time, which keeps four independent chains of products in flight and
//! reads each component row once for the four (sixteen chains with AVX-512: four component
//! rows at once, their sums reduced together); the rounding avoids libm and runs as vector
//! instructions with AVX2 and AVX-512; and, each code depending on its own descriptor
//! alone, the localizer's two workers take half of the descriptors each. Numbers:
//! docs/PERFORMANCE.md, "The query's projection".

use std::sync::Mutex;

use zerocopy::little_endian::F32;

use super::{DescriptorKind, f16_to_f32};
use crate::sys::simd::{self, Kernel};
use crate::sys::workers::{Workers, both_halves};

/// Fewest descriptors worth handing half of to the second worker (a job's hand-off costs a
/// few microseconds; 32 descriptors are about 50 us of work).
const PARALLEL_MIN_DESCRIPTORS: usize = 64;

/// Why descriptors could not be projected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ProjectionError {
    /// The byte count is not `count` rows of the source encoding, or `count` exceeds the
    /// capacity.
    #[error("{got} bytes for {count} descriptors of {row_bytes} bytes (capacity {capacity})")]
    Bytes {
        /// Bytes given.
        got: usize,
        /// Descriptors.
        count: usize,
        /// Bytes per source descriptor.
        row_bytes: usize,
        /// Descriptors the projector has room for.
        capacity: usize,
    },
}

/// Projects source descriptors into the map's int8 code, with every buffer allocated in
/// [`DescriptorProjector::new`].
#[derive(Clone, Debug)]
pub struct DescriptorProjector {
    source_kind: DescriptorKind,
    source_dim: usize,
    dim: usize,
    scale: f32,
    kernel: Kernel,
    mean: Vec<f32>,
    components: Vec<F32>,
    /// Per half of the rows (see [`DescriptorProjector::project_on`]): one source descriptor
    /// minus the mean, and its projection.
    scratch: [Scratch; 2],
    /// The codes of the current query, `capacity x dim` bytes.
    codes: Vec<u8>,
    capacity: usize,
}

impl DescriptorProjector {
    /// A projector for up to `capacity` descriptors of `source_kind` (u8 or f16) and
    /// `mean.len()` dimensions into `components.len() / mean.len()` int8 values with
    /// `scale`.
    pub fn new(
        source_kind: DescriptorKind,
        mean: &[F32],
        components: &[F32],
        scale: f32,
        capacity: usize,
        kernel: Kernel,
    ) -> Self {
        let source_dim = mean.len();
        let dim = components.len() / source_dim.max(1);
        Self {
            source_kind,
            source_dim,
            dim,
            scale: if scale > 0.0 && scale.is_finite() { scale } else { 1.0 },
            kernel: kernel.resolve(),
            mean: mean.iter().map(|v| v.get()).collect(),
            components: components.to_vec(),
            scratch: [(); 2].map(|_| Scratch {
                centred: vec![0.0; BLOCK * source_dim.max(1)],
                projected: vec![0.0; BLOCK * dim.max(1)],
            }),
            codes: vec![0; capacity * dim],
            capacity,
        }
    }

    /// Bytes of one source descriptor.
    pub fn source_row_bytes(&self) -> usize {
        self.source_kind.row_bytes(self.source_dim)
    }

    /// Heap bytes held.
    pub fn workspace_bytes(&self) -> usize {
        let scratch: usize = self.scratch.iter().map(|s| s.centred.capacity() + s.projected.capacity()).sum();
        (self.mean.capacity() + scratch) * 4 + self.components.capacity() * 4 + self.codes.capacity()
    }

    /// The int8 codes of `count` source descriptors (`bytes`, row-major, little-endian):
    /// `count * dim` bytes. Does not allocate.
    pub fn project(&mut self, bytes: &[u8], count: usize) -> Result<&[u8], ProjectionError> {
        self.project_on(bytes, count, None)
    }

    /// [`Self::project`], each half of the rows on a member of `workers` when given (and
    /// `count` is at least [`PARALLEL_MIN_DESCRIPTORS`]): the same codes either way.
    pub(crate) fn project_on(
        &mut self,
        bytes: &[u8],
        count: usize,
        workers: Option<&mut Workers>,
    ) -> Result<&[u8], ProjectionError> {
        let row_bytes = self.source_row_bytes();
        if count > self.capacity || bytes.len() != count * row_bytes {
            return Err(ProjectionError::Bytes { got: bytes.len(), count, row_bytes, capacity: self.capacity });
        }
        let first_half = count.div_ceil(2);
        let (codes_a, codes_b) = self.codes[..count * self.dim].split_at_mut(first_half * self.dim);
        let (bytes_a, bytes_b) = bytes.split_at(first_half * row_bytes);
        let (dim, row_bytes) = (self.dim.max(1), row_bytes.max(1));
        let [scratch_a, scratch_b] = &mut self.scratch;
        // Each half's rows, codes and scratch, behind a lock its one member takes (uncontended).
        let halves = [Mutex::new((bytes_a, codes_a, scratch_a)), Mutex::new((bytes_b, codes_b, scratch_b))];
        let rows = Rows {
            source_kind: self.source_kind,
            source_dim: self.source_dim,
            scale: self.scale,
            kernel: self.kernel,
            mean: &self.mean,
            components: &self.components,
        };
        let workers = workers.filter(|_| count >= PARALLEL_MIN_DESCRIPTORS);
        both_halves(workers, |half| {
            if let Ok(mut guard) = halves[half].lock() {
                let (bytes, codes, scratch) = &mut *guard;
                rows.project(bytes, row_bytes, codes, dim, scratch);
            }
        });
        Ok(&self.codes[..count * self.dim])
    }
}

/// Descriptors projected together: each component row is read once for the block, and the
/// block's dot products are independent chains (one alone is latency-bound).
const BLOCK: usize = 4;

/// One worker's buffers: a block of source descriptors minus the mean, and their
/// projections, `BLOCK` rows each.
#[derive(Clone, Debug)]
struct Scratch {
    centred: Vec<f32>,
    projected: Vec<f32>,
}

/// What every row's projection reads.
struct Rows<'a> {
    source_kind: DescriptorKind,
    source_dim: usize,
    scale: f32,
    kernel: Kernel,
    mean: &'a [f32],
    components: &'a [F32],
}

impl Rows<'_> {
    /// The codes (`dim` bytes a row) of the source rows in `bytes` (`row_bytes` a row), a
    /// block at a time, then the rows left one at a time (the same bits either way).
    fn project(&self, bytes: &[u8], row_bytes: usize, codes: &mut [u8], dim: usize, scratch: &mut Scratch) {
        let source_dim = self.source_dim.max(1);
        let mut blocks = bytes.chunks_exact(BLOCK * row_bytes);
        let mut code_blocks = codes.chunks_exact_mut(BLOCK * dim);
        for (rows, codes) in (&mut blocks).zip(&mut code_blocks) {
            for (row, centred) in rows.chunks_exact(row_bytes).zip(scratch.centred.chunks_exact_mut(source_dim)) {
                self.centre(row, centred);
            }
            let centred = std::array::from_fn(|i| &scratch.centred[i * source_dim..][..source_dim]);
            let projected = quarters_mut(&mut scratch.projected, dim);
            simd::dot_rows_many(self.kernel, centred, self.components, self.source_dim, projected);
            for (code, projected) in codes.chunks_exact_mut(dim).zip(scratch.projected.chunks_exact(dim)) {
                self.quantise(projected, code);
            }
        }
        let rest = blocks.remainder().chunks_exact(row_bytes).zip(code_blocks.into_remainder().chunks_exact_mut(dim));
        for (row, code) in rest {
            let (centred, projected) = (&mut scratch.centred[..source_dim], &mut scratch.projected[..dim]);
            self.centre(row, centred);
            simd::dot_rows(self.kernel, centred, self.components, self.source_dim, projected);
            self.quantise(projected, code);
        }
    }

    /// One source row minus the mean.
    fn centre(&self, row: &[u8], centred: &mut [f32]) {
        let values = centred.iter_mut().zip(self.mean);
        match self.source_kind {
            DescriptorKind::F16 => {
                for ((c, m), pair) in values.zip(row.chunks_exact(2)) {
                    *c = f16_to_f32(u16::from_le_bytes([pair[0], pair[1]])) - m;
                }
            }
            DescriptorKind::I8 | DescriptorKind::I4 | DescriptorKind::I2 => {
                for ((c, m), &b) in values.zip(row) {
                    *c = f32::from(b as i8) - m;
                }
            }
            DescriptorKind::U8 => {
                for ((c, m), &b) in values.zip(row) {
                    *c = f32::from(b) - m;
                }
            }
        }
    }

    /// A projection as its int8 code (stored as bytes), as `pack` codes the map's.
    fn quantise(&self, projected: &[f32], code: &mut [u8]) {
        simd::quantise_codes(self.kernel, projected, self.scale, code);
    }
}

/// The int8 code of a value in code units: `x.round().clamp(-127.0, 127.0) as i8` (NaN: 0),
/// the rounding of every int8 code, the map's (`pack`) and the query's alike.
///
/// It avoids `round`: on x86-64 without SSE4.1, which portable builds cannot assume,
/// `f32::round` is a libm call, and 128 of them a descriptor took most of the query
/// projection's time. Clamping first changes nothing (the bounds are integers); then
/// `x - trunc(x)` is exact and decides the half-away-from-zero rounding.
pub fn round_to_code(x: f32) -> i8 {
    let x = x.clamp(-127.0, 127.0);
    let whole = x as i32; // truncates; NaN gives 0
    let fraction = x - whole as f32;
    let rounded = if fraction >= 0.5 {
        whole + 1
    } else if fraction <= -0.5 {
        whole - 1
    } else {
        whole
    };
    rounded as i8
}

/// The first four rows of `n` values of `v` (which holds at least `4 n`), each borrowed
/// mutably (`array::from_fn` cannot hand out disjoint mutable borrows).
fn quarters_mut(v: &mut [f32], n: usize) -> [&mut [f32]; BLOCK] {
    let (a, rest) = v.split_at_mut(n);
    let (b, rest) = rest.split_at_mut(n);
    let (c, rest) = rest.split_at_mut(n);
    [a, b, c, &mut rest[..n]]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every f32 between -140 and 140 on a fine grid, and around each half, rounds as
    /// `f32::round` then `clamp` do; so do the infinities and NaN.
    #[test]
    fn code_rounding_equals_round_then_clamp() {
        let reference = |x: f32| x.round().clamp(-127.0, 127.0) as i8;
        let mut values = vec![f32::INFINITY, f32::NEG_INFINITY, f32::NAN, 0.0, -0.0, f32::MAX, f32::MIN];
        for i in -140_000..=140_000 {
            values.push(i as f32 / 1000.0);
        }
        for half in -280..=280 {
            let x = half as f32 / 2.0;
            values.extend([x, f32::from_bits(x.to_bits() + 1), f32::from_bits(x.to_bits().wrapping_sub(1))]);
        }
        for x in values {
            assert_eq!(round_to_code(x), reference(x), "{x:e} ({:#x})", x.to_bits());
        }
    }

    #[test]
    fn codes_are_the_scaled_rounded_projection() {
        // Two dimensions into one: the difference of the two values.
        let mean = [F32::new(1.0), F32::new(1.0)];
        let components = [F32::new(1.0), F32::new(-1.0)];
        let mut p = DescriptorProjector::new(DescriptorKind::U8, &mean, &components, 0.5, 4, Kernel::Scalar);
        let codes = p.project(&[10, 3, 3, 10, 200, 0], 3).unwrap().to_vec();
        assert_eq!(codes, vec![14, (-14i8) as u8, 127]);
        assert!(p.project(&[1, 2, 3], 1).is_err());
        assert!(p.project(&[0; 10], 5).is_err(), "beyond the capacity");
    }

    /// In blocks of four rows and split over two workers: each code is the scaled, rounded
    /// scalar dot product of its own row, for every source encoding, on the best kernel, for
    /// counts on both sides of the parallel threshold and of a block.
    #[test]
    fn blocks_and_two_workers_give_each_row_its_scalar_code() {
        let (source_dim, dim, capacity, scale) = (24, 8, 301, 0.4);
        let mut rng = crate::rng::SplitMix64::new(5);
        let mean: Vec<F32> = (0..source_dim).map(|_| F32::new(rng.next_f64() as f32 * 100.0)).collect();
        let components: Vec<F32> = (0..source_dim * dim).map(|_| F32::new(rng.next_f64() as f32 - 0.5)).collect();
        let mut workers = Workers::new(2, "projection-test").unwrap();
        for kind in [DescriptorKind::U8, DescriptorKind::I8, DescriptorKind::F16] {
            let row_bytes = kind.row_bytes(source_dim);
            // F16: halves of the u8 range, so that every value is finite.
            let bytes: Vec<u8> = (0..capacity * row_bytes)
                .map(|i| if kind == DescriptorKind::F16 && i % 2 == 1 { 0x50 } else { rng.next_u64() as u8 })
                .collect();
            let value = |row: &[u8], k: usize| match kind {
                DescriptorKind::F16 => super::f16_to_f32(u16::from_le_bytes([row[2 * k], row[2 * k + 1]])),
                DescriptorKind::I8 => f32::from(row[k] as i8),
                _ => f32::from(row[k]),
            };
            let scalar: Vec<u8> = bytes
                .chunks_exact(row_bytes)
                .flat_map(|row| {
                    let centred: Vec<f32> = (0..source_dim).map(|k| value(row, k) - mean[k].get()).collect();
                    components
                        .chunks_exact(source_dim)
                        .map(move |c| (simd::dot_scalar(&centred, c) / scale).round().clamp(-127.0, 127.0) as i8 as u8)
                })
                .collect();
            let mut alone = DescriptorProjector::new(kind, &mean, &components, scale, capacity, Kernel::detect());
            let mut split = alone.clone();
            for count in [0, 1, 5, PARALLEL_MIN_DESCRIPTORS - 1, PARALLEL_MIN_DESCRIPTORS, 255, capacity] {
                let rows = &bytes[..count * row_bytes];
                let expected = &scalar[..count * dim];
                assert_eq!(alone.project(rows, count).unwrap(), expected, "{kind:?}, {count} descriptors");
                let got = split.project_on(rows, count, Some(&mut workers)).unwrap();
                assert_eq!(got, expected, "{kind:?}, {count} descriptors on two workers");
            }
            let oversized = vec![0; (capacity + 1) * row_bytes];
            assert!(split.project_on(&oversized, capacity + 1, Some(&mut workers)).is_err());
        }
    }
}
